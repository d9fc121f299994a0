//! The simulation loop: a thin shell around the plant, sensors, estimators, the supervisor, the
//! protocol engine, the network, controllers and thrusters. Per step, at time t:
//!
//! 1. timed events due at t are applied (file order); manoeuvre commands are queued;
//! 2. the network delivers what is due: neighbour state into inboxes, protocol messages to the
//!    engine; the engine steps (timers, messages, last step's supervisor events, operator
//!    commands) and its sends go to the network, its commands to the supervisors' queues;
//! 3. for every module in index order: sense (LF state + wave-frequency motion + noise) and
//!    estimate; the supervisor turns commands and conditions into a set point (blended on every
//!    switch); the coupling Σ(η_i − η_j − δ_ij) of eqs (17)–(19) is formed from the inbox; DSC →
//!    τ_cmd → allocation and thrusters (or per-axis saturation) → τ applied; RK4 of eqs (1)–(2);
//! 4. every module publishes its estimate: straight into the neighbours' inboxes (no protocol
//!    section), or over the network every `state_period_s`.
//!
//! Everything random is seeded from the scenario seed and the module index, so a run is
//! bit-identical from its file and seed.

use super::library::{self, LibraryError};
use super::log::{Log, LogRow};
use super::scenario::{EstimatorSpec, EventAction, LoadedScenario, Startup, TimedEvent};
use super::summary::{EdgeSummary, ErrorStats, Summary};
use crate::allocation::{AllocError, Allocator, ThrusterSpec, Thrusters};
use crate::control::coordinated::coupling_sum;
use crate::control::{ControlError, ControlInput, Controller, Dsc, saturate};
use crate::estimation::{EstimationError, PassiveObserver, WaveMotion};
use crate::formation::{Formation, FormationError};
use crate::manoeuvre::{Condition, EvalEnv, ManoeuvreError, Timers};
use crate::manoeuvre::{FormationSlot, ManoeuvreContext, ManoeuvreLibrary, PeerView};
use crate::math::{Vec3, pose_error, rotate_offset, rotation};
use crate::network::{Delivery, Network, NetworkError};
use crate::plant::environment::EnvironmentError;
use crate::plant::sensor::{Sensor, SensorError};
use crate::plant::{Environment, HullState, VesselModel, rk4_step};
use crate::protocol::engine::{Engine, Host, StepInput, StepOutput, TraceEntry};
use crate::protocol::semantics::{BindError, System, WireMessage};
use crate::supervisor::{StartIn, Supervisor, SupervisorConfig, SupervisorError, SwitchRecord};
use crate::types::{ManoeuvreCommand, ModuleIndex, PeerState, Reference, SupervisorEvent};
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Most neighbours a module may have (fixed-size peer views: no allocation per step).
pub const MAX_NEIGHBOURS: usize = 8;

/// A run failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Bad fleet.
    #[error("fleet: {0}")]
    Formation(#[from] FormationError),
    /// Bad controller gains or a non-finite controller input.
    #[error("module '{module}': {source}")]
    Control {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: ControlError,
    },
    /// Bad environment.
    #[error(transparent)]
    Environment(#[from] EnvironmentError),
    /// Bad sensor spec.
    #[error(transparent)]
    Sensor(#[from] SensorError),
    /// Bad vessel.
    #[error(transparent)]
    Vessel(#[from] crate::plant::vessel::VesselError),
    /// Manoeuvre specs or automata failed to load.
    #[error(transparent)]
    Library(#[from] LibraryError),
    /// Protocol instances do not bind to the fleet.
    #[error("protocol: {0}")]
    Bind(#[from] BindError),
    /// Bad network spec.
    #[error("network: {0}")]
    Network(#[from] NetworkError),
    /// Supervisor failure (a spec or caller bug, not a refusal).
    #[error("module '{module}': supervisor: {source}")]
    Supervisor {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: SupervisorError,
    },
    /// Thrusters or allocation failed.
    #[error("module '{module}': {source}")]
    Alloc {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: AllocError,
    },
    /// Waves or observer failed (e.g. a NaN measurement).
    #[error("module '{module}': {source}")]
    Estimation {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: EstimationError,
    },
    /// An event is inconsistent with the fleet (names the event).
    #[error("event at {at_s} s: {what}")]
    BadEvent {
        /// Event time.
        at_s: f64,
        /// What is wrong.
        what: String,
    },
    /// A named protocol condition could not be evaluated.
    #[error("module '{module}': protocol condition: {source}")]
    Condition {
        /// Module name.
        module: String,
        /// Cause.
        #[source]
        source: ManoeuvreError,
    },
    /// A module has more neighbours than supported.
    #[error("module '{0}' has more than {MAX_NEIGHBOURS} neighbours")]
    TooManyNeighbours(String),
    /// The state diverged (NaN), e.g. from an impossible set point.
    #[error("module '{module}' state became non-finite at t = {t} s")]
    Diverged {
        /// Module name.
        module: String,
        /// Time.
        t: f64,
    },
}

/// Distinct seeds per module and per random source, derived from the scenario seed.
fn sub_seed(seed: u64, module: usize, source: u64) -> u64 {
    // SplitMix64 finaliser over (seed, module, source).
    let mut z = seed
        ^ (module as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ source.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A scheduled load on one module.
#[derive(Clone, Copy, Debug)]
struct ActiveLoad {
    until: f64,
    load: Vec3,
}

/// A module's thrusters and allocator (they do not share state: failures go to both).
#[derive(Debug)]
pub struct Actuation {
    /// The actuator bank (what the plant receives).
    pub thrusters: Thrusters,
    /// The allocator.
    pub allocator: Allocator,
}

/// One module's simulation state.
pub struct ModuleSim {
    /// Name.
    pub name: String,
    /// True LF state.
    pub hull: HullState,
    env: Environment,
    sensor: Sensor,
    /// The controller.
    pub ctrl: Dsc,
    /// The manoeuvre supervisor.
    pub supervisor: Supervisor,
    /// Current (blended) set point.
    pub reference: Reference,
    /// Coordinated coupling on (from the supervisor).
    pub coordinated: bool,
    /// Formation rotation θ the supervisor reports (rad).
    pub rotation: f64,
    /// Last applied τ.
    pub tau: Vec3,
    /// Estimated state (what the controller and the neighbours see).
    pub estimate: HullState,
    /// `inbox[k]`: last state received from neighbour k (formation.neighbours order), and
    /// whether that neighbour reported itself in a coordinated mode.
    pub inbox: Vec<Option<(PeerState, bool)>>,
    /// Thrusters and their allocator (None: per-axis saturation).
    pub actuation: Option<Actuation>,
    /// Slot offset from the formation centroid, in the formation frame.
    slot_offset: Vec3,
    commands: Vec<ManoeuvreCommand>,
    events: Vec<SupervisorEvent>,
    loads: Vec<ActiveLoad>,
    stats: ErrorStats,
    mode: u16,
    waves: Option<WaveMotion>,
    last_wave: Option<Vec3>,
    observer: Option<PassiveObserver>,
    bias_ff: bool,
}

/// Network payloads: protocol messages and neighbour state share the links.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Payload {
    /// A protocol automaton message.
    Protocol(WireMessage),
    /// A neighbour-state broadcast, with the sender's "in a coordinated mode" flag.
    State(PeerState, bool),
}

/// The protocol engine and its network.
struct ProtocolRuntime {
    engine: Engine,
    net: Network<Payload>,
    out: StepOutput,
    delivered: Vec<Delivery<Payload>>,
    proto_in: Vec<Delivery<WireMessage>>,
    sup_events: Vec<(ModuleIndex, SupervisorEvent)>,
    operator: Vec<(ModuleIndex, String)>,
    state_every: u64,
    /// Named conditions for `Condition(name)` triggers, their HeldFor timers and last values
    /// (per module × condition).
    conditions: Vec<(String, Condition)>,
    timers: Vec<Timers>,
    held: Vec<bool>,
}

/// The simulator's side of named conditions: the values computed in the last step.
struct ConditionHost<'a> {
    conditions: &'a [(String, Condition)],
    held: &'a [bool],
}

impl Host for ConditionHost<'_> {
    fn condition(&self, module: ModuleIndex, name: &str) -> bool {
        let n = self.conditions.len();
        self.conditions
            .iter()
            .position(|(c, _)| c == name)
            .is_some_and(|k| self.held[module * n + k])
    }
}

/// One manoeuvre switch of one module, for traces.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModuleSwitch {
    /// Module name.
    pub module: String,
    /// The switch.
    pub switch: SwitchRecord,
}

/// The discrete trace of a run: manoeuvre switches and the protocol trace (serialisable,
/// deterministic: byte-identical RON run to run).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunTrace<'a> {
    /// Scenario name.
    pub scenario: &'a str,
    /// Every manoeuvre switch, in time order.
    pub switches: &'a [ModuleSwitch],
    /// Protocol transitions, messages sent, received, ignored, dropped.
    pub protocol: &'a [TraceEntry],
}

impl RunOutput {
    /// The discrete trace.
    pub fn trace(&self) -> RunTrace<'_> {
        RunTrace {
            scenario: &self.summary.scenario,
            switches: &self.switches,
            protocol: &self.protocol_trace,
        }
    }

    /// The discrete trace as pretty RON.
    pub fn trace_ron(&self) -> Result<String, ron::Error> {
        crate::ronfile::to_string(&self.trace())
    }
}

/// The output of a run.
#[derive(Clone, Debug)]
pub struct RunOutput {
    /// Summary figures.
    pub summary: Summary,
    /// Decimated log.
    pub log: Log,
    /// Every manoeuvre switch, in time order.
    pub switches: Vec<ModuleSwitch>,
    /// The protocol trace (empty without a protocol section).
    pub protocol_trace: Vec<TraceEntry>,
}

/// A simulation ready to run.
pub struct Simulation {
    /// The scenario.
    pub loaded: LoadedScenario,
    /// The formation.
    pub formation: Formation,
    /// The vessel model (plant).
    pub model: VesselModel,
    /// Modules.
    pub modules: Vec<ModuleSim>,
    /// The manoeuvre library every supervisor uses.
    pub library: Arc<ManoeuvreLibrary>,
    events: Vec<(f64, Option<usize>, EventAction)>,
    next_event: usize,
    /// Simulation time (s).
    pub t: f64,
    /// Steps taken.
    pub steps: u64,
    log: Log,
    edges: Vec<(usize, usize, Vec3)>,
    edge_stats: Vec<[f64; 3]>,
    centroid: Vec3,
    protocol: Option<ProtocolRuntime>,
    min_separation: f64,
}

impl Simulation {
    /// Build every module from the scenario.
    pub fn new(loaded: LoadedScenario) -> Result<Self, SimError> {
        let s = &loaded.scenario;
        let base = loaded
            .origin
            .parent()
            .unwrap_or(std::path::Path::new("."))
            .to_path_buf();
        let formation = Formation::build(&s.fleet)?;
        let model = VesselModel::new(loaded.vessel.clone())?;
        let library = Arc::new(library::manoeuvres(&s.manoeuvres, &base)?);
        let sup_config = SupervisorConfig {
            default_blend_s: 3.0,
            blend_override_s: s.blend_s,
            start: match s.startup {
                Startup::DpAtStart => StartIn::Dp,
                Startup::DpAtSetpoint => StartIn::Off,
            },
        };
        let dp_name = library.get(library.dp_index()).spec.name.clone();
        let centroid = formation.slot_centroid();
        let mut modules = Vec::with_capacity(formation.len());
        for i in 0..formation.len() {
            let name = formation.names[i].clone();
            if formation.neighbours[i].len() > MAX_NEIGHBOURS {
                return Err(SimError::TooManyNeighbours(name));
            }
            let ctrl = Dsc::from_spec(&s.controller, &loaded.vessel).map_err(|source| {
                SimError::Control {
                    module: name.clone(),
                    source,
                }
            })?;
            let supervisor = Supervisor::new(library.clone(), sup_config).map_err(|source| {
                SimError::Supervisor {
                    module: name.clone(),
                    source,
                }
            })?;
            let hull = HullState {
                eta: formation.starts[i],
                nu: Vec3::zeros(),
            };
            let actuation = match &s.thrusters {
                None => None,
                Some(setup) => {
                    let specs: Vec<ThrusterSpec> = if setup.specs.is_empty() {
                        ThrusterSpec::module_corners().to_vec()
                    } else {
                        setup.specs.clone()
                    };
                    let alloc_err = |source| SimError::Alloc {
                        module: name.clone(),
                        source,
                    };
                    Some(Actuation {
                        thrusters: Thrusters::new(&specs).map_err(alloc_err)?,
                        allocator: Allocator::new(&setup.allocator, &specs).map_err(alloc_err)?,
                    })
                }
            };
            let est_err = |source| SimError::Estimation {
                module: name.clone(),
                source,
            };
            let waves = match &s.waves {
                None => None,
                Some(w) => Some(WaveMotion::new(w, sub_seed(s.seed, i, 3)).map_err(est_err)?),
            };
            let (observer, bias_ff) = match &s.estimator {
                EstimatorSpec::Raw => (None, false),
                EstimatorSpec::Observer {
                    gains,
                    bias_feedforward,
                } => {
                    let me = &s.controller.model_error;
                    let m = loaded.vessel.mass_matrix() * me.mass_scale;
                    let d = loaded.vessel.linear_damping() * me.damping_scale;
                    (
                        Some(PassiveObserver::new(gains, m, d, hull.eta).map_err(est_err)?),
                        *bias_feedforward,
                    )
                }
            };
            let d = formation.slots[i] - centroid;
            let slot_offset = rotate_offset(
                &Vec3::new(d.x, d.y, crate::math::wrap_angle(d.z)),
                -formation.heading0,
            );
            // Fig. 4 style start: DP to the set point, commanded at t = 0.
            let mut commands = Vec::with_capacity(8);
            if s.startup == Startup::DpAtSetpoint {
                let p = formation.slots[i];
                commands.push(ManoeuvreCommand {
                    manoeuvre: dp_name.clone(),
                    target: None,
                    offset: Some([p.x, p.y, p.z]),
                });
            }
            modules.push(ModuleSim {
                env: Environment::new(s.environment.clone(), sub_seed(s.seed, i, 1))?,
                sensor: Sensor::new(s.sensors, sub_seed(s.seed, i, 2))?,
                ctrl,
                supervisor,
                reference: Reference::hold(hull.eta),
                coordinated: false,
                rotation: 0.0,
                tau: Vec3::zeros(),
                estimate: hull,
                inbox: vec![None; formation.neighbours[i].len()],
                actuation,
                slot_offset,
                commands,
                events: Vec::with_capacity(8),
                loads: Vec::with_capacity(4),
                stats: ErrorStats::default(),
                mode: 0,
                waves,
                last_wave: None,
                observer,
                bias_ff,
                hull,
                name,
            });
        }
        let mut events = Vec::with_capacity(s.events.len());
        for TimedEvent {
            at_s,
            module,
            action,
        } in &s.events
        {
            let bad = |what: String| SimError::BadEvent { at_s: *at_s, what };
            let idx = match module {
                None => None,
                Some(n) => Some(
                    formation
                        .index_of(n)
                        .ok_or_else(|| bad(format!("unknown module '{n}'")))?,
                ),
            };
            if let EventAction::Command(c) = action
                && library.index_of(&c.manoeuvre).is_none()
            {
                return Err(bad(format!("unknown manoeuvre '{}'", c.manoeuvre)));
            }
            events.push((*at_s, idx, action.clone()));
        }
        // stable sort: same-time events keep file order
        events.sort_by(|a, b| a.0.total_cmp(&b.0));
        let protocol = match &s.protocol {
            None => None,
            Some(p) => {
                let names: Vec<&str> = library
                    .specs()
                    .iter()
                    .map(|c| c.spec.name.as_str())
                    .collect();
                let automata = library::automata(&p.automata, &base, &names)?;
                let sys = System::bind(automata, &formation.names, &p.instances)?;
                let net = Network::from_spec(
                    &p.network,
                    &formation.names,
                    sub_seed(s.seed, usize::MAX, 4),
                )?;
                Some(ProtocolRuntime {
                    engine: Engine::new(sys),
                    net,
                    out: StepOutput::default(),
                    delivered: Vec::with_capacity(64),
                    proto_in: Vec::with_capacity(64),
                    sup_events: Vec::with_capacity(16),
                    operator: Vec::with_capacity(4),
                    state_every: ((p.state_period_s / s.dt_s).round() as u64).max(1),
                    conditions: p
                        .conditions
                        .iter()
                        .map(|(k, c)| (k.clone(), c.clone()))
                        .collect(),
                    timers: vec![Timers::default(); formation.len() * p.conditions.len()],
                    held: vec![false; formation.len() * p.conditions.len()],
                })
            }
        };
        let n_log = formation.len().min(s.log.max_modules);
        let steps_total = (s.duration_s / s.dt_s).round() as usize;
        let log = Log {
            modules: formation.names.clone(),
            modes: library
                .specs()
                .iter()
                .map(|c| c.spec.name.clone())
                .collect(),
            rows: Vec::with_capacity((steps_total / s.log.every_n_steps + 1) * n_log),
        };
        let edges: Vec<(usize, usize, Vec3)> = formation
            .graph
            .edge_indices()
            .filter_map(|e| {
                let (a, b) = formation.graph.edge_endpoints(e)?;
                Some((
                    formation.graph[a],
                    formation.graph[b],
                    formation.graph[e].delta,
                ))
            })
            .collect();
        let edge_stats = vec![[0.0; 3]; edges.len()];
        let mut sim = Self {
            loaded,
            formation,
            model,
            modules,
            library,
            events,
            next_event: 0,
            t: 0.0,
            steps: 0,
            log,
            edges,
            edge_stats,
            centroid,
            protocol,
            min_separation: f64::INFINITY,
        };
        if sim.protocol.is_none() {
            sim.exchange_direct();
        }
        Ok(sim)
    }

    fn apply_events(&mut self) -> Result<(), SimError> {
        while self.next_event < self.events.len() && self.events[self.next_event].0 <= self.t + 1e-9
        {
            let (at_s, target, action) = self.events[self.next_event].clone();
            let range = match target {
                Some(i) => i..i + 1,
                None => 0..self.modules.len(),
            };
            for i in range {
                let m = &mut self.modules[i];
                match &action {
                    EventAction::Command(c) => m.commands.push(c.clone()),
                    EventAction::Disturbance { duration_s, load } => {
                        m.loads.push(ActiveLoad {
                            until: self.t + duration_s,
                            load: Vec3::from(*load),
                        });
                    }
                    EventAction::FailThruster(k) | EventAction::RestoreThruster(k) => {
                        let failed = matches!(action, EventAction::FailThruster(_));
                        if let Some(a) = &mut m.actuation {
                            let alloc_err = |source| SimError::Alloc {
                                module: m.name.clone(),
                                source,
                            };
                            a.thrusters.set_failed(*k, failed).map_err(alloc_err)?;
                            a.allocator.set_failed(*k, failed).map_err(alloc_err)?;
                        }
                    }
                    EventAction::Operator(cmd) => match &mut self.protocol {
                        Some(p) => p.operator.push((i, cmd.clone())),
                        None => {
                            return Err(SimError::BadEvent {
                                at_s,
                                what: format!(
                                    "operator command '{cmd}' but the scenario has no protocol"
                                ),
                            });
                        }
                    },
                }
            }
            self.next_event += 1;
        }
        Ok(())
    }

    /// Perfect neighbour exchange (no protocol section): controllers still read only their inbox.
    fn exchange_direct(&mut self) {
        for i in 0..self.modules.len() {
            for k in 0..self.formation.neighbours[i].len() {
                let j = self.formation.neighbours[i][k].0;
                let e = self.modules[j].estimate;
                let c = self.modules[j].coordinated;
                self.modules[i].inbox[k] = Some((
                    PeerState {
                        eta: e.eta,
                        nu: e.nu,
                        stamp_s: self.t,
                    },
                    c,
                ));
            }
        }
    }

    /// Network delivery, then one protocol-engine step.
    fn protocol_step(&mut self) -> Result<(), SimError> {
        let Some(p) = &mut self.protocol else {
            return Ok(());
        };
        p.delivered.clear();
        p.net.deliver_until(self.t, &mut p.delivered);
        p.proto_in.clear();
        for d in &p.delivered {
            match d.payload {
                Payload::State(st, c) => {
                    if let Some(k) = self.formation.neighbours[d.to]
                        .iter()
                        .position(|(j, _)| *j == d.from)
                    {
                        let slot = &mut self.modules[d.to].inbox[k];
                        // keep the newest (jitter may reorder when links are not FIFO)
                        if slot.is_none_or(|(old, _)| old.stamp_s <= st.stamp_s) {
                            *slot = Some((st, c));
                        }
                    }
                }
                Payload::Protocol(w) => p.proto_in.push(Delivery {
                    t_s: d.t_s,
                    sent_s: d.sent_s,
                    from: d.from,
                    to: d.to,
                    seq: d.seq,
                    duplicate: d.duplicate,
                    payload: w,
                }),
            }
        }
        let input = StepInput {
            delivered: &p.proto_in,
            supervisor: &p.sup_events,
            operator: &p.operator,
        };
        let host = ConditionHost {
            conditions: &p.conditions,
            held: &p.held,
        };
        p.engine.step(self.t, &input, &host, &mut p.out);
        p.sup_events.clear();
        p.operator.clear();
        for o in &p.out.sends {
            let outcome = p.net.send(self.t, o.from, o.to, Payload::Protocol(o.msg))?;
            p.engine.record_send(self.t, o, outcome);
        }
        for (m, c) in p.out.commands.drain(..) {
            self.modules[m].commands.push(c);
        }
        Ok(())
    }

    /// Advance one step.
    pub fn step(&mut self) -> Result<(), SimError> {
        self.apply_events()?;
        self.protocol_step()?;
        let s = &self.loaded.scenario;
        let dt = s.dt_s;
        let band_pos = s.metrics.settle_pos_m;
        let band_yaw = s.metrics.settle_yaw_deg.to_radians();
        let log_this = self.steps.is_multiple_of(s.log.every_n_steps as u64);
        let n_log = s.log.max_modules;
        let heading0 = self.formation.heading0;
        let wind = s.environment.wind;
        for i in 0..self.modules.len() {
            let neighbours = &self.formation.neighbours[i];
            let m = &mut self.modules[i];
            // sense: LF state + wave-frequency motion + noise, then the estimator
            let est_err = |source| SimError::Estimation {
                module: m.name.clone(),
                source,
            };
            let (wave_pose, wave_vel) = match &mut m.waves {
                None => (Vec3::zeros(), Vec3::zeros()),
                Some(w) => {
                    let p = w.sample(self.t, m.hull.eta.z).map_err(est_err)?.pose;
                    // body-frame wave-frequency velocity, by difference of the wave pose
                    let v = m
                        .last_wave
                        .map(|q| rotation(m.hull.eta.z).transpose() * (p - q) / dt)
                        .unwrap_or_else(Vec3::zeros);
                    m.last_wave = Some(p);
                    (p, v)
                }
            };
            let meas = m
                .sensor
                .measure(&(m.hull.eta + wave_pose), &(m.hull.nu + wave_vel));
            let mut feedforward = Vec3::zeros();
            m.estimate = match &mut m.observer {
                None => HullState {
                    eta: meas.eta,
                    nu: meas.nu,
                },
                Some(o) => {
                    let e = o.step(meas.eta, m.tau, dt).map_err(est_err)?;
                    if m.bias_ff {
                        feedforward = -(rotation(e.eta.z).transpose() * e.bias);
                    }
                    HullState {
                        eta: e.eta,
                        nu: e.nu,
                    }
                }
            };
            // the manoeuvre layer
            let mut views = [PeerView {
                name: "",
                state: None,
            }; MAX_NEIGHBOURS];
            for (k, ((j, _), st)) in neighbours.iter().zip(m.inbox.iter()).enumerate() {
                views[k] = PeerView {
                    name: &self.formation.names[*j],
                    state: st.map(|(p, _)| p),
                };
            }
            let heading = heading0 + m.rotation;
            let slot = FormationSlot {
                offset: m.slot_offset,
                centroid: self.centroid,
                heading_rad: heading,
            };
            let ctx = ManoeuvreContext {
                t_s: self.t,
                dt_s: dt,
                eta: m.estimate.eta,
                nu: m.estimate.nu,
                peers: &views[..neighbours.len()],
                wind_from_rad: wind.from_rad,
                wind_speed_m_per_s: wind.speed_m_per_s,
                slot: Some(slot),
            };
            // named protocol conditions, on this module's estimate (goal: its current set point)
            if let Some(p) = &mut self.protocol {
                let n = p.conditions.len();
                for (k, (_, c)) in p.conditions.iter().enumerate() {
                    let env = EvalEnv {
                        ctx: &ctx,
                        time_in_manoeuvre_s: 0.0,
                        goal: m.reference.eta,
                        target: None,
                        berth_offset: Vec3::zeros(),
                    };
                    p.held[i * n + k] =
                        c.evaluate(&env, &mut p.timers[i * n + k])
                            .map_err(|source| SimError::Condition {
                                module: m.name.clone(),
                                source,
                            })?;
                }
            }
            let first_event = m.events.len();
            let sp = m
                .supervisor
                .step(&ctx, &m.commands, &mut m.events)
                .map_err(|source| SimError::Supervisor {
                    module: m.name.clone(),
                    source,
                })?;
            m.commands.clear();
            if let Some(p) = &mut self.protocol {
                for e in &m.events[first_event..] {
                    p.sup_events.push((i, e.clone()));
                }
            }
            m.events.clear();
            m.reference = sp.reference;
            m.coordinated = sp.coupling;
            m.rotation = sp.formation_rotation_rad;
            m.mode = sp.spec as u16;
            // coordinated coupling from the inbox (eqs 17–19), δ_ij rotated with the formation
            let heading = heading0 + m.rotation;
            let coupling = if m.coordinated {
                // only neighbours that are themselves in a coordinated mode are in the formation
                coupling_sum(
                    &m.estimate.eta,
                    neighbours
                        .iter()
                        .zip(m.inbox.iter())
                        .filter_map(|((_, d), p)| {
                            p.filter(|(_, c)| *c)
                                .map(|(p, _)| (p.eta, Formation::delta_earth(d, heading)))
                        }),
                )
            } else {
                Vec3::zeros()
            };
            let input = ControlInput {
                eta: m.estimate.eta,
                nu: m.estimate.nu,
                reference: &m.reference,
                coupling,
                feedforward,
            };
            let tau_cmd = m
                .ctrl
                .compute(&input, dt)
                .map_err(|source| SimError::Control {
                    module: m.name.clone(),
                    source,
                })?;
            let demand = if sp.thrust_enabled {
                tau_cmd
            } else {
                Vec3::zeros()
            };
            let saturated = match &mut m.actuation {
                None => {
                    m.tau = saturate(&demand, &s.controller.force_limit);
                    m.tau != demand
                }
                Some(a) => {
                    let alloc_err = |source| SimError::Alloc {
                        module: m.name.clone(),
                        source,
                    };
                    let alloc = *a
                        .allocator
                        .allocate(demand, a.thrusters.states(), dt)
                        .map_err(alloc_err)?;
                    m.tau = a.thrusters.step(alloc.commands(), dt).map_err(alloc_err)?;
                    alloc.saturated
                }
            };
            m.ctrl.actuator_saturated(saturated || !sp.thrust_enabled);
            // metrics on the true LF pose, body-frame error
            let e = pose_error(&m.hull.eta, &m.reference.eta);
            let eb = rotation(m.hull.eta.z).transpose() * Vec3::new(e.x, e.y, 0.0);
            let err = Vec3::new(eb.x, eb.y, e.z);
            m.stats.record(self.t, dt, &err, &m.tau, band_pos, band_yaw);
            if log_this && i < n_log {
                self.log.rows.push(LogRow {
                    t: self.t,
                    module: i as u32,
                    eta: m.hull.eta,
                    nu: m.hull.nu,
                    tau: m.tau,
                    eta_d: m.reference.eta,
                    err,
                    mode: m.mode,
                });
            }
            // plant
            let mut load = m.env.advance(dt);
            m.loads.retain(|l| l.until > self.t);
            for l in &m.loads {
                load += l.load;
            }
            let wind_body = m.env.wind_body(m.hull.eta.z, self.model.params.length_m);
            let current = m.env.current_earth();
            m.hull = rk4_step(
                &self.model,
                &m.hull,
                &(m.tau + wind_body),
                &load,
                &current,
                dt,
            );
            if !crate::math::all_finite(&m.hull.eta) || !crate::math::all_finite(&m.hull.nu) {
                return Err(SimError::Diverged {
                    module: m.name.clone(),
                    t: self.t,
                });
            }
        }
        if self.t >= s.metrics.relative_from_s {
            for (k, &(a, b, d)) in self.edges.iter().enumerate() {
                let heading = heading0 + self.modules[a].rotation;
                let rel = pose_error(
                    &pose_error(&self.modules[a].hull.eta, &self.modules[b].hull.eta),
                    &Formation::delta_earth(&d, heading),
                );
                let p = rel.x.hypot(rel.y);
                let st = &mut self.edge_stats[k];
                st[0] = st[0].max(p);
                st[1] = st[1].max(rel.z.abs());
                st[2] = p;
            }
        }
        if self.protocol.is_some() {
            // hull separation (centre to centre) between every pair (protocol fleets are small)
            for a in 0..self.modules.len() {
                for b in a + 1..self.modules.len() {
                    let d = self.modules[a].hull.eta - self.modules[b].hull.eta;
                    self.min_separation = self.min_separation.min(d.x.hypot(d.y));
                }
            }
        }
        self.steps += 1;
        self.t = self.steps as f64 * dt;
        match &mut self.protocol {
            None => self.exchange_direct(),
            Some(p) => {
                if self.steps.is_multiple_of(p.state_every) {
                    for i in 0..self.modules.len() {
                        let e = self.modules[i].estimate;
                        let st = PeerState {
                            eta: e.eta,
                            nu: e.nu,
                            stamp_s: self.t,
                        };
                        let c = self.modules[i].coordinated;
                        for &(j, _) in &self.formation.neighbours[i] {
                            p.net.send(self.t, i, j, Payload::State(st, c))?;
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// The protocol state of a module's automaton, if it runs one.
    pub fn protocol_state(&self, module: usize) -> Option<&str> {
        self.protocol
            .as_ref()
            .and_then(|p| p.engine.state_of(module))
    }

    /// Run to the end; `progress` is called with the fraction done about 100 times.
    pub fn run(mut self, mut progress: impl FnMut(f64)) -> Result<RunOutput, SimError> {
        let s = &self.loaded.scenario;
        let total = (s.duration_s / s.dt_s).round() as u64;
        let every = (total / 100).max(1);
        let start = Instant::now();
        for k in 0..total {
            self.step()?;
            if k % every == 0 {
                progress(k as f64 / total as f64);
            }
        }
        let wall = start.elapsed().as_secs_f64();
        Ok(self.finish(wall))
    }

    /// Stop here and summarise (wall time not measured), for callers that step by hand.
    pub fn finish_now(self) -> RunOutput {
        self.finish(0.0)
    }

    fn finish(self, wall_s: f64) -> RunOutput {
        let s = &self.loaded.scenario;
        let modules = self
            .modules
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let mut sum = m.stats.summary(&m.name, s.dt_s);
                if let Some(a) = &m.actuation {
                    let w = a.thrusters.wear();
                    sum.peak_thrust_n = w.peak_thrust_n;
                    sum.thruster_travel_rad = w.angle_travel_rad;
                    sum.thrust_travel_n = w.thrust_travel_n;
                }
                sum.manoeuvre_switches = m.supervisor.switch_log().len();
                sum.final_manoeuvre = m.supervisor.active().to_string();
                sum.protocol_state = self.protocol_state(i).map(str::to_string);
                sum
            })
            .collect();
        let mut switches: Vec<ModuleSwitch> = self
            .modules
            .iter()
            .flat_map(|m| {
                m.supervisor.switch_log().iter().map(|sw| ModuleSwitch {
                    module: m.name.clone(),
                    switch: sw.clone(),
                })
            })
            .collect();
        switches.sort_by(|a, b| a.switch.t_s.total_cmp(&b.switch.t_s));
        let summary = Summary {
            scenario: s.name.clone(),
            duration_s: self.t,
            steps: self.steps,
            wall_s,
            real_time_factor: if wall_s > 0.0 {
                self.t / wall_s
            } else {
                f64::INFINITY
            },
            module_count: self.modules.len(),
            modules,
            edges: self
                .edges
                .iter()
                .zip(&self.edge_stats)
                .map(|(&(a, b, _), st)| EdgeSummary {
                    a: self.modules[a].name.clone(),
                    b: self.modules[b].name.clone(),
                    peak_rel_pos_error_m: st[0],
                    peak_rel_yaw_error_deg: st[1].to_degrees(),
                    final_rel_pos_error_m: st[2],
                })
                .collect(),
            peak_relative_pos_error_m: self.edge_stats.iter().map(|s| s[0]).fold(0.0, f64::max),
            min_separation_m: self
                .min_separation
                .is_finite()
                .then_some(self.min_separation),
            final_spacing_error_m: self.edge_stats.iter().map(|s| s[2]).fold(0.0, f64::max),
            network: self.protocol.as_ref().map(|p| p.net.stats()),
        };
        let protocol_trace = self
            .protocol
            .map(|mut p| p.engine.take_trace())
            .unwrap_or_default();
        RunOutput {
            summary,
            log: self.log,
            switches,
            protocol_trace,
        }
    }
}
