//! What the world hears from the nodes, checked ([`Inbox`]): readiness, commands, traces,
//! final reports, lost tokens and time-outs.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use super::DeadNode;
use super::node_state::NodeState;
use crate::distributed::Inbound;
use crate::distributed::guard::{ActuatorLimits, check_command, check_sent_to};
use crate::distributed::refusal::{Reason, Refusals};
use crate::distributed::wire::{self, Body, Channel, CmdMsg, Sender, TraceMsg};
use crate::protocol::trace::TraceEntry;

/// Who refuses in the world's refusal records.
const WHO: &str = "world";

/// What the world hears from the nodes, checked: their state, the trace, the refusals.
pub(super) struct Inbox {
    pub(super) fleet: String,
    pub(super) names: Vec<String>,
    /// What each hull's actuators accept.
    pub(super) limits: Vec<ActuatorLimits>,
    /// Manoeuvre specs (a command's `spec` indexes them).
    pub(super) specs: usize,
    pub(super) realtime: bool,
    pub(super) dt: f64,
    pub(super) nodes: Vec<NodeState>,
    pub(super) errors: Refusals,
    pub(super) traces: BTreeMap<(u64, usize), Vec<TraceEntry>>,
    pub(super) dead: Vec<DeadNode>,
    pub(super) cmd_lat: Vec<f64>,
    pub(super) round_trip: Vec<f64>,
}

impl Inbox {
    /// One inbound event at tick `tick`.
    pub(super) fn handle(&mut self, ev: Inbound, tick: u64) {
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
    pub(super) fn time_out(&mut self, waiting: &[usize], timeout: Duration, tick: u64) {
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
