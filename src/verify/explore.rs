//! Explicit-state breadth-first exploration: bit-packed keys ([`Packed`]), a hand-written
//! open-addressing visited set holding the keys inline, BFS parents, optional petgraph edge
//! graph.

use petgraph::csr::Csr;
use petgraph::visit::{Dfs, VisitMap};

/// The reachable graph: one node per state (its id), one edge per distinct successor,
/// compressed sparse rows (4 bytes per edge).
pub type StateGraph = Csr<(), (), petgraph::Directed, u32>;

use serde::Serialize;

use super::VerifyError;
use super::error::{Internal, Limit};
use super::model::{Model, State};
use super::packed::Packed;
use super::props::{CheckKind, CompiledProperty};

/// Fast hash of a packed key (FxHash-style word mixing).
#[inline]
fn hash<const W: usize>(k: &[u64; W]) -> u64 {
    let mut h: u64 = 0x243f_6a88_85a3_08d3;
    for &w in k {
        h = (h.rotate_left(5) ^ w).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    h ^ (h >> 29)
}

/// The visited set: an open-addressing table (linear probing, load ≤ 0.7) holding the packed
/// keys themselves, so that a lookup touches one cache line and no arena. Slots hold the keys
/// bitwise inverted, so that the all-zero slot is empty ([`Packed`] keeps one bit of every key
/// zero, so no inverted key is all zeros) and a fresh table needs no fill: an anonymous
/// mapping is zero already. State ids are only kept
/// (`ids`) when edges are needed: without edges a hit needs no id.
struct Table<const W: usize> {
    slots: Slots,
    n_slots: usize,
    ids: Vec<u32>,
    with_ids: bool,
    bits: u32,
    len: usize,
    /// Bitstate mode: the visited set is this bit array (`2^bits` bits, two per state) and
    /// `slots` stays empty.
    bitset: Option<Slots>,
}

/// Smallest and largest `--bitstate` (log2 of the bit array's size in bits).
pub const BITSTATE_MIN: u32 = 16;
/// See [`BITSTATE_MIN`]: 2^40 bits are 128 GiB.
pub const BITSTATE_MAX: u32 = 40;

/// `same` marks of a batch: the successor is the expanded state itself / new to the batch.
const SELF: u32 = u32::MAX - 1;
const UNIQUE: u32 = u32::MAX;

/// Backing memory of the table. Large tables are anonymous mappings advised for transparent
/// huge pages: the probes are random, and with 4 KiB pages each one is also a TLB miss.
enum Slots {
    Map(memmap2::MmapMut),
    Vec(Vec<u64>),
}

impl Slots {
    /// All-zero words (a fresh anonymous mapping is zero already: nothing to write, and pages
    /// never touched take no memory).
    fn zeroed(words: usize) -> Slots {
        if words * 8 >= 4 << 20
            && let Ok(map) = memmap2::MmapMut::map_anon(words * 8)
        {
            #[cfg(target_os = "linux")]
            let _ = map.advise(memmap2::Advice::HugePage); // a hint; without it, 4 KiB pages
            return Slots::Map(map);
        }
        Slots::Vec(vec![0; words])
    }

    #[inline]
    fn get<const W: usize>(&self) -> &[[u64; W]] {
        match self {
            Slots::Map(m) => bytemuck::cast_slice(&m[..]),
            Slots::Vec(v) => bytemuck::cast_slice(v),
        }
    }

    #[inline]
    fn get_mut<const W: usize>(&mut self) -> &mut [[u64; W]] {
        match self {
            Slots::Map(m) => bytemuck::cast_slice_mut(&mut m[..]),
            Slots::Vec(v) => bytemuck::cast_slice_mut(v),
        }
    }
}

/// A hint to the CPU to bring the cache line of `x` in; no effect on the program's meaning.
#[inline(always)]
fn prefetch<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults and has no architectural effect; the address is that
    // of a live reference.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>((x as *const T).cast::<i8>());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}

/// Successors ahead of the one being inserted whose home slots are prefetched.
const PREFETCH_AHEAD: usize = 24;

#[inline]
fn is_empty<const W: usize>(k: &[u64; W]) -> bool {
    k.iter().all(|&w| w == 0)
}

impl<const W: usize> Table<W> {
    fn new(with_ids: bool) -> Table<W> {
        let bits = 10;
        Table {
            slots: Slots::zeroed(W << bits),
            n_slots: 1 << bits,
            ids: if with_ids { vec![0; 1 << bits] } else { vec![] },
            with_ids,
            bits,
            len: 0,
            bitset: None,
        }
    }

    /// A bitstate table of `2^bits` bits (no ids: no edges).
    fn bitstate(bits: u32) -> Table<W> {
        let words = (1usize << bits.max(6)) / 64;
        let set = Slots::zeroed(words);
        Table {
            slots: Slots::Vec(vec![]),
            n_slots: 0,
            ids: vec![],
            with_ids: false,
            bits,
            len: 0,
            bitset: Some(set),
        }
    }

    /// The two bit positions of a state with hash `h` in a bitstate table: two independent
    /// `bits`-bit slices of `h` and of a second mix of it.
    #[inline]
    fn bit_positions(&self, h: u64) -> (usize, usize) {
        let b = self.bits;
        let a = h.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - b);
        let h2 = (h ^ (h >> 31)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        let c = (h2 ^ (h2 >> 29)) >> (64 - b);
        (a as usize, c as usize)
    }

    /// Fraction of the bit array's bits that are set (bitstate mode).
    fn fill(&self) -> f64 {
        match &self.bitset {
            Some(set) => {
                let words = set.get::<1>();
                let ones: u64 = words.iter().map(|w| u64::from(w[0].count_ones())).sum();
                ones as f64 / (words.len() as f64 * 64.0)
            }
            None => 0.0,
        }
    }

    #[inline]
    fn slot(&self, h: u64) -> usize {
        (h.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - self.bits)) as usize
    }

    /// Prefetch the home slot of `h` (issued a few dozen successors ahead of their inserts, so
    /// that the table's cache misses overlap with the work in between).
    #[inline]
    fn prefetch(&self, h: u64) {
        if let Some(set) = &self.bitset {
            let (a, b) = self.bit_positions(h);
            let words = set.get::<1>();
            prefetch(&words[a / 64]);
            prefetch(&words[b / 64]);
            return;
        }
        prefetch(&self.slots.get::<W>()[self.slot(h)]);
    }

    /// The id of `k` (hash `h`) if it is stored: its id when the table keeps ids, else 0
    /// (bitstate: 0 if both its bits are set).
    #[inline]
    fn find(&self, k: &[u64; W], h: u64) -> Option<u32> {
        if let Some(set) = &self.bitset {
            let (a, b) = self.bit_positions(h);
            let words = set.get::<1>();
            let seen = words[a / 64][0] & (1u64 << (a % 64)) != 0
                && words[b / 64][0] & (1u64 << (b % 64)) != 0;
            return seen.then_some(0);
        }
        let mask = self.n_slots - 1;
        let mut i = self.slot(h);
        let slots = self.slots.get::<W>();
        let nk = k.map(|w| !w);
        loop {
            let e = &slots[i];
            if *e == nk {
                return Some(if self.with_ids { self.ids[i] } else { 0 });
            }
            if e[0] == 0 && is_empty(e) {
                return None;
            }
            i = (i + 1) & mask;
        }
    }

    /// Will the next insert grow the table (and move every slot)?
    #[inline]
    fn will_grow(&self) -> bool {
        self.bitset.is_none() && (self.len + 1) * 10 > self.n_slots * 7
    }

    /// Insert `k` with id `id`; returns `None` if it was new, else the slot that holds it
    /// (its id is `ids[slot]`, read later so that those misses overlap too).
    #[inline(always)]
    fn insert(&mut self, k: &[u64; W], h: u64, id: u32) -> Option<usize> {
        if self.bitset.is_some() {
            return self.insert_bit(h);
        }
        if self.will_grow() {
            self.grow();
        }
        let mask = self.n_slots - 1;
        let mut i = self.slot(h);
        let slots = self.slots.get_mut::<W>();
        let nk = k.map(|w| !w);
        loop {
            let e = &slots[i & mask];
            if *e == nk {
                return Some(i & mask);
            }
            if e[0] == 0 && is_empty(e) {
                slots[i & mask] = nk;
                if self.with_ids {
                    self.ids[i & mask] = id;
                }
                self.len += 1;
                return None;
            }
            i += 1;
        }
    }

    /// [`Table::insert`] of a bitstate table.
    #[inline(never)]
    fn insert_bit(&mut self, h: u64) -> Option<usize> {
        let (a, b) = self.bit_positions(h);
        let words = self.bitset.as_mut()?.get_mut::<1>();
        let (ma, mb) = (1u64 << (a % 64), 1u64 << (b % 64));
        let seen = words[a / 64][0] & ma != 0 && words[b / 64][0] & mb != 0;
        if seen {
            return Some(0);
        }
        words[a / 64][0] |= ma;
        words[b / 64][0] |= mb;
        self.len += 1;
        None
    }

    fn grow(&mut self) {
        self.bits += 1;
        self.n_slots = 1 << self.bits;
        let old = std::mem::replace(&mut self.slots, Slots::zeroed(W * self.n_slots));
        let old_ids = std::mem::take(&mut self.ids);
        if self.with_ids {
            self.ids = vec![0; self.n_slots];
        }
        let mask = self.n_slots - 1;
        let bits = self.bits;
        let slots = self.slots.get_mut::<W>();
        for (j, k) in old.get::<W>().iter().enumerate() {
            if is_empty(k) {
                continue;
            }
            let mut i =
                (hash(&k.map(|w| !w)).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - bits)) as usize;
            while !is_empty(&slots[i]) {
                i = (i + 1) & mask;
            }
            slots[i] = *k;
            if self.with_ids {
                self.ids[i] = old_ids[j];
            }
        }
    }

    fn bytes(&self) -> usize {
        match &self.bitset {
            Some(set) => set.get::<1>().len() * 8,
            None => self.n_slots * W * 8 + self.ids.len() * 4,
        }
    }
}

/// When an exploration gives up before it has seen every reachable state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// The state bound was reached.
    StateBound {
        /// The bound.
        limit: usize,
    },
    /// The time limit was reached.
    TimeLimit {
        /// The limit (s).
        seconds: f64,
    },
}

/// How far an exploration may go, and on how many threads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Stop after storing this many states.
    pub max_states: usize,
    /// Stop after this much wall time (s).
    pub max_seconds: Option<f64>,
    /// Threads: with more than one, successor generation (local moves, canonical forms,
    /// hashes) runs on `threads - 1` workers while the calling thread merges the previous
    /// run into the visited set, in state order, so that ids, parents, counts and
    /// counterexamples are those of one thread.
    pub threads: usize,
    /// Bitstate search with `2^bitstate` bits (see [`CheckOptions::bitstate`](super::CheckOptions::bitstate)).
    pub bitstate: Option<u32>,
    /// Partial-order reduction (see [`CheckOptions::por`](super::CheckOptions::por)).
    pub por: bool,
}

impl Limits {
    /// A state bound only.
    pub fn states(max_states: usize) -> Limits {
        Limits {
            max_states,
            max_seconds: None,
            threads: 1,
            bitstate: None,
            por: false,
        }
    }
}

/// What a bitstate search used, and how full its bit array ended.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Bitstate {
    /// log2 of the bit array's size in bits.
    pub bits_log2: u32,
    /// Bits set per state.
    pub hashes: u32,
    /// Fraction of the bits set at the end.
    pub fill: f64,
    /// Probability that a new state was taken for a visited one at the end of the search
    /// (`fill^hashes`): an estimate of the rate at which states were being missed.
    pub miss_probability: f64,
}

/// Progress of a running exploration.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Progress {
    /// States stored (each one checked against the invariants).
    pub states: u64,
    /// States expanded.
    pub expanded: u64,
    /// BFS depth of the state being expanded.
    pub depth: u64,
    /// Wall time since the start (s).
    pub elapsed_s: f64,
}

/// Result of an exploration.
pub struct Exploration {
    /// The key layout (and the memoised tables).
    pub packed: Packed,
    /// Packed keys in BFS order (`packed.words` words each).
    pub keys: Vec<u64>,
    /// Number of states.
    pub len: usize,
    /// Bytes of the visited set at the end (table + keys).
    pub store_bytes: usize,
    /// BFS parent of every state (root: itself).
    pub parent: Vec<u32>,
    /// First state id of each BFS level.
    pub levels: Vec<u32>,
    /// Generated transitions (state, successor) pairs, duplicates included.
    pub transitions: u64,
    /// The reachable graph (when a property needs edges).
    pub graph: Option<StateGraph>,
    /// First state without successor that is not final.
    pub deadlock: Option<u32>,
    /// Per property, per goal: first violating state (Invariant) or first satisfying state
    /// (Reachable), or a state from which the goal is unreachable (AlwaysReachable).
    pub found: Vec<Vec<Option<u32>>>,
    /// Recoverability: first state from which no home state is reachable.
    pub unrecoverable: Option<u32>,
    /// Per automaton: states reached (bit mask).
    pub states_seen: Vec<u64>,
    /// Per automaton: transitions fired.
    pub fired: Vec<Vec<bool>>,
    /// Sum of orbit sizes (the unreduced state count), with symmetry.
    pub full_states: Option<u64>,
    /// Why the exploration stopped early (`None`: every reachable state was explored).
    pub stopped: Option<Stop>,
    /// States expanded (all of them when complete).
    pub expanded: usize,
    /// Every state within this many steps of the initial state is among the stored ones
    /// (when complete: the maximum depth).
    pub complete_depth: u64,
    /// Bitstate search: the bit array's size and fill (`None`: exact search).
    pub bitstate: Option<Bitstate>,
    /// Partial-order reduction: states expanded through an ample set (`None`: off).
    pub por_ample: Option<u64>,
}

impl Exploration {
    /// The packed key of state `id`.
    pub fn key(&self, id: usize) -> &[u64] {
        let w = self.packed.words;
        &self.keys[id * w..(id + 1) * w]
    }

    /// State `id`, unpacked.
    pub fn state(&self, m: &Model, id: usize) -> State {
        let mut s = m.initial();
        self.packed.decode(m, self.key(id), &mut s);
        s
    }
}

/// Explore `m` breadth-first.
///
/// Invariants and `Reachable` goals are evaluated on every stored state (when it is expanded;
/// at an early stop, the stored states left unexpanded too) and deadlocks on every expanded
/// state, so when `limits` stop the search early the violations found so far are in
/// the result (with BFS parents: shortest counterexamples) and [`Exploration::stopped`] says
/// why it stopped. `progress` is called every 16 384 expanded states and at the end.
pub fn explore(
    m: &Model,
    props: &[CompiledProperty],
    need_edges: bool,
    limits: Limits,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Exploration, VerifyError> {
    if limits.bitstate.is_some() && need_edges {
        return Err(Limit::BitstateNeedsGraph(
            "recoverability or an AlwaysReachable property".into(),
        )
        .into());
    }
    if limits.por {
        if need_edges {
            return Err(
                Limit::PorProperty("recoverability or an AlwaysReachable property".into()).into(),
            );
        }
        if !m.net.lossy {
            return Err(Limit::PorNeedsLossy.into());
        }
        if m.values.is_some() {
            return Err(Limit::ValueSymmetry("not with --por".into()).into());
        }
    }
    let packed = Packed::new(m)?;
    macro_rules! go {
        ($($w:literal)*) => {
            $(if packed.words <= $w {
                return explore_w::<$w>(m, packed, props, need_edges, limits, progress);
            })*
        };
    }
    go!(1 2 3 4 6 8 12 16 24 32);
    Err(Limit::Words(packed.words).into())
}

/// Successors of a run of consecutive states, canonicalised and hashed: the part of an
/// expansion that does not touch the visited set, so that it can run on another thread while
/// the previous run is merged.
struct Generated<const W: usize> {
    /// Per state: end index (exclusive) of its successors in `succ`.
    ends: Vec<u32>,
    /// Successor keys, in generation order (canonical where `same` is `UNIQUE`).
    succ: Vec<[u64; W]>,
    /// Per successor: `SELF`, `UNIQUE`, or the index (within its state's successors) of an
    /// earlier equal successor.
    same: Vec<u32>,
    /// Per successor: hash of the canonical key (`UNIQUE` ones only; 0 otherwise).
    hashes: Vec<u64>,
    /// Sum of the states' orbit sizes (`None`: some orbit unknown, or no symmetry).
    orbits: Option<u64>,
    /// Per state, [`Evaluator::stride`] words: the goals it hits (see [`Evaluator::eval`]).
    flags: Vec<u64>,
    /// Per automaton: the states its instances are in, over the run's states (bit masks).
    seen: Vec<u64>,
    /// Partial-order reduction, per state: the range (relative to its first successor) of the
    /// successors of its ample set (`(0, 0)`: none).
    amp: Vec<(u32, u32)>,
}

impl<const W: usize> Generated<W> {
    fn new() -> Generated<W> {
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

    fn len(&self) -> usize {
        self.ends.len()
    }

    /// Empty (a part with no states).
    fn clear(&mut self, orbits: bool) {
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
struct Evaluator<'a> {
    props: &'a [CompiledProperty],
    /// Record home states (edges are kept).
    home: bool,
    /// Goals over all properties, in order; bit `goals` is "home state".
    goals: usize,
    /// Words of flags per state.
    stride: usize,
    /// Partial-order reduction: the properties' atoms (`None`: off).
    por: Option<super::por::PorAtoms>,
    /// The checks depend on the instances' local states only (no home states, no property
    /// reading the channels): they can be memoised by local signature ([`EvalMemo`]).
    memo: bool,
}

/// The per-state checks memoised by the instances' local fields (`Packed::local_signature`):
/// a state's flags depend on nothing else when [`Evaluator::memo`] holds, and many states share
/// their local states (they differ in the channels), so most states skip decoding and the
/// property evaluation. One per generating thread; at most [`MEMO_MAX`] signatures.
struct EvalMemo {
    /// (signature + 1, offset into `flags`); signature 0: empty slot.
    slots: Vec<(u64, u32)>,
    flags: Vec<u64>,
    len: usize,
    bits: u32,
}

/// Largest number of signatures an [`EvalMemo`] holds (beyond: evaluated every time).
const MEMO_MAX: usize = 1 << 21;

impl EvalMemo {
    fn new() -> EvalMemo {
        EvalMemo {
            slots: vec![(0, 0); 1 << 10],
            flags: vec![],
            len: 0,
            bits: 10,
        }
    }

    #[inline]
    fn home(&self, sig: u64) -> usize {
        ((sig.wrapping_add(1)).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - self.bits)) as usize
    }

    /// Offset of the flags of `sig` in `flags`.
    #[inline]
    fn get(&self, sig: u64) -> Option<usize> {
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

    fn insert(&mut self, sig: u64, flags: &[u64]) {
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
    fn new(
        props: &'a [CompiledProperty],
        home: bool,
        por: Option<super::por::PorAtoms>,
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
    fn eval(&self, m: &Model, st: &State, flags: &mut [u64], seen: &mut [u64]) {
        for i in 0..m.n_inst {
            seen[m.sys.instances[i].automaton] |= 1 << st.inst[i].state;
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
fn generate<const W: usize>(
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

/// The sequential half of the search: the visited set, the arena of keys, BFS parents, edges,
/// and the per-state checks applied in state order. Merging the generated successors in state
/// order gives exactly the ids (and so the parents and counterexamples) of a one-thread search.
struct Merge<'a, const W: usize> {
    m: &'a Model,
    props: &'a [CompiledProperty],
    need_edges: bool,
    max_states: usize,
    max_seconds: Option<f64>,
    t0: std::time::Instant,
    table: Table<W>,
    keys: Vec<u64>,
    parent: Vec<u32>,
    len: usize,
    cur: usize,
    st: State,
    states_seen: Vec<u64>,
    found: Vec<Vec<Option<u32>>>,
    targets: Vec<Vec<Vec<u64>>>,
    home: Vec<u64>,
    edges: Vec<(u32, u32)>,
    transitions: u64,
    deadlock: Option<u32>,
    full: Option<u64>,
    stopped: Option<Stop>,
    bfs_depth: u64,
    next_level: usize,
    next_clock: usize,
    /// Successor ids, or `PENDING | slot` until the ids of the table hits are read.
    succ: Vec<u64>,
    /// States below this id have had their checks applied.
    evaluated: usize,
    /// Partial-order reduction: states expanded through an ample set.
    por_ample: u64,
    /// Partial-order reduction: bit set of the states expanded through an ample set.
    reduced: Vec<u64>,
}

fn set_bit(v: &mut Vec<u64>, id: u32) {
    let w = id as usize / 64;
    if v.len() <= w {
        v.resize(w + 1, 0);
    }
    v[w] |= 1 << (id % 64);
}

impl<const W: usize> Merge<'_, W> {
    /// Apply the checks of state `id` (`flags` from [`Evaluator::eval`]): the first state
    /// violating an invariant or satisfying a Reachable goal, AlwaysReachable targets, home
    /// states.
    fn apply(&mut self, ev: &Evaluator, id: u32, flags: &[u64]) {
        if ev.home && flags[ev.goals / 64] & (1 << (ev.goals % 64)) != 0 {
            set_bit(&mut self.home, id);
        }
        if flags.iter().all(|&w| w == 0) {
            return;
        }
        let mut b = 0usize;
        for (k, p) in self.props.iter().enumerate() {
            for g in 0..p.goals.len() {
                if flags[b / 64] & (1 << (b % 64)) != 0 {
                    match p.kind {
                        CheckKind::Invariant | CheckKind::Reachable => {
                            if self.found[k][g].is_none() {
                                self.found[k][g] = Some(id);
                            }
                        }
                        CheckKind::AlwaysReachable => set_bit(&mut self.targets[k][g], id),
                    }
                }
                b += 1;
            }
        }
    }

    /// The cycle proviso of partial-order reduction: is every successor `lo..hi` (of state
    /// `cur`, whose successors start at `start`) either a state with a higher id (not stored
    /// yet, or stored after `cur`) or an already expanded state that was expanded *fully*?
    /// (The table keeps ids under `--por`; a bitstate table has none: there only states not
    /// stored yet pass.) Then an edge from a reduced state to a reduced state always goes to a
    /// higher id, so no cycle consists of reduced states only: every cycle of the reduced
    /// graph has a fully expanded state (C3).
    fn proviso(&self, g: &Generated<W>, cur: usize, start: usize, lo: usize, hi: usize) -> bool {
        let later = |k: &[u64; W], h: u64| match self.table.find(k, h) {
            None => true,
            Some(id) => {
                let id = id as usize;
                self.table.with_ids
                    && (id > cur
                        || (id < cur
                            && self
                                .reduced
                                .get(id / 64)
                                .is_none_or(|w| w & (1 << (id % 64)) == 0)))
            }
        };
        (lo..hi).all(|j| match g.same[j] {
            SELF => false,
            UNIQUE => later(&g.succ[j], g.hashes[j]),
            p => {
                let q = start + p as usize;
                q >= lo || later(&g.succ[q], g.hashes[q])
            }
        })
    }

    /// Evaluate, sequentially, the stored states whose checks have not been applied (those a
    /// search that stopped early did not expand). Memoised by local signature as in
    /// [`generate`], with a memo of its own: a hit then means this loop has already marked the
    /// signature's local states in `seen`.
    fn evaluate_rest(&mut self, packed: &Packed, ev: &Evaluator) {
        let mut flags = vec![0u64; ev.stride];
        let mut seen = vec![0u64; self.states_seen.len()];
        let mut memo = EvalMemo::new();
        for id in self.evaluated..self.len {
            let mut key = [0u64; W];
            key.copy_from_slice(&self.keys[id * W..(id + 1) * W]);
            let sig = if ev.memo {
                packed.local_signature(&key)
            } else {
                None
            };
            match sig.and_then(|s| memo.get(s)) {
                Some(o) => flags.copy_from_slice(&memo.flags[o..o + ev.stride]),
                None => {
                    packed.decode(self.m, &key, &mut self.st);
                    flags.iter_mut().for_each(|w| *w = 0);
                    ev.eval(self.m, &self.st, &mut flags, &mut seen);
                    if let Some(s) = sig {
                        memo.insert(s, &flags);
                    }
                }
            }
            self.apply(ev, id as u32, &flags);
        }
        for (a, s) in self.states_seen.iter_mut().zip(&seen) {
            *a |= s;
        }
        self.evaluated = self.len;
    }

    /// The end of the expansion of state `cur` (`nsucc` successors, `taken` of them kept):
    /// transitions counted, deadlock checked, the next state.
    #[inline]
    fn after_expansion(&mut self, packed: &Packed, cur: usize, nsucc: usize, taken: usize) {
        self.transitions += taken as u64;
        if nsucc == 0 && self.deadlock.is_none() {
            let key = &self.keys[cur * W..(cur + 1) * W];
            packed.decode(self.m, key, &mut self.st);
            if !self.m.is_final(&self.st) {
                self.deadlock = Some(cur as u32);
            }
        }
        self.cur += 1;
    }

    /// Merge the successors of the states `cur..cur + g.len()`. Stops (setting `stopped`) at
    /// the state bound or the time limit.
    fn merge(&mut self, packed: &Packed, ev: &Evaluator, g: &Generated<W>) {
        for (a, s) in self.states_seen.iter_mut().zip(&g.seen) {
            *a |= s;
        }
        let mut start = 0usize;
        let total = g.succ.len();
        let mut ahead = 0usize; // successors below this index have been prefetched
        for n in 0..g.len() {
            let cur = self.cur;
            if cur == self.next_level {
                self.bfs_depth += 1;
                self.next_level = self.len;
            }
            if cur >= self.next_clock {
                self.next_clock = cur + (1 << 10);
                if let Some(s) = self.max_seconds
                    && self.t0.elapsed().as_secs_f64() >= s
                {
                    self.stopped = Some(Stop::TimeLimit { seconds: s });
                    return;
                }
            }
            let end = g.ends[n] as usize;
            self.apply(ev, cur as u32, &g.flags[n * ev.stride..(n + 1) * ev.stride]);
            self.evaluated = cur + 1;
            // Prefetch the home slots of the successors up to PREFETCH_AHEAD past this
            // state's, so that the table's cache misses overlap; then the inserts, in
            // generation order.
            let until = (end + PREFETCH_AHEAD).min(total);
            for j in ahead.max(start)..until {
                if g.same[j] == UNIQUE {
                    self.table.prefetch(g.hashes[j]);
                }
            }
            ahead = ahead.max(until);
            if !self.need_edges && g.amp.is_empty() {
                // The common case (no edges, no partial-order reduction): only the new
                // successors need the table.
                for (k, (&same, &h)) in g.succ[start..end]
                    .iter()
                    .zip(g.same[start..end].iter().zip(&g.hashes[start..end]))
                {
                    if same == UNIQUE && self.table.insert(k, h, self.len as u32).is_none() {
                        if self.len >= self.max_states {
                            self.stopped = Some(Stop::StateBound {
                                limit: self.max_states,
                            });
                            return;
                        }
                        self.len += 1;
                        self.keys.extend_from_slice(k);
                        self.parent.push(cur as u32);
                    }
                }
                self.after_expansion(packed, cur, end - start, end - start);
                start = end;
                continue;
            }
            self.succ.clear();
            // Partial-order reduction: only the ample set's successors, if every one of them
            // is new (the cycle proviso); else all of them.
            let (mut from, mut to) = (start, end);
            if let Some(&(a, b)) = g.amp.get(n)
                && b > a
            {
                let (lo, hi) = (start + a as usize, start + b as usize);
                if self.proviso(g, cur, start, lo, hi) {
                    (from, to) = (lo, hi);
                    self.por_ample += 1;
                    set_bit(&mut self.reduced, cur as u32);
                }
            }
            for j in from..to {
                // An ample successor equal to an earlier successor outside the set is
                // inserted as that one.
                let (mut same, mut jj) = (g.same[j], j);
                if same != SELF && same != UNIQUE && start + (same as usize) < from {
                    (same, jj) = (UNIQUE, start + same as usize);
                }
                let id = match same {
                    SELF => cur as u64,
                    UNIQUE => {
                        let k = &g.succ[jj];
                        if self.need_edges && self.table.will_grow() {
                            resolve(&mut self.succ, &self.table.ids);
                        }
                        match self.table.insert(k, g.hashes[jj], self.len as u32) {
                            Some(slot) => PENDING | slot as u64,
                            None => {
                                if self.len >= self.max_states {
                                    self.stopped = Some(Stop::StateBound {
                                        limit: self.max_states,
                                    });
                                    return;
                                }
                                let id = self.len as u32;
                                self.len += 1;
                                self.keys.extend_from_slice(k);
                                self.parent.push(cur as u32);
                                id as u64
                            }
                        }
                    }
                    first => {
                        if self.need_edges {
                            self.succ[first as usize]
                        } else {
                            0
                        }
                    }
                };
                if self.need_edges {
                    self.succ.push(id);
                }
            }
            if self.need_edges {
                resolve(&mut self.succ, &self.table.ids);
            }
            if self.need_edges {
                self.succ.sort_unstable();
                self.succ.dedup();
                self.edges
                    .extend(self.succ.iter().map(|&t| (cur as u32, t as u32)));
            }
            self.after_expansion(packed, cur, end - start, to - from);
            start = end;
        }
        match (self.full.as_mut(), g.orbits) {
            (Some(f), Some(o)) => *f += o,
            _ => self.full = None,
        }
    }
}

/// States per generated run with one thread (small: the merge reads their keys while they
/// are still in cache).
const RUN_1: usize = 64;
/// States per generated run and worker with several threads.
const RUN_N: usize = 8192;

fn explore_w<const W: usize>(
    m: &Model,
    mut packed: Packed,
    props: &[CompiledProperty],
    need_edges: bool,
    limits: Limits,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Exploration, VerifyError> {
    let t0 = std::time::Instant::now();
    let max_states = limits.max_states.max(1);
    let mut table: Table<W> = match limits.bitstate {
        Some(b) => Table::bitstate(b),
        None => Table::new(need_edges || limits.por),
    };
    let st = m.initial();
    let mut k0 = [0u64; W];
    packed.encode(m, &st, &mut k0)?;
    packed.canon(m, &mut k0);
    table.insert(&k0, hash(&k0), 0);
    let n_aut = m.sys.automata.len();
    let mut x = Merge {
        m,
        props,
        need_edges,
        max_states,
        max_seconds: limits.max_seconds,
        t0,
        table,
        keys: k0.to_vec(),
        parent: vec![0],
        len: 1,
        cur: 0,
        st,
        states_seen: vec![0u64; n_aut],
        found: props.iter().map(|p| vec![None; p.goals.len()]).collect(),
        // Bitsets of goal states for AlwaysReachable goals.
        targets: props
            .iter()
            .map(|p| {
                if p.kind == CheckKind::AlwaysReachable {
                    vec![vec![]; p.goals.len()]
                } else {
                    vec![]
                }
            })
            .collect(),
        home: vec![],
        edges: vec![],
        transitions: 0,
        deadlock: None,
        // With value symmetry the orbits are those of the states reachable from any rotation
        // of the initial state: their sum is not the unreduced count (`packed/values.rs`).
        full: (!m.groups.is_empty() && m.values.is_none()).then_some(0),
        stopped: None,
        bfs_depth: 0,
        next_level: 1,
        next_clock: 1 << 10,
        succ: Vec::with_capacity(64),
        evaluated: 0,
        por_ample: 0,
        reduced: vec![],
    };
    let atoms = if limits.por {
        Some(super::por::PorAtoms::new(props, m.n_inst)?)
    } else {
        None
    };
    let ev = Evaluator::new(props, need_edges, atoms);
    let ev = &ev;
    let orbits = x.full.is_some();
    let threads = limits.threads.max(1);
    let mut next_report = 1usize << 14;
    // Generation: the calling thread with one thread. With more, each run of states is split
    // into `threads` consecutive parts: `threads - 1` workers (each with its own memoised
    // tables) generate the first ones while the calling thread merges the previous run, then
    // generates the last part itself. Its share adapts so that it finishes with the workers.
    let n_workers = threads.saturating_sub(1).max(1);
    let mut workers: Vec<Packed> = (0..threads).map(|_| packed.clone()).collect();
    let mut memos: Vec<EvalMemo> = (0..threads).map(|_| EvalMemo::new()).collect();
    let mut ready: Vec<Generated<W>> = (0..threads).map(|_| Generated::new()).collect();
    let mut next: Vec<Generated<W>> = (0..threads).map(|_| Generated::new()).collect();
    let mut gen_next = 0usize; // first state not generated yet
    let mut have_ready = false;
    let mut buf: Vec<u64> = vec![];
    // The calling thread's share of a run, in 1/1024ths.
    let mut own_share: usize = 256;
    while x.stopped.is_none() {
        if threads == 1 {
            if x.cur >= x.len {
                break;
            }
            let end = (x.cur + RUN_1).min(x.len);
            generate(
                m,
                &mut workers[0],
                &mut memos[0],
                ev,
                &x.keys[x.cur * W..end * W],
                orbits,
                &mut ready[0],
            )?;
            x.merge(&packed, ev, &ready[0]);
        } else {
            if !have_ready {
                if gen_next >= x.len {
                    break;
                }
                let end = (gen_next + RUN_N * threads).min(x.len);
                for r in ready.iter_mut() {
                    r.clear(orbits);
                }
                generate(
                    m,
                    &mut workers[0],
                    &mut memos[0],
                    ev,
                    &x.keys[gen_next * W..end * W],
                    orbits,
                    &mut ready[0],
                )?;
                gen_next = end;
                have_ready = true;
                continue;
            }
            // Generate the next run (states already stored): its first part on the workers
            // while the calling thread merges the ready run, then the rest here.
            let end = (gen_next + RUN_N * threads).min(x.len);
            let n = end - gen_next;
            let own = if n < 64 { n } else { n * own_share / 1024 };
            let split = end - own;
            buf.clear();
            buf.extend_from_slice(&x.keys[gen_next * W..split * W]);
            let per = (split - gen_next).div_ceil(n_workers).max(1);
            let (own_packed, worker_packed) = workers.split_last_mut().ok_or(Internal::Worker)?;
            let (own_memo, worker_memo) = memos.split_last_mut().ok_or(Internal::Worker)?;
            let (own_out, worker_out) = next.split_last_mut().ok_or(Internal::Worker)?;
            for o in worker_out.iter_mut() {
                o.clear(orbits);
            }
            let (results, main_slower) = std::thread::scope(|s| {
                let handles: Vec<_> = worker_packed
                    .iter_mut()
                    .zip(worker_memo.iter_mut())
                    .zip(worker_out.iter_mut())
                    .zip(buf.chunks(per * W))
                    .map(|(((p, memo), out), ks)| {
                        s.spawn(move || generate(m, p, memo, ev, ks, orbits, out))
                    })
                    .collect();
                for g in &ready {
                    if x.stopped.is_none() {
                        x.merge(&packed, ev, g);
                    }
                }
                let mine = generate(
                    m,
                    own_packed,
                    own_memo,
                    ev,
                    &x.keys[split * W..end * W],
                    orbits,
                    own_out,
                );
                let main_slower = handles.iter().all(|h| h.is_finished());
                let mut results = vec![mine];
                results.extend(handles.into_iter().map(|h| {
                    h.join()
                        .unwrap_or(Err(VerifyError::Internal(Internal::Worker)))
                }));
                (results, main_slower)
            });
            for r in results {
                r?;
            }
            if n >= 64 {
                own_share = if main_slower {
                    own_share.saturating_sub(16).max(16)
                } else {
                    (own_share + 16).min(1024 / threads)
                };
            }
            if end > gen_next {
                std::mem::swap(&mut ready, &mut next);
                gen_next = end;
            } else {
                have_ready = false;
            }
        }
        if x.cur >= next_report {
            progress(&Progress {
                states: x.len as u64,
                expanded: x.cur as u64,
                depth: x.bfs_depth,
                elapsed_s: t0.elapsed().as_secs_f64(),
            });
            next_report = x.cur + (1 << 14);
        }
    }
    // A search stopped early leaves stored states unexpanded: their checks are still due.
    x.evaluate_rest(&packed, ev);
    for w in &workers {
        for (a, f) in w.fired.iter().enumerate() {
            for (t, &b) in f.iter().enumerate() {
                packed.fired[a][t] |= b;
            }
        }
    }
    drop(workers);
    let Merge {
        table,
        keys,
        parent,
        len,
        cur,
        states_seen,
        mut found,
        targets,
        home,
        edges,
        transitions,
        deadlock,
        full,
        stopped,
        bfs_depth,
        por_ample,
        ..
    } = x;
    let mut levels = vec![];
    // Levels from parents: depth(id) = depth(parent) + 1, ids are in BFS order.
    let mut depth: Vec<u32> = Vec::with_capacity(len);
    levels.push(0u32);
    depth.push(0);
    for id in 1..len {
        let d = depth[parent[id] as usize] + 1;
        if d as usize >= levels.len() {
            levels.push(id as u32);
        }
        depth.push(d);
    }
    let max_depth = (levels.len() - 1) as u64;
    progress(&Progress {
        states: len as u64,
        expanded: cur as u64,
        depth: if stopped.is_some() {
            bfs_depth
        } else {
            max_depth
        },
        elapsed_s: t0.elapsed().as_secs_f64(),
    });
    let mut unrecoverable = None;
    let mut graph = None;
    if need_edges && stopped.is_none() {
        // Edges were generated in source order, targets sorted: the forward rows directly;
        // the reverse rows (for co-reachability) by a counting sort on the target.
        let rev = reversed(&edges, len)?;
        unrecoverable = not_coreachable(&rev, &home, len);
        for (k, p) in props.iter().enumerate() {
            if p.kind == CheckKind::AlwaysReachable {
                for g2 in 0..p.goals.len() {
                    found[k][g2] = not_coreachable(&rev, &targets[k][g2], len);
                }
            }
        }
        drop(rev);
        let mut g = StateGraph::from_sorted_edges(&edges)
            .map_err(|_| VerifyError::Internal(Internal::EdgesOutOfOrder))?;
        drop(edges);
        while g.node_count() < len {
            g.add_node(());
        }
        graph = Some(g);
    }
    let store_bytes = table.bytes() + keys.len() * 8;
    let bitstate = limits.bitstate.map(|b| {
        let fill = table.fill();
        Bitstate {
            bits_log2: b,
            hashes: 2,
            fill,
            miss_probability: fill * fill,
        }
    });
    drop(table);
    let fired = std::mem::take(&mut packed.fired);
    Ok(Exploration {
        packed,
        keys,
        len,
        store_bytes,
        parent,
        levels,
        transitions,
        graph,
        deadlock,
        found,
        unrecoverable,
        states_seen,
        fired,
        full_states: if stopped.is_some() { None } else { full },
        stopped,
        expanded: cur,
        complete_depth: if stopped.is_some() {
            bfs_depth
        } else {
            max_depth
        },
        bitstate,
        por_ample: limits.por.then_some(por_ample),
    })
}

/// Marks a successor whose id is still in the table slot it names.
const PENDING: u64 = 1 << 63;

/// Read the ids of the pending successors (independent loads: their misses overlap).
#[inline]
fn resolve(succ: &mut [u64], ids: &[u32]) {
    for x in succ.iter_mut() {
        if *x & PENDING != 0 {
            *x = ids[(*x & !PENDING) as usize] as u64;
        }
    }
}

/// The reverse of the sorted edge list `edges` over `n` nodes, as compressed sparse rows.
fn reversed(edges: &[(u32, u32)], n: usize) -> Result<StateGraph, VerifyError> {
    let mut start = vec![0usize; n + 1];
    for &(_, t) in edges {
        start[t as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut rev = vec![(0u32, 0u32); edges.len()];
    for &(f, t) in edges {
        let k = &mut start[t as usize];
        rev[*k] = (t, f);
        *k += 1;
    }
    let mut g = StateGraph::from_sorted_edges(&rev)
        .map_err(|_| VerifyError::Internal(Internal::EdgesOutOfOrder))?;
    while g.node_count() < n {
        g.add_node(());
    }
    Ok(g)
}

/// Lowest state id from which no state of `set` is reachable: a DFS from the set over the
/// reversed graph `rev`.
fn not_coreachable(rev: &StateGraph, set: &[u64], n: usize) -> Option<u32> {
    let mut dfs = Dfs::empty(rev);
    for (w, &bits) in set.iter().enumerate() {
        let mut b = bits;
        while b != 0 {
            let k = b.trailing_zeros() as usize;
            b &= b - 1;
            let id = w * 64 + k;
            if id < n {
                // Dfs marks a node discovered when it pops it.
                dfs.stack.push(id as u32);
            }
        }
    }
    while dfs.next(rev).is_some() {}
    (0..n as u32).find(|i| !dfs.discovered.is_visited(i))
}
