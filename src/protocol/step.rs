//! The pure step function: name look-ups, guards, trigger matching and [`Compiled::fire`],
//! shared by the onboard protocol instance and the model checker (semantics in
//! [`semantics`](super::semantics)).

use super::ir::*;

impl Compiled {
    /// The initial instance.
    pub fn initial_instance(&self) -> Instance {
        let mut vars = [0i8; MAX_VARS];
        for (i, v) in self.vars.iter().enumerate() {
            vars[i] = v.init;
        }
        Instance {
            state: self.initial,
            running: 0,
            vars,
        }
    }

    /// Local id of a message name.
    pub fn message_id(&self, name: &str) -> Option<MsgId> {
        self.messages
            .iter()
            .position(|m| m.0 == name)
            .map(MsgId::new)
    }
    /// Id of a state name.
    pub fn state_id(&self, name: &str) -> Option<StateId> {
        self.states.iter().position(|m| m == name).map(StateId::new)
    }
    /// Id of a timer name.
    pub fn timer_id(&self, name: &str) -> Option<TimerId> {
        self.timers
            .iter()
            .position(|m| m.0 == name)
            .map(TimerId::new)
    }
    /// Id of a variable name.
    pub fn var_id(&self, name: &str) -> Option<VarId> {
        self.vars
            .iter()
            .position(|m| m.name == name)
            .map(VarId::new)
    }
    /// Local id of a manoeuvre name.
    pub fn manoeuvre_id(&self, name: &str) -> Option<ManoeuvreId> {
        self.manoeuvres
            .iter()
            .position(|m| m == name)
            .map(ManoeuvreId::new)
    }
    /// Id of an operator command.
    pub fn operator_id(&self, name: &str) -> Option<OperatorId> {
        self.operators
            .iter()
            .position(|m| m == name)
            .map(OperatorId::new)
    }
    /// Id of a condition.
    pub fn condition_id(&self, name: &str) -> Option<ConditionId> {
        self.conditions
            .iter()
            .position(|m| m == name)
            .map(ConditionId::new)
    }
    /// Local id of a role.
    pub fn role_id(&self, name: &str) -> Option<RoleId> {
        self.roles.iter().position(|m| m == name).map(RoleId::new)
    }

    fn val(&self, b: &Binding, inst: &Instance, ev: &Event, v: Operand) -> i8 {
        match v {
            Operand::Var(i) => inst.vars[i.index()],
            Operand::Lit(x) => x,
            Operand::Sender => match ev {
                Event::Receive { from, .. } | Event::Lost { from } => *from as i8,
                _ => NOBODY,
            },
            Operand::Payload => match ev {
                Event::Receive { payload, .. } => *payload,
                _ => 0,
            },
            Operand::Peer(p) => b.peers[p.index()] as i8,
            Operand::Next(i) => {
                let x = inst.vars[i.index()];
                match self.vars[i.index()].dom {
                    Dom::Range(lo, hi) => {
                        if x >= hi {
                            lo
                        } else {
                            x + 1
                        }
                    }
                    Dom::Bool => 1 - x,
                    Dom::Enum(ref s) => {
                        if x as usize + 1 >= s.len() {
                            0
                        } else {
                            x + 1
                        }
                    }
                    Dom::Peer(_) => x,
                }
            }
        }
    }

    /// Evaluate a guard.
    pub fn guard_holds(&self, b: &Binding, inst: &Instance, ev: &Event, g: &CompiledGuard) -> bool {
        match g {
            CompiledGuard::True => true,
            CompiledGuard::Cmp(op, l, r) => {
                let (l, r) = (self.val(b, inst, ev, *l), self.val(b, inst, ev, *r));
                match op {
                    CmpOp::Eq => l == r,
                    CmpOp::Ne => l != r,
                    CmpOp::Lt => l < r,
                    CmpOp::Le => l <= r,
                }
            }
            CompiledGuard::And(v) => v.iter().all(|g| self.guard_holds(b, inst, ev, g)),
            CompiledGuard::Or(v) => v.iter().any(|g| self.guard_holds(b, inst, ev, g)),
            CompiledGuard::Not(g) => !self.guard_holds(b, inst, ev, g),
        }
    }

    /// Does trigger `t` match event `ev` (ignoring guards)?
    pub fn trigger_matches(&self, b: &Binding, t: &CompiledTrigger, ev: &Event) -> bool {
        match (t, ev) {
            (
                CompiledTrigger::Receive { msg, from },
                Event::Receive {
                    msg: m, from: f, ..
                },
            ) => msg == m && source_matches(b, *from, *f),
            (CompiledTrigger::Timeout(a), Event::Timeout(e)) => a == e,
            (
                CompiledTrigger::Supervisor { kind, manoeuvre },
                Event::Supervisor {
                    kind: k,
                    manoeuvre: m,
                },
            ) => kind == k && (manoeuvre.is_none() || manoeuvre == m),
            (CompiledTrigger::Operator(a), Event::Operator(e)) => a == e,
            (CompiledTrigger::Condition(a), Event::Condition(e)) => a == e,
            (CompiledTrigger::Lost { from }, Event::Lost { from: f }) => {
                source_matches(b, *from, *f)
            }
            _ => false,
        }
    }

    /// The transition that `ev` would fire in `inst`, if any (first in file order whose trigger
    /// matches and guard holds). A `Timeout` of a stopped timer enables nothing.
    pub fn enabled(&self, b: &Binding, inst: &Instance, ev: &Event) -> Option<u16> {
        if let Event::Timeout(t) = ev
            && inst.running & t.bit() == 0
        {
            return None;
        }
        let list = self.by_state.get(inst.state.index())?;
        list.iter().copied().find(|&ti| {
            let tr = &self.transitions[ti as usize];
            self.trigger_matches(b, &tr.trigger, ev) && self.guard_holds(b, inst, ev, &tr.guard)
        })
    }

    /// Offer `ev` to `inst`: the next instance and the effects (see the module docs).
    pub fn fire(&self, b: &Binding, inst: &Instance, ev: &Event) -> Step {
        let mut next = *inst;
        let mut outputs = ActionOutputs::default();
        let Some(ti) = self.enabled(b, inst, ev) else {
            if let Event::Timeout(t) = ev {
                next.running &= !t.bit();
            }
            return Step {
                transition: None,
                next,
                outputs,
            };
        };
        if let Event::Timeout(t) = ev {
            next.running &= !t.bit();
        }
        let tr = &self.transitions[ti as usize];
        for a in &tr.actions {
            match *a {
                Act::Send { msg, to, payload } => {
                    let p = payload.map(|v| self.val(b, &next, ev, v)).unwrap_or(0);
                    let dest = match to {
                        DestC::Sender => match ev {
                            Event::Receive { from, .. } | Event::Lost { from } => Some(*from),
                            _ => None,
                        },
                        DestC::Peer(s) => Some(b.peers[s.index()]),
                        DestC::Var(v) => u8::try_from(next.vars[v.index()]).ok(),
                        DestC::Role(role) => {
                            outputs.push(Output::Broadcast {
                                msg,
                                role,
                                payload: p,
                            });
                            None
                        }
                    };
                    if let Some(to) = dest {
                        outputs.push(Output::Send {
                            msg,
                            to,
                            payload: p,
                        });
                    }
                }
                Act::Command {
                    manoeuvre,
                    target,
                    offset,
                } => {
                    let target = target.and_then(|v| u8::try_from(self.val(b, &next, ev, v)).ok());
                    outputs.push(Output::Command {
                        manoeuvre,
                        target,
                        offset,
                    });
                }
                Act::Start(t) => {
                    next.running |= t.bit();
                    outputs.push(Output::StartTimer(t));
                }
                Act::Cancel(t) => {
                    next.running &= !t.bit();
                    outputs.push(Output::CancelTimer(t));
                }
                Act::Set(v, val) => {
                    next.vars[v.index()] = self.val(b, &next, ev, val);
                }
            }
        }
        if let Some(to) = tr.to {
            next.state = to;
        }
        Step {
            transition: Some(ti),
            next,
            outputs,
        }
    }

    /// Events that can be offered to `inst` without a message: timeouts of running timers, and
    /// every supervisor/operator/condition trigger of the current state's transitions (for the
    /// checker's nondeterministic environment). Appends to `out`, deduplicated, in a fixed order.
    pub fn spontaneous_events(&self, inst: &Instance, out: &mut Vec<Event>) {
        for t in (0..self.timers.len()).map(TimerId::new) {
            if inst.running & t.bit() != 0 {
                out.push(Event::Timeout(t));
            }
        }
        let start = out.len();
        if let Some(list) = self.by_state.get(inst.state.index()) {
            for &ti in list {
                let ev = match self.transitions[ti as usize].trigger {
                    CompiledTrigger::Supervisor { kind, manoeuvre } => {
                        Event::Supervisor { kind, manoeuvre }
                    }
                    CompiledTrigger::Operator(o) => Event::Operator(o),
                    CompiledTrigger::Condition(c) => Event::Condition(c),
                    _ => continue,
                };
                if !out[start..].contains(&ev) {
                    out.push(ev);
                }
            }
        }
    }
}

/// Does module `f` pass the source filter `from` (under binding `b`)?
fn source_matches(b: &Binding, from: SourceFilter, f: u8) -> bool {
    match from {
        SourceFilter::Any => true,
        SourceFilter::Role(r) => (f as usize) < MAX_SYSTEM_MODULES && b.role_of[f as usize] == r,
        SourceFilter::Peer(p) => b.peers[p.index()] == f,
    }
}
