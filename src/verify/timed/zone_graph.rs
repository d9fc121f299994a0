//! Breadth-first exploration of the zone graph of a [`TimedSystem`].
//!
//! A symbolic state is a discrete state and a zone over its active clocks, stored *delayed*
//! (closed under time passing within the invariant) and extrapolated with the clocks'
//! maximal constants ([`Dbm::extrapolate`]). A new zone included in a stored zone of the
//! same discrete state is not stored (inclusion abstraction): in breadth-first order the
//! including zone was found at the same depth or earlier, so every goal the included one
//! could hit is hit no later through the including one and the counterexamples stay
//! shortest in steps.
//!
//! Levels are expanded in parallel (rayon, `threads`), their successors merged in a fixed
//! order, so the states, their numbers and the counterexamples do not depend on the number
//! of threads.

use std::collections::HashMap;
use std::time::Instant;

use rayon::prelude::*;

use super::dbm::Dbm;
use super::system::{Atom, Cmp, Edge, TimedSystem, clock_list};
use crate::verify::VerifyError;
use crate::verify::error::Limit;

/// Bounds of a search.
#[derive(Clone, Copy, Debug)]
pub struct ZoneLimits {
    /// Stop after storing this many symbolic states.
    pub max_states: usize,
    /// Stop after this many seconds of wall time.
    pub max_seconds: Option<f64>,
    /// Worker threads (≥ 1).
    pub threads: usize,
}

impl Default for ZoneLimits {
    fn default() -> Self {
        ZoneLimits {
            max_states: 5_000_000,
            max_seconds: None,
            threads: 1,
        }
    }
}

/// The explored zone graph.
pub struct ZoneGraph<S, L> {
    /// Discrete state of each symbolic state.
    pub states: Vec<S>,
    /// Its zone over its active clocks (projected).
    pub zones: Vec<Dbm>,
    /// Parent symbolic state and the index of the edge (in [`TimedSystem::edges`] order)
    /// that led here (`u32::MAX` for the initial state).
    pub parent: Vec<(u32, u32)>,
    /// The label of that edge.
    pub labels: Vec<Option<L>>,
    /// Per goal, the first symbolic state that hit it (BFS: shortest).
    pub found: Vec<Option<u32>>,
    /// A symbolic state without successor that is not final.
    pub deadlock: Option<u32>,
    /// Successor zones computed (non-empty).
    pub transitions: u64,
    /// Symbolic states expanded.
    pub expanded: u64,
    /// Depth of the search (BFS levels).
    pub depth: u32,
    /// Why the search stopped early (`None`: complete).
    pub stopped: Option<String>,
    /// Bytes held by the zones (matrix entries × 4).
    pub zone_bytes: usize,
    /// Wall time (s).
    pub wall_s: f64,
}

impl<S, L> ZoneGraph<S, L> {
    /// The path of symbolic states from the initial state to `id`.
    pub fn path(&self, id: u32) -> Vec<u32> {
        let mut v = vec![id];
        let mut n = id;
        while self.parent[n as usize].0 != u32::MAX {
            n = self.parent[n as usize].0;
            v.push(n);
        }
        v.reverse();
        v
    }
}

/// Constrain a full zone with one atom.
pub fn apply_atom(z: &mut Dbm, a: &Atom) {
    use super::dbm::{le, lt};
    let x = a.clock as usize;
    match a.cmp {
        Cmp::Le => z.constrain(x, 0, le(a.c)),
        Cmp::Lt => z.constrain(x, 0, lt(a.c)),
        Cmp::Ge => z.constrain(0, x, le(-a.c)),
        Cmp::Gt => z.constrain(0, x, lt(-a.c)),
        Cmp::Eq => {
            z.constrain(x, 0, le(a.c));
            z.constrain(0, x, le(-a.c));
        }
    }
}

/// Apply an edge's clock effects (guard already applied): copies, resets, then free what
/// the target does not use.
pub fn apply_edge<S, L>(z: &mut Dbm, e: &Edge<S, L>, target_active: u64) {
    for &(d, s) in &e.copies {
        z.copy_clock(d as usize, s as usize);
    }
    for x in clock_list(e.resets) {
        z.reset(x);
    }
    for x in 1..=z.clocks() {
        if target_active & (1u64 << x) == 0 {
            z.free(x);
        }
    }
}

struct Succ<S, L> {
    parent: u32,
    edge: u32,
    label: L,
    target: S,
    zone: Dbm,
    goals: u64,
}

struct Expansion<S, L> {
    succs: Vec<Succ<S, L>>,
    zone_goals: u64,
    deadlock: bool,
}

/// One frontier state's expansion, or the error it met.
type ExpansionResult<T> =
    Result<Expansion<<T as TimedSystem>::State, <T as TimedSystem>::Label>, VerifyError>;

fn expand_one<T: TimedSystem>(
    sys: &T,
    max: &[i32],
    id: u32,
    s: &T::State,
    zone: &Dbm,
) -> Result<Expansion<T::State, T::Label>, VerifyError> {
    let n = sys.clocks();
    let full = zone.expand(&clock_list(sys.active(s)), n);
    let mut zone_goals = 0u64;
    let mut zg = vec![];
    sys.zone_goals(s, &mut zg);
    for (g, atoms) in &zg {
        let mut z = full.clone();
        for a in atoms {
            apply_atom(&mut z, a);
        }
        if !z.is_empty() {
            zone_goals |= 1u64 << g;
        }
    }
    let mut edges = vec![];
    sys.edges(s, &mut edges)?;
    let mut succs = vec![];
    let mut inv = vec![];
    let mut pruned = false;
    for (k, e) in edges.into_iter().enumerate() {
        let mut z = full.clone();
        for a in &e.guard {
            apply_atom(&mut z, a);
        }
        if z.is_empty() {
            continue;
        }
        if sys.prune(&e.target) {
            pruned = true;
            continue;
        }
        let act = sys.active(&e.target);
        apply_edge(&mut z, &e, act);
        inv.clear();
        sys.invariant(&e.target, &mut inv);
        for a in &inv {
            apply_atom(&mut z, a);
        }
        if z.is_empty() {
            continue;
        }
        z.up();
        for a in &inv {
            apply_atom(&mut z, a);
        }
        z.extrapolate(max);
        let zone = z.project(&clock_list(act));
        succs.push(Succ {
            parent: id,
            edge: k as u32,
            label: e.label,
            target: e.target,
            zone,
            goals: e.goals,
        });
    }
    let deadlock = succs.is_empty() && !pruned && !sys.is_final(s);
    Ok(Expansion {
        succs,
        zone_goals,
        deadlock,
    })
}

/// Explore the zone graph of `sys` breadth-first.
pub fn explore<T: TimedSystem>(
    sys: &T,
    limits: ZoneLimits,
) -> Result<ZoneGraph<T::State, T::Label>, VerifyError> {
    let t0 = Instant::now();
    let n = sys.clocks();
    if n > 63 {
        return Err(Limit::Timed(format!("{n} clocks (at most 63)")).into());
    }
    let ng = sys.goals();
    if ng > 64 {
        return Err(Limit::Timed(format!("{ng} timed goals (at most 64)")).into());
    }
    let max = sys.max_constants();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(limits.threads.max(1))
        .build()
        .map_err(|e| Limit::Timed(format!("thread pool: {e}")))?;
    let mut g = ZoneGraph {
        states: vec![],
        zones: vec![],
        parent: vec![],
        labels: vec![],
        found: vec![None; ng],
        deadlock: None,
        transitions: 0,
        expanded: 0,
        depth: 0,
        stopped: None,
        zone_bytes: 0,
        wall_s: 0.0,
    };
    let mut index: HashMap<T::State, Vec<u32>> = HashMap::new();
    let (s0, z0) = initial_zone(sys, &max);
    g.zone_bytes += z0.raw().len() * 4;
    g.states.push(s0.clone());
    g.zones.push(z0);
    g.parent.push((u32::MAX, u32::MAX));
    g.labels.push(None);
    index.insert(s0.clone(), vec![0]);
    let bits = sys.state_goals(&s0);
    record(&mut g, 0, bits);
    let mut frontier: Vec<u32> = vec![0];
    let mut no_expand: Vec<bool> = vec![false];
    while !frontier.is_empty() {
        if let Some(s) = limits.max_seconds
            && t0.elapsed().as_secs_f64() > s
        {
            g.stopped = Some(format!("time limit of {s} s hit"));
            break;
        }
        let exps: Vec<ExpansionResult<T>> = pool.install(|| {
            frontier
                .par_iter()
                .map(|&id| {
                    if no_expand[id as usize] {
                        return Ok(Expansion {
                            succs: vec![],
                            zone_goals: 0,
                            deadlock: false,
                        });
                    }
                    expand_one(sys, &max, id, &g.states[id as usize], &g.zones[id as usize])
                })
                .collect()
        });
        let mut layer = Layer {
            index: &mut index,
            no_expand: &mut no_expand,
            next: vec![],
            full: false,
        };
        layer.merge(sys, &mut g, limits.max_states, &frontier, exps)?;
        let (next, full) = (layer.next, layer.full);
        if full {
            break;
        }
        if !next.is_empty() {
            g.depth += 1;
        }
        frontier = next;
    }
    g.wall_s = t0.elapsed().as_secs_f64();
    Ok(g)
}

/// The initial symbolic state: the initial discrete state and its zone (inactive clocks
/// free, the invariant, time elapsed, the invariant again, extrapolated, projected on the
/// active clocks).
fn initial_zone<T: TimedSystem>(sys: &T, max: &[i32]) -> (T::State, Dbm) {
    let n = sys.clocks();
    let s0 = sys.initial();
    let act0 = sys.active(&s0);
    let mut z0 = Dbm::zero(n);
    for x in 1..=n {
        if act0 & (1u64 << x) == 0 {
            z0.free(x);
        }
    }
    let mut inv = vec![];
    sys.invariant(&s0, &mut inv);
    for a in &inv {
        apply_atom(&mut z0, a);
    }
    z0.up();
    for a in &inv {
        apply_atom(&mut z0, a);
    }
    z0.extrapolate(max);
    let z0 = z0.project(&clock_list(act0));
    (s0, z0)
}

/// Mark state `id` as the first to hit every goal in `bits` not hit before.
fn record<S, L>(g: &mut ZoneGraph<S, L>, id: u32, bits: u64) {
    for (k, f) in g.found.iter_mut().enumerate() {
        if f.is_none() && bits & (1u64 << k) != 0 {
            *f = Some(id);
        }
    }
}

/// The merge of one BFS layer's expansions into the graph: the states seen per discrete
/// state, which are covered (kept for a new goal, not expanded), the next frontier, and
/// whether the state bound was hit.
struct Layer<'a, S> {
    index: &'a mut HashMap<S, Vec<u32>>,
    no_expand: &'a mut Vec<bool>,
    next: Vec<u32>,
    full: bool,
}

impl<S: Clone + Eq + std::hash::Hash> Layer<'_, S> {
    /// Merge the expansions `exps` of the states `frontier`, in order.
    fn merge<T: TimedSystem<State = S>>(
        &mut self,
        sys: &T,
        g: &mut ZoneGraph<S, T::Label>,
        max_states: usize,
        frontier: &[u32],
        exps: Vec<ExpansionResult<T>>,
    ) -> Result<(), VerifyError> {
        let ng = g.found.len();
        for (&id, ex) in frontier.iter().zip(exps) {
            let ex = ex?;
            if !self.no_expand[id as usize] {
                g.expanded += 1;
            }
            record(g, id, ex.zone_goals);
            if ex.deadlock && g.deadlock.is_none() {
                g.deadlock = Some(id);
            }
            for sc in ex.succs {
                g.transitions += 1;
                let new_goal = (0..ng).any(|k| sc.goals & (1u64 << k) != 0 && g.found[k].is_none());
                let slot = self.index.entry(sc.target.clone()).or_default();
                let covered = slot.iter().any(|&o| g.zones[o as usize].includes(&sc.zone));
                if covered && !new_goal {
                    continue;
                }
                if self.full {
                    continue;
                }
                let nid = g.states.len() as u32;
                slot.push(nid);
                g.zone_bytes += sc.zone.raw().len() * 4;
                let bits = sys.state_goals(&sc.target) | sc.goals;
                g.states.push(sc.target);
                g.zones.push(sc.zone);
                g.parent.push((sc.parent, sc.edge));
                g.labels.push(Some(sc.label));
                self.no_expand.push(covered);
                record(g, nid, bits);
                self.next.push(nid);
                if g.states.len() >= max_states {
                    self.full = true;
                    g.stopped = Some(format!(
                        "state bound of {max_states} symbolic states hit (raise --max-states)"
                    ));
                }
            }
        }
        Ok(())
    }
}
