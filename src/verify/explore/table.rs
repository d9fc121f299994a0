//! The visited set: an open-addressing table of packed keys, or a bit array (`--bitstate`).

/// Fast hash of a packed key (FxHash-style word mixing).
#[inline]
pub(super) fn hash<const W: usize>(k: &[u64; W]) -> u64 {
    let mut h: u64 = 0x243f_6a88_85a3_08d3;
    for &w in k {
        h = (h.rotate_left(5) ^ w).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    h ^ (h >> 29)
}

/// The visited set: an open-addressing table (linear probing, load ≤ 0.7) holding the packed
/// keys themselves, so that a lookup touches one cache line and no arena. Slots hold the keys
/// bitwise inverted, so that the all-zero slot is empty ([`Packed`] keeps one bit of every key
/// zero, so no inverted key is all zeros) and a fresh table needs no fill: an anonymous
/// mapping is zero already. State ids are only kept
/// (`ids`) when edges are needed: without edges a hit needs no id.
pub(super) struct Table<const W: usize> {
    pub(super) slots: Slots,
    pub(super) n_slots: usize,
    pub(super) ids: Vec<u32>,
    pub(super) with_ids: bool,
    pub(super) bits: u32,
    pub(super) len: usize,
    /// Bitstate mode: the visited set is this bit array (`2^bits` bits, two per state) and
    /// `slots` stays empty.
    pub(super) bitset: Option<Slots>,
}

/// Smallest and largest `--bitstate` (log2 of the bit array's size in bits).
pub const BITSTATE_MIN: u32 = 16;
/// See [`BITSTATE_MIN`]: 2^40 bits are 128 GiB.
pub const BITSTATE_MAX: u32 = 40;

/// `same` marks of a batch: the successor is the expanded state itself / new to the batch.
pub(super) const SELF: u32 = u32::MAX - 1;
pub(super) const UNIQUE: u32 = u32::MAX;

/// Backing memory of the table. Large tables are anonymous mappings advised for transparent
/// huge pages: the probes are random, and with 4 KiB pages each one is also a TLB miss.
pub(super) enum Slots {
    Map(memmap2::MmapMut),
    Vec(Vec<u64>),
}

impl Slots {
    /// All-zero words (a fresh anonymous mapping is zero already: nothing to write, and pages
    /// never touched take no memory).
    pub(super) fn zeroed(words: usize) -> Slots {
        if words * 8 >= 4 << 20
            && let Ok(map) = memmap2::MmapMut::map_anon(words * 8)
        {
            #[cfg(target_os = "linux")]
            let _ = map.advise(memmap2::Advice::HugePage); // a hint; without it, 4 KiB pages
            return Slots::Map(map);
        }
        Slots::Vec(vec![0; words])
    }

    #[inline]
    pub(super) fn get<const W: usize>(&self) -> &[[u64; W]] {
        match self {
            Slots::Map(m) => bytemuck::cast_slice(&m[..]),
            Slots::Vec(v) => bytemuck::cast_slice(v),
        }
    }

    #[inline]
    pub(super) fn get_mut<const W: usize>(&mut self) -> &mut [[u64; W]] {
        match self {
            Slots::Map(m) => bytemuck::cast_slice_mut(&mut m[..]),
            Slots::Vec(v) => bytemuck::cast_slice_mut(v),
        }
    }
}

/// A hint to the CPU to bring the cache line of `x` in; no effect on the program's meaning.
#[inline(always)]
pub(super) fn prefetch<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults and has no architectural effect; the address is that
    // of a live reference.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>((x as *const T).cast::<i8>());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}

/// Successors ahead of the one being inserted whose home slots are prefetched.
pub(super) const PREFETCH_AHEAD: usize = 24;

#[inline]
pub(super) fn is_empty<const W: usize>(k: &[u64; W]) -> bool {
    k.iter().all(|&w| w == 0)
}

impl<const W: usize> Table<W> {
    pub(super) fn new(with_ids: bool) -> Table<W> {
        let bits = 10;
        Table {
            slots: Slots::zeroed(W << bits),
            n_slots: 1 << bits,
            ids: if with_ids { vec![0; 1 << bits] } else { vec![] },
            with_ids,
            bits,
            len: 0,
            bitset: None,
        }
    }

    /// A bitstate table of `2^bits` bits (no ids: no edges).
    pub(super) fn bitstate(bits: u32) -> Table<W> {
        let words = (1usize << bits.max(6)) / 64;
        let set = Slots::zeroed(words);
        Table {
            slots: Slots::Vec(vec![]),
            n_slots: 0,
            ids: vec![],
            with_ids: false,
            bits,
            len: 0,
            bitset: Some(set),
        }
    }

    /// The two bit positions of a state with hash `h` in a bitstate table: two independent
    /// `bits`-bit slices of `h` and of a second mix of it.
    #[inline]
    pub(super) fn bit_positions(&self, h: u64) -> (usize, usize) {
        let b = self.bits;
        let a = h.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - b);
        let h2 = (h ^ (h >> 31)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        let c = (h2 ^ (h2 >> 29)) >> (64 - b);
        (a as usize, c as usize)
    }

    /// Fraction of the bit array's bits that are set (bitstate mode).
    pub(super) fn fill(&self) -> f64 {
        match &self.bitset {
            Some(set) => {
                let words = set.get::<1>();
                let ones: u64 = words.iter().map(|w| u64::from(w[0].count_ones())).sum();
                ones as f64 / (words.len() as f64 * 64.0)
            }
            None => 0.0,
        }
    }

    #[inline]
    pub(super) fn slot(&self, h: u64) -> usize {
        (h.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - self.bits)) as usize
    }

    /// Prefetch the home slot of `h` (issued a few dozen successors ahead of their inserts, so
    /// that the table's cache misses overlap with the work in between).
    #[inline]
    pub(super) fn prefetch(&self, h: u64) {
        if let Some(set) = &self.bitset {
            let (a, b) = self.bit_positions(h);
            let words = set.get::<1>();
            prefetch(&words[a / 64]);
            prefetch(&words[b / 64]);
            return;
        }
        prefetch(&self.slots.get::<W>()[self.slot(h)]);
    }

    /// The id of `k` (hash `h`) if it is stored: its id when the table keeps ids, else 0
    /// (bitstate: 0 if both its bits are set).
    #[inline]
    pub(super) fn find(&self, k: &[u64; W], h: u64) -> Option<u32> {
        if let Some(set) = &self.bitset {
            let (a, b) = self.bit_positions(h);
            let words = set.get::<1>();
            let seen = words[a / 64][0] & (1u64 << (a % 64)) != 0
                && words[b / 64][0] & (1u64 << (b % 64)) != 0;
            return seen.then_some(0);
        }
        let mask = self.n_slots - 1;
        let mut i = self.slot(h);
        let slots = self.slots.get::<W>();
        let nk = k.map(|w| !w);
        loop {
            let e = &slots[i];
            if *e == nk {
                return Some(if self.with_ids { self.ids[i] } else { 0 });
            }
            if e[0] == 0 && is_empty(e) {
                return None;
            }
            i = (i + 1) & mask;
        }
    }

    /// Will the next insert grow the table (and move every slot)?
    #[inline]
    pub(super) fn will_grow(&self) -> bool {
        self.bitset.is_none() && (self.len + 1) * 10 > self.n_slots * 7
    }

    /// Insert `k` with id `id`; returns `None` if it was new, else the slot that holds it
    /// (its id is `ids[slot]`, read later so that those misses overlap too).
    #[inline(always)]
    pub(super) fn insert(&mut self, k: &[u64; W], h: u64, id: u32) -> Option<usize> {
        if self.bitset.is_some() {
            return self.insert_bit(h);
        }
        if self.will_grow() {
            self.grow();
        }
        let mask = self.n_slots - 1;
        let mut i = self.slot(h);
        let slots = self.slots.get_mut::<W>();
        let nk = k.map(|w| !w);
        loop {
            let e = &slots[i & mask];
            if *e == nk {
                return Some(i & mask);
            }
            if e[0] == 0 && is_empty(e) {
                slots[i & mask] = nk;
                if self.with_ids {
                    self.ids[i & mask] = id;
                }
                self.len += 1;
                return None;
            }
            i += 1;
        }
    }

    /// [`Table::insert`] of a bitstate table.
    #[inline(never)]
    pub(super) fn insert_bit(&mut self, h: u64) -> Option<usize> {
        let (a, b) = self.bit_positions(h);
        let words = self.bitset.as_mut()?.get_mut::<1>();
        let (ma, mb) = (1u64 << (a % 64), 1u64 << (b % 64));
        let seen = words[a / 64][0] & ma != 0 && words[b / 64][0] & mb != 0;
        if seen {
            return Some(0);
        }
        words[a / 64][0] |= ma;
        words[b / 64][0] |= mb;
        self.len += 1;
        None
    }

    pub(super) fn grow(&mut self) {
        self.bits += 1;
        self.n_slots = 1 << self.bits;
        let old = std::mem::replace(&mut self.slots, Slots::zeroed(W * self.n_slots));
        let old_ids = std::mem::take(&mut self.ids);
        if self.with_ids {
            self.ids = vec![0; self.n_slots];
        }
        let mask = self.n_slots - 1;
        let bits = self.bits;
        let slots = self.slots.get_mut::<W>();
        for (j, k) in old.get::<W>().iter().enumerate() {
            if is_empty(k) {
                continue;
            }
            let mut i =
                (hash(&k.map(|w| !w)).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - bits)) as usize;
            while !is_empty(&slots[i]) {
                i = (i + 1) & mask;
            }
            slots[i] = *k;
            if self.with_ids {
                self.ids[i] = old_ids[j];
            }
        }
    }

    pub(super) fn bytes(&self) -> usize {
        match &self.bitset {
            Some(set) => set.get::<1>().len() * 8,
            None => self.n_slots * W * 8 + self.ids.len() * 4,
        }
    }
}
