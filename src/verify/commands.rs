//! `commands_accepted`: the supervisor's transition table, known to `validate` and `check`.
//!
//! The checker's automata command manoeuvres by name; the supervisor refuses a command whose
//! (running kind, commanded kind) pair is not a `Command` row of
//! [`TRANSITIONS`](crate::manoeuvre::transitions::TRANSITIONS). This module tracks, per
//! instance, the manoeuvre its supervisor runs (a *tracker*): the initial manoeuvre (`dp`, as
//! a scenario's `startup: DpAtStart`, or `--initial-manoeuvre`), every accepted `Command`, a
//! completion (the spec's `next`) and an invariant failure (back to `dp`). The rules:
//!
//! - a command for the manoeuvre already running is accepted and changes nothing (the
//!   supervisor treats it so);
//! - a command the table allows is accepted, or (if the spec has pre-conditions) refused by
//!   them: both are followed;
//! - a command the table refuses is a **finding** unless the state the transition enters
//!   handles `Supervisor(event: Refused)` for it (the protocol then reacts to the refusal);
//! - a refused command the entered state handles is *pending*: the instance's next step is
//!   that `Refused` event (the supervisor raises it in the same control step);
//! - a `Supervisor(Complete | InvariantViolated, manoeuvre: M)` step happens only while M
//!   runs (and M terminates / has invariants); `Refused` only while a refusal is pending;
//! - the running manoeuvre may also complete or fail its invariant while the automaton is in
//!   a state that does not handle that event (a silent step of the tracker).
//!
//! Two analyses use these rules. [`analyse_automaton`] runs them on one automaton alone, every
//! transition enabled (guards, messages and the peers ignored): an over-approximation. If it
//! finds no refused command, none can happen in any system (`check` then says so without a
//! search); a command it finds refused for *every* manoeuvre that can run when it fires is
//! refused whenever it fires (`validate` warns). [`search`] runs them on the checked system
//! (the product of the model with one tracker per instance, unreduced, breadth first) and
//! gives the shortest path to a refused command: the `commands_accepted` counterexample.

use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::path::Path;

use crate::manoeuvre::ManoeuvreLibrary;
use crate::manoeuvre::transitions::{CauseKind, transition_allowed};
use crate::protocol::format::SupervisorKind;
use crate::protocol::semantics::{
    Act, Compiled, CompiledTrigger, Event, MAX_STATES, ManoeuvreId, StateId,
};
use crate::types::ManoeuvreKind;

use super::VerifyError;
use super::model::{Cause, Label, MAX_INST, Model, State};

/// What the table check needs of one manoeuvre spec.
#[derive(Clone, Debug, PartialEq)]
pub struct SpecFacts {
    /// Spec name (what automata command).
    pub name: String,
    /// Its kind (what the table is about).
    pub kind: ManoeuvreKind,
    /// Index of its `next` spec.
    pub next: Option<usize>,
    /// It has pre-conditions (a command the table allows may still be refused).
    pub refusable: bool,
    /// It has invariants (it may fall back to `dp`).
    pub invariants: bool,
    /// It has a termination condition (it may complete).
    pub terminates: bool,
}

/// The manoeuvre specs the automata may command, and the one every supervisor starts in.
#[derive(Clone, Debug, PartialEq)]
pub struct Facts {
    /// The specs, by index.
    pub specs: Vec<SpecFacts>,
    /// Index of `dp` (the invariant fallback).
    pub dp: usize,
    /// Index of the initial manoeuvre.
    pub initial: usize,
}

const NONE: u8 = u8::MAX;

impl Facts {
    /// The facts of a library (`initial`: the name of the start manoeuvre, default `dp`).
    pub fn of_libraries(
        libs: &[&ManoeuvreLibrary],
        initial: Option<&str>,
    ) -> Result<Facts, String> {
        let mut specs: Vec<(SpecFacts, Option<String>)> = vec![];
        for lib in libs {
            for c in lib.specs() {
                let f = SpecFacts {
                    name: c.spec.name.clone(),
                    kind: c.spec.kind,
                    next: None,
                    refusable: !c.spec.pre_conditions.is_empty(),
                    invariants: !c.spec.invariants.is_empty(),
                    terminates: c.termination.is_some(),
                };
                let next = c.spec.next.clone();
                match specs.iter_mut().find(|(s, _)| s.name == f.name) {
                    Some(slot) => *slot = (f, next),
                    None => specs.push((f, next)),
                }
            }
        }
        let names: Vec<String> = specs.iter().map(|(s, _)| s.name.clone()).collect();
        let index = |n: &str| names.iter().position(|x| x == n);
        let mut out = vec![];
        for (mut s, next) in specs {
            s.next = next.as_deref().and_then(index);
            out.push(s);
        }
        let dp = index("dp").ok_or("the manoeuvre library has no `dp`")?;
        let initial = match initial {
            None => dp,
            Some(n) => index(n).ok_or_else(|| {
                format!(
                    "initial manoeuvre `{n}` is not a manoeuvre spec (known: {})",
                    names.join(", ")
                )
            })?,
        };
        if out.len() >= NONE as usize {
            return Err("more than 254 manoeuvre specs".into());
        }
        Ok(Facts {
            specs: out,
            dp,
            initial,
        })
    }

    /// The shipped specs (`automata/manoeuvres/`), overridden and extended by the specs of
    /// `dir` (a scenario's `manoeuvres: Dir(..)`, `--manoeuvre-dir`).
    pub fn load(dir: Option<&Path>, initial: Option<&str>) -> Result<Facts, VerifyError> {
        let builtin = crate::manoeuvre::library::builtin()
            .map_err(|e| VerifyError::Limit(super::Limit::Manoeuvres(e.to_string())))?;
        let extra = match dir {
            None => None,
            Some(d) => Some(
                ManoeuvreLibrary::load_dir(d)
                    .map_err(|e| VerifyError::Limit(super::Limit::Manoeuvres(e.to_string())))?,
            ),
        };
        let mut libs = vec![&builtin];
        if let Some(e) = &extra {
            libs.push(e);
        }
        Facts::of_libraries(&libs, initial)
            .map_err(|e| VerifyError::Limit(super::Limit::Manoeuvres(e)))
    }

    fn allowed(&self, from: u8, to: u8) -> bool {
        transition_allowed(
            self.specs[from as usize].kind,
            self.specs[to as usize].kind,
            CauseKind::Command,
        )
    }
}

/// One instance's supervisor, as far as the table check follows it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Tracker {
    /// The running spec.
    pub cur: u8,
    /// A refused command whose `Refused` event is due next ([`u8::MAX`]: none).
    pub pending: u8,
}

/// One automaton, bound to the facts: its manoeuvre ids mapped to spec indices.
#[derive(Clone, Debug)]
pub struct AutomatonFacts {
    map: Vec<u8>,
}

impl AutomatonFacts {
    /// Map `a`'s manoeuvre names to `facts` (a name the facts lack is never matched).
    pub fn new(a: &Compiled, facts: &Facts) -> AutomatonFacts {
        AutomatonFacts {
            map: a
                .manoeuvres
                .iter()
                .map(|n| {
                    facts
                        .specs
                        .iter()
                        .position(|s| &s.name == n)
                        .map_or(NONE, |i| i as u8)
                })
                .collect(),
        }
    }
}

/// A command the table refuses and the entered state does not handle.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RefusedCommand {
    /// The transition (index into the automaton's transitions).
    pub transition: u16,
    /// The state it fired in.
    pub state: StateId,
    /// Index of the command among the transition's actions.
    pub action: usize,
    /// The running spec.
    pub running: u8,
    /// The commanded spec.
    pub commanded: u8,
}

impl RefusedCommand {
    /// A readable account.
    pub fn describe(&self, a: &Compiled, facts: &Facts) -> String {
        let t = &a.transitions[self.transition as usize];
        let to = t.to.unwrap_or(self.state);
        let (r, c) = (
            &facts.specs[self.running as usize],
            &facts.specs[self.commanded as usize],
        );
        format!(
            "in state `{}`, transition #{} commands `{}` while `{}` runs: {} -> {} by command \
             is not in the supervisor's transition table (`flotilla dot --manoeuvres`), and \
             state `{}` does not handle Supervisor(event: Refused, manoeuvre: \"{}\")",
            a.states[self.state.index()],
            self.transition,
            c.name,
            r.name,
            r.kind.name(),
            c.kind.name(),
            a.states[to.index()],
            c.name
        )
    }
}

fn handles(
    a: &Compiled,
    af: &AutomatonFacts,
    state: StateId,
    kind: SupervisorKind,
    spec: u8,
) -> bool {
    a.by_state
        .get(state.index())
        .into_iter()
        .flatten()
        .any(|&ti| match a.transitions[ti as usize].trigger {
            CompiledTrigger::Supervisor { kind: k, manoeuvre } => {
                k == kind && manoeuvre.is_none_or(|m| af.map[m.index()] == spec)
            }
            _ => false,
        })
}

/// The event of a step, as far as the tracker cares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepEvent {
    /// A supervisor event (its manoeuvre as the automaton's local id, `None`: any).
    Supervisor(SupervisorKind, Option<ManoeuvreId>),
    /// Anything else (a message, a time-out, an operator command, a condition, a discard).
    Other,
}

impl StepEvent {
    fn of(ev: &Event) -> StepEvent {
        match *ev {
            Event::Supervisor { kind, manoeuvre } => StepEvent::Supervisor(kind, manoeuvre),
            _ => StepEvent::Other,
        }
    }
}

/// One step of an instance on its tracker: the trackers after it (none: the step cannot
/// happen with this tracker) and the refused commands it issues. `on_command(action, running,
/// allowed)` is called for every command with the manoeuvre running when it is issued.
#[allow(clippy::too_many_arguments)]
pub fn step(
    facts: &Facts,
    a: &Compiled,
    af: &AutomatonFacts,
    t: Tracker,
    state: StateId,
    ev: StepEvent,
    transition: Option<u16>,
    out: &mut Vec<Tracker>,
    refused: &mut Vec<RefusedCommand>,
    on_command: &mut dyn FnMut(usize, u8, bool),
) {
    let spec_of =
        |m: Option<ManoeuvreId>| m.map(|m| af.map.get(m.index()).copied().unwrap_or(NONE));
    let matches = |m: Option<ManoeuvreId>, s: u8| spec_of(m).is_none_or(|x| x == s);
    let base = if t.pending != NONE {
        match ev {
            StepEvent::Supervisor(SupervisorKind::Refused, m) if matches(m, t.pending) => Tracker {
                cur: t.cur,
                pending: NONE,
            },
            _ => return,
        }
    } else {
        let cur = &facts.specs[t.cur as usize];
        match ev {
            StepEvent::Supervisor(SupervisorKind::Complete, m) => {
                if !matches(m, t.cur) || !cur.terminates {
                    return;
                }
                Tracker {
                    cur: cur.next.map_or(t.cur, |n| n as u8),
                    pending: NONE,
                }
            }
            StepEvent::Supervisor(SupervisorKind::InvariantViolated, m) => {
                if !matches(m, t.cur) || !cur.invariants {
                    return;
                }
                Tracker {
                    cur: facts.dp as u8,
                    pending: NONE,
                }
            }
            StepEvent::Supervisor(SupervisorKind::Refused, _) => return,
            // the contract monitor (issue 23) raises it only while M runs, and changes nothing
            StepEvent::Supervisor(SupervisorKind::ContractExceeded, m) => {
                if !matches(m, t.cur) {
                    return;
                }
                t
            }
            StepEvent::Other => t,
        }
    };
    let start = out.len();
    out.push(base);
    let Some(ti) = transition else { return };
    let tr = &a.transitions[ti as usize];
    let dest = tr.to.unwrap_or(state);
    let mut next = vec![];
    for (k, act) in tr.actions.iter().enumerate() {
        let Act::Command {
            manoeuvre, offset, ..
        } = *act
        else {
            continue;
        };
        let x = af.map.get(manoeuvre.index()).copied().unwrap_or(NONE);
        if x == NONE {
            continue;
        }
        next.clear();
        for &b in &out[start..] {
            // the running spec again, without a new offset: accepted, nothing changes (the
            // supervisor's rule; the target is taken to be the same)
            let again = b.cur == x && offset.is_none();
            on_command(k, b.cur, again || facts.allowed(b.cur, x));
            if again {
                next.push(b);
                continue;
            }
            let handled = handles(a, af, dest, SupervisorKind::Refused, x);
            if facts.allowed(b.cur, x) {
                next.push(Tracker {
                    cur: x,
                    pending: NONE,
                });
                if facts.specs[x as usize].refusable {
                    next.push(Tracker {
                        cur: b.cur,
                        pending: if handled { x } else { NONE },
                    });
                }
            } else {
                if !handled {
                    refused.push(RefusedCommand {
                        transition: ti,
                        state,
                        action: k,
                        running: b.cur,
                        commanded: x,
                    });
                }
                next.push(Tracker {
                    cur: b.cur,
                    pending: if handled { x } else { NONE },
                });
            }
        }
        out.truncate(start);
        for b in &next {
            if !out[start..].contains(b) {
                out.push(*b);
            }
        }
    }
}

/// The silent steps of a tracker in `state`: the running manoeuvre completes (to its `next`)
/// or fails its invariant (to `dp`) while the state does not handle that event.
pub fn silent(
    facts: &Facts,
    a: &Compiled,
    af: &AutomatonFacts,
    t: Tracker,
    state: StateId,
    out: &mut Vec<Tracker>,
) {
    if t.pending != NONE {
        return;
    }
    let s = &facts.specs[t.cur as usize];
    if s.terminates
        && let Some(n) = s.next
        && n as u8 != t.cur
        && !handles(a, af, state, SupervisorKind::Complete, t.cur)
    {
        out.push(Tracker {
            cur: n as u8,
            pending: NONE,
        });
    }
    if s.invariants
        && t.cur != facts.dp as u8
        && !handles(a, af, state, SupervisorKind::InvariantViolated, t.cur)
    {
        out.push(Tracker {
            cur: facts.dp as u8,
            pending: NONE,
        });
    }
}

/// What [`analyse_automaton`] found about one command action.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CommandVerdict {
    /// Transition index.
    pub transition: u16,
    /// Action index within it.
    pub action: usize,
    /// Spec indices that may run when it is issued.
    pub running: Vec<u8>,
    /// Of those, the ones the table refuses it from.
    pub refused_from: Vec<u8>,
}

/// The per-automaton over-approximation (every transition enabled in its states, guards and
/// peers ignored): every command with the manoeuvres that may run when it is issued, and every
/// refused command that the entered state does not handle.
pub fn analyse_automaton(
    facts: &Facts,
    a: &Compiled,
) -> (Vec<CommandVerdict>, Vec<RefusedCommand>) {
    let af = AutomatonFacts::new(a, facts);
    let mut seen: HashMap<(StateId, Tracker), ()> = HashMap::new();
    let init = (
        a.initial,
        Tracker {
            cur: facts.initial as u8,
            pending: NONE,
        },
    );
    let mut queue = vec![init];
    seen.insert(init, ());
    let mut verdicts: Vec<CommandVerdict> = vec![];
    let mut refused: Vec<RefusedCommand> = vec![];
    let mut out = vec![];
    let mut scratch = vec![];
    while let Some((s, t)) = queue.pop() {
        let mut succ: Vec<(StateId, Tracker)> = vec![];
        out.clear();
        silent(facts, a, &af, t, s, &mut out);
        succ.extend(out.iter().map(|&x| (s, x)));
        for &ti in a.by_state.get(s.index()).into_iter().flatten() {
            let tr = &a.transitions[ti as usize];
            let ev = match tr.trigger {
                CompiledTrigger::Supervisor { kind, manoeuvre } => {
                    StepEvent::Supervisor(kind, manoeuvre)
                }
                _ => StepEvent::Other,
            };
            out.clear();
            scratch.clear();
            step(
                facts,
                a,
                &af,
                t,
                s,
                ev,
                Some(ti),
                &mut out,
                &mut scratch,
                &mut |k, running, allowed| {
                    let v = match verdicts
                        .iter_mut()
                        .find(|v| v.transition == ti && v.action == k)
                    {
                        Some(v) => v,
                        None => {
                            verdicts.push(CommandVerdict {
                                transition: ti,
                                action: k,
                                running: vec![],
                                refused_from: vec![],
                            });
                            verdicts.last_mut().expect("just pushed")
                        }
                    };
                    if !v.running.contains(&running) {
                        v.running.push(running);
                    }
                    if !allowed && !v.refused_from.contains(&running) {
                        v.refused_from.push(running);
                    }
                },
            );
            for r in scratch.drain(..) {
                if !refused.contains(&r) {
                    refused.push(r);
                }
            }
            let to = tr.to.unwrap_or(s);
            succ.extend(out.iter().map(|&x| (to, x)));
        }
        for x in succ {
            if x.0.index() < MAX_STATES && seen.insert(x, ()).is_none() {
                queue.push(x);
            }
        }
    }
    verdicts.sort_by_key(|v| (v.transition, v.action));
    refused.sort_by_key(|r| (r.transition, r.action, r.running));
    (verdicts, refused)
}

/// The result of [`search`].
#[derive(Clone, Debug)]
pub enum SearchResult {
    /// No reachable step issues a refused command (`states`: product states explored).
    Holds {
        /// Product states.
        states: usize,
    },
    /// The shortest path to a refused command: the model's steps (the trackers' silent steps
    /// left out) and what was refused, by which instance.
    Refused {
        /// (label, state after) from the initial state; the last step issues the command.
        path: Vec<(Label, State)>,
        /// The instance.
        inst: usize,
        /// What.
        refused: RefusedCommand,
    },
    /// The product grew past `cap` states before either was decided.
    Stopped {
        /// The cap.
        cap: usize,
    },
}

#[derive(Clone, Copy, PartialEq, Eq)]
struct Key {
    s: State,
    t: [Tracker; MAX_INST],
    n_inst: u8,
    n_ch: u8,
}

impl Hash for Key {
    fn hash<H: Hasher>(&self, h: &mut H) {
        for i in 0..self.n_inst as usize {
            self.s.inst[i].hash(h);
            self.t[i].hash(h);
        }
        for c in &self.s.ch[..self.n_ch as usize] {
            c.len.hash(h);
            c.items.hash(h);
        }
    }
}

/// Search the product of the model with one tracker per instance for a refused command,
/// breadth first (shortest counterexample), up to `cap` product states.
pub fn search(m: &Model, facts: &Facts, cap: usize) -> Result<SearchResult, VerifyError> {
    let afs: Vec<AutomatonFacts> = m
        .sys
        .automata
        .iter()
        .map(|a| AutomatonFacts::new(a, facts))
        .collect();
    let n = m.n_inst;
    let init = Key {
        s: m.initial(),
        t: [Tracker {
            cur: facts.initial as u8,
            pending: NONE,
        }; MAX_INST],
        n_inst: n as u8,
        n_ch: m.chans.len() as u8,
    };
    let mut index: HashMap<Key, u32> = HashMap::new();
    let mut nodes: Vec<Key> = vec![init];
    // parent and the model step that led here (`None`: a tracker's silent step)
    let mut parent: Vec<(u32, Option<Label>)> = vec![(0, None)];
    index.insert(init, 0);
    let mut evs = vec![];
    let mut succ: Vec<(Label, State)> = vec![];
    let mut outs = vec![];
    let mut refused = vec![];
    let mut head = 0usize;
    while head < nodes.len() {
        let k = nodes[head];
        let id = head as u32;
        head += 1;
        for i in 0..n {
            let a = m.sys.automaton(i);
            let ai = m.sys.instances[i].automaton;
            outs.clear();
            silent(facts, a, &afs[ai], k.t[i], k.s.inst[i].state, &mut outs);
            for &t in &outs {
                let mut k2 = k;
                k2.t[i] = t;
                if !add(&mut index, &mut nodes, &mut parent, cap, k2, id, None) {
                    return Ok(SearchResult::Stopped { cap });
                }
            }
        }
        succ.clear();
        m.successors(&k.s, &mut evs, |l, s2| succ.push((*l, *s2)))?;
        for (l, s2) in &succ {
            let i = l.inst as usize;
            let a = m.sys.automaton(i);
            let ai = m.sys.instances[i].automaton;
            let ev = match l.cause {
                Cause::Spont(ev) => StepEvent::of(&ev),
                Cause::Recv { .. } | Cause::Discard { .. } => StepEvent::Other,
            };
            outs.clear();
            refused.clear();
            step(
                facts,
                a,
                &afs[ai],
                k.t[i],
                k.s.inst[i].state,
                ev,
                l.transition,
                &mut outs,
                &mut refused,
                &mut |_, _, _| {},
            );
            if let Some(r) = refused.first() {
                let mut path = vec![(*l, *s2)];
                let mut x = id;
                while x != 0 {
                    let (p, lab) = parent[x as usize];
                    if let Some(lab) = lab {
                        path.push((lab, nodes[x as usize].s));
                    }
                    x = p;
                }
                path.reverse();
                return Ok(SearchResult::Refused {
                    path,
                    inst: i,
                    refused: r.clone(),
                });
            }
            for &t in &outs {
                let mut k2 = k;
                k2.s = *s2;
                k2.t[i] = t;
                if !add(&mut index, &mut nodes, &mut parent, cap, k2, id, Some(*l)) {
                    return Ok(SearchResult::Stopped { cap });
                }
            }
        }
    }
    Ok(SearchResult::Holds {
        states: nodes.len(),
    })
}

/// Store a product state not seen yet (false: the cap is reached).
#[allow(clippy::too_many_arguments)]
fn add(
    index: &mut HashMap<Key, u32>,
    nodes: &mut Vec<Key>,
    parent: &mut Vec<(u32, Option<Label>)>,
    cap: usize,
    key: Key,
    from: u32,
    label: Option<Label>,
) -> bool {
    if index.contains_key(&key) {
        return true;
    }
    if nodes.len() >= cap {
        return false;
    }
    index.insert(key, nodes.len() as u32);
    nodes.push(key);
    parent.push((from, label));
    true
}
