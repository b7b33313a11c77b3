//! The step's minimum squared distance for up to [`SMALL_AGENTS`] agents (followers and the
//! leader) over all pairs in AVX-512 registers: each agent against every later one, each axis one
//! vector of all agents. At ten followers the neighbour list's validity pass, runs and their
//! set-up cost more than the 55 pairs themselves; and where the list is exact by construction,
//! all pairs are exact trivially. Squared distances as the list's and the scalar all-pairs code
//! compute them, ((dx² + dy²) + dz², the sign of a difference irrelevant to its square), and a
//! minimum does not depend on the order it is taken in, so the result is the same bits.

use crate::Vec3;
use crate::simd::avx512::V16;

/// Most agents [`min_d2`] takes.
pub(super) const SMALL_AGENTS: usize = 16;

/// The smallest squared distance between two of the `n` followers at `x` (per axis) and the
/// leader, when n + 1 ≤ [`SMALL_AGENTS`] and the CPU has AVX-512F; `None` otherwise.
pub(super) fn min_d2(x: [&[f64]; 3], n: usize, leader: Vec3) -> Option<f64> {
    let fits = (1..SMALL_AGENTS).contains(&n) && x.iter().all(|a| a.len() >= n);
    if !fits || crate::simd::tier() != crate::simd::Tier::Avx512 {
        return None;
    }
    // SAFETY: `tier` has just confirmed that this CPU executes AVX-512F.
    #[allow(unsafe_code)]
    Some(unsafe { min_d2_avx512(x, n, leader) })
}

#[target_feature(enable = "avx512f")]
fn min_d2_avx512([x, y, z]: [&[f64]; 3], n: usize, leader: Vec3) -> f64 {
    let (x, y, z) = (&x[..n], &y[..n], &z[..n]);
    // Lanes 0..n the followers, lane n the leader, the rest zero (never compared).
    let px = V16::load_n(x).with_lane(n, leader.x);
    let py = V16::load_n(y).with_lane(n, leader.y);
    let pz = V16::load_n(z).with_lane(n, leader.z);
    let agents = ((1u32 << (n + 1)) - 1) as u16;
    let mut best = V16::splat(f64::INFINITY);
    for i in 0..n {
        let (dx, dy, dz) = (px.sub(V16::splat(x[i])), py.sub(V16::splat(y[i])), pz.sub(V16::splat(z[i])));
        let d2 = dx.mul(dx).add(dy.mul(dy)).add(dz.mul(dz));
        let later = agents & !(((2u32 << i) - 1) as u16);
        best = best.min_where(later, d2);
    }
    best.min_lane()
}
