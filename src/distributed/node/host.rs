//! The node's loop state ([`NodeHost`]): start-up, the wait for one inbound sample (with the
//! stall check) and what the node does when nothing came.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::bytes::ZBytes;

use super::link::{Link, put};
use super::setup::{Setup, set_up};
use super::{Flow, MAX_LATENCY_S, NodeOptions, STALL};
use crate::distributed::guard::LinkGuard;
use crate::distributed::refusal::Refusals;
use crate::distributed::wire::{Body, MeasMsg, PeerMsg};
use crate::distributed::{DistError, Inbound, StopFlag, recv};
use crate::network::{Delivery, Network};
use crate::onboard::{Incoming, OnboardStack, Outputs, Payload};
use crate::protocol::instance::OperatorCommand;
use crate::sim::LoadedScenario;
use crate::sim::assemble::ResolvedEvent;
use crate::types::{ModuleId, ResolvedCommand};

pub(super) struct Pending {
    pub(super) from: usize,
    pub(super) msg: PeerMsg,
}

/// One node process: its stack and network model ([`Setup`]), the state of its loop, and the
/// zenoh [`Link`]. Start-up is [`NodeHost::start`]; per tick, [`NodeHost::step`] (phases 1–5
/// of the module docs); in between, [`NodeHost::receive`] (with the stall check) and the inbound
/// handlers ([`NodeHost::handle`] and the methods it calls, [`NodeHost::idle`]).
pub(super) struct NodeHost<'a> {
    pub(super) opts: &'a NodeOptions,
    pub(super) who: String,
    pub(super) dt: f64,
    pub(super) me: usize,
    pub(super) names: Vec<String>,
    pub(super) neighbours: Vec<usize>,
    pub(super) stack: OnboardStack,
    pub(super) network: Option<(Network<Payload>, u64)>,
    /// Other modules' scheduled power losses not yet reported: (when, module), by time.
    pub(super) scheduled_losses: Vec<(f64, usize)>,
    /// Per module: has a scheduled power loss.
    pub(super) scheduled: Vec<bool>,
    pub(super) events: Vec<ResolvedEvent>,
    pub(super) next_event: usize,
    pub(super) link: Link,
    /// Start-up began (before the publishers matched).
    pub(super) start: Instant,
    /// The first `Ready` was published.
    pub(super) ready_at: Instant,
    pub(super) last_ready: Instant,
    /// A measurement was accepted.
    pub(super) started: bool,
    pub(super) max_latency_ticks: u64,
    pub(super) errors: Refusals,
    pub(super) guards: Vec<LinkGuard>,
    pub(super) last_op_ns: u64,
    pub(super) op_queue: VecDeque<OperatorCommand>,
    /// Peer messages waiting for their delivery tick.
    pub(super) inbox: Vec<Pending>,
    /// Phase 2's buffers, reused every tick: the messages due, and those kept (swapped with
    /// `inbox`).
    pub(super) due: Vec<Pending>,
    pub(super) keep: Vec<Pending>,
    /// Per module: peer messages accepted from it.
    pub(super) received_from: Vec<u32>,
    pub(super) latencies: Vec<f64>,
    /// Samples re-queued by a stall; the first `stale_left` of them are stale.
    pub(super) backlog: VecDeque<Inbound>,
    pub(super) stale_left: usize,
    pub(super) last_turn: Instant,
    pub(super) next_tick: u64,
    pub(super) pending_meas: Option<MeasMsg>,
    /// When the pending measurement came.
    pub(super) meas_at: Option<Instant>,
    pub(super) last_meas_tick: Option<u64>,
    pub(super) last_meas_at: Instant,
    /// The last command published: (tick, sealed bytes).
    pub(super) last_cmd: Option<(u64, ZBytes)>,
    pub(super) reported_lost: Vec<bool>,
    pub(super) lost_queue: Vec<usize>,
    pub(super) lost_now: Vec<ModuleId>,
    // the stack's inputs and outputs, reused every tick
    pub(super) incoming: Vec<Incoming>,
    pub(super) commands: Vec<ResolvedCommand>,
    pub(super) operator: Vec<OperatorCommand>,
    pub(super) faults: Vec<(usize, bool)>,
    pub(super) out: Outputs,
    pub(super) sends: Vec<Delivery<Payload>>,
    // counters of the final report
    pub(super) barrier_timeouts: u64,
    pub(super) stale_dropped: u64,
    pub(super) trace_messages: u64,
    pub(super) switches_sent: usize,
    pub(super) delivered: u64,
    pub(super) late: u64,
    pub(super) lost_peers: u64,
}

impl<'a> NodeHost<'a> {
    /// Build this module's part ([`set_up`]), open the zenoh side, wait until every publisher
    /// is matched and say ready.
    pub(super) fn start(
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
                from: ModuleId::new(j),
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
            due: Vec::with_capacity(64),
            keep: Vec::with_capacity(64),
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
    pub(super) fn ready_to_step(&mut self) -> bool {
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

    /// Wait (0.1 s at most) for one inbound sample; `true`: it is stale (arrived during a
    /// stall).
    pub(super) fn receive(&mut self) -> (Option<Inbound>, bool) {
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
    pub(super) fn idle(&mut self) -> Result<Flow, DistError> {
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
}
