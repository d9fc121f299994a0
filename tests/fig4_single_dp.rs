//! The paper's Fig. 4: single-module DP about (8 m, 5.55 m, 0°) for 450 s.

use flotilla::control::{DscLaw, ModelError};
use flotilla::sim::{LoadedScenario, Simulation};
use std::path::Path;

fn fig4() -> LoadedScenario {
    LoadedScenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/scenarios/fig4_single_dp.ron"
    )))
    .unwrap()
}

fn run(l: LoadedScenario) -> flotilla::sim::RunOutput {
    Simulation::new(l).unwrap().run(|_| {}).unwrap()
}

#[test]
fn settles_within_60_s_and_stays_within_2_cm_and_1_degree() {
    let out = run(fig4());
    let m = &out.summary.modules[0];
    let settle = m.settle_time_s.expect("never settled");
    assert!(settle <= 60.0, "settled at {settle} s");
    // Independent of the summary's settle computation and of the blended reference: from
    // t = 60 s on, every logged pose is within 2 cm (surge, sway, body frame) and 1° of the
    // fixed target (8 m, 5.55 m, 0°).
    let target = flotilla::math::Vec3::new(8.0, 5.55, 0.0);
    let mut n = 0;
    for r in out.log.rows.iter().filter(|r| r.t >= 60.0) {
        let e = flotilla::math::pose_error(&r.eta, &target);
        let b = flotilla::math::rotation(r.eta.z).transpose()
            * flotilla::math::Vec3::new(e.x, e.y, 0.0);
        assert!(
            b.x.abs() <= 0.02 && b.y.abs() <= 0.02,
            "t = {}: surge/sway error {:?}",
            r.t,
            b
        );
        assert!(
            e.z.abs().to_degrees() <= 1.0,
            "t = {}: yaw {}",
            r.t,
            e.z.to_degrees()
        );
        n += 1;
    }
    assert!(n > 3000, "only {n} samples after 60 s");
    assert!(m.rms_pos_error_m < 0.01, "rms {}", m.rms_pos_error_m);
    // the summary's statistics window is the stated instant, and says so
    assert_eq!(m.stats_from_s, Some(60.0));
    assert_eq!(m.stats_window, "metrics.stats_from_s");
    assert!(m.max_pos_error_m <= 0.02, "max {}", m.max_pos_error_m);
    assert!(
        m.rms_yaw_error_deg <= 0.1,
        "rms yaw {}",
        m.rms_yaw_error_deg
    );
    println!(
        "fig4: settle {settle:.2} s, rms {:.4} m, max {:.4} m, rms yaw {:.3}°, max yaw {:.3}°",
        m.rms_pos_error_m, m.max_pos_error_m, m.rms_yaw_error_deg, m.max_yaw_error_deg
    );
}

#[test]
fn adaptive_law_with_model_off_by_30_percent_meets_the_same_bounds() {
    for (mass, damping) in [(1.3, 0.7), (0.7, 1.3)] {
        let mut l = fig4();
        assert!(matches!(l.scenario.controller.law, DscLaw::Adaptive(..)));
        l.scenario.controller.model_error = ModelError {
            mass_scale: mass,
            damping_scale: damping,
        };
        let sim = Simulation::new(l).unwrap();
        let mut sim = sim;
        let mut max_est = 0.0f64;
        let steps = (sim.loaded.scenario.duration_s / sim.loaded.scenario.dt_s).round() as u64;
        for _ in 0..steps {
            sim.step().unwrap();
            if let Some(a) = sim.stack(0).unwrap().controller().parameter_estimate() {
                max_est = max_est.max(a.amax());
            }
        }
        let out = sim.finish_now();
        let m = &out.summary.modules[0];
        let settle = m.settle_time_s.expect("never settled");
        assert!(
            settle <= 60.0,
            "M×{mass}, D×{damping}: settled at {settle} s"
        );
        assert!(
            max_est.is_finite() && max_est < 1000.0,
            "â unbounded: {max_est}"
        );
    }
}

#[test]
fn a_run_is_bit_identical_from_its_file_and_seed() {
    let a = run(fig4());
    let b = run(fig4());
    let (mut ca, mut cb) = (Vec::new(), Vec::new());
    a.log.write_csv(&mut ca).unwrap();
    b.log.write_csv(&mut cb).unwrap();
    assert_eq!(ca, cb);
    assert_eq!(a.log.rows, b.log.rows);
    assert_eq!(a.summary.modules, b.summary.modules);
    let mut l = fig4();
    l.scenario.seed += 1;
    let c = run(l);
    assert_ne!(
        a.log.rows, c.log.rows,
        "a different seed must change the noise"
    );
}

#[test]
fn malformed_scenario_names_file_line_and_column() {
    let text = "(\n  name: \"x\",\n  duration_s: 1.0,\n  dt_s: 0.01,\n  seed: 1,\n  fleet: Chain(count: 2, spacing_m: 2.0, origin: (x_m: 0.0, y_m: 0.0)),\n  colour: 3,\n)";
    let e = LoadedScenario::from_str(text, Path::new("bad.ron"))
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("bad.ron:7:"), "{e}");
    assert!(e.contains("colour"), "{e}");
    let text = "(name: \"x\", duration_s: 1.0, dt_s: -0.01, seed: 1, fleet: Chain(count: 2, spacing_m: 2.0, origin: (x_m: 0.0, y_m: 0.0)))";
    let e = LoadedScenario::from_str(text, Path::new("neg.ron"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("neg.ron") && e.contains("dt_s = -0.01"), "{e}");
}

#[cfg(feature = "plots")]
#[test]
fn plots_are_written() {
    let out = run(fig4());
    let dir = std::env::temp_dir().join(format!("flotilla-fig4-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("pose.svg");
    flotilla::sim::plot::pose_vs_time(&out.log, 0, &f, "fig4").unwrap();
    let svg = std::fs::read_to_string(&f).unwrap();
    assert!(
        svg.contains("<svg")
            && svg.contains("x (m)")
            && svg.contains("y (m)")
            && svg.matches("<polyline").count() >= 6
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn shipped_vessel_files_match_the_built_ins() {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/vessels"));
    let cs2 = flotilla::sim::scenario::load_vessel_file(&dir.join("cybership2.ron")).unwrap();
    assert_eq!(cs2, flotilla::plant::VesselParams::cybership2());
    let m6 = flotilla::sim::scenario::load_vessel_file(&dir.join("module_6ft.ron")).unwrap();
    let builtin = flotilla::plant::VesselParams::module_6ft();
    assert_eq!(m6.mass_matrix(), builtin.mass_matrix());
    assert_eq!(m6.damping, builtin.damping);
}

/// The PID baseline of `examples/laws/pid.ron` (what `--example compare` runs as `pid`).
fn pid_law() -> DscLaw {
    flotilla::ronfile::from_str(
        include_str!("../examples/laws/pid.ron"),
        Path::new("examples/laws/pid.ron"),
    )
    .unwrap()
}

#[test]
fn calm_thrust_the_applied_force_varies_less_than_twice_the_mean_need() {
    // Issue 13: the shipped Fig. 4 runs the observer pipeline; after 60 s the standard deviation
    // of the applied horizontal force is at most 2× the magnitude of its mean (the drift need).
    let mut l = fig4();
    l.scenario.log.every_n_steps = 1;
    let out = run(l);
    let rows: Vec<_> = out.log.rows.iter().filter(|r| r.t >= 60.0).collect();
    let n = rows.len() as f64;
    let (mx, my) = (
        rows.iter().map(|r| r.tau.x).sum::<f64>() / n,
        rows.iter().map(|r| r.tau.y).sum::<f64>() / n,
    );
    let var = rows
        .iter()
        .map(|r| (r.tau.x - mx).powi(2) + (r.tau.y - my).powi(2))
        .sum::<f64>()
        / n;
    let (std, need) = (var.sqrt(), mx.hypot(my));
    println!("fig4 after 60 s: force std {std:.3} N, mean need {need:.3} N");
    assert!(need > 0.1, "the drift needs a mean force, got {need}");
    assert!(std <= 2.0 * need, "force std {std} vs mean need {need}");
}

#[test]
fn the_pid_baseline_also_holds_fig4_within_2_cm_and_1_degree() {
    let mut l = fig4();
    l.scenario.controller.law = pid_law();
    let out = run(l);
    let m = &out.summary.modules[0];
    let settle = m.settle_time_s.expect("PID never settled");
    assert!(settle <= 60.0, "PID settled at {settle} s");
    assert!(
        m.rms_pos_error_m < 0.01 && m.max_yaw_error_deg <= 1.0,
        "{m:?}"
    );
}
