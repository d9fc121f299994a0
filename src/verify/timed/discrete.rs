//! The internal oracle: the same [`TimedSystem`] explored with integer clocks.
//!
//! A state is a discrete state and an integer valuation of the clocks (each capped at its
//! maximal constant + 1, beyond which no constraint tells values apart; inactive clocks
//! held at 0). Steps: one time unit passes (if the invariant still holds), or an edge whose
//! guard holds fires. For closed constraints with integer constants the integer-time
//! semantics reaches the same discrete states and hits the same goals as the dense one
//! (digitization, Henzinger, Manna and Pnueli 1992), so on small instances the zone-graph
//! verdicts must agree with this one; `tests/timed.rs` compares them.

use std::collections::{HashSet, VecDeque};

use super::system::{Atom, TimedSystem};
use crate::verify::VerifyError;

/// What the integer-clock exploration found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DiscreteResult {
    /// Per goal: hit by some reachable state or step.
    pub found: Vec<bool>,
    /// Integer states stored.
    pub states: usize,
    /// The exploration stopped at the state bound (verdicts of unfound goals unknown).
    pub truncated: bool,
}

fn holds(atoms: &[Atom], v: &[i64]) -> bool {
    atoms.iter().all(|a| a.holds(v[a.clock as usize]))
}

/// Explore with integer clocks, at most `max_states` states.
pub fn explore_discrete<T: TimedSystem>(
    sys: &T,
    max_states: usize,
) -> Result<DiscreteResult, VerifyError> {
    let n = sys.clocks();
    let max = sys.max_constants();
    let ng = sys.goals();
    let mut found = vec![false; ng];
    let mark = |bits: u64, found: &mut Vec<bool>| {
        for (k, f) in found.iter_mut().enumerate() {
            if bits & (1u64 << k) != 0 {
                *f = true;
            }
        }
    };
    let norm = |s: &T::State, v: &mut Vec<i64>| {
        let act = sys.active(s);
        for x in 1..=n {
            if act & (1u64 << x) == 0 {
                v[x] = 0;
            } else if v[x] > max[x] as i64 + 1 {
                v[x] = max[x] as i64 + 1;
            }
        }
    };
    let mut seen: HashSet<(T::State, Vec<i64>)> = HashSet::new();
    let mut queue = VecDeque::new();
    let s0 = sys.initial();
    let mut v0 = vec![0i64; n + 1];
    norm(&s0, &mut v0);
    let mut inv = vec![];
    sys.invariant(&s0, &mut inv);
    if holds(&inv, &v0) {
        seen.insert((s0.clone(), v0.clone()));
        queue.push_back((s0, v0));
    }
    let mut truncated = false;
    let mut edges = vec![];
    let mut zg = vec![];
    while let Some((s, v)) = queue.pop_front() {
        mark(sys.state_goals(&s), &mut found);
        zg.clear();
        sys.zone_goals(&s, &mut zg);
        for (g, atoms) in &zg {
            if holds(atoms, &v) {
                found[*g as usize] = true;
            }
        }
        let mut push = |t: T::State, w: Vec<i64>, queue: &mut VecDeque<_>| {
            if seen.len() >= max_states {
                truncated = true;
                return;
            }
            if seen.insert((t.clone(), w.clone())) {
                queue.push_back((t, w));
            }
        };
        // one time unit
        inv.clear();
        sys.invariant(&s, &mut inv);
        let mut d = v.clone();
        for x in d.iter_mut().skip(1) {
            *x += 1;
        }
        if holds(&inv, &d) {
            norm(&s, &mut d);
            push(s.clone(), d, &mut queue);
        }
        edges.clear();
        sys.edges(&s, &mut edges)?;
        for e in edges.drain(..) {
            if !holds(&e.guard, &v) {
                continue;
            }
            let mut w = v.clone();
            for &(dst, src) in &e.copies {
                w[dst as usize] = w[src as usize];
            }
            for (x, wx) in w.iter_mut().enumerate().skip(1) {
                if e.resets & (1u64 << x) != 0 {
                    *wx = 0;
                }
            }
            norm(&e.target, &mut w);
            inv.clear();
            sys.invariant(&e.target, &mut inv);
            if !holds(&inv, &w) {
                continue;
            }
            mark(e.goals, &mut found);
            push(e.target, w, &mut queue);
        }
    }
    Ok(DiscreteResult {
        found,
        states: seen.len(),
        truncated,
    })
}
