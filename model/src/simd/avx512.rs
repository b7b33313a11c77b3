//! Eight- and sixteen-lane f64 vectors in AVX-512F registers, for the kernels of small formations
//! written with intrinsics (`swarm/displacement/small.rs`, `swarm/separation/small.rs`): a whole
//! array of up to 16 followers is one or two registers.
//!
//! Every method is `#[target_feature(enable = "avx512f")]`, callable only from code compiled with
//! that feature (the kernels, entered after [`super::tier`] has confirmed it). The arithmetic is
//! the plain IEEE add, subtract and multiply, so each lane computes what the scalar code computes,
//! to the bit.
//!
//! The `unsafe` here is the loads and stores, whose intrinsics take raw pointers: full ones of
//! checked eight-element sub-slices, and masked loads that touch only the lanes of a slice
//! (AVX-512 masked memory operations do not access the masked-off lanes).

use std::arch::x86_64::{
    __m512d, _mm512_add_pd, _mm512_loadu_pd, _mm512_mask_min_pd, _mm512_mask_mov_pd, _mm512_maskz_loadu_pd,
    _mm512_min_pd, _mm512_mul_pd, _mm512_reduce_min_pd, _mm512_set1_pd, _mm512_storeu_pd, _mm512_sub_pd,
};

/// Eight lanes, one register.
#[derive(Clone, Copy)]
pub(crate) struct V8(pub(crate) __m512d);

impl V8 {
    /// Lanes `at..at + 8` of `a`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn load_at(a: &[f64; 16], at: usize) -> Self {
        let p = a[at..][..8].as_ptr();
        // SAFETY: p..p+8 is the checked sub-slice just taken; loadu needs no alignment.
        #[allow(unsafe_code)]
        unsafe {
            Self(_mm512_loadu_pd(p))
        }
    }

    /// Into lanes `at..at + 8` of `a`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn store_at(self, a: &mut [f64; 16], at: usize) {
        let p = a[at..][..8].as_mut_ptr();
        // SAFETY: as in `load_at`, of the exclusively borrowed array.
        #[allow(unsafe_code)]
        unsafe {
            _mm512_storeu_pd(p, self.0)
        }
    }

    /// The first eight lanes of `a`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn load(a: &[f64; 16]) -> Self {
        Self::load_at(a, 0)
    }

    /// Into the first eight lanes of `a`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn store(self, a: &mut [f64; 16]) {
        self.store_at(a, 0)
    }

    /// The first min(len, 8) elements of `a`, zeros in the other lanes.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn load_n(a: &[f64]) -> Self {
        let k = if a.len() >= 8 { 0xff } else { (1u8 << a.len()) - 1 };
        // SAFETY: the mask enables only lanes below a.len(); masked-off lanes are not accessed.
        #[allow(unsafe_code)]
        unsafe {
            Self(_mm512_maskz_loadu_pd(k, a.as_ptr()))
        }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn splat(x: f64) -> Self {
        Self(_mm512_set1_pd(x))
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn add(self, o: Self) -> Self {
        Self(_mm512_add_pd(self.0, o.0))
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn sub(self, o: Self) -> Self {
        Self(_mm512_sub_pd(self.0, o.0))
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn mul(self, o: Self) -> Self {
        Self(_mm512_mul_pd(self.0, o.0))
    }
}

/// Sixteen lanes as two registers.
#[derive(Clone, Copy)]
pub(crate) struct V16 {
    pub(crate) lo: __m512d,
    pub(crate) hi: __m512d,
}

impl V16 {
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn load(a: &[f64; 16]) -> Self {
        Self { lo: V8::load_at(a, 0).0, hi: V8::load_at(a, 8).0 }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn store(self, a: &mut [f64; 16]) {
        V8(self.lo).store_at(a, 0);
        V8(self.hi).store_at(a, 8);
    }

    /// The first min(len, 16) elements of `a`, zeros in the other lanes.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn load_n(a: &[f64]) -> Self {
        let (lo, hi) = a.split_at(a.len().min(8));
        Self { lo: V8::load_n(lo).0, hi: V8::load_n(hi).0 }
    }

    /// `x` in lane `lane` (< 16), the other lanes kept.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn with_lane(self, lane: usize, x: f64) -> Self {
        let k = 1u16 << (lane & 15);
        let x = _mm512_set1_pd(x);
        Self {
            lo: _mm512_mask_mov_pd(self.lo, k as u8, x),
            hi: _mm512_mask_mov_pd(self.hi, (k >> 8) as u8, x),
        }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn splat(x: f64) -> Self {
        Self { lo: _mm512_set1_pd(x), hi: _mm512_set1_pd(x) }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn add(self, o: Self) -> Self {
        Self { lo: _mm512_add_pd(self.lo, o.lo), hi: _mm512_add_pd(self.hi, o.hi) }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn sub(self, o: Self) -> Self {
        Self { lo: _mm512_sub_pd(self.lo, o.lo), hi: _mm512_sub_pd(self.hi, o.hi) }
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn mul(self, o: Self) -> Self {
        Self { lo: _mm512_mul_pd(self.lo, o.lo), hi: _mm512_mul_pd(self.hi, o.hi) }
    }

    /// min(self, o) in the lanes of `mask`, self in the others (the values are finite: the
    /// minimum does not depend on which of two equal values is kept).
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn min_where(self, mask: u16, o: Self) -> Self {
        Self {
            lo: _mm512_mask_min_pd(self.lo, mask as u8, self.lo, o.lo),
            hi: _mm512_mask_min_pd(self.hi, (mask >> 8) as u8, self.hi, o.hi),
        }
    }

    /// The smallest lane.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn min_lane(self) -> f64 {
        _mm512_reduce_min_pd(_mm512_min_pd(self.lo, self.hi))
    }
}
