//! Timers against manoeuvres: a platform lease shorter than the approach it guards passes the
//! untimed check, fails the timed one, and the timed counterexample, replayed in the closed
//! loop, shows the lease expiring mid-approach.
//!
//! ```text
//! cargo run --release --example timed_lease_in_the_loop
//! ```
//!
//! 1. `flotilla check` (untimed) on `tests/automata/short_lease/stationary.ron` (the shipped
//!    platform with `lease_t` = 100 s) and the shipped mover: every property holds.
//! 2. `flotilla check --timed` with the assemble contract ([90, 200] s,
//!    `automata/manoeuvres/assemble.ron`): `lease_not_spurious` fails, with the timed trace
//!    (each step's [earliest, latest] and one concrete time).
//! 3. The trace's operator commands at their concrete times (+ 2 s) in
//!    `examples/scenarios/fig9_docking.ron` with the short-lease platform: the lease expires
//!    while the granted mover still runs `assemble`, and the platform cancels the approach.
//!
//! Run from the repository root.

use std::path::{Path, PathBuf};

use flotilla::protocol::engine::TraceEvent;
use flotilla::protocol::trace::TriggerRecord;
use flotilla::sim::counterexample::{module_map, schedule_operator_steps};
use flotilla::sim::scenario::AutomataSource;
use flotilla::sim::{LoadedScenario, Simulation};
use flotilla::verify::timed::{TimedOptions, run_timed_check};
use flotilla::verify::{CheckOptions, prepare, run_check};

const SHORT: &str = "tests/automata/short_lease/stationary.ron";
const MOVING: &str = "automata/docking/moving.ron";
const PROPS: &str = "automata/docking/properties.ron";
const TIMED: &str = "automata/docking/timed/properties.ron";
const SCENARIO: &str = "examples/scenarios/fig9_docking.ron";

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

fn main() -> AnyResult<()> {
    let mut opts = CheckOptions {
        paths: [SHORT, MOVING, PROPS].iter().map(PathBuf::from).collect(),
        movers: 2,
        lossy: true,
        ..CheckOptions::default()
    };
    let untimed = run_check(&opts, &mut |_| {})?;
    println!(
        "untimed check (K = 2, lossy): {} states, every property holds: {}",
        untimed.states,
        untimed.properties.iter().all(|p| p.holds)
    );
    opts.paths.push(PathBuf::from(TIMED));
    opts.recoverability = false;
    let t = TimedOptions {
        manoeuvre_dir: Some(PathBuf::from("automata/manoeuvres")),
        nominal_only: true,
        ..TimedOptions::default()
    };
    let timed = run_timed_check(&opts, &t)?;
    let p = timed
        .properties
        .iter()
        .find(|p| p.name == "lease_not_spurious" && !p.holds)
        .ok_or("the short lease unexpectedly passes lease_not_spurious")?;
    let trace = p.trace.as_ref().ok_or("no timed trace")?;
    println!(
        "timed check: {} symbolic states; {} fails:\n{trace}",
        timed.zones, p.name
    );

    let checked = prepare(&CheckOptions {
        paths: [SHORT, MOVING].iter().map(PathBuf::from).collect(),
        movers: 2,
        ..CheckOptions::default()
    })?
    .model
    .sys;
    let mut loaded = LoadedScenario::load(Path::new(SCENARIO))?;
    let map = module_map(&checked, &loaded.scenario)?;
    let n = schedule_operator_steps(&mut loaded.scenario, &trace.replay, &map, 2.0, 1.0)?;
    let root = std::env::current_dir()?;
    if let Some(pr) = loaded.scenario.protocol.as_mut() {
        pr.automata = AutomataSource::Files(vec![
            root.join(SHORT).display().to_string(),
            root.join(MOVING).display().to_string(),
        ]);
    }
    let out = Simulation::new(loaded)?.run(|_| {})?;
    println!("closed loop ({SCENARIO}, {n} operator commands at the trace's times + 2 s):");
    let expiry = out.protocol_trace.iter().find(|e| match &e.event {
        TraceEvent::Transition { trigger, .. } | TraceEvent::Ignored { trigger, .. } => {
            matches!(trigger, TriggerRecord::Timeout(x) if x == "lease_t")
        }
        _ => false,
    });
    let Some(e) = expiry else {
        println!("  the lease never expired");
        return Ok(());
    };
    // which manoeuvre each mover runs at that moment (the last switch before it)
    for mover in map
        .iter()
        .filter(|(k, _)| k.starts_with("moving"))
        .map(|(_, v)| v)
    {
        let active = out
            .switches
            .iter()
            .rev()
            .find(|s| &s.module == mover && s.switch.t_s <= e.t_s)
            .map(|s| (s.switch.to.clone(), s.switch.t_s));
        if let Some((m, since)) = active {
            println!(
                "  t = {:.2} s: lease_t of {} expires; {mover} runs {m} since {since:.2} s ({:.1} s)",
                e.t_s,
                e.module,
                e.t_s - since
            );
        }
    }
    Ok(())
}
