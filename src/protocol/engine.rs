//! The fleet-wide protocol runtime: one [`ProtocolInstance`] per module, stepped together on
//! one clock. The simulator does not use it (each vessel's onboard stack holds its own
//! instance); it is the harness for scripted protocol tests and for replaying counterexamples.
//!
//! Within [`Engine::step`] at time `t` the phases come in the one order of
//! [`ProtocolInstance::step`] ([`Phase::ORDER`], the order the onboard stack uses), each phase
//! across all instances before the next: timers in (instance, timer id) order, deliveries and
//! lost modules in the order given (the network's delivery order), conditions per instance.
//!
//! Every event is traced ([`TraceEntry`]: the instances' records rendered by
//! [`render`](super::trace::render) as they are pushed, the engine's trace being a
//! `Vec<TraceEntry>` sink). The host reports network drops with [`Engine::record_send`]. The
//! engine names the instances' manoeuvre commands too ([`StepOutput::commands`]).

use std::sync::Arc;

// The runtime types live in `instance`, `message` and `trace`; re-exported here for the
// imports that name them through the engine.
pub use super::instance::{
    InstanceInputs, OperatorCommand, OperatorInput, Phase, ProtocolInstance, StepOutput,
};
pub use super::message::{NumberedMessage, Outgoing};
use super::semantics::{Event, Instance, System, WireMessage};
use crate::manoeuvre::ManoeuvreLibrary;
use crate::network::{Delivery, SendOutcome};
use crate::types::{ModuleId, SupervisorEvent};

pub use super::trace::{
    Replay, ReplayError, ReplayStep, SentRecord, TraceEntry, TraceEvent, TraceSink, TriggerRecord,
    supervisor_kind,
};

/// The host's side of named conditions (manoeuvre vocabulary in the simulator).
pub trait Host {
    /// Does condition `name` hold for `module` now?
    fn condition(&self, module: ModuleId, name: &str) -> bool;
}

/// A host where no condition ever holds.
pub struct NoConditions;

impl Host for NoConditions {
    fn condition(&self, _: ModuleId, _: &str) -> bool {
        false
    }
}

/// What happened to the engine this step (inputs).
#[derive(Default)]
pub struct StepInput<'a> {
    /// Messages the network delivered, in delivery order.
    pub delivered: &'a [Delivery<NumberedMessage>],
    /// Supervisor events, per module (specs of the engine's library).
    pub supervisor: &'a [(ModuleId, SupervisorEvent)],
    /// Operator commands, per module.
    pub operator: &'a [(ModuleId, String)],
    /// Modules the host's failure detector declared lost: (module told, module lost).
    pub lost: &'a [(ModuleId, ModuleId)],
}

/// The fleet-wide protocol engine.
pub struct Engine {
    sys: Arc<System>,
    insts: Vec<ProtocolInstance>,
    trace: Vec<TraceEntry>,
}

impl Engine {
    /// All instances in their initial state, no timer running. `library` is the modules'
    /// manoeuvre library: the supervisor events given to [`Engine::step`] name its specs
    /// (each instance maps them to its automaton's manoeuvre ids once, here).
    pub fn new(sys: System, library: &ManoeuvreLibrary) -> Self {
        let sys = Arc::new(sys);
        Self {
            insts: ProtocolInstance::all(&sys, library),
            sys,
            trace: Vec::new(),
        }
    }

    /// The bound system.
    pub fn system(&self) -> &System {
        &self.sys
    }

    /// Current instance states (instance order).
    pub fn instances(&self) -> Vec<Instance> {
        self.insts.iter().map(|i| *i.state()).collect()
    }

    fn on_module(&self, module: ModuleId) -> Option<usize> {
        self.sys.instance_of_module(module)
    }

    /// Name of the current state of the instance on `module`.
    pub fn state_of(&self, module: ModuleId) -> Option<&str> {
        Some(self.insts[self.on_module(module)?].state_name())
    }

    /// Value of variable `var` of the instance on `module`.
    pub fn var_of(&self, module: ModuleId, var: &str) -> Option<i8> {
        self.insts[self.on_module(module)?].var(var)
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
        if let Some(i) = self.on_module(o.from) {
            self.insts[i].record_send(t_s, o, outcome, &mut self.trace);
        }
    }

    /// Advance to time `t_s` (s): process `input` and conditions in the documented order
    /// ([`Phase::ORDER`]), fill `out` (cleared first).
    pub fn step(&mut self, t_s: f64, input: &StepInput, host: &dyn Host, out: &mut StepOutput) {
        out.clear();
        let trace = &mut self.trace;
        let sys = &self.sys;
        let of = |m: ModuleId| sys.instance_of_module(m);
        for phase in Phase::ORDER {
            match phase {
                Phase::Timers => {
                    for inst in &mut self.insts {
                        named(inst, out, |inst, out| inst.expire_timers(t_s, out, trace));
                    }
                }
                Phase::Received => {
                    for d in input.delivered {
                        if let Some(i) = of(d.to) {
                            named(&mut self.insts[i], out, |inst, out| {
                                inst.receive(t_s, d.from, d.payload, out, trace)
                            });
                        }
                    }
                }
                Phase::Lost => {
                    for &(m, lost) in input.lost {
                        if let Some(i) = of(m) {
                            named(&mut self.insts[i], out, |inst, out| {
                                inst.lost(t_s, lost, out, trace)
                            });
                        }
                    }
                }
                Phase::Supervisor => {
                    for (m, e) in input.supervisor {
                        if let Some(i) = of(*m) {
                            named(&mut self.insts[i], out, |inst, out| {
                                inst.supervisor_event(t_s, e, out, trace)
                            });
                        }
                    }
                }
                Phase::Operator => {
                    for (m, name) in input.operator {
                        if let Some(i) = of(*m) {
                            named(&mut self.insts[i], out, |inst, out| {
                                inst.operator(t_s, name.as_str(), out, trace)
                            });
                        }
                    }
                }
                Phase::Conditions => {
                    for inst in &mut self.insts {
                        let module = inst.module();
                        named(inst, out, |inst, out| {
                            inst.check_conditions(t_s, |_, c| host.condition(module, c), out, trace)
                        });
                    }
                }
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
        out.clear();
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
        let i = self.on_module(ModuleId::new(m)).ok_or_else(merr)?;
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
            TriggerRecord::Supervisor {
                event, manoeuvre, ..
            } => Event::Supervisor {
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
            TriggerRecord::Lost { from } => Event::Lost {
                from: self
                    .sys
                    .modules
                    .iter()
                    .position(|x| x == from)
                    .ok_or_else(|| nerr("module", from))? as u8,
            },
        };
        if let Event::Timeout(t) = ev {
            self.insts[i].clear_deadline(t);
        }
        let trace = &mut self.trace;
        named(&mut self.insts[i], out, |inst, out| {
            inst.offer(s.t_s, &ev, None, out, trace);
        });
        Ok(())
    }

    /// Replay a whole run, returning the trace it produces (sends are not delivered: a replay
    /// lists deliveries explicitly as `Receive` steps).
    pub fn replay(sys: System, replay: &Replay) -> Result<Vec<TraceEntry>, ReplayError> {
        let sys = Arc::new(sys);
        let mut e = Engine {
            insts: ProtocolInstance::all_for_replay(&sys),
            sys,
            trace: Vec::new(),
        };
        let mut out = StepOutput::default();
        for (k, s) in replay.steps.iter().enumerate() {
            e.replay_step(k, s, &mut out)?;
        }
        Ok(e.take_trace())
    }
}

/// Run `f` on `inst` and name the manoeuvre commands it issued into `out.commands` (the
/// engine's callers read them by name; the instance issues them by id only).
fn named(
    inst: &mut ProtocolInstance,
    out: &mut StepOutput,
    f: impl FnOnce(&mut ProtocolInstance, &mut StepOutput),
) {
    let first = out.issued.len();
    f(inst, out);
    let StepOutput {
        commands, issued, ..
    } = out;
    commands.extend(
        issued[first..]
            .iter()
            .map(|c| (inst.module(), inst.named_command(c))),
    );
}
