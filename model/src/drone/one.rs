//! One drone as plain scalars ([`OneDrone`], for the symmetric star) and the per-sub-step
//! tracking arithmetic ([`Limits`]) it shares with the fleet's vector loop (split out of `drone.rs`).

use nalgebra::Matrix2;

use super::DroneParams;

/// The command SPEC §4's loop tracks to realise feed-forward gain `g` = 2ζk/(ωT): u + g·(u − u_prev).
#[inline(always)]
pub(super) fn feedforward(u: f64, prev: f64, g: f64) -> f64 {
    u + g * (u - prev)
}

/// One drone as plain scalars: the same buffer, delay and sub-step arithmetic as
/// [`DroneFleet::step`](super::DroneFleet::step) without its per-array set-up, for a fleet of one.
#[derive(Debug, Clone)]
pub(crate) struct OneDrone {
    pub(super) p: [f64; 3],
    pub(super) v: [f64; 3],
    /// Ring buffer of setpoints, one slot per period.
    pub(super) history: Vec<[f64; 3]>,
    pub(super) head: usize,
    pub(super) delay_steps: usize,
    pub(super) delay_frac: f64,
    pub(super) lim: Limits,
    pub(super) substeps: usize,
    /// Feed-forward coefficient, as the fleet's (0: SPEC §4's path).
    pub(super) ff: f64,
}

impl OneDrone {
    /// True position and velocity, per axis.
    #[inline]
    pub(crate) fn state(&self) -> ([f64; 3], [f64; 3]) {
        (self.p, self.v)
    }

    /// One control period towards `setpoint` (delayed through the buffer, as the fleet does).
    #[inline(always)]
    pub(crate) fn step(&mut self, setpoint: [f64; 3]) {
        let slots = self.history.len();
        let wrap = |s: usize| if s >= slots { s - slots } else { s };
        let head = self.head;
        if let Some(h) = self.history.get_mut(head) {
            *h = setpoint;
        }
        let s0 = wrap(head + slots - self.delay_steps);
        let s1 = wrap(s0 + slots - 1);
        self.head = wrap(head + 1);
        let f = self.delay_frac;
        let c0 = self.history.get(s0).copied().unwrap_or(setpoint);
        let c = if f == 0.0 {
            c0
        } else {
            let c1 = self.history.get(s1).copied().unwrap_or(setpoint);
            std::array::from_fn(|ax| (1.0 - f) * c0[ax] + f * c1[ax])
        };
        let c = if self.ff == 0.0 { c } else { self.feedforward_command(c, s1, wrap(s1 + slots - 1)) };
        let (mut p, mut v) = (self.p, self.v);
        for _ in 0..self.substeps {
            (p, v) = self.lim.track(p, v, c);
        }
        (self.p, self.v) = (p, v);
    }

    /// u_eff from the delayed command `u` and the previous period's (slots `s1`, `s2`), as
    /// [`DroneFleet`](super::DroneFleet) computes it.
    #[inline(always)]
    fn feedforward_command(&self, u: [f64; 3], s1: usize, s2: usize) -> [f64; 3] {
        let f = self.delay_frac;
        let c1 = self.history.get(s1).copied().unwrap_or(u);
        let prev = if f == 0.0 {
            c1
        } else {
            let c2 = self.history.get(s2).copied().unwrap_or(u);
            std::array::from_fn(|ax| (1.0 - f) * c1[ax] + f * c2[ax])
        };
        std::array::from_fn(|ax| feedforward(u[ax], prev[ax], self.ff))
    }
}

/// The per-sub-step constants of [`substep`](super::substep).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Limits {
    p00: f64,
    p01: f64,
    p10: f64,
    p11: f64,
    dv_max: f64,
    dv_max2: f64,
    v_max: f64,
    v_max2: f64,
    half: f64,
}

impl Limits {
    pub(super) fn new(phi: Matrix2<f64>, h: f64, params: &DroneParams) -> Self {
        let dv_max = params.a_max * h;
        Self {
            p00: phi[(0, 0)],
            p01: phi[(0, 1)],
            p10: phi[(1, 0)],
            p11: phi[(1, 1)],
            dv_max,
            dv_max2: dv_max * dv_max,
            v_max: params.v_max,
            v_max2: params.v_max * params.v_max,
            half: 0.5 * h,
        }
    }

    /// One drone's sub-step from position `p`, velocity `u` towards command `c`.
    #[inline(always)]
    pub(super) fn track(&self, p: [f64; 3], u: [f64; 3], c: [f64; 3]) -> ([f64; 3], [f64; 3]) {
        let (ex, ey, ez) = (p[0] - c[0], p[1] - c[1], p[2] - c[2]);
        let (ux, uy, uz) = (u[0], u[1], u[2]);
        let (p00, p01, p10, p11) = (self.p00, self.p01, self.p10, self.p11);
        // Exact unconstrained update.
        let (nx, ny, nz) = (p10 * ex + p11 * ux, p10 * ey + p11 * uy, p10 * ez + p11 * uz);
        let (xx, xy, xz) =
            (c[0] + p00 * ex + p01 * ux, c[1] + p00 * ey + p01 * uy, c[2] + p00 * ez + p01 * uz);
        // Limits, branch-free so the loop vectorises: scale the velocity change, then the speed.
        // Compare squared norms; the square root is only needed on the limit.
        let (dx, dy, dz) = (nx - ux, ny - uy, nz - uz);
        let dv2 = dx * dx + dy * dy + dz * dz;
        let sa = if dv2 > self.dv_max2 { self.dv_max / dv2.sqrt() } else { 1.0 };
        let (lx, ly, lz) = (ux + dx * sa, uy + dy * sa, uz + dz * sa);
        let speed2 = lx * lx + ly * ly + lz * lz;
        let sv = if speed2 > self.v_max2 { self.v_max / speed2.sqrt() } else { 1.0 };
        let (lx, ly, lz) = (lx * sv, ly * sv, lz * sv);
        let limited = sa < 1.0 || sv < 1.0;
        let half = self.half;
        let pos = [
            if limited { p[0] + half * (ux + lx) } else { xx },
            if limited { p[1] + half * (uy + ly) } else { xy },
            if limited { p[2] + half * (uz + lz) } else { xz },
        ];
        (pos, [lx, ly, lz])
    }
}
