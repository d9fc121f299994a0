//! Compilation of a RON automaton ([`AutomatonSpec`]) to its [`Compiled`] form: name
//! resolution and type checks. Every problem is collected; none panics.

use super::format::{AutomatonSpec, Domain, Guard, Source, Value};
use super::ir::*;

mod transition;

// ---------------------------------------------------------------------------------------------
// Compilation (name resolution + type checks). Every problem is collected, none panics.

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Ty {
    Bool,
    Int(i8, i8),
    Enum(VarId), // variable whose domain it is
    Peer,
    Sym,
}

struct Compiler<'a> {
    spec: &'a AutomatonSpec,
    out: Compiled,
    problems: Vec<Problem>,
    known_manoeuvres: &'a [&'a str],
    /// The transition being compiled binds `Sender` (a Receive or Lost trigger).
    sender_defined: bool,
}

/// The index of `s` in `v`, appended if new.
fn intern(v: &mut Vec<String>, s: &str) -> usize {
    if let Some(i) = v.iter().position(|x| x == s) {
        i
    } else {
        v.push(s.to_string());
        v.len() - 1
    }
}

impl Compiler<'_> {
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
            Domain::Peer(role) => Dom::Peer(RoleId::new(intern(&mut self.out.roles, role))),
        }
    }

    fn ty_of_dom(d: &Dom, var: VarId) -> Ty {
        match d {
            Dom::Bool => Ty::Bool,
            Dom::Range(a, b) => Ty::Int(*a, *b),
            Dom::Enum(_) => Ty::Enum(var),
            Dom::Peer(_) => Ty::Peer,
        }
    }

    fn var(&mut self, name: &str, locus: &Locus) -> Option<VarId> {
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

    /// Resolve a source filter (`Any`, `Role(..)`, `Peer(..)`).
    fn source(&mut self, from: &Source, locus: &Locus) -> SourceFilter {
        match from {
            Source::Any => SourceFilter::Any,
            Source::Role(r) => SourceFilter::Role(RoleId::new(intern(&mut self.out.roles, r))),
            Source::Peer(p) => SourceFilter::Peer(self.peer(p, locus).unwrap_or_default()),
        }
    }

    fn peer(&mut self, name: &str, locus: &Locus) -> Option<PeerSlot> {
        let r = self
            .out
            .peers
            .iter()
            .position(|p| p.0 == name)
            .map(PeerSlot::new);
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
    fn value(
        &mut self,
        v: &Value,
        msg: Option<Option<MsgId>>,
        locus: &Locus,
    ) -> Option<(Operand, Ty)> {
        Some(match v {
            Value::Var(n) => {
                let i = self.var(n, locus)?;
                (
                    Operand::Var(i),
                    Self::ty_of_dom(&self.out.vars[i.index()].dom, i),
                )
            }
            Value::Next(n) => {
                let i = self.var(n, locus)?;
                if matches!(self.out.vars[i.index()].dom, Dom::Peer(_)) {
                    self.err(
                        locus.clone(),
                        Some(n),
                        format!("Next(`{n}`): peer variables have no successor"),
                    );
                }
                (
                    Operand::Next(i),
                    Self::ty_of_dom(&self.out.vars[i.index()].dom, i),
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
                (Operand::Lit(*x as i8), Ty::Int(*x as i8, *x as i8))
            }
            Value::Bool(b) => (Operand::Lit(*b as i8), Ty::Bool),
            Value::Sym(_) => (Operand::Lit(0), Ty::Sym),
            Value::Nobody => (Operand::Lit(NOBODY), Ty::Peer),
            Value::Peer(p) => (Operand::Peer(self.peer(p, locus)?), Ty::Peer),
            Value::Sender => {
                if !self.sender_defined {
                    self.err(
                        locus.clone(),
                        Some("Sender"),
                        "`Sender` is only defined in a transition triggered by Receive or Lost"
                            .into(),
                    );
                    return None;
                }
                (Operand::Sender, Ty::Peer)
            }
            Value::Payload => match msg {
                Some(Some(m)) => match self.out.messages[m.index()].1.clone() {
                    Some(d) => (Operand::Payload, Self::payload_ty(&d)),
                    None => {
                        let name = self.out.messages[m.index()].0.clone();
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
        lv: &mut Operand,
        lt: Ty,
        r: &Value,
        rv: &mut Operand,
        rt: Ty,
        locus: &Locus,
    ) {
        let resolve = |this: &mut Self, sym: &Value, v: &mut Operand, other: Ty| {
            if let Value::Sym(s) = sym {
                if let Ty::Enum(var) = other
                    && let Dom::Enum(names) = &this.out.vars[var.index()].dom
                {
                    match names.iter().position(|n| n == s) {
                        Some(i) => *v = Operand::Lit(i as i8),
                        None => this.err(
                            locus.clone(),
                            Some(s),
                            format!(
                                "`{s}` is not a symbol of `{}`",
                                this.out.vars[var.index()].name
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

    fn guard(&mut self, g: &Guard, msg: Option<Option<MsgId>>, locus: &Locus) -> CompiledGuard {
        match g {
            Guard::True => CompiledGuard::True,
            Guard::Is(n) => match self.var(n, locus) {
                Some(i) => {
                    if self.out.vars[i.index()].dom != Dom::Bool {
                        self.err(
                            locus.clone(),
                            Some(n),
                            format!("Is(`{n}`) needs a Bool variable"),
                        );
                    }
                    CompiledGuard::Cmp(CmpOp::Eq, Operand::Var(i), Operand::Lit(1))
                }
                None => CompiledGuard::True,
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
                    return CompiledGuard::True;
                };
                self.unify(l, &mut lv, lt, r, &mut rv, rt, locus);
                if matches!(op, CmpOp::Lt | CmpOp::Le)
                    && !(matches!(lt, Ty::Int(..)) && matches!(rt, Ty::Int(..)))
                {
                    self.err(locus.clone(), None, "Lt/Le compare integers only".into());
                }
                CompiledGuard::Cmp(op, lv, rv)
            }
            Guard::And(v) => {
                CompiledGuard::And(v.iter().map(|g| self.guard(g, msg, locus)).collect())
            }
            Guard::Or(v) => {
                CompiledGuard::Or(v.iter().map(|g| self.guard(g, msg, locus)).collect())
            }
            Guard::Not(g) => CompiledGuard::Not(Box::new(self.guard(g, msg, locus))),
        }
    }

    /// Check that a value of type `t` (from `v`) fits domain `d`; resolves symbols.
    fn fits(&mut self, v: &Value, val: &mut Operand, t: Ty, d: &Dom, what: &str, locus: &Locus) {
        let ok = match (t, d) {
            (Ty::Bool, Dom::Bool) | (Ty::Peer, Dom::Peer(_)) => true,
            (Ty::Int(a, b), Dom::Range(lo, hi)) => a >= *lo && b <= *hi,
            (Ty::Enum(var), Dom::Enum(names)) => {
                matches!(&self.out.vars[var.index()].dom, Dom::Enum(n) if n == names)
            }
            (Ty::Sym, Dom::Enum(names)) => match v {
                Value::Sym(s) => match names.iter().position(|n| n == s) {
                    Some(i) => {
                        *val = Operand::Lit(i as i8);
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

    fn manoeuvre(&mut self, name: &str, locus: &Locus) -> ManoeuvreId {
        if !self.known_manoeuvres.contains(&name) {
            let list = self.known_manoeuvres.join(", ");
            self.err(
                locus.clone(),
                Some(name),
                format!(
                    "unknown manoeuvre `{name}` (known: {list}; a custom spec's folder is \
                     given by the scenario's `manoeuvres: Dir(..)` or `--manoeuvre-dir DIR`)"
                ),
            );
        }
        ManoeuvreId::new(intern(&mut self.out.manoeuvres, name))
    }

    fn state(&mut self, name: &str, locus: &Locus) -> StateId {
        match self.out.state_id(name) {
            Some(i) => i,
            None => {
                self.err(locus.clone(), Some(name), format!("unknown state `{name}`"));
                StateId(0)
            }
        }
    }
}

fn dup_check(cx: &mut Compiler, field: &'static str, names: &[&str]) {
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
        let mut cx = Compiler::new(spec, manoeuvres);
        if !cx.header() {
            return Err(CompileError {
                name: spec.name.clone(),
                problems: cx.problems,
            });
        }
        cx.duplicates();
        cx.declarations();
        cx.variables();
        cx.initial_and_flags();
        for (ti, t) in spec.transitions.iter().enumerate() {
            cx.transition(ti, t);
        }
        cx.finish()
    }
}

impl<'a> Compiler<'a> {
    /// A compiler with the empty [`Compiled`] form of `spec` (states copied, nothing resolved).
    fn new(spec: &'a AutomatonSpec, manoeuvres: &'a [&'a str]) -> Self {
        let out = Compiled {
            name: spec.name.clone(),
            roles: vec![spec.role.clone()],
            peers: vec![],
            messages: vec![],
            vars: vec![],
            timers: vec![],
            states: spec.states.clone(),
            initial: StateId(0),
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
        Compiler {
            spec,
            out,
            problems: vec![],
            known_manoeuvres: manoeuvres,
            sender_defined: false,
        }
    }

    /// Name and states present; counts within the supported limits. `false` when a limit is
    /// exceeded (compilation stops there, with the problems found so far).
    fn header(&mut self) -> bool {
        let spec = self.spec;
        if spec.name.is_empty() {
            self.err(Locus::Field("name"), None, "automaton name is empty".into());
        }
        if spec.states.is_empty() {
            self.err(Locus::Field("states"), None, "no states declared".into());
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
                self.err(
                    Locus::Field(f),
                    None,
                    format!("{n} {f} declared, at most {max} supported"),
                );
                return false;
            }
        }
        true
    }

    /// Empty and duplicate names in every declaration list.
    fn duplicates(&mut self) {
        let spec = self.spec;
        dup_check(
            self,
            "states",
            &spec.states.iter().map(String::as_str).collect::<Vec<_>>(),
        );
        dup_check(
            self,
            "messages",
            &spec
                .messages
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
        );
        dup_check(
            self,
            "variables",
            &spec
                .variables
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
        );
        dup_check(
            self,
            "timers",
            &spec
                .timers
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
        );
        dup_check(
            self,
            "peers",
            &spec
                .peers
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
        );
        dup_check(
            self,
            "offset_params",
            &spec
                .offset_params
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>(),
        );
    }

    /// Peers, messages (payload domains) and timers.
    fn declarations(&mut self) {
        let spec = self.spec;
        for p in &spec.peers {
            let r = RoleId::new(intern(&mut self.out.roles, &p.role));
            self.out.peers.push((p.name.clone(), r));
        }
        for (i, m) in spec.messages.iter().enumerate() {
            let d = m
                .payload
                .as_ref()
                .map(|d| self.dom(d, Locus::Item("messages", i)));
            self.out.messages.push((m.name.clone(), d));
        }
        for t in &spec.timers {
            self.out.timers.push((t.name.clone(), t.duration_s.get()));
        }
    }

    /// Variables: domains, defaults and initial values.
    fn variables(&mut self) {
        let spec = self.spec;
        for (i, v) in spec.variables.iter().enumerate() {
            let locus = Locus::Item("variables", i);
            let dom = self.dom(&v.domain, locus.clone());
            let default = match &dom {
                Dom::Bool => 0,
                Dom::Range(lo, _) => *lo,
                Dom::Enum(_) => 0,
                Dom::Peer(_) => NOBODY,
            };
            self.out.vars.push(VarInfo {
                name: v.name.clone(),
                dom: dom.clone(),
                init: default,
            });
            if let Some(init) = &v.initial {
                self.initial_value(i, &v.name, init, &dom, &locus);
            }
        }
    }

    /// The initial value `init` of variable `i` (`name`, domain `dom`): a literal that fits.
    fn initial_value(&mut self, i: usize, name: &str, init: &Value, dom: &Dom, locus: &Locus) {
        let ok_literal = matches!(
            init,
            Value::Int(_) | Value::Bool(_) | Value::Sym(_) | Value::Nobody
        );
        if !ok_literal {
            self.err(
                locus.clone(),
                Some(name),
                format!("initial value of `{name}` must be a literal"),
            );
            return;
        }
        if let Some((mut val, t)) = self.value(init, None, locus) {
            self.fits(
                init,
                &mut val,
                t,
                dom,
                &format!("initial value of `{name}`"),
                locus,
            );
            if let Operand::Lit(x) = val {
                self.out.vars[i].init = x;
            }
        }
    }

    /// The initial state, and the final and home flags.
    fn initial_and_flags(&mut self) {
        let spec = self.spec;
        match self.out.state_id(&spec.initial) {
            Some(i) => self.out.initial = i,
            None => self.err(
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
                let id = self.state(s, &Locus::Item(field, i));
                if let Some(flags) = if field == "final_states" {
                    self.out.final_states.get_mut(id.index())
                } else {
                    self.out.home_states.get_mut(id.index())
                } {
                    *flags = true;
                }
            }
        }
    }

    /// The compiled form, or every problem found.
    fn finish(self) -> Result<Compiled, CompileError> {
        if self.problems.is_empty() {
            Ok(self.out)
        } else {
            Err(CompileError {
                name: self.spec.name.clone(),
                problems: self.problems,
            })
        }
    }
}
