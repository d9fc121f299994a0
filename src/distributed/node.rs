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
pub fn run(
    loaded: LoadedScenario,
    opts: &NodeOptions,
    stop: &StopFlag,
) -> Result<NodeReport, DistError> {
    let Setup {
        me,
        names,
        neighbours,
        initial,
        mut stack,
        mut network,
        mut scheduled_losses,
        scheduled,
        events,
    } = set_up(&loaded, &opts.module)?;
    let dt = loaded.scenario.dt_s.get();
    let n = names.len();
    let fleet = opts.fleet.as_str();
    let who = format!("node {}", names[me]);

    // zenoh: one subscriber on this module's keys, a liveliness token, the publishers
    let session = opts.connect.open(Identity {
        fleet,
        name: &names[me],
        modules: &names,
    })?;
    let (tx, rx) = mpsc::channel();
    // one subscriber per key addressed to this module (not a wildcard: the node's own `cmd`
    // and `trace` publications would come back to it)
    let _subs = [
        wire::key(fleet, &names[me], Channel::Meas),
        wire::key(fleet, &names[me], Channel::Op),
        wire::peer_key(fleet, &names[me], Channel::Msg, "*"),
        wire::peer_key(fleet, &names[me], Channel::State, "*"),
    ]
    .into_iter()
    .map(|k| subscribe(&session, fleet, &k, n, tx.clone()))
    .collect::<Result<Vec<_>, _>>()?;
    let _lost_sub = subscribe_lost(&session, fleet, tx.clone())?;
    drop(tx);
    let _token = session
        .liveliness()
        .declare_token(wire::alive_key(fleet, &names[me]))
        .wait()?;
    let cmd_pub = publisher(&session, wire::key(fleet, &names[me], Channel::Cmd))?;
    let trace_pub = publisher(&session, wire::key(fleet, &names[me], Channel::Trace))?;
    let runs_protocol = stack.protocol().is_some();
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
    for &j in &neighbours {
        state_pubs[j] = Some(publisher(
            &session,
            wire::peer_key(fleet, &names[j], Channel::State, &names[me]),
        )?);
    }
    // start-up: every publisher must see its subscriber before we say ready
    let start = Instant::now();
    loop {
        if stop.is_set() {
            return Err(DistError::Interrupted);
        }
        let mut missing = Vec::new();
        for (p, what) in [(&cmd_pub, "world (cmd)"), (&trace_pub, "world (trace)")] {
            if !p.matching_status().wait()?.matching() {
                missing.push(what.to_string());
            }
        }
        for j in 0..n {
            for (ps, what) in [(&msg_pubs, "msg"), (&state_pubs, "state")] {
                if let Some(p) = &ps[j]
                    && !p.matching_status().wait()?.matching()
                {
                    missing.push(format!("{} ({what})", names[j]));
                }
            }
        }
        if missing.is_empty() {
            break;
        }
        if start.elapsed() > opts.startup_timeout {
            return Err(DistError::Startup(format!(
                "{who}: no subscriber for {}",
                missing.join(", ")
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let ready = || wire::seal(fleet, Sender::Node(me as u32), Body::Ready);
    put(&cmd_pub, ready()?)?;
    let max_latency_ticks = (MAX_LATENCY_S / dt).ceil() as u64;
    let ready_at = Instant::now();
    let mut last_ready = Instant::now();

    // the loop's state
    let mut errors = Refusals::default();
    let mut guards = vec![LinkGuard::default(); n];
    let mut last_op_ns = 0u64;
    let mut meas_at: Option<Instant> = None;
    let mut last_meas_tick: Option<u64> = None;
    let mut barrier_timeouts = 0u64;
    let mut stale_dropped = 0u64;
    let mut last_turn = Instant::now();
    let mut backlog: VecDeque<Inbound> = VecDeque::new();
    let mut stale_left = 0usize;
    let mut next_tick: u64 = 0;
    let mut started = false;
    let mut pending_meas: Option<MeasMsg> = None;
    let mut inbox: Vec<Pending> = Vec::with_capacity(64);
    let mut received_from = vec![0u32; n];
    let mut sent_to = vec![0u32; n];
    let mut op_queue: VecDeque<String> = VecDeque::new();
    let mut next_event = 0usize;
    let mut last_cmd: Option<(u64, Vec<u8>)> = None;
    let mut last_meas_at = Instant::now();
    let mut trace_messages = 0u64;
    let mut switches_sent = 0usize;
    let mut delivered = 0u64;
    let mut late = 0u64;
    let mut lost_peers = 0u64;
    let mut lost_queue: Vec<usize> = Vec::new();
    let mut lost_now: Vec<usize> = Vec::new();
    let mut reported_lost = vec![false; n];
    let mut latencies: Vec<f64> = Vec::with_capacity(1 << 16);
    let mut incoming: Vec<Incoming> = Vec::with_capacity(16);
    let mut commands: Vec<ResolvedCommand> = Vec::with_capacity(4);
    let mut operator: Vec<String> = Vec::with_capacity(4);
    let mut faults: Vec<(usize, bool)> = Vec::new();
    let mut out = Outputs::default();
    let mut sends: Vec<Delivery<Payload>> = Vec::with_capacity(16);
    for (j, st, c) in initial {
        incoming.push(Incoming {
            from: j,
            sent_s: 0.0,
            payload: Payload::State(st, c),
        });
    }

    loop {
        if stop.is_set() {
            return Err(DistError::Interrupted);
        }
        // step if we can
        if let Some(m) = &pending_meas {
            let all_in = m
                .expect
                .iter()
                .zip(&received_from)
                .all(|(want, have)| have >= want);
            let waited_out = !all_in
                && !opts.realtime
                && meas_at.is_some_and(|t| t.elapsed() > opts.barrier_timeout);
            if waited_out {
                barrier_timeouts += 1;
                eprintln!(
                    "{who}: tick {}: messages announced to this node did not come within {:?}: stepping without them",
                    m.tick, opts.barrier_timeout
                );
            }
            let ready_to_step = opts.realtime || all_in || waited_out;
            if ready_to_step {
                let Some(m) = pending_meas.take() else {
                    continue;
                };
                let k = m.tick;
                let t = k as f64 * dt;
                // 1. events and operator commands
                while let Some(ev) = events.get(next_event)
                    && ev.at_s <= t + 1e-9
                {
                    match events::onboard_part(ev) {
                        OnboardPart::None => {}
                        OnboardPart::Command(c) => commands.push(c),
                        OnboardPart::Operator(o) => operator.push(o.to_string()),
                        OnboardPart::Thruster(x, failed) => faults.push((x, failed)),
                        // the computer stops: this process ends (its liveliness token goes,
                        // the world and the other nodes see it gone)
                        OnboardPart::PowerLoss => return Err(DistError::PowerLoss { t_s: t }),
                    }
                    next_event += 1;
                }
                operator.extend(op_queue.drain(..));
                // 2. deliveries
                let mut due: Vec<Pending> = Vec::new();
                let mut keep: Vec<Pending> = Vec::with_capacity(inbox.len());
                for p in inbox.drain(..) {
                    if p.msg.deliver_tick <= k {
                        due.push(p);
                    } else {
                        keep.push(p);
                    }
                }
                inbox = keep;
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
                    incoming.push(Incoming {
                        from: p.from,
                        sent_s: p.msg.sent_s,
                        payload,
                    });
                    delivered += 1;
                }
                // 3. peers reported lost since the last tick (scheduled power losses at their
                // notice time, as in the simulator)
                while let Some(&(at, j)) = scheduled_losses.first()
                    && at <= t + 1e-9
                {
                    if !reported_lost[j] {
                        reported_lost[j] = true;
                        lost_queue.push(j);
                    }
                    scheduled_losses.remove(0);
                }
                lost_now.clear();
                lost_now.append(&mut lost_queue);
                lost_peers += lost_now.len() as u64;
                // 4. the stack
                let inputs = Inputs {
                    measurement: m.measurement,
                    feedback: ActuatorFeedback {
                        tau: m.tau,
                        thrusters: &m.thrusters,
                        // the wire carries the states only; the allocator computes sin/cos
                        directions: &[],
                    },
                    messages: &incoming,
                    commands: &commands,
                    operator: &operator,
                    thruster_faults: &faults,
                    lost: &lost_now,
                };
                stack
                    .step(t, &inputs, &mut out)
                    .map_err(|source| SimError::Onboard {
                        module: names[me].clone(),
                        source,
                    })?;
                incoming.clear();
                commands.clear();
                operator.clear();
                faults.clear();
                // 5. sends through the network model, state broadcast, trace, command
                let mut entries = std::mem::take(&mut out.trace);
                let mut publish_sends = |sends: &mut Vec<Delivery<Payload>>,
                                         sent_tick: u64|
                 -> Result<(), DistError> {
                    for d in sends.drain(..) {
                        let (payload, pubs) = match d.payload {
                            Payload::Protocol(w) => (
                                PeerPayload::Protocol {
                                    msg: w.msg.msg,
                                    payload: w.msg.payload,
                                    number: w.number,
                                },
                                &mut msg_pubs,
                            ),
                            Payload::State(st, c) => (PeerPayload::State(st, c), &mut state_pubs),
                        };
                        let msg = PeerMsg {
                            link_seq: sent_to[d.to],
                            deliver_tick: wire::delivery_tick(d.t_s, dt, k + 1),
                            deliver_at_s: d.t_s,
                            sent_tick,
                            sent_s: d.sent_s,
                            payload,
                        };
                        if pubs[d.to].is_none() {
                            let ch = match payload {
                                PeerPayload::Protocol { .. } => Channel::Msg,
                                PeerPayload::State(..) => Channel::State,
                            };
                            pubs[d.to] = Some(publisher(
                                &session,
                                wire::peer_key(fleet, &names[d.to], ch, &names[me]),
                            )?);
                        }
                        if let Some(p) = &pubs[d.to] {
                            put(
                                p,
                                wire::seal(fleet, Sender::Node(me as u32), Body::Peer(msg))?,
                            )?;
                            sent_to[d.to] += 1;
                        }
                    }
                    Ok(())
                };
                if let Some((net, _)) = &mut network {
                    for o in &out.messages {
                        let outcome = net
                            .send(t, o.from, o.to, Payload::Protocol(o.numbered()))
                            .map_err(SimError::Network)?;
                        if let Some(p) = stack.protocol() {
                            p.record_send(t, o, outcome, &mut entries);
                        }
                    }
                    net.deliver_until(f64::INFINITY, &mut sends);
                    publish_sends(&mut sends, k)?;
                }
                let t1 = (k + 1) as f64 * dt;
                match &mut network {
                    Some((net, every)) => {
                        if (k + 1).is_multiple_of(*every) {
                            let (st, c) = stack.broadcast(t1);
                            for &j in &neighbours {
                                net.send(t1, me, j, Payload::State(st, c))
                                    .map_err(SimError::Network)?;
                            }
                            net.deliver_until(f64::INFINITY, &mut sends);
                            publish_sends(&mut sends, k + 1)?;
                        }
                    }
                    None => {
                        let (st, c) = stack.broadcast(t1);
                        for &j in &neighbours {
                            sends.push(Delivery {
                                t_s: t1,
                                sent_s: t1,
                                from: me,
                                to: j,
                                seq: 0,
                                duplicate: false,
                                payload: Payload::State(st, c),
                            });
                        }
                        publish_sends(&mut sends, k + 1)?;
                    }
                }
                let log = stack.supervisor().switch_log();
                let new_switches = log[switches_sent.min(log.len())..].to_vec();
                switches_sent = log.len();
                if !entries.is_empty() || !new_switches.is_empty() {
                    let body = Body::Trace(TraceMsg {
                        tick: k,
                        entries,
                        switches: new_switches,
                    });
                    put(
                        &trace_pub,
                        wire::seal(fleet, Sender::Node(me as u32), body)?,
                    )?;
                    trace_messages += 1;
                }
                let st = &out.status;
                let cmd = Body::Cmd(CmdMsg {
                    tick: k,
                    actuator: to_wire(&out.actuator),
                    reference_eta: st.reference.eta,
                    spec: st.spec as u16,
                    rotation_rad: st.rotation_rad,
                    sent_to: sent_to.clone(),
                });
                let bytes = wire::seal(fleet, Sender::Node(me as u32), cmd)?;
                put(&cmd_pub, bytes.clone())?;
                last_cmd = Some((k, bytes));
                next_tick = k + 1;
                last_turn = Instant::now();
                continue;
            }
        }
        // wait for something
        let ev = match backlog.pop_front() {
            Some(ev) => Some(ev),
            None => recv(&rx, Duration::from_millis(100)),
        };
        // a turn of this loop never takes long (the wait above is 0.1 s at most): a long gap
        // means the process was stopped (SIGSTOP, a debugger, a frozen VM), perhaps inside the
        // wait; what arrived meanwhile, `ev` included, is stale. Checked after the wait, so the
        // first event after a stall (often the world's lost link) is never taken as fresh.
        let gap = last_turn.elapsed();
        last_turn = Instant::now();
        let ev = if gap > STALL {
            pending_meas = None;
            // `ev` is older than everything still queued: it stays first
            if let Some(e) = ev {
                backlog.push_front(e);
            }
            while let Ok(e) = rx.try_recv() {
                backlog.push_back(e);
            }
            stale_left = backlog.len();
            eprintln!(
                "{who}: resumed after a stall of {:.1} s: dropping the measurements that arrived meanwhile, waiting for a fresh one",
                gap.as_secs_f64()
            );
            backlog.pop_front()
        } else {
            ev
        };
        let stale = stale_left > 0;
        stale_left = stale_left.saturating_sub(1);
        let Some(ev) = ev else {
            if !started {
                if start.elapsed() > opts.startup_timeout {
                    return Err(DistError::Startup(format!(
                        "{who}: the world never started"
                    )));
                }
                if last_ready.elapsed() > Duration::from_millis(250) {
                    put(&cmd_pub, ready()?)?;
                    last_ready = Instant::now();
                }
            } else if last_meas_at.elapsed() > opts.world_timeout {
                return Err(DistError::WorldLost {
                    tick: next_tick,
                    why: format!("no measurement for {:?}", opts.world_timeout),
                });
            } else if session.info().routers_zid().wait().next().is_none() {
                // the link to the world (this client's router) is gone: its lease ran out or it
                // closed. The world's liveliness token goes with it (above); this is a second
                // signal that does not depend on the undeclaration reaching us
                close_in_background(session);
                return Err(DistError::WorldLost {
                    tick: next_tick,
                    why: "its link to the world closed".into(),
                });
            }
            continue;
        };
        let (module, ch, from_seg, bytes) = match ev {
            Inbound::Sample(m, ch, f, b) => (m, ch, f, b),
            Inbound::Foreign(k) => {
                errors.refuse(&who, &k, Reason::ForeignKey, &"not a key of this fleet");
                continue;
            }
            Inbound::Oversize(k, size) => {
                errors.refuse(&who, &k, Reason::Oversize, &format_args!("{size} bytes"));
                continue;
            }
            Inbound::Lost(m) if m == wire::WORLD => {
                // nothing will apply a command any more: publish nothing, stop
                close_in_background(session);
                return Err(DistError::WorldLost {
                    tick: next_tick,
                    why: "its liveliness token went".into(),
                });
            }
            Inbound::Lost(m) => {
                if let Some(j) = names.iter().position(|x| *x == m)
                    && j != me
                {
                    // a restarted process numbers its links and messages from the start
                    guards[j].reset();
                    // a scheduled power loss is reported at its notice time (above)
                    if !reported_lost[j] && !scheduled[j] {
                        eprintln!("{who}: {m} lost (liveliness token gone)");
                        reported_lost[j] = true;
                        lost_queue.push(j);
                    }
                }
                continue;
            }
        };
        let keyname = match &from_seg {
            Some(f) => wire::peer_key(fleet, &module, ch, f),
            None => wire::key(fleet, &module, ch),
        };
        if module != names[me] {
            errors.refuse(
                &who,
                &keyname,
                Reason::UnexpectedBody,
                &"not this module's key",
            );
            continue;
        }
        let env = match wire::decode(fleet, &bytes) {
            Ok(e) => e,
            Err(e) => {
                errors.refuse(&who, &keyname, Reason::of(&e), &e);
                continue;
            }
        };
        match (ch, env.from, env.body) {
            (Channel::Meas, Sender::World, Body::Meas(m)) => {
                if stale {
                    stale_dropped += 1;
                    continue;
                }
                if m.expect.len() != n {
                    errors.refuse(
                        &who,
                        &keyname,
                        Reason::WrongLength,
                        &"expect has the wrong length",
                    );
                    continue;
                }
                // how far the world's clock can be ahead of ours: lock-step, the next tick;
                // realtime, what the wall clock allows since the last measurement, plus a few
                let most = if opts.realtime {
                    let (base, since) = match (last_meas_tick, meas_at) {
                        (Some(k), Some(at)) => (k, at.elapsed()),
                        _ => (0, ready_at.elapsed()),
                    };
                    base + (since.as_secs_f64() / dt).ceil() as u64 + MAX_TICKS_AHEAD
                } else {
                    next_tick
                };
                if m.tick > most {
                    errors.refuse(
                        &who,
                        &keyname,
                        Reason::FutureTick,
                        &format_args!("measurement tick {} (at most {most})", m.tick),
                    );
                    continue;
                }
                started = true;
                last_meas_at = Instant::now();
                if m.tick >= next_tick {
                    next_tick = m.tick;
                    last_meas_tick = Some(m.tick);
                    meas_at = Some(Instant::now());
                    pending_meas = Some(m);
                } else if let Some((k, b)) = &last_cmd
                    && *k == m.tick
                {
                    // the world asks again: our command was published, say it again
                    put(&cmd_pub, b.clone())?;
                }
            }
            (Channel::Meas, Sender::World, Body::Stop) => {
                let stats = network
                    .as_ref()
                    .map(|(net, _)| net.stats())
                    .unwrap_or_default();
                let report = FinalMsg {
                    trace_messages,
                    final_manoeuvre: stack.supervisor().active().to_string(),
                    protocol_state: stack.protocol_state().map(str::to_string),
                    refusals: stack.supervisor().refusals().to_vec(),
                    sent: stats.sent,
                    dropped: stats.dropped,
                    duplicated: stats.duplicated,
                    delivered,
                    wire_errors: errors.total(),
                    refused: errors.counts().clone(),
                    late_messages: late,
                    peer_latency: Latency::of(&mut latencies),
                    lost_peers,
                    barrier_timeouts,
                    stale_measurements: stale_dropped,
                };
                put(
                    &trace_pub,
                    wire::seal(
                        fleet,
                        Sender::Node(me as u32),
                        Body::Final(Box::new(report.clone())),
                    )?,
                )?;
                // let the last publication leave before the session closes
                std::thread::sleep(Duration::from_millis(100));
                let _ = session.close().wait();
                return Ok(NodeReport {
                    ticks: next_tick,
                    report,
                });
            }
            (Channel::Meas, _, _) => {
                errors.refuse(
                    &who,
                    &keyname,
                    Reason::SenderMismatch,
                    &"measurements and the stop come from the world only",
                );
            }
            (Channel::Msg | Channel::State, from, Body::Peer(msg)) => {
                let kind_ok = matches!(
                    (ch, msg.payload),
                    (Channel::Msg, PeerPayload::Protocol { .. })
                        | (Channel::State, PeerPayload::State(..))
                );
                if !kind_ok {
                    errors.refuse(
                        &who,
                        &keyname,
                        Reason::UnexpectedBody,
                        &"payload kind does not match the key",
                    );
                    continue;
                }
                // the key names the sender; the body must agree
                let j = from_seg
                    .as_deref()
                    .and_then(|f| names.iter().position(|x| x == f));
                let Some(j) = j.filter(|&j| j != me && from == Sender::Node(j as u32)) else {
                    errors.refuse(
                        &who,
                        &keyname,
                        Reason::SenderMismatch,
                        &"sender does not match the key",
                    );
                    continue;
                };
                let number = match msg.payload {
                    PeerPayload::Protocol { number, .. } => Some(number),
                    PeerPayload::State(..) => None,
                };
                let finite = msg.deliver_at_s.is_finite() && msg.sent_s.is_finite();
                if !finite || msg.deliver_tick > next_tick + max_latency_ticks {
                    errors.refuse(
                        &who,
                        &keyname,
                        Reason::FutureTick,
                        &format_args!("delivery tick {}", msg.deliver_tick),
                    );
                    continue;
                }
                if inbox.len() >= MAX_INBOX {
                    errors.refuse(&who, &keyname, Reason::Oversize, &"inbox full");
                    continue;
                }
                if let Err(r) = guards[j].accept(msg.link_seq, number) {
                    errors.refuse(
                        &who,
                        &keyname,
                        r,
                        &format_args!("link sequence {}, number {number:?}", msg.link_seq),
                    );
                    continue;
                }
                let lat = wire::wall_ns().saturating_sub(env.sent_wall_ns) as f64 / 1e3;
                if latencies.len() < MAX_LATENCY_SAMPLES {
                    latencies.push(lat);
                }
                received_from[j] += 1;
                if started && msg.deliver_tick < next_tick {
                    late += 1;
                }
                inbox.push(Pending { from: j, msg });
            }
            (Channel::Op, Sender::Operator, Body::Op(o)) => {
                if o.is_empty() || o.len() > wire::MAX_OP_LEN {
                    errors.refuse(
                        &who,
                        &keyname,
                        Reason::WrongLength,
                        &format_args!("operator command of {} bytes", o.len()),
                    );
                    continue;
                }
                if env.sent_wall_ns <= last_op_ns {
                    errors.refuse(
                        &who,
                        &keyname,
                        Reason::Replay,
                        &"operator command stamped no later than the last",
                    );
                    continue;
                }
                last_op_ns = env.sent_wall_ns;
                eprintln!("{who}: operator command '{}'", o.escape_debug());
                op_queue.push_back(o);
            }
            _ => errors.refuse(
                &who,
                &keyname,
                Reason::UnexpectedBody,
                &"unexpected body on this key",
            ),
        }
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
