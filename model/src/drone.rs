//! Follower drones (SPEC §4): closed-loop position-setpoint tracking with latency, velocity and
//! acceleration limits and seeded position noise, for a whole fleet at once.
//!
//! Per axis ẍ = ω_d²(x_cmd(t − τ) − x) − 2ζ_d ω_d ẋ. Setpoints arrive once per control period and
//! are held over it (zero-order hold, as a radio link delivers them). The latency τ is a ring buffer
//! of past setpoints; a τ that is not a whole number of periods is interpolated linearly between the
//! two neighbouring buffered setpoints.
//!
//! Integration: each period is split into `substeps` equal steps; in each the linear dynamics are
//! advanced with their exact transition matrix (stable for any period and exact while no limit is
//! active). If the step's mean acceleration exceeds `a_max` or the new speed exceeds `v_max`
//! (Euclidean norms), the velocity change is scaled back onto the limit and the position advances
//! with the trapezoidal rule instead.
//!
//! Optional setpoint-velocity feed-forward (outside SPEC §4, off by default): with gain k the loop
//! is a PD on the error, ẍ = ω_d²(u − x) + 2ζ_d ω_d(k·u̇ − ẋ) with u = x_cmd(t − τ) and
//! u̇ = (u_k − u_{k−1})/T, the delayed command's change over the last period T. As u and u̇ are
//! held over the period, this is exactly SPEC §4's loop tracking u_eff = u + (2ζ_d k/ω_d)·u̇, so the
//! same exact update and limits run on u_eff. A setpoint ramp at speed v is followed
//! (2ζ_d(1 − k)/ω_d + τ + T/2)·v behind instead of (2ζ_d/ω_d + τ + T/2)·v: the SwarmTouch
//! Crazyflies follow slow drifts with far less lag than SPEC §4's loop has on fast moves, which
//! k expresses. k = 0 is SPEC §4 exactly (the same code path, bit for bit).
//!
//! State is stored as a structure of arrays (one array per axis) so the update loop vectorises.
//!
//! ## References
//! - SPEC §4; defaults from the pooled calibration of the SwarmTouch Crazyflie flights
//!   (`swarmgear_optimizer::calibration`): ω_d 3.22 rad/s, ζ_d 0.57, τ 0 (SPEC quotes
//!   ω_d ≈ 3–4.5, ζ_d ≈ 0.6, τ ≈ 0.03–0.08 s), 0.039 m RMS left unexplained.

use nalgebra::Matrix2;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::Vec3;
use crate::impedance::expm2;
use crate::simd::simd_dispatch;

pub mod cascade;
pub mod disturbance;
mod lanes;
mod one;
mod params;
pub(crate) use cascade::lanes::CascadeLanes;
pub use cascade::{AxisState, AxisStep, CascadeAxis, CascadeFleet, CascadeParams};
pub use disturbance::{GaussMarkov, GaussMarkovParams};
pub(crate) use lanes::DroneLanes;
pub(crate) use one::OneDrone;
use one::{Limits, feedforward};
pub use params::{DroneError, DroneParams};

/// Per-axis positions and velocities, and the setpoint slot to write, of
/// [`DroneFleet::state_and_slot`].
pub(crate) type StateAndSlot<'a> = ([&'a [f64]; 3], [&'a [f64]; 3], [&'a mut [f64]; 3]);

/// A fleet of identical follower drones, stepped together at the control period.
#[derive(Debug, Clone)]
pub struct DroneFleet {
    params: DroneParams,
    dt: f64,
    n: usize,
    /// Exact transition of (x − x_cmd, ẋ) over one sub-step.
    phi: Matrix2<f64>,
    h: f64,
    delay_steps: usize,
    delay_frac: f64,
    pos: [Vec<f64>; 3],
    vel: [Vec<f64>; 3],
    /// Ring buffer of setpoints: slot s holds drone i at `s * n + i`.
    history: [Vec<f64>; 3],
    slots: usize,
    head: usize,
    cmd: [Vec<f64>; 3],
    /// Feed-forward coefficient on u_k − u_{k−1}: 2ζk/(ωT) (0: SPEC §4's path).
    ff: f64,
}

impl DroneFleet {
    /// A fleet at rest at `initial`, with the latency buffer filled with those positions.
    pub fn new(params: &DroneParams, dt: f64, initial: &[Vec3]) -> Result<Self, DroneError> {
        params.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(DroneError::InvalidPeriod { dt });
        }
        let n = initial.len();
        let h = dt / params.substeps as f64;
        let w = params.omega;
        let a = Matrix2::new(0.0, 1.0, -w * w, -2.0 * params.zeta * w);
        let delay = params.latency / dt;
        // Whole periods of delay and the fraction between them; the buffer keeps one extra slot for
        // the interpolation and one for the setpoint being pushed, and with feed-forward one more
        // for the previous period's delayed command (u_{k−1}, interpolated like u_k).
        let delay_steps = (delay + 1e-9).floor();
        let delay_frac = (delay - delay_steps).max(0.0);
        let delay_steps = delay_steps as usize;
        let k = params.velocity_feedforward;
        let slots = delay_steps + if k > 0.0 { 3 } else { 2 };
        let ff = if k > 0.0 { 2.0 * params.zeta * k / (params.omega * dt) } else { 0.0 };
        let mut fleet = Self {
            params: *params,
            dt,
            n,
            phi: expm2(&a, h),
            h,
            delay_steps,
            delay_frac,
            pos: std::array::from_fn(|_| vec![0.0; n]),
            vel: std::array::from_fn(|_| vec![0.0; n]),
            history: std::array::from_fn(|_| vec![0.0; n * slots]),
            slots,
            head: 0,
            cmd: std::array::from_fn(|_| vec![0.0; n]),
            ff,
        };
        fleet.reset(initial)?;
        Ok(fleet)
    }

    /// Put every drone at rest at `initial` and fill the latency buffer with those positions.
    pub fn reset(&mut self, initial: &[Vec3]) -> Result<(), DroneError> {
        if initial.len() != self.n {
            return Err(DroneError::SizeMismatch {
                what: "initial positions",
                got: initial.len(),
                drones: self.n,
            });
        }
        if let Some(index) = initial.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(DroneError::NonFiniteInitial { index });
        }
        for (ax, (pos, vel)) in self.pos.iter_mut().zip(self.vel.iter_mut()).enumerate() {
            for (i, p) in initial.iter().enumerate() {
                pos[i] = p[ax];
                vel[i] = 0.0;
            }
            for s in 0..self.slots {
                for (i, p) in initial.iter().enumerate() {
                    self.history[ax][s * self.n + i] = p[ax];
                }
            }
        }
        self.head = 0;
        Ok(())
    }

    /// Number of drones.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the fleet has no drones.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The parameters.
    pub fn params(&self) -> &DroneParams {
        &self.params
    }

    /// The control period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// True position of drone i, m.
    pub fn position(&self, i: usize) -> Vec3 {
        Vec3::new(self.pos[0][i], self.pos[1][i], self.pos[2][i])
    }

    /// True velocity of drone i, m/s.
    pub fn velocity(&self, i: usize) -> Vec3 {
        Vec3::new(self.vel[0][i], self.vel[1][i], self.vel[2][i])
    }

    /// Per-axis position arrays (x, y, z), m.
    pub fn positions_soa(&self) -> &[Vec<f64>; 3] {
        &self.pos
    }

    /// Per-axis velocity arrays, m/s.
    pub fn velocities_soa(&self) -> &[Vec<f64>; 3] {
        &self.vel
    }

    /// Copy true positions and velocities out (slices of length `len()`; shorter slices are
    /// filled as far as they go).
    pub fn state_into(&self, positions: &mut [Vec3], velocities: &mut [Vec3]) {
        for (i, p) in positions.iter_mut().enumerate().take(self.n) {
            *p = Vec3::new(self.pos[0][i], self.pos[1][i], self.pos[2][i]);
        }
        for (i, v) in velocities.iter_mut().enumerate().take(self.n) {
            *v = Vec3::new(self.vel[0][i], self.vel[1][i], self.vel[2][i]);
        }
    }

    /// Measured positions: true positions plus seeded Gaussian noise of `noise_std` per axis (no
    /// draws when it is 0).
    pub fn measure_into<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut [Vec3]) {
        let s = self.params.noise_std;
        for (i, p) in out.iter_mut().enumerate().take(self.n) {
            *p = Vec3::new(self.pos[0][i], self.pos[1][i], self.pos[2][i]);
            if s > 0.0 {
                for c in p.iter_mut() {
                    let z: f64 = StandardNormal.sample(rng);
                    *c += s * z;
                }
            }
        }
    }

    /// Receive this period's setpoints (one per drone) and advance every drone by one period.
    pub fn step(&mut self, setpoints: &[Vec3]) -> Result<(), DroneError> {
        if setpoints.len() != self.n {
            return Err(DroneError::SizeMismatch { what: "setpoints", got: setpoints.len(), drones: self.n });
        }
        let n = self.n;
        let base = self.head * n;
        for ax in 0..3 {
            let slot = &mut self.history[ax][base..base + n];
            for (h, s) in slot.iter_mut().zip(setpoints) {
                *h = s[ax];
            }
        }
        self.advance();
        Ok(())
    }

    /// True positions, velocities and the coming period's setpoint slot at once (per axis, length
    /// `len()` each), for a loop that reads the state while it writes the setpoints.
    pub(crate) fn state_and_slot(&mut self) -> StateAndSlot<'_> {
        let n = self.n;
        let base = self.head * n;
        let [hx, hy, hz] = &mut self.history;
        let slot = [&mut hx[base..base + n], &mut hy[base..base + n], &mut hz[base..base + n]];
        let pos = [&self.pos[0][..n], &self.pos[1][..n], &self.pos[2][..n]];
        let vel = [&self.vel[0][..n], &self.vel[1][..n], &self.vel[2][..n]];
        (pos, vel, slot)
    }

    /// Measured positions into per-axis arrays: like [`DroneFleet::measure_into`], with the same
    /// draws in the same order (follower by follower, x, y, z).
    pub fn measure_soa_into<R: Rng + ?Sized>(&self, rng: &mut R, out: [&mut [f64]; 3]) {
        let s = self.params.noise_std;
        let [ox, oy, oz] = out;
        let n = self.n.min(ox.len()).min(oy.len()).min(oz.len());
        let (ox, oy, oz) = (&mut ox[..n], &mut oy[..n], &mut oz[..n]);
        ox.copy_from_slice(&self.pos[0][..n]);
        oy.copy_from_slice(&self.pos[1][..n]);
        oz.copy_from_slice(&self.pos[2][..n]);
        if s > 0.0 {
            let mut draw = || -> f64 {
                let z: f64 = StandardNormal.sample(&mut *rng);
                s * z
            };
            for i in 0..n {
                ox[i] += draw();
                oy[i] += draw();
                oz[i] += draw();
            }
        }
    }

    /// Advance every drone by one period with the setpoints written into [`DroneFleet::state_and_slot`]'s slot.
    pub(crate) fn advance_period(&mut self) {
        self.advance();
    }

    /// Like [`DroneFleet::step`] with per-axis setpoint arrays (each of length `len()`).
    pub fn step_soa(&mut self, setpoints: [&[f64]; 3]) -> Result<(), DroneError> {
        let n = self.n;
        for (ax, s) in setpoints.iter().enumerate() {
            if s.len() != n {
                return Err(DroneError::SizeMismatch { what: "setpoints", got: s.len(), drones: n });
            }
            let base = self.head * n;
            self.history[ax][base..base + n].copy_from_slice(s);
        }
        self.advance();
        Ok(())
    }

    /// Drone `i` taken out as plain scalars (state, latency buffer, limits): drone 0 for a tight
    /// loop that simulates one drone for a whole symmetric fleet ([`DroneFleet::put_one`] writes
    /// it back), or any drone as the start of its lanes in a batch of candidates.
    pub(crate) fn take(&self, i: usize) -> OneDrone {
        let n = self.n;
        OneDrone {
            p: std::array::from_fn(|ax| self.pos[ax][i]),
            v: std::array::from_fn(|ax| self.vel[ax][i]),
            history: (0..self.slots).map(|s| std::array::from_fn(|ax| self.history[ax][s * n + i])).collect(),
            head: self.head,
            delay_steps: self.delay_steps,
            delay_frac: self.delay_frac,
            lim: Limits::new(self.phi, self.h, &self.params),
            substeps: self.params.substeps,
            ff: self.ff,
        }
    }

    /// Drone 0's state and latency buffer from `one` (taken from this fleet by
    /// [`DroneFleet::take`]).
    pub(crate) fn put_one(&mut self, one: &OneDrone) {
        let n = self.n;
        for ax in 0..3 {
            self.pos[ax][0] = one.p[ax];
            self.vel[ax][0] = one.v[ax];
            for (s, h) in one.history.iter().enumerate() {
                self.history[ax][s * n] = h[ax];
            }
        }
        self.head = one.head;
    }

    fn advance(&mut self) {
        let n = self.n;
        let slots = self.slots;
        // Delayed command: (1 − f)·c[k − m] + f·c[k − m − 1]; slot arithmetic without division.
        let wrap = |s: usize| if s >= slots { s - slots } else { s };
        let s0 = wrap(self.head + slots - self.delay_steps);
        let s1 = wrap(s0 + slots - 1);
        let f = self.delay_frac;
        self.head = wrap(self.head + 1);
        if self.ff != 0.0 {
            self.advance_feedforward(s0, s1, wrap(s1 + slots - 1));
            return;
        }
        if f == 0.0 {
            // A whole number of periods: fly the buffered setpoint directly.
            for _ in 0..self.params.substeps {
                let [hx, hy, hz] = &self.history;
                let c = [&hx[s0 * n..s0 * n + n], &hy[s0 * n..s0 * n + n], &hz[s0 * n..s0 * n + n]];
                substep(self.phi, self.h, &self.params, &mut self.pos, &mut self.vel, c);
            }
            return;
        }
        for ax in 0..3 {
            let h = &self.history[ax];
            let (c0, c1) = (&h[s0 * n..s0 * n + n], &h[s1 * n..s1 * n + n]);
            for ((c, &a), &b) in self.cmd[ax].iter_mut().zip(c0).zip(c1) {
                *c = (1.0 - f) * a + f * b;
            }
        }
        for _ in 0..self.params.substeps {
            let [cx, cy, cz] = &self.cmd;
            substep(self.phi, self.h, &self.params, &mut self.pos, &mut self.vel, [cx, cy, cz]);
        }
    }

    /// One period with feed-forward: u_eff = u_k + g·(u_k − u_{k−1}) into the scratch commands
    /// (u from slots `s0`, `s1`; u_{k−1} from `s1`, `s2`, interpolated alike), then the SPEC update.
    fn advance_feedforward(&mut self, s0: usize, s1: usize, s2: usize) {
        let n = self.n;
        let (f, g) = (self.delay_frac, self.ff);
        for ax in 0..3 {
            let h = &self.history[ax];
            let (c0, c1, c2) = (&h[s0 * n..s0 * n + n], &h[s1 * n..s1 * n + n], &h[s2 * n..s2 * n + n]);
            let out = &mut self.cmd[ax][..n];
            if f == 0.0 {
                for i in 0..n {
                    out[i] = feedforward(c0[i], c1[i], g);
                }
            } else {
                for i in 0..n {
                    let u = (1.0 - f) * c0[i] + f * c1[i];
                    let prev = (1.0 - f) * c1[i] + f * c2[i];
                    out[i] = feedforward(u, prev, g);
                }
            }
        }
        for _ in 0..self.params.substeps {
            let [cx, cy, cz] = &self.cmd;
            substep(self.phi, self.h, &self.params, &mut self.pos, &mut self.vel, [cx, cy, cz]);
        }
    }
}

simd_dispatch! {
    /// One sub-step of every drone (positions `p*`, velocities `v*`, per axis) towards the commands
    /// `c*`, in the widest vector copy the CPU runs (see [`crate::simd`]). Each array is an argument
    /// of its own so that the loop runs without run-time overlap checks.
    #[allow(clippy::too_many_arguments)]
    fn substep_axes(
        lim: &Limits,
        px: &mut [f64],
        py: &mut [f64],
        pz: &mut [f64],
        vx: &mut [f64],
        vy: &mut [f64],
        vz: &mut [f64],
        cx: &[f64],
        cy: &[f64],
        cz: &[f64],
    ) {
        let n = cx.len();
        if n == 1 {
            // One drone (the symmetric star): scalar code without the vector loop's set-up.
            let (p, v) = lim.track([px[0], py[0], pz[0]], [vx[0], vy[0], vz[0]], [cx[0], cy[0], cz[0]]);
            (px[0], py[0], pz[0]) = (p[0], p[1], p[2]);
            (vx[0], vy[0], vz[0]) = (v[0], v[1], v[2]);
            return;
        }
        let (px, py, pz) = (&mut px[..n], &mut py[..n], &mut pz[..n]);
        let (vx, vy, vz) = (&mut vx[..n], &mut vy[..n], &mut vz[..n]);
        let (cy, cz) = (&cy[..n], &cz[..n]);
        for i in 0..n {
            let (p, v) = lim.track([px[i], py[i], pz[i]], [vx[i], vy[i], vz[i]], [cx[i], cy[i], cz[i]]);
            (px[i], py[i], pz[i]) = (p[0], p[1], p[2]);
            (vx[i], vy[i], vz[i]) = (v[0], v[1], v[2]);
        }
    }
}

/// One sub-step of every drone towards the commands `c` (per-axis arrays).
fn substep(
    phi: Matrix2<f64>,
    h: f64,
    params: &DroneParams,
    pos: &mut [Vec<f64>; 3],
    vel: &mut [Vec<f64>; 3],
    c: [&[f64]; 3],
) {
    let lim = Limits::new(phi, h, params);
    let [px, py, pz] = pos;
    let [vx, vy, vz] = vel;
    let [cx, cy, cz] = c;
    substep_axes(&lim, px, py, pz, vx, vy, vz, cx, cy, cz);
}

#[cfg(test)]
mod tests;
