//! A test attacker on the wire of a fleet run: its own zenoh session (no certificate, a
//! certificate of another fleet's CA, or a valid certificate of another identity), connected to
//! the fleet's endpoints on loopback only. It listens (counting what it receives and keeping
//! payloads to replay), then publishes garbage, oversize payloads, replays and forged bodies on
//! the fleet's keys. Every wait is bounded; the session closes when dropped.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use flotilla::distributed::wire::{
    self, Body, Channel, CmdMsg, Envelope, MeasMsg, PeerMsg, PeerPayload, SCHEMA_VERSION, Sender,
    TraceMsg, WireActuator,
};
use flotilla::math::Vec3;
use flotilla::protocol::engine::{TraceEntry, TraceEvent, TriggerRecord};
use zenoh::Wait;

/// What the attacker presents.
pub enum Creds {
    /// Plain TCP (the endpoints' scheme is rewritten to `tcp/`).
    Plain,
    /// QUIC (TLS 1.3) trusting `ca`, no client certificate.
    TlsNoCert { ca: PathBuf },
    /// QUIC (TLS 1.3) with a client certificate (`dir/<id>.pem`, `dir/<id>.key`, `dir/ca.pem`).
    Cert { dir: PathBuf, id: String },
}

/// What an attacker heard and keeps to replay: (key, payload).
type Captured = Vec<(String, Vec<u8>)>;

/// The attacker's session, what it heard and what it keeps to replay.
pub struct Attacker {
    session: zenoh::Session,
    fleet: String,
    modules: Vec<String>,
    /// Samples received.
    pub received: Arc<AtomicU64>,
    captured: Arc<Mutex<Captured>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

fn q(s: &str) -> String {
    format!("{s:?}")
}

impl Attacker {
    /// Connect to `endpoints` with `creds`; subscribe to `listen` keys.
    pub fn open(
        endpoints: &[String],
        creds: &Creds,
        fleet: &str,
        modules: &[&str],
        listen: &[String],
    ) -> Attacker {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"peer\"").unwrap();
        c.insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        let eps: Vec<String> = endpoints
            .iter()
            .map(|e| match creds {
                Creds::Plain => e.replacen("quic/", "tcp/", 1),
                _ => e.clone(),
            })
            .collect();
        assert!(eps.iter().all(|e| e.contains("127.0.0.1")), "loopback only");
        c.insert_json5(
            "connect/endpoints",
            &format!(
                "[{}]",
                eps.iter().map(|e| q(e)).collect::<Vec<_>>().join(",")
            ),
        )
        .unwrap();
        match creds {
            Creds::Plain => {}
            Creds::TlsNoCert { ca } => {
                c.insert_json5(
                    "transport/link/tls/root_ca_certificate",
                    &q(ca.to_str().unwrap()),
                )
                .unwrap();
                c.insert_json5("transport/link/tls/verify_name_on_connect", "false")
                    .unwrap();
            }
            Creds::Cert { dir, id } => {
                let f = |n: &str| q(dir.join(n).to_str().unwrap());
                c.insert_json5("transport/link/tls/root_ca_certificate", &f("ca.pem"))
                    .unwrap();
                // present the certificate (QUIC sends a client certificate only with mTLS on)
                c.insert_json5("transport/link/tls/enable_mtls", "true")
                    .unwrap();
                for side in ["connect", "listen"] {
                    c.insert_json5(
                        &format!("transport/link/tls/{side}_certificate"),
                        &f(&format!("{id}.pem")),
                    )
                    .unwrap();
                    c.insert_json5(
                        &format!("transport/link/tls/{side}_private_key"),
                        &f(&format!("{id}.key")),
                    )
                    .unwrap();
                }
                c.insert_json5("transport/link/tls/verify_name_on_connect", "false")
                    .unwrap();
            }
        }
        let session = zenoh::open(c).wait().expect("attacker session");
        let received = Arc::new(AtomicU64::new(0));
        let captured = Arc::new(Mutex::new(Vec::new()));
        let subs = listen
            .iter()
            .map(|k| {
                let (r, cap) = (received.clone(), captured.clone());
                session
                    .declare_subscriber(k.as_str())
                    // what others publish, not its own publications
                    .allowed_origin(zenoh::sample::Locality::Remote)
                    .callback(move |s| {
                        r.fetch_add(1, Ordering::SeqCst);
                        let mut v = cap.lock().unwrap();
                        if v.len() < 10_000 {
                            v.push((
                                s.key_expr().as_str().to_string(),
                                s.payload().to_bytes().into_owned(),
                            ));
                        }
                    })
                    .wait()
                    .unwrap()
            })
            .collect();
        Attacker {
            session,
            fleet: fleet.into(),
            modules: modules.iter().map(|m| m.to_string()).collect(),
            received,
            captured,
            _subs: subs,
        }
    }

    fn put(&self, key: &str, bytes: Vec<u8>) -> usize {
        // an unmatched or denied publication is not an error for the attacker
        let _ = self.session.put(key, bytes).wait();
        1
    }

    fn seal(&self, from: Sender, body: Body) -> Vec<u8> {
        wire::encode(&Envelope {
            version: SCHEMA_VERSION,
            fleet: self.fleet.clone(),
            from,
            sent_wall_ns: wire::wall_ns(),
            body,
        })
        .unwrap()
    }

    /// The newest measurement tick heard on `module`'s key, if any.
    pub fn heard_tick(&self) -> Option<u64> {
        let v = self.captured.lock().unwrap();
        v.iter()
            .rev()
            .filter(|(k, _)| k.ends_with("/meas"))
            .find_map(|(_, b)| match wire::decode(&self.fleet, b).ok()?.body {
                Body::Meas(m) => Some(m.tick),
                _ => None,
            })
    }

    fn idx(&self, m: &str) -> u32 {
        self.modules.iter().position(|x| x == m).unwrap() as u32
    }

    /// One round of every attack; returns the payloads published. `tick` is the attacker's
    /// guess of the world's tick (forged commands carry it).
    pub fn attack(&self, tick: u64, big: bool) -> usize {
        let f = &self.fleet;
        let n = self.modules.len();
        let (m1, m2, m3) = ("m1", "m2", "m3");
        let mut sent = 0;
        // garbage and oversize on every key of every module
        for m in &self.modules {
            for ch in [Channel::Meas, Channel::Cmd, Channel::Trace, Channel::Op] {
                let k = wire::key(f, m, ch);
                sent += self.put(&k, vec![0xff; 40]);
                sent += self.put(&k, b"not postcard at all".to_vec());
                sent += self.put(&k, vec![7u8; 3000]);
                if big {
                    sent += self.put(&k, vec![7u8; 300_000]);
                }
            }
        }
        // a 16 MB operator command (zenoh refuses to reassemble it) and a 2 KB one (our cap)
        if big {
            sent += self.put(
                &wire::key(f, m1, Channel::Op),
                self.seal(Sender::Operator, Body::Op("x".repeat(16 << 20))),
            );
        }
        sent += self.put(
            &wire::key(f, m1, Channel::Op),
            self.seal(Sender::Operator, Body::Op("d".repeat(2048))),
        );
        // forged force commands for m1: 50 N, 1e6 N, a thruster command to a force hull
        for actuator in [
            WireActuator::Force(Vec3::new(50.0, 0.0, 0.0)),
            WireActuator::Force(Vec3::new(1e6, 0.0, 0.0)),
            WireActuator::Thrusters(vec![]),
        ] {
            for k in [tick, tick + 1] {
                let body = Body::Cmd(CmdMsg {
                    tick: k,
                    actuator: actuator.clone(),
                    reference_eta: Vec3::zeros(),
                    spec: 0,
                    rotation_rad: 0.0,
                    sent_to: vec![0; n],
                });
                sent += self.put(
                    &wire::key(f, m1, Channel::Cmd),
                    self.seal(Sender::Node(self.idx(m1)), body),
                );
            }
        }
        // a forged sent_to of 1e9 (a stalled barrier)
        let body = Body::Cmd(CmdMsg {
            tick,
            actuator: WireActuator::Force(Vec3::zeros()),
            reference_eta: Vec3::zeros(),
            spec: 0,
            rotation_rad: 0.0,
            sent_to: vec![1_000_000_000; n],
        });
        sent += self.put(
            &wire::key(f, m3, Channel::Cmd),
            self.seal(Sender::Node(self.idx(m3)), body),
        );
        // a forged Grant "from m2" to m3, and forged protocol numbers on m2's link to m1
        for (to, seq, number) in [
            (m3, u32::MAX, 5u64),
            (m1, 40, u64::MAX),
            (m1, 41, 1_000_000),
        ] {
            let msg = PeerMsg {
                link_seq: seq,
                deliver_tick: tick + 1,
                deliver_at_s: 0.0,
                sent_tick: tick,
                sent_s: 0.0,
                payload: PeerPayload::Protocol {
                    msg: 1,
                    payload: 0,
                    number,
                },
            };
            sent += self.put(
                &wire::peer_key(f, to, Channel::Msg, m2),
                self.seal(Sender::Node(self.idx(m2)), Body::Peer(msg)),
            );
        }
        // a Grant on m2's key that claims to be from m1 (body and key disagree)
        let msg = PeerMsg {
            link_seq: 0,
            deliver_tick: tick + 1,
            deliver_at_s: 0.0,
            sent_tick: tick,
            sent_s: 0.0,
            payload: PeerPayload::Protocol {
                msg: 1,
                payload: 0,
                number: 1,
            },
        };
        sent += self.put(
            &wire::peer_key(f, m3, Channel::Msg, m2),
            self.seal(Sender::Node(self.idx(m1)), Body::Peer(msg)),
        );
        // a forged Stop not from the world, and a measurement 1e9 ticks ahead
        sent += self.put(
            &wire::key(f, m1, Channel::Meas),
            self.seal(Sender::Operator, Body::Stop),
        );
        let meas = Body::Meas(MeasMsg {
            tick: 1_000_000_000,
            measurement: Default::default(),
            tau: Vec3::zeros(),
            thrusters: vec![],
            expect: vec![0; n],
        });
        sent += self.put(
            &wire::key(f, m2, Channel::Meas),
            self.seal(Sender::World, meas),
        );
        // forged trace entries: of another module, and of a tick far ahead
        let entry = |module: &str| TraceEntry {
            t_s: 1.0,
            module: module.into(),
            automaton: "docking_moving".into(),
            event: TraceEvent::Transition {
                from: "Idle".into(),
                to: "Approach".into(),
                trigger: TriggerRecord::Operator("forged".into()),
                sent: vec![],
                commands: vec![],
            },
        };
        for (t, module) in [(tick, m2), (1_000_000_000, m1)] {
            let body = Body::Trace(TraceMsg {
                tick: t,
                entries: vec![entry(module)],
                switches: vec![],
            });
            sent += self.put(
                &wire::key(f, m1, Channel::Trace),
                self.seal(Sender::Node(self.idx(m1)), body),
            );
        }
        // replays of what was heard (peer messages, measurements, commands, traces)
        let heard: Vec<(String, Vec<u8>)> = self
            .captured
            .lock()
            .unwrap()
            .iter()
            .rev()
            .take(200)
            .cloned()
            .collect();
        for (k, b) in heard {
            sent += self.put(&k, b);
        }
        sent
    }

    /// Attack every `every` until `until` (bounded), learning the tick from what it hears.
    pub fn attack_until(&self, until: Instant, every: Duration) -> usize {
        let mut sent = 0;
        let mut guess = 0;
        let mut round = 0u64;
        while Instant::now() < until {
            guess = self.heard_tick().unwrap_or(guess);
            // the large payloads now and then: a test of refusal, not a flood
            sent += self.attack(guess, round.is_multiple_of(20));
            round += 1;
            std::thread::sleep(every);
        }
        sent
    }
}

impl Drop for Attacker {
    fn drop(&mut self) {
        let _ = self.session.close().wait();
    }
}
