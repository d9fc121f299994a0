//! The compiled form of an automaton: every name interned to a small integer, the dynamic
//! state of one instance ([`Instance`]), its binding to a fleet ([`Binding`]), the events it
//! reacts to and the outputs a step emits. Built by [`compile`](super::compile), stepped by
//! [`step`](super::step).

use super::format::SupervisorKind;

/// Maximum variables per automaton.
pub const MAX_VARS: usize = 8;
/// Maximum timers per automaton.
pub const MAX_TIMERS: usize = 16;
/// Maximum actions per transition.
pub const MAX_ACTIONS: usize = 8;
/// Maximum peer slots per automaton.
pub const MAX_PEERS: usize = 4;
/// Maximum modules in a system.
pub const MAX_SYSTEM_MODULES: usize = 16;
/// Maximum states per automaton.
pub const MAX_STATES: usize = 64;
/// The `Nobody` peer value.
pub const NOBODY: i8 = -1;
/// Role id of a module that runs no automaton (in [`Binding::role_of`]).
pub const NO_ROLE: RoleId = RoleId(u8::MAX);

/// Declares an automaton-local id: a `u8` index into one of a [`Compiled`] automaton's
/// tables, as its own type so that ids of different tables cannot be mixed up. `Debug`
/// prints the bare number (as the `u8` it replaces did), so diagnostics that show ids
/// are unchanged.
macro_rules! local_id {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
        #[repr(transparent)]
        pub struct $name(pub u8);

        impl $name {
            /// The id of table index `i` (truncated to 8 bits, as the bare `u8` ids were: the
            /// compiler caps states, timers, variables and peers well below 256; the other
            /// tables are not capped).
            #[inline]
            pub fn new(i: usize) -> Self {
                Self(i as u8)
            }

            /// The id as an index into its table.
            #[inline]
            pub const fn index(self) -> usize {
                self.0 as usize
            }
        }

        impl std::fmt::Debug for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                std::fmt::Debug::fmt(&self.0, f)
            }
        }
    };
}

local_id!(
    /// A state of an automaton (index into [`Compiled::states`]).
    StateId
);
local_id!(
    /// A timer of an automaton (index into [`Compiled::timers`]; bit `i` of
    /// [`Instance::running`]).
    TimerId
);
impl TimerId {
    /// Its bit in [`Instance::running`].
    #[inline]
    pub const fn bit(self) -> u16 {
        1 << self.0
    }
}
local_id!(
    /// A message of an automaton, by its local id (index into [`Compiled::messages`]; the
    /// system's global ids are `u16`, see
    /// [`Bound::to_global`](crate::protocol::semantics::Bound::to_global)).
    MsgId
);
local_id!(
    /// A variable of an automaton (index into [`Compiled::vars`] and [`Instance::vars`]).
    VarId
);
local_id!(
    /// A role, by an automaton's local role id (index into [`Compiled::roles`]; 0 is the
    /// automaton's own role).
    RoleId
);
local_id!(
    /// A peer slot of an automaton (index into [`Compiled::peers`] and [`Binding::peers`]).
    PeerSlot
);
local_id!(
    /// A manoeuvre an automaton names, by its local id (index into [`Compiled::manoeuvres`]).
    ManoeuvreId
);
local_id!(
    /// An operator command of an automaton (index into [`Compiled::operators`]).
    OperatorId
);
local_id!(
    /// A condition of an automaton (index into [`Compiled::conditions`]).
    ConditionId
);
local_id!(
    /// A command's offset (index into [`Compiled::offsets`]).
    OffsetId
);
local_id!(
    /// An offset parameter of an automaton (index into [`Compiled::offset_params`] and
    /// [`Bound::offsets`](crate::protocol::semantics::Bound::offsets)).
    OffsetParam
);

/// A resolved finite domain.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Dom {
    /// 0/1.
    Bool,
    /// `lo..=hi`.
    Range(i8, i8),
    /// Symbol indices `0..n` (names kept).
    Enum(Vec<String>),
    /// Module of the (local) role id, or [`NOBODY`].
    Peer(RoleId),
}

/// A resolved value expression.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Operand {
    /// Variable.
    Var(VarId),
    /// Literal (`Nobody` is `Lit(NOBODY)`).
    Lit(i8),
    /// Sender module of the received message.
    Sender,
    /// Payload of the received message.
    Payload,
    /// Module bound to peer slot.
    Peer(PeerSlot),
    /// Variable + 1, wrapping in its range.
    Next(VarId),
}

/// Comparison operator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CmpOp {
    /// ==
    Eq,
    /// !=
    Ne,
    /// <
    Lt,
    /// <=
    Le,
}

/// A resolved guard.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CompiledGuard {
    /// Always.
    True,
    /// Comparison.
    Cmp(CmpOp, Operand, Operand),
    /// Conjunction.
    And(Vec<CompiledGuard>),
    /// Disjunction.
    Or(Vec<CompiledGuard>),
    /// Negation.
    Not(Box<CompiledGuard>),
}

/// A resolved message source filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceFilter {
    /// Anyone.
    Any,
    /// Local role id.
    Role(RoleId),
    /// Peer slot.
    Peer(PeerSlot),
}

/// A resolved trigger.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CompiledTrigger {
    /// Message (local id) from a source.
    Receive {
        /// Local message id.
        msg: MsgId,
        /// Source filter.
        from: SourceFilter,
    },
    /// Timer id.
    Timeout(TimerId),
    /// Supervisor event, optionally for one manoeuvre (local id).
    Supervisor {
        /// Kind.
        kind: SupervisorKind,
        /// Manoeuvre filter.
        manoeuvre: Option<ManoeuvreId>,
    },
    /// Operator command id.
    Operator(OperatorId),
    /// Condition id.
    Condition(ConditionId),
    /// A module declared lost by the host, from a source filter.
    Lost {
        /// Source filter.
        from: SourceFilter,
    },
}

/// A resolved destination.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DestC {
    /// Sender of the received message.
    Sender,
    /// Peer slot.
    Peer(PeerSlot),
    /// Peer variable.
    Var(VarId),
    /// Every other module of this local role id.
    Role(RoleId),
}

/// A resolved action.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    /// Send.
    Send {
        /// Local message id.
        msg: MsgId,
        /// Destination.
        to: DestC,
        /// Payload.
        payload: Option<Operand>,
    },
    /// Manoeuvre command.
    Command {
        /// Local manoeuvre id.
        manoeuvre: ManoeuvreId,
        /// Target peer value.
        target: Option<Operand>,
        /// Offset id (index into [`Compiled::offsets`]).
        offset: Option<OffsetId>,
    },
    /// Start timer.
    Start(TimerId),
    /// Cancel timer.
    Cancel(TimerId),
    /// Assign.
    Set(VarId, Operand),
}

/// A resolved offset.
#[derive(Clone, Debug, PartialEq)]
pub enum Offset {
    /// Fixed (m, m, rad).
    Fixed([f64; 3]),
    /// Index into [`Compiled::offset_params`].
    Param(OffsetParam),
}

/// A resolved transition.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    /// Source states.
    pub from: Vec<StateId>,
    /// Trigger.
    pub trigger: CompiledTrigger,
    /// Guard.
    pub guard: CompiledGuard,
    /// Actions.
    pub actions: Vec<Act>,
    /// Target state (`None`: stay in the current state).
    pub to: Option<StateId>,
}

/// A variable.
#[derive(Clone, Debug, PartialEq)]
pub struct VarInfo {
    /// Name.
    pub name: String,
    /// Domain.
    pub dom: Dom,
    /// Initial value.
    pub init: i8,
}

/// A compiled automaton.
#[derive(Clone, Debug, PartialEq)]
pub struct Compiled {
    /// Automaton name.
    pub name: String,
    /// Roles by local id; id 0 is this automaton's own role.
    pub roles: Vec<String>,
    /// Peer slots: (name, local role id).
    pub peers: Vec<(String, RoleId)>,
    /// Message names and payload domains, by local id.
    pub messages: Vec<(String, Option<Dom>)>,
    /// Variables.
    pub vars: Vec<VarInfo>,
    /// Timers: (name, duration s).
    pub timers: Vec<(String, f64)>,
    /// State names.
    pub states: Vec<String>,
    /// Initial state.
    pub initial: StateId,
    /// Final flags per state.
    pub final_states: Vec<bool>,
    /// Home flags per state.
    pub home_states: Vec<bool>,
    /// Manoeuvre names used, by local id.
    pub manoeuvres: Vec<String>,
    /// Operator command names, by id.
    pub operators: Vec<String>,
    /// Condition names, by id.
    pub conditions: Vec<String>,
    /// Offsets used by commands.
    pub offsets: Vec<Offset>,
    /// Offset parameter names.
    pub offset_params: Vec<String>,
    /// Transitions in file order.
    pub transitions: Vec<Transition>,
    /// Per state, transition indices in file order.
    pub by_state: Vec<Vec<u16>>,
}

/// Where in the spec a problem lies (`validate/source.rs` turns this into a source span).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Locus {
    /// A top-level field.
    Field(&'static str),
    /// Item `i` of a top-level list field.
    Item(&'static str, usize),
}

/// A problem found while compiling (all of them are errors).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Problem {
    /// Where.
    pub locus: Locus,
    /// The offending name or token (for locating the span), if any.
    pub token: Option<String>,
    /// What is wrong.
    pub message: String,
}

/// Compilation failed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("automaton {name}: {} problem(s), first: {}", problems.len(), problems.first().map(|p| p.message.as_str()).unwrap_or(""))]
pub struct CompileError {
    /// Automaton name.
    pub name: String,
    /// Every problem found.
    pub problems: Vec<Problem>,
}

/// The dynamic state of one instance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Instance {
    /// Current state id.
    pub state: StateId,
    /// Bit `i` set while timer `i` runs.
    pub running: u16,
    /// Variable values (unused slots 0).
    pub vars: [i8; MAX_VARS],
}

/// How an instance is bound to the fleet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Binding {
    /// The module the instance runs on.
    pub module: u8,
    /// Module bound to each peer slot.
    pub peers: [u8; MAX_PEERS],
    /// For every module, its role as a *local* role id of this automaton ([`NO_ROLE`] if the
    /// module plays a role this automaton never names).
    pub role_of: [RoleId; MAX_SYSTEM_MODULES],
    /// Number of modules.
    pub n_modules: u8,
}

impl Binding {
    /// Modules (other than this one) of local role id `role`, ascending.
    pub fn recipients(&self, role: RoleId) -> impl Iterator<Item = u8> + '_ {
        (0..self.n_modules).filter(move |&m| m != self.module && self.role_of[m as usize] == role)
    }
}

/// An event offered to an instance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Event {
    /// Message `msg` (local id) from module `from` with `payload` (0 if none).
    Receive {
        /// Local message id.
        msg: MsgId,
        /// Sending module.
        from: u8,
        /// Payload value.
        payload: i8,
    },
    /// Timer expiry.
    Timeout(TimerId),
    /// Supervisor event; `manoeuvre` is the local id, or `None` for a manoeuvre this automaton
    /// does not name.
    Supervisor {
        /// Kind.
        kind: SupervisorKind,
        /// Local manoeuvre id.
        manoeuvre: Option<ManoeuvreId>,
    },
    /// Operator command id.
    Operator(OperatorId),
    /// Condition id (it holds).
    Condition(ConditionId),
    /// Module `from` was declared lost by the host's failure detector.
    Lost {
        /// The lost module.
        from: u8,
    },
}

/// An effect of firing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Output {
    /// Placeholder for unused buffer slots.
    #[default]
    None,
    /// Send `msg` (local id) to `to` with `payload`.
    Send {
        /// Local message id.
        msg: MsgId,
        /// Receiving module.
        to: u8,
        /// Payload (0 if none).
        payload: i8,
    },
    /// Send to every other module of local role id `role` (see [`Binding::recipients`]).
    Broadcast {
        /// Local message id.
        msg: MsgId,
        /// Local role id.
        role: RoleId,
        /// Payload.
        payload: i8,
    },
    /// Command a manoeuvre.
    Command {
        /// Local manoeuvre id.
        manoeuvre: ManoeuvreId,
        /// Target module.
        target: Option<u8>,
        /// Offset id.
        offset: Option<OffsetId>,
    },
    /// Timer (re)started.
    StartTimer(TimerId),
    /// Timer cancelled.
    CancelTimer(TimerId),
}

/// Fixed-capacity output buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct ActionOutputs {
    len: u8,
    items: [Output; MAX_ACTIONS],
}

impl ActionOutputs {
    pub(crate) fn push(&mut self, o: Output) {
        // One output per action, and the compiler refuses more than MAX_ACTIONS actions per
        // transition: a push beyond is a broken invariant (dropped in release, as before).
        debug_assert!(
            (self.len as usize) < MAX_ACTIONS,
            "more outputs than a transition has actions"
        );
        if (self.len as usize) < MAX_ACTIONS {
            self.items[self.len as usize] = o;
            self.len += 1;
        }
    }
    /// The outputs in order.
    pub fn as_slice(&self) -> &[Output] {
        &self.items[..self.len as usize]
    }
}

/// Result of offering an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Step {
    /// The transition that fired, or `None` if the event was ignored.
    pub transition: Option<u16>,
    /// The next instance state.
    pub next: Instance,
    /// Effects, in action order.
    pub outputs: ActionOutputs,
}
