//! The property language (RON), its validation and its compiled form.
//!
//! A property file is `(properties: [(name: "...", check: ...), ...])`. A check is
//! `Invariant(P)` (P holds in every reachable state), `Reachable(P)` (some reachable state
//! satisfies P), `AlwaysReachable(P)` (from every reachable state a P-state is reachable), or
//! `ForEach(var: "m", role: "moving", check: ...)` (the check for every instance of the role).
//! Predicates: `True`, `False`, `InState(who, states)`, `VarEq(who, var, value)`,
//! `PeerIs(who, slot, peer)`, `AtMost(n, var, role, pred)` (= `Count(...) <= n`),
//! `AtLeast(n, var, role, pred)`, `ForAll(var, role, pred)`, `Exists(var, role, pred)`,
//! `And([..])`, `Or([..])`, `Not(P)`, `Implies(P, Q)`, `ChannelsEmpty`, `Home`.
//! `who` is a bound variable or a module name. Quantifiers range over the instances whose
//! automaton plays `role`, and are expanded when the file is compiled.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use super::model::{Model, State};
use crate::protocol::semantics::Dom;

/// A property file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PropertyFile {
    /// The declared properties.
    pub properties: Vec<PropertySpec>,
}

/// One declared property.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PropertySpec {
    /// Unique name (reported).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// What must hold.
    pub check: CheckSpec,
}

/// The kind of property.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum CheckSpec {
    /// Holds in every reachable state.
    Invariant(PredicateSpec),
    /// Holds in at least one reachable state.
    Reachable(PredicateSpec),
    /// From every reachable state, a state where it holds is reachable.
    AlwaysReachable(PredicateSpec),
    /// The inner check for every instance of `role`, with `var` bound to it.
    ForEach {
        /// Bound variable.
        var: String,
        /// Role quantified over.
        role: String,
        /// Inner check.
        check: Box<CheckSpec>,
    },
    /// Bounded response (`flotilla check --timed` only): on every nominal run (no message
    /// lost, duplicated or dropped, no manoeuvre ending early), each time `from` starts to
    /// hold, `reach` holds within `s` seconds.
    Within {
        /// Bound (s).
        s: f64,
        /// Trigger.
        from: PredicateSpec,
        /// Response.
        reach: PredicateSpec,
    },
    /// No spurious time-out (`flotilla check --timed` only): on every nominal run, `timer`
    /// of the instances of `role` never expires.
    NoSpuriousTimeout {
        /// Role whose automaton declares the timer.
        role: String,
        /// Timer name.
        timer: String,
    },
}

/// A state predicate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum PredicateSpec {
    /// Always.
    True,
    /// Never.
    False,
    /// `who` is in one of `states`.
    InState {
        /// Bound variable or module name.
        who: String,
        /// State names of its automaton.
        states: Vec<String>,
    },
    /// Variable `var` of `who` equals `value`.
    VarEq {
        /// Bound variable or module name.
        who: String,
        /// Variable name.
        var: String,
        /// Value.
        value: ValueSpec,
    },
    /// Peer slot `slot` of `who` is bound to `peer` (static).
    PeerIs {
        /// Bound variable or module name.
        who: String,
        /// Peer slot name.
        slot: String,
        /// Bound variable or module name.
        peer: String,
    },
    /// At most `n` instances of `role` satisfy `pred` (`Count(..) <= n`).
    AtMost {
        /// Bound.
        n: u8,
        /// Bound variable.
        var: String,
        /// Role.
        role: String,
        /// CompiledPredicate over `var`.
        pred: Box<PredicateSpec>,
    },
    /// At least `n` instances of `role` satisfy `pred`.
    AtLeast {
        /// Bound.
        n: u8,
        /// Bound variable.
        var: String,
        /// Role.
        role: String,
        /// CompiledPredicate over `var`.
        pred: Box<PredicateSpec>,
    },
    /// Every instance of `role` satisfies `pred`.
    ForAll {
        /// Bound variable.
        var: String,
        /// Role.
        role: String,
        /// CompiledPredicate over `var`.
        pred: Box<PredicateSpec>,
    },
    /// Some instance of `role` satisfies `pred`.
    Exists {
        /// Bound variable.
        var: String,
        /// Role.
        role: String,
        /// CompiledPredicate over `var`.
        pred: Box<PredicateSpec>,
    },
    /// Conjunction.
    And(Vec<PredicateSpec>),
    /// Disjunction.
    Or(Vec<PredicateSpec>),
    /// Negation.
    Not(Box<PredicateSpec>),
    /// Implication.
    Implies(Box<PredicateSpec>, Box<PredicateSpec>),
    /// No message in flight.
    ChannelsEmpty,
    /// Every instance in a home state and no message in flight.
    Home,
}

/// A value in [`PredicateSpec::VarEq`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ValueSpec {
    /// Integer (Range variables).
    Int(i8),
    /// Boolean.
    Bool(bool),
    /// Enum symbol.
    Sym(String),
    /// No module (peer variables).
    Nobody,
    /// The module of a bound variable or module name (peer variables).
    Module(String),
}

/// A property file is invalid.
#[derive(Debug, thiserror::Error)]
pub enum PropError {
    /// Parse failure.
    #[error(transparent)]
    Ron(#[from] crate::ronfile::RonError),
    /// Semantic problem.
    #[error("{path}: property `{property}`: {message}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// Property name.
        property: String,
        /// What is wrong.
        message: String,
    },
}

/// A compiled predicate over instance indices.
#[derive(Clone, Debug, PartialEq)]
pub enum CompiledPredicate {
    /// Constant.
    Const(bool),
    /// Instance state in mask.
    InState(u8, u64),
    /// Instance variable equals value.
    VarEq(u8, u8, i8),
    /// All.
    And(Vec<CompiledPredicate>),
    /// Any.
    Or(Vec<CompiledPredicate>),
    /// Negation.
    Not(Box<CompiledPredicate>),
    /// At most n of.
    AtMost(u8, Vec<CompiledPredicate>),
    /// At least n of.
    AtLeast(u8, Vec<CompiledPredicate>),
    /// No message in flight.
    ChannelsEmpty,
    /// Home.
    Home,
}

impl CompiledPredicate {
    /// Append the (instance, variable) of every `VarEq` atom to `out`.
    pub fn var_atoms(&self, out: &mut Vec<(u8, u8)>) {
        match self {
            CompiledPredicate::VarEq(i, v, _) => out.push((*i, *v)),
            CompiledPredicate::And(v)
            | CompiledPredicate::Or(v)
            | CompiledPredicate::AtMost(_, v)
            | CompiledPredicate::AtLeast(_, v) => v.iter().for_each(|q| q.var_atoms(out)),
            CompiledPredicate::Not(q) => q.var_atoms(out),
            _ => {}
        }
    }

    /// Does the predicate read anything but the instances' local states (channels, home)?
    pub fn reads_channels(&self) -> bool {
        match self {
            CompiledPredicate::Const(_)
            | CompiledPredicate::InState(..)
            | CompiledPredicate::VarEq(..) => false,
            CompiledPredicate::And(v)
            | CompiledPredicate::Or(v)
            | CompiledPredicate::AtMost(_, v)
            | CompiledPredicate::AtLeast(_, v) => v.iter().any(CompiledPredicate::reads_channels),
            CompiledPredicate::Not(p) => p.reads_channels(),
            CompiledPredicate::ChannelsEmpty | CompiledPredicate::Home => true,
        }
    }

    /// Fold the constants that static facts (`PeerIs`, quantifier expansion) leave behind:
    /// `And`/`Or` lose neutral members and collapse on absorbing ones, counts absorb constant
    /// members into their bound. The result evaluates to the same value on every state.
    pub fn simplify(self) -> CompiledPredicate {
        match self {
            CompiledPredicate::And(v) => {
                let mut out = vec![];
                for p in v.into_iter().map(CompiledPredicate::simplify) {
                    match p {
                        CompiledPredicate::Const(true) => {}
                        CompiledPredicate::Const(false) => return CompiledPredicate::Const(false),
                        p => out.push(p),
                    }
                }
                match out.len() {
                    0 => CompiledPredicate::Const(true),
                    1 => out.pop().unwrap_or(CompiledPredicate::Const(true)),
                    _ => CompiledPredicate::And(out),
                }
            }
            CompiledPredicate::Or(v) => {
                let mut out = vec![];
                for p in v.into_iter().map(CompiledPredicate::simplify) {
                    match p {
                        CompiledPredicate::Const(false) => {}
                        CompiledPredicate::Const(true) => return CompiledPredicate::Const(true),
                        p => out.push(p),
                    }
                }
                match out.len() {
                    0 => CompiledPredicate::Const(false),
                    1 => out.pop().unwrap_or(CompiledPredicate::Const(false)),
                    _ => CompiledPredicate::Or(out),
                }
            }
            CompiledPredicate::Not(p) => match p.simplify() {
                CompiledPredicate::Const(b) => CompiledPredicate::Const(!b),
                p => CompiledPredicate::Not(Box::new(p)),
            },
            CompiledPredicate::AtMost(n, v) => {
                let (t, rest) = Self::split_counts(v);
                match (n as usize).checked_sub(t) {
                    None => CompiledPredicate::Const(false),
                    Some(r) if r >= rest.len() => CompiledPredicate::Const(true),
                    Some(r) => CompiledPredicate::AtMost(r as u8, rest),
                }
            }
            CompiledPredicate::AtLeast(n, v) => {
                let (t, rest) = Self::split_counts(v);
                match (n as usize).checked_sub(t) {
                    None | Some(0) => CompiledPredicate::Const(true),
                    Some(r) if r > rest.len() => CompiledPredicate::Const(false),
                    Some(r) => CompiledPredicate::AtLeast(r as u8, rest),
                }
            }
            p => p,
        }
    }

    /// Simplified members of a count: (number of constant-true members, the others).
    fn split_counts(v: Vec<CompiledPredicate>) -> (usize, Vec<CompiledPredicate>) {
        let mut t = 0;
        let mut rest = vec![];
        for p in v.into_iter().map(CompiledPredicate::simplify) {
            match p {
                CompiledPredicate::Const(true) => t += 1,
                CompiledPredicate::Const(false) => {}
                p => rest.push(p),
            }
        }
        (t, rest)
    }

    /// Evaluate on a state.
    pub fn eval(&self, m: &Model, s: &State) -> bool {
        match self {
            CompiledPredicate::Const(b) => *b,
            CompiledPredicate::InState(i, mask) => {
                mask & (1u64 << s.inst[*i as usize].state.0) != 0
            }
            CompiledPredicate::VarEq(i, v, x) => s.inst[*i as usize].vars[*v as usize] == *x,
            CompiledPredicate::And(v) => v.iter().all(|p| p.eval(m, s)),
            CompiledPredicate::Or(v) => v.iter().any(|p| p.eval(m, s)),
            CompiledPredicate::Not(p) => !p.eval(m, s),
            CompiledPredicate::AtMost(n, v) => {
                v.iter().filter(|p| p.eval(m, s)).count() <= *n as usize
            }
            CompiledPredicate::AtLeast(n, v) => {
                v.iter().filter(|p| p.eval(m, s)).count() >= *n as usize
            }
            CompiledPredicate::ChannelsEmpty => m.channels_empty(s),
            CompiledPredicate::Home => m.is_home(s),
        }
    }
}

/// CheckKind of a compiled property.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CheckKind {
    /// Every goal holds everywhere.
    Invariant,
    /// Every goal holds somewhere.
    Reachable,
    /// Every goal is reachable from everywhere.
    AlwaysReachable,
}

/// A compiled property: a kind and one predicate per goal (several after `ForEach`).
#[derive(Clone, Debug)]
pub struct CompiledProperty {
    /// Name.
    pub name: String,
    /// CheckKind.
    pub kind: CheckKind,
    /// Goals with their labels (the instance a `ForEach` bound, or empty).
    pub goals: Vec<(String, CompiledPredicate)>,
}

struct CompileContext<'a> {
    m: &'a Model,
    path: &'a Path,
    name: &'a str,
    symmetry: bool,
}

impl CompileContext<'_> {
    fn err(&self, message: String) -> PropError {
        PropError::Invalid {
            path: self.path.to_path_buf(),
            property: self.name.to_string(),
            message,
        }
    }

    fn role_instances(&self, role: &str) -> Result<Vec<u8>, PropError> {
        let roles: Vec<&str> = (0..self.m.n_inst)
            .map(|i| self.m.sys.automaton(i).roles[0].as_str())
            .collect();
        if !roles.contains(&role) {
            let mut known: Vec<&str> = roles.clone();
            known.sort();
            known.dedup();
            return Err(self.err(format!(
                "unknown role `{role}` (the system has: {})",
                known.join(", ")
            )));
        }
        Ok((0..self.m.n_inst as u8)
            .filter(|&i| roles[i as usize] == role)
            .collect())
    }

    fn who(&self, env: &[(String, u8)], who: &str) -> Result<u8, PropError> {
        if let Some((_, i)) = env.iter().rev().find(|(v, _)| v == who) {
            return Ok(*i);
        }
        let Some(i) = (0..self.m.n_inst)
            .find(|&i| self.m.sys.modules[self.m.sys.instances[i].module.index()] == who)
        else {
            let mods: Vec<&str> = (0..self.m.n_inst)
                .map(|i| self.m.sys.modules[self.m.sys.instances[i].module.index()].as_str())
                .collect();
            return Err(self.err(format!(
                "`{who}` is neither a bound variable nor a module (modules: {})",
                mods.join(", ")
            )));
        };
        if self.symmetry && self.m.groups.iter().any(|g| g.contains(&(i as u8))) {
            return Err(self.err(format!(
                "names module `{who}`, one of several identical instances: with symmetry \
                 reduction, quantify over its role instead (ForAll/Exists/ForEach)"
            )));
        }
        Ok(i as u8)
    }

    fn pred(
        &self,
        env: &mut Vec<(String, u8)>,
        p: &PredicateSpec,
    ) -> Result<CompiledPredicate, PropError> {
        Ok(match p {
            PredicateSpec::True => CompiledPredicate::Const(true),
            PredicateSpec::False => CompiledPredicate::Const(false),
            PredicateSpec::InState { who, states } => {
                let i = self.who(env, who)?;
                let a = self.m.sys.automaton(i as usize);
                let mut mask = 0u64;
                if states.is_empty() {
                    return Err(self.err(format!("InState of `{who}` lists no state")));
                }
                for s in states {
                    let id = a.state_id(s).ok_or_else(|| {
                        self.err(format!(
                            "automaton `{}` has no state `{s}` (states: {})",
                            a.name,
                            a.states.join(", ")
                        ))
                    })?;
                    mask |= 1 << id.0;
                }
                CompiledPredicate::InState(i, mask)
            }
            PredicateSpec::VarEq { who, var, value } => {
                let i = self.who(env, who)?;
                let a = self.m.sys.automaton(i as usize);
                let v = a.var_id(var).ok_or_else(|| {
                    let names: Vec<&str> = a.vars.iter().map(|v| v.name.as_str()).collect();
                    self.err(format!(
                        "automaton `{}` has no variable `{var}` (variables: {})",
                        a.name,
                        names.join(", ")
                    ))
                })?;
                let dom = &a.vars[v.index()].dom;
                let x = match (dom, value) {
                    (Dom::Bool, ValueSpec::Bool(b)) => *b as i8,
                    (Dom::Range(lo, hi), ValueSpec::Int(x)) if x >= lo && x <= hi => *x,
                    (Dom::Enum(syms), ValueSpec::Sym(s)) => {
                        syms.iter().position(|x| x == s).ok_or_else(|| {
                            self.err(format!(
                                "`{s}` is not a symbol of `{var}` ({})",
                                syms.join(", ")
                            ))
                        })? as i8
                    }
                    (Dom::Peer(_), ValueSpec::Nobody) => crate::protocol::semantics::NOBODY,
                    (Dom::Peer(_), ValueSpec::Module(w)) => {
                        let j = self.who(env, w)?;
                        self.m.sys.instances[j as usize].binding.module as i8
                    }
                    (d, v) => {
                        return Err(self.err(format!(
                            "value {v:?} does not fit variable `{var}` of domain {d:?}"
                        )));
                    }
                };
                CompiledPredicate::VarEq(i, v.0, x)
            }
            PredicateSpec::PeerIs { who, slot, peer } => {
                let i = self.who(env, who)?;
                let j = self.who(env, peer)?;
                let a = self.m.sys.automaton(i as usize);
                let k = a.peers.iter().position(|p| &p.0 == slot).ok_or_else(|| {
                    self.err(format!("automaton `{}` has no peer slot `{slot}`", a.name))
                })?;
                CompiledPredicate::Const(
                    self.m.sys.instances[i as usize].binding.peers[k]
                        == self.m.sys.instances[j as usize].binding.module,
                )
            }
            PredicateSpec::AtMost { n, var, role, pred }
            | PredicateSpec::AtLeast { n, var, role, pred } => {
                let v = self.expand(env, var, role, pred)?;
                if matches!(p, PredicateSpec::AtMost { .. }) {
                    CompiledPredicate::AtMost(*n, v)
                } else {
                    CompiledPredicate::AtLeast(*n, v)
                }
            }
            PredicateSpec::ForAll { var, role, pred } => {
                CompiledPredicate::And(self.expand(env, var, role, pred)?)
            }
            PredicateSpec::Exists { var, role, pred } => {
                CompiledPredicate::Or(self.expand(env, var, role, pred)?)
            }
            PredicateSpec::And(v) => CompiledPredicate::And(
                v.iter()
                    .map(|p| self.pred(env, p))
                    .collect::<Result<_, _>>()?,
            ),
            PredicateSpec::Or(v) => CompiledPredicate::Or(
                v.iter()
                    .map(|p| self.pred(env, p))
                    .collect::<Result<_, _>>()?,
            ),
            PredicateSpec::Not(p) => CompiledPredicate::Not(Box::new(self.pred(env, p)?)),
            PredicateSpec::Implies(a, b) => CompiledPredicate::Or(vec![
                CompiledPredicate::Not(Box::new(self.pred(env, a)?)),
                self.pred(env, b)?,
            ]),
            PredicateSpec::ChannelsEmpty => CompiledPredicate::ChannelsEmpty,
            PredicateSpec::Home => CompiledPredicate::Home,
        })
    }

    fn expand(
        &self,
        env: &mut Vec<(String, u8)>,
        var: &str,
        role: &str,
        pred: &PredicateSpec,
    ) -> Result<Vec<CompiledPredicate>, PropError> {
        let mut out = vec![];
        for i in self.role_instances(role)? {
            env.push((var.to_string(), i));
            let r = self.pred(env, pred);
            env.pop();
            out.push(r?);
        }
        Ok(out)
    }

    fn check(
        &self,
        env: &mut Vec<(String, u8)>,
        c: &CheckSpec,
        label: String,
        out: &mut Vec<(CheckKind, String, CompiledPredicate)>,
    ) -> Result<(), PropError> {
        match c {
            CheckSpec::Invariant(p) => out.push((CheckKind::Invariant, label, self.pred(env, p)?)),
            CheckSpec::Reachable(p) => out.push((CheckKind::Reachable, label, self.pred(env, p)?)),
            CheckSpec::AlwaysReachable(p) => {
                out.push((CheckKind::AlwaysReachable, label, self.pred(env, p)?))
            }
            CheckSpec::Within { .. } | CheckSpec::NoSpuriousTimeout { .. } => {
                return Err(self.err(
                    "Within and NoSpuriousTimeout speak about time: check them with \
                     `flotilla check --timed`"
                        .into(),
                ));
            }
            CheckSpec::ForEach { var, role, check } => {
                let insts = self.role_instances(role)?;
                // Under symmetry, the instances of the role fall into parts: the members of
                // one symmetric group, or a single instance. Within a part one representative
                // decides: Reachable(P(m)) for every m of the part iff Reachable(Exists m in
                // the part. P(m)); Invariant likewise with ForAll.
                let mut parts: Vec<Vec<u8>> = vec![];
                for &i in &insts {
                    let g = self.m.groups.iter().position(|g| g.contains(&i));
                    match parts.iter_mut().find(|p| {
                        g.is_some() && self.m.groups.iter().position(|q| q.contains(&p[0])) == g
                    }) {
                        Some(p) => p.push(i),
                        None => parts.push(vec![i]),
                    }
                }
                let sym = self.symmetry && parts.iter().any(|p| p.len() > 1);
                if sym {
                    for part in &parts {
                        let names: Vec<&str> = part
                            .iter()
                            .map(|&i| {
                                self.m.sys.modules[self.m.sys.instances[i as usize].module.index()]
                                    .as_str()
                            })
                            .collect();
                        let l = match (label.is_empty(), parts.len()) {
                            (true, 1) => String::new(),
                            (true, _) => names.join("|"),
                            (false, 1) => label.clone(),
                            (false, _) => format!("{label},{}", names.join("|")),
                        };
                        let mut each =
                            |p: &PredicateSpec| -> Result<Vec<CompiledPredicate>, PropError> {
                                let mut v = vec![];
                                for &i in part {
                                    env.push((var.to_string(), i));
                                    let r = self.pred(env, p);
                                    env.pop();
                                    v.push(r?);
                                }
                                Ok(v)
                            };
                        match &**check {
                            CheckSpec::Invariant(p) => out.push((
                                CheckKind::Invariant,
                                l,
                                CompiledPredicate::And(each(p)?),
                            )),
                            CheckSpec::Reachable(p) => {
                                out.push((CheckKind::Reachable, l, CompiledPredicate::Or(each(p)?)))
                            }
                            _ => {
                                return Err(self.err(format!(
                                    "ForEach over the identical instances of `{role}` supports \
                                     only Invariant and Reachable with symmetry reduction"
                                )));
                            }
                        }
                    }
                } else {
                    for i in insts {
                        env.push((var.clone(), i));
                        let mname = self.m.sys.modules
                            [self.m.sys.instances[i as usize].module.index()]
                        .clone();
                        let l = if label.is_empty() {
                            mname
                        } else {
                            format!("{label},{mname}")
                        };
                        let r = self.check(env, check, l, out);
                        env.pop();
                        r?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// Compile a parsed property file against a model.
pub fn compile(
    file: &PropertyFile,
    path: &Path,
    m: &Model,
    symmetry: bool,
) -> Result<Vec<CompiledProperty>, PropError> {
    let mut out: Vec<CompiledProperty> = vec![];
    for p in &file.properties {
        let cx = CompileContext {
            m,
            path,
            name: &p.name,
            symmetry,
        };
        if p.name.is_empty() {
            return Err(cx.err("empty property name".into()));
        }
        if out.iter().any(|c| c.name == p.name)
            || ["deadlock_freedom", "recoverability"].contains(&p.name.as_str())
        {
            return Err(cx.err("duplicate property name (or a built-in's name)".into()));
        }
        let mut goals = vec![];
        cx.check(&mut vec![], &p.check, String::new(), &mut goals)?;
        let kind = goals.first().map(|g| g.0).unwrap_or(CheckKind::Invariant);
        if goals.iter().any(|g| g.0 != kind) {
            return Err(cx.err("ForEach must wrap a single kind of check".into()));
        }
        out.push(CompiledProperty {
            name: p.name.clone(),
            kind,
            goals: goals.into_iter().map(|g| (g.1, g.2.simplify())).collect(),
        });
    }
    Ok(out)
}

/// Compile one predicate of property `name` with the bound variables `env` (variable,
/// instance), without symmetry (the timed check, `verify::timed`, compiles its own checks).
pub fn compile_predicate(
    m: &Model,
    path: &Path,
    name: &str,
    env: &[(String, u8)],
    p: &PredicateSpec,
) -> Result<CompiledPredicate, PropError> {
    let cx = CompileContext {
        m,
        path,
        name,
        symmetry: false,
    };
    Ok(cx.pred(&mut env.to_vec(), p)?.simplify())
}

/// Parse a property file.
pub fn parse(text: &str, path: &Path) -> Result<PropertyFile, PropError> {
    Ok(crate::ronfile::from_str(text, path)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::{CheckOptions, prepare};

    fn model(symmetry: bool) -> Model {
        let o = CheckOptions {
            paths: vec![
                "automata/docking/stationary.ron".into(),
                "automata/docking/moving.ron".into(),
            ],
            movers: 2,
            symmetry,
            ..CheckOptions::default()
        };
        prepare(&o).unwrap().model
    }

    fn compile_str(text: &str, symmetry: bool) -> Result<Vec<CompiledProperty>, PropError> {
        let m = model(symmetry);
        let f = parse(text, Path::new("p.ron"))?;
        compile(&f, Path::new("p.ron"), &m, symmetry)
    }

    fn err(text: &str, symmetry: bool) -> String {
        compile_str(text, symmetry).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_bad_item() {
        let e = err(
            r#"(properties: [(name: "a", check: Invariant(InState(who: "m9", states: ["Join"])))])"#,
            false,
        );
        assert!(
            e.contains("`m9` is neither a bound variable nor a module"),
            "{e}"
        );
        let e = err(
            r#"(properties: [(name: "a", check: Invariant(ForAll(var: "m", role: "moving", pred: InState(who: "m", states: ["Joinn"]))))])"#,
            false,
        );
        assert!(e.contains("no state `Joinn`"), "{e}");
        let e = err(
            r#"(properties: [(name: "a", check: Invariant(ForAll(var: "m", role: "mover", pred: True)))])"#,
            false,
        );
        assert!(e.contains("unknown role `mover`"), "{e}");
        let e = err(
            r#"(properties: [(name: "a", check: Invariant(VarEq(who: "stationary", var: "docked", value: Int(3))))])"#,
            false,
        );
        assert!(e.contains("does not fit variable `docked`"), "{e}");
        let e = err(
            r#"(properties: [(name: "a", check: Invariant(True)), (name: "a", check: Invariant(True))])"#,
            false,
        );
        assert!(e.contains("duplicate property name"), "{e}");
        let e = err(
            r#"(properties: [(name: "a", chek: Invariant(True))])"#,
            false,
        );
        assert!(e.contains("p.ron:1:"), "{e}");
        // Naming one of several identical instances is refused under symmetry only.
        let t = r#"(properties: [(name: "a", check: Invariant(InState(who: "moving1", states: ["Join"])))])"#;
        assert!(compile_str(t, false).is_ok());
        assert!(err(t, true).contains("quantify over its role"));
    }

    #[test]
    fn quantifiers_expand_over_instances() {
        let c = compile_str(
            r#"(properties: [(name: "a", check: ForEach(var: "m", role: "moving", check: Reachable(InState(who: "m", states: ["Coord"]))))])"#,
            false,
        )
        .unwrap();
        assert_eq!(c[0].goals.len(), 2);
        assert_eq!(c[0].goals[0].0, "moving1");
        // Under symmetry: one goal, Exists over the members.
        let c = compile_str(
            r#"(properties: [(name: "a", check: ForEach(var: "m", role: "moving", check: Reachable(InState(who: "m", states: ["Coord"]))))])"#,
            true,
        )
        .unwrap();
        assert_eq!(c[0].goals.len(), 1);
        assert!(matches!(&c[0].goals[0].1, CompiledPredicate::Or(v) if v.len() == 2));
        // AtMost counts: in the initial state no mover is in Join.
        let m = model(false);
        let c = compile_str(
            r#"(properties: [(name: "a", check: Invariant(AtMost(n: 0, var: "m", role: "moving", pred: InState(who: "m", states: ["Indep"]))))])"#,
            false,
        )
        .unwrap();
        assert!(!c[0].goals[0].1.eval(&m, &m.initial()));
    }
}
