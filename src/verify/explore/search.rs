//! The search loop: runs of states generated (on worker threads) and merged in order.

use super::*;

/// States per generated run with one thread (small: the merge reads their keys while they
/// are still in cache).
pub(super) const RUN_1: usize = 64;
/// States per generated run and worker with several threads.
pub(super) const RUN_N: usize = 8192;

pub(super) fn explore_w<const W: usize>(
    m: &Model,
    mut packed: Packed,
    props: &[CompiledProperty],
    need_edges: bool,
    limits: Limits,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Exploration, VerifyError> {
    let t0 = std::time::Instant::now();
    let mut x: Merge<W> = start(m, &mut packed, props, need_edges, &limits, t0)?;
    let atoms = if limits.por {
        Some(crate::verify::por::PorAtoms::new(props, m.n_inst)?)
    } else {
        None
    };
    let ev = Evaluator::new(props, need_edges, atoms);
    let ev = &ev;
    let orbits = x.full.is_some();
    let mut gens = Generators::<W>::new(limits.threads.max(1), &packed);
    let mut next_report = 1usize << 14;
    while x.stopped.is_none() {
        let step = if gens.threads == 1 {
            gens.run_one(m, &mut x, &packed, ev, orbits)?
        } else {
            gens.run_parallel(m, &mut x, &packed, ev, orbits)?
        };
        match step {
            Step::Done => break,
            Step::Primed => continue,
            Step::Merged => {}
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
    gens.fold_fired(&mut packed);
    finish(x, packed, props, need_edges, &limits, progress)
}

/// What one round of the search loop did.
enum Step {
    /// Every stored state is expanded.
    Done,
    /// The first run was generated (nothing merged yet).
    Primed,
    /// A run was merged.
    Merged,
}

/// Generation: the calling thread with one thread. With more, each run of states is split
/// into `threads` consecutive parts: `threads - 1` workers (each with its own memoised
/// tables) generate the first ones while the calling thread merges the previous run, then
/// generates the last part itself. Its share adapts so that it finishes with the workers.
struct Generators<const W: usize> {
    threads: usize,
    n_workers: usize,
    workers: Vec<Packed>,
    memos: Vec<EvalMemo>,
    ready: Vec<Generated<W>>,
    next: Vec<Generated<W>>,
    /// First state not generated yet.
    gen_next: usize,
    have_ready: bool,
    buf: Vec<u64>,
    /// The calling thread's share of a run, in 1/1024ths.
    own_share: usize,
}

impl<const W: usize> Generators<W> {
    fn new(threads: usize, packed: &Packed) -> Self {
        Generators {
            threads,
            n_workers: threads.saturating_sub(1).max(1),
            workers: (0..threads).map(|_| packed.clone()).collect(),
            memos: (0..threads).map(|_| EvalMemo::new()).collect(),
            ready: (0..threads).map(|_| Generated::new()).collect(),
            next: (0..threads).map(|_| Generated::new()).collect(),
            gen_next: 0,
            have_ready: false,
            buf: vec![],
            own_share: 256,
        }
    }

    /// One thread: generate the next run of `RUN_1` states and merge it.
    fn run_one(
        &mut self,
        m: &Model,
        x: &mut Merge<W>,
        packed: &Packed,
        ev: &Evaluator,
        orbits: bool,
    ) -> Result<Step, VerifyError> {
        if x.cur >= x.len {
            return Ok(Step::Done);
        }
        let end = (x.cur + RUN_1).min(x.len);
        generate(
            m,
            &mut self.workers[0],
            &mut self.memos[0],
            ev,
            &x.keys[x.cur * W..end * W],
            orbits,
            &mut self.ready[0],
        )?;
        x.merge(packed, ev, &self.ready[0]);
        Ok(Step::Merged)
    }

    /// Several threads: merge the ready run while the next one is generated.
    fn run_parallel(
        &mut self,
        m: &Model,
        x: &mut Merge<W>,
        packed: &Packed,
        ev: &Evaluator,
        orbits: bool,
    ) -> Result<Step, VerifyError> {
        let threads = self.threads;
        if !self.have_ready {
            if self.gen_next >= x.len {
                return Ok(Step::Done);
            }
            let end = (self.gen_next + RUN_N * threads).min(x.len);
            for r in self.ready.iter_mut() {
                r.clear(orbits);
            }
            generate(
                m,
                &mut self.workers[0],
                &mut self.memos[0],
                ev,
                &x.keys[self.gen_next * W..end * W],
                orbits,
                &mut self.ready[0],
            )?;
            self.gen_next = end;
            self.have_ready = true;
            return Ok(Step::Primed);
        }
        // Generate the next run (states already stored): its first part on the workers
        // while the calling thread merges the ready run, then the rest here.
        let gen_next = self.gen_next;
        let end = (gen_next + RUN_N * threads).min(x.len);
        let n = end - gen_next;
        let own = if n < 64 { n } else { n * self.own_share / 1024 };
        let split = end - own;
        self.buf.clear();
        self.buf.extend_from_slice(&x.keys[gen_next * W..split * W]);
        let per = (split - gen_next).div_ceil(self.n_workers).max(1);
        let (own_packed, worker_packed) = self.workers.split_last_mut().ok_or(Internal::Worker)?;
        let (own_memo, worker_memo) = self.memos.split_last_mut().ok_or(Internal::Worker)?;
        let (own_out, worker_out) = self.next.split_last_mut().ok_or(Internal::Worker)?;
        for o in worker_out.iter_mut() {
            o.clear(orbits);
        }
        let (buf, ready) = (&self.buf, &self.ready);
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
            for g in ready {
                if x.stopped.is_none() {
                    x.merge(packed, ev, g);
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
            self.own_share = if main_slower {
                self.own_share.saturating_sub(16).max(16)
            } else {
                (self.own_share + 16).min(1024 / threads)
            };
        }
        if end > gen_next {
            std::mem::swap(&mut self.ready, &mut self.next);
            self.gen_next = end;
        } else {
            self.have_ready = false;
        }
        Ok(Step::Merged)
    }

    /// Fold the transitions each worker fired into `packed`'s.
    fn fold_fired(self, packed: &mut Packed) {
        for w in &self.workers {
            for (a, f) in w.fired.iter().enumerate() {
                for (t, &b) in f.iter().enumerate() {
                    packed.fired[a][t] |= b;
                }
            }
        }
    }
}

/// The search's state before the first expansion: the initial state stored (id 0) in a
/// fresh visited set.
fn start<'a, const W: usize>(
    m: &'a Model,
    packed: &mut Packed,
    props: &'a [CompiledProperty],
    need_edges: bool,
    limits: &Limits,
    t0: std::time::Instant,
) -> Result<Merge<'a, W>, VerifyError> {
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
    Ok(Merge {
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
    })
}

/// The exploration's result once the search has stopped: BFS levels, the co-reachability
/// checks on the reverse graph (with edges), the edge graph and the store's size.
fn finish<const W: usize>(
    x: Merge<'_, W>,
    mut packed: Packed,
    props: &[CompiledProperty],
    need_edges: bool,
    limits: &Limits,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Exploration, VerifyError> {
    let t0 = x.t0;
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
