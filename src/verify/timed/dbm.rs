//! Difference-bound matrices (DBMs): the zones of the timed check.
//!
//! A zone over clocks `x_1 … x_n` (and the reference clock `x_0 = 0`) is a conjunction of
//! bounds `x_i − x_j ≺ c` with `≺ ∈ {<, ≤}` and integer `c` (in the check's time unit). The
//! matrix entry `(i, j)` holds that bound, encoded as in UPPAAL's DBM library: `2c + 1` for
//! `≤ c`, `2c` for `< c`, [`INF`] for no bound; then the tighter bound is the smaller
//! integer, and adding two bounds is adding the constants and and-ing the `≤` bits.
//!
//! Every operation keeps the matrix canonical (shortest-path closed, Floyd–Warshall after a
//! batch of changes, the O(n²) incremental closure after one constraint): canonical matrices
//! make inclusion an entry-wise comparison and equal zones equal matrices, which the search
//! hashes. [`Dbm::extrapolate`] is the maximal-constant extrapolation `Extra_M` (Behrmann,
//! Bouyer, Larsen, Pelánek 2006), which keeps the zone graph finite and is exact for
//! reachability of diagonal-free timed automata (every guard here is `x ~ c`).
//!
//! Why not a crate: `clock-zones` (0.4) and `clock-dbm` (0.1) have a fixed number of clocks
//! per matrix and no clock copy; the search stores only the *active* clocks of a state (a
//! running timer, a message in flight, a running manoeuvre: a few of the up to 63) and
//! renames the clocks of a FIFO channel's slots when its head is delivered, so it needs
//! [`Dbm::project`] / [`Dbm::expand`] and [`Dbm::copy_clock`].

/// No bound.
pub const INF: i32 = i32::MAX;
/// `≤ 0`.
pub const LE_ZERO: i32 = 1;

/// The bound `≤ c`.
#[inline]
pub fn le(c: i32) -> i32 {
    (c << 1) | 1
}

/// The bound `< c`.
#[inline]
pub fn lt(c: i32) -> i32 {
    c << 1
}

/// The constant of a bound (not [`INF`]).
#[inline]
pub fn constant(b: i32) -> i32 {
    b >> 1
}

/// Is the bound non-strict (`≤`)?
#[inline]
pub fn is_le(b: i32) -> bool {
    b & 1 == 1
}

/// The sum of two bounds.
#[inline]
pub fn add(a: i32, b: i32) -> i32 {
    if a == INF || b == INF {
        INF
    } else {
        ((constant(a) + constant(b)) << 1) | (a & b & 1)
    }
}

/// A zone over `dim − 1` clocks, canonical or empty.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Dbm {
    dim: usize,
    m: Vec<i32>,
    empty: bool,
}

impl Dbm {
    /// Every clock zero.
    pub fn zero(clocks: usize) -> Dbm {
        let dim = clocks + 1;
        Dbm {
            dim,
            m: vec![LE_ZERO; dim * dim],
            empty: false,
        }
    }

    /// Make the zone empty.
    pub fn make_empty(&mut self) {
        self.empty = true;
    }

    /// Number of clocks (the reference clock not counted).
    pub fn clocks(&self) -> usize {
        self.dim - 1
    }

    /// Is the zone empty?
    pub fn is_empty(&self) -> bool {
        self.empty
    }

    /// The bound on `x_i − x_j`.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> i32 {
        self.m[i * self.dim + j]
    }

    #[inline]
    fn set(&mut self, i: usize, j: usize, b: i32) {
        self.m[i * self.dim + j] = b;
    }

    /// The raw matrix (row-major), for hashing and storage.
    pub fn raw(&self) -> &[i32] {
        &self.m
    }

    /// Full shortest-path closure; marks the zone empty on a negative cycle.
    pub fn close(&mut self) {
        let n = self.dim;
        for k in 0..n {
            for i in 0..n {
                let ik = self.m[i * n + k];
                if ik == INF {
                    continue;
                }
                for j in 0..n {
                    let s = add(ik, self.m[k * n + j]);
                    if s < self.m[i * n + j] {
                        self.m[i * n + j] = s;
                    }
                }
            }
        }
        if (0..n).any(|i| self.m[i * n + i] < LE_ZERO) {
            self.empty = true;
        }
    }

    /// Intersect with `x_i − x_j ≺ b` (canonical in, canonical out).
    pub fn constrain(&mut self, i: usize, j: usize, b: i32) {
        if self.empty || b >= self.get(i, j) {
            return;
        }
        if add(b, self.get(j, i)) < LE_ZERO {
            self.empty = true;
            return;
        }
        self.set(i, j, b);
        let n = self.dim;
        for k in 0..n {
            let ki = self.m[k * n + i];
            if ki == INF {
                continue;
            }
            let kib = add(ki, b);
            for l in 0..n {
                let s = add(kib, self.m[j * n + l]);
                if s < self.m[k * n + l] {
                    self.m[k * n + l] = s;
                }
            }
        }
    }

    /// Let time pass: remove every upper bound.
    pub fn up(&mut self) {
        for i in 1..self.dim {
            self.set(i, 0, INF);
        }
    }

    /// Time predecessors: remove every lower bound (canonical afterwards).
    pub fn down(&mut self) {
        let n = self.dim;
        for j in 1..n {
            let mut b = LE_ZERO;
            for i in 1..n {
                b = b.min(self.get(i, j));
            }
            self.set(0, j, b);
        }
    }

    /// `x := 0`.
    pub fn reset(&mut self, x: usize) {
        for j in 0..self.dim {
            let (a, b) = (self.get(0, j), self.get(j, 0));
            self.set(x, j, a);
            self.set(j, x, b);
        }
        self.set(x, x, LE_ZERO);
    }

    /// Forget `x` (any value ≥ 0).
    pub fn free(&mut self, x: usize) {
        for j in 0..self.dim {
            if j != x {
                self.set(x, j, INF);
                let b = self.get(j, 0);
                self.set(j, x, b);
            }
        }
        self.set(0, x, LE_ZERO);
        self.set(x, x, LE_ZERO);
    }

    /// `dst := src`.
    pub fn copy_clock(&mut self, dst: usize, src: usize) {
        if dst == src {
            return;
        }
        for j in 0..self.dim {
            if j != dst {
                let (a, b) = (self.get(src, j), self.get(j, src));
                self.set(dst, j, a);
                self.set(j, dst, b);
            }
        }
        self.set(dst, src, LE_ZERO);
        self.set(src, dst, LE_ZERO);
        self.set(dst, dst, LE_ZERO);
    }

    /// Does `self` contain `other` (both canonical)?
    pub fn includes(&self, other: &Dbm) -> bool {
        if other.empty {
            return true;
        }
        if self.empty {
            return false;
        }
        self.m.iter().zip(&other.m).all(|(a, b)| b <= a)
    }

    /// `Extra_M`: bounds above a clock's maximal constant are dropped, lower bounds below
    /// minus it are relaxed to `< −M` (`max[i]` for clock `i`; `max[0]` unused). A clock
    /// whose constant is negative is unconstrained. Canonical afterwards.
    pub fn extrapolate(&mut self, max: &[i32]) {
        if self.empty {
            return;
        }
        let n = self.dim;
        for (x, &mx) in max.iter().enumerate().take(n).skip(1) {
            if mx < 0 {
                self.free(x);
            }
        }
        let mut changed = false;
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                let b = self.get(i, j);
                if b == INF {
                    continue;
                }
                if i != 0 && b > le(max[i].max(0)) {
                    self.set(i, j, INF);
                    changed = true;
                } else if j != 0 && b < lt(-max[j].max(0)) {
                    self.set(i, j, lt(-max[j].max(0)));
                    changed = true;
                }
            }
        }
        if changed {
            self.close();
        }
    }

    /// The zone over the clocks in `keep` (ascending, each ≥ 1): the sub-matrix of
    /// `0, keep…` (exact for a canonical matrix).
    pub fn project(&self, keep: &[usize]) -> Dbm {
        let d = keep.len() + 1;
        let idx = |k: usize| if k == 0 { 0 } else { keep[k - 1] };
        let mut m = vec![LE_ZERO; d * d];
        for a in 0..d {
            for b in 0..d {
                m[a * d + b] = self.get(idx(a), idx(b));
            }
        }
        Dbm {
            dim: d,
            m,
            empty: self.empty,
        }
    }

    /// The inverse of [`Dbm::project`]: a zone over `clocks` clocks in which the clocks in
    /// `keep` carry `self`'s constraints and every other clock is free (canonical).
    pub fn expand(&self, keep: &[usize], clocks: usize) -> Dbm {
        let mut z = Dbm::zero(clocks);
        z.empty = self.empty;
        let n = z.dim;
        // start from "everything free"
        for i in 0..n {
            for j in 0..n {
                z.m[i * n + j] = if i == j || i == 0 { LE_ZERO } else { INF };
            }
        }
        let idx = |k: usize| if k == 0 { 0 } else { keep[k - 1] };
        let d = self.dim;
        for a in 0..d {
            for b in 0..d {
                z.m[idx(a) * n + idx(b)] = self.m[a * d + b];
            }
        }
        // a free clock y: x_j − y ≤ x_j − 0 (y ≥ 0)
        let mut is_kept = vec![false; n];
        is_kept[0] = true;
        for &k in keep {
            is_kept[k] = true;
        }
        for (y, &kept) in is_kept.iter().enumerate().skip(1) {
            if kept {
                continue;
            }
            for j in 0..n {
                if j != y {
                    z.m[j * n + y] = z.m[j * n];
                }
            }
        }
        z
    }

    /// The lowest value of `x` in the zone: (constant, strict?).
    pub fn lower(&self, x: usize) -> (i32, bool) {
        let b = self.get(0, x);
        (-constant(b), !is_le(b))
    }

    /// The highest value of `x` in the zone (`None`: unbounded): (constant, strict?).
    pub fn upper(&self, x: usize) -> Option<(i32, bool)> {
        let b = self.get(x, 0);
        (b != INF).then(|| (constant(b), !is_le(b)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_encode_and_add() {
        assert!(lt(3) < le(3));
        assert!(le(2) < lt(3));
        assert_eq!(add(le(2), le(3)), le(5));
        assert_eq!(add(le(2), lt(3)), lt(5));
        assert_eq!(add(INF, le(0)), INF);
        assert_eq!(constant(le(-4)), -4);
    }

    #[test]
    fn delay_guard_reset() {
        // x, y from 0; let time pass; x ≥ 3; reset x; then y − x ≥ 3.
        let mut z = Dbm::zero(2);
        z.up();
        z.constrain(0, 1, le(-3));
        assert!(!z.is_empty());
        assert_eq!(z.lower(2), (3, false));
        z.reset(1);
        assert_eq!(z.get(1, 2), le(-3));
        z.up();
        z.constrain(2, 0, le(2));
        assert!(z.is_empty(), "y ≥ 3 holds since the reset, y ≤ 2 is empty");
    }

    #[test]
    fn strict_bounds_and_inclusion() {
        let mut a = Dbm::zero(1);
        a.up();
        let mut b = a.clone();
        b.constrain(1, 0, lt(5));
        assert!(a.includes(&b) && !b.includes(&a));
        let mut c = b.clone();
        c.constrain(0, 1, le(-5));
        assert!(c.is_empty(), "x < 5 and x ≥ 5");
    }

    #[test]
    fn project_expand_round_trip_and_copy() {
        let mut z = Dbm::zero(3);
        z.up();
        z.constrain(1, 0, le(4));
        z.reset(2);
        z.up();
        z.constrain(2, 0, le(1));
        z.free(3);
        let p = z.project(&[1, 2]);
        assert_eq!(p.expand(&[1, 2], 3), z);
        let mut c = z.clone();
        c.copy_clock(3, 1);
        assert_eq!(c.get(3, 1), LE_ZERO);
        assert_eq!(c.get(3, 0), z.get(1, 0));
    }

    #[test]
    fn extrapolation_forgets_beyond_the_constant() {
        let mut z = Dbm::zero(1);
        z.up();
        z.constrain(0, 1, le(-10));
        z.extrapolate(&[0, 4]);
        assert_eq!(z.get(0, 1), lt(-4), "x ≥ 10 becomes x > 4");
        let mut w = Dbm::zero(1);
        w.up();
        w.constrain(0, 1, le(-20));
        w.extrapolate(&[0, 4]);
        assert_eq!(w, z, "x ≥ 10 and x ≥ 20 are the same beyond 4");
    }
}
