//! The separation protocol (automata/separation/): model-checked under loss (and duplication at
//! capacity 2), and in closed loop after the Fig 9 docking
//! (examples/scenarios/dock_then_separate.ron), with the protocol trace snapshot-tested.

use flotilla::protocol::engine::{TraceEvent, TriggerRecord};
use flotilla::sim::{LoadedScenario, Simulation};
use flotilla::verify::{CheckOptions, run_check};
use std::path::Path;

fn root(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

#[test]
fn separation_protocol_holds_under_loss_for_one_and_two_movers() {
    // (movers, capacity, duplicating, symmetry, states, unreduced states). Three sessions
    // (Range(0, 2)), as the docking automata: with one bit, capacity 2 and duplicating links
    // break `exclusive_docking` (docs/model-checking.md, "The separation automata under
    // duplication"). At capacity 2 a duplicate fits a channel, so the last row exercises it.
    for (movers, capacity, duplicating, symmetry, states, full) in [
        (1usize, 1usize, false, false, 2553u64, None),
        (2, 1, false, true, 495_417, Some(989_697u64)),
        (1, 2, true, false, 18_198, None),
    ] {
        let r = run_check(
            &CheckOptions {
                paths: vec![root("automata/separation")],
                replicate: vec![("moving".into(), movers)],
                lossy: true,
                capacity,
                duplicating,
                symmetry,
                ..CheckOptions::default()
            },
            &mut |_| {},
        )
        .unwrap();
        let what = format!("{movers} mover(s), capacity {capacity}, duplicating {duplicating}");
        assert_eq!(r.states, states, "{what}");
        assert_eq!(r.full_states, full, "{what}");
        let names: Vec<&str> = r.properties.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "deadlock_freedom",
                "recoverability",
                "exclusive_docking",
                "backing_off_was_agreed",
                "one_leaver_at_a_time",
                "no_docking_while_leaving",
                "each_mover_can_leave",
                "commands_accepted"
            ]
        );
        for p in &r.properties {
            assert!(p.holds, "{what}: {} fails: {}", p.name, p.message);
        }
    }
}

#[test]
fn dock_then_separate_in_closed_loop() {
    let loaded = LoadedScenario::load(&root("examples/scenarios/dock_then_separate.ron")).unwrap();
    let out = Simulation::new(loaded).unwrap().run(|_| {}).unwrap();
    let s = &out.summary;
    let m = |id: &str| s.modules.iter().find(|m| m.id == id).unwrap();
    // m3 left: independent DP, its protocol back home; m1 and m2 still an assembly.
    assert_eq!(m("m3").final_manoeuvre, "dp");
    assert_eq!(m("m3").protocol_state.as_deref(), Some("Indep"));
    for id in ["m1", "m2"] {
        assert_eq!(m(id).final_manoeuvre, "coordinated_dp");
        assert_eq!(m(id).protocol_state.as_deref(), Some("Coord"));
    }
    // At least the 6 m stand-off (minus the termination tolerance) from m2 at the end; the
    // hulls (1.83 m) never touched.
    let last = |k: u32| out.log.module_rows(k).last().unwrap().eta;
    let d = (last(2) - last(1)).xy().norm();
    assert!(d > 5.5, "m3 ends {d:.2} m from m2");
    let d12 = (last(1) - last(0)).xy().norm();
    assert!((d12 - 2.1).abs() < 0.05, "m1-m2 spacing {d12:.3} m");
    assert!(s.min_separation_m.unwrap() > 1.83 + 0.05);
    // The protocol's story, by name (times to 0.1 s).
    let lines: Vec<String> = out
        .protocol_trace
        .iter()
        .filter_map(|e| match &e.event {
            TraceEvent::Transition {
                from, to, trigger, ..
            } if from != to => {
                let trig = match trigger {
                    TriggerRecord::Receive { message, .. } => format!("recv {message}"),
                    TriggerRecord::Supervisor {
                        event, manoeuvre, ..
                    } => format!("{event:?} {manoeuvre}"),
                    TriggerRecord::Operator(o) => format!("operator {o}"),
                    TriggerRecord::Timeout(t) => format!("timeout {t}"),
                    TriggerRecord::Condition(c) => format!("condition {c}"),
                    TriggerRecord::Lost { from } => format!("lost {from}"),
                };
                Some(format!(
                    "{:>6.1} {} {} -> {} on {}",
                    e.t_s, e.module, from, to, trig
                ))
            }
            _ => None,
        })
        .collect();
    insta::assert_snapshot!("dock_then_separate_transitions", lines.join("\n"));
}

#[test]
fn the_supervisors_refusal_reason_reaches_the_protocol_trace() {
    use flotilla::protocol::engine::{
        Engine, NoConditions, ReplayStep, StepInput, StepOutput, TraceEvent, TriggerRecord,
    };
    use flotilla::types::SupervisorEvent;
    let automata = flotilla::verify::load_automata(
        &[
            root("automata/docking/stationary.ron"),
            root("automata/docking/moving.ron"),
        ],
        &flotilla::protocol::loader::ManoeuvreNames::builtin(),
    )
    .unwrap();
    let sys = flotilla::verify::build_system(automata, 1).unwrap();
    let mover =
        flotilla::types::ModuleId::new(sys.modules.iter().position(|m| m == "moving1").unwrap());
    let library = flotilla::sim::library::manoeuvres(
        &flotilla::sim::scenario::ManoeuvreSource::Builtin,
        Path::new(""),
    )
    .unwrap();
    let mut e = Engine::new(sys, &library);
    let mut out = StepOutput::default();
    let recv = |message: &str, from: &str| TriggerRecord::Receive {
        message: message.into(),
        from: from.into(),
        payload: 1,
    };
    let steps = [
        (
            "stationary",
            TriggerRecord::Operator("make_available".into()),
        ),
        ("moving1", TriggerRecord::Operator("dock".into())),
        ("stationary", recv("Request", "moving1")),
        ("moving1", recv("Grant", "stationary")),
    ];
    for (k, (module, trigger)) in steps.into_iter().enumerate() {
        let s = ReplayStep {
            t_s: k as f64,
            module: module.into(),
            trigger,
        };
        e.replay_step(k, &s, &mut out).unwrap();
    }
    assert_eq!(e.state_of(mover), Some("Approach"));
    let refused = [(
        mover,
        SupervisorEvent::Refused {
            spec: library.id_of("assemble").unwrap(),
            condition: "CommsFresherThan(peer: Target, s: 1.0) failed".into(),
        },
    )];
    e.step(
        10.0,
        &StepInput {
            supervisor: &refused,
            ..StepInput::default()
        },
        &NoConditions,
        &mut out,
    );
    let last = e.trace().last().unwrap();
    let TraceEvent::Transition { to, trigger, .. } = &last.event else {
        panic!("{last:?}")
    };
    assert_eq!(to, "Abort");
    assert_eq!(
        trigger,
        &TriggerRecord::Supervisor {
            event: flotilla::protocol::format::SupervisorKind::Refused,
            manoeuvre: "assemble".into(),
            condition: Some("CommsFresherThan(peer: Target, s: 1.0) failed".into()),
        }
    );
    // In the RON trace it reads as a field of the trigger.
    let ron = flotilla::ronfile::to_string(&e.trace()).unwrap();
    assert!(
        ron.contains("condition: \"CommsFresherThan(peer: Target, s: 1.0) failed\""),
        "{ron}"
    );
}

#[test]
fn refusals_are_in_the_run_summary_with_their_reason() {
    let text = std::fs::read_to_string(root("examples/scenarios/fig4_single_dp.ron"))
        .unwrap()
        .replace("duration_s: 450.0", "duration_s: 20.0")
        .replace(
            "events: [],",
            r#"events: [(at_s: 10.0, action: Command((manoeuvre: "separate")))],"#,
        );
    let dir = std::env::temp_dir().join(format!("flotilla-refusal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("refuse.ron");
    std::fs::write(&f, text).unwrap();
    let loaded = LoadedScenario::load(&f).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let out = Simulation::new(loaded).unwrap().run(|_| {}).unwrap();
    let r = &out.summary.modules[0].refusals;
    assert_eq!(r.len(), 1, "{r:?}");
    assert_eq!(r[0].manoeuvre, "separate");
    assert!((r[0].t_s - 10.0).abs() < 1e-9);
    assert_eq!(r[0].condition, "separate: no target peer given");
}
