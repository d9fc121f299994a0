//! The stretch goal of the model-checking issue: a counterexample replayed in the closed-loop
//! docking scenario shows the physical consequence of the protocol bug. The broken variant
//! "the stationary platform does not block" lets two movers approach one berth: their hulls
//! meet. With the shipped automata and the same operator commands the second mover is refused
//! and stays clear.

use std::path::{Path, PathBuf};

use flotilla::protocol::engine::TraceEvent;
use flotilla::sim::counterexample::{
    CounterexampleError, module_map, run_closest_approach, schedule_operator_steps,
};
use flotilla::sim::scenario::AutomataSource;
use flotilla::sim::{LoadedScenario, Simulation};
use flotilla::verify::{CheckOptions, prepare, run_check};

const BROKEN: &str = "tests/automata/no_block_stationary.ron";
const MOVING: &str = "automata/docking/moving.ron";
const PROPS: &str = "automata/docking/properties.ron";
const SCENARIO: &str = "examples/scenarios/shared_berth.ron";

fn opts() -> CheckOptions {
    CheckOptions {
        paths: [BROKEN, MOVING, PROPS].iter().map(PathBuf::from).collect(),
        movers: 2,
        recoverability: false,
        ..CheckOptions::default()
    }
}

/// Each module's protocol state at the end.
type FinalStates = Vec<(String, Option<String>)>;

/// (closest approach of the two movers (m), modules that reached Approach, final states).
fn replay_in_the_loop(broken: bool) -> (f64, Vec<String>, FinalStates) {
    let report = run_check(&opts(), &mut |_| {}).unwrap();
    let p = report
        .properties
        .iter()
        .find(|p| p.name == "exclusive_docking")
        .unwrap();
    assert!(!p.holds);
    let cex = p.counterexample.as_ref().unwrap();
    let checked = prepare(&opts()).unwrap().model.sys;
    let mut loaded = LoadedScenario::load(Path::new(SCENARIO)).unwrap();
    let map = module_map(&checked, &loaded.scenario).unwrap();
    assert_eq!(map["stationary"], "m2");
    assert_eq!(
        (map["moving1"].as_str(), map["moving2"].as_str()),
        ("m1", "m3")
    );
    let n = schedule_operator_steps(&mut loaded.scenario, &cex.replay, &map, 2.0, 2.0).unwrap();
    assert_eq!(n, 3, "make_available, dock, dock");
    if broken {
        let root = std::env::current_dir().unwrap();
        loaded.scenario.protocol.as_mut().unwrap().automata = AutomataSource::Files(vec![
            root.join(BROKEN).display().to_string(),
            root.join(MOVING).display().to_string(),
        ]);
    }
    let r = run_closest_approach(Simulation::new(loaded).unwrap(), "m1", "m3").unwrap();
    let approached = r
        .output
        .protocol_trace
        .iter()
        .filter(|e| matches!(&e.event, TraceEvent::Transition { to, .. } if to == "Approach"))
        .map(|e| e.module.clone())
        .collect();
    (r.distance_m, approached, r.final_states)
}

#[test]
fn the_missing_block_drives_two_hulls_onto_one_berth() {
    let (d, approached, _) = replay_in_the_loop(true);
    assert_eq!(approached, ["m1", "m3"]);
    // The modules are 1.83 m long and 0.42 m wide: centres this close mean the hulls
    // overlap whatever their headings.
    assert!(d < 0.25, "closest approach {d:.3} m");
}

#[test]
fn the_shipped_automata_keep_the_second_mover_clear() {
    let (d, approached, states) = replay_in_the_loop(false);
    assert_eq!(approached, ["m1"]);
    assert!(d > 3.0, "closest approach {d:.3} m");
    let state = |m: &str| {
        states
            .iter()
            .find(|(n, _)| n == m)
            .and_then(|(_, s)| s.clone())
    };
    assert_eq!(state("m1").as_deref(), Some("Coord"));
    assert_eq!(state("m3").as_deref(), Some("Indep"));
}

#[test]
fn scheduling_errors_are_named() {
    let checked = prepare(&CheckOptions {
        movers: 3,
        ..opts()
    })
    .unwrap()
    .model
    .sys;
    let loaded = LoadedScenario::load(Path::new(SCENARIO)).unwrap();
    let e = module_map(&checked, &loaded.scenario).unwrap_err();
    assert!(matches!(
        e,
        CounterexampleError::Mismatch {
            checker: 3,
            in_scenario: 2,
            ..
        }
    ));
    assert!(e.to_string().contains("docking_moving"), "{e}");
    let fig4 = LoadedScenario::load(Path::new("examples/scenarios/fig4_single_dp.ron")).unwrap();
    assert!(matches!(
        module_map(&checked, &fig4.scenario),
        Err(CounterexampleError::NoProtocol(_))
    ));
    let mut s = loaded.scenario.clone();
    let e = schedule_operator_steps(&mut s, &Default::default(), &Default::default(), 0.0, 0.0)
        .unwrap_err();
    assert!(matches!(e, CounterexampleError::BadTiming { .. }));
}
