//! The onboard-stack seam: the simulator is world + N stacks. Steady-state steps allocate
//! nothing, parallel stepping is bit-identical to one thread, and a stack is driven by its
//! inputs alone.

use flotilla::sim::{LoadedScenario, RunOutput, Simulation};
use std::path::Path;

#[path = "common/counting.rs"]
mod counting;

#[global_allocator]
static ALLOC: counting::Counting = counting::Counting;

fn scenario(path: &str, edits: &[(&str, &str)]) -> LoadedScenario {
    let mut text = std::fs::read_to_string(path).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{path} has no {from:?}");
        text = text.replace(from, to);
    }
    LoadedScenario::from_str(&text, Path::new(path)).unwrap()
}

/// Steps `from..to` of `sim` (by step count) must not allocate on this thread.
fn assert_no_alloc(sim: &mut Simulation, warm: u64, measured: u64, what: &str) {
    while sim.steps < warm {
        sim.step().unwrap();
    }
    let before = counting::count();
    for _ in 0..measured {
        sim.step().unwrap();
    }
    assert_eq!(
        counting::count() - before,
        0,
        "allocations in {measured} steady steps of {what}"
    );
}

#[test]
fn steady_state_steps_do_not_allocate() {
    // raw measurement, per-axis saturation, no protocol
    let mut sim = Simulation::new(scenario("examples/scenarios/fig4_single_dp.ron", &[])).unwrap();
    assert_no_alloc(&mut sim, 20_000, 2_000, "fig4 (DP)");
    // the passive observer, waves, four azimuth thrusters and the pseudo-inverse allocation
    let mut sim = Simulation::new(scenario("examples/scenarios/waves_observer.ron", &[])).unwrap();
    assert_no_alloc(
        &mut sim,
        10_000,
        2_000,
        "waves_observer (observer + thrusters)",
    );
    // protocol instances, state broadcasts over the network, coordinated DP of three modules
    let mut sim = Simulation::new(scenario("examples/scenarios/fig9_docking.ron", &[])).unwrap();
    let end = (sim.loaded.scenario.duration_s / sim.loaded.scenario.dt_s) as u64;
    assert_no_alloc(
        &mut sim,
        end - 3_000,
        2_000,
        "fig9 after docking (coordinated DP)",
    );
    assert_eq!(
        sim.protocol_state(flotilla::types::ModuleId::new(1)),
        Some("Coord")
    );
    // the counter is live: a run from the start allocates (switches, trace entries)
    let mut sim = Simulation::new(scenario("examples/scenarios/fig9_docking.ron", &[])).unwrap();
    let before = counting::count();
    for _ in 0..1_000 {
        sim.step().unwrap();
    }
    assert!(counting::count() > before);
}

/// A protocol step that fires a transition (an operator command: a send, a timer started)
/// and one that ignores an event record them by id: neither allocates (the names are rendered
/// by the host, at the edge).
#[test]
fn a_traced_protocol_step_does_not_allocate() {
    use flotilla::onboard::{Inputs, Outputs};
    use flotilla::protocol::instance::OperatorCommand;
    use flotilla::protocol::trace::{TraceEvent, TriggerRecord};
    // fig9 until 4 s (m1 asks to dock at 5 s); then m1's stack is stepped by hand
    let mut sim = Simulation::new(scenario("examples/scenarios/fig9_docking.ron", &[])).unwrap();
    while sim.t < 4.0 {
        sim.step().unwrap();
    }
    let (t0, dt) = (sim.t, sim.loaded.scenario.dt_s.get());
    let (mut hulls, mut stacks) = sim.into_parts();
    let (hull, stack) = (&mut hulls[0], &mut stacks[0]);
    let sys = stack.protocol().unwrap().system().clone();
    assert_eq!(stack.protocol_state(), Some("Indep"));
    let dock = [OperatorCommand::resolve(
        &sys,
        flotilla::types::ModuleId::new(0),
        "dock",
    )];
    assert!(matches!(dock[0], OperatorCommand::Known(_)));
    let mut out = Outputs::default();
    let mut k = 0;
    let mut step = |operator: &[OperatorCommand], out: &mut Outputs| {
        let t = t0 + k as f64 * dt;
        k += 1;
        let measurement = hull.sense(t, dt).unwrap();
        let inputs = Inputs {
            measurement,
            feedback: hull.feedback(),
            operator,
            ..Inputs::default()
        };
        let before = counting::count();
        stack.step(t, &inputs, out).unwrap();
        counting::count() - before
    };
    for _ in 0..100 {
        assert_eq!(step(&[], &mut out), 0, "a steady step allocates");
    }
    // Indep -> Wait: Request sent, wait_t started
    assert_eq!(
        step(&dock, &mut out),
        0,
        "a step that fires a transition allocates"
    );
    assert_eq!(out.messages.len(), 1);
    let mut entries = vec![];
    out.trace.drain_into(&sys, &mut entries);
    assert!(
        matches!(&entries[..], [e] if matches!(&e.event, TraceEvent::Transition { from, to, sent, .. }
            if from == "Indep" && to == "Wait" && sent.len() == 1 && sent[0].message == "Request")),
        "{entries:?}"
    );
    // `dock` again in Wait: ignored
    assert_eq!(
        step(&dock, &mut out),
        0,
        "a step that ignores an event allocates"
    );
    entries.clear();
    out.trace.drain_into(&sys, &mut entries);
    assert!(
        matches!(&entries[..], [e] if matches!(&e.event, TraceEvent::Ignored { state, trigger }
            if state == "Wait" && *trigger == TriggerRecord::Operator("dock".into()))),
        "{entries:?}"
    );
    // a command the automaton does not name: ignored, traced by its name (the log's text)
    let unknown = [OperatorCommand::resolve(
        &sys,
        flotilla::types::ModuleId::new(0),
        "undock_now",
    )];
    assert!(matches!(unknown[0], OperatorCommand::Unknown(_)));
    assert_eq!(step(&unknown, &mut out), 0, "an unknown command allocates");
    entries.clear();
    out.trace.drain_into(&sys, &mut entries);
    assert!(
        matches!(&entries[..], [e] if matches!(&e.event, TraceEvent::Ignored { state, trigger }
            if state == "Wait" && *trigger == TriggerRecord::Operator("undock_now".into()))),
        "{entries:?}"
    );
}

fn csv(out: &RunOutput) -> Vec<u8> {
    let mut v = vec![];
    out.log.write_csv(&mut v).unwrap();
    v
}

/// Summary as JSON, without the wall-clock figures.
fn summary_json(out: &RunOutput) -> serde_json::Value {
    let mut v = serde_json::to_value(&out.summary).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("wall_s");
    o.remove("real_time_factor");
    v
}

#[test]
fn parallel_stepping_is_bit_identical_for_any_thread_count() {
    let chain = |threads: usize| {
        let l = scenario(
            "examples/scenarios/chain_1000.ron",
            &[
                ("count: 1000", "count: 200"),
                ("duration_s: 60.0", "duration_s: 3.0"),
                ("every_n_steps: 100", "every_n_steps: 10"),
                ("max_modules: 3", "max_modules: 200"),
            ],
        );
        Simulation::new(l)
            .unwrap()
            .with_threads(threads)
            .unwrap()
            .run(|_| {})
            .unwrap()
    };
    let one = chain(1);
    assert!(one.summary.module_count >= flotilla::sim::runner::PARALLEL_MIN_MODULES);
    assert!(one.log.rows.len() > 1_000);
    for threads in [2, 3] {
        let many = chain(threads);
        assert!(
            csv(&one) == csv(&many),
            "log.csv differs with {threads} threads"
        );
        assert_eq!(summary_json(&one), summary_json(&many), "{threads} threads");
    }
}

#[test]
fn protocol_fleet_is_identical_with_threads_requested() {
    // small fleets stay on one thread; asking for more changes nothing
    let run = |threads| {
        Simulation::new(scenario("examples/scenarios/fig9_docking.ron", &[]))
            .unwrap()
            .with_threads(threads)
            .unwrap()
            .run(|_| {})
            .unwrap()
    };
    let (a, b) = (run(1), run(2));
    assert!(csv(&a) == csv(&b));
    assert_eq!(a.trace_ron().unwrap(), b.trace_ron().unwrap());
}
