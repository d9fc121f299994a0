//! Pure, deterministic step semantics of protocol automata, shared by the simulator's engine and
//! the model checker.
//!
//! A [`Compiled`] automaton interns every name to a small integer. An [`Instance`] is the whole
//! dynamic state of one running automaton (current state, variable values, running timers) in
//! a small `Copy` struct. A [`Binding`] says which module an instance runs on, which module each
//! peer slot is bound to and the role of every module. [`Compiled::fire`] maps
//! (binding, instance, event) to the next instance and a fixed-capacity list of outputs.
//!
//! Exact semantics:
//! - **Choice**: of the transitions leaving the current state, in file order, the first whose
//!   trigger matches the event and whose guard holds fires. The validator rejects pairs that
//!   can both match (so file order never silently decides).
//! - **Unmatched events**: a message with no matching transition is consumed and *ignored*
//!   (traced as such); an operator command, supervisor event or condition likewise has no
//!   effect. A `Timeout` event for a running timer always stops that timer, whether or not a
//!   transition handles it; a `Timeout` for a stopped timer is not an event (ignored, no change).
//! - **Actions** run in order; `Set` takes effect immediately (later actions see the new value);
//!   guards and expressions see `Sender`/`Payload` of the triggering message.
//! - **Timers** belong to the automaton, not to a state: `StartTimer` (re)starts, `CancelTimer`
//!   stops, expiry stops; changing state does not touch timers.
//! - **States** have no entry/exit actions; a self-transition runs its actions only.
//! - **Values** are `i8`: `Bool` 0/1, `Range` the integer, `Enum` the symbol index, `Peer` the
//!   module index or [`NOBODY`] (-1). `Next(v)` wraps to `lo` after `hi`.
//! - **Sending** to a peer variable holding `Nobody` sends nothing.

use super::format::{
    ActionSpec, AutomatonSpec, Dest, Domain, Guard, OffsetSpec, Source, SupervisorKind,
    TriggerSpec, Value,
};

/// Maximum variables per automaton.
pub const MAX_VARS: usize = 8;
/// Maximum timers per automaton.
pub const MAX_TIMERS: usize = 16;
/// Maximum actions per transition.
pub const MAX_ACTIONS: usize = 8;
/// Maximum peer slots per automaton.
pub const MAX_PEERS: usize = 4;
/// Maximum modules in a system.
pub const MAX_MODULES: usize = 16;
/// Maximum states per automaton.
pub const MAX_STATES: usize = 64;
/// The `Nobody` peer value.
pub const NOBODY: i8 = -1;
/// Role id of a module that runs no automaton (in [`Binding::role_of`]).
pub const NO_ROLE: u8 = u8::MAX;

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
    Peer(u8),
}

/// A resolved value expression.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Val {
    /// Variable index.
    Var(u8),
    /// Literal (`Nobody` is `Lit(NOBODY)`).
    Lit(i8),
    /// Sender module of the received message.
    Sender,
    /// Payload of the received message.
    Payload,
    /// Module bound to peer slot.
    Peer(u8),
    /// Variable + 1, wrapping in its range.
    Next(u8),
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
pub enum G {
    /// Always.
    True,
    /// Comparison.
    Cmp(CmpOp, Val, Val),
    /// Conjunction.
    And(Vec<G>),
    /// Disjunction.
    Or(Vec<G>),
    /// Negation.
    Not(Box<G>),
}

/// A resolved message source filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Src {
    /// Anyone.
    Any,
    /// Local role id.
    Role(u8),
    /// Peer slot.
    Peer(u8),
}

/// A resolved trigger.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trig {
    /// Message (local id) from a source.
    Receive {
        /// Local message id.
        msg: u8,
        /// Source filter.
        from: Src,
    },
    /// Timer id.
    Timeout(u8),
    /// Supervisor event, optionally for one manoeuvre (local id).
    Supervisor {
        /// Kind.
        kind: SupervisorKind,
        /// Manoeuvre filter.
        manoeuvre: Option<u8>,
    },
    /// Operator command id.
    Operator(u8),
    /// Condition id.
    Condition(u8),
}

/// A resolved destination.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DestC {
    /// Sender of the received message.
    Sender,
    /// Peer slot.
    Peer(u8),
    /// Peer variable.
    Var(u8),
    /// Every other module of this local role id.
    Role(u8),
}

/// A resolved action.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    /// Send.
    Send {
        /// Local message id.
        msg: u8,
        /// Destination.
        to: DestC,
        /// Payload.
        payload: Option<Val>,
    },
    /// Manoeuvre command.
    Command {
        /// Local manoeuvre id.
        manoeuvre: u8,
        /// Target peer value.
        target: Option<Val>,
        /// Offset id (index into [`Compiled::offsets`]).
        offset: Option<u8>,
    },
    /// Start timer.
    Start(u8),
    /// Cancel timer.
    Cancel(u8),
    /// Assign.
    Set(u8, Val),
}

/// A resolved offset.
#[derive(Clone, Debug, PartialEq)]
pub enum Offset {
    /// Fixed (m, m, rad).
    Fixed([f64; 3]),
    /// Index into [`Compiled::offset_params`].
    Param(u8),
}

/// A resolved transition.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    /// Source states.
    pub from: Vec<u8>,
    /// Trigger.
    pub trigger: Trig,
    /// Guard.
    pub guard: G,
    /// Actions.
    pub actions: Vec<Act>,
    /// Target state (`None`: stay in the current state).
    pub to: Option<u8>,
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
    pub peers: Vec<(String, u8)>,
    /// Message names and payload domains, by local id.
    pub messages: Vec<(String, Option<Dom>)>,
    /// Variables.
    pub vars: Vec<VarInfo>,
    /// Timers: (name, duration s).
    pub timers: Vec<(String, f64)>,
    /// State names.
    pub states: Vec<String>,
    /// Initial state.
    pub initial: u8,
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

/// Where in the spec a problem lies (validate.rs turns this into a source span).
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
    pub state: u8,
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
    pub role_of: [u8; MAX_MODULES],
    /// Number of modules.
    pub n_modules: u8,
}

impl Binding {
    /// Modules (other than this one) of local role id `role`, ascending.
    pub fn recipients(&self, role: u8) -> impl Iterator<Item = u8> + '_ {
        (0..self.n_modules).filter(move |&m| m != self.module && self.role_of[m as usize] == role)
    }
}

/// An event offered to an instance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Event {
    /// Message `msg` (local id) from module `from` with `payload` (0 if none).
    Receive {
        /// Local message id.
        msg: u8,
        /// Sending module.
        from: u8,
        /// Payload value.
        payload: i8,
    },
    /// Timer expiry.
    Timeout(u8),
    /// Supervisor event; `manoeuvre` is the local id, or `None` for a manoeuvre this automaton
    /// does not name.
    Supervisor {
        /// Kind.
        kind: SupervisorKind,
        /// Local manoeuvre id.
        manoeuvre: Option<u8>,
    },
    /// Operator command id.
    Operator(u8),
    /// Condition id (it holds).
    Condition(u8),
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
        msg: u8,
        /// Receiving module.
        to: u8,
        /// Payload (0 if none).
        payload: i8,
    },
    /// Send to every other module of local role id `role` (see [`Binding::recipients`]).
    Broadcast {
        /// Local message id.
        msg: u8,
        /// Local role id.
        role: u8,
        /// Payload.
        payload: i8,
    },
    /// Command a manoeuvre.
    Command {
        /// Local manoeuvre id.
        manoeuvre: u8,
        /// Target module.
        target: Option<u8>,
        /// Offset id.
        offset: Option<u8>,
    },
    /// Timer (re)started.
    StartTimer(u8),
    /// Timer cancelled.
    CancelTimer(u8),
}

/// Fixed-capacity output buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Outputs {
    len: u8,
    items: [Output; MAX_ACTIONS],
}

impl Outputs {
    fn push(&mut self, o: Output) {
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
    pub outputs: Outputs,
}

impl Compiled {
    /// The initial instance.
    pub fn initial_instance(&self) -> Instance {
        let mut vars = [0i8; MAX_VARS];
        for (i, v) in self.vars.iter().enumerate() {
            vars[i] = v.init;
        }
        Instance {
            state: self.initial,
            running: 0,
            vars,
        }
    }

    /// Local id of a message name.
    pub fn message_id(&self, name: &str) -> Option<u8> {
        self.messages
            .iter()
            .position(|m| m.0 == name)
            .map(|i| i as u8)
    }
    /// Id of a state name.
    pub fn state_id(&self, name: &str) -> Option<u8> {
        self.states.iter().position(|m| m == name).map(|i| i as u8)
    }
    /// Id of a timer name.
    pub fn timer_id(&self, name: &str) -> Option<u8> {
        self.timers
            .iter()
            .position(|m| m.0 == name)
            .map(|i| i as u8)
    }
    /// Id of a variable name.
    pub fn var_id(&self, name: &str) -> Option<u8> {
        self.vars
            .iter()
            .position(|m| m.name == name)
            .map(|i| i as u8)
    }
    /// Local id of a manoeuvre name.
    pub fn manoeuvre_id(&self, name: &str) -> Option<u8> {
        self.manoeuvres
            .iter()
            .position(|m| m == name)
            .map(|i| i as u8)
    }
    /// Id of an operator command.
    pub fn operator_id(&self, name: &str) -> Option<u8> {
        self.operators
            .iter()
            .position(|m| m == name)
            .map(|i| i as u8)
    }
    /// Id of a condition.
    pub fn condition_id(&self, name: &str) -> Option<u8> {
        self.conditions
            .iter()
            .position(|m| m == name)
            .map(|i| i as u8)
    }
    /// Local id of a role.
    pub fn role_id(&self, name: &str) -> Option<u8> {
        self.roles.iter().position(|m| m == name).map(|i| i as u8)
    }

    fn val(&self, b: &Binding, inst: &Instance, ev: &Event, v: Val) -> i8 {
        match v {
            Val::Var(i) => inst.vars[i as usize],
            Val::Lit(x) => x,
            Val::Sender => match ev {
                Event::Receive { from, .. } => *from as i8,
                _ => NOBODY,
            },
            Val::Payload => match ev {
                Event::Receive { payload, .. } => *payload,
                _ => 0,
            },
            Val::Peer(p) => b.peers[p as usize] as i8,
            Val::Next(i) => {
                let x = inst.vars[i as usize];
                match self.vars[i as usize].dom {
                    Dom::Range(lo, hi) => {
                        if x >= hi {
                            lo
                        } else {
                            x + 1
                        }
                    }
                    Dom::Bool => 1 - x,
                    Dom::Enum(ref s) => {
                        if x as usize + 1 >= s.len() {
                            0
                        } else {
                            x + 1
                        }
                    }
                    Dom::Peer(_) => x,
                }
            }
        }
    }

    /// Evaluate a guard.
    pub fn guard_holds(&self, b: &Binding, inst: &Instance, ev: &Event, g: &G) -> bool {
        match g {
            G::True => true,
            G::Cmp(op, l, r) => {
                let (l, r) = (self.val(b, inst, ev, *l), self.val(b, inst, ev, *r));
                match op {
                    CmpOp::Eq => l == r,
                    CmpOp::Ne => l != r,
                    CmpOp::Lt => l < r,
                    CmpOp::Le => l <= r,
                }
            }
            G::And(v) => v.iter().all(|g| self.guard_holds(b, inst, ev, g)),
            G::Or(v) => v.iter().any(|g| self.guard_holds(b, inst, ev, g)),
            G::Not(g) => !self.guard_holds(b, inst, ev, g),
        }
    }

    /// Does trigger `t` match event `ev` (ignoring guards)?
    pub fn trigger_matches(&self, b: &Binding, t: &Trig, ev: &Event) -> bool {
        match (t, ev) {
            (
                Trig::Receive { msg, from },
                Event::Receive {
                    msg: m, from: f, ..
                },
            ) => {
                msg == m
                    && match from {
                        Src::Any => true,
                        Src::Role(r) => (*f as usize) < MAX_MODULES && b.role_of[*f as usize] == *r,
                        Src::Peer(p) => b.peers[*p as usize] == *f,
                    }
            }
            (Trig::Timeout(a), Event::Timeout(e)) => a == e,
            (
                Trig::Supervisor { kind, manoeuvre },
                Event::Supervisor {
                    kind: k,
                    manoeuvre: m,
                },
            ) => kind == k && (manoeuvre.is_none() || manoeuvre == m),
            (Trig::Operator(a), Event::Operator(e)) => a == e,
            (Trig::Condition(a), Event::Condition(e)) => a == e,
            _ => false,
        }
    }

    /// The transition that `ev` would fire in `inst`, if any (first in file order whose trigger
    /// matches and guard holds). A `Timeout` of a stopped timer enables nothing.
    pub fn enabled(&self, b: &Binding, inst: &Instance, ev: &Event) -> Option<u16> {
        if let Event::Timeout(t) = ev
            && inst.running & (1 << t) == 0
        {
            return None;
        }
        let list = self.by_state.get(inst.state as usize)?;
        list.iter().copied().find(|&ti| {
            let tr = &self.transitions[ti as usize];
            self.trigger_matches(b, &tr.trigger, ev) && self.guard_holds(b, inst, ev, &tr.guard)
        })
    }

    /// Offer `ev` to `inst`: the next instance and the effects (see the module docs).
    pub fn fire(&self, b: &Binding, inst: &Instance, ev: &Event) -> Step {
        let mut next = *inst;
        let mut outputs = Outputs::default();
        let Some(ti) = self.enabled(b, inst, ev) else {
            if let Event::Timeout(t) = ev {
                next.running &= !(1 << t);
            }
            return Step {
                transition: None,
                next,
                outputs,
            };
        };
        if let Event::Timeout(t) = ev {
            next.running &= !(1 << t);
        }
        let tr = &self.transitions[ti as usize];
        for a in &tr.actions {
            match *a {
                Act::Send { msg, to, payload } => {
                    let p = payload.map(|v| self.val(b, &next, ev, v)).unwrap_or(0);
                    let dest = match to {
                        DestC::Sender => match ev {
                            Event::Receive { from, .. } => Some(*from),
                            _ => None,
                        },
                        DestC::Peer(s) => Some(b.peers[s as usize]),
                        DestC::Var(v) => u8::try_from(next.vars[v as usize]).ok(),
                        DestC::Role(role) => {
                            outputs.push(Output::Broadcast {
                                msg,
                                role,
                                payload: p,
                            });
                            None
                        }
                    };
                    if let Some(to) = dest {
                        outputs.push(Output::Send {
                            msg,
                            to,
                            payload: p,
                        });
                    }
                }
                Act::Command {
                    manoeuvre,
                    target,
                    offset,
                } => {
                    let target = target.and_then(|v| u8::try_from(self.val(b, &next, ev, v)).ok());
                    outputs.push(Output::Command {
                        manoeuvre,
                        target,
                        offset,
                    });
                }
                Act::Start(t) => {
                    next.running |= 1 << t;
                    outputs.push(Output::StartTimer(t));
                }
                Act::Cancel(t) => {
                    next.running &= !(1 << t);
                    outputs.push(Output::CancelTimer(t));
                }
                Act::Set(v, val) => {
                    next.vars[v as usize] = self.val(b, &next, ev, val);
                }
            }
        }
        if let Some(to) = tr.to {
            next.state = to;
        }
        Step {
            transition: Some(ti),
            next,
            outputs,
        }
    }

    /// Events that can be offered to `inst` without a message: timeouts of running timers, and
    /// every supervisor/operator/condition trigger of the current state's transitions (for the
    /// checker's nondeterministic environment). Appends to `out`, deduplicated, in a fixed order.
    pub fn spontaneous_events(&self, inst: &Instance, out: &mut Vec<Event>) {
        for t in 0..self.timers.len() as u8 {
            if inst.running & (1 << t) != 0 {
                out.push(Event::Timeout(t));
            }
        }
        let start = out.len();
        if let Some(list) = self.by_state.get(inst.state as usize) {
            for &ti in list {
                let ev = match self.transitions[ti as usize].trigger {
                    Trig::Supervisor { kind, manoeuvre } => Event::Supervisor { kind, manoeuvre },
                    Trig::Operator(o) => Event::Operator(o),
                    Trig::Condition(c) => Event::Condition(c),
                    _ => continue,
                };
                if !out[start..].contains(&ev) {
                    out.push(ev);
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Compilation (name resolution + type checks). Every problem is collected, none panics.

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Ty {
    Bool,
    Int(i8, i8),
    Enum(u8), // variable whose domain it is
    Peer,
    Sym,
}

struct Cx<'a> {
    spec: &'a AutomatonSpec,
    out: Compiled,
    problems: Vec<Problem>,
    known_manoeuvres: &'a [&'a str],
}

fn intern(v: &mut Vec<String>, s: &str) -> u8 {
    if let Some(i) = v.iter().position(|x| x == s) {
        i as u8
    } else {
        v.push(s.to_string());
        (v.len() - 1) as u8
    }
}

impl Cx<'_> {
    fn err(&mut self, locus: Locus, token: Option<&str>, message: String) {
        self.problems.push(Problem {
            locus,
            token: token.map(str::to_string),
            message,
        });
    }

    fn dom(&mut self, d: &Domain, locus: Locus) -> Dom {
        match d {
            Domain::Bool => Dom::Bool,
            Domain::Range(lo, hi) => {
                if !(-127..=127).contains(lo) || !(-127..=127).contains(hi) || lo > hi {
                    self.err(
                        locus,
                        Some("Range"),
                        format!("Range({lo}, {hi}) must satisfy -127 <= lo <= hi <= 127"),
                    );
                    Dom::Range(0, 0)
                } else {
                    Dom::Range(*lo as i8, *hi as i8)
                }
            }
            Domain::Enum(s) => {
                if s.is_empty() || s.len() > 127 {
                    self.err(
                        locus.clone(),
                        Some("Enum"),
                        "Enum needs 1..=127 symbols".into(),
                    );
                }
                for (i, x) in s.iter().enumerate() {
                    if s[..i].contains(x) {
                        self.err(
                            locus.clone(),
                            Some(x),
                            format!("duplicate enum symbol `{x}`"),
                        );
                    }
                }
                Dom::Enum(s.clone())
            }
            Domain::Peer(role) => Dom::Peer(intern(&mut self.out.roles, role)),
        }
    }

    fn ty_of_dom(d: &Dom, var: u8) -> Ty {
        match d {
            Dom::Bool => Ty::Bool,
            Dom::Range(a, b) => Ty::Int(*a, *b),
            Dom::Enum(_) => Ty::Enum(var),
            Dom::Peer(_) => Ty::Peer,
        }
    }

    fn var(&mut self, name: &str, locus: &Locus) -> Option<u8> {
        let r = self.out.var_id(name);
        if r.is_none() {
            self.err(
                locus.clone(),
                Some(name),
                format!("unknown variable `{name}`"),
            );
        }
        r
    }

    fn peer(&mut self, name: &str, locus: &Locus) -> Option<u8> {
        let r = self
            .out
            .peers
            .iter()
            .position(|p| p.0 == name)
            .map(|i| i as u8);
        if r.is_none() {
            self.err(
                locus.clone(),
                Some(name),
                format!("unknown peer `{name}` (declare it under `peers`)"),
            );
        }
        r
    }

    /// Resolve a value; `msg` is the triggering message (for Sender/Payload).
    fn value(&mut self, v: &Value, msg: Option<Option<u8>>, locus: &Locus) -> Option<(Val, Ty)> {
        Some(match v {
            Value::Var(n) => {
                let i = self.var(n, locus)?;
                (
                    Val::Var(i),
                    Self::ty_of_dom(&self.out.vars[i as usize].dom, i),
                )
            }
            Value::Next(n) => {
                let i = self.var(n, locus)?;
                if matches!(self.out.vars[i as usize].dom, Dom::Peer(_)) {
                    self.err(
                        locus.clone(),
                        Some(n),
                        format!("Next(`{n}`): peer variables have no successor"),
                    );
                }
                (
                    Val::Next(i),
                    Self::ty_of_dom(&self.out.vars[i as usize].dom, i),
                )
            }
            Value::Int(x) => {
                if !(-127..=127).contains(x) {
                    self.err(
                        locus.clone(),
                        Some(&x.to_string()),
                        format!("integer {x} outside -127..=127"),
                    );
                    return None;
                }
                (Val::Lit(*x as i8), Ty::Int(*x as i8, *x as i8))
            }
            Value::Bool(b) => (Val::Lit(*b as i8), Ty::Bool),
            Value::Sym(_) => (Val::Lit(0), Ty::Sym),
            Value::Nobody => (Val::Lit(NOBODY), Ty::Peer),
            Value::Peer(p) => (Val::Peer(self.peer(p, locus)?), Ty::Peer),
            Value::Sender => {
                if msg.is_none() {
                    self.err(
                        locus.clone(),
                        Some("Sender"),
                        "`Sender` is only defined in a transition triggered by Receive".into(),
                    );
                    return None;
                }
                (Val::Sender, Ty::Peer)
            }
            Value::Payload => match msg {
                Some(Some(m)) => match self.out.messages[m as usize].1.clone() {
                    Some(d) => (Val::Payload, Self::payload_ty(&d)),
                    None => {
                        let name = self.out.messages[m as usize].0.clone();
                        self.err(
                            locus.clone(),
                            Some("Payload"),
                            format!("message `{name}` carries no payload"),
                        );
                        return None;
                    }
                },
                Some(None) => return None,
                None => {
                    self.err(
                        locus.clone(),
                        Some("Payload"),
                        "`Payload` is only defined in a transition triggered by Receive".into(),
                    );
                    return None;
                }
            },
        })
    }

    fn payload_ty(d: &Dom) -> Ty {
        match d {
            Dom::Bool => Ty::Bool,
            Dom::Range(a, b) => Ty::Int(*a, *b),
            Dom::Enum(_) => Ty::Sym, // payload enums compare by symbol index
            Dom::Peer(_) => Ty::Peer,
        }
    }

    /// Resolve `Sym` literals against the other side and check compatibility.
    #[allow(clippy::too_many_arguments)]
    fn unify(
        &mut self,
        l: &Value,
        lv: &mut Val,
        lt: Ty,
        r: &Value,
        rv: &mut Val,
        rt: Ty,
        locus: &Locus,
    ) {
        let resolve = |this: &mut Self, sym: &Value, v: &mut Val, other: Ty| {
            if let Value::Sym(s) = sym {
                if let Ty::Enum(var) = other
                    && let Dom::Enum(names) = &this.out.vars[var as usize].dom
                {
                    match names.iter().position(|n| n == s) {
                        Some(i) => *v = Val::Lit(i as i8),
                        None => this.err(
                            locus.clone(),
                            Some(s),
                            format!(
                                "`{s}` is not a symbol of `{}`",
                                this.out.vars[var as usize].name
                            ),
                        ),
                    }
                } else {
                    this.err(
                        locus.clone(),
                        Some(s),
                        format!("symbol `{s}` compared with a non-enum value"),
                    );
                }
            }
        };
        resolve(self, l, lv, rt);
        resolve(self, r, rv, lt);
        let compatible = matches!(
            (lt, rt),
            (Ty::Bool, Ty::Bool)
                | (Ty::Int(..), Ty::Int(..))
                | (Ty::Peer, Ty::Peer)
                | (Ty::Sym, _)
                | (_, Ty::Sym)
        ) || matches!((lt, rt), (Ty::Enum(a), Ty::Enum(b)) if a == b);
        if !compatible {
            self.err(
                locus.clone(),
                None,
                format!("cannot compare {l:?} with {r:?} (different domains)"),
            );
        }
    }

    fn guard(&mut self, g: &Guard, msg: Option<Option<u8>>, locus: &Locus) -> G {
        match g {
            Guard::True => G::True,
            Guard::Is(n) => match self.var(n, locus) {
                Some(i) => {
                    if self.out.vars[i as usize].dom != Dom::Bool {
                        self.err(
                            locus.clone(),
                            Some(n),
                            format!("Is(`{n}`) needs a Bool variable"),
                        );
                    }
                    G::Cmp(CmpOp::Eq, Val::Var(i), Val::Lit(1))
                }
                None => G::True,
            },
            Guard::Eq(l, r) | Guard::Ne(l, r) | Guard::Lt(l, r) | Guard::Le(l, r) => {
                let op = match g {
                    Guard::Eq(..) => CmpOp::Eq,
                    Guard::Ne(..) => CmpOp::Ne,
                    Guard::Lt(..) => CmpOp::Lt,
                    _ => CmpOp::Le,
                };
                let (Some((mut lv, lt)), Some((mut rv, rt))) =
                    (self.value(l, msg, locus), self.value(r, msg, locus))
                else {
                    return G::True;
                };
                self.unify(l, &mut lv, lt, r, &mut rv, rt, locus);
                if matches!(op, CmpOp::Lt | CmpOp::Le)
                    && !(matches!(lt, Ty::Int(..)) && matches!(rt, Ty::Int(..)))
                {
                    self.err(locus.clone(), None, "Lt/Le compare integers only".into());
                }
                G::Cmp(op, lv, rv)
            }
            Guard::And(v) => G::And(v.iter().map(|g| self.guard(g, msg, locus)).collect()),
            Guard::Or(v) => G::Or(v.iter().map(|g| self.guard(g, msg, locus)).collect()),
            Guard::Not(g) => G::Not(Box::new(self.guard(g, msg, locus))),
        }
    }

    /// Check that a value of type `t` (from `v`) fits domain `d`; resolves symbols.
    fn fits(&mut self, v: &Value, val: &mut Val, t: Ty, d: &Dom, what: &str, locus: &Locus) {
        let ok = match (t, d) {
            (Ty::Bool, Dom::Bool) | (Ty::Peer, Dom::Peer(_)) => true,
            (Ty::Int(a, b), Dom::Range(lo, hi)) => a >= *lo && b <= *hi,
            (Ty::Enum(var), Dom::Enum(names)) => {
                matches!(&self.out.vars[var as usize].dom, Dom::Enum(n) if n == names)
            }
            (Ty::Sym, Dom::Enum(names)) => match v {
                Value::Sym(s) => match names.iter().position(|n| n == s) {
                    Some(i) => {
                        *val = Val::Lit(i as i8);
                        true
                    }
                    None => false,
                },
                _ => true, // enum payload copied into enum
            },
            _ => false,
        };
        if !ok {
            self.err(
                locus.clone(),
                None,
                format!("{what}: value {v:?} does not fit domain {d:?}"),
            );
        }
    }

    fn manoeuvre(&mut self, name: &str, locus: &Locus) -> u8 {
        if !self.known_manoeuvres.contains(&name) {
            let list = self.known_manoeuvres.join(", ");
            self.err(
                locus.clone(),
                Some(name),
                format!("unknown manoeuvre `{name}` (known: {list})"),
            );
        }
        intern(&mut self.out.manoeuvres, name)
    }

    fn state(&mut self, name: &str, locus: &Locus) -> u8 {
        match self.out.state_id(name) {
            Some(i) => i,
            None => {
                self.err(locus.clone(), Some(name), format!("unknown state `{name}`"));
                0
            }
        }
    }
}

fn dup_check(cx: &mut Cx, field: &'static str, names: &[&str]) {
    for (i, n) in names.iter().enumerate() {
        if n.is_empty() {
            cx.err(
                Locus::Item(field, i),
                None,
                format!("empty name in `{field}`"),
            );
        } else if names[..i].contains(n) {
            cx.err(
                Locus::Item(field, i),
                Some(n),
                format!("duplicate name `{n}` in `{field}`"),
            );
        }
    }
}

impl Compiled {
    /// Resolve and type-check `spec`. `manoeuvres` is the list of known manoeuvre spec names.
    /// All problems are returned together.
    pub fn compile(spec: &AutomatonSpec, manoeuvres: &[&str]) -> Result<Compiled, CompileError> {
        let out = Compiled {
            name: spec.name.clone(),
            roles: vec![spec.role.clone()],
            peers: vec![],
            messages: vec![],
            vars: vec![],
            timers: vec![],
            states: spec.states.clone(),
            initial: 0,
            final_states: vec![false; spec.states.len()],
            home_states: vec![false; spec.states.len()],
            manoeuvres: vec![],
            operators: vec![],
            conditions: vec![],
            offsets: vec![],
            offset_params: spec.offset_params.clone(),
            transitions: vec![],
            by_state: vec![vec![]; spec.states.len()],
        };
        let mut cx = Cx {
            spec,
            out,
            problems: vec![],
            known_manoeuvres: manoeuvres,
        };
        if spec.name.is_empty() {
            cx.err(Locus::Field("name"), None, "automaton name is empty".into());
        }
        if spec.states.is_empty() {
            cx.err(Locus::Field("states"), None, "no states declared".into());
        }
        let limits: [(&'static str, usize, usize); 5] = [
            ("states", spec.states.len(), MAX_STATES),
            ("variables", spec.variables.len(), MAX_VARS),
            ("timers", spec.timers.len(), MAX_TIMERS),
            ("peers", spec.peers.len(), MAX_PEERS),
            ("messages", spec.messages.len(), 255),
        ];
        for (f, n, max) in limits {
            if n > max {
                cx.err(
                    Locus::Field(f),
                    None,
                    format!("{n} {f} declared, at most {max} supported"),
                );
                return Err(CompileError {
                    name: spec.name.clone(),
                    problems: cx.problems,
                });
            }
        }
        dup_check(
            &mut cx,
            "states",
            &spec.states.iter().map(String::as_str).collect::<Vec<_>>(),
        );
        dup_check(
            &mut cx,
            "messages",
            &spec
                .messages
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
        );
        dup_check(
            &mut cx,
            "variables",
            &spec
                .variables
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
        );
        dup_check(
            &mut cx,
            "timers",
            &spec
                .timers
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
        );
        dup_check(
            &mut cx,
            "peers",
            &spec
                .peers
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
        );
        dup_check(
            &mut cx,
            "offset_params",
            &spec
                .offset_params
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>(),
        );

        for p in &spec.peers {
            let r = intern(&mut cx.out.roles, &p.role);
            cx.out.peers.push((p.name.clone(), r));
        }
        for (i, m) in spec.messages.iter().enumerate() {
            let d = m
                .payload
                .as_ref()
                .map(|d| cx.dom(d, Locus::Item("messages", i)));
            cx.out.messages.push((m.name.clone(), d));
        }
        for (i, t) in spec.timers.iter().enumerate() {
            if !(t.duration_s.is_finite() && t.duration_s > 0.0) {
                cx.err(
                    Locus::Item("timers", i),
                    Some(&t.name),
                    format!(
                        "timer `{}`: duration_s = {} must be finite and > 0",
                        t.name, t.duration_s
                    ),
                );
            }
            cx.out.timers.push((t.name.clone(), t.duration_s));
        }
        for (i, v) in spec.variables.iter().enumerate() {
            let locus = Locus::Item("variables", i);
            let dom = cx.dom(&v.domain, locus.clone());
            let default = match &dom {
                Dom::Bool => 0,
                Dom::Range(lo, _) => *lo,
                Dom::Enum(_) => 0,
                Dom::Peer(_) => NOBODY,
            };
            cx.out.vars.push(VarInfo {
                name: v.name.clone(),
                dom: dom.clone(),
                init: default,
            });
            if let Some(init) = &v.initial {
                let ok_literal = matches!(
                    init,
                    Value::Int(_) | Value::Bool(_) | Value::Sym(_) | Value::Nobody
                );
                if !ok_literal {
                    cx.err(
                        locus.clone(),
                        Some(&v.name),
                        format!("initial value of `{}` must be a literal", v.name),
                    );
                    continue;
                }
                if let Some((mut val, t)) = cx.value(init, None, &locus) {
                    cx.fits(
                        init,
                        &mut val,
                        t,
                        &dom,
                        &format!("initial value of `{}`", v.name),
                        &locus,
                    );
                    if let Val::Lit(x) = val {
                        cx.out.vars[i].init = x;
                    }
                }
            }
        }
        match cx.out.state_id(&spec.initial) {
            Some(i) => cx.out.initial = i,
            None => cx.err(
                Locus::Field("initial"),
                Some(&spec.initial),
                format!("unknown initial state `{}`", spec.initial),
            ),
        }
        for (field, list) in [
            ("final_states", &spec.final_states),
            ("home_states", &spec.home_states),
        ] {
            for (i, s) in list.iter().enumerate() {
                let id = cx.state(s, &Locus::Item(field, i));
                if let Some(flags) = if field == "final_states" {
                    cx.out.final_states.get_mut(id as usize)
                } else {
                    cx.out.home_states.get_mut(id as usize)
                } {
                    *flags = true;
                }
            }
        }

        for (ti, t) in spec.transitions.iter().enumerate() {
            let locus = Locus::Item("transitions", ti);
            let from: Vec<u8> = t.from.names().iter().map(|s| cx.state(s, &locus)).collect();
            if from.is_empty() {
                cx.err(locus.clone(), None, "transition has no source state".into());
            }
            let to = t.to.as_ref().map(|s| cx.state(s, &locus));
            let mut msg: Option<Option<u8>> = None;
            let trigger = match &t.on {
                TriggerSpec::Receive { message, from } => {
                    let m = cx.out.message_id(message);
                    if m.is_none() {
                        cx.err(
                            locus.clone(),
                            Some(message),
                            format!("unknown message `{message}`"),
                        );
                    }
                    msg = Some(m);
                    let src = match from {
                        Source::Any => Src::Any,
                        Source::Role(r) => Src::Role(intern(&mut cx.out.roles, r)),
                        Source::Peer(p) => Src::Peer(cx.peer(p, &locus).unwrap_or(0)),
                    };
                    Trig::Receive {
                        msg: m.unwrap_or(0),
                        from: src,
                    }
                }
                TriggerSpec::Timeout(n) => match cx.out.timer_id(n) {
                    Some(i) => Trig::Timeout(i),
                    None => {
                        cx.err(locus.clone(), Some(n), format!("unknown timer `{n}`"));
                        Trig::Timeout(0)
                    }
                },
                TriggerSpec::Supervisor { event, manoeuvre } => Trig::Supervisor {
                    kind: *event,
                    manoeuvre: manoeuvre.as_ref().map(|m| cx.manoeuvre(m, &locus)),
                },
                TriggerSpec::Operator(o) => Trig::Operator(intern(&mut cx.out.operators, o)),
                TriggerSpec::Condition(c) => Trig::Condition(intern(&mut cx.out.conditions, c)),
            };
            let guard = t
                .guard
                .as_ref()
                .map(|g| cx.guard(g, msg, &locus))
                .unwrap_or(G::True);
            if t.actions.len() > MAX_ACTIONS {
                cx.err(
                    locus.clone(),
                    None,
                    format!(
                        "{} actions, at most {MAX_ACTIONS} per transition",
                        t.actions.len()
                    ),
                );
            }
            let mut actions = vec![];
            for a in &t.actions {
                match a {
                    ActionSpec::Send {
                        message,
                        to,
                        payload,
                    } => {
                        let Some(m) = cx.out.message_id(message) else {
                            cx.err(
                                locus.clone(),
                                Some(message),
                                format!("unknown message `{message}`"),
                            );
                            continue;
                        };
                        let dest = match to {
                            Dest::Sender => {
                                if msg.is_none() {
                                    cx.err(
                                        locus.clone(),
                                        Some("Sender"),
                                        "`to: Sender` needs a Receive trigger".into(),
                                    );
                                }
                                DestC::Sender
                            }
                            Dest::Peer(p) => DestC::Peer(cx.peer(p, &locus).unwrap_or(0)),
                            Dest::Var(v) => {
                                let i = cx.var(v, &locus).unwrap_or(0);
                                if !matches!(
                                    cx.out.vars.get(i as usize).map(|v| &v.dom),
                                    Some(Dom::Peer(_))
                                ) {
                                    cx.err(
                                        locus.clone(),
                                        Some(v),
                                        format!("`to: Var({v})` needs a Peer variable"),
                                    );
                                }
                                DestC::Var(i)
                            }
                            Dest::Role(r) => DestC::Role(intern(&mut cx.out.roles, r)),
                        };
                        let pd = cx.out.messages[m as usize].1.clone();
                        let payload = match (payload, pd) {
                            (None, None) => None,
                            (Some(_), None) => {
                                cx.err(
                                    locus.clone(),
                                    Some(message),
                                    format!("message `{message}` carries no payload"),
                                );
                                None
                            }
                            (None, Some(_)) => {
                                cx.err(
                                    locus.clone(),
                                    Some(message),
                                    format!("message `{message}` needs a payload"),
                                );
                                None
                            }
                            (Some(v), Some(d)) => cx.value(v, msg, &locus).map(|(mut val, ty)| {
                                cx.fits(
                                    v,
                                    &mut val,
                                    ty,
                                    &d,
                                    &format!("payload of `{message}`"),
                                    &locus,
                                );
                                val
                            }),
                        };
                        actions.push(Act::Send {
                            msg: m,
                            to: dest,
                            payload,
                        });
                    }
                    ActionSpec::Command {
                        manoeuvre,
                        target,
                        offset,
                    } => {
                        let mi = cx.manoeuvre(manoeuvre, &locus);
                        let target = target.as_ref().and_then(|v| {
                            let (val, ty) = cx.value(v, msg, &locus)?;
                            if ty != Ty::Peer {
                                cx.err(
                                    locus.clone(),
                                    None,
                                    format!("Command target {v:?} is not a peer"),
                                );
                            }
                            Some(val)
                        });
                        let offset = offset.as_ref().map(|o| {
                            let off = match o {
                                OffsetSpec::Fixed(x, y, p) => {
                                    if ![x, y, p].iter().all(|v| v.is_finite()) {
                                        cx.err(locus.clone(), None, format!("offset ({x}, {y}, {p}) is not finite"));
                                    }
                                    Offset::Fixed([*x, *y, *p])
                                }
                                OffsetSpec::Param(n) => match cx.out.offset_params.iter().position(|p| p == n) {
                                    Some(i) => Offset::Param(i as u8),
                                    None => {
                                        cx.err(locus.clone(), Some(n), format!("unknown offset parameter `{n}` (declare it in `offset_params`)"));
                                        Offset::Param(0)
                                    }
                                },
                            };
                            cx.out.offsets.push(off);
                            (cx.out.offsets.len() - 1) as u8
                        });
                        actions.push(Act::Command {
                            manoeuvre: mi,
                            target,
                            offset,
                        });
                    }
                    ActionSpec::StartTimer(n) | ActionSpec::CancelTimer(n) => {
                        match cx.out.timer_id(n) {
                            Some(i) => actions.push(if matches!(a, ActionSpec::StartTimer(_)) {
                                Act::Start(i)
                            } else {
                                Act::Cancel(i)
                            }),
                            None => cx.err(locus.clone(), Some(n), format!("unknown timer `{n}`")),
                        }
                    }
                    ActionSpec::Set(var, v) => {
                        let Some(i) = cx.var(var, &locus) else {
                            continue;
                        };
                        let dom = cx.out.vars[i as usize].dom.clone();
                        if let Some((mut val, ty)) = cx.value(v, msg, &locus) {
                            cx.fits(v, &mut val, ty, &dom, &format!("Set(`{var}`)"), &locus);
                            actions.push(Act::Set(i, val));
                        }
                    }
                }
            }
            for &f in &from {
                if let Some(l) = cx.out.by_state.get_mut(f as usize) {
                    l.push(ti as u16);
                }
            }
            cx.out.transitions.push(Transition {
                from,
                trigger,
                guard,
                actions,
                to,
            });
        }
        let _ = cx.spec;
        if cx.problems.is_empty() {
            Ok(cx.out)
        } else {
            Err(CompileError {
                name: spec.name.clone(),
                problems: cx.problems,
            })
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Systems: several automata bound to the modules of a fleet.

/// One protocol instance in a scenario file: which module runs which automaton, and its peers.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceSpec {
    /// Module name (scenario order gives module indices).
    pub module: String,
    /// Automaton name (its `name:` field).
    pub automaton: String,
    /// Peer slot → module name.
    #[serde(default)]
    pub peers: std::collections::BTreeMap<String, String>,
    /// Offset parameter → (dx m, dy m, dpsi rad).
    #[serde(default)]
    pub offsets: std::collections::BTreeMap<String, [f64; 3]>,
}

/// Binding failed (names the offending item).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BindError {
    /// Unknown module name.
    #[error("instance names unknown module `{0}`")]
    UnknownModule(String),
    /// Unknown automaton name.
    #[error("module `{module}`: unknown automaton `{automaton}`")]
    UnknownAutomaton {
        /// Module.
        module: String,
        /// Automaton.
        automaton: String,
    },
    /// Two instances on one module.
    #[error("module `{0}` runs two protocol instances")]
    DuplicateModule(String),
    /// Peer slot problem.
    #[error("module `{module}`: peer slot `{slot}`: {why}")]
    Peer {
        /// Module.
        module: String,
        /// Slot.
        slot: String,
        /// What is wrong.
        why: String,
    },
    /// Offset parameter problem.
    #[error("module `{module}`: offset `{param}`: {why}")]
    Offset {
        /// Module.
        module: String,
        /// Parameter.
        param: String,
        /// What is wrong.
        why: String,
    },
    /// Too many modules or messages.
    #[error("{0}")]
    Limit(String),
}

/// A message on the wire: global message id (see [`System::messages`]) and payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct WireMessage {
    /// Global message id.
    pub msg: u16,
    /// Payload (0 if none).
    pub payload: i8,
}

/// An instance bound into a system.
#[derive(Clone, Debug, PartialEq)]
pub struct Bound {
    /// Module it runs on.
    pub module: ModuleIndexU8,
    /// Index into [`System::automata`].
    pub automaton: usize,
    /// Its binding.
    pub binding: Binding,
    /// Offset values per `offset_params` entry (m, m, rad).
    pub offsets: Vec<[f64; 3]>,
    /// Local message id → global id.
    pub to_global: Vec<u16>,
    /// Global message id → local id.
    pub from_global: Vec<Option<u8>>,
}

/// Module index as stored in bindings.
pub type ModuleIndexU8 = u8;

/// Automata bound to a fleet: the unit both the engine and the model checker run.
#[derive(Clone, Debug, PartialEq)]
pub struct System {
    /// The compiled automata.
    pub automata: Vec<Compiled>,
    /// Module names, by index.
    pub modules: Vec<String>,
    /// Instances, in the order given (the engine's deterministic order).
    pub instances: Vec<Bound>,
    /// Global message names.
    pub messages: Vec<String>,
}

impl System {
    /// Bind `instances` (scenario order) onto `modules` (names by index).
    pub fn bind(
        automata: Vec<Compiled>,
        modules: &[String],
        instances: &[InstanceSpec],
    ) -> Result<System, BindError> {
        if modules.len() > MAX_MODULES {
            return Err(BindError::Limit(format!(
                "{} modules, at most {MAX_MODULES}",
                modules.len()
            )));
        }
        let midx = |n: &str| {
            modules
                .iter()
                .position(|m| m == n)
                .ok_or_else(|| BindError::UnknownModule(n.to_string()))
        };
        let mut messages: Vec<String> = vec![];
        for a in &automata {
            for (m, _) in &a.messages {
                if !messages.contains(m) {
                    messages.push(m.clone());
                }
            }
        }
        // Which automaton runs on which module.
        let mut runs: Vec<Option<usize>> = vec![None; modules.len()];
        for i in instances {
            let m = midx(&i.module)?;
            let a = automata
                .iter()
                .position(|a| a.name == i.automaton)
                .ok_or_else(|| BindError::UnknownAutomaton {
                    module: i.module.clone(),
                    automaton: i.automaton.clone(),
                })?;
            if runs[m].replace(a).is_some() {
                return Err(BindError::DuplicateModule(i.module.clone()));
            }
        }
        let mut out = vec![];
        for i in instances {
            let m = midx(&i.module)?;
            let ai = runs[m].unwrap_or(0);
            let a = &automata[ai];
            let mut role_of = [NO_ROLE; MAX_MODULES];
            for (k, r) in runs.iter().enumerate() {
                if let Some(r) = r {
                    role_of[k] = a.role_id(&automata[*r].roles[0]).unwrap_or(NO_ROLE);
                }
            }
            let mut peers = [0u8; MAX_PEERS];
            for (k, (slot, role)) in a.peers.iter().enumerate() {
                let perr = |why: String| BindError::Peer {
                    module: i.module.clone(),
                    slot: slot.clone(),
                    why,
                };
                let target = i
                    .peers
                    .get(slot)
                    .ok_or_else(|| perr("not bound (add it under `peers`)".into()))?;
                let pm = midx(target)?;
                if pm == m {
                    return Err(perr("bound to the module itself".into()));
                }
                if role_of[pm] != *role {
                    return Err(perr(format!(
                        "module `{target}` does not play role `{}`",
                        a.roles[*role as usize]
                    )));
                }
                peers[k] = pm as u8;
            }
            for slot in i.peers.keys() {
                if !a.peers.iter().any(|p| &p.0 == slot) {
                    return Err(BindError::Peer {
                        module: i.module.clone(),
                        slot: slot.clone(),
                        why: format!("automaton `{}` declares no such peer", a.name),
                    });
                }
            }
            let mut offsets = vec![];
            for p in &a.offset_params {
                let v = i.offsets.get(p).ok_or_else(|| BindError::Offset {
                    module: i.module.clone(),
                    param: p.clone(),
                    why: "not supplied".into(),
                })?;
                if !v.iter().all(|x| x.is_finite()) {
                    return Err(BindError::Offset {
                        module: i.module.clone(),
                        param: p.clone(),
                        why: format!("{v:?} is not finite"),
                    });
                }
                offsets.push(*v);
            }
            let to_global: Vec<u16> = a
                .messages
                .iter()
                .map(|(n, _)| messages.iter().position(|x| x == n).unwrap_or(0) as u16)
                .collect();
            let from_global = messages.iter().map(|n| a.message_id(n)).collect();
            out.push(Bound {
                module: m as u8,
                automaton: ai,
                binding: Binding {
                    module: m as u8,
                    peers,
                    role_of,
                    n_modules: modules.len() as u8,
                },
                offsets,
                to_global,
                from_global,
            });
        }
        Ok(System {
            automata,
            modules: modules.to_vec(),
            instances: out,
            messages,
        })
    }

    /// The compiled automaton of instance `i`.
    pub fn automaton(&self, i: usize) -> &Compiled {
        &self.automata[self.instances[i].automaton]
    }

    /// Initial instance states, in instance order.
    pub fn initial(&self) -> Vec<Instance> {
        (0..self.instances.len())
            .map(|i| self.automaton(i).initial_instance())
            .collect()
    }

    /// Instance running on module `m`.
    pub fn instance_of_module(&self, m: u8) -> Option<usize> {
        self.instances.iter().position(|b| b.module == m)
    }

    /// The event a wire message from `from` is for instance `i` (`None`: the automaton does not
    /// know this message; it is ignored).
    pub fn receive_event(&self, i: usize, from: u8, w: WireMessage) -> Option<Event> {
        let local = (*self.instances[i].from_global.get(w.msg as usize)?)?;
        Some(Event::Receive {
            msg: local,
            from,
            payload: w.payload,
        })
    }

    /// Offer `ev` to instance `i` in state `inst` (= [`Compiled::fire`] with its binding).
    pub fn fire(&self, i: usize, inst: &Instance, ev: &Event) -> Step {
        self.automaton(i).fire(&self.instances[i].binding, inst, ev)
    }

    /// The messages a step's outputs send, as (to module, wire message), broadcasts expanded in
    /// ascending module order.
    pub fn sends<'a>(
        &'a self,
        i: usize,
        outputs: &'a Outputs,
    ) -> impl Iterator<Item = (u8, WireMessage)> + 'a {
        let b = &self.instances[i];
        outputs.as_slice().iter().flat_map(move |o| {
            let (msg, payload, single, role) = match *o {
                Output::Send { msg, to, payload } => (msg, payload, Some(to), None),
                Output::Broadcast { msg, role, payload } => (msg, payload, None, Some(role)),
                _ => return Vec::new().into_iter(),
            };
            let w = WireMessage {
                msg: b.to_global[msg as usize],
                payload,
            };
            let v: Vec<(u8, WireMessage)> = match (single, role) {
                (Some(to), _) => vec![(to, w)],
                (None, Some(r)) => b.binding.recipients(r).map(|m| (m, w)).collect(),
                _ => vec![],
            };
            v.into_iter()
        })
    }
}
