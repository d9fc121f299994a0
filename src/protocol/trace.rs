//! The protocol trace: what each instance did (transitions, ignored events, drops and
//! duplicates), and the replay format the model checker writes its counterexamples in.
//!
//! An instance records what it did by id ([`TraceRecord`]: `Copy`, fixed-size, the step's
//! outputs inline), into a [`TraceSink`]: the onboard stack's [`TraceLog`] keeps the records
//! (no allocation in steady state), and the names are rendered into the serialised shape,
//! [`TraceEntry`], at the edge by one function, [`render`]: where the simulator collects the
//! trace, where a zenoh node publishes it, and in the test engine (whose sink is a
//! `Vec<TraceEntry>`: each record rendered as it is pushed).

use super::format::SupervisorKind;
use super::semantics::{
    ActionOutputs, Event, ManoeuvreId, Offset, OffsetId, Output, StateId, System, WireMessage,
};
use crate::network::DropReason;
use crate::types::{ManoeuvreCommand, ModuleId, SpecId, SupervisorEvent};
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
                from: module_name(sys, ModuleId::from(from)),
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
                from: module_name(sys, ModuleId::from(from)),
            },
        }
    }
}

/// A module's name, or `#m` for an index without one.
fn module_name(sys: &System, m: ModuleId) -> String {
    sys.modules
        .get(m.index())
        .cloned()
        .unwrap_or_else(|| format!("#{m}"))
}

/// A global message id's name, or `?` for an id without one.
fn message_name(sys: &System, w: WireMessage) -> &str {
    sys.messages
        .get(w.msg as usize)
        .map(String::as_str)
        .unwrap_or("?")
}

/// The berth or set-point offset of a command of instance `i` of `sys` (a fixed offset, or
/// the instance's bound parameter).
pub(crate) fn command_offset(sys: &System, i: usize, offset: Option<OffsetId>) -> Option<[f64; 3]> {
    let a = sys.automaton(i);
    offset.map(|k| match &a.offsets[k.index()] {
        Offset::Fixed(v) => *v,
        Offset::Param(p) => sys.instances[i].offsets[p.index()],
    })
}

/// A manoeuvre command of instance `i` of `sys` by name (as traced): its manoeuvre by the
/// automaton's id, its target by module.
pub(crate) fn named_command(
    sys: &System,
    i: usize,
    manoeuvre: ManoeuvreId,
    target: Option<ModuleId>,
    offset: Option<[f64; 3]>,
) -> ManoeuvreCommand {
    ManoeuvreCommand {
        manoeuvre: sys.automaton(i).manoeuvres[manoeuvre.index()].clone(),
        target: target.map(|m| module_name(sys, m)),
        offset,
    }
}

/// A trigger as an instance records it (by id; [`TriggerRecord`] is its rendered form).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RecordedTrigger {
    /// An event of the automaton's own vocabulary (a supervisor event's failing condition, if
    /// any, is the record's text).
    Event(Event),
    /// A message the automaton has no event for (a message it does not know, or a sender
    /// beyond the automaton's module range): global id and payload, and the sender.
    Message {
        /// The message.
        msg: WireMessage,
        /// Its sender.
        from: ModuleId,
    },
    /// A module declared lost that the automaton cannot name (beyond its module range).
    Lost(ModuleId),
    /// An operator command the automaton does not name (the name is the record's text).
    Operator,
}

/// What an instance did, by id ([`TraceEvent`] is its rendered form).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Recorded {
    /// A transition fired: its source and target states, its trigger, and the step's outputs
    /// (sends with their run-time payloads and recipients, commands with their targets; the
    /// renderer expands broadcasts and offsets from the bound system, as the instance did).
    Transition {
        /// Source state.
        from: StateId,
        /// Target state.
        to: StateId,
        /// Trigger.
        trigger: RecordedTrigger,
        /// The step's outputs, in action order.
        outputs: ActionOutputs,
    },
    /// No transition matched.
    Ignored {
        /// Current state.
        state: StateId,
        /// Trigger.
        trigger: RecordedTrigger,
    },
    /// The network dropped a message this module sent.
    Dropped {
        /// Intended receiver.
        to: ModuleId,
        /// The message.
        msg: WireMessage,
        /// Why.
        reason: DropReason,
    },
    /// The network duplicated a message this module sent.
    Duplicated {
        /// Receiver.
        to: ModuleId,
        /// The message.
        msg: WireMessage,
    },
    /// The duplicate filter discarded a message this module received.
    DuplicateDiscarded {
        /// Sender.
        from: ModuleId,
        /// The message.
        msg: WireMessage,
    },
}

/// One trace line by id: `Copy`, fixed-size, no name in it ([`render`] gives the
/// [`TraceEntry`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraceRecord {
    /// Simulation time (s).
    pub t_s: f64,
    /// The module whose line it is.
    pub module: ModuleId,
    /// The instance (index into the bound system's instances): its automaton's tables name
    /// the record's ids.
    pub instance: usize,
    /// What happened.
    pub what: Recorded,
}

/// Render record `rec` of `sys` by name; `text` is its free text (a supervisor event's failing
/// condition, an operator command the automaton does not name), if any. The one renderer of
/// the trace: the simulator, the zenoh node and the test engine all use it.
pub fn render(sys: &System, rec: &TraceRecord, text: Option<&str>) -> TraceEntry {
    let i = rec.instance;
    let a = sys.automaton(i);
    let trigger = |t: RecordedTrigger| match t {
        RecordedTrigger::Event(ev) => {
            let mut r = TriggerRecord::of(sys, i, &ev);
            if let TriggerRecord::Supervisor { condition, .. } = &mut r {
                *condition = text.map(str::to_string);
            }
            r
        }
        RecordedTrigger::Message { msg, from } => TriggerRecord::Receive {
            message: message_name(sys, msg).to_string(),
            from: module_name(sys, from),
            payload: msg.payload,
        },
        RecordedTrigger::Lost(from) => TriggerRecord::Lost {
            from: module_name(sys, from),
        },
        RecordedTrigger::Operator => TriggerRecord::Operator(text.unwrap_or("").to_string()),
    };
    let event = match rec.what {
        Recorded::Transition {
            from,
            to,
            trigger: t,
            ref outputs,
        } => TraceEvent::Transition {
            from: a.states[from.index()].clone(),
            to: a.states[to.index()].clone(),
            trigger: trigger(t),
            sent: sys
                .sends(i, outputs)
                .map(|(to, w)| SentRecord {
                    to: module_name(sys, ModuleId::from(to)),
                    message: message_name(sys, w).to_string(),
                    payload: w.payload,
                })
                .collect(),
            commands: outputs
                .as_slice()
                .iter()
                .filter_map(|o| match *o {
                    Output::Command {
                        manoeuvre,
                        target,
                        offset,
                    } => Some(named_command(
                        sys,
                        i,
                        manoeuvre,
                        target.map(ModuleId::from),
                        command_offset(sys, i, offset),
                    )),
                    _ => None,
                })
                .collect(),
        },
        Recorded::Ignored { state, trigger: t } => TraceEvent::Ignored {
            state: a.states[state.index()].clone(),
            trigger: trigger(t),
        },
        Recorded::Dropped { to, msg, reason } => TraceEvent::Dropped {
            to: module_name(sys, to),
            message: message_name(sys, msg).to_string(),
            payload: msg.payload,
            reason,
        },
        Recorded::Duplicated { to, msg } => TraceEvent::Duplicated {
            to: module_name(sys, to),
            message: message_name(sys, msg).to_string(),
            payload: msg.payload,
        },
        Recorded::DuplicateDiscarded { from, msg } => TraceEvent::DuplicateDiscarded {
            from: module_name(sys, from),
            message: message_name(sys, msg).to_string(),
            payload: msg.payload,
        },
    };
    TraceEntry {
        t_s: rec.t_s,
        module: module_name(sys, rec.module),
        automaton: a.name.clone(),
        event,
    }
}

/// Where an instance puts what it records.
pub trait TraceSink {
    /// Record `rec` of `sys`, with its free text, if any (see [`render`]).
    fn record(&mut self, sys: &System, rec: TraceRecord, text: Option<&str>);
}

/// A rendered trace: each record rendered as it is pushed (the test engine, scripted tests).
impl TraceSink for Vec<TraceEntry> {
    fn record(&mut self, sys: &System, rec: TraceRecord, text: Option<&str>) {
        self.push(render(sys, &rec, text));
    }
}

/// One step's trace by id, as the onboard stack keeps it: the records and their free text in
/// one buffer (cleared, not freed, each step: no allocation in steady state).
#[derive(Clone, Debug, Default)]
pub struct TraceLog {
    records: Vec<(TraceRecord, Option<(u32, u32)>)>,
    text: String,
}

impl TraceLog {
    /// An empty log with room for `n` records (and their text: 64 bytes each).
    pub fn with_capacity(n: usize) -> Self {
        Self {
            records: Vec::with_capacity(n),
            text: String::with_capacity(64 * n),
        }
    }

    /// Forget every record (keeps the capacity).
    pub fn clear(&mut self) {
        self.records.clear();
        self.text.clear();
    }

    /// No record.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// The number of records.
    pub fn len(&self) -> usize {
        self.records.len()
    }

    /// The records with their free text, in order.
    pub fn iter(&self) -> impl Iterator<Item = (&TraceRecord, Option<&str>)> {
        self.records.iter().map(|(r, t)| {
            (
                r,
                t.map(|(start, len)| &self.text[start as usize..(start + len) as usize]),
            )
        })
    }

    /// Render every record (of `sys`, the system the instance that recorded them belongs to)
    /// onto `out`, in order, and clear the log.
    pub fn drain_into(&mut self, sys: &System, out: &mut Vec<TraceEntry>) {
        out.extend(self.iter().map(|(r, t)| render(sys, r, t)));
        self.clear();
    }
}

impl TraceSink for TraceLog {
    fn record(&mut self, _: &System, rec: TraceRecord, text: Option<&str>) {
        let text = text.map(|t| {
            let start = self.text.len() as u32;
            self.text.push_str(t);
            (start, t.len() as u32)
        });
        self.records.push((rec, text));
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A record is `Copy` and small: the stack's log holds it inline, names nowhere.
    #[test]
    fn a_record_is_copy_and_fixed_size() {
        fn copy<T: Copy>() {}
        copy::<TraceRecord>();
        let n = std::mem::size_of::<TraceRecord>();
        assert!(n <= 128, "a TraceRecord is {n} bytes");
    }

    /// The log hands each record its own text back, in order, and forgets both on clear.
    #[test]
    fn the_log_keeps_each_records_text() {
        let sys = System {
            automata: vec![],
            modules: vec![],
            instances: vec![],
            messages: vec![],
        };
        let rec = |t_s| TraceRecord {
            t_s,
            module: ModuleId::new(0),
            instance: 0,
            what: Recorded::Duplicated {
                to: ModuleId::new(1),
                msg: WireMessage { msg: 0, payload: 0 },
            },
        };
        let mut log = TraceLog::with_capacity(4);
        log.record(&sys, rec(1.0), Some("too close"));
        log.record(&sys, rec(2.0), None);
        log.record(&sys, rec(3.0), Some("go"));
        let got: Vec<_> = log.iter().map(|(r, t)| (r.t_s, t)).collect();
        assert_eq!(
            got,
            [(1.0, Some("too close")), (2.0, None), (3.0, Some("go"))]
        );
        log.clear();
        assert!(log.is_empty());
        assert_eq!(log.iter().count(), 0);
    }
}
