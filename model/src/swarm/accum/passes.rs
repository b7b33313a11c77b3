//! The passes of [`super::FollowerAccs::update`]: one small loop per quantity, each a function of
//! a few slices so that the compiler knows they do not overlap (`&mut` parameters) and vectorises
//! every loop without run-time alias checks. Per follower the arithmetic and its order are those of
//! [`super::OneAcc::update`], so the fleet and the single drone agree to the bit.

/// Anchor errors of axis `AX`: e = x − a into Σ|e|, max|e|, Σe², and e² into `n2` (set on the
/// first axis, added on the others: (qx + qy) + qz as in the scalar sum); the last axis also
/// folds the finished |e|² into `max_norm` (in the same pass, so n2 is not read back).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn anchor_axis<const AX: usize>(
    x: &[f64],
    a: &[f64],
    sum_abs: &mut [f64],
    max_abs: &mut [f64],
    sum_sq: &mut [f64],
    n2: &mut [f64],
    max_norm: &mut [f64],
) {
    let n = n2.len();
    let (x, a, sum_abs, max_abs, sum_sq) =
        (&x[..n], &a[..n], &mut sum_abs[..n], &mut max_abs[..n], &mut sum_sq[..n]);
    let max_norm = &mut max_norm[..n];
    for i in 0..n {
        let e = x[i] - a[i];
        let q = e * e;
        sum_abs[i] += e.abs();
        max_abs[i] = fmax(max_abs[i], e.abs());
        sum_sq[i] += q;
        let norm2 = if AX == 0 { q } else { n2[i] + q };
        if AX == 2 {
            max_norm[i] = fmax(max_norm[i], norm2);
        } else {
            n2[i] = norm2;
        }
    }
}

/// Speeds |v| into `speeds`, their sum and maximum per follower.
#[inline(always)]
pub(super) fn speeds(v: [&[f64]; 3], speeds: &mut [f64], sum: &mut [f64], max: &mut [f64]) {
    let n = speeds.len();
    let (vx, vy, vz) = (&v[0][..n], &v[1][..n], &v[2][..n]);
    let (sum, max) = (&mut sum[..n], &mut max[..n]);
    for i in 0..n {
        let sp = (vx[i] * vx[i] + vy[i] * vy[i] + vz[i] * vz[i]).sqrt();
        speeds[i] = sp;
        sum[i] += sp;
        max[i] = fmax(max[i], sp);
    }
}

/// 0 for a setpoint whose components are all finite, NaN otherwise: 0·c is NaN exactly for a
/// non-finite c (and for the sum of an infinity and its negative, itself from a non-finite
/// component). A float, so that lanes of it vectorise as plain arithmetic.
#[inline(always)]
pub(super) fn poison_term(sx: f64, sy: f64, sz: f64) -> f64 {
    (sx + sy + sz) * 0.0
}

/// Whether a setpoint has a component that is not finite ([`poison_term`]).
#[inline(always)]
fn poisoned(sx: f64, sy: f64, sz: f64) -> bool {
    poison_term(sx, sy, sz).is_nan()
}

/// How many setpoints have a component that is not finite (an integer count, which vectorises).
#[inline(always)]
pub(super) fn poison(s: [&[f64]; 3]) -> u32 {
    let n = s[0].len().min(s[1].len()).min(s[2].len());
    let (sx, sy, sz) = (&s[0][..n], &s[1][..n], &s[2][..n]);
    let mut bad = 0u32;
    for i in 0..n {
        bad += u32::from(poisoned(sx[i], sy[i], sz[i]));
    }
    bad
}

/// Setpoint velocity w = (s − s_prev)/dt per axis into `w`, |w|² maxima, and (from the third
/// step) the acceleration (w − w_prev)/dt's |·|² maxima; then w_prev = w and s_prev = s. Returns
/// [`poison`]'s count of the setpoints `s`, counted in the same pass.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn setpoint_rates(
    s: [&[f64]; 3],
    prev_sp: [&mut [f64]; 3],
    prev_vel: [&mut [f64]; 3],
    speed_max2: &mut [f64],
    accel_max2: &mut [f64],
    k: usize,
    inv_dt: f64,
) -> u32 {
    let n = speed_max2.len();
    let (s0, s1, s2) = (&s[0][..n], &s[1][..n], &s[2][..n]);
    let ([p0, p1, p2], [q0, q1, q2]) = (prev_sp, prev_vel);
    if k == 0 {
        p0[..n].copy_from_slice(s0);
        p1[..n].copy_from_slice(s1);
        p2[..n].copy_from_slice(s2);
        return poison([s0, s1, s2]);
    }
    rates(s0, s1, s2, p0, p1, p2, q0, q1, q2, speed_max2, accel_max2, k >= 2, inv_dt)
}

/// [`setpoint_rates`]' loop from the third step (`accel`) or the second, each array a parameter of
/// its own: the compiler then knows that none overlaps and vectorises from eight followers on
/// (with the arrays grouped per axis it checked their overlap at run time, and ran scalar below
/// 40 followers).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn rates(
    s0: &[f64],
    s1: &[f64],
    s2: &[f64],
    p0: &mut [f64],
    p1: &mut [f64],
    p2: &mut [f64],
    q0: &mut [f64],
    q1: &mut [f64],
    q2: &mut [f64],
    speed_max2: &mut [f64],
    accel_max2: &mut [f64],
    accel: bool,
    inv_dt: f64,
) -> u32 {
    let n = speed_max2.len();
    let (s0, s1, s2) = (&s0[..n], &s1[..n], &s2[..n]);
    let (p0, p1, p2) = (&mut p0[..n], &mut p1[..n], &mut p2[..n]);
    let (q0, q1, q2) = (&mut q0[..n], &mut q1[..n], &mut q2[..n]);
    let accel_max2 = &mut accel_max2[..n];
    let mut bad = 0u32;
    for i in 0..n {
        bad += u32::from(poisoned(s0[i], s1[i], s2[i]));
        let w = [(s0[i] - p0[i]) * inv_dt, (s1[i] - p1[i]) * inv_dt, (s2[i] - p2[i]) * inv_dt];
        speed_max2[i] = fmax(speed_max2[i], w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
        if accel {
            let c = [(w[0] - q0[i]) * inv_dt, (w[1] - q1[i]) * inv_dt, (w[2] - q2[i]) * inv_dt];
            accel_max2[i] = fmax(accel_max2[i], c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
        }
        (q0[i], q1[i], q2[i]) = (w[0], w[1], w[2]);
        (p0[i], p1[i], p2[i]) = (s0[i], s1[i], s2[i]);
    }
    bad
}

/// `if b > a { b } else { a }`: one SIMD max (the values are finite or the run stops).
#[inline(always)]
fn fmax(a: f64, b: f64) -> f64 {
    if b > a { b } else { a }
}
