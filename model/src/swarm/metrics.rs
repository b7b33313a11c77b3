//! Streaming metrics of a swarm run: tracking errors against the anchor and the planned path,
//! speeds, the response delay, minimum separation, overshoot and setpoint rates. Every accumulator
//! is preallocated by the simulator and updated once per step without allocating.
//!
//! ## References
//! - Paper §IV-A, Tables II–III (mean and max error per axis, max and mean speed, a 1.3 s delay in
//!   the mean-velocity plot); SPEC §6.
//! - Douglas & Peucker, 1973 (the planned-path simplification).

use crate::Vec3;
use crate::simd::simd_dispatch;

/// Error statistics of positions against a reference, per axis and for the norm.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ErrorStats {
    /// Mean absolute error per axis, m.
    pub mean_abs: Vec3,
    /// Maximum absolute error per axis, m.
    pub max_abs: Vec3,
    /// Root-mean-square error per axis, m.
    pub rms: Vec3,
    /// Root-mean-square of the error norm, m.
    pub rms_norm: f64,
    /// Maximum error norm, m.
    pub max_norm: f64,
}

/// One follower's metrics.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct DroneMetrics {
    /// Position error against the anchor a_i(t) = p_leader(t) + R o_i (timing included).
    pub anchor: ErrorStats,
    /// Position error against the planned path (the anchor's path as a curve, nearest point within
    /// the time window): the paper's "difference from the expected trajectory". Zero when disabled.
    pub path: ErrorStats,
    /// Maximum speed, m/s.
    pub max_speed: f64,
    /// Mean speed, m/s.
    pub mean_speed: f64,
    /// Lag maximising the cross-correlation of this follower's speed with the leader's, s (None when
    /// per-drone delays are off or the leader never moves).
    pub response_delay: Option<f64>,
    /// Largest excursion past the anchor along the leader's last direction of travel while the
    /// leader is at rest, m (≥ 0).
    pub overshoot: f64,
    /// Maximum setpoint speed (finite difference of the filtered setpoints), m/s.
    pub max_setpoint_speed: f64,
    /// Maximum setpoint acceleration (second difference), m/s².
    pub max_setpoint_accel: f64,
}

/// Metrics of a whole run.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct SwarmMetrics {
    /// Per follower, in follower order.
    pub per_drone: Vec<DroneMetrics>,
    /// All followers pooled, against the anchors.
    pub anchor: ErrorStats,
    /// All followers pooled, against the planned paths.
    pub path: ErrorStats,
    /// Pooled RMS of the anchor-error norm over all followers and steps, m.
    pub overall_rms: f64,
    /// Maximum follower speed, m/s.
    pub max_speed: f64,
    /// Mean follower speed, m/s.
    pub mean_speed: f64,
    /// Leader's maximum and mean speed, m/s (the "ground truth" row of Table III).
    pub leader_max_speed: f64,
    /// Leader's mean speed, m/s.
    pub leader_mean_speed: f64,
    /// Lag maximising the cross-correlation of the followers' mean speed with the leader's, s.
    pub response_delay: Option<f64>,
    /// Minimum distance between any two agents (leader included) over the run, m (∞ when disabled
    /// or with a single agent).
    pub min_separation: f64,
    /// Maximum overshoot over followers, m.
    pub overshoot: f64,
    /// Maximum setpoint speed over followers, m/s.
    pub max_setpoint_speed: f64,
    /// Maximum setpoint acceleration over followers, m/s².
    pub max_setpoint_accel: f64,
    /// Number of simulated steps (samples per trace).
    pub steps: usize,
}

/// Which of the costlier metrics to compute (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MetricsOptions {
    /// Planned-path errors. Default true.
    pub path_error: bool,
    /// Half-width of the time window in which the nearest path point is searched, s (> 0). Keeps
    /// self-crossing paths from matching a far-away pass, and the search short. Default 2.0 (the
    /// paper-square followers lag about 1 s).
    pub path_window: f64,
    /// Minimum pairwise separation (neighbour list over sweep and prune, near O(n) per step).
    /// Default true.
    pub separation: bool,
    /// Swarm response delay. Default true.
    pub response_delay: bool,
    /// Per-follower response delays (stores every speed: n × steps). Default false.
    pub per_drone_delay: bool,
    /// Largest lag searched, s (> 0). Default 3.0, below the paper-square's 5.35 s side period.
    pub max_delay: f64,
    /// Leader speed under which the leader counts as at rest (overshoot), m/s. Default 1e−3.
    pub rest_speed: f64,
}

impl Default for MetricsOptions {
    fn default() -> Self {
        Self {
            path_error: true,
            path_window: 2.0,
            separation: true,
            response_delay: true,
            per_drone_delay: false,
            max_delay: 3.0,
            rest_speed: 1e-3,
        }
    }
}

impl MetricsOptions {
    /// `self` with only what the formation tuner's objective reads: path errors and response
    /// delays off (they cost about a quarter of a run); anchor errors, speeds, overshoot,
    /// setpoint rates and separation as in `self`.
    pub fn objective_only(self) -> Self {
        Self { path_error: false, response_delay: false, per_drone_delay: false, ..self }
    }
}

/// Accumulates an [`ErrorStats`].
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct ErrorAcc {
    sum_abs: Vec3,
    max_abs: Vec3,
    sum_sq: Vec3,
    /// Largest squared norm (the square root is taken once, at the end).
    max_norm_sq: f64,
    count: usize,
}

impl ErrorAcc {
    pub(crate) fn from_parts(
        sum_abs: Vec3,
        max_abs: Vec3,
        sum_sq: Vec3,
        max_norm_sq: f64,
        count: usize,
    ) -> Self {
        Self { sum_abs, max_abs, sum_sq, max_norm_sq, count }
    }

    /// (Σ|e|, max|e|, Σe², max |e|²) per axis.
    pub(crate) fn parts(&self) -> (Vec3, Vec3, Vec3, f64) {
        (self.sum_abs, self.max_abs, self.sum_sq, self.max_norm_sq)
    }

    #[inline]
    pub(crate) fn add(&mut self, e: Vec3) {
        let a = e.abs();
        self.sum_abs += a;
        self.max_abs = self.max_abs.sup(&a);
        let sq = e.component_mul(&e);
        self.sum_sq += sq;
        self.max_norm_sq = self.max_norm_sq.max(sq.x + sq.y + sq.z);
        self.count += 1;
    }

    pub(crate) fn merge(&mut self, o: &Self) {
        self.sum_abs += o.sum_abs;
        self.max_abs = self.max_abs.sup(&o.max_abs);
        self.sum_sq += o.sum_sq;
        self.max_norm_sq = self.max_norm_sq.max(o.max_norm_sq);
        self.count += o.count;
    }

    pub(crate) fn finish(&self) -> ErrorStats {
        if self.count == 0 {
            return ErrorStats::default();
        }
        let c = self.count as f64;
        let ms = self.sum_sq / c;
        ErrorStats {
            mean_abs: self.sum_abs / c,
            max_abs: self.max_abs,
            rms: ms.map(f64::sqrt),
            rms_norm: (ms.x + ms.y + ms.z).sqrt(),
            max_norm: self.max_norm_sq.sqrt(),
        }
    }
}

/// A planned path simplified to few segments, with the time of each vertex.
#[derive(Debug, Clone, Default)]
pub(crate) struct Polyline {
    pub points: Vec<Vec3>,
    pub times: Vec<f64>,
    /// 1/|segment|² per segment (0 for a zero-length segment).
    pub inv_len2: Vec<f64>,
}

/// A cursor over a polyline's segments within a moving time window.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct PathCursor {
    lo: usize,
    hi: usize,
}

impl Polyline {
    /// Douglas–Peucker simplification of the sampled path with tolerance `tol` (m).
    pub(crate) fn simplify(times: &[f64], points: &[Vec3], tol: f64) -> Self {
        let n = points.len();
        if n < 2 {
            return Self::from_vertices(points.to_vec(), times.to_vec());
        }
        let mut keep = vec![false; n];
        keep[0] = true;
        keep[n - 1] = true;
        let mut stack = vec![(0usize, n - 1)];
        while let Some((a, b)) = stack.pop() {
            if b <= a + 1 {
                continue;
            }
            let (mut worst, mut at) = (-1.0f64, a);
            for i in a + 1..b {
                let d = (points[i] - closest_on_segment(points[a], points[b], points[i])).norm();
                if d > worst {
                    worst = d;
                    at = i;
                }
            }
            if worst > tol {
                keep[at] = true;
                stack.push((a, at));
                stack.push((at, b));
            }
        }
        let idx = (0..n).filter(|&i| keep[i]);
        Self::from_vertices(idx.clone().map(|i| points[i]).collect(), idx.map(|i| times[i]).collect())
    }

    pub(crate) fn from_vertices(points: Vec<Vec3>, times: Vec<f64>) -> Self {
        let inv_len2 = points
            .windows(2)
            .map(|w| {
                let l2 = (w[1] - w[0]).norm_squared();
                if l2 > 0.0 { 1.0 / l2 } else { 0.0 }
            })
            .collect();
        Self { points, times, inv_len2 }
    }

    /// Nearest point of the path to `p` among segments overlapping [t − w, t + w]; the cursor must be
    /// advanced with non-decreasing t.
    #[inline(always)]
    pub(crate) fn nearest(&self, cursor: &mut PathCursor, t: f64, w: f64, p: Vec3) -> Vec3 {
        let Some((lo, hi)) = self.window(cursor, t, w) else {
            return self.points.first().copied().unwrap_or(p);
        };
        let (mut best, mut best_d) = (self.points[lo], f64::INFINITY);
        for s in lo..=hi {
            let (a, b) = (self.points[s], self.points[s + 1]);
            let (q, d) = candidate(
                [a.x, a.y, a.z],
                [b.x - a.x, b.y - a.y, b.z - a.z],
                self.inv_len2[s],
                [p.x, p.y, p.z],
            );
            if d < best_d {
                best_d = d;
                best = Vec3::new(q[0], q[1], q[2]);
            }
        }
        best
    }

    /// The segments lo..=hi overlapping [t − w, t + w] (None for a path without segments); the
    /// cursor must be advanced with non-decreasing t.
    #[inline]
    pub(crate) fn window(&self, cursor: &mut PathCursor, t: f64, w: f64) -> Option<(usize, usize)> {
        let segs = self.points.len().saturating_sub(1);
        if segs == 0 {
            return None;
        }
        while cursor.lo + 1 < segs && self.times[cursor.lo + 1] < t - w {
            cursor.lo += 1;
        }
        cursor.hi = cursor.hi.max(cursor.lo);
        while cursor.hi + 1 < segs && self.times[cursor.hi + 1] <= t + w {
            cursor.hi += 1;
        }
        Some((cursor.lo, cursor.hi))
    }

    /// [`Polyline::nearest`] for many points at once, all at time t (one cursor): the error
    /// e_i = p_i − nearest(p_i) per axis, where p_i = x_i − o_i. The same arithmetic per point as
    /// `nearest`, as a loop over the points per segment that vectorises.
    pub(crate) fn errors_soa(
        &self,
        cursor: &mut PathCursor,
        (t, w): (f64, f64),
        x: [&[f64]; 3],
        o: [&[f64]; 3],
        e: [&mut [f64]; 3],
        best_d: &mut [f64],
    ) {
        let window = self.window(cursor, t, w);
        errors_soa_dispatch(self, window, x, o, e, best_d);
    }

    #[inline(always)]
    fn errors_soa_kernel(
        &self,
        window: Option<(usize, usize)>,
        x: [&[f64]; 3],
        o: [&[f64]; 3],
        e: [&mut [f64]; 3],
        best_d: &mut [f64],
    ) {
        let n = best_d.len();
        let [x0, x1, x2] = x.map(|a| &a[..n]);
        let [o0, o1, o2] = o.map(|a| &a[..n]);
        let [e0, e1, e2] = e;
        let (e0, e1, e2) = (&mut e0[..n], &mut e1[..n], &mut e2[..n]);
        let Some((lo, hi)) = window else {
            // No segment: the nearest point is the path's only vertex (or the point itself).
            let v = self.points.first().copied();
            for i in 0..n {
                let p = [x0[i] - o0[i], x1[i] - o1[i], x2[i] - o2[i]];
                let q = v.map_or(p, |v| [v.x, v.y, v.z]);
                (e0[i], e1[i], e2[i]) = (p[0] - q[0], p[1] - q[1], p[2] - q[2]);
            }
            return;
        };
        // e holds p − best so far; best_d its squared distance (strictly smaller wins, as in
        // `nearest`, which starts from the first vertex at distance ∞).
        let first = self.points[lo];
        best_d.fill(f64::INFINITY);
        for i in 0..n {
            let p = [x0[i] - o0[i], x1[i] - o1[i], x2[i] - o2[i]];
            (e0[i], e1[i], e2[i]) = (p[0] - first.x, p[1] - first.y, p[2] - first.z);
        }
        for s in lo..=hi {
            let (a, b) = (self.points[s], self.points[s + 1]);
            let (a, ab, inv) = ([a.x, a.y, a.z], [b.x - a.x, b.y - a.y, b.z - a.z], self.inv_len2[s]);
            for i in 0..n {
                let p = [x0[i] - o0[i], x1[i] - o1[i], x2[i] - o2[i]];
                let (q, d) = candidate(a, ab, inv, p);
                let better = d < best_d[i];
                best_d[i] = if better { d } else { best_d[i] };
                e0[i] = if better { p[0] - q[0] } else { e0[i] };
                e1[i] = if better { p[1] - q[1] } else { e1[i] };
                e2[i] = if better { p[2] - q[2] } else { e2[i] };
            }
        }
    }
}

simd_dispatch! {
    /// [`Polyline::errors_soa_kernel`], the widest vector copy the CPU runs (see [`crate::simd`]).
    fn errors_soa_dispatch(
        path: &Polyline,
        window: Option<(usize, usize)>,
        x: [&[f64]; 3],
        o: [&[f64]; 3],
        e: [&mut [f64]; 3],
        best_d: &mut [f64],
    ) => Polyline::errors_soa_kernel
}

/// The point q of the segment from `a` along `ab` (1/|ab|² = `inv`, 0 for a point) nearest to `p`,
/// and |q − p|²: the one formula of [`Polyline::nearest`] and [`Polyline::errors_soa`], so the two
/// agree to the bit.
#[inline(always)]
fn candidate(a: [f64; 3], ab: [f64; 3], inv: f64, p: [f64; 3]) -> ([f64; 3], f64) {
    let dot = (p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1] + (p[2] - a[2]) * ab[2];
    let f = dot * inv;
    // The segment parameter of the foot of the perpendicular, kept on the segment.
    let f = f.clamp(0.0, 1.0);
    let q = [a[0] + ab[0] * f, a[1] + ab[1] * f, a[2] + ab[2] * f];
    let (d0, d1, d2) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
    (q, d0 * d0 + d1 * d1 + d2 * d2)
}

/// The point of segment [a, b] nearest to p.
#[inline]
pub(crate) fn closest_on_segment(a: Vec3, b: Vec3, p: Vec3) -> Vec3 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    if l2 == 0.0 {
        return a;
    }
    let s = ((p - a).dot(&ab) / l2).clamp(0.0, 1.0);
    a + ab * s
}

/// Lag (s) in [0, max_lag] maximising the raw cross-correlation Σ_k a(k)·b(k + ℓ) of two speed
/// signals (zero at rest, so no mean is removed and the sum is not renormalised: for a pure shift
/// the true lag is the maximum by Cauchy–Schwarz). Searched on 4× block sums first, refined at full
/// resolution around the coarse peak, with a parabolic sub-sample fit. None when either signal is
/// identically zero.
pub(crate) fn response_delay(
    a: &[f64],
    b: &[f64],
    dt: f64,
    max_lag: usize,
    scratch: &mut Vec<f64>,
) -> Option<f64> {
    let n = a.len().min(b.len());
    if n < 4 {
        return None;
    }
    let (a, b) = (&a[..n], &b[..n]);
    let energy = |s: &[f64]| s.iter().map(|x| x * x).sum::<f64>();
    if energy(a) <= 1e-18 || energy(b) <= 1e-18 {
        return None;
    }
    let max_lag = max_lag.min(n / 2);
    const DEC: usize = 4;
    let nc = n / DEC;
    scratch.clear();
    scratch.extend((0..nc).map(|c| a[c * DEC..c * DEC + DEC].iter().sum::<f64>()));
    scratch.extend((0..nc).map(|c| b[c * DEC..c * DEC + DEC].iter().sum::<f64>()));
    let (ca, cb) = scratch.split_at(nc);
    let coarse_max = (max_lag / DEC).min(nc.saturating_sub(1));
    let mut best_c = 0;
    let mut best_v = f64::NEG_INFINITY;
    for l in 0..=coarse_max {
        let v = dot(&ca[..nc - l], &cb[l..]);
        if v > best_v {
            best_v = v;
            best_c = l;
        }
    }
    let corr = |l: usize| -> f64 { dot(&a[..n - l], &b[l..]) };
    let lo = (best_c * DEC).saturating_sub(DEC);
    let hi = (best_c * DEC + DEC).min(max_lag);
    let mut best = lo;
    let mut best_v = f64::NEG_INFINITY;
    // The fine window's correlations, kept for the parabola's neighbours (hi − lo ≤ 2·DEC).
    let mut fine = [0.0f64; 2 * DEC + 1];
    for l in lo..=hi {
        let v = corr(l);
        fine[l - lo] = v;
        if v > best_v {
            best_v = v;
            best = l;
        }
    }
    let at = |l: usize| if (lo..=hi).contains(&l) { fine[l - lo] } else { corr(l) };
    let mut lag = best as f64;
    if best > 0 && best < max_lag {
        let (ym, y0, yp) = (at(best - 1), best_v, at(best + 1));
        let den = ym - 2.0 * y0 + yp;
        if den < 0.0 {
            lag += (0.5 * (ym - yp) / den).clamp(-0.5, 0.5);
        }
    }
    Some(lag * dt)
}

simd_dispatch! {
    /// Σ a_i·b_i over the shorter length, in four interleaved partial sums (a fixed order, so the
    /// same result on every CPU and either copy, free of the one long dependency chain of a
    /// sequential sum); the widest vector copy the CPU runs (see [`crate::simd`]).
    fn dot(a: &[f64], b: &[f64]) -> f64 => dot_kernel
}

#[inline(always)]
fn dot_kernel(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    let mut acc = [0.0f64; 4];
    for (x, y) in ca.zip(cb) {
        for j in 0..4 {
            acc[j] += x[j] * y[j];
        }
    }
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + tail
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interleaved_dot_product_equals_the_plain_sum() {
        for n in [0, 1, 3, 4, 7, 64, 857] {
            let a: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
            let b: Vec<f64> = (0..n + 2).map(|i| (i as f64 * 0.11).cos()).collect();
            let plain: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!((dot(&a, &b) - plain).abs() <= 1e-12 * (1.0 + plain.abs()), "n = {n}");
        }
    }

    #[test]
    fn error_stats_per_axis() {
        let mut acc = ErrorAcc::default();
        acc.add(Vec3::new(1.0, -2.0, 0.0));
        acc.add(Vec3::new(-3.0, 0.0, 0.0));
        let s = acc.finish();
        assert_eq!(s.mean_abs, Vec3::new(2.0, 1.0, 0.0));
        assert_eq!(s.max_abs, Vec3::new(3.0, 2.0, 0.0));
        assert!((s.rms.x - 5.0f64.sqrt()).abs() < 1e-15);
        assert!((s.rms_norm - 7.0f64.sqrt()).abs() < 1e-15);
        assert_eq!(s.max_norm, 3.0);
    }

    #[test]
    fn simplification_keeps_corners_only_on_straight_pieces() {
        let sq = crate::trajectory::paper_square();
        let p = Polyline::simplify(sq.times(), sq.positions(), 1e-6);
        // The four corners and the return to the origin; dwells collapse onto their corner.
        assert_eq!(p.points.len(), 5, "{:?}", p.points);
    }

    #[test]
    fn nearest_point_within_window() {
        let times = [0.0, 1.0, 2.0];
        let pts = [Vec3::zeros(), Vec3::new(1.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 0.0)];
        let poly = Polyline::from_vertices(pts.to_vec(), times.to_vec());
        let mut c = PathCursor::default();
        let q = poly.nearest(&mut c, 0.5, 5.0, Vec3::new(0.5, 0.2, 0.0));
        assert!((q - Vec3::new(0.5, 0.0, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn delay_of_a_shifted_signal() {
        let dt = 0.025;
        let f = |t: f64| (-(t - 5.0) * (t - 5.0)).exp() + 0.5 * (-(t - 12.0) * (t - 12.0) / 2.0).exp();
        let a: Vec<f64> = (0..800).map(|k| f(k as f64 * dt)).collect();
        let b: Vec<f64> = (0..800).map(|k| f(k as f64 * dt - 1.3)).collect();
        let d = response_delay(&a, &b, dt, 120, &mut Vec::new()).unwrap();
        assert!((d - 1.3).abs() < 0.005, "{d}");
        assert_eq!(response_delay(&[0.0; 50], &b[..50], dt, 10, &mut Vec::new()), None);
    }
}
