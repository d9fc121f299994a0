//! One vessel's onboard software as one value: everything that runs on that vessel's computer.
//!
//! An [`OnboardStack`] holds the estimator (raw measurement or the passive observer), the
//! manoeuvre supervisor (statig machine), the vessel's *own* protocol instance, the DSC with the
//! coordinated coupling of eqs (17)–(19) formed from its own inbox of neighbour states, and the
//! thrust allocation. A host calls [`OnboardStack::step`] once per control period with
//! [`Inputs`] (measurement, actuator feedback, delivered messages, operator commands) and carries
//! the [`Outputs`] (actuator command, messages to send, events, trace) to the actuators and the
//! network.
//!
//! The stack does no I/O, reads no clock, draws no random numbers and does not allocate in
//! steady state (supervisor events allocate when they happen; the protocol trace is recorded by
//! id, `Outputs::trace`, and named by the host); given the same inputs it
//! produces the same outputs. The simulator ([`crate::sim`]) runs N stacks against a simulated
//! world; the same stack can run in its own process on a vessel.
//!
//! Order of one step at time `t`:
//! 1. neighbour states in `messages` go into the inbox (newest per neighbour kept); a neighbour
//!    the host declares lost (`Inputs::lost`) has no state in the peer views and leaves the
//!    coupling until it is heard from again;
//! 2. the protocol instance, in the order of
//!    [`ProtocolInstance::step`](crate::protocol::instance::ProtocolInstance::step): expired
//!    timers, delivered protocol messages (delivery order;
//!    second copies and overtaken messages dropped by its duplicate filter,
//!    [`crate::protocol::message::NumberedMessage`]),
//!    modules declared lost, the supervisor's events of the previous step, operator commands, then named conditions as
//!    evaluated in the previous step; its manoeuvre commands follow `inputs.commands`;
//! 3. the estimator turns the measurement into η̂, ν̂ (and a bias feed-forward);
//! 4. named protocol conditions are evaluated on the estimate;
//! 5. the supervisor turns commands and conditions into a (blended) set point;
//! 6. the coupling Σ(η_i − η_j − δ_ij) over coordinated neighbours, the DSC law, and the
//!    allocation to thrusters (or per-axis saturation) give the actuator command.

mod estimator;
mod fault;
mod io;

pub use estimator::Estimator;
pub use fault::{
    FROZEN_STEPS, GATE_POS_M, GATE_YAW_RAD, MAX_COAST_S, MeasurementGate, REACQUIRE_S, Rejection,
};
pub use io::{ActuatorCommand, ActuatorFeedback, Incoming, Inputs, Outputs, Payload, Status};

use std::sync::Arc;

use crate::allocation::{AllocError, Allocator, MAX_THRUSTERS, ThrusterCommand};
use crate::control::coordinated::coupling_sum_count;
use crate::control::{ControlError, ControlInput, Controller, Dsc, saturate};
use crate::estimation::EstimationError;
use crate::manoeuvre::{
    Condition, EvalEnv, FormationSlot, ManoeuvreContext, ManoeuvreError, PeerView, Timers,
};
use crate::math::{RotationCache, Vec3};
use crate::plant::HullState;
use crate::protocol::instance::StepOutput;
use crate::protocol::instance::{InstanceInputs, ProtocolInstance};
use crate::supervisor::{Setpoint, Supervisor, SupervisorError};
use crate::types::{ModuleId, PeerState, Reference, ResolvedCommand, SpecId, SupervisorEvent};
use crate::units::TimeStep;

/// Most neighbours a module may have (fixed-size peer views: no allocation per step).
pub const MAX_NEIGHBOURS: usize = 8;

/// A step failed. The host adds the module's name.
#[derive(Debug, thiserror::Error)]
pub enum OnboardError {
    /// A non-finite controller input or bad gains.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// The supervisor failed (a spec or caller bug, not a refusal).
    #[error("supervisor: {0}")]
    Supervisor(#[from] SupervisorError),
    /// Allocation failed.
    #[error(transparent)]
    Alloc(#[from] AllocError),
    /// The estimator failed (e.g. a NaN measurement).
    #[error(transparent)]
    Estimation(#[from] EstimationError),
    /// A named protocol condition could not be evaluated.
    #[error("protocol condition: {0}")]
    Condition(#[source] ManoeuvreError),
    /// More neighbours than [`MAX_NEIGHBOURS`].
    #[error("{0} neighbours, at most {MAX_NEIGHBOURS}")]
    TooManyNeighbours(usize),
    /// The protocol automaton commands a manoeuvre the supervisor's library does not have.
    #[error("the automaton commands manoeuvre '{0}', not in the manoeuvre library")]
    UnknownManoeuvre(String),
}

/// A neighbour in the formation graph, as this module knows it.
#[derive(Clone, Debug, PartialEq)]
pub struct Neighbour {
    /// Its module index (the sender id on its messages).
    pub module: ModuleId,
    /// Its name (the manoeuvre layer's peer name).
    pub name: String,
    /// δ_ij of eqs (17)–(19) in the formation frame (m, m, rad).
    pub delta: Vec3,
}

/// The formation this module belongs to, as fixed at start-up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FormationFrame {
    /// Heading the formation's offsets are written at (rad).
    pub heading0_rad: f64,
    /// Formation centroid at start-up (m, m, -).
    pub centroid: Vec3,
    /// This module's slot offset from the centroid in the formation frame (m, m, rad).
    pub slot_offset: Vec3,
}

/// The wind as the vessel's anemometer reports it (RotateIntoWind).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct WindReading {
    /// Direction the wind comes from (rad, NED).
    pub from_rad: f64,
    /// Speed (m/s).
    pub speed_m_per_s: f64,
}

/// Named protocol conditions shared by a fleet (`Condition(name)` triggers).
pub type NamedConditions = Arc<[(String, Condition)]>;

/// The actuators the stack commands.
#[derive(Debug)]
pub enum Actuation {
    /// τ clipped per axis to `limit` (N, N, N·m).
    Saturation {
        /// Per-axis limit.
        limit: [f64; 3],
    },
    /// Thrust allocation to azimuth thrusters.
    Thrusters(Box<Allocator>),
}

/// The protocol part of a stack: its instance and the named conditions it can ask about.
#[derive(Debug)]
pub struct ProtocolPart {
    /// The instance on this module.
    pub instance: ProtocolInstance,
    /// The conditions (same list for every module of the fleet).
    pub conditions: NamedConditions,
}

/// Everything needed to build a stack (the resolved scenario's view of one module).
pub struct StackConfig {
    /// Module index.
    pub module: ModuleId,
    /// Control period (checked when built: finite and > 0).
    pub dt_s: TimeStep,
    /// Pose at start-up (m, m, rad): the estimate and set point until the first step.
    pub start: Vec3,
    /// Neighbours in the formation graph.
    pub neighbours: Vec<Neighbour>,
    /// The formation frame.
    pub formation: FormationFrame,
    /// Wind reading.
    pub wind: WindReading,
    /// The estimator.
    pub estimator: Estimator,
    /// The feedback law.
    pub controller: Dsc,
    /// The manoeuvre supervisor.
    pub supervisor: Supervisor,
    /// The actuators.
    pub actuation: Actuation,
    /// The protocol instance, if the module runs one.
    pub protocol: Option<ProtocolPart>,
    /// Commands queued for the first step (e.g. DP to the set point at t = 0).
    pub initial_commands: Vec<ResolvedCommand>,
}

/// One vessel's onboard software.
///
/// `repr(C)`: the fields every step reads come first, then the neighbour table (slots
/// `..peer_count` read), then what only a protocol step reads, so that the lines a step needs
/// are one address range (what `prefetch` asks for).
#[repr(C)]
pub struct OnboardStack {
    module: ModuleId,
    dt: TimeStep,
    frame: FormationFrame,
    wind: WindReading,
    estimator: Estimator,
    // issue 12: sensor-fault gate in front of the estimator (fault.rs)
    gate: MeasurementGate,
    ctrl: Dsc,
    supervisor: Supervisor,
    actuation: Actuation,
    // state
    estimate: HullState,
    reference: Reference,
    rotation: f64,
    /// J(formation heading) of the last coupling (the heading changes only with
    /// RotateIntoWind).
    heading_rotation: RotationCache,
    commands: Vec<ResolvedCommand>,
    pending_events: Vec<SupervisorEvent>,
    coordinated: bool,
    peer_count: usize,
    /// The neighbour table, inline: slots `..peer_count` (no heap pointer to chase per step).
    peers: [PeerSlot; MAX_NEIGHBOURS],
    // read by protocol steps only
    protocol: Option<ProtocolPart>,
    proto_out: StepOutput,
    cond_timers: Vec<Timers>,
    cond_held: Vec<bool>,
    /// The automaton's condition id → index into the named conditions (resolved once).
    cond_of_automaton: Vec<Option<usize>>,
    /// The automaton's manoeuvre id → the library's spec (resolved once).
    spec_of_automaton: Vec<SpecId>,
}

/// One neighbour in the stack's inline table: who it is, its newest state and whether the host
/// declared it lost.
#[derive(Clone, Debug)]
struct PeerSlot {
    neighbour: Neighbour,
    /// Its newest state and whether it is in a coordinated mode.
    state: Option<(PeerState, bool)>,
    /// Declared lost by the host (left out of peer views and coupling until a state from it
    /// arrives again).
    lost: bool,
}

impl Default for PeerSlot {
    fn default() -> Self {
        Self {
            neighbour: Neighbour {
                module: ModuleId::MAX,
                name: String::new(),
                delta: Vec3::zeros(),
            },
            state: None,
            lost: false,
        }
    }
}

#[cfg(test)]
thread_local! {
    static STACKS_BUILT: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// Stacks built on this thread so far (tests: which host builds how many).
#[cfg(test)]
pub(crate) fn stacks_built() -> u64 {
    STACKS_BUILT.with(|k| k.get())
}

impl OnboardStack {
    /// Build the stack.
    pub fn new(c: StackConfig) -> Result<Self, OnboardError> {
        if c.neighbours.len() > MAX_NEIGHBOURS {
            return Err(OnboardError::TooManyNeighbours(c.neighbours.len()));
        }
        let n_cond = c.protocol.as_ref().map_or(0, |p| p.conditions.len());
        let cond_of_automaton = c.protocol.as_ref().map_or_else(Vec::new, |p| {
            p.instance
                .condition_names()
                .iter()
                .map(|name| p.conditions.iter().position(|(c, _)| c == name))
                .collect()
        });
        let spec_of_automaton = match &c.protocol {
            None => Vec::new(),
            Some(p) => {
                let lib = c.supervisor.library();
                p.instance
                    .manoeuvre_names()
                    .iter()
                    .map(|n| {
                        lib.id_of(n)
                            .ok_or_else(|| OnboardError::UnknownManoeuvre(n.clone()))
                    })
                    .collect::<Result<_, _>>()?
            }
        };
        #[cfg(test)]
        STACKS_BUILT.with(|k| k.set(k.get() + 1));
        let mut commands = Vec::with_capacity(8 + c.initial_commands.len());
        commands.extend(c.initial_commands);
        let peer_count = c.neighbours.len();
        let mut peers: [PeerSlot; MAX_NEIGHBOURS] = Default::default();
        for (slot, n) in peers.iter_mut().zip(c.neighbours) {
            slot.neighbour = n;
        }
        let hull = HullState {
            eta: c.start,
            nu: Vec3::zeros(),
        };
        Ok(Self {
            module: c.module,
            dt: c.dt_s,
            peers,
            peer_count,
            frame: c.formation,
            wind: c.wind,
            estimator: c.estimator,
            gate: MeasurementGate::default(),
            ctrl: c.controller,
            supervisor: c.supervisor,
            actuation: c.actuation,
            protocol: c.protocol,
            estimate: hull,
            reference: Reference::hold(c.start),
            coordinated: false,
            rotation: 0.0,
            heading_rotation: RotationCache::default(),
            commands,
            pending_events: Vec::with_capacity(8),
            proto_out: StepOutput {
                sends: Vec::with_capacity(16),
                commands: Vec::with_capacity(8),
                issued: Vec::with_capacity(8),
            },
            cond_timers: vec![Timers::default(); n_cond],
            cond_held: vec![false; n_cond],
            cond_of_automaton,
            spec_of_automaton,
        })
    }

    /// Ask for the lines a step reads — every field up to the used neighbour slots, not the
    /// unused ones nor the protocol part (the `repr(C)` order) — ahead of the step: the host's
    /// module loop calls it for a module a few places ahead ([`crate::prefetch`]; timing only).
    #[inline]
    pub(crate) fn prefetch(&self) {
        crate::prefetch::range(self, std::mem::offset_of!(Self, peers));
        crate::prefetch::lines(&self.peers[..self.peer_count]);
    }

    /// Module index.
    pub fn module(&self) -> ModuleId {
        self.module
    }

    /// The estimate of the last step (the start pose before the first).
    pub fn estimate(&self) -> HullState {
        self.estimate
    }

    /// The current (blended) set point.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// In a coordinated mode (coupling on)?
    pub fn coordinated(&self) -> bool {
        self.coordinated
    }

    /// The sensor-fault gate (rejections, coasting time).
    pub fn measurement_gate(&self) -> &MeasurementGate {
        &self.gate
    }

    /// The feedback law (e.g. the adaptive law's parameter estimate).
    pub fn controller(&self) -> &Dsc {
        &self.ctrl
    }

    /// The manoeuvre supervisor (active manoeuvre, switch log).
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The allocator, when the module has thrusters.
    pub fn allocator(&self) -> Option<&Allocator> {
        match &self.actuation {
            Actuation::Thrusters(a) => Some(a),
            Actuation::Saturation { .. } => None,
        }
    }

    /// The protocol instance, if the module runs one.
    pub fn protocol(&self) -> Option<&ProtocolInstance> {
        self.protocol.as_ref().map(|p| &p.instance)
    }

    /// Name of the protocol state, if the module runs a protocol.
    pub fn protocol_state(&self) -> Option<&str> {
        self.protocol().map(|p| p.state_name())
    }

    /// The state this module would broadcast now (its estimate, stamped `t_s`) and whether it
    /// is in a coordinated mode.
    pub fn broadcast(&self, t_s: f64) -> (PeerState, bool) {
        (
            PeerState {
                eta: self.estimate.eta,
                nu: self.estimate.nu,
                stamp_s: t_s,
            },
            self.coordinated,
        )
    }

    /// One control period at time `now` (s): see the module docs for the order.
    pub fn step(
        &mut self,
        now: f64,
        inputs: &Inputs,
        out: &mut Outputs,
    ) -> Result<(), OnboardError> {
        out.messages.clear();
        out.events.clear();
        out.trace.clear();
        self.receive(inputs)?;
        self.step_protocol(now, inputs, out);
        // 3. estimator, behind the sensor-fault gate (issue 12, fault.rs): a NaN, wild or
        // frozen reading is replaced by the estimate's own one-step prediction (coasting)
        let measurement = self
            .gate
            .check(&inputs.measurement, &self.estimate, self.dt);
        let (estimate, feedforward) =
            self.estimator
                .update(&measurement, &inputs.feedback.tau, self.dt)?;
        self.estimate = estimate;
        let sp = self.supervise(now, out)?;
        self.actuate(inputs, &sp, feedforward, out)
    }

    /// 1. Neighbour states into the inbox (newest kept), modules declared lost, thruster
    ///    health, the host's manoeuvre commands queued.
    fn receive(&mut self, inputs: &Inputs) -> Result<(), OnboardError> {
        for m in inputs.messages {
            if let Payload::State(st, c) = m.payload
                && let Some(slot) = self.peers[..self.peer_count]
                    .iter_mut()
                    .find(|p| p.neighbour.module == m.from)
            {
                // keep the newest (jitter may reorder when links are not FIFO)
                if slot.state.is_none_or(|(old, _)| old.stamp_s <= st.stamp_s) {
                    slot.state = Some((st, c));
                    slot.lost = false;
                }
            }
        }
        for &m in inputs.lost {
            if let Some(slot) = self.peers[..self.peer_count]
                .iter_mut()
                .find(|p| p.neighbour.module == m)
            {
                slot.lost = true;
            }
        }
        for &(k, failed) in inputs.thruster_faults {
            if let Actuation::Thrusters(a) = &mut self.actuation {
                a.set_failed(k, failed)?;
            }
        }
        self.commands.extend_from_slice(inputs.commands);
        Ok(())
    }

    /// 2. The protocol instance (if any), in the order of [`ProtocolInstance::step`]: timers,
    ///    messages, lost modules, the supervisor's events of the previous step, operator
    ///    commands, conditions of the previous step; its sends go out, its manoeuvre commands
    ///    are queued after the host's.
    fn step_protocol(&mut self, now: f64, inputs: &Inputs, out: &mut Outputs) {
        if let Some(p) = &mut self.protocol {
            let po = &mut self.proto_out;
            po.clear();
            let inputs = InstanceInputs {
                received: inputs.messages.iter().filter_map(|m| match m.payload {
                    Payload::Protocol(w) => Some((m.from, w)),
                    Payload::State(..) => None,
                }),
                lost: inputs.lost.iter().copied(),
                supervisor: &self.pending_events,
                operator: inputs.operator.iter(),
            };
            let (map, held) = (&self.cond_of_automaton, &self.cond_held);
            p.instance.step(
                now,
                inputs,
                |id, _| {
                    map.get(id as usize)
                        .copied()
                        .flatten()
                        .is_some_and(|k| held[k])
                },
                po,
                &mut out.trace,
            );
            out.messages.extend_from_slice(&po.sends);
            for c in &po.issued {
                self.commands.push(ResolvedCommand {
                    spec: self.spec_of_automaton[c.manoeuvre as usize],
                    target: c.target,
                    offset: c.offset,
                });
            }
        }
        self.pending_events.clear();
    }

    /// 4.–5. The manoeuvre layer's view of this step (estimate, peers, formation slot), the
    ///    named protocol conditions on it, and the supervisor's set point.
    fn supervise(&mut self, now: f64, out: &mut Outputs) -> Result<Setpoint, OnboardError> {
        let n = self.peer_count;
        let mut views = [PeerView {
            module: ModuleId::MAX,
            name: "",
            state: None,
            lost: false,
        }; MAX_NEIGHBOURS];
        for (view, p) in views.iter_mut().zip(&self.peers[..n]) {
            *view = PeerView {
                module: p.neighbour.module,
                name: &p.neighbour.name,
                state: if p.lost {
                    None
                } else {
                    p.state.map(|(s, _)| s)
                },
                lost: p.lost,
            };
        }
        let slot = FormationSlot {
            offset: self.frame.slot_offset,
            centroid: self.frame.centroid,
            heading_rad: self.frame.heading0_rad + self.rotation,
        };
        let ctx = ManoeuvreContext {
            t_s: now,
            dt_s: self.dt,
            eta: self.estimate.eta,
            nu: self.estimate.nu,
            peers: &views[..n],
            wind_from_rad: self.wind.from_rad,
            wind_speed_m_per_s: self.wind.speed_m_per_s,
            slot: Some(slot),
        };
        // 4. named protocol conditions (goal: the current set point)
        if let Some(p) = &self.protocol {
            for (k, (_, c)) in p.conditions.iter().enumerate() {
                let env = EvalEnv {
                    ctx: &ctx,
                    time_in_manoeuvre_s: 0.0,
                    goal: self.reference.eta,
                    target: None,
                    berth_offset: Vec3::zeros(),
                };
                self.cond_held[k] = c
                    .evaluate(&env, &mut self.cond_timers[k])
                    .map_err(OnboardError::Condition)?;
            }
        }
        // 5. supervisor
        let sp = self
            .supervisor
            .step(&ctx, &self.commands, &mut out.events)?;
        self.commands.clear();
        if self.protocol.is_some() {
            self.pending_events.extend_from_slice(&out.events);
        }
        self.reference = sp.reference;
        self.coordinated = sp.coupling;
        self.rotation = sp.formation_rotation_rad;
        Ok(sp)
    }

    /// 6. The coupling (eqs 17–19, δ_ij rotated with the formation), the DSC law, and the
    ///    allocation to thrusters (or per-axis saturation); the status.
    fn actuate(
        &mut self,
        inputs: &Inputs,
        sp: &Setpoint,
        feedforward: Vec3,
        out: &mut Outputs,
    ) -> Result<(), OnboardError> {
        let dt = self.dt;
        let heading = self.frame.heading0_rad + self.rotation;
        let (coupling, neighbour_count) = if self.coordinated {
            let j = self.heading_rotation.get(heading);
            // only neighbours that are themselves in a coordinated mode are in the formation
            coupling_sum_count(
                &self.estimate.eta,
                self.peers[..self.peer_count]
                    .iter()
                    .filter(|p| !p.lost)
                    .filter_map(|p| {
                        // `Formation::delta_earth(δ, heading)` = J(heading) δ, J kept while
                        // the heading holds
                        p.state
                            .filter(|(_, c)| *c)
                            .map(|(s, _)| (s.eta, j * p.neighbour.delta))
                    }),
            )
        } else {
            (Vec3::zeros(), 0)
        };
        self.ctrl.set_neighbour_count(neighbour_count);
        let input = ControlInput {
            eta: self.estimate.eta,
            nu: self.estimate.nu,
            reference: &self.reference,
            coupling,
            feedforward,
        };
        let tau_cmd = self.ctrl.compute(&input, dt)?;
        let demand = if sp.thrust_enabled {
            tau_cmd
        } else {
            Vec3::zeros()
        };
        let saturated = match &mut self.actuation {
            Actuation::Saturation { limit } => {
                let tau = saturate(&demand, limit);
                out.actuator = ActuatorCommand::Force(tau);
                tau != demand
            }
            Actuation::Thrusters(a) => {
                let fb = &inputs.feedback;
                let alloc = a.allocate_with_directions(demand, fb.thrusters, fb.directions, dt)?;
                let mut commands = [ThrusterCommand::default(); MAX_THRUSTERS];
                let c = alloc.commands();
                commands[..c.len()].copy_from_slice(c);
                out.actuator = ActuatorCommand::Thrusters {
                    count: c.len(),
                    commands,
                };
                alloc.saturated
            }
        };
        self.ctrl
            .actuator_saturated(saturated || !sp.thrust_enabled);
        out.status = Status {
            estimate: self.estimate,
            reference: self.reference,
            spec: sp.spec,
            coordinated: self.coordinated,
            rotation_rad: self.rotation,
            tau_command: tau_cmd,
            saturated,
        };
        Ok(())
    }
}
