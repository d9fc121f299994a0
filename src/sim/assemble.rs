//! Building from a [`Resolved`] scenario: the world ([`build_world`]: one [`Hull`] per module),
//! one module's [`OnboardStack`] ([`build_stack`]), and, for the simulator, both
//! ([`assemble`]). Names were resolved by [`resolve`](super::resolve::resolve), once; nothing
//! here or later looks anything up by name except inside traces.

use std::sync::Arc;

use super::error::SimError;
pub(crate) use super::resolve::{Resolved, ResolvedEvent, resolve};
use super::resolve::{build_hull, build_parts};
use crate::formation::Formation;
use crate::manoeuvre::ManoeuvreLibrary;
use crate::network::Network;
use crate::onboard::{OnboardStack, Payload, ProtocolPart, StackConfig};
use crate::plant::VesselModel;
use crate::protocol::instance::ProtocolInstance;
use crate::types::ModuleId;
use crate::world::Hull;

/// The world side of a resolved scenario: one hull per module, in module order. Builds no
/// onboard stack.
pub(crate) fn build_world(r: &Resolved) -> Result<Vec<Hull>, SimError> {
    (0..r.len())
        .map(|i| build_hull(r, ModuleId::new(i)))
        .collect()
}

/// Module `i`'s onboard stack, and nothing else.
pub(crate) fn build_stack(r: &Resolved, i: ModuleId) -> Result<OnboardStack, SimError> {
    let m = &r.modules[i.index()];
    let (controller, supervisor, actuation, estimator) = build_parts(r, m)?;
    let protocol = r.protocol.as_ref().and_then(|p| {
        ProtocolInstance::on_module(&p.system, i, &r.library).map(|instance| ProtocolPart {
            instance,
            conditions: p.conditions.clone(),
        })
    });
    let config = StackConfig {
        module: i,
        dt_s: r.dt,
        start: m.start,
        neighbours: m.neighbours.clone(),
        formation: m.frame,
        wind: r.wind,
        estimator,
        controller,
        supervisor,
        actuation,
        protocol,
        initial_commands: m.initial_commands.clone(),
    };
    OnboardStack::new(config).map_err(|source| SimError::Onboard {
        module: m.name.clone(),
        source,
    })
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

/// Resolve `loaded` and build everything: the world, every module's stack, the network.
pub(crate) fn assemble(loaded: &super::LoadedScenario) -> Result<Assembled, SimError> {
    let r = resolve(loaded)?;
    let hulls = build_world(&r)?;
    let stacks = (0..r.len())
        .map(|i| build_stack(&r, ModuleId::new(i)))
        .collect::<Result<Vec<_>, _>>()?;
    let network = r.build_network()?;
    Ok(Assembled {
        formation: r.formation,
        model: r.class.model,
        library: r.library,
        hulls,
        stacks,
        events: r.events,
        network,
    })
}
