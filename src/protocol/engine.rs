//! The protocol runtime: one automaton instance per module, on the simulation clock.
//!
//! The host (the simulation loop) owns the network and the supervisors. Every step it hands the
//! engine what arrived and happened, and gets back the messages to send and the manoeuvre
//! commands to apply. Event order within [`Engine::step`] at time `t`, all deterministic:
//! 1. expired timers, in (instance, timer id) order;
//! 2. delivered messages, in the order given (the network's delivery order);
//! 3. supervisor events, in the order given;
//! 4. operator commands, in the order given;
//! 5. conditions: per instance, the `Condition` triggers of its current state in file order;
//!    the first that the host reports true fires (at most one condition per instance per step).
//!
//! Every event is traced ([`TraceEntry`]): transitions with what they sent and commanded, and
//! ignored events. The host reports network drops with [`Engine::record_send`].

use super::format::SupervisorKind;
use super::semantics::{Event, Instance, MAX_TIMERS, Output, Step, System, WireMessage};
use crate::network::{Delivery, DropReason, SendOutcome};
use crate::types::{ManoeuvreCommand, ModuleIndex, SupervisorEvent};
use serde::{Deserialize, Serialize};

/// The host's side of named conditions (manoeuvre vocabulary in the simulator).
pub trait Host {
    /// Does condition `name` hold for `module` now?
    fn condition(&self, module: ModuleIndex, name: &str) -> bool;
}

/// A host where no condition ever holds.
pub struct NoConditions;

impl Host for NoConditions {
    fn condition(&self, _: ModuleIndex, _: &str) -> bool {
        false
    }
}

/// What happened to the engine this step (inputs).
#[derive(Default)]
pub struct StepInput<'a> {
    /// Messages the network delivered, in delivery order.
    pub delivered: &'a [Delivery<WireMessage>],
    /// Supervisor events, per module.
    pub supervisor: &'a [(ModuleIndex, SupervisorEvent)],
    /// Operator commands, per module.
    pub operator: &'a [(ModuleIndex, String)],
}

/// A message to send.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outgoing {
    /// Sender module.
    pub from: ModuleIndex,
    /// Receiver module.
    pub to: ModuleIndex,
    /// The message.
    pub msg: WireMessage,
}

/// What the engine wants done (outputs); cleared at the start of each step.
#[derive(Default, Debug)]
pub struct StepOutput {
    /// Messages to hand to the network, in order.
    pub sends: Vec<Outgoing>,
    /// Manoeuvre commands, in order.
    pub commands: Vec<(ModuleIndex, ManoeuvreCommand)>,
}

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
    },
    /// An operator command.
    Operator(String),
    /// A condition held.
    Condition(String),
}

impl TriggerRecord {
    /// The readable form of event `ev` offered to instance `i` of `sys` (names instead of
    /// ids; a module index without a name shows as `#m`).
    pub fn of(sys: &System, i: usize, ev: &Event) -> TriggerRecord {
        let a = sys.automaton(i);
        match *ev {
            Event::Receive { msg, from, payload } => TriggerRecord::Receive {
                message: a.messages[msg as usize].0.clone(),
                from: sys
                    .modules
                    .get(from as usize)
                    .cloned()
                    .unwrap_or_else(|| format!("#{from}")),
                payload,
            },
            Event::Timeout(t) => TriggerRecord::Timeout(a.timers[t as usize].0.clone()),
            Event::Supervisor { kind, manoeuvre } => TriggerRecord::Supervisor {
                event: kind,
                manoeuvre: manoeuvre
                    .map(|m| a.manoeuvres[m as usize].clone())
                    .unwrap_or_default(),
            },
            Event::Operator(o) => TriggerRecord::Operator(a.operators[o as usize].clone()),
            Event::Condition(c) => TriggerRecord::Condition(a.conditions[c as usize].clone()),
        }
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

/// The protocol engine.
pub struct Engine {
    sys: System,
    insts: Vec<Instance>,
    deadlines: Vec<[f64; MAX_TIMERS]>,
    trace: Vec<TraceEntry>,
    conds: Vec<u8>,
}

fn kind_of(e: &SupervisorEvent) -> Option<(SupervisorKind, &str)> {
    match e {
        SupervisorEvent::Complete { manoeuvre } => Some((SupervisorKind::Complete, manoeuvre)),
        SupervisorEvent::Refused { manoeuvre, .. } => Some((SupervisorKind::Refused, manoeuvre)),
        SupervisorEvent::InvariantViolated { manoeuvre, .. } => {
            Some((SupervisorKind::InvariantViolated, manoeuvre))
        }
        SupervisorEvent::Switched { .. } => None,
    }
}

impl Engine {
    /// All instances in their initial state, no timer running.
    pub fn new(sys: System) -> Self {
        let insts = sys.initial();
        let n = insts.len();
        Self {
            sys,
            insts,
            deadlines: vec![[f64::INFINITY; MAX_TIMERS]; n],
            trace: Vec::new(),
            conds: Vec::new(),
        }
    }

    /// The bound system.
    pub fn system(&self) -> &System {
        &self.sys
    }

    /// Current instance states (instance order).
    pub fn instances(&self) -> &[Instance] {
        &self.insts
    }

    /// Name of the current state of the instance on `module`.
    pub fn state_of(&self, module: ModuleIndex) -> Option<&str> {
        let i = self.sys.instance_of_module(u8::try_from(module).ok()?)?;
        Some(&self.sys.automaton(i).states[self.insts[i].state as usize])
    }

    /// Value of variable `var` of the instance on `module`.
    pub fn var_of(&self, module: ModuleIndex, var: &str) -> Option<i8> {
        let i = self.sys.instance_of_module(u8::try_from(module).ok()?)?;
        let v = self.sys.automaton(i).var_id(var)?;
        Some(self.insts[i].vars[v as usize])
    }

    /// The trace so far.
    pub fn trace(&self) -> &[TraceEntry] {
        &self.trace
    }

    /// Take the trace (leaves it empty).
    pub fn take_trace(&mut self) -> Vec<TraceEntry> {
        std::mem::take(&mut self.trace)
    }

    /// Name of a global message id.
    pub fn message_name(&self, w: WireMessage) -> &str {
        self.sys
            .messages
            .get(w.msg as usize)
            .map(String::as_str)
            .unwrap_or("?")
    }

    /// Record what the network did with a send (drops and duplicates are traced).
    pub fn record_send(&mut self, t_s: f64, o: &Outgoing, outcome: SendOutcome) {
        let event = match outcome {
            SendOutcome::Dropped(reason) => TraceEvent::Dropped {
                to: self.module_name(o.to),
                message: self.message_name(o.msg).to_string(),
                payload: o.msg.payload,
                reason,
            },
            SendOutcome::Queued { copies } if copies > 1 => TraceEvent::Duplicated {
                to: self.module_name(o.to),
                message: self.message_name(o.msg).to_string(),
                payload: o.msg.payload,
            },
            SendOutcome::Queued { .. } => return,
        };
        let Some(i) = u8::try_from(o.from)
            .ok()
            .and_then(|m| self.sys.instance_of_module(m))
        else {
            return;
        };
        self.trace.push(TraceEntry {
            t_s,
            module: self.module_name(o.from),
            automaton: self.sys.automaton(i).name.clone(),
            event,
        });
    }

    fn module_name(&self, m: ModuleIndex) -> String {
        self.sys
            .modules
            .get(m)
            .cloned()
            .unwrap_or_else(|| format!("#{m}"))
    }

    fn record(&self, i: usize, ev: &Event) -> TriggerRecord {
        TriggerRecord::of(&self.sys, i, ev)
    }

    /// Offer one event to instance `i` at `t_s`, apply it, trace it, and emit its effects.
    /// `trigger` overrides the traced trigger (for events unknown to the automaton).
    fn offer(&mut self, t_s: f64, i: usize, ev: &Event, out: &mut StepOutput) -> Step {
        let before = self.insts[i];
        let step = self.sys.fire(i, &before, ev);
        let a = self.sys.automaton(i);
        let module = self.sys.instances[i].module as usize;
        let trigger = self.record(i, ev);
        self.insts[i] = step.next;
        let Some(_) = step.transition else {
            self.trace.push(TraceEntry {
                t_s,
                module: self.module_name(module),
                automaton: a.name.clone(),
                event: TraceEvent::Ignored {
                    state: a.states[before.state as usize].clone(),
                    trigger,
                },
            });
            return step;
        };
        let mut sent = vec![];
        let mut commands = vec![];
        for (to, w) in self.sys.sends(i, &step.outputs) {
            sent.push(SentRecord {
                to: self.module_name(to as usize),
                message: self.sys.messages[w.msg as usize].clone(),
                payload: w.payload,
            });
            out.sends.push(Outgoing {
                from: module,
                to: to as usize,
                msg: w,
            });
        }
        for o in step.outputs.as_slice() {
            match *o {
                Output::StartTimer(t) => {
                    self.deadlines[i][t as usize] = t_s + a.timers[t as usize].1
                }
                Output::CancelTimer(t) => self.deadlines[i][t as usize] = f64::INFINITY,
                Output::Command {
                    manoeuvre,
                    target,
                    offset,
                } => {
                    let offset = offset.map(|k| match &a.offsets[k as usize] {
                        super::semantics::Offset::Fixed(v) => *v,
                        super::semantics::Offset::Param(p) => {
                            self.sys.instances[i].offsets[*p as usize]
                        }
                    });
                    let cmd = ManoeuvreCommand {
                        manoeuvre: a.manoeuvres[manoeuvre as usize].clone(),
                        target: target.map(|m| self.module_name(m as usize)),
                        offset,
                    };
                    commands.push(cmd.clone());
                    out.commands.push((module, cmd));
                }
                _ => {}
            }
        }
        self.trace.push(TraceEntry {
            t_s,
            module: self.module_name(module),
            automaton: a.name.clone(),
            event: TraceEvent::Transition {
                from: a.states[before.state as usize].clone(),
                to: a.states[step.next.state as usize].clone(),
                trigger,
                sent,
                commands,
            },
        });
        step
    }

    /// Advance to time `t_s` (s): process `input` and conditions in the documented order, fill
    /// `out` (cleared first).
    pub fn step(&mut self, t_s: f64, input: &StepInput, host: &dyn Host, out: &mut StepOutput) {
        out.sends.clear();
        out.commands.clear();
        // 1. timers
        for i in 0..self.insts.len() {
            for t in 0..self.sys.automaton(i).timers.len() {
                if self.insts[i].running & (1 << t) != 0 && self.deadlines[i][t] <= t_s {
                    self.deadlines[i][t] = f64::INFINITY;
                    self.offer(t_s, i, &Event::Timeout(t as u8), out);
                }
            }
        }
        // 2. messages
        for d in input.delivered {
            let (Ok(to), Ok(from)) = (u8::try_from(d.to), u8::try_from(d.from)) else {
                continue;
            };
            let Some(i) = self.sys.instance_of_module(to) else {
                continue;
            };
            match self.sys.receive_event(i, from, d.payload) {
                Some(ev) => {
                    self.offer(t_s, i, &ev, out);
                }
                None => {
                    let a = self.sys.automaton(i);
                    self.trace.push(TraceEntry {
                        t_s,
                        module: self.module_name(d.to),
                        automaton: a.name.clone(),
                        event: TraceEvent::Ignored {
                            state: a.states[self.insts[i].state as usize].clone(),
                            trigger: TriggerRecord::Receive {
                                message: self.message_name(d.payload).to_string(),
                                from: self.module_name(d.from),
                                payload: d.payload.payload,
                            },
                        },
                    });
                }
            }
        }
        // 3. supervisor events
        for (m, e) in input.supervisor {
            let Some((kind, name)) = kind_of(e) else {
                continue;
            };
            let Some(i) = u8::try_from(*m)
                .ok()
                .and_then(|m| self.sys.instance_of_module(m))
            else {
                continue;
            };
            let ev = Event::Supervisor {
                kind,
                manoeuvre: self.sys.automaton(i).manoeuvre_id(name),
            };
            self.offer(t_s, i, &ev, out);
        }
        // 4. operator commands
        for (m, name) in input.operator {
            let Some(i) = u8::try_from(*m)
                .ok()
                .and_then(|m| self.sys.instance_of_module(m))
            else {
                continue;
            };
            match self.sys.automaton(i).operator_id(name) {
                Some(o) => {
                    self.offer(t_s, i, &Event::Operator(o), out);
                }
                None => {
                    let a = self.sys.automaton(i);
                    self.trace.push(TraceEntry {
                        t_s,
                        module: self.module_name(*m),
                        automaton: a.name.clone(),
                        event: TraceEvent::Ignored {
                            state: a.states[self.insts[i].state as usize].clone(),
                            trigger: TriggerRecord::Operator(name.clone()),
                        },
                    });
                }
            }
        }
        // 5. conditions
        for i in 0..self.insts.len() {
            let a = self.sys.automaton(i);
            self.conds.clear();
            for &ti in &a.by_state[self.insts[i].state as usize] {
                if let super::semantics::Trig::Condition(c) = a.transitions[ti as usize].trigger
                    && !self.conds.contains(&c)
                {
                    self.conds.push(c);
                }
            }
            let module = self.sys.instances[i].module as usize;
            let hit = self.conds.iter().copied().find(|&c| {
                host.condition(module, &a.conditions[c as usize])
                    && a.enabled(
                        &self.sys.instances[i].binding,
                        &self.insts[i],
                        &Event::Condition(c),
                    )
                    .is_some()
            });
            if let Some(c) = hit {
                self.offer(t_s, i, &Event::Condition(c), out);
            }
        }
    }

    /// Apply one replay step directly (no network, no timer check: a replayed `Timeout` of a
    /// running timer fires; of a stopped timer it is ignored). Outputs go to `out` (cleared).
    pub fn replay_step(
        &mut self,
        index: usize,
        s: &ReplayStep,
        out: &mut StepOutput,
    ) -> Result<(), ReplayError> {
        out.sends.clear();
        out.commands.clear();
        let merr = || ReplayError::Module {
            step: index,
            module: s.module.clone(),
        };
        let m = self
            .sys
            .modules
            .iter()
            .position(|x| x == &s.module)
            .ok_or_else(merr)?;
        let i = self.sys.instance_of_module(m as u8).ok_or_else(merr)?;
        let a = self.sys.automaton(i);
        let nerr = |what, name: &str| ReplayError::Name {
            step: index,
            module: s.module.clone(),
            what,
            name: name.to_string(),
        };
        let ev = match &s.trigger {
            TriggerRecord::Receive {
                message,
                from,
                payload,
            } => {
                let msg = a
                    .message_id(message)
                    .ok_or_else(|| nerr("message", message))?;
                let f = self
                    .sys
                    .modules
                    .iter()
                    .position(|x| x == from)
                    .ok_or_else(|| nerr("module", from))?;
                Event::Receive {
                    msg,
                    from: f as u8,
                    payload: *payload,
                }
            }
            TriggerRecord::Timeout(t) => {
                Event::Timeout(a.timer_id(t).ok_or_else(|| nerr("timer", t))?)
            }
            TriggerRecord::Supervisor { event, manoeuvre } => Event::Supervisor {
                kind: *event,
                manoeuvre: a.manoeuvre_id(manoeuvre),
            },
            TriggerRecord::Operator(o) => Event::Operator(
                a.operator_id(o)
                    .ok_or_else(|| nerr("operator command", o))?,
            ),
            TriggerRecord::Condition(c) => {
                Event::Condition(a.condition_id(c).ok_or_else(|| nerr("condition", c))?)
            }
        };
        if let Event::Timeout(t) = ev {
            self.deadlines[i][t as usize] = f64::INFINITY;
        }
        self.offer(s.t_s, i, &ev, out);
        Ok(())
    }

    /// Replay a whole run, returning the trace it produces (sends are not delivered: a replay
    /// lists deliveries explicitly as `Receive` steps).
    pub fn replay(sys: System, replay: &Replay) -> Result<Vec<TraceEntry>, ReplayError> {
        let mut e = Engine::new(sys);
        let mut out = StepOutput::default();
        for (k, s) in replay.steps.iter().enumerate() {
            e.replay_step(k, s, &mut out)?;
        }
        Ok(e.take_trace())
    }
}
