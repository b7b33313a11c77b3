//! The sparse RK4 step of small formations (n ≤ [`SMALL_LANES`] followers, at most
//! [`SMALL_SLOTS`] follower neighbours each: rings, chains, trees), all three axes at once in
//! AVX-512 registers.
//!
//! At ten followers the streaming kernels ([`super::uniform_axis`], the slot-fused passes) are
//! not limited by arithmetic but by fixed costs and latency: each stage of an axis needs the
//! previous stage's w, one axis per call leaves the core waiting on that chain, and passes of ten
//! elements pay loop set-up, scalar remainders (the slot passes run scalar below 64 followers) and
//! reloads of what the previous stage had just stored. Here the sixteen lanes of each array are one
//! or two registers, each row's neighbours w_j are in-register permutes (one per neighbour slot,
//! masked to zero where a row has fewer), and the three axes' chains are written side by side so
//! that the core overlaps them.
//!
//! Every row is a_i = c·b_i − (((diag_i·w_i − w_{j₀}) − w_{j₁}) − …), the neighbours in the order
//! of [`SmallStencil`]'s slots: for a uniform chain (i − 1, i + 1), which is the streaming kernel's
//! arithmetic operation for operation (its interior rows −((diag·w_i − w_{i−1}) − w_{i+1}) differ
//! from c·0 − (…) at most in the sign of a zero, which no result can show: x and v never hold −0,
//! as they start at +0 and a sum is −0 only when both terms are), otherwise the neighbour lists'
//! order, which is the slot-fused and general passes' (`slot_row`). An absent neighbour is +0, and
//! u − 0 is u. Rust does not contract `a * b + c` and the intrinsics here are the plain IEEE add,
//! subtract and multiply, so the results are the streaming kernels' bits; the tier-equality test
//! compares this copy against the portable one. Written with intrinsics because the compiler's
//! vectoriser did not find this form from plain fixed-length loops (it produced shuffled partial
//! vectors and scalar code, no faster than the streaming kernel).
//!
//! The vectors are [`crate::simd::avx512`]'s. This module's `unsafe`: the loads of the neighbour
//! indices (the intrinsic takes a raw pointer to a checked eight-element sub-slice), and the call of
//! the `#[target_feature]` kernel after `simd::tier` has confirmed AVX-512F.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::{
    __m512i, _mm512_loadu_epi64, _mm512_maskz_permutex2var_pd, _mm512_maskz_permutexvar_pd,
};

#[cfg(target_arch = "x86_64")]
use crate::simd::avx512::{V8, V16};

/// Formations up to this many followers take [`step`]: the displacement arrays are then padded
/// to this length with zeros.
pub(super) const SMALL_LANES: usize = 16;

/// One value per follower, the lanes past n being padding.
type Lanes = [f64; SMALL_LANES];

/// Most follower neighbours a row may have for [`step`] (a ring or chain has 2, a tree 3).
pub(super) const SMALL_SLOTS: usize = 4;

/// The grounded Laplacian of n ≤ [`SMALL_LANES`] rows as per-lane coefficients and neighbour
/// slots: slot s of lane i is row i's s-th neighbour (`nbr`) where `has[s]` has bit i, +0 otherwise.
/// Padding lanes have no neighbours and a zero diagonal and leader link, so they stay exactly zero
/// (while the real lanes are finite).
#[derive(Debug, Clone)]
// Read only by the x86-64 kernels; elsewhere `step` declines and the streaming kernels run.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(super) struct SmallStencil {
    rows: usize,
    /// Slots in use: the largest number of neighbours.
    slots: usize,
    diag: Lanes,
    b: Lanes,
    nbr: [[i64; SMALL_LANES]; SMALL_SLOTS],
    has: [u16; SMALL_SLOTS],
}

impl SmallStencil {
    /// From the diagonal, the leader links and each row's neighbours in the order the row
    /// subtracts them; `None` above [`SMALL_LANES`] rows or [`SMALL_SLOTS`] neighbours.
    pub(super) fn new(diag: &[f64], b: &[f64], neighbours: impl Fn(usize) -> Vec<usize>) -> Option<Self> {
        let n = diag.len();
        if n > SMALL_LANES || b.len() != n {
            return None;
        }
        let lane = |a: &[f64]| std::array::from_fn(|i| a.get(i).copied().unwrap_or(0.0));
        let (mut nbr, mut has, mut slots) = ([[0; SMALL_LANES]; SMALL_SLOTS], [0u16; SMALL_SLOTS], 0);
        for (i, list) in (0..n).map(neighbours).enumerate() {
            if list.len() > SMALL_SLOTS || list.iter().any(|&j| j >= n) {
                return None;
            }
            slots = slots.max(list.len());
            for (s, &j) in list.iter().enumerate() {
                nbr[s][i] = j as i64;
                has[s] |= 1 << i;
            }
        }
        Some(Self { rows: n, slots, diag: lane(diag), b: lane(b), nbr, has })
    }
}

/// One RK4 step of the three axes (c per axis = K_v/M · leader speed, `hdk` = (h, D/M, K/M)) on
/// the state arrays `x`, `v` (per axis, padded to [`SMALL_LANES`]), when the CPU has AVX-512F;
/// `false` (nothing done) otherwise, or for arrays shorter than that, and the caller takes the
/// streaming kernel. An axis that has seen no input is all zeros and stays so (c = 0), as the
/// other kernels' skipped axes do.
pub(super) fn step(
    c: [f64; 3],
    hdk: (f64, f64, f64),
    st: &SmallStencil,
    x: &mut [Vec<f64>; 3],
    v: &mut [Vec<f64>; 3],
) -> bool {
    fn lanes(a: &mut [f64]) -> Option<&mut Lanes> {
        a.first_chunk_mut()
    }
    let ([x0, x1, x2], [v0, v1, v2]) = (x, v);
    let (Some(x0), Some(x1), Some(x2), Some(v0), Some(v1), Some(v2)) =
        (lanes(x0), lanes(x1), lanes(x2), lanes(v0), lanes(v1), lanes(v2))
    else {
        return false;
    };
    let (x, v) = ([x0, x1, x2], [v0, v1, v2]);
    #[cfg(target_arch = "x86_64")]
    if crate::simd::tier() == crate::simd::Tier::Avx512 {
        // SAFETY: `tier` has just confirmed that this CPU executes AVX-512F.
        #[allow(unsafe_code)]
        unsafe {
            if st.rows <= 8 { rk4_8(c, hdk, st, x, v) } else { rk4_16(c, hdk, st, x, v) }
        };
        return true;
    }
    let _ = (c, hdk, st, x, v);
    false
}

#[cfg(target_arch = "x86_64")]
impl V8 {
    /// Slot `s` of every lane: w at the lane's neighbour, +0 where it has none.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn neighbours(self, st: &SmallStencil, s: usize) -> Self {
        Self(_mm512_maskz_permutexvar_pd(st.has[s] as u8, index_at(&st.nbr[s], 0), self.0))
    }
}

#[cfg(target_arch = "x86_64")]
impl V16 {
    /// Slot `s` of every lane: w at the lane's neighbour (either register), +0 where it has none.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn neighbours(self, st: &SmallStencil, s: usize) -> Self {
        let (idx, has) = (&st.nbr[s], st.has[s]);
        Self {
            lo: _mm512_maskz_permutex2var_pd(has as u8, self.lo, index_at(idx, 0), self.hi),
            hi: _mm512_maskz_permutex2var_pd((has >> 8) as u8, self.lo, index_at(idx, 8), self.hi),
        }
    }
}

/// Eight lane indices from `at` in `idx`.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx512f")]
fn index_at(idx: &[i64; SMALL_LANES], at: usize) -> __m512i {
    let p = idx[at..][..8].as_ptr();
    // SAFETY: p..p+8 is the checked sub-slice just taken; loadu needs no alignment.
    #[allow(unsafe_code)]
    unsafe {
        _mm512_loadu_epi64(p)
    }
}

/// `[e(0), e(1), e(2)]` written out (a closure would be compiled apart from the kernel, without
/// its target features).
macro_rules! per_axis {
    ($ax:ident => $e:expr) => {
        [
            {
                let $ax = 0;
                $e
            },
            {
                let $ax = 1;
                $e
            },
            {
                let $ax = 2;
                $e
            },
        ]
    };
}

/// [`step`]'s kernel on vectors of type `$v` (one register for up to eight rows, two for up to
/// sixteen; the one-register copy keeps every value of the three axes in registers). Each stage:
/// a = c·b − (((diag·w − w_{j₀}) − w_{j₁}) − …), the weighted sums, and the next stage's v and
/// w = d·v + k·(x0 + fh·v_j), in [`super::stage_body`]'s order.
macro_rules! rk4_kernel {
    ($name:ident, $v:ident) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f")]
        fn $name(
            c: [f64; 3],
            (h, d, k): (f64, f64, f64),
            st: &SmallStencil,
            x: [&mut Lanes; 3],
            v: [&mut Lanes; 3],
        ) {
            let (diag, b) = ($v::load(&st.diag), $v::load(&st.b));
            let (d, k) = ($v::splat(d), $v::splat(k));
            let x0 = per_axis!(ax => $v::load(x[ax]));
            let v0 = per_axis!(ax => $v::load(v[ax]));
            let cb = per_axis!(ax => $v::splat(c[ax]).mul(b));
            let mut w = per_axis!(ax => d.mul(v0[ax]).add(k.mul(x0[ax])));
            let (mut vs, mut sum_x, mut sum_v) = (v0, v0, v0);
            let two = $v::splat(2.0);
            // Written out per stage (a macro, not a loop) so that every value stays in a register.
            macro_rules! stage {
                ($j:literal) => {
                    for ax in 0..3 {
                        let wc = w[ax];
                        let mut lw = diag.mul(wc);
                        for s in 0..SMALL_SLOTS {
                            if s < st.slots {
                                lw = lw.sub(wc.neighbours(st, s));
                            }
                        }
                        let a = cb[ax].sub(lw);
                        let vj = vs[ax];
                        (sum_x[ax], sum_v[ax]) = match $j {
                            0 => (vj, a),
                            3 => (sum_x[ax].add(vj), sum_v[ax].add(a)),
                            _ => (sum_x[ax].add(two.mul(vj)), sum_v[ax].add(two.mul(a))),
                        };
                        if $j < 3 {
                            let fh = $v::splat(if $j == 2 { h } else { 0.5 * h });
                            vs[ax] = v0[ax].add(fh.mul(a));
                            w[ax] = d.mul(vs[ax]).add(k.mul(x0[ax].add(fh.mul(vj))));
                        }
                    }
                };
            }
            stage!(0);
            stage!(1);
            stage!(2);
            stage!(3);
            let h6 = $v::splat(h / 6.0);
            let ([x_0, x_1, x_2], [v_0, v_1, v_2]) = (x, v);
            for (ax, (x, v)) in [(x_0, v_0), (x_1, v_1), (x_2, v_2)].into_iter().enumerate() {
                x0[ax].add(h6.mul(sum_x[ax])).store(x);
                v0[ax].add(h6.mul(sum_v[ax])).store(v);
            }
        }
    };
}

rk4_kernel!(rk4_8, V8);
rk4_kernel!(rk4_16, V16);
