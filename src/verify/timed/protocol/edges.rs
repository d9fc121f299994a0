//! [`ProtocolTimed`] as a [`TimedSystem`]: clocks, invariants, edges and goals.

use super::*;

impl TimedSystem for ProtocolTimed<'_> {
    type State = Box<[u8]>;
    type Label = Label;

    fn clocks(&self) -> usize {
        self.n_clocks
    }

    fn max_constants(&self) -> Vec<i32> {
        let mut mx = vec![0; self.n_clocks + 1];
        for (i, cl) in self.timer_clock.iter().enumerate() {
            for (k, &c) in cl.iter().enumerate() {
                mx[c as usize] = self.timer_dur[i][k];
            }
        }
        for s in &self.slot_clock {
            for &c in s.iter().take(self.m.net.capacity) {
                mx[c as usize] = self.dmax;
            }
        }
        let top = self
            .mans
            .iter()
            .filter_map(|x| x.contract.map(|c| c.1))
            .max()
            .unwrap_or(0);
        for &c in &self.man_clock {
            mx[c as usize] = top;
        }
        for (k, &c) in self.obs_clock.iter().enumerate() {
            mx[c as usize] = self.withins[k].within;
        }
        mx
    }

    fn goals(&self) -> usize {
        self.goals.len()
    }

    fn initial(&self) -> Box<[u8]> {
        let mut f = Full {
            s: self.m.initial(),
            man: [UNKNOWN; MAX_INST],
            nominal: true,
            armed: 0,
        };
        let mut r = 0;
        self.monitors(&mut f, &mut r);
        self.encode(&f)
    }

    fn active(&self, b: &Box<[u8]>) -> u64 {
        let f = self.decode(b);
        let mut bits = 0u64;
        for i in 0..self.m.n_inst {
            for (k, &c) in self.timer_clock[i].iter().enumerate() {
                if f.s.inst[i].running & (1 << k) != 0 {
                    bits |= 1u64 << c;
                }
            }
            if f.man[i] >= 2 && self.mans[f.man[i] as usize - 2].contract.is_some() {
                bits |= 1u64 << self.man_clock[i];
            }
        }
        for (c, s) in self.slot_clock.iter().enumerate() {
            for &x in s.iter().take(f.s.ch[c].len as usize) {
                bits |= 1u64 << x;
            }
        }
        for (k, &c) in self.obs_clock.iter().enumerate() {
            if f.armed & (1u64 << k) != 0 {
                bits |= 1u64 << c;
            }
        }
        bits
    }

    fn invariant(&self, b: &Box<[u8]>, out: &mut Vec<Atom>) {
        let f = self.decode(b);
        for i in 0..self.m.n_inst {
            for (k, &c) in self.timer_clock[i].iter().enumerate() {
                if f.s.inst[i].running & (1 << k) != 0 {
                    out.push(Atom::new(c as usize, Cmp::Le, self.timer_dur[i][k]));
                }
            }
            if f.man[i] >= 2
                && let Some((_, max)) = self.mans[f.man[i] as usize - 2].contract
            {
                out.push(Atom::new(self.man_clock[i] as usize, Cmp::Le, max));
            }
        }
        for (c, s) in self.slot_clock.iter().enumerate() {
            for &x in s.iter().take(f.s.ch[c].len as usize) {
                out.push(Atom::new(x as usize, Cmp::Le, self.dmax));
            }
        }
    }

    fn edges(
        &self,
        b: &Box<[u8]>,
        out: &mut Vec<Edge<Box<[u8]>, Label>>,
    ) -> Result<(), VerifyError> {
        let f = self.decode(b);
        let mut evs = vec![];
        for i in 0..self.m.n_inst {
            self.timeout_edges(&f, i, out)?;
            self.supervisor_edges(&f, i, &mut evs, out)?;
            self.environment_edges(&f, i, &mut evs, out)?;
            self.delivery_edges(&f, i, out)?;
        }
        Ok(())
    }

    fn state_goals(&self, b: &Box<[u8]>) -> u64 {
        let f = self.decode(b);
        let mut bits = 0u64;
        for (g, d) in self.goals.iter().enumerate() {
            let hit = match d {
                GoalDef::Invariant(p) => !p.eval(self.m, &f.s),
                GoalDef::Reach(p) => p.eval(self.m, &f.s),
                _ => false,
            };
            if hit {
                bits |= 1u64 << g;
            }
        }
        bits
    }

    fn zone_goals(&self, b: &Box<[u8]>, out: &mut Vec<(u16, Vec<Atom>)>) {
        let f = self.decode(b);
        for (k, w) in self.withins.iter().enumerate() {
            if f.armed & (1u64 << k) != 0 {
                out.push((
                    self.within_goal[k],
                    vec![Atom::new(self.obs_clock[k] as usize, Cmp::Gt, w.within)],
                ));
            }
        }
    }

    fn is_final(&self, b: &Box<[u8]>) -> bool {
        self.m.is_final(&self.decode(b).s)
    }

    fn prune(&self, b: &Box<[u8]>) -> bool {
        self.nominal_only && !self.decode(b).nominal
    }
}

impl ProtocolTimed<'_> {
    /// Instance `i`'s time-outs: exactly at the timers' durations.
    fn timeout_edges(
        &self,
        f: &Full,
        i: usize,
        out: &mut Vec<Edge<Box<[u8]>, Label>>,
    ) -> Result<(), VerifyError> {
        let inst = f.s.inst[i];
        // time-outs: exactly at the duration
        for (k, &c) in self.timer_clock[i].iter().enumerate() {
            if inst.running & (1 << k) != 0 {
                let g = [Atom::new(c as usize, Cmp::Eq, self.timer_dur[i][k])];
                let ev = Event::Timeout(TimerId::new(k));
                self.step(
                    f,
                    i,
                    Cause::Spont(ev),
                    Some(ev),
                    &f.s,
                    &g,
                    f.man[i],
                    false,
                    false,
                    out,
                )?;
            }
        }
        Ok(())
    }

    /// Instance `i`'s supervisor events: those of the manoeuvre running (before its first
    /// command, any it listens for).
    fn supervisor_edges(
        &self,
        f: &Full,
        i: usize,
        evs: &mut Vec<Event>,
        out: &mut Vec<Edge<Box<[u8]>, Label>>,
    ) -> Result<(), VerifyError> {
        let a = self.m.sys.automaton(i);
        let inst = f.s.inst[i];
        // supervisor events of the running manoeuvre
        match f.man[i] {
            UNKNOWN => {
                evs.clear();
                a.spontaneous_events(&inst, evs);
                for ev in evs.iter() {
                    if let Event::Supervisor { kind, .. } = ev {
                        let early = *kind != SupervisorKind::Complete;
                        self.step(
                            f,
                            i,
                            Cause::Spont(*ev),
                            Some(*ev),
                            &f.s,
                            &[],
                            UNKNOWN,
                            early,
                            true,
                            out,
                        )?;
                    }
                }
            }
            IDLE => {}
            g => {
                let gi = g as usize - 2;
                let info = &self.mans[gi];
                let local = self.man_local[i][gi];
                let mc = self.man_clock[i] as usize;
                if info.completes {
                    let ev = Event::Supervisor {
                        kind: SupervisorKind::Complete,
                        manoeuvre: local,
                    };
                    let guard: Vec<Atom> = match info.contract {
                        Some((min, _)) if min > 0 => vec![Atom::new(mc, Cmp::Ge, min)],
                        _ => vec![],
                    };
                    let nm = info.next.map(|n| n as u8 + 2).unwrap_or(IDLE);
                    self.step(
                        f,
                        i,
                        Cause::Spont(ev),
                        Some(ev),
                        &f.s,
                        &guard,
                        nm,
                        false,
                        false,
                        out,
                    )?;
                }
                for (kind, ok) in [
                    (SupervisorKind::Refused, info.refused),
                    (SupervisorKind::InvariantViolated, info.violated),
                ] {
                    if ok {
                        let ev = Event::Supervisor {
                            kind,
                            manoeuvre: local,
                        };
                        self.step(
                            f,
                            i,
                            Cause::Spont(ev),
                            Some(ev),
                            &f.s,
                            &[],
                            IDLE,
                            true,
                            false,
                            out,
                        )?;
                    }
                }
            }
        }
        Ok(())
    }

    /// Instance `i`'s operator commands and conditions: at any time.
    fn environment_edges(
        &self,
        f: &Full,
        i: usize,
        evs: &mut Vec<Event>,
        out: &mut Vec<Edge<Box<[u8]>, Label>>,
    ) -> Result<(), VerifyError> {
        let a = self.m.sys.automaton(i);
        let inst = f.s.inst[i];
        // operator commands and conditions: any time
        evs.clear();
        a.spontaneous_events(&inst, evs);
        for ev in evs.iter() {
            if matches!(ev, Event::Operator(_) | Event::Condition(_)) {
                self.step(
                    f,
                    i,
                    Cause::Spont(*ev),
                    Some(*ev),
                    &f.s,
                    &[],
                    f.man[i],
                    false,
                    true,
                    out,
                )?;
            }
        }
        Ok(())
    }

    /// Instance `i`'s deliveries: the head of each inbound channel, from the latency on.
    fn delivery_edges(
        &self,
        f: &Full,
        i: usize,
        out: &mut Vec<Edge<Box<[u8]>, Label>>,
    ) -> Result<(), VerifyError> {
        // the head of each inbound channel, from the latency on
        for &c in &self.m.inbound[i] {
            let ch = &f.s.ch[c as usize];
            if ch.len == 0 {
                continue;
            }
            let code = ch.items[0];
            let mut s1 = f.s;
            {
                let q = &mut s1.ch[c as usize];
                q.items.copy_within(1.., 0);
                q.items[MAX_CAP - 1] = 0;
                q.len -= 1;
            }
            let g = [Atom::new(
                self.slot_clock[c as usize][0] as usize,
                Cmp::Ge,
                self.dmin,
            )];
            if self.m.is_copy(code) {
                self.step(
                    f,
                    i,
                    Cause::Discard { ch: c },
                    None,
                    &s1,
                    &g,
                    f.man[i],
                    false,
                    false,
                    out,
                )?;
                continue;
            }
            let from = self.m.sys.instances[self.m.chans[c as usize].0 as usize]
                .binding
                .module;
            let ev = self.m.sys.receive_event(i, from, self.m.wire(code));
            self.step(
                f,
                i,
                Cause::Recv { ch: c, code },
                ev,
                &s1,
                &g,
                f.man[i],
                false,
                false,
                out,
            )?;
        }
        Ok(())
    }
}
