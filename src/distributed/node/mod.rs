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
//! Who does what, one file each: `setup.rs` builds the node's part from the scenario (no zenoh:
//! `set_up`); `link.rs` is the zenoh side (`Link`: session, subscriptions, token, publishers,
//! link sequence numbers); `host.rs` holds the loop's state (`NodeHost`): `NodeHost::start`
//! (set-up, link, publishers matched, `Ready`), `NodeHost::receive` (the wait and the stall
//! check) and `NodeHost::idle` (re-sent `Ready`, world time-outs); `tick.rs` is
//! `NodeHost::step` (phases 1–5 above: `take_events`, `deliver`, `take_losses`, `step_stack`,
//! `send_protocol`, `broadcast`, `publish_trace`, `publish_command`); `handlers.rs` is
//! `NodeHost::handle` and its handlers (`measurement`, `peer`, `operator_command`, `peer_lost`,
//! `final_report`). [`run`] drives the turns and ends the session (`Flow`).

mod handlers;
mod host;
mod link;
mod setup;
mod tick;

#[cfg(test)]
mod tests;

use std::time::Duration;

use zenoh::Wait;

use self::host::NodeHost;
use super::wire::FinalMsg;
use super::{Connect, DistError, StopFlag};
use crate::sim::LoadedScenario;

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
