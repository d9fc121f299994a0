//! Timed counterexamples: the time interval of every step of a zone-graph path, and one
//! concrete timed run along it.
//!
//! The path is replayed with one more clock, `T`, never reset (the time since the start),
//! and without extrapolation (a finite path needs none; `Extra_M` is exact, so every step
//! the search took is feasible). Forward zones give what each prefix allows; a backward pass
//! (time predecessors, and the inverse of each edge's copies and resets) keeps only the
//! valuations from which the rest of the path, and the violation at its end, can still
//! happen. The bounds of `T` at each firing are then the step's `[earliest, latest]`: exact
//! for this sequence of steps. A concrete run takes, step after step, the earliest time
//! still consistent with the rest.

use super::dbm::{Dbm, le};
use super::system::{Atom, Edge, TimedSystem, clock_list};
use super::zone_graph::{ZoneGraph, apply_atom, apply_edge};
use crate::verify::VerifyError;
use crate::verify::error::Internal;

/// Times of one step, in the check's time unit (`None`: unbounded above).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StepTimes {
    /// Earliest time the step can happen (and the run still reach the violation).
    pub earliest: i64,
    /// Latest such time.
    pub latest: Option<i64>,
    /// The time of this step in one concrete run (`None`: none found with integer times).
    pub at: Option<i64>,
}

fn bounds(z: &Dbm, t: usize) -> (i64, Option<i64>) {
    let (lo, _) = z.lower(t);
    (lo as i64, z.upper(t).map(|(c, _)| c as i64))
}

fn inv_of<T: TimedSystem>(sys: &T, s: &T::State) -> Vec<Atom> {
    let mut v = vec![];
    sys.invariant(s, &mut v);
    v
}

fn with<F: FnOnce(&mut Dbm)>(z: &Dbm, f: F) -> Dbm {
    let mut c = z.clone();
    f(&mut c);
    c
}

fn pre_edge<S, L>(q: &Dbm, e: &Edge<S, L>) -> Dbm {
    let mut z = q.clone();
    for x in clock_list(e.resets).into_iter().rev() {
        z.constrain(x, 0, le(0));
        z.free(x);
    }
    for &(d, s) in e.copies.iter().rev() {
        z.constrain(d as usize, s as usize, le(0));
        z.constrain(s as usize, d as usize, le(0));
        z.free(d as usize);
    }
    z
}

/// The times of the steps of the path to symbolic state `id` (one entry per edge), plus,
/// when `goal` gives the atoms of a zone goal, a last entry for the delay that reaches it.
pub fn step_times<T: TimedSystem>(
    sys: &T,
    g: &ZoneGraph<T::State, T::Label>,
    id: u32,
    goal: Option<&[Atom]>,
) -> Result<Vec<StepTimes>, VerifyError> {
    let path = g.path(id);
    let n = sys.clocks();
    let t = n + 1;
    let tbit = 1u64 << t;
    let states: Vec<&T::State> = path.iter().map(|&p| &g.states[p as usize]).collect();
    let mut edges: Vec<Edge<T::State, T::Label>> = vec![];
    for k in 1..path.len() {
        let mut out = vec![];
        sys.edges(states[k - 1], &mut out)?;
        let ei = g.parent[path[k] as usize].1 as usize;
        edges.push(out.into_iter().nth(ei).ok_or(Internal::Counterexample(k))?);
    }
    let len = edges.len();
    let (a, f) = forward(sys, &states, &edges, t)?;
    let end = match goal {
        Some(atoms) => {
            let mut u = a[len].clone();
            u.up();
            inv_of(sys, states[len])
                .iter()
                .for_each(|x| apply_atom(&mut u, x));
            atoms.iter().for_each(|x| apply_atom(&mut u, x));
            if u.is_empty() {
                return Err(Internal::Counterexample(len + 1).into());
            }
            Some(u)
        }
        None => None,
    };
    let (w, q) = backward(&a, &f, &edges, end.as_ref(), t)?;
    // concrete run: the earliest consistent time, step after step
    let mut out = vec![];
    let mut z = q;
    let mut concrete = true;
    for (k, e) in edges.iter().enumerate() {
        let (lo, hi) = bounds(&w[k], t);
        let mut at = None;
        if concrete {
            let mut c = z.clone();
            c.up();
            intersect(&mut c, &w[k]);
            let (clo, strict) = c.lower(t);
            let pick = clo + strict as i32;
            let mut fixed = c.clone();
            fixed.constrain(t, 0, le(pick));
            fixed.constrain(0, t, le(-pick));
            if fixed.is_empty() {
                concrete = false;
            } else {
                at = Some(pick as i64);
                apply_edge(&mut fixed, e, sys.active(states[k + 1]) | tbit);
                z = fixed;
            }
        }
        out.push(StepTimes {
            earliest: lo,
            latest: hi,
            at,
        });
    }
    if let Some(u) = end {
        let (lo, hi) = bounds(&u, t);
        let at = concrete.then(|| {
            let mut c = z.clone();
            c.up();
            intersect(&mut c, &u);
            let (clo, strict) = c.lower(t);
            (clo + strict as i32) as i64
        });
        out.push(StepTimes {
            earliest: lo,
            latest: hi,
            at,
        });
    }
    Ok(out)
}

/// The forward pass along the path (clock `t` measures the time since the start): per state
/// the zone on entry (`a`, one more than the edges) and per edge the zone it fires from
/// (`f`: time elapsed, invariant and guard).
#[allow(clippy::type_complexity)]
fn forward<T: TimedSystem>(
    sys: &T,
    states: &[&T::State],
    edges: &[Edge<T::State, T::Label>],
    t: usize,
) -> Result<(Vec<Dbm>, Vec<Dbm>), VerifyError> {
    let tbit = 1u64 << t;
    let mut a = vec![];
    let mut z0 = Dbm::zero(t);
    let act0 = sys.active(states[0]) | tbit;
    for x in 1..=t {
        if act0 & (1u64 << x) == 0 {
            z0.free(x);
        }
    }
    for at in inv_of(sys, states[0]) {
        apply_atom(&mut z0, &at);
    }
    a.push(z0);
    let mut f = vec![];
    for (k, e) in edges.iter().enumerate() {
        let inv = inv_of(sys, states[k]);
        let mut u = a[k].clone();
        u.up();
        inv.iter().for_each(|x| apply_atom(&mut u, x));
        e.guard.iter().for_each(|x| apply_atom(&mut u, x));
        let mut nx = u.clone();
        apply_edge(&mut nx, e, sys.active(states[k + 1]) | tbit);
        inv_of(sys, states[k + 1])
            .iter()
            .for_each(|x| apply_atom(&mut nx, x));
        if nx.is_empty() {
            return Err(Internal::Counterexample(k + 1).into());
        }
        f.push(u);
        a.push(nx);
    }
    Ok((a, f))
}

/// The backward pass from the last state (or the goal's zone `end`): per edge the zone of
/// the times it can fire at on a run to the end (`w`), and the initial zone of such runs.
fn backward<S, L>(
    a: &[Dbm],
    f: &[Dbm],
    edges: &[Edge<S, L>],
    end: Option<&Dbm>,
    t: usize,
) -> Result<(Vec<Dbm>, Dbm), VerifyError> {
    let len = edges.len();
    let mut w: Vec<Dbm> = vec![Dbm::zero(t); len];
    let mut q = match end {
        Some(u) => with(&a[len], |z| {
            let mut d = u.clone();
            d.down();
            intersect(z, &d);
        }),
        None => a[len].clone(),
    };
    for k in (0..len).rev() {
        let mut p = pre_edge(&q, &edges[k]);
        intersect(&mut p, &f[k]);
        if p.is_empty() {
            return Err(Internal::Counterexample(k + 1).into());
        }
        let mut d = p.clone();
        d.down();
        q = with(&a[k], |z| intersect(z, &d));
        w[k] = p;
    }
    Ok((w, q))
}

/// `z := z ∩ o` (both canonical, same dimension).
fn intersect(z: &mut Dbm, o: &Dbm) {
    let n = z.clocks() + 1;
    for i in 0..n {
        for j in 0..n {
            if i != j {
                z.constrain(i, j, o.get(i, j));
            }
        }
    }
    if o.is_empty() {
        z.make_empty();
    }
}
