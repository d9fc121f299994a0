//! Closed-loop checks of the DSC family against the paper's analysis and hand calculations.

use flotilla::control::pid::{PidDp, PidGains, PidSpec, PidTuning};
use flotilla::control::{
    AdaptationGains, ControlError, ControlInput, Controller, ControllerModel, ControllerSpec, Dsc,
    DscGains, DscLaw, ModelError, NonlinearDampingGains, adaptive::AdaptiveDsc,
    nonlinear_damping::NonlinearDampingDsc, robust::RobustDsc,
};
use flotilla::math::{Vec3, pose_error};
use flotilla::plant::{HullState, VesselModel, VesselParams, rk4_step};
use flotilla::types::Reference;
use flotilla::units::TimeStep;

const H: f64 = 0.01;

/// `h` (s) as the controller's checked time step.
fn ts(h: f64) -> TimeStep {
    TimeStep::new(h).unwrap()
}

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
    let step = ts(h);
    for _ in 0..steps {
        let input = ControlInput {
            eta: s.eta,
            nu: s.nu,
            reference: &r,
            coupling: Vec3::zeros(),
            feedforward: Vec3::zeros(),
        };
        let tau = c.compute(&input, step).unwrap();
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
    let e = c.compute(&input, ts(0.01)).unwrap_err().to_string();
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
            a.compute(&coupled, ts(H)).unwrap(),
            b.compute(&single, ts(H)).unwrap(),
        );
        assert_eq!(ta.map(f64::to_bits), tb.map(f64::to_bits));
    }
}

// ---- the nonlinear PID baseline (Fossen 2021, ch. 15) ----

fn pid_tuning(omega_n: f64, zeta: f64, ki_ratio: f64) -> PidTuning {
    PidTuning {
        omega_n: [omega_n; 3],
        zeta: [zeta; 3],
        ki_ratio,
        integral_limit: [f64::INFINITY; 3],
        l_r: [0.0; 3],
        reference_feedforward: true,
    }
}

fn pid(t: &PidTuning) -> PidDp {
    let p = VesselParams::module_6ft();
    let model = nominal_model(&p);
    let g = t.gains(&model.m, &model.linear_damping()).unwrap();
    PidDp::new(g, model, false).unwrap()
}

#[test]
fn pid_tuning_rule_is_fossens_pole_placement() {
    let p = VesselParams::module_6ft();
    let (m, d) = (p.mass_matrix(), p.linear_damping());
    let t = pid_tuning(0.4, 0.9, 0.1);
    let g = t.gains(&m, &d).unwrap();
    for i in 0..3 {
        let (mi, di) = (m[(i, i)], d[(i, i)]);
        assert!((g.kp[i] - mi * 0.16).abs() < 1e-12);
        assert!((g.kd[i] - (2.0 * 0.9 * 0.4 * mi - di)).abs() < 1e-12);
        assert!((g.ki[i] - 0.1 * 0.4 * g.kp[i]).abs() < 1e-12);
    }
    // bandwidth: ζ = 1/√2 gives ω_b = ω_n; ζ = 1 gives ω_b = 0.6436 ω_n
    let mut b = pid_tuning(0.5, std::f64::consts::FRAC_1_SQRT_2, 0.1);
    assert!((b.bandwidth()[0] - 0.5).abs() < 1e-12);
    b.zeta = [1.0; 3];
    assert!((b.bandwidth()[0] - 0.5 * 0.643_594_252_905_582_6).abs() < 1e-9);
}

#[test]
fn pid_closed_loop_has_the_placed_damping() {
    // PD (κ = 0) from a 2 cm surge offset: ζ = 1 must not overshoot; ζ = 0.5 overshoots by
    // about exp(−πζ/√(1 − ζ²)) = 16.3 % (the plant's quadratic damping adds a little).
    let model = plant();
    let target = Vec3::new(8.0, 5.55, 0.0);
    let start = HullState {
        eta: Vec3::new(7.98, 5.55, 0.0),
        nu: Vec3::zeros(),
    };
    for (zeta, lo, hi) in [(1.0, -0.001, 0.003), (0.5, 0.13, 0.17)] {
        let mut c = pid(&pid_tuning(0.5, zeta, 0.0));
        let mut peak = f64::NEG_INFINITY;
        run(
            &mut c,
            &model,
            start,
            target,
            Vec3::zeros(),
            6000,
            H,
            |s, _, _| {
                peak = peak.max(s.eta.x - target.x);
            },
        );
        let overshoot = peak / 0.02;
        assert!(
            overshoot >= lo && overshoot <= hi,
            "ζ = {zeta}: overshoot {overshoot}"
        );
    }
}

#[test]
fn pid_integral_removes_a_constant_load() {
    let model = plant();
    let load = Vec3::new(0.3, 0.4, 0.05);
    let target = Vec3::new(8.0, 5.55, 0.0);
    let hold = HullState {
        eta: target,
        nu: Vec3::zeros(),
    };
    // PD: the offset is τ_env / k_p per axis
    let mut pd = pid(&pid_tuning(0.5, 1.0, 0.0));
    let s = run(&mut pd, &model, hold, target, load, 30_000, H, |_, _, _| {});
    let e = pose_error(&s.eta, &target);
    for i in 0..3 {
        let want = load[i] / pd.gains().kp[i];
        assert!(
            ((e[i] - want) / want).abs() < 0.05,
            "PD axis {i}: {} vs {want}",
            e[i]
        );
    }
    // PID: no offset, and K_i q balances the load
    let mut c = pid(&pid_tuning(0.5, 1.0, 0.1));
    let s = run(&mut c, &model, hold, target, load, 60_000, H, |_, _, _| {});
    let e = pose_error(&s.eta, &target);
    assert!(e.amax() < 1e-4, "residual {e:?}");
    let f = c.integral_force();
    assert!((f - load).norm() < 0.01 * load.norm(), "K_i q = {f:?}");
}

#[test]
fn pid_anti_windup_freezes_and_clamps_the_integrator() {
    let mut t = pid_tuning(0.5, 1.0, 0.1);
    t.integral_limit = [0.2, 0.2, 0.05];
    let mut c = pid(&t);
    let r = Reference::hold(Vec3::zeros());
    let input = ControlInput {
        eta: Vec3::new(1.0, -1.0, 0.5),
        nu: Vec3::zeros(),
        reference: &r,
        coupling: Vec3::zeros(),
        feedforward: Vec3::zeros(),
    };
    c.compute(&input, ts(H)).unwrap();
    let q1 = c.integral();
    assert!(q1.norm() > 0.0);
    c.actuator_saturated(true);
    for _ in 0..100 {
        c.compute(&input, ts(H)).unwrap();
    }
    assert_eq!(c.integral(), q1, "integrated while saturated");
    c.actuator_saturated(false);
    for _ in 0..100_000 {
        c.compute(&input, ts(H)).unwrap();
    }
    let f = c.integral_force();
    assert!(
        (f.x - 0.2).abs() < 1e-12 && (f.y + 0.2).abs() < 1e-12 && (f.z - 0.05).abs() < 1e-12,
        "clamp: {f:?}"
    );
}

#[test]
fn pid_reference_feedforward_reduces_the_tracking_lag() {
    // A 2 cm/s surge ramp with 0.01 m/s² start: with the feed-forward M ν̇_d + D ν_d the PD
    // follows it far closer than without.
    let model = plant();
    let mut lag = Vec::new();
    for ff in [false, true] {
        let mut t = pid_tuning(0.5, 1.0, 0.0);
        t.reference_feedforward = ff;
        let mut c = pid(&t);
        let mut s = HullState {
            eta: Vec3::new(0.0, 0.0, 0.0),
            nu: Vec3::zeros(),
        };
        let mut worst = 0.0f64;
        for k in 0..6000 {
            let tk = k as f64 * H;
            let (x, v, a) = if tk < 2.0 {
                (0.005 * tk * tk, 0.01 * tk, 0.01)
            } else {
                (0.02 + 0.02 * (tk - 2.0), 0.02, 0.0)
            };
            let r = Reference {
                eta: Vec3::new(x, 0.0, 0.0),
                eta_dot: Vec3::new(v, 0.0, 0.0),
                eta_ddot: Vec3::new(a, 0.0, 0.0),
            };
            let input = ControlInput {
                eta: s.eta,
                nu: s.nu,
                reference: &r,
                coupling: Vec3::zeros(),
                feedforward: Vec3::zeros(),
            };
            if tk > 30.0 {
                worst = worst.max((s.eta.x - r.eta.x).abs());
            }
            let tau = c.compute(&input, ts(H)).unwrap();
            s = rk4_step(&model, &s, &tau, &Vec3::zeros(), &Vec3::zeros(), H);
        }
        lag.push(worst);
    }
    assert!(
        lag[1] < 0.1 * lag[0],
        "lag without / with feed-forward: {lag:?}"
    );
}

#[test]
fn pid_bad_gains_are_refused_naming_the_field() {
    let p = VesselParams::module_6ft();
    let spec = |law: DscLaw| ControllerSpec {
        law,
        ..ControllerSpec::default()
    };
    let mut t = pid_tuning(0.5, 1.0, 0.1);
    t.omega_n[1] = -0.5;
    let e = Dsc::from_spec(&spec(DscLaw::Pid(PidSpec::PolePlacement(t))), &p).unwrap_err();
    assert!(
        matches!(
            e,
            ControlError::BadGain {
                name: "omega_n",
                ..
            }
        ),
        "{e}"
    );
    let mut t = pid_tuning(0.5, 1.0, 0.1);
    t.zeta[2] = f64::NAN;
    let e = Dsc::from_spec(&spec(DscLaw::Pid(PidSpec::PolePlacement(t))), &p).unwrap_err();
    assert!(e.to_string().contains("zeta"), "{e}");
    let g = PidGains {
        kp: [10.0, 10.0, 5.0],
        kd: [20.0, 20.0, 5.0],
        ki: [1.0, f64::NAN, 0.1],
        integral_limit: [1.0; 3],
        l_r: [0.0; 3],
        reference_feedforward: true,
    };
    let e = Dsc::from_spec(&spec(DscLaw::Pid(PidSpec::Gains(g))), &p).unwrap_err();
    assert!(matches!(e, ControlError::BadGain { name: "ki", .. }), "{e}");
    let e = Dsc::from_spec(
        &spec(DscLaw::Pid(PidSpec::Gains(PidGains {
            kp: [-1.0, 10.0, 5.0],
            ..g
        }))),
        &p,
    )
    .unwrap_err();
    assert!(matches!(e, ControlError::BadGain { name: "kp", .. }), "{e}");
    let e = Dsc::from_spec(
        &spec(DscLaw::Pid(PidSpec::Gains(PidGains {
            ki: [1.0; 3],
            integral_limit: [1.0, 0.0, 1.0],
            ..g
        }))),
        &p,
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            ControlError::BadGain {
                name: "integral_limit",
                ..
            }
        ),
        "{e}"
    );
    // and a NaN measurement is an error, not a panic
    let mut c = pid(&pid_tuning(0.5, 1.0, 0.1));
    let r = Reference::hold(Vec3::zeros());
    let input = ControlInput {
        eta: Vec3::zeros(),
        nu: Vec3::new(0.0, f64::INFINITY, 0.0),
        reference: &r,
        coupling: Vec3::zeros(),
        feedforward: Vec3::zeros(),
    };
    assert!(
        c.compute(&input, ts(H))
            .unwrap_err()
            .to_string()
            .contains("nu")
    );
}

#[test]
fn pid_scenario_syntax_parses() {
    let law: DscLaw = flotilla::ronfile::from_str(
        "Pid(PolePlacement((omega_n: (0.4, 0.4, 0.5), zeta: (1.0, 1.0, 1.0), l_r: (1.0, 1.0, 1.0))))",
        std::path::Path::new("<test>"),
    )
    .unwrap();
    assert_eq!(law.l_r(), [1.0; 3]);
    let e = flotilla::ronfile::from_str::<DscLaw>(
        "Pid(PolePlacement((omega_n: (0.4, 0.4, 0.5), zeta: (1.0, 1.0, 1.0), colour: 3)))",
        std::path::Path::new("<test>"),
    )
    .unwrap_err();
    assert!(e.to_string().contains("colour"), "{e}");
}

#[test]
fn dsc_tuning_rule_places_a_double_pole() {
    // λ = ω, K_D = m ω (ρ = 1): linearised closed loop m s² + (d + 2mω) s + mω² = 0, the same
    // (apart from the plant's d) as the PID rule with ζ = 1. Check the resulting DSC from a 2 cm
    // offset does not overshoot and halves the error in about the critically damped time.
    let p = VesselParams::module_6ft();
    let m = p.mass_matrix();
    let g = DscGains::pole_placement(&m, [0.5; 3], [1.0; 3], [0.1; 3], [0.0; 3]).unwrap();
    assert!((g.kd[0] - 0.5 * m[(0, 0)]).abs() < 1e-12);
    assert!((g.t_filter_s[0] - 0.2).abs() < 1e-12 && g.l1 == [0.5; 3]);
    assert!(matches!(
        DscGains::pole_placement(&m, [0.5, -1.0, 0.5], [1.0; 3], [0.1; 3], [0.0; 3]),
        Err(ControlError::BadGain {
            name: "omega_n",
            ..
        })
    ));
    let model = plant();
    let mut c = RobustDsc::new(g, nominal_model(&p), false).unwrap();
    let target = Vec3::new(8.0, 5.55, 0.0);
    let mut peak = f64::NEG_INFINITY;
    let mut t_half = None;
    let mut k = 0;
    run(
        &mut c,
        &model,
        HullState {
            eta: Vec3::new(7.98, 5.55, 0.0),
            nu: Vec3::zeros(),
        },
        target,
        Vec3::zeros(),
        4000,
        H,
        |s, _, _| {
            let e = s.eta.x - target.x;
            peak = peak.max(e);
            if t_half.is_none() && e > -0.01 {
                t_half = Some(k as f64 * H);
            }
            k += 1;
        },
    );
    assert!(peak < 0.02 * 0.01, "overshoot {peak}");
    // (1 + ωt) e^{−ωt} = 1/2 at ωt = 1.678: 3.36 s at ω = 0.5 (the plant's d makes it a bit
    // faster, the filter T a bit slower)
    let t = t_half.unwrap();
    assert!((2.8..4.0).contains(&t), "half-time {t} s");
}

#[test]
fn coupling_filter_is_an_exact_first_order_lag_and_off_by_default() {
    use flotilla::control::CouplingFilter;
    let mut off = CouplingFilter::new(0.0).unwrap();
    let c = Vec3::new(0.1, -0.2, 0.3);
    assert_eq!(off.step(&c, H), c);
    let mut f = CouplingFilter::new(2.0).unwrap();
    let mut y = Vec3::zeros();
    for _ in 0..200 {
        y = f.step(&c, H);
    }
    // after 2 s = one time constant: 1 − e^{−1}
    assert!((y - c * (1.0 - (-1.0f64).exp())).norm() < 1e-12, "{y:?}");
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            CouplingFilter::new(bad),
            Err(ControlError::BadGain {
                name: "coupling_filter_s",
                ..
            })
        ));
    }
    let p = VesselParams::module_6ft();
    let spec = ControllerSpec {
        coupling_filter_s: -0.5,
        ..ControllerSpec::default()
    };
    assert!(Dsc::from_spec(&spec, &p).is_err());
}

/// Worst |x − x_d| after 5 s of a minimum-jerk 1 m surge move over 20 s (the shape of the
/// generators' segments), with the Fig. 4 DSC gains (T = 2 s filters), feed-forward on or off.
fn dsc_tracking_lag(feedforward: bool) -> f64 {
    let p = VesselParams::module_6ft();
    let model = plant();
    let mut g =
        DscGains::pole_placement(&p.mass_matrix(), [0.5; 3], [1.0; 3], [1.0; 3], [0.0; 3]).unwrap();
    g.reference_feedforward = feedforward;
    let mut c = RobustDsc::new(g, nominal_model(&p), false).unwrap();
    let mut s = HullState {
        eta: Vec3::zeros(),
        nu: Vec3::zeros(),
    };
    let (dist, dur) = (1.0, 20.0);
    let mut worst = 0.0f64;
    for k in 0..6000 {
        let tk = k as f64 * H;
        let u = (tk / dur).min(1.0);
        let (x, v, a) = (
            dist * (10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5)),
            dist * (30.0 * u.powi(2) - 60.0 * u.powi(3) + 30.0 * u.powi(4)) / dur,
            dist * (60.0 * u - 180.0 * u.powi(2) + 120.0 * u.powi(3)) / (dur * dur),
        );
        let (v, a) = if tk >= dur { (0.0, 0.0) } else { (v, a) };
        let r = Reference {
            eta: Vec3::new(x, 0.0, 0.0),
            eta_dot: Vec3::new(v, 0.0, 0.0),
            eta_ddot: Vec3::new(a, 0.0, 0.0),
        };
        let input = ControlInput {
            eta: s.eta,
            nu: s.nu,
            reference: &r,
            coupling: Vec3::zeros(),
            feedforward: Vec3::zeros(),
        };
        let tau = c.compute(&input, ts(H)).unwrap();
        worst = worst.max((s.eta.x - x).abs());
        s = rk4_step(&model, &s, &tau, &Vec3::zeros(), &Vec3::zeros(), H);
    }
    worst
}

#[test]
fn dsc_reference_feedforward_removes_the_filter_lag() {
    // Without it the T = 2 s filter of eq (9) lags ν_d = Jᵀη̇_d − L1 s1 during the move; with
    // it the reference part bypasses the filter with its exact derivative (robust::dsc_surfaces)
    // and the model's D(ν_r)ν_r is fed forward, so only the plant's unmodelled damping is left.
    let (off, on) = (dsc_tracking_lag(false), dsc_tracking_lag(true));
    println!("DSC max tracking error: without feed-forward {off:.4} m, with {on:.5} m");
    assert!(off > 0.02, "without feed-forward {off}");
    assert!(on < 0.1 * off, "with feed-forward {on} vs {off}");
}

#[test]
fn dsc_reference_feedforward_changes_nothing_in_station_keeping() {
    // η̇_d = η̈_d = 0: the split ν_d = ν_r + ν_fb is the paper's eqs (7), (9), (16) bit for bit
    let p = VesselParams::module_6ft();
    let model = plant();
    let start = HullState {
        eta: Vec3::new(7.9, 5.6, 0.05),
        nu: Vec3::new(0.01, -0.02, 0.001),
    };
    let target = Vec3::new(8.0, 5.55, 0.0);
    let mut taus = Vec::new();
    for ff in [false, true] {
        let mut g = DscGains::module_default();
        g.reference_feedforward = ff;
        let mut c =
            AdaptiveDsc::new(g, AdaptationGains::default(), nominal_model(&p), false).unwrap();
        let mut seen = Vec::new();
        run(
            &mut c,
            &model,
            start,
            target,
            Vec3::new(0.1, -0.05, 0.01),
            3000,
            H,
            |_, _, tau| seen.push(tau),
        );
        taus.push(seen);
    }
    assert_eq!(taus[0], taus[1]);
}
