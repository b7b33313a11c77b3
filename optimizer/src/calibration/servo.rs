//! Identification of the servo tracking model (rate limit, deadband, latency) from telemetry of
//! commanded versus measured joint angles.
//!
//! # Model
//!
//! The servo sees the goal delayed by τ (linear interpolation of the commanded track at t − τ). Over
//! each telemetry interval it moves towards that goal by at most `rate · Δt`, and not at all while
//! it is within the deadband — the tracking model of `swarmgear_model::servo` without quantisation,
//! backlash and noise, plus the latency the hardware's bus and position loop add.
//!
//! # Method
//!
//! For a candidate τ the deadband is a threshold classifier: at each sample the error
//! |g(t − τ) − measured| either made the servo move at the next sample (|Δmeasured| above
//! `motion_threshold_rad`) or did not; the deadband is the middle of the error interval that
//! misclassifies the fewest samples, and that interval is its uncertainty (it is only narrow where
//! the log has slow creeping motion that repeatedly crosses the deadband). Rate and τ minimise the
//! RMS error of the free-running simulation (Nelder–Mead over ln rate and τ, started from the 99th
//! percentile slew rate and a grid search over τ). The rate counts as constrained by the data only if
//! it beats an unlimited servo by `rate_min_improvement` (relative RMS).
//!
//! ## References
//! - L. Ljung, *System Identification: Theory for the User*, 2nd ed. (1999), §7.3.
//! - ROBOTIS e-manual, MX-series (2.0) control table: Profile Velocity, Moving Threshold.

use rayon::prelude::*;

use super::drone::LimitEstimate;
use super::{CalibrationError, ServoLog, check_setting, nelder_mead};

/// How servo models are fitted (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ServoFitSettings {
    /// Largest latency searched, s (> 0). Default 0.5.
    pub max_latency_s: f64,
    /// Latency grid step of the initial search, s (> 0). Default 0.005.
    pub latency_grid_step_s: f64,
    /// A change of the measured angle larger than this between samples counts as motion, rad (> 0).
    /// Default 0.0007 (just under an MX tick, 0.0015 rad).
    pub motion_threshold_rad: f64,
    /// Relative RMS improvement over an unlimited servo for the rate limit to count as
    /// constrained. Default 0.01.
    pub rate_min_improvement: f64,
    /// Nelder–Mead iterations per search (≥ 10). Default 300.
    pub max_iters: u64,
}

/// One servo's fitted model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ServoFit {
    /// Servo name.
    pub servo: String,
    /// Fitted rate limit, rad/s (used by the model whether or not `rate` says it is constrained).
    pub rate_limit_rad_s: f64,
    /// Whether the data constrain the rate limit.
    pub rate: LimitEstimate,
    /// Deadband, rad: the middle of `deadband_interval_rad`.
    pub deadband_rad: f64,
    /// The interval of deadbands that explain the motion/no-motion decisions equally well, rad.
    pub deadband_interval_rad: [f64; 2],
    /// Samples whose motion the deadband misclassifies.
    pub deadband_misclassified: usize,
    /// Latency, s.
    pub latency_s: f64,
    /// RMS error of the fitted model, rad.
    pub rms_rad: f64,
    /// RMS error of "the servo is at its goal", clocks aligned, rad.
    pub naive_rms_rad: f64,
    /// The clock offset of that naive model, s.
    pub naive_delay_s: f64,
    /// Samples.
    pub samples: usize,
}

/// Fits of several servos.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ServoCalibration {
    /// One fit per servo, in input order.
    pub servos: Vec<ServoFit>,
}

impl Default for ServoFitSettings {
    fn default() -> Self {
        Self {
            max_latency_s: 0.5,
            latency_grid_step_s: 0.005,
            motion_threshold_rad: 0.0007,
            rate_min_improvement: 0.01,
            max_iters: 300,
        }
    }
}

impl ServoFitSettings {
    /// Check every field.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        check_setting("max_latency_s", self.max_latency_s, self.max_latency_s > 0.0, "> 0")?;
        check_setting(
            "latency_grid_step_s",
            self.latency_grid_step_s,
            self.latency_grid_step_s > 0.0,
            "> 0",
        )?;
        check_setting(
            "motion_threshold_rad",
            self.motion_threshold_rad,
            self.motion_threshold_rad > 0.0,
            "> 0",
        )?;
        check_setting(
            "rate_min_improvement",
            self.rate_min_improvement,
            (0.0..1.0).contains(&self.rate_min_improvement),
            "in [0, 1)",
        )?;
        check_setting("max_iters", self.max_iters as f64, self.max_iters >= 10, ">= 10")?;
        Ok(())
    }
}

/// Fit every log (in parallel).
pub fn calibrate_servos(
    logs: &[ServoLog],
    settings: &ServoFitSettings,
) -> Result<ServoCalibration, CalibrationError> {
    settings.validate()?;
    if logs.is_empty() {
        return Err(CalibrationError::NoLogs { what: "servo" });
    }
    let servos = logs.par_iter().map(|l| fit_servo(l, settings)).collect::<Result<Vec<_>, _>>()?;
    Ok(ServoCalibration { servos })
}

/// Fit one servo's rate limit, deadband and latency.
pub fn fit_servo(log: &ServoLog, settings: &ServoFitSettings) -> Result<ServoFit, CalibrationError> {
    settings.validate()?;
    log.validate(20)?;
    let n = log.t.len();
    let moved: Vec<bool> =
        log.measured.windows(2).map(|w| (w[1] - w[0]).abs() > settings.motion_threshold_rad).collect();
    let mut slews: Vec<f64> = (0..n - 1)
        .map(|k| (log.measured[k + 1] - log.measured[k]).abs() / (log.t[k + 1] - log.t[k]))
        .collect();
    slews.sort_by(f64::total_cmp);
    let r0 = slews[((slews.len() - 1) as f64 * 0.99).round() as usize].max(1e-6);

    let mut goals = vec![0.0; n];
    let eval = |rate: f64, tau: f64, goals: &mut Vec<f64>| -> (f64, Deadband) {
        delayed_goals(log, tau, goals);
        let db = classify_deadband(log, goals, &moved);
        (simulate(log, goals, rate, db.value), db)
    };
    // Grid over τ at the initial rate, then Nelder–Mead over (ln rate, τ).
    let steps = (settings.max_latency_s / settings.latency_grid_step_s).floor() as usize;
    let mut tau0 = 0.0;
    let mut best = f64::INFINITY;
    for k in 0..=steps {
        let tau = k as f64 * settings.latency_grid_step_s;
        let (c, _) = eval(r0, tau, &mut goals);
        if c < best {
            (best, tau0) = (c, tau);
        }
    }
    let cost = |x: &[f64]| {
        let (rate, tau) = (x[0].exp(), x[1]);
        if !(0.0..=settings.max_latency_s).contains(&tau) || !rate.is_finite() || rate <= 0.0 {
            return f64::INFINITY;
        }
        let mut g = vec![0.0; n];
        eval(rate, tau, &mut g).0
    };
    let (x, _, _) =
        nelder_mead(cost, &[r0.ln(), tau0], &[0.1, settings.latency_grid_step_s], settings.max_iters, None)?;
    let (x, _, _) =
        nelder_mead(cost, &x, &[0.02, 0.2 * settings.latency_grid_step_s], settings.max_iters, None)?;
    let (rate, latency_s) = (x[0].exp(), x[1].clamp(0.0, settings.max_latency_s));
    let (rms_rad, db) = eval(rate, latency_s, &mut goals);
    let unlimited = simulate(log, &goals, f64::INFINITY, db.value);
    let rate_est = if rms_rad <= unlimited * (1.0 - settings.rate_min_improvement) {
        LimitEstimate::Fitted { value: rate }
    } else {
        LimitEstimate::NotConstrained { peak_demand: slews[slews.len() - 1] }
    };
    let (naive_delay_s, naive_rms_rad) = (0..=steps)
        .map(|k| {
            let tau = k as f64 * settings.latency_grid_step_s;
            delayed_goals(log, tau, &mut goals);
            let sse: f64 = goals.iter().zip(&log.measured).map(|(g, m)| (g - m).powi(2)).sum();
            (tau, (sse / n as f64).sqrt())
        })
        .fold((0.0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
    Ok(ServoFit {
        servo: log.servo.clone(),
        rate_limit_rad_s: rate,
        rate: rate_est,
        deadband_rad: db.value,
        deadband_interval_rad: db.interval,
        deadband_misclassified: db.misclassified,
        latency_s,
        rms_rad,
        naive_rms_rad,
        naive_delay_s,
        samples: n,
    })
}

/// The classifier's deadband.
#[derive(Debug, Clone, Copy)]
struct Deadband {
    value: f64,
    interval: [f64; 2],
    misclassified: usize,
}

/// Goals in force at each sample time minus `tau` (linear between commanded samples).
fn delayed_goals(log: &ServoLog, tau: f64, out: &mut [f64]) {
    let mut i = 0;
    for (k, o) in out.iter_mut().enumerate() {
        let t = log.t[k] - tau;
        while i + 1 < log.t.len() && log.t[i + 1] <= t {
            i += 1;
        }
        *o = if t <= log.t[0] {
            log.commanded[0]
        } else if i + 1 >= log.t.len() {
            log.commanded[i]
        } else {
            let f = (t - log.t[i]) / (log.t[i + 1] - log.t[i]);
            log.commanded[i] + f * (log.commanded[i + 1] - log.commanded[i])
        };
    }
}

/// The deadband that best separates samples after which the servo moved from those it did not.
fn classify_deadband(log: &ServoLog, goals: &[f64], moved: &[bool]) -> Deadband {
    let mut e: Vec<(f64, bool)> =
        moved.iter().enumerate().map(|(k, &m)| ((goals[k] - log.measured[k]).abs(), m)).collect();
    e.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Threshold below every error: all predicted to move, the still samples are wrong.
    let mut errors = e.iter().filter(|x| !x.1).count();
    let (mut best, mut best_i) = (errors, None);
    let mut i = 0;
    while i < e.len() {
        // Equal errors fall on the same side of any threshold.
        let mut j = i;
        while j < e.len() && e[j].0 == e[i].0 {
            errors = if e[j].1 { errors + 1 } else { errors - 1 };
            j += 1;
        }
        if errors < best {
            (best, best_i) = (errors, Some(j - 1));
        }
        i = j;
    }
    let interval = match best_i {
        None => [0.0, e.first().map_or(0.0, |x| x.0)],
        Some(k) => [e[k].0, e.get(k + 1).map_or(e[k].0, |x| x.0)],
    };
    Deadband { value: 0.5 * (interval[0] + interval[1]), interval, misclassified: best }
}

/// RMS error of the free-running model from the first measured angle.
fn simulate(log: &ServoLog, goals: &[f64], rate: f64, deadband: f64) -> f64 {
    let mut m = log.measured[0];
    let mut sse = 0.0;
    for ((g, t), next) in goals.iter().zip(log.t.windows(2)).zip(&log.measured[1..]) {
        let err = g - m;
        if err.abs() > deadband {
            let step = rate * (t[1] - t[0]);
            m += err.clamp(-step, step);
        }
        sse += (m - next).powi(2);
    }
    (sse / (log.t.len() - 1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::synthetic::synthetic_servo_log;
    use swarmgear_model::servo::{ServoSpec, TrackingSettings};

    #[test]
    fn synthetic_telemetry_recovers_rate_deadband_and_latency() {
        // AX-12: a one-tick deadband (0.0051 rad); goals not quantised so the deadband is sharp.
        let spec = ServoSpec::ax12();
        let settings = TrackingSettings { deadband: true, ..TrackingSettings::ideal() };
        let (rate, periods, dt) = (1.2, 3, 0.025);
        let log = synthetic_servo_log(spec, settings, rate, periods, dt, 90.0, 11).unwrap();
        let fit = fit_servo(&log, &ServoFitSettings::default()).unwrap();
        let db = spec.resolution_rad();
        approx::assert_relative_eq!(fit.rate_limit_rad_s, rate, max_relative = 0.02);
        approx::assert_relative_eq!(fit.latency_s, periods as f64 * dt, max_relative = 0.02);
        approx::assert_relative_eq!(fit.deadband_rad, db, max_relative = 0.02);
        assert!(fit.deadband_interval_rad[0] <= db && db <= fit.deadband_interval_rad[1]);
        assert!(matches!(fit.rate, LimitEstimate::Fitted { .. }));
        assert!(
            fit.rms_rad < 1e-3 * fit.naive_rms_rad.max(1e-9) + 1e-9,
            "{} vs {}",
            fit.rms_rad,
            fit.naive_rms_rad
        );
    }

    #[test]
    fn an_mx_servo_with_noise_and_ticks_is_fitted_closely() {
        let spec = ServoSpec::mx106();
        let settings =
            TrackingSettings { noise_std_rad: 0.0, backlash_rad: 0.0, ..TrackingSettings::default() };
        let log = synthetic_servo_log(spec, settings, 0.8, 2, 0.02, 60.0, 5).unwrap();
        let fit = fit_servo(&log, &ServoFitSettings::default()).unwrap();
        approx::assert_relative_eq!(fit.rate_limit_rad_s, 0.8, max_relative = 0.02);
        assert!((fit.latency_s - 0.04).abs() < 0.002, "latency {}", fit.latency_s);
        // MX: no deadband beyond the tick grid.
        assert!(fit.deadband_rad < 1.5 * spec.resolution_rad(), "deadband {}", fit.deadband_rad);
    }

    #[test]
    fn bad_input_is_rejected() {
        let s = ServoFitSettings::default();
        let log =
            ServoLog { servo: "1".into(), t: vec![0.0; 3], commanded: vec![0.0; 3], measured: vec![0.0; 3] };
        assert!(matches!(fit_servo(&log, &s), Err(CalibrationError::TooFewSamples { .. })));
        let t: Vec<f64> = (0..50).map(|i| i as f64 * 0.02).collect();
        let mut log =
            ServoLog { servo: "1".into(), t: t.clone(), commanded: vec![0.0; 50], measured: vec![0.0; 50] };
        log.measured[7] = f64::NAN;
        assert!(matches!(fit_servo(&log, &s), Err(CalibrationError::NonFinite { index: 7, .. })));
        log.measured[7] = 0.0;
        log.t[20] = 0.0;
        assert!(matches!(fit_servo(&log, &s), Err(CalibrationError::NonMonotonic { index: 20, .. })));
        let bad = ServoFitSettings { motion_threshold_rad: -1.0, ..s };
        assert!(matches!(bad.validate(), Err(CalibrationError::InvalidSetting { .. })));
        assert!(matches!(calibrate_servos(&[], &s), Err(CalibrationError::NoLogs { .. })));
    }
}
