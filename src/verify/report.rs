//! The result of a check: verdicts, counts, dead logic, and its text form.

use std::fmt;

use serde::Serialize;

use crate::protocol::semantics::{Compiled, CompiledTrigger};

use super::Counterexample;
use super::explore::Stop;

/// The kind of a checked property (serialised as `deadlock_freedom`, `recoverability`,
/// `invariant`, `reachable`, `always_reachable`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PropertyKind {
    /// Built-in: no reachable non-final state without successor.
    DeadlockFreedom,
    /// Built-in: a home state is reachable from every reachable state.
    Recoverability,
    /// Declared `Invariant`.
    Invariant,
    /// Declared `Reachable`.
    Reachable,
    /// Declared `AlwaysReachable`.
    AlwaysReachable,
    /// Built-in: no reachable step commands a manoeuvre the supervisor's transition table
    /// refuses without its `Refused` event being handled.
    CommandsAccepted,
}

impl PropertyKind {
    /// The name used in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            PropertyKind::DeadlockFreedom => "deadlock_freedom",
            PropertyKind::Recoverability => "recoverability",
            PropertyKind::Invariant => "invariant",
            PropertyKind::Reachable => "reachable",
            PropertyKind::AlwaysReachable => "always_reachable",
            PropertyKind::CommandsAccepted => "commands_accepted",
        }
    }
}

impl fmt::Display for PropertyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The verdict on one property.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Proved over the whole reachable state space.
    Holds,
    /// A counterexample was found (or, for `Reachable`, the complete search found no witness).
    Violated,
    /// The search stopped early (state bound or time limit) before deciding it.
    Inconclusive,
}

/// The outcome of a whole check, and the process exit status of `flotilla check`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Every property holds (exit status 0).
    Verified,
    /// Some property is violated (exit status 1), whether or not the search completed.
    Violated,
    /// No violation found, but the search stopped early (exit status 3).
    Inconclusive,
}

impl Outcome {
    /// Violated if any property is, else inconclusive if any property is, else verified.
    pub fn of(properties: &[PropertyResult]) -> Outcome {
        if properties.iter().any(|p| p.verdict == Verdict::Violated) {
            Outcome::Violated
        } else if properties
            .iter()
            .any(|p| p.verdict == Verdict::Inconclusive)
        {
            Outcome::Inconclusive
        } else {
            Outcome::Verified
        }
    }

    /// Exit status of `flotilla check`: 0 verified, 1 violated, 3 inconclusive (2 is an error
    /// before or outside the search: bad files, bad arguments).
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Verified => 0,
            Outcome::Violated => 1,
            Outcome::Inconclusive => 3,
        }
    }
}

/// One property's verdict.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PropertyResult {
    /// Property name.
    pub name: String,
    /// What kind of property it is.
    pub kind: PropertyKind,
    /// The property holds (`verdict == Verdict::Holds`).
    pub holds: bool,
    /// Verdict: holds, violated, or not decided in the states explored.
    pub verdict: Verdict,
    /// Explanation.
    pub message: String,
    /// Shortest counterexample (or, for `reachable`, the shortest witness when it holds).
    pub counterexample: Option<Counterexample>,
}

/// Dead logic of one automaton.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeadLogic {
    /// Automaton name.
    pub automaton: String,
    /// States never reached.
    pub states: Vec<String>,
    /// Transitions never fired (`#index from on trigger`).
    pub transitions: Vec<String>,
}

/// The result of [`run_check`](super::run_check).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CheckReport {
    /// Instances, `module: automaton`.
    pub instances: Vec<String>,
    /// Reachable states (reduced when symmetry is on).
    pub states: u64,
    /// Generated transitions.
    pub transitions: u64,
    /// Stored edges (deduplicated), when the edge graph was built.
    pub edges: Option<u64>,
    /// BFS depth of the deepest state.
    pub max_depth: u64,
    /// States expanded (equal to `states` when the search completed).
    pub expanded: u64,
    /// Every state within this many steps of the initial state was found and checked.
    pub complete_depth: u64,
    /// Why the search stopped early (`None`: complete).
    pub stopped: Option<Stop>,
    /// Overall outcome.
    pub outcome: Outcome,
    /// Wall time (s).
    pub wall_s: f64,
    /// States per second.
    pub states_per_s: f64,
    /// Bytes per stored state (visited-set table + arena + BFS parent, plus the table's state
    /// ids when edges are kept), the edges themselves excluded.
    pub bytes_per_state: f64,
    /// Packed state size (bytes: whole 64-bit words).
    pub state_bytes: usize,
    /// Bits of a packed state that carry information.
    pub state_bits: u32,
    /// Unreduced state count (symmetry on).
    pub full_states: Option<u64>,
    /// Reduced state count (symmetry on).
    pub reduced_states: Option<u64>,
    /// Verdicts.
    pub properties: Vec<PropertyResult>,
    /// Dead logic per automaton.
    pub dead_logic: Vec<DeadLogic>,
    /// The packed state layout, one line per instance and channel (bits, and the size of the
    /// local closure or channel alphabet that sets them).
    pub layout: Vec<String>,
    /// A bitstate search (approximate; `None`: exact): the bit array and how full it ended.
    pub bitstate: Option<super::explore::Bitstate>,
    /// Partial-order reduction (`None`: off): the counts above are those of the reduced graph.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub por: Option<Por>,
    /// The receivers' duplicate filter was on (`--duplicate-filter`): every duplicated send's
    /// second copy was discarded by its receiver, so the verdicts are those of the protocol
    /// *with* the stack's filter, not of the bare automata (docs/model-checking.md). Absent
    /// from the JSON when off.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub duplicate_filter: bool,
}

/// What a partial-order-reduced search did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Por {
    /// States expanded through an ample set (the others were expanded fully).
    pub ample_states: u64,
}

impl CheckReport {
    /// Every property holds.
    pub fn all_hold(&self) -> bool {
        self.properties.iter().all(|p| p.holds)
    }
}

/// `#index from-states on trigger -> to`.
pub(crate) fn describe_transition(a: &Compiled, t: usize) -> String {
    let tr = &a.transitions[t];
    let from: Vec<&str> = tr
        .from
        .iter()
        .map(|&s| a.states[s.index()].as_str())
        .collect();
    let trig = match tr.trigger {
        CompiledTrigger::Receive { msg, .. } => format!("Receive({})", a.messages[msg.index()].0),
        CompiledTrigger::Timeout(x) => format!("Timeout({})", a.timers[x.index()].0),
        CompiledTrigger::Supervisor { kind, manoeuvre } => format!(
            "Supervisor({kind:?}{})",
            manoeuvre
                .map(|m| format!(", {}", a.manoeuvres[m.index()]))
                .unwrap_or_default()
        ),
        CompiledTrigger::Operator(o) => format!("Operator({})", a.operators[o.index()]),
        CompiledTrigger::Condition(c) => format!("Condition({})", a.conditions[c.index()]),
        CompiledTrigger::Lost { .. } => "Lost".to_string(),
    };
    let to = tr
        .to
        .map(|s| a.states[s.index()].clone())
        .unwrap_or_else(|| "(stay)".into());
    format!("#{t} [{}] on {trig} -> {to}", from.join(", "))
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.fmt_search(f)?;
        self.fmt_modes(f)?;
        self.fmt_properties(f)?;
        let partial = if self.stopped.is_some() {
            " (in the states explored)"
        } else {
            ""
        };
        for d in &self.dead_logic {
            if d.states.is_empty() && d.transitions.is_empty() {
                writeln!(f, "dead logic in {}{partial}: none", d.automaton)?;
                continue;
            }
            writeln!(f, "dead logic in {}{partial}:", d.automaton)?;
            for s in &d.states {
                writeln!(f, "  state never reached: {s}")?;
            }
            for t in &d.transitions {
                writeln!(f, "  transition never fired: {t}")?;
            }
        }
        writeln!(
            f,
            "outcome: {}",
            match self.outcome {
                Outcome::Verified => "verified",
                Outcome::Violated => "violated",
                Outcome::Inconclusive if self.bitstate.is_some() =>
                    "inconclusive (approximate bitstate search: nothing proved)",
                Outcome::Inconclusive => "inconclusive (the search stopped early)",
            }
        )?;
        Ok(())
    }
}

impl CheckReport {
    /// The search: instances, counts, depth, why it stopped, time and layout.
    fn fmt_search(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "instances: {}", self.instances.join(", "))?;
        write!(f, "states: {}", self.states)?;
        if let (Some(full), Some(red)) = (self.full_states, self.reduced_states) {
            write!(f, " (symmetry-reduced; {full} unreduced, {red} reduced)")?;
        }
        writeln!(f)?;
        write!(f, "transitions: {}", self.transitions)?;
        if let Some(e) = self.edges {
            write!(f, " ({e} distinct edges stored)")?;
        }
        writeln!(f)?;
        writeln!(f, "max depth: {}", self.max_depth)?;
        let within = if self.bitstate.is_some() {
            format!(
                "the states within {} steps visited (bitstate: up to collisions)",
                self.complete_depth
            )
        } else {
            format!("every state within {} steps checked", self.complete_depth)
        };
        match self.stopped {
            None => {}
            Some(Stop::StateBound { limit }) => writeln!(
                f,
                "stopped: state bound of {limit} states hit (raise --max-states); {} states \
                 expanded, {within}",
                self.expanded
            )?,
            Some(Stop::TimeLimit { seconds }) => writeln!(
                f,
                "stopped: time limit of {seconds} s hit (raise --max-seconds); {} states \
                 expanded, {within}",
                self.expanded
            )?,
        }
        writeln!(
            f,
            "time: {:.3} s ({:.0} states/s), {:.1} bytes/state ({} B packed, {} bits used)",
            self.wall_s, self.states_per_s, self.bytes_per_state, self.state_bytes, self.state_bits
        )?;
        writeln!(f, "state layout: {}", self.layout.join("; "))?;
        Ok(())
    }

    /// The modes that change what the verdicts mean: duplicate filter, partial-order
    /// reduction, bitstate search.
    fn fmt_modes(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.duplicate_filter {
            writeln!(
                f,
                "duplicate filter (--duplicate-filter): on; each duplicated message's second \
                 copy is discarded by its receiver (the stack's sequence-number check), so these \
                 verdicts hold for the automata with that filter, not for the bare automata"
            )?;
        }
        if let Some(p) = &self.por {
            writeln!(
                f,
                "partial-order reduction (--por): the states and transitions above are those of \
                 the reduced graph ({} of {} expanded states through an ample set); \
                 counterexamples are real but not necessarily shortest; dead logic is over the \
                 reduced graph",
                p.ample_states, self.expanded
            )?;
        }
        if let Some(b) = &self.bitstate {
            writeln!(
                f,
                "bitstate search (APPROXIMATE: no property can be proved): 2^{} bits, {} per \
                 state, {:.1} % set at the end (a new state was taken for a visited one with \
                 probability ~{:.2e} by then)",
                b.bits_log2,
                b.hashes,
                100.0 * b.fill,
                b.miss_probability
            )?;
        }
        Ok(())
    }

    /// The verdicts, with the counterexample (and its replay) of each violated property.
    fn fmt_properties(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for p in &self.properties {
            writeln!(
                f,
                "{} {} ({}): {}",
                match p.verdict {
                    Verdict::Holds => "PASS",
                    Verdict::Violated => "FAIL",
                    Verdict::Inconclusive => "UNKNOWN",
                },
                p.name,
                p.kind,
                p.message
            )?;
            if let Some(c) = &p.counterexample
                && p.verdict == Verdict::Violated
            {
                write!(f, "{c}")?;
                writeln!(f, "  replay:")?;
                for l in c.replay_ron().lines() {
                    writeln!(f, "    {l}")?;
                }
            }
        }
        Ok(())
    }
}
