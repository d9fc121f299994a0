//! What to check: [`CheckOptions`] and explicit instance mixes ([`SystemSpec`]).

use std::path::PathBuf;

use serde::Serialize;

use crate::protocol::semantics::InstanceSpec;

/// What to check.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckOptions {
    /// A directory (every `*.ron` in it) or files. Files named `properties.ron` or ending in
    /// `.props.ron` are property files, the others automata.
    pub paths: Vec<PathBuf>,
    /// Instances of each replicated role (automata that declare peer slots), ≥ 1.
    pub movers: usize,
    /// Capacity of every channel (messages per ordered pair of instances), 1..=4.
    pub capacity: usize,
    /// A send may be lost.
    pub lossy: bool,
    /// A send may be duplicated.
    pub duplicating: bool,
    /// The receiving stack's duplicate filter (`flotilla check --duplicate-filter`, needs
    /// `duplicating`; docs/model-checking.md, "The system that is checked"): the second copy
    /// of a duplicated send is marked in its channel as a copy, without content; it still
    /// takes a slot, and its receiver discards it (a step that changes nothing else) instead
    /// of handing it to its automaton. This is the onboard stack's per-sender sequence
    /// number check on FIFO links, where it drops exactly the second copies.
    pub duplicate_filter: bool,
    /// Symmetry reduction over identical instances.
    pub symmetry: bool,
    /// Stop beyond this many states: the check is then inconclusive for what it had not decided
    /// ([`super::Stop::StateBound`]); `dot --reachable` fails with [`super::VerifyError::StateBound`].
    pub max_states: usize,
    /// Stop after this much wall time (s): the report is then inconclusive for what was not
    /// decided in the states explored so far.
    pub max_seconds: Option<f64>,
    /// Search threads (1: sequential; more: parallel successor generation, the same counts
    /// and counterexamples).
    pub threads: usize,
    /// Check recoverability (needs the edge graph; on by default).
    pub recoverability: bool,
    /// An explicit mix of instances (a [`SystemSpec`] RON file) instead of "every role once,
    /// the movers `movers` times": any number of instances of any role, each peer slot bound
    /// by name.
    pub instances: Option<PathBuf>,
    /// Bitstate (supertrace) search: the visited set is a bit array of `2^bitstate` bits, two
    /// bits per state, instead of the states themselves. Approximate: two states whose bits
    /// collide count as one, so some reachable states may never be explored; a violation found
    /// is real (its counterexample is replayed concretely), but no property can be proved.
    pub bitstate: Option<u32>,
    /// Partial-order reduction (ample sets of one instance's invisible steps, with a cycle
    /// proviso; `flotilla check --por`): fewer states, the same verdicts for invariants,
    /// `Reachable` goals and deadlocks. Needs lossy links; refused with recoverability or an
    /// `AlwaysReachable` property. Counterexamples are real but not necessarily shortest, and
    /// the state counts are those of the reduced graph.
    pub por: bool,
    /// Value symmetry (`flotilla check --value-symmetry`, with `symmetry`): the values of the
    /// members' one `Range` domain (session numbers) rotate per member, with its messages'
    /// payloads and the outsiders' copies it owns; checked step by step to commute with the
    /// transition relation (`Limit::ValueSymmetry` otherwise). The same verdicts and BFS
    /// depths; the unreduced count is not reported.
    pub value_symmetry: bool,
    /// Per-role instance counts (`flotilla check --replicate ROLE=K`), overriding the default
    /// for the roles named: a role not named runs `movers` times if its automaton declares
    /// peer slots, once otherwise.
    pub replicate: Vec<(String, usize)>,
    /// A folder of manoeuvre specs whose names the automata may command, besides the default
    /// spec of each kind (`check --manoeuvre-dir`; a scenario's `manoeuvres: Dir(..)`).
    pub manoeuvre_dir: Option<PathBuf>,
    /// The manoeuvre every supervisor starts in, for the transition-table check
    /// (`commands_accepted`; `check --initial-manoeuvre`): `None` is `dp`, as a scenario's
    /// `startup: DpAtStart`.
    pub initial_manoeuvre: Option<String>,
}

/// The most search threads `check --threads` accepts: 4 × the machine's cores (more only
/// cost memory and scheduling; issue 24: 1 000 000 aborted, 100 000 took 2.8 GB).
pub fn max_threads() -> usize {
    4 * std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

/// Physical memory (bytes) from `/proc/meminfo` (`None` where unknown).
pub fn total_memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

/// An explicit instance mix for the checker (`flotilla check --instances FILE`): which
/// modules run which automaton and how their peer slots are bound. Offset parameters are
/// irrelevant to the protocol and may be omitted (bound to zero).
///
/// ```ron
/// (
///     instances: [
///         (module: "east", automaton: "docking_stationary"),
///         (module: "west", automaton: "docking_stationary"),
///         (module: "m1", automaton: "docking_moving", peers: {"station": "east"}),
///         (module: "m2", automaton: "docking_moving", peers: {"station": "east"}),
///         (module: "m3", automaton: "docking_moving", peers: {"station": "west"}),
///     ],
/// )
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemSpec {
    /// The instances, in module order.
    pub instances: Vec<InstanceSpec>,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions {
            paths: vec![PathBuf::from("automata/docking")],
            movers: 2,
            capacity: 1,
            lossy: false,
            duplicating: false,
            duplicate_filter: false,
            symmetry: false,
            max_states: 20_000_000,
            max_seconds: None,
            threads: 1,
            recoverability: true,
            instances: None,
            bitstate: None,
            por: false,
            value_symmetry: false,
            replicate: Vec::new(),
            manoeuvre_dir: None,
            initial_manoeuvre: None,
        }
    }
}
