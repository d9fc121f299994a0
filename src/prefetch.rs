//! Software prefetch of the next modules' state (layout only: no effect on any result).
//!
//! A module-step touches a few lines in each of its structures (stack, world module, io), and
//! at 1 000+ modules they come from L3 or memory: before this, a `perf` profile of chain_1000
//! put 19 % of the stack's step on the first load of its neighbour table and 8 % on the first
//! load of the stack itself. The module loop asks for module i + [`AHEAD`]'s lines while it
//! steps module i, so they arrive while the arithmetic runs (docs/performance.md, stop 30).

/// How many modules ahead the loop prefetches.
pub(crate) const AHEAD: usize = 2;

/// Ask for the lines of the first `len` bytes of `*x` (at most its size): one prefetch per
/// 64 bytes from its start and one at its last byte (so a range that straddles a line
/// boundary is covered). A `len` known at compile time gives straight-line code.
#[inline(always)]
pub fn range<T: ?Sized>(x: &T, len: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use core::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let len = len.min(size_of_val(x));
        if len == 0 {
            return;
        }
        let p = (x as *const T).cast::<i8>();
        let mut off = 0;
        while off < len {
            // SAFETY: a prefetch is a hint that never faults and reads nothing the program
            // sees; SSE, which it needs, is part of every x86_64 target.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(off)) };
            off += 64;
        }
        // SAFETY: as above.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(len - 1)) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (x, len);
}

/// Ask the CPU to bring every cache line `*x` spans towards L1 (a hint: never faults, changes
/// nothing but timing; a no-op on targets without a prefetch instruction). For a slice, its
/// elements; for a `Vec` or a `Box`, the handle only.
#[inline(always)]
pub fn lines<T: ?Sized>(x: &T) {
    range(x, size_of_val(x));
}
