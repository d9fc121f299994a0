//! What the zone-graph search explores: a network of timed automata seen through its
//! discrete states, each with the clocks that are active in it, the invariant that bounds
//! time there, and its edges (clock guard, clock copies and resets, target, and the goals
//! that firing it hits).
//!
//! Every clock constraint is `x ~ c` with an integer `c` in the check's time unit
//! (diagonal-free), which is what makes `Extra_M` exact ([`super::dbm`]).

use std::hash::Hash;

use crate::verify::VerifyError;

/// A comparison of a clock with a constant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cmp {
    /// `x < c`.
    Lt,
    /// `x ≤ c`.
    Le,
    /// `x = c`.
    Eq,
    /// `x ≥ c`.
    Ge,
    /// `x > c`.
    Gt,
}

/// `clock ~ c` (clock ≥ 1; `c` in the time unit).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Atom {
    /// Clock index (1-based; 0 is the reference clock).
    pub clock: u16,
    /// Comparison.
    pub cmp: Cmp,
    /// Constant.
    pub c: i32,
}

impl Atom {
    /// `clock ~ c`.
    pub fn new(clock: usize, cmp: Cmp, c: i32) -> Atom {
        Atom {
            clock: clock as u16,
            cmp,
            c,
        }
    }

    /// Does an integer valuation satisfy it?
    pub fn holds(&self, v: i64) -> bool {
        let c = self.c as i64;
        match self.cmp {
            Cmp::Lt => v < c,
            Cmp::Le => v <= c,
            Cmp::Eq => v == c,
            Cmp::Ge => v >= c,
            Cmp::Gt => v > c,
        }
    }
}

/// One edge out of a discrete state.
#[derive(Clone, Debug)]
pub struct Edge<S, L> {
    /// What happens (for traces).
    pub label: L,
    /// Clock guard (a conjunction).
    pub guard: Vec<Atom>,
    /// Clock copies `dst := src`, applied in order after the guard.
    pub copies: Vec<(u16, u16)>,
    /// Clocks reset to zero (bit `x` for clock `x`), after the copies.
    pub resets: u64,
    /// Target discrete state.
    pub target: S,
    /// Goals hit by firing this edge (bit per goal).
    pub goals: u64,
}

/// A network of timed automata, as the zone-graph search and the integer-clock oracle see it.
pub trait TimedSystem: Sync {
    /// Discrete state.
    type State: Clone + Eq + Hash + Send + Sync;
    /// Edge label.
    type Label: Clone + Send + Sync;
    /// Number of clocks (≤ 63; clock indices 1..=n).
    fn clocks(&self) -> usize;
    /// Maximal constant per clock (index 0 unused): the largest constant the clock is ever
    /// compared with.
    fn max_constants(&self) -> Vec<i32>;
    /// Number of goals (≤ 64).
    fn goals(&self) -> usize;
    /// The initial discrete state (every clock starts at zero).
    fn initial(&self) -> Self::State;
    /// Clocks that matter in `s` (bit per clock); the others are freed.
    fn active(&self, s: &Self::State) -> u64;
    /// The invariant of `s` (upper bounds; time may not pass beyond them).
    fn invariant(&self, s: &Self::State, out: &mut Vec<Atom>);
    /// The edges out of `s`.
    fn edges(
        &self,
        s: &Self::State,
        out: &mut Vec<Edge<Self::State, Self::Label>>,
    ) -> Result<(), VerifyError>;
    /// Goals the discrete state hits (bit per goal).
    fn state_goals(&self, s: &Self::State) -> u64;
    /// Goals hit when the (delayed) zone meets the atoms (a conjunction): `(goal, atoms)`.
    fn zone_goals(&self, s: &Self::State, out: &mut Vec<(u16, Vec<Atom>)>);
    /// May `s` have no successor (not a deadlock)?
    fn is_final(&self, s: &Self::State) -> bool;
    /// Leave `s` out of the search (a successor that is pruned still counts as a successor
    /// for deadlocks). Default: nothing is pruned.
    fn prune(&self, _s: &Self::State) -> bool {
        false
    }
}

/// The active clocks of a bit set, ascending.
pub fn clock_list(bits: u64) -> Vec<usize> {
    (1..64).filter(|x| bits & (1u64 << x) != 0).collect()
}
