//! The world's zenoh side ([`Link`]): the session, its subscriptions and liveliness token, the
//! measurement publishers.

use std::sync::mpsc;

use zenoh::Wait;
use zenoh::qos::CongestionControl;

use super::WorldOptions;
use crate::distributed::wire::{self, Body, Channel, Sender};
use crate::distributed::{DistError, Identity, Inbound, subscribe, subscribe_lost};

pub(super) type Pub = zenoh::pubsub::Publisher<'static>;

/// The world's zenoh side: the session, its subscriptions, the measurement publishers.
pub(super) struct Link {
    pub(super) session: zenoh::Session,
    pub(super) rx: mpsc::Receiver<Inbound>,
    pub(super) _subscribers: [zenoh::pubsub::Subscriber<()>; 3],
    pub(super) _token: zenoh::liveliness::LivelinessToken,
    pub(super) meas_pubs: Vec<Pub>,
    pub(super) stop_bytes: Vec<u8>,
}

impl Link {
    /// Open the session, subscribe the nodes' commands, traces and liveliness, declare the
    /// world's token and a measurement publisher per module.
    pub(super) fn open(opts: &WorldOptions, names: &[String]) -> Result<Self, DistError> {
        let fleet = opts.fleet.as_str();
        let n = names.len();
        let session = opts.connect.open(Identity {
            fleet,
            name: wire::WORLD,
            modules: names,
        })?;
        let (tx, rx) = mpsc::channel();
        let cmd_key = format!("flotilla/{fleet}/*/cmd");
        let trace_key = format!("flotilla/{fleet}/*/trace");
        let subscribers = [
            subscribe(&session, fleet, &cmd_key, n, tx.clone())?,
            subscribe(&session, fleet, &trace_key, n, tx.clone())?,
            subscribe_lost(&session, fleet, tx.clone())?,
        ];
        let token = session
            .liveliness()
            .declare_token(wire::alive_key(fleet, wire::WORLD))
            .wait()?;
        let meas_pubs: Vec<Pub> = names
            .iter()
            .map(|m| -> Result<Pub, DistError> {
                Ok(session
                    .declare_publisher(wire::key(fleet, m, Channel::Meas))
                    .congestion_control(CongestionControl::Block)
                    .express(true)
                    .wait()?)
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            stop_bytes: wire::seal(fleet, Sender::World, Body::Stop)?,
            session,
            rx,
            _subscribers: subscribers,
            _token: token,
            meas_pubs,
        })
    }
}
