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

/// Settings of the trapezoidal speed profile used by the generators (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProfileSettings {
    /// Cruise speed, m/s (> 0). Default 0.65.
    pub v_max: f64,
    /// Acceleration and deceleration, m/s² (> 0). Default 0.8.
    pub a_max: f64,
    /// Rest at each waypoint after arriving, s (≥ 0). Default 3.0.
    pub dwell: f64,
    /// Sampling period, s (> 0). Default 0.025.
    pub period: f64,
}

/// Settings of a lawnmower (boustrophedon) coverage pattern: lanes along x, stepping along y.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LawnmowerSettings {
    /// First corner of the area, m. Default (0, 0, 1).
    pub origin: Vec3,
    /// Extent along x (lane length), m (> 0). Default 4.0.
    pub length: f64,
    /// Extent along y, m (≥ 0). Default 2.0.
    pub width: f64,
    /// Distance between lanes, m (> 0). Default 0.5.
    pub lane_spacing: f64,
}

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
    #[error("{name} = {value} is invalid ({requirement})")]
    InvalidParameter { name: &'static str, value: f64, requirement: &'static str },
    /// A waypoint path needs at least two points.
    #[error("a waypoint path needs at least 2 points, got {len}")]
    TooFewWaypoints { len: usize },
    /// A waypoint has a NaN or infinite coordinate.
    #[error("waypoint {index} is not finite")]
    NonFiniteWaypoint { index: usize },
}

impl Default for ProfileSettings {
    fn default() -> Self {
        Self { v_max: 0.65, a_max: 0.8, dwell: 3.0, period: 0.025 }
    }
}

impl Default for LawnmowerSettings {
    fn default() -> Self {
        Self { origin: Vec3::new(0.0, 0.0, 1.0), length: 4.0, width: 2.0, lane_spacing: 0.5 }
    }
}

impl ProfileSettings {
    /// Duration of one rest-to-rest move of `distance` m (trapezoidal, or triangular when too short
    /// to reach v_max), s, without the dwell. What [`waypoints`] spends on each leg, so a caller can
    /// predict a generated trajectory's length without generating it.
    pub fn move_duration(&self, distance: f64) -> f64 {
        move_duration(distance, self)
    }

    /// Check every field's range.
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        positive("v_max", self.v_max)?;
        positive("a_max", self.a_max)?;
        positive("period", self.period)?;
        if self.period < MIN_PERIOD_S {
            return Err(TrajectoryError::InvalidParameter {
                name: "period",
                value: self.period,
                requirement: ">= 0.001 s (no controller here runs faster than 1 kHz)",
            });
        }
        if !(self.dwell.is_finite() && self.dwell >= 0.0) {
            return Err(TrajectoryError::InvalidParameter {
                name: "dwell",
                value: self.dwell,
                requirement: "finite and >= 0",
            });
        }
        Ok(())
    }
}

impl LawnmowerSettings {
    /// Check every field's range.
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        if !self.origin.iter().all(|c| c.is_finite()) {
            return Err(TrajectoryError::NonFiniteWaypoint { index: 0 });
        }
        positive("length", self.length)?;
        positive("lane_spacing", self.lane_spacing)?;
        if !(self.width.is_finite() && self.width >= 0.0) {
            return Err(TrajectoryError::InvalidParameter {
                name: "width",
                value: self.width,
                requirement: "finite and >= 0",
            });
        }
        Ok(())
    }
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
        let steps = (self.duration() / period + 1e-9).floor();
        if steps < 1.0 {
            return Err(TrajectoryError::TooFewSamples { len: 1 });
        }
        let count = steps as usize + 1;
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

/// A straight move from `start` to `end` with the trapezoidal profile, then a dwell.
pub fn straight_line(
    start: Vec3,
    end: Vec3,
    profile: &ProfileSettings,
) -> Result<Trajectory, TrajectoryError> {
    waypoints(&[start, end], profile)
}

/// Rest-to-rest moves through `points`: each leg a trapezoidal speed profile (triangular when too
/// short to reach v_max), followed by `profile.dwell` at rest; sampled every `profile.period` from
/// t = 0 up to the last grid time not after the end.
pub fn waypoints(points: &[Vec3], profile: &ProfileSettings) -> Result<Trajectory, TrajectoryError> {
    let plan = WaypointPlan::new(points, profile)?;
    if !plan.total.is_finite() {
        return Err(TrajectoryError::InvalidParameter {
            name: "waypoints",
            value: plan.total,
            requirement: "points close enough for a finite flight time",
        });
    }
    let steps = (plan.total / profile.period + 1e-9).floor();
    if steps < 1.0 {
        return Err(TrajectoryError::TooFewSamples { len: 1 });
    }
    let count = steps as usize + 1;
    let mut times = Vec::with_capacity(count);
    let mut positions = Vec::with_capacity(count);
    for k in 0..count {
        let t = k as f64 * profile.period;
        times.push(t);
        positions.push(plan.position(t));
    }
    Trajectory::from_parts(times, positions, None)
}

/// Analytic velocity of the [`waypoints`] path at time t (for checks against finite differences).
pub fn waypoints_velocity(
    points: &[Vec3],
    profile: &ProfileSettings,
    t: f64,
) -> Result<Vec3, TrajectoryError> {
    if !t.is_finite() {
        return Err(TrajectoryError::NonFiniteQuery { t });
    }
    Ok(WaypointPlan::new(points, profile)?.velocity(t))
}

/// The SPEC's paper-square: corners (0,0,1), (1,0,1), (1,1,1), (0,1,1), back to the origin,
/// counter-clockwise, with the default [`ProfileSettings`]: 857 samples, t = 0 … 21.400 s.
pub fn paper_square() -> Trajectory {
    // Constant, valid input: the generator cannot fail on it.
    waypoints(&paper_square_corners(), &ProfileSettings::default())
        .expect("paper-square settings are valid constants")
}

/// The corners of the paper-square, in visiting order (start = end = origin at 1 m).
pub fn paper_square_corners() -> [Vec3; 5] {
    [
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, 1.0),
        Vec3::new(1.0, 1.0, 1.0),
        Vec3::new(0.0, 1.0, 1.0),
        Vec3::new(0.0, 0.0, 1.0),
    ]
}

/// Most lanes of a lawnmower coverage: a sane bound (a 10 km wide area at 1 m spacing), checked
/// before any waypoint is made.
pub const MAX_LAWNMOWER_LANES: u32 = 10_000;

/// Shortest sampling period of a generated trajectory, s.
pub const MIN_PERIOD_S: f64 = 1e-3;

/// Lawnmower coverage: lanes of `length` along +x / −x alternately, `lane_spacing` apart along +y,
/// covering `width` (the last lane is at y = width even when spacing does not divide it).
pub fn lawnmower(area: &LawnmowerSettings, profile: &ProfileSettings) -> Result<Trajectory, TrajectoryError> {
    area.validate()?;
    let lanes = (area.width / area.lane_spacing - 1e-9).ceil().max(0.0) + 1.0;
    if lanes > f64::from(MAX_LAWNMOWER_LANES) {
        return Err(TrajectoryError::InvalidParameter {
            name: "lane_spacing",
            value: area.lane_spacing,
            requirement: "at most 10 000 lanes across the width",
        });
    }
    let lanes = lanes as usize;
    let mut points = Vec::with_capacity(2 * lanes);
    for lane in 0..lanes {
        let y = (lane as f64 * area.lane_spacing).min(area.width);
        let (x0, x1) = if lane % 2 == 0 { (0.0, area.length) } else { (area.length, 0.0) };
        points.push(area.origin + Vec3::new(x0, y, 0.0));
        points.push(area.origin + Vec3::new(x1, y, 0.0));
    }
    waypoints(&points, profile)
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI { w - std::f64::consts::TAU } else { w }
}

/// The analytic rest-to-rest plan behind [`waypoints`].
struct WaypointPlan<'a> {
    points: &'a [Vec3],
    profile: ProfileSettings,
    /// Start time of each leg and its motion duration.
    legs: Vec<(f64, f64)>,
    total: f64,
}

impl<'a> WaypointPlan<'a> {
    fn new(points: &'a [Vec3], profile: &ProfileSettings) -> Result<Self, TrajectoryError> {
        profile.validate()?;
        if points.len() < 2 {
            return Err(TrajectoryError::TooFewWaypoints { len: points.len() });
        }
        if let Some(index) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(TrajectoryError::NonFiniteWaypoint { index });
        }
        let mut legs = Vec::with_capacity(points.len() - 1);
        let mut t = 0.0;
        for w in points.windows(2) {
            let dur = move_duration((w[1] - w[0]).norm(), profile);
            legs.push((t, dur));
            t += dur + profile.dwell;
        }
        Ok(Self { points, profile: *profile, legs, total: t })
    }

    fn leg_at(&self, t: f64) -> usize {
        self.legs.partition_point(|&(start, _)| start <= t).saturating_sub(1)
    }

    fn position(&self, t: f64) -> Vec3 {
        let i = self.leg_at(t);
        let (start, dur) = self.legs[i];
        let (a, b) = (self.points[i], self.points[i + 1]);
        let len = (b - a).norm();
        if len == 0.0 {
            return a;
        }
        let s = distance_along(t - start, dur, len, &self.profile);
        a + (b - a) * (s / len)
    }

    fn velocity(&self, t: f64) -> Vec3 {
        if t < 0.0 {
            return Vec3::zeros();
        }
        let i = self.leg_at(t);
        let (start, dur) = self.legs[i];
        let (a, b) = (self.points[i], self.points[i + 1]);
        let len = (b - a).norm();
        if len == 0.0 {
            return Vec3::zeros();
        }
        speed_along(t - start, dur, len, &self.profile) * (b - a) / len
    }
}

/// Cruise speed actually reached on a leg of length `len` (triangular profile if short).
fn peak_speed(len: f64, p: &ProfileSettings) -> f64 {
    p.v_max.min((len * p.a_max).sqrt())
}

fn move_duration(len: f64, p: &ProfileSettings) -> f64 {
    if len == 0.0 {
        return 0.0;
    }
    let v = peak_speed(len, p);
    let ta = v / p.a_max;
    2.0 * ta + (len - v * ta) / v
}

/// Distance travelled τ seconds into a rest-to-rest move of duration `dur` and length `len`.
fn distance_along(tau: f64, dur: f64, len: f64, p: &ProfileSettings) -> f64 {
    let v = peak_speed(len, p);
    let ta = v / p.a_max;
    if tau >= dur {
        len
    } else if tau < ta {
        0.5 * p.a_max * tau * tau
    } else if tau < dur - ta {
        0.5 * v * ta + v * (tau - ta)
    } else {
        let r = dur - tau;
        len - 0.5 * p.a_max * r * r
    }
}

fn speed_along(tau: f64, dur: f64, len: f64, p: &ProfileSettings) -> f64 {
    let v = peak_speed(len, p);
    let ta = v / p.a_max;
    if tau >= dur {
        0.0
    } else if tau < ta {
        p.a_max * tau
    } else if tau < dur - ta {
        v
    } else {
        p.a_max * (dur - tau)
    }
}

fn positive(name: &'static str, value: f64) -> Result<(), TrajectoryError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(TrajectoryError::InvalidParameter { name, value, requirement: "finite and > 0" })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn read_reference() -> Vec<(f64, Vec3)> {
        // The shared data sit beside the repository (`../shared/data/`); worktrees nest deeper than
        // the main checkout, so look upwards from the crate.
        let rel = "shared/data/paper-square/leader.csv";
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .ancestors()
            .map(|a| a.join(rel))
            .find(|p| p.exists())
            .expect("../shared/data/paper-square/leader.csv exists above the crate");
        let mut reader = csv::Reader::from_path(path).expect("paper-square reference CSV is readable");
        reader
            .records()
            .map(|r| {
                let r = r.expect("well-formed CSV row");
                let f = |i: usize| r[i].parse::<f64>().expect("numeric field");
                (f(0), Vec3::new(f(1), f(2), f(3)))
            })
            .collect()
    }

    #[test]
    fn paper_square_reproduces_reference_csv() {
        let reference = read_reference();
        let sq = paper_square();
        assert_eq!(sq.len(), 857);
        assert_eq!(reference.len(), 857);
        for (k, (t, p)) in reference.iter().enumerate() {
            assert!((sq.times()[k] - t).abs() < 1e-9, "time {k}");
            let err = (sq.positions()[k] - p).abs().max();
            assert!(err <= 1e-6, "sample {k} at t = {t}: error {err}");
        }
        assert!((sq.end_time() - 21.4).abs() < 1e-9);
    }

    #[test]
    fn finite_difference_velocity_is_consistent_with_generator() {
        let p = ProfileSettings::default();
        let corners = paper_square_corners();
        let sq = paper_square();
        let v = sq.sample_velocities();
        // Central differences are exact on each quadratic piece; at a profile kink the error is at
        // most a_max·period/2.
        for (k, &t) in sq.times().iter().enumerate() {
            let want = waypoints_velocity(&corners, &p, t).unwrap();
            assert!((v[k] - want).norm() <= 0.5 * p.a_max * p.period + 1e-12, "t = {t}");
        }
        let max = v.iter().map(|x| x.norm()).fold(0.0, f64::max);
        assert!((max - 0.65).abs() < 1e-9);
    }

    #[test]
    fn interpolation_holds_ends_and_is_linear_inside() {
        let tr = straight_line(Vec3::zeros(), Vec3::new(2.0, 0.0, 0.0), &ProfileSettings::default()).unwrap();
        assert_eq!(tr.position_at(-5.0).unwrap(), Vec3::zeros());
        assert_eq!(tr.position_at(1e6).unwrap(), Vec3::new(2.0, 0.0, 0.0));
        let mid = tr.position_at(0.5 * (tr.times()[10] + tr.times()[11])).unwrap();
        let want = 0.5 * (tr.positions()[10] + tr.positions()[11]);
        assert!((mid - want).norm() < 1e-15);
        assert_eq!(tr.velocity_at(1e6).unwrap(), Vec3::zeros());
        assert!(matches!(tr.position_at(f64::NAN), Err(TrajectoryError::NonFiniteQuery { .. })));
    }

    #[test]
    fn short_leg_uses_triangular_profile() {
        let p = ProfileSettings { dwell: 0.0, ..ProfileSettings::default() };
        let d = 0.2; // < v_max²/a_max = 0.528 m
        let dur = move_duration(d, &p);
        assert!((dur - 2.0 * (d / p.a_max).sqrt()).abs() < 1e-12);
        assert!((distance_along(dur, dur, d, &p) - d).abs() < 1e-15);
    }

    #[test]
    fn resampling_preserves_the_path() {
        let sq = paper_square();
        let r = sq.resample(0.01).unwrap();
        assert!(r.is_uniform(0.01, 1e-9));
        for k in (0..r.len()).step_by(37) {
            let t = r.times()[k];
            assert!((r.positions()[k] - sq.position_at(t).unwrap()).norm() < 1e-12);
        }
        assert!(matches!(sq.resample(0.0), Err(TrajectoryError::InvalidParameter { .. })));
        assert!(matches!(sq.resample(100.0), Err(TrajectoryError::TooFewSamples { .. })));
    }

    #[test]
    fn lawnmower_covers_all_lanes() {
        let area = LawnmowerSettings::default();
        let tr = lawnmower(&area, &ProfileSettings { dwell: 0.5, ..ProfileSettings::default() }).unwrap();
        let end = tr.positions()[tr.len() - 1];
        // 5 lanes (y = 0, 0.5, …, 2.0): the odd count ends at the far x end.
        assert!((end - Vec3::new(4.0, 2.0, 1.0)).norm() < 1e-9);
        let max_y = tr.positions().iter().map(|p| p.y).fold(f64::MIN, f64::max);
        assert!((max_y - 2.0).abs() < 1e-12);
    }

    #[test]
    fn yaw_interpolates_along_the_short_arc() {
        let s = |t: f64, yaw: f64| Sample { t, position: Vec3::zeros(), yaw: Some(yaw) };
        let tr = Trajectory::new(&[s(0.0, 3.0), s(1.0, -3.0)]).unwrap();
        let mid = tr.yaw_at(0.5).unwrap().unwrap();
        assert!(
            (wrap_angle(mid) - std::f64::consts::PI).abs() < 1e-9
                || (wrap_angle(mid) + std::f64::consts::PI).abs() < 1e-9
        );
    }

    #[test]
    fn bad_input_is_rejected() {
        let p = |x: f64| Vec3::new(x, 0.0, 0.0);
        assert_eq!(
            Trajectory::from_parts(vec![], vec![], None),
            Err(TrajectoryError::TooFewSamples { len: 0 })
        );
        assert!(matches!(
            Trajectory::from_parts(vec![0.0, f64::NAN], vec![p(0.0), p(1.0)], None),
            Err(TrajectoryError::NonFiniteTime { index: 1, .. })
        ));
        assert!(matches!(
            Trajectory::from_parts(vec![0.0, 1.0], vec![p(0.0), p(f64::NAN)], None),
            Err(TrajectoryError::NonFinitePosition { index: 1 })
        ));
        assert!(matches!(
            Trajectory::from_parts(vec![0.0, 1.0, 1.0], vec![p(0.0), p(1.0), p(2.0)], None),
            Err(TrajectoryError::NonMonotonic { index: 2, .. })
        ));
        assert!(matches!(
            Trajectory::from_parts(vec![0.0, 1.0], vec![p(0.0)], None),
            Err(TrajectoryError::LengthMismatch { .. })
        ));
        let mixed = [
            Sample { t: 0.0, position: p(0.0), yaw: None },
            Sample { t: 1.0, position: p(1.0), yaw: Some(0.0) },
        ];
        assert_eq!(Trajectory::new(&mixed), Err(TrajectoryError::MixedYaw { index: 1 }));
        assert!(matches!(
            waypoints(&[p(0.0)], &ProfileSettings::default()),
            Err(TrajectoryError::TooFewWaypoints { len: 1 })
        ));
        let bad = ProfileSettings { a_max: -1.0, ..ProfileSettings::default() };
        assert!(matches!(
            waypoints(&[p(0.0), p(1.0)], &bad),
            Err(TrajectoryError::InvalidParameter { name: "a_max", .. })
        ));
    }

    proptest! {
        #[test]
        fn waypoint_paths_reach_every_point(
            xs in proptest::collection::vec(-3.0f64..3.0, 2..6),
            v in 0.1f64..2.0,
            a in 0.1f64..3.0,
        ) {
            let pts: Vec<Vec3> = xs.iter().enumerate().map(|(i, &x)| Vec3::new(x, i as f64 * 0.3, 1.0)).collect();
            let prof = ProfileSettings { v_max: v, a_max: a, dwell: 0.5, period: 0.02 };
            let tr = waypoints(&pts, &prof).unwrap();
            let plan = WaypointPlan::new(&pts, &prof).unwrap();
            for (i, &(start, dur)) in plan.legs.iter().enumerate() {
                let at = plan.position(start + dur);
                prop_assert!((at - pts[i + 1]).norm() < 1e-9);
            }
            let vmax = tr.sample_velocities().iter().map(|x| x.norm()).fold(0.0, f64::max);
            prop_assert!(vmax <= v + 1e-9);
        }
    }
}
