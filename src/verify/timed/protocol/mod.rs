//! The shipped protocol automata as a network of timed automata (`flotilla check --timed`).
//!
//! The discrete part is the untimed checker's state ([`crate::verify::model`]: instances and
//! FIFO channels, the same step function) plus, per instance, the manoeuvre it last
//! commanded, a "nominal" bit, and one bit per bounded-response monitor. The clocks:
//!
//! - one per timer of each instance, active while it runs: invariant `x ≤ d`, time-out at
//!   `x = d` (timers keep their exact durations);
//! - one per slot of each channel, active while a message is in it: reset when it is sent,
//!   deliverable at the head from `latency` on, delivered by `latency + jitter` (invariant);
//!   a lossy network may still lose it when it is sent, as in the untimed check;
//! - one per instance for its running manoeuvre, when that manoeuvre declares a contract:
//!   `Complete` from `min_s` on, by `max_s` (invariant); `Refused` / `InvariantViolated` at
//!   any time before, if the contract lists them;
//! - one per bounded-response goal, active while the monitor waits for its response.
//!
//! Supervisor events come only from the manoeuvre running: `Complete` of the manoeuvre
//! commanded (then its `next` runs, with its own contract), `Refused` and
//! `InvariantViolated` ending it (then the module holds position: no further supervisor
//! event until the next command). Before an instance's first command the untimed
//! environment applies (any supervisor event its state listens for, at any time). A
//! manoeuvre that declares no contract may complete at any time, if it has a termination
//! condition. `ContractExceeded` is never raised: the contracts are the assumption of the
//! proof, which the onboard monitor checks at run time. Operator commands and conditions
//! come at any time, as in the untimed check.
//!
//! A run is *nominal* while no message was lost, duplicated or dropped at a full channel and
//! no manoeuvre ended early (refused, invariant violated). `NoSpuriousTimeout` and `Within`
//! speak about nominal runs: they are what the timers must get right when the network and
//! the manoeuvres keep their bounds.

mod build;
mod edges;
mod state;
mod step;

use std::path::{Path, PathBuf};

use super::system::{Atom, Cmp, Edge, TimedSystem};
use crate::manoeuvre::ManoeuvreLibrary;
use crate::manoeuvre::spec::EarlyOutcome;
use crate::protocol::format::SupervisorKind;
use crate::protocol::semantics::{Act, Event, MAX_VARS, ManoeuvreId, StateId, TimerId};
use crate::verify::VerifyError;
use crate::verify::error::Limit;
use crate::verify::model::{Cause, Fate, Label, MAX_CAP, MAX_INST, Model, State};
use crate::verify::props::CompiledPredicate;

/// Timing of the timed check.
#[derive(Clone, Debug, PartialEq)]
pub struct TimedOptions {
    /// Smallest delivery time of a message that is not lost (s).
    pub latency_s: f64,
    /// Delivery within `latency_s + jitter_s` (s).
    pub jitter_s: f64,
    /// Time unit of the zones (s): every duration must be a multiple of it.
    pub resolution_s: f64,
    /// Folder of manoeuvre specs with their contracts (`None`: `manoeuvres/` beside the
    /// first automata folder, if it exists).
    pub manoeuvre_dir: Option<PathBuf>,
    /// Explore only nominal runs (`--nominal-only`): a step that loses, duplicates or drops
    /// a message, or ends a manoeuvre early, is not taken. `Within` and `NoSpuriousTimeout`
    /// keep their verdicts (they speak about nominal runs only); invariants, reachability
    /// and deadlocks are then decided for the nominal runs only (the untimed check decides
    /// them for every run: every timed run is a run of the untimed model).
    pub nominal_only: bool,
}

impl Default for TimedOptions {
    fn default() -> Self {
        TimedOptions {
            latency_s: 0.1,
            jitter_s: 0.02,
            resolution_s: 0.01,
            manoeuvre_dir: None,
            nominal_only: false,
        }
    }
}

/// Convert seconds to the time unit, refusing what is not a multiple of it.
pub fn units(what: &str, s: f64, res: f64) -> Result<i32, Limit> {
    let u = s / res;
    if !(s.is_finite() && s >= 0.0 && u < 1e9) || (u - u.round()).abs() > 1e-6 {
        return Err(Limit::Timed(format!(
            "{what} = {s} s is not a non-negative multiple of the resolution {res} s"
        )));
    }
    Ok(u.round() as i32)
}

/// A manoeuvre the instances may command, with its contract in time units.
#[derive(Clone, Debug)]
pub struct ManInfo {
    /// Spec name.
    pub name: String,
    /// `(min, max)` of the contract.
    pub contract: Option<(i32, i32)>,
    /// May complete (has a termination condition).
    pub completes: bool,
    /// May be refused / violate its invariant before completing.
    pub refused: bool,
    /// See `refused`.
    pub violated: bool,
    /// Index of `next`.
    pub next: Option<usize>,
}

/// A bounded-response goal: on nominal runs, `reach` within `within` of `from`.
#[derive(Clone, Debug)]
pub struct WithinGoal {
    /// Time bound (units).
    pub within: i32,
    /// Trigger.
    pub from: CompiledPredicate,
    /// Response.
    pub reach: CompiledPredicate,
}

/// What a goal bit means.
#[derive(Clone, Debug)]
pub enum GoalDef {
    /// Hit where the predicate is false.
    Invariant(CompiledPredicate),
    /// Hit where the predicate is true.
    Reach(CompiledPredicate),
    /// Hit by the time-out of `timer` of instance `inst` on a nominal run.
    Spurious {
        /// Instance.
        inst: u8,
        /// Timer.
        timer: TimerId,
    },
    /// Hit where the monitor `k` waits longer than its bound.
    Within(usize),
}

/// The decoded discrete state.
#[derive(Clone, Copy, Debug)]
pub struct Full {
    /// The untimed state.
    pub s: State,
    /// Per instance: 0 before any command, 1 holding (no supervisor event), 2 + g running
    /// manoeuvre g.
    pub man: [u8; MAX_INST],
    /// No loss, duplication, overflow or early end so far.
    pub nominal: bool,
    /// Bit per bounded-response monitor: waiting.
    pub armed: u64,
}

const UNKNOWN: u8 = 0;
const IDLE: u8 = 1;

/// The protocol network as a [`TimedSystem`].
pub struct ProtocolTimed<'a> {
    /// The untimed model.
    pub m: &'a Model,
    /// Resolution (s per unit).
    pub res: f64,
    dmin: i32,
    dmax: i32,
    timer_clock: Vec<Vec<u16>>,
    timer_dur: Vec<Vec<i32>>,
    slot_clock: Vec<[u16; MAX_CAP]>,
    man_clock: Vec<u16>,
    obs_clock: Vec<u16>,
    n_clocks: usize,
    /// The manoeuvre table.
    pub mans: Vec<ManInfo>,
    /// Per instance and manoeuvre: the local id in the instance's automaton.
    man_local: Vec<Vec<Option<ManoeuvreId>>>,
    /// Per instance and local manoeuvre id: the table index.
    local_man: Vec<Vec<Option<usize>>>,
    /// Goals.
    pub goals: Vec<GoalDef>,
    /// Bounded-response monitors.
    pub withins: Vec<WithinGoal>,
    within_goal: Vec<u16>,
    nominal_only: bool,
}

/// The manoeuvre folder: the option, else `manoeuvres/` beside the first automata folder.
pub fn manoeuvre_dir(opt: &TimedOptions, paths: &[PathBuf]) -> Option<PathBuf> {
    if let Some(d) = &opt.manoeuvre_dir {
        return Some(d.clone());
    }
    let first = paths.first()?;
    let dir = if first.is_dir() {
        first.clone()
    } else {
        first.parent()?.to_path_buf()
    };
    let cand = dir.parent().unwrap_or(Path::new(".")).join("manoeuvres");
    cand.is_dir().then_some(cand)
}

impl ProtocolTimed<'_> {
    /// Number of clocks.
    pub fn clocks_count(&self) -> usize {
        self.n_clocks
    }

    /// The clock of bounded-response monitor `k`.
    pub fn monitor_clock(&self, k: usize) -> usize {
        self.obs_clock[k] as usize
    }

    /// The atoms of a zone goal (`None` for discrete and edge goals).
    pub fn goal_atoms(&self, g: usize) -> Option<Vec<Atom>> {
        match self.goals[g] {
            GoalDef::Within(k) => Some(vec![Atom::new(
                self.obs_clock[k] as usize,
                Cmp::Gt,
                self.withins[k].within,
            )]),
            _ => None,
        }
    }

    /// The manoeuvre an instance runs, by name (`None` before any command or while holding).
    pub fn running(&self, f: &Full, i: usize) -> Option<&str> {
        (f.man[i] >= 2).then(|| self.mans[f.man[i] as usize - 2].name.as_str())
    }
}
