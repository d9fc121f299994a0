//! The config stage as a value: [`resolve`] turns a loaded scenario into a [`Resolved`], with
//! every name resolved once (module names to indices, manoeuvre names to library specs,
//! automata to a bound protocol system, condition peers to modules) and every part checked,
//! so that the world ([`super::assemble::build_world`]) and each module's stack
//! ([`super::assemble::build_stack`]) are built from it without looking anything up by name.
//! A host holds the `Resolved` and builds only what it runs: the simulator builds the world
//! and every stack, `flotilla world` the world, `flotilla node` its one stack.

use std::sync::Arc;

use super::error::SimError;
use super::events::ResolvedAction;
pub(crate) use super::events::ResolvedEvent;
use super::library::{self, LibraryError};
use super::scenario::{EstimatorSpec, EventAction, LoadedScenario, Startup, TimedEvent};
use crate::allocation::{Allocator, AllocatorConfig, ThrusterSpec};
use crate::control::{ControllerModel, ControllerSpec, Dsc};
use crate::estimation::{PassiveObserver, WaveMotion};
use crate::formation::Formation;
use crate::manoeuvre::{ManoeuvreError, ManoeuvreLibrary};
use crate::math::{Vec3, rotate_offset, wrap_angle};
use crate::network::Network;
use crate::onboard::{
    FormationFrame, MAX_NEIGHBOURS, NamedConditions, Neighbour, OnboardError, Payload, WindReading,
};
use crate::plant::sensor::Sensor;
use crate::plant::{Environment, VesselModel};
use crate::protocol::instance::OperatorCommand;
use crate::protocol::loader::ManoeuvreNames;
use crate::protocol::semantics::System;
use crate::supervisor::{StartIn, Supervisor, SupervisorConfig};
use crate::types::{ModuleId, PeerState, ResolvedCommand};
use crate::units::TimeStep;
use crate::world::Hull;

/// Distinct seeds per module and per random source, derived from the scenario seed.
pub(crate) fn sub_seed(seed: u64, module: usize, source: u64) -> u64 {
    // SplitMix64 finaliser over (seed, module, source).
    crate::math::mix64(
        seed ^ (module as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ source.wrapping_mul(0xD1B5_4A32_D192_ED03),
    )
}

/// Random source numbers of [`sub_seed`] (fixed: they make a run reproducible from its seed).
pub(crate) mod source {
    /// The environment's drift.
    pub const ENVIRONMENT: u64 = 1;
    /// Sensor noise.
    pub const SENSOR: u64 = 2;
    /// Wave-frequency motion.
    pub const WAVES: u64 = 3;
    /// The network (module `usize::MAX`).
    pub const NETWORK: u64 = 4;
}

/// The vessel class every module of the fleet shares: its model validated once, the
/// controller's model with the scenario's model error applied once, the actuators.
pub(crate) struct VesselClass {
    /// The plant model (eqs 1–3), validated.
    pub model: VesselModel,
    /// The controller as configured.
    pub controller: ControllerSpec,
    /// What the controller (and the observer) believe: the model times the model error (one
    /// copy for the fleet: every module's law reads it, so its lines stay in cache).
    pub believed: std::sync::Arc<ControllerModel>,
    /// The feedback law as built for the class: each module's law is a clone of it (its
    /// parameters shared, its state its own).
    pub law: Dsc,
    /// The thrusters and their allocator, or `None`: per-axis saturation at
    /// `controller.force_limit`.
    pub thrusters: Option<(Vec<ThrusterSpec>, AllocatorConfig)>,
    /// Where the controller's η, ν come from.
    pub estimator: EstimatorSpec,
}

/// One module's configuration: everything of its stack that differs between modules.
pub(crate) struct ModuleConfig {
    /// Its name (messages, traces).
    pub name: String,
    /// Pose at start-up.
    pub start: Vec3,
    /// Its neighbours in the formation graph (at most [`MAX_NEIGHBOURS`], checked).
    pub neighbours: Vec<Neighbour>,
    /// The formation frame.
    pub frame: FormationFrame,
    /// Commands queued for the first step (DP to the set point at t = 0, Fig. 4 style).
    pub initial_commands: Vec<ResolvedCommand>,
}

impl ModuleConfig {
    /// What the module's stack broadcasts before its first step: the start pose at rest, not
    /// coordinated (`OnboardStack::broadcast` of a new stack; a test checks they agree). The
    /// initial neighbour exchange of a fleet without a protocol uses it, so a host need not
    /// build a neighbour's stack to know it.
    pub fn initial_broadcast(&self) -> (PeerState, bool) {
        (
            PeerState {
                eta: self.start,
                nu: Vec3::zeros(),
                stamp_s: 0.0,
            },
            false,
        )
    }
}

/// The protocol part of a scenario, bound to the fleet once.
pub(crate) struct ProtocolConfig {
    /// The automata bound to the fleet's modules.
    pub system: Arc<System>,
    /// The named conditions, their peers resolved to modules.
    pub conditions: NamedConditions,
    /// The network model.
    pub network: crate::network::NetworkSpec,
    /// State broadcast every this many steps.
    pub state_every: u64,
}

/// The world side's configuration (one hull per module is built from it).
pub(crate) struct WorldConfig {
    /// The scenario seed.
    pub seed: u64,
    /// The environment.
    pub environment: std::sync::Arc<crate::plant::EnvironmentSpec>,
    /// The sensors.
    pub sensors: crate::plant::sensor::SensorSpec,
    /// Wave-frequency motion, if any.
    pub waves: Option<crate::estimation::WaveSpec>,
}

/// A scenario resolved: what the world and each module's stack are built from.
pub(crate) struct Resolved {
    /// The fleet: names, starts, slots, the neighbour graph.
    pub formation: Formation,
    /// The vessel class every module uses.
    pub class: VesselClass,
    /// The manoeuvre library every supervisor shares (condition peers resolved).
    pub library: Arc<ManoeuvreLibrary>,
    /// The supervisors' configuration.
    pub supervisor: SupervisorConfig,
    /// The control period.
    pub dt: TimeStep,
    /// The wind as the anemometers read it.
    pub wind: WindReading,
    /// Per module, by index.
    pub modules: Vec<ModuleConfig>,
    /// The world side.
    pub world: WorldConfig,
    /// The protocol, if the scenario runs one.
    pub protocol: Option<ProtocolConfig>,
    /// The events, modules and commands resolved, sorted by time (stable: file order).
    pub events: Vec<ResolvedEvent>,
}

impl Resolved {
    /// The number of modules.
    pub fn len(&self) -> usize {
        self.modules.len()
    }

    /// The network model of the protocol (its own random stream per sender), if any, with the
    /// state period in steps. Every host that sends protocol messages builds its own copy.
    pub fn build_network(&self) -> Result<Option<(Network<Payload>, u64)>, SimError> {
        let Some(p) = &self.protocol else {
            return Ok(None);
        };
        let net = Network::from_spec(
            &p.network,
            &self.formation.names,
            sub_seed(self.world.seed, usize::MAX, source::NETWORK),
        )?;
        Ok(Some((net, p.state_every)))
    }
}

/// Resolve `loaded`: every name once, every part checked (a world or a stack built from the
/// result fails only where the scenario itself is not to blame).
pub(crate) fn resolve(loaded: &LoadedScenario) -> Result<Resolved, SimError> {
    let s = &loaded.scenario;
    let base = loaded
        .origin
        .parent()
        .unwrap_or(std::path::Path::new("."))
        .to_path_buf();
    let formation = Formation::build(&s.fleet)?;
    let model = VesselModel::new(loaded.vessel.clone())?;
    let mut library = library::manoeuvres(&s.manoeuvres, &base)?;
    // the peers the specs' conditions name, by module from here on (names resolved once)
    let module_of = |n: &str| formation.module_of(n);
    library
        .resolve_peers(&module_of)
        .map_err(LibraryError::from)?;
    let library = Arc::new(library);
    let sup_config = SupervisorConfig {
        default_blend_s: 3.0,
        blend_override_s: s.blend_s,
        start: match s.startup {
            Startup::DpAtStart => StartIn::Dp,
            Startup::DpAtSetpoint => StartIn::Off,
        },
    };
    let dp = library.dp_id();
    let thrusters: Option<(Vec<ThrusterSpec>, AllocatorConfig)> =
        s.thrusters.as_ref().map(|setup| {
            let specs = if setup.specs.is_empty() {
                ThrusterSpec::module_corners().to_vec()
            } else {
                setup.specs.clone()
            };
            (specs, setup.allocator.clone())
        });
    // the protocol: automata bound to the fleet once
    let protocol = resolve_protocol(loaded, &formation, &library, &base)?;
    let first = formation.names.first().cloned().unwrap_or_default();
    let control_err = |module: &str| {
        let module = module.to_string();
        move |source| SimError::Control { module, source }
    };
    // the model the controller and the observer believe in, the model error applied once
    let believed = ControllerModel::from_params(&model.params, &s.controller.model_error)
        .map_err(control_err(&first))?;
    let believed = std::sync::Arc::new(believed);
    let law = Dsc::from_model(&s.controller, believed.clone()).map_err(control_err(&first))?;
    let class = VesselClass {
        model,
        controller: s.controller.clone(),
        believed,
        law,
        thrusters,
        estimator: s.estimator.clone(),
    };
    let world = WorldConfig {
        seed: s.seed,
        environment: std::sync::Arc::new(s.environment.clone()),
        sensors: s.sensors,
        waves: s.waves,
    };
    let modules = module_configs(s, &formation, dp)?;
    let mut r = Resolved {
        formation,
        class,
        library,
        supervisor: sup_config,
        dt: TimeStep::from(s.dt_s),
        wind: WindReading {
            from_rad: s.environment.wind.from_rad,
            speed_m_per_s: s.environment.wind.speed_m_per_s,
        },
        modules,
        world,
        protocol,
        events: Vec::new(),
    };
    check_parts(&r)?;
    r.events = resolve_events(&s.events, &r)?;
    Ok(r)
}

/// The protocol part of `loaded`, its automata bound to `formation` once, or `None`.
fn resolve_protocol(
    loaded: &LoadedScenario,
    formation: &Formation,
    library: &ManoeuvreLibrary,
    base: &std::path::Path,
) -> Result<Option<ProtocolConfig>, SimError> {
    let s = &loaded.scenario;
    let Some(p) = &s.protocol else {
        return Ok(None);
    };
    let module_of = |n: &str| formation.module_of(n);
    let names = ManoeuvreNames::with_library(library);
    let automata = library::automata(&p.automata, base, &names)?;
    // offsets an instance supplies must be ones its automaton declares (a typo would
    // otherwise be silently ignored)
    for inst in &p.instances {
        if let Some(a) = automata.iter().find(|a| a.name == inst.automaton) {
            for k in inst.offsets.keys() {
                if !a.offset_params.contains(k) {
                    return Err(SimError::BadInstance {
                        module: inst.module.clone(),
                        what: format!(
                            "offset '{k}' is not declared by automaton '{}' (offset_params: {:?})",
                            a.name, a.offset_params
                        ),
                    });
                }
            }
        }
    }
    // a Peer(role) domain or a Role(role) source naming a role no automaton plays
    for a in &automata {
        for r in &a.roles {
            if !automata.iter().any(|b| &b.roles[0] == r) {
                return Err(SimError::BadInstance {
                    module: "-".into(),
                    what: format!(
                        "automaton '{}' refers to role '{r}', which no automaton plays",
                        a.name
                    ),
                });
            }
        }
    }
    let system = Arc::new(System::bind(automata, &formation.names, &p.instances)?);
    // checked here, built by each host that sends (`Resolved::build_network`)
    Network::<Payload>::from_spec(
        &p.network,
        &formation.names,
        sub_seed(s.seed, usize::MAX, source::NETWORK),
    )?;
    let state_every = ((p.state_period_s / s.dt_s).round() as u64).max(1);
    let conditions: NamedConditions = p
        .conditions
        .iter()
        .map(|(k, c)| {
            let mut c = c.clone();
            c.resolve_peers(&module_of)
                .map(|()| (k.clone(), c))
                .map_err(|e| match e {
                    ManoeuvreError::UnknownPeer(p) => ManoeuvreError::Spec {
                        file: loaded.origin.clone(),
                        message: format!(
                            "protocol.conditions[{k}] names peer '{p}', which is not \
                             a module of the fleet"
                        ),
                    },
                    e => e,
                })
        })
        .collect::<Result<_, _>>()
        .map_err(LibraryError::from)?;
    Ok(Some(ProtocolConfig {
        system,
        conditions,
        network: p.network.clone(),
        state_every,
    }))
}

/// One [`ModuleConfig`] per module of `formation` (neighbour limit checked).
fn module_configs(
    s: &super::scenario::Scenario,
    formation: &Formation,
    dp: crate::types::SpecId,
) -> Result<Vec<ModuleConfig>, SimError> {
    let centroid = formation.slot_centroid();
    let mut modules = Vec::with_capacity(formation.len());
    for i in 0..formation.len() {
        let name = formation.names[i].clone();
        let neighbours: Vec<Neighbour> = formation.neighbours[i]
            .iter()
            .map(|&(j, delta)| Neighbour {
                module: ModuleId::new(j),
                name: formation.names[j].clone(),
                delta,
            })
            .collect();
        if neighbours.len() > MAX_NEIGHBOURS {
            return Err(SimError::Onboard {
                module: name,
                source: OnboardError::TooManyNeighbours(neighbours.len()),
            });
        }
        let d = formation.slots[i] - centroid;
        let slot_offset = rotate_offset(&Vec3::new(d.x, d.y, wrap_angle(d.z)), -formation.heading0);
        let mut initial_commands = Vec::new();
        if s.startup == Startup::DpAtSetpoint {
            let p = formation.slots[i];
            initial_commands.push(ResolvedCommand {
                spec: dp,
                target: None,
                offset: Some([p.x, p.y, p.z]),
            });
        }
        modules.push(ModuleConfig {
            name,
            start: formation.starts[i],
            neighbours,
            frame: FormationFrame {
                heading0_rad: formation.heading0,
                centroid,
                slot_offset,
            },
            initial_commands,
        });
    }
    Ok(modules)
}

/// Build, once and for the first module, every part of a hull and of a stack that can refuse
/// the scenario (the world's models, the controller, the supervisor, the allocator, the
/// observer), so that a host building only the world, or only one stack, refuses the same
/// scenarios as the simulator, with the same error. Builds no stack.
fn check_parts(r: &Resolved) -> Result<(), SimError> {
    let Some(m) = r.modules.first() else {
        return Ok(());
    };
    build_hull(r, ModuleId::new(0))?;
    build_parts(r, m)?;
    Ok(())
}

/// The hull of module `i`.
pub(crate) fn build_hull(r: &Resolved, i: ModuleId) -> Result<Hull, SimError> {
    let w = &r.world;
    let m = &r.modules[i.index()];
    let waves = match &w.waves {
        None => None,
        Some(spec) => Some(
            WaveMotion::new(spec, sub_seed(w.seed, i.index(), source::WAVES)).map_err(
                |source| SimError::Estimation {
                    module: m.name.clone(),
                    source,
                },
            )?,
        ),
    };
    Hull::new(
        m.start,
        Environment::new(
            w.environment.clone(),
            sub_seed(w.seed, i.index(), source::ENVIRONMENT),
        )?,
        Sensor::new(w.sensors, sub_seed(w.seed, i.index(), source::SENSOR))?,
        waves,
        r.class
            .thrusters
            .as_ref()
            .map(|(specs, _)| specs.as_slice()),
    )
    .map_err(|source| SimError::World {
        module: m.name.clone(),
        source,
    })
}

/// The parts of module `m`'s stack: controller, supervisor, actuation, estimator.
pub(crate) fn build_parts(
    r: &Resolved,
    m: &ModuleConfig,
) -> Result<
    (
        Dsc,
        Supervisor,
        crate::onboard::Actuation,
        crate::onboard::Estimator,
    ),
    SimError,
> {
    let c = &r.class;
    // the class's law (the model error applied once, in `resolve`; parameters shared)
    let controller = c.law.clone();
    let supervisor = Supervisor::new(r.library.clone(), r.supervisor).map_err(|source| {
        SimError::Supervisor {
            module: m.name.clone(),
            source,
        }
    })?;
    let actuation = match &c.thrusters {
        Some((specs, allocator)) => crate::onboard::Actuation::Thrusters(Box::new(
            Allocator::new(allocator, specs).map_err(|source| SimError::Alloc {
                module: m.name.clone(),
                source,
            })?,
        )),
        None => crate::onboard::Actuation::Saturation {
            limit: c.controller.force_limit,
        },
    };
    let estimator = match &c.estimator {
        EstimatorSpec::Raw => crate::onboard::Estimator::Raw,
        EstimatorSpec::Observer {
            gains,
            bias_feedforward,
        } => crate::onboard::Estimator::Observer {
            observer: Box::new(
                PassiveObserver::new(gains, c.believed.m, c.believed.linear_damping(), m.start)
                    .map_err(|source| SimError::Estimation {
                        module: m.name.clone(),
                        source,
                    })?,
            ),
            bias_feedforward: *bias_feedforward,
        },
    };
    Ok((controller, supervisor, actuation, estimator))
}

/// The scenario's events, their modules and commands resolved, random thruster failures drawn.
fn resolve_events(file: &[TimedEvent], r: &Resolved) -> Result<Vec<ResolvedEvent>, SimError> {
    let mut events = Vec::with_capacity(file.len());
    for e in file {
        resolve_event(e, r, &mut events)?;
    }
    // stable sort: same-time events keep file order
    events.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    Ok(events)
}

/// One file event into `out`: one resolved event, or one per module for a random failure and
/// for an operator command to every module.
fn resolve_event(
    TimedEvent {
        at_s,
        module,
        action,
    }: &TimedEvent,
    r: &Resolved,
    out: &mut Vec<ResolvedEvent>,
) -> Result<(), SimError> {
    let formation = &r.formation;
    let thruster_count = r.class.thrusters.as_ref().map(|(specs, _)| specs.len());
    let bad = |what: String| SimError::BadEvent { at_s: *at_s, what };
    let idx = match module {
        None => None,
        Some(n) => Some(
            formation
                .index_of(n)
                .ok_or_else(|| bad(format!("unknown module '{n}'")))?,
        ),
    };
    // a thruster event needs thrusters, and an index among them
    let thruster = |k: usize| match thruster_count {
        None => Err(bad(format!(
            "thruster {k} event but the scenario has no thrusters section"
        ))),
        Some(n) if k >= n => Err(bad(format!(
            "thruster index {k} out of range: the modules have {n} thrusters (0..{n})"
        ))),
        Some(_) => Ok(k),
    };
    let action = match action {
        EventAction::Command(c) => ResolvedAction::Command(
            r.library
                .resolve(c, |n| formation.index_of(n).map(ModuleId::new))
                .map_err(bad)?,
        ),
        EventAction::Disturbance { duration_s, load } => ResolvedAction::Disturbance {
            duration_s: duration_s.get(),
            load: Vec3::from(*load),
        },
        EventAction::FailThruster(k) => ResolvedAction::FailThruster(thruster(*k)?),
        EventAction::RestoreThruster(k) => ResolvedAction::RestoreThruster(thruster(*k)?),
        EventAction::StuckThruster(k) => ResolvedAction::StuckThruster(thruster(*k)?),
        EventAction::SensorFault { kind, duration_s } => ResolvedAction::SensorFault {
            kind: *kind,
            duration_s: duration_s.get(),
        },
        EventAction::Operator(cmd) => {
            let Some(p) = &r.protocol else {
                return Err(bad(format!(
                    "operator command '{cmd}' but the scenario has no protocol"
                )));
            };
            // resolved against each module's automaton: one event per module (for every
            // module, in module order, as the hosts offered it to each)
            let targets = match idx {
                Some(i) => i..i + 1,
                None => 0..formation.len(),
            };
            for i in targets {
                out.push(ResolvedEvent {
                    at_s: *at_s,
                    module: Some(ModuleId::new(i)),
                    action: ResolvedAction::Operator(OperatorCommand::resolve(
                        &p.system,
                        ModuleId::new(i),
                        cmd,
                    )),
                });
            }
            return Ok(());
        }
        EventAction::PowerLoss => ResolvedAction::PowerLoss,
        EventAction::FailRandomThruster { from_s, to_s } => {
            let Some(count) = thruster_count else {
                return Err(bad(
                    "random thruster failure but the scenario has no thrusters section".into(),
                ));
            };
            let targets = match idx {
                Some(i) => i..i + 1,
                None => 0..formation.len(),
            };
            for i in targets {
                // two uniform draws from the module's own stream: which thruster, and when
                let a = sub_seed(r.world.seed, i, 7);
                let b = sub_seed(a, i, 8);
                let k = (a % count as u64) as usize;
                let u = (b >> 11) as f64 / (1u64 << 53) as f64;
                out.push(ResolvedEvent {
                    at_s: from_s + u * (to_s - from_s),
                    module: Some(ModuleId::new(i)),
                    action: ResolvedAction::FailThruster(k),
                });
            }
            return Ok(());
        }
    };
    out.push(ResolvedEvent {
        at_s: *at_s,
        module: idx.map(ModuleId::new),
        action,
    });
    Ok(())
}
