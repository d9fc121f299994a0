//! The physical consequence of a protocol bug: model-check a broken docking automaton, take
//! the shortest counterexample, and replay it in the closed-loop docking scenario.
//!
//! ```text
//! cargo run --release --example counterexample_in_the_loop
//! ```
//!
//! 1. `flotilla check` on `tests/automata/no_block_stationary.ron` (the stationary platform
//!    grants a request while it is Blocked) with two movers finds `exclusive_docking` violated
//!    in 7 steps.
//! 2. The counterexample's operator commands (`make_available`, `dock`, `dock`) are scheduled
//!    in `examples/scenarios/shared_berth.ron` (two movers, one berth) on the modules that play
//!    the checker's `stationary`, `moving1` and `moving2` (`flotilla::sim::counterexample`).
//! 3. The fleet runs twice with the same commands: with the shipped automata and with the
//!    broken one. Printed: who reached Approach, the closest approach between the two movers'
//!    hull centres (the modules are 1.83 m long), and the protocol's last states.
//!
//! Run from the repository root (the paths below are relative to it).

use std::path::PathBuf;

use flotilla::protocol::engine::TraceEvent;
use flotilla::sim::counterexample::{module_map, run_closest_approach, schedule_operator_steps};
use flotilla::sim::scenario::AutomataSource;
use flotilla::sim::{LoadedScenario, Simulation};
use flotilla::verify::{CheckOptions, prepare, run_check};

const BROKEN: &str = "tests/automata/no_block_stationary.ron";
const MOVING: &str = "automata/docking/moving.ron";
const PROPS: &str = "automata/docking/properties.ron";
const SCENARIO: &str = "examples/scenarios/shared_berth.ron";

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

fn main() -> AnyResult<()> {
    // 1. Check the broken automaton.
    let opts = CheckOptions {
        paths: [BROKEN, MOVING, PROPS].iter().map(PathBuf::from).collect(),
        movers: 2,
        recoverability: false,
        ..CheckOptions::default()
    };
    let report = run_check(&opts, &mut |_| {})?;
    let failed = report
        .properties
        .iter()
        .find(|p| p.name == "exclusive_docking" && !p.holds)
        .ok_or("the broken variant unexpectedly satisfies exclusive_docking")?;
    let cex = failed
        .counterexample
        .as_ref()
        .ok_or("no counterexample for exclusive_docking")?;
    println!("checker: exclusive_docking fails for {BROKEN}:");
    for (k, s) in cex.steps.iter().enumerate() {
        println!("  {}. {}: {} -> {}", k + 1, s.module, s.from, s.to);
    }

    // 2. Schedule its operator commands in the closed-loop scenario.
    let checked = prepare(&opts)?.model.sys;
    for (label, broken) in [("shipped automata", false), ("broken automaton", true)] {
        let mut loaded = LoadedScenario::load(std::path::Path::new(SCENARIO))?;
        let map = module_map(&checked, &loaded.scenario)?;
        let n = schedule_operator_steps(&mut loaded.scenario, &cex.replay, &map, 2.0, 2.0)?;
        if broken {
            let root = std::env::current_dir()?;
            if let Some(p) = loaded.scenario.protocol.as_mut() {
                p.automata = AutomataSource::Files(vec![
                    root.join(BROKEN).display().to_string(),
                    root.join(MOVING).display().to_string(),
                ]);
            }
        }
        // 3. Run, tracking the distance between the two movers.
        let (a, b) = (&map["moving1"], &map["moving2"]);
        let r = run_closest_approach(Simulation::new(loaded)?, a, b)?;
        let states: Vec<String> = r
            .final_states
            .iter()
            .map(|(m, s)| format!("{m}: {}", s.as_deref().unwrap_or("-")))
            .collect();
        let out = &r.output;
        let approached: Vec<&str> = out
            .protocol_trace
            .iter()
            .filter(|e| matches!(&e.event, TraceEvent::Transition { to, .. } if to == "Approach"))
            .map(|e| e.module.as_str())
            .collect();
        println!(
            "\n{label}: {n} operator commands replayed; reached Approach: {approached:?}\n  \
             closest approach {a}-{b}: {:.2} m at t = {:.0} s (hull length 1.83 m)\n  \
             last protocol states: {}",
            r.distance_m,
            r.at_s,
            states.join(", ")
        );
    }
    Ok(())
}
