//! Explicit-state breadth-first exploration: packed state arena, hand-written open-addressing
//! visited set, BFS parents, optional petgraph edge graph.

use petgraph::graph::{Graph, NodeIndex};
use petgraph::visit::{Dfs, Reversed, VisitMap};

use super::VerifyError;
use super::model::{Label, Model, St};
use super::props::{Compiled as Prop, Kind};

const EMPTY: u64 = u64::MAX;

/// Fast hash of a packed state (FxHash-style word mixing).
#[inline]
fn hash(b: &[u8]) -> u64 {
    let mut h: u64 = 0x243f_6a88_85a3_08d3;
    let mut chunks = b.chunks_exact(8);
    for c in &mut chunks {
        let w = u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]);
        h = (h.rotate_left(5) ^ w).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    let r = chunks.remainder();
    if !r.is_empty() {
        let mut buf = [0u8; 8];
        buf[..r.len()].copy_from_slice(r);
        h = (h.rotate_left(5) ^ u64::from_le_bytes(buf)).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    h
}

/// The visited set: states packed back to back, ids in BFS order.
pub struct Store {
    /// Bytes per state.
    pub stride: usize,
    /// Packed states.
    pub arena: Vec<u8>,
    /// Slots: `tag << 32 | id` (tag = high hash bits, so most mismatches skip the arena).
    table: Vec<u64>,
    bits: u32,
    /// Number of states.
    pub len: usize,
}

impl Store {
    fn new(stride: usize) -> Store {
        let bits = 10;
        Store {
            stride,
            arena: Vec::new(),
            table: vec![EMPTY; 1 << bits],
            bits,
            len: 0,
        }
    }

    #[inline]
    fn slot(&self, h: u64) -> usize {
        (h.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - self.bits)) as usize
    }

    /// State `id`'s bytes.
    #[inline]
    pub fn get(&self, id: usize) -> &[u8] {
        &self.arena[id * self.stride..(id + 1) * self.stride]
    }

    /// Insert; returns (id, newly inserted).
    #[inline]
    fn insert(&mut self, bytes: &[u8]) -> (u32, bool) {
        if (self.len + 1) * 10 > self.table.len() * 7 {
            self.grow();
        }
        let mask = self.table.len() - 1;
        let h = hash(bytes);
        let tag = h >> 32;
        let mut k = self.slot(h);
        loop {
            let e = self.table[k];
            if e == EMPTY {
                let id = self.len as u32;
                self.table[k] = tag << 32 | id as u64;
                self.arena.extend_from_slice(bytes);
                self.len += 1;
                return (id, true);
            }
            if e >> 32 == tag && self.get((e & 0xffff_ffff) as usize) == bytes {
                return ((e & 0xffff_ffff) as u32, false);
            }
            k = (k + 1) & mask;
        }
    }

    /// Look up without inserting.
    pub fn find(&self, bytes: &[u8]) -> Option<u32> {
        let mask = self.table.len() - 1;
        let h = hash(bytes);
        let mut k = self.slot(h);
        loop {
            let e = self.table[k];
            if e == EMPTY {
                return None;
            }
            if e >> 32 == h >> 32 && self.get((e & 0xffff_ffff) as usize) == bytes {
                return Some((e & 0xffff_ffff) as u32);
            }
            k = (k + 1) & mask;
        }
    }

    fn grow(&mut self) {
        self.bits += 1;
        self.table = vec![EMPTY; 1 << self.bits];
        let mask = self.table.len() - 1;
        for id in 0..self.len {
            let h = hash(self.get(id));
            let mut k = self.slot(h);
            while self.table[k] != EMPTY {
                k = (k + 1) & mask;
            }
            self.table[k] = (h >> 32) << 32 | id as u64;
        }
    }

    /// Bytes used by the visited set (arena + table).
    pub fn bytes(&self) -> usize {
        self.arena.len() + self.table.len() * 8
    }
}

/// Result of an exploration.
pub struct Exploration {
    /// The states.
    pub store: Store,
    /// BFS parent of every state (root: itself).
    pub parent: Vec<u32>,
    /// First state id of each BFS level.
    pub levels: Vec<u32>,
    /// Generated transitions (state, successor) pairs, duplicates included.
    pub transitions: u64,
    /// The reachable graph (when a property needs edges).
    pub graph: Option<Graph<(), (), petgraph::Directed, u32>>,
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
}

/// Explore `m` breadth-first.
pub fn explore(
    m: &Model,
    props: &[Prop],
    need_edges: bool,
    max_states: usize,
    progress: &mut dyn FnMut(u64),
) -> Result<Exploration, VerifyError> {
    let mut store = Store::new(m.stride);
    let mut parent: Vec<u32> = vec![];
    let mut levels = vec![];
    let mut buf = vec![0u8; m.stride];
    let mut s = m.initial();
    let init = m.canon(&s);
    m.pack(&init, &mut buf);
    store.insert(&buf);
    parent.push(0);
    let n_aut = m.sys.automata.len();
    let mut states_seen = vec![0u64; n_aut];
    let mut fired: Vec<Vec<bool>> = m
        .sys
        .automata
        .iter()
        .map(|a| vec![false; a.transitions.len()])
        .collect();
    let mut found: Vec<Vec<Option<u32>>> =
        props.iter().map(|p| vec![None; p.goals.len()]).collect();
    // Bitsets of goal states for AlwaysReachable goals, and home states.
    let mut targets: Vec<Vec<Vec<u64>>> = props
        .iter()
        .map(|p| {
            if p.kind == Kind::AlwaysReachable {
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
    let on_new = |id: u32,
                  st: &St,
                  found: &mut Vec<Vec<Option<u32>>>,
                  targets: &mut Vec<Vec<Vec<u64>>>,
                  home: &mut Vec<u64>,
                  states_seen: &mut Vec<u64>| {
        for i in 0..m.n_inst {
            states_seen[m.sys.instances[i].automaton] |= 1 << st.inst[i].state;
        }
        if need_edges && m.is_home(st) {
            set_bit(home, id);
        }
        for (k, p) in props.iter().enumerate() {
            for (g, (_, cp)) in p.goals.iter().enumerate() {
                match p.kind {
                    Kind::Invariant => {
                        if found[k][g].is_none() && !cp.eval(m, st) {
                            found[k][g] = Some(id);
                        }
                    }
                    Kind::Reachable => {
                        if found[k][g].is_none() && cp.eval(m, st) {
                            found[k][g] = Some(id);
                        }
                    }
                    Kind::AlwaysReachable => {
                        if cp.eval(m, st) {
                            set_bit(&mut targets[k][g], id);
                        }
                    }
                }
            }
        }
    };
    on_new(
        0,
        &init,
        &mut found,
        &mut targets,
        &mut home,
        &mut states_seen,
    );
    let mut graph: Option<Graph<(), (), petgraph::Directed, u32>> = need_edges.then(Graph::default);
    let mut transitions = 0u64;
    let mut deadlock = None;
    let mut evs = Vec::with_capacity(32);
    let mut succ: Vec<u32> = Vec::with_capacity(64);
    let mut cur = 0usize;
    let mut next_report = 1usize << 14;
    let mut err: Option<VerifyError> = None;
    let mut full: Option<u64> = (!m.groups.is_empty()).then_some(0);
    while cur < store.len {
        m.unpack(store.get(cur), &mut s);
        if let Some(f) = full.as_mut() {
            match m.orbit_size(&s) {
                Some(n) => *f += n,
                None => full = None,
            }
        }
        succ.clear();
        let mut nsucc = 0usize;
        m.successors(&s, &mut evs, |l: &Label, s2: &St| {
            if err.is_some() {
                return;
            }
            nsucc += 1;
            if let Some(t) = l.transition {
                fired[m.sys.instances[l.inst as usize].automaton][t as usize] = true;
            }
            let c = m.canon(s2);
            m.pack(&c, &mut buf);
            let (id, new) = store.insert(&buf);
            if new {
                if store.len > max_states {
                    err = Some(VerifyError::StateBound { limit: max_states });
                    return;
                }
                parent.push(cur as u32);
                on_new(
                    id,
                    &c,
                    &mut found,
                    &mut targets,
                    &mut home,
                    &mut states_seen,
                );
            }
            if need_edges {
                succ.push(id);
            }
        })?;
        if let Some(e) = err {
            return Err(e);
        }
        transitions += nsucc as u64;
        if nsucc == 0 && deadlock.is_none() && !m.is_final(&s) {
            deadlock = Some(cur as u32);
        }
        if let Some(g) = graph.as_mut() {
            while g.node_count() < store.len {
                g.add_node(());
            }
            succ.sort_unstable();
            succ.dedup();
            for &t in &succ {
                g.add_edge(NodeIndex::new(cur), NodeIndex::new(t as usize), ());
            }
        }
        cur += 1;
        if cur == store.len {
            break;
        }
        if cur >= next_report {
            progress(store.len as u64);
            next_report = cur + (1 << 14);
        }
    }
    // Levels from parents: depth(id) = depth(parent) + 1, ids are in BFS order.
    let mut depth: Vec<u32> = Vec::with_capacity(store.len);
    levels.push(0u32);
    depth.push(0);
    for id in 1..store.len {
        let d = depth[parent[id] as usize] + 1;
        if d as usize >= levels.len() {
            levels.push(id as u32);
        }
        depth.push(d);
    }
    progress(store.len as u64);
    let mut unrecoverable = None;
    if let Some(g) = graph.as_ref() {
        unrecoverable = not_coreachable(g, &home, store.len);
        for (k, p) in props.iter().enumerate() {
            if p.kind == Kind::AlwaysReachable {
                for g2 in 0..p.goals.len() {
                    found[k][g2] = not_coreachable(g, &targets[k][g2], store.len);
                }
            }
        }
    }
    Ok(Exploration {
        store,
        parent,
        levels,
        transitions,
        graph,
        deadlock,
        found,
        unrecoverable,
        states_seen,
        fired,
        full_states: full,
    })
}

/// Lowest state id from which no state of `set` is reachable (reverse DFS from the set).
fn not_coreachable(
    g: &Graph<(), (), petgraph::Directed, u32>,
    set: &[u64],
    n: usize,
) -> Option<u32> {
    let r = Reversed(g);
    let mut dfs = Dfs::empty(r);
    for (w, &bits) in set.iter().enumerate() {
        let mut b = bits;
        while b != 0 {
            let k = b.trailing_zeros() as usize;
            b &= b - 1;
            let id = NodeIndex::new(w * 64 + k);
            if id.index() < n {
                // Dfs marks a node discovered when it pops it.
                dfs.stack.push(id);
            }
        }
    }
    while dfs.next(r).is_some() {}
    (0..n)
        .find(|&i| !dfs.discovered.is_visited(&NodeIndex::<u32>::new(i)))
        .map(|i| i as u32)
}
