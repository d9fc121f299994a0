//! The simulated network: per directed link latency, jitter, loss, duplication and partitions,
//! seeded and deterministic.
//!
//! Every message between modules crosses a [`Network`]. The network is generic over the payload
//! so that protocol messages and neighbour state (for coordinated control) can share it.
//!
//! Semantics (per directed link `from → to`):
//! - a message sent at `t` is lost with probability `loss`, and also lost if `t` or its delivery
//!   time falls inside one of the link's `partitions` windows `[start_s, end_s)`;
//! - otherwise it is delivered at `t + latency_s + U(0, jitter_s)`;
//! - with probability `duplication` a second copy is delivered (its own jitter);
//! - with `fifo: true` (the default) a link never reorders: a delivery time is raised to the
//!   previous delivery time on the link if needed, and ties break by send sequence. With
//!   `fifo: false` jitter may reorder messages.
//!
//! Deliveries come out of [`Network::deliver_until`] ordered by (delivery time, send sequence).
//! Each sending module has its own `ChaCha8Rng`, seeded at construction from the network seed
//! and the sender's index and drawn in that sender's send order: what happens to a module's
//! messages does not depend on how the sends of different modules interleave (so a vessel's own
//! process can apply the same model on its send path), and a run is reproducible bit for bit.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::types::ModuleId;

/// A network configuration error (names the offending value).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NetworkError {
    /// A link parameter is out of range or not finite.
    #[error("link {link}: {field} = {value} is invalid ({why})")]
    BadParameter {
        /// The link (`"default"` or `"from -> to"`).
        link: String,
        /// The field.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The admissible range.
        why: &'static str,
    },
    /// A link names a module that does not exist.
    #[error("link names unknown module {0:?}")]
    UnknownModule(String),
    /// A module index is out of range.
    #[error("module index {index} out of range (network has {n} modules)")]
    BadIndex {
        /// The index used.
        index: ModuleId,
        /// Number of modules.
        n: usize,
    },
}

fn default_fifo() -> bool {
    true
}

/// Parameters of one directed link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkSpec {
    /// Fixed transport delay (s), ≥ 0.
    #[serde(default)]
    pub latency_s: f64,
    /// Extra delay drawn uniformly from [0, jitter_s] (s), ≥ 0.
    #[serde(default)]
    pub jitter_s: f64,
    /// Probability that a message is lost (0..1).
    #[serde(default)]
    pub loss: f64,
    /// Probability that a delivered message is delivered twice (0..1).
    #[serde(default)]
    pub duplication: f64,
    /// Time windows `(start_s, end_s)` (s) during which the link drops everything.
    #[serde(default)]
    pub partitions: Vec<(f64, f64)>,
    /// Never reorder messages on this link (default true: the model checker's FIFO semantics).
    #[serde(default = "default_fifo")]
    pub fifo: bool,
}

impl Default for LinkSpec {
    fn default() -> Self {
        Self {
            latency_s: 0.0,
            jitter_s: 0.0,
            loss: 0.0,
            duplication: 0.0,
            partitions: Vec::new(),
            fifo: true,
        }
    }
}

impl LinkSpec {
    /// Check every field; `link` names the link in the error.
    pub fn validate(&self, link: &str) -> Result<(), NetworkError> {
        let bad = |field, value, why| NetworkError::BadParameter {
            link: link.to_string(),
            field,
            value,
            why,
        };
        let nonneg = |field, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(field, v, "finite and >= 0"))
            }
        };
        let prob = |field, v: f64| {
            if v.is_finite() && (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(bad(field, v, "a probability in [0, 1]"))
            }
        };
        nonneg("latency_s", self.latency_s)?;
        nonneg("jitter_s", self.jitter_s)?;
        prob("loss", self.loss)?;
        prob("duplication", self.duplication)?;
        for &(a, b) in &self.partitions {
            nonneg("partitions.start_s", a)?;
            if !(b.is_finite() && b >= a) {
                return Err(bad("partitions.end_s", b, "finite and >= start_s"));
            }
        }
        Ok(())
    }

    fn partitioned(&self, t: f64) -> bool {
        self.partitions.iter().any(|&(a, b)| t >= a && t < b)
    }
}

/// A link override in a scenario file: `from`/`to` are module names.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkOverride {
    /// Sending module name.
    pub from: String,
    /// Receiving module name.
    pub to: String,
    /// Apply to the reverse direction too (default true).
    #[serde(default = "default_fifo")]
    pub both_ways: bool,
    /// The link parameters.
    pub link: LinkSpec,
}

/// The network section of a scenario file: a default link and per-link overrides.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkSpec {
    /// Parameters of every link not overridden.
    #[serde(default)]
    pub default: LinkSpec,
    /// Per-link overrides (later entries win).
    #[serde(default)]
    pub links: Vec<LinkOverride>,
}

/// Why a message was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum DropReason {
    /// Random loss.
    Loss,
    /// The link was partitioned at send or delivery time.
    Partition,
}

/// What happened to a sent message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SendOutcome {
    /// Dropped.
    Dropped(DropReason),
    /// Queued for delivery (`copies` = 1, or 2 when duplicated).
    Queued {
        /// Number of copies queued.
        copies: u8,
    },
}

/// A message coming out of the network.
#[derive(Clone, Debug, PartialEq)]
pub struct Delivery<P> {
    /// Delivery time (s).
    pub t_s: f64,
    /// Send time (s).
    pub sent_s: f64,
    /// Sender.
    pub from: ModuleId,
    /// Receiver.
    pub to: ModuleId,
    /// Global send sequence number (the tie-break).
    pub seq: u64,
    /// True for the second copy of a duplicated message.
    pub duplicate: bool,
    /// The payload.
    pub payload: P,
}

/// Network counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetworkStats {
    /// Messages handed to `send`.
    pub sent: u64,
    /// Messages (or copies) dropped by loss or partition.
    pub dropped: u64,
    /// Extra copies created by duplication.
    pub duplicated: u64,
    /// Copies delivered.
    pub delivered: u64,
}

struct Queued<P> {
    t_s: f64,
    seq: u64,
    d: Delivery<P>,
}

impl<P> PartialEq for Queued<P> {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl<P> Eq for Queued<P> {}
impl<P> PartialOrd for Queued<P> {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl<P> Ord for Queued<P> {
    // Reversed: BinaryHeap is a max-heap, we pop the earliest (time, seq).
    fn cmp(&self, o: &Self) -> Ordering {
        o.t_s
            .total_cmp(&self.t_s)
            .then_with(|| o.seq.cmp(&self.seq))
    }
}

/// The seed of sender `from`'s random stream (SplitMix64 finaliser over the network seed and
/// the index).
pub fn sender_seed(seed: u64, from: ModuleId) -> u64 {
    let mut z = seed
        ^ (from.index() as u64)
            .wrapping_add(1)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seeded simulated network between `n` modules.
pub struct Network<P: Clone> {
    n: usize,
    links: Vec<LinkSpec>,
    last_delivery: Vec<f64>,
    queue: BinaryHeap<Queued<P>>,
    rngs: Vec<ChaCha8Rng>,
    seq: u64,
    stats: NetworkStats,
}

impl<P: Clone> Network<P> {
    /// Every link gets `link`.
    pub fn uniform(n: usize, link: LinkSpec, seed: u64) -> Result<Self, NetworkError> {
        link.validate("default")?;
        Ok(Self {
            n,
            links: vec![link; n * n],
            last_delivery: vec![f64::NEG_INFINITY; n * n],
            queue: BinaryHeap::new(),
            rngs: (0..n)
                .map(|from| ChaCha8Rng::seed_from_u64(sender_seed(seed, ModuleId::new(from))))
                .collect(),
            seq: 0,
            stats: NetworkStats::default(),
        })
    }

    /// Build from a scenario's network section; `modules` are the module names in index order.
    pub fn from_spec(
        spec: &NetworkSpec,
        modules: &[String],
        seed: u64,
    ) -> Result<Self, NetworkError> {
        let mut net = Self::uniform(modules.len(), spec.default.clone(), seed)?;
        let idx = |name: &str| {
            modules
                .iter()
                .position(|m| m == name)
                .ok_or_else(|| NetworkError::UnknownModule(name.to_string()))
        };
        for o in &spec.links {
            let (a, b) = (ModuleId::new(idx(&o.from)?), ModuleId::new(idx(&o.to)?));
            o.link.validate(&format!("{} -> {}", o.from, o.to))?;
            net.set_link(a, b, o.link.clone())?;
            if o.both_ways {
                net.set_link(b, a, o.link.clone())?;
            }
        }
        Ok(net)
    }

    /// Replace the parameters of link `from → to`.
    pub fn set_link(
        &mut self,
        from: ModuleId,
        to: ModuleId,
        link: LinkSpec,
    ) -> Result<(), NetworkError> {
        self.check(from)?;
        self.check(to)?;
        link.validate(&format!("{from} -> {to}"))?;
        self.links[from.index() * self.n + to.index()] = link;
        Ok(())
    }

    fn check(&self, i: ModuleId) -> Result<(), NetworkError> {
        if i.index() < self.n {
            Ok(())
        } else {
            Err(NetworkError::BadIndex {
                index: i,
                n: self.n,
            })
        }
    }

    /// The parameters of link `from → to`.
    pub fn link(&self, from: ModuleId, to: ModuleId) -> Option<&LinkSpec> {
        (from.index() < self.n && to.index() < self.n)
            .then(|| &self.links[from.index() * self.n + to.index()])
    }

    /// Number of modules.
    pub fn modules(&self) -> usize {
        self.n
    }

    /// Counters so far.
    pub fn stats(&self) -> NetworkStats {
        self.stats
    }

    /// Messages in flight.
    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }

    /// Send `payload` from `from` to `to` at time `t_s` (s).
    pub fn send(
        &mut self,
        t_s: f64,
        from: ModuleId,
        to: ModuleId,
        payload: P,
    ) -> Result<SendOutcome, NetworkError> {
        self.check(from)?;
        self.check(to)?;
        self.stats.sent += 1;
        let li = from.index() * self.n + to.index();
        // Draw all random numbers unconditionally, in a fixed order, so that one link's
        // parameters do not shift another link's random stream differently per branch.
        let rng = &mut self.rngs[from.index()];
        let u_loss: f64 = rng.random();
        let u_dup: f64 = rng.random();
        let u_j1: f64 = rng.random();
        let u_j2: f64 = rng.random();
        let link = &self.links[li];
        if link.partitioned(t_s) {
            self.stats.dropped += 1;
            return Ok(SendOutcome::Dropped(DropReason::Partition));
        }
        if u_loss < link.loss {
            self.stats.dropped += 1;
            return Ok(SendOutcome::Dropped(DropReason::Loss));
        }
        let dup = u_dup < link.duplication;
        let (lat, jit, fifo) = (link.latency_s, link.jitter_s, link.fifo);
        let mut copies = 0u8;
        for (k, u) in [u_j1, u_j2].into_iter().enumerate() {
            if k == 1 && !dup {
                break;
            }
            let mut td = t_s + lat + jit * u;
            if fifo {
                td = td.max(self.last_delivery[li]);
                self.last_delivery[li] = td;
            }
            self.seq += 1;
            let seq = self.seq;
            self.queue.push(Queued {
                t_s: td,
                seq,
                d: Delivery {
                    t_s: td,
                    sent_s: t_s,
                    from,
                    to,
                    seq,
                    duplicate: k == 1,
                    payload: payload.clone(),
                },
            });
            copies += 1;
        }
        if dup {
            self.stats.duplicated += 1;
        }
        Ok(SendOutcome::Queued { copies })
    }

    /// Append to `out` every message due at or before `t_s`, in (delivery time, send sequence)
    /// order. Copies arriving while their link is partitioned are dropped (counted).
    pub fn deliver_until(&mut self, t_s: f64, out: &mut Vec<Delivery<P>>) {
        while let Some(top) = self.queue.peek() {
            if top.t_s > t_s {
                break;
            }
            let Some(q) = self.queue.pop() else { break };
            if self.links[q.d.from.index() * self.n + q.d.to.index()].partitioned(q.d.t_s) {
                self.stats.dropped += 1;
                continue;
            }
            self.stats.delivered += 1;
            out.push(q.d);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(i: usize) -> ModuleId {
        ModuleId::new(i)
    }

    fn drain(net: &mut Network<u32>, t: f64) -> Vec<Delivery<u32>> {
        let mut v = Vec::new();
        net.deliver_until(t, &mut v);
        v
    }

    #[test]
    fn loss_rate_matches_probability() {
        let link = LinkSpec {
            loss: 0.3,
            ..LinkSpec::default()
        };
        let mut net = Network::uniform(2, link, 7).unwrap();
        let n = 20_000;
        for i in 0..n {
            net.send(i as f64 * 0.01, m(0), m(1), i).unwrap();
        }
        let got = drain(&mut net, 1e9).len() as f64 / n as f64;
        // Binomial std of the delivered fraction: sqrt(0.3*0.7/20000) = 0.0032; 5 sigma = 0.016.
        assert!((got - 0.7).abs() < 0.016, "delivered fraction {got}");
        let s = net.stats();
        assert_eq!(s.sent, n as u64);
        assert_eq!(s.dropped + s.delivered, n as u64);
    }

    #[test]
    fn latency_and_jitter_bound_delivery_time() {
        let link = LinkSpec {
            latency_s: 0.2,
            jitter_s: 0.1,
            fifo: false,
            ..LinkSpec::default()
        };
        let mut net = Network::uniform(3, link, 1).unwrap();
        for i in 0..1000 {
            net.send(i as f64, m(2), m(0), i).unwrap();
        }
        let d = drain(&mut net, 1e9);
        assert_eq!(d.len(), 1000);
        for x in &d {
            let delay = x.t_s - x.sent_s;
            assert!((0.2..=0.3).contains(&delay), "delay {delay}");
        }
        // Nothing due before the latency has elapsed.
        let mut net2 = Network::uniform(
            2,
            LinkSpec {
                latency_s: 0.5,
                ..LinkSpec::default()
            },
            1,
        )
        .unwrap();
        net2.send(0.0, m(0), m(1), 9).unwrap();
        assert!(drain(&mut net2, 0.49).is_empty());
        assert_eq!(drain(&mut net2, 0.5).len(), 1);
    }

    #[test]
    fn fifo_never_reorders_but_jitter_can() {
        let mk = |fifo| LinkSpec {
            latency_s: 0.0,
            jitter_s: 1.0,
            fifo,
            ..LinkSpec::default()
        };
        for fifo in [true, false] {
            let mut net = Network::uniform(2, mk(fifo), 3).unwrap();
            for i in 0..200u32 {
                net.send(i as f64 * 0.01, m(0), m(1), i).unwrap();
            }
            let d = drain(&mut net, 1e9);
            let in_order = d.windows(2).all(|w| w[0].payload < w[1].payload);
            assert_eq!(in_order, fifo, "fifo={fifo}");
            // Output is sorted by delivery time in both cases.
            assert!(d.windows(2).all(|w| w[0].t_s <= w[1].t_s));
        }
    }

    #[test]
    fn same_seed_same_run_other_seed_differs() {
        let link = LinkSpec {
            latency_s: 0.1,
            jitter_s: 0.05,
            loss: 0.2,
            duplication: 0.1,
            fifo: false,
            ..LinkSpec::default()
        };
        let run = |seed| {
            let mut net = Network::uniform(3, link.clone(), seed).unwrap();
            for i in 0..300u32 {
                net.send(
                    i as f64 * 0.05,
                    m((i % 3) as usize),
                    m(((i + 1) % 3) as usize),
                    i,
                )
                .unwrap();
            }
            drain(&mut net, 1e9)
                .into_iter()
                .map(|d| (d.t_s.to_bits(), d.from, d.to, d.payload, d.duplicate))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(42), run(42));
        assert_ne!(run(42), run(43));
        assert!(
            run(42).iter().any(|x| x.4),
            "some duplicate expected at 10 %"
        );
    }

    #[test]
    fn partition_drops_everything_in_window_only() {
        let spec = NetworkSpec {
            default: LinkSpec::default(),
            links: vec![LinkOverride {
                from: "a".into(),
                to: "b".into(),
                both_ways: false,
                link: LinkSpec {
                    latency_s: 0.5,
                    partitions: vec![(10.0, 20.0)],
                    ..LinkSpec::default()
                },
            }],
        };
        let names = vec!["a".to_string(), "b".to_string()];
        let mut net = Network::from_spec(&spec, &names, 0).unwrap();
        assert_eq!(
            net.send(5.0, m(0), m(1), 1).unwrap(),
            SendOutcome::Queued { copies: 1 }
        );
        assert_eq!(
            net.send(9.7, m(0), m(1), 2).unwrap(),
            SendOutcome::Queued { copies: 1 }
        ); // arrives 10.2
        assert_eq!(
            net.send(15.0, m(0), m(1), 3).unwrap(),
            SendOutcome::Dropped(DropReason::Partition)
        );
        assert_eq!(
            net.send(15.0, m(1), m(0), 4).unwrap(),
            SendOutcome::Queued { copies: 1 }
        ); // reverse ok
        assert_eq!(
            net.send(20.0, m(0), m(1), 5).unwrap(),
            SendOutcome::Queued { copies: 1 }
        );
        let got: Vec<u32> = drain(&mut net, 100.0).iter().map(|d| d.payload).collect();
        assert_eq!(got, vec![1, 4, 5]);
        assert_eq!(net.stats().dropped, 2);
    }

    #[test]
    fn bad_parameters_are_named() {
        let e = Network::<u8>::uniform(
            2,
            LinkSpec {
                loss: 1.5,
                ..LinkSpec::default()
            },
            0,
        )
        .err()
        .unwrap();
        assert!(e.to_string().contains("loss = 1.5"), "{e}");
        let e = Network::<u8>::uniform(
            2,
            LinkSpec {
                latency_s: f64::NAN,
                ..LinkSpec::default()
            },
            0,
        )
        .err()
        .unwrap();
        assert!(e.to_string().contains("latency_s"), "{e}");
        let mut net = Network::<u8>::uniform(2, LinkSpec::default(), 0).unwrap();
        assert!(net.send(0.0, m(0), m(5), 1).is_err());
    }
}
