//! What the node does with one inbound sample ([`NodeHost::handle`]): refused, a lost peer or
//! world, or decoded and dispatched to its handler (measurement, peer message, operator
//! command, the world's stop).

use std::time::Instant;

use super::host::{NodeHost, Pending};
use super::link::put;
use super::{Flow, MAX_INBOX, MAX_LATENCY_SAMPLES, MAX_TICKS_AHEAD, NodeReport};
use crate::distributed::refusal::Reason;
use crate::distributed::wire::{
    self, Body, Channel, FinalMsg, Latency, MeasMsg, PeerMsg, PeerPayload, Sender,
};
use crate::distributed::{DistError, Inbound};
use crate::protocol::instance::OperatorCommand;
use crate::types::ModuleId;

impl NodeHost<'_> {
    /// One inbound sample: refused, a lost peer or world, or decoded and dispatched by
    /// (channel, sender, body).
    pub(super) fn handle(&mut self, ev: Inbound, stale: bool) -> Result<Flow, DistError> {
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
        // resolved against this module's automaton as it arrives (the stack takes ids)
        let cmd = match self.stack.protocol() {
            Some(p) => OperatorCommand::resolve(p.system(), ModuleId::new(self.me), &o),
            None => OperatorCommand::Unknown(o.into()),
        };
        self.op_queue.push_back(cmd);
    }
}
