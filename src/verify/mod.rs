//! Explicit-state model checking of the protocol automata with petgraph.
//!
//! The checker explores the *same* compiled automata the simulator runs
//! ([`crate::protocol::semantics`]), bound into a system of one instance per role (the roles
//! whose automaton declares peer slots, the "movers", replicated K times), connected by bounded
//! FIFO channels that may lose or duplicate messages. See `docs/model-checking.md` for the state
//! space, the abstractions, the property language and how to read a counterexample.
//!
//! Entry points: [`run_check`] (the `flotilla check` command), [`automaton_dot`] and
//! [`reachable_dot`] (the `flotilla dot` command), [`validate::validate_paths_with_table`]
//! (the `flotilla validate` command).

pub mod commands;
pub mod explore;
pub mod model;
pub mod packed;
pub mod props;
pub mod timed;
pub mod validate;

mod counterexample;
mod dot;
mod error;
mod options;
mod por;
mod report;

pub use counterexample::{CexStep, Counterexample, DUPLICATE_COPY, SentStep, describe_state};
pub use dot::{DOT_MAX_STATES, automaton_dot, reachable_dot};
pub use error::{InstancesProblem, Internal, Limit, VerifyError};
pub use explore::{Limits, Progress, Stop};
pub use options::{CheckOptions, SystemSpec, max_threads};
pub use report::{CheckReport, DeadLogic, Outcome, Por, PropertyKind, PropertyResult, Verdict};

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::protocol::loader::{self, ManoeuvreNames};
use crate::protocol::semantics::{Compiled, InstanceSpec, System};

use counterexample::counterexample;
use model::{Model, NetOptions};
use props::CheckKind;
use report::describe_transition;

/// Automata and property files found under `paths` (the one loader's
/// [`loader::collect`]).
pub fn collect_files(paths: &[PathBuf]) -> Result<(Vec<PathBuf>, Vec<PathBuf>), VerifyError> {
    let f = loader::collect(paths)?;
    Ok((f.automata, f.properties))
}

/// Load and validate automaton files against the manoeuvre names they may command (the
/// loader `flotilla run` uses: an automaton that runs also checks).
pub fn load_automata(
    files: &[PathBuf],
    names: &ManoeuvreNames,
) -> Result<Vec<Compiled>, VerifyError> {
    Ok(loader::load_files(files, names)?)
}

/// Bind automata into a checked system: automata with peer slots are replicated `movers`
/// times (modules `<role>1..K`), the others run once (module `<role>`); every peer slot is
/// bound to the single instance of its role.
pub fn build_system(automata: Vec<Compiled>, movers: usize) -> Result<System, VerifyError> {
    build_system_replicated(automata, movers, &[])
}

/// [`build_system`] with per-role counts: a role named in `replicate` runs that many times
/// (modules `<role>1..K`; `<role>` when K = 1 and the role declares no peer slot), the others
/// as in [`build_system`]. An unknown role or a zero count is an error.
pub fn build_system_replicated(
    automata: Vec<Compiled>,
    movers: usize,
    replicate: &[(String, usize)],
) -> Result<System, VerifyError> {
    if movers == 0 {
        return Err(VerifyError::Limit(Limit::NoMovers));
    }
    for (n, (r, k)) in replicate.iter().enumerate() {
        if replicate[..n].iter().any(|(q, _)| q == r) {
            return Err(VerifyError::Limit(Limit::ReplicateRepeated(r.clone())));
        }
        if *k > model::MAX_INST {
            return Err(VerifyError::Limit(Limit::ReplicateCount {
                role: r.clone(),
                count: *k,
            }));
        }
        if !automata.iter().any(|a| &a.roles[0] == r) {
            let known: Vec<&str> = automata.iter().map(|a| a.roles[0].as_str()).collect();
            return Err(VerifyError::Limit(Limit::UnknownRole {
                role: r.clone(),
                known: known.join(", "),
            }));
        }
        if *k == 0 {
            return Err(VerifyError::Limit(Limit::ZeroInstances(r.clone())));
        }
    }
    let mut modules: Vec<String> = vec![];
    let mut specs: Vec<(usize, String)> = vec![];
    for (ai, a) in automata.iter().enumerate() {
        let role = &a.roles[0];
        let count = replicate
            .iter()
            .rev()
            .find(|(r, _)| r == role)
            .map(|(_, k)| *k)
            .unwrap_or(if a.peers.is_empty() { 1 } else { movers });
        if count == 1 && a.peers.is_empty() {
            modules.push(role.clone());
            specs.push((ai, role.clone()));
        } else {
            for k in 1..=count {
                modules.push(format!("{role}{k}"));
                specs.push((ai, format!("{role}{k}")));
            }
        }
    }
    let mut insts = vec![];
    for (ai, module) in &specs {
        let a = &automata[*ai];
        let mut peers = std::collections::BTreeMap::new();
        for (slot, r) in &a.peers {
            let role = &a.roles[r.index()];
            let cands: Vec<&String> = specs
                .iter()
                .filter(|(aj, _)| &automata[*aj].roles[0] == role)
                .map(|(_, m)| m)
                .collect();
            if cands.len() != 1 {
                return Err(VerifyError::PeerSlot {
                    automaton: a.name.clone(),
                    slot: slot.clone(),
                    role: role.clone(),
                    found: cands.len(),
                });
            }
            peers.insert(slot.clone(), cands[0].clone());
        }
        let offsets = a
            .offset_params
            .iter()
            .map(|p| (p.clone(), [0.0; 3]))
            .collect();
        insts.push(InstanceSpec {
            module: module.clone(),
            automaton: a.name.clone(),
            peers,
            offsets,
        });
    }
    Ok(System::bind(automata, &modules, &insts)?)
}

/// Bind automata into a checked system from an explicit [`SystemSpec`] (`origin` names its
/// file in errors). Missing offset parameters are bound to zero.
pub fn build_system_from(
    automata: Vec<Compiled>,
    spec: &SystemSpec,
    origin: &Path,
) -> Result<System, VerifyError> {
    let err = |problem: InstancesProblem| VerifyError::Instances {
        path: origin.to_path_buf(),
        problem,
    };
    if spec.instances.is_empty() {
        return Err(err(InstancesProblem::Empty));
    }
    let mut modules: Vec<String> = vec![];
    let mut insts = vec![];
    for inst in &spec.instances {
        if modules.contains(&inst.module) {
            return Err(err(InstancesProblem::DuplicateModule(inst.module.clone())));
        }
        modules.push(inst.module.clone());
        let a = automata
            .iter()
            .find(|a| a.name == inst.automaton)
            .ok_or_else(|| {
                err(InstancesProblem::UnknownAutomaton {
                    module: inst.module.clone(),
                    automaton: inst.automaton.clone(),
                    loaded: automata.iter().map(|a| a.name.clone()).collect(),
                })
            })?;
        let mut i = inst.clone();
        for p in &a.offset_params {
            i.offsets.entry(p.clone()).or_insert([0.0; 3]);
        }
        insts.push(i);
    }
    System::bind(automata, &modules, &insts).map_err(|e| err(InstancesProblem::Bind(e)))
}

/// Load property files (concatenated).
pub fn load_properties(
    files: &[PathBuf],
) -> Result<Vec<(PathBuf, props::PropertyFile)>, VerifyError> {
    let mut out = vec![];
    for f in files {
        let text = crate::ronfile::read_text(f).map_err(|source| VerifyError::Io {
            path: f.clone(),
            source,
        })?;
        out.push((f.clone(), props::parse(&text, f)?));
    }
    Ok(out)
}

/// A prepared check: the model and the compiled properties.
pub struct Prepared {
    /// The model.
    pub model: Model,
    /// Declared properties.
    pub props: Vec<props::CompiledProperty>,
    /// The manoeuvre specs the automata command, for `commands_accepted`.
    pub facts: commands::Facts,
}

/// Load files and build the model and properties.
pub fn prepare(opts: &CheckOptions) -> Result<Prepared, VerifyError> {
    let (model, propf) = prepare_model(opts)?;
    prepare_properties(model, &propf, opts)
}

/// Load the automata and build the model; the property files found beside them.
pub fn prepare_model(opts: &CheckOptions) -> Result<(Model, Vec<PathBuf>), VerifyError> {
    let (autos, propf) = collect_files(&opts.paths)?;
    let names = ManoeuvreNames::from_dir(opts.manoeuvre_dir.as_deref())?;
    let automata = load_automata(&autos, &names)?;
    let sys = match &opts.instances {
        None if !opts.replicate.is_empty() => {
            build_system_replicated(automata, opts.movers, &opts.replicate)?
        }
        None => build_system(automata, opts.movers)?,
        Some(f) => {
            let spec: SystemSpec = crate::ronfile::load(f).map_err(|e| match e {
                crate::ronfile::RonError::Io { path, source } => VerifyError::Io { path, source },
                e => VerifyError::Instances {
                    path: f.clone(),
                    problem: InstancesProblem::Ron(e.to_string()),
                },
            })?;
            build_system_from(automata, &spec, f)?
        }
    };
    let model = Model::new(
        sys,
        NetOptions {
            capacity: opts.capacity,
            lossy: opts.lossy,
            duplicating: opts.duplicating,
            duplicate_filter: opts.duplicate_filter,
        },
        opts.symmetry,
    )?;
    let mut model = model;
    if opts.value_symmetry {
        model.value_symmetry()?;
    }
    Ok((model, propf))
}

fn prepare_properties(
    model: Model,
    propf: &[PathBuf],
    opts: &CheckOptions,
) -> Result<Prepared, VerifyError> {
    let facts = commands::Facts::load(
        opts.manoeuvre_dir.as_deref(),
        opts.initial_manoeuvre.as_deref(),
    )?;
    let mut cp = vec![];
    for (path, f) in load_properties(propf)? {
        let mut c = props::compile(&f, &path, &model, opts.symmetry)?;
        for p in &c {
            if cp
                .iter()
                .any(|q: &props::CompiledProperty| q.name == p.name)
            {
                return Err(props::PropError::Invalid {
                    path: path.clone(),
                    property: p.name.clone(),
                    message: "defined in two property files".into(),
                }
                .into());
            }
        }
        cp.append(&mut c);
    }
    if let Some(vs) = &model.values {
        for p in &cp {
            for (_, g) in &p.goals {
                let mut atoms = vec![];
                g.var_atoms(&mut atoms);
                if let Some(&(i, v)) = atoms.iter().find(|(i, v)| vs.vars[*i as usize].contains(v))
                {
                    let a = model.sys.automaton(i as usize);
                    return Err(Limit::ValueSymmetry(format!(
                        "property `{}` reads variable `{}` of `{}`, whose values rotate",
                        p.name, a.vars[v as usize].name, a.name
                    ))
                    .into());
                }
            }
        }
    }
    Ok(Prepared {
        model,
        props: cp,
        facts,
    })
}

/// Run the model checker (the `flotilla check` command). `progress` is called every 16 384
/// expanded states and at the end.
pub fn run_check(
    opts: &CheckOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<CheckReport, VerifyError> {
    let p = prepare(opts)?;
    check_prepared(
        &p,
        opts.recoverability,
        Limits {
            max_states: opts.max_states,
            max_seconds: opts.max_seconds,
            threads: opts.threads,
            bitstate: opts.bitstate,
            por: opts.por,
        },
        progress,
    )
}

/// Run a prepared check. When `limits` stop the exploration early the report says so
/// ([`CheckReport::stopped`], [`Outcome::Inconclusive`]) and still gives every violation
/// found in the states explored, each with its shortest counterexample.
pub fn check_prepared(
    p: &Prepared,
    recoverability: bool,
    limits: Limits,
    progress: &mut dyn FnMut(&Progress),
) -> Result<CheckReport, VerifyError> {
    let m = &p.model;
    let need_edges = recoverability || p.props.iter().any(|q| q.kind == CheckKind::AlwaysReachable);
    check_limits(p, recoverability, &limits)?;
    let t0 = Instant::now();
    let ex = explore::explore(m, &p.props, need_edges, limits, progress)?;
    let wall_s = t0.elapsed().as_secs_f64();
    let verdicts = Verdicts::of(m, &ex);
    let mut properties = vec![verdicts.deadlock_freedom()?];
    if recoverability {
        properties.push(verdicts.recoverability()?);
    }
    for (k, q) in p.props.iter().enumerate() {
        properties.push(verdicts.property(k, q)?);
    }
    properties.push(commands_accepted(p, limits.max_states)?);
    let dead_logic = dead_logic(m, &ex);
    Ok(report(m, ex, wall_s, properties, dead_logic))
}

/// Refuse limits the search cannot honour, before exploring.
fn check_limits(p: &Prepared, recoverability: bool, limits: &Limits) -> Result<(), VerifyError> {
    if let Some(s) = limits.max_seconds
        && !(s.is_finite() && s > 0.0)
    {
        return Err(Limit::MaxSeconds(s).into());
    }
    if limits.threads > options::max_threads() {
        return Err(Limit::Threads(limits.threads).into());
    }
    if let Some(b) = limits.bitstate {
        if !(explore::BITSTATE_MIN..=explore::BITSTATE_MAX).contains(&b) {
            return Err(Limit::Bitstate(b).into());
        }
        // the bit array is allocated whole: refuse one beyond the machine's memory instead
        // of aborting in the allocator (issue 24: `--bitstate 40` asked for 128 GiB)
        let bytes = (1u64 << b) / 8;
        if options::total_memory_bytes().is_some_and(|total| bytes > total) {
            return Err(Limit::BitstateAlloc { bits: b, bytes }.into());
        }
        if recoverability {
            return Err(Limit::BitstateNeedsGraph("recoverability".into()).into());
        }
        if let Some(q) = p
            .props
            .iter()
            .find(|q| q.kind == CheckKind::AlwaysReachable)
        {
            return Err(Limit::BitstateNeedsGraph(format!("property `{}`", q.name)).into());
        }
    }
    if limits.por {
        if recoverability {
            return Err(Limit::PorProperty("recoverability".into()).into());
        }
        if !p.model.net.lossy {
            return Err(Limit::PorNeedsLossy.into());
        }
    }
    Ok(())
}

/// A property's result.
fn property_result(
    name: &str,
    kind: PropertyKind,
    verdict: Verdict,
    message: String,
    counterexample: Option<Counterexample>,
) -> PropertyResult {
    PropertyResult {
        name: name.into(),
        kind,
        holds: verdict == Verdict::Holds,
        verdict,
        message,
        counterexample,
    }
}

/// The verdicts of one exploration: whether it decided everything, and the scope it covered.
struct Verdicts<'a> {
    m: &'a Model,
    ex: &'a explore::Exploration,
    /// Every reachable state was explored (a bitstate search may have missed some).
    complete: bool,
    /// The states covered, for an inconclusive verdict.
    scope: String,
}

impl<'a> Verdicts<'a> {
    fn of(m: &'a Model, ex: &'a explore::Exploration) -> Self {
        let n = ex.len;
        // A bitstate search may have missed states: nothing it did not violate is decided.
        let complete = ex.stopped.is_none() && ex.bitstate.is_none();
        let depth = ex.complete_depth;
        let scope = if ex.bitstate.is_some() {
            format!(
                "in the {n} states the bitstate search visited (approximate: states whose bits collided were not explored)"
            )
        } else {
            format!("in the first {n} states, depth {depth}")
        };
        Verdicts {
            m,
            ex,
            complete,
            scope,
        }
    }

    fn cex(&self, id: u32) -> Result<Counterexample, VerifyError> {
        counterexample(self.m, self.ex, id)
    }

    /// The built-in `deadlock_freedom` property.
    fn deadlock_freedom(&self) -> Result<PropertyResult, VerifyError> {
        let ex = self.ex;
        let scope = &self.scope;
        Ok(match (ex.deadlock, self.complete) {
            (Some(id), _) => property_result(
                "deadlock_freedom",
                PropertyKind::DeadlockFreedom,
                Verdict::Violated,
                "a reachable state has no successor and is not final".into(),
                Some(self.cex(id)?),
            ),
            (None, true) => property_result(
                "deadlock_freedom",
                PropertyKind::DeadlockFreedom,
                Verdict::Holds,
                "every reachable state has a successor or is final".into(),
                None,
            ),
            (None, false) => property_result(
                "deadlock_freedom",
                PropertyKind::DeadlockFreedom,
                Verdict::Inconclusive,
                if ex.bitstate.is_some() {
                    format!("no deadlock {scope}")
                } else {
                    format!(
                        "no deadlock in the first {} expanded states, depth {}",
                        ex.expanded,
                        ex.complete_depth.saturating_sub(1)
                    )
                },
                None,
            ),
        })
    }

    /// The `--recoverability` property.
    fn recoverability(&self) -> Result<PropertyResult, VerifyError> {
        Ok(match (self.ex.unrecoverable, self.complete) {
            (_, false) => property_result(
                "recoverability",
                PropertyKind::Recoverability,
                Verdict::Inconclusive,
                "not decided: needs the complete reachable graph".into(),
                None,
            ),
            (None, true) => property_result(
                "recoverability",
                PropertyKind::Recoverability,
                Verdict::Holds,
                "a home state is reachable from every reachable state".into(),
                None,
            ),
            (Some(id), true) => property_result(
                "recoverability",
                PropertyKind::Recoverability,
                Verdict::Violated,
                "from the last state of the counterexample no home state is reachable".into(),
                Some(self.cex(id)?),
            ),
        })
    }

    /// Property `k` of the property files (`q`): its goals in order, up to the first violated.
    fn property(
        &self,
        k: usize,
        q: &props::CompiledProperty,
    ) -> Result<PropertyResult, VerifyError> {
        let (complete, scope) = (self.complete, &self.scope);
        let kind = match q.kind {
            CheckKind::Invariant => PropertyKind::Invariant,
            CheckKind::Reachable => PropertyKind::Reachable,
            CheckKind::AlwaysReachable => PropertyKind::AlwaysReachable,
        };
        let mut verdict = Verdict::Holds;
        let mut message = String::new();
        let mut ce = None;
        for (g, (label, _)) in q.goals.iter().enumerate() {
            let f = self.ex.found[k][g];
            let at = if label.is_empty() {
                String::new()
            } else {
                format!(" [{label}]")
            };
            if verdict == Verdict::Violated {
                break;
            }
            match (q.kind, f) {
                (CheckKind::Invariant, Some(id)) => {
                    verdict = Verdict::Violated;
                    message = format!("violated{at} in the last state of the counterexample");
                    ce = Some(self.cex(id)?);
                }
                (CheckKind::AlwaysReachable, _) if !complete => {
                    verdict = Verdict::Inconclusive;
                    message = "not decided: needs the complete reachable graph".into();
                }
                (CheckKind::AlwaysReachable, Some(id)) => {
                    verdict = Verdict::Violated;
                    message =
                        format!("goal{at} unreachable from the last state of the counterexample");
                    ce = Some(self.cex(id)?);
                }
                (CheckKind::Reachable, None) if complete => {
                    verdict = Verdict::Violated;
                    message = format!("no reachable state satisfies the goal{at}");
                    ce = None;
                }
                (CheckKind::Reachable, None) => {
                    verdict = Verdict::Inconclusive;
                    message = format!("no witness{at} {scope}");
                    ce = None;
                }
                (CheckKind::Invariant, None) if !complete => {
                    verdict = Verdict::Inconclusive;
                    message = format!("no violation {scope}");
                }
                (CheckKind::Reachable, Some(id)) if verdict == Verdict::Holds && ce.is_none() => {
                    message =
                        "reachable; a shortest witness is in the report's `counterexample` (`--json`)".to_string();
                    ce = Some(self.cex(id)?);
                }
                _ => {}
            }
        }
        if verdict == Verdict::Holds && message.is_empty() {
            message = match q.kind {
                CheckKind::Invariant => "holds in every reachable state".into(),
                _ => "holds".into(),
            };
        }
        Ok(property_result(&q.name, kind, verdict, message, ce))
    }
}

/// The states never reached and the transitions never fired, per automaton with instances.
fn dead_logic(m: &Model, ex: &explore::Exploration) -> Vec<DeadLogic> {
    let mut dead_logic = vec![];
    for (ai, a) in m.sys.automata.iter().enumerate() {
        if !m.sys.instances.iter().any(|b| b.automaton == ai) {
            continue;
        }
        let states = (0..a.states.len())
            .filter(|&s| ex.states_seen[ai] & (1 << s) == 0)
            .map(|s| a.states[s].clone())
            .collect();
        let transitions = (0..a.transitions.len())
            .filter(|&t| !ex.fired[ai][t])
            .map(|t| describe_transition(a, t))
            .collect();
        dead_logic.push(DeadLogic {
            automaton: a.name.clone(),
            states,
            transitions,
        });
    }
    dead_logic
}

/// The report of exploration `ex` (`wall_s` seconds) with its `properties` and `dead_logic`.
fn report(
    m: &Model,
    ex: explore::Exploration,
    wall_s: f64,
    properties: Vec<PropertyResult>,
    dead_logic: Vec<DeadLogic>,
) -> CheckReport {
    let n = ex.len;
    let bytes = ex.store_bytes + ex.parent.len() * 4;
    CheckReport {
        instances: (0..m.n_inst)
            .map(|i| format!("{}: {}", module_name(m, i), m.sys.automaton(i).name))
            .collect(),
        states: n as u64,
        transitions: ex.transitions,
        edges: ex.graph.as_ref().map(|g| g.edge_count() as u64),
        max_depth: (ex.levels.len() - 1) as u64,
        expanded: ex.expanded as u64,
        complete_depth: ex.complete_depth,
        stopped: ex.stopped,
        wall_s,
        states_per_s: per_second(n as u64, wall_s),
        bytes_per_state: bytes as f64 / n.max(1) as f64,
        state_bytes: ex.packed.words * 8,
        state_bits: ex.packed.bits,
        // Under partial-order reduction the orbit sum counts the reduced graph's orbits, not
        // the unreduced state space: not reported.
        full_states: ex.full_states.filter(|_| ex.por_ample.is_none()),
        reduced_states: (!m.groups.is_empty()).then_some(n as u64),
        outcome: Outcome::of(&properties),
        properties,
        dead_logic,
        layout: ex.packed.describe(m),
        bitstate: ex.bitstate,
        por: ex.por_ample.map(|ample_states| Por { ample_states }),
        duplicate_filter: m.net.duplicate_filter,
    }
}

/// `count / seconds`, or 0 when the time is too short (or not finite) to give a rate: the
/// report never holds NaN or an infinity (issue 12).
pub fn per_second(count: u64, seconds: f64) -> f64 {
    if seconds.is_finite() && seconds > 1e-6 {
        count as f64 / seconds
    } else {
        0.0
    }
}

pub(crate) fn module_name(m: &Model, i: usize) -> String {
    m.sys.modules[m.sys.instances[i].module.index()].clone()
}

/// The built-in `commands_accepted` property (see [`commands`]): decided per automaton when
/// no automaton can issue a command the transition table refuses, else by a search of the
/// system with the supervisors' manoeuvres tracked (up to `max_states` product states).
fn commands_accepted(p: &Prepared, max_states: usize) -> Result<PropertyResult, VerifyError> {
    let m = &p.model;
    let result = |verdict, message: String, counterexample| PropertyResult {
        name: "commands_accepted".into(),
        kind: PropertyKind::CommandsAccepted,
        holds: verdict == Verdict::Holds,
        verdict,
        message,
        counterexample,
    };
    let used: Vec<usize> = (0..m.sys.automata.len())
        .filter(|&ai| m.sys.instances.iter().any(|b| b.automaton == ai))
        .collect();
    let suspect = used.iter().any(|&ai| {
        !commands::analyse_automaton(&p.facts, &m.sys.automata[ai])
            .1
            .is_empty()
    });
    if !suspect {
        return Ok(result(
            Verdict::Holds,
            format!(
                "no command can be refused by the supervisor's transition table (each \
                 automaton's commands, from `{}`, checked against it)",
                p.facts.specs[p.facts.initial].name
            ),
            None,
        ));
    }
    Ok(match commands::search(m, &p.facts, max_states.max(1))? {
        commands::SearchResult::Holds { states } => result(
            Verdict::Holds,
            format!(
                "no reachable step commands a manoeuvre the transition table refuses ({states} \
                 states with the supervisors' manoeuvres)"
            ),
            None,
        ),
        commands::SearchResult::Stopped { cap } => result(
            Verdict::Inconclusive,
            format!(
                "not decided: the system with the supervisors' manoeuvres has more than {cap} \
                 states (raise --max-states)"
            ),
            None,
        ),
        commands::SearchResult::Refused {
            path,
            inst,
            refused,
        } => {
            let a = m.sys.automaton(inst);
            let cex = counterexample::from_path(m, &path)?;
            result(
                Verdict::Violated,
                format!(
                    "{}: {} (last step of the counterexample)",
                    module_name(m, inst),
                    refused.describe(a, &p.facts)
                ),
                Some(cex),
            )
        }
    })
}
