//! Closed-loop checks of the DSC family against the paper's analysis and hand calculations.

use flotilla::control::{
    AdaptationGains, ControlInput, Controller, ControllerModel, DscGains, ModelError,
    NonlinearDampingGains, adaptive::AdaptiveDsc, nonlinear_damping::NonlinearDampingDsc,
    robust::RobustDsc,
};
use flotilla::math::{Vec3, pose_error};
use flotilla::plant::{HullState, VesselModel, VesselParams, rk4_step};
use flotilla::types::Reference;

const H: f64 = 0.01;

fn plant() -> VesselModel {
    VesselModel::new(VesselParams::module_6ft()).unwrap()
}

/// Run `steps` of closed loop under an Earth-fixed constant load; returns the final state.
#[allow(clippy::too_many_arguments)]
fn run<C: Controller>(
    c: &mut C,
    model: &VesselModel,
    start: HullState,
    target: Vec3,
    load: Vec3,
    steps: usize,
    h: f64,
    mut each: impl FnMut(&HullState, &C, Vec3),
) -> HullState {
    let r = Reference::hold(target);
    let mut s = start;
    for _ in 0..steps {
        let input = ControlInput {
            eta: s.eta,
            nu: s.nu,
            reference: &r,
            coupling: Vec3::zeros(),
            feedforward: Vec3::zeros(),
        };
        let tau = c.compute(&input, h).unwrap();
        each(&s, c, tau);
        s = rk4_step(model, &s, &tau, &load, &Vec3::zeros(), h);
    }
    s
}

fn nominal_model(p: &VesselParams) -> ControllerModel {
    ControllerModel::from_params(p, &ModelError::default()).unwrap()
}

#[test]
fn lyapunov_function_decreases_as_eq_15_predicts() {
    // Exact model, no disturbance, damping feed-forward on so that eq (15) holds exactly in
    // continuous time: V̇ = −s2ᵀ K_D s2 with V = ½ s2ᵀ M s2 (eq 12).
    let p = VesselParams::module_6ft();
    let model = plant();
    let gains = DscGains::module_default();
    let mut c = RobustDsc::new(gains, nominal_model(&p), true).unwrap();
    let h = 0.001;
    let target = Vec3::new(8.0, 5.55, 0.0);
    let start = HullState {
        eta: Vec3::new(7.8, 5.4, 0.1),
        nu: Vec3::new(0.05, -0.02, 0.01),
    };
    let kd = Vec3::from(gains.kd);
    let mut prev: Option<(f64, f64)> = None; // (V at step start, predicted dV)
    let (mut err_sum, mut drop_sum) = (0.0, 0.0);
    let mut first = true;
    run(
        &mut c,
        &model,
        start,
        target,
        Vec3::zeros(),
        20_000,
        h,
        |_s, c, _| {
            let sf = c.surfaces();
            let v = 0.5 * sf.s2.dot(&(model.m * sf.s2));
            let vdot = -sf.s2.dot(&kd.component_mul(&sf.s2));
            if let Some((v0, dv)) = prev {
                if !first {
                    err_sum += ((v - v0) - dv).abs();
                    drop_sum += (v - v0).abs();
                }
                first = false;
            }
            prev = Some((v, vdot * h));
        },
    );
    assert!(drop_sum > 0.0);
    assert!(
        err_sum / drop_sum < 0.05,
        "relative mismatch {}",
        err_sum / drop_sum
    );
}

#[test]
fn robust_law_settles_to_the_closed_form_offset() {
    // Steady state of eq (16) under a constant load: ν = 0, z = ν_d, s2 = −ν_d = L1 s1, and
    // K_D s2 balances τ_env, so s1 = τ_env / (λ1 k_D) per axis (ψ_d = 0).
    let p = VesselParams::module_6ft();
    let model = plant();
    let gains = DscGains::module_default();
    let mut c = RobustDsc::new(gains, nominal_model(&p), false).unwrap();
    let load = Vec3::new(0.3, 0.4, 0.05);
    let target = Vec3::new(8.0, 5.55, 0.0);
    let s = run(
        &mut c,
        &model,
        HullState {
            eta: target,
            nu: Vec3::zeros(),
        },
        target,
        load,
        30_000,
        H,
        |_, _, _| {},
    );
    let e = pose_error(&s.eta, &target);
    for i in 0..3 {
        let want = load[i] / (gains.l1[i] * gains.kd[i]);
        assert!(
            ((e[i] - want) / want).abs() < 0.05,
            "axis {i}: offset {} vs closed form {want}",
            e[i]
        );
    }
}

#[test]
fn adaptive_law_removes_the_offset_with_bounded_estimates() {
    let p = VesselParams::module_6ft();
    let model = plant();
    let gains = DscGains::module_default();
    let wrong = ControllerModel::from_params(
        &p,
        &ModelError {
            mass_scale: 1.3,
            damping_scale: 0.7,
        },
    )
    .unwrap();
    let mut c = AdaptiveDsc::new(gains, AdaptationGains::default(), wrong, false).unwrap();
    let load = Vec3::new(0.3, 0.4, 0.05);
    let target = Vec3::new(8.0, 5.55, 0.0);
    let mut max_abs = 0.0f64;
    let s = run(
        &mut c,
        &model,
        HullState {
            eta: target,
            nu: Vec3::zeros(),
        },
        target,
        load,
        60_000,
        H,
        |_, c, _| {
            max_abs = max_abs.max(c.estimate().amax());
        },
    );
    let e = pose_error(&s.eta, &target);
    // the robust offset would be 1.7 cm / 1.1 cm / 0.48°; the adaptive law must do 10× better
    assert!(
        e.x.abs() < 1.7e-3 && e.y.abs() < 1.1e-3 && e.z.abs() < 8e-4,
        "residual {e:?}"
    );
    let b = c.bias_estimate();
    assert!((b - load).norm() < 0.05 * load.norm(), "b̂ = {b:?}");
    assert!(max_abs.is_finite() && max_abs < 1e3);
}

#[test]
fn nonlinear_damping_error_shrinks_with_epsilon() {
    let p = VesselParams::module_6ft();
    let model = plant();
    let load = Vec3::new(0.3, 0.4, 0.05);
    let target = Vec3::new(8.0, 5.55, 0.0);
    let mut last = f64::INFINITY;
    let m_inv_load = model.m_inv * load;
    for eps in [1.0, 0.1, 0.01] {
        let g = NonlinearDampingGains {
            k1: [0.3; 3],
            k2: [1.0; 3],
            tau2_s: [0.2; 3],
            rho1: [0.05; 3],
            rho2: [0.05; 3],
            epsilon: eps,
            l_r: [0.0; 3],
        };
        let mut c = NonlinearDampingDsc::new(g, nominal_model(&p), false).unwrap();
        let s = run(
            &mut c,
            &model,
            HullState {
                eta: target,
                nu: Vec3::zeros(),
            },
            target,
            load,
            30_000,
            H,
            |_, _, _| {},
        );
        let ev = pose_error(&s.eta, &target);
        // closed form at rest: S1 = M⁻¹τ_env / ((K2 + ρ2²/2ε)(K1 + ρ1²/2ε)) per axis (ψ = 0)
        for i in 0..3 {
            let want = m_inv_load[i]
                / ((g.k2[i] + g.rho2[i].powi(2) / (2.0 * eps))
                    * (g.k1[i] + g.rho1[i].powi(2) / (2.0 * eps)));
            assert!(
                ((ev[i] - want) / want).abs() < 0.05,
                "ε = {eps}, axis {i}: {} vs {want}",
                ev[i]
            );
        }
        let e = ev.norm();
        assert!(e < last, "ε = {eps}: error {e} not below {last}");
        last = e;
    }
}

#[test]
fn non_finite_measurement_is_an_error_not_a_panic() {
    let p = VesselParams::module_6ft();
    let mut c = RobustDsc::new(DscGains::module_default(), nominal_model(&p), false).unwrap();
    let r = Reference::hold(Vec3::zeros());
    let input = ControlInput {
        eta: Vec3::new(f64::NAN, 0.0, 0.0),
        nu: Vec3::zeros(),
        reference: &r,
        coupling: Vec3::zeros(),
        feedforward: Vec3::zeros(),
    };
    let e = c.compute(&input, 0.01).unwrap_err().to_string();
    assert!(e.contains("eta") && e.contains("NaN"), "{e}");
}

#[test]
fn zero_l_r_ignores_the_coupling_bit_for_bit() {
    // eqs (17)–(19) with L_r = 0 are the decoupled law (5): identical τ to the last bit,
    // whatever the neighbours report.
    let p = VesselParams::module_6ft();
    let mut g = DscGains::module_default();
    g.l_r = [0.0; 3];
    let mut a = RobustDsc::new(g, nominal_model(&p), false).unwrap();
    let mut b = RobustDsc::new(g, nominal_model(&p), false).unwrap();
    let r = Reference::hold(Vec3::new(8.0, 5.55, 0.1));
    for k in 0..500 {
        let eta = Vec3::new(7.9 + 0.001 * k as f64, 5.5, 0.05);
        let nu = Vec3::new(0.01, -0.02, 0.003);
        let coupled = ControlInput {
            eta,
            nu,
            reference: &r,
            coupling: Vec3::new(0.3, -0.7, 0.2),
            feedforward: Vec3::zeros(),
        };
        let single = ControlInput {
            coupling: Vec3::zeros(),
            ..coupled
        };
        let (ta, tb) = (
            a.compute(&coupled, H).unwrap(),
            b.compute(&single, H).unwrap(),
        );
        assert_eq!(ta.map(f64::to_bits), tb.map(f64::to_bits));
    }
}
