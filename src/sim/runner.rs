//! The simulation loop: a thin shell around the plant, sensors, controllers and the manoeuvre
//! layer. Per step, for every module in index order:
//!
//! 1. timed events due at t are applied (in file order);
//! 2. sense: η, ν plus noise (and wave-frequency motion) → estimate;
//! 3. the manoeuvre layer gives the set point; the coupling Σ(η_i − η_j − δ_ij) of eqs (17)–(19)
//!    is formed from the neighbour states in the module's inbox;
//! 4. DSC → τ_cmd → saturation/allocation → τ actually applied;
//! 5. RK4 step of eqs (1)–(2) under τ + τ_env;
//! 6. every module publishes its estimate to its neighbours' inboxes.
//!
//! Everything random is seeded from the scenario seed and the module index, so a run is
//! bit-identical from its file and seed.

use super::log::{Log, LogRow};
use super::scenario::{EstimatorSpec, EventAction, LoadedScenario, Startup, TimedEvent};
use super::summary::{EdgeSummary, ErrorStats, Summary};
use crate::allocation::{AllocError, Allocator, ThrusterSpec, Thrusters};
use crate::control::coordinated::coupling_sum;
use crate::control::{ControlError, ControlInput, Controller, Dsc, saturate};
use crate::estimation::{EstimationError, PassiveObserver, WaveMotion};
use crate::formation::{Formation, FormationError};
use crate::math::{Vec3, pose_error, rotation};
use crate::plant::environment::EnvironmentError;
use crate::plant::sensor::{Sensor, SensorError};
use crate::plant::{Environment, HullState, VesselModel, rk4_step};
use crate::types::{PeerState, Reference};
use std::time::Instant;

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
    /// An event names a module that does not exist.
    #[error("event at {at_s} s names unknown module '{module}'")]
    UnknownModule {
        /// Event time.
        at_s: f64,
        /// Name.
        module: String,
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

/// One module's simulation state.
#[derive(Debug)]
pub struct ModuleSim {
    /// Name.
    pub name: String,
    /// True LF state.
    pub hull: HullState,
    env: Environment,
    sensor: Sensor,
    /// The controller.
    pub ctrl: Dsc,
    /// Current set point.
    pub reference: Reference,
    /// Coordinated coupling on.
    pub coordinated: bool,
    /// Thrust enabled.
    pub thrust_enabled: bool,
    /// Last applied τ.
    pub tau: Vec3,
    /// Estimated state (what the controller and the neighbours see).
    pub estimate: HullState,
    /// inbox[k]: last state received from neighbour k (formation.neighbours order).
    pub inbox: Vec<Option<PeerState>>,
    loads: Vec<ActiveLoad>,
    stats: ErrorStats,
    mode: u16,
    /// Thrusters and their allocator (None: per-axis saturation).
    pub actuation: Option<Actuation>,
    waves: Option<WaveMotion>,
    last_wave: Option<Vec3>,
    observer: Option<PassiveObserver>,
    bias_ff: bool,
}

/// A module's thrusters and allocator (they do not share state: failures go to both).
#[derive(Debug)]
pub struct Actuation {
    /// The actuator bank (what the plant receives).
    pub thrusters: Thrusters,
    /// The allocator.
    pub allocator: Allocator,
}

/// The output of a run.
#[derive(Clone, Debug)]
pub struct RunOutput {
    /// Summary figures.
    pub summary: Summary,
    /// Decimated log.
    pub log: Log,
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
    events: Vec<(f64, Option<usize>, EventAction)>,
    next_event: usize,
    /// Simulation time (s).
    pub t: f64,
    /// Steps taken.
    pub steps: u64,
    log: Log,
    /// Formation heading used to rotate δ_ij (rad).
    pub formation_heading: f64,
    /// Edge list (a, b, δ_ab in the formation frame) and per-edge [peak pos, peak yaw, last pos].
    edges: Vec<(usize, usize, Vec3)>,
    edge_stats: Vec<[f64; 3]>,
}

/// Manoeuvre names known to the log (index = mode id).
const MODES: [&str; 2] = ["dp", "coordinated_dp"];

impl Simulation {
    /// Build every module from the scenario.
    pub fn new(loaded: LoadedScenario) -> Result<Self, SimError> {
        let s = &loaded.scenario;
        let formation = Formation::build(&s.fleet)?;
        let model = VesselModel::new(loaded.vessel.clone())?;
        let mut modules = Vec::with_capacity(formation.len());
        for i in 0..formation.len() {
            let name = formation.names[i].clone();
            let ctrl = Dsc::from_spec(&s.controller, &loaded.vessel).map_err(|source| {
                SimError::Control {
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
            modules.push(ModuleSim {
                env: Environment::new(s.environment.clone(), sub_seed(s.seed, i, 1))?,
                sensor: Sensor::new(s.sensors, sub_seed(s.seed, i, 2))?,
                ctrl,
                reference: Reference::hold(match s.startup {
                    Startup::DpAtSetpoint => formation.slots[i],
                    Startup::DpAtStart => formation.starts[i],
                }),
                coordinated: false,
                thrust_enabled: true,
                tau: Vec3::zeros(),
                estimate: hull,
                inbox: vec![None; formation.neighbours[i].len()],
                loads: Vec::with_capacity(4),
                stats: ErrorStats::default(),
                mode: 0,
                actuation,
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
            let idx = match module {
                None => None,
                Some(n) => Some(
                    formation
                        .index_of(n)
                        .ok_or_else(|| SimError::UnknownModule {
                            at_s: *at_s,
                            module: n.clone(),
                        })?,
                ),
            };
            events.push((*at_s, idx, action.clone()));
        }
        // stable sort: same-time events keep file order
        events.sort_by(|a, b| a.0.total_cmp(&b.0));
        let n_log = formation.len().min(s.log.max_modules);
        let steps_total = (s.duration_s / s.dt_s).round() as usize;
        let log = Log {
            modules: formation.names.clone(),
            modes: MODES.iter().map(|m| m.to_string()).collect(),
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
            formation_heading: formation.heading0,
            loaded,
            formation,
            model,
            modules,
            events,
            next_event: 0,
            t: 0.0,
            steps: 0,
            log,
            edges,
            edge_stats,
        };
        sim.exchange();
        Ok(sim)
    }

    fn apply_events(&mut self) -> Result<(), SimError> {
        while self.next_event < self.events.len() && self.events[self.next_event].0 <= self.t + 1e-9
        {
            let (_, target, action) = self.events[self.next_event].clone();
            let range = match target {
                Some(i) => i..i + 1,
                None => 0..self.modules.len(),
            };
            for i in range {
                let m = &mut self.modules[i];
                match &action {
                    EventAction::Command(c) => match c.manoeuvre.as_str() {
                        "coordinated_dp" => {
                            m.coordinated = true;
                            m.mode = 1;
                            m.reference = Reference::hold(self.formation.slots[i]);
                        }
                        _ => {
                            m.coordinated = false;
                            m.mode = 0;
                            if let Some(p) = c.offset {
                                m.reference = Reference::hold(Vec3::from(p));
                            }
                        }
                    },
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
                    EventAction::Operator(_) => {}
                }
            }
            self.next_event += 1;
        }
        Ok(())
    }

    /// Perfect neighbour exchange (the network seam: controllers read only their inbox).
    fn exchange(&mut self) {
        for i in 0..self.modules.len() {
            for k in 0..self.formation.neighbours[i].len() {
                let j = self.formation.neighbours[i][k].0;
                let e = self.modules[j].estimate;
                self.modules[i].inbox[k] = Some(PeerState {
                    eta: e.eta,
                    nu: e.nu,
                    stamp_s: self.t,
                });
            }
        }
    }

    /// Advance one step.
    pub fn step(&mut self) -> Result<(), SimError> {
        self.apply_events()?;
        let s = &self.loaded.scenario;
        let dt = s.dt_s;
        let band_pos = s.metrics.settle_pos_m;
        let band_yaw = s.metrics.settle_yaw_deg.to_radians();
        let log_this = self.steps.is_multiple_of(s.log.every_n_steps as u64);
        let n_log = s.log.max_modules;
        let heading = self.formation_heading - self.formation.heading0;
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
            // coordinated coupling from the inbox (eqs 17–19)
            let coupling = if m.coordinated {
                let est = m.estimate.eta;
                coupling_sum(
                    &est,
                    neighbours
                        .iter()
                        .zip(m.inbox.iter())
                        .filter_map(|((_, d), p)| {
                            p.map(|p| (p.eta, Formation::delta_earth(d, heading)))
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
            let demand = if m.thrust_enabled {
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
            m.ctrl.actuator_saturated(saturated);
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
            let wind = m.env.wind_body(m.hull.eta.z, self.model.params.length_m);
            let current = m.env.current_earth();
            m.hull = rk4_step(&self.model, &m.hull, &(m.tau + wind), &load, &current, dt);
            if !crate::math::all_finite(&m.hull.eta) || !crate::math::all_finite(&m.hull.nu) {
                return Err(SimError::Diverged {
                    module: m.name.clone(),
                    t: self.t,
                });
            }
        }
        if self.t >= s.metrics.relative_from_s {
            for (k, &(a, b, d)) in self.edges.iter().enumerate() {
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
        self.steps += 1;
        self.t = self.steps as f64 * dt;
        self.exchange();
        Ok(())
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
            .map(|m| {
                let mut sum = m.stats.summary(&m.name, s.dt_s);
                if let Some(a) = &m.actuation {
                    let w = a.thrusters.wear();
                    sum.peak_thrust_n = w.peak_thrust_n;
                    sum.thruster_travel_rad = w.angle_travel_rad;
                    sum.thrust_travel_n = w.thrust_travel_n;
                }
                sum
            })
            .collect();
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
        };
        RunOutput {
            summary,
            log: self.log,
        }
    }
}
