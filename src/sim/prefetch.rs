//! Software prefetch of the next modules' state (layout only: no effect on any result).
//!
//! A module-step touches a few lines in each of its structures (stack, world module, io), and
//! at 1 000+ modules they come from L3 or memory; the hardware prefetcher does not follow a
//! 2–4 KB stride or a heap pointer. The module loop asks for module i + [`AHEAD`]'s lines
//! while it steps module i, so they arrive while the arithmetic runs.

/// How many modules ahead the loop prefetches.
pub(crate) const AHEAD: usize = 2;

/// Ask the CPU to bring every cache line of `*x` towards L1 (a hint: never faults, changes
/// nothing but timing; a no-op on targets without a prefetch instruction).
#[inline(always)]
pub(crate) fn lines<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    {
        use core::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let p = (x as *const T).cast::<i8>();
        let mut off = 0;
        while off < size_of::<T>() {
            // SAFETY: a prefetch is a hint that never faults and reads nothing the program
            // sees; SSE, which it needs, is part of every x86_64 target.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(off)) };
            off += 64;
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}
