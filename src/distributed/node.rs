//! One module's onboard stack as a process: a thin host around
//! [`OnboardStack::step`](crate::onboard::OnboardStack::step).
//!
//! Per tick k (t = k·dt), once the world's measurement for k is in (and, in lock-step, every
//! message the world says this node's senders published to it):
//! 1. the scenario's events for this module due at t (manoeuvre commands, operator commands,
//!    thruster faults), then operator commands that arrived on the `op` key;
//! 2. messages whose delivery tick has come, in (delivery time, send tick, broadcasts before
//!    protocol messages, sender, link sequence) order;
//! 3. peers whose liveliness token disappeared since the last tick are reported lost
//!    (`Inputs::lost`: their automata's `Lost` transitions; comms freshness itself is the
//!    `NeighboursFresherThan` invariant of the shipped `coordinated_dp`, inside the stack);
//! 4. the stack steps;
//! 5. its protocol messages go through this node's copy of the scenario's network model (its
//!    own random stream: loss, duplication, latency, partitions) and are published with their
//!    delivery tick; then the state broadcast stamped k+1 (every `state_period_s`); then the
//!    tick's trace; then the command (last: when the world has it, everything else of the tick
//!    was published before).
//!
//! Who does what: `set_up` builds the node's part from the scenario (no zenoh); `Link` is the
//! zenoh side (session, subscriptions, token, publishers, link sequence numbers); `NodeHost`
//! holds the loop's state: `NodeHost::start` (set-up, link, publishers matched, `Ready`),
//! `NodeHost::step` (phases 1–5 above: `take_events`, `deliver`, `take_losses`, `step_stack`,
//! `send_protocol`, `broadcast`, `publish_trace`, `publish_command`), `NodeHost::receive` (the
//! wait and the stall check), `NodeHost::handle` and its handlers (`measurement`, `peer`,
//! `operator_command`, `peer_lost`, `final_report`) and `NodeHost::idle` (re-sent `Ready`,
//! world time-outs). [`run`] drives the turns and ends the session (`Flow`).

use std::collections::VecDeque;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::qos::CongestionControl;

use super::guard::LinkGuard;
use super::refusal::{Reason, Refusals};
use super::wire::{
    self, Body, Channel, CmdMsg, FinalMsg, Latency, MeasMsg, PeerMsg, PeerPayload, Sender,
    TraceMsg, WireActuator,
};
use super::{Connect, DistError, Identity, Inbound, StopFlag, recv, subscribe, subscribe_lost};
use crate::network::{Delivery, Network};
use crate::onboard::{
    ActuatorCommand, ActuatorFeedback, Incoming, Inputs, OnboardStack, Outputs, Payload,
};
use crate::protocol::message::NumberedMessage;
use crate::protocol::trace::TraceEntry;
use crate::sim::LoadedScenario;
use crate::sim::SimError;
use crate::sim::assemble::{ResolvedEvent, build_stack, resolve};
use crate::sim::events::{self, OnboardPart};
use crate::types::{PeerState, ResolvedCommand};

/// How a node runs.
#[derive(Clone, Debug)]
pub struct NodeOptions {
    /// Fleet name (the second key segment).
    pub fleet: String,
    /// The module this node runs.
    pub module: String,
    /// zenoh endpoints.
    pub connect: Connect,
    /// Realtime: step on whatever has arrived (no waiting for peers' messages).
    pub realtime: bool,
    /// How long to wait for the world and the peers at start-up.
    pub startup_timeout: Duration,
    /// Stop (cleanly) after this long without a measurement once running.
    pub world_timeout: Duration,
    /// Lock-step: step anyway after waiting this long for the messages a measurement says
    /// have been published to this node (a forged count cannot stall it for good).
    pub barrier_timeout: Duration,
}

impl NodeOptions {
    /// Defaults for module `module` of fleet `fleet`: lock-step, 60 s start-up, 15 s world
    /// time-out, 5 s barrier time-out.
    pub fn new(fleet: &str, module: &str, connect: Connect) -> Self {
        Self {
            fleet: fleet.to_string(),
            module: module.to_string(),
            connect,
            realtime: false,
            startup_timeout: Duration::from_secs(60),
            world_timeout: Duration::from_secs(15),
            barrier_timeout: Duration::from_secs(5),
        }
    }
}

/// What a node did.
#[derive(Clone, Debug)]
pub struct NodeReport {
    /// Ticks stepped.
    pub ticks: u64,
    /// Its final report, as sent to the world.
    pub report: FinalMsg,
}

struct Pending {
    from: usize,
    msg: PeerMsg,
}

type Pub = zenoh::pubsub::Publisher<'static>;

fn publisher(session: &zenoh::Session, key: String) -> Result<Pub, DistError> {
    Ok(session
        .declare_publisher(key)
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()?)
}

fn put(p: &Pub, bytes: Vec<u8>) -> Result<(), DistError> {
    Ok(p.put(bytes).wait()?)
}

fn to_wire(a: &ActuatorCommand) -> WireActuator {
    match a {
        ActuatorCommand::Force(t) => WireActuator::Force(*t),
        ActuatorCommand::Thrusters { .. } => {
            WireActuator::Thrusters(a.thruster_commands().to_vec())
        }
    }
}

/// What a node runs, built from the scenario before any zenoh session is opened: its one
/// onboard stack (no other module's), its copy of the network model, its events.
struct Setup {
    me: usize,
    names: Vec<String>,
    neighbours: Vec<usize>,
    /// Without a protocol, the neighbours' states of the exchange at t = 0.
    initial: Vec<(usize, PeerState, bool)>,
    stack: OnboardStack,
    network: Option<(Network<Payload>, u64)>,
    /// Other modules' scheduled power losses: (when reported lost, module), by time.
    scheduled_losses: Vec<(f64, usize)>,
    /// Per module: has a scheduled power loss.
    scheduled: Vec<bool>,
    /// This module's events with an onboard part, by time.
    events: Vec<ResolvedEvent>,
}

/// Resolve `loaded` and build module `module`'s part: one stack.
fn set_up(loaded: &LoadedScenario, module: &str) -> Result<Setup, DistError> {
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
    let stack = build_stack(&r, me)?;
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
                .filter(|&j| j != me)
                .map(|j| (e.at_s + lost_after_s, j))
        })
        .collect();
    scheduled_losses.sort_by(|x, y| x.0.total_cmp(&y.0));
    let scheduled: Vec<bool> = (0..n)
        .map(|j| scheduled_losses.iter().any(|&(_, x)| x == j))
        .collect();
    let events: Vec<ResolvedEvent> = r
        .events
        .into_iter()
        .filter(|e| e.module.is_none_or(|m| m == me))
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

/// Run module `opts.module` of `loaded` until the world stops it (or `stop` is set).
///
/// Each turn either steps the tick whose measurement is in (`NodeHost::step`) or waits for
/// one inbound sample (`NodeHost::receive`) and handles it (`NodeHost::handle`, or
/// `NodeHost::idle` when nothing came). The end of the session is decided here: a clean
/// stop publishes the final report and closes; a lost world closes in the background.
pub fn run(
    loaded: LoadedScenario,
    opts: &NodeOptions,
    stop: &StopFlag,
) -> Result<NodeReport, DistError> {
    let mut host = NodeHost::start(&loaded, opts, stop)?;
    loop {
        if stop.is_set() {
            return Err(DistError::Interrupted);
        }
        let flow = if host.ready_to_step() {
            host.step()?;
            Flow::Go
        } else {
            match host.receive() {
                (Some(ev), stale) => host.handle(ev, stale)?,
                (None, _) => host.idle()?,
            }
        };
        match flow {
            Flow::Go => {}
            Flow::Stop(report) => {
                // let the last publication leave before the session closes
                std::thread::sleep(Duration::from_millis(100));
                let _ = host.link.session.close().wait();
                return Ok(report);
            }
            Flow::Abandon(e) => {
                // nothing will apply a command any more: publish nothing, stop
                close_in_background(host.link.session);
                return Err(e);
            }
        }
    }
}

/// What [`run`] does after a turn.
enum Flow {
    /// Go on.
    Go,
    /// The world said stop: the final report was published.
    Stop(NodeReport),
    /// The world is gone: end without waiting for it.
    Abandon(DistError),
}

/// The node's zenoh side: the session, its subscriptions and liveliness token, the publishers,
/// and how many peer messages it published to each module (the link sequence).
struct Link {
    session: zenoh::Session,
    rx: mpsc::Receiver<Inbound>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _token: zenoh::liveliness::LivelinessToken,
    cmd_pub: Pub,
    trace_pub: Pub,
    msg_pubs: Vec<Option<Pub>>,
    state_pubs: Vec<Option<Pub>>,
    /// Per module: peer messages published to it.
    sent_to: Vec<u32>,
    fleet: String,
    me: usize,
}

impl Link {
    /// Open the session, subscribe this module's keys and the liveliness of the others, declare
    /// this module's token and its publishers (`cmd`, `trace`, a `msg` publisher per other
    /// module if it runs a protocol, a `state` publisher per neighbour).
    fn open(
        opts: &NodeOptions,
        names: &[String],
        me: usize,
        neighbours: &[usize],
        runs_protocol: bool,
    ) -> Result<Self, DistError> {
        let fleet = opts.fleet.as_str();
        let n = names.len();
        let session = opts.connect.open(Identity {
            fleet,
            name: &names[me],
            modules: names,
        })?;
        let (tx, rx) = mpsc::channel();
        // one subscriber per key addressed to this module (not a wildcard: the node's own `cmd`
        // and `trace` publications would come back to it)
        let mut subscribers = [
            wire::key(fleet, &names[me], Channel::Meas),
            wire::key(fleet, &names[me], Channel::Op),
            wire::peer_key(fleet, &names[me], Channel::Msg, "*"),
            wire::peer_key(fleet, &names[me], Channel::State, "*"),
        ]
        .into_iter()
        .map(|k| subscribe(&session, fleet, &k, n, tx.clone()))
        .collect::<Result<Vec<_>, _>>()?;
        subscribers.push(subscribe_lost(&session, fleet, tx.clone())?);
        drop(tx);
        let token = session
            .liveliness()
            .declare_token(wire::alive_key(fleet, &names[me]))
            .wait()?;
        let cmd_pub = publisher(&session, wire::key(fleet, &names[me], Channel::Cmd))?;
        let trace_pub = publisher(&session, wire::key(fleet, &names[me], Channel::Trace))?;
        let mut msg_pubs: Vec<Option<Pub>> = (0..n).map(|_| None).collect();
        let mut state_pubs: Vec<Option<Pub>> = (0..n).map(|_| None).collect();
        for j in 0..n {
            if j != me && runs_protocol {
                msg_pubs[j] = Some(publisher(
                    &session,
                    wire::peer_key(fleet, &names[j], Channel::Msg, &names[me]),
                )?);
            }
        }
        for &j in neighbours {
            state_pubs[j] = Some(publisher(
                &session,
                wire::peer_key(fleet, &names[j], Channel::State, &names[me]),
            )?);
        }
        Ok(Self {
            session,
            rx,
            _subscribers: subscribers,
            _token: token,
            cmd_pub,
            trace_pub,
            msg_pubs,
            state_pubs,
            sent_to: vec![0; n],
            fleet: opts.fleet.clone(),
            me,
        })
    }

    /// Start-up: every publisher must see its subscriber before the node says ready.
    fn wait_matched(
        &self,
        names: &[String],
        who: &str,
        start: Instant,
        timeout: Duration,
        stop: &StopFlag,
    ) -> Result<(), DistError> {
        loop {
            if stop.is_set() {
                return Err(DistError::Interrupted);
            }
            let mut missing = Vec::new();
            for (p, what) in [
                (&self.cmd_pub, "world (cmd)"),
                (&self.trace_pub, "world (trace)"),
            ] {
                if !p.matching_status().wait()?.matching() {
                    missing.push(what.to_string());
                }
            }
            for (j, name) in names.iter().enumerate() {
                for (ps, what) in [(&self.msg_pubs, "msg"), (&self.state_pubs, "state")] {
                    if let Some(p) = &ps[j]
                        && !p.matching_status().wait()?.matching()
                    {
                        missing.push(format!("{name} ({what})"));
                    }
                }
            }
            if missing.is_empty() {
                return Ok(());
            }
            if start.elapsed() > timeout {
                return Err(DistError::Startup(format!(
                    "{who}: no subscriber for {}",
                    missing.join(", ")
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// `body`, sealed as this node's.
    fn seal(&self, body: Body) -> Result<Vec<u8>, DistError> {
        Ok(wire::seal(&self.fleet, Sender::Node(self.me as u32), body)?)
    }

    /// Publish the network model's deliveries `sends` (emptied), sent at tick `sent_tick` by
    /// the step of tick `k`, each with its delivery tick and link sequence.
    fn publish_sends(
        &mut self,
        sends: &mut Vec<Delivery<Payload>>,
        names: &[String],
        dt: f64,
        k: u64,
        sent_tick: u64,
    ) -> Result<(), DistError> {
        for d in sends.drain(..) {
            let (payload, ch) = match d.payload {
                Payload::Protocol(w) => (
                    PeerPayload::Protocol {
                        msg: w.msg.msg,
                        payload: w.msg.payload,
                        number: w.number,
                    },
                    Channel::Msg,
                ),
                Payload::State(st, c) => (PeerPayload::State(st, c), Channel::State),
            };
            let msg = PeerMsg {
                link_seq: self.sent_to[d.to],
                deliver_tick: wire::delivery_tick(d.t_s, dt, k + 1),
                deliver_at_s: d.t_s,
                sent_tick,
                sent_s: d.sent_s,
                payload,
            };
            let pubs = match ch {
                Channel::Msg => &mut self.msg_pubs,
                _ => &mut self.state_pubs,
            };
            if pubs[d.to].is_none() {
                pubs[d.to] = Some(publisher(
                    &self.session,
                    wire::peer_key(&self.fleet, &names[d.to], ch, &names[self.me]),
                )?);
            }
            if let Some(p) = &pubs[d.to] {
                put(
                    p,
                    wire::seal(&self.fleet, Sender::Node(self.me as u32), Body::Peer(msg))?,
                )?;
                self.sent_to[d.to] += 1;
            }
        }
        Ok(())
    }
}

/// One node process: its stack and network model ([`Setup`]), the state of its loop, and the
/// zenoh [`Link`]. Start-up is [`NodeHost::start`]; per tick, [`NodeHost::step`] (phases 1–5
/// of the module docs); in between, [`NodeHost::receive`] (with the stall check) and the inbound
/// handlers ([`NodeHost::handle`] and the methods it calls, [`NodeHost::idle`]).
struct NodeHost<'a> {
    opts: &'a NodeOptions,
    who: String,
    dt: f64,
    me: usize,
    names: Vec<String>,
    neighbours: Vec<usize>,
    stack: OnboardStack,
    network: Option<(Network<Payload>, u64)>,
    /// Other modules' scheduled power losses not yet reported: (when, module), by time.
    scheduled_losses: Vec<(f64, usize)>,
    /// Per module: has a scheduled power loss.
    scheduled: Vec<bool>,
    events: Vec<ResolvedEvent>,
    next_event: usize,
    link: Link,
    /// Start-up began (before the publishers matched).
    start: Instant,
    /// The first `Ready` was published.
    ready_at: Instant,
    last_ready: Instant,
    /// A measurement was accepted.
    started: bool,
    max_latency_ticks: u64,
    errors: Refusals,
    guards: Vec<LinkGuard>,
    last_op_ns: u64,
    op_queue: VecDeque<String>,
    /// Peer messages waiting for their delivery tick.
    inbox: Vec<Pending>,
    /// Per module: peer messages accepted from it.
    received_from: Vec<u32>,
    latencies: Vec<f64>,
    /// Samples re-queued by a stall; the first `stale_left` of them are stale.
    backlog: VecDeque<Inbound>,
    stale_left: usize,
    last_turn: Instant,
    next_tick: u64,
    pending_meas: Option<MeasMsg>,
    /// When the pending measurement came.
    meas_at: Option<Instant>,
    last_meas_tick: Option<u64>,
    last_meas_at: Instant,
    /// The last command published: (tick, sealed bytes).
    last_cmd: Option<(u64, Vec<u8>)>,
    reported_lost: Vec<bool>,
    lost_queue: Vec<usize>,
    lost_now: Vec<usize>,
    // the stack's inputs and outputs, reused every tick
    incoming: Vec<Incoming>,
    commands: Vec<ResolvedCommand>,
    operator: Vec<String>,
    faults: Vec<(usize, bool)>,
    out: Outputs,
    sends: Vec<Delivery<Payload>>,
    // counters of the final report
    barrier_timeouts: u64,
    stale_dropped: u64,
    trace_messages: u64,
    switches_sent: usize,
    delivered: u64,
    late: u64,
    lost_peers: u64,
}

impl<'a> NodeHost<'a> {
    /// Build this module's part ([`set_up`]), open the zenoh side, wait until every publisher
    /// is matched and say ready.
    fn start(
        loaded: &LoadedScenario,
        opts: &'a NodeOptions,
        stop: &StopFlag,
    ) -> Result<Self, DistError> {
        let Setup {
            me,
            names,
            neighbours,
            initial,
            stack,
            network,
            scheduled_losses,
            scheduled,
            events,
        } = set_up(loaded, &opts.module)?;
        let dt = loaded.scenario.dt_s.get();
        let n = names.len();
        let who = format!("node {}", names[me]);
        let link = Link::open(opts, &names, me, &neighbours, stack.protocol().is_some())?;
        let start = Instant::now();
        link.wait_matched(&names, &who, start, opts.startup_timeout, stop)?;
        put(&link.cmd_pub, link.seal(Body::Ready)?)?;
        let max_latency_ticks = (MAX_LATENCY_S / dt).ceil() as u64;
        let ready_at = Instant::now();
        let mut incoming: Vec<Incoming> = Vec::with_capacity(16);
        for (j, st, c) in initial {
            incoming.push(Incoming {
                from: j,
                sent_s: 0.0,
                payload: Payload::State(st, c),
            });
        }
        Ok(Self {
            opts,
            who,
            dt,
            me,
            names,
            neighbours,
            stack,
            network,
            scheduled_losses,
            scheduled,
            events,
            next_event: 0,
            link,
            start,
            ready_at,
            last_ready: Instant::now(),
            started: false,
            max_latency_ticks,
            errors: Refusals::default(),
            guards: vec![LinkGuard::default(); n],
            last_op_ns: 0,
            op_queue: VecDeque::new(),
            inbox: Vec::with_capacity(64),
            received_from: vec![0; n],
            latencies: Vec::with_capacity(1 << 16),
            backlog: VecDeque::new(),
            stale_left: 0,
            last_turn: Instant::now(),
            next_tick: 0,
            pending_meas: None,
            meas_at: None,
            last_meas_tick: None,
            last_meas_at: Instant::now(),
            last_cmd: None,
            reported_lost: vec![false; n],
            lost_queue: Vec::new(),
            lost_now: Vec::new(),
            incoming,
            commands: Vec::with_capacity(4),
            operator: Vec::with_capacity(4),
            faults: Vec::new(),
            out: Outputs::default(),
            sends: Vec::with_capacity(16),
            barrier_timeouts: 0,
            stale_dropped: 0,
            trace_messages: 0,
            switches_sent: 0,
            delivered: 0,
            late: 0,
            lost_peers: 0,
        })
    }

    /// A measurement is pending and, in lock-step, every message it announces has come (or the
    /// barrier time-out ran out: counted and said).
    fn ready_to_step(&mut self) -> bool {
        let Some(m) = &self.pending_meas else {
            return false;
        };
        let all_in = m
            .expect
            .iter()
            .zip(&self.received_from)
            .all(|(want, have)| have >= want);
        let waited_out = !all_in
            && !self.opts.realtime
            && self
                .meas_at
                .is_some_and(|t| t.elapsed() > self.opts.barrier_timeout);
        if waited_out {
            self.barrier_timeouts += 1;
            eprintln!(
                "{}: tick {}: messages announced to this node did not come within {:?}: stepping without them",
                self.who, m.tick, self.opts.barrier_timeout
            );
        }
        self.opts.realtime || all_in || waited_out
    }

    /// Step the pending measurement's tick: phases 1–5 of the module docs.
    fn step(&mut self) -> Result<(), DistError> {
        let Some(m) = self.pending_meas.take() else {
            return Ok(());
        };
        let k = m.tick;
        let t = k as f64 * self.dt;
        // 1. events and operator commands
        self.take_events(t)?;
        // 2. deliveries
        self.deliver(k);
        // 3. peers reported lost since the last tick
        self.take_losses(t);
        // 4. the stack
        self.step_stack(t, m)?;
        // 5. sends through the network model, state broadcast, trace, command
        let mut entries = std::mem::take(&mut self.out.trace);
        self.send_protocol(k, t, &mut entries)?;
        self.broadcast(k)?;
        self.publish_trace(k, entries)?;
        self.publish_command(k)?;
        self.next_tick = k + 1;
        self.last_turn = Instant::now();
        Ok(())
    }

    /// Phase 1: this module's events due at `t`, then the operator commands that arrived.
    fn take_events(&mut self, t: f64) -> Result<(), DistError> {
        while let Some(ev) = self.events.get(self.next_event)
            && ev.at_s <= t + 1e-9
        {
            match events::onboard_part(ev) {
                OnboardPart::None => {}
                OnboardPart::Command(c) => self.commands.push(c),
                OnboardPart::Operator(o) => self.operator.push(o.to_string()),
                OnboardPart::Thruster(x, failed) => self.faults.push((x, failed)),
                // the computer stops: this process ends (its liveliness token goes,
                // the world and the other nodes see it gone)
                OnboardPart::PowerLoss => return Err(DistError::PowerLoss { t_s: t }),
            }
            self.next_event += 1;
        }
        self.operator.extend(self.op_queue.drain(..));
        Ok(())
    }

    /// Phase 2: the peer messages due at tick `k`, in (delivery time, send tick, broadcasts
    /// before protocol messages, sender, link sequence) order.
    fn deliver(&mut self, k: u64) {
        let mut due: Vec<Pending> = Vec::new();
        let mut keep: Vec<Pending> = Vec::with_capacity(self.inbox.len());
        for p in self.inbox.drain(..) {
            if p.msg.deliver_tick <= k {
                due.push(p);
            } else {
                keep.push(p);
            }
        }
        self.inbox = keep;
        due.sort_by(|x, y| {
            x.msg
                .deliver_at_s
                .total_cmp(&y.msg.deliver_at_s)
                .then(x.msg.sent_tick.cmp(&y.msg.sent_tick))
                .then(x.msg.kind_rank().cmp(&y.msg.kind_rank()))
                .then(x.from.cmp(&y.from))
                .then(x.msg.link_seq.cmp(&y.msg.link_seq))
        });
        for p in &due {
            let payload = match p.msg.payload {
                PeerPayload::Protocol {
                    msg,
                    payload,
                    number,
                } => Payload::Protocol(NumberedMessage {
                    msg: crate::protocol::semantics::WireMessage { msg, payload },
                    number,
                }),
                PeerPayload::State(st, c) => Payload::State(st, c),
            };
            self.incoming.push(Incoming {
                from: p.from,
                sent_s: p.msg.sent_s,
                payload,
            });
            self.delivered += 1;
        }
    }

    /// Phase 3: peers reported lost since the last tick (scheduled power losses at their
    /// notice time, as in the simulator).
    fn take_losses(&mut self, t: f64) {
        while let Some(&(at, j)) = self.scheduled_losses.first()
            && at <= t + 1e-9
        {
            if !self.reported_lost[j] {
                self.reported_lost[j] = true;
                self.lost_queue.push(j);
            }
            self.scheduled_losses.remove(0);
        }
        self.lost_now.clear();
        self.lost_now.append(&mut self.lost_queue);
        self.lost_peers += self.lost_now.len() as u64;
    }

    /// Phase 4: the stack steps on measurement `m` and the tick's inputs (then cleared).
    fn step_stack(&mut self, t: f64, m: MeasMsg) -> Result<(), DistError> {
        let inputs = Inputs {
            measurement: m.measurement,
            feedback: ActuatorFeedback {
                tau: m.tau,
                thrusters: &m.thrusters,
                // the wire carries the states only; the allocator computes sin/cos
                directions: &[],
            },
            messages: &self.incoming,
            commands: &self.commands,
            operator: &self.operator,
            thruster_faults: &self.faults,
            lost: &self.lost_now,
        };
        self.stack
            .step(t, &inputs, &mut self.out)
            .map_err(|source| SimError::Onboard {
                module: self.names[self.me].clone(),
                source,
            })?;
        self.incoming.clear();
        self.commands.clear();
        self.operator.clear();
        self.faults.clear();
        Ok(())
    }

    /// Phase 5a: the stack's protocol messages through the network model, published.
    fn send_protocol(
        &mut self,
        k: u64,
        t: f64,
        entries: &mut Vec<TraceEntry>,
    ) -> Result<(), DistError> {
        let Some((net, _)) = &mut self.network else {
            return Ok(());
        };
        for o in &self.out.messages {
            let outcome = net
                .send(t, o.from, o.to, Payload::Protocol(o.numbered()))
                .map_err(SimError::Network)?;
            if let Some(p) = self.stack.protocol() {
                p.record_send(t, o, outcome, entries);
            }
        }
        net.deliver_until(f64::INFINITY, &mut self.sends);
        self.link
            .publish_sends(&mut self.sends, &self.names, self.dt, k, k)
    }

    /// Phase 5b: the state broadcast stamped k+1 (every `state_period_s` through the network
    /// model; without one, directly to every neighbour).
    fn broadcast(&mut self, k: u64) -> Result<(), DistError> {
        let t1 = (k + 1) as f64 * self.dt;
        match &mut self.network {
            Some((net, every)) => {
                if (k + 1).is_multiple_of(*every) {
                    let (st, c) = self.stack.broadcast(t1);
                    for &j in &self.neighbours {
                        net.send(t1, self.me, j, Payload::State(st, c))
                            .map_err(SimError::Network)?;
                    }
                    net.deliver_until(f64::INFINITY, &mut self.sends);
                    self.link
                        .publish_sends(&mut self.sends, &self.names, self.dt, k, k + 1)?;
                }
            }
            None => {
                let (st, c) = self.stack.broadcast(t1);
                for &j in &self.neighbours {
                    self.sends.push(Delivery {
                        t_s: t1,
                        sent_s: t1,
                        from: self.me,
                        to: j,
                        seq: 0,
                        duplicate: false,
                        payload: Payload::State(st, c),
                    });
                }
                self.link
                    .publish_sends(&mut self.sends, &self.names, self.dt, k, k + 1)?;
            }
        }
        Ok(())
    }

    /// Phase 5c: the tick's trace entries and new manoeuvre switches, if any.
    fn publish_trace(&mut self, k: u64, entries: Vec<TraceEntry>) -> Result<(), DistError> {
        let log = self.stack.supervisor().switch_log();
        let new_switches = log[self.switches_sent.min(log.len())..].to_vec();
        self.switches_sent = log.len();
        if !entries.is_empty() || !new_switches.is_empty() {
            let body = Body::Trace(TraceMsg {
                tick: k,
                entries,
                switches: new_switches,
            });
            put(&self.link.trace_pub, self.link.seal(body)?)?;
            self.trace_messages += 1;
        }
        Ok(())
    }

    /// Phase 5d, last: the command for tick `k` (kept, to say again if the world asks).
    fn publish_command(&mut self, k: u64) -> Result<(), DistError> {
        let st = &self.out.status;
        let cmd = Body::Cmd(CmdMsg {
            tick: k,
            actuator: to_wire(&self.out.actuator),
            reference_eta: st.reference.eta,
            spec: st.spec as u16,
            rotation_rad: st.rotation_rad,
            sent_to: self.link.sent_to.clone(),
        });
        let bytes = self.link.seal(cmd)?;
        put(&self.link.cmd_pub, bytes.clone())?;
        self.last_cmd = Some((k, bytes));
        Ok(())
    }

    /// Wait (0.1 s at most) for one inbound sample; `true`: it is stale (arrived during a
    /// stall).
    fn receive(&mut self) -> (Option<Inbound>, bool) {
        let ev = match self.backlog.pop_front() {
            Some(ev) => Some(ev),
            None => recv(&self.link.rx, Duration::from_millis(100)),
        };
        // a turn of this loop never takes long (the wait above is 0.1 s at most): a long gap
        // means the process was stopped (SIGSTOP, a debugger, a frozen VM), perhaps inside the
        // wait; what arrived meanwhile, `ev` included, is stale. Checked after the wait, so the
        // first event after a stall (often the world's lost link) is never taken as fresh.
        let gap = self.last_turn.elapsed();
        self.last_turn = Instant::now();
        let ev = if gap > STALL {
            self.pending_meas = None;
            // `ev` is older than everything still queued: it stays first
            if let Some(e) = ev {
                self.backlog.push_front(e);
            }
            while let Ok(e) = self.link.rx.try_recv() {
                self.backlog.push_back(e);
            }
            self.stale_left = self.backlog.len();
            eprintln!(
                "{}: resumed after a stall of {:.1} s: dropping the measurements that arrived meanwhile, waiting for a fresh one",
                self.who,
                gap.as_secs_f64()
            );
            self.backlog.pop_front()
        } else {
            ev
        };
        let stale = self.stale_left > 0;
        self.stale_left = self.stale_left.saturating_sub(1);
        (ev, stale)
    }

    /// Nothing came: before the world started, say ready again (or give up after the
    /// start-up time-out); after, check that the world is still there.
    fn idle(&mut self) -> Result<Flow, DistError> {
        if !self.started {
            if self.start.elapsed() > self.opts.startup_timeout {
                return Err(DistError::Startup(format!(
                    "{}: the world never started",
                    self.who
                )));
            }
            if self.last_ready.elapsed() > Duration::from_millis(250) {
                put(&self.link.cmd_pub, self.link.seal(Body::Ready)?)?;
                self.last_ready = Instant::now();
            }
        } else if self.last_meas_at.elapsed() > self.opts.world_timeout {
            return Err(DistError::WorldLost {
                tick: self.next_tick,
                why: format!("no measurement for {:?}", self.opts.world_timeout),
            });
        } else if self
            .link
            .session
            .info()
            .routers_zid()
            .wait()
            .next()
            .is_none()
        {
            // the link to the world (this client's router) is gone: its lease ran out or it
            // closed. The world's liveliness token goes with it (above); this is a second
            // signal that does not depend on the undeclaration reaching us
            return Ok(Flow::Abandon(DistError::WorldLost {
                tick: self.next_tick,
                why: "its link to the world closed".into(),
            }));
        }
        Ok(Flow::Go)
    }

    /// One inbound sample: refused, a lost peer or world, or decoded and dispatched by
    /// (channel, sender, body).
    fn handle(&mut self, ev: Inbound, stale: bool) -> Result<Flow, DistError> {
        let who = self.who.as_str();
        let (module, ch, from_seg, bytes) = match ev {
            Inbound::Sample(m, ch, f, b) => (m, ch, f, b),
            Inbound::Foreign(k) => {
                let why = &"not a key of this fleet";
                self.errors.refuse(who, &k, Reason::ForeignKey, why);
                return Ok(Flow::Go);
            }
            Inbound::Oversize(k, size) => {
                self.errors
                    .refuse(who, &k, Reason::Oversize, &format_args!("{size} bytes"));
                return Ok(Flow::Go);
            }
            Inbound::Lost(m) if m == wire::WORLD => {
                return Ok(Flow::Abandon(DistError::WorldLost {
                    tick: self.next_tick,
                    why: "its liveliness token went".into(),
                }));
            }
            Inbound::Lost(m) => {
                self.peer_lost(&m);
                return Ok(Flow::Go);
            }
        };
        let fleet = self.opts.fleet.as_str();
        let keyname = match &from_seg {
            Some(f) => wire::peer_key(fleet, &module, ch, f),
            None => wire::key(fleet, &module, ch),
        };
        if module != self.names[self.me] {
            let why = &"not this module's key";
            self.errors
                .refuse(who, &keyname, Reason::UnexpectedBody, why);
            return Ok(Flow::Go);
        }
        let env = match wire::decode(fleet, &bytes) {
            Ok(e) => e,
            Err(e) => {
                self.errors.refuse(who, &keyname, Reason::of(&e), &e);
                return Ok(Flow::Go);
            }
        };
        match (ch, env.from, env.body) {
            (Channel::Meas, Sender::World, Body::Meas(m)) => {
                self.measurement(&keyname, m, stale)?
            }
            (Channel::Meas, Sender::World, Body::Stop) => {
                return Ok(Flow::Stop(self.final_report()?));
            }
            (Channel::Meas, _, _) => {
                let why = &"measurements and the stop come from the world only";
                self.errors
                    .refuse(who, &keyname, Reason::SenderMismatch, why);
            }
            (Channel::Msg | Channel::State, from, Body::Peer(msg)) => {
                self.peer(
                    &keyname,
                    ch,
                    from,
                    from_seg.as_deref(),
                    msg,
                    env.sent_wall_ns,
                );
            }
            (Channel::Op, Sender::Operator, Body::Op(o)) => {
                self.operator_command(&keyname, o, env.sent_wall_ns);
            }
            _ => {
                let why = &"unexpected body on this key";
                self.errors
                    .refuse(who, &keyname, Reason::UnexpectedBody, why);
            }
        }
        Ok(Flow::Go)
    }

    /// A peer's liveliness token went: its link guard restarts; reported lost at the next tick
    /// (unless its power loss is scheduled: reported at its notice time).
    fn peer_lost(&mut self, m: &str) {
        if let Some(j) = self.names.iter().position(|x| x == m)
            && j != self.me
        {
            // a restarted process numbers its links and messages from the start
            self.guards[j].reset();
            // a scheduled power loss is reported at its notice time (above)
            if !self.reported_lost[j] && !self.scheduled[j] {
                eprintln!("{}: {m} lost (liveliness token gone)", self.who);
                self.reported_lost[j] = true;
                self.lost_queue.push(j);
            }
        }
    }

    /// The world's measurement: checked (length, how far ahead), then pending if it is for a
    /// tick not yet stepped; an old one asks for the command again.
    fn measurement(&mut self, keyname: &str, m: MeasMsg, stale: bool) -> Result<(), DistError> {
        let who = self.who.as_str();
        if stale {
            self.stale_dropped += 1;
            return Ok(());
        }
        if m.expect.len() != self.names.len() {
            let why = &"expect has the wrong length";
            self.errors.refuse(who, keyname, Reason::WrongLength, why);
            return Ok(());
        }
        // how far the world's clock can be ahead of ours: lock-step, the next tick;
        // realtime, what the wall clock allows since the last measurement, plus a few
        let most = if self.opts.realtime {
            let (base, since) = match (self.last_meas_tick, self.meas_at) {
                (Some(k), Some(at)) => (k, at.elapsed()),
                _ => (0, self.ready_at.elapsed()),
            };
            base + (since.as_secs_f64() / self.dt).ceil() as u64 + MAX_TICKS_AHEAD
        } else {
            self.next_tick
        };
        if m.tick > most {
            self.errors.refuse(
                who,
                keyname,
                Reason::FutureTick,
                &format_args!("measurement tick {} (at most {most})", m.tick),
            );
            return Ok(());
        }
        self.started = true;
        self.last_meas_at = Instant::now();
        if m.tick >= self.next_tick {
            self.next_tick = m.tick;
            self.last_meas_tick = Some(m.tick);
            self.meas_at = Some(Instant::now());
            self.pending_meas = Some(m);
        } else if let Some((k, b)) = &self.last_cmd
            && *k == m.tick
        {
            // the world asks again: our command was published, say it again
            put(&self.link.cmd_pub, b.clone())?;
        }
        Ok(())
    }

    /// The world's stop: the final report, published on the trace key.
    fn final_report(&mut self) -> Result<NodeReport, DistError> {
        let stats = self
            .network
            .as_ref()
            .map(|(net, _)| net.stats())
            .unwrap_or_default();
        let report = FinalMsg {
            trace_messages: self.trace_messages,
            final_manoeuvre: self.stack.supervisor().active().to_string(),
            protocol_state: self.stack.protocol_state().map(str::to_string),
            refusals: self.stack.supervisor().refusals().to_vec(),
            sent: stats.sent,
            dropped: stats.dropped,
            duplicated: stats.duplicated,
            delivered: self.delivered,
            wire_errors: self.errors.total(),
            refused: self.errors.counts().clone(),
            late_messages: self.late,
            peer_latency: Latency::of(&mut self.latencies),
            lost_peers: self.lost_peers,
            barrier_timeouts: self.barrier_timeouts,
            stale_measurements: self.stale_dropped,
        };
        put(
            &self.link.trace_pub,
            self.link.seal(Body::Final(Box::new(report.clone())))?,
        )?;
        Ok(NodeReport {
            ticks: self.next_tick,
            report,
        })
    }

    /// A peer's protocol message or state broadcast: checked (kind against the key, sender,
    /// delivery tick, inbox room, link sequence and number), then queued for its delivery tick.
    fn peer(
        &mut self,
        keyname: &str,
        ch: Channel,
        from: Sender,
        from_seg: Option<&str>,
        msg: PeerMsg,
        sent_wall_ns: u64,
    ) {
        let who = self.who.as_str();
        let kind_ok = matches!(
            (ch, msg.payload),
            (Channel::Msg, PeerPayload::Protocol { .. }) | (Channel::State, PeerPayload::State(..))
        );
        if !kind_ok {
            let why = &"payload kind does not match the key";
            self.errors
                .refuse(who, keyname, Reason::UnexpectedBody, why);
            return;
        }
        // the key names the sender; the body must agree
        let j = from_seg.and_then(|f| self.names.iter().position(|x| x == f));
        let Some(j) = j.filter(|&j| j != self.me && from == Sender::Node(j as u32)) else {
            let why = &"sender does not match the key";
            self.errors
                .refuse(who, keyname, Reason::SenderMismatch, why);
            return;
        };
        let number = match msg.payload {
            PeerPayload::Protocol { number, .. } => Some(number),
            PeerPayload::State(..) => None,
        };
        let finite = msg.deliver_at_s.is_finite() && msg.sent_s.is_finite();
        if !finite || msg.deliver_tick > self.next_tick + self.max_latency_ticks {
            self.errors.refuse(
                who,
                keyname,
                Reason::FutureTick,
                &format_args!("delivery tick {}", msg.deliver_tick),
            );
            return;
        }
        if self.inbox.len() >= MAX_INBOX {
            self.errors
                .refuse(who, keyname, Reason::Oversize, &"inbox full");
            return;
        }
        if let Err(r) = self.guards[j].accept(msg.link_seq, number) {
            self.errors.refuse(
                who,
                keyname,
                r,
                &format_args!("link sequence {}, number {number:?}", msg.link_seq),
            );
            return;
        }
        let lat = wire::wall_ns().saturating_sub(sent_wall_ns) as f64 / 1e3;
        if self.latencies.len() < MAX_LATENCY_SAMPLES {
            self.latencies.push(lat);
        }
        self.received_from[j] += 1;
        if self.started && msg.deliver_tick < self.next_tick {
            self.late += 1;
        }
        self.inbox.push(Pending { from: j, msg });
    }

    /// An operator command: checked (length, stamped later than the last), then queued for
    /// the next tick.
    fn operator_command(&mut self, keyname: &str, o: String, sent_wall_ns: u64) {
        let who = self.who.as_str();
        if o.is_empty() || o.len() > wire::MAX_OP_LEN {
            self.errors.refuse(
                who,
                keyname,
                Reason::WrongLength,
                &format_args!("operator command of {} bytes", o.len()),
            );
            return;
        }
        if sent_wall_ns <= self.last_op_ns {
            let why = &"operator command stamped no later than the last";
            self.errors.refuse(who, keyname, Reason::Replay, why);
            return;
        }
        self.last_op_ns = sent_wall_ns;
        eprintln!("{who}: operator command '{}'", o.escape_debug());
        self.op_queue.push_back(o);
    }
}

/// A turn of the node's loop longer than this means the process was stopped.
const STALL: Duration = Duration::from_secs(1);

/// Close the session of a node that lost the world without waiting for it: over QUIC, zenoh's
/// close waits (up to 10 s) for the dead world to acknowledge (measured: a node stuck 7 s in
/// `close` after a killed world, until `fleet` killed it). The node's process ends next.
fn close_in_background(session: zenoh::Session) {
    std::thread::spawn(move || {
        let _ = session.close().wait();
    });
}
/// Realtime: how many ticks beyond what the wall clock allows a measurement may be.
const MAX_TICKS_AHEAD: u64 = 5;
/// Peer messages waiting for their delivery tick, at most.
const MAX_INBOX: usize = 4096;
/// Latency samples kept (about three hours of 100 Hz state broadcasts from one neighbour).
const MAX_LATENCY_SAMPLES: usize = 1 << 20;
/// Longest network-model latency a peer message may carry (s).
const MAX_LATENCY_S: f64 = 60.0;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onboard::stacks_built;
    use crate::sim::assemble::{assemble, build_world};

    fn load(file: &str) -> LoadedScenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/scenarios")
            .join(file);
        LoadedScenario::load(&path).unwrap()
    }

    /// Issue 26: a node builds its own stack and no other; the world side builds none. The
    /// counter is per thread, so tests running in parallel do not disturb it; the simulator's
    /// `assemble` building every stack shows that it counts.
    #[test]
    fn a_node_builds_one_stack_and_the_world_none() {
        // with a protocol (Fig 9) and without (Fig 5: the initial exchange is direct)
        for file in ["fig9_docking.ron", "fig5_coordinated_dp.ron"] {
            let loaded = load(file);
            let r = resolve(&loaded).unwrap();
            let n = r.len();
            assert!(n >= 3, "{file}: {n} modules");
            let before = stacks_built();
            let hulls = build_world(&r).unwrap();
            assert_eq!(hulls.len(), n);
            assert_eq!(stacks_built() - before, 0, "{file}: the world built stacks");
            for (i, name) in r.formation.names.iter().enumerate() {
                let before = stacks_built();
                let setup = set_up(&loaded, name).unwrap();
                assert_eq!(stacks_built() - before, 1, "{file}: node {name}");
                assert_eq!(setup.me, i);
                assert_eq!(setup.stack.module(), i);
            }
            let before = stacks_built();
            let a = assemble(&loaded).unwrap();
            assert_eq!(a.stacks.len(), n);
            assert_eq!(stacks_built() - before, n as u64, "{file}: assemble");
        }
    }

    /// The node's initial exchange (no protocol) takes the neighbours' states from their
    /// configuration, not their stacks: it must be what their stacks would broadcast.
    #[test]
    fn the_initial_exchange_is_what_the_neighbours_stacks_broadcast() {
        let loaded = load("fig5_coordinated_dp.ron");
        let r = resolve(&loaded).unwrap();
        assert!(r.protocol.is_none());
        for (j, m) in r.modules.iter().enumerate() {
            let stack = build_stack(&r, j).unwrap();
            assert_eq!(stack.broadcast(0.0), m.initial_broadcast(), "module {j}");
        }
        let setup = set_up(&loaded, &r.formation.names[0]).unwrap();
        assert_eq!(setup.initial.len(), r.formation.neighbours[0].len());
        assert!(!setup.initial.is_empty());
    }
}
