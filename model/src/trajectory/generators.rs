//! The generators of reference paths (straight line, waypoints with a trapezoidal speed profile, the
//! SPEC's paper-square, lawnmower coverage) and their settings, apart from the validated
//! [`Trajectory`] type they produce (split out of `trajectory.rs`).

use super::{Trajectory, TrajectoryError, positive};
use crate::Vec3;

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

/// The analytic rest-to-rest plan behind [`waypoints`].
pub(super) struct WaypointPlan<'a> {
    points: &'a [Vec3],
    profile: ProfileSettings,
    /// Start time of each leg and its motion duration.
    pub(super) legs: Vec<(f64, f64)>,
    total: f64,
}

impl<'a> WaypointPlan<'a> {
    pub(super) fn new(points: &'a [Vec3], profile: &ProfileSettings) -> Result<Self, TrajectoryError> {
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

    pub(super) fn position(&self, t: f64) -> Vec3 {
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

pub(super) fn move_duration(len: f64, p: &ProfileSettings) -> f64 {
    if len == 0.0 {
        return 0.0;
    }
    let v = peak_speed(len, p);
    let ta = v / p.a_max;
    2.0 * ta + (len - v * ta) / v
}

/// Distance travelled τ seconds into a rest-to-rest move of duration `dur` and length `len`.
pub(super) fn distance_along(tau: f64, dur: f64, len: f64, p: &ProfileSettings) -> f64 {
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
