//! Calibration of the simulators from recorded logs: the follower-drone tracking model (SPEC §4)
//! from setpoints versus measured positions, and the servo tracking model (rate limit, deadband,
//! latency) from commanded versus measured joint angles.
//!
//! Pure: logs come in as memory ([`Track`], [`DroneLog`], [`ServoLog`]), fitted models go out as
//! plain data that serialises to JSON/TOML. Reading files is the client's job.
//!
//! - [`segment`] finds the steady part of a flight (take-off and landing removed).
//! - [`drone`] fits ω_d, ζ_d, the delay (latency τ ≥ 0 or a setpoint clock offset ≤ 0) and v_max/a_max
//!   when the data constrain them, and on request the model's setpoint-velocity feed-forward gain
//!   (outside SPEC §4; it removes SPEC §4's ramp lag), by Nelder–Mead on the RMS error of the
//!   freely simulated positions, beside the naive "the drone is at its setpoint" model.
//! - [`cascade`] fits the cascaded follower model (position → velocity loop with integral action,
//!   feed-forward, attitude lag, latency, limits; per axis or x/y tied) by Levenberg–Marquardt on
//!   the output error ([`lm`]), with identifiability and an AR(1) description of the residuals;
//!   [`cascade_cv`] validates it leave-one-flight-out and scores model files without refitting.
//! - [`holdout`] predicts flights the fit has not seen: leave-one-flight-out cross-validation and
//!   explicitly held-out flights.
//! - [`axis`] is a diagnostic: the model fitted per axis, to measure what SPEC §4's shared ω_d, ζ_d
//!   leave unexplained.
//! - [`latency`] profiles the fit over a fixed latency: how well the data identify τ.
//! - [`servo`] fits the servo's rate limit, deadband and latency.
//!
//! ## References
//! - J. A. Nelder, R. Mead, "A simplex method for function minimization", Computer Journal 7 (1965).
//! - L. Ljung, *System Identification: Theory for the User*, 2nd ed. (1999), §7 (output-error models).

pub mod axis;
pub mod cascade;
pub mod cascade_cv;
pub mod cascade_members;
pub mod drone;
pub mod holdout;
pub mod latency;
mod lm;
pub mod segment;
pub mod servo;
pub mod synthetic;

pub use axis::{AxisFit, AxisFold, cross_validate_per_axis, fit_per_axis};
pub use cascade::{
    AxisDisturbance, AxisTying, CascadeFit, CascadeFitSettings, GroupFit, Identification, ParamEstimate,
    fit_cascade, fit_cascade_with, gauss_markov,
};
pub use cascade_cv::{
    CascadeCrossValidation, CascadeEvaluation, CascadeFold, HeldOutScore, PooledScore,
    cross_validate_cascade, evaluate_cascade, evaluate_spec, pool_scores,
};
pub use cascade_members::{DroneHoldoutFit, MemberFit, fit_cascade_members};
pub use drone::{
    DroneCalibration, DroneFit, DroneFitSettings, LimitEstimate, NaiveFit, NamedDroneFit, calibrate_drones,
    fit_drones, naive_error, ramp_lag_s, simulate_rms,
};
pub use holdout::{
    CrossValidation, DroneNameFit, FoldResult, HeldOutLog, HoldoutCalibration, calibrate_holdout,
    cross_validate,
};
pub use latency::{LatencyPoint, latency_profile};
pub use segment::{Segment, SegmentSettings, segment_steady};
pub use servo::{ServoCalibration, ServoFit, ServoFitSettings, calibrate_servos, fit_servo};

/// A time series of 3-D points (setpoints or measured positions), times in s, points in m.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Track {
    /// Sample times, s, strictly increasing.
    pub t: Vec<f64>,
    /// Points, one per time, m.
    pub p: Vec<[f64; 3]>,
}

/// One drone's flight: the setpoints it was sent and the positions it was measured at, on one clock.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DroneLog {
    /// Flight this log belongs to (cross-validation holds out whole flights).
    pub flight: String,
    /// Drone name within the flight (e.g. `cf1`, or a MAVLink system id).
    pub drone: String,
    /// Setpoints sent, held until the next one (zero-order hold).
    pub setpoints: Track,
    /// Measured positions (motion capture or the drone's own estimate).
    pub positions: Track,
}

/// One servo's telemetry: commanded goal and measured position at each sample time.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ServoLog {
    /// Servo name (e.g. its bus id).
    pub servo: String,
    /// Sample times, s, strictly increasing.
    pub t: Vec<f64>,
    /// Goal position in force at each sample, rad.
    pub commanded: Vec<f64>,
    /// Present position read at each sample, rad.
    pub measured: Vec<f64>,
}

/// Why a calibration could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// A series has fewer samples than the fit needs.
    #[error("{what} has {got} samples, at least {need} are needed")]
    TooFewSamples { what: String, got: usize, need: usize },
    /// Columns of one series have different lengths.
    #[error("{what}: {a} times but {b} values")]
    LengthMismatch { what: String, a: usize, b: usize },
    /// A value is NaN or infinite.
    #[error("{what}: sample {index} is not finite")]
    NonFinite { what: String, index: usize },
    /// Times do not strictly increase.
    #[error("{what}: time {t} at sample {index} does not increase (previous {previous})")]
    NonMonotonic { what: String, index: usize, t: f64, previous: f64 },
    /// Setpoints and positions do not overlap in time.
    #[error("{what}: setpoints and positions do not overlap in time")]
    NoOverlap { what: String },
    /// No steady segment long enough was found.
    #[error("{what}: longest steady segment is {found_s:.2} s, at least {need_s:.2} s needed")]
    NoSteadySegment { what: String, found_s: f64, need_s: f64 },
    /// A setting is out of range.
    #[error("invalid calibration setting {field} = {} ({requirement})", swarmgear_model::shown::shown(.value))]
    InvalidSetting { field: &'static str, value: f64, requirement: &'static str },
    /// No logs were given.
    #[error("no {what} logs to calibrate from")]
    NoLogs { what: &'static str },
    /// Cross-validation needs at least two flights.
    #[error("cross-validation needs at least 2 flights, got {flights}")]
    TooFewFlights { flights: usize },
    /// The model could not be built or simulated with a candidate (should not happen for valid input).
    #[error("simulation failed: {0}")]
    Simulation(String),
    /// The optimiser failed.
    #[error("optimiser failed: {0}")]
    Optimiser(String),
    /// A held-out flight is not the flight of any log.
    #[error("held-out flight {flight:?} is not the flight of any log")]
    UnknownFlight { flight: String },
    /// The caller cancelled the fit.
    #[error("the calibration was cancelled")]
    Cancelled,
}

impl Track {
    /// Check lengths, finiteness, strictly increasing times and at least `need` samples.
    pub fn validate(&self, what: &str, need: usize) -> Result<(), CalibrationError> {
        check_series(what, &self.t, self.p.len(), need)?;
        if let Some(index) = self.p.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(CalibrationError::NonFinite { what: what.to_string(), index });
        }
        Ok(())
    }

    /// Index of the last sample at or before `t` (0 before the first).
    pub fn index_at(&self, t: f64) -> usize {
        self.t.partition_point(|&s| s <= t).saturating_sub(1)
    }

    /// Linear interpolation at `t` (clamped to the ends).
    pub fn lerp_at(&self, t: f64) -> [f64; 3] {
        let i = self.index_at(t);
        let Some(&t1) = self.t.get(i + 1) else { return self.p[self.p.len() - 1] };
        let t0 = self.t[i];
        let f = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        let (a, b) = (self.p[i], self.p[i + 1]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]
    }
}

impl DroneLog {
    /// `flight/drone`, the name used in reports and errors.
    pub fn name(&self) -> String {
        format!("{}/{}", self.flight, self.drone)
    }

    /// Validate both tracks and that they overlap.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        let name = self.name();
        self.setpoints.validate(&format!("{name} setpoints"), 2)?;
        self.positions.validate(&format!("{name} positions"), 2)?;
        let (s, p) = (&self.setpoints.t, &self.positions.t);
        if s[0] >= p[p.len() - 1] || p[0] >= s[s.len() - 1] {
            return Err(CalibrationError::NoOverlap { what: name });
        }
        Ok(())
    }
}

impl ServoLog {
    /// Check lengths, finiteness, strictly increasing times and at least `need` samples.
    pub fn validate(&self, need: usize) -> Result<(), CalibrationError> {
        let what = format!("servo {}", self.servo);
        check_series(&what, &self.t, self.commanded.len(), need)?;
        check_series(&what, &self.t, self.measured.len(), need)?;
        for v in [&self.commanded, &self.measured] {
            if let Some(index) = v.iter().position(|x| !x.is_finite()) {
                return Err(CalibrationError::NonFinite { what, index });
            }
        }
        Ok(())
    }
}

fn check_series(what: &str, t: &[f64], values: usize, need: usize) -> Result<(), CalibrationError> {
    if t.len() != values {
        return Err(CalibrationError::LengthMismatch { what: what.to_string(), a: t.len(), b: values });
    }
    if t.len() < need {
        return Err(CalibrationError::TooFewSamples { what: what.to_string(), got: t.len(), need });
    }
    if let Some(index) = t.iter().position(|x| !x.is_finite()) {
        return Err(CalibrationError::NonFinite { what: what.to_string(), index });
    }
    if let Some(i) = t.windows(2).position(|w| w[1] <= w[0]) {
        return Err(CalibrationError::NonMonotonic {
            what: what.to_string(),
            index: i + 1,
            t: t[i + 1],
            previous: t[i],
        });
    }
    Ok(())
}

/// `Ok` if `value` is finite and satisfies `ok`.
fn check_setting(
    field: &'static str,
    value: f64,
    ok: bool,
    requirement: &'static str,
) -> Result<(), CalibrationError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(CalibrationError::InvalidSetting { field, value, requirement })
    }
}

/// Minimise `cost` with argmin's Nelder–Mead from `x0` with initial simplex steps `steps`;
/// returns the best point, its cost and the iterations used. `cancel` is polled before every
/// evaluation.
fn nelder_mead<F>(
    cost: F,
    x0: &[f64],
    steps: &[f64],
    max_iters: u64,
    cancel: Option<&crate::run_control::CancelToken>,
) -> Result<(Vec<f64>, f64, u64), CalibrationError>
where
    F: Fn(&[f64]) -> f64,
{
    use argmin::core::{CostFunction, Error, Executor, State};
    use argmin::solver::neldermead::NelderMead;

    struct Problem<'a, F>(F, Option<&'a crate::run_control::CancelToken>);
    impl<F: Fn(&[f64]) -> f64> CostFunction for Problem<'_, F> {
        type Param = Vec<f64>;
        type Output = f64;
        fn cost(&self, p: &Self::Param) -> Result<f64, Error> {
            if self.1.is_some_and(|c| c.is_cancelled()) {
                return Err(Error::msg("cancelled"));
            }
            Ok((self.0)(p))
        }
    }
    let cancelled = || cancel.is_some_and(|c| c.is_cancelled());
    if cancelled() {
        return Err(CalibrationError::Cancelled);
    }

    let mut simplex = vec![x0.to_vec()];
    for (i, s) in steps.iter().enumerate() {
        let mut v = x0.to_vec();
        v[i] += s;
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-10)
        .map_err(|e| CalibrationError::Optimiser(e.to_string()))?;
    let res = Executor::new(Problem(cost, cancel), solver)
        .configure(|s| s.max_iters(max_iters))
        .run()
        .map_err(|e| {
            if cancelled() { CalibrationError::Cancelled } else { CalibrationError::Optimiser(e.to_string()) }
        })?;
    let state = res.state();
    let best = state.get_best_param().cloned().unwrap_or_else(|| x0.to_vec());
    Ok((best, state.get_best_cost(), state.get_iter()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn track_validation_reports_the_bad_sample() {
        let t = Track { t: vec![0.0, 1.0, 1.0], p: vec![[0.0; 3]; 3] };
        assert!(matches!(t.validate("x", 2), Err(CalibrationError::NonMonotonic { index: 2, .. })));
        let t = Track { t: vec![0.0, 1.0], p: vec![[0.0; 3], [f64::NAN, 0.0, 0.0]] };
        assert!(matches!(t.validate("x", 2), Err(CalibrationError::NonFinite { index: 1, .. })));
        let t = Track { t: vec![0.0], p: vec![[0.0; 3]] };
        assert!(matches!(t.validate("x", 2), Err(CalibrationError::TooFewSamples { got: 1, .. })));
        let t = Track { t: vec![0.0, 1.0], p: vec![[0.0; 3]] };
        assert!(matches!(t.validate("x", 1), Err(CalibrationError::LengthMismatch { .. })));
    }

    #[test]
    fn interpolation_and_lookup() {
        let t = Track { t: vec![0.0, 1.0, 2.0], p: vec![[0.0; 3], [1.0, 2.0, 3.0], [1.0, 2.0, 5.0]] };
        assert_eq!(t.index_at(-1.0), 0);
        assert_eq!(t.index_at(1.0), 1);
        assert_eq!(t.index_at(1.5), 1);
        assert_eq!(t.lerp_at(0.5), [0.5, 1.0, 1.5]);
        assert_eq!(t.lerp_at(1.5), [1.0, 2.0, 4.0]);
        assert_eq!(t.lerp_at(9.0), [1.0, 2.0, 5.0]);
    }

    #[test]
    fn nelder_mead_finds_a_quadratic_minimum() {
        let (x, c, _) = nelder_mead(
            |p| (p[0] - 1.5).powi(2) + 3.0 * (p[1] + 0.5).powi(2),
            &[0.0, 0.0],
            &[0.5, 0.5],
            500,
            None,
        )
        .unwrap();
        assert!((x[0] - 1.5).abs() < 1e-4 && (x[1] + 0.5).abs() < 1e-4 && c < 1e-8, "{x:?} {c}");
    }
}
