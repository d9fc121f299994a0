//! A module that stops (power loss) in the middle of the docking: the others stay safe and the
//! docking station's berth is released through the automata's `Lost` transitions
//! (`examples/scenarios/power_loss_docking.ron`; issues 11 and 12).

#[path = "common/shipped.rs"]
mod shipped;

use flotilla::protocol::engine::{TraceEvent, TriggerRecord};
use flotilla::sim::scenario::{EventAction, TimedEvent};
use flotilla::sim::{LoadedScenario, RunOutput};
use std::path::Path;

/// Hull length 1.83 m: centre-to-centre distance below which hulls would touch, plus 5 cm.
const SAFETY_M: f64 = 1.83 + 0.05;

fn scenario() -> LoadedScenario {
    shipped::scenario("power_loss_docking")
}

use shipped::run;

/// (t, module, from, to, trigger) of every protocol transition from `after_s` on.
fn transitions(o: &RunOutput, after_s: f64) -> Vec<(f64, String, String, String, TriggerRecord)> {
    o.protocol_trace
        .iter()
        .filter(|e| e.t_s >= after_s)
        .filter_map(|e| match &e.event {
            TraceEvent::Transition {
                from, to, trigger, ..
            } => Some((
                e.t_s,
                e.module.clone(),
                from.clone(),
                to.clone(),
                trigger.clone(),
            )),
            _ => None,
        })
        .collect()
}

fn lost(from: &str) -> TriggerRecord {
    TriggerRecord::Lost {
        from: from.to_string(),
    }
}

#[test]
fn a_mover_that_loses_power_mid_approach_releases_the_berth() {
    let out = run(scenario());
    let tr = transitions(&out, 250.0);
    // m3 was approaching (granted at ~200 s) when it stopped at 250 s
    let granted = transitions(&out, 200.0)
        .into_iter()
        .any(|t| t.1 == "m3" && t.3 == "Approach");
    assert!(granted, "m3 never approached: {tr:?}");
    // nothing more from m3; m2 releases it when told (250 s + lost_after_s = 253 s), back to
    // Coord because m1 is docked
    assert!(tr.iter().all(|t| t.1 != "m3"), "{tr:?}");
    let release: Vec<_> = tr.iter().filter(|t| t.4 == lost("m3")).collect();
    assert_eq!(release.len(), 1, "{tr:?}");
    let r = release[0];
    assert_eq!(
        (r.1.as_str(), r.2.as_str(), r.3.as_str()),
        ("m2", "Blocked", "Coord")
    );
    assert!((r.0 - 253.0).abs() < 1e-6, "released at {} s", r.0);
    // m1 and m2 end in coordinated DP (m3 left out of the formation), no collision
    let last: std::collections::HashMap<_, _> = out
        .switches
        .iter()
        .map(|s| (s.module.clone(), s.switch.to.clone()))
        .collect();
    assert_eq!(last.get("m1").map(String::as_str), Some("coordinated_dp"));
    assert_eq!(last.get("m2").map(String::as_str), Some("coordinated_dp"));
    let sep = out.summary.min_separation_m.unwrap();
    assert!(sep > SAFETY_M, "closest approach {sep} m");
    // the stopped hull gets no thrust and drifts (it is still logged)
    let m3 = out.log.modules.iter().position(|m| m == "m3").unwrap() as u32;
    let after: Vec<_> = out
        .log
        .rows
        .iter()
        .filter(|r| r.module == m3 && r.t > 250.5)
        .collect();
    assert!(!after.is_empty());
    assert!(after.iter().all(|r| r.tau == flotilla::math::Vec3::zeros()));
    let moved = (after.last().unwrap().eta - after[0].eta).xy().norm();
    assert!(moved > 1.0, "m3 drifted only {moved} m");
}

#[test]
fn a_station_that_loses_power_sends_the_approaching_mover_home() {
    let mut l = scenario();
    for e in &mut l.scenario.events {
        if e.action == EventAction::PowerLoss {
            e.module = Some("m2".into());
        }
    }
    let out = run(l);
    let tr = transitions(&out, 250.0);
    // m3 (approaching) gives up at once when told, m1 (docked) keeps its protocol state
    let home: Vec<_> = tr.iter().filter(|t| t.4 == lost("m2")).collect();
    assert_eq!(home.len(), 1, "{tr:?}");
    assert_eq!(
        (home[0].1.as_str(), home[0].2.as_str(), home[0].3.as_str()),
        ("m3", "Approach", "Indep")
    );
    assert!(tr.iter().all(|t| t.1 != "m2"), "{tr:?}");
    let sep = out.summary.min_separation_m.unwrap();
    assert!(sep > SAFETY_M, "closest approach {sep} m");
    // m1 was coupled to m2: the comms-freshness invariant drops it to DP
    let m1_leaves = out.switches.iter().any(|s| {
        s.module == "m1"
            && s.switch.from == "coordinated_dp"
            && s.switch.to == "dp"
            && s.switch.t_s > 250.0
            && s.switch.t_s < 253.0
    });
    assert!(m1_leaves, "{:?}", out.switches);
}

#[test]
fn lost_is_reported_once_and_only_to_powered_modules() {
    // two modules stop at the same time: each survivor is told about both, nobody twice
    let mut l = scenario();
    l.scenario.events.push(TimedEvent {
        at_s: 250.0,
        module: Some("m1".into()),
        action: EventAction::PowerLoss,
    });
    let out = run(l);
    let lost_events: Vec<_> = out
        .protocol_trace
        .iter()
        .filter_map(|e| match &e.event {
            TraceEvent::Transition { trigger, .. } | TraceEvent::Ignored { trigger, .. } => {
                match trigger {
                    TriggerRecord::Lost { from } => Some((e.module.clone(), from.clone())),
                    _ => None,
                }
            }
            _ => None,
        })
        .collect();
    let mut sorted = lost_events.clone();
    sorted.sort();
    assert_eq!(
        sorted,
        vec![
            ("m2".to_string(), "m1".to_string()),
            ("m2".to_string(), "m3".to_string())
        ],
        "{lost_events:?}"
    );
}

/// The separation protocol (`examples/scenarios/dock_then_separate.ron`: m3 asks to leave at
/// 360 s) with the platform m2 losing power while m3 asks or backs off: m3 gives up the
/// handshake (`Lost(m2)`) and ends independent, holding its own position, instead of
/// retrying `LeaveRequest` or `Left` for ever. Not asserted: the separation from the dead
/// hull. It drifts, and nothing in the framework avoids it: lost at 360.05 s (m3 still at its
/// berth, now in DP), it reaches 1.27 m of m3 at 453 s; lost at 370 s (m3 backing off),
/// 1.85 m at 480 s. The lost platform's state leaves the peer views, so `separate` from it is
/// refused and its invariant drops a running one to DP (docs/reliability.md, known limits).
#[test]
fn a_leaver_whose_platform_loses_power_ends_independent() {
    for (loss_s, from, via) in [(360.05, "Asking", "Indep"), (370.0, "Backing", "Indep")] {
        let mut l = LoadedScenario::load(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("examples/scenarios/dock_then_separate.ron"),
        )
        .unwrap();
        l.scenario.events.push(TimedEvent {
            at_s: loss_s,
            module: Some("m2".into()),
            action: EventAction::PowerLoss,
        });
        l.scenario.events.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let after = l.scenario.protocol.as_ref().unwrap().lost_after_s.get();
        let out = run(l);
        let tr = transitions(&out, loss_s);
        let gave_up: Vec<_> = tr
            .iter()
            .filter(|t| t.1 == "m3" && t.4 == lost("m2"))
            .collect();
        assert_eq!(gave_up.len(), 1, "loss at {loss_s} s: {tr:?}");
        let g = gave_up[0];
        assert_eq!((g.2.as_str(), g.3.as_str()), (from, via), "{tr:?}");
        assert!(
            (g.0 - (loss_s + after)).abs() < 0.02,
            "gave up at {} s",
            g.0
        );
        // the last protocol state of m3 is independent, and it ends holding its own position
        // (DP): commanded when it was still asking, the separate manoeuvre's fallback when
        // it was backing off (the lost platform's state is gone from its views)
        let last = tr.iter().rev().find(|t| t.1 == "m3").unwrap();
        assert_eq!(last.3, "Indep", "{tr:?}");
        let m3: Vec<_> = out
            .switches
            .iter()
            .filter(|s| s.module == "m3" && s.switch.t_s >= loss_s)
            .collect();
        assert_eq!(
            m3.last().map(|s| s.switch.to.as_str()),
            Some("dp"),
            "{m3:?}"
        );
        // and nobody talks to the dead platform any more: no retry after the give-up
        let retries = out
            .protocol_trace
            .iter()
            .filter(|e| e.module == "m3" && e.t_s > g.0)
            .any(|e| matches!(&e.event, TraceEvent::Transition { sent, .. } if !sent.is_empty()));
        assert!(!retries, "m3 still sends after giving up: {tr:?}");
    }
}
