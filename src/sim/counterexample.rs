//! A model-checker counterexample in the closed loop: the physical consequence of a protocol
//! bug.
//!
//! The checker's counterexample ([`crate::verify::Counterexample::replay`]) is a sequence of
//! protocol steps: operator commands, message receptions, time-outs, supervisor events and
//! conditions. In the closed-loop scenario only the operator commands are inputs; everything
//! else is produced by the simulated fleet itself (messages cross the simulated network, the
//! manoeuvre layer reports completion, timers run on simulated time). So a counterexample is
//! replayed by scheduling its operator commands as scenario events, at `start_s + t_s ×
//! spacing_s` (the replay numbers its steps `t_s` = 0, 1, 2, …, so the commands keep their
//! order and their distance from the steps between them), on the scenario modules that play the
//! checker's instances, and letting the fleet run with the automata under test.
//!
//! What this shows is bounded by what the closed loop does on its own: a counterexample that
//! needs a loss, a duplicate or a time-out firing early is only reproduced if the scenario's
//! network and timing produce it (a lossy link, a short timer). The shipped broken variant "the
//! stationary platform does not block" needs none, and its counterexample, replayed in
//! `examples/scenarios/shared_berth.ron`, drives two hulls onto the same berth
//! (`cargo run --release --example counterexample_in_the_loop`).

use std::collections::BTreeMap;

use crate::math::Vec3;
use crate::protocol::semantics::System;
use crate::protocol::trace::{Replay, TriggerRecord};

use super::runner::{RunOutput, SimError, Simulation};
use super::scenario::{EventAction, Scenario, TimedEvent};

/// Why a counterexample cannot be scheduled in a scenario.
#[derive(Debug, thiserror::Error)]
pub enum CounterexampleError {
    /// The scenario runs no protocol.
    #[error("scenario `{0}` has no protocol section")]
    NoProtocol(String),
    /// The checked system and the scenario run different numbers of an automaton.
    #[error(
        "the counterexample has {checker} instance(s) of `{automaton}`, scenario `{scenario}` \
         has {in_scenario}"
    )]
    Mismatch {
        /// Automaton name.
        automaton: String,
        /// Instances in the checked system.
        checker: usize,
        /// Instances in the scenario.
        in_scenario: usize,
        /// Scenario name.
        scenario: String,
    },
    /// A replay step names a module that the checked system does not have.
    #[error("counterexample step {step}: module `{module}` is not in the checked system")]
    UnknownModule {
        /// Step index (0-based).
        step: usize,
        /// Module name.
        module: String,
    },
    /// A module named for tracking is not in the scenario.
    #[error("no module `{0}` in the scenario")]
    NoModule(String),
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] Box<SimError>),
    /// Spacing or start time not positive and finite.
    #[error("start_s = {start_s} and spacing_s = {spacing_s} must be finite, spacing > 0")]
    BadTiming {
        /// Start (s).
        start_s: f64,
        /// Spacing (s).
        spacing_s: f64,
    },
}

/// Checker module → scenario module: the instances of each automaton are paired in order
/// (the checker's `moving1`, `moving2` with the scenario's first and second mover, …).
pub fn module_map(
    checked: &System,
    scenario: &Scenario,
) -> Result<BTreeMap<String, String>, CounterexampleError> {
    let p = scenario
        .protocol
        .as_ref()
        .ok_or_else(|| CounterexampleError::NoProtocol(scenario.name.clone()))?;
    let mut map = BTreeMap::new();
    let mut names: Vec<&str> = checked.automata.iter().map(|a| a.name.as_str()).collect();
    names.dedup();
    for a in names {
        let mine: Vec<&str> = checked
            .instances
            .iter()
            .filter(|b| checked.automata[b.automaton].name == a)
            .map(|b| checked.modules[b.module.index()].as_str())
            .collect();
        let theirs: Vec<&str> = p
            .instances
            .iter()
            .filter(|i| i.automaton == a)
            .map(|i| i.module.as_str())
            .collect();
        if mine.len() != theirs.len() {
            return Err(CounterexampleError::Mismatch {
                automaton: a.to_string(),
                checker: mine.len(),
                in_scenario: theirs.len(),
                scenario: scenario.name.clone(),
            });
        }
        for (c, s) in mine.into_iter().zip(theirs) {
            map.insert(c.to_string(), s.to_string());
        }
    }
    Ok(map)
}

/// Replace the scenario's operator commands by those of the counterexample: step `k`'s
/// command at `start_s + t_s × spacing_s` on the module `map` names. Other scenario events
/// (disturbances, thruster failures, manoeuvre commands) are kept. Returns the number of
/// commands scheduled.
pub fn schedule_operator_steps(
    scenario: &mut Scenario,
    replay: &Replay,
    map: &BTreeMap<String, String>,
    start_s: f64,
    spacing_s: f64,
) -> Result<usize, CounterexampleError> {
    if !(start_s.is_finite() && spacing_s.is_finite() && spacing_s > 0.0) {
        return Err(CounterexampleError::BadTiming { start_s, spacing_s });
    }
    let mut events = vec![];
    for (k, step) in replay.steps.iter().enumerate() {
        let TriggerRecord::Operator(cmd) = &step.trigger else {
            continue;
        };
        let module = map
            .get(&step.module)
            .ok_or_else(|| CounterexampleError::UnknownModule {
                step: k,
                module: step.module.clone(),
            })?;
        events.push(TimedEvent {
            at_s: start_s + step.t_s * spacing_s,
            module: Some(module.clone()),
            action: EventAction::Operator(cmd.clone()),
        });
    }
    let n = events.len();
    scenario
        .events
        .retain(|e| !matches!(e.action, EventAction::Operator(_)));
    scenario.events.extend(events);
    scenario.events.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    Ok(n)
}

/// The result of [`run_closest_approach`].
pub struct ClosestApproach {
    /// Smallest horizontal distance between the two hull centres (m).
    pub distance_m: f64,
    /// When (s).
    pub at_s: f64,
    /// Each module's protocol state at the end (`None`: it runs no automaton).
    pub final_states: Vec<(String, Option<String>)>,
    /// The run's output (summary, log, switches, protocol trace).
    pub output: RunOutput,
}

/// Run `sim` to the end, tracking the horizontal distance between the hull centres of modules
/// `a` and `b` at every step.
pub fn run_closest_approach(
    mut sim: Simulation,
    a: &str,
    b: &str,
) -> Result<ClosestApproach, CounterexampleError> {
    let find = |name: &str, sim: &Simulation| {
        sim.formation
            .index_of(name)
            .ok_or_else(|| CounterexampleError::NoModule(name.to_string()))
    };
    let (ia, ib) = (find(a, &sim)?, find(b, &sim)?);
    let total = (sim.loaded.scenario.duration_s / sim.loaded.scenario.dt_s).round() as u64;
    let (mut distance_m, mut at_s) = (f64::INFINITY, 0.0);
    for _ in 0..total {
        sim.step().map_err(Box::new)?;
        let pose = |i: usize| sim.hull(i).map_or(Vec3::zeros(), |h| h.state().eta);
        let d = pose(ia) - pose(ib);
        let dist = d.x.hypot(d.y);
        if dist < distance_m {
            (distance_m, at_s) = (dist, sim.t);
        }
    }
    let final_states = (0..sim.module_count())
        .map(|i| {
            (
                sim.formation.names[i].clone(),
                sim.protocol_state(crate::types::ModuleId::new(i))
                    .map(str::to_string),
            )
        })
        .collect();
    Ok(ClosestApproach {
        distance_m,
        at_s,
        final_states,
        output: sim.finish_now(),
    })
}
