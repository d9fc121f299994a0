//! Smooth set-point blending in closed loop (issue: manoeuvres and the supervisor): on a DP
//! set-point jump and on a DP → Assemble switch, the blended switch's peak thrust rate and peak
//! |η̈_d| are at most 20 % of the same switch done hard.

use flotilla::sim::{LoadedScenario, RunOutput, Simulation};
use std::path::Path;

fn scenario(blend: Option<f64>) -> LoadedScenario {
    let mut l = LoadedScenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/scenarios/blend_switches.ron"),
    )
    .unwrap();
    l.scenario.blend_s = blend;
    l
}

fn run(l: LoadedScenario) -> RunOutput {
    Simulation::new(l).unwrap().run(|_| {}).unwrap()
}

/// Peak |dτ/dt| (max over surge and sway, N/s) and peak |η̈_d| (position, m/s², by second
/// difference of the emitted reference) of `module` over [t0, t1).
fn peaks(o: &RunOutput, module: u32, t0: f64, t1: f64) -> (f64, f64) {
    let rows: Vec<_> = o
        .log
        .module_rows(module)
        .filter(|r| r.t >= t0 - 0.02 && r.t < t1)
        .collect();
    let dt = rows[1].t - rows[0].t;
    let mut rate = 0.0f64;
    let mut acc = 0.0f64;
    for w in rows.windows(3) {
        let d = w[2].tau - w[1].tau;
        rate = rate.max(d.x.abs().max(d.y.abs()) / dt);
        let a = (w[2].eta_d - 2.0 * w[1].eta_d + w[0].eta_d) / (dt * dt);
        acc = acc.max(a.x.hypot(a.y));
    }
    (rate, acc)
}

#[test]
fn blended_switches_are_at_least_five_times_gentler_than_hard_ones() {
    let hard = run(scenario(Some(0.0)));
    let soft = run(scenario(None));
    for (what, module, t0) in [
        ("DP set-point jump", 0u32, 20.0),
        ("DP -> Assemble", 1u32, 3.0),
    ] {
        let (rh, ah) = peaks(&hard, module, t0, t0 + 10.0);
        let (rs, as_) = peaks(&soft, module, t0, t0 + 10.0);
        println!(
            "{what}: peak thrust rate {rs:.2} vs {rh:.2} N/s ({:.0} %), peak |η̈_d| {as_:.4} vs {ah:.2} m/s² ({:.1} %)",
            100.0 * rs / rh,
            100.0 * as_ / ah
        );
        assert!(rs <= 0.2 * rh, "{what}: thrust rate {rs} vs hard {rh}");
        assert!(as_ <= 0.2 * ah, "{what}: η̈_d {as_} vs hard {ah}");
    }
    // the summary exposes the same comparison
    assert!(
        soft.summary.modules[0].peak_thrust_rate_n_per_s
            < hard.summary.modules[0].peak_thrust_rate_n_per_s
    );
    assert!(
        soft.summary
            .modules
            .iter()
            .all(|m| m.manoeuvre_switches >= 2)
    );
}

#[test]
fn blended_set_point_jump_does_not_overshoot() {
    let soft = run(scenario(None));
    // m1's set point moves +0.4 m in x at t = 20 s: x never exceeds 10.4 m by more than 5 mm
    let max_x = soft
        .log
        .module_rows(0)
        .filter(|r| r.t >= 20.0)
        .map(|r| r.eta.x)
        .fold(f64::MIN, f64::max);
    assert!(max_x <= 10.4 + 0.005, "overshoot to {max_x}");
    let max_ref = soft
        .log
        .module_rows(0)
        .map(|r| r.eta_d.x)
        .fold(f64::MIN, f64::max);
    assert!(max_ref <= 10.4 + 1e-9, "reference overshoot to {max_ref}");
}
