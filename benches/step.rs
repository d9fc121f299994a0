//! One module step: plant RK4 (eqs 1–2) + DSC (robust eq 16, adaptive eqs 21/25, nonlinear
//! damping eqs 36–41) or the nonlinear PID baseline (Fossen 2021 ch. 15); and a whole-fleet
//! step of the simulation loop.
//!
//! Run: `cargo bench --bench step`.

use criterion::{Criterion, criterion_group, criterion_main};
use flotilla::control::{
    ControlInput, Controller, ControllerSpec, Dsc, DscGains, DscLaw, NonlinearDampingGains,
};
use flotilla::math::Vec3;
use flotilla::plant::{HullState, VesselModel, VesselParams, rk4_step};
use flotilla::types::Reference;
use flotilla::units::TimeStep;
use std::hint::black_box;

fn module_step(c: &mut Criterion) {
    let h = TimeStep::new(0.01).unwrap();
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
        (
            "pid",
            flotilla::ronfile::from_str(
                include_str!("../examples/laws/pid.ron"),
                std::path::Path::new("examples/laws/pid.ron"),
            )
            .unwrap(),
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
                let tau = ctrl.compute(black_box(&input), h).unwrap();
                s = rk4_step(&model, &s, &tau, &load, &Vec3::zeros(), 0.01);
                black_box(&s);
            })
        });
    }
}

/// The full per-module pipeline with thrusters: passive observer → adaptive DSC → weighted
/// pseudo-inverse allocation → thruster dynamics → plant RK4.
fn module_step_with_thrusters(c: &mut Criterion) {
    let h = TimeStep::new(0.01).unwrap();
    use flotilla::allocation::{Allocator, AllocatorConfig, ThrusterSpec, Thrusters};
    use flotilla::estimation::{ObserverGains, PassiveObserver};
    let p = VesselParams::module_6ft();
    let model = VesselModel::new(p.clone()).unwrap();
    let spec = ControllerSpec {
        law: DscLaw::Adaptive(DscGains::module_default(), Default::default()),
        ..Default::default()
    };
    let mut ctrl = Dsc::from_spec(&spec, &p).unwrap();
    let specs = ThrusterSpec::module_corners();
    let mut thrusters = Thrusters::new(&specs).unwrap();
    let mut alloc = Allocator::new(&AllocatorConfig::default(), &specs).unwrap();
    let mut obs = PassiveObserver::new(
        &ObserverGains::default(),
        p.mass_matrix(),
        p.linear_damping(),
        Vec3::new(7.9, 5.5, 0.05),
    )
    .unwrap();
    let r = Reference::hold(Vec3::new(8.0, 5.55, 0.0));
    let mut s = HullState {
        eta: Vec3::new(7.9, 5.5, 0.05),
        nu: Vec3::zeros(),
    };
    let mut tau = Vec3::zeros();
    let load = Vec3::new(0.1, -0.1, 0.01);
    c.bench_function(
        "module_step/observer+adaptive+pseudo_inverse+thrusters",
        |b| {
            b.iter(|| {
                let e = obs.step(s.eta, tau, h).unwrap();
                let input = ControlInput {
                    eta: e.eta,
                    nu: e.nu,
                    reference: &r,
                    coupling: Vec3::zeros(),
                    feedforward: Vec3::zeros(),
                };
                let cmd = ctrl.compute(black_box(&input), h).unwrap();
                // as the stack gets them from the world: states with their sin/cos
                let a = *alloc
                    .allocate_with_directions(cmd, thrusters.states(), thrusters.directions(), h)
                    .unwrap();
                tau = thrusters.step(a.commands(), h).unwrap();
                s = rk4_step(&model, &s, &tau, &load, &Vec3::zeros(), 0.01);
                black_box(&s);
            })
        },
    );
}

/// The same pipeline as one onboard stack and one world hull, as the simulator runs it: the
/// world senses (noise), the stack steps (observer → supervisor → adaptive DSC → pseudo-inverse),
/// the world applies the thruster commands and integrates. Reports the whole module-step and
/// the stack's step alone.
fn onboard_stack_step(c: &mut Criterion) {
    use flotilla::onboard::{Inputs, Outputs};
    use flotilla::sim::{LoadedScenario, Simulation};
    use std::time::{Duration, Instant};
    let text = std::fs::read_to_string("examples/scenarios/waves_observer.ron")
        .unwrap()
        .replace("waves: (hs_m: 0.03, tp_s: 1.0, heading_rad: 0.5),", "");
    let loaded =
        LoadedScenario::from_str(&text, std::path::Path::new("waves_observer.ron")).unwrap();
    let dt = loaded.scenario.dt_s.get();
    let step_dt = TimeStep::from(loaded.scenario.dt_s);
    let (mut hulls, mut stacks) = Simulation::new(loaded).unwrap().into_parts();
    let (mut hull, mut stack) = (hulls.remove(0), stacks.remove(0));
    let model = VesselModel::new(VesselParams::module_6ft()).unwrap();
    let mut out = Outputs::default();
    let mut t = 0.0;
    let mut step = |stack_only: &mut Duration| {
        let meas = hull.sense(t, dt).unwrap();
        let inputs = Inputs {
            measurement: meas,
            feedback: hull.feedback(),
            ..Default::default()
        };
        let t0 = Instant::now();
        stack.step(t, &inputs, &mut out).unwrap();
        *stack_only += t0.elapsed();
        hull.actuate(&out.actuator, step_dt).unwrap();
        hull.integrate(&model, t, dt);
        t += dt;
    };
    // settle into steady DP first
    let mut sink = Duration::ZERO;
    for _ in 0..3_000 {
        step(&mut sink);
    }
    c.bench_function("module_step/onboard_stack+world_hull", |b| {
        b.iter(|| step(&mut sink))
    });
    c.bench_function("onboard_stack_step_alone", |b| {
        b.iter_custom(|iters| {
            let mut stack_only = Duration::ZERO;
            for _ in 0..iters {
                step(&mut stack_only);
            }
            stack_only
        })
    });
}

criterion_group!(
    benches,
    module_step,
    module_step_with_thrusters,
    onboard_stack_step
);
criterion_main!(benches);
