//! Closed-loop checks of the thrusters, allocation and wave filtering (issue 3), run through
//! `flotilla::sim::{LoadedScenario, Simulation}` on examples/scenarios/waves_observer.ron and
//! thruster_failure.ron. Figures are printed (`cargo test --test actuation -- --nocapture`).

use flotilla::math::{Vec3, pose_error, rotation};
use flotilla::sim::{LoadedScenario, Simulation};
use std::path::Path;

const WAVES: &str = "examples/scenarios/waves_observer.ron";
const FAILURE: &str = "examples/scenarios/thruster_failure.ron";
const OBSERVER: &str = "Observer(gains: (t_b_s: 1000.0, k4: (30.0, 30.0, 3.0), k3_scale: 0.5), bias_feedforward: false)";
const PI_ALLOC: &str = "PseudoInverse(weights: [], bias_n: 0.3, demand_filter_s: 0.3)";

/// The scenario text at `path` with each (from, to) replaced (each `from` must occur).
fn scenario(path: &str, edits: &[(&str, &str)]) -> LoadedScenario {
    let mut text = std::fs::read_to_string(path).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{path} has no {from:?}");
        text = text.replace(from, to);
    }
    LoadedScenario::from_str(&text, Path::new(path)).unwrap()
}

/// Body-frame error [surge (m), sway (m), yaw (rad)] of the true LF pose.
fn error(sim: &Simulation) -> Vec3 {
    let eta = sim.hull(0).unwrap().state().eta;
    let e = pose_error(&eta, &sim.stack(0).unwrap().reference().eta);
    let eb = rotation(eta.z).transpose() * Vec3::new(e.x, e.y, 0.0);
    Vec3::new(eb.x, eb.y, e.z)
}

#[test]
fn observer_cuts_thruster_wear_at_least_five_fold_and_holds_dp() {
    let run = |edits: &[(&str, &str)]| {
        Simulation::new(scenario(WAVES, edits))
            .unwrap()
            .run(|_| {})
            .unwrap()
            .summary
            .modules[0]
            .clone()
    };
    let obs = run(&[]);
    let raw = run(&[(OBSERVER, "Raw")]);
    let thrust_ratio = raw.thrust_travel_n / obs.thrust_travel_n;
    let angle_ratio = raw.thruster_travel_rad / obs.thruster_travel_rad;
    println!(
        "waves_observer 300 s: sum|dF| observer {:.1} N, raw {:.1} N (ratio {thrust_ratio:.1}); \
         sum|da| observer {:.1} rad, raw {:.1} rad (ratio {angle_ratio:.1})",
        obs.thrust_travel_n, raw.thrust_travel_n, obs.thruster_travel_rad, raw.thruster_travel_rad
    );
    println!(
        "observer: settle {:?} s, rms/max pos {:.4}/{:.4} m, max yaw {:.3} deg",
        obs.settle_time_s, obs.rms_pos_error_m, obs.max_pos_error_m, obs.max_yaw_error_deg
    );
    println!(
        "raw: settle {:?} s, rms/max pos {:.4}/{:.4} m, max yaw {:.3} deg",
        raw.settle_time_s, raw.rms_pos_error_m, raw.max_pos_error_m, raw.max_yaw_error_deg
    );
    assert!(thrust_ratio >= 5.0, "thrust wear ratio {thrust_ratio}");
    assert!(angle_ratio >= 5.0, "angle wear ratio {angle_ratio}");
    // Settled into the 2 cm (per body axis) / 1° band (the scenario's metrics) and stayed.
    let settle = obs.settle_time_s.expect("observer case never settles");
    assert!(settle < 60.0, "settles only at {settle} s");
    assert!(obs.max_yaw_error_deg <= 1.0);
    // per-axis band 2 cm ⇒ horizontal error ≤ 2√2 cm
    assert!(obs.max_pos_error_m <= 0.02 * 2f64.sqrt());
}

#[test]
fn one_failed_thruster_of_four_still_holds_dp() {
    let loaded = scenario(FAILURE, &[]);
    let fail_at = loaded.scenario.events[0].at_s;
    let mut sim = Simulation::new(loaded).unwrap();
    let steps = (sim.loaded.scenario.duration_s / sim.loaded.scenario.dt_s).round() as usize;
    let mut peak = [0.0f64; 3];
    for _ in 0..steps {
        sim.step().unwrap();
        if sim.t > fail_at {
            let e = error(&sim);
            for k in 0..3 {
                peak[k] = peak[k].max(e[k].abs());
            }
        }
    }
    let thrusters = sim.hull(0).unwrap().thrusters().unwrap();
    assert!(thrusters.is_failed(0));
    assert_eq!(thrusters.states()[0].thrust_n, 0.0);
    let s = &sim.finish_now().summary.modules[0];
    println!(
        "thruster 0 failed at {fail_at} s: peak error after it surge {:.4} m, sway {:.4} m, \
         yaw {:.3} deg; settle {:?} s",
        peak[0],
        peak[1],
        peak[2].to_degrees(),
        s.settle_time_s
    );
    // Three corner azimuths still span surge, sway and yaw and the drift (~0.1 N) is far below
    // their capacity, so the loss is a transient re-allocation: the module stays in the same
    // 2 cm / 1° DP band as with four (and it settled before the failure).
    assert!(s.settle_time_s.is_some_and(|t| t < fail_at));
    assert!(peak[0] <= 0.02 && peak[1] <= 0.02, "{peak:?}");
    assert!(peak[2].to_degrees() <= 1.0, "{peak:?}");
}

#[test]
fn qp_allocator_holds_dp_in_the_loop() {
    let qp = "Qp(polygon_sides: 16, slack_weight: 1e6, delta_weight: 1.0, demand_filter_s: 0.3)";
    let out = Simulation::new(scenario(
        WAVES,
        &[(PI_ALLOC, qp), ("duration_s: 300.0", "duration_s: 60.0")],
    ))
    .unwrap()
    .run(|_| {})
    .unwrap();
    let s = &out.summary.modules[0];
    println!(
        "QP 60 s: settle {:?} s, max pos {:.4} m, max yaw {:.3} deg, sum|da| {:.1} rad, \
         sum|dF| {:.1} N",
        s.settle_time_s,
        s.max_pos_error_m,
        s.max_yaw_error_deg,
        s.thruster_travel_rad,
        s.thrust_travel_n
    );
    let settle = s.settle_time_s.expect("QP case never settles");
    assert!(settle < 40.0, "settles only at {settle} s");
    assert!(s.peak_thrust_n <= 2.0 + 1e-9);
}

#[test]
fn plant_force_rises_no_faster_than_the_thrust_rate_limit() {
    // A 1 m surge step from rest, no waves, no filter: the demand jumps at once, the applied τ
    // (what the plant gets, logged every step) ramps at most Σ rate_i = 4 × 4 N/s.
    let mut sim = Simulation::new(scenario(
        WAVES,
        &[
            (
                "start: (x_m: 7.8, y_m: 5.4, yaw_deg: 3.0)",
                "start: (x_m: 7.0, y_m: 5.55, yaw_deg: 0.0)",
            ),
            (PI_ALLOC, "PseudoInverse(weights: [])"),
            ("duration_s: 300.0", "duration_s: 2.0"),
        ],
    ))
    .unwrap();
    let dt = sim.loaded.scenario.dt_s.get();
    let total_rate: f64 = sim
        .hull(0)
        .unwrap()
        .thrusters()
        .unwrap()
        .specs()
        .iter()
        .map(|s| s.thrust_rate_n_per_s)
        .sum();
    assert_eq!(total_rate, 16.0);
    let mut prev: Vec<f64> = vec![0.0; 4];
    let mut demand_jump: f64 = 0.0;
    for k in 0..50 {
        sim.step().unwrap();
        let hull = sim.hull(0).unwrap();
        let thrusters = hull.thrusters().unwrap();
        for (i, st) in thrusters.states().iter().enumerate() {
            let rate = thrusters.specs()[i].thrust_rate_n_per_s;
            assert!(
                (st.thrust_n - prev[i]).abs() <= rate * dt + 1e-12,
                "step {k}, thruster {i}: ΔF {} N > {} N",
                st.thrust_n - prev[i],
                rate * dt
            );
            prev[i] = st.thrust_n;
        }
        // The plant's τ is the thrusters' real output: |τ_xy| ≤ Σ|F_i| ≤ 16 N/s · t from rest.
        let t = (k + 1) as f64 * dt;
        let applied = hull.tau();
        assert!(
            applied.x.hypot(applied.y) <= total_rate * t + 1e-12,
            "t = {t}: {applied}"
        );
        let real: Vec3 = thrusters
            .specs()
            .iter()
            .zip(thrusters.states())
            .map(|(sp, st)| sp.tau(st.thrust_n, st.angle_rad))
            .sum();
        assert!((real - applied).norm() < 1e-12);
        let demanded = sim
            .stack(0)
            .unwrap()
            .allocator()
            .unwrap()
            .last()
            .achieved_tau;
        demand_jump = demand_jump.max(demanded.x.hypot(demanded.y));
    }
    // The limit really binds: the allocator asked for more than the thrusters gave at first.
    let first = sim.finish_now().log.rows[0].tau;
    println!(
        "step demand: allocated |F| up to {demand_jump:.2} N; applied after 1 step {:.3} N",
        first.x.hypot(first.y)
    );
    assert!(demand_jump > 10.0 * total_rate * dt);
}
