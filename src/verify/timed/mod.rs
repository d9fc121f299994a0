//! The timed check (`flotilla check --timed`): the protocol automata with dense time.
//!
//! Clocks for the running timers, the messages in flight (delivered within the network's
//! bound, or lost where the network is lossy) and the running manoeuvres (their duration
//! contracts, `manoeuvre::spec::DurationContract`); zones as difference-bound matrices
//! ([`dbm`]) with `Extra_M` extrapolation and inclusion, explored breadth-first
//! ([`zone_graph`]): exact for reachability and safety, shortest counterexamples in steps,
//! each step with its time interval ([`trace`]). [`protocol`] says what is modelled, and
//! `docs/model-checking.md` ("Timed check") what it proves for the shipped docking protocol.
//!
//! [`network`] states classic timed automata (Fischer, train–gate) on the same search;
//! [`discrete`] is the integer-clock oracle the zone verdicts are tested against.

pub mod dbm;
pub mod discrete;
pub mod network;
pub mod protocol;
pub mod system;
pub mod trace;
pub mod zone_graph;

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;

pub use protocol::{ProtocolTimed, TimedOptions};
pub use zone_graph::{ZoneGraph, ZoneLimits, explore};

use super::counterexample::describe_state;
use super::error::Limit;
use super::model::{Label, Model};
use super::props::{CheckSpec, PropError, PropertyFile, compile_predicate};
use super::{CexStep, CheckOptions, Counterexample, Verdict, VerifyError, module_name};
use crate::manoeuvre::ManoeuvreLibrary;
use crate::protocol::trace::{Replay, ReplayStep};
use protocol::{GoalDef, WithinGoal};

/// What a timed property is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TimedKind {
    /// Built-in: no reachable symbolic state without successor (and not final).
    DeadlockFreedom,
    /// Declared `Invariant`.
    Invariant,
    /// Declared `Reachable`.
    Reachable,
    /// Declared `Within`.
    Within,
    /// Declared `NoSpuriousTimeout`.
    NoSpuriousTimeout,
    /// Declared `AlwaysReachable`: not checked by the timed search.
    NotChecked,
}

/// One step of a timed counterexample.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimedStep {
    /// The step (as the untimed check reports it).
    pub step: CexStep,
    /// Earliest time of the step (s from the start) in a run along these steps that still
    /// reaches the violation.
    pub earliest_s: f64,
    /// Latest such time (`None`: unbounded).
    pub latest_s: Option<f64>,
    /// Its time in one such concrete run.
    pub at_s: Option<f64>,
    /// The manoeuvre the moving module runs after the step (`None`: none tracked).
    pub manoeuvre: Option<String>,
}

/// A timed counterexample (or witness).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimedTrace {
    /// The steps.
    pub steps: Vec<TimedStep>,
    /// For a bounded response: the time by which the response is overdue, `[earliest,
    /// latest]` after which the monitor has waited longer than its bound.
    pub overdue: Option<(f64, Option<f64>)>,
    /// The last state, readable.
    pub last_state: Vec<String>,
    /// The same run for the engine and the closed loop: the replay's `t_s` are the concrete
    /// times.
    pub replay: Replay,
}

impl TimedTrace {
    /// The untimed form (for the message-sequence chart and the step printers).
    pub fn counterexample(&self) -> Counterexample {
        Counterexample {
            steps: self.steps.iter().map(|s| s.step.clone()).collect(),
            last_state: self.last_state.clone(),
            replay: self.replay.clone(),
        }
    }
}

/// The verdict on one timed property.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimedProperty {
    /// Name.
    pub name: String,
    /// Kind.
    pub kind: TimedKind,
    /// Verdict.
    pub verdict: Verdict,
    /// `verdict == Holds`.
    pub holds: bool,
    /// Explanation.
    pub message: String,
    /// Counterexample or witness.
    pub trace: Option<TimedTrace>,
}

/// A manoeuvre's contract as the check used it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ContractUsed {
    /// Spec name.
    pub manoeuvre: String,
    /// `min_s` (s).
    pub min_s: f64,
    /// `max_s` (s).
    pub max_s: f64,
}

/// The report of a timed check.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimedReport {
    /// `module: automaton`.
    pub instances: Vec<String>,
    /// Delivery bound used: `[latency, latency + jitter]` (s).
    pub delivery_s: (f64, f64),
    /// Time unit of the zones (s).
    pub resolution_s: f64,
    /// The contracts of the manoeuvres (those declaring one).
    pub contracts: Vec<ContractUsed>,
    /// Clocks of the network.
    pub clocks: usize,
    /// Symbolic states stored.
    pub zones: u64,
    /// Successor zones computed.
    pub transitions: u64,
    /// BFS depth.
    pub depth: u32,
    /// Why the search stopped early.
    pub stopped: Option<String>,
    /// Wall time (s).
    pub wall_s: f64,
    /// Bytes held by the zones.
    pub zone_bytes: u64,
    /// Properties.
    pub properties: Vec<TimedProperty>,
    /// Overall outcome.
    pub outcome: super::Outcome,
}

impl TimedReport {
    /// The process exit status (as the untimed check's).
    pub fn exit_code(&self) -> u8 {
        self.outcome.exit_code()
    }
}

struct PropGoals {
    name: String,
    kind: TimedKind,
    goals: Vec<(String, usize)>,
}

struct Compiler<'a> {
    m: &'a Model,
    path: &'a Path,
    name: &'a str,
    goals: Vec<GoalDef>,
    withins: Vec<WithinGoal>,
    res: f64,
}

impl Compiler<'_> {
    fn err(&self, message: String) -> VerifyError {
        PropError::Invalid {
            path: self.path.to_path_buf(),
            property: self.name.to_string(),
            message,
        }
        .into()
    }

    fn instances_of(&self, role: &str) -> Result<Vec<u8>, VerifyError> {
        let v: Vec<u8> = (0..self.m.n_inst as u8)
            .filter(|&i| self.m.sys.automaton(i as usize).roles[0] == role)
            .collect();
        if v.is_empty() {
            return Err(self.err(format!("unknown role `{role}`")));
        }
        Ok(v)
    }

    fn check(
        &mut self,
        env: &mut Vec<(String, u8)>,
        c: &CheckSpec,
        label: String,
        out: &mut Vec<(TimedKind, String, usize)>,
    ) -> Result<(), VerifyError> {
        let pred = |s: &Self, env: &[(String, u8)], p| {
            compile_predicate(s.m, s.path, s.name, env, p).map_err(VerifyError::from)
        };
        match c {
            CheckSpec::Invariant(p) => {
                let q = pred(self, env, p)?;
                self.goals.push(GoalDef::Invariant(q));
                out.push((TimedKind::Invariant, label, self.goals.len() - 1));
            }
            CheckSpec::Reachable(p) => {
                let q = pred(self, env, p)?;
                self.goals.push(GoalDef::Reach(q));
                out.push((TimedKind::Reachable, label, self.goals.len() - 1));
            }
            CheckSpec::AlwaysReachable(_) => {
                out.push((TimedKind::NotChecked, label, usize::MAX));
            }
            CheckSpec::Within { s, from, reach } => {
                let within = protocol::units("Within.s", *s, self.res)?;
                let from = pred(self, env, from)?;
                let reach = pred(self, env, reach)?;
                self.withins.push(WithinGoal {
                    within,
                    from,
                    reach,
                });
                self.goals.push(GoalDef::Within(self.withins.len() - 1));
                out.push((TimedKind::Within, label, self.goals.len() - 1));
            }
            CheckSpec::NoSpuriousTimeout { role, timer } => {
                for i in self.instances_of(role)? {
                    let a = self.m.sys.automaton(i as usize);
                    let t = a.timer_id(timer).ok_or_else(|| {
                        self.err(format!("automaton `{}` has no timer `{timer}`", a.name))
                    })?;
                    self.goals.push(GoalDef::Spurious { inst: i, timer: t });
                    let l = module_name(self.m, i as usize);
                    let l = if label.is_empty() {
                        l
                    } else {
                        format!("{label},{l}")
                    };
                    out.push((TimedKind::NoSpuriousTimeout, l, self.goals.len() - 1));
                }
            }
            CheckSpec::ForEach { var, role, check } => {
                for i in self.instances_of(role)? {
                    env.push((var.clone(), i));
                    let mname = module_name(self.m, i as usize);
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
        Ok(())
    }
}

/// The compiled timed properties: each property's goals, every goal, the bounded responses.
type Compiled = (Vec<PropGoals>, Vec<GoalDef>, Vec<WithinGoal>);

fn compile_all(
    m: &Model,
    files: &[(PathBuf, PropertyFile)],
    res: f64,
) -> Result<Compiled, VerifyError> {
    let mut props: Vec<PropGoals> = vec![];
    let mut goals = vec![];
    let mut withins = vec![];
    for (path, f) in files {
        for p in &f.properties {
            let mut c = Compiler {
                m,
                path,
                name: &p.name,
                goals: std::mem::take(&mut goals),
                withins: std::mem::take(&mut withins),
                res,
            };
            if p.name.is_empty() || props.iter().any(|q| q.name == p.name) {
                return Err(c.err("empty or duplicate property name".into()));
            }
            let mut out = vec![];
            let r = c.check(&mut vec![], &p.check, String::new(), &mut out);
            goals = c.goals;
            withins = c.withins;
            r?;
            let kind = out.first().map(|g| g.0).unwrap_or(TimedKind::Invariant);
            props.push(PropGoals {
                name: p.name.clone(),
                kind,
                goals: out.into_iter().map(|g| (g.1, g.2)).collect(),
            });
        }
    }
    Ok((props, goals, withins))
}

/// Everything a timed check needs, loaded and built (for a run, a replay, an oracle).
pub struct TimedPrepared {
    /// The untimed model.
    pub model: Model,
    /// The manoeuvre library with the contracts (if a folder was found).
    pub library: Option<ManoeuvreLibrary>,
    props: Vec<PropGoals>,
    goals: Vec<GoalDef>,
    withins: Vec<WithinGoal>,
    opts: TimedOptions,
}

impl TimedPrepared {
    /// The timed network.
    pub fn system(&self) -> Result<ProtocolTimed<'_>, VerifyError> {
        ProtocolTimed::new(
            &self.model,
            &self.opts,
            self.library.as_ref(),
            self.goals.clone(),
            self.withins.clone(),
        )
    }

    /// The goals of each property: (property, label, goal index).
    pub fn goal_names(&self) -> Vec<(String, String, usize)> {
        self.props
            .iter()
            .flat_map(|p| p.goals.iter().map(|g| (p.name.clone(), g.0.clone(), g.1)))
            .collect()
    }
}

/// Load and build a timed check. Symmetry, value symmetry, bitstate search and
/// partial-order reduction are refused (their arguments are for the untimed graph).
pub fn prepare_timed(opts: &CheckOptions, t: &TimedOptions) -> Result<TimedPrepared, VerifyError> {
    let refuse = |what: &str| Err(Limit::Timed(format!("{what} is not supported")).into());
    if opts.symmetry || opts.value_symmetry {
        return refuse("symmetry reduction");
    }
    if opts.bitstate.is_some() {
        return refuse("a bitstate search");
    }
    if opts.por {
        return refuse("partial-order reduction");
    }
    let (model, propf) = super::prepare_model(opts)?;
    let files = super::load_properties(&propf)?;
    let (props, goals, withins) = compile_all(&model, &files, t.resolution_s)?;
    let mut t = t.clone();
    if t.manoeuvre_dir.is_none() {
        t.manoeuvre_dir = opts
            .manoeuvre_dir
            .clone()
            .or_else(|| protocol::manoeuvre_dir(&t, &opts.paths));
    }
    let library = match &t.manoeuvre_dir {
        Some(d) => Some(
            ManoeuvreLibrary::load_dir(d)
                .map_err(|e| Limit::Timed(format!("manoeuvre folder {}: {e}", d.display())))?,
        ),
        None => None,
    };
    Ok(TimedPrepared {
        model,
        library,
        props,
        goals,
        withins,
        opts: t,
    })
}

/// Run the timed check (`flotilla check --timed`).
pub fn run_timed_check(opts: &CheckOptions, t: &TimedOptions) -> Result<TimedReport, VerifyError> {
    let p = prepare_timed(opts, t)?;
    check_timed(
        &p,
        ZoneLimits {
            max_states: opts.max_states,
            max_seconds: opts.max_seconds,
            threads: opts.threads,
        },
    )
}

fn secs(u: i64, res: f64) -> f64 {
    // rounded to the resolution's decimals, so 0.1 + 0.02 prints as 0.12
    let x = u as f64 * res;
    (x * 1e6).round() / 1e6
}

/// Build the timed trace to symbolic state `id` (`goal`: the goal it hit, for the time of
/// a bounded response's overdue point).
pub fn timed_trace(
    sys: &ProtocolTimed<'_>,
    g: &ZoneGraph<Box<[u8]>, Label>,
    id: u32,
    goal: Option<usize>,
) -> Result<TimedTrace, VerifyError> {
    let m = sys.m;
    let atoms = goal.and_then(|k| sys.goal_atoms(k));
    let times = trace::step_times(sys, g, id, atoms.as_deref())?;
    let path = g.path(id);
    let mut steps = vec![];
    let mut replay = Replay::default();
    for (k, w) in path.windows(2).enumerate() {
        let (a0, a1) = (
            sys.decode(&g.states[w[0] as usize]),
            sys.decode(&g.states[w[1] as usize]),
        );
        let l = g.labels[w[1] as usize].ok_or(super::Internal::Counterexample(k + 1))?;
        let tm = times[k];
        let at_s = tm.at.map(|x| secs(x, sys.res));
        let (step, replayed) = super::counterexample::path_step(m, &l, &a0.s, &a1.s);
        if let Some(trigger) = replayed {
            replay.steps.push(ReplayStep {
                t_s: at_s.unwrap_or(secs(tm.earliest, sys.res)),
                module: step.module.clone(),
                trigger,
            });
        }
        let i = l.inst as usize;
        steps.push(TimedStep {
            step,
            earliest_s: secs(tm.earliest, sys.res),
            latest_s: tm.latest.map(|x| secs(x, sys.res)),
            at_s,
            manoeuvre: sys.running(&a1, i).map(String::from),
        });
    }
    let overdue = atoms.map(|_| {
        let tm = times[times.len() - 1];
        (
            secs(tm.earliest, sys.res),
            tm.latest.map(|x| secs(x, sys.res)),
        )
    });
    let last = sys.decode(&g.states[id as usize]);
    Ok(TimedTrace {
        steps,
        overdue,
        last_state: describe_state(m, &last.s),
        replay,
    })
}

/// Run a prepared timed check.
pub fn check_timed(p: &TimedPrepared, limits: ZoneLimits) -> Result<TimedReport, VerifyError> {
    let sys = p.system()?;
    let g = explore(&sys, limits)?;
    let v = TimedVerdicts::of(&sys, &g);
    let mut properties = vec![v.deadlock_freedom()?];
    for q in &p.props {
        properties.push(v.property(q)?);
    }
    Ok(timed_report(p, &sys, &g, properties))
}

/// A timed property's result.
fn timed_property(
    name: &str,
    kind: TimedKind,
    verdict: Verdict,
    message: String,
    trace: Option<TimedTrace>,
) -> TimedProperty {
    TimedProperty {
        name: name.into(),
        kind,
        holds: verdict == Verdict::Holds,
        verdict,
        message,
        trace,
    }
}

/// The verdicts of one zone-graph exploration.
struct TimedVerdicts<'r, 's> {
    sys: &'r ProtocolTimed<'s>,
    g: &'r ZoneGraph<Box<[u8]>, Label>,
    /// Every reachable symbolic state was explored.
    complete: bool,
    /// The states covered, for an inconclusive verdict.
    scope: String,
}

impl<'r, 's> TimedVerdicts<'r, 's> {
    fn of(sys: &'r ProtocolTimed<'s>, g: &'r ZoneGraph<Box<[u8]>, Label>) -> Self {
        let complete = g.stopped.is_none();
        let scope = format!(
            "in the first {} symbolic states, depth {}",
            g.states.len(),
            g.depth
        );
        TimedVerdicts {
            sys,
            g,
            complete,
            scope,
        }
    }

    /// The built-in `deadlock_freedom` property.
    fn deadlock_freedom(&self) -> Result<TimedProperty, VerifyError> {
        let scope = &self.scope;
        Ok(match (self.g.deadlock, self.complete) {
            (Some(id), _) => timed_property(
                "deadlock_freedom",
                TimedKind::DeadlockFreedom,
                Verdict::Violated,
                "a reachable symbolic state has no successor and is not final".into(),
                Some(timed_trace(self.sys, self.g, id, None)?),
            ),
            (None, true) => timed_property(
                "deadlock_freedom",
                TimedKind::DeadlockFreedom,
                Verdict::Holds,
                "every reachable symbolic state has a successor or is final".into(),
                None,
            ),
            (None, false) => timed_property(
                "deadlock_freedom",
                TimedKind::DeadlockFreedom,
                Verdict::Inconclusive,
                format!("no deadlock {scope}"),
                None,
            ),
        })
    }

    /// Property `q` of the property files: its goals in order, up to the first decided one.
    fn property(&self, q: &PropGoals) -> Result<TimedProperty, VerifyError> {
        let (sys, g, complete, scope) = (self.sys, self.g, self.complete, &self.scope);
        let at = |l: &str| {
            if l.is_empty() {
                String::new()
            } else {
                format!(" [{l}]")
            }
        };
        let mut verdict = Verdict::Holds;
        let mut message = String::new();
        let mut trace = None;
        if q.kind == TimedKind::NotChecked {
            return Ok(timed_property(
                &q.name,
                q.kind,
                Verdict::Inconclusive,
                "AlwaysReachable is not checked by --timed (run the untimed check)".into(),
                None,
            ));
        }
        for (label, gi) in &q.goals {
            let f = g.found[*gi];
            match (q.kind, f) {
                (TimedKind::Reachable, Some(id))
                    if trace.is_none() && verdict == Verdict::Holds =>
                {
                    message = "reachable; the trace is a shortest witness".into();
                    trace = Some(timed_trace(sys, g, id, None)?);
                }
                (TimedKind::Reachable, Some(_)) => {}
                (TimedKind::Reachable, None) if complete => {
                    verdict = Verdict::Violated;
                    message = format!("no reachable state satisfies the goal{}", at(label));
                    trace = None;
                    break;
                }
                (TimedKind::Reachable, None) => {
                    verdict = Verdict::Inconclusive;
                    message = format!("no witness{} {scope}", at(label));
                }
                (_, Some(id)) => {
                    verdict = Verdict::Violated;
                    message = match q.kind {
                        TimedKind::Within => format!(
                            "violated{}: on a nominal run the response is overdue after the last step",
                            at(label)
                        ),
                        TimedKind::NoSpuriousTimeout => format!(
                            "violated{}: the timer expires in the last step of a nominal run",
                            at(label)
                        ),
                        _ => format!("violated{} in the last state of the trace", at(label)),
                    };
                    trace = Some(timed_trace(sys, g, id, Some(*gi))?);
                    break;
                }
                (_, None) if !complete => {
                    verdict = Verdict::Inconclusive;
                    message = format!("no violation {scope}");
                }
                _ => {}
            }
        }
        if verdict == Verdict::Holds && message.is_empty() {
            message = match q.kind {
                TimedKind::Within => "holds on every nominal run".into(),
                TimedKind::NoSpuriousTimeout => "never expires on a nominal run".into(),
                _ => "holds in every reachable state".into(),
            };
        }
        Ok(timed_property(&q.name, q.kind, verdict, message, trace))
    }
}

/// The report of zone graph `g` of `sys` with its `properties`.
fn timed_report(
    p: &TimedPrepared,
    sys: &ProtocolTimed<'_>,
    g: &ZoneGraph<Box<[u8]>, Label>,
    properties: Vec<TimedProperty>,
) -> TimedReport {
    let outcome = if properties.iter().any(|p| p.verdict == Verdict::Violated) {
        super::Outcome::Violated
    } else if properties
        .iter()
        .any(|p| p.verdict == Verdict::Inconclusive)
    {
        super::Outcome::Inconclusive
    } else {
        super::Outcome::Verified
    };
    let contracts = sys
        .mans
        .iter()
        .filter_map(|x| {
            x.contract.map(|(lo, hi)| ContractUsed {
                manoeuvre: x.name.clone(),
                min_s: secs(lo as i64, sys.res),
                max_s: secs(hi as i64, sys.res),
            })
        })
        .collect();
    TimedReport {
        instances: (0..p.model.n_inst)
            .map(|i| {
                format!(
                    "{}: {}",
                    module_name(&p.model, i),
                    p.model.sys.automaton(i).name
                )
            })
            .collect(),
        delivery_s: (p.opts.latency_s, p.opts.latency_s + p.opts.jitter_s),
        resolution_s: p.opts.resolution_s,
        contracts,
        clocks: sys.clocks_count(),
        zones: g.states.len() as u64,
        transitions: g.transitions,
        depth: g.depth,
        stopped: g.stopped.clone(),
        wall_s: g.wall_s,
        zone_bytes: g.zone_bytes as u64,
        properties,
        outcome,
    }
}

fn fmt_t(x: Option<f64>) -> String {
    x.map(|v| format!("{v}")).unwrap_or_else(|| "∞".into())
}

impl fmt::Display for TimedTrace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let text = self.counterexample().to_string();
        let mut lines = text.lines();
        for s in &self.steps {
            let line = lines.next().unwrap_or("");
            let at = s.at_s.map(|a| format!(", e.g. {a}")).unwrap_or_default();
            let man = s
                .manoeuvre
                .as_ref()
                .map(|m| format!(" [{} runs {m}]", s.step.module))
                .unwrap_or_default();
            writeln!(
                f,
                "{line}\n        at [{}, {}] s{at}{man}",
                s.earliest_s,
                fmt_t(s.latest_s)
            )?;
        }
        if let Some((lo, hi)) = self.overdue {
            writeln!(
                f,
                "  then time passes: the response is overdue from [{lo}, {}] s",
                fmt_t(hi)
            )?;
        }
        for l in lines {
            writeln!(f, "{l}")?;
        }
        Ok(())
    }
}

impl fmt::Display for TimedReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "timed check (dense time, zones): {}",
            self.instances.join(", ")
        )?;
        writeln!(
            f,
            "delivery within [{}, {}] s; resolution {} s; {} clocks",
            self.delivery_s.0, self.delivery_s.1, self.resolution_s, self.clocks
        )?;
        for c in &self.contracts {
            writeln!(
                f,
                "contract {}: Complete within [{}, {}] s",
                c.manoeuvre, c.min_s, c.max_s
            )?;
        }
        writeln!(
            f,
            "{} symbolic states, {} transitions, depth {}, {:.2} s, {} KiB of zones",
            self.zones,
            self.transitions,
            self.depth,
            self.wall_s,
            self.zone_bytes / 1024
        )?;
        if let Some(s) = &self.stopped {
            writeln!(f, "stopped: {s}")?;
        }
        for p in &self.properties {
            let v = match p.verdict {
                Verdict::Holds => "PASS",
                Verdict::Violated => "FAIL",
                Verdict::Inconclusive => "UNKNOWN",
            };
            writeln!(f, "{v} {} ({:?}): {}", p.name, p.kind, p.message)?;
            if let Some(t) = &p.trace {
                write!(f, "{t}")?;
            }
        }
        Ok(())
    }
}
