//! The checker's transition system: instances + bounded FIFO channels, message codes,
//! successor enumeration with labels, and the symmetric groups (canonicalisation itself works on
//! packed keys, in `packed/symmetry/`).
//!
//! Semantics (see `docs/model-checking.md`):
//! - a global step is one instance reacting to one event: a spontaneous event (a running
//!   timer's time-out, or a supervisor / operator / condition trigger of its current state), or
//!   the message at the head of one of its inbound channels (consumed even when ignored);
//! - the step's sends are appended to the per ordered pair FIFO channel; each send is, as a
//!   nondeterministic choice, queued, lost (`lossy`) or queued twice (`duplicating`);
//! - a send into a full channel is dropped (`Overflow`), in lossless mode too: capacity is the
//!   buffer of a real link, and blocking the sender would add deadlocks that a real link does
//!   not have;
//! - with the duplicate filter (`NetOptions::duplicate_filter`), the second copy of a
//!   duplicated send is queued as the content-less code [`Model::copy_code`], and the receiver
//!   has one more step whenever a copy heads one of its inbound channels: it pops the copy
//!   and changes nothing else ([`Cause::Discard`]).

mod build;
mod successors;
mod symmetry;

pub(in crate::verify) use build::dom_values;
use build::{channels, check_limits, may_send, message_codes};

use crate::protocol::semantics::{
    Act, DestC, Dom, Event, Instance, MAX_SYSTEM_MODULES, MsgId, Output, System, WireMessage,
};

use super::VerifyError;
use super::error::{Internal, Limit};

/// Maximum instances in a checked system.
pub const MAX_INST: usize = 8;
/// Maximum channels.
pub const MAX_CH: usize = 16;
/// Maximum channel capacity.
pub const MAX_CAP: usize = 4;
/// Maximum sends (after broadcast expansion) of one step.
pub const MAX_SENDS: usize = 16;
/// Maximum nondeterministic network outcomes of one step.
const MAX_COMBOS: usize = 4096;

/// One FIFO channel: message codes (1-based, see [`Model::code`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Chan {
    /// Number of queued messages.
    pub len: u8,
    /// Queued codes, head first.
    pub items: [u16; MAX_CAP],
}

/// An unpacked global state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct State {
    /// Instance states (only the first `n_inst` are used).
    pub inst: [Instance; MAX_INST],
    /// Channels (only the first `n_ch` are used).
    pub ch: [Chan; MAX_CH],
}

/// What happened to one send.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Fate {
    /// Appended to the channel.
    Queued,
    /// Lost by the network.
    Lost,
    /// Appended twice (the network duplicated it).
    Duplicated,
    /// Dropped: the channel was full.
    Overflow,
    /// Dropped: no instance runs on the receiving module.
    NoReceiver,
}

/// What caused a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cause {
    /// A spontaneous event.
    Spont(Event),
    /// The head of channel `ch`, code `code`, was consumed.
    Recv {
        /// Channel.
        ch: u8,
        /// Message code.
        code: u16,
    },
    /// The head of channel `ch` was a duplicate copy and the receiver's duplicate filter
    /// discarded it (`--duplicate-filter`): nothing else changed.
    Discard {
        /// Channel.
        ch: u8,
    },
}

/// A labelled step.
#[derive(Clone, Copy, Debug)]
pub struct Label {
    /// Moving instance.
    pub inst: u8,
    /// Trigger.
    pub cause: Cause,
    /// Transition fired (None: ignored).
    pub transition: Option<u16>,
    /// Number of sends.
    pub nsend: u8,
    /// Sends: (receiving module, code, fate).
    pub sends: [(u8, u16, Fate); MAX_SENDS],
}

/// Network options of the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NetOptions {
    /// Channel capacity (messages per ordered pair).
    pub capacity: usize,
    /// A send may be lost.
    pub lossy: bool,
    /// A send may be duplicated.
    pub duplicating: bool,
    /// The receivers' duplicate filter (`--duplicate-filter`, needs `duplicating`): the
    /// second copy of a duplicated send is queued as a content-less copy, which its receiver
    /// discards.
    pub duplicate_filter: bool,
}

/// The transition system.
#[derive(Clone, Debug)]
pub struct Model {
    /// The bound automata.
    pub sys: System,
    /// Number of instances.
    pub n_inst: usize,
    /// Channels as (from instance, to instance).
    pub chans: Vec<(u8, u8)>,
    /// `chan_idx[from][to]` (u8::MAX: none).
    pub(super) chan_idx: Vec<[u8; MAX_INST]>,
    /// Inbound channels per instance.
    pub(super) inbound: Vec<Vec<u8>>,
    /// Instance of each module (u8::MAX: none).
    pub(super) inst_of_module: [u8; MAX_SYSTEM_MODULES],
    /// Network options.
    pub net: NetOptions,
    /// Per global message: (first code, lowest payload, number of payload values, payload is a
    /// module identity).
    pub(super) msg_codes: Vec<(u16, i8, u16, bool)>,
    /// Code → wire message.
    pub(super) decode: Vec<WireMessage>,
    /// Symmetric groups of instances (each sorted ascending), when symmetry is on.
    pub groups: Vec<Vec<u8>>,
    /// Per instance, variable indices whose domain is a module identity.
    pub(super) peer_vars: Vec<Vec<u8>>,
    /// Per group member: its channels to, then from, instances outside its group.
    pub(super) key_chans: Vec<(Vec<u8>, Vec<u8>)>,
    /// Per group: (outsider instance, peer variable) pairs that may name a member.
    pub(super) outsider_refs: Vec<Vec<(u8, u8)>>,
    /// Value symmetry (`--value-symmetry`, [`Model::value_symmetry`]): which variables and
    /// payloads rotate (`None`: off).
    pub values: Option<ValueSym>,
    /// The code of a duplicate copy (`--duplicate-filter`; `u16::MAX`: off), one past the
    /// message codes: no content, never handed to an automaton ([`Model::copy_code`]).
    pub(super) copy: u16,
}

/// What value symmetry rotates (`flotilla check --value-symmetry`; the argument and the
/// checks are in `packed/values.rs`): the values `lo .. lo + n` of one `Range` domain, per
/// member of the symmetric group independently: every variable of the members with that
/// domain, the payloads of that domain on the member's channels, and each outsider's
/// variables of that domain while the outsider's owner variable names the member.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ValueSym {
    /// Lowest value of the rotated domain.
    pub lo: i8,
    /// Number of values (≥ 2).
    pub n: u8,
    /// Per instance: its rotated variables (members: every variable of the domain; an
    /// outsider: its variables of the domain, which belong to the member its owner variable
    /// names, and are reset to their initial values while it names nobody).
    pub vars: Vec<Vec<u8>>,
    /// Per instance: the peer variable that names the owner of an outsider's rotated
    /// variables (`None` for members and for outsiders without rotated variables).
    pub owner: Vec<Option<u8>>,
    /// Per global message: does its payload rotate (its payload domain is the rotated one)?
    pub msgs: Vec<bool>,
}

/// The wire message behind [`Model::copy_code`]: a message id no system has (receiving it
/// yields no event), never shown as a message.
const COPY_WIRE: WireMessage = WireMessage {
    msg: u16::MAX,
    payload: 0,
};

impl Model {
    /// Build the model of `sys` (every module must run an instance or be a silent receiver).
    pub fn new(sys: System, net: NetOptions, symmetry: bool) -> Result<Model, VerifyError> {
        let n = sys.instances.len();
        check_limits(&sys, &net)?;
        let mut inst_of_module = [u8::MAX; MAX_SYSTEM_MODULES];
        for (i, b) in sys.instances.iter().enumerate() {
            inst_of_module[b.binding.module as usize] = i as u8;
        }
        let can = may_send(&sys, &inst_of_module);
        let (chans, chan_idx, inbound) = channels(&can)?;
        let (msg_codes, mut decode) = message_codes(&sys);
        // The duplicate copy: one code past the messages, with a wire message no automaton
        // knows (docs/model-checking.md, "The system that is checked").
        let copy = if net.duplicate_filter {
            decode.push(COPY_WIRE);
            (decode.len() - 1) as u16
        } else {
            u16::MAX
        };
        let peer_vars: Vec<Vec<u8>> = (0..n)
            .map(|i| {
                sys.automaton(i)
                    .vars
                    .iter()
                    .enumerate()
                    .filter(|v| matches!(v.1.dom, Dom::Peer(_)))
                    .map(|v| v.0 as u8)
                    .collect()
            })
            .collect();
        let mut m = Model {
            sys,
            n_inst: n,
            chans,
            chan_idx,
            inbound,
            inst_of_module,
            net,
            msg_codes,
            decode,
            groups: vec![],
            peer_vars,
            key_chans: vec![],
            outsider_refs: vec![],
            values: None,
            copy,
        };
        if symmetry {
            m.add_symmetry();
        }
        Ok(m)
    }

    /// The code of a duplicate copy in the channels (`--duplicate-filter`; `None`: the filter
    /// is off). It has no content: what matters about a copy is that it takes a slot and
    /// that its receiver discards it, never what it copies.
    pub fn copy_code(&self) -> Option<u16> {
        (self.copy != u16::MAX).then_some(self.copy)
    }

    /// Is `code` a duplicate copy (`--duplicate-filter`)?
    #[inline]
    pub fn is_copy(&self, code: u16) -> bool {
        code == self.copy
    }

    /// Message code of a wire message.
    pub fn code(&self, w: WireMessage) -> Result<u16, VerifyError> {
        let (base, lo, cnt, _) = *self
            .msg_codes
            .get(w.msg as usize)
            .ok_or(VerifyError::Internal(Internal::MessageId(w.msg)))?;
        let k = w.payload as i16 - lo as i16;
        if k < 0 || k >= cnt as i16 {
            return Err(VerifyError::Internal(Internal::Payload {
                message: self.sys.messages[w.msg as usize].clone(),
                payload: w.payload,
            }));
        }
        Ok(base + k as u16)
    }

    /// Wire message of a code.
    pub fn wire(&self, code: u16) -> WireMessage {
        self.decode[code as usize]
    }

    /// Instance running on module `m`, if any.
    pub fn inst_of(&self, m: u8) -> Option<usize> {
        let i = *self.inst_of_module.get(m as usize)?;
        (i != u8::MAX).then_some(i as usize)
    }

    /// The initial state.
    pub fn initial(&self) -> State {
        let mut s = State {
            inst: [Instance::default(); MAX_INST],
            ch: [Chan::default(); MAX_CH],
        };
        for (i, x) in self.sys.initial().into_iter().enumerate() {
            s.inst[i] = x;
        }
        s
    }

    /// Are all channels empty?
    pub fn channels_empty(&self, s: &State) -> bool {
        s.ch[..self.chans.len()].iter().all(|c| c.len == 0)
    }

    /// Every instance in a home state (an automaton without home states: its initial state),
    /// and every channel empty.
    pub fn is_home(&self, s: &State) -> bool {
        self.channels_empty(s)
            && (0..self.n_inst).all(|i| {
                let a = self.sys.automaton(i);
                let st = s.inst[i].state;
                if a.home_states.iter().any(|&h| h) {
                    a.home_states[st.index()]
                } else {
                    st == a.initial
                }
            })
    }

    /// Every instance in a final or home state and every channel empty (a state allowed to
    /// have no successor).
    pub fn is_final(&self, s: &State) -> bool {
        self.channels_empty(s)
            && (0..self.n_inst).all(|i| {
                let a = self.sys.automaton(i);
                let st = s.inst[i].state.index();
                a.final_states[st] || a.home_states[st]
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::{CheckOptions, prepare};

    fn model(k: usize, symmetry: bool) -> Model {
        let o = CheckOptions {
            paths: vec!["automata/docking".into()],
            movers: k,
            capacity: 2,
            symmetry,
            ..CheckOptions::default()
        };
        prepare(&o).unwrap().model
    }

    #[test]
    fn channels_follow_the_sends() {
        let m = model(2, false);
        // Each mover talks to the platform and back; the movers never talk to each other.
        assert_eq!(m.chans.len(), 4);
        let st = m
            .sys
            .instance_of_module(crate::types::ModuleId::new(2))
            .unwrap() as u8;
        assert!(m.chans.iter().all(|&(f, t)| (f == st) != (t == st)));
        assert_eq!(m.inbound[st as usize].len(), 2);
    }
}
