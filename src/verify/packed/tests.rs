//! Tests of the packed fast path against the label-producing model.

use super::*;
use crate::verify::model::{Cause, Label};
use crate::verify::{CheckOptions, prepare};

fn model(k: usize, capacity: usize, symmetry: bool) -> Model {
    let o = CheckOptions {
        paths: vec!["automata/docking".into()],
        movers: k,
        capacity,
        lossy: true,
        duplicating: true,
        symmetry,
        ..CheckOptions::default()
    };
    prepare(&o).unwrap().model
}

fn key(p: &Packed, m: &Model, s: &State) -> [u64; 2] {
    let mut k = [0u64; 2];
    p.encode(m, s, &mut k[..p.words]).unwrap();
    k
}

/// Walk the state space depth first from the initial state until more than `limit` distinct
/// states are seen, checking at every state that its packed key decodes to it and that the
/// fast path's successors are the model's ([`Model::successors`]), key for key, in order.
/// `visit` sees every state walked, `label` every labelled successor. Returns the states seen.
fn assert_fast_path_agrees(
    m: &Model,
    limit: usize,
    mut visit: impl FnMut(&State),
    mut label: impl FnMut(&Label, &State, &State),
) -> usize {
    let mut p = Packed::new(m).unwrap();
    assert!(p.words <= 2, "{} bits", p.bits);
    let mut frontier = vec![m.initial()];
    let mut seen = std::collections::HashSet::new();
    let (mut evs, mut fast, mut slow) = (vec![], vec![], vec![]);
    let mut st = m.initial();
    while let Some(s) = frontier.pop() {
        if seen.len() > limit {
            break;
        }
        let k = key(&p, m, &s);
        p.decode(m, &k[..p.words], &mut st);
        assert_eq!(st, s);
        visit(&s);
        slow.clear();
        m.successors(&s, &mut evs, |l, s2| {
            label(l, &s, s2);
            slow.push(*s2)
        })
        .unwrap();
        fast.clear();
        p.successors(m, &k, &mut fast).unwrap();
        assert_eq!(slow.len(), fast.len());
        for (a, (b, _)) in slow.iter().zip(&fast) {
            assert_eq!(&key(&p, m, a), b);
            if seen.insert(*b) {
                frontier.push(*a);
            }
        }
    }
    seen.len()
}

/// The one-word form of the flat layout gives the same sort keys, canonical forms and
/// moved-successor forms and orbit sizes as the flat layout on words (K = 3 and K = 4 at
/// capacity 1, K = 2 at capacity 2: one-word keys).
#[test]
fn one_word_and_lean_paths_agree() {
    for (k, cap) in [(3, 1), (2, 2), (4, 1)] {
        let m = model(k, cap, true);
        let p = Packed::new(&m).unwrap();
        assert_eq!(p.words, 1);
        let l = p.groups[0].lean.clone().expect("lean path");
        assert!(l.one.is_some(), "one-word path");
        let mut words = p.clone();
        if let Some(l) = words.groups[0].lean.as_mut() {
            l.one = None;
        }
        let mut q = p.clone();
        let mut frontier = vec![key(&p, &m, &m.initial())];
        let mut seen = std::collections::HashSet::new();
        let mut succ = vec![];
        let (mut sorted, mut moved_succ) = (0, 0);
        while let Some(x) = frontier.pop() {
            if seen.len() > 3000 {
                break;
            }
            let mut perm = IDENTITY;
            perm[..k].reverse();
            let mut y = x;
            p.apply_perm_general(&m, &mut y[..1], &perm);
            let lw = words.groups[0].lean.clone().unwrap();
            assert_eq!(p.lean_keys(&l, &y[..1]), words.lean_keys(&lw, &y[..1]));
            let (mut a, mut b) = (y, y);
            p.canon(&m, &mut a[..1]);
            words.canon(&m, &mut b[..1]);
            assert_eq!(a, b);
            sorted += usize::from(a != y);
            let mut c = x;
            p.canon(&m, &mut c[..1]);
            let (ctx_o, ctx_w) = (p.moved_context(&c[..1]), words.moved_context(&c[..1]));
            assert_eq!(ctx_o, ctx_w);
            assert_eq!(
                p.orbit_size_ctx(&m, &c[..1], ctx_o.as_ref()),
                words.orbit_size(&m, &c[..1])
            );
            succ.clear();
            q.successors(&m, &c, &mut succ).unwrap();
            for &(s2, mover) in &succ {
                let (mut a, mut b) = (s2, s2);
                p.canon_moved(&m, &mut a[..1], ctx_o.as_ref(), mover);
                words.canon_moved(&m, &mut b[..1], ctx_w.as_ref(), mover);
                assert_eq!(a, b);
                moved_succ += usize::from(a != s2);
                if seen.insert(s2) {
                    frontier.push(s2);
                }
            }
        }
        assert!(
            sorted > 100 && moved_succ > 100,
            "{k} {cap}: {sorted} {moved_succ}"
        );
    }
}

/// The fast path agrees with the label-producing one ([`Model::successors`]), successor
/// by successor, over the first few thousand states of a lossy, duplicating K = 3 run.
#[test]
fn agrees_with_the_model_successors() {
    let m = model(3, 2, false);
    assert!(assert_fast_path_agrees(&m, 3000, |_| {}, |_, _, _| {}) > 3000);
}

/// Every permutation of the movers of a state has the same canonical form, and the orbit
/// size is the number of distinct permuted states (K = 3, capacity 2, lossy).
#[test]
fn canon_is_a_canonical_form() {
    let m = model(3, 2, true);
    let mut p = Packed::new(&m).unwrap();
    let perms: [[u8; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut frontier = vec![key(&p, &m, &m.initial())];
    let mut seen = std::collections::HashSet::new();
    let mut succ = vec![];
    let mut orbit_sizes = std::collections::BTreeSet::new();
    while let Some(k) = frontier.pop() {
        if seen.len() > 2000 {
            break;
        }
        let mut c = k;
        p.canon(&m, &mut c[..p.words]);
        let mut images = std::collections::HashSet::new();
        for q in &perms {
            let mut perm = IDENTITY;
            perm[..3].copy_from_slice(q);
            let mut t = k;
            p.apply_perm(&m, &mut t[..p.words], &perm);
            images.insert(t);
            p.canon(&m, &mut t[..p.words]);
            assert_eq!(t, c);
        }
        let n = p.orbit_size(&m, &c[..p.words]).unwrap();
        assert_eq!(n, images.len() as u64);
        orbit_sizes.insert(n);
        succ.clear();
        p.successors(&m, &k, &mut succ).unwrap();
        let ctx = p.moved_context(&c[..p.words]);
        for &(s2, _) in &succ {
            if seen.insert(s2) {
                frontier.push(s2);
            }
        }
        // Successors of the canonical state: the fast path agrees with the full one.
        succ.clear();
        p.successors(&m, &c, &mut succ).unwrap();
        for &(s2, mover) in &succ {
            let (mut a, mut b) = (s2, s2);
            p.canon(&m, &mut a[..p.words]);
            p.canon_moved(&m, &mut b[..p.words], ctx.as_ref(), mover);
            assert_eq!(a, b);
        }
    }
    assert_eq!(orbit_sizes.into_iter().collect::<Vec<_>>(), vec![1, 3, 6]);
}

/// Channel contents as one number: every queue up to the capacity round-trips, the
/// numbers are dense, and two 10-code slots take 7 bits.
#[test]
fn channel_contents_round_trip() {
    for cap in 1..=MAX_CAP {
        for a in [1u64, 2, 3, 8, 10] {
            let q = ChanCodec::new(a, cap);
            let mut seen = std::collections::BTreeSet::new();
            // Every queue of length ≤ cap over 1..=a, built by pushes.
            let mut frontier = vec![(0u64, vec![])];
            while let Some((v, items)) = frontier.pop() {
                assert!(seen.insert(v), "a={a} cap={cap}: {items:?} collides");
                assert_eq!(q.len(v) as usize, items.len());
                let (mut w, mut back) = (v, vec![]);
                while w != 0 {
                    let (h, r) = q.pop(w);
                    back.push(h);
                    w = r;
                }
                assert_eq!(back, items);
                if items.len() < cap {
                    for c in 1..=a {
                        let mut next = items.clone();
                        next.push(c);
                        frontier.push((q.push(v, c), next));
                    }
                }
            }
            let total = seen.len() as u64;
            assert_eq!(*seen.last().unwrap(), total - 1, "dense");
            assert_eq!(q.bits, bits_for(total).max(1));
        }
    }
    assert_eq!(ChanCodec::new(10, 2).bits, 7);
    assert_eq!(ChanCodec::new(10, 1).bits, 4);
}

/// The group fast path of a permutation agrees with the general one.
#[test]
fn group_permutation_agrees_with_the_general_one() {
    let m = model(3, 2, true);
    let p = Packed::new(&m).unwrap();
    let [g] = p.groups.as_slice() else {
        panic!("one group expected");
    };
    assert!(g.fast_perm);
    let mut q = p.clone();
    let mut frontier = vec![key(&p, &m, &m.initial())];
    let mut seen = std::collections::HashSet::new();
    let mut succ = vec![];
    let mut moved = 0;
    while let Some(k) = frontier.pop() {
        if seen.len() > 2000 {
            break;
        }
        for perm3 in [[0u8, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]] {
            let mut perm = IDENTITY;
            perm[..3].copy_from_slice(&perm3);
            let (mut a, mut b) = (k, k);
            p.apply_perm_group(g, &mut a[..p.words], &perm);
            p.apply_perm_general(&m, &mut b[..p.words], &perm);
            assert_eq!(a, b);
            moved += usize::from(a != k);
        }
        succ.clear();
        q.successors(&m, &k, &mut succ).unwrap();
        for &(s2, _) in &succ {
            if seen.insert(s2) {
                frontier.push(s2);
            }
        }
    }
    assert!(moved > 500, "{moved}");
}

#[test]
fn canon_sorts_movers_and_remaps_identities() {
    let m = model(2, 2, true);
    let p = Packed::new(&m).unwrap();
    assert_eq!(m.groups, vec![vec![0u8, 1]]);
    let st = m
        .sys
        .instance_of_module(crate::types::ModuleId::new(2))
        .unwrap();
    let blocked = m.sys.automaton(st).var_id("blocked_for").unwrap().index();
    // moving1 (module 0) in Approach, moving2 in Indep, station Blocked for moving1 (its
    // lease running).
    let a = m.sys.automaton(st);
    let mut s = m.initial();
    s.inst[0].state = StateId(2);
    s.inst[st].state = a.state_id("Blocked").unwrap();
    s.inst[st].running = a.timer_id("lease_t").unwrap().bit();
    s.inst[st].vars[blocked] = 0;
    let mut k = key(&p, &m, &s);
    p.canon(&m, &mut k[..p.words]);
    let mut c = m.initial();
    p.decode(&m, &k[..p.words], &mut c);
    // Sorted: the Indep mover comes first; the block follows moving1 to slot 1.
    assert_eq!((c.inst[0].state, c.inst[1].state), (StateId(0), StateId(2)));
    assert_eq!(c.inst[st].vars[blocked], 1);
    let mut k2 = k;
    p.canon(&m, &mut k2[..p.words]);
    assert_eq!(k2, k);
    assert_eq!(p.orbit_size(&m, &k[..p.words]), Some(2));
    let k0 = key(&p, &m, &m.initial());
    assert_eq!(p.orbit_size(&m, &k0[..p.words]), Some(1));
}

/// The flat (lean) layout gives the same sort keys, canonical forms and moved-successor
/// canonical forms as the general path, over the first few thousand states of a lossy,
/// duplicating K = 3 run at capacity 2 (permuted keys included, so that the sort moves).
#[test]
fn lean_and_general_paths_agree() {
    let m = model(3, 2, true);
    let p = Packed::new(&m).unwrap();
    let l = p.groups[0]
        .lean
        .clone()
        .expect("the docking movers take the lean path");
    let mut general = p.clone();
    general.groups[0].lean = None;
    let mut q = p.clone();
    let mut frontier = vec![key(&p, &m, &m.initial())];
    let mut seen = std::collections::HashSet::new();
    let mut succ = vec![];
    let (mut sorted, mut moved_succ) = (0, 0);
    let w = p.words;
    while let Some(k) = frontier.pop() {
        if seen.len() > 3000 {
            break;
        }
        for perm3 in [[0u8, 1, 2], [0, 2, 1], [1, 2, 0], [2, 1, 0]] {
            let mut perm = IDENTITY;
            perm[..3].copy_from_slice(&perm3);
            let mut x = k;
            general.apply_perm_general(&m, &mut x[..w], &perm);
            assert_eq!(
                p.lean_keys(&l, &x[..w])[..3],
                general.member_keys1(&general.groups[0], &x[..w])[..3]
            );
            let (mut a, mut b) = (x, x);
            p.canon(&m, &mut a[..w]);
            general.canon(&m, &mut b[..w]);
            assert_eq!(a, b);
            sorted += usize::from(a != x);
        }
        let mut c = k;
        general.canon(&m, &mut c[..w]);
        let (ctx_l, ctx_g) = (p.moved_context(&c[..w]), general.moved_context(&c[..w]));
        assert_eq!(ctx_l, ctx_g);
        succ.clear();
        q.successors(&m, &c, &mut succ).unwrap();
        for &(s2, mover) in &succ {
            let (mut a, mut b) = (s2, s2);
            p.canon_moved(&m, &mut a[..w], ctx_l.as_ref(), mover);
            general.canon_moved(&m, &mut b[..w], ctx_g.as_ref(), mover);
            assert_eq!(a, b);
            moved_succ += usize::from(a != s2);
            if seen.insert(s2) {
                frontier.push(s2);
            }
        }
    }
    assert!(sorted > 500 && moved_succ > 500, "{sorted} {moved_succ}");
}

fn model_filtered(k: usize, symmetry: bool, value_symmetry: bool) -> Model {
    let o = CheckOptions {
        paths: vec!["automata/docking".into()],
        movers: k,
        capacity: 2,
        lossy: true,
        duplicating: true,
        duplicate_filter: true,
        symmetry,
        value_symmetry,
        ..CheckOptions::default()
    };
    prepare(&o).unwrap().model
}

/// With the duplicate filter (`--duplicate-filter`) the fast path still agrees with the
/// label-producing one, successor by successor (K = 3, capacity 2, lossy, duplicating): the
/// second copy of a duplicated send is the content-less copy code, and its receiver's only
/// step on it is the discard, which changes nothing but the channel.
#[test]
fn duplicate_filter_agrees_with_the_model_successors() {
    let m = model_filtered(3, false, false);
    let copy = m.copy_code().expect("the filter is on");
    let (mut copies, mut discards) = (0usize, 0usize);
    let visit = |s: &State| {
        for (c, q) in s.ch[..m.chans.len()].iter().enumerate() {
            for (x, &code) in q.items[..q.len as usize].iter().enumerate() {
                if code == copy {
                    copies += 1;
                    // A copy is queued directly behind a copy of what it duplicates, or
                    // behind nothing once that was received.
                    assert!(x == 0 || q.items[x - 1] != copy, "channel {c}: {q:?}");
                }
            }
        }
    };
    let label = |l: &Label, s: &State, s2: &State| {
        if let Cause::Discard { ch } = l.cause {
            discards += 1;
            assert_eq!(s.ch[ch as usize].items[0], copy);
            assert_eq!(s2.inst, s.inst);
            assert_eq!(l.nsend, 0);
            assert!(l.transition.is_none());
        }
    };
    assert!(assert_fast_path_agrees(&m, 5000, visit, label) > 5000);
    assert!(
        copies > 100 && discards > 100,
        "{copies} copies, {discards} discards"
    );
}

/// With the duplicate filter, symmetry and value symmetry: every permutation of the movers
/// has the same canonical form, and the moved-member shortcut agrees with the full one, over
/// the first few thousand states of K = 3 at capacity 2 (copies included: the copy code is
/// fixed by permutations and rotations).
#[test]
fn duplicate_copies_under_symmetry_and_value_symmetry() {
    for vs in [false, true] {
        let m = model_filtered(3, true, vs);
        let copy = m.copy_code().unwrap();
        let mut p = Packed::new(&m).unwrap();
        let q = p.clone();
        let w = p.words;
        let mut frontier = vec![key(&p, &m, &m.initial())];
        let mut seen = std::collections::HashSet::new();
        let mut succ = vec![];
        let mut st = m.initial();
        let mut with_copy = 0usize;
        while let Some(k) = frontier.pop() {
            if seen.len() > 3000 {
                break;
            }
            let mut c = k;
            q.canon(&m, &mut c[..w]);
            for perm3 in [[0u8, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]] {
                let mut perm = IDENTITY;
                perm[..3].copy_from_slice(&perm3);
                let mut t = k;
                q.apply_perm(&m, &mut t[..w], &perm);
                q.canon(&m, &mut t[..w]);
                assert_eq!(t, c, "value symmetry {vs}");
            }
            q.decode(&m, &c[..w], &mut st);
            if st.ch[..m.chans.len()]
                .iter()
                .any(|ch| ch.items[..ch.len as usize].contains(&copy))
            {
                with_copy += 1;
            }
            let ctx = q.moved_context(&c[..w]);
            succ.clear();
            p.successors(&m, &c, &mut succ).unwrap();
            for &(s2, mover) in &succ {
                let (mut a, mut b) = (s2, s2);
                q.canon(&m, &mut a[..w]);
                q.canon_moved(&m, &mut b[..w], ctx.as_ref(), mover);
                assert_eq!(a, b, "value symmetry {vs}");
                if seen.insert(a) {
                    frontier.push(a);
                }
            }
        }
        assert!(with_copy > 100, "value symmetry {vs}: {with_copy}");
    }
}
