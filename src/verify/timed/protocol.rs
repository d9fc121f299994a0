//! The shipped protocol automata as a network of timed automata (`flotilla check --timed`).
//!
//! The discrete part is the untimed checker's state ([`crate::verify::model`]: instances and
//! FIFO channels, the same step function) plus, per instance, the manoeuvre it last
//! commanded, a "nominal" bit, and one bit per bounded-response monitor. The clocks:
//!
//! - one per timer of each instance, active while it runs: invariant `x ≤ d`, time-out at
//!   `x = d` (timers keep their exact durations);
//! - one per slot of each channel, active while a message is in it: reset when it is sent,
//!   deliverable at the head from `latency` on, delivered by `latency + jitter` (invariant);
//!   a lossy network may still lose it when it is sent, as in the untimed check;
//! - one per instance for its running manoeuvre, when that manoeuvre declares a contract:
//!   `Complete` from `min_s` on, by `max_s` (invariant); `Refused` / `InvariantViolated` at
//!   any time before, if the contract lists them;
//! - one per bounded-response goal, active while the monitor waits for its response.
//!
//! Supervisor events come only from the manoeuvre running: `Complete` of the manoeuvre
//! commanded (then its `next` runs, with its own contract), `Refused` and
//! `InvariantViolated` ending it (then the module holds position: no further supervisor
//! event until the next command). Before an instance's first command the untimed
//! environment applies (any supervisor event its state listens for, at any time). A
//! manoeuvre that declares no contract may complete at any time, if it has a termination
//! condition. `ContractExceeded` is never raised: the contracts are the assumption of the
//! proof, which the onboard monitor checks at run time. Operator commands and conditions
//! come at any time, as in the untimed check.
//!
//! A run is *nominal* while no message was lost, duplicated or dropped at a full channel and
//! no manoeuvre ended early (refused, invariant violated). `NoSpuriousTimeout` and `Within`
//! speak about nominal runs: they are what the timers must get right when the network and
//! the manoeuvres keep their bounds.

use std::path::{Path, PathBuf};

use super::system::{Atom, Cmp, Edge, TimedSystem};
use crate::manoeuvre::ManoeuvreLibrary;
use crate::manoeuvre::spec::EarlyOutcome;
use crate::protocol::format::SupervisorKind;
use crate::protocol::semantics::{Act, Event, MAX_VARS};
use crate::verify::VerifyError;
use crate::verify::error::Limit;
use crate::verify::model::{Cause, Fate, Label, MAX_CAP, MAX_INST, Model, State};
use crate::verify::props::CompiledPredicate;

/// Timing of the timed check.
#[derive(Clone, Debug, PartialEq)]
pub struct TimedOptions {
    /// Smallest delivery time of a message that is not lost (s).
    pub latency_s: f64,
    /// Delivery within `latency_s + jitter_s` (s).
    pub jitter_s: f64,
    /// Time unit of the zones (s): every duration must be a multiple of it.
    pub resolution_s: f64,
    /// Folder of manoeuvre specs with their contracts (`None`: `manoeuvres/` beside the
    /// first automata folder, if it exists).
    pub manoeuvre_dir: Option<PathBuf>,
    /// Explore only nominal runs (`--nominal-only`): a step that loses, duplicates or drops
    /// a message, or ends a manoeuvre early, is not taken. `Within` and `NoSpuriousTimeout`
    /// keep their verdicts (they speak about nominal runs only); invariants, reachability
    /// and deadlocks are then decided for the nominal runs only (the untimed check decides
    /// them for every run: every timed run is a run of the untimed model).
    pub nominal_only: bool,
}

impl Default for TimedOptions {
    fn default() -> Self {
        TimedOptions {
            latency_s: 0.1,
            jitter_s: 0.02,
            resolution_s: 0.01,
            manoeuvre_dir: None,
            nominal_only: false,
        }
    }
}

/// Convert seconds to the time unit, refusing what is not a multiple of it.
pub fn units(what: &str, s: f64, res: f64) -> Result<i32, Limit> {
    let u = s / res;
    if !(s.is_finite() && s >= 0.0 && u < 1e9) || (u - u.round()).abs() > 1e-6 {
        return Err(Limit::Timed(format!(
            "{what} = {s} s is not a non-negative multiple of the resolution {res} s"
        )));
    }
    Ok(u.round() as i32)
}

/// A manoeuvre the instances may command, with its contract in time units.
#[derive(Clone, Debug)]
pub struct ManInfo {
    /// Spec name.
    pub name: String,
    /// `(min, max)` of the contract.
    pub contract: Option<(i32, i32)>,
    /// May complete (has a termination condition).
    pub completes: bool,
    /// May be refused / violate its invariant before completing.
    pub refused: bool,
    /// See `refused`.
    pub violated: bool,
    /// Index of `next`.
    pub next: Option<usize>,
}

/// A bounded-response goal: on nominal runs, `reach` within `within` of `from`.
#[derive(Clone, Debug)]
pub struct WithinGoal {
    /// Time bound (units).
    pub within: i32,
    /// Trigger.
    pub from: CompiledPredicate,
    /// Response.
    pub reach: CompiledPredicate,
}

/// What a goal bit means.
#[derive(Clone, Debug)]
pub enum GoalDef {
    /// Hit where the predicate is false.
    Invariant(CompiledPredicate),
    /// Hit where the predicate is true.
    Reach(CompiledPredicate),
    /// Hit by the time-out of `timer` of instance `inst` on a nominal run.
    Spurious {
        /// Instance.
        inst: u8,
        /// Timer.
        timer: u8,
    },
    /// Hit where the monitor `k` waits longer than its bound.
    Within(usize),
}

/// The decoded discrete state.
#[derive(Clone, Copy, Debug)]
pub struct Full {
    /// The untimed state.
    pub s: State,
    /// Per instance: 0 before any command, 1 holding (no supervisor event), 2 + g running
    /// manoeuvre g.
    pub man: [u8; MAX_INST],
    /// No loss, duplication, overflow or early end so far.
    pub nominal: bool,
    /// Bit per bounded-response monitor: waiting.
    pub armed: u64,
}

const UNKNOWN: u8 = 0;
const IDLE: u8 = 1;

/// The protocol network as a [`TimedSystem`].
pub struct ProtocolTimed<'a> {
    /// The untimed model.
    pub m: &'a Model,
    /// Resolution (s per unit).
    pub res: f64,
    dmin: i32,
    dmax: i32,
    timer_clock: Vec<Vec<u16>>,
    timer_dur: Vec<Vec<i32>>,
    slot_clock: Vec<[u16; MAX_CAP]>,
    man_clock: Vec<u16>,
    obs_clock: Vec<u16>,
    n_clocks: usize,
    /// The manoeuvre table.
    pub mans: Vec<ManInfo>,
    /// Per instance and manoeuvre: the local id in the instance's automaton.
    man_local: Vec<Vec<Option<u8>>>,
    /// Per instance and local manoeuvre id: the table index.
    local_man: Vec<Vec<Option<usize>>>,
    /// Goals.
    pub goals: Vec<GoalDef>,
    /// Bounded-response monitors.
    pub withins: Vec<WithinGoal>,
    within_goal: Vec<u16>,
    nominal_only: bool,
}

/// The manoeuvre folder: the option, else `manoeuvres/` beside the first automata folder.
pub fn manoeuvre_dir(opt: &TimedOptions, paths: &[PathBuf]) -> Option<PathBuf> {
    if let Some(d) = &opt.manoeuvre_dir {
        return Some(d.clone());
    }
    let first = paths.first()?;
    let dir = if first.is_dir() {
        first.clone()
    } else {
        first.parent()?.to_path_buf()
    };
    let cand = dir.parent().unwrap_or(Path::new(".")).join("manoeuvres");
    cand.is_dir().then_some(cand)
}

impl<'a> ProtocolTimed<'a> {
    /// Build the timed network of `m` with `goals` (the within monitors referenced by
    /// [`GoalDef::Within`]).
    pub fn new(
        m: &'a Model,
        opt: &TimedOptions,
        library: Option<&ManoeuvreLibrary>,
        goals: Vec<GoalDef>,
        withins: Vec<WithinGoal>,
    ) -> Result<Self, VerifyError> {
        let res = opt.resolution_s;
        if !(res.is_finite() && res > 0.0) {
            return Err(Limit::Timed(format!("resolution {res} s must be > 0")).into());
        }
        let dmin = units("latency", opt.latency_s, res)?;
        let dmax = dmin + units("jitter", opt.jitter_s, res)?;
        let mut next = 1u16;
        let mut alloc = || {
            let c = next;
            next += 1;
            c
        };
        let mut timer_clock = vec![];
        let mut timer_dur = vec![];
        for i in 0..m.n_inst {
            let a = m.sys.automaton(i);
            let mut cl = vec![];
            let mut du = vec![];
            for (name, d) in &a.timers {
                cl.push(alloc());
                du.push(units(&format!("timer {name} of {}", a.name), *d, res)?);
            }
            timer_clock.push(cl);
            timer_dur.push(du);
        }
        let mut slot_clock = vec![];
        for _ in 0..m.chans.len() {
            let mut s = [0u16; MAX_CAP];
            for x in s.iter_mut().take(m.net.capacity) {
                *x = alloc();
            }
            slot_clock.push(s);
        }
        let mut mans = vec![];
        if let Some(lib) = library {
            for c in lib.specs() {
                let contract = match &c.spec.contract {
                    None => None,
                    Some(k) => Some((
                        units(&format!("{}.contract.min_s", c.spec.name), k.min_s, res)?,
                        units(&format!("{}.contract.max_s", c.spec.name), k.max_s, res)?,
                    )),
                };
                let early = c.spec.contract.as_ref().map(|k| k.early.clone());
                let has = |o: EarlyOutcome| early.as_ref().is_none_or(|e| e.contains(&o));
                mans.push(ManInfo {
                    name: c.spec.name.clone(),
                    contract,
                    completes: c.termination.is_some(),
                    refused: has(EarlyOutcome::Refused),
                    violated: has(EarlyOutcome::InvariantViolated),
                    next: c.next,
                });
            }
        }
        if mans.len() > 250 {
            return Err(Limit::Timed("more than 250 manoeuvre specs".into()).into());
        }
        let man_clock = (0..m.n_inst).map(|_| alloc()).collect();
        let mut within_goal = vec![0u16; withins.len()];
        for (g, d) in goals.iter().enumerate() {
            if let GoalDef::Within(k) = d {
                within_goal[*k] = g as u16;
            }
        }
        let obs_clock = withins.iter().map(|_| alloc()).collect();
        let n_clocks = next as usize - 1;
        if n_clocks > 62 {
            return Err(Limit::Timed(format!(
                "{n_clocks} clocks needed (timers, channel slots, manoeuvres, monitors); at most 62"
            ))
            .into());
        }
        let man_local = (0..m.n_inst)
            .map(|i| {
                let a = m.sys.automaton(i);
                mans.iter().map(|x| a.manoeuvre_id(&x.name)).collect()
            })
            .collect();
        let local_man = (0..m.n_inst)
            .map(|i| {
                let a = m.sys.automaton(i);
                a.manoeuvres
                    .iter()
                    .map(|n| mans.iter().position(|x| &x.name == n))
                    .collect()
            })
            .collect();
        Ok(ProtocolTimed {
            m,
            res,
            dmin,
            dmax,
            timer_clock,
            timer_dur,
            slot_clock,
            man_clock,
            obs_clock,
            n_clocks,
            mans,
            man_local,
            local_man,
            goals,
            withins,
            within_goal,
            nominal_only: opt.nominal_only,
        })
    }

    /// Number of clocks.
    pub fn clocks_count(&self) -> usize {
        self.n_clocks
    }

    /// The clock of bounded-response monitor `k`.
    pub fn monitor_clock(&self, k: usize) -> usize {
        self.obs_clock[k] as usize
    }

    /// The atoms of a zone goal (`None` for discrete and edge goals).
    pub fn goal_atoms(&self, g: usize) -> Option<Vec<Atom>> {
        match self.goals[g] {
            GoalDef::Within(k) => Some(vec![Atom::new(
                self.obs_clock[k] as usize,
                Cmp::Gt,
                self.withins[k].within,
            )]),
            _ => None,
        }
    }

    /// Encode a decoded state.
    pub fn encode(&self, f: &Full) -> Box<[u8]> {
        let mut v = Vec::with_capacity(64);
        for i in 0..self.m.n_inst {
            let x = &f.s.inst[i];
            let nv = self.m.sys.automaton(i).vars.len();
            v.push(x.state);
            v.extend_from_slice(&x.running.to_le_bytes());
            v.extend(x.vars[..nv].iter().map(|&b| b as u8));
            v.push(f.man[i]);
        }
        for c in 0..self.m.chans.len() {
            let q = &f.s.ch[c];
            v.push(q.len);
            for k in 0..q.len as usize {
                v.extend_from_slice(&q.items[k].to_le_bytes());
            }
        }
        v.push(f.nominal as u8);
        let nb = self.withins.len().div_ceil(8);
        v.extend_from_slice(&f.armed.to_le_bytes()[..nb]);
        v.into_boxed_slice()
    }

    /// Decode an encoded state.
    pub fn decode(&self, b: &[u8]) -> Full {
        let mut f = Full {
            s: self.m.initial(),
            man: [0; MAX_INST],
            nominal: true,
            armed: 0,
        };
        let mut p = 0;
        for i in 0..self.m.n_inst {
            let nv = self.m.sys.automaton(i).vars.len();
            let x = &mut f.s.inst[i];
            x.state = b[p];
            x.running = u16::from_le_bytes([b[p + 1], b[p + 2]]);
            p += 3;
            x.vars = [0; MAX_VARS];
            for k in 0..nv {
                x.vars[k] = b[p + k] as i8;
            }
            p += nv;
            f.man[i] = b[p];
            p += 1;
        }
        for c in 0..self.m.chans.len() {
            let q = &mut f.s.ch[c];
            q.len = b[p];
            p += 1;
            q.items = [0; MAX_CAP];
            for k in 0..q.len as usize {
                q.items[k] = u16::from_le_bytes([b[p], b[p + 1]]);
                p += 2;
            }
        }
        f.nominal = b[p] != 0;
        p += 1;
        let nb = self.withins.len().div_ceil(8);
        let mut a = [0u8; 8];
        a[..nb].copy_from_slice(&b[p..p + nb]);
        f.armed = u64::from_le_bytes(a);
        f
    }

    /// The manoeuvre an instance runs, by name (`None` before any command or while holding).
    pub fn running(&self, f: &Full, i: usize) -> Option<&str> {
        (f.man[i] >= 2).then(|| self.mans[f.man[i] as usize - 2].name.as_str())
    }

    fn monitors(&self, f: &mut Full, resets: &mut u64) {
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
    fn finish(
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
                    && s2.inst[i].running & (1 << x) != 0
                {
                    resets |= 1u64 << self.timer_clock[i][*x as usize];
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
                man = match self.local_man[i].get(local as usize).copied().flatten() {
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
    fn step(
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
            let a = self.m.sys.automaton(i);
            let inst = f.s.inst[i];
            // time-outs: exactly at the duration
            for (k, &c) in self.timer_clock[i].iter().enumerate() {
                if inst.running & (1 << k) != 0 {
                    let g = [Atom::new(c as usize, Cmp::Eq, self.timer_dur[i][k])];
                    let ev = Event::Timeout(k as u8);
                    self.step(
                        &f,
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
            // supervisor events of the running manoeuvre
            match f.man[i] {
                UNKNOWN => {
                    evs.clear();
                    a.spontaneous_events(&inst, &mut evs);
                    for ev in evs.iter() {
                        if let Event::Supervisor { kind, .. } = ev {
                            let early = *kind != SupervisorKind::Complete;
                            self.step(
                                &f,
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
                            &f,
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
                                &f,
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
            // operator commands and conditions: any time
            evs.clear();
            a.spontaneous_events(&inst, &mut evs);
            for ev in evs.iter() {
                if matches!(ev, Event::Operator(_) | Event::Condition(_)) {
                    self.step(
                        &f,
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
                        &f,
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
                let from = self.m.sys.instances[self.m.chans[c as usize].0 as usize].module;
                let ev = self.m.sys.receive_event(i, from, self.m.wire(code));
                self.step(
                    &f,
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
