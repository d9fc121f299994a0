//! The checker's error type: why a check could not run. Every variant is typed; the automaton
//! findings keep their miette labels (`VerifyError` is a [`miette::Diagnostic`] whose related
//! diagnostics are the validator's findings).

use std::path::PathBuf;

use crate::protocol::semantics::BindError;

use super::props;

/// Why a check could not run.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum VerifyError {
    /// A file or directory could not be read.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// Automata could not be loaded (an invalid file keeps every finding, with miette spans).
    #[error(transparent)]
    #[diagnostic(transparent)]
    Load(#[from] crate::protocol::loader::LoadError),
    /// A property file is invalid.
    #[error(transparent)]
    Property(#[from] props::PropError),
    /// The automata could not be bound into a system.
    #[error("binding the system: {0}")]
    Bind(#[from] BindError),
    /// A peer slot of a replicated automaton has no single instance of its role to bind to.
    #[error(
        "binding the system: peer slot `{slot}` of `{automaton}` needs exactly one instance \
         of role `{role}`, found {found}"
    )]
    PeerSlot {
        /// The automaton.
        automaton: String,
        /// The slot.
        slot: String,
        /// The slot's role.
        role: String,
        /// Instances of that role.
        found: usize,
    },
    /// An explicit instance mix (`--instances FILE`) is invalid.
    #[error("binding the system: {}: {problem}", path.display())]
    Instances {
        /// The instance file.
        path: PathBuf,
        /// What is wrong.
        problem: InstancesProblem,
    },
    /// A checker limit was exceeded.
    #[error("{0}")]
    Limit(Limit),
    /// The state bound was hit where a complete exploration is required (`flotilla dot
    /// --reachable`; a check reports the bound in its [`CheckReport`](super::CheckReport)).
    #[error(
        "state bound hit: more than {limit} reachable states; raise max_states (--max-states) \
         or reduce movers/capacity, or enable symmetry reduction"
    )]
    StateBound {
        /// The bound.
        limit: usize,
    },
    /// The reachable graph is too large to draw.
    #[error("the reachable graph has {states} states; DOT output is limited to {limit}")]
    GraphTooLarge {
        /// States.
        states: usize,
        /// Limit.
        limit: usize,
    },
    /// An inconsistency inside the checker (a bug: please report).
    #[error("internal checker error: {0}")]
    Internal(Internal),
}

/// What is wrong with an explicit instance mix.
#[derive(Debug, thiserror::Error)]
pub enum InstancesProblem {
    /// The file is not valid RON for a [`SystemSpec`](super::SystemSpec).
    #[error("{0}")]
    Ron(String),
    /// The mix lists no instance.
    #[error("no instances")]
    Empty,
    /// A module is listed twice.
    #[error("module `{0}` is listed twice")]
    DuplicateModule(String),
    /// A module runs an automaton that was not loaded.
    #[error("module `{module}` runs unknown automaton `{automaton}` (loaded: {})", loaded.join(", "))]
    UnknownAutomaton {
        /// Module.
        module: String,
        /// Automaton asked for.
        automaton: String,
        /// Automata loaded.
        loaded: Vec<String>,
    },
    /// Binding the listed instances failed.
    #[error("{0}")]
    Bind(#[from] BindError),
}

/// A limit of the checker.
#[derive(Debug, thiserror::Error)]
pub enum Limit {
    /// `movers` is zero.
    #[error("movers must be at least 1")]
    NoMovers,
    /// `--replicate` names a role no automaton plays.
    #[error("--replicate names unknown role `{role}` (roles: {known})")]
    UnknownRole {
        /// The role given.
        role: String,
        /// The roles of the automata, comma-separated.
        known: String,
    },
    /// `--replicate ROLE=0`.
    #[error("--replicate {0}=0: a role needs at least one instance")]
    ZeroInstances(String),
    /// Too many (or no) instances.
    #[error("{0} instances; the checker handles 1..={max}", max = super::model::MAX_INST)]
    Instances(usize),
    /// Channel capacity out of range.
    #[error("channel capacity {0} is invalid; use 1..={max}", max = super::model::MAX_CAP)]
    Capacity(usize),
    /// An automaton exceeds the per-automaton limits.
    #[error("automaton `{0}` exceeds the checker's limits (16 timers, 8 variables, 64 states)")]
    Automaton(String),
    /// Too many channels.
    #[error("more than {max} channels", max = super::model::MAX_CH)]
    Channels,
    /// Value symmetry (`--value-symmetry`) does not apply to these automata or options, or a
    /// step was found not to commute with rotating the values.
    #[error("--value-symmetry: {0}")]
    ValueSymmetry(String),
    /// A step sends too many messages.
    #[error("a step sends more than {max} messages", max = super::model::MAX_SENDS)]
    Sends,
    /// A step has too many network outcomes.
    #[error("a step has {0} network outcomes (at most 4096)")]
    NetworkOutcomes(usize),
    /// An automaton's local state does not fit 64 bits.
    #[error("automaton `{automaton}` needs {bits} bits of local state; the checker handles 64")]
    LocalStateBits {
        /// Automaton.
        automaton: String,
        /// Bits needed.
        bits: u32,
    },
    /// A channel's contents do not fit a 64-bit field.
    #[error("{codes} message codes x capacity {capacity} do not fit a 64-bit channel field")]
    ChannelField {
        /// Codes of the channel's alphabet.
        codes: usize,
        /// Capacity.
        capacity: u32,
    },
    /// `--max-seconds` is not a positive finite number.
    #[error("--max-seconds {0}: give a positive, finite number of seconds")]
    MaxSeconds(f64),
    /// `--bitstate BITS` out of range.
    #[error("--bitstate {0}: give the log2 of the bit array's size, {min}..={max}", min = super::explore::BITSTATE_MIN, max = super::explore::BITSTATE_MAX)]
    Bitstate(u32),
    /// A bitstate search cannot decide a property that needs the reachable graph.
    #[error(
        "--bitstate cannot check {0} (it needs the complete reachable graph); use --no-recoverability, and no AlwaysReachable property"
    )]
    BitstateNeedsGraph(String),
    /// Partial-order reduction cannot check a property that needs the complete graph
    /// (recoverability, `AlwaysReachable`) or reads the channels (`ChannelsEmpty`, `Home`).
    #[error(
        "--por cannot check {0}: use --no-recoverability, and no AlwaysReachable, ChannelsEmpty or Home property"
    )]
    PorProperty(String),
    /// Partial-order reduction needs lossy links (its independence argument takes a send
    /// dropped at a full channel for a lost one).
    #[error("--por needs --lossy (a send dropped at a full channel must also be a possible loss)")]
    PorNeedsLossy,
    /// The duplicate filter (`--duplicate-filter`) was asked for without duplicating links:
    /// with no duplicated send there is no copy to discard (docs/model-checking.md, "The
    /// system that is checked").
    #[error(
        "--duplicate-filter needs --duplicating (the filter discards the second copy of a duplicated message; without duplication there is none)"
    )]
    DuplicateFilterNeedsDuplicating,
    /// A state needs too many words.
    #[error("a state needs {0} words of 64 bits; the checker handles {max}", max = super::packed::MAX_WORDS)]
    Words(usize),
    /// The timed check (`--timed`) cannot run this system or option (the text says why).
    #[error("--timed: {0}")]
    Timed(String),
    /// The manoeuvre specs (for the transition-table check) could not be loaded, or the
    /// initial manoeuvre is unknown.
    #[error("manoeuvre specs: {0}")]
    Manoeuvres(String),
    /// `--threads` out of range.
    #[error("--threads {0}: give 1..={max} (4 × this machine's cores)", max = super::options::max_threads())]
    Threads(usize),
    /// `--replicate ROLE=K` with K beyond the checker's instance limit.
    #[error("--replicate {role}={count}: at most {max} instances in a checked system", max = super::model::MAX_INST)]
    ReplicateCount {
        /// Role.
        role: String,
        /// Count given.
        count: usize,
    },
    /// `--replicate` names the same role twice.
    #[error("--replicate names role `{0}` twice: give one count per role")]
    ReplicateRepeated(String),
    /// The bitstate array could not be allocated.
    #[error(
        "--bitstate {bits}: the bit array needs {bytes} bytes, which could not be allocated (use fewer BITS)"
    )]
    BitstateAlloc {
        /// BITS given.
        bits: u32,
        /// Bytes needed.
        bytes: u64,
    },
}

/// An inconsistency inside the checker (a bug).
#[derive(Debug, thiserror::Error)]
pub enum Internal {
    /// The edge list was not sorted.
    #[error("edges out of order")]
    EdgesOutOfOrder,
    /// A message id outside the system's messages.
    #[error("message id {0}")]
    MessageId(u16),
    /// A payload outside its declared domain.
    #[error("payload {payload} of `{message}` outside its declared domain")]
    Payload {
        /// Message.
        message: String,
        /// Payload.
        payload: i8,
    },
    /// A send to a module with no channel from the sender.
    #[error("unexpected channel {from} -> {to}")]
    Channel {
        /// Sender.
        from: String,
        /// Receiver.
        to: String,
    },
    /// A message code outside a channel's alphabet.
    #[error("message code {code} outside the alphabet of channel {channel}")]
    Alphabet {
        /// Global message code.
        code: u16,
        /// Channel.
        channel: usize,
    },
    /// A local state outside its variables' domains or outside the local closure.
    #[error("instance {instance}: local state {state} outside {what}")]
    LocalState {
        /// Instance.
        instance: usize,
        /// The local state (debug form).
        state: String,
        /// "its variables' domains" or "the automaton's local closure".
        what: &'static str,
    },
    /// A counterexample step could not be rebuilt.
    #[error("counterexample step {0} cannot be reproduced")]
    Counterexample(usize),
    /// A worker thread of the parallel search panicked.
    #[error("a search thread panicked")]
    Worker,
}

impl From<Limit> for VerifyError {
    fn from(l: Limit) -> Self {
        VerifyError::Limit(l)
    }
}

impl From<Internal> for VerifyError {
    fn from(i: Internal) -> Self {
        VerifyError::Internal(i)
    }
}
