//! One labelled step of the untimed model with its timed effects: the monitors, the
//! manoeuvre clocks and the nominal bit.

use super::*;

impl ProtocolTimed<'_> {
    pub(super) fn monitors(&self, f: &mut Full, resets: &mut u64) {
        if !f.nominal {
            f.armed = 0;
            return;
        }
        for (k, w) in self.withins.iter().enumerate() {
            let bit = 1u64 << k;
            let reached = w.reach.eval(self.m, &f.s);
            if f.armed & bit != 0 {
                if reached {
                    f.armed &= !bit;
                }
            } else if !reached && w.from.eval(self.m, &f.s) {
                f.armed |= bit;
                *resets |= 1u64 << self.obs_clock[k];
            }
        }
    }

    /// The effects of one labelled step on the timed part; pushes the edge.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn finish(
        &self,
        f: &Full,
        i: usize,
        l: &Label,
        s2: &State,
        guard: &[Atom],
        new_man: u8,
        early: bool,
        out: &mut Vec<Edge<Box<[u8]>, Label>>,
    ) -> Result<(), VerifyError> {
        let a = self.m.sys.automaton(i);
        let mut t = Full { s: *s2, ..*f };
        let mut resets = 0u64;
        let mut copies = vec![];
        if let Cause::Recv { ch, .. } | Cause::Discard { ch } = l.cause {
            let c = ch as usize;
            let len = f.s.ch[c].len as usize;
            for k in 0..len.saturating_sub(1) {
                copies.push((self.slot_clock[c][k], self.slot_clock[c][k + 1]));
            }
        }
        // timers (re)started by the transition
        if let Some(tr) = l.transition {
            for act in &a.transitions[tr as usize].actions {
                if let Act::Start(x) = act
                    && s2.inst[i].running & x.bit() != 0
                {
                    resets |= 1u64 << self.timer_clock[i][x.index()];
                }
            }
        }
        // messages sent: new slots
        let mut lens = [0u8; crate::verify::model::MAX_CH];
        let base = if let Cause::Recv { ch, .. } | Cause::Discard { ch } = l.cause {
            Some(ch as usize)
        } else {
            None
        };
        for (c, x) in lens.iter_mut().enumerate().take(self.m.chans.len()) {
            *x = f.s.ch[c].len - (base == Some(c)) as u8;
        }
        let mut nominal = f.nominal && !early;
        for &(to, _, fate) in &l.sends[..l.nsend as usize] {
            match fate {
                Fate::Queued | Fate::Duplicated => {
                    if let Some(c) = self.m.channel_to(i, to)? {
                        let c = c as usize;
                        let n = if fate == Fate::Duplicated { 2 } else { 1 };
                        for _ in 0..n {
                            resets |= 1u64 << self.slot_clock[c][lens[c] as usize];
                            lens[c] += 1;
                        }
                    }
                    if fate == Fate::Duplicated {
                        nominal = false;
                    }
                }
                Fate::Lost | Fate::Overflow => nominal = false,
                Fate::NoReceiver => {}
            }
        }
        // manoeuvre: the event's outcome, then a command of the transition
        let mut man = new_man;
        if man != f.man[i] && man >= 2 {
            resets |= 1u64 << self.man_clock[i];
        }
        if let Some(tr) = l.transition {
            let cmd = a.transitions[tr as usize]
                .actions
                .iter()
                .rev()
                .find_map(|x| match x {
                    Act::Command { manoeuvre, .. } => Some(*manoeuvre),
                    _ => None,
                });
            if let Some(local) = cmd {
                man = match self.local_man[i].get(local.index()).copied().flatten() {
                    Some(g) => g as u8 + 2,
                    None => UNKNOWN,
                };
                if man >= 2 {
                    resets |= 1u64 << self.man_clock[i];
                }
            }
        }
        t.man[i] = man;
        t.nominal = nominal;
        self.monitors(&mut t, &mut resets);
        let mut goals = 0u64;
        if f.nominal
            && let Cause::Spont(Event::Timeout(x)) = l.cause
        {
            for (g, d) in self.goals.iter().enumerate() {
                if let GoalDef::Spurious { inst, timer } = d
                    && *inst as usize == i
                    && *timer == x
                {
                    goals |= 1u64 << g;
                }
            }
        }
        out.push(Edge {
            label: *l,
            guard: guard.to_vec(),
            copies,
            resets,
            target: self.encode(&t),
            goals,
        });
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn step(
        &self,
        f: &Full,
        i: usize,
        cause: Cause,
        ev: Option<Event>,
        s1: &State,
        guard: &[Atom],
        new_man: u8,
        early: bool,
        skip_idle: bool,
        out: &mut Vec<Edge<Box<[u8]>, Label>>,
    ) -> Result<(), VerifyError> {
        let inst = f.s.inst[i];
        let (transition, next, outputs) = match ev {
            Some(ev) => {
                let st = self.m.sys.fire(i, &inst, &ev);
                (st.transition, st.next, st.outputs)
            }
            None => (None, inst, Default::default()),
        };
        if skip_idle && transition.is_none() && next == inst {
            return Ok(());
        }
        let mut s1 = *s1;
        s1.inst[i] = next;
        let mut steps = vec![];
        self.m.emit(
            i,
            cause,
            transition,
            &outputs,
            &s1,
            &mut |l: &Label, s2: &State| steps.push((*l, *s2)),
        )?;
        for (l, s2) in steps {
            self.finish(f, i, &l, &s2, guard, new_man, early, out)?;
        }
        Ok(())
    }
}
