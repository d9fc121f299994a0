//! One module step: plant RK4 (eqs 1–2) + DSC (robust eq 16, adaptive eqs 21/25, nonlinear
//! damping eqs 36–41); and a whole-fleet step of the simulation loop.
//!
//! Run: `cargo bench --bench step`.

use criterion::{Criterion, criterion_group, criterion_main};
use flotilla::control::{
    ControlInput, Controller, ControllerSpec, Dsc, DscGains, DscLaw, NonlinearDampingGains,
};
use flotilla::math::Vec3;
use flotilla::plant::{HullState, VesselModel, VesselParams, rk4_step};
use flotilla::types::Reference;
use std::hint::black_box;

fn module_step(c: &mut Criterion) {
    let p = VesselParams::module_6ft();
    let model = VesselModel::new(p.clone()).unwrap();
    let laws = [
        ("robust", DscLaw::Robust(DscGains::module_default())),
        (
            "adaptive",
            DscLaw::Adaptive(DscGains::module_default(), Default::default()),
        ),
        (
            "nonlinear_damping",
            DscLaw::NonlinearDamping(NonlinearDampingGains {
                k1: [0.3; 3],
                k2: [1.0; 3],
                tau2_s: [0.2; 3],
                rho1: [0.05; 3],
                rho2: [0.05; 3],
                epsilon: 0.1,
                l_r: [0.0; 3],
            }),
        ),
    ];
    for (name, law) in laws {
        let spec = ControllerSpec {
            law,
            ..Default::default()
        };
        let mut ctrl = Dsc::from_spec(&spec, &p).unwrap();
        let r = Reference::hold(Vec3::new(8.0, 5.55, 0.0));
        let mut s = HullState {
            eta: Vec3::new(7.9, 5.5, 0.05),
            nu: Vec3::zeros(),
        };
        let load = Vec3::new(0.1, -0.1, 0.01);
        c.bench_function(&format!("module_step/{name}"), |b| {
            b.iter(|| {
                let input = ControlInput {
                    eta: s.eta,
                    nu: s.nu,
                    reference: &r,
                    coupling: Vec3::zeros(),
                    feedforward: Vec3::zeros(),
                };
                let tau = ctrl.compute(black_box(&input), 0.01).unwrap();
                s = rk4_step(&model, &s, &tau, &load, &Vec3::zeros(), 0.01);
                black_box(&s);
            })
        });
    }
}

criterion_group!(benches, module_step);
criterion_main!(benches);
