//! The uniform chain stencil's RK4 step for small formations (n ≤ [`SMALL_LANES`] followers), all
//! three axes at once in AVX-512 registers.
//!
//! At ten followers the streaming kernel ([`super::uniform_axis`]) is not limited by arithmetic
//! but by latency: each stage of an axis needs the previous stage's w, one axis per call leaves the
//! core waiting on that chain, and its short passes pay loop set-up, scalar end rows and reloads
//! of what the previous stage had just stored. Here the sixteen lanes of each array are two
//! registers, w_{i±1} are lane shifts, every row (the end rows included) is one formula with
//! per-lane coefficients ([`SmallStencil`]), and the three axes' chains are written side by side so
//! that the core overlaps them.
//!
//! The arithmetic is the streaming kernel's, operation for operation (Rust does not contract
//! `a * b + c`, and the intrinsics here are the plain IEEE add, subtract and multiply), so the
//! results are the same bits; the tier-equality test compares this copy against the portable one.
//! Written with intrinsics because the compiler's vectoriser did not find this form from plain
//! fixed-length loops (it produced shuffled partial vectors and scalar code, no faster than the
//! streaming kernel).
//!
//! This module's `unsafe`: the unaligned loads and stores of the state arrays (the intrinsics take
//! raw pointers; the arrays are `[f64; 16]`, so both halves are in bounds), and the call of the
//! `#[target_feature]` kernel after `simd::tier` has confirmed AVX-512F.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::{
    __m512d, _mm512_add_pd, _mm512_alignr_epi64, _mm512_castpd_si512, _mm512_castsi512_pd, _mm512_loadu_pd,
    _mm512_mul_pd, _mm512_set1_pd, _mm512_setzero_si512, _mm512_storeu_pd, _mm512_sub_pd,
};

/// Formations up to this many followers take [`step`]: the displacement arrays are then padded
/// to this length with zeros.
pub(super) const SMALL_LANES: usize = 16;

/// One value per follower, the lanes past n being padding.
pub(super) type Lanes = [f64; SMALL_LANES];

/// The band of a uniform chain of n ≤ [`SMALL_LANES`] rows as per-lane coefficients, so that
/// every row, the end rows included, is the one formula
/// a_i = c·b_i − ((diag_i·w_i − lo_i·w_{i−1}) − up_i·w_{i+1}). That is the streaming kernel's
/// arithmetic (interior rows −((diag·w_i − w_{i−1}) − w_{i+1}), end rows without their missing
/// neighbour): 1·w is w; an end row's absent term is 0·(a zero lane), and u − 0 is u; and an
/// interior row's c·0 − X is −X up to the sign of a zero, which no result can show (x and v never
/// hold −0: they start at +0, and a sum is −0 only when both terms are). Padding lanes have every
/// coefficient 0 and stay exactly zero (while the real lanes are finite).
#[derive(Debug, Clone)]
pub(super) struct SmallStencil {
    rows: usize,
    diag: Lanes,
    lo: Lanes,
    up: Lanes,
    b: Lanes,
}

impl SmallStencil {
    /// From a band (lo_0 = up_{n−1} = 0: the chain's ends have no outer neighbour), its diagonal
    /// and leader links; `None` above [`SMALL_LANES`] rows.
    pub(super) fn new(diag: &[f64], b: &[f64], (lo, up): (&[f64], &[f64])) -> Option<Self> {
        let n = diag.len();
        if n > SMALL_LANES || [b.len(), lo.len(), up.len()] != [n; 3] {
            return None;
        }
        let lane = |a: &[f64]| std::array::from_fn(|i| a.get(i).copied().unwrap_or(0.0));
        Some(Self { rows: n, diag: lane(diag), lo: lane(lo), up: lane(up), b: lane(b) })
    }
}

/// One RK4 step of the three axes (c per axis = K_v/M · leader speed, `hdk` = (h, D/M, K/M)) on
/// the padded state arrays, when the CPU has AVX-512F; `false` (nothing done) otherwise, and the
/// caller takes the streaming kernel. An axis that has seen no input is all zeros and stays so
/// (c = 0), as the other kernels' skipped axes do.
pub(super) fn step(
    c: [f64; 3],
    hdk: (f64, f64, f64),
    st: &SmallStencil,
    x: [&mut Lanes; 3],
    v: [&mut Lanes; 3],
) -> bool {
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

/// Eight lanes, one register (the first eight of a [`Lanes`]).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct V8(__m512d);

#[cfg(target_arch = "x86_64")]
impl V8 {
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn load_at(a: &Lanes, at: usize) -> Self {
        let p = a[at..][..8].as_ptr();
        // SAFETY: p..p+8 is the checked sub-slice just taken; loadu needs no alignment.
        #[allow(unsafe_code)]
        unsafe {
            Self(_mm512_loadu_pd(p))
        }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn store_at(self, a: &mut Lanes, at: usize) {
        let p = a[at..][..8].as_mut_ptr();
        // SAFETY: as in `load_at`, of the exclusively borrowed array.
        #[allow(unsafe_code)]
        unsafe {
            _mm512_storeu_pd(p, self.0)
        }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn load(a: &Lanes) -> Self {
        Self::load_at(a, 0)
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn store(self, a: &mut Lanes) {
        self.store_at(a, 0)
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn splat(x: f64) -> Self {
        Self(_mm512_set1_pd(x))
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn add(self, o: Self) -> Self {
        Self(_mm512_add_pd(self.0, o.0))
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn sub(self, o: Self) -> Self {
        Self(_mm512_sub_pd(self.0, o.0))
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn mul(self, o: Self) -> Self {
        Self(_mm512_mul_pd(self.0, o.0))
    }

    /// Lanes 7.. of `below` followed by lanes ..7 of `self` (`alignr`'s concatenation, shifted).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn after_last_of(self, below: Self) -> Self {
        let (a, b) = (_mm512_castpd_si512(self.0), _mm512_castpd_si512(below.0));
        Self(_mm512_castsi512_pd(_mm512_alignr_epi64::<7>(a, b)))
    }

    /// Lanes 1.. of `self` followed by lane 0 of `above`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn before_first_of(self, above: Self) -> Self {
        let (a, b) = (_mm512_castpd_si512(above.0), _mm512_castpd_si512(self.0));
        Self(_mm512_castsi512_pd(_mm512_alignr_epi64::<1>(a, b)))
    }

    /// Lane i ← lane i − 1, lane 0 ← 0 (each row's lower neighbour w_{i−1}).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn lower(self) -> Self {
        self.after_last_of(Self(_mm512_castsi512_pd(_mm512_setzero_si512())))
    }

    /// Lane i ← lane i + 1, the last lane ← 0 (each row's upper neighbour w_{i+1}).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn upper(self) -> Self {
        self.before_first_of(Self(_mm512_castsi512_pd(_mm512_setzero_si512())))
    }
}

/// Sixteen lanes as two registers.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct V16 {
    lo: __m512d,
    hi: __m512d,
}

#[cfg(target_arch = "x86_64")]
impl V16 {
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn load(a: &Lanes) -> Self {
        Self { lo: V8::load_at(a, 0).0, hi: V8::load_at(a, 8).0 }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn store(self, a: &mut Lanes) {
        V8(self.lo).store_at(a, 0);
        V8(self.hi).store_at(a, 8);
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn splat(x: f64) -> Self {
        Self { lo: _mm512_set1_pd(x), hi: _mm512_set1_pd(x) }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn add(self, o: Self) -> Self {
        Self { lo: _mm512_add_pd(self.lo, o.lo), hi: _mm512_add_pd(self.hi, o.hi) }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn sub(self, o: Self) -> Self {
        Self { lo: _mm512_sub_pd(self.lo, o.lo), hi: _mm512_sub_pd(self.hi, o.hi) }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn mul(self, o: Self) -> Self {
        Self { lo: _mm512_mul_pd(self.lo, o.lo), hi: _mm512_mul_pd(self.hi, o.hi) }
    }

    /// Lane i ← lane i − 1, lane 0 ← 0.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn lower(self) -> Self {
        let (lo, hi) = (_mm512_castpd_si512(self.lo), _mm512_castpd_si512(self.hi));
        Self {
            lo: _mm512_castsi512_pd(_mm512_alignr_epi64::<7>(lo, _mm512_setzero_si512())),
            hi: _mm512_castsi512_pd(_mm512_alignr_epi64::<7>(hi, lo)),
        }
    }

    /// Lane i ← lane i + 1, lane 15 ← 0.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn upper(self) -> Self {
        let (lo, hi) = (_mm512_castpd_si512(self.lo), _mm512_castpd_si512(self.hi));
        Self {
            lo: _mm512_castsi512_pd(_mm512_alignr_epi64::<1>(hi, lo)),
            hi: _mm512_castsi512_pd(_mm512_alignr_epi64::<1>(_mm512_setzero_si512(), hi)),
        }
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
/// a = c·b − ((diag·w − lo·w_{i−1}) − up·w_{i+1}), the weighted sums, and the next stage's v and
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
            let (diag, lo, up, b) = ($v::load(&st.diag), $v::load(&st.lo), $v::load(&st.up), $v::load(&st.b));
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
                        let a = cb[ax].sub(diag.mul(wc).sub(lo.mul(wc.lower())).sub(up.mul(wc.upper())));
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
