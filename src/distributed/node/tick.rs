//! One tick of the node ([`NodeHost::step`]): phases 1–5 of the module docs, one method each.

use std::time::Instant;

use zenoh::bytes::ZBytes;

use super::host::NodeHost;
use super::link::put;
use crate::distributed::DistError;
use crate::distributed::wire::{Body, CmdMsg, MeasMsg, PeerPayload, TraceMsg, WireActuator};
use crate::network::Delivery;
use crate::onboard::{ActuatorCommand, ActuatorFeedback, Incoming, Inputs, Payload};
use crate::protocol::message::NumberedMessage;
use crate::protocol::trace::TraceEntry;
use crate::sim::SimError;
use crate::sim::events::{self, OnboardPart};
use crate::types::ModuleId;

impl NodeHost<'_> {
    /// Step the pending measurement's tick: phases 1–5 of the module docs.
    pub(super) fn step(&mut self) -> Result<(), DistError> {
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
        // the names rendered here, before the wire (which carries `TraceEntry`s)
        let mut entries = Vec::with_capacity(self.out.trace.len());
        if let Some(p) = self.stack.protocol() {
            self.out.trace.drain_into(p.system(), &mut entries);
        }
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
                OnboardPart::Operator(o) => self.operator.push(o.clone()),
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
        // the host's buffers: refilled, not allocated (the kept ones become the inbox, the
        // drained inbox the next tick's `keep`)
        self.due.clear();
        self.keep.clear();
        for p in self.inbox.drain(..) {
            if p.msg.deliver_tick <= k {
                self.due.push(p);
            } else {
                self.keep.push(p);
            }
        }
        std::mem::swap(&mut self.inbox, &mut self.keep);
        self.due.sort_by(|x, y| {
            x.msg
                .deliver_at_s
                .total_cmp(&y.msg.deliver_at_s)
                .then(x.msg.sent_tick.cmp(&y.msg.sent_tick))
                .then(x.msg.kind_rank().cmp(&y.msg.kind_rank()))
                .then(x.from.cmp(&y.from))
                .then(x.msg.link_seq.cmp(&y.msg.link_seq))
        });
        for p in &self.due {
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
                from: ModuleId::new(p.from),
                sent_s: p.msg.sent_s,
                payload,
            });
            self.delivered += 1;
        }
        self.due.clear();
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
        self.lost_now
            .extend(self.lost_queue.drain(..).map(ModuleId::new));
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
                        net.send(
                            t1,
                            ModuleId::new(self.me),
                            ModuleId::new(j),
                            Payload::State(st, c),
                        )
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
                        from: ModuleId::new(self.me),
                        to: ModuleId::new(j),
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
            spec: st.spec.index() as u16,
            rotation_rad: st.rotation_rad,
            // the link's counts, lent to the command and taken back once it is sealed
            sent_to: std::mem::take(&mut self.link.sent_to),
        });
        let sealed = self.link.seal_ref(&cmd);
        if let Body::Cmd(c) = cmd {
            self.link.sent_to = c.sent_to;
        }
        // kept as shared bytes: saying it again costs no copy
        let bytes = ZBytes::from(sealed?);
        put(&self.link.cmd_pub, bytes.clone())?;
        self.last_cmd = Some((k, bytes));
        Ok(())
    }
}

fn to_wire(a: &ActuatorCommand) -> WireActuator {
    match a {
        ActuatorCommand::Force(t) => WireActuator::Force(*t),
        ActuatorCommand::Thrusters { .. } => {
            WireActuator::Thrusters(a.thruster_commands().to_vec())
        }
    }
}
