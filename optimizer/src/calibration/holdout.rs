//! Validation of drone fits on flights they were not fitted on: leave-one-flight-out
//! cross-validation, and a calibration with explicitly held-out flights (what the gRPC
//! `CalibrateDrones` call runs).
//!
//! Held-out flights are only simulated, never fitted: the model and its setpoint clock offset come
//! from the other flights, the held-out flight contributes its setpoints, its first measured
//! position and the measurements it is scored on. The naive baseline is scored on the same held-out
//! samples at the log's own timestamps; the best-offset naive model beside it has its offset chosen
//! on the held-out flight itself (so it is a stricter comparison than the model gets).
//!
//! ## References
//! - M. Stone, "Cross-validatory choice and assessment of statistical predictions", J. R. Stat.
//!   Soc. B 36 (1974).

use rayon::prelude::*;
use swarmgear_model::drone::DroneParams;

use super::drone::{
    DroneFit, DroneFitSettings, NaiveFit, Prepared, fit_prepared, naive_prepared, prepare, simulate_all,
};
use super::{CalibrationError, DroneLog};
use crate::run_control::CancelToken;

/// One leave-one-flight-out fold.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FoldResult {
    /// The held-out flight.
    pub held_out: String,
    /// Model fitted on all other flights.
    pub params: DroneParams,
    /// Setpoint clock offset fitted on the other flights, s (≤ 0).
    pub clock_offset_s: f64,
    /// RMS 3-D position error of that model on the held-out flight, m.
    pub held_out_rms_m: f64,
    /// The naive model on the held-out flight.
    pub naive: NaiveFit,
    /// `held_out_rms_m / naive.rms_m` (naive without clock offset: the target ≤ 0.6).
    pub ratio: f64,
    /// `held_out_rms_m / naive.best_delay_rms_m` (naive at its best offset on this flight).
    pub ratio_best_delay: f64,
}

/// Leave-one-flight-out cross-validation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CrossValidation {
    /// One fold per flight, by flight name.
    pub folds: Vec<FoldResult>,
    /// Largest held-out ratio to the naive model without offset.
    pub worst_ratio: f64,
    /// Mean held-out ratio to the naive model without offset.
    pub mean_ratio: f64,
    /// Largest held-out ratio to the best-offset naive model.
    pub worst_ratio_best_delay: f64,
}

/// A pooled fit over one drone name's fitting logs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DroneNameFit {
    /// Drone name.
    pub drone: String,
    /// Fit over that drone's logs of the fitting flights.
    pub fit: DroneFit,
}

/// The pooled model's prediction of one held-out log.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeldOutLog {
    /// Flight.
    pub flight: String,
    /// Drone.
    pub drone: String,
    /// RMS 3-D position error of the pooled model on this log, m.
    pub rms_m: f64,
    /// The naive model on the same samples.
    pub naive: NaiveFit,
    /// Measurements scored.
    pub samples: usize,
}

/// A calibration with some flights held out.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HoldoutCalibration {
    /// One fit per drone name, in order of first appearance among the fitting logs.
    pub per_drone: Vec<DroneNameFit>,
    /// One fit over all fitting logs.
    pub pooled: DroneFit,
    /// One entry per held-out log, in input order.
    pub held_out: Vec<HeldOutLog>,
}

/// Leave-one-flight-out: for each flight, fit on the others and score on it.
pub fn cross_validate(
    logs: &[DroneLog],
    settings: &DroneFitSettings,
) -> Result<CrossValidation, CalibrationError> {
    let prepared = prepare(logs, settings)?;
    cross_validate_prepared(&prepared, settings)
}

/// Fit per drone name and pooled on the logs whose flight is not in `holdout_flights`, and predict
/// the held-out logs with the pooled model. Stops with [`CalibrationError::Cancelled`] when
/// `cancel` fires.
pub fn calibrate_holdout(
    logs: &[DroneLog],
    holdout_flights: &[String],
    settings: &DroneFitSettings,
    cancel: Option<&CancelToken>,
) -> Result<HoldoutCalibration, CalibrationError> {
    let prepared = prepare(logs, settings)?;
    if let Some(f) = holdout_flights.iter().find(|f| !prepared.iter().any(|p| &p.flight == *f)) {
        return Err(CalibrationError::UnknownFlight { flight: f.clone() });
    }
    let (test, train): (Vec<Prepared>, Vec<Prepared>) =
        prepared.into_iter().partition(|p| holdout_flights.contains(&p.flight));
    if train.is_empty() {
        return Err(CalibrationError::NoLogs { what: "fitting (every flight is held out)" });
    }
    let mut names: Vec<String> = Vec::new();
    for p in &train {
        if !names.contains(&p.drone) {
            names.push(p.drone.clone());
        }
    }
    let per_drone = names
        .par_iter()
        .map(|d| {
            let logs: Vec<Prepared> = train.iter().filter(|p| &p.drone == d).cloned().collect();
            Ok(DroneNameFit { drone: d.clone(), fit: fit_prepared(&logs, settings, cancel)? })
        })
        .collect::<Result<Vec<_>, CalibrationError>>()?;
    let pooled = fit_prepared(&train, settings, cancel)?;
    let lead = -pooled.clock_offset_s;
    let held_out = test
        .iter()
        .map(|p| {
            let s = simulate_all(std::slice::from_ref(p), &pooled.params, lead)
                .ok_or_else(|| CalibrationError::Simulation(format!("held-out {}", p.name)))?;
            Ok(HeldOutLog {
                flight: p.flight.clone(),
                drone: p.drone.clone(),
                rms_m: s.rms(),
                naive: naive_prepared(std::slice::from_ref(p), settings),
                samples: s.n,
            })
        })
        .collect::<Result<Vec<_>, CalibrationError>>()?;
    Ok(HoldoutCalibration { per_drone, pooled, held_out })
}

/// Distinct flight names, sorted.
pub(super) fn flight_names(logs: &[Prepared]) -> Vec<String> {
    let mut names: Vec<String> = logs.iter().map(|l| l.flight.clone()).collect();
    names.sort();
    names.dedup();
    names
}

pub(super) fn cross_validate_prepared(
    logs: &[Prepared],
    settings: &DroneFitSettings,
) -> Result<CrossValidation, CalibrationError> {
    let flights = flight_names(logs);
    if flights.len() < 2 {
        return Err(CalibrationError::TooFewFlights { flights: flights.len() });
    }
    // Folds are independent: in parallel, collected in flight order (deterministic).
    let folds = flights
        .par_iter()
        .map(|f| {
            let (test, train): (Vec<Prepared>, Vec<Prepared>) =
                logs.iter().cloned().partition(|l| &l.flight == f);
            let fit = fit_prepared(&train, settings, None)?;
            let s = simulate_all(&test, &fit.params, -fit.clock_offset_s)
                .ok_or_else(|| CalibrationError::Simulation(format!("fold {f}")))?;
            let naive = naive_prepared(&test, settings);
            Ok(FoldResult {
                held_out: f.clone(),
                params: fit.params,
                clock_offset_s: fit.clock_offset_s,
                held_out_rms_m: s.rms(),
                naive,
                ratio: s.rms() / naive.rms_m,
                ratio_best_delay: s.rms() / naive.best_delay_rms_m,
            })
        })
        .collect::<Result<Vec<_>, CalibrationError>>()?;
    let worst_ratio = folds.iter().map(|f| f.ratio).fold(0.0, f64::max);
    let mean_ratio = folds.iter().map(|f| f.ratio).sum::<f64>() / folds.len() as f64;
    let worst_ratio_best_delay = folds.iter().map(|f| f.ratio_best_delay).fold(0.0, f64::max);
    Ok(CrossValidation { folds, worst_ratio, mean_ratio, worst_ratio_best_delay })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::synthetic::{SyntheticDrone, linear_drone, synthetic_drone_log};

    fn truth() -> DroneParams {
        linear_drone(3.4, 0.6, 0.04)
    }

    fn logs() -> Vec<DroneLog> {
        let shape = SyntheticDrone { duration_s: 25.0, ..SyntheticDrone::default() };
        let mut out = Vec::new();
        for (k, flight) in ["a", "b", "c"].iter().enumerate() {
            for d in ["cf1", "cf2"] {
                let seed = 100 + 2 * k as u64 + u64::from(d == "cf2");
                out.push(synthetic_drone_log(&truth(), &shape, flight, d, seed).unwrap());
            }
        }
        out
    }

    #[test]
    fn held_out_flights_are_predicted_not_fitted() {
        let logs = logs();
        let s = DroneFitSettings { fit_limits: false, ..DroneFitSettings::default() };
        let cal = calibrate_holdout(&logs, &["b".to_string()], &s, None).unwrap();
        assert_eq!(cal.per_drone.iter().map(|d| d.drone.as_str()).collect::<Vec<_>>(), ["cf1", "cf2"]);
        assert_eq!(cal.held_out.len(), 2);
        assert!(cal.held_out.iter().all(|h| h.flight == "b"));
        let p = cal.pooled.params;
        assert!((p.omega / 3.4 - 1.0).abs() < 0.02 && (p.latency / 0.04 - 1.0).abs() < 0.02, "{p:?}");
        for h in &cal.held_out {
            assert!(h.rms_m < 0.1 * h.naive.rms_m, "{h:?}");
        }
        // The pooled fit is the fit of the training logs alone.
        let train: Vec<DroneLog> = logs.iter().filter(|l| l.flight != "b").cloned().collect();
        let direct = crate::calibration::fit_drones(&train, &s).unwrap();
        assert_eq!(direct, cal.pooled);
    }

    #[test]
    fn cross_validation_reports_both_baselines() {
        let cv =
            cross_validate(&logs(), &DroneFitSettings { fit_limits: false, ..Default::default() }).unwrap();
        assert_eq!(cv.folds.len(), 3);
        for f in &cv.folds {
            assert!(f.ratio < 0.1 && f.ratio <= f.ratio_best_delay, "{f:?}");
        }
        assert!(cv.worst_ratio >= cv.mean_ratio);
    }

    #[test]
    fn bad_holdouts_and_cancellation_are_errors() {
        let logs = logs();
        let s = DroneFitSettings::default();
        assert!(matches!(
            calibrate_holdout(&logs, &["zz".to_string()], &s, None),
            Err(CalibrationError::UnknownFlight { flight }) if flight == "zz"
        ));
        let all: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        assert!(matches!(calibrate_holdout(&logs, &all, &s, None), Err(CalibrationError::NoLogs { .. })));
        let cancel = CancelToken::new();
        cancel.cancel();
        assert!(matches!(calibrate_holdout(&logs, &[], &s, Some(&cancel)), Err(CalibrationError::Cancelled)));
        let one = &logs[..2];
        assert!(matches!(cross_validate(one, &s), Err(CalibrationError::TooFewFlights { flights: 1 })));
    }
}
