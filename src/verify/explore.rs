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
/// keys themselves, so that a lookup touches one cache line and no arena. The all-ones key
/// marks an empty slot ([`Packed`] keeps one bit of every key zero). State ids are only kept
/// (`ids`) when edges are needed: without edges a hit needs no id.
struct Table<const W: usize> {
    slots: Slots,
    n_slots: usize,
    ids: Vec<u32>,
    with_ids: bool,
    bits: u32,
    len: usize,
}

const EMPTY_WORD: u64 = u64::MAX;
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
    fn filled(words: usize) -> Slots {
        if words * 8 >= 4 << 20
            && let Ok(mut map) = memmap2::MmapMut::map_anon(words * 8)
        {
            #[cfg(target_os = "linux")]
            let _ = map.advise(memmap2::Advice::HugePage); // a hint; without it, 4 KiB pages
            bytemuck::cast_slice_mut::<u8, u64>(&mut map[..]).fill(EMPTY_WORD);
            return Slots::Map(map);
        }
        Slots::Vec(vec![EMPTY_WORD; words])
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

#[inline]
fn is_empty<const W: usize>(k: &[u64; W]) -> bool {
    k.iter().all(|&w| w == EMPTY_WORD)
}

impl<const W: usize> Table<W> {
    fn new(with_ids: bool) -> Table<W> {
        let bits = 10;
        Table {
            slots: Slots::filled(W << bits),
            n_slots: 1 << bits,
            ids: if with_ids { vec![0; 1 << bits] } else { vec![] },
            with_ids,
            bits,
            len: 0,
        }
    }

    #[inline]
    fn slot(&self, h: u64) -> usize {
        (h.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - self.bits)) as usize
    }

    /// Read the home slot of `h` (issued ahead of the inserts of a batch, so that the cache
    /// misses of a state's successors overlap).
    #[inline]
    fn touch(&self, h: u64) -> u64 {
        self.slots.get::<W>()[self.slot(h)][0]
    }

    /// Will the next insert grow the table (and move every slot)?
    #[inline]
    fn will_grow(&self) -> bool {
        (self.len + 1) * 10 > self.n_slots * 7
    }

    /// Insert `k` with id `id`; returns `None` if it was new, else the slot that holds it
    /// (its id is `ids[slot]`, read later so that those misses overlap too).
    #[inline]
    fn insert(&mut self, k: &[u64; W], h: u64, id: u32) -> Option<usize> {
        if self.will_grow() {
            self.grow();
        }
        let mask = self.n_slots - 1;
        let mut i = self.slot(h);
        let slots = self.slots.get_mut::<W>();
        loop {
            let e = &slots[i];
            if e == k {
                return Some(i);
            }
            if e[0] == EMPTY_WORD && is_empty(e) {
                slots[i] = *k;
                if self.with_ids {
                    self.ids[i] = id;
                }
                self.len += 1;
                return None;
            }
            i = (i + 1) & mask;
        }
    }

    fn grow(&mut self) {
        self.bits += 1;
        self.n_slots = 1 << self.bits;
        let old = std::mem::replace(&mut self.slots, Slots::filled(W * self.n_slots));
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
            let mut i = (hash(k).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - bits)) as usize;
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
        self.n_slots * W * 8 + self.ids.len() * 4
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

/// How far an exploration may go.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Stop after storing this many states.
    pub max_states: usize,
    /// Stop after this much wall time (s).
    pub max_seconds: Option<f64>,
}

impl Limits {
    /// A state bound only.
    pub fn states(max_states: usize) -> Limits {
        Limits {
            max_states,
            max_seconds: None,
        }
    }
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
/// Invariants and `Reachable` goals are evaluated on every new state and deadlocks on every
/// expanded state, so when `limits` stop the search early the violations found so far are in
/// the result (with BFS parents: shortest counterexamples) and [`Exploration::stopped`] says
/// why it stopped. `progress` is called every 16 384 expanded states and at the end.
pub fn explore(
    m: &Model,
    props: &[CompiledProperty],
    need_edges: bool,
    limits: Limits,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Exploration, VerifyError> {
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
    let mut table: Table<W> = Table::new(need_edges);
    let mut keys: Vec<u64> = vec![];
    let mut parent: Vec<u32> = vec![];
    let mut levels = vec![];
    let mut st = m.initial();
    let mut k0 = [0u64; W];
    packed.encode(m, &st, &mut k0)?;
    packed.canon(m, &mut k0);
    let mut init = st;
    packed.decode(m, &k0, &mut init);
    table.insert(&k0, hash(&k0), 0);
    keys.extend_from_slice(&k0);
    parent.push(0);
    let mut len = 1usize;
    let n_aut = m.sys.automata.len();
    let mut states_seen = vec![0u64; n_aut];
    let mut found: Vec<Vec<Option<u32>>> =
        props.iter().map(|p| vec![None; p.goals.len()]).collect();
    // Bitsets of goal states for AlwaysReachable goals, and home states.
    let mut targets: Vec<Vec<Vec<u64>>> = props
        .iter()
        .map(|p| {
            if p.kind == CheckKind::AlwaysReachable {
                vec![vec![]; p.goals.len()]
            } else {
                vec![]
            }
        })
        .collect();
    let mut home: Vec<u64> = vec![];
    let set_bit = |v: &mut Vec<u64>, id: u32| {
        let w = id as usize / 64;
        if v.len() <= w {
            v.resize(w + 1, 0);
        }
        v[w] |= 1 << (id % 64);
    };
    let mut on_new = |id: u32, st: &State| {
        for i in 0..m.n_inst {
            states_seen[m.sys.instances[i].automaton] |= 1 << st.inst[i].state;
        }
        if need_edges && m.is_home(st) {
            set_bit(&mut home, id);
        }
        for (k, p) in props.iter().enumerate() {
            for (g, (_, cp)) in p.goals.iter().enumerate() {
                match p.kind {
                    CheckKind::Invariant => {
                        if found[k][g].is_none() && !cp.eval(m, st) {
                            found[k][g] = Some(id);
                        }
                    }
                    CheckKind::Reachable => {
                        if found[k][g].is_none() && cp.eval(m, st) {
                            found[k][g] = Some(id);
                        }
                    }
                    CheckKind::AlwaysReachable => {
                        if cp.eval(m, st) {
                            set_bit(&mut targets[k][g], id);
                        }
                    }
                }
            }
        }
    };
    on_new(0, &init);
    let mut edges: Vec<(u32, u32)> = vec![];
    let mut transitions = 0u64;
    let mut deadlock = None;
    let mut batch: Vec<([u64; W], u8)> = Vec::with_capacity(64);
    let mut hashes: Vec<u64> = Vec::with_capacity(64);
    let mut same: Vec<u32> = Vec::with_capacity(64);
    // Successor ids, or `PENDING | slot` until the ids of the table hits are read.
    let mut succ: Vec<u64> = Vec::with_capacity(64);
    let mut cur = 0usize;
    let mut next_report = 1usize << 14;
    let mut full: Option<u64> = (!m.groups.is_empty()).then_some(0);
    let mut stopped = None;
    let mut bfs_depth = 0u64;
    let mut next_level = 1usize;
    let mut next_clock = 1usize << 10;
    'search: while cur < len {
        if cur == next_level {
            bfs_depth += 1;
            next_level = len;
        }
        if cur >= next_clock {
            next_clock = cur + (1 << 10);
            if let Some(s) = limits.max_seconds
                && t0.elapsed().as_secs_f64() >= s
            {
                stopped = Some(Stop::TimeLimit { seconds: s });
                break 'search;
            }
        }
        let mut key = [0u64; W];
        key.copy_from_slice(&keys[cur * W..(cur + 1) * W]);
        if let Some(f) = full.as_mut() {
            match packed.orbit_size(m, &key) {
                Some(n) => *f += n,
                None => full = None,
            }
        }
        batch.clear();
        packed.successors(m, &key, &mut batch)?;
        // A successor equal to the (canonical) state itself, or to an earlier successor of
        // the same batch, needs no canonical form and no lookup: same id. For the others,
        // canonical forms and hashes first, then one read of each home slot, so that the
        // table's cache misses overlap; then the inserts, in generation order.
        same.clear();
        hashes.clear();
        let ctx = packed.moved_context(&key);
        for j in 0..batch.len() {
            let (k, mover) = batch[j];
            let s = if k == key {
                SELF
            } else {
                batch[..j]
                    .iter()
                    .position(|x| x.0 == k)
                    .map_or(UNIQUE, |p| p as u32)
            };
            same.push(s);
            if s == UNIQUE {
                packed.canon_moved(m, &mut batch[j].0, ctx.as_ref(), mover);
                hashes.push(hash(&batch[j].0));
            }
        }
        let mut sink = 0u64;
        for &h in &hashes {
            sink ^= table.touch(h);
        }
        std::hint::black_box(sink);
        succ.clear();
        let mut hs = hashes.iter();
        for j in 0..batch.len() {
            let id = match same[j] {
                SELF => cur as u64,
                UNIQUE => {
                    let k = &batch[j].0;
                    let h = hs.next().copied().unwrap_or_else(|| hash(k));
                    if need_edges && table.will_grow() {
                        resolve(&mut succ, &table.ids);
                    }
                    match table.insert(k, h, len as u32) {
                        Some(slot) => PENDING | slot as u64,
                        None => {
                            if len >= max_states {
                                stopped = Some(Stop::StateBound { limit: max_states });
                                break 'search;
                            }
                            let id = len as u32;
                            len += 1;
                            keys.extend_from_slice(k);
                            parent.push(cur as u32);
                            packed.decode(m, k, &mut st);
                            on_new(id, &st);
                            id as u64
                        }
                    }
                }
                first => {
                    if need_edges {
                        succ[first as usize]
                    } else {
                        0
                    }
                }
            };
            if need_edges {
                succ.push(id);
            }
        }
        if need_edges {
            resolve(&mut succ, &table.ids);
        }
        let nsucc = batch.len();
        transitions += nsucc as u64;
        if nsucc == 0 && deadlock.is_none() {
            packed.decode(m, &key, &mut st);
            if !m.is_final(&st) {
                deadlock = Some(cur as u32);
            }
        }
        if need_edges {
            succ.sort_unstable();
            succ.dedup();
            edges.extend(succ.iter().map(|&t| (cur as u32, t as u32)));
        }
        cur += 1;
        if cur >= next_report {
            progress(&Progress {
                states: len as u64,
                expanded: cur as u64,
                depth: bfs_depth,
                elapsed_s: t0.elapsed().as_secs_f64(),
            });
            next_report = cur + (1 << 14);
        }
    }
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
