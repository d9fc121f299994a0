//! The node's zenoh side ([`Link`]): the session, its subscriptions and liveliness token, the
//! publishers, and the link sequence numbers of the peer messages it published.

use std::sync::mpsc;
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::qos::CongestionControl;

use super::NodeOptions;
use crate::distributed::wire::{self, Body, Channel, PeerMsg, PeerPayload, Sender};
use crate::distributed::{DistError, Identity, Inbound, StopFlag, subscribe, subscribe_lost};
use crate::network::Delivery;
use crate::onboard::Payload;

pub(super) type Pub = zenoh::pubsub::Publisher<'static>;

pub(super) fn publisher(session: &zenoh::Session, key: String) -> Result<Pub, DistError> {
    Ok(session
        .declare_publisher(key)
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()?)
}

pub(super) fn put(p: &Pub, bytes: impl Into<ZBytes>) -> Result<(), DistError> {
    Ok(p.put(bytes).wait()?)
}

/// The node's zenoh side: the session, its subscriptions and liveliness token, the publishers,
/// and how many peer messages it published to each module (the link sequence).
pub(super) struct Link {
    pub(super) session: zenoh::Session,
    pub(super) rx: mpsc::Receiver<Inbound>,
    pub(super) _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    pub(super) _token: zenoh::liveliness::LivelinessToken,
    pub(super) cmd_pub: Pub,
    pub(super) trace_pub: Pub,
    pub(super) msg_pubs: Vec<Option<Pub>>,
    pub(super) state_pubs: Vec<Option<Pub>>,
    /// Per module: peer messages published to it.
    pub(super) sent_to: Vec<u32>,
    pub(super) fleet: String,
    pub(super) me: usize,
}

impl Link {
    /// Open the session, subscribe this module's keys and the liveliness of the others, declare
    /// this module's token and its publishers (`cmd`, `trace`, a `msg` publisher per other
    /// module if it runs a protocol, a `state` publisher per neighbour).
    pub(super) fn open(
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
    pub(super) fn wait_matched(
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
    pub(super) fn seal(&self, body: Body) -> Result<Vec<u8>, DistError> {
        self.seal_ref(&body)
    }

    /// `body`, borrowed, sealed as this node's.
    pub(super) fn seal_ref(&self, body: &Body) -> Result<Vec<u8>, DistError> {
        Ok(wire::seal_ref(
            &self.fleet,
            Sender::Node(self.me as u32),
            body,
        )?)
    }

    /// Publish the network model's deliveries `sends` (emptied), sent at tick `sent_tick` by
    /// the step of tick `k`, each with its delivery tick and link sequence.
    pub(super) fn publish_sends(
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
                link_seq: self.sent_to[d.to.index()],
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
            if pubs[d.to.index()].is_none() {
                pubs[d.to.index()] = Some(publisher(
                    &self.session,
                    wire::peer_key(&self.fleet, &names[d.to.index()], ch, &names[self.me]),
                )?);
            }
            if let Some(p) = &pubs[d.to.index()] {
                put(
                    p,
                    wire::seal(&self.fleet, Sender::Node(self.me as u32), Body::Peer(msg))?,
                )?;
                self.sent_to[d.to.index()] += 1;
            }
        }
        Ok(())
    }
}
