//! Memoised local moves: every (instance, local state, event) stepped once through the
//! automaton semantics, and successor generation as field surgery on packed keys.

use super::*;

/// What one step does, memoised per (instance, local state, event).
#[derive(Clone, Copy, Debug)]
pub(super) struct Move {
    /// Next local state (field value).
    pub(super) next: u64,
    /// Transition fired (`u16::MAX`: ignored).
    pub(super) transition: u16,
    /// Sends: `sends[start..start + n]`.
    pub(super) send_start: u32,
    pub(super) nsend: u8,
}

/// A resolved send: channel (or [`NO_RECEIVER`]) and message code (channel-local).
#[derive(Clone, Copy, Debug)]
pub(super) struct SendT {
    pub(super) ch: u8,
    pub(super) code: u16,
}

/// Memoised moves of one local state.
#[derive(Clone, Copy, Debug)]
pub(super) struct Entry {
    pub(super) spont_start: u32,
    pub(super) spont_len: u16,
    /// Base index into `InstTables::recv` (`n_inbound * n_codes` slots).
    pub(super) recv_base: u32,
}

#[derive(Clone, Debug, Default)]
pub(super) struct InstTables {
    /// Local state → entry (dense, when the local field is narrow).
    pub(super) dense: Vec<u32>,
    /// Local state → entry (wide local fields).
    pub(super) sparse: HashMap<u64, u32>,
    pub(super) entries: Vec<Entry>,
    /// Per entry, inbound channel and code: move index (`NONE`: not computed yet).
    pub(super) recv: Vec<u32>,
}

impl Packed {
    /// The memoised entry of instance `i` in local state `loc`.
    #[inline]
    pub(super) fn entry(&mut self, m: &Model, i: usize, loc: u64) -> Result<Entry, VerifyError> {
        let t = &self.tables[i];
        if let Some(&known) = t.dense.get(loc as usize)
            && known != NONE
        {
            return Ok(t.entries[known as usize]);
        }
        self.entry_slow(m, i, loc)
    }

    /// [`Packed::entry`] off the dense table's hits (kept out of line).
    #[inline(never)]
    fn entry_slow(&mut self, m: &Model, i: usize, loc: u64) -> Result<Entry, VerifyError> {
        let t = &self.tables[i];
        let known = if t.dense.is_empty() {
            t.sparse.get(&loc).copied().unwrap_or(NONE)
        } else {
            t.dense[loc as usize]
        };
        if known != NONE {
            return Ok(t.entries[known as usize]);
        }
        let inst = self.decode_local(i, self.raw_of(i, loc));
        let a = m.sys.automaton(i);
        self.evs.clear();
        a.spontaneous_events(&inst, &mut self.evs);
        let spont_start = self.spont.len() as u32;
        let evs = std::mem::take(&mut self.evs);
        if self.values.is_some() {
            let none = m.sys.fire(i, &inst, &Event::Timeout(TimerId(0)));
            self.check_values(m, i, &inst, None, &none, Some(&evs))?;
        }
        for ev in &evs {
            let step = m.sys.fire(i, &inst, ev);
            self.check_values(m, i, &inst, Some((ev, None)), &step, None)?;
            if step.transition.is_none() && step.next == inst {
                continue;
            }
            let mv = self.make_move(m, i, step.transition, &step.next, &step.outputs)?;
            self.spont.push(mv);
        }
        self.evs = evs;
        let spont_len = (self.spont.len() as u32 - spont_start) as u16;
        let t = &mut self.tables[i];
        let n_in = m.inbound[i].len();
        let e = Entry {
            spont_start,
            spont_len,
            recv_base: t.recv.len() as u32,
        };
        t.recv
            .extend(std::iter::repeat_n(NONE, n_in * self.n_codes));
        let id = t.entries.len() as u32;
        t.entries.push(e);
        if t.dense.is_empty() {
            t.sparse.insert(loc, id);
        } else {
            t.dense[loc as usize] = id;
        }
        Ok(e)
    }

    /// The memoised move of instance `i` (entry `e`, local state `loc`) receiving `code` on
    /// its `k`-th inbound channel.
    pub(super) fn recv_move(
        &mut self,
        m: &Model,
        i: usize,
        e: Entry,
        loc: u64,
        k: usize,
        code: u16,
    ) -> Result<u32, VerifyError> {
        let slot = e.recv_base as usize + k * self.n_codes + code as usize;
        let known = self.tables[i].recv[slot];
        if known != NONE {
            return Ok(known);
        }
        let c = m.inbound[i][k];
        let from = m.sys.instances[m.chans[c as usize].0 as usize]
            .binding
            .module;
        let mv = match m.sys.receive_event(i, from, m.wire(code)) {
            None => {
                let inst = self.decode_local(i, self.raw_of(i, loc));
                self.make_move(m, i, None, &inst, &Default::default())?
            }
            Some(ev) => {
                let inst = self.decode_local(i, self.raw_of(i, loc));
                let step = m.sys.fire(i, &inst, &ev);
                self.check_values(m, i, &inst, Some((&ev, Some((from, code)))), &step, None)?;
                self.make_move(m, i, step.transition, &step.next, &step.outputs)?
            }
        };
        self.tables[i].recv[slot] = mv;
        Ok(mv)
    }

    pub(super) fn make_move(
        &mut self,
        m: &Model,
        i: usize,
        transition: Option<u16>,
        next: &Instance,
        outputs: &crate::protocol::semantics::ActionOutputs,
    ) -> Result<u32, VerifyError> {
        let send_start = self.sends.len() as u32;
        let (to_local, sends) = (&self.to_local, &mut self.sends);
        m.for_each_send(i, outputs, |to, code| {
            let ch = m.channel_to(i, to)?.unwrap_or(NO_RECEIVER);
            let code = if ch == NO_RECEIVER {
                code
            } else {
                match to_local[ch as usize].get(code as usize) {
                    Some(&l) if l != 0 => l,
                    _ => {
                        return Err(VerifyError::Internal(Internal::Alphabet {
                            code,
                            channel: ch as usize,
                        }));
                    }
                }
            };
            sends.push(SendT { ch, code });
            Ok(())
        })?;
        let mv = Move {
            next: self.field_value(i, next)?,
            transition: transition.unwrap_or(u16::MAX),
            send_start,
            nsend: (self.sends.len() as u32 - send_start) as u8,
        };
        self.moves.push(mv);
        Ok(self.moves.len() as u32 - 1)
    }

    /// Successors of `key`, in the order of [`Model::successors`]; `out` receives each one
    /// (network outcomes included). Marks fired transitions in [`Packed::fired`].
    pub fn successors<const W: usize>(
        &mut self,
        m: &Model,
        key: &[u64; W],
        out: &mut Vec<([u64; W], u8)>,
    ) -> Result<(), VerifyError> {
        for i in 0..m.n_inst {
            let f = self.inst[i].field;
            let loc = f.get(key);
            let e = self.entry(m, i, loc)?;
            let aut = m.sys.instances[i].automaton;
            for s in 0..e.spont_len as usize {
                let mv = self.moves[self.spont[e.spont_start as usize + s] as usize];
                let mut k1 = *key;
                f.set(&mut k1, mv.next);
                self.emit(m, i, aut, &k1, &mv, out)?;
            }
            for k in 0..m.inbound[i].len() {
                let c = m.inbound[i][k] as usize;
                let cf = self.ch[c];
                let v = cf.get(key);
                if v == 0 {
                    continue;
                }
                let (head, rest) = self.chan_codecs[c].pop(v);
                let code = self.alpha[c][head as usize];
                let mut k1 = *key;
                cf.set(&mut k1, rest);
                if m.is_copy(code) {
                    // The duplicate filter discards the copy; nothing else changes.
                    out.push((k1, i as u8));
                    continue;
                }
                let mi = self.recv_move(m, i, e, loc, k, code)?;
                let mv = self.moves[mi as usize];
                f.set(&mut k1, mv.next);
                self.emit(m, i, aut, &k1, &mv, out)?;
            }
        }
        Ok(())
    }

    #[inline(always)]
    pub(super) fn emit<const W: usize>(
        &mut self,
        m: &Model,
        inst: usize,
        aut: usize,
        k1: &[u64; W],
        mv: &Move,
        out: &mut Vec<([u64; W], u8)>,
    ) -> Result<(), VerifyError> {
        if mv.transition != u16::MAX {
            self.fired[aut][mv.transition as usize] = true;
        }
        let n = mv.nsend as usize;
        if n == 0 {
            out.push((*k1, inst as u8));
            return Ok(());
        }
        // Outcome digits: 0 queued, then lost (lossy), then duplicated (duplicating).
        let lost = if m.net.lossy { 1 } else { usize::MAX };
        let dup = match (m.net.lossy, m.net.duplicating) {
            (_, false) => usize::MAX,
            (true, true) => 2,
            (false, true) => 1,
        };
        let r = 1 + usize::from(m.net.lossy) + usize::from(m.net.duplicating);
        let combos = r.saturating_pow(n as u32);
        if combos > MAX_COMBOS {
            return Err(VerifyError::Limit(Limit::NetworkOutcomes(combos)));
        }
        let cap = m.net.capacity as u32;
        let sends = &self.sends[mv.send_start as usize..mv.send_start as usize + n];
        // Outcome digits of the sends, least significant first (combo = Σ digit_s · r^s),
        // counted up odometer-style instead of divided out of `combo`.
        let mut digits = [0u8; super::super::model::MAX_SENDS];
        for _ in 0..combos {
            let mut k2 = *k1;
            for (s, &d) in sends.iter().zip(&digits) {
                let choice = d as usize;
                if s.ch == NO_RECEIVER || choice == lost {
                    continue;
                }
                let f = self.ch[s.ch as usize];
                let mut v = f.get(&k2);
                let q = &self.chan_codecs[s.ch as usize];
                let len = q.len(v);
                if len >= cap {
                    continue; // overflow: dropped
                }
                let code = s.code as u64;
                v = q.push(v, code);
                if choice == dup && len + 2 <= cap {
                    // The second copy: with the duplicate filter, the channel's copy code.
                    let second = match m.copy_code() {
                        Some(c) => self.to_local[s.ch as usize][c as usize] as u64,
                        None => code,
                    };
                    v = q.push(v, second);
                }
                f.set(&mut k2, v);
            }
            out.push((k2, inst as u8));
            for d in digits[..n].iter_mut() {
                *d += 1;
                if (*d as usize) < r {
                    break;
                }
                *d = 0;
            }
        }
        Ok(())
    }
}

impl Packed {
    /// Partial-order reduction: the instance whose steps at `key` form an ample set (the
    /// conditions of [`super::super::por`]: every inbound channel non-empty, every step
    /// invisible for `atoms`, every send fitting with room to spare), the one with the fewest
    /// steps if several do; `None`: expand fully.
    pub(crate) fn ample<const W: usize>(
        &mut self,
        m: &Model,
        key: &[u64; W],
        atoms: &super::super::por::PorAtoms,
    ) -> Result<Option<u8>, VerifyError> {
        let copies: u32 = if m.net.duplicating { 2 } else { 1 };
        let mut best: Option<(usize, u8)> = None;
        let mut moves: Vec<u32> = Vec::with_capacity(8);
        'inst: for i in 0..m.n_inst {
            let n_in = m.inbound[i].len();
            if n_in == 0 {
                continue;
            }
            for &c in &m.inbound[i] {
                if self.ch[c as usize].get(key) == 0 {
                    continue 'inst;
                }
            }
            let f = self.inst[i].field;
            let loc = f.get(key);
            let e = self.entry(m, i, loc)?;
            moves.clear();
            for s in 0..e.spont_len as usize {
                moves.push(self.spont[e.spont_start as usize + s]);
            }
            for k in 0..n_in {
                let c = m.inbound[i][k] as usize;
                let v = self.ch[c].get(key);
                let (head, _) = self.chan_codecs[c].pop(v);
                let code = self.alpha[c][head as usize];
                if m.is_copy(code) {
                    // Discarding a copy (duplicate filter) changes no local state and sends
                    // nothing: invisible, and it commutes as any receipt does (por.rs).
                    continue;
                }
                moves.push(self.recv_move(m, i, e, loc, k, code)?);
            }
            if best.is_some_and(|(n, _)| n <= moves.len()) {
                continue;
            }
            let here = self.decode_local(i, self.raw_of(i, loc));
            for &mi in &moves {
                let mv = self.moves[mi as usize];
                if mv.next != loc {
                    let next = self.decode_local(i, self.raw_of(i, mv.next));
                    if !atoms.same(i, &here, &next) {
                        continue 'inst;
                    }
                }
                let sends = &self.sends[mv.send_start as usize..][..mv.nsend as usize];
                for s in sends {
                    if s.ch == NO_RECEIVER {
                        continue;
                    }
                    let n = sends.iter().filter(|t| t.ch == s.ch).count() as u32;
                    let len = self.chan_codecs[s.ch as usize].len(self.ch[s.ch as usize].get(key));
                    if len + copies * n > self.cap {
                        continue 'inst;
                    }
                }
            }
            best = Some((moves.len(), i as u8));
        }
        Ok(best.map(|(_, i)| i))
    }
}

impl Packed {
    /// The instances' local fields of `key`, concatenated into one word (`None` if they take
    /// more than 64 bits): what every property that reads local states only depends on.
    #[inline]
    pub(crate) fn local_signature<const W: usize>(&self, key: &[u64; W]) -> Option<u64> {
        let mut sig = 0u64;
        let mut bits = 0u32;
        for l in &self.inst {
            if l.fw == 0 {
                continue;
            }
            if bits + l.fw > 64 {
                return None;
            }
            sig |= l.field.get(key) << bits;
            bits += l.fw;
        }
        Some(sig)
    }
}
