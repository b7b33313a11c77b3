//! Per-follower metric accumulators of the swarm simulator, stored as a structure of arrays (one
//! array per quantity and axis) so the per-step update is one branch-free pass the compiler can
//! vectorise across followers.
//!
//! The arithmetic per follower is that of [`ErrorAcc::add`] and the former array-of-structs loop, in
//! the same order, so per-drone and pooled results are unchanged. Maxima use `if b > a { b } else
//! { a }` (one SIMD max) instead of `f64::max`; the two agree on the finite values that reach it (a
//! non-finite setpoint aborts the run first).
//!
//! ## References
//! - Paper §IV-A, Tables II–III; SPEC §6 (which metrics).

use super::metrics::{ErrorAcc, PathCursor};
use crate::Vec3;

/// Three per-axis arrays.
pub(crate) type Axes = [Vec<f64>; 3];

/// One error statistic per follower, per axis (see [`ErrorAcc`]).
#[derive(Debug, Clone, Default)]
pub(crate) struct ErrorSoa {
    sum_abs: Axes,
    max_abs: Axes,
    sum_sq: Axes,
    max_norm_sq: Vec<f64>,
}

/// Every follower's running metrics.
#[derive(Debug, Clone, Default)]
pub(crate) struct FollowerAccs {
    pub anchor: ErrorSoa,
    pub path: ErrorSoa,
    pub cursor: Vec<PathCursor>,
    /// Previous filtered setpoint, m.
    pub prev_sp: Axes,
    /// Previous setpoint velocity (finite difference), m/s.
    pub prev_sp_vel: Axes,
    pub speed_sum: Vec<f64>,
    pub speed_max: Vec<f64>,
    pub overshoot: Vec<f64>,
    /// Squared maxima; square roots once at the end.
    pub sp_speed_max2: Vec<f64>,
    pub sp_accel_max2: Vec<f64>,
}

/// One step's inputs to [`FollowerAccs::update`] (per-axis slices, one entry per simulated drone;
/// the accumulators update the first that many followers).
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepView<'a> {
    /// Measured positions.
    pub x: [&'a [f64]; 3],
    /// Velocities.
    pub v: [&'a [f64]; 3],
    /// Anchors.
    pub a: [&'a [f64]; 3],
    /// Filtered setpoints.
    pub s: [&'a [f64]; 3],
}

/// [`FollowerAccs`] of a single simulated drone (the symmetric star) in plain fields, so the
/// per-step update is scalar code on registers; stored back with [`FollowerAccs::store_one`].
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct OneAcc {
    sum_abs: [f64; 3],
    max_abs: [f64; 3],
    sum_sq: [f64; 3],
    max_norm_sq: f64,
    prev_sp: [f64; 3],
    prev_sp_vel: [f64; 3],
    speed_sum: f64,
    speed_max: f64,
    sp_speed_max2: f64,
    sp_accel_max2: f64,
}

fn axes(n: usize) -> Axes {
    std::array::from_fn(|_| vec![0.0; n])
}

#[inline(always)]
fn fmax(a: f64, b: f64) -> f64 {
    if b > a { b } else { a }
}

impl ErrorSoa {
    pub(crate) fn new(n: usize) -> Self {
        Self { sum_abs: axes(n), max_abs: axes(n), sum_sq: axes(n), max_norm_sq: vec![0.0; n] }
    }

    fn reset(&mut self) {
        for a in self.sum_abs.iter_mut().chain(&mut self.max_abs).chain(&mut self.sum_sq) {
            a.fill(0.0);
        }
        self.max_norm_sq.fill(0.0);
    }

    /// Add one error e_i to follower i (out-of-loop use: the path errors).
    #[inline]
    pub(crate) fn add(&mut self, i: usize, e: Vec3) {
        let mut n2 = 0.0;
        for ax in 0..3 {
            let c = e[ax];
            self.sum_abs[ax][i] += c.abs();
            self.max_abs[ax][i] = fmax(self.max_abs[ax][i], c.abs());
            let sq = c * c;
            self.sum_sq[ax][i] += sq;
            n2 += sq;
        }
        self.max_norm_sq[i] = fmax(self.max_norm_sq[i], n2);
    }

    /// Follower i's accumulator after `count` additions.
    pub(crate) fn get(&self, i: usize, count: usize) -> ErrorAcc {
        let v = |a: &Axes| Vec3::new(a[0][i], a[1][i], a[2][i]);
        ErrorAcc::from_parts(v(&self.sum_abs), v(&self.max_abs), v(&self.sum_sq), self.max_norm_sq[i], count)
    }
}

impl OneAcc {
    /// [`FollowerAccs::update`] for the one drone: same arithmetic, same order.
    #[inline]
    pub(crate) fn update(&mut self, k: usize, inv_dt: f64, st: &StepView<'_>) -> (f64, f64) {
        let at = |a: &[&[f64]; 3]| [a[0][0], a[1][0], a[2][0]];
        let (x, v, a, s) = (at(&st.x), at(&st.v), at(&st.a), at(&st.s));
        let mut n2 = 0.0;
        for ax in 0..3 {
            let c = x[ax] - a[ax];
            self.sum_abs[ax] += c.abs();
            self.max_abs[ax] = fmax(self.max_abs[ax], c.abs());
            let q = c * c;
            self.sum_sq[ax] += q;
            n2 += q;
        }
        self.max_norm_sq = fmax(self.max_norm_sq, n2);
        let sp = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        self.speed_sum += sp;
        self.speed_max = fmax(self.speed_max, sp);
        let poison = (s[0] + s[1] + s[2]) * 0.0;
        if k >= 1 {
            let w: [f64; 3] = std::array::from_fn(|ax| (s[ax] - self.prev_sp[ax]) * inv_dt);
            self.sp_speed_max2 = fmax(self.sp_speed_max2, w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
            if k >= 2 {
                let c: [f64; 3] = std::array::from_fn(|ax| (w[ax] - self.prev_sp_vel[ax]) * inv_dt);
                self.sp_accel_max2 = fmax(self.sp_accel_max2, c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
            }
            self.prev_sp_vel = w;
        }
        self.prev_sp = s;
        (sp, poison)
    }
}

impl FollowerAccs {
    pub(crate) fn new(n: usize, path: bool) -> Self {
        Self {
            anchor: ErrorSoa::new(n),
            path: if path { ErrorSoa::new(n) } else { ErrorSoa::default() },
            cursor: vec![PathCursor::default(); n],
            prev_sp: axes(n),
            prev_sp_vel: axes(n),
            speed_sum: vec![0.0; n],
            speed_max: vec![0.0; n],
            overshoot: vec![0.0; n],
            sp_speed_max2: vec![0.0; n],
            sp_accel_max2: vec![0.0; n],
        }
    }

    pub(crate) fn reset(&mut self) {
        self.anchor.reset();
        self.path.reset();
        self.cursor.fill(PathCursor::default());
        for a in self.prev_sp.iter_mut().chain(&mut self.prev_sp_vel) {
            a.fill(0.0);
        }
        for a in [
            &mut self.speed_sum,
            &mut self.speed_max,
            &mut self.overshoot,
            &mut self.sp_speed_max2,
            &mut self.sp_accel_max2,
        ] {
            a.fill(0.0);
        }
    }

    /// Accumulate step `k`: anchor errors, speeds (their sum over followers is returned), setpoint
    /// rates, and the hand-over of the setpoints into `prev_sp`. Also returns Σ 0·s over every
    /// setpoint component (0 for finite setpoints, NaN otherwise).
    #[inline]
    pub(crate) fn update(&mut self, k: usize, inv_dt: f64, st: &StepView<'_>) -> (f64, f64) {
        let n = st.a[0].len();
        let [xx, xy, xz] = st.x.map(|s| &s[..n]);
        let [vx, vy, vz] = st.v.map(|s| &s[..n]);
        let [ax, ay, az] = st.a.map(|s| &s[..n]);
        let [sx, sy, sz] = st.s.map(|s| &s[..n]);
        let e = &mut self.anchor;
        let [sax, say, saz] = e.sum_abs.each_mut().map(|s| &mut s[..n]);
        let [max, may, maz] = e.max_abs.each_mut().map(|s| &mut s[..n]);
        let [sqx, sqy, sqz] = e.sum_sq.each_mut().map(|s| &mut s[..n]);
        let mn = &mut e.max_norm_sq[..n];
        let (ssum, smax) = (&mut self.speed_sum[..n], &mut self.speed_max[..n]);
        let mut speed_total = 0.0;
        let mut poison = 0.0;
        for i in 0..n {
            let (ex, ey, ez) = (xx[i] - ax[i], xy[i] - ay[i], xz[i] - az[i]);
            sax[i] += ex.abs();
            say[i] += ey.abs();
            saz[i] += ez.abs();
            max[i] = fmax(max[i], ex.abs());
            may[i] = fmax(may[i], ey.abs());
            maz[i] = fmax(maz[i], ez.abs());
            let (qx, qy, qz) = (ex * ex, ey * ey, ez * ez);
            sqx[i] += qx;
            sqy[i] += qy;
            sqz[i] += qz;
            mn[i] = fmax(mn[i], qx + qy + qz);
            let sp = (vx[i] * vx[i] + vy[i] * vy[i] + vz[i] * vz[i]).sqrt();
            ssum[i] += sp;
            smax[i] = fmax(smax[i], sp);
            speed_total += sp;
            poison += (sx[i] + sy[i] + sz[i]) * 0.0;
        }
        let [px, py, pz] = self.prev_sp.each_mut().map(|s| &mut s[..n]);
        if k >= 1 {
            let [pvx, pvy, pvz] = self.prev_sp_vel.each_mut().map(|s| &mut s[..n]);
            let (vmax, amax) = (&mut self.sp_speed_max2[..n], &mut self.sp_accel_max2[..n]);
            let second = k >= 2;
            for i in 0..n {
                let (wx, wy, wz) = ((sx[i] - px[i]) * inv_dt, (sy[i] - py[i]) * inv_dt, (sz[i] - pz[i]) * inv_dt);
                vmax[i] = fmax(vmax[i], wx * wx + wy * wy + wz * wz);
                let (cx, cy, cz) = ((wx - pvx[i]) * inv_dt, (wy - pvy[i]) * inv_dt, (wz - pvz[i]) * inv_dt);
                let a2 = cx * cx + cy * cy + cz * cz;
                // At k = 1 there is no previous setpoint velocity yet: the maximum keeps its value.
                amax[i] = if second { fmax(amax[i], a2) } else { amax[i] };
                pvx[i] = wx;
                pvy[i] = wy;
                pvz[i] = wz;
            }
        }
        px.copy_from_slice(sx);
        py.copy_from_slice(sy);
        pz.copy_from_slice(sz);
        (speed_total, poison)
    }

    /// Store a single drone's accumulators as follower 0's.
    pub(crate) fn store_one(&mut self, o: &OneAcc) {
        for ax in 0..3 {
            self.anchor.sum_abs[ax][0] = o.sum_abs[ax];
            self.anchor.max_abs[ax][0] = o.max_abs[ax];
            self.anchor.sum_sq[ax][0] = o.sum_sq[ax];
            self.prev_sp[ax][0] = o.prev_sp[ax];
            self.prev_sp_vel[ax][0] = o.prev_sp_vel[ax];
        }
        self.anchor.max_norm_sq[0] = o.max_norm_sq;
        self.speed_sum[0] = o.speed_sum;
        self.speed_max[0] = o.speed_max;
        self.sp_speed_max2[0] = o.sp_speed_max2;
        self.sp_accel_max2[0] = o.sp_accel_max2;
    }

    /// Overshoot along the leader's last direction `d` while it rests.
    pub(crate) fn overshoot(&mut self, d: Vec3, st: &StepView<'_>) {
        let n = st.a[0].len();
        let [xx, xy, xz] = st.x.map(|s| &s[..n]);
        let [ax, ay, az] = st.a.map(|s| &s[..n]);
        let o = &mut self.overshoot[..n];
        for i in 0..n {
            let along = (xx[i] - ax[i]) * d.x + (xy[i] - ay[i]) * d.y + (xz[i] - az[i]) * d.z;
            o[i] = fmax(o[i], along);
        }
    }
}
