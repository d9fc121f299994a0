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

mod generate;
mod merge;
mod search;
mod table;

use generate::{EvalMemo, Evaluator, Generated, generate};
use merge::{Merge, not_coreachable, reversed};
use search::explore_w;
pub use table::{BITSTATE_MAX, BITSTATE_MIN};
use table::{PREFETCH_AHEAD, SELF, Table, UNIQUE, hash};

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
