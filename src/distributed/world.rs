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
//! hosts); this host adds the transport: start-up (`WorldHost::start`, `wait_ready`), the tick
//! (`WorldHost::tick`) and shutdown (`WorldHost::shutdown`, `report`).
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
use super::wire::{self, Body, Channel, CmdMsg, FinalMsg, Latency, MeasMsg, Sender, TraceMsg};
use super::{Connect, DistError, Identity, Inbound, StopFlag, recv, subscribe, subscribe_lost};
use crate::math::Vec3;
use crate::network::NetworkStats;
use crate::onboard::ActuatorCommand;
use crate::protocol::trace::TraceEntry;
use crate::sim::LoadedScenario;
use crate::sim::ModuleSummary;
use crate::sim::assemble::build_world;
use crate::sim::log::Log;
use crate::sim::resolve::{ResolvedEvent, resolve};
use crate::sim::runner::{ModuleSwitch, RunOutput};
use crate::sim::scenario::Scenario;
use crate::sim::stepper::{Applied, RunFigures, Stepper};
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

impl NodeState {
    /// Module `module` of a fleet of `n`, not heard from yet.
    fn new(module: &str, n: usize, now: Instant) -> Self {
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
    fn take_command(&mut self, tick: u64, limits: &ActuatorLimits) {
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
    fn applied(&self) -> Applied<'_> {
        Applied {
            command: self.applied.as_ref().filter(|_| self.alive),
            reference_eta: self.reference_eta,
            spec: self.spec,
            rotation_rad: self.rotation,
            record_stats: self.alive,
        }
    }
}

/// Who refuses in the world's refusal records.
const WHO: &str = "world";

/// What the world hears from the nodes, checked: their state, the trace, the refusals.
struct Inbox {
    fleet: String,
    names: Vec<String>,
    /// What each hull's actuators accept.
    limits: Vec<ActuatorLimits>,
    /// Manoeuvre specs (a command's `spec` indexes them).
    specs: usize,
    realtime: bool,
    dt: f64,
    nodes: Vec<NodeState>,
    errors: Refusals,
    traces: BTreeMap<(u64, usize), Vec<TraceEntry>>,
    dead: Vec<DeadNode>,
    cmd_lat: Vec<f64>,
    round_trip: Vec<f64>,
}

impl Inbox {
    /// One inbound event at tick `tick`.
    fn handle(&mut self, ev: Inbound, tick: u64) {
        let (module, ch, bytes) = match ev {
            Inbound::Sample(m, ch, _, b) => (m, ch, b),
            Inbound::Foreign(k) => {
                self.errors
                    .refuse(WHO, &k, Reason::ForeignKey, &"not a key of this fleet");
                return;
            }
            Inbound::Oversize(k, size) => {
                let size = format_args!("{size} bytes");
                self.errors.refuse(WHO, &k, Reason::Oversize, &size);
                return;
            }
            Inbound::Lost(m) if m == wire::WORLD => return,
            Inbound::Lost(m) => return self.lost(m, tick),
        };
        let keyname = wire::key(&self.fleet, &module, ch);
        let env = match wire::decode(&self.fleet, &bytes) {
            Ok(e) => e,
            Err(e) => {
                self.errors.refuse(WHO, &keyname, Reason::of(&e), &e);
                return;
            }
        };
        let Some(i) = self.names.iter().position(|x| *x == module) else {
            let why = &"unknown module";
            self.errors
                .refuse(WHO, &keyname, Reason::UnknownModule, why);
            return;
        };
        if env.from != Sender::Node(i as u32) {
            let why = &"sender does not match the key";
            self.errors
                .refuse(WHO, &keyname, Reason::SenderMismatch, why);
            return;
        }
        let recv_ns = wire::wall_ns();
        match (ch, env.body) {
            (Channel::Cmd, Body::Ready) => {
                self.nodes[i].ready = true;
                self.nodes[i].last_heard = Instant::now();
            }
            (Channel::Cmd, Body::Cmd(c)) => {
                let latency_ns = recv_ns.saturating_sub(env.sent_wall_ns);
                self.command(i, &keyname, c, tick, recv_ns, latency_ns);
            }
            (Channel::Trace, Body::Trace(t)) => self.trace(i, &keyname, t, tick),
            (Channel::Trace, Body::Final(f)) => {
                if self.nodes[i].final_report.is_some() {
                    let why = &"a second final report";
                    self.errors.refuse(WHO, &keyname, Reason::Replay, why);
                    return;
                }
                self.nodes[i].final_report = Some(*f);
            }
            _ => self.errors.refuse(
                WHO,
                &keyname,
                Reason::UnexpectedBody,
                &"unexpected body on this key",
            ),
        }
    }

    /// Node `m`'s liveliness token went.
    fn lost(&mut self, m: String, tick: u64) {
        if let Some(i) = self.names.iter().position(|x| *x == m)
            && self.nodes[i].alive
            && self.nodes[i].final_report.is_none()
        {
            self.nodes[i].alive = false;
            eprintln!(
                "world: node {m} lost (liveliness token gone) at t = {:.2} s",
                tick as f64 * self.dt
            );
            self.dead.push(DeadNode {
                module: m,
                tick,
                t_s: tick as f64 * self.dt,
                reason: "liveliness token lost (process gone)".into(),
            });
        }
    }

    /// Node `i`'s command `c`, received at `recv_ns` (wall), `latency_ns` after it was sent.
    fn command(
        &mut self,
        i: usize,
        keyname: &str,
        c: CmdMsg,
        tick: u64,
        recv_ns: u64,
        latency_ns: u64,
    ) {
        // every command is checked against the hull, whatever its tick
        if let Err(r) = check_command(&c.actuator, &self.limits[i]) {
            let what = format_args!("{:?}", c.actuator);
            self.errors.refuse(WHO, keyname, r, &what);
            return;
        }
        if c.tick > tick {
            let what = format_args!("tick {} at tick {tick}", c.tick);
            self.errors.refuse(WHO, keyname, Reason::FutureTick, &what);
            return;
        }
        let node = &mut self.nodes[i];
        if c.tick < tick || node.cmd.is_some() {
            // after its deadline (realtime) or a repeat (a lock-step resend, a replay): never
            // applied
            if c.tick < tick && self.realtime {
                node.fig.late_commands += 1;
            }
            return;
        }
        let ticks = node.cmd_tick.map_or(tick + 1, |k| tick - k);
        if let Err(r) = check_sent_to(&node.sent_to, &c.sent_to, i, ticks) {
            self.errors.refuse(WHO, keyname, r, &"sent_to counts");
            return;
        }
        if !(crate::math::all_finite(&c.reference_eta) && c.rotation_rad.is_finite())
            || c.spec as usize >= self.specs
        {
            let why = &"reference, rotation or spec";
            self.errors
                .refuse(WHO, keyname, Reason::ImplausibleCommand, why);
            return;
        }
        node.last_heard = Instant::now();
        self.cmd_lat.push(latency_ns as f64 / 1e3);
        if let Some((k, at)) = node.meas_published
            && k == tick
        {
            self.round_trip
                .push(recv_ns.saturating_sub(at) as f64 / 1e3);
        }
        node.cmd = Some(c);
    }

    /// Node `i`'s trace message `t`.
    fn trace(&mut self, i: usize, keyname: &str, t: TraceMsg, tick: u64) {
        if t.tick > tick {
            let what = format_args!("trace of tick {}", t.tick);
            self.errors.refuse(WHO, keyname, Reason::FutureTick, &what);
            return;
        }
        let node = &mut self.nodes[i];
        if node.trace_tick.is_some_and(|k| t.tick <= k) {
            let what = format_args!("trace of tick {} again", t.tick);
            self.errors.refuse(WHO, keyname, Reason::Replay, &what);
            return;
        }
        if t.entries.iter().any(|e| e.module != self.names[i])
            || t.switches.len() > 64
            || t.entries.len() > 4096
        {
            let why = &"trace entries of another module";
            self.errors
                .refuse(WHO, keyname, Reason::SenderMismatch, why);
            return;
        }
        node.last_heard = Instant::now();
        node.trace_tick = Some(t.tick);
        node.traces += 1;
        node.switches.extend(t.switches);
        if !t.entries.is_empty() {
            self.traces
                .entry((t.tick, i))
                .or_default()
                .extend(t.entries);
        }
    }

    /// Declare dead every node waited for that has been silent for `timeout` since the
    /// measurement it owes (time the world spent blocked on another node is not its).
    fn time_out(&mut self, waiting: &[usize], timeout: Duration, tick: u64) {
        for &i in waiting {
            let node = &mut self.nodes[i];
            if node.last_heard.max(node.asked_at).elapsed() > timeout {
                node.alive = false;
                eprintln!(
                    "world: node {} did not answer tick {tick} for {timeout:?}: dead",
                    self.names[i]
                );
                self.dead.push(DeadNode {
                    module: self.names[i].clone(),
                    tick,
                    t_s: tick as f64 * self.dt,
                    reason: format!("no command for {timeout:?}"),
                });
            }
        }
    }
}

/// The world's zenoh side: the session, its subscriptions, the measurement publishers.
struct Link {
    session: zenoh::Session,
    rx: mpsc::Receiver<Inbound>,
    _subscribers: [zenoh::pubsub::Subscriber<()>; 3],
    _token: zenoh::liveliness::LivelinessToken,
    meas_pubs: Vec<Pub>,
    stop_bytes: Vec<u8>,
}

impl Link {
    /// Open the session, subscribe the nodes' commands, traces and liveliness, declare the
    /// world's token and a measurement publisher per module.
    fn open(opts: &WorldOptions, names: &[String]) -> Result<Self, DistError> {
        let fleet = opts.fleet.as_str();
        let n = names.len();
        let session = opts.connect.open(Identity {
            fleet,
            name: wire::WORLD,
            modules: names,
        })?;
        let (tx, rx) = mpsc::channel();
        let cmd_key = format!("flotilla/{fleet}/*/cmd");
        let trace_key = format!("flotilla/{fleet}/*/trace");
        let subscribers = [
            subscribe(&session, fleet, &cmd_key, n, tx.clone())?,
            subscribe(&session, fleet, &trace_key, n, tx.clone())?,
            subscribe_lost(&session, fleet, tx.clone())?,
        ];
        let token = session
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
        Ok(Self {
            stop_bytes: wire::seal(fleet, Sender::World, Body::Stop)?,
            session,
            rx,
            _subscribers: subscribers,
            _token: token,
            meas_pubs,
        })
    }
}

/// The world process: the [`Stepper`] (hulls, statistics, log, formation metrics), the
/// scenario's world events, the nodes as heard ([`Inbox`]) and the zenoh [`Link`].
struct WorldHost<'a> {
    opts: &'a WorldOptions,
    scenario: &'a Scenario,
    world: Stepper,
    /// The scenario's events with a world part (file order).
    events: Vec<ResolvedEvent>,
    next_event: usize,
    has_network: bool,
    /// Ticks to run.
    total: u64,
    dt: f64,
    inbox: Inbox,
    link: Link,
    tick: u64,
    overruns: u64,
    interrupted: bool,
    loop_start: Instant,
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

impl<'a> WorldHost<'a> {
    /// Build the world (the hulls of `loaded`, as the simulator's) and open the zenoh side.
    fn start(loaded: &'a LoadedScenario, opts: &'a WorldOptions) -> Result<Self, DistError> {
        // the world's side only: the hulls, no stack (each node builds its own)
        let r = resolve(loaded)?;
        let hulls = build_world(&r)?;
        let s = &loaded.scenario;
        let dt = s.dt_s.get();
        let names = r.formation.names.clone();
        let n = names.len();
        let events: Vec<_> = r
            .events
            .into_iter()
            .filter(|e| e.action.touches_hull())
            .collect();
        let duration = opts
            .duration_s
            .unwrap_or(s.duration_s.get())
            .min(s.duration_s.get());
        let total = (duration / dt).round() as u64;
        let modes: Vec<String> = r
            .library
            .specs()
            .iter()
            .map(|c| c.spec.name.clone())
            .collect();
        let specs = modes.len();
        let has_network = r.protocol.is_some();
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
        let world = Stepper::new(
            hulls,
            r.class.model,
            &r.formation,
            s,
            modes,
            total,
            has_network,
        )?;
        let link = Link::open(opts, &names)?;
        let now = Instant::now();
        let nodes = names.iter().map(|m| NodeState::new(m, n, now)).collect();
        let inbox = Inbox {
            fleet: opts.fleet.clone(),
            names,
            limits,
            specs,
            realtime: opts.realtime,
            dt,
            nodes,
            errors: Refusals::default(),
            traces: BTreeMap::new(),
            dead: Vec::new(),
            cmd_lat: Vec::with_capacity(total as usize * n),
            round_trip: Vec::with_capacity(total as usize * n),
        };
        Ok(Self {
            opts,
            scenario: s,
            world,
            events,
            next_event: 0,
            has_network,
            total,
            dt,
            inbox,
            link,
            tick: 0,
            overruns: 0,
            interrupted: false,
            loop_start: Instant::now(),
        })
    }

    /// `"lockstep"` or `"realtime"`.
    fn mode(&self) -> &'static str {
        if self.opts.realtime {
            "realtime"
        } else {
            "lockstep"
        }
    }

    /// Start-up: every node ready and every measurement publisher matched.
    fn wait_ready(&mut self, stop: &StopFlag) -> Result<(), DistError> {
        let start = Instant::now();
        loop {
            if stop.is_set() {
                return Err(DistError::Interrupted);
            }
            let mut unmatched = Vec::new();
            for (i, p) in self.link.meas_pubs.iter().enumerate() {
                if !self.inbox.nodes[i].ready || !p.matching_status().wait()?.matching() {
                    unmatched.push(self.inbox.names[i].clone());
                }
            }
            if unmatched.is_empty() {
                break;
            }
            if start.elapsed() > self.opts.startup_timeout {
                return Err(DistError::Startup(format!(
                    "nodes not ready: {}",
                    unmatched.join(", ")
                )));
            }
            if let Some(ev) = recv(&self.link.rx, Duration::from_millis(50)) {
                self.inbox.handle(ev, 0);
            }
        }
        eprintln!(
            "world: {} node(s) ready after {:.2} s; {} ticks {}",
            self.inbox.nodes.len(),
            start.elapsed().as_secs_f64(),
            self.total,
            if self.opts.realtime {
                "realtime"
            } else {
                "lock-step"
            }
        );
        Ok(())
    }

    /// One tick: world events, sense and publish, gather the commands, step the world.
    /// `false`: interrupted by `stop` (the tick is not stepped).
    fn tick(&mut self, stop: &StopFlag) -> Result<bool, DistError> {
        if stop.is_set() {
            return Ok(false);
        }
        let t = self.tick as f64 * self.dt;
        self.apply_events(t)?;
        let tick_start = self.loop_start + Duration::from_secs_f64(t);
        if self.opts.realtime {
            let now = Instant::now();
            if tick_start > now {
                std::thread::sleep(tick_start - now);
            }
        }
        let meas_all = self.publish_measurements(t)?;
        let deadline = tick_start + Duration::from_secs_f64(self.dt);
        if !self.gather_commands(&meas_all, deadline, stop)? {
            return Ok(false);
        }
        self.step_world(t)?;
        if self.opts.realtime && Instant::now() > deadline + Duration::from_secs_f64(self.dt) {
            self.overruns += 1;
        }
        self.tick += 1;
        Ok(true)
    }

    /// The scenario's world events due at `t` (disturbances, thruster and sensor faults).
    fn apply_events(&mut self, t: f64) -> Result<(), DistError> {
        while let Some(ev) = self.events.get(self.next_event)
            && ev.at_s <= t + 1e-9
        {
            let range = match ev.module {
                Some(i) => i..i + 1,
                None => 0..self.world.len(),
            };
            for i in range {
                self.world.apply_event(i, &ev.action, t)?;
            }
            self.next_event += 1;
        }
        Ok(())
    }

    /// Every hull senses; each live node is sent its measurement with the message counts it
    /// must wait for. Returns the sealed measurements (for resends).
    fn publish_measurements(&mut self, t: f64) -> Result<Vec<Vec<u8>>, DistError> {
        let n = self.world.len();
        let tick = self.tick;
        let fleet = self.opts.fleet.as_str();
        let meas_all: Vec<Vec<u8>> = (0..n)
            .map(|i| -> Result<Vec<u8>, DistError> {
                let hull = self.world.hull_mut(i);
                let m = hull.sense(t, self.dt);
                let m = m.map_err(|source| self.world.context().world_error(i, source))?;
                let fb = self.world.hull_mut(i).feedback();
                let expect = (0..n).map(|j| self.inbox.nodes[j].sent_to[i]).collect();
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
        for (i, node) in self.inbox.nodes.iter_mut().enumerate() {
            node.cmd = None;
            if node.alive {
                node.meas_published = Some((tick, wire::wall_ns()));
                node.asked_at = Instant::now();
                self.link.meas_pubs[i].put(meas_all[i].clone()).wait()?;
            }
        }
        stop_the_dead(
            &mut self.inbox.nodes,
            &self.link.meas_pubs,
            &self.link.stop_bytes,
        )?;
        Ok(meas_all)
    }

    /// Every live node's command for this tick (lock-step: as soon as all are in; realtime:
    /// until `deadline`). `false`: interrupted by `stop`.
    fn gather_commands(
        &mut self,
        meas_all: &[Vec<u8>],
        deadline: Instant,
        stop: &StopFlag,
    ) -> Result<bool, DistError> {
        let realtime = self.opts.realtime;
        let mut last_resend = Instant::now();
        loop {
            let nodes = &self.inbox.nodes;
            let waiting: Vec<usize> = (0..nodes.len())
                .filter(|&i| nodes[i].alive && nodes[i].cmd.is_none())
                .collect();
            if waiting.is_empty() {
                return Ok(true);
            }
            let now = Instant::now();
            if realtime && now >= deadline {
                return Ok(true);
            }
            if stop.is_set() {
                return Ok(false);
            }
            self.inbox
                .time_out(&waiting, self.opts.node_timeout, self.tick);
            if !realtime && last_resend.elapsed() > Duration::from_millis(500) {
                // a measurement may have gone before the node's subscription: say it again
                for &i in &waiting {
                    if self.inbox.nodes[i].alive {
                        self.link.meas_pubs[i].put(meas_all[i].clone()).wait()?;
                    }
                }
                last_resend = Instant::now();
            }
            let wait = if realtime {
                deadline.saturating_duration_since(now)
            } else {
                Duration::from_millis(100)
            };
            if let Some(ev) = recv(&self.link.rx, wait) {
                self.inbox.handle(ev, self.tick);
            }
        }
    }

    /// In module order, each node's command applied to its hull ([`Stepper::step_module`]:
    /// actuate, statistics, log row, integrate); then the formation metrics.
    fn step_world(&mut self, t: f64) -> Result<(), DistError> {
        let n_log = self.world.log_modules_at(self.tick);
        for i in 0..self.world.len() {
            let node = &mut self.inbox.nodes[i];
            node.take_command(self.tick, &self.inbox.limits[i]);
            self.world.step_module(i, t, node.applied(), i < n_log)?;
        }
        self.world.end_step(t);
        Ok(())
    }

    /// Stop the nodes and collect their final reports and every trace message (at most 5 s),
    /// then close the session.
    fn shutdown(&mut self) -> Result<(), DistError> {
        let stop_start = Instant::now();
        let mut last_stop = Instant::now() - Duration::from_secs(1);
        loop {
            let nodes = &self.inbox.nodes;
            let waiting: Vec<usize> = (0..nodes.len())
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
                    if self.inbox.nodes[i].final_report.is_none() {
                        let stop = self.link.stop_bytes.clone();
                        self.link.meas_pubs[i].put(stop).wait()?;
                    }
                }
                last_stop = Instant::now();
            }
            if let Some(ev) = recv(&self.link.rx, Duration::from_millis(50)) {
                self.inbox.handle(ev, self.tick);
            }
        }
        let _ = self.link.session.close().wait();
        Ok(())
    }

    /// The output, as the simulator's, and the distributed figures; `wall_s`: the tick loop's.
    fn report(self, wall_s: f64) -> WorldReport {
        let mode = self.mode();
        let WorldHost {
            scenario,
            world,
            mut inbox,
            tick,
            overruns,
            interrupted,
            has_network,
            dt,
            ..
        } = self;
        let t = tick as f64 * dt;
        let mut network = NetworkStats::default();
        for f in inbox.nodes.iter().filter_map(|x| x.final_report.as_ref()) {
            network.sent += f.sent;
            network.dropped += f.dropped;
            network.duplicated += f.duplicated;
            network.delivered += f.delivered;
        }
        let run = RunFigures {
            scenario: scenario.name.clone(),
            duration_s: t,
            steps: tick,
            wall_s,
            network: has_network.then_some(network),
        };
        let (summary, log) = world.finish(run, |i, sum| node_summary(&mut inbox.nodes[i], sum));
        let names = &inbox.names;
        let mut switches: Vec<ModuleSwitch> = inbox
            .nodes
            .iter()
            .enumerate()
            .flat_map(|(i, node)| {
                node.switches.iter().map(move |sw| ModuleSwitch {
                    module: names[i].clone(),
                    switch: sw.clone(),
                })
            })
            .collect();
        switches.sort_by(|x, y| x.switch.t_s.total_cmp(&y.switch.t_s));
        let protocol_trace: Vec<TraceEntry> = std::mem::take(&mut inbox.traces)
            .into_values()
            .flatten()
            .collect();
        let stats = dist_stats(mode, tick, t, wall_s, overruns, interrupted, inbox);
        WorldReport {
            output: RunOutput {
                summary,
                log,
                switches,
                protocol_trace,
            },
            stats,
        }
    }
}

/// What node `node` reported into its module's summary (and its figures).
fn node_summary(node: &mut NodeState, sum: &mut ModuleSummary) {
    sum.manoeuvre_switches = node.switches.len();
    match &node.final_report {
        Some(f) => {
            sum.final_manoeuvre = f.final_manoeuvre.clone();
            sum.protocol_state = f.protocol_state.clone();
            sum.refusals = f.refusals.clone();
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
}

/// The distributed figures of a run of `ticks` ticks (`t` simulated seconds, `wall_s` wall).
fn dist_stats(
    mode: &str,
    ticks: u64,
    t: f64,
    wall_s: f64,
    overruns: u64,
    interrupted: bool,
    mut inbox: Inbox,
) -> DistStats {
    let figs: Vec<NodeFigures> = inbox.nodes.iter().map(|x| x.fig.clone()).collect();
    let errors = &inbox.errors;
    DistStats {
        mode: mode.to_string(),
        ticks,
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
        dead_nodes: std::mem::take(&mut inbox.dead),
        cmd_latency: Latency::of(&mut inbox.cmd_lat),
        round_trip: Latency::of(&mut inbox.round_trip),
        nodes: figs,
        interrupted,
    }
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
