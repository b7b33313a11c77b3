//! Run-time CPU dispatch for the swarm simulator's vectorised kernels.
//!
//! The kernels (fused ring RK4, the drone fleet's sub-step, the per-follower metric passes, the
//! path errors, the neighbour-list check, the delay's correlations, the symmetric-star run) are
//! written as plain loops the compiler vectorises. The portable x86-64 baseline only has SSE2 (two
//! f64 per register); [`simd_dispatch!`] compiles a kernel twice more, with AVX2 (four f64) and with
//! AVX-512F (eight f64), and calls the widest copy the running CPU executes.
//!
//! Every copy gives the same bits: Rust never contracts a multiply and an add into a fused one (no
//! fast-math flags reach LLVM, so the FMA instructions that AVX-512F brings are not used for
//! `a * b + c`), division and square root are correctly rounded at every width, and the kernels
//! avoid vector reductions, whose order would depend on the width. So every lane performs the same
//! IEEE operations in the same order as the scalar code. A test runs scenarios with each copy and
//! compares the full traces bit for bit.
//!
//! This module holds the workspace's `unsafe`, with the kernels written with intrinsics on its
//! [`avx512`] vectors (`swarm/displacement/small.rs`, `swarm/separation/small.rs`): calling a
//! `#[target_feature]` function is unsafe because the CPU might lack the feature, so the call
//! happens only after `is_x86_feature_detected!` has confirmed it (std caches the answer, so the
//! check is one load); and the intrinsics' loads and stores take raw pointers, to checked
//! sub-slices or masked to a slice's lanes.
//!
//! ## References
//! - The Rust Reference, "The `target_feature` attribute" and `std::arch::is_x86_feature_detected`.

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512;

/// The instruction sets a kernel copy may use, narrowest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Tier {
    Portable,
    Avx2,
    Avx512,
}

#[cfg(test)]
thread_local! {
    /// The widest copy a test lets this thread run (the model runs on its caller's thread).
    static TEST_LIMIT: std::cell::Cell<Tier> = const { std::cell::Cell::new(Tier::Avx512) };
}

/// The widest copy this CPU runs (tests may lower it with [`with_tier_limit`]).
#[inline]
pub(crate) fn tier() -> Tier {
    #[cfg(target_arch = "x86_64")]
    let best = if std::arch::is_x86_feature_detected!("avx512f") {
        Tier::Avx512
    } else if std::arch::is_x86_feature_detected!("avx2") {
        Tier::Avx2
    } else {
        Tier::Portable
    };
    #[cfg(not(target_arch = "x86_64"))]
    let best = Tier::Portable;
    #[cfg(test)]
    let best = best.min(TEST_LIMIT.with(std::cell::Cell::get));
    best
}

/// Run `f` on this thread with no kernel copy wider than `limit`, for the equality tests. The
/// limit is the thread's own: the copy also decides which batches pay in lanes
/// (`swarm/batch/pays.rs`), which tests running at the same time count.
#[cfg(test)]
pub(crate) fn with_tier_limit<T>(limit: Tier, f: impl FnOnce() -> T) -> T {
    let before = TEST_LIMIT.with(|l| l.replace(limit));
    let out = f();
    TEST_LIMIT.with(|l| l.set(before));
    out
}

/// `simd_dispatch!(fn name(args) -> ret => kernel)` defines `name`, which calls `kernel(args)`
/// compiled with AVX-512F or AVX2 when the CPU has them, and the portable `kernel(args)`
/// otherwise. `kernel` must be `#[inline(always)]` so that its body (and what it inlines) is
/// compiled inside each copy. `simd_dispatch!(fn name(args) -> ret { body })` does the same for a
/// kernel that is only ever called dispatched, written in place.
///
/// A kernel's loops vectorise without run-time overlap checks only where the compiler knows its
/// arrays apart: it knows that of the copies' own reference arguments (each `&mut` an argument of
/// its own, not inside an array or tuple), not of references it reaches after inlining a kernel
/// into a bigger one; a hot loop over many arrays is therefore best dispatched on its own.
macro_rules! simd_dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? => $kernel:path) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            $crate::simd::simd_dispatch!(@copies $kernel; ($($arg: $ty),*) $(-> $ret)?)
        }
    };
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn kernel($($arg: $ty),*) $(-> $ret)? $body
            $crate::simd::simd_dispatch!(@copies kernel; ($($arg: $ty),*) $(-> $ret)?)
        }
    };
    // The body both forms share: the two wide copies and the choice between them.
    (@copies $kernel:path; ($($arg:ident : $ty:ty),*) $(-> $ret:ty)?) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            fn avx2($($arg: $ty),*) $(-> $ret)? {
                $kernel($($arg),*)
            }
            #[target_feature(enable = "avx512f")]
            fn avx512($($arg: $ty),*) $(-> $ret)? {
                $kernel($($arg),*)
            }
            match $crate::simd::tier() {
                // SAFETY: `tier` has just confirmed that this CPU executes AVX-512F.
                #[allow(unsafe_code)]
                $crate::simd::Tier::Avx512 => return unsafe { avx512($($arg),*) },
                // SAFETY: `tier` has just confirmed that this CPU executes AVX2.
                #[allow(unsafe_code)]
                $crate::simd::Tier::Avx2 => return unsafe { avx2($($arg),*) },
                $crate::simd::Tier::Portable => {}
            }
        }
        $kernel($($arg),*)
    }};
}

pub(crate) use simd_dispatch;
