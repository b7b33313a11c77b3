//! Per-follower metric accumulators of the swarm simulator, stored as a structure of arrays (one
//! array per quantity and axis) so the per-step update is a few branch-free passes the compiler
//! vectorises across followers.
//!
//! The arithmetic per follower is that of [`ErrorAcc::add`] and the former array-of-structs loop, in
//! the same order, so per-drone and pooled results are unchanged. Maxima use `if b > a { b } else
//! { a }` (one SIMD max) instead of `f64::max`; the two agree on the finite values that reach it (a
//! non-finite setpoint aborts the run first).
//!
//! ## References
//! - Paper §IV-A, Tables II–III; SPEC §6 (which metrics).

mod passes;

use super::metrics::{ErrorAcc, PathCursor};
use crate::Vec3;
use crate::simd::simd_dispatch;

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
    /// This step's speeds (summed after the pass, which keeps the pass free of a floating-point
    /// reduction that would pin it to scalar order).
    pub speeds: Vec<f64>,
    /// This step's squared anchor-error norms (scratch of the passes).
    n2: Vec<f64>,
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

/// [`FollowerAccs`] of `W` simulated drones in plain arrays (one lane each): the symmetric star's
/// one drone ([`OneAcc`]), whose per-step update is then scalar code on registers, or a batch of
/// candidates' runs, whose update is one vectorised loop per quantity over the lanes; a lane is
/// stored back as a follower with [`FollowerAccs::store_lane`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct LaneAcc<const W: usize> {
    sum_abs: [[f64; W]; 3],
    max_abs: [[f64; W]; 3],
    sum_sq: [[f64; W]; 3],
    max_norm_sq: [f64; W],
    prev_sp: [[f64; W]; 3],
    prev_sp_vel: [[f64; W]; 3],
    speed_sum: [f64; W],
    speed_max: [f64; W],
    sp_speed_max2: [f64; W],
    sp_accel_max2: [f64; W],
    overshoot: [f64; W],
}

/// The symmetric star's one drone.
pub(crate) type OneAcc = LaneAcc<1>;

simd_dispatch! {
    /// [`FollowerAccs::update`], the widest vector copy the CPU runs (see [`crate::simd`]).
    fn update_followers(acc: &mut FollowerAccs, k: usize, inv_dt: f64, st: &StepView<'_>, total: bool) -> (f64, bool)
        => FollowerAccs::update_kernel
}

simd_dispatch! {
    /// [`ErrorSoa::add_soa`], the widest vector copy the CPU runs (see [`crate::simd`]).
    fn add_errors(acc: &mut ErrorSoa, e: [&[f64]; 3]) => ErrorSoa::add_soa_kernel
}

fn cut<'a>(n: usize, a: &[&'a [f64]; 3]) -> [&'a [f64]; 3] {
    [&a[0][..n], &a[1][..n], &a[2][..n]]
}

fn cut_mut(n: usize, a: &mut Axes) -> [&mut [f64]; 3] {
    let [x, y, z] = a;
    [&mut x[..n], &mut y[..n], &mut z[..n]]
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

    /// Add the errors e_i (per axis, one per follower) to every follower: the arithmetic of
    /// [`ErrorAcc::add`] per follower, as one pass per axis that vectorises.
    pub(crate) fn add_soa(&mut self, e: [&[f64]; 3]) {
        add_errors(self, e);
    }

    #[inline(always)]
    fn add_soa_kernel(&mut self, e: [&[f64]; 3]) {
        let n = self.max_norm_sq.len().min(e[0].len()).min(e[1].len()).min(e[2].len());
        let n2 = &mut self.max_norm_sq[..n];
        let [e0, e1, e2] = e.map(|a| &a[..n]);
        for ax in 0..3 {
            let (sa, ma, sq) =
                (&mut self.sum_abs[ax][..n], &mut self.max_abs[ax][..n], &mut self.sum_sq[ax][..n]);
            let c = [e0, e1, e2][ax];
            for i in 0..n {
                sa[i] += c[i].abs();
                ma[i] = fmax(ma[i], c[i].abs());
                sq[i] += c[i] * c[i];
            }
        }
        for i in 0..n {
            // (0 + qx + qy) + qz, as in `add`.
            let q = 0.0 + e0[i] * e0[i] + e1[i] * e1[i] + e2[i] * e2[i];
            n2[i] = fmax(n2[i], q);
        }
    }

    /// Set follower i's sums to those of `acc` (a single drone's, accumulated in registers).
    pub(crate) fn store(&mut self, i: usize, acc: &ErrorAcc) {
        let (sum_abs, max_abs, sum_sq, max_norm_sq) = acc.parts();
        for ax in 0..3 {
            self.sum_abs[ax][i] = sum_abs[ax];
            self.max_abs[ax][i] = max_abs[ax];
            self.sum_sq[ax][i] = sum_sq[ax];
        }
        self.max_norm_sq[i] = max_norm_sq;
    }

    /// Follower i's accumulator after `count` additions.
    pub(crate) fn get(&self, i: usize, count: usize) -> ErrorAcc {
        let v = |a: &Axes| Vec3::new(a[0][i], a[1][i], a[2][i]);
        ErrorAcc::from_parts(v(&self.sum_abs), v(&self.max_abs), v(&self.sum_sq), self.max_norm_sq[i], count)
    }
}

// Every loop over `0..W` indexes several parallel lane arrays; the per-lane arithmetic is
// `FollowerAccs::update`'s (see `passes`) in its order, which zipped iterators would hide.
#[allow(clippy::needless_range_loop)]
impl<const W: usize> LaneAcc<W> {
    /// Nothing accumulated.
    pub(crate) fn new() -> Self {
        let (z, z3) = ([0.0; W], [[0.0; W]; 3]);
        Self {
            sum_abs: z3,
            max_abs: z3,
            sum_sq: z3,
            max_norm_sq: z,
            prev_sp: z3,
            prev_sp_vel: z3,
            speed_sum: z,
            speed_max: z,
            sp_speed_max2: z,
            sp_accel_max2: z,
            overshoot: z,
        }
    }

    /// [`FollowerAccs::update`] for the lanes' positions `x`, velocities `v`, their common anchor
    /// `a` and setpoints `s` at step `k`: same arithmetic, same order. Returns each lane's speed,
    /// and its [`passes::poison_term`] (0 for finite setpoints, NaN otherwise; a float lane, as a
    /// bool lane cost the batch 8–9 %).
    #[inline(always)]
    pub(crate) fn update(
        &mut self,
        k: usize,
        inv_dt: f64,
        [x, v, s]: [&[[f64; W]; 3]; 3],
        a: [f64; 3],
    ) -> ([f64; W], [f64; W]) {
        let mut n2 = [0.0; W];
        for ax in 0..3 {
            for l in 0..W {
                let c = x[ax][l] - a[ax];
                self.sum_abs[ax][l] += c.abs();
                self.max_abs[ax][l] = fmax(self.max_abs[ax][l], c.abs());
                let q = c * c;
                self.sum_sq[ax][l] += q;
                n2[l] += q;
            }
        }
        let mut sp = [0.0; W];
        let mut poison = [0.0; W];
        for l in 0..W {
            self.max_norm_sq[l] = fmax(self.max_norm_sq[l], n2[l]);
            sp[l] = (v[0][l] * v[0][l] + v[1][l] * v[1][l] + v[2][l] * v[2][l]).sqrt();
            self.speed_sum[l] += sp[l];
            self.speed_max[l] = fmax(self.speed_max[l], sp[l]);
            poison[l] = passes::poison_term(s[0][l], s[1][l], s[2][l]);
        }
        if k >= 1 {
            for l in 0..W {
                let w: [f64; 3] = std::array::from_fn(|ax| (s[ax][l] - self.prev_sp[ax][l]) * inv_dt);
                self.sp_speed_max2[l] = fmax(self.sp_speed_max2[l], w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
                if k >= 2 {
                    let c: [f64; 3] = std::array::from_fn(|ax| (w[ax] - self.prev_sp_vel[ax][l]) * inv_dt);
                    self.sp_accel_max2[l] =
                        fmax(self.sp_accel_max2[l], c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
                }
                for ax in 0..3 {
                    self.prev_sp_vel[ax][l] = w[ax];
                }
            }
        }
        self.prev_sp = *s;
        (sp, poison)
    }

    /// [`FollowerAccs::overshoot`] for the lanes at `x` with the common anchor `a`.
    #[inline(always)]
    pub(crate) fn overshoot(&mut self, d: Vec3, x: &[[f64; W]; 3], a: [f64; 3]) {
        for l in 0..W {
            let along = (x[0][l] - a[0]) * d.x + (x[1][l] - a[1]) * d.y + (x[2][l] - a[2]) * d.z;
            self.overshoot[l] = fmax(self.overshoot[l], along);
        }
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
            speeds: vec![0.0; n],
            n2: vec![0.0; n],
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

    /// Accumulate step `k`: anchor errors, speeds (their sum over followers is returned when
    /// `total`, 0 otherwise), setpoint rates, and the hand-over of the setpoints into `prev_sp`.
    /// Also returns whether a setpoint has a component that is not finite.
    ///
    /// The sum is in follower order, one dependent addition per follower (its bits are the
    /// response delay's input), which at 1 000 followers is a chain of about 3 000 cycles: only
    /// the response delay needs it, so a run without that metric does not ask.
    ///
    /// One small loop per quantity ([`passes`]), each over a few arrays passed as separate `&mut`
    /// slices, which the compiler vectorises without run-time alias checks (one indexed loop over
    /// all two dozen arrays stays scalar).
    #[inline]
    pub(crate) fn update(&mut self, k: usize, inv_dt: f64, st: &StepView<'_>, total: bool) -> (f64, bool) {
        update_followers(self, k, inv_dt, st, total)
    }

    /// The body of [`FollowerAccs::update`].
    #[inline(always)]
    fn update_kernel(&mut self, k: usize, inv_dt: f64, st: &StepView<'_>, total: bool) -> (f64, bool) {
        let n = st.a[0].len().min(self.n2.len());
        let (x, v, a, s) = (cut(n, &st.x), cut(n, &st.v), cut(n, &st.a), cut(n, &st.s));
        let n2 = &mut self.n2[..n];
        let e = &mut self.anchor;
        let mx = &mut e.max_norm_sq;
        let [sa0, sa1, sa2] = &mut e.sum_abs;
        let [ma0, ma1, ma2] = &mut e.max_abs;
        let [sq0, sq1, sq2] = &mut e.sum_sq;
        passes::anchor_axis::<0>(x[0], a[0], sa0, ma0, sq0, n2, mx);
        passes::anchor_axis::<1>(x[1], a[1], sa1, ma1, sq1, n2, mx);
        passes::anchor_axis::<2>(x[2], a[2], sa2, ma2, sq2, n2, mx);
        let speeds = &mut self.speeds[..n];
        passes::speeds(v, speeds, &mut self.speed_sum, &mut self.speed_max);
        let (sm, am) = (&mut self.sp_speed_max2[..n], &mut self.sp_accel_max2);
        let poisoned = passes::setpoint_rates(
            s,
            cut_mut(n, &mut self.prev_sp),
            cut_mut(n, &mut self.prev_sp_vel),
            sm,
            am,
            k,
            inv_dt,
        );
        let speed_total = if total { speeds.iter().sum::<f64>() } else { 0.0 };
        (speed_total, poisoned > 0)
    }

    /// Store lane `l` of `o` as follower `i`'s accumulators.
    pub(crate) fn store_lane<const W: usize>(&mut self, o: &LaneAcc<W>, l: usize, i: usize) {
        for ax in 0..3 {
            self.anchor.sum_abs[ax][i] = o.sum_abs[ax][l];
            self.anchor.max_abs[ax][i] = o.max_abs[ax][l];
            self.anchor.sum_sq[ax][i] = o.sum_sq[ax][l];
            self.prev_sp[ax][i] = o.prev_sp[ax][l];
            self.prev_sp_vel[ax][i] = o.prev_sp_vel[ax][l];
        }
        self.anchor.max_norm_sq[i] = o.max_norm_sq[l];
        self.speed_sum[i] = o.speed_sum[l];
        self.speed_max[i] = o.speed_max[l];
        self.sp_speed_max2[i] = o.sp_speed_max2[l];
        self.sp_accel_max2[i] = o.sp_accel_max2[l];
        self.overshoot[i] = o.overshoot[l];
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
