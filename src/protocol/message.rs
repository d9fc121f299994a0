//! The protocol's messages as the runtime hands them to the network: what an instance sends
//! ([`Outgoing`]) and what crosses the network and the zenoh wire ([`NumberedMessage`]: the
//! automaton's message and its sender's number, for the duplicate filter).

use super::semantics::WireMessage;
use crate::types::ModuleId;

/// A message to send.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outgoing {
    /// Sender module.
    pub from: ModuleId,
    /// Receiver module.
    pub to: ModuleId,
    /// The message.
    pub msg: WireMessage,
    /// The sender's number for it (see [`NumberedMessage`]).
    pub number: u64,
}

impl Outgoing {
    /// What goes on the wire: the message and its number.
    pub fn numbered(&self) -> NumberedMessage {
        NumberedMessage {
            msg: self.msg,
            number: self.number,
        }
    }
}

/// A protocol message as it crosses the network: the automaton's message and the number its
/// sender gave it.
///
/// **The duplicate filter.** Every instance numbers the messages it sends 1, 2, 3, ... (one
/// counter per sender, over all its receivers); a network that duplicates a message delivers
/// both copies with the same number. A receiving instance accepts a message only if its number
/// is greater than the last it accepted from that sender, and discards it otherwise (traced as
/// [`TraceEvent::DuplicateDiscarded`](super::trace::TraceEvent::DuplicateDiscarded)). On a
/// FIFO link this discards exactly the second copies; on a link that reorders, a message
/// overtaken by a later one is discarded too (a loss, which the protocol survives). So whatever
/// the link does, the automaton sees a lossy, non-duplicating, order-preserving channel: the
/// network the checker proves the protocol on with `--duplicate-filter`
/// (docs/model-checking.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NumberedMessage {
    /// The automaton's message.
    pub msg: WireMessage,
    /// The sender's number for it (from 1).
    pub number: u64,
}
