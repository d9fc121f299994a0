//! The wire format: key expressions and the versioned postcard encoding of every payload.
//!
//! Keys (`<fleet>` and `<module>` are names from the scenario; `<to>` is the receiver, `<from>`
//! the sender, so that zenoh's access control can bind every key to the one certificate that may
//! publish on it, docs/distributed.md "Security"):
//!
//! | key | publisher | subscriber | body | cap ([`max_payload`]) |
//! |---|---|---|---|---|
//! | `flotilla/<fleet>/<module>/meas` | world | node `<module>` | [`Body::Meas`], [`Body::Stop`] | 1 KiB + 8 B per module |
//! | `flotilla/<fleet>/<module>/cmd` | node `<module>` | world | [`Body::Ready`], [`Body::Cmd`] | 1 KiB + 8 B per module |
//! | `flotilla/<fleet>/<to>/msg/<from>` | node `<from>` | node `<to>` | [`Body::Peer`] (protocol) | 256 B |
//! | `flotilla/<fleet>/<to>/state/<from>` | node `<from>` | node `<to>` | [`Body::Peer`] (state) | 256 B |
//! | `flotilla/<fleet>/<module>/trace` | node `<module>` | world | [`Body::Trace`], [`Body::Final`] | 64 KiB |
//! | `flotilla/<fleet>/<module>/op` | `flotilla op` (operator) | node `<module>` | [`Body::Op`] | 256 B |
//! | `flotilla/<fleet>/<module>/alive` | node `<module>` (liveliness token) | world, nodes | - | - |
//! | `flotilla/<fleet>/world/alive` | world (liveliness token) | nodes | - | - |
//!
//! Every payload is an [`Envelope`] in postcard: the schema version (`u16`) first, then the fleet
//! name, the sender, the sender's wall clock and the body. A payload larger than its key's cap is
//! refused before it is decoded; [`decode`] checks the version before anything else and the fleet
//! before the body, and refuses trailing bytes; whoever receives refuses a payload whose sender
//! does not match the key it came on. Nothing of a refused payload is applied.

use serde::{Deserialize, Serialize};

use crate::allocation::ThrusterState;
use crate::math::Vec3;
use crate::plant::sensor::Measurement;
use crate::protocol::trace::TraceEntry;
use crate::supervisor::SwitchRecord;
use crate::types::PeerState;

/// The schema version this build speaks; every payload carries it.
pub const SCHEMA_VERSION: u16 = 4;

/// What a key carries (its last segment).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Measurements and the stop signal, world → node.
    Meas,
    /// Readiness and actuator commands, node → world.
    Cmd,
    /// Protocol messages, node → node (keyed by the receiver).
    Msg,
    /// Neighbour-state broadcasts, node → node (keyed by the receiver).
    State,
    /// Trace entries and the final report, node → world.
    Trace,
    /// Operator commands, operator → node.
    Op,
}

impl Channel {
    /// Every channel.
    pub const ALL: [Channel; 6] = [
        Channel::Meas,
        Channel::Cmd,
        Channel::Msg,
        Channel::State,
        Channel::Trace,
        Channel::Op,
    ];

    /// The key segment.
    pub fn as_str(self) -> &'static str {
        match self {
            Channel::Meas => "meas",
            Channel::Cmd => "cmd",
            Channel::Msg => "msg",
            Channel::State => "state",
            Channel::Trace => "trace",
            Channel::Op => "op",
        }
    }

    /// Parse a key segment.
    pub fn parse(s: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.as_str() == s)
    }
}

/// The identity of the world process: its certificate's common name and its key segment
/// (`flotilla/<fleet>/world/alive`); no module may be named so.
pub const WORLD: &str = "world";
/// The identity of the operator console (`flotilla op`); no module may be named so.
pub const OPERATOR: &str = "operator";
/// Longest module (or fleet) name on the wire (bytes).
pub const MAX_NAME_LEN: usize = 64;
/// Longest operator command (bytes).
pub const MAX_OP_LEN: usize = 64;

/// Is `name` usable as a key segment and a certificate common name: 1 to [`MAX_NAME_LEN`]
/// ASCII letters, digits, `_` or `-`, and not one of the reserved identities ([`WORLD`],
/// [`OPERATOR`])? Returns why not.
pub fn check_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > MAX_NAME_LEN {
        return Err(format!(
            "'{}': 1 to {MAX_NAME_LEN} characters",
            name.chars().take(MAX_NAME_LEN).collect::<String>()
        ));
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        return Err(format!(
            "'{name}': only ASCII letters, digits, '_' and '-' (a key segment)"
        ));
    }
    if name == WORLD || name == OPERATOR {
        return Err(format!("'{name}' is a reserved identity"));
    }
    Ok(())
}

/// `flotilla/<fleet>/<module>/<channel>` (for [`Channel::Msg`] and [`Channel::State`] use
/// [`peer_key`]).
pub fn key(fleet: &str, module: &str, channel: Channel) -> String {
    format!("flotilla/{fleet}/{module}/{}", channel.as_str())
}

/// `flotilla/<fleet>/<to>/<channel>/<from>`: a node-to-node key, naming its sender.
pub fn peer_key(fleet: &str, to: &str, channel: Channel, from: &str) -> String {
    format!("flotilla/{fleet}/{to}/{}/{from}", channel.as_str())
}

/// The liveliness token key of a node (or of the world, `module` = [`WORLD`]).
pub fn alive_key(fleet: &str, module: &str) -> String {
    format!("flotilla/{fleet}/{module}/alive")
}

/// A key of ours, split.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Key<'a> {
    /// The module the key is about (the receiver for `meas`, `msg`, `state`, `op`; the
    /// publisher for `cmd`, `trace`).
    pub module: &'a str,
    /// What it carries.
    pub channel: Channel,
    /// The sender named by a node-to-node key.
    pub from: Option<&'a str>,
}

/// Split a received key; `None` if it is not one of ours (a node-to-node channel must name
/// its sender, the others must not).
pub fn parse_key<'a>(fleet: &str, key: &'a str) -> Option<Key<'a>> {
    let rest = key.strip_prefix("flotilla/")?.strip_prefix(fleet)?;
    let rest = rest.strip_prefix('/')?;
    let mut parts = rest.split('/');
    let module = parts.next()?;
    let channel = Channel::parse(parts.next()?)?;
    let from = parts.next();
    if parts.next().is_some() || module.is_empty() || from.is_some_and(str::is_empty) {
        return None;
    }
    match (channel, from) {
        (Channel::Msg | Channel::State, Some(_)) => {}
        (Channel::Msg | Channel::State, None) | (_, Some(_)) => return None,
        _ => {}
    }
    Some(Key {
        module,
        channel,
        from,
    })
}

/// The largest payload accepted on `channel` in a fleet of `modules` modules (bytes): checked
/// before decoding, a larger one is refused and counted (`oversize`).
pub fn max_payload(channel: Channel, modules: usize) -> usize {
    match channel {
        Channel::Meas | Channel::Cmd => 1024 + 8 * modules,
        Channel::Msg | Channel::State | Channel::Op => 256,
        Channel::Trace => 64 * 1024,
    }
}

/// Who sent a payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Sender {
    /// The world process.
    World,
    /// The node of module index `u32`.
    Node(u32),
    /// An operator tool (`flotilla op`).
    Operator,
}

/// An actuator command on the wire.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WireActuator {
    /// Body-frame force/moment (N, N, N·m).
    Force(Vec3),
    /// Thruster set points.
    Thrusters(Vec<ThrusterState>),
}

/// A protocol message or a neighbour state, node to node.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum PeerPayload {
    /// Protocol message: global message id and payload.
    Protocol {
        /// Global message id.
        msg: u16,
        /// Payload.
        payload: i8,
        /// The sender's number for it (the duplicate filter,
        /// [`crate::protocol::message::NumberedMessage`]).
        number: u64,
    },
    /// Neighbour state and the sender's coordinated flag.
    State(PeerState, bool),
}

/// One message between nodes, after the sender's network model let it through.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PeerMsg {
    /// Per (sender, receiver) sequence number, from 0, counting every copy published.
    pub link_seq: u32,
    /// Tick (control period) at which the receiver's stack gets it.
    pub deliver_tick: u64,
    /// Delivery time the network model drew (s): the first ordering key within a tick.
    pub deliver_at_s: f64,
    /// Tick of the send (state broadcasts: the tick they are stamped with).
    pub sent_tick: u64,
    /// Send time (s, sender's clock).
    pub sent_s: f64,
    /// The message.
    pub payload: PeerPayload,
}

impl PeerMsg {
    /// 0 for a state broadcast, 1 for a protocol message: broadcasts stamped tick k+1 are sent
    /// before the protocol messages of step k+1.
    pub fn kind_rank(&self) -> u8 {
        match self.payload {
            PeerPayload::State(..) => 0,
            PeerPayload::Protocol { .. } => 1,
        }
    }
}

/// A measurement for one tick, world → node.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasMsg {
    /// Tick k (t = k·dt).
    pub tick: u64,
    /// The sensor reading.
    pub measurement: Measurement,
    /// τ applied over the last period.
    pub tau: Vec3,
    /// Thruster states (empty without thrusters).
    pub thrusters: Vec<ThrusterState>,
    /// Messages the receiver must have from each module (index) before stepping this tick in
    /// lock-step: what each sender reported having published to it with its last command.
    pub expect: Vec<u32>,
}

/// A node's output for one tick, node → world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CmdMsg {
    /// Tick k.
    pub tick: u64,
    /// The actuator command.
    pub actuator: WireActuator,
    /// The set point η_d (for the log and the error statistics).
    pub reference_eta: Vec3,
    /// Active spec index (the log's mode).
    pub spec: u16,
    /// Formation rotation θ (rad).
    pub rotation_rad: f64,
    /// Messages published so far to each module (index), cumulative.
    pub sent_to: Vec<u32>,
}

/// Trace entries of one tick, node → world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceMsg {
    /// Tick k.
    pub tick: u64,
    /// Protocol trace entries of the tick, in the node's order (stack, then send outcomes).
    /// Carried as RON text: a trace entry leaves absent optional fields out (readable traces),
    /// which a non-self-describing encoding such as postcard cannot skip.
    #[serde(with = "ron_text")]
    pub entries: Vec<TraceEntry>,
    /// Manoeuvre switches recorded this tick.
    pub switches: Vec<SwitchRecord>,
}

/// Serde adapter: a value as its RON text inside the postcard payload.
mod ron_text {
    use serde::de::{DeserializeOwned, Error as _};
    use serde::ser::Error as _;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<T: Serialize, S: Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
        let text = ron::to_string(v).map_err(S::Error::custom)?;
        s.serialize_str(&text)
    }

    pub fn deserialize<'de, T: DeserializeOwned, D: Deserializer<'de>>(
        d: D,
    ) -> Result<T, D::Error> {
        let text = String::deserialize(d)?;
        ron::from_str(&text).map_err(D::Error::custom)
    }
}

/// Percentiles of a latency sample (µs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Latency {
    /// Samples.
    pub count: u64,
    /// Median (µs).
    pub p50_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// Largest (µs).
    pub max_us: f64,
}

impl Latency {
    /// Percentiles of `samples` (µs); sorts them.
    pub fn of(samples: &mut [f64]) -> Latency {
        if samples.is_empty() {
            return Latency::default();
        }
        samples.sort_by(f64::total_cmp);
        let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
        Latency {
            count: samples.len() as u64,
            p50_us: at(0.5),
            p99_us: at(0.99),
            max_us: samples[samples.len() - 1],
        }
    }
}

/// A node's report when the world stops it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinalMsg {
    /// Trace messages this node published (the world waits for all of them).
    pub trace_messages: u64,
    /// Active manoeuvre at the end.
    pub final_manoeuvre: String,
    /// Protocol state at the end.
    pub protocol_state: Option<String>,
    /// Commands the supervisor refused, with the failing pre-condition (run summaries).
    pub refusals: Vec<crate::supervisor::Refusal>,
    /// Network model counters of this node's sends: sent, dropped, duplicated.
    pub sent: u64,
    /// Dropped by loss or partition.
    pub dropped: u64,
    /// Extra copies.
    pub duplicated: u64,
    /// Messages delivered to this node's stack.
    pub delivered: u64,
    /// Payloads refused (all reasons).
    pub wire_errors: u64,
    /// Payloads refused, per reason.
    pub refused: std::collections::BTreeMap<super::refusal::Reason, u64>,
    /// Peer messages that arrived after their delivery tick (realtime).
    pub late_messages: u64,
    /// Publish-to-receive latency of peer messages.
    pub peer_latency: Latency,
    /// Peers this node's failure detector (liveliness tokens) reported lost to its stack.
    pub lost_peers: u64,
    /// Lock-step ticks stepped without every announced message (the barrier time-out).
    pub barrier_timeouts: u64,
    /// Measurements dropped because they arrived while the process was stopped.
    pub stale_measurements: u64,
}

/// What a payload says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Body {
    /// Node: subscribed and every publisher matched; ready for tick 0.
    Ready,
    /// World: measurement of a tick.
    Meas(MeasMsg),
    /// World: the run is over (publish the final report and exit).
    Stop,
    /// Node: command of a tick.
    Cmd(CmdMsg),
    /// Node to node: a message.
    Peer(PeerMsg),
    /// Node: trace entries of a tick.
    Trace(TraceMsg),
    /// Node: final report.
    Final(Box<FinalMsg>),
    /// Operator command for the protocol automaton (`"dock"`, ...).
    Op(String),
}

/// A payload with its header.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Schema version ([`SCHEMA_VERSION`]).
    pub version: u16,
    /// Fleet name.
    pub fleet: String,
    /// Sender.
    pub from: Sender,
    /// Sender's wall clock at publication (ns since the Unix epoch).
    pub sent_wall_ns: u64,
    /// The body.
    pub body: Body,
}

/// Why a payload was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// Another schema version.
    #[error("schema version {got}, this build speaks {SCHEMA_VERSION}")]
    Version {
        /// Version found.
        got: u16,
    },
    /// Another fleet's payload.
    #[error("fleet '{got}', expected '{expected}'")]
    Fleet {
        /// Fleet found.
        got: String,
        /// Our fleet.
        expected: String,
    },
    /// Not a payload of this schema.
    #[error("undecodable payload ({0})")]
    Decode(String),
    /// Bytes after the payload.
    #[error("{0} trailing byte(s)")]
    Trailing(usize),
    /// Decoded, but from the wrong sender or on the wrong key for its body.
    #[error("refused: {0}")]
    Misaddressed(String),
}

/// Wall clock now (ns since the Unix epoch; 0 if the clock is before it).
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Encode an envelope.
pub fn encode(e: &Envelope) -> Result<Vec<u8>, WireError> {
    postcard::to_stdvec(e).map_err(|x| WireError::Decode(x.to_string()))
}

/// Encode `body` from `from` in `fleet` with this build's version and the wall clock now.
pub fn seal(fleet: &str, from: Sender, body: Body) -> Result<Vec<u8>, WireError> {
    seal_ref(fleet, from, &body)
}

/// [`seal`] of a borrowed body (the sender keeps it: a node's command keeps its `sent_to`
/// counts without a copy per tick).
pub fn seal_ref(fleet: &str, from: Sender, body: &Body) -> Result<Vec<u8>, WireError> {
    seal_at(fleet, from, wall_ns(), body)
}

/// An [`Envelope`] borrowed for encoding: the same fields in the same order, so the same bytes
/// (postcard writes a struct as its fields in order, a `&str` as a `String`).
#[derive(Serialize)]
struct EnvelopeRef<'a> {
    version: u16,
    fleet: &'a str,
    from: Sender,
    sent_wall_ns: u64,
    body: &'a Body,
}

/// Encode `body` as [`seal`] does, stamped `sent_wall_ns`.
fn seal_at(
    fleet: &str,
    from: Sender,
    sent_wall_ns: u64,
    body: &Body,
) -> Result<Vec<u8>, WireError> {
    let e = EnvelopeRef {
        version: SCHEMA_VERSION,
        fleet,
        from,
        sent_wall_ns,
        body,
    };
    postcard::to_stdvec(&e).map_err(|x| WireError::Decode(x.to_string()))
}

/// Decode a payload for fleet `fleet`: version first, then fleet, then the rest; no trailing
/// bytes.
pub fn decode(fleet: &str, bytes: &[u8]) -> Result<Envelope, WireError> {
    let (version, after_version) = postcard::take_from_bytes::<u16>(bytes)
        .map_err(|e| WireError::Decode(format!("version: {e}")))?;
    if version != SCHEMA_VERSION {
        return Err(WireError::Version { got: version });
    }
    // the fleet name follows the version: check it before decoding the body
    let (got, _) = postcard::take_from_bytes::<String>(after_version)
        .map_err(|e| WireError::Decode(format!("fleet: {e}")))?;
    if got != fleet {
        return Err(WireError::Fleet {
            got,
            expected: fleet.to_string(),
        });
    }
    let (env, rest) = postcard::take_from_bytes::<Envelope>(bytes)
        .map_err(|e| WireError::Decode(e.to_string()))?;
    if !rest.is_empty() {
        return Err(WireError::Trailing(rest.len()));
    }
    Ok(env)
}

/// The smallest tick k with `td <= k·dt` (the simulator delivers at the first step whose time
/// has reached the delivery time), at least `min_tick`.
pub fn delivery_tick(td: f64, dt: f64, min_tick: u64) -> u64 {
    if !(td.is_finite() && td > 0.0) {
        return min_tick;
    }
    let mut k = (td / dt).ceil() as u64;
    while k > 0 && td <= (k - 1) as f64 * dt {
        k -= 1;
    }
    while td > k as f64 * dt {
        k += 1;
    }
    k.max(min_tick)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(body: Body) -> Envelope {
        Envelope {
            version: SCHEMA_VERSION,
            fleet: "f".into(),
            from: Sender::Node(2),
            sent_wall_ns: 7,
            body,
        }
    }

    /// A sealed body is the encoded envelope, byte for byte (the borrowed form writes what
    /// the owned one does).
    #[test]
    fn sealing_a_borrowed_body_encodes_the_envelope() {
        let bodies = [
            Body::Ready,
            Body::Stop,
            Body::Op("dock".into()),
            Body::Cmd(CmdMsg {
                tick: 12,
                actuator: WireActuator::Force(Vec3::new(1.0, -2.0, 0.5)),
                reference_eta: Vec3::new(3.0, 4.0, 0.25),
                spec: 2,
                rotation_rad: 0.125,
                sent_to: vec![0, 5, 9],
            }),
        ];
        for body in bodies {
            let sealed = seal_at("f", Sender::Node(2), 7, &body).unwrap();
            assert_eq!(sealed, encode(&env(body.clone())).unwrap(), "{body:?}");
            assert_eq!(decode("f", &sealed).unwrap(), env(body));
        }
    }

    #[test]
    fn round_trip_and_refusals() {
        let e = env(Body::Op("dock".into()));
        let b = encode(&e).unwrap();
        assert_eq!(decode("f", &b).unwrap(), e);
        assert!(matches!(decode("g", &b), Err(WireError::Fleet { .. })));
        let mut v = e.clone();
        v.version = 9;
        assert_eq!(
            decode("f", &encode(&v).unwrap()),
            Err(WireError::Version { got: 9 })
        );
        let mut t = b.clone();
        t.push(0);
        assert_eq!(decode("f", &t), Err(WireError::Trailing(1)));
        for garbage in [&[][..], &[0xff; 3][..], &[1, 0, 1, b'f', 200, 200, 200][..]] {
            assert!(decode("f", garbage).is_err());
        }
        // every prefix of a valid payload is refused, never a panic
        for n in 0..b.len() {
            assert!(decode("f", &b[..n]).is_err());
        }
    }

    #[test]
    fn trace_entries_with_optional_fields_round_trip() {
        use crate::protocol::format::SupervisorKind;
        use crate::protocol::trace::{TraceEvent, TriggerRecord};
        let entry = |condition: Option<String>| TraceEntry {
            t_s: 121.08,
            module: "m1".into(),
            automaton: "docking_moving".into(),
            event: TraceEvent::Ignored {
                state: "Approach".into(),
                trigger: TriggerRecord::Supervisor {
                    event: SupervisorKind::Complete,
                    manoeuvre: "assemble".into(),
                    condition,
                },
            },
        };
        let e = env(Body::Trace(TraceMsg {
            tick: 12108,
            entries: vec![entry(None), entry(Some("PoseErrorBelow".into()))],
            switches: vec![],
        }));
        assert_eq!(decode("f", &encode(&e).unwrap()).unwrap(), e);
    }

    #[test]
    fn keys_parse() {
        assert_eq!(key("fl", "m1", Channel::Cmd), "flotilla/fl/m1/cmd");
        assert_eq!(
            parse_key("fl", &peer_key("fl", "m1", Channel::State, "m2")),
            Some(Key {
                module: "m1",
                channel: Channel::State,
                from: Some("m2")
            })
        );
        assert_eq!(
            parse_key("fl", "flotilla/fl/m1/cmd").map(|k| (k.module, k.channel, k.from)),
            Some(("m1", Channel::Cmd, None))
        );
        // a node-to-node key names its sender; the others do not
        assert_eq!(parse_key("fl", "flotilla/fl/m1/state"), None);
        assert_eq!(parse_key("fl", "flotilla/fl/m1/msg/"), None);
        assert_eq!(parse_key("fl", "flotilla/fl/m1/cmd/m2"), None);
        assert_eq!(parse_key("fl", "flotilla/fl/m1/msg/m2/x"), None);
        assert_eq!(parse_key("fl", "flotilla/other/m1/cmd"), None);
        assert_eq!(parse_key("fl", "flotilla/fl/m1/nope"), None);
        assert!(check_name("m1").is_ok() && check_name("dock-2_b").is_ok());
        for bad in ["", "world", "operator", "a/b", "a*", "é", &"x".repeat(65)] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn delivery_tick_matches_the_simulators_rule() {
        let dt = 0.01;
        for k_send in [0u64, 1, 7, 99, 4199] {
            let t = k_send as f64 * dt;
            for lat in [0.0, 0.1, 0.02, 0.0333] {
                let td = t + lat;
                let k = delivery_tick(td, dt, k_send + 1);
                assert!(td <= k as f64 * dt || k == k_send + 1);
                assert!(k == k_send + 1 || td > (k - 1) as f64 * dt);
            }
        }
    }
}
