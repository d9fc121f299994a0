//! Explicit-state model checking of the protocol automata with petgraph.
//!
//! The checker explores the *same* compiled automata the simulator runs
//! ([`crate::protocol::semantics`]), bound into a system of one instance per role (the roles
//! whose automaton declares peer slots, the "movers", replicated K times), connected by bounded
//! FIFO channels that may lose or duplicate messages. See `docs/model-checking.md` for the state
//! space, the abstractions, the property language and how to read a counterexample.
//!
//! Entry points: [`run_check`] (the `flotilla check` command), [`automaton_dot`] and
//! [`reachable_dot`] (the `flotilla dot` command).

pub mod explore;
pub mod model;
pub mod packed;
pub mod props;

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::protocol::engine::{Replay, ReplayStep, TriggerRecord};
use crate::protocol::semantics::{Compiled, InstanceSpec, System, Trig};
use crate::protocol::validate;

use model::{Cause, Fate, Label, Model, NetOptions, St};
use props::Kind;

/// Why a check could not run.
#[derive(Debug, thiserror::Error)]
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
    /// An automaton file did not validate.
    #[error("{0}")]
    Automaton(String),
    /// A property file is invalid.
    #[error(transparent)]
    Property(#[from] props::PropError),
    /// The automata could not be bound into a system.
    #[error("binding the system: {0}")]
    Bind(String),
    /// No automaton was given.
    #[error("no automaton files given (pass a directory or .ron files)")]
    NoAutomata,
    /// A checker limit was exceeded.
    #[error("{0}")]
    Limit(String),
    /// The state bound was hit.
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
    Internal(String),
}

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
    /// Symmetry reduction over identical instances.
    pub symmetry: bool,
    /// Abort with [`VerifyError::StateBound`] beyond this many states.
    pub max_states: usize,
    /// Check recoverability (needs the edge graph; on by default).
    pub recoverability: bool,
    /// An explicit mix of instances (a [`SystemSpec`] RON file) instead of "every role once,
    /// the movers `movers` times": any number of instances of any role, each peer slot bound
    /// by name.
    pub instances: Option<PathBuf>,
    /// Per-role instance counts (`flotilla check --replicate ROLE=K`), overriding the default
    /// for the roles named: a role not named runs `movers` times if its automaton declares
    /// peer slots, once otherwise.
    pub replicate: Vec<(String, usize)>,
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
            symmetry: false,
            max_states: 20_000_000,
            recoverability: true,
            instances: None,
            replicate: Vec::new(),
        }
    }
}

/// One message sent by a counterexample step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SentStep {
    /// Receiver module.
    pub to: String,
    /// Message name.
    pub message: String,
    /// Payload.
    pub payload: i8,
    /// What the network did with it.
    pub fate: Fate,
}

/// One step of a counterexample.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CexStep {
    /// Module that moved.
    pub module: String,
    /// State before.
    pub from: String,
    /// State after.
    pub to: String,
    /// What it reacted to.
    pub trigger: TriggerRecord,
    /// A transition fired (false: the event was consumed and ignored).
    pub fired: bool,
    /// Messages sent.
    pub sent: Vec<SentStep>,
}

/// A shortest path from the initial state.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Counterexample {
    /// The steps.
    pub steps: Vec<CexStep>,
    /// The last state, readable (`module: State {vars} | channels`).
    pub last_state: Vec<String>,
    /// The same run as a protocol-engine replay.
    pub replay: Replay,
}

/// One property's verdict.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PropertyResult {
    /// Property name.
    pub name: String,
    /// `deadlock_freedom`, `recoverability`, `invariant`, `reachable`, `always_reachable`.
    pub kind: String,
    /// Verdict.
    pub holds: bool,
    /// Explanation.
    pub message: String,
    /// Shortest counterexample (or, for `reachable`, the shortest witness when it holds).
    pub counterexample: Option<Counterexample>,
}

/// Dead logic of one automaton.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeadLogic {
    /// Automaton name.
    pub automaton: String,
    /// States never reached.
    pub states: Vec<String>,
    /// Transitions never fired (`#index from on trigger`).
    pub transitions: Vec<String>,
}

/// The result of [`run_check`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CheckReport {
    /// Instances, `module: automaton`.
    pub instances: Vec<String>,
    /// Reachable states (reduced when symmetry is on).
    pub states: u64,
    /// Generated transitions.
    pub transitions: u64,
    /// Stored edges (deduplicated), when the edge graph was built.
    pub edges: Option<u64>,
    /// BFS depth of the deepest state.
    pub max_depth: u64,
    /// Wall time (s).
    pub wall_s: f64,
    /// States per second.
    pub states_per_s: f64,
    /// Bytes per stored state (visited-set table + arena + BFS parent, plus the table's state
    /// ids when edges are kept), the edges themselves excluded.
    pub bytes_per_state: f64,
    /// Packed state size (bytes: whole 64-bit words).
    pub state_bytes: usize,
    /// Bits of a packed state that carry information.
    pub state_bits: u32,
    /// Unreduced state count (symmetry on).
    pub full_states: Option<u64>,
    /// Reduced state count (symmetry on).
    pub reduced_states: Option<u64>,
    /// Verdicts.
    pub properties: Vec<PropertyResult>,
    /// Dead logic per automaton.
    pub dead_logic: Vec<DeadLogic>,
    /// The packed state layout, one line per instance and channel (bits, and the size of the
    /// local closure or channel alphabet that sets them).
    pub layout: Vec<String>,
}

impl CheckReport {
    /// Every property holds.
    pub fn all_hold(&self) -> bool {
        self.properties.iter().all(|p| p.holds)
    }
}

/// Automata and property files found under `paths`.
pub fn collect_files(paths: &[PathBuf]) -> Result<(Vec<PathBuf>, Vec<PathBuf>), VerifyError> {
    let mut autos = vec![];
    let mut propf = vec![];
    let is_prop = |p: &Path| {
        let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        n == "properties.ron" || n.ends_with(".props.ron")
    };
    for p in paths {
        if p.is_dir() {
            let rd = std::fs::read_dir(p).map_err(|source| VerifyError::Io {
                path: p.clone(),
                source,
            })?;
            let mut files: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "ron"))
                .collect();
            files.sort();
            for f in files {
                if is_prop(&f) {
                    propf.push(f)
                } else {
                    autos.push(f)
                }
            }
        } else if is_prop(p) {
            propf.push(p.clone());
        } else {
            autos.push(p.clone());
        }
    }
    Ok((autos, propf))
}

/// Load and validate automaton files.
pub fn load_automata(files: &[PathBuf]) -> Result<Vec<Compiled>, VerifyError> {
    let m = validate::default_manoeuvres();
    let mut out = vec![];
    for f in files {
        if !f.exists() {
            return Err(VerifyError::Io {
                path: f.clone(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        match validate::load(f, &m) {
            Ok((c, _)) => out.push(c),
            Err(r) => {
                let msgs: Vec<String> = r.errors.iter().map(|e| e.to_string()).collect();
                return Err(VerifyError::Automaton(msgs.join("\n")));
            }
        }
    }
    if out.is_empty() {
        return Err(VerifyError::NoAutomata);
    }
    Ok(out)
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
        return Err(VerifyError::Limit("movers must be at least 1".into()));
    }
    for (r, k) in replicate {
        if !automata.iter().any(|a| &a.roles[0] == r) {
            let known: Vec<&str> = automata.iter().map(|a| a.roles[0].as_str()).collect();
            return Err(VerifyError::Bind(format!(
                "--replicate names unknown role `{r}` (roles: {})",
                known.join(", ")
            )));
        }
        if *k == 0 {
            return Err(VerifyError::Limit(format!(
                "--replicate {r}=0: a role needs at least one instance"
            )));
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
            let role = &a.roles[*r as usize];
            let cands: Vec<&String> = specs
                .iter()
                .filter(|(aj, _)| &automata[*aj].roles[0] == role)
                .map(|(_, m)| m)
                .collect();
            if cands.len() != 1 {
                return Err(VerifyError::Bind(format!(
                    "peer slot `{slot}` of `{}` needs exactly one instance of role `{role}`, \
                     found {}",
                    a.name,
                    cands.len()
                )));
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
    System::bind(automata, &modules, &insts).map_err(|e| VerifyError::Bind(e.to_string()))
}

/// Bind automata into a checked system from an explicit [`SystemSpec`] (`origin` names its
/// file in errors). Missing offset parameters are bound to zero.
pub fn build_system_from(
    automata: Vec<Compiled>,
    spec: &SystemSpec,
    origin: &Path,
) -> Result<System, VerifyError> {
    let err = |msg: String| VerifyError::Bind(format!("{}: {msg}", origin.display()));
    if spec.instances.is_empty() {
        return Err(err("no instances".into()));
    }
    let mut modules: Vec<String> = vec![];
    let mut insts = vec![];
    for inst in &spec.instances {
        if modules.contains(&inst.module) {
            return Err(err(format!("module `{}` is listed twice", inst.module)));
        }
        modules.push(inst.module.clone());
        let a = automata
            .iter()
            .find(|a| a.name == inst.automaton)
            .ok_or_else(|| {
                let names: Vec<&str> = automata.iter().map(|a| a.name.as_str()).collect();
                err(format!(
                    "module `{}` runs unknown automaton `{}` (loaded: {})",
                    inst.module,
                    inst.automaton,
                    names.join(", ")
                ))
            })?;
        let mut i = inst.clone();
        for p in &a.offset_params {
            i.offsets.entry(p.clone()).or_insert([0.0; 3]);
        }
        insts.push(i);
    }
    System::bind(automata, &modules, &insts).map_err(|e| err(e.to_string()))
}

/// Load property files (concatenated).
pub fn load_properties(
    files: &[PathBuf],
) -> Result<Vec<(PathBuf, props::PropertyFile)>, VerifyError> {
    let mut out = vec![];
    for f in files {
        let text = std::fs::read_to_string(f).map_err(|source| VerifyError::Io {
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
    pub props: Vec<props::Compiled>,
}

/// Load files and build the model and properties.
pub fn prepare(opts: &CheckOptions) -> Result<Prepared, VerifyError> {
    let (autos, propf) = collect_files(&opts.paths)?;
    let automata = load_automata(&autos)?;
    let sys = match &opts.instances {
        None if !opts.replicate.is_empty() => {
            build_system_replicated(automata, opts.movers, &opts.replicate)?
        }
        None => build_system(automata, opts.movers)?,
        Some(f) => {
            let spec: SystemSpec = crate::ronfile::load(f).map_err(|e| match e {
                crate::ronfile::RonError::Io { path, source } => VerifyError::Io { path, source },
                e => VerifyError::Bind(e.to_string()),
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
        },
        opts.symmetry,
    )?;
    let mut cp = vec![];
    for (path, f) in load_properties(&propf)? {
        let mut c = props::compile(&f, &path, &model, opts.symmetry)?;
        for p in &c {
            if cp.iter().any(|q: &props::Compiled| q.name == p.name) {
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
    Ok(Prepared { model, props: cp })
}

/// Run the model checker (the `flotilla check` command). `progress` is called with the number
/// of states found so far, every 16 384 expanded states and at the end.
pub fn run_check(
    opts: &CheckOptions,
    progress: &mut dyn FnMut(u64),
) -> Result<CheckReport, VerifyError> {
    let p = prepare(opts)?;
    check_prepared(&p, opts.recoverability, opts.max_states, progress)
}

/// Run a prepared check.
pub fn check_prepared(
    p: &Prepared,
    recoverability: bool,
    max_states: usize,
    progress: &mut dyn FnMut(u64),
) -> Result<CheckReport, VerifyError> {
    let m = &p.model;
    let need_edges = recoverability || p.props.iter().any(|q| q.kind == Kind::AlwaysReachable);
    let t0 = Instant::now();
    let ex = explore::explore(m, &p.props, need_edges, max_states, progress)?;
    let wall_s = t0.elapsed().as_secs_f64();
    let n = ex.len;
    let mut properties = vec![];
    let cex = |id: u32| counterexample(m, &ex, id);
    properties.push(match ex.deadlock {
        None => PropertyResult {
            name: "deadlock_freedom".into(),
            kind: "deadlock_freedom".into(),
            holds: true,
            message: "every reachable state has a successor or is final".into(),
            counterexample: None,
        },
        Some(id) => PropertyResult {
            name: "deadlock_freedom".into(),
            kind: "deadlock_freedom".into(),
            holds: false,
            message: "a reachable state has no successor and is not final".into(),
            counterexample: Some(cex(id)?),
        },
    });
    if recoverability {
        properties.push(match ex.unrecoverable {
            None => PropertyResult {
                name: "recoverability".into(),
                kind: "recoverability".into(),
                holds: true,
                message: "a home state is reachable from every reachable state".into(),
                counterexample: None,
            },
            Some(id) => PropertyResult {
                name: "recoverability".into(),
                kind: "recoverability".into(),
                holds: false,
                message: "from the last state of the counterexample no home state is reachable"
                    .into(),
                counterexample: Some(cex(id)?),
            },
        });
    }
    for (k, q) in p.props.iter().enumerate() {
        let kind = match q.kind {
            Kind::Invariant => "invariant",
            Kind::Reachable => "reachable",
            Kind::AlwaysReachable => "always_reachable",
        };
        let mut holds = true;
        let mut message = String::new();
        let mut ce = None;
        for (g, (label, _)) in q.goals.iter().enumerate() {
            let f = ex.found[k][g];
            let at = if label.is_empty() {
                String::new()
            } else {
                format!(" [{label}]")
            };
            match (q.kind, f) {
                (Kind::Invariant, Some(id)) | (Kind::AlwaysReachable, Some(id)) if holds => {
                    holds = false;
                    message = if q.kind == Kind::Invariant {
                        format!("violated{at} in the last state of the counterexample")
                    } else {
                        format!("goal{at} unreachable from the last state of the counterexample")
                    };
                    ce = Some(cex(id)?);
                }
                (Kind::Reachable, None) if holds => {
                    holds = false;
                    message = format!("no reachable state satisfies the goal{at}");
                    ce = None;
                }
                (Kind::Reachable, Some(id)) if holds && ce.is_none() => {
                    message =
                        "reachable; the counterexample field holds a shortest witness".to_string();
                    ce = Some(cex(id)?);
                }
                _ => {}
            }
        }
        if holds && message.is_empty() {
            message = match q.kind {
                Kind::Invariant => "holds in every reachable state".into(),
                _ => "holds".into(),
            };
        }
        properties.push(PropertyResult {
            name: q.name.clone(),
            kind: kind.into(),
            holds,
            message,
            counterexample: ce,
        });
    }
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
    let bytes = ex.store_bytes + ex.parent.len() * 4;
    Ok(CheckReport {
        instances: (0..m.n_inst)
            .map(|i| format!("{}: {}", module_name(m, i), m.sys.automaton(i).name))
            .collect(),
        states: n as u64,
        transitions: ex.transitions,
        edges: ex.graph.as_ref().map(|g| g.edge_count() as u64),
        max_depth: (ex.levels.len() - 1) as u64,
        wall_s,
        states_per_s: n as f64 / wall_s.max(1e-9),
        bytes_per_state: bytes as f64 / n as f64,
        state_bytes: ex.packed.words * 8,
        state_bits: ex.packed.bits,
        full_states: ex.full_states,
        reduced_states: (!m.groups.is_empty()).then_some(n as u64),
        properties,
        dead_logic,
        layout: ex.packed.describe(m),
    })
}

fn module_name(m: &Model, i: usize) -> String {
    m.sys.modules[m.sys.instances[i].module as usize].clone()
}

/// `#index from-states on trigger -> to`.
fn describe_transition(a: &Compiled, t: usize) -> String {
    let tr = &a.transitions[t];
    let from: Vec<&str> = tr
        .from
        .iter()
        .map(|&s| a.states[s as usize].as_str())
        .collect();
    let trig = match tr.trigger {
        Trig::Receive { msg, .. } => format!("Receive({})", a.messages[msg as usize].0),
        Trig::Timeout(x) => format!("Timeout({})", a.timers[x as usize].0),
        Trig::Supervisor { kind, manoeuvre } => format!(
            "Supervisor({kind:?}{})",
            manoeuvre
                .map(|m| format!(", {}", a.manoeuvres[m as usize]))
                .unwrap_or_default()
        ),
        Trig::Operator(o) => format!("Operator({})", a.operators[o as usize]),
        Trig::Condition(c) => format!("Condition({})", a.conditions[c as usize]),
    };
    let to = tr
        .to
        .map(|s| a.states[s as usize].clone())
        .unwrap_or_else(|| "(stay)".into());
    format!("#{t} [{}] on {trig} -> {to}", from.join(", "))
}

fn trigger_record(m: &Model, i: usize, cause: &Cause) -> TriggerRecord {
    match *cause {
        Cause::Recv { ch, code } => {
            let w = m.wire(code);
            TriggerRecord::Receive {
                message: m.sys.messages[w.msg as usize].clone(),
                from: module_name(m, m.chans[ch as usize].0 as usize),
                payload: w.payload,
            }
        }
        Cause::Spont(ev) => TriggerRecord::of(&m.sys, i, &ev),
    }
}

/// Describe a state: one line per instance, then the non-empty channels.
pub fn describe_state(m: &Model, s: &St) -> Vec<String> {
    let mut out = vec![];
    for i in 0..m.n_inst {
        let a = m.sys.automaton(i);
        let x = &s.inst[i];
        let mut parts = vec![];
        for (v, info) in a.vars.iter().enumerate() {
            let val = x.vars[v];
            let shown = match &info.dom {
                crate::protocol::semantics::Dom::Bool => (val != 0).to_string(),
                crate::protocol::semantics::Dom::Enum(syms) => syms
                    .get(val as usize)
                    .cloned()
                    .unwrap_or_else(|| val.to_string()),
                crate::protocol::semantics::Dom::Peer(_) => {
                    if val < 0 {
                        "Nobody".into()
                    } else {
                        m.sys
                            .modules
                            .get(val as usize)
                            .cloned()
                            .unwrap_or_else(|| val.to_string())
                    }
                }
                _ => val.to_string(),
            };
            parts.push(format!("{}={shown}", info.name));
        }
        let timers: Vec<&str> = a
            .timers
            .iter()
            .enumerate()
            .filter(|(t, _)| x.running & (1 << t) != 0)
            .map(|(_, t)| t.0.as_str())
            .collect();
        if !timers.is_empty() {
            parts.push(format!("timers: {}", timers.join(" ")));
        }
        out.push(format!(
            "{}: {} {{{}}}",
            module_name(m, i),
            a.states[x.state as usize],
            parts.join(", ")
        ));
    }
    for (c, &(f, t)) in m.chans.iter().enumerate() {
        let q = &s.ch[c];
        if q.len > 0 {
            let msgs: Vec<String> = q.items[..q.len as usize]
                .iter()
                .map(|&code| {
                    let w = m.wire(code);
                    format!("{}({})", m.sys.messages[w.msg as usize], w.payload)
                })
                .collect();
            out.push(format!(
                "{} -> {}: [{}]",
                module_name(m, f as usize),
                module_name(m, t as usize),
                msgs.join(", ")
            ));
        }
    }
    out
}

/// Rebuild the shortest concrete path to stored state `id`: follow BFS parents, then replay
/// from the concrete initial state choosing at each step a successor whose canonical form is
/// the next stored state (with symmetry off, the successor itself).
fn counterexample(
    m: &Model,
    ex: &explore::Exploration,
    id: u32,
) -> Result<Counterexample, VerifyError> {
    let mut path = vec![id];
    let mut x = id;
    while x != 0 {
        x = ex.parent[x as usize];
        path.push(x);
    }
    path.reverse();
    let mut cur = m.initial();
    let mut steps = vec![];
    let mut replay = Replay::default();
    let mut evs = vec![];
    let mut buf = vec![0u64; ex.packed.words];
    let mut bad = None;
    for (k, &next) in path.iter().enumerate().skip(1) {
        let target = ex.key(next as usize);
        let mut chosen: Option<(Label, St)> = None;
        m.successors(&cur, &mut evs, |l, s2| {
            if chosen.is_some() {
                return;
            }
            if let Err(e) = ex.packed.encode(m, s2, &mut buf) {
                bad = Some(e);
                return;
            }
            ex.packed.canon(m, &mut buf);
            if buf == target {
                chosen = Some((*l, *s2));
            }
        })?;
        if let Some(e) = bad.take() {
            return Err(e);
        }
        let (l, s2) = chosen.ok_or_else(|| {
            VerifyError::Internal(format!("counterexample step {k} cannot be reproduced"))
        })?;
        let i = l.inst as usize;
        let a = m.sys.automaton(i);
        let trigger = trigger_record(m, i, &l.cause);
        let known = match l.cause {
            Cause::Recv { code, ch } => m
                .sys
                .receive_event(
                    i,
                    m.sys.instances[m.chans[ch as usize].0 as usize].module,
                    m.wire(code),
                )
                .is_some(),
            Cause::Spont(_) => true,
        };
        if known {
            replay.steps.push(ReplayStep {
                t_s: replay.steps.len() as f64,
                module: module_name(m, i),
                trigger: trigger.clone(),
            });
        }
        steps.push(CexStep {
            module: module_name(m, i),
            from: a.states[cur.inst[i].state as usize].clone(),
            to: a.states[s2.inst[i].state as usize].clone(),
            trigger,
            fired: l.transition.is_some(),
            sent: l.sends[..l.nsend as usize]
                .iter()
                .map(|&(to, code, fate)| {
                    let w = m.wire(code);
                    SentStep {
                        to: m.sys.modules[to as usize].clone(),
                        message: m.sys.messages[w.msg as usize].clone(),
                        payload: w.payload,
                        fate,
                    }
                })
                .collect(),
        });
        cur = s2;
    }
    Ok(Counterexample {
        steps,
        last_state: describe_state(m, &cur),
        replay,
    })
}

fn trigger_text(t: &TriggerRecord) -> String {
    match t {
        TriggerRecord::Receive {
            message,
            from,
            payload,
        } => format!("receives {message}({payload}) from {from}"),
        TriggerRecord::Timeout(x) => format!("time-out {x}"),
        TriggerRecord::Supervisor {
            event, manoeuvre, ..
        } => {
            if manoeuvre.is_empty() {
                format!("supervisor {event:?}")
            } else {
                format!("supervisor {event:?} ({manoeuvre})")
            }
        }
        TriggerRecord::Operator(o) => format!("operator {o}"),
        TriggerRecord::Condition(c) => format!("condition {c}"),
    }
}

impl fmt::Display for Counterexample {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (k, s) in self.steps.iter().enumerate() {
            let what = if s.fired {
                format!("{} -> {}", s.from, s.to)
            } else {
                format!("{} (ignored)", s.from)
            };
            write!(
                f,
                "  {:>3}. {}: {what} on {}",
                k + 1,
                s.module,
                trigger_text(&s.trigger)
            )?;
            let sent: Vec<String> = s
                .sent
                .iter()
                .map(|x| {
                    let fate = match x.fate {
                        Fate::Queued => "",
                        Fate::Lost => " LOST",
                        Fate::Duplicated => " DUPLICATED",
                        Fate::Overflow => " DROPPED (channel full)",
                        Fate::NoReceiver => " DROPPED (no receiver)",
                    };
                    format!("{}({}) -> {}{fate}", x.message, x.payload, x.to)
                })
                .collect();
            if !sent.is_empty() {
                write!(f, "; sends {}", sent.join(", "))?;
            }
            writeln!(f)?;
        }
        writeln!(f, "  state reached:")?;
        for l in &self.last_state {
            writeln!(f, "    {l}")?;
        }
        Ok(())
    }
}

impl Counterexample {
    /// The replay as pretty RON.
    pub fn replay_ron(&self) -> String {
        crate::ronfile::to_string(&self.replay).unwrap_or_default()
    }
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "instances: {}", self.instances.join(", "))?;
        write!(f, "states: {}", self.states)?;
        if let (Some(full), Some(red)) = (self.full_states, self.reduced_states) {
            write!(f, " (symmetry-reduced; {full} unreduced, {red} reduced)")?;
        }
        writeln!(f)?;
        write!(f, "transitions: {}", self.transitions)?;
        if let Some(e) = self.edges {
            write!(f, " ({e} distinct edges stored)")?;
        }
        writeln!(f)?;
        writeln!(f, "max depth: {}", self.max_depth)?;
        writeln!(
            f,
            "time: {:.3} s ({:.0} states/s), {:.1} bytes/state ({} B packed, {} bits used)",
            self.wall_s, self.states_per_s, self.bytes_per_state, self.state_bytes, self.state_bits
        )?;
        writeln!(f, "state layout: {}", self.layout.join("; "))?;
        for p in &self.properties {
            writeln!(
                f,
                "{} {} ({}): {}",
                if p.holds { "PASS" } else { "FAIL" },
                p.name,
                p.kind,
                p.message
            )?;
            if let Some(c) = &p.counterexample
                && !p.holds
            {
                write!(f, "{c}")?;
                writeln!(f, "  replay:")?;
                for l in c.replay_ron().lines() {
                    writeln!(f, "    {l}")?;
                }
            }
        }
        for d in &self.dead_logic {
            if d.states.is_empty() && d.transitions.is_empty() {
                writeln!(f, "dead logic in {}: none", d.automaton)?;
                continue;
            }
            writeln!(f, "dead logic in {}:", d.automaton)?;
            for s in &d.states {
                writeln!(f, "  state never reached: {s}")?;
            }
            for t in &d.transitions {
                writeln!(f, "  transition never fired: {t}")?;
            }
        }
        Ok(())
    }
}

fn dot_escape(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"")
}

/// One automaton as Graphviz DOT: states as nodes (home states doubled, the initial state
/// bold), transitions as edges labelled by trigger.
pub fn automaton_dot(a: &Compiled) -> String {
    let mut s = format!("digraph \"{}\" {{\n  rankdir=LR;\n", dot_escape(&a.name));
    for (i, name) in a.states.iter().enumerate() {
        let mut attrs = vec![];
        if a.home_states[i] || a.final_states[i] {
            attrs.push("shape=doublecircle".to_string());
        } else {
            attrs.push("shape=circle".to_string());
        }
        if i == a.initial as usize {
            attrs.push("style=bold".to_string());
        }
        s += &format!("  \"{}\" [{}];\n", dot_escape(name), attrs.join(", "));
    }
    for (t, tr) in a.transitions.iter().enumerate() {
        let d = describe_transition(a, t);
        let label = d
            .split(" on ")
            .nth(1)
            .unwrap_or("")
            .split(" -> ")
            .next()
            .unwrap_or("");
        for &from in &tr.from {
            let to = tr.to.unwrap_or(from);
            s += &format!(
                "  \"{}\" -> \"{}\" [label=\"#{t} {}\"];\n",
                dot_escape(&a.states[from as usize]),
                dot_escape(&a.states[to as usize]),
                dot_escape(label)
            );
        }
    }
    s += "}\n";
    s
}

/// Largest reachable graph [`reachable_dot`] draws.
pub const DOT_MAX_STATES: usize = 2000;

/// The reachable graph of a check as Graphviz DOT (refused beyond [`DOT_MAX_STATES`] states).
pub fn reachable_dot(opts: &CheckOptions) -> Result<String, VerifyError> {
    let p = prepare(opts)?;
    let m = &p.model;
    let ex = explore::explore(m, &[], true, DOT_MAX_STATES, &mut |_| {}).map_err(|e| match e {
        VerifyError::StateBound { .. } => VerifyError::GraphTooLarge {
            states: DOT_MAX_STATES + 1,
            limit: DOT_MAX_STATES,
        },
        e => e,
    })?;
    let mut s = String::from("digraph reachable {\n  node [shape=box, fontsize=9];\n");
    for id in 0..ex.len {
        let st = ex.state(m, id);
        let label = describe_state(m, &st).join("\\n");
        let extra = if m.is_home(&st) {
            ", peripheries=2"
        } else {
            ""
        };
        s += &format!(
            "  s{id} [label=\"{}\"{extra}];\n",
            dot_escape(&label).replace("\\\\n", "\\n")
        );
    }
    if let Some(g) = &ex.graph {
        for a in 0..g.node_count() as u32 {
            for b in g.neighbors_slice(a) {
                s += &format!("  s{a} -> s{b};\n");
            }
        }
    }
    s += "}\n";
    Ok(s)
}
