//! Building a simulation from a loaded scenario: the world (one [`Hull`] per module, the
//! network) and one [`OnboardStack`] per module. Every name in the file is resolved here, once:
//! module names to indices, manoeuvre names to library specs, automata to a bound protocol
//! system; nothing is looked up by name while the simulation runs except inside traces.

use std::sync::Arc;

use super::error::SimError;
use super::library::{self, LibraryError};
use super::scenario::{EstimatorSpec, EventAction, LoadedScenario, Startup, TimedEvent};
use crate::allocation::{Allocator, ThrusterSpec};
use crate::control::Dsc;
use crate::estimation::{PassiveObserver, WaveMotion};
use crate::formation::Formation;
use crate::manoeuvre::{ManoeuvreError, ManoeuvreLibrary};
use crate::math::{Vec3, rotate_offset, wrap_angle};
use crate::network::Network;
use crate::onboard::{
    Actuation, Estimator, FormationFrame, Neighbour, OnboardStack, Payload, ProtocolPart,
    StackConfig, WindReading,
};
use crate::plant::sensor::Sensor;
use crate::plant::{Environment, VesselModel};
use crate::protocol::instance::ProtocolInstance;
use crate::protocol::loader::ManoeuvreNames;
use crate::protocol::semantics::System;
use crate::supervisor::{StartIn, Supervisor, SupervisorConfig};
use crate::types::{ModuleIndex, ResolvedCommand};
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

/// A scenario event with its module resolved to an index.
#[derive(Clone, Debug)]
pub(crate) struct ResolvedEvent {
    pub at_s: f64,
    pub module: Option<ModuleIndex>,
    pub action: EventAction,
    /// A `Command` action's command with its names resolved (once, here).
    pub command: Option<ResolvedCommand>,
}

/// The parts of a simulation, built.
pub(crate) struct Assembled {
    pub formation: Formation,
    pub model: VesselModel,
    pub library: Arc<ManoeuvreLibrary>,
    pub hulls: Vec<Hull>,
    pub stacks: Vec<OnboardStack>,
    pub events: Vec<ResolvedEvent>,
    pub network: Option<(Network<Payload>, u64)>,
}

pub(crate) fn assemble(loaded: &LoadedScenario) -> Result<Assembled, SimError> {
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
    let module_of = |n: &str| formation.names.iter().position(|m| m == n);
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
    let centroid = formation.slot_centroid();
    let thruster_specs: Option<Vec<ThrusterSpec>> = s.thrusters.as_ref().map(|setup| {
        if setup.specs.is_empty() {
            ThrusterSpec::module_corners().to_vec()
        } else {
            setup.specs.clone()
        }
    });
    // the protocol: automata bound to the fleet once, one instance per module that runs one
    let (system, network) = match &s.protocol {
        None => (None, None),
        Some(p) => {
            let names = ManoeuvreNames::with_library(&library);
            let automata = library::automata(&p.automata, &base, &names)?;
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
            let sys = Arc::new(System::bind(automata, &formation.names, &p.instances)?);
            let net = Network::from_spec(
                &p.network,
                &formation.names,
                sub_seed(s.seed, usize::MAX, 4),
            )?;
            let state_every = ((p.state_period_s / s.dt_s).round() as u64).max(1);
            let conditions: crate::onboard::NamedConditions = p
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
            (Some((sys, conditions)), Some((net, state_every)))
        }
    };
    let mut hulls = Vec::with_capacity(formation.len());
    let mut stacks = Vec::with_capacity(formation.len());
    for i in 0..formation.len() {
        let name = formation.names[i].clone();
        let control_err = |source| SimError::Control {
            module: name.clone(),
            source,
        };
        let alloc_err = |source| SimError::Alloc {
            module: name.clone(),
            source,
        };
        let est_err = |source| SimError::Estimation {
            module: name.clone(),
            source,
        };
        let start = formation.starts[i];
        // the world side
        let waves = match &s.waves {
            None => None,
            Some(w) => Some(WaveMotion::new(w, sub_seed(s.seed, i, 3)).map_err(est_err)?),
        };
        let hull = Hull::new(
            start,
            Environment::new(s.environment.clone(), sub_seed(s.seed, i, 1))?,
            Sensor::new(s.sensors, sub_seed(s.seed, i, 2))?,
            waves,
            thruster_specs.as_deref(),
        )
        .map_err(|source| SimError::World {
            module: name.clone(),
            source,
        })?;
        // the onboard side
        let controller = Dsc::from_spec(&s.controller, &loaded.vessel).map_err(control_err)?;
        let supervisor = Supervisor::new(library.clone(), sup_config).map_err(|source| {
            SimError::Supervisor {
                module: name.clone(),
                source,
            }
        })?;
        let actuation = match (&s.thrusters, &thruster_specs) {
            (Some(setup), Some(specs)) => Actuation::Thrusters(Box::new(
                Allocator::new(&setup.allocator, specs).map_err(alloc_err)?,
            )),
            _ => Actuation::Saturation {
                limit: s.controller.force_limit,
            },
        };
        let estimator = match &s.estimator {
            EstimatorSpec::Raw => Estimator::Raw,
            EstimatorSpec::Observer {
                gains,
                bias_feedforward,
            } => {
                let me = &s.controller.model_error;
                let m = loaded.vessel.mass_matrix() * me.mass_scale;
                let d = loaded.vessel.linear_damping() * me.damping_scale;
                Estimator::Observer {
                    observer: Box::new(PassiveObserver::new(gains, m, d, start).map_err(est_err)?),
                    bias_feedforward: *bias_feedforward,
                }
            }
        };
        let d = formation.slots[i] - centroid;
        let slot_offset = rotate_offset(&Vec3::new(d.x, d.y, wrap_angle(d.z)), -formation.heading0);
        // Fig. 4 style start: DP to the set point, commanded at t = 0.
        let mut initial_commands = Vec::new();
        if s.startup == Startup::DpAtSetpoint {
            let p = formation.slots[i];
            initial_commands.push(ResolvedCommand {
                spec: dp,
                target: None,
                offset: Some([p.x, p.y, p.z]),
            });
        }
        let protocol = system.as_ref().and_then(|(sys, conditions)| {
            ProtocolInstance::on_module(sys, i, &library).map(|instance| ProtocolPart {
                instance,
                conditions: conditions.clone(),
            })
        });
        let config = StackConfig {
            module: i,
            dt_s: TimeStep::from(s.dt_s),
            start,
            neighbours: formation.neighbours[i]
                .iter()
                .map(|&(j, delta)| Neighbour {
                    module: j,
                    name: formation.names[j].clone(),
                    delta,
                })
                .collect(),
            formation: FormationFrame {
                heading0_rad: formation.heading0,
                centroid,
                slot_offset,
            },
            wind: WindReading {
                from_rad: s.environment.wind.from_rad,
                speed_m_per_s: s.environment.wind.speed_m_per_s,
            },
            estimator,
            controller,
            supervisor,
            actuation,
            protocol,
            initial_commands,
        };
        let stack = OnboardStack::new(config).map_err(|source| SimError::Onboard {
            module: name.clone(),
            source,
        })?;
        hulls.push(hull);
        stacks.push(stack);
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
        let command = match action {
            EventAction::Command(c) => {
                Some(library.resolve(c, |n| formation.index_of(n)).map_err(bad)?)
            }
            _ => None,
        };
        if let EventAction::FailRandomThruster { from_s, to_s } = action {
            let Some(specs) = &thruster_specs else {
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
                let a = sub_seed(s.seed, i, 7);
                let b = sub_seed(a, i, 8);
                let k = (a % specs.len() as u64) as usize;
                let u = (b >> 11) as f64 / (1u64 << 53) as f64;
                events.push(ResolvedEvent {
                    at_s: from_s + u * (to_s - from_s),
                    module: Some(i),
                    action: EventAction::FailThruster(k),
                    command: None,
                });
            }
            continue;
        }
        if let EventAction::FailThruster(k)
        | EventAction::RestoreThruster(k)
        | EventAction::StuckThruster(k) = action
        {
            match &thruster_specs {
                None => {
                    return Err(bad(format!(
                        "thruster {k} event but the scenario has no thrusters section"
                    )));
                }
                Some(specs) if *k >= specs.len() => {
                    return Err(bad(format!(
                        "thruster index {k} out of range: the modules have {} thrusters (0..{})",
                        specs.len(),
                        specs.len()
                    )));
                }
                Some(_) => {}
            }
        }
        if let EventAction::Operator(cmd) = action
            && network.is_none()
        {
            return Err(bad(format!(
                "operator command '{cmd}' but the scenario has no protocol"
            )));
        }
        events.push(ResolvedEvent {
            at_s: *at_s,
            module: idx,
            action: action.clone(),
            command,
        });
    }
    // stable sort: same-time events keep file order
    events.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    Ok(Assembled {
        formation,
        model,
        library,
        hulls,
        stacks,
        events,
        network,
    })
}
