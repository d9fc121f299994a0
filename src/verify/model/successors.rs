//! Successor enumeration with labels: spontaneous events, deliveries and every network
//! outcome of the sends.

use super::*;

impl Model {
    /// Enumerate the successors of `s`, calling `f(label, successor)` for each.
    pub fn successors<F: FnMut(&Label, &State)>(
        &self,
        s: &State,
        evs: &mut Vec<Event>,
        mut f: F,
    ) -> Result<(), VerifyError> {
        for i in 0..self.n_inst {
            let inst = s.inst[i];
            let a = self.sys.automaton(i);
            evs.clear();
            a.spontaneous_events(&inst, evs);
            for ev in evs.iter() {
                let step = self.sys.fire(i, &inst, ev);
                if step.transition.is_none() && step.next == inst {
                    continue;
                }
                let mut s1 = *s;
                s1.inst[i] = step.next;
                self.emit(
                    i,
                    Cause::Spont(*ev),
                    step.transition,
                    &step.outputs,
                    &s1,
                    &mut f,
                )?;
            }
            for &c in &self.inbound[i] {
                let ch = &s.ch[c as usize];
                if ch.len == 0 {
                    continue;
                }
                let code = ch.items[0];
                let mut s1 = *s;
                {
                    let q = &mut s1.ch[c as usize];
                    q.items.copy_within(1.., 0);
                    q.items[MAX_CAP - 1] = 0;
                    q.len -= 1;
                }
                let empty = Default::default();
                if self.is_copy(code) {
                    // The duplicate filter discards the copy: the automaton never sees it.
                    self.emit(i, Cause::Discard { ch: c }, None, &empty, &s1, &mut f)?;
                    continue;
                }
                let from = self.sys.instances[self.chans[c as usize].0 as usize]
                    .binding
                    .module;
                let cause = Cause::Recv { ch: c, code };
                match self.sys.receive_event(i, from, self.wire(code)) {
                    None => self.emit(i, cause, None, &empty, &s1, &mut f)?,
                    Some(ev) => {
                        let step = self.sys.fire(i, &inst, &ev);
                        s1.inst[i] = step.next;
                        self.emit(i, cause, step.transition, &step.outputs, &s1, &mut f)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// The channel from instance `i` to module `to` (`None`: no instance runs there, the
    /// message is dropped); a send the channel analysis did not foresee is an internal error.
    pub(in crate::verify) fn channel_to(
        &self,
        i: usize,
        to: u8,
    ) -> Result<Option<u8>, VerifyError> {
        let Some(j) = self.inst_of(to) else {
            return Ok(None);
        };
        match self.chan_idx[i][j] {
            u8::MAX => Err(VerifyError::Internal(Internal::Channel {
                from: self.sys.modules[self.sys.instances[i].module.index()].clone(),
                to: self.sys.modules[to as usize].clone(),
            })),
            c => Ok(Some(c)),
        }
    }

    /// The sends of a step's `outputs` as (receiving module, message code), broadcasts
    /// expanded in ascending module order, in action order; more than [`MAX_SENDS`] is an error.
    pub(in crate::verify) fn for_each_send(
        &self,
        i: usize,
        outputs: &crate::protocol::semantics::ActionOutputs,
        mut f: impl FnMut(u8, u16) -> Result<(), VerifyError>,
    ) -> Result<(), VerifyError> {
        let b = &self.sys.instances[i];
        let mut n = 0;
        let mut one = |to: u8, msg: MsgId, payload: i8| {
            if n >= MAX_SENDS {
                return Err(VerifyError::Limit(Limit::Sends));
            }
            n += 1;
            let code = self.code(WireMessage {
                msg: b.to_global[msg.index()],
                payload,
            })?;
            f(to, code)
        };
        for o in outputs.as_slice() {
            match *o {
                Output::Send { msg, to, payload } => one(to, msg, payload)?,
                Output::Broadcast { msg, role, payload } => {
                    for to in b.binding.recipients(role) {
                        one(to, msg, payload)?;
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    pub(in crate::verify) fn emit<F: FnMut(&Label, &State)>(
        &self,
        i: usize,
        cause: Cause,
        transition: Option<u16>,
        outputs: &crate::protocol::semantics::ActionOutputs,
        s1: &State,
        f: &mut F,
    ) -> Result<(), VerifyError> {
        let mut label = Label {
            inst: i as u8,
            cause,
            transition,
            nsend: 0,
            sends: [(0, 0, Fate::Queued); MAX_SENDS],
        };
        self.for_each_send(i, outputs, |to, code| {
            label.sends[label.nsend as usize] = (to, code, Fate::Queued);
            label.nsend += 1;
            Ok(())
        })?;
        let n = label.nsend as usize;
        if n == 0 {
            f(&label, s1);
            return Ok(());
        }
        let mut opts = [Fate::Queued; 3];
        let mut r = 1;
        if self.net.lossy {
            opts[r] = Fate::Lost;
            r += 1;
        }
        if self.net.duplicating {
            opts[r] = Fate::Duplicated;
            r += 1;
        }
        let mut combos = 1usize;
        for _ in 0..n {
            combos = combos.saturating_mul(r);
        }
        if combos > MAX_COMBOS {
            return Err(VerifyError::Limit(Limit::NetworkOutcomes(combos)));
        }
        for mut combo in 0..combos {
            let mut s2 = *s1;
            let mut l = label;
            for k in 0..n {
                let choice = opts[combo % r];
                combo /= r;
                let (to, code, _) = l.sends[k];
                let fate = match self.channel_to(i, to)? {
                    None => Fate::NoReceiver,
                    Some(c) => {
                        let q = &mut s2.ch[c as usize];
                        let cap = self.net.capacity as u8;
                        match choice {
                            Fate::Lost => Fate::Lost,
                            _ if q.len >= cap => Fate::Overflow,
                            Fate::Duplicated if q.len + 2 <= cap => {
                                q.items[q.len as usize] = code;
                                // With the duplicate filter the second copy is a copy.
                                q.items[q.len as usize + 1] = if self.net.duplicate_filter {
                                    self.copy
                                } else {
                                    code
                                };
                                q.len += 2;
                                Fate::Duplicated
                            }
                            _ => {
                                q.items[q.len as usize] = code;
                                q.len += 1;
                                Fate::Queued
                            }
                        }
                    }
                };
                l.sends[k].2 = fate;
            }
            f(&l, &s2);
        }
        Ok(())
    }

    /// Re-encode a message code with its module-identity payload mapped by `map`.
    pub(in crate::verify) fn remap_code(&self, code: u16, map: &[u8; MAX_SYSTEM_MODULES]) -> u16 {
        if self.is_copy(code) {
            return code; // no content, nothing to remap
        }
        let w = self.decode[code as usize];
        let (base, lo, _, peer) = self.msg_codes[w.msg as usize];
        if !peer || w.payload < 0 {
            return code;
        }
        let p = map[w.payload as usize] as i16;
        base + (p - lo as i16) as u16
    }
}
