//! The world as a process: the plant, environment, sensors and actuators of every module
//! ([`Hull`](crate::world::Hull)), a thin host that publishes measurements, applies the nodes'
//! commands and records the same log, summary and trace as the simulator.
//!
//! Per tick k (t = k·dt), as in [`Simulation::step`](crate::sim::Simulation::step): the
//! scenario's world events due at t (disturbances, thruster faults), every hull senses, the
//! measurement goes to its node with the message counts it must wait for; then every live node's
//! command for k (lock-step: as soon as all are in; realtime: at the deadline t + dt on the wall
//! clock, the last command standing in for a late one); then, in module order, actuate, error
//! statistics, log row, integrate; then the formation metrics. That world side is the
//! simulator's own (`sim::stepper::Stepper`: one step, one set of metrics, one summary for both
//! hosts); this host adds the transport, one file each: start-up and shutdown (`host.rs`:
//! `WorldHost::start`, `wait_ready`, `shutdown`), the tick (`tick.rs`: `WorldHost::tick`), the
//! report (`report.rs`: `WorldHost::report`), what the world hears from the nodes, checked
//! (`inbox.rs`: `Inbox`; `node_state.rs`: `NodeState`), and the zenoh side (`link.rs`: `Link`).
//!
//! A node whose liveliness token disappears (its process died) or that does not answer a
//! measurement for [`WorldOptions::node_timeout`] is declared dead: from then on its hull is
//! unpowered ([`Hull::actuate_unpowered`](crate::world::Hull::actuate_unpowered): thrusters
//! spin down, the hull drifts), its error statistics stop, the summary names it, and it is sent
//! the stop (once a second: a stalled process that resumes ends instead of acting on a world
//! that went on without it). A node's silence is counted from the measurement it owes, so the
//! time the world spends blocked on one stalled node does not count against the others.
//!
//! Every command is checked before it is applied ([`super::guard`]): the hull's actuator kind,
//! the vessel's limits, the tick, the `sent_to` counts; a refused command leaves the last
//! accepted one applied. Each trace tick is accepted once per node, and only entries of that
//! node. The world holds a liveliness token (`flotilla/<fleet>/world/alive`): nodes stop when
//! it goes.

mod host;
mod inbox;
mod link;
mod node_state;
mod report;
mod tick;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use serde::Serialize;

use self::host::WorldHost;
use super::refusal::Reason;
use super::wire::Latency;
use super::{Connect, DistError, StopFlag};
use crate::sim::LoadedScenario;
use crate::sim::log::Log;
use crate::sim::runner::RunOutput;

/// How the world runs.
#[derive(Clone, Debug)]
pub struct WorldOptions {
    /// Fleet name.
    pub fleet: String,
    /// zenoh endpoints.
    pub connect: Connect,
    /// Wall-clock pacing at dt (else lock-step).
    pub realtime: bool,
    /// How long to wait for every node at start-up.
    pub startup_timeout: Duration,
    /// A node that does not answer a measurement for this long is declared dead.
    pub node_timeout: Duration,
    /// Print progress to stderr every this many simulated seconds (0: never).
    pub progress_every_s: f64,
    /// Stop after this many simulated seconds (default: the scenario's duration).
    pub duration_s: Option<f64>,
    /// Wall time between checkpoints ([`run_with_checkpoints`]).
    pub checkpoint_every: Duration,
}

impl WorldOptions {
    /// Defaults: lock-step, 60 s start-up, 10 s node time-out, progress every 10 s, a
    /// checkpoint every 5 s of wall time.
    pub fn new(fleet: &str, connect: Connect) -> Self {
        Self {
            fleet: fleet.to_string(),
            connect,
            realtime: false,
            startup_timeout: Duration::from_secs(60),
            node_timeout: Duration::from_secs(10),
            progress_every_s: 10.0,
            duration_s: None,
            checkpoint_every: Duration::from_secs(5),
        }
    }
}

/// A node the world lost.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeadNode {
    /// Module name.
    pub module: String,
    /// Tick at which it was declared dead.
    pub tick: u64,
    /// Simulated time (s).
    pub t_s: f64,
    /// Why.
    pub reason: String,
}

/// Per-module figures of a distributed run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NodeFigures {
    /// Module name.
    pub module: String,
    /// Deadlines missed (realtime): the previous command was applied again.
    pub missed_deadlines: u64,
    /// Commands that arrived after their deadline (realtime).
    pub late_commands: u64,
    /// Payloads the node refused.
    pub wire_errors: u64,
    /// The node's refusals per reason.
    pub refused: BTreeMap<Reason, u64>,
    /// Peer messages that reached the node after their delivery tick (realtime).
    pub late_messages: u64,
    /// Publish-to-receive latency of the peer messages the node received.
    pub peer_latency: Latency,
    /// Peers the node's failure detector reported lost to its stack.
    pub lost_peers: u64,
    /// Lock-step ticks the node stepped without every announced message.
    pub barrier_timeouts: u64,
    /// Measurements the node dropped after a stall (they arrived while it was stopped).
    pub stale_measurements: u64,
    /// The node sent its final report.
    pub reported: bool,
}

/// What the distributed run adds to the summary (`summary.json`'s `distributed` object).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DistStats {
    /// `"lockstep"` or `"realtime"`.
    pub mode: String,
    /// Ticks run.
    pub ticks: u64,
    /// Wall time of the tick loop (s).
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub sim_s_per_wall_s: f64,
    /// Deadlines missed over all nodes (realtime).
    pub missed_deadlines: u64,
    /// Ticks whose world work finished after the next tick's start (realtime).
    pub overruns: u64,
    /// Payloads the world refused.
    pub wire_errors: u64,
    /// Payloads refused by the world and every node.
    pub wire_errors_total: u64,
    /// The world's refusals per reason.
    pub refused: BTreeMap<Reason, u64>,
    /// Refusals per reason over the world and every node.
    pub refused_total: BTreeMap<Reason, u64>,
    /// Nodes lost during the run.
    pub dead_nodes: Vec<DeadNode>,
    /// Command publish-to-receive latency at the world.
    pub cmd_latency: Latency,
    /// Measurement publication to command receipt (the node's whole step), at the world.
    pub round_trip: Latency,
    /// Per node.
    pub nodes: Vec<NodeFigures>,
    /// Stopped by a signal before the end.
    pub interrupted: bool,
}

/// The run's output and the distributed figures.
#[derive(Clone, Debug)]
pub struct WorldReport {
    /// Same as the simulator's.
    pub output: RunOutput,
    /// Distributed figures.
    pub stats: DistStats,
}

/// Run the world of `loaded` until the end of the scenario (or `stop`).
pub fn run(
    loaded: LoadedScenario,
    opts: &WorldOptions,
    stop: &StopFlag,
) -> Result<WorldReport, DistError> {
    run_with_checkpoints(loaded, opts, stop, &mut |_| {})
}

/// What the world has so far, handed to a checkpoint callback every
/// [`WorldOptions::checkpoint_every`] of wall time (so that a world that dies leaves a partial
/// output behind: `flotilla world` writes log.csv and a summary marked interrupted).
#[derive(Debug)]
pub struct Checkpoint<'a> {
    /// The log so far.
    pub log: &'a Log,
    /// Ticks run.
    pub ticks: u64,
    /// Simulated time reached (s).
    pub t_s: f64,
    /// Nodes lost so far.
    pub dead_nodes: &'a [DeadNode],
    /// `"lockstep"` or `"realtime"`.
    pub mode: &'a str,
}

/// [`run`], calling `checkpoint` every [`WorldOptions::checkpoint_every`] of wall time.
pub fn run_with_checkpoints(
    loaded: LoadedScenario,
    opts: &WorldOptions,
    stop: &StopFlag,
    checkpoint: &mut dyn FnMut(&Checkpoint<'_>),
) -> Result<WorldReport, DistError> {
    let mut host = WorldHost::start(&loaded, opts)?;
    host.wait_ready(stop)?;
    let progress_ticks = if opts.progress_every_s > 0.0 {
        ((opts.progress_every_s / host.dt).round() as u64).max(1)
    } else {
        u64::MAX
    };
    host.loop_start = Instant::now();
    let mut last_checkpoint = Instant::now();
    while host.tick < host.total {
        if !host.tick(stop)? {
            host.interrupted = true;
            break;
        }
        if host.tick.is_multiple_of(progress_ticks) {
            eprintln!("world: t = {:.1} s", host.tick as f64 * host.dt);
        }
        if last_checkpoint.elapsed() >= opts.checkpoint_every {
            checkpoint(&Checkpoint {
                log: host.world.log(),
                ticks: host.tick,
                t_s: host.tick as f64 * host.dt,
                dead_nodes: &host.inbox.dead,
                mode: host.mode(),
            });
            last_checkpoint = Instant::now();
        }
    }
    let wall_s = host.loop_start.elapsed().as_secs_f64();
    host.shutdown()?;
    Ok(host.report(wall_s))
}
