//! Run-time CPU dispatch for the swarm simulator's vectorised kernels.
//!
//! The kernels (fused ring RK4, the drone fleet's sub-step, the per-follower metric update) are
//! written as plain loops the compiler vectorises. The portable x86-64 baseline only has SSE2
//! (two f64 per register); [`avx2_dispatch!`] compiles a kernel a second time with AVX2 enabled
//! (four f64 per register) and picks that copy when the running CPU has AVX2.
//!
//! Both copies give bit-identical results: only AVX2 is enabled, not FMA, and Rust never contracts
//! a multiply and an add into a fused one on its own, so every lane performs the same IEEE
//! operations in the same order as the SSE2 copy (the kernels also avoid vector reductions, whose
//! order would depend on the width). A test runs each kernel both ways and compares the bits.
//!
//! This module holds the workspace's only `unsafe`: calling a `#[target_feature]` function is
//! unsafe because the CPU might lack the feature; the call happens only after
//! `is_x86_feature_detected!` has confirmed it (std caches the answer, so the check is one load).
//!
//! ## References
//! - The Rust Reference, "The `target_feature` attribute" and `std::arch::is_x86_feature_detected`.

#[cfg(test)]
use std::sync::atomic::{AtomicBool, Ordering};

/// Set by tests to force the portable copy, so both copies can be compared on one machine.
#[cfg(test)]
static FORCE_PORTABLE: AtomicBool = AtomicBool::new(false);

/// True when the AVX2 copies of the kernels may run on this CPU.
#[inline]
pub(crate) fn avx2_available() -> bool {
    #[cfg(test)]
    if FORCE_PORTABLE.load(Ordering::Relaxed) {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Run `f` with the AVX2 copies disabled (or enabled again), for the equality tests.
#[cfg(test)]
pub(crate) fn with_portable_kernels<T>(portable: bool, f: impl FnOnce() -> T) -> T {
    let before = FORCE_PORTABLE.swap(portable, Ordering::SeqCst);
    let out = f();
    FORCE_PORTABLE.store(before, Ordering::SeqCst);
    out
}

/// `avx2_dispatch!(fn name(args) -> ret => kernel)` defines `name`, which calls `kernel(args)`
/// compiled with AVX2 when the CPU has it, and the portable `kernel(args)` otherwise. `kernel` must
/// be `#[inline(always)]` so that its body (and what it inlines) is compiled inside the AVX2 copy.
macro_rules! avx2_dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? => $kernel:path) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $kernel($($arg),*)
                }
                if $crate::simd::avx2_available() {
                    // SAFETY: `avx2_available` has just confirmed that this CPU executes AVX2.
                    #[allow(unsafe_code)]
                    return unsafe { avx2($($arg),*) };
                }
            }
            $kernel($($arg),*)
        }
    };
}

pub(crate) use avx2_dispatch;
