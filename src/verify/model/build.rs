//! What [`Model::new`] derives from the system: limits, who may send to whom, the channels
//! and the message codes.

use super::*;

pub(in crate::verify) fn dom_values(d: &Dom, n_modules: usize) -> (i8, u16, bool) {
    match d {
        Dom::Bool => (0, 2, false),
        Dom::Range(lo, hi) => (*lo, (*hi as i16 - *lo as i16 + 1) as u16, false),
        Dom::Enum(s) => (0, s.len().max(1) as u16, false),
        Dom::Peer(_) => (-1, n_modules as u16 + 1, true),
    }
}

/// Refuse a system or network the packed state cannot hold.
pub(super) fn check_limits(sys: &System, net: &NetOptions) -> Result<(), VerifyError> {
    let n = sys.instances.len();
    if n == 0 || n > MAX_INST {
        return Err(VerifyError::Limit(Limit::Instances(n)));
    }
    if net.capacity == 0 || net.capacity > MAX_CAP {
        return Err(VerifyError::Limit(Limit::Capacity(net.capacity)));
    }
    if net.duplicate_filter && !net.duplicating {
        return Err(VerifyError::Limit(Limit::DuplicateFilterNeedsDuplicating));
    }
    for i in 0..n {
        let a = sys.automaton(i);
        if a.timers.len() > 16 || a.vars.len() > 8 || a.states.len() > 64 {
            return Err(VerifyError::Limit(Limit::Automaton(a.name.clone())));
        }
    }
    Ok(())
}

/// The may-send relation between instances, `can[from][to]` (fixpoint: `Sender` answers
/// whoever may send to us).
pub(super) fn may_send(
    sys: &System,
    inst_of_module: &[u8; MAX_SYSTEM_MODULES],
) -> Vec<[bool; MAX_INST]> {
    let n = sys.instances.len();
    let mut can = vec![[false; MAX_INST]; n];
    loop {
        let mut changed = false;
        for i in 0..n {
            let a = sys.automaton(i);
            let b = &sys.instances[i].binding;
            for t in &a.transitions {
                for act in &t.actions {
                    let Act::Send { to, .. } = act else { continue };
                    let mut dests: Vec<u8> = vec![];
                    match *to {
                        DestC::Peer(s) => dests.push(b.peers[s.index()]),
                        DestC::Role(r) => dests.extend(b.recipients(r)),
                        DestC::Var(v) => {
                            if let Dom::Peer(r) = a.vars[v.index()].dom {
                                dests.extend(b.recipients(r));
                            }
                        }
                        DestC::Sender => {
                            for (j, row) in can.iter().enumerate() {
                                if row[i] {
                                    dests.push(sys.instances[j].binding.module);
                                }
                            }
                        }
                    }
                    for m in dests {
                        let j = inst_of_module[m as usize];
                        if j != u8::MAX && j as usize != i && !can[i][j as usize] {
                            can[i][j as usize] = true;
                            changed = true;
                        }
                    }
                }
            }
        }
        if !changed {
            return can;
        }
    }
}

/// Channels of the may-send relation `can`, ordered by receiver then sender: the channels
/// (from, to), the channel index of each pair (`u8::MAX`: none) and each instance's inbound
/// channels.
#[allow(clippy::type_complexity)]
pub(super) fn channels(
    can: &[[bool; MAX_INST]],
) -> Result<(Vec<(u8, u8)>, Vec<[u8; MAX_INST]>, Vec<Vec<u8>>), VerifyError> {
    let n = can.len();
    let mut chans = vec![];
    let mut chan_idx = vec![[u8::MAX; MAX_INST]; n];
    let mut inbound = vec![vec![]; n];
    for to in 0..n {
        for (from, row) in can.iter().enumerate() {
            if row[to] {
                if chans.len() >= MAX_CH {
                    return Err(VerifyError::Limit(Limit::Channels));
                }
                chan_idx[from][to] = chans.len() as u8;
                inbound[to].push(chans.len() as u8);
                chans.push((from as u8, to as u8));
            }
        }
    }
    Ok((chans, chan_idx, inbound))
}

/// Message codes: per global message its first code, lowest payload, number of payload
/// values and whether the payload is a peer; and the wire message of each code (code 0: an
/// empty slot).
#[allow(clippy::type_complexity)]
pub(super) fn message_codes(sys: &System) -> (Vec<(u16, i8, u16, bool)>, Vec<WireMessage>) {
    let nm = sys.modules.len();
    let mut msg_codes = vec![];
    let mut decode = vec![WireMessage { msg: 0, payload: 0 }]; // code 0 = empty
    for (g, name) in sys.messages.iter().enumerate() {
        let mut lo = 0i8;
        let mut cnt = 1u16;
        let mut peer = false;
        let mut first = true;
        for a in &sys.automata {
            if let Some((_, Some(d))) = a.messages.iter().find(|m| &m.0 == name) {
                let (l, c, p) = dom_values(d, nm);
                let hi = l as i16 + c as i16 - 1;
                if first {
                    (lo, cnt, peer) = (l, c, p);
                    first = false;
                } else {
                    let nlo = lo.min(l);
                    let nhi = (lo as i16 + cnt as i16 - 1).max(hi);
                    lo = nlo;
                    cnt = (nhi - nlo as i16 + 1) as u16;
                    peer |= p;
                }
            }
        }
        msg_codes.push((decode.len() as u16, lo, cnt, peer));
        for k in 0..cnt {
            decode.push(WireMessage {
                msg: g as u16,
                payload: (lo as i16 + k as i16) as i8,
            });
        }
    }
    (msg_codes, decode)
}
