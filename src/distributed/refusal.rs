//! Refused wire input, counted per reason: every check of [`super::guard`] and [`super::wire`]
//! ends here when it fails. A refusal never ends a run: the payload is dropped, counted
//! (`summary.json`: `distributed.refused` for the world, `distributed.nodes[].refused` per
//! node, `distributed.refused_total` over all), and the first few of each process are logged.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::wire::WireError;

/// Why a payload was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// A key that is not one of this fleet's.
    ForeignKey,
    /// A module name that is not in the scenario.
    UnknownModule,
    /// Larger than its key's cap ([`super::wire::max_payload`]).
    Oversize,
    /// Not a payload of this schema (garbage, truncated, trailing bytes).
    Undecodable,
    /// Another schema version.
    Version,
    /// Another fleet's payload.
    Fleet,
    /// The envelope's `from` does not agree with the key it came on.
    SenderMismatch,
    /// A body that does not belong on its key (e.g. a `Stop` not from the world).
    UnexpectedBody,
    /// A list of the wrong length (`sent_to`, `expect`) or an operator command too long.
    WrongLength,
    /// Force or moment beyond the vessel's limits, thrust beyond a thruster's, non-finite.
    ImplausibleCommand,
    /// An actuator command of the wrong kind for the hull (force vs thrusters, thruster count).
    ActuatorKind,
    /// `sent_to` counts that go down, count messages to oneself, or grow faster than a node
    /// can publish.
    SentTo,
    /// A tick beyond what the clock allows (measurement, command or trace from the future).
    FutureTick,
    /// A peer message whose per-link sequence is outside the receiver's window.
    LinkWindow,
    /// A protocol message number more than the window above the last accepted.
    NumberWindow,
    /// A payload already received (same link sequence, same tick, older operator stamp).
    Replay,
}

impl Reason {
    /// The reason for a decoding failure.
    pub fn of(e: &WireError) -> Reason {
        match e {
            WireError::Version { .. } => Reason::Version,
            WireError::Fleet { .. } => Reason::Fleet,
            WireError::Decode(_) | WireError::Trailing(_) => Reason::Undecodable,
            WireError::Misaddressed(_) => Reason::UnexpectedBody,
        }
    }
}

/// Refusal counts of one process, per reason.
#[derive(Clone, Debug, Default)]
pub struct Refusals {
    counts: BTreeMap<Reason, u64>,
    total: u64,
}

/// Longest detail printed for one refusal (characters): a 16 MB payload is never printed.
const MAX_DETAIL: usize = 160;

impl Refusals {
    /// Count a refusal by `who` of a payload on `key`, and log the first ten and then every
    /// thousandth.
    pub fn refuse(&mut self, who: &str, key: &str, reason: Reason, detail: &dyn std::fmt::Display) {
        *self.counts.entry(reason).or_default() += 1;
        self.total += 1;
        if self.total <= 10 || self.total.is_multiple_of(1000) {
            let mut d = detail.to_string();
            if d.len() > MAX_DETAIL {
                let cut = (0..=MAX_DETAIL)
                    .rev()
                    .find(|&i| d.is_char_boundary(i))
                    .unwrap_or(0);
                d.truncate(cut);
                d.push('…');
            }
            let k: String = key.chars().take(MAX_DETAIL).collect();
            eprintln!(
                "{who}: refused payload on {k}: {reason:?}: {d} ({} refused so far)",
                self.total
            );
        }
    }

    /// Refusals so far.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Counts per reason.
    pub fn counts(&self) -> &BTreeMap<Reason, u64> {
        &self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_per_reason_and_long_details_are_cut() {
        let mut r = Refusals::default();
        let huge = "x".repeat(1 << 20);
        r.refuse("t", "k", Reason::Oversize, &huge);
        r.refuse("t", "k", Reason::Oversize, &"é".repeat(200));
        r.refuse("t", "k", Reason::Replay, &"again");
        assert_eq!(r.total(), 3);
        assert_eq!(r.counts()[&Reason::Oversize], 2);
        assert_eq!(r.counts()[&Reason::Replay], 1);
        let json = serde_json::to_string(r.counts()).unwrap();
        assert_eq!(json, r#"{"oversize":2,"replay":1}"#);
    }
}
