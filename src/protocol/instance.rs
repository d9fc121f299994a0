//! One vessel's protocol instance: its automaton's state, variables and timers on the vessel's
//! clock. This is the part of the protocol runtime that runs on board ([`crate::onboard`]); the
//! fleet-wide [`Engine`](super::engine::Engine) is a vector of these, used for scripted tests
//! and replay.
//!
//! [`ProtocolInstance::step`] offers one control step's events in the one documented order
//! ([`Phase::ORDER`]); the other methods offer one kind of event ([`Event`]) each. Every one
//! appends what it causes to a [`StepOutput`] (messages to send, manoeuvre commands) and a
//! trace. The automaton step itself is the pure [`System::fire`], shared with the model checker.

use std::sync::Arc;

use super::message::{NumberedMessage, Outgoing};
use super::semantics::{
    CompiledTrigger, ConditionId, Event, Instance, MAX_TIMERS, ManoeuvreId, OperatorId, Output,
    Step, System, TimerId,
};
use super::trace::{
    Recorded, RecordedTrigger, TraceRecord, TraceSink, command_offset, named_command,
    supervisor_condition, supervisor_kind,
};
use crate::manoeuvre::ManoeuvreLibrary;
use crate::network::SendOutcome;
use crate::types::{ManoeuvreCommand, ModuleId, SupervisorEvent};

/// What the protocol wants done (outputs).
#[derive(Default, Debug)]
pub struct StepOutput {
    /// Messages to hand to the network, in order.
    pub sends: Vec<Outgoing>,
    /// Manoeuvre commands by name, in order, with the module they are for (as traced): filled
    /// by the fleet [`Engine`](super::engine::Engine), the harness whose callers read names;
    /// an instance fills only [`StepOutput::issued`].
    pub commands: Vec<(ModuleId, ManoeuvreCommand)>,
    /// The commands by id, for the module's supervisor: no name is looked up again.
    pub issued: Vec<IssuedCommand>,
}

/// An operator command resolved against one module's automaton (before the run: a scenario's
/// events at resolve time, a zenoh node's `op` commands as they arrive): the automaton's id
/// for it, or a name the automaton does not name (offered as such: ignored, and traced by
/// that name).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OperatorCommand {
    /// A command the module's automaton names.
    Known(OperatorId),
    /// A command it does not name (or a module without an automaton).
    Unknown(Arc<str>),
}

impl OperatorCommand {
    /// Command `name` for the automaton `sys` runs on `module` (an unknown name, or a module
    /// without an instance, gives [`OperatorCommand::Unknown`]).
    pub fn resolve(sys: &System, module: ModuleId, name: &str) -> Self {
        sys.instance_of_module(module)
            .and_then(|i| sys.automaton(i).operator_id(name))
            .map_or_else(|| Self::Unknown(name.into()), Self::Known)
    }
}

/// An operator command as an instance is offered it ([`ProtocolInstance::operator`]): already
/// resolved ([`OperatorCommand`], the onboard stack's input), or a name looked up in the
/// automaton's table (the test engine's and scripted tests' input).
pub trait OperatorInput {
    /// The automaton's id for it, or the name it does not know.
    fn operator_id(&self, instance: &ProtocolInstance) -> Result<OperatorId, &str>;
}

impl OperatorInput for &str {
    fn operator_id(&self, instance: &ProtocolInstance) -> Result<OperatorId, &str> {
        instance
            .sys
            .automaton(instance.index)
            .operator_id(self)
            .ok_or(*self)
    }
}

impl OperatorInput for &OperatorCommand {
    fn operator_id(&self, instance: &ProtocolInstance) -> Result<OperatorId, &str> {
        match self {
            OperatorCommand::Known(o) => {
                debug_assert!(
                    o.index() < instance.sys.automaton(instance.index).operators.len(),
                    "an operator id resolved against another automaton"
                );
                Ok(*o)
            }
            OperatorCommand::Unknown(name) => Err(&**name),
        }
    }
}

/// A manoeuvre command as the automaton issued it: its manoeuvre by the automaton's own id
/// (an index into [`ProtocolInstance::manoeuvre_names`]), the target by module.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IssuedCommand {
    /// The automaton's manoeuvre id.
    pub manoeuvre: u8,
    /// The peer module it is relative to, if any.
    pub target: Option<ModuleId>,
    /// Berth or set-point offset [dx (m), dy (m), dψ (rad)], if any.
    pub offset: Option<[f64; 3]>,
}

impl StepOutput {
    /// Empty every list (keeps their capacity).
    pub fn clear(&mut self) {
        self.sends.clear();
        self.commands.clear();
        self.issued.clear();
    }
}

/// One phase of a protocol step: the kinds of event an instance is offered, each kind in its
/// own phase. [`Phase::ORDER`] is the order of the phases, the one order both the onboard stack
/// ([`ProtocolInstance::step`]) and the fleet engine
/// ([`Engine::step`](super::engine::Engine::step)) follow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Running timers whose deadline has passed.
    Timers,
    /// Protocol messages delivered this step.
    Received,
    /// Modules the host's failure detector declared lost.
    Lost,
    /// The supervisor's events.
    Supervisor,
    /// Operator commands.
    Operator,
    /// Named conditions.
    Conditions,
}

impl Phase {
    /// The order of one step's phases (see [`ProtocolInstance::step`]).
    pub const ORDER: [Phase; 6] = [
        Phase::Timers,
        Phase::Received,
        Phase::Lost,
        Phase::Supervisor,
        Phase::Operator,
        Phase::Conditions,
    ];
}

/// One step's events for one instance, borrowed from wherever its host keeps them (iterators
/// over the host's slices: nothing is copied or allocated).
pub struct InstanceInputs<R, L, S, O> {
    /// Protocol messages delivered to this instance, in delivery order: (sender, message).
    pub received: R,
    /// Modules declared lost, in the order given.
    pub lost: L,
    /// The module's supervisor's events, in the order given.
    pub supervisor: S,
    /// Operator commands for this instance, in the order given.
    pub operator: O,
}

/// The protocol instance running on one module.
#[derive(Clone, Debug)]
pub struct ProtocolInstance {
    sys: Arc<System>,
    index: usize,
    module: ModuleId,
    state: Instance,
    deadlines: [f64; MAX_TIMERS],
    conds: Vec<ConditionId>,
    /// The library's spec ([`crate::types::SpecId`] index) → the automaton's own manoeuvre
    /// id, if it names that spec: resolved once, so a supervisor event is matched by id.
    manoeuvre_of_spec: Vec<Option<ManoeuvreId>>,
    /// The number of the last message sent (the duplicate filter, [`NumberedMessage`]).
    sent_number: u64,
    /// Per sending module (index): the number of the last message accepted from it.
    accepted_number: Vec<u64>,
}

impl ProtocolInstance {
    /// Instance `index` of `sys`, in its initial state with no timer running, its manoeuvre
    /// ids matched to the specs of `library` (the module's supervisor's).
    ///
    /// # Panics
    /// Never for an index below `sys.instances.len()`; callers get indices from
    /// [`ProtocolInstance::on_module`] or by iterating the system's instances.
    fn new(sys: Arc<System>, index: usize, library: Option<&ManoeuvreLibrary>) -> Self {
        let automaton = sys.automaton(index);
        let state = automaton.initial_instance();
        let manoeuvre_of_spec = library.map_or_else(Vec::new, |l| {
            l.specs()
                .iter()
                .map(|c| automaton.manoeuvre_id(&c.spec.name))
                .collect()
        });
        let module = sys.instances[index].module;
        let modules = sys.modules.len();
        Self {
            sys,
            index,
            module,
            state,
            deadlines: [f64::INFINITY; MAX_TIMERS],
            conds: Vec::with_capacity(MAX_TIMERS),
            manoeuvre_of_spec,
            sent_number: 0,
            accepted_number: vec![0; modules],
        }
    }

    /// The instance that `sys` runs on `module`, if it runs one there; `library` is the
    /// module's manoeuvre library (its supervisor's events name its specs).
    pub fn on_module(
        sys: &Arc<System>,
        module: ModuleId,
        library: &ManoeuvreLibrary,
    ) -> Option<Self> {
        let i = sys.instance_of_module(module)?;
        Some(Self::new(sys.clone(), i, Some(library)))
    }

    /// Every instance of `sys`, in the system's instance order, over one manoeuvre library.
    pub fn all(sys: &Arc<System>, library: &ManoeuvreLibrary) -> Vec<Self> {
        (0..sys.instances.len())
            .map(|i| Self::new(sys.clone(), i, Some(library)))
            .collect()
    }

    /// Every instance of `sys` without a manoeuvre library, for a replay: its steps name
    /// their manoeuvres (resolved by the automaton's names), and no [`SupervisorEvent`] is
    /// offered to these instances.
    pub(super) fn all_for_replay(sys: &Arc<System>) -> Vec<Self> {
        (0..sys.instances.len())
            .map(|i| Self::new(sys.clone(), i, None))
            .collect()
    }

    /// The bound system this instance belongs to.
    pub fn system(&self) -> &System {
        &self.sys
    }

    /// The module it runs on.
    pub fn module(&self) -> ModuleId {
        self.module
    }

    /// Its automaton's name.
    pub fn automaton_name(&self) -> &str {
        &self.sys.automaton(self.index).name
    }

    /// Current state, variables and running timers.
    pub fn state(&self) -> &Instance {
        &self.state
    }

    /// Name of the current state.
    pub fn state_name(&self) -> &str {
        &self.sys.automaton(self.index).states[self.state.state.index()]
    }

    /// Value of variable `var`.
    pub fn var(&self, var: &str) -> Option<i8> {
        let v = self.sys.automaton(self.index).var_id(var)?;
        Some(self.state.vars[v.index()])
    }

    /// A record of this instance (its module's line).
    fn record(&self, t_s: f64, what: Recorded) -> TraceRecord {
        TraceRecord {
            t_s,
            module: self.module,
            instance: self.index,
            what,
        }
    }

    /// Trace `trigger` as ignored in the current state (with its free text, if any).
    fn ignored<T: TraceSink + ?Sized>(
        &self,
        t_s: f64,
        trigger: RecordedTrigger,
        text: Option<&str>,
        trace: &mut T,
    ) {
        let state = self.state.state;
        let rec = self.record(t_s, Recorded::Ignored { state, trigger });
        trace.record(&self.sys, rec, text);
    }

    /// The command `c` this instance issued, by name (as traced).
    pub fn named_command(&self, c: &IssuedCommand) -> ManoeuvreCommand {
        named_command(
            &self.sys,
            self.index,
            ManoeuvreId(c.manoeuvre),
            c.target,
            c.offset,
        )
    }

    /// Offer one event at `t_s`, apply it, trace it (with `text`, a supervisor event's
    /// failing condition) and emit its effects.
    pub(crate) fn offer<T: TraceSink + ?Sized>(
        &mut self,
        t_s: f64,
        ev: &Event,
        text: Option<&str>,
        out: &mut StepOutput,
        trace: &mut T,
    ) -> Step {
        let i = self.index;
        let before = self.state;
        let step = self.sys.fire(i, &before, ev);
        self.state = step.next;
        let trigger = RecordedTrigger::Event(*ev);
        if step.transition.is_none() {
            let state = before.state;
            let rec = self.record(t_s, Recorded::Ignored { state, trigger });
            trace.record(&self.sys, rec, text);
            return step;
        }
        let sys = &*self.sys; // a borrow, not an Arc clone
        let a = sys.automaton(i);
        for (to, w) in sys.sends(i, &step.outputs) {
            self.sent_number += 1;
            out.sends.push(Outgoing {
                from: self.module,
                to: ModuleId::from(to),
                msg: w,
                number: self.sent_number,
            });
        }
        for o in step.outputs.as_slice() {
            match *o {
                Output::StartTimer(t) => self.deadlines[t.index()] = t_s + a.timers[t.index()].1,
                Output::CancelTimer(t) => self.deadlines[t.index()] = f64::INFINITY,
                Output::Command {
                    manoeuvre,
                    target,
                    offset,
                } => out.issued.push(IssuedCommand {
                    manoeuvre: manoeuvre.0,
                    target: target.map(ModuleId::from),
                    offset: command_offset(sys, i, offset),
                }),
                _ => {}
            }
        }
        let rec = self.record(
            t_s,
            Recorded::Transition {
                from: before.state,
                to: step.next.state,
                trigger,
                outputs: step.outputs,
            },
        );
        trace.record(sys, rec, text);
        step
    }

    /// Offer one step's events at `t_s`, in this order ([`Phase::ORDER`]), all deterministic:
    /// 1. expired timers, in timer-id order ([`ProtocolInstance::expire_timers`]);
    /// 2. received protocol messages, in the order given (the network's delivery order), each
    ///    through the duplicate filter ([`ProtocolInstance::receive`]);
    /// 3. modules declared lost, in the order given ([`ProtocolInstance::lost`]);
    /// 4. supervisor events, in the order given ([`ProtocolInstance::supervisor_event`]);
    /// 5. operator commands, in the order given ([`ProtocolInstance::operator`]);
    /// 6. conditions: the `Condition` triggers of the current state in file order; the first
    ///    that `holds` reports true fires (at most one condition per step,
    ///    [`ProtocolInstance::check_conditions`]).
    ///
    /// Effects are appended to `out` (not cleared) and every event is traced.
    pub fn step<'a, R, L, S, O, T>(
        &mut self,
        t_s: f64,
        inputs: InstanceInputs<R, L, S, O>,
        holds: impl Fn(u8, &str) -> bool,
        out: &mut StepOutput,
        trace: &mut T,
    ) where
        R: IntoIterator<Item = (ModuleId, NumberedMessage)>,
        L: IntoIterator<Item = ModuleId>,
        S: IntoIterator<Item = &'a SupervisorEvent>,
        O: IntoIterator,
        O::Item: OperatorInput,
        T: TraceSink + ?Sized,
    {
        let InstanceInputs {
            received,
            lost,
            supervisor,
            operator,
        } = inputs;
        // each phase consumes its input once: taken out of an Option (no allocation)
        let (mut received, mut lost) = (Some(received), Some(lost));
        let (mut supervisor, mut operator) = (Some(supervisor), Some(operator));
        for phase in Phase::ORDER {
            match phase {
                Phase::Timers => self.expire_timers(t_s, out, trace),
                Phase::Received => {
                    for (from, m) in received.take().into_iter().flatten() {
                        self.receive(t_s, from, m, out, trace);
                    }
                }
                Phase::Lost => {
                    for m in lost.take().into_iter().flatten() {
                        self.lost(t_s, m, out, trace);
                    }
                }
                Phase::Supervisor => {
                    for e in supervisor.take().into_iter().flatten() {
                        self.supervisor_event(t_s, e, out, trace);
                    }
                }
                Phase::Operator => {
                    for o in operator.take().into_iter().flatten() {
                        self.operator(t_s, o, out, trace);
                    }
                }
                Phase::Conditions => self.check_conditions(t_s, &holds, out, trace),
            }
        }
    }

    /// Fire every running timer whose deadline is at or before `t_s`, in timer-id order.
    pub fn expire_timers<T: TraceSink + ?Sized>(
        &mut self,
        t_s: f64,
        out: &mut StepOutput,
        trace: &mut T,
    ) {
        let n = self.sys.automaton(self.index).timers.len();
        for t in (0..n).map(TimerId::new) {
            if self.state.running & t.bit() != 0 && self.deadlines[t.index()] <= t_s {
                self.deadlines[t.index()] = f64::INFINITY;
                self.offer(t_s, &Event::Timeout(t), None, out, trace);
            }
        }
    }

    /// A protocol message from module `from` arrived. It passes the duplicate filter
    /// ([`NumberedMessage`]) first: a number not above the last accepted from `from` is
    /// discarded (and traced), before the automaton sees it.
    pub fn receive<T: TraceSink + ?Sized>(
        &mut self,
        t_s: f64,
        from: ModuleId,
        numbered: NumberedMessage,
        out: &mut StepOutput,
        trace: &mut T,
    ) {
        let msg = numbered.msg;
        if let Some(last) = self.accepted_number.get_mut(from.index()) {
            if numbered.number <= *last {
                let rec = self.record(t_s, Recorded::DuplicateDiscarded { from, msg });
                trace.record(&self.sys, rec, None);
                return;
            }
            *last = numbered.number;
        }
        let ev = u8::try_from(from.get())
            .ok()
            .and_then(|f| self.sys.receive_event(self.index, f, msg));
        match ev {
            Some(ev) => {
                self.offer(t_s, &ev, None, out, trace);
            }
            None => self.ignored(t_s, RecordedTrigger::Message { msg, from }, None, trace),
        }
    }

    /// The module's supervisor reported `e` (switches are not protocol events and are skipped).
    /// Its spec is matched to the automaton's manoeuvre by id (a spec the automaton does not
    /// name matches only triggers without a manoeuvre filter).
    pub fn supervisor_event<T: TraceSink + ?Sized>(
        &mut self,
        t_s: f64,
        e: &SupervisorEvent,
        out: &mut StepOutput,
        trace: &mut T,
    ) {
        let Some((kind, spec)) = supervisor_kind(e) else {
            return;
        };
        let ev = Event::Supervisor {
            kind,
            manoeuvre: self.manoeuvre_of_spec.get(spec.index()).copied().flatten(),
        };
        // the semantic event has no room for text: the record carries the failing condition
        // the supervisor named as its free text
        self.offer(t_s, &ev, supervisor_condition(e), out, trace);
    }

    /// The operator issued `command` (an [`OperatorCommand`] resolved before the run, or a
    /// name; one the automaton does not name is ignored, traced by that name).
    pub fn operator<T: TraceSink + ?Sized>(
        &mut self,
        t_s: f64,
        command: impl OperatorInput,
        out: &mut StepOutput,
        trace: &mut T,
    ) {
        match command.operator_id(self) {
            Ok(o) => {
                self.offer(t_s, &Event::Operator(o), None, out, trace);
            }
            Err(name) => self.ignored(t_s, RecordedTrigger::Operator, Some(name), trace),
        }
    }

    /// The host's failure detector declares module `lost` gone (power loss, process gone):
    /// offered as a `Lost` event (ignored, and traced so, when no transition takes it). The
    /// duplicate filter forgets the last number accepted from it ([`NumberedMessage`]).
    pub fn lost<T: TraceSink + ?Sized>(
        &mut self,
        t_s: f64,
        lost: ModuleId,
        out: &mut StepOutput,
        trace: &mut T,
    ) {
        // the duplicate filter forgets the lost sender's count: if its process comes back, it
        // numbers from 1 again and must not be muted until it passes its old count
        if let Some(last) = self.accepted_number.get_mut(lost.index()) {
            *last = 0;
        }
        match u8::try_from(lost.get()) {
            Ok(from) => {
                self.offer(t_s, &Event::Lost { from }, None, out, trace);
            }
            Err(_) => self.ignored(t_s, RecordedTrigger::Lost(lost), None, trace),
        }
    }

    /// The names of the conditions the automaton refers to, by condition id (the id `holds`
    /// is asked about in [`ProtocolInstance::check_conditions`]).
    pub fn condition_names(&self) -> &[String] {
        &self.sys.automaton(self.index).conditions
    }

    /// The manoeuvre names the automaton commands, by its own manoeuvre id.
    pub fn manoeuvre_names(&self) -> &[String] {
        &self.sys.automaton(self.index).manoeuvres
    }

    /// The `Condition` triggers of the current state, in file order: the first that `holds`
    /// reports true (asked with the condition's id and name) and that enables a transition
    /// fires (at most one per step).
    pub fn check_conditions<T: TraceSink + ?Sized>(
        &mut self,
        t_s: f64,
        holds: impl Fn(u8, &str) -> bool,
        out: &mut StepOutput,
        trace: &mut T,
    ) {
        let sys = &*self.sys; // a borrow, not an Arc clone: this runs every step
        let a = sys.automaton(self.index);
        self.conds.clear();
        for &ti in &a.by_state[self.state.state.index()] {
            if let CompiledTrigger::Condition(c) = a.transitions[ti as usize].trigger
                && !self.conds.contains(&c)
            {
                self.conds.push(c);
            }
        }
        let binding = &sys.instances[self.index].binding;
        let hit = self.conds.iter().copied().find(|&c| {
            holds(c.0, &a.conditions[c.index()])
                && a.enabled(binding, &self.state, &Event::Condition(c))
                    .is_some()
        });
        if let Some(c) = hit {
            self.offer(t_s, &Event::Condition(c), None, out, trace);
        }
    }

    /// Stop timer `t` without firing it (replay of a `Timeout`).
    pub(crate) fn clear_deadline(&mut self, t: TimerId) {
        if let Some(d) = self.deadlines.get_mut(t.index()) {
            *d = f64::INFINITY;
        }
    }

    /// Record what the network did with a send of this instance (drops and duplicates are
    /// traced; a plain delivery is not).
    pub fn record_send<T: TraceSink + ?Sized>(
        &self,
        t_s: f64,
        o: &Outgoing,
        outcome: SendOutcome,
        trace: &mut T,
    ) {
        let (to, msg) = (o.to, o.msg);
        let what = match outcome {
            SendOutcome::Dropped(reason) => Recorded::Dropped { to, msg, reason },
            SendOutcome::Queued { copies } if copies > 1 => Recorded::Duplicated { to, msg },
            SendOutcome::Queued { .. } => return,
        };
        let rec = TraceRecord {
            module: o.from,
            ..self.record(t_s, what)
        };
        trace.record(&self.sys, rec, None);
    }
}
