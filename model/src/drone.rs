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
pub use cascade::{AxisState, AxisStep, CascadeAxis, CascadeFleet, CascadeParams};
pub use disturbance::{GaussMarkov, GaussMarkovParams};

/// Largest setpoint latency, s (see [`DroneParams::MAX_LATENCY_S`]).
const MAX_LATENCY_S: f64 = 2.0;
/// Most integration substeps per control period.
const MAX_SUBSTEPS: usize = 64;

/// The follower model's parameters (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DroneParams {
    /// Closed-loop natural frequency ω_d, rad/s (> 0). Default 3.22 (pooled SwarmTouch fit).
    pub omega: f64,
    /// Closed-loop damping ratio ζ_d (> 0). Default 0.57 (pooled SwarmTouch fit).
    pub zeta: f64,
    /// Setpoint latency τ, s (≥ 0). Default 0: the pooled SwarmTouch fit sits on the lower bound
    /// (the logged setpoints carry no latency beyond the loop's own lag).
    pub latency: f64,
    /// Speed limit, m/s (> 0, Euclidean norm). Default 1.0 (not constrained by the SwarmTouch
    /// flights, which never need more than 0.62 m/s).
    pub v_max: f64,
    /// Acceleration limit, m/s² (> 0, Euclidean norm). Default 4.0 (not constrained by the
    /// SwarmTouch flights, which never need more than 2.6 m/s²).
    pub a_max: f64,
    /// Standard deviation of the measured-position noise per axis, m (≥ 0). Default 0.
    pub noise_std: f64,
    /// Integration sub-steps per control period (≥ 1). Default 1: the exact transition needs none;
    /// more resolve limit saturation more finely.
    pub substeps: usize,
    /// Setpoint-velocity feed-forward gain k, dimensionless (in [0, 2]). Default 0: SPEC §4's
    /// model exactly. With k > 0 the loop is ẍ = ω_d²(u − x) + 2ζ_d ω_d(k·u̇ − ẋ) (see the module
    /// docs): k = 1 removes the loop's own ramp lag 2ζ_d/ω_d. Absent in old model files (0).
    #[serde(default)]
    pub velocity_feedforward: f64,
}

/// Invalid drone input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DroneError {
    /// A parameter is NaN or infinite.
    #[error("drone parameter {name} is not finite ({value})")]
    NonFinite { name: &'static str, value: f64 },
    /// A parameter is out of its range.
    #[error("drone parameter {name} = {value} is out of range ({requirement})")]
    OutOfRange { name: &'static str, value: f64, requirement: &'static str },
    /// The control period must be finite and > 0.
    #[error("control period {dt} s must be finite and > 0")]
    InvalidPeriod { dt: f64 },
    /// A slice has the wrong number of drones.
    #[error("{what} has {got} entries for {drones} drones")]
    SizeMismatch { what: &'static str, got: usize, drones: usize },
    /// An initial position is not finite.
    #[error("initial position of drone {index} is not finite")]
    NonFiniteInitial { index: usize },
}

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

impl Default for DroneParams {
    fn default() -> Self {
        // Pooled fit of the 12 SwarmTouch drone logs (4 flights × 3 Crazyflies, 462.6 s of steady
        // flight, 26 315 Vicon samples; `swarmgear calibrate drones`): ω 3.2205 rad/s, ζ 0.5696,
        // τ 0 s, RMS 3-D error 0.0387 m (x 0.032, y 0.021, z 0.006; 0.0223 m per axis unexplained)
        // against 0.0630 m for the naive "at the setpoint" (0.0400 m if it is granted its best
        // clock offset, 0.365 s). Noise stays 0 by default so that
        // simulations are deterministic unless asked.
        Self {
            omega: 3.22,
            zeta: 0.57,
            latency: 0.0,
            v_max: 1.0,
            a_max: 4.0,
            noise_std: 0.0,
            substeps: 1,
            velocity_feedforward: 0.0,
        }
    }
}

impl DroneParams {
    /// Check finiteness and ranges.
    /// Largest setpoint latency a follower model may have, s: beyond it the latency buffer (one
    /// slot per control period) stops describing a radio link.
    pub const MAX_LATENCY_S: f64 = MAX_LATENCY_S;

    /// Checks every field's range, physical bounds included (latency ≤ 2 s, 1–64 substeps).
    pub fn validate(&self) -> Result<(), DroneError> {
        let fields = [
            ("omega", self.omega, true),
            ("zeta", self.zeta, true),
            ("latency", self.latency, false),
            ("v_max", self.v_max, true),
            ("a_max", self.a_max, true),
            ("noise_std", self.noise_std, false),
        ];
        for (name, value, strict) in fields {
            if !value.is_finite() {
                return Err(DroneError::NonFinite { name, value });
            }
            if (strict && value <= 0.0) || value < 0.0 {
                let requirement = if strict { "> 0" } else { ">= 0" };
                return Err(DroneError::OutOfRange { name, value, requirement });
            }
        }
        if self.latency > MAX_LATENCY_S {
            return Err(DroneError::OutOfRange {
                name: "latency",
                value: self.latency,
                requirement: "<= 2 s (a radio link that late is a lost link, not a latency)",
            });
        }
        if self.substeps == 0 || self.substeps > MAX_SUBSTEPS {
            return Err(DroneError::OutOfRange {
                name: "substeps",
                value: self.substeps as f64,
                requirement: "in 1..=64",
            });
        }
        let k = self.velocity_feedforward;
        if !k.is_finite() {
            return Err(DroneError::NonFinite { name: "velocity_feedforward", value: k });
        }
        if !(0.0..=2.0).contains(&k) {
            return Err(DroneError::OutOfRange {
                name: "velocity_feedforward",
                value: k,
                requirement: "in [0, 2]",
            });
        }
        Ok(())
    }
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

    /// Drone 0 taken out as plain scalars (state, latency buffer, limits) for a tight loop that
    /// simulates one drone for a whole symmetric fleet; [`DroneFleet::put_one`] writes it back.
    pub(crate) fn take_one(&self) -> OneDrone {
        let n = self.n;
        OneDrone {
            p: std::array::from_fn(|ax| self.pos[ax][0]),
            v: std::array::from_fn(|ax| self.vel[ax][0]),
            history: (0..self.slots).map(|s| std::array::from_fn(|ax| self.history[ax][s * n])).collect(),
            head: self.head,
            delay_steps: self.delay_steps,
            delay_frac: self.delay_frac,
            lim: Limits::new(self.phi, self.h, &self.params),
            substeps: self.params.substeps,
            ff: self.ff,
        }
    }

    /// Drone 0's state and latency buffer from `one` (taken from this fleet by
    /// [`DroneFleet::take_one`]).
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

/// The command SPEC §4's loop tracks to realise feed-forward gain `g` = 2ζk/(ωT): u + g·(u − u_prev).
#[inline(always)]
fn feedforward(u: f64, prev: f64, g: f64) -> f64 {
    u + g * (u - prev)
}

simd_dispatch! {
    /// One sub-step of every drone towards the commands `c` (per-axis arrays), in the widest
    /// vector copy the CPU runs (see [`crate::simd`]).
    fn substep(
        phi: Matrix2<f64>,
        h: f64,
        params: &DroneParams,
        pos: &mut [Vec<f64>; 3],
        vel: &mut [Vec<f64>; 3],
        c: [&[f64]; 3],
    ) => substep_kernel
}

/// The body of [`substep`].
#[inline(always)]
fn substep_kernel(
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
    let (cx, cy, cz) = (&cx[..n], &cy[..n], &cz[..n]);
    for i in 0..n {
        let (p, v) = lim.track([px[i], py[i], pz[i]], [vx[i], vy[i], vz[i]], [cx[i], cy[i], cz[i]]);
        (px[i], py[i], pz[i]) = (p[0], p[1], p[2]);
        (vx[i], vy[i], vz[i]) = (v[0], v[1], v[2]);
    }
}

/// One drone as plain scalars: the same buffer, delay and sub-step arithmetic as
/// [`DroneFleet::step`] without its per-array set-up, for a fleet of one.
#[derive(Debug, Clone)]
pub(crate) struct OneDrone {
    p: [f64; 3],
    v: [f64; 3],
    /// Ring buffer of setpoints, one slot per period.
    history: Vec<[f64; 3]>,
    head: usize,
    delay_steps: usize,
    delay_frac: f64,
    lim: Limits,
    substeps: usize,
    /// Feed-forward coefficient, as the fleet's (0: SPEC §4's path).
    ff: f64,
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
    /// [`DroneFleet`] computes it.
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

/// The per-sub-step constants of [`substep`].
#[derive(Debug, Clone, Copy)]
struct Limits {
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
    fn new(phi: Matrix2<f64>, h: f64, params: &DroneParams) -> Self {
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
    fn track(&self, p: [f64; 3], u: [f64; 3], c: [f64; 3]) -> ([f64; 3], [f64; 3]) {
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

#[cfg(test)]
mod tests;
