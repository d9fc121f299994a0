//! Counterexamples: shortest paths rebuilt from BFS parents, readable and as engine replays.

use std::fmt;

use serde::Serialize;

use crate::protocol::trace::{Replay, ReplayStep, TriggerRecord};

use super::error::Internal;
use super::model::{Cause, Fate, Label, Model, State};
use super::{VerifyError, explore, module_name};

/// One message sent by a counterexample step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SentStep {
    /// Receiver module.
    pub to: String,
    /// Message name.
    pub message: String,
    /// Payload.
    pub payload: i8,
    /// What the network did with it.
    pub fate: Fate,
    /// The message carries no payload (printed without one; `payload` is then 0).
    #[serde(skip)]
    pub payload_less: bool,
}

/// The message name in the trigger of a step that discarded a duplicate copy
/// ([`CexStep::discarded_duplicate`]): a copy has no content (docs/model-checking.md, "The
/// system that is checked").
pub const DUPLICATE_COPY: &str = "(duplicate copy)";

/// One step of a counterexample.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CexStep {
    /// Module that moved.
    pub module: String,
    /// State before.
    pub from: String,
    /// State after.
    pub to: String,
    /// What it reacted to.
    pub trigger: TriggerRecord,
    /// A transition fired (false: the event was consumed and ignored).
    pub fired: bool,
    /// Messages sent.
    pub sent: Vec<SentStep>,
    /// The step was the receiver's duplicate filter discarding a duplicate copy
    /// (`--duplicate-filter`): the trigger is a receipt of [`DUPLICATE_COPY`] from the
    /// sender, nothing fired, nothing was sent, and the engine replay has no step for it.
    /// Absent from the JSON when false.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub discarded_duplicate: bool,
    /// The received message (if any) carries no payload (printed without one).
    #[serde(skip)]
    pub payload_less: bool,
}

/// A shortest path from the initial state.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Counterexample {
    /// The steps.
    pub steps: Vec<CexStep>,
    /// The last state, readable (`module: State {vars} | channels`).
    pub last_state: Vec<String>,
    /// The same run as a protocol-engine replay.
    pub replay: Replay,
}

pub(crate) fn trigger_record(m: &Model, i: usize, cause: &Cause) -> TriggerRecord {
    match *cause {
        Cause::Recv { ch, code } => {
            let w = m.wire(code);
            TriggerRecord::Receive {
                message: m.sys.messages[w.msg as usize].clone(),
                from: module_name(m, m.chans[ch as usize].0 as usize),
                payload: w.payload,
            }
        }
        Cause::Spont(ev) => TriggerRecord::of(&m.sys, i, &ev),
        Cause::Discard { ch } => TriggerRecord::Receive {
            message: DUPLICATE_COPY.into(),
            from: module_name(m, m.chans[ch as usize].0 as usize),
            payload: 0,
        },
    }
}

/// Does global message `msg` carry a payload in any automaton?
/// Whether message `msg` carries a payload in any automaton's declaration.
pub(crate) fn has_payload(m: &Model, msg: u16) -> bool {
    let Some(name) = m.sys.messages.get(msg as usize) else {
        return false;
    };
    m.sys
        .automata
        .iter()
        .any(|a| a.messages.iter().any(|(n, d)| n == name && d.is_some()))
}

/// `Name(payload)`, or `Name` for a message without payload.
fn message_text(name: &str, payload: i8, payload_less: bool) -> String {
    if payload_less {
        name.to_string()
    } else {
        format!("{name}({payload})")
    }
}

/// Describe a state: one line per instance, then the non-empty channels.
pub fn describe_state(m: &Model, s: &State) -> Vec<String> {
    let mut out = vec![];
    for i in 0..m.n_inst {
        let a = m.sys.automaton(i);
        let x = &s.inst[i];
        let mut parts = vec![];
        for (v, info) in a.vars.iter().enumerate() {
            let val = x.vars[v];
            let shown = match &info.dom {
                crate::protocol::semantics::Dom::Bool => (val != 0).to_string(),
                crate::protocol::semantics::Dom::Enum(syms) => syms
                    .get(val as usize)
                    .cloned()
                    .unwrap_or_else(|| val.to_string()),
                crate::protocol::semantics::Dom::Peer(_) => {
                    if val < 0 {
                        "Nobody".into()
                    } else {
                        m.sys
                            .modules
                            .get(val as usize)
                            .cloned()
                            .unwrap_or_else(|| val.to_string())
                    }
                }
                _ => val.to_string(),
            };
            parts.push(format!("{}={shown}", info.name));
        }
        let timers: Vec<&str> = a
            .timers
            .iter()
            .enumerate()
            .filter(|(t, _)| x.running & (1 << t) != 0)
            .map(|(_, t)| t.0.as_str())
            .collect();
        if !timers.is_empty() {
            parts.push(format!("timers: {}", timers.join(" ")));
        }
        out.push(format!(
            "{}: {} {{{}}}",
            module_name(m, i),
            a.states[x.state.index()],
            parts.join(", ")
        ));
    }
    for (c, &(f, t)) in m.chans.iter().enumerate() {
        let q = &s.ch[c];
        if q.len > 0 {
            let msgs: Vec<String> = q.items[..q.len as usize]
                .iter()
                .map(|&code| {
                    if m.is_copy(code) {
                        return DUPLICATE_COPY.to_string();
                    }
                    let w = m.wire(code);
                    message_text(
                        &m.sys.messages[w.msg as usize],
                        w.payload,
                        !has_payload(m, w.msg),
                    )
                })
                .collect();
            out.push(format!(
                "{} -> {}: [{}]",
                module_name(m, f as usize),
                module_name(m, t as usize),
                msgs.join(", ")
            ));
        }
    }
    out
}

/// Rebuild the shortest concrete path to stored state `id`: follow BFS parents, then replay
/// from the concrete initial state choosing at each step a successor whose canonical form is
/// the next stored state (with symmetry off, the successor itself).
pub(crate) fn counterexample(
    m: &Model,
    ex: &explore::Exploration,
    id: u32,
) -> Result<Counterexample, VerifyError> {
    let mut path = vec![id];
    let mut x = id;
    while x != 0 {
        x = ex.parent[x as usize];
        path.push(x);
    }
    path.reverse();
    let mut cur = m.initial();
    let mut evs = vec![];
    let mut buf = vec![0u64; ex.packed.words];
    let mut bad = None;
    let mut chosen_path: Vec<(Label, State)> = vec![];
    for (k, &next) in path.iter().enumerate().skip(1) {
        let target = ex.key(next as usize);
        let mut chosen: Option<(Label, State)> = None;
        m.successors(&cur, &mut evs, |l, s2| {
            if chosen.is_some() {
                return;
            }
            if let Err(e) = ex.packed.encode(m, s2, &mut buf) {
                bad = Some(e);
                return;
            }
            ex.packed.canon(m, &mut buf);
            if buf == target {
                chosen = Some((*l, *s2));
            }
        })?;
        if let Some(e) = bad.take() {
            return Err(e);
        }
        let (l, s2) = chosen.ok_or(VerifyError::Internal(Internal::Counterexample(k)))?;
        chosen_path.push((l, s2));
        cur = s2;
    }
    from_path(m, &chosen_path)
}

/// One step of a path (label `l` from state `from` to `to`) as the reports show it, and its
/// trigger for the replay when the engine sees it (a discarded duplicate is filtered in the
/// stack, below the engine: no replay step). Shared by the untimed and the timed traces.
pub(crate) fn path_step(
    m: &Model,
    l: &Label,
    from: &State,
    to: &State,
) -> (CexStep, Option<TriggerRecord>) {
    let i = l.inst as usize;
    let a = m.sys.automaton(i);
    let trigger = trigger_record(m, i, &l.cause);
    let known = match l.cause {
        Cause::Recv { code, ch } => m
            .sys
            .receive_event(
                i,
                m.sys.instances[m.chans[ch as usize].0 as usize]
                    .binding
                    .module,
                m.wire(code),
            )
            .is_some(),
        Cause::Spont(_) => true,
        Cause::Discard { .. } => false,
    };
    let step = CexStep {
        module: module_name(m, i),
        from: a.states[from.inst[i].state.index()].clone(),
        to: a.states[to.inst[i].state.index()].clone(),
        trigger: trigger.clone(),
        fired: l.transition.is_some(),
        sent: l.sends[..l.nsend as usize]
            .iter()
            .map(|&(to, code, fate)| {
                let w = m.wire(code);
                SentStep {
                    to: m.sys.modules[to as usize].clone(),
                    message: m.sys.messages[w.msg as usize].clone(),
                    payload: w.payload,
                    fate,
                    payload_less: !has_payload(m, w.msg),
                }
            })
            .collect(),
        discarded_duplicate: matches!(l.cause, Cause::Discard { .. }),
        payload_less: match l.cause {
            Cause::Recv { code, .. } => !has_payload(m, m.wire(code).msg),
            _ => false,
        },
    };
    (step, known.then_some(trigger))
}

/// The counterexample of a concrete path from the initial state: each step's label and the
/// state after it.
pub(crate) fn from_path(m: &Model, path: &[(Label, State)]) -> Result<Counterexample, VerifyError> {
    let mut cur = m.initial();
    let mut steps = vec![];
    let mut replay = Replay::default();
    for &(l, s2) in path {
        let (step, replayed) = path_step(m, &l, &cur, &s2);
        if let Some(trigger) = replayed {
            replay.steps.push(ReplayStep {
                t_s: replay.steps.len() as f64,
                module: step.module.clone(),
                trigger,
            });
        }
        steps.push(step);
        cur = s2;
    }
    Ok(Counterexample {
        steps,
        last_state: describe_state(m, &cur),
        replay,
    })
}

fn trigger_text(t: &TriggerRecord, payload_less: bool) -> String {
    match t {
        TriggerRecord::Receive {
            message,
            from,
            payload,
        } => format!(
            "receives {} from {from}",
            message_text(message, *payload, payload_less)
        ),
        TriggerRecord::Timeout(x) => format!("time-out {x}"),
        TriggerRecord::Supervisor {
            event, manoeuvre, ..
        } => {
            if manoeuvre.is_empty() {
                format!("supervisor {event:?}")
            } else {
                format!("supervisor {event:?} ({manoeuvre})")
            }
        }
        TriggerRecord::Operator(o) => format!("operator {o}"),
        TriggerRecord::Condition(c) => format!("condition {c}"),
        TriggerRecord::Lost { from } => format!("{from} lost"),
    }
}

impl fmt::Display for Counterexample {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (k, s) in self.steps.iter().enumerate() {
            if s.discarded_duplicate {
                let from = match &s.trigger {
                    TriggerRecord::Receive { from, .. } => from.as_str(),
                    _ => "?",
                };
                writeln!(
                    f,
                    "  {:>3}. {}: discards a duplicate from {from} (duplicate filter)",
                    k + 1,
                    s.module
                )?;
                continue;
            }
            let what = if s.fired {
                format!("{} -> {}", s.from, s.to)
            } else {
                format!("{} (ignored)", s.from)
            };
            write!(
                f,
                "  {:>3}. {}: {what} on {}",
                k + 1,
                s.module,
                trigger_text(&s.trigger, s.payload_less)
            )?;
            let sent: Vec<String> = s
                .sent
                .iter()
                .map(|x| {
                    let fate = match x.fate {
                        Fate::Queued => "",
                        Fate::Lost => " LOST",
                        Fate::Duplicated => " DUPLICATED",
                        Fate::Overflow => " DROPPED (channel full)",
                        Fate::NoReceiver => " DROPPED (no receiver)",
                    };
                    format!(
                        "{} -> {}{fate}",
                        message_text(&x.message, x.payload, x.payload_less),
                        x.to
                    )
                })
                .collect();
            if !sent.is_empty() {
                write!(f, "; sends {}", sent.join(", "))?;
            }
            writeln!(f)?;
        }
        writeln!(f, "  state reached:")?;
        for l in &self.last_state {
            writeln!(f, "    {l}")?;
        }
        Ok(())
    }
}

impl Counterexample {
    /// The replay as pretty RON.
    pub fn replay_ron(&self) -> String {
        crate::ronfile::to_string(&self.replay).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A step of the duplicate filter reads as a discard, naming the sender, and has no
    /// replay step of its own.
    #[test]
    fn a_discarded_copy_reads_as_such() {
        let c = Counterexample {
            steps: vec![CexStep {
                module: "stationary".into(),
                from: "Blocked".into(),
                to: "Blocked".into(),
                trigger: TriggerRecord::Receive {
                    message: DUPLICATE_COPY.into(),
                    from: "moving1".into(),
                    payload: 0,
                },
                fired: false,
                sent: vec![],
                discarded_duplicate: true,
                payload_less: false,
            }],
            last_state: vec![],
            replay: Replay::default(),
        };
        let text = c.to_string();
        assert!(
            text.contains("1. stationary: discards a duplicate from moving1 (duplicate filter)"),
            "{text}"
        );
        let json = serde_json::to_string(&c.steps[0]).unwrap();
        assert!(json.contains("\"discarded_duplicate\":true"), "{json}");
        let mut plain = c.steps[0].clone();
        plain.discarded_duplicate = false;
        assert!(!serde_json::to_string(&plain).unwrap().contains("discarded"));
    }
}
