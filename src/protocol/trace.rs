//! The protocol trace: what each instance did, by name (transitions, ignored events, drops and
//! duplicates), and the replay format the model checker writes its counterexamples in.

use super::format::SupervisorKind;
use super::semantics::{Event, System};
use crate::network::DropReason;
use crate::types::{ManoeuvreCommand, SpecId, SupervisorEvent};
use serde::{Deserialize, Serialize};

/// A trigger, by name (trace and replay).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum TriggerRecord {
    /// A message was received.
    Receive {
        /// Message name.
        message: String,
        /// Sender module name.
        from: String,
        /// Payload.
        payload: i8,
    },
    /// A timer expired.
    Timeout(String),
    /// A supervisor event.
    Supervisor {
        /// Kind.
        event: SupervisorKind,
        /// Manoeuvre name.
        manoeuvre: String,
        /// For `Refused` and `InvariantViolated`: the failing pre-condition or invariant, as the
        /// supervisor rendered it (absent in older traces and in checker replays).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        condition: Option<String>,
    },
    /// An operator command.
    Operator(String),
    /// A condition held.
    Condition(String),
    /// The host declared a module lost.
    Lost {
        /// The lost module's name.
        from: String,
    },
}

impl TriggerRecord {
    /// The readable form of event `ev` offered to instance `i` of `sys` (names instead of
    /// ids; a module index without a name shows as `#m`).
    pub fn of(sys: &System, i: usize, ev: &Event) -> TriggerRecord {
        let a = sys.automaton(i);
        match *ev {
            Event::Receive { msg, from, payload } => TriggerRecord::Receive {
                message: a.messages[msg.index()].0.clone(),
                from: module_name(sys, from),
                payload,
            },
            Event::Timeout(t) => TriggerRecord::Timeout(a.timers[t.index()].0.clone()),
            Event::Supervisor { kind, manoeuvre } => TriggerRecord::Supervisor {
                event: kind,
                manoeuvre: manoeuvre
                    .map(|m| a.manoeuvres[m.index()].clone())
                    .unwrap_or_default(),
                condition: None,
            },
            Event::Operator(o) => TriggerRecord::Operator(a.operators[o.index()].clone()),
            Event::Condition(c) => TriggerRecord::Condition(a.conditions[c.index()].clone()),
            Event::Lost { from } => TriggerRecord::Lost {
                from: module_name(sys, from),
            },
        }
    }
}

/// A module's name, or `#m` for an index without one.
fn module_name(sys: &System, m: u8) -> String {
    sys.modules
        .get(m as usize)
        .cloned()
        .unwrap_or_else(|| format!("#{m}"))
}

/// A message sent by a transition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SentRecord {
    /// Receiver module name.
    pub to: String,
    /// Message name.
    pub message: String,
    /// Payload.
    pub payload: i8,
}

/// What happened.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum TraceEvent {
    /// A transition fired.
    Transition {
        /// Source state.
        from: String,
        /// Target state.
        to: String,
        /// Trigger.
        trigger: TriggerRecord,
        /// Messages sent.
        sent: Vec<SentRecord>,
        /// Manoeuvre commands issued.
        commands: Vec<ManoeuvreCommand>,
    },
    /// No transition matched: the event was consumed without effect (an expired timer stops).
    Ignored {
        /// Current state.
        state: String,
        /// Trigger.
        trigger: TriggerRecord,
    },
    /// The network dropped a message this module sent.
    Dropped {
        /// Intended receiver.
        to: String,
        /// Message name.
        message: String,
        /// Payload.
        payload: i8,
        /// Why.
        reason: DropReason,
    },
    /// The network duplicated a message this module sent.
    Duplicated {
        /// Receiver.
        to: String,
        /// Message name.
        message: String,
        /// Payload.
        payload: i8,
    },
    /// The duplicate filter discarded a message this module received: its sender's number
    /// for it was not above the last one accepted from that sender (a second copy, or a
    /// message a later one overtook; [`crate::protocol::message::NumberedMessage`]).
    DuplicateDiscarded {
        /// Sender module name.
        from: String,
        /// Message name.
        message: String,
        /// Payload.
        payload: i8,
    },
}

/// One trace line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceEntry {
    /// Simulation time (s).
    pub t_s: f64,
    /// Module name.
    pub module: String,
    /// Automaton name.
    pub automaton: String,
    /// What happened.
    pub event: TraceEvent,
}

/// One step of a replayable run (the checker emits counterexamples in this format).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayStep {
    /// Time (s); the checker numbers steps 0, 1, 2, ...
    pub t_s: f64,
    /// Module that moves.
    pub module: String,
    /// What it reacts to.
    pub trigger: TriggerRecord,
}

/// A replayable run.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Replay {
    /// Steps in order.
    pub steps: Vec<ReplayStep>,
}

/// Replay failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// Unknown module or a module without protocol instance.
    #[error("replay step {step}: no protocol instance on module `{module}`")]
    Module {
        /// Step index.
        step: usize,
        /// Module.
        module: String,
    },
    /// A name in the trigger is unknown to the automaton.
    #[error("replay step {step}: {what} `{name}` unknown to module `{module}`")]
    Name {
        /// Step index.
        step: usize,
        /// Module.
        module: String,
        /// Kind of name.
        what: &'static str,
        /// The name.
        name: String,
    },
}

/// The failing condition a supervisor event names (refusals and invariant violations).
pub fn supervisor_condition(e: &SupervisorEvent) -> Option<&str> {
    match e {
        SupervisorEvent::Refused { condition, .. }
        | SupervisorEvent::InvariantViolated { condition, .. } => Some(condition),
        _ => None,
    }
}

/// The protocol-event kind of a supervisor event and the manoeuvre it is about (`None` for
/// switches, which automata do not react to).
pub fn supervisor_kind(e: &SupervisorEvent) -> Option<(SupervisorKind, SpecId)> {
    match *e {
        SupervisorEvent::Complete { spec } => Some((SupervisorKind::Complete, spec)),
        SupervisorEvent::Refused { spec, .. } => Some((SupervisorKind::Refused, spec)),
        SupervisorEvent::InvariantViolated { spec, .. } => {
            Some((SupervisorKind::InvariantViolated, spec))
        }
        SupervisorEvent::ContractExceeded { spec, .. } => {
            Some((SupervisorKind::ContractExceeded, spec))
        }
        SupervisorEvent::Switched { .. } => None,
    }
}
