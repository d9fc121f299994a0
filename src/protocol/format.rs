//! The RON automaton format (see `docs/protocol-format.md`). These types are exactly what a file
//! deserialises into; [`crate::protocol::validate`] checks them and
//! [`crate::protocol::semantics::Compiled`] interns them.

use serde::{Deserialize, Serialize};

/// One protocol automaton, as written in a `.ron` file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AutomatonSpec {
    /// Automaton name (traces, diagnostics).
    pub name: String,
    /// The role a module plays when running this automaton (e.g. `"stationary"`). Messages can
    /// be received from, and broadcast to, a role.
    pub role: String,
    /// Named peer slots (bound to concrete modules when instances are created).
    #[serde(default)]
    pub peers: Vec<PeerDecl>,
    /// Messages this automaton sends or receives.
    pub messages: Vec<MessageDecl>,
    /// Finite variables.
    #[serde(default)]
    pub variables: Vec<VarDecl>,
    /// Bounded timers.
    #[serde(default)]
    pub timers: Vec<TimerDecl>,
    /// Names of berth/set-point offsets supplied per instance at binding time (used by
    /// `Command(offset: Param(..))`).
    #[serde(default)]
    pub offset_params: Vec<String>,
    /// State names.
    pub states: Vec<String>,
    /// Initial state.
    pub initial: String,
    /// States where having nothing left to do is intended (not a deadlock for the checker).
    #[serde(default)]
    pub final_states: Vec<String>,
    /// Home states (recoverability target for the checker: e.g. `Indep`, `Coord`).
    #[serde(default)]
    pub home_states: Vec<String>,
    /// Transitions, in priority order.
    pub transitions: Vec<TransitionSpec>,
}

/// A named peer slot: `station` of role `stationary`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PeerDecl {
    /// Slot name used in `from:`/`to:`/expressions.
    pub name: String,
    /// Role the bound module must play.
    pub role: String,
}

/// A message, optionally with a small finite payload (e.g. a session number).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MessageDecl {
    /// Message name (shared by sender and receiver automata).
    pub name: String,
    /// Payload domain; none means the message carries no value.
    #[serde(default)]
    pub payload: Option<Domain>,
}

/// A finite domain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Domain {
    /// `false`/`true`.
    Bool,
    /// Integers `lo..=hi` (within -127..=127).
    Range(i64, i64),
    /// Named symbols.
    Enum(Vec<String>),
    /// A module of the given role, or `Nobody` (the instance names known at binding time).
    Peer(String),
}

/// A finite variable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VarDecl {
    /// Variable name.
    pub name: String,
    /// Its domain.
    pub domain: Domain,
    /// Initial value (a literal; default: `false`, `lo`, the first symbol, or `Nobody`).
    #[serde(default)]
    pub initial: Option<Value>,
}

/// A bounded timer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimerDecl {
    /// Timer name.
    pub name: String,
    /// Duration (s): a [`PositiveSeconds`](crate::units::PositiveSeconds), so the parser refuses
    /// NaN, ±∞, zero and negative values (file:line:col).
    pub duration_s: crate::units::PositiveSeconds,
}

/// One transition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransitionSpec {
    /// Source state(s).
    pub from: StateSet,
    /// What makes it fire.
    pub on: TriggerSpec,
    /// Extra condition over variables and the received message.
    #[serde(default)]
    pub guard: Option<Guard>,
    /// Executed in order when it fires.
    #[serde(default, rename = "do")]
    pub actions: Vec<ActionSpec>,
    /// Target state; omitted = stay in the current state (handy with several `from` states).
    #[serde(default)]
    pub to: Option<String>,
}

/// A transition's source: one state name or a list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum StateSet {
    /// One state.
    One(String),
    /// Several states.
    Many(Vec<String>),
}

impl StateSet {
    /// The names, in order.
    pub fn names(&self) -> &[String] {
        match self {
            StateSet::One(s) => std::slice::from_ref(s),
            StateSet::Many(v) => v,
        }
    }
}

/// Where a message may come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Source {
    /// Any module.
    Any,
    /// Any module playing this role.
    Role(String),
    /// The module bound to this peer slot.
    Peer(String),
}

/// The supervisor event kinds (see [`crate::types::SupervisorEvent`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum SupervisorKind {
    /// The active manoeuvre's termination condition held.
    Complete,
    /// A commanded manoeuvre's pre-condition failed.
    Refused,
    /// The active manoeuvre's invariant failed.
    InvariantViolated,
    /// The active manoeuvre is still running at its duration contract's `max_s`.
    ContractExceeded,
}

/// A trigger.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum TriggerSpec {
    /// A message arrives.
    Receive {
        /// Message name.
        message: String,
        /// Accepted senders (default `Any`).
        #[serde(default = "source_any")]
        from: Source,
    },
    /// A running timer expires.
    Timeout(String),
    /// The module's supervisor reports an event (optionally about one manoeuvre).
    Supervisor {
        /// Which event.
        event: SupervisorKind,
        /// Only for this manoeuvre (default: any).
        #[serde(default)]
        manoeuvre: Option<String>,
    },
    /// An operator command.
    Operator(String),
    /// A named condition evaluated by the host (manoeuvre vocabulary in the simulator,
    /// nondeterministic in the checker).
    Condition(String),
    /// The host's failure detector declares a module lost (power loss, its process gone):
    /// `Sender` is the lost module. The simulator reports a `PowerLoss` event after the
    /// network's `lost_after_s`; `flotilla node` reports a peer whose zenoh liveliness token
    /// disappeared. The checker models no crashes: a `Lost` transition never fires there.
    Lost {
        /// Which modules (default `Any`).
        #[serde(default = "source_any")]
        from: Source,
    },
}

fn source_any() -> Source {
    Source::Any
}

/// A value expression.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Value {
    /// A variable.
    Var(String),
    /// An integer literal.
    Int(i64),
    /// A boolean literal.
    Bool(bool),
    /// An enum symbol (resolved against the other side's domain).
    Sym(String),
    /// The sender of the received message.
    Sender,
    /// The payload of the received message.
    Payload,
    /// The module bound to a peer slot.
    Peer(String),
    /// No module (the empty peer value).
    Nobody,
    /// `var + 1`, wrapping to `lo` after `hi` (sessions).
    Next(String),
}

/// A boolean guard.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Guard {
    /// Always true.
    True,
    /// Equal.
    Eq(Value, Value),
    /// Not equal.
    Ne(Value, Value),
    /// Less than (integers).
    Lt(Value, Value),
    /// Less or equal (integers).
    Le(Value, Value),
    /// A boolean variable is true.
    Is(String),
    /// All hold.
    And(Vec<Guard>),
    /// Any holds.
    Or(Vec<Guard>),
    /// Negation.
    Not(Box<Guard>),
}

/// Where a message goes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Dest {
    /// Back to the sender of the received message.
    Sender,
    /// The module bound to a peer slot.
    Peer(String),
    /// The module held by a peer variable (nothing is sent if it holds `Nobody`).
    Var(String),
    /// Every other module playing this role.
    Role(String),
}

/// A manoeuvre offset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum OffsetSpec {
    /// Fixed `(dx m, dy m, dpsi rad)`.
    Fixed(f64, f64, f64),
    /// An `offset_params` entry supplied per instance.
    Param(String),
}

/// An action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ActionSpec {
    /// Send a message.
    Send {
        /// Message name.
        message: String,
        /// Destination.
        to: Dest,
        /// Payload value (required iff the message declares a payload).
        #[serde(default)]
        payload: Option<Value>,
    },
    /// Command a manoeuvre (becomes a [`crate::types::ManoeuvreCommand`]).
    Command {
        /// Manoeuvre spec name (checked against the caller's list).
        manoeuvre: String,
        /// Peer the manoeuvre is relative to: `Sender`, `Peer(..)` or `Var(..)`.
        #[serde(default)]
        target: Option<Value>,
        /// Berth/set-point offset.
        #[serde(default)]
        offset: Option<OffsetSpec>,
    },
    /// (Re)start a timer.
    StartTimer(String),
    /// Stop a timer (no effect if not running).
    CancelTimer(String),
    /// Assign a variable.
    Set(String, Value),
}
