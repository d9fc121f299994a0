//! A node's part of the scenario, built before any zenoh session is opened ([`set_up`]): its
//! one onboard stack, its copy of the network model, its events and the scheduled losses of
//! the other modules.

use crate::distributed::DistError;
use crate::network::Network;
use crate::onboard::{OnboardStack, Payload};
use crate::sim::LoadedScenario;
use crate::sim::assemble::{ResolvedEvent, build_stack, resolve};
use crate::sim::events::{self, OnboardPart};
use crate::types::{ModuleId, PeerState};

/// What a node runs, built from the scenario before any zenoh session is opened: its one
/// onboard stack (no other module's), its copy of the network model, its events.
pub(super) struct Setup {
    pub(super) me: usize,
    pub(super) names: Vec<String>,
    pub(super) neighbours: Vec<usize>,
    /// Without a protocol, the neighbours' states of the exchange at t = 0.
    pub(super) initial: Vec<(usize, PeerState, bool)>,
    pub(super) stack: OnboardStack,
    pub(super) network: Option<(Network<Payload>, u64)>,
    /// Other modules' scheduled power losses: (when reported lost, module), by time.
    pub(super) scheduled_losses: Vec<(f64, usize)>,
    /// Per module: has a scheduled power loss.
    pub(super) scheduled: Vec<bool>,
    /// This module's events with an onboard part, by time.
    pub(super) events: Vec<ResolvedEvent>,
}

/// Resolve `loaded` and build module `module`'s part: one stack.
pub(super) fn set_up(loaded: &LoadedScenario, module: &str) -> Result<Setup, DistError> {
    let r = resolve(loaded)?;
    let s = &loaded.scenario;
    let n = r.len();
    let me = r
        .formation
        .index_of(module)
        .ok_or_else(|| DistError::UnknownModule(module.to_string()))?;
    let names = r.formation.names.clone();
    let neighbours: Vec<usize> = r.formation.neighbours[me].iter().map(|&(j, _)| j).collect();
    // without a protocol the simulator exchanges states directly: the initial exchange at t = 0
    let initial: Vec<(usize, PeerState, bool)> = if r.protocol.is_none() {
        neighbours
            .iter()
            .map(|&j| {
                let (st, c) = r.modules[j].initial_broadcast();
                (j, st, c)
            })
            .collect()
    } else {
        Vec::new()
    };
    let stack = build_stack(&r, ModuleId::new(me))?;
    let network = r.build_network()?;
    // the scenario's power losses of other modules: reported lost to the stack
    // `protocol.lost_after_s` after the event, as the simulator's failure detector does (so
    // `flotilla fleet` of a `PowerLoss` scenario is the simulator's run), not when the token goes
    let lost_after_s = s.protocol.as_ref().map_or(0.0, |p| p.lost_after_s.get());
    let mut scheduled_losses: Vec<(f64, usize)> = r
        .events
        .iter()
        .filter(|e| events::onboard_part(e) == OnboardPart::PowerLoss)
        .filter_map(|e| {
            e.module
                .filter(|&j| j.index() != me)
                .map(|j| (e.at_s + lost_after_s, j.index()))
        })
        .collect();
    scheduled_losses.sort_by(|x, y| x.0.total_cmp(&y.0));
    let scheduled: Vec<bool> = (0..n)
        .map(|j| scheduled_losses.iter().any(|&(_, x)| x == j))
        .collect();
    let events: Vec<ResolvedEvent> = r
        .events
        .into_iter()
        .filter(|e| e.module.is_none_or(|m| m.index() == me))
        .filter(|e| events::onboard_part(e) != OnboardPart::None)
        .collect();
    Ok(Setup {
        me,
        names,
        neighbours,
        initial,
        stack,
        network,
        scheduled_losses,
        scheduled,
        events,
    })
}
