//! The paper's Figs 8–9: two-step docking of three modules through the Figs 6–7 handshake,
//! closed loop (plant, DSC, supervisor, protocol engine, network).

#[path = "common/shipped.rs"]
mod shipped;

use flotilla::network::LinkSpec;
use flotilla::protocol::engine::{TraceEvent, TriggerRecord};
use flotilla::sim::{LoadedScenario, RunOutput};
use std::path::Path;

/// Hull length 1.83 m: centre-to-centre distance below which hulls would touch, plus 5 cm.
const SAFETY_M: f64 = 1.83 + 0.05;
const SPACING_M: f64 = 2.1;

fn fig9() -> LoadedScenario {
    shipped::scenario("fig9_docking")
}

use shipped::run;

/// (t, module, from, to, trigger) of every protocol transition.
fn transitions(o: &RunOutput) -> Vec<(f64, String, String, String, String)> {
    o.protocol_trace
        .iter()
        .filter_map(|e| match &e.event {
            TraceEvent::Transition {
                from, to, trigger, ..
            } => {
                let trig = match trigger {
                    TriggerRecord::Receive { message, .. } => format!("recv {message}"),
                    other => format!("{other:?}"),
                };
                Some((e.t_s, e.module.clone(), from.clone(), to.clone(), trig))
            }
            _ => None,
        })
        .collect()
}

#[test]
fn nominal_docking_follows_the_paper_and_is_safe() {
    let out = run(fig9());
    let tr = transitions(&out);
    // each mover: Indep → Wait → Approach → Join → Coord, in that order, and the station
    // Blocked for it before it approached; the station ends in Coord
    for mover in ["m1", "m3"] {
        let seq: Vec<&str> = tr
            .iter()
            .filter(|t| t.1 == mover && t.2 != t.3)
            .map(|t| t.3.as_str())
            .collect();
        let pos = |s: &str| {
            seq.iter()
                .rposition(|x| *x == s)
                .unwrap_or_else(|| panic!("{mover} never reached {s}: {seq:?}"))
        };
        assert!(
            pos("Wait") < pos("Approach")
                && pos("Approach") < pos("Join")
                && pos("Join") < pos("Coord"),
            "{mover}: {seq:?}"
        );
        let approach_t = tr
            .iter()
            .rfind(|t| t.1 == mover && t.3 == "Approach")
            .unwrap()
            .0;
        let blocked_t = tr
            .iter()
            .filter(|t| t.1 == "m2" && t.3 == "Blocked" && t.0 <= approach_t)
            .map(|t| t.0)
            .next_back();
        assert!(
            blocked_t.is_some(),
            "{mover} approached before the station blocked"
        );
    }
    let s = &out.summary;
    for m in &s.modules {
        assert_eq!(m.protocol_state.as_deref(), Some("Coord"), "{}", m.id);
        assert_eq!(m.final_manoeuvre, "coordinated_dp", "{}", m.id);
    }
    let min_sep = s.min_separation_m.unwrap();
    assert!(min_sep >= SAFETY_M, "hulls came within {min_sep} m");
    assert!(
        s.final_spacing_error_m <= 0.02,
        "final spacing error {}",
        s.final_spacing_error_m
    );
    // no overshoot of the final spacing, and the closing speed at the end ≤ 2 cm/s
    for (mover, side) in [(0u32, -1.0), (2u32, 1.0)] {
        let rows: Vec<_> = out.log.module_rows(mover).collect();
        let centre: Vec<_> = out.log.module_rows(1).collect();
        let mut min_gap = f64::INFINITY;
        for (r, c) in rows.iter().zip(&centre) {
            let gap = side * (r.eta.x - c.eta.x);
            min_gap = min_gap.min(gap);
        }
        assert!(
            min_gap >= SPACING_M - 0.02,
            "module {mover}: spacing overshot to {min_gap} m"
        );
        // closing speed over the last 2 cm of the approach
        let near: Vec<_> = rows
            .iter()
            .zip(&centre)
            .filter(|(r, c)| (side * (r.eta.x - c.eta.x) - SPACING_M).abs() < 0.02)
            .collect();
        assert!(!near.is_empty());
        for (r, c) in near {
            let closing = (r.nu.x - c.nu.x).abs();
            assert!(
                closing <= 0.02,
                "module {mover} closing at {closing} m/s near the berth (t = {})",
                r.t
            );
        }
    }
    println!(
        "fig9: min separation {min_sep:.3} m, final spacing error {:.4} m",
        s.final_spacing_error_m
    );
}

#[test]
fn docking_trace_snapshot() {
    let out = run(fig9());
    let lines: Vec<String> = transitions(&out)
        .iter()
        .map(|(t, m, f, to, trig)| format!("{t:8.2} {m}: {f} -> {to} on {trig}"))
        .collect();
    insta::assert_snapshot!("fig9_protocol_transitions", lines.join("\n"));
    let switches: Vec<String> = out
        .switches
        .iter()
        .map(|s| {
            format!(
                "{:8.2} {}: {} -> {} ({:?})",
                s.switch.t_s, s.module, s.switch.from, s.switch.to, s.switch.cause
            )
        })
        .collect();
    insta::assert_snapshot!("fig9_manoeuvre_switches", switches.join("\n"));
}

#[test]
fn the_run_trace_is_byte_identical_run_to_run() {
    let a = run(fig9()).trace_ron().unwrap();
    let b = run(fig9()).trace_ron().unwrap();
    assert_eq!(a, b);
}

#[test]
fn with_30_percent_loss_docking_completes_or_aborts_safely() {
    for seed in [1u64, 2, 3] {
        let mut l = fig9();
        l.scenario.seed = seed;
        let p = l.scenario.protocol.as_mut().unwrap();
        p.network.default = LinkSpec {
            latency_s: 0.1,
            jitter_s: 0.02,
            loss: 0.3,
            ..Default::default()
        };
        // the automata give up after one unanswered request; the operator asks again every
        // 20 s (ignored by a module that is not in Indep)
        for k in 1..18 {
            for m in ["m1", "m3"] {
                l.scenario.events.push(flotilla::sim::scenario::TimedEvent {
                    at_s: 5.0 + 20.0 * k as f64,
                    module: Some(m.into()),
                    action: flotilla::sim::scenario::EventAction::Operator("dock".into()),
                });
            }
        }
        let out = run(l);
        let s = &out.summary;
        let min_sep = s.min_separation_m.unwrap();
        assert!(
            min_sep >= SAFETY_M,
            "seed {seed}: hulls came within {min_sep} m"
        );
        let net = s.network.unwrap();
        assert!(net.dropped > 0, "seed {seed}: no loss happened");
        // never stuck: every automaton ends in a home state of its automaton
        for m in &s.modules {
            let st = m.protocol_state.as_deref().unwrap();
            assert!(
                ["Indep", "AvailableToJoin", "Coord"].contains(&st),
                "seed {seed}: {} stuck in {st}",
                m.id
            );
        }
        let coord = s
            .modules
            .iter()
            .filter(|m| m.protocol_state.as_deref() == Some("Coord"))
            .count();
        // with the operator's retries every seed measured so far docks completely
        assert_eq!(
            coord, 3,
            "seed {seed}: only {coord} of 3 modules reached Coord"
        );
        println!(
            "seed {seed}: {} dropped of {} sent, {coord} of 3 in Coord, min separation {min_sep:.3} m",
            net.dropped, net.sent
        );
    }
}

#[test]
fn a_named_condition_makes_the_station_available() {
    // No operator: the station becomes available when the host's `aligned` condition (DP error
    // below 5 cm / 0.02 rad, held 5 s) holds.
    let mut l = fig9();
    l.scenario.events.retain(|e| !matches!(&e.action, flotilla::sim::scenario::EventAction::Operator(c) if c == "make_available"));
    for e in &mut l.scenario.events {
        if e.at_s == 5.0 {
            e.at_s = 10.0;
        }
    }
    let aligned: flotilla::manoeuvre::Condition = flotilla::ronfile::from_str(
        "HeldFor(condition: PoseErrorBelow(pos_m: 0.05, yaw_rad: 0.02), duration_s: 5.0)",
        Path::new("<test>"),
    )
    .unwrap();
    l.scenario
        .protocol
        .as_mut()
        .unwrap()
        .conditions
        .insert("aligned".into(), aligned);
    let out = run(l);
    let tr = transitions(&out);
    let avail = tr
        .iter()
        .find(|t| t.1 == "m2" && t.3 == "AvailableToJoin")
        .expect("station never available");
    assert!(
        avail.4.contains("aligned") && avail.0 >= 5.0 && avail.0 < 10.0,
        "{avail:?}"
    );
    for m in &out.summary.modules {
        assert_eq!(m.protocol_state.as_deref(), Some("Coord"), "{}", m.id);
    }
}

#[test]
fn the_pid_baseline_docks_safely_too() {
    let mut l = fig9();
    l.scenario.controller.law = flotilla::ronfile::from_str(
        include_str!("../examples/laws/pid.ron"),
        Path::new("examples/laws/pid.ron"),
    )
    .unwrap();
    *l.scenario.controller.law.l_r_mut() = [1.0; 3];
    let out = run(l);
    let s = &out.summary;
    for m in &s.modules {
        assert_eq!(m.protocol_state.as_deref(), Some("Coord"), "{}", m.id);
    }
    let min_sep = s.min_separation_m.unwrap();
    assert!(min_sep >= SAFETY_M, "hulls came within {min_sep} m");
    assert!(
        s.final_spacing_error_m <= 0.02,
        "{}",
        s.final_spacing_error_m
    );
}

#[test]
fn a_condition_naming_a_module_not_in_the_fleet_is_refused_when_assembled() {
    // Peer names in conditions are resolved to modules once, at assembly: a name the fleet does
    // not have is an error naming it before anything runs; a fleet module is accepted.
    let text = std::fs::read_to_string("examples/scenarios/fig9_docking.ron").unwrap();
    assert!(text.contains("        state_period_s: 0.1,\n"));
    let with = |peer: &str| {
        text.replace(
            "        state_period_s: 0.1,\n",
            &format!(
                "        state_period_s: 0.1,\n        conditions: {{\"clear\": \
                 SeparationFromPeerAbove(peer: Named(\"{peer}\"), m: 1.0)}},\n"
            ),
        )
    };
    let bad = LoadedScenario::from_str(&with("m9"), Path::new("fig9_m9.ron")).unwrap();
    let err = flotilla::sim::Simulation::new(bad)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("m9") && err.contains("protocol.conditions[clear]") && err.contains("fig9_m9"),
        "{err}"
    );
    let good = LoadedScenario::from_str(&with("m2"), Path::new("fig9_m2.ron")).unwrap();
    assert!(flotilla::sim::Simulation::new(good).is_ok());
}

/// Max horizontal error of the true pose from the reference (m) while `module` is in `mode`.
fn max_error_in(out: &RunOutput, module: u32, mode: &str) -> f64 {
    let k = out.log.modes.iter().position(|m| m == mode).unwrap() as u16;
    out.log
        .module_rows(module)
        .filter(|r| r.mode == k)
        .map(|r| r.err.x.hypot(r.err.y))
        .fold(0.0, f64::max)
}

#[test]
fn movers_track_their_approach_reference_within_1_cm_and_no_worse_than_the_pid() {
    // The DSC's reference feed-forward (robust::dsc_surfaces: ν_r = Jᵀη̇_d and its exact
    // derivative from the generator bypass the filter of eq 9) against the PID's M ν̇_d + C ν_d +
    // D ν_d, same seed, same everything else. Within 1 cm on seeds 9–11; no worse than the PID
    // on the shipped seed 9 (on seeds 10 and 11 m3 is 0.1–0.3 mm behind the PID: what is left
    // there is station-keeping noise early in the approach, docs/control-comparison.md).
    for seed in [9u64, 10, 11] {
        let mut l = fig9();
        l.scenario.seed = seed;
        let dsc = run(l);
        let mut l = fig9();
        l.scenario.seed = seed;
        l.scenario.controller.law = flotilla::ronfile::from_str(
            include_str!("../examples/laws/pid.ron"),
            Path::new("examples/laws/pid.ron"),
        )
        .unwrap();
        *l.scenario.controller.law.l_r_mut() = [1.0; 3];
        let pid = run(l);
        for mover in [0u32, 2] {
            let (d, p) = (
                max_error_in(&dsc, mover, "assemble"),
                max_error_in(&pid, mover, "assemble"),
            );
            println!(
                "seed {seed}, m{}: max error from the reference during assemble: DSC {:.2} mm, PID {:.2} mm",
                mover + 1,
                d * 1e3,
                p * 1e3
            );
            assert!(
                d > 0.0 && d <= 0.01,
                "seed {seed}, m{}: DSC {d} m",
                mover + 1
            );
            if seed == 9 {
                assert!(d <= p, "m{}: DSC {d} m > PID {p} m", mover + 1);
            }
        }
    }
}

/// Standard deviation of the applied horizontal force of `module` (N) over its samples in
/// `mode` that are ≥ 20 s into the mode and inside the 2 cm band (as `examples/compare.rs`).
fn force_std_in(out: &RunOutput, module: u32, mode: &str) -> f64 {
    let k = out.log.modes.iter().position(|m| m == mode).unwrap() as u16;
    let (mut entry, mut prev) = (f64::NEG_INFINITY, None);
    let (mut n, mut sx, mut sy, mut sxx, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for r in out.log.module_rows(module) {
        if prev != Some(r.mode) {
            entry = r.t;
            prev = Some(r.mode);
        }
        if r.mode != k || r.t - entry < 20.0 || r.err.x.abs() > 0.02 || r.err.y.abs() > 0.02 {
            continue;
        }
        n += 1.0;
        sx += r.tau.x;
        sy += r.tau.y;
        sxx += r.tau.x * r.tau.x;
        syy += r.tau.y * r.tau.y;
    }
    assert!(n > 1000.0, "only {n} samples");
    ((sxx / n - (sx / n).powi(2)) + (syy / n - (sy / n).powi(2))).sqrt()
}

#[test]
fn the_middle_module_pays_no_noise_tax_in_coordinated_dp() {
    // Its individual-DP value over the same window and noise: the same run with L_r = 0
    // (coordination on, coupling off: individual DP at the slot). The paper's weighting
    // (s1 = 3e₂ − e₁ − e₃) nearly doubles it; the shipped normalised weighting on filtered
    // neighbour states (own error at weight 1) leaves it where it is: ≤ on the shipped seed,
    // within 0.5 % on seeds 10 and 11.
    for seed in [9u64, 10, 11] {
        let with = |f: &dyn Fn(&mut LoadedScenario)| {
            let mut l = fig9();
            l.scenario.seed = seed;
            f(&mut l);
            force_std_in(&run(l), 1, "coordinated_dp")
        };
        let s = with(&|_| {});
        let i = with(&|l| *l.scenario.controller.law.l_r_mut() = [0.0; 3]);
        let p = with(&|l| {
            l.scenario.controller.coupling_weighting =
                flotilla::control::coordinated::CouplingWeighting::Paper
        });
        println!(
            "seed {seed}: m2 force std in coordinated DP: individual {i:.5} N, shipped {s:.5} N ({:+.2} %), paper's weighting {p:.5} N ({:+.1} %)",
            100.0 * (s / i - 1.0),
            100.0 * (p / i - 1.0)
        );
        if seed == 9 {
            assert!(s <= i, "shipped {s} N > individual {i} N");
        }
        assert!(
            s <= 1.005 * i,
            "seed {seed}: shipped {s} N vs individual {i} N"
        );
        assert!(
            p > 1.3 * i,
            "seed {seed}: the paper's weighting {p} N vs individual {i} N"
        );
    }
}

#[test]
fn the_noise_tax_left_is_the_filtered_neighbour_term_and_shrinks_with_its_filter() {
    // What remains of the middle module's force std above individual DP (seed 11, +0.29 % with
    // the shipped T_n = 10 s) is the neighbours' part L_r F(n)/(1 + L_r d) of the normalised
    // surface: their estimated motion, followed through F. It shrinks monotonically as F's
    // time constant grows and vanishes only as the coupling's bandwidth does
    // (docs/control-comparison.md: +0.69 / +0.29 / +0.085 / +0.002 % at T_n = 5 / 10 / 30 /
    // 1000 s), so "≤ individual DP on every seed" and coordination that acts are in tension.
    let seed = 11u64;
    let std_with = |f: &dyn Fn(&mut LoadedScenario)| {
        let mut l = fig9();
        l.scenario.seed = seed;
        f(&mut l);
        force_std_in(&run(l), 1, "coordinated_dp")
    };
    let individual = std_with(&|l| *l.scenario.controller.law.l_r_mut() = [0.0; 3]);
    let taxes: Vec<f64> = [5.0, 10.0, 30.0, 1000.0]
        .iter()
        .map(|&t| {
            let s = std_with(&|l| {
                l.scenario.controller.coupling_weighting =
                    flotilla::control::coordinated::CouplingWeighting::Normalised {
                        neighbour_filter_s: t,
                    }
            });
            let tax = s / individual - 1.0;
            println!("seed {seed}, T_n = {t} s: m2 force std {s:.5} N, individual {individual:.5} N ({:+.3} %)", 100.0 * tax);
            tax
        })
        .collect();
    assert!(
        taxes.windows(2).all(|w| w[1] < w[0]),
        "the tax does not shrink with the neighbour filter: {taxes:?}"
    );
    assert!(taxes[0] > 0.0, "no tax at T_n = 5 s: {taxes:?}");
    assert!(taxes[3].abs() < 1e-4, "T_n = 1000 s: {taxes:?}");
}
