//! Each vessel's onboard stack in its own process, over zenoh.
//!
//! - [`node`]: one module's [`OnboardStack`](crate::onboard::OnboardStack) as a process: it
//!   subscribes to its measurement, to messages and neighbour states addressed to it and to
//!   operator commands; it publishes its command, its messages (through the scenario's network
//!   model, applied on its own send path), its state broadcast and its trace;
//! - [`world`]: the plant, environment and sensors of every module
//!   ([`Hull`](crate::world::Hull)): publishes measurements, applies commands, writes the same
//!   [`RunOutput`](crate::sim::RunOutput) as the simulator;
//! - [`wire`]: key expressions and the versioned postcard encoding.
//!
//! Two clocks. **Lock-step**: the world publishes tick k and integrates only when every live
//! node's command for tick k has arrived; a node steps tick k only once it holds every message
//! its senders reported having published to it (counts carried by the commands and relayed by
//! the world), so the run is bit-identical to [`Simulation`](crate::sim::Simulation) whatever
//! the transport's timing. **Realtime**: the world ticks on the wall clock at the scenario's dt;
//! a command that misses its deadline leaves the last one applied and is counted.
//!
//! The network model's delivery time is turned into a delivery tick by the sender; the receiver
//! delivers in (delivery time, send tick, broadcast-before-protocol, sender, link sequence)
//! order, which is the simulator's (delivery time, global send sequence) order.
//!
//! The world is a zenoh router and the only listener, nodes and the operator its clients;
//! [`Connect`] sets the endpoints (tests and `flotilla fleet` use
//! explicit `quic/127.0.0.1:PORT` endpoints with multicast scouting off) and the security
//! ([`security`]: mTLS and access control by certificate common name, or plain TCP when asked).
//! Every input from the wire is bounded and checked ([`guard`]), and each refusal is counted
//! per reason ([`refusal`]); a refusal never ends a run.

pub mod guard;
pub mod keys;
pub mod node;
pub mod refusal;
pub mod security;
pub mod wire;
pub mod world;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use zenoh::Wait;

use crate::sim::SimError;
pub use security::Security;
use wire::{Channel, WireError};

/// A distributed run failed.
#[derive(Debug, thiserror::Error)]
pub enum DistError {
    /// The scenario could not be built.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// zenoh failed (session, declaration, publication).
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A payload of ours could not be encoded.
    #[error("wire: {0}")]
    Wire(#[from] WireError),
    /// The module named is not in the scenario.
    #[error("no module named '{0}' in the scenario")]
    UnknownModule(String),
    /// Peers did not show up in time.
    #[error("start-up: {0}")]
    Startup(String),
    /// Stopped by a signal before the end.
    #[error("interrupted")]
    Interrupted,
    /// The world stopped hearing from this node's peers or the world.
    #[error("timed out: {0}")]
    Timeout(String),
    /// Keys, certificates or a name unfit for the wire.
    #[error("security: {0}")]
    Security(String),
    /// The world's liveliness token went (its process ended): the node held its last safe
    /// action and stopped.
    #[error("world lost at tick {tick}: {why}")]
    WorldLost {
        /// The node's last tick.
        tick: u64,
        /// What the node saw.
        why: String,
    },
    /// The scenario's `PowerLoss` event for this module: the node stops as the vessel's
    /// computer would.
    #[error("power loss at t = {t_s:.2} s (scenario event): node stopped")]
    PowerLoss {
        /// Simulation time of the event (s).
        t_s: f64,
    },
}

impl From<zenoh::Error> for DistError {
    fn from(e: zenoh::Error) -> Self {
        DistError::Zenoh(e.to_string())
    }
}

/// zenoh's user/password and public-key authentication are not compiled in (this crate builds
/// zenoh without `auth_usrpwd` / `auth_pubkey`): zenoh would accept such a section of a
/// `--zenoh-config` file and enforce nothing, so it is refused (identities are the mTLS
/// certificates of `--keys`).
fn refuse_unbuilt_auth(c: &zenoh::Config, file: &std::path::Path) -> Result<(), DistError> {
    for key in [
        "transport/auth/usrpwd/user",
        "transport/auth/usrpwd/password",
        "transport/auth/usrpwd/dictionary_file",
        "transport/auth/pubkey/public_key_pem",
        "transport/auth/pubkey/private_key_pem",
        "transport/auth/pubkey/public_key_file",
        "transport/auth/pubkey/private_key_file",
        "transport/auth/pubkey/known_keys_file",
    ] {
        if c.get_json(key).is_ok_and(|v| v != "null") {
            return Err(DistError::Security(format!(
                "{}: `{key}` is set, but zenoh's user/password and public-key authentication are not built into flotilla and would not be enforced; fleets authenticate with mTLS (--keys)",
                file.display()
            )));
        }
    }
    Ok(())
}

/// How long a node or the operator console keeps trying to reach the world when it starts
/// (ms): the world may start after them.
pub const CONNECT_TIMEOUT_MS: u64 = 60_000;

/// zenoh's link lease (ms): a link silent for this long is closed, and the liveliness tokens
/// that came over it go (how a node learns that the world died, and the world that a node did).
pub const LEASE_MS: u64 = 3_000;

/// How a process joins the zenoh network.
#[derive(Clone, Debug)]
pub struct Connect {
    /// Endpoints to listen on (e.g. `tcp/127.0.0.1:7447`).
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// A zenoh configuration file (JSON5) to start from; the options above are applied on top.
    pub config_file: Option<std::path::PathBuf>,
    /// Keep multicast scouting on (off by default: explicit endpoints only).
    pub multicast: bool,
    /// mTLS and access control, or plain TCP.
    pub security: Security,
}

/// Who a process is on the wire: its fleet, its identity (certificate common name) and the
/// fleet's modules (for the access control).
#[derive(Clone, Copy, Debug)]
pub struct Identity<'a> {
    /// Fleet name.
    pub fleet: &'a str,
    /// A module name, [`wire::WORLD`] or [`wire::OPERATOR`].
    pub name: &'a str,
    /// Every module of the fleet.
    pub modules: &'a [String],
}

impl Connect {
    /// Explicit endpoints, no configuration file, no multicast.
    pub fn new(listen: Vec<String>, connect: Vec<String>, security: Security) -> Self {
        Self {
            listen,
            connect,
            config_file: None,
            multicast: false,
            security,
        }
    }

    /// The zenoh configuration of `who`: router mode for the world, client mode for the
    /// others, multicast scouting off unless asked for,
    /// the endpoints given, the security ([`security::apply`]) on top of the configuration
    /// file if any.
    pub fn config(&self, who: Identity<'_>) -> Result<zenoh::Config, DistError> {
        wire::check_name(who.fleet).map_err(|e| DistError::Security(format!("fleet name {e}")))?;
        for m in who.modules {
            wire::check_name(m).map_err(|e| DistError::Security(format!("module name {e}")))?;
        }
        security::check_endpoints(&self.security, &self.listen)?;
        security::check_endpoints(&self.security, &self.connect)?;
        let mut c = match &self.config_file {
            Some(p) => {
                let c = zenoh::Config::from_file(p)?;
                refuse_unbuilt_auth(&c, p)?;
                c
            }
            None => zenoh::Config::default(),
        };
        security::apply(&mut c, &self.security, who.fleet, who.name, who.modules)?;
        // the world is the fleet's zenoh router (it listens); nodes and the operator console
        // are its clients (they only connect to it, they listen on nothing): every message
        // between nodes passes the world, whose access control checks its sender's certificate
        let hub = who.name == wire::WORLD;
        c.insert_json5("mode", if hub { "\"router\"" } else { "\"client\"" })?;
        // explicit endpoints only: no gossip either (with TLS, the links gossip opens beside
        // the configured ones raced them and closed a node's links mid-run)
        c.insert_json5(
            "scouting/gossip/enabled",
            if self.multicast { "true" } else { "false" },
        )?;
        // every message is express (one batch each) and congestion-blocking: zenoh's default
        // of 2 batches per priority queue is short on a loaded machine; 16 (its maximum) per
        // queue, 5 s (zenoh's default) before a blocked link is closed
        c.insert_json5(
            "transport/link/tx/queue/size",
            "{control:16,real_time:16,interactive_high:16,interactive_low:16,data_high:16,data:16,data_low:16,background:16}",
        )?;
        c.insert_json5(
            "transport/link/tx/queue/congestion_control/block/wait_before_close",
            "5000000",
        )?;
        // a link whose far end sends nothing (keep-alives every LEASE_MS / 4) for LEASE_MS is
        // closed: over QUIC (UDP) a killed process sends no reset, so this is how fast a node
        // learns that the world died, and the world that a node did (zenoh's default: 10 s)
        c.insert_json5("transport/link/tx/lease", &LEASE_MS.to_string())?;
        c.insert_json5(
            "scouting/multicast/enabled",
            if self.multicast { "true" } else { "false" },
        )?;
        let list = |v: &[String]| {
            let quoted: Vec<String> = v.iter().map(|e| format!("{e:?}")).collect();
            format!("[{}]", quoted.join(","))
        };
        if !self.listen.is_empty() {
            if !hub {
                return Err(DistError::Security(
                    "only the world listens: nodes and the operator connect to it (--connect)"
                        .into(),
                ));
            }
            c.insert_json5("listen/endpoints", &list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            c.insert_json5("connect/endpoints", &list(&self.connect))?;
            // the world may not be up yet: a client tries once by default (zenoh's client
            // `connect/timeout_ms` is 0); keep retrying (zenoh's back-off, 1 s to 4 s) for up to
            // CONNECT_TIMEOUT_MS, then `open` fails with zenoh's "Unable to connect" error
            if !hub {
                c.insert_json5("connect/timeout_ms", &CONNECT_TIMEOUT_MS.to_string())?;
            }
            c.insert_json5("connect/exit_on_failure", "false")?;
        }
        Ok(c)
    }

    /// Open a session as `who`.
    pub fn open(&self, who: Identity<'_>) -> Result<zenoh::Session, DistError> {
        Ok(zenoh::open(self.config(who)?).wait()?)
    }
}

/// A stop request shared with a signal handler: [`node::run`] and [`world::run`] check it
/// between waits and return [`DistError::Interrupted`].
#[derive(Clone, Debug, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// A flag not set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask to stop.
    pub fn set(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Stop asked?
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// What a subscriber callback hands to the process's loop.
#[derive(Debug)]
pub(crate) enum Inbound {
    /// A sample on one of our keys: (module segment, channel, sender segment, bytes).
    Sample(String, Channel, Option<String>, Vec<u8>),
    /// A sample on a key that is not ours.
    Foreign(String),
    /// A sample larger than its key's cap (not copied): (key, size).
    Oversize(String, usize),
    /// A node's liveliness token disappeared.
    Lost(String),
}

/// Subscribe `key` (may hold wildcards) and forward every sample into `tx`.
pub(crate) fn subscribe(
    session: &zenoh::Session,
    fleet: &str,
    key: &str,
    modules: usize,
    tx: mpsc::Sender<Inbound>,
) -> Result<zenoh::pubsub::Subscriber<()>, DistError> {
    let fleet = fleet.to_string();
    Ok(session
        .declare_subscriber(key)
        .callback(move |sample| {
            let k = sample.key_expr().as_str();
            let msg = match wire::parse_key(&fleet, k) {
                Some(key) => {
                    let size = sample.payload().len();
                    if size > wire::max_payload(key.channel, modules) {
                        Inbound::Oversize(k.to_string(), size)
                    } else {
                        Inbound::Sample(
                            key.module.to_string(),
                            key.channel,
                            key.from.map(str::to_string),
                            sample.payload().to_bytes().into_owned(),
                        )
                    }
                }
                None => Inbound::Foreign(k.chars().take(200).collect()),
            };
            let _ = tx.send(msg);
        })
        .wait()?)
}

/// Subscribe the fleet's liveliness tokens: a module whose token disappears (its process
/// ended or its session dropped) is forwarded into `tx` as [`Inbound::Lost`].
pub(crate) fn subscribe_lost(
    session: &zenoh::Session,
    fleet: &str,
    tx: mpsc::Sender<Inbound>,
) -> Result<zenoh::pubsub::Subscriber<()>, DistError> {
    let prefix = format!("flotilla/{fleet}/");
    Ok(session
        .liveliness()
        .declare_subscriber(format!("flotilla/{fleet}/*/alive"))
        .callback(move |sample| {
            if sample.kind() == zenoh::sample::SampleKind::Delete
                && let Some(m) = sample
                    .key_expr()
                    .as_str()
                    .strip_prefix(&prefix)
                    .and_then(|rest| rest.strip_suffix("/alive"))
            {
                let _ = tx.send(Inbound::Lost(m.to_string()));
            }
        })
        .wait()?)
}

/// Wait on `rx` at most `d`.
pub(crate) fn recv(rx: &mpsc::Receiver<Inbound>, d: Duration) -> Option<Inbound> {
    rx.recv_timeout(d).ok()
}

/// Publish operator command `command` to `module`'s node of fleet `fleet` (what `flotilla op`
/// does): waits at most `timeout` for the node's subscription.
pub fn send_operator(
    connect: &Connect,
    fleet: &str,
    modules: &[String],
    module: &str,
    command: &str,
    timeout: Duration,
) -> Result<(), DistError> {
    if !modules.iter().any(|m| m == module) {
        return Err(DistError::UnknownModule(module.to_string()));
    }
    if command.is_empty() || command.len() > wire::MAX_OP_LEN {
        return Err(DistError::Security(format!(
            "an operator command has 1 to {} bytes",
            wire::MAX_OP_LEN
        )));
    }
    let session = connect.open(Identity {
        fleet,
        name: wire::OPERATOR,
        modules,
    })?;
    let p = session
        .declare_publisher(wire::key(fleet, module, Channel::Op))
        .wait()?;
    let start = std::time::Instant::now();
    while !p.matching_status().wait()?.matching() {
        if start.elapsed() > timeout {
            return Err(DistError::Startup(format!(
                "no node '{module}' of fleet '{fleet}' listening"
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    p.put(wire::seal(
        fleet,
        wire::Sender::Operator,
        wire::Body::Op(command.to_string()),
    )?)
    .wait()?;
    // let the publication leave before the session closes
    std::thread::sleep(Duration::from_millis(100));
    let _ = session.close().wait();
    Ok(())
}

#[cfg(test)]
mod auth_tests {
    use super::*;

    #[test]
    fn a_zenoh_config_with_usrpwd_is_refused() {
        let dir = std::env::temp_dir().join(format!("flotilla-usrpwd-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("z.json5");
        std::fs::write(
            &f,
            "{transport:{auth:{usrpwd:{user:\"u\",password:\"p\"}}}}",
        )
        .unwrap();
        let mut k = Connect::new(vec![], vec!["tcp/127.0.0.1:1".into()], Security::Insecure);
        k.config_file = Some(f.clone());
        let who = Identity {
            fleet: "f",
            name: "m1",
            modules: &["m1".to_string()],
        };
        let e = k.config(who).unwrap_err().to_string();
        assert!(e.contains("transport/auth/usrpwd/user"), "{e}");
        std::fs::write(&f, "{transport:{link:{tx:{lease:5000}}}}").unwrap();
        assert!(k.config(who).is_ok(), "an ordinary config file is taken");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
