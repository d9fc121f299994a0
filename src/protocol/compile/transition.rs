//! Compilation of one transition: its trigger, guard and actions.

use super::super::format::{ActionSpec, Dest, OffsetSpec, TransitionSpec, TriggerSpec, Value};
use super::super::ir::*;
use super::{Compiler, Ty, intern};

impl Compiler<'_> {
    /// Compile transition `ti` of the spec and index it under its source states.
    pub(super) fn transition(&mut self, ti: usize, t: &TransitionSpec) {
        let locus = Locus::Item("transitions", ti);
        let from: Vec<StateId> = t
            .from
            .names()
            .iter()
            .map(|s| self.state(s, &locus))
            .collect();
        if from.is_empty() {
            self.err(locus.clone(), None, "transition has no source state".into());
        }
        let to = t.to.as_ref().map(|s| self.state(s, &locus));
        let (trigger, msg) = self.trigger(&t.on, &locus);
        self.sender_defined = msg.is_some() || matches!(trigger, CompiledTrigger::Lost { .. });
        let guard = t
            .guard
            .as_ref()
            .map(|g| self.guard(g, msg, &locus))
            .unwrap_or(CompiledGuard::True);
        if t.actions.len() > MAX_ACTIONS {
            self.err(
                locus.clone(),
                None,
                format!(
                    "{} actions, at most {MAX_ACTIONS} per transition",
                    t.actions.len()
                ),
            );
        }
        let mut actions = vec![];
        for a in &t.actions {
            if let Some(act) = self.action(a, msg, &locus) {
                actions.push(act);
            }
        }
        for &f in &from {
            if let Some(l) = self.out.by_state.get_mut(f.index()) {
                l.push(ti as u16);
            }
        }
        self.out.transitions.push(Transition {
            from,
            trigger,
            guard,
            actions,
            to,
        });
    }

    /// The trigger, and the triggering message (`Some(None)`: an unknown one) of a Receive.
    fn trigger(
        &mut self,
        on: &TriggerSpec,
        locus: &Locus,
    ) -> (CompiledTrigger, Option<Option<MsgId>>) {
        let mut msg: Option<Option<MsgId>> = None;
        let trigger = match on {
            TriggerSpec::Receive { message, from } => {
                let m = self.out.message_id(message);
                if m.is_none() {
                    self.err(
                        locus.clone(),
                        Some(message),
                        format!("unknown message `{message}`"),
                    );
                }
                msg = Some(m);
                let src = self.source(from, locus);
                CompiledTrigger::Receive {
                    msg: m.unwrap_or_default(),
                    from: src,
                }
            }
            TriggerSpec::Timeout(n) => match self.out.timer_id(n) {
                Some(i) => CompiledTrigger::Timeout(i),
                None => {
                    self.err(locus.clone(), Some(n), format!("unknown timer `{n}`"));
                    CompiledTrigger::Timeout(TimerId(0))
                }
            },
            TriggerSpec::Supervisor { event, manoeuvre } => CompiledTrigger::Supervisor {
                kind: *event,
                manoeuvre: manoeuvre.as_ref().map(|m| self.manoeuvre(m, locus)),
            },
            TriggerSpec::Operator(o) => {
                CompiledTrigger::Operator(OperatorId::new(intern(&mut self.out.operators, o)))
            }
            TriggerSpec::Condition(c) => {
                CompiledTrigger::Condition(ConditionId::new(intern(&mut self.out.conditions, c)))
            }
            TriggerSpec::Lost { from } => CompiledTrigger::Lost {
                from: self.source(from, locus),
            },
        };
        (trigger, msg)
    }

    /// One action; `None` when it cannot be compiled (the problem is recorded).
    fn action(&mut self, a: &ActionSpec, msg: Option<Option<MsgId>>, locus: &Locus) -> Option<Act> {
        match a {
            ActionSpec::Send {
                message,
                to,
                payload,
            } => self.send(message, to, payload.as_ref(), msg, locus),
            ActionSpec::Command {
                manoeuvre,
                target,
                offset,
            } => {
                let mi = self.manoeuvre(manoeuvre, locus);
                let target = target.as_ref().and_then(|v| {
                    let (val, ty) = self.value(v, msg, locus)?;
                    if ty != Ty::Peer {
                        self.err(
                            locus.clone(),
                            None,
                            format!("Command target {v:?} is not a peer"),
                        );
                    }
                    Some(val)
                });
                let offset = offset.as_ref().map(|o| self.offset(o, locus));
                Some(Act::Command {
                    manoeuvre: mi,
                    target,
                    offset,
                })
            }
            ActionSpec::StartTimer(n) | ActionSpec::CancelTimer(n) => match self.out.timer_id(n) {
                Some(i) => Some(if matches!(a, ActionSpec::StartTimer(_)) {
                    Act::Start(i)
                } else {
                    Act::Cancel(i)
                }),
                None => {
                    self.err(locus.clone(), Some(n), format!("unknown timer `{n}`"));
                    None
                }
            },
            ActionSpec::Set(var, v) => {
                let i = self.var(var, locus)?;
                let dom = self.out.vars[i.index()].dom.clone();
                let (mut val, ty) = self.value(v, msg, locus)?;
                self.fits(v, &mut val, ty, &dom, &format!("Set(`{var}`)"), locus);
                Some(Act::Set(i, val))
            }
        }
    }

    /// A Send action: message, destination and payload.
    fn send(
        &mut self,
        message: &str,
        to: &Dest,
        payload: Option<&Value>,
        msg: Option<Option<MsgId>>,
        locus: &Locus,
    ) -> Option<Act> {
        let Some(m) = self.out.message_id(message) else {
            self.err(
                locus.clone(),
                Some(message),
                format!("unknown message `{message}`"),
            );
            return None;
        };
        let dest = self.dest(to, locus);
        let pd = self.out.messages[m.index()].1.clone();
        let payload = match (payload, pd) {
            (None, None) => None,
            (Some(_), None) => {
                self.err(
                    locus.clone(),
                    Some(message),
                    format!("message `{message}` carries no payload"),
                );
                None
            }
            (None, Some(_)) => {
                self.err(
                    locus.clone(),
                    Some(message),
                    format!("message `{message}` needs a payload"),
                );
                None
            }
            (Some(v), Some(d)) => self.value(v, msg, locus).map(|(mut val, ty)| {
                self.fits(
                    v,
                    &mut val,
                    ty,
                    &d,
                    &format!("payload of `{message}`"),
                    locus,
                );
                val
            }),
        };
        Some(Act::Send {
            msg: m,
            to: dest,
            payload,
        })
    }

    /// The destination of a Send.
    fn dest(&mut self, to: &Dest, locus: &Locus) -> DestC {
        match to {
            Dest::Sender => {
                if !self.sender_defined {
                    self.err(
                        locus.clone(),
                        Some("Sender"),
                        "`to: Sender` needs a Receive or Lost trigger".into(),
                    );
                }
                DestC::Sender
            }
            Dest::Peer(p) => DestC::Peer(self.peer(p, locus).unwrap_or_default()),
            Dest::Var(v) => {
                let i = self.var(v, locus).unwrap_or_default();
                if !matches!(
                    self.out.vars.get(i.index()).map(|v| &v.dom),
                    Some(Dom::Peer(_))
                ) {
                    self.err(
                        locus.clone(),
                        Some(v),
                        format!("`to: Var({v})` needs a Peer variable"),
                    );
                }
                DestC::Var(i)
            }
            Dest::Role(r) => DestC::Role(RoleId::new(intern(&mut self.out.roles, r))),
        }
    }

    /// A Command's offset, appended to the offset table; its index.
    fn offset(&mut self, o: &OffsetSpec, locus: &Locus) -> OffsetId {
        let off = match o {
            OffsetSpec::Fixed(x, y, p) => {
                if ![x, y, p].iter().all(|v| v.is_finite()) {
                    self.err(
                        locus.clone(),
                        None,
                        format!("offset ({x}, {y}, {p}) is not finite"),
                    );
                }
                Offset::Fixed([*x, *y, *p])
            }
            OffsetSpec::Param(n) => match self.out.offset_params.iter().position(|p| p == n) {
                Some(i) => Offset::Param(OffsetParam::new(i)),
                None => {
                    self.err(
                        locus.clone(),
                        Some(n),
                        format!("unknown offset parameter `{n}` (declare it in `offset_params`)"),
                    );
                    Offset::Param(OffsetParam(0))
                }
            },
        };
        self.out.offsets.push(off);
        OffsetId::new(self.out.offsets.len() - 1)
    }
}
