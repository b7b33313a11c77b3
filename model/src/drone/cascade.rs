//! The cascaded follower model (outside SPEC §4): per axis, a position loop that commands a
//! velocity, a velocity loop with integral action that commands an acceleration, a first-order
//! attitude/thrust lag, a setpoint latency and velocity/acceleration (tilt) limits — the structure
//! of a quadrotor PID position controller such as the Crazyflie firmware's, with fitted parameters.
//!
//! Per axis, with u = the setpoint delayed by the latency and w = the setpoint stream's velocity
//! (difference of the last two setpoints over their interval, delayed alike):
//!
//! ```text
//! v_ref = sat(k_p (u − x) + k_ff w, v_max)        position loop + setpoint-velocity feed-forward
//! a_c   = sat(k_v (v_ref − v) + k_i I, a_max)      velocity loop, I = ∫(v_ref − v)
//! ȧ     = (a_c − a) / T_a                          attitude (x, y) or thrust (z) response
//! ẍ     = a
//! ```
//!
//! While no limit is active the axis is linear in (x, v, a, I) with inputs (u, w); the inputs are
//! held over each step (they are the setpoint's and its velocity's averages over the delayed step,
//! which for a fractional delay is the linear interpolation of the two neighbouring setpoints), so
//! the step is advanced with the exact transition of the augmented system (matrix exponential,
//! computed once). When v_ref or a_c saturates, the step is integrated with the limited command
//! instead: the lag exactly, velocity and position by the trapezoidal rule, and the integrator is
//! frozen while a_c is saturated (anti-windup, as a PID with an output limit does).
//!
//! Limits are per axis: a quadrotor's roll and pitch commands are limited separately, so the
//! horizontal acceleration limit is g·tan(tilt_max) per axis; z's is the thrust margin.
//!
//! With k_i = 0 and T_a → 0 this is SPEC §4's loop with the feed-forward gain: ω_d² = k_v k_p,
//! 2ζ_d ω_d = k_v (the tests check that against [`super::DroneFleet`]). A ramp at speed s is followed
//! (1 − k_ff)·s/k_p + τ behind once the integrator has settled (the velocity loop's own lag is
//! integrated away), which is what lets it follow slow drift closely and fast moves with lag.
//!
//! ## References
//! - Bitcraze, crazyflie-firmware, `position_controller_pid.c` (structure only: cascaded position
//!   and velocity PIDs with setpoint-velocity feed-forward and output limits).
//! - C. Moler, C. Van Loan, "Nineteen dubious ways to compute the exponential of a matrix, twenty-five
//!   years later", SIAM Review 45 (2003), §10 (inputs held over a step: the augmented exponential).

use nalgebra::{SMatrix, SVector};

use super::DroneError;
use crate::Vec3;

/// Standard gravity, m/s² (the tilt a horizontal acceleration limit stands for).
pub const GRAVITY: f64 = 9.81;

/// One axis of the cascaded model (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CascadeAxis {
    /// Position-loop gain k_p, 1/s (> 0).
    pub kp: f64,
    /// Velocity-loop gain k_v, 1/s (> 0).
    pub kv: f64,
    /// Velocity-loop integral gain k_i, 1/s² (≥ 0).
    pub ki: f64,
    /// Attitude (x, y) or thrust (z) response time constant T_a, s (> 0).
    pub lag_s: f64,
    /// Setpoint-velocity feed-forward gain k_ff (in [0, 2]; 1 is the firmware's full feed-forward).
    pub feedforward: f64,
    /// Setpoint latency τ, s (≥ 0).
    pub latency: f64,
    /// Velocity-reference limit, m/s (> 0).
    pub v_max: f64,
    /// Acceleration-command limit, m/s² (> 0); horizontally g·tan(tilt_max).
    pub a_max: f64,
}

/// The cascaded model for x, y and z (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CascadeParams {
    /// x, y, z.
    pub axes: [CascadeAxis; 3],
    /// Standard deviation of the measured-position noise per axis, m (≥ 0).
    pub noise_std: f64,
}

impl Default for CascadeAxis {
    /// A generic start (not a fit): a loop near SPEC §4's bandwidth with full feed-forward.
    fn default() -> Self {
        Self {
            kp: 1.5,
            kv: 4.0,
            ki: 1.0,
            lag_s: 0.1,
            feedforward: 1.0,
            latency: 0.05,
            v_max: 1.0,
            a_max: 4.0,
        }
    }
}

impl CascadeAxis {
    /// Check finiteness and ranges; `axis` names the axis in the error.
    pub fn validate(&self) -> Result<(), DroneError> {
        let fields = [
            ("cascade.kp", self.kp, true),
            ("cascade.kv", self.kv, true),
            ("cascade.ki", self.ki, false),
            ("cascade.lag_s", self.lag_s, true),
            ("cascade.latency", self.latency, false),
            ("cascade.v_max", self.v_max, true),
            ("cascade.a_max", self.a_max, true),
        ];
        super::params::check_fields(&fields)?;
        let k = self.feedforward;
        if !k.is_finite() {
            return Err(DroneError::NonFinite { name: "cascade.feedforward", value: k });
        }
        if !(0.0..=2.0).contains(&k) {
            return Err(DroneError::OutOfRange {
                name: "cascade.feedforward",
                value: k,
                requirement: "in [0, 2]",
            });
        }
        Ok(())
    }

    /// Lag behind a setpoint ramp per m/s of its speed once the integrator has settled, s:
    /// (1 − k_ff)/k_p + τ (half the setpoint period comes on top from the hold).
    pub fn ramp_lag_s(&self) -> f64 {
        (1.0 - self.feedforward) / self.kp + self.latency
    }

    /// The tilt an acceleration limit stands for, degrees: atan(a_max / g).
    pub fn tilt_deg(&self) -> f64 {
        (self.a_max / GRAVITY).atan().to_degrees()
    }
}

impl Default for CascadeParams {
    fn default() -> Self {
        Self { axes: [CascadeAxis::default(); 3], noise_std: 0.0 }
    }
}

impl CascadeParams {
    /// Check every axis and the noise.
    pub fn validate(&self) -> Result<(), DroneError> {
        for a in &self.axes {
            a.validate()?;
        }
        if !self.noise_std.is_finite() {
            return Err(DroneError::NonFinite { name: "cascade.noise_std", value: self.noise_std });
        }
        if self.noise_std < 0.0 {
            return Err(DroneError::OutOfRange {
                name: "cascade.noise_std",
                value: self.noise_std,
                requirement: ">= 0",
            });
        }
        Ok(())
    }
}

/// One axis's state: position, velocity, acceleration and the velocity-error integral.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AxisState {
    /// Position, m.
    pub x: f64,
    /// Velocity, m/s.
    pub v: f64,
    /// Acceleration, m/s².
    pub a: f64,
    /// ∫(v_ref − v), m.
    pub i: f64,
}

/// One axis discretised for a step h: the exact transition and the limited-step constants.
#[derive(Debug, Clone, Copy)]
pub struct AxisStep {
    axis: CascadeAxis,
    h: f64,
    /// State transition (x, v, a, I).
    phi: SMatrix<f64, 4, 4>,
    /// Input matrix for (u, w).
    gamma: SMatrix<f64, 4, 2>,
    /// exp(−h/T_a) and the lag's mean over the step, T_a/h·(1 − exp(−h/T_a)).
    decay: f64,
    mean_decay: f64,
}

impl AxisStep {
    /// Discretise `axis` (validated by the caller) for steps of `h` s (> 0).
    pub fn new(axis: &CascadeAxis, h: f64) -> Self {
        let CascadeAxis { kp, kv, ki, lag_s, feedforward: kff, .. } = *axis;
        let t = 1.0 / lag_s;
        // Augmented [state; inputs] with the inputs constant: exp of the 6×6 block gives Φ and Γ.
        // Rows: ẋ = v; v̇ = a; ȧ = (k_v(k_p(u − x) + k_ff w − v) + k_i I − a)/T_a;
        //       İ = k_p(u − x) + k_ff w − v.
        let mut m = SMatrix::<f64, 6, 6>::zeros();
        m[(0, 1)] = 1.0;
        m[(1, 2)] = 1.0;
        m[(2, 0)] = -kv * kp * t;
        m[(2, 1)] = -kv * t;
        m[(2, 2)] = -t;
        m[(2, 3)] = ki * t;
        m[(2, 4)] = kv * kp * t;
        m[(2, 5)] = kv * kff * t;
        m[(3, 0)] = -kp;
        m[(3, 1)] = -1.0;
        m[(3, 4)] = kp;
        m[(3, 5)] = kff;
        let e = (m * h).exp();
        let phi = e.fixed_view::<4, 4>(0, 0).into_owned();
        let gamma = e.fixed_view::<4, 2>(0, 4).into_owned();
        let decay = (-h * t).exp();
        Self { axis: *axis, h, phi, gamma, decay, mean_decay: (1.0 - decay) * lag_s / h }
    }

    /// The axis parameters.
    pub fn axis(&self) -> &CascadeAxis {
        &self.axis
    }

    /// The velocity reference and acceleration command at state `s` with inputs (u, w), unlimited.
    #[inline(always)]
    pub fn demands(&self, s: &AxisState, u: f64, w: f64) -> (f64, f64) {
        let a = &self.axis;
        let v_ref = a.kp * (u - s.x) + a.feedforward * w;
        (v_ref, a.kv * (v_ref - s.v) + a.ki * s.i)
    }

    /// Advance `s` by one step with setpoint `u` and setpoint velocity `w` held over it.
    #[inline(always)]
    pub fn step(&self, s: &mut AxisState, u: f64, w: f64) {
        let a = &self.axis;
        let (v_ref, a_c) = self.demands(s, u, w);
        if v_ref.abs() <= a.v_max && a_c.abs() <= a.a_max {
            let y = self.phi * SVector::<f64, 4>::new(s.x, s.v, s.a, s.i)
                + self.gamma * SVector::<f64, 2>::new(u, w);
            (s.x, s.v, s.a, s.i) = (y[0], y[1], y[2], y[3]);
            return;
        }
        let v_ref = v_ref.clamp(-a.v_max, a.v_max);
        let e_v = v_ref - s.v;
        let raw = a.kv * e_v + a.ki * s.i;
        let a_c = raw.clamp(-a.a_max, a.a_max);
        if raw == a_c {
            s.i += self.h * e_v;
        }
        let mean_a = a_c + (s.a - a_c) * self.mean_decay;
        s.a = a_c + (s.a - a_c) * self.decay;
        let v_new = s.v + self.h * mean_a;
        s.x += 0.5 * self.h * (s.v + v_new);
        s.v = v_new;
    }
}

/// A fleet of cascaded followers stepped at the control period: setpoints arrive once per period
/// and are held; latency is a ring buffer of past setpoints (per-axis delays, interpolated between
/// whole periods), the setpoint velocity is the difference of the last two delayed setpoints over
/// the period. Drones may fly different models (an ensemble of calibrated drones): each model is
/// discretised once and every drone names its model.
#[derive(Debug, Clone)]
pub struct CascadeFleet {
    models: Vec<FleetModel>,
    /// Model index of each drone.
    model_of: Vec<usize>,
    dt: f64,
    state: Vec<[AxisState; 3]>,
    /// Ring buffer: slot s holds every drone's setpoint at `s * n + i`.
    history: Vec<Vec3>,
    slots: usize,
    head: usize,
    /// Per model and axis, this step's three history slots (u_k's two and u_{k−1}'s extra one),
    /// computed once per step and model rather than per drone.
    taps: Vec<[[usize; 3]; 3]>,
}

/// One model of a fleet, discretised for its period.
#[derive(Debug, Clone)]
struct FleetModel {
    params: CascadeParams,
    steps: [AxisStep; 3],
    /// Whole periods and fraction of each axis's delay.
    delay: [(usize, f64); 3],
}

impl CascadeFleet {
    /// A fleet of identical drones at rest at `initial`, the latency buffer filled with those
    /// positions.
    pub fn new(params: &CascadeParams, dt: f64, initial: &[Vec3]) -> Result<Self, DroneError> {
        Self::mixed(std::slice::from_ref(params), &vec![0; initial.len()], dt, initial)
    }

    /// A fleet where drone i flies `models[model_of[i]]`, at rest at `initial`.
    pub fn mixed(
        models: &[CascadeParams],
        model_of: &[usize],
        dt: f64,
        initial: &[Vec3],
    ) -> Result<Self, DroneError> {
        for m in models {
            m.validate()?;
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(DroneError::InvalidPeriod { dt });
        }
        if model_of.len() != initial.len() {
            return Err(DroneError::SizeMismatch {
                what: "model assignments",
                got: model_of.len(),
                drones: initial.len(),
            });
        }
        if let Some(&bad) = model_of.iter().find(|&&m| m >= models.len()) {
            return Err(DroneError::OutOfRange {
                name: "cascade model index",
                value: bad as f64,
                requirement: "below the number of models",
            });
        }
        let models: Vec<FleetModel> = models
            .iter()
            .map(|params| FleetModel {
                params: *params,
                steps: params.axes.map(|a| AxisStep::new(&a, dt)),
                delay: params.axes.map(|a| {
                    let d = a.latency / dt;
                    let whole = (d + 1e-9).floor();
                    (whole as usize, (d - whole).max(0.0))
                }),
            })
            .collect();
        // u_k needs slots k − m and k − m − 1, w_k one more: m + 3 slots.
        let slots = models.iter().flat_map(|m| m.delay.iter().map(|d| d.0)).max().unwrap_or(0) + 3;
        let mut fleet = Self {
            taps: vec![[[0; 3]; 3]; models.len()],
            models,
            model_of: model_of.to_vec(),
            dt,
            state: vec![[AxisState::default(); 3]; initial.len()],
            history: vec![Vec3::zeros(); initial.len() * slots],
            slots,
            head: 0,
        };
        fleet.reset(initial)?;
        Ok(fleet)
    }

    /// Every drone at rest at `initial`, the buffer filled with those positions.
    pub fn reset(&mut self, initial: &[Vec3]) -> Result<(), DroneError> {
        let n = self.state.len();
        if initial.len() != n {
            return Err(DroneError::SizeMismatch {
                what: "initial positions",
                got: initial.len(),
                drones: n,
            });
        }
        if let Some(index) = initial.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(DroneError::NonFiniteInitial { index });
        }
        for (s, p) in self.state.iter_mut().zip(initial) {
            *s = std::array::from_fn(|ax| AxisState { x: p[ax], ..AxisState::default() });
        }
        for slot in 0..self.slots {
            self.history[slot * n..(slot + 1) * n].copy_from_slice(initial);
        }
        self.head = 0;
        Ok(())
    }

    /// The parameters of drone i.
    pub fn params_of(&self, i: usize) -> &CascadeParams {
        &self.models[self.model_of[i]].params
    }

    /// Number of drones.
    pub fn len(&self) -> usize {
        self.state.len()
    }

    /// Whether the fleet has no drones.
    pub fn is_empty(&self) -> bool {
        self.state.is_empty()
    }

    /// True position of drone i, m.
    pub fn position(&self, i: usize) -> Vec3 {
        let s = &self.state[i];
        Vec3::new(s[0].x, s[1].x, s[2].x)
    }

    /// True velocity of drone i, m/s.
    pub fn velocity(&self, i: usize) -> Vec3 {
        let s = &self.state[i];
        Vec3::new(s[0].v, s[1].v, s[2].v)
    }

    /// Full state of drone i per axis.
    pub fn axis_states(&self, i: usize) -> &[AxisState; 3] {
        &self.state[i]
    }

    /// Receive this period's setpoints and advance every drone by one period.
    pub fn step(&mut self, setpoints: &[Vec3]) -> Result<(), DroneError> {
        let n = self.state.len();
        if setpoints.len() != n {
            return Err(DroneError::SizeMismatch { what: "setpoints", got: setpoints.len(), drones: n });
        }
        let head = self.head;
        self.history[head * n..(head + 1) * n].copy_from_slice(setpoints);
        self.advance();
        Ok(())
    }

    /// Like [`CascadeFleet::step`] with per-axis setpoint arrays (each of length `len()`).
    pub fn step_soa(&mut self, setpoints: [&[f64]; 3]) -> Result<(), DroneError> {
        let n = self.state.len();
        if let Some(s) = setpoints.iter().find(|s| s.len() != n) {
            return Err(DroneError::SizeMismatch { what: "setpoints", got: s.len(), drones: n });
        }
        let base = self.head * n;
        for (i, h) in self.history[base..base + n].iter_mut().enumerate() {
            *h = Vec3::new(setpoints[0][i], setpoints[1][i], setpoints[2][i]);
        }
        self.advance();
        Ok(())
    }

    /// Per-axis positions and velocities into `pos` and `vel` (arrays of length `len()`).
    pub fn state_soa_into(&self, pos: [&mut [f64]; 3], vel: [&mut [f64]; 3]) {
        for (ax, (p, v)) in pos.into_iter().zip(vel).enumerate() {
            for ((p, v), s) in p.iter_mut().zip(v.iter_mut()).zip(&self.state) {
                (*p, *v) = (s[ax].x, s[ax].v);
            }
        }
    }

    fn advance(&mut self) {
        let n = self.state.len();
        let (slots, head) = (self.slots, self.head);
        // k ≤ m + 2 < slots: one wrap instead of a division per tap.
        let back = |k: usize| if head >= k { head - k } else { head + slots - k } * n;
        for (taps, model) in self.taps.iter_mut().zip(&self.models) {
            *taps = model.delay.map(|(m, _)| [back(m), back(m + 1), back(m + 2)]);
        }
        let inv_dt = 1.0 / self.dt;
        let history = &self.history;
        for (i, (st, &which)) in self.state.iter_mut().zip(&self.model_of).enumerate() {
            let (model, taps) = (&self.models[which], &self.taps[which]);
            for (ax, (step, tap)) in model.steps.iter().zip(taps).enumerate() {
                let f = model.delay[ax].1;
                let (c0, c1, c2) =
                    (history[tap[0] + i][ax], history[tap[1] + i][ax], history[tap[2] + i][ax]);
                let u = (1.0 - f) * c0 + f * c1;
                let prev = (1.0 - f) * c1 + f * c2;
                step.step(&mut st[ax], u, (u - prev) * inv_dt);
            }
        }
        self.head = if head + 1 == slots { 0 } else { head + 1 };
    }
}

#[path = "cascade_lanes.rs"]
pub(crate) mod lanes;

#[cfg(test)]
#[path = "cascade_tests.rs"]
mod tests;
