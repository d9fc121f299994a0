//! The world as a process: the plant, environment, sensors and actuators of every module
//! ([`Hull`](crate::world::Hull)), a thin host that publishes measurements, applies the nodes'
//! commands and records the same log, summary and trace as the simulator.
//!
//! Per tick k (t = k·dt), as in [`Simulation::step`](crate::sim::Simulation::step): the
//! scenario's world events due at t (disturbances, thruster faults), every hull senses, the
//! measurement goes to its node with the message counts it must wait for; then every live node's
//! command for k (lock-step: as soon as all are in; realtime: at the deadline t + dt on the wall
//! clock, the last command standing in for a late one); then, in module order, actuate, error
//! statistics, log row, integrate; then the formation metrics.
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

use std::collections::BTreeMap;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde::Serialize;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use super::guard::{ActuatorLimits, check_command, check_sent_to};
use super::refusal::{Reason, Refusals};
use super::wire::{self, Body, Channel, CmdMsg, FinalMsg, Latency, MeasMsg, Sender};
use super::{Connect, DistError, Identity, Inbound, StopFlag, recv, subscribe, subscribe_lost};
use crate::formation::Formation;
use crate::math::{Vec3, pose_error, rotation};
use crate::network::NetworkStats;
use crate::onboard::ActuatorCommand;
use crate::protocol::engine::TraceEntry;
use crate::sim::assemble::assemble;
use crate::sim::events;
use crate::sim::log::{Log, LogRow};
use crate::sim::runner::{ModuleSwitch, RunOutput};
use crate::sim::scenario::EventAction;
use crate::sim::{EdgeSummary, ErrorStats, Summary};
use crate::sim::{LoadedScenario, SimError};
use crate::supervisor::SwitchRecord;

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

type Pub = zenoh::pubsub::Publisher<'static>;

struct NodeState {
    alive: bool,
    ready: bool,
    cmd: Option<CmdMsg>,
    applied: Option<ActuatorCommand>,
    reference_eta: Vec3,
    spec: u16,
    rotation: f64,
    last_heard: Instant,
    /// When the measurement the node owes was published.
    asked_at: Instant,
    /// Tick of the last accepted command.
    cmd_tick: Option<u64>,
    /// Tick of the last accepted trace message.
    trace_tick: Option<u64>,
    last_stop: Option<Instant>,
    final_report: Option<FinalMsg>,
    traces: u64,
    switches: Vec<SwitchRecord>,
    sent_to: Vec<u32>,
    meas_published: Option<(u64, u64)>,
    fig: NodeFigures,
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
    let a = assemble(&loaded)?;
    let s = &loaded.scenario;
    let dt = s.dt_s.get();
    let step = crate::units::TimeStep::from(s.dt_s);
    let n = a.formation.len();
    let names = a.formation.names.clone();
    let fleet = opts.fleet.as_str();
    let mut hulls = a.hulls;
    let model = a.model;
    let formation: Formation = a.formation;
    let has_network = a.network.is_some();
    let world_events: Vec<_> = a
        .events
        .into_iter()
        .filter(|e| {
            matches!(
                e.action,
                EventAction::Disturbance { .. }
                    | EventAction::FailThruster(_)
                    | EventAction::StuckThruster(_)
                    | EventAction::RestoreThruster(_)
                    | EventAction::SensorFault { .. }
            )
        })
        .collect();
    let duration = opts
        .duration_s
        .unwrap_or(s.duration_s.get())
        .min(s.duration_s.get());
    let total = (duration / dt).round() as u64;
    let n_log = n.min(s.log.max_modules);
    let mut log = Log {
        modules: names.clone(),
        modes: a
            .library
            .specs()
            .iter()
            .map(|c| c.spec.name.clone())
            .collect(),
        rows: Vec::with_capacity((total as usize / s.log.every_n_steps + 1) * n_log),
    };
    let specs = log.modes.len();
    let edges: Vec<(usize, usize, Vec3)> = formation
        .graph
        .edge_indices()
        .filter_map(|e| {
            let (x, y) = formation.graph.edge_endpoints(e)?;
            Some((
                formation.graph[x],
                formation.graph[y],
                formation.graph[e].delta,
            ))
        })
        .collect();
    let mut edge_stats = vec![[0.0f64; 3]; edges.len()];
    let mut min_separation = f64::INFINITY;
    let mut stats = vec![ErrorStats::default(); n];
    let band_pos = s.metrics.settle_pos_m;
    let band_yaw = s.metrics.settle_yaw_deg.to_radians();
    let who = "world";

    // what each hull's actuators accept
    let limits: Vec<ActuatorLimits> = hulls
        .iter()
        .map(|h| match h.thrusters() {
            Some(t) => {
                ActuatorLimits::Thrusters(t.specs().iter().map(|x| x.max_thrust_n).collect())
            }
            None => ActuatorLimits::Force(s.controller.force_limit),
        })
        .collect();

    // zenoh
    let session = opts.connect.open(Identity {
        fleet,
        name: wire::WORLD,
        modules: &names,
    })?;
    let (tx, rx) = mpsc::channel();
    let _cmd_sub = subscribe(
        &session,
        fleet,
        &format!("flotilla/{fleet}/*/cmd"),
        n,
        tx.clone(),
    )?;
    let _trace_sub = subscribe(
        &session,
        fleet,
        &format!("flotilla/{fleet}/*/trace"),
        n,
        tx.clone(),
    )?;
    let _alive_sub = subscribe_lost(&session, fleet, tx.clone())?;
    let _token = session
        .liveliness()
        .declare_token(wire::alive_key(fleet, wire::WORLD))
        .wait()?;
    let meas_pubs: Vec<Pub> = names
        .iter()
        .map(|m| -> Result<Pub, DistError> {
            Ok(session
                .declare_publisher(wire::key(fleet, m, Channel::Meas))
                .congestion_control(CongestionControl::Block)
                .express(true)
                .wait()?)
        })
        .collect::<Result<_, _>>()?;
    let now = Instant::now();
    let mut nodes: Vec<NodeState> = names
        .iter()
        .map(|m| NodeState {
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
                module: m.clone(),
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
        })
        .collect();
    let mut errors = Refusals::default();
    let mut traces: BTreeMap<(u64, usize), Vec<TraceEntry>> = BTreeMap::new();
    let mut dead: Vec<DeadNode> = Vec::new();
    let mut cmd_lat: Vec<f64> = Vec::with_capacity(total as usize * n);
    let mut round_trip: Vec<f64> = Vec::with_capacity(total as usize * n);
    let mut tick: u64 = 0;

    // one inbound event; returns nothing, updates the state
    let mut handle = |ev: Inbound,
                      nodes: &mut Vec<NodeState>,
                      tick: u64,
                      traces: &mut BTreeMap<(u64, usize), Vec<TraceEntry>>,
                      dead: &mut Vec<DeadNode>| {
        let (module, ch, bytes) = match ev {
            Inbound::Sample(m, ch, _, b) => (m, ch, b),
            Inbound::Foreign(k) => {
                errors.refuse(who, &k, Reason::ForeignKey, &"not a key of this fleet");
                return;
            }
            Inbound::Oversize(k, size) => {
                errors.refuse(who, &k, Reason::Oversize, &format_args!("{size} bytes"));
                return;
            }
            Inbound::Lost(m) if m == wire::WORLD => return,
            Inbound::Lost(m) => {
                if let Some(i) = names.iter().position(|x| *x == m)
                    && nodes[i].alive
                    && nodes[i].final_report.is_none()
                {
                    nodes[i].alive = false;
                    eprintln!(
                        "world: node {m} lost (liveliness token gone) at t = {:.2} s",
                        tick as f64 * dt
                    );
                    dead.push(DeadNode {
                        module: m,
                        tick,
                        t_s: tick as f64 * dt,
                        reason: "liveliness token lost (process gone)".into(),
                    });
                }
                return;
            }
        };
        let keyname = wire::key(fleet, &module, ch);
        let env = match wire::decode(fleet, &bytes) {
            Ok(e) => e,
            Err(e) => {
                errors.refuse(who, &keyname, Reason::of(&e), &e);
                return;
            }
        };
        let Some(i) = names.iter().position(|x| *x == module) else {
            errors.refuse(who, &keyname, Reason::UnknownModule, &"unknown module");
            return;
        };
        if env.from != Sender::Node(i as u32) {
            errors.refuse(
                who,
                &keyname,
                Reason::SenderMismatch,
                &"sender does not match the key",
            );
            return;
        }
        let recv_ns = wire::wall_ns();
        let node = &mut nodes[i];
        match (ch, env.body) {
            (Channel::Cmd, Body::Ready) => {
                node.ready = true;
                node.last_heard = Instant::now();
            }
            (Channel::Cmd, Body::Cmd(c)) => {
                // every command is checked against the hull, whatever its tick
                if let Err(r) = check_command(&c.actuator, &limits[i]) {
                    errors.refuse(who, &keyname, r, &format_args!("{:?}", c.actuator));
                    return;
                }
                if c.tick > tick {
                    errors.refuse(
                        who,
                        &keyname,
                        Reason::FutureTick,
                        &format_args!("tick {} at tick {tick}", c.tick),
                    );
                    return;
                }
                if c.tick < tick || node.cmd.is_some() {
                    // after its deadline (realtime) or a repeat (a lock-step resend, a
                    // replay): never applied
                    if c.tick < tick && opts.realtime {
                        node.fig.late_commands += 1;
                    }
                    return;
                }
                let ticks = node.cmd_tick.map_or(tick + 1, |k| tick - k);
                if let Err(r) = check_sent_to(&node.sent_to, &c.sent_to, i, ticks) {
                    errors.refuse(who, &keyname, r, &"sent_to counts");
                    return;
                }
                if !(crate::math::all_finite(&c.reference_eta) && c.rotation_rad.is_finite())
                    || c.spec as usize >= specs
                {
                    errors.refuse(
                        who,
                        &keyname,
                        Reason::ImplausibleCommand,
                        &"reference, rotation or spec",
                    );
                    return;
                }
                node.last_heard = Instant::now();
                cmd_lat.push(recv_ns.saturating_sub(env.sent_wall_ns) as f64 / 1e3);
                if let Some((k, at)) = node.meas_published
                    && k == tick
                {
                    round_trip.push(recv_ns.saturating_sub(at) as f64 / 1e3);
                }
                node.cmd = Some(c);
            }
            (Channel::Trace, Body::Trace(t)) => {
                if t.tick > tick {
                    errors.refuse(
                        who,
                        &keyname,
                        Reason::FutureTick,
                        &format_args!("trace of tick {}", t.tick),
                    );
                    return;
                }
                if node.trace_tick.is_some_and(|k| t.tick <= k) {
                    errors.refuse(
                        who,
                        &keyname,
                        Reason::Replay,
                        &format_args!("trace of tick {} again", t.tick),
                    );
                    return;
                }
                if t.entries.iter().any(|e| e.module != names[i])
                    || t.switches.len() > 64
                    || t.entries.len() > 4096
                {
                    errors.refuse(
                        who,
                        &keyname,
                        Reason::SenderMismatch,
                        &"trace entries of another module",
                    );
                    return;
                }
                node.last_heard = Instant::now();
                node.trace_tick = Some(t.tick);
                node.traces += 1;
                node.switches.extend(t.switches);
                if !t.entries.is_empty() {
                    traces.entry((t.tick, i)).or_default().extend(t.entries);
                }
            }
            (Channel::Trace, Body::Final(f)) => {
                if node.final_report.is_some() {
                    errors.refuse(who, &keyname, Reason::Replay, &"a second final report");
                    return;
                }
                node.final_report = Some(*f);
            }
            _ => errors.refuse(
                who,
                &keyname,
                Reason::UnexpectedBody,
                &"unexpected body on this key",
            ),
        }
    };

    // start-up: every node ready and every measurement publisher matched
    let start = Instant::now();
    loop {
        if stop.is_set() {
            return Err(DistError::Interrupted);
        }
        let mut unmatched = Vec::new();
        for (i, p) in meas_pubs.iter().enumerate() {
            if !nodes[i].ready || !p.matching_status().wait()?.matching() {
                unmatched.push(names[i].clone());
            }
        }
        if unmatched.is_empty() {
            break;
        }
        if start.elapsed() > opts.startup_timeout {
            return Err(DistError::Startup(format!(
                "nodes not ready: {}",
                unmatched.join(", ")
            )));
        }
        if let Some(ev) = recv(&rx, Duration::from_millis(50)) {
            handle(ev, &mut nodes, 0, &mut traces, &mut dead);
        }
    }
    eprintln!(
        "world: {} node(s) ready after {:.2} s; {} ticks {}",
        n,
        start.elapsed().as_secs_f64(),
        total,
        if opts.realtime {
            "realtime"
        } else {
            "lock-step"
        }
    );

    let stop_bytes = wire::seal(fleet, Sender::World, Body::Stop)?;
    let loop_start = Instant::now();
    let mut last_checkpoint = Instant::now();
    let mut next_event = 0usize;
    let mut overruns = 0u64;
    let mut interrupted = false;
    let progress_ticks = if opts.progress_every_s > 0.0 {
        ((opts.progress_every_s / dt).round() as u64).max(1)
    } else {
        u64::MAX
    };
    while tick < total {
        if stop.is_set() {
            interrupted = true;
            break;
        }
        let t = tick as f64 * dt;
        // world events
        while let Some(ev) = world_events.get(next_event)
            && ev.at_s <= t + 1e-9
        {
            let range = match ev.module {
                Some(i) => i..i + 1,
                None => 0..n,
            };
            for i in range {
                events::apply_to_hull(&ev.action, &mut hulls[i], t).map_err(|source| {
                    SimError::World {
                        module: names[i].clone(),
                        source,
                    }
                })?;
            }
            next_event += 1;
        }
        // sense and publish
        let tick_start = loop_start + Duration::from_secs_f64(tick as f64 * dt);
        if opts.realtime {
            let now = Instant::now();
            if tick_start > now {
                std::thread::sleep(tick_start - now);
            }
        }
        let meas_all: Vec<Vec<u8>> = (0..n)
            .map(|i| -> Result<Vec<u8>, DistError> {
                let m = hulls[i].sense(t, dt).map_err(|source| SimError::World {
                    module: names[i].clone(),
                    source,
                })?;
                let fb = hulls[i].feedback();
                let expect = (0..n).map(|j| nodes[j].sent_to[i]).collect();
                Ok(wire::seal(
                    fleet,
                    Sender::World,
                    Body::Meas(MeasMsg {
                        tick,
                        measurement: m,
                        tau: fb.tau,
                        thrusters: fb.thrusters.to_vec(),
                        expect,
                    }),
                )?)
            })
            .collect::<Result<_, _>>()?;
        for i in 0..n {
            nodes[i].cmd = None;
            if nodes[i].alive {
                nodes[i].meas_published = Some((tick, wire::wall_ns()));
                nodes[i].asked_at = Instant::now();
                meas_pubs[i].put(meas_all[i].clone()).wait()?;
            }
        }
        stop_the_dead(&mut nodes, &meas_pubs, &stop_bytes)?;
        // gather the commands
        let deadline = tick_start + Duration::from_secs_f64(dt);
        let mut last_resend = Instant::now();
        loop {
            let waiting: Vec<usize> = (0..n)
                .filter(|&i| nodes[i].alive && nodes[i].cmd.is_none())
                .collect();
            if waiting.is_empty() {
                break;
            }
            let now = Instant::now();
            if opts.realtime && now >= deadline {
                break;
            }
            if stop.is_set() {
                interrupted = true;
                break;
            }
            for &i in &waiting {
                // silence counts from the measurement the node owes: time the world spent
                // blocked on another node is not this one's
                let since = nodes[i].last_heard.max(nodes[i].asked_at);
                if since.elapsed() > opts.node_timeout {
                    nodes[i].alive = false;
                    eprintln!(
                        "world: node {} did not answer tick {tick} for {:?}: dead",
                        names[i], opts.node_timeout
                    );
                    dead.push(DeadNode {
                        module: names[i].clone(),
                        tick,
                        t_s: t,
                        reason: format!("no command for {:?}", opts.node_timeout),
                    });
                }
            }
            if !opts.realtime && last_resend.elapsed() > Duration::from_millis(500) {
                // a measurement may have gone before the node's subscription: say it again
                for &i in &waiting {
                    if nodes[i].alive {
                        meas_pubs[i].put(meas_all[i].clone()).wait()?;
                    }
                }
                last_resend = Instant::now();
            }
            let wait = if opts.realtime {
                deadline.saturating_duration_since(now)
            } else {
                Duration::from_millis(100)
            };
            if let Some(ev) = recv(&rx, wait) {
                handle(ev, &mut nodes, tick, &mut traces, &mut dead);
            }
        }
        if interrupted {
            break;
        }
        // actuate, record, integrate (module order)
        let log_this = tick.is_multiple_of(s.log.every_n_steps as u64);
        for i in 0..n {
            let node = &mut nodes[i];
            match node.cmd.take() {
                Some(c) => {
                    node.applied = check_command(&c.actuator, &limits[i]).ok();
                    node.cmd_tick = Some(tick);
                    node.reference_eta = c.reference_eta;
                    node.spec = c.spec;
                    node.rotation = c.rotation_rad;
                    node.sent_to = c.sent_to;
                }
                None if node.alive => node.fig.missed_deadlines += 1,
                None => {}
            }
            let world_err = |source| SimError::World {
                module: names[i].clone(),
                source,
            };
            // a dead node's hull drifts, its thrusters spin down (as a powered-off module's in
            // the simulator); before a node's first command, the same
            let tau = match node.applied {
                Some(cmd) if node.alive => hulls[i].actuate(&cmd, step).map_err(world_err)?,
                _ => hulls[i].actuate_unpowered(step).map_err(world_err)?,
            };
            let eta = hulls[i].state().eta;
            let e = pose_error(&eta, &node.reference_eta);
            let eb = rotation(eta.z).transpose() * Vec3::new(e.x, e.y, 0.0);
            let err = Vec3::new(eb.x, eb.y, e.z);
            if node.alive {
                stats[i].record(t, dt, &err, &tau, band_pos, band_yaw);
            }
            if log_this && i < n_log {
                log.rows.push(LogRow {
                    t,
                    module: i as u32,
                    eta,
                    nu: hulls[i].state().nu,
                    tau,
                    eta_d: node.reference_eta,
                    err,
                    mode: node.spec,
                });
            }
            if !hulls[i].integrate(&model, t, dt) {
                return Err(SimError::Diverged {
                    module: names[i].clone(),
                    t,
                }
                .into());
            }
        }
        // formation metrics (as the simulator's)
        if t >= s.metrics.relative_from_s {
            for (k, &(x, y, d)) in edges.iter().enumerate() {
                crate::sim::summary::record_edge(
                    &mut edge_stats[k],
                    &hulls[x].state().eta,
                    &hulls[y].state().eta,
                    &d,
                    formation.heading0 + nodes[x].rotation,
                );
            }
        }
        if has_network {
            for x in 0..n {
                for y in x + 1..n {
                    let d = hulls[x].state().eta - hulls[y].state().eta;
                    min_separation = min_separation.min(d.x.hypot(d.y));
                }
            }
        }
        if opts.realtime && Instant::now() > deadline + Duration::from_secs_f64(dt) {
            overruns += 1;
        }
        tick += 1;
        if tick.is_multiple_of(progress_ticks) {
            eprintln!("world: t = {:.1} s", tick as f64 * dt);
        }
        if last_checkpoint.elapsed() >= opts.checkpoint_every {
            checkpoint(&Checkpoint {
                log: &log,
                ticks: tick,
                t_s: tick as f64 * dt,
                dead_nodes: &dead,
                mode: if opts.realtime {
                    "realtime"
                } else {
                    "lockstep"
                },
            });
            last_checkpoint = Instant::now();
        }
    }
    let wall_s = loop_start.elapsed().as_secs_f64();
    let t = tick as f64 * dt;
    // stop the nodes and collect their final reports and every trace message
    let stop_start = Instant::now();
    let mut last_stop = Instant::now() - Duration::from_secs(1);
    loop {
        let waiting: Vec<usize> = (0..n)
            .filter(|&i| {
                nodes[i].alive
                    && nodes[i]
                        .final_report
                        .as_ref()
                        .is_none_or(|f| nodes[i].traces < f.trace_messages)
            })
            .collect();
        if waiting.is_empty() || stop_start.elapsed() > Duration::from_secs(5) {
            break;
        }
        if last_stop.elapsed() > Duration::from_millis(500) {
            for &i in &waiting {
                if nodes[i].final_report.is_none() {
                    meas_pubs[i].put(stop_bytes.clone()).wait()?;
                }
            }
            last_stop = Instant::now();
        }
        if let Some(ev) = recv(&rx, Duration::from_millis(50)) {
            handle(ev, &mut nodes, tick, &mut traces, &mut dead);
        }
    }
    let _ = session.close().wait();

    // the output, as the simulator's finish()
    let mut network = NetworkStats::default();
    let modules = (0..n)
        .map(|i| {
            let node = &mut nodes[i];
            let mut sum = stats[i].summary(&names[i], dt);
            if let Some(th) = hulls[i].thrusters() {
                let w = th.wear();
                sum.peak_thrust_n = w.peak_thrust_n;
                sum.thruster_travel_rad = w.angle_travel_rad;
                sum.thrust_travel_n = w.thrust_travel_n;
            }
            sum.manoeuvre_switches = node.switches.len();
            match &node.final_report {
                Some(f) => {
                    sum.final_manoeuvre = f.final_manoeuvre.clone();
                    sum.protocol_state = f.protocol_state.clone();
                    sum.refusals = f.refusals.clone();
                    network.sent += f.sent;
                    network.dropped += f.dropped;
                    network.duplicated += f.duplicated;
                    network.delivered += f.delivered;
                    node.fig.wire_errors = f.wire_errors;
                    node.fig.refused = f.refused.clone();
                    node.fig.late_messages = f.late_messages;
                    node.fig.peer_latency = f.peer_latency;
                    node.fig.lost_peers = f.lost_peers;
                    node.fig.barrier_timeouts = f.barrier_timeouts;
                    node.fig.stale_measurements = f.stale_measurements;
                    node.fig.reported = true;
                }
                None => {
                    sum.final_manoeuvre = node
                        .switches
                        .last()
                        .map_or_else(|| "?".to_string(), |sw| sw.to.clone());
                    sum.protocol_state = None;
                }
            }
            sum
        })
        .collect();
    let names_ref = &names;
    let mut switches: Vec<ModuleSwitch> = nodes
        .iter()
        .enumerate()
        .flat_map(|(i, node)| {
            node.switches.iter().map(move |sw| ModuleSwitch {
                module: names_ref[i].clone(),
                switch: sw.clone(),
            })
        })
        .collect();
    switches.sort_by(|x, y| x.switch.t_s.total_cmp(&y.switch.t_s));
    let protocol_trace: Vec<TraceEntry> = traces.into_values().flatten().collect();
    let summary = Summary {
        scenario: s.name.clone(),
        duration_s: t,
        steps: tick,
        wall_s,
        real_time_factor: if wall_s > 0.0 {
            t / wall_s
        } else {
            f64::INFINITY
        },
        module_count: n,
        modules,
        edges: edges
            .iter()
            .zip(&edge_stats)
            .map(|(&(x, y, _), st)| EdgeSummary {
                a: names[x].clone(),
                b: names[y].clone(),
                peak_rel_pos_error_m: st[0],
                peak_rel_yaw_error_deg: st[1].to_degrees(),
                final_rel_pos_error_m: st[2],
            })
            .collect(),
        peak_relative_pos_error_m: edge_stats.iter().map(|s| s[0]).fold(0.0, f64::max),
        min_separation_m: min_separation.is_finite().then_some(min_separation),
        final_spacing_error_m: edge_stats.iter().map(|s| s[2]).fold(0.0, f64::max),
        network: has_network.then_some(network),
    };
    let figs: Vec<NodeFigures> = nodes.iter().map(|x| x.fig.clone()).collect();
    let stats = DistStats {
        mode: if opts.realtime {
            "realtime"
        } else {
            "lockstep"
        }
        .to_string(),
        ticks: tick,
        wall_s,
        sim_s_per_wall_s: if wall_s > 0.0 { t / wall_s } else { 0.0 },
        missed_deadlines: figs.iter().map(|f| f.missed_deadlines).sum(),
        overruns,
        wire_errors: errors.total(),
        wire_errors_total: errors.total() + figs.iter().map(|f| f.wire_errors).sum::<u64>(),
        refused: errors.counts().clone(),
        refused_total: {
            let mut all = errors.counts().clone();
            for f in &figs {
                for (r, c) in &f.refused {
                    *all.entry(*r).or_default() += c;
                }
            }
            all
        },
        dead_nodes: dead,
        cmd_latency: Latency::of(&mut cmd_lat),
        round_trip: Latency::of(&mut round_trip),
        nodes: figs,
        interrupted,
    };
    Ok(WorldReport {
        output: RunOutput {
            summary,
            log,
            switches,
            protocol_trace,
        },
        stats,
    })
}

/// Send the stop to every node declared dead, once a second: a stalled process that resumes
/// ends (it sends its final report) instead of acting on a world that went on without it.
fn stop_the_dead(nodes: &mut [NodeState], pubs: &[Pub], stop: &[u8]) -> Result<(), DistError> {
    for (node, p) in nodes.iter_mut().zip(pubs) {
        if !node.alive
            && node.final_report.is_none()
            && node
                .last_stop
                .is_none_or(|t| t.elapsed() > Duration::from_secs(1))
        {
            p.put(stop.to_vec()).wait()?;
            node.last_stop = Some(Instant::now());
        }
    }
    Ok(())
}
