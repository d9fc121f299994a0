//! What crosses the onboard stack's boundary each control period: [`Inputs`] in, [`Outputs`]
//! out. A host (the simulator, a process on a vessel) fills the inputs from its sensors, network
//! and operator station, and carries the outputs to the actuators and the network.

use crate::allocation::{MAX_THRUSTERS, ThrusterCommand, ThrusterDirection, ThrusterState};
use crate::math::Vec3;
use crate::plant::HullState;
use crate::plant::sensor::Measurement;
use crate::protocol::instance::OperatorCommand;
use crate::protocol::message::{NumberedMessage, Outgoing};
use crate::protocol::trace::TraceLog;
use crate::types::{ModuleId, PeerState, Reference, ResolvedCommand, SpecId, SupervisorEvent};

/// What a module sends to another: a protocol message or its state broadcast.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Payload {
    /// A protocol automaton message, with its sender's number (the duplicate filter).
    Protocol(NumberedMessage),
    /// A neighbour-state broadcast, with the sender's "in a coordinated mode" flag.
    State(PeerState, bool),
}

/// A message delivered to this module, stamped with its sender and send time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Incoming {
    /// Sending module.
    pub from: ModuleId,
    /// Send time (s, the sender's clock).
    pub sent_s: f64,
    /// The message.
    pub payload: Payload,
}

/// What the actuators report back: the force they produced last period and, with thrusters,
/// each thruster's thrust and angle (the allocator's rate limits start from them).
#[derive(Clone, Copy, Debug, Default)]
pub struct ActuatorFeedback<'a> {
    /// τ applied over the last period (body frame; N, N, N·m).
    pub tau: Vec3,
    /// Thruster states (empty without thrusters).
    pub thrusters: &'a [ThrusterState],
    /// sin/cos of each thruster's angle as the actuator model computed them (may be empty, as
    /// from a host that reports only states: the allocator then computes them).
    pub directions: &'a [ThrusterDirection],
}

/// One control period's inputs.
#[derive(Clone, Copy, Debug, Default)]
pub struct Inputs<'a> {
    /// The position/velocity reading (m, m, rad; m/s, m/s, rad/s).
    pub measurement: Measurement,
    /// Actuator feedback.
    pub feedback: ActuatorFeedback<'a>,
    /// Messages delivered since the last period, in delivery order.
    pub messages: &'a [Incoming],
    /// Manoeuvre commands for the supervisor (an operator or mission layer), in order.
    pub commands: &'a [ResolvedCommand],
    /// Operator commands for the protocol automaton (`"dock"`, ...), in order, resolved
    /// against the module's automaton ([`OperatorCommand::resolve`]).
    pub operator: &'a [OperatorCommand],
    /// Thruster health changes reported this period: (thruster index, failed).
    pub thruster_faults: &'a [(usize, bool)],
    /// Modules the host's failure detector declared lost this period (power loss, process
    /// gone), each reported once: offered to the protocol automaton as `Lost` events.
    pub lost: &'a [ModuleId],
}

/// The command to the actuators.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ActuatorCommand {
    /// A body-frame force/moment (N, N, N·m), already within the per-axis force limit.
    Force(Vec3),
    /// One thrust/angle set point per thruster.
    Thrusters {
        /// Number of thrusters used.
        count: usize,
        /// Set points (the first `count`).
        commands: [ThrusterCommand; MAX_THRUSTERS],
    },
}

impl ActuatorCommand {
    /// The thruster set points (empty for a force command).
    pub fn thruster_commands(&self) -> &[ThrusterCommand] {
        match self {
            ActuatorCommand::Force(_) => &[],
            ActuatorCommand::Thrusters { count, commands } => &commands[..*count],
        }
    }
}

/// What the module is doing, for logs, plots and the host's state broadcast.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Status {
    /// The estimate the controller used (and the neighbours receive).
    pub estimate: HullState,
    /// The (blended) set point η_d, η̇_d, η̈_d.
    pub reference: Reference,
    /// The active manoeuvre spec.
    pub spec: SpecId,
    /// Coordinated coupling on (the module is part of the formation).
    pub coordinated: bool,
    /// Formation rotation θ (rad).
    pub rotation_rad: f64,
    /// The controller's τ before allocation or saturation (N, N, N·m).
    pub tau_command: Vec3,
    /// The actuators could not meet the demand (or thrust is off).
    pub saturated: bool,
}

/// One control period's outputs (cleared by each step; their capacity is kept).
#[derive(Clone, Debug)]
pub struct Outputs {
    /// The actuator command.
    pub actuator: ActuatorCommand,
    /// Protocol messages to send, addressed by module.
    pub messages: Vec<Outgoing>,
    /// Supervisor events of this period (switches, refusals, completions).
    pub events: Vec<SupervisorEvent>,
    /// Protocol trace of this period, by id (render it with
    /// [`TraceLog::drain_into`] and the protocol instance's [`System`](crate::protocol::semantics::System)).
    pub trace: TraceLog,
    /// Status after this period.
    pub status: Status,
}

impl Default for Outputs {
    fn default() -> Self {
        Self {
            actuator: ActuatorCommand::Force(Vec3::zeros()),
            messages: Vec::with_capacity(16),
            events: Vec::with_capacity(8),
            trace: TraceLog::with_capacity(16),
            status: Status {
                estimate: HullState::default(),
                reference: Reference::default(),
                spec: SpecId::from_index(0),
                coordinated: false,
                rotation_rad: 0.0,
                tau_command: Vec3::zeros(),
                saturated: false,
            },
        }
    }
}
