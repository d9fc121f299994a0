//! The sequential half of the search: merging generated successors in state order, and the
//! reverse graph for the checks that need edges.

use super::*;

/// The sequential half of the search: the visited set, the arena of keys, BFS parents, edges,
/// and the per-state checks applied in state order. Merging the generated successors in state
/// order gives exactly the ids (and so the parents and counterexamples) of a one-thread search.
pub(super) struct Merge<'a, const W: usize> {
    pub(super) m: &'a Model,
    pub(super) props: &'a [CompiledProperty],
    pub(super) need_edges: bool,
    pub(super) max_states: usize,
    pub(super) max_seconds: Option<f64>,
    pub(super) t0: std::time::Instant,
    pub(super) table: Table<W>,
    pub(super) keys: Vec<u64>,
    pub(super) parent: Vec<u32>,
    pub(super) len: usize,
    pub(super) cur: usize,
    pub(super) st: State,
    pub(super) states_seen: Vec<u64>,
    pub(super) found: Vec<Vec<Option<u32>>>,
    pub(super) targets: Vec<Vec<Vec<u64>>>,
    pub(super) home: Vec<u64>,
    pub(super) edges: Vec<(u32, u32)>,
    pub(super) transitions: u64,
    pub(super) deadlock: Option<u32>,
    pub(super) full: Option<u64>,
    pub(super) stopped: Option<Stop>,
    pub(super) bfs_depth: u64,
    pub(super) next_level: usize,
    pub(super) next_clock: usize,
    /// Successor ids, or `PENDING | slot` until the ids of the table hits are read.
    pub(super) succ: Vec<u64>,
    /// States below this id have had their checks applied.
    pub(super) evaluated: usize,
    /// Partial-order reduction: states expanded through an ample set.
    pub(super) por_ample: u64,
    /// Partial-order reduction: bit set of the states expanded through an ample set.
    pub(super) reduced: Vec<u64>,
}

pub(super) fn set_bit(v: &mut Vec<u64>, id: u32) {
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
    pub(super) fn apply(&mut self, ev: &Evaluator, id: u32, flags: &[u64]) {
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
    pub(super) fn proviso(
        &self,
        g: &Generated<W>,
        cur: usize,
        start: usize,
        lo: usize,
        hi: usize,
    ) -> bool {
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
    pub(super) fn evaluate_rest(&mut self, packed: &Packed, ev: &Evaluator) {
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
    pub(super) fn after_expansion(
        &mut self,
        packed: &Packed,
        cur: usize,
        nsucc: usize,
        taken: usize,
    ) {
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
    pub(super) fn merge(&mut self, packed: &Packed, ev: &Evaluator, g: &Generated<W>) {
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
            let Some(taken) = self.insert_successors(g, n, cur, start, end) else {
                return;
            };
            self.after_expansion(packed, cur, end - start, taken);
            start = end;
        }
        match (self.full.as_mut(), g.orbits) {
            (Some(f), Some(o)) => *f += o,
            _ => self.full = None,
        }
    }

    /// Store the successors of state `cur` (`g.succ[start..end]`, the `n`th state of the run)
    /// when edges are kept or partial-order reduction is on: only the ample set's, if the cycle
    /// proviso holds, and the edges to them. The number taken, or `None` if the state bound
    /// stopped the search.
    #[inline]
    fn insert_successors(
        &mut self,
        g: &Generated<W>,
        n: usize,
        cur: usize,
        start: usize,
        end: usize,
    ) -> Option<usize> {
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
                                return None;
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
        Some(to - from)
    }
}

/// Marks a successor whose id is still in the table slot it names.
pub(super) const PENDING: u64 = 1 << 63;

/// Read the ids of the pending successors (independent loads: their misses overlap).
#[inline]
pub(super) fn resolve(succ: &mut [u64], ids: &[u32]) {
    for x in succ.iter_mut() {
        if *x & PENDING != 0 {
            *x = ids[(*x & !PENDING) as usize] as u64;
        }
    }
}

/// The reverse of the sorted edge list `edges` over `n` nodes, as compressed sparse rows.
pub(super) fn reversed(edges: &[(u32, u32)], n: usize) -> Result<StateGraph, VerifyError> {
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
pub(super) fn not_coreachable(rev: &StateGraph, set: &[u64], n: usize) -> Option<u32> {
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
