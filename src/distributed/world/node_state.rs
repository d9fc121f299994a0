//! What the world knows of one node ([`NodeState`]): alive, ready, its last command and the
//! one applied, its trace and final report, its figures.

use std::collections::BTreeMap;
use std::time::Instant;

use super::NodeFigures;
use crate::distributed::guard::{ActuatorLimits, check_command};
use crate::distributed::wire::{CmdMsg, FinalMsg, Latency};
use crate::math::Vec3;
use crate::onboard::ActuatorCommand;
use crate::sim::stepper::Applied;
use crate::supervisor::SwitchRecord;

/// One node as the world hears it.
pub(super) struct NodeState {
    pub(super) alive: bool,
    pub(super) ready: bool,
    pub(super) cmd: Option<CmdMsg>,
    pub(super) applied: Option<ActuatorCommand>,
    pub(super) reference_eta: Vec3,
    pub(super) spec: u16,
    pub(super) rotation: f64,
    pub(super) last_heard: Instant,
    /// When the measurement the node owes was published.
    pub(super) asked_at: Instant,
    /// Tick of the last accepted command.
    pub(super) cmd_tick: Option<u64>,
    /// Tick of the last accepted trace message.
    pub(super) trace_tick: Option<u64>,
    pub(super) last_stop: Option<Instant>,
    pub(super) final_report: Option<FinalMsg>,
    pub(super) traces: u64,
    pub(super) switches: Vec<SwitchRecord>,
    pub(super) sent_to: Vec<u32>,
    pub(super) meas_published: Option<(u64, u64)>,
    pub(super) fig: NodeFigures,
}

impl NodeState {
    /// Module `module` of a fleet of `n`, not heard from yet.
    pub(super) fn new(module: &str, n: usize, now: Instant) -> Self {
        Self {
            alive: true,
            ready: false,
            cmd: None,
            applied: None,
            reference_eta: Vec3::zeros(),
            spec: 0,
            rotation: 0.0,
            last_heard: now,
            asked_at: now,
            cmd_tick: None,
            trace_tick: None,
            last_stop: None,
            final_report: None,
            traces: 0,
            switches: Vec::new(),
            sent_to: vec![0; n],
            meas_published: None,
            fig: NodeFigures {
                module: module.to_string(),
                missed_deadlines: 0,
                late_commands: 0,
                wire_errors: 0,
                refused: BTreeMap::new(),
                late_messages: 0,
                peer_latency: Latency::default(),
                lost_peers: 0,
                barrier_timeouts: 0,
                stale_measurements: 0,
                reported: false,
            },
        }
    }

    /// Take the command of this tick, checked when it arrived, as the one applied.
    pub(super) fn take_command(&mut self, tick: u64, limits: &ActuatorLimits) {
        match self.cmd.take() {
            Some(c) => {
                self.applied = check_command(&c.actuator, limits).ok();
                self.cmd_tick = Some(tick);
                self.reference_eta = c.reference_eta;
                self.spec = c.spec;
                self.rotation = c.rotation_rad;
                self.sent_to = c.sent_to;
            }
            None if self.alive => self.fig.missed_deadlines += 1,
            None => {}
        }
    }

    /// What the hull is asked this tick: a dead node's hull drifts, its thrusters spin down
    /// (as a powered-off module's in the simulator); before a node's first command, the same.
    pub(super) fn applied(&self) -> Applied<'_> {
        Applied {
            command: self.applied.as_ref().filter(|_| self.alive),
            reference_eta: self.reference_eta,
            spec: self.spec,
            rotation_rad: self.rotation,
            record_stats: self.alive,
        }
    }
}
