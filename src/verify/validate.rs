//! What `flotilla validate` checks beyond one automaton: property files against the automata
//! given with them, and the supervisor's transition table against every automaton's commands.
//! Both need the checker's vocabulary (the property language of [`super::props`], the table
//! facts of [`super::commands`]), so they live here, above [`crate::protocol`], whose
//! validator checks one automaton alone ([`crate::protocol::validate`]) and whose loader finds
//! the files ([`crate::protocol::loader`]).

use super::commands::{Facts, analyse_automaton};
use super::props::{CheckSpec, PredicateSpec, PropertyFile, ValueSpec};
use crate::protocol::format::SupervisorKind;
use crate::protocol::loader::{LoadError, ManoeuvreNames, collect};
use crate::protocol::semantics::{Act, Compiled, CompiledTrigger, Dom, Locus, StateId};
use crate::protocol::validate::{
    Finding, Src2, ValidationReport, find_token, offset_of, read_error, validate_file, validate_str,
};
use miette::{NamedSource, Severity};
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Validate files and folders by kind: automata (every `*.ron` that is not a property file)
/// against `names`, then property files (`properties.ron`, `*.props.ron`)
/// against the names of the automata given with them. Returns the number of files read and
/// every finding.
pub fn validate_paths(paths: &[PathBuf], names: &ManoeuvreNames) -> (usize, ValidationReport) {
    let mut all = ValidationReport::default();
    let mut autos = vec![];
    let mut props = vec![];
    for p in paths {
        match collect(std::slice::from_ref(p)) {
            Ok(f) => {
                autos.extend(f.automata);
                props.extend(f.properties);
            }
            Err(LoadError::Io { path, source }) => all.errors.push(read_error(&path, &source)),
            Err(_) => {}
        }
    }
    let m = names.as_strs();
    let mut compiled = vec![];
    for f in &autos {
        let (c, r) = validate_file(f, &m);
        if let Some((_, c)) = c {
            compiled.push(c);
        }
        all.errors.extend(r.errors);
        all.warnings.extend(r.warnings);
    }
    let automata_ok = all.errors.is_empty();
    for f in &props {
        match crate::ronfile::read_text(f) {
            Ok(text) => {
                if !automata_ok || compiled.is_empty() {
                    // Names cannot be checked without valid automata: syntax only.
                    let r = validate_properties_str(&text, f, &[]);
                    all.errors.extend(r.errors.into_iter().filter(|e| {
                        e.message.starts_with("invalid property file")
                            || e.message.contains("duplicate property")
                    }));
                    if compiled.is_empty() && automata_ok {
                        all.warnings.push(Finding {
                            severity: Severity::Warning,
                            message: "no automaton given with this property file: only its \
                                      syntax was checked"
                                .into(),
                            path: f.clone(),
                            line: 1,
                            col: 1,
                            label: "here".into(),
                            help: Some("pass the automata's folder or files too".into()),
                            src: NamedSource::new(f.display().to_string(), text.clone()),
                            span: (0, 0).into(),
                        });
                    }
                } else {
                    let r = validate_properties_str(&text, f, &compiled);
                    all.errors.extend(r.errors);
                    all.warnings.extend(r.warnings);
                }
            }
            Err(e) => all.errors.push(read_error(f, &e)),
        }
    }
    (autos.len() + props.len(), all)
}

/// [`validate_paths`], plus the supervisor's transition table against every automaton that
/// compiled ([`command_findings`], warnings).
pub fn validate_paths_with_table(
    paths: &[PathBuf],
    names: &ManoeuvreNames,
    facts: &Facts,
) -> (usize, ValidationReport) {
    let (n, mut all) = validate_paths(paths, names);
    let m = names.as_strs();
    for p in paths {
        let Ok(f) = collect(std::slice::from_ref(p)) else {
            continue;
        };
        for f in &f.automata {
            let Ok(text) = crate::ronfile::read_text(f) else {
                continue;
            };
            if let (Some((_, c)), _) = validate_str(&text, f, &m) {
                all.warnings.extend(command_findings(&text, f, &c, facts));
            }
        }
    }
    (n, all)
}

// Property files, validated against the automata's names.

/// Validate a property file's text against `automata` (names only, no model is built): RON
/// syntax and unknown fields; unknown role, state, variable, symbol or peer slot; a `who` that
/// is neither a bound variable nor a module of the default system (`<role>` for a role without
/// peer slots, `<role><k>` for a replicated one); duplicate or built-in property names. Every
/// finding has a span (the offending name inside its property).
pub fn validate_properties_str(text: &str, path: &Path, automata: &[Compiled]) -> ValidationReport {
    let mut report = ValidationReport::default();
    let src = Src2::new(text, path);
    let file: PropertyFile = match crate::ronfile::options().from_str(text) {
        Ok(f) => f,
        Err(e) => {
            let s = offset_of(text, e.span.start.line, e.span.start.col);
            let t = offset_of(text, e.span.end.line, e.span.end.col)
                .max(s + 1)
                .min(text.len());
            report.push(src.finding(
                Severity::Error,
                format!("invalid property file: {}", e.code),
                s..t.max(s),
                "here",
                None,
            ));
            return report;
        }
    };
    // Each property's text: from its name literal to the next property's.
    let mut starts = vec![];
    let mut from = 0;
    for p in &file.properties {
        let q = format!("\"{}\"", p.name);
        let at = text[from..]
            .find(&q)
            .map(|x| from + x)
            .unwrap_or(from.min(text.len()));
        starts.push(at);
        from = (at + q.len()).min(text.len());
    }
    let mut seen: Vec<&str> = vec![];
    for (k, p) in file.properties.iter().enumerate() {
        let within = starts[k]..starts.get(k + 1).copied().unwrap_or(text.len());
        let mut cx = PropCx {
            automata,
            src: &src,
            within,
            prop: &p.name,
            env: vec![],
            report: &mut report,
        };
        if p.name.is_empty() {
            cx.error("empty property name".into(), None);
        } else if seen.contains(&p.name.as_str())
            || ["deadlock_freedom", "recoverability"].contains(&p.name.as_str())
        {
            cx.error(
                format!(
                    "duplicate property name `{}` (or a built-in's name)",
                    p.name
                ),
                Some(&p.name),
            );
        }
        seen.push(&p.name);
        cx.check(&p.check);
    }
    report
}

struct PropCx<'a, 'r> {
    automata: &'a [Compiled],
    src: &'a Src2<'a>,
    within: Range<usize>,
    prop: &'a str,
    env: Vec<(String, usize)>,
    report: &'r mut ValidationReport,
}

impl PropCx<'_, '_> {
    fn error(&mut self, message: String, token: Option<&str>) {
        let r = token
            .and_then(|t| find_token(self.src.text, self.within.clone(), t))
            .unwrap_or_else(|| {
                let s = self.within.start.min(self.src.text.len());
                s..(s + 1).min(self.src.text.len()).max(s)
            });
        let label = token
            .map(|t| format!("`{t}`"))
            .unwrap_or_else(|| "here".into());
        let f = self.src.finding(
            Severity::Error,
            format!("property `{}`: {message}", self.prop),
            r,
            &label,
            None,
        );
        self.report.push(f);
    }

    fn role(&mut self, role: &str) -> Option<usize> {
        let i = self.automata.iter().position(|a| a.roles[0] == role);
        if i.is_none() {
            let known: Vec<&str> = self.automata.iter().map(|a| a.roles[0].as_str()).collect();
            self.error(
                format!("unknown role `{role}` (roles: {})", known.join(", ")),
                Some(role),
            );
        }
        i
    }

    fn who(&mut self, who: &str) -> Option<usize> {
        if let Some((_, a)) = self.env.iter().rev().find(|(v, _)| v == who) {
            return Some(*a);
        }
        let found = self.automata.iter().position(|a| {
            // The checker names the instances of a role `<role>` (one instance of a role
            // without peer slots) or `<role>1`, `<role>2`, ... (replicated roles).
            let r = &a.roles[0];
            (who == r && a.peers.is_empty())
                || (who.len() > r.len()
                    && who.starts_with(r.as_str())
                    && who[r.len()..].bytes().all(|b| b.is_ascii_digit()))
        });
        if found.is_none() {
            let bound: Vec<&str> = self.env.iter().map(|(v, _)| v.as_str()).collect();
            self.error(
                format!(
                    "`{who}` is neither a bound variable ({}) nor a module of a role",
                    if bound.is_empty() {
                        "none in scope".to_string()
                    } else {
                        bound.join(", ")
                    }
                ),
                Some(who),
            );
        }
        found
    }

    fn check(&mut self, c: &CheckSpec) {
        match c {
            CheckSpec::Invariant(p) | CheckSpec::Reachable(p) | CheckSpec::AlwaysReachable(p) => {
                self.pred(p)
            }
            CheckSpec::ForEach { var, role, check } => {
                if let Some(a) = self.role(role) {
                    self.env.push((var.clone(), a));
                    self.check(check);
                    self.env.pop();
                }
            }
            // timed checks (`flotilla check --timed`)
            CheckSpec::Within { from, reach, .. } => {
                self.pred(from);
                self.pred(reach);
            }
            CheckSpec::NoSpuriousTimeout { role, .. } => {
                self.role(role);
            }
        }
    }

    fn pred(&mut self, p: &PredicateSpec) {
        match p {
            PredicateSpec::True
            | PredicateSpec::False
            | PredicateSpec::ChannelsEmpty
            | PredicateSpec::Home => {}
            PredicateSpec::InState { who, states } => {
                if states.is_empty() {
                    self.error(format!("InState of `{who}` lists no state"), Some(who));
                }
                if let Some(a) = self.who(who) {
                    let a = &self.automata[a];
                    for s in states {
                        if a.state_id(s).is_none() {
                            let msg = format!(
                                "automaton `{}` has no state `{s}` (states: {})",
                                a.name,
                                a.states.join(", ")
                            );
                            self.error(msg, Some(s));
                        }
                    }
                }
            }
            PredicateSpec::VarEq { who, var, value } => {
                let Some(ai) = self.who(who) else { return };
                let a = &self.automata[ai];
                let Some(v) = a.vars.iter().find(|v| &v.name == var) else {
                    let names: Vec<&str> = a.vars.iter().map(|v| v.name.as_str()).collect();
                    let msg = format!(
                        "automaton `{}` has no variable `{var}` (variables: {})",
                        a.name,
                        names.join(", ")
                    );
                    self.error(msg, Some(var));
                    return;
                };
                let dom = v.dom.clone();
                let ok = match (&dom, value) {
                    (Dom::Bool, ValueSpec::Bool(_)) => true,
                    (Dom::Range(lo, hi), ValueSpec::Int(x)) => x >= lo && x <= hi,
                    (Dom::Enum(syms), ValueSpec::Sym(s)) => syms.contains(s),
                    (Dom::Peer(_), ValueSpec::Nobody) => true,
                    (Dom::Peer(_), ValueSpec::Module(w)) => {
                        self.who(w);
                        true
                    }
                    _ => false,
                };
                if !ok {
                    self.error(
                        format!("value {value:?} does not fit variable `{var}` of domain {dom:?}"),
                        Some(var),
                    );
                }
            }
            PredicateSpec::PeerIs { who, slot, peer } => {
                if let Some(ai) = self.who(who) {
                    let a = &self.automata[ai];
                    if !a.peers.iter().any(|p| &p.0 == slot) {
                        let msg = format!("automaton `{}` has no peer slot `{slot}`", a.name);
                        self.error(msg, Some(slot));
                    }
                }
                self.who(peer);
            }
            PredicateSpec::AtMost {
                var, role, pred, ..
            }
            | PredicateSpec::AtLeast {
                var, role, pred, ..
            }
            | PredicateSpec::ForAll { var, role, pred }
            | PredicateSpec::Exists { var, role, pred } => {
                if let Some(a) = self.role(role) {
                    self.env.push((var.clone(), a));
                    self.pred(pred);
                    self.env.pop();
                }
            }
            PredicateSpec::And(v) | PredicateSpec::Or(v) => {
                for p in v {
                    self.pred(p);
                }
            }
            PredicateSpec::Not(p) => self.pred(p),
            PredicateSpec::Implies(a, b) => {
                self.pred(a);
                self.pred(b);
            }
        }
    }
}

/// The supervisor's transition table against one automaton's commands (warnings; see
/// [`super::commands`]): a command refused whenever it is issued (every manoeuvre
/// that can run then is one the table refuses it from), and a command that can be refused
/// (pre-conditions, or the table from some manoeuvre) while the state it enters ignores the
/// `Refused` event, so the automaton would stay there claiming a manoeuvre the vessel is not
/// running.
pub fn command_findings(text: &str, path: &Path, c: &Compiled, facts: &Facts) -> Vec<Finding> {
    let src = Src2::new(text, path);
    let (verdicts, _) = analyse_automaton(facts, c);
    let mut out = vec![];
    for v in verdicts {
        let t = &c.transitions[v.transition as usize];
        let Some(&Act::Command { manoeuvre, .. }) = t.actions.get(v.action) else {
            continue;
        };
        let name = &c.manoeuvres[manoeuvre.index()];
        let Some(x) = facts.specs.iter().position(|s| &s.name == name) else {
            continue;
        };
        let spec = &facts.specs[x];
        let from: Vec<&str> = t
            .from
            .iter()
            .map(|&s| c.states[s.index()].as_str())
            .collect();
        let dest = t.to.map(|d| c.states[d.index()].as_str());
        let dest_name = dest.unwrap_or("(the same state)");
        let handles = |state: StateId| {
            c.by_state[state.index()].iter().any(|&ti| {
                matches!(c.transitions[ti as usize].trigger,
                    CompiledTrigger::Supervisor { kind: SupervisorKind::Refused, manoeuvre: m }
                        if m.is_none_or(|m| c.manoeuvres[m.index()] == *name))
            })
        };
        let handled = t.from.iter().all(|&s| handles(t.to.unwrap_or(s)));
        let running = |list: &[u8]| {
            list.iter()
                .map(|&k| format!("`{}`", facts.specs[k as usize].name))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let r = src.range(
            &Locus::Item("transitions", v.transition as usize),
            Some(name.as_str()),
        );
        if !v.running.is_empty() && v.refused_from.len() == v.running.len() {
            let kinds: Vec<String> = v
                .refused_from
                .iter()
                .map(|&k| {
                    format!(
                        "{} -> {}",
                        facts.specs[k as usize].kind.name(),
                        spec.kind.name()
                    )
                })
                .collect();
            out.push(src.finding(
                Severity::Warning,
                format!(
                    "transition #{} (from {}) commands `{name}`, which the supervisor always \
                     refuses here: the manoeuvre running then is {}, and {} by command is not \
                     in the transition table",
                    v.transition,
                    from.join(", "),
                    running(&v.refused_from),
                    kinds.join(", ")
                ),
                r,
                "always refused",
                Some(
                    "see the table with `flotilla dot --manoeuvres`; command a manoeuvre it allows \
                     first (e.g. `coordinated_dp` before `rotate_into_wind`), or handle \
                     Supervisor(event: Refused)"
                        .into(),
                ),
            ));
        } else if !handled && (spec.refusable || !v.refused_from.is_empty()) {
            let why = if !v.refused_from.is_empty() {
                format!(
                    "the transition table refuses it while {} runs",
                    running(&v.refused_from)
                )
            } else {
                "its pre-conditions can fail".to_string()
            };
            out.push(src.finding(
                Severity::Warning,
                format!(
                    "transition #{} (from {}) commands `{name}` and enters `{dest_name}`, which \
                     ignores a refusal ({why}): the automaton would stay in `{dest_name}` while \
                     the vessel keeps its previous manoeuvre",
                    v.transition,
                    from.join(", ")
                ),
                r,
                "may be refused",
                Some(format!(
                    "add a transition from `{dest_name}` on Supervisor(event: Refused, \
                     manoeuvre: \"{name}\")"
                )),
            ));
        }
    }
    out
}
