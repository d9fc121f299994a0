//! Local closures: the local states each automaton can reach under every input, and the
//! channel alphabets, computed before the search.

use std::collections::{BTreeSet, HashSet};

use super::*;

/// Most local states a [`Codec`] enumerates.
pub(super) const MAX_CODEC: usize = 1 << 16;
/// Widest raw local state a [`Codec`] maps densely.
pub(super) const CODEC_RAW_BITS: u32 = 20;

/// The local closures: for every automaton, the raw local states its instances reach from
/// their initial state under every spontaneous event and every message code on every inbound
/// channel (closed under the symmetric groups' module swaps for peer variables), made into a
/// [`Codec`] when that narrows the field; and per channel, the codes its sender can put on it,
/// pooled over the channels between the same two automata. Steps that fail here (a value out
/// of its domain) are skipped: the exploration reports them if they are reachable.
pub(super) fn closures(m: &Model, inst: &mut [InstLayout]) -> (Vec<Codec>, Vec<BTreeSet<u16>>) {
    let (mut sets, class_codes) = reach_sets(m, inst);
    close_under_swaps(m, inst, &mut sets);
    close_under_rotations(m, inst, &mut sets);
    let codecs = make_codecs(m, inst, sets);
    let alpha = (0..m.chans.len())
        .map(|c| {
            class_codes
                .get(&chan_class(m, c))
                .cloned()
                .unwrap_or_default()
        })
        .collect();
    (codecs, alpha)
}

/// Per automaton, the raw local states of the closure (`None`: not encodable, or more than
/// [`MAX_CODEC`]).
type Sets = Vec<Option<HashSet<u64>>>;

/// The (sender, receiver) automata of channel `c`: channels between the same two automata
/// share their alphabet.
fn chan_class(m: &Model, c: usize) -> (usize, usize) {
    let (f, t) = m.chans[c];
    (
        m.sys.instances[f as usize].automaton,
        m.sys.instances[t as usize].automaton,
    )
}

/// The local states each automaton reaches from its initial state under every input, and
/// the codes sent per channel class.
fn reach_sets(m: &Model, inst: &[InstLayout]) -> (Sets, HashMap<(usize, usize), BTreeSet<u16>>) {
    let n_aut = m.sys.automata.len();
    let mut sets: Sets = vec![Some(HashSet::new()); n_aut];
    let mut class_codes: HashMap<(usize, usize), BTreeSet<u16>> = HashMap::new();
    let class = |c: usize| chan_class(m, c);
    let mut evs = vec![];
    for (i, l) in inst.iter().enumerate() {
        let aut = m.sys.instances[i].automaton;
        let Some(start) = raw_encode(l, &m.sys.automaton(i).initial_instance()) else {
            sets[aut] = None;
            continue;
        };
        let mut seen: HashSet<u64> = HashSet::from([start]);
        let mut queue = vec![start];
        let mut too_big = false;
        while let Some(raw) = queue.pop() {
            let x = raw_decode(l, raw);
            evs.clear();
            m.sys.automaton(i).spontaneous_events(&x, &mut evs);
            for &c in &m.inbound[i] {
                let from = m.sys.instances[m.chans[c as usize].0 as usize]
                    .binding
                    .module;
                for code in 1..m.decode.len() as u16 {
                    if m.is_copy(code) {
                        continue; // discarded by the filter, never received
                    }
                    if let Some(ev) = m.sys.receive_event(i, from, m.wire(code)) {
                        evs.push(ev);
                    }
                }
            }
            for ev in &evs {
                let step = m.sys.fire(i, &x, ev);
                for (to, w) in m.sys.sends(i, &step.outputs) {
                    if let (Some(j), Ok(code)) = (m.inst_of(to), m.code(w)) {
                        let c = m.chan_idx[i][j];
                        if c != u8::MAX {
                            class_codes
                                .entry(class(c as usize))
                                .or_default()
                                .insert(code);
                        }
                    }
                }
                if let Some(r) = raw_encode(l, &step.next)
                    && seen.insert(r)
                {
                    queue.push(r);
                }
            }
            if seen.len() > MAX_CODEC {
                too_big = true;
                break;
            }
        }
        match (&mut sets[aut], too_big) {
            (Some(s), false) => s.extend(seen),
            (s, _) => *s = None,
        }
    }
    (sets, class_codes)
}

/// Close the sets under swapping two members of a symmetric group in peer variables.
fn close_under_swaps(m: &Model, inst: &[InstLayout], sets: &mut Sets) {
    for (aut, set) in sets.iter_mut().enumerate() {
        let Some(set) = set.as_mut() else { continue };
        let Some(i) = (0..m.n_inst).find(|&i| m.sys.instances[i].automaton == aut) else {
            continue;
        };
        if m.peer_vars[i].is_empty() {
            continue;
        }
        close_under(set, &inst[i], |x, images| {
            for g in &m.groups {
                for (p, &a) in g.iter().enumerate() {
                    for &b in &g[p + 1..] {
                        let ma = m.sys.instances[a as usize].binding.module as i8;
                        let mb = m.sys.instances[b as usize].binding.module as i8;
                        let mut y = *x;
                        for &v in &m.peer_vars[i] {
                            let val = &mut y.vars[v as usize];
                            if *val == ma {
                                *val = mb;
                            } else if *val == mb {
                                *val = ma;
                            }
                        }
                        images.push(y);
                    }
                }
            }
        });
    }
}

/// Close the sets under value symmetry's rotations and resets.
fn close_under_rotations(m: &Model, inst: &[InstLayout], sets: &mut Sets) {
    // Value symmetry: closed under rotating the rotated variables and resetting an
    // outsider's ownerless ones (`values.rs`); rotations and member swaps act on different
    // variables, so the set stays closed under both.
    if let Some(vs) = &m.values {
        for (aut, set) in sets.iter_mut().enumerate() {
            let Some(set) = set.as_mut() else { continue };
            let Some(i) = (0..m.n_inst).find(|&i| m.sys.instances[i].automaton == aut) else {
                continue;
            };
            let rv = &vs.vars[i];
            if rv.is_empty() {
                continue;
            }
            let a = m.sys.automaton(i);
            close_under(set, &inst[i], |x, images| {
                for k in 1..vs.n {
                    let mut y = *x;
                    for &v in rv {
                        y.vars[v as usize] = rot_val(x.vars[v as usize], k, vs.lo, vs.n);
                    }
                    images.push(y);
                }
                if let Some(ov) = vs.owner[i]
                    && x.vars[ov as usize] == crate::protocol::semantics::NOBODY
                {
                    let mut y = *x;
                    for &v in rv {
                        y.vars[v as usize] = a.vars[v as usize].init;
                    }
                    images.push(y);
                }
            });
        }
    }
}

/// A [`Codec`] per automaton whose closure narrows its field, set in the instance layouts.
fn make_codecs(m: &Model, inst: &mut [InstLayout], sets: Sets) -> Vec<Codec> {
    let n_aut = m.sys.automata.len();
    let mut codecs = vec![];
    let mut codec_of: Vec<Option<usize>> = vec![None; n_aut];
    for (aut, set) in sets.into_iter().enumerate() {
        let Some(set) = set else { continue };
        let Some(i) = (0..m.n_inst).find(|&i| m.sys.instances[i].automaton == aut) else {
            continue;
        };
        let width = inst[i].width;
        let fw = bits_for(set.len() as u64);
        if width > CODEC_RAW_BITS || fw >= width {
            continue;
        }
        let mut id_to_raw: Vec<u64> = set.into_iter().collect();
        id_to_raw.sort_unstable();
        let mut raw_to_id = vec![NONE; 1 << width];
        for (k, &r) in id_to_raw.iter().enumerate() {
            raw_to_id[r as usize] = k as u32;
        }
        codec_of[aut] = Some(codecs.len());
        codecs.push(Codec {
            raw_to_id,
            id_to_raw,
        });
    }
    for (i, l) in inst.iter_mut().enumerate() {
        let aut = m.sys.instances[i].automaton;
        if let Some(c) = codec_of[aut] {
            l.codec = Some(c);
            l.fw = bits_for(codecs[c].id_to_raw.len() as u64);
        }
    }
    codecs
}

/// Close `set` (raw local states of the instance layout `l`) under `images`: add every
/// encodable image of every member until nothing new appears (a fixed point). Used for the
/// member swaps of a symmetric group and for value symmetry's rotations.
fn close_under(
    set: &mut HashSet<u64>,
    l: &InstLayout,
    mut images: impl FnMut(&Instance, &mut Vec<Instance>),
) {
    let mut buf = vec![];
    loop {
        let mut add = vec![];
        for &raw in set.iter() {
            buf.clear();
            images(&raw_decode(l, raw), &mut buf);
            for y in &buf {
                if let Some(r) = raw_encode(l, y)
                    && !set.contains(&r)
                {
                    add.push(r);
                }
            }
        }
        if add.is_empty() {
            break;
        }
        set.extend(add);
    }
}
