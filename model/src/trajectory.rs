//! Timestamped trajectories (the leader's path, every agent's simulated trace) and the generators of
//! reference paths: straight line, waypoints with a trapezoidal speed profile, the SPEC's
//! paper-square, and lawnmower coverage.
//!
//! A trajectory is at least two samples with finite, strictly increasing times and finite
//! positions, with an optional yaw on every sample. Between samples it is linear; outside its time
//! span it holds its end samples (a reference path starts and ends at rest).
//!
//! ## References
//! - SPEC §6 "paper-square" (Resolved): 1.0 m side at 1.0 m altitude, trapezoidal per side with
//!   v_max 0.65 m/s and a_max 0.8 m/s², 3.0 s dwell, counter-clockwise from the origin, 0.025 s.

use crate::Vec3;

/// One sample of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sample {
    /// Time, s.
    pub t: f64,
    /// Position, m (world frame).
    pub position: Vec3,
    /// Heading, rad (about z, from x towards y), if known.
    pub yaw: Option<f64>,
}

/// A validated trajectory: ≥ 2 samples, strictly increasing finite times, finite positions.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Trajectory {
    times: Vec<f64>,
    positions: Vec<Vec3>,
    yaws: Option<Vec<f64>>,
}

mod generators;

pub use generators::{
    LawnmowerSettings, MAX_LAWNMOWER_LANES, MIN_PERIOD_S, ProfileSettings, lawnmower, paper_square,
    paper_square_corners, straight_line, waypoints, waypoints_velocity,
};

/// Invalid trajectory input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// Fewer than two samples.
    #[error("a trajectory needs at least 2 samples, got {len}")]
    TooFewSamples { len: usize },
    /// Times and positions (or yaws) have different lengths.
    #[error("{what} has {got} entries but there are {times} times")]
    LengthMismatch { what: &'static str, got: usize, times: usize },
    /// A time is NaN or infinite.
    #[error("sample {index}: time {t} is not finite")]
    NonFiniteTime { index: usize, t: f64 },
    /// A position has a NaN or infinite coordinate.
    #[error("sample {index}: position is not finite")]
    NonFinitePosition { index: usize },
    /// A yaw is NaN or infinite.
    #[error("sample {index}: yaw {yaw} is not finite")]
    NonFiniteYaw { index: usize, yaw: f64 },
    /// Some samples have a yaw and others do not.
    #[error("sample {index}: yaw given on some samples but not on all")]
    MixedYaw { index: usize },
    /// Times do not strictly increase.
    #[error("sample {index}: time {t} does not follow {previous}")]
    NonMonotonic { index: usize, previous: f64, t: f64 },
    /// A query time is NaN or infinite.
    #[error("query time {t} is not finite")]
    NonFiniteQuery { t: f64 },
    /// A generator or resampling setting is out of range.
    #[error("{name} = {} is invalid ({requirement})", crate::shown::shown(.value))]
    InvalidParameter { name: &'static str, value: f64, requirement: &'static str },
    /// A waypoint path needs at least two points.
    #[error("a waypoint path needs at least 2 points, got {len}")]
    TooFewWaypoints { len: usize },
    /// A waypoint has a NaN or infinite coordinate.
    #[error("waypoint {index} is not finite")]
    NonFiniteWaypoint { index: usize },
}

impl Trajectory {
    /// Build from samples; either every sample has a yaw or none has.
    pub fn new(samples: &[Sample]) -> Result<Self, TrajectoryError> {
        let times = samples.iter().map(|s| s.t).collect();
        let positions = samples.iter().map(|s| s.position).collect();
        let has_yaw = samples.first().is_some_and(|s| s.yaw.is_some());
        let yaws = if has_yaw {
            let mut y = Vec::with_capacity(samples.len());
            for (index, s) in samples.iter().enumerate() {
                y.push(s.yaw.ok_or(TrajectoryError::MixedYaw { index })?);
            }
            Some(y)
        } else {
            if let Some(index) = samples.iter().position(|s| s.yaw.is_some()) {
                return Err(TrajectoryError::MixedYaw { index });
            }
            None
        };
        Self::from_parts(times, positions, yaws)
    }

    /// Build from parallel arrays of times, positions and (optionally) yaws.
    pub fn from_parts(
        times: Vec<f64>,
        positions: Vec<Vec3>,
        yaws: Option<Vec<f64>>,
    ) -> Result<Self, TrajectoryError> {
        if positions.len() != times.len() {
            return Err(TrajectoryError::LengthMismatch {
                what: "positions",
                got: positions.len(),
                times: times.len(),
            });
        }
        if let Some(y) = &yaws {
            if y.len() != times.len() {
                return Err(TrajectoryError::LengthMismatch {
                    what: "yaws",
                    got: y.len(),
                    times: times.len(),
                });
            }
            if let Some(index) = y.iter().position(|v| !v.is_finite()) {
                return Err(TrajectoryError::NonFiniteYaw { index, yaw: y[index] });
            }
        }
        if times.len() < 2 {
            return Err(TrajectoryError::TooFewSamples { len: times.len() });
        }
        for (index, &t) in times.iter().enumerate() {
            if !t.is_finite() {
                return Err(TrajectoryError::NonFiniteTime { index, t });
            }
            if index > 0 && t <= times[index - 1] {
                return Err(TrajectoryError::NonMonotonic { index, previous: times[index - 1], t });
            }
        }
        if let Some(index) = positions.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(TrajectoryError::NonFinitePosition { index });
        }
        Ok(Self { times, positions, yaws })
    }

    /// Number of samples (always ≥ 2).
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Always false: a trajectory has at least two samples.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Sample times, s.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// Sample positions, m.
    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }

    /// Sample yaws, rad, if the trajectory has them.
    pub fn yaws(&self) -> Option<&[f64]> {
        self.yaws.as_deref()
    }

    /// Sample `i` (None past the end).
    pub fn sample(&self, i: usize) -> Option<Sample> {
        Some(Sample {
            t: *self.times.get(i)?,
            position: self.positions[i],
            yaw: self.yaws.as_ref().map(|y| y[i]),
        })
    }

    /// First sample time, s.
    pub fn start_time(&self) -> f64 {
        self.times[0]
    }

    /// Last sample time, s.
    pub fn end_time(&self) -> f64 {
        self.times[self.times.len() - 1]
    }

    /// End minus start time, s.
    pub fn duration(&self) -> f64 {
        self.end_time() - self.start_time()
    }

    /// Linear interpolation of the position; holds the end samples outside the time span.
    pub fn position_at(&self, t: f64) -> Result<Vec3, TrajectoryError> {
        let (i, f) = self.locate(t)?;
        Ok(self.positions[i] + (self.positions[i + 1] - self.positions[i]) * f)
    }

    /// Interpolated yaw along the shorter arc, if the trajectory has yaws.
    pub fn yaw_at(&self, t: f64) -> Result<Option<f64>, TrajectoryError> {
        let (i, f) = self.locate(t)?;
        Ok(self.yaws.as_ref().map(|y| {
            let d = wrap_angle(y[i + 1] - y[i]);
            y[i] + d * f
        }))
    }

    /// Velocity at every sample by finite differences: second-order central differences inside
    /// (valid for non-uniform spacing), one-sided at the ends.
    pub fn sample_velocities(&self) -> Vec<Vec3> {
        let mut v = vec![Vec3::zeros(); self.len()];
        self.sample_velocities_into(&mut v);
        v
    }

    /// [`Trajectory::sample_velocities`] into a caller buffer of length `len()` (no allocation);
    /// a buffer of another length is resized.
    pub fn sample_velocities_into(&self, out: &mut Vec<Vec3>) {
        let n = self.len();
        out.resize(n, Vec3::zeros());
        let (t, p) = (&self.times, &self.positions);
        out[0] = (p[1] - p[0]) / (t[1] - t[0]);
        out[n - 1] = (p[n - 1] - p[n - 2]) / (t[n - 1] - t[n - 2]);
        for i in 1..n - 1 {
            let h0 = t[i] - t[i - 1];
            let h1 = t[i + 1] - t[i];
            let fwd = (p[i + 1] - p[i]) / h1;
            let bwd = (p[i] - p[i - 1]) / h0;
            out[i] = (fwd * h0 + bwd * h1) / (h0 + h1);
        }
    }

    /// Velocity at time t: linear interpolation of the sample velocities inside the span, zero
    /// outside it (the trajectory holds its end samples there).
    pub fn velocity_at(&self, t: f64) -> Result<Vec3, TrajectoryError> {
        if !t.is_finite() {
            return Err(TrajectoryError::NonFiniteQuery { t });
        }
        if t < self.start_time() || t > self.end_time() {
            return Ok(Vec3::zeros());
        }
        let (i, f) = self.locate(t)?;
        let vel = |j: usize| -> Vec3 {
            let (tt, p) = (&self.times, &self.positions);
            let n = tt.len();
            if j == 0 {
                (p[1] - p[0]) / (tt[1] - tt[0])
            } else if j == n - 1 {
                (p[n - 1] - p[n - 2]) / (tt[n - 1] - tt[n - 2])
            } else {
                let h0 = tt[j] - tt[j - 1];
                let h1 = tt[j + 1] - tt[j];
                ((p[j + 1] - p[j]) / h1 * h0 + (p[j] - p[j - 1]) / h0 * h1) / (h0 + h1)
            }
        };
        Ok(vel(i) * (1.0 - f) + vel(i + 1) * f)
    }

    /// Resample at a fixed period from the start time; the last sample is the last grid time not
    /// after the end (within 1e−9 of a period).
    pub fn resample(&self, period: f64) -> Result<Self, TrajectoryError> {
        positive("period", period)?;
        let count = self.resampled_len(period);
        if count < 2 {
            return Err(TrajectoryError::TooFewSamples { len: 1 });
        }
        let mut times = Vec::with_capacity(count);
        let mut positions = Vec::with_capacity(count);
        let mut yaws = self.yaws.as_ref().map(|_| Vec::with_capacity(count));
        for k in 0..count {
            let t = self.start_time() + k as f64 * period;
            times.push(t);
            positions.push(self.position_at(t)?);
            if let (Some(y), Some(yaw)) = (yaws.as_mut(), self.yaw_at(t)?) {
                y.push(yaw);
            }
        }
        Self::from_parts(times, positions, yaws)
    }

    /// How many samples [`Trajectory::resample`] at `period` (> 0) gives: every whole period of
    /// the duration and the start (what a swarm run over this leader steps through).
    pub fn resampled_len(&self, period: f64) -> usize {
        ((self.duration() / period + 1e-9).floor() as usize).saturating_add(1)
    }

    /// Whether samples are `period` apart (relative tolerance `tol` of a period).
    pub fn is_uniform(&self, period: f64, tol: f64) -> bool {
        let t0 = self.start_time();
        self.times.iter().enumerate().all(|(k, &t)| (t - t0 - k as f64 * period).abs() <= tol * period)
    }

    /// Segment index i and fraction f ∈ [0, 1] with t between samples i and i + 1.
    fn locate(&self, t: f64) -> Result<(usize, f64), TrajectoryError> {
        if !t.is_finite() {
            return Err(TrajectoryError::NonFiniteQuery { t });
        }
        let n = self.times.len();
        if t <= self.times[0] {
            return Ok((0, 0.0));
        }
        if t >= self.times[n - 1] {
            return Ok((n - 2, 1.0));
        }
        let i = self.times.partition_point(|&s| s <= t) - 1;
        let f = (t - self.times[i]) / (self.times[i + 1] - self.times[i]);
        Ok((i, f))
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI { w - std::f64::consts::TAU } else { w }
}

fn positive(name: &'static str, value: f64) -> Result<(), TrajectoryError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(TrajectoryError::InvalidParameter { name, value, requirement: "finite and > 0" })
    }
}

#[cfg(test)]
mod tests;
