//! The parallel half of the search: successors of a run of states, canonicalised and hashed,
//! and the per-state checks evaluated on the generation threads.

use super::*;

/// Successors of a run of consecutive states, canonicalised and hashed: the part of an
/// expansion that does not touch the visited set, so that it can run on another thread while
/// the previous run is merged.
pub(super) struct Generated<const W: usize> {
    /// Per state: end index (exclusive) of its successors in `succ`.
    pub(super) ends: Vec<u32>,
    /// Successor keys, in generation order (canonical where `same` is `UNIQUE`).
    pub(super) succ: Vec<[u64; W]>,
    /// Per successor: `SELF`, `UNIQUE`, or the index (within its state's successors) of an
    /// earlier equal successor.
    pub(super) same: Vec<u32>,
    /// Per successor: hash of the canonical key (`UNIQUE` ones only; 0 otherwise).
    pub(super) hashes: Vec<u64>,
    /// Sum of the states' orbit sizes (`None`: some orbit unknown, or no symmetry).
    pub(super) orbits: Option<u64>,
    /// Per state, [`Evaluator::stride`] words: the goals it hits (see [`Evaluator::eval`]).
    pub(super) flags: Vec<u64>,
    /// Per automaton: the states its instances are in, over the run's states (bit masks).
    pub(super) seen: Vec<u64>,
    /// Partial-order reduction, per state: the range (relative to its first successor) of the
    /// successors of its ample set (`(0, 0)`: none).
    pub(super) amp: Vec<(u32, u32)>,
}

impl<const W: usize> Generated<W> {
    pub(super) fn new() -> Generated<W> {
        Generated {
            ends: vec![],
            succ: vec![],
            same: vec![],
            hashes: vec![],
            orbits: None,
            flags: vec![],
            seen: vec![],
            amp: vec![],
        }
    }

    pub(super) fn len(&self) -> usize {
        self.ends.len()
    }

    /// Empty (a part with no states).
    pub(super) fn clear(&mut self, orbits: bool) {
        self.ends.clear();
        self.succ.clear();
        self.same.clear();
        self.hashes.clear();
        self.orbits = orbits.then_some(0);
        self.flags.clear();
        self.seen.iter_mut().for_each(|x| *x = 0);
        self.amp.clear();
    }
}

/// The per-state checks (properties, home states, dead-logic marks), evaluated when a state is
/// expanded, so that they run on the generation threads; the merge applies the results in state
/// order (and evaluates the stored states left unexpanded when the search stops early), so the
/// first state hitting a goal is the same lowest id as if every state were evaluated when stored.
pub(super) struct Evaluator<'a> {
    pub(super) props: &'a [CompiledProperty],
    /// Record home states (edges are kept).
    pub(super) home: bool,
    /// Goals over all properties, in order; bit `goals` is "home state".
    pub(super) goals: usize,
    /// Words of flags per state.
    pub(super) stride: usize,
    /// Partial-order reduction: the properties' atoms (`None`: off).
    pub(super) por: Option<crate::verify::por::PorAtoms>,
    /// The checks depend on the instances' local states only (no home states, no property
    /// reading the channels): they can be memoised by local signature ([`EvalMemo`]).
    pub(super) memo: bool,
}

/// The per-state checks memoised by the instances' local fields (`Packed::local_signature`):
/// a state's flags depend on nothing else when [`Evaluator::memo`] holds, and many states share
/// their local states (they differ in the channels), so most states skip decoding and the
/// property evaluation. One per generating thread; at most [`MEMO_MAX`] signatures.
pub(super) struct EvalMemo {
    /// (signature + 1, offset into `flags`); signature 0: empty slot.
    pub(super) slots: Vec<(u64, u32)>,
    pub(super) flags: Vec<u64>,
    pub(super) len: usize,
    pub(super) bits: u32,
}

/// Largest number of signatures an [`EvalMemo`] holds (beyond: evaluated every time).
pub(super) const MEMO_MAX: usize = 1 << 21;

impl EvalMemo {
    pub(super) fn new() -> EvalMemo {
        EvalMemo {
            slots: vec![(0, 0); 1 << 10],
            flags: vec![],
            len: 0,
            bits: 10,
        }
    }

    #[inline]
    pub(super) fn home(&self, sig: u64) -> usize {
        ((sig.wrapping_add(1)).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - self.bits)) as usize
    }

    /// Offset of the flags of `sig` in `flags`.
    #[inline]
    pub(super) fn get(&self, sig: u64) -> Option<usize> {
        let mask = self.slots.len() - 1;
        let mut i = self.home(sig);
        loop {
            let (s, o) = self.slots[i];
            if s == sig.wrapping_add(1) {
                return Some(o as usize);
            }
            if s == 0 {
                return None;
            }
            i = (i + 1) & mask;
        }
    }

    pub(super) fn insert(&mut self, sig: u64, flags: &[u64]) {
        if self.len >= MEMO_MAX || sig == u64::MAX {
            return;
        }
        if 2 * (self.len + 1) > self.slots.len() {
            self.bits += 1;
            let old = std::mem::replace(&mut self.slots, vec![(0, 0); 1 << self.bits]);
            let mask = self.slots.len() - 1;
            for (s, o) in old.into_iter().filter(|x| x.0 != 0) {
                let mut i = self.home(s - 1);
                while self.slots[i].0 != 0 {
                    i = (i + 1) & mask;
                }
                self.slots[i] = (s, o);
            }
        }
        let mask = self.slots.len() - 1;
        let mut i = self.home(sig);
        while self.slots[i].0 != 0 {
            i = (i + 1) & mask;
        }
        self.slots[i] = (sig + 1, self.flags.len() as u32);
        self.flags.extend_from_slice(flags);
        self.len += 1;
    }
}

impl<'a> Evaluator<'a> {
    pub(super) fn new(
        props: &'a [CompiledProperty],
        home: bool,
        por: Option<crate::verify::por::PorAtoms>,
    ) -> Evaluator<'a> {
        let goals = props.iter().map(|p| p.goals.len()).sum::<usize>();
        let memo = !home
            && props
                .iter()
                .all(|p| p.goals.iter().all(|(_, g)| !g.reads_channels()));
        Evaluator {
            props,
            home,
            goals,
            stride: (goals + 1).div_ceil(64),
            por,
            memo,
        }
    }

    /// Evaluate state `st`: set in `flags` (`stride` words, zeroed) the bit of each goal it
    /// hits (an Invariant goal it violates, a Reachable or AlwaysReachable goal it satisfies)
    /// and bit `goals` if it is a home state; mark its local states in `seen`.
    pub(super) fn eval(&self, m: &Model, st: &State, flags: &mut [u64], seen: &mut [u64]) {
        for i in 0..m.n_inst {
            seen[m.sys.instances[i].automaton] |= 1 << st.inst[i].state.0;
        }
        if self.home && m.is_home(st) {
            flags[self.goals / 64] |= 1 << (self.goals % 64);
        }
        let mut b = 0usize;
        for p in self.props {
            for (_, cp) in &p.goals {
                let v = cp.eval(m, st);
                let hit = match p.kind {
                    CheckKind::Invariant => !v,
                    CheckKind::Reachable | CheckKind::AlwaysReachable => v,
                };
                if hit {
                    flags[b / 64] |= 1 << (b % 64);
                }
                b += 1;
            }
        }
    }
}

/// Generate the successors of the states whose keys are `keys` (consecutive, `W` words each).
/// A successor equal to the (canonical) state itself, or to an earlier successor of the same
/// state, needs no canonical form and no lookup: same id.
pub(super) fn generate<const W: usize>(
    m: &Model,
    packed: &mut Packed,
    memo: &mut EvalMemo,
    ev: &Evaluator,
    keys: &[u64],
    orbits: bool,
    out: &mut Generated<W>,
) -> Result<(), VerifyError> {
    out.clear(orbits);
    out.seen.resize(m.sys.automata.len(), 0);
    let mut batch: Vec<([u64; W], u8)> = Vec::with_capacity(64);
    let mut st = m.initial();
    for chunk in keys.chunks_exact(W) {
        let mut key = [0u64; W];
        key.copy_from_slice(chunk);
        let at = out.flags.len();
        out.flags.resize(at + ev.stride, 0);
        let sig = if ev.memo {
            packed.local_signature(&key)
        } else {
            None
        };
        match sig.and_then(|s| memo.get(s)) {
            Some(o) => out.flags[at..].copy_from_slice(&memo.flags[o..o + ev.stride]),
            None => {
                packed.decode(m, &key, &mut st);
                ev.eval(m, &st, &mut out.flags[at..], &mut out.seen);
                if let Some(s) = sig {
                    memo.insert(s, &out.flags[at..]);
                }
            }
        }
        let ctx = packed.moved_context(&key);
        if let Some(f) = out.orbits.as_mut() {
            match packed.orbit_size_ctx(m, &key, ctx.as_ref()) {
                Some(n) => *f += n,
                None => out.orbits = None,
            }
        }
        batch.clear();
        packed.successors(m, &key, &mut batch)?;
        if let Some(atoms) = &ev.por {
            let mut r = (0u32, 0u32);
            if let Some(p) = packed.ample(m, &key, atoms)? {
                let lo = batch.iter().position(|x| x.1 == p).unwrap_or(batch.len());
                let hi = lo + batch[lo..].iter().take_while(|x| x.1 == p).count();
                r = (lo as u32, hi as u32);
            }
            out.amp.push(r);
        }
        // Successors of different instances are never equal unless both are the state itself
        // (a step changes its own instance's field or pops one of its own inbound channels):
        // duplicates are only searched among the same instance's successors, which are
        // consecutive.
        // The state's successors are written in place (one resize each, no push per
        // successor), then canonicalised and hashed where they are new to the state.
        let base = out.succ.len();
        let n = batch.len();
        out.succ.extend(batch.iter().map(|x| x.0));
        out.same.resize(base + n, UNIQUE);
        out.hashes.resize(base + n, 0);
        let (succ, same, hashes) = (
            &mut out.succ[base..],
            &mut out.same[base..],
            &mut out.hashes[base..],
        );
        let mut lo = 0usize;
        for j in 0..n {
            let (k, mover) = batch[j];
            if j > 0 && batch[j - 1].1 != mover {
                lo = j;
            }
            let s = if k == key {
                SELF
            } else {
                batch[lo..j]
                    .iter()
                    .position(|x| x.0 == k)
                    .map_or(UNIQUE, |p| (lo + p) as u32)
            };
            if s == UNIQUE {
                packed.canon_moved(m, &mut succ[j], ctx.as_ref(), mover);
                hashes[j] = hash(&succ[j]);
            } else {
                same[j] = s;
            }
        }
        out.ends.push(out.succ.len() as u32);
    }
    Ok(())
}
