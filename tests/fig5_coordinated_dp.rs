//! The paper's Fig. 5 (coordinated DP of three modules) and string stability of long chains.

use flotilla::sim::{LoadedScenario, RunOutput, Simulation};
use std::path::Path;

fn load(name: &str) -> LoadedScenario {
    LoadedScenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/scenarios")
            .join(name),
    )
    .unwrap()
}

fn run(l: LoadedScenario) -> RunOutput {
    Simulation::new(l).unwrap().run(|_| {}).unwrap()
}

fn set_l_r(l: &mut LoadedScenario, v: f64) {
    *l.scenario.controller.law.l_r_mut() = [v; 3];
}

#[test]
fn after_the_switch_errors_converge_exponentially_into_2_cm_and_1_degree() {
    let out = run(load("fig5_coordinated_dp.ron"));
    let t_switch = 42.0;
    for m in &out.summary.modules {
        let settle = m
            .settle_time_s
            .unwrap_or_else(|| panic!("{} never settled", m.id));
        assert!(
            settle > t_switch && settle < t_switch + 40.0,
            "{}: settled at {settle}",
            m.id
        );
    }
    // Fleet distance to the formation slots √(Σ_i |η_i − slot_i|²). The reference blends from
    // the held start pose to the slot over the spec's 5 s; from the end of the blend the
    // distance stays under an exponential envelope 1.2 e(t1) exp(−(t − t1)/4 s) + 2 cm.
    let slots =
        flotilla::formation::Formation::build(&load("fig5_coordinated_dp.ron").scenario.fleet)
            .unwrap()
            .slots;
    let n = out.summary.modules.len() as u32;
    let norm_at = |t: f64| {
        (0..n)
            .map(|i| {
                let r = out.log.module_rows(i).find(|r| r.t >= t - 1e-9).unwrap();
                let s = slots[i as usize];
                (r.eta.x - s.x).powi(2) + (r.eta.y - s.y).powi(2)
            })
            .sum::<f64>()
            .sqrt()
    };
    let e0 = norm_at(t_switch);
    assert!(
        e0 > 0.1,
        "the switch must start from a visible offset, got {e0}"
    );
    let t1 = t_switch + 5.0;
    let e1 = norm_at(t1);
    assert!(e1 < e0, "no progress during the blend: {e1} vs {e0}");
    for k in 1..=70 {
        let dt = k as f64 * 0.5;
        let e = norm_at(t1 + dt);
        let bound = 1.2 * e1 * (-dt / 4.0).exp() + 0.02;
        assert!(
            e <= bound,
            "at +{dt} s after the blend: {e} above the envelope {bound}"
        );
    }
    assert!(
        norm_at(t1 + 20.0) < 0.01,
        "not within 1 cm 20 s after the blend"
    );
}

#[test]
fn coupling_halves_the_relative_error_after_a_disturbance() {
    let coupled = run(load("fig5_coordinated_dp.ron"));
    let mut l = load("fig5_coordinated_dp.ron");
    set_l_r(&mut l, 0.0);
    let decoupled = run(l);
    let (a, b) = (
        coupled.summary.peak_relative_pos_error_m,
        decoupled.summary.peak_relative_pos_error_m,
    );
    println!(
        "peak relative error after the disturbance: L_r = 1: {a:.4} m, L_r = 0: {b:.4} m ({:.0} % lower)",
        100.0 * (1.0 - a / b)
    );
    assert!(a <= 0.5 * b, "coupled {a} vs decoupled {b}");
}

#[test]
fn zero_coupling_reproduces_the_decoupled_law_bit_for_bit() {
    // L_r = 0 with coordination on must equal individual DP to the same set points.
    let mut coord = load("fig5_coordinated_dp.ron");
    set_l_r(&mut coord, 0.0);
    coord.scenario.blend_s = Some(3.0); // same blend for both switches
    // the individual run: at the switch time, each module gets DP at its slot instead
    let slots = flotilla::formation::Formation::build(&coord.scenario.fleet)
        .unwrap()
        .slots;
    let mut indiv = coord.clone();
    indiv
        .scenario
        .events
        .retain(|e| !matches!(e.action, flotilla::sim::scenario::EventAction::Command(_)));
    for (i, slot) in slots.iter().enumerate() {
        indiv
            .scenario
            .events
            .push(flotilla::sim::scenario::TimedEvent {
                at_s: 42.0,
                module: Some(format!("m{}", i + 1)),
                action: flotilla::sim::scenario::EventAction::Command(
                    flotilla::types::ManoeuvreCommand {
                        manoeuvre: "dp".into(),
                        target: None,
                        offset: Some([slot.x, slot.y, slot.z]),
                    },
                ),
            });
    }
    let a = run(coord);
    let b = run(indiv);
    assert_eq!(a.log.rows.len(), b.log.rows.len());
    for (x, y) in a.log.rows.iter().zip(&b.log.rows) {
        assert_eq!((x.eta, x.nu, x.tau), (y.eta, y.nu, y.tau), "t = {}", x.t);
    }
}

#[test]
fn a_chain_of_20_is_string_stable() {
    let out = run(load("string_stability_20.ron"));
    let edges = &out.summary.edges;
    assert_eq!(edges.len(), 19);
    let mut ratios = Vec::new();
    for w in edges.windows(2) {
        ratios.push(w[1].peak_rel_pos_error_m / w[0].peak_rel_pos_error_m);
    }
    println!(
        "peak spacing error per link (m): {:?}",
        edges
            .iter()
            .map(|e| (e.peak_rel_pos_error_m * 1e4).round() / 1e4)
            .collect::<Vec<_>>()
    );
    println!(
        "amplification per link: {:?}",
        ratios
            .iter()
            .map(|r| (r * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>()
    );
    for (k, r) in ratios.iter().enumerate() {
        assert!(*r <= 1.0, "link {} → {}: amplification {r}", k + 1, k + 2);
    }
}

#[test]
fn the_pid_baseline_coordinates_too() {
    // The same coordinated surface (eqs 17-19) inside the PID's error: coupling still at least
    // halves the relative error after the disturbance.
    let pid: flotilla::control::DscLaw = flotilla::ronfile::from_str(
        include_str!("../examples/laws/pid.ron"),
        Path::new("examples/laws/pid.ron"),
    )
    .unwrap();
    let mut l = load("fig5_coordinated_dp.ron");
    l.scenario.controller.law = pid;
    set_l_r(&mut l, 1.0);
    let mut d = l.clone();
    set_l_r(&mut d, 0.0);
    let (coupled, decoupled) = (run(l), run(d));
    for m in &coupled.summary.modules {
        assert!(m.settle_time_s.is_some(), "{} never settled", m.id);
    }
    let (a, b) = (
        coupled.summary.peak_relative_pos_error_m,
        decoupled.summary.peak_relative_pos_error_m,
    );
    println!(
        "PID: peak relative error L_r = 1: {a:.4} m, L_r = 0: {b:.4} m ({:.0} % lower)",
        100.0 * (1.0 - a / b)
    );
    assert!(a <= 0.5 * b, "coupled {a} vs decoupled {b}");
}
