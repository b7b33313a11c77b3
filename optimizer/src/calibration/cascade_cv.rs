//! Held-out validation of the cascaded follower model: leave-one-flight-out cross-validation
//! (folds in parallel, each warm-started from the pooled fit) and scoring a given model on logs
//! without refitting.
//!
//! Both baselines are scored on the held-out samples: the naive model at the logs' own timestamps,
//! and at the constant delay that is best on the held-out flight itself (chosen on the data it is
//! scored on, so stricter than what the model gets). Pooled figures sum squared errors over all
//! folds' samples.

use rayon::prelude::*;
use swarmgear_model::drone::{CascadeParams, DroneParams};

use super::CalibrationError;
use super::DroneLog;
use super::cascade::{
    AxisDisturbance, AxisLog, CascadeFit, CascadeFitSettings, fit_axis_logs, prepare_axis_logs,
    score_axis_logs,
};
use super::drone::{NaiveFit, Prepared, naive_prepared, simulate_all};
use crate::run_control::CancelToken;

/// A model scored on logs it was not fitted on.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeldOutScore {
    /// The flight (or `flight/drone` for one log).
    pub name: String,
    /// RMS 3-D error, m.
    pub rms_m: f64,
    /// Per axis, m.
    pub rms_axis_m: [f64; 3],
    /// Measurements scored.
    pub samples: usize,
    /// The naive model on the same samples.
    pub naive: NaiveFit,
    /// `rms_m / naive.rms_m`.
    pub ratio: f64,
    /// `rms_m / naive.best_delay_rms_m`.
    pub ratio_best_delay: f64,
}

/// Pooled figures over several [`HeldOutScore`]s.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PooledScore {
    /// RMS 3-D error over all samples, m.
    pub rms_m: f64,
    /// The naive model without offset over the same samples, m.
    pub naive_rms_m: f64,
    /// The naive model at each part's own best delay, pooled, m.
    pub best_delay_naive_rms_m: f64,
    /// `rms_m / naive_rms_m`.
    pub ratio: f64,
    /// `rms_m / best_delay_naive_rms_m`.
    pub ratio_best_delay: f64,
    /// Largest per-part ratio to the naive model.
    pub worst_ratio: f64,
    /// Largest per-part ratio to the best-delay naive model.
    pub worst_ratio_best_delay: f64,
}

/// One leave-one-flight-out fold.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CascadeFold {
    /// Model fitted on the other flights.
    pub params: CascadeParams,
    /// Its score on the held-out flight.
    pub score: HeldOutScore,
    /// Per-drone static position offsets (mean residual per drone name and axis on the fitting
    /// flights, m): a hover/marker bias that belongs to the drone, not to its setpoints.
    pub offsets: Vec<(String, [f64; 3])>,
    /// The score on the held-out flight with each drone's offset taken off (drones the fitting
    /// flights do not have get none).
    pub score_with_offsets: HeldOutScore,
}

/// Leave-one-flight-out cross-validation of the cascaded model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CascadeCrossValidation {
    /// The pooled fit over all flights (the folds' warm start, and the model to use).
    pub pooled: CascadeFit,
    /// One fold per flight, by flight name.
    pub folds: Vec<CascadeFold>,
    /// Pooled over the folds.
    pub held_out: PooledScore,
    /// Pooled over the folds with per-drone offsets.
    pub held_out_with_offsets: PooledScore,
}

/// A model file scored on logs without refitting.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CascadeEvaluation {
    /// Per flight.
    pub flights: Vec<HeldOutScore>,
    /// Pooled.
    pub pooled: PooledScore,
    /// The residual disturbance per axis over all logs (cascaded models only).
    pub disturbance: Option<[AxisDisturbance; 3]>,
}

fn flight_names(logs: &[AxisLog]) -> Vec<String> {
    let mut names: Vec<String> = logs.iter().map(|l| l.prepared.flight.clone()).collect();
    names.sort();
    names.dedup();
    names
}

fn score_part(
    name: &str,
    logs: &[AxisLog],
    params: &CascadeParams,
    settings: &CascadeFitSettings,
) -> HeldOutScore {
    let s = score_axis_logs(logs, params);
    let prepared: Vec<Prepared> = logs.iter().map(|l| l.prepared.clone()).collect();
    let naive = naive_prepared(&prepared, &settings.base);
    HeldOutScore {
        name: name.to_string(),
        rms_m: s.rms(),
        rms_axis_m: s.rms_axis(),
        samples: s.n,
        naive,
        ratio: s.rms() / naive.rms_m,
        ratio_best_delay: s.rms() / naive.best_delay_rms_m,
    }
}

/// Mean residual per drone name and axis over `logs` (names in order of first appearance).
fn drone_offsets(logs: &[AxisLog], params: &CascadeParams) -> Vec<(String, [f64; 3])> {
    let mut out: Vec<(String, [f64; 3], usize)> = Vec::new();
    for l in logs {
        let d = &l.prepared.drone;
        let idx = match out.iter().position(|o| &o.0 == d) {
            Some(i) => i,
            None => {
                out.push((d.clone(), [0.0; 3], 0));
                out.len() - 1
            }
        };
        for ax in 0..3 {
            let mut r = Vec::new();
            l.simulate(ax, &params.axes[ax], &mut r);
            out[idx].1[ax] += r.iter().sum::<f64>();
        }
        out[idx].2 += l.prepared.obs.len();
    }
    out.into_iter().map(|(d, s, n)| (d, s.map(|v| v / n.max(1) as f64))).collect()
}

/// Like [`score_part`] with each log's drone offset subtracted from its residuals.
fn score_offsets(
    name: &str,
    logs: &[AxisLog],
    params: &CascadeParams,
    offsets: &[(String, [f64; 3])],
    settings: &CascadeFitSettings,
) -> HeldOutScore {
    let mut sse_axis = [0.0; 3];
    let mut n = 0;
    for l in logs {
        let off = offsets.iter().find(|o| o.0 == l.prepared.drone).map_or([0.0; 3], |o| o.1);
        for (ax, sse) in sse_axis.iter_mut().enumerate() {
            let mut r = Vec::new();
            l.simulate(ax, &params.axes[ax], &mut r);
            *sse += r.iter().map(|e| (e - off[ax]).powi(2)).sum::<f64>();
        }
        n += l.prepared.obs.len();
    }
    let prepared: Vec<Prepared> = logs.iter().map(|l| l.prepared.clone()).collect();
    let naive = naive_prepared(&prepared, &settings.base);
    let nn = n.max(1) as f64;
    let rms = (sse_axis.iter().sum::<f64>() / nn).sqrt();
    HeldOutScore {
        name: name.to_string(),
        rms_m: rms,
        rms_axis_m: sse_axis.map(|e| (e / nn).sqrt()),
        samples: n,
        naive,
        ratio: rms / naive.rms_m,
        ratio_best_delay: rms / naive.best_delay_rms_m,
    }
}

/// Pool per-part scores by their sample counts.
pub fn pool_scores(parts: &[HeldOutScore]) -> PooledScore {
    let n: f64 = parts.iter().map(|p| p.samples as f64).sum::<f64>().max(1.0);
    let pool = |f: &dyn Fn(&HeldOutScore) -> f64| {
        (parts.iter().map(|p| f(p).powi(2) * p.samples as f64).sum::<f64>() / n).sqrt()
    };
    let rms_m = pool(&|p| p.rms_m);
    let naive_rms_m = pool(&|p| p.naive.rms_m);
    let best_delay_naive_rms_m = pool(&|p| p.naive.best_delay_rms_m);
    PooledScore {
        rms_m,
        naive_rms_m,
        best_delay_naive_rms_m,
        ratio: rms_m / naive_rms_m,
        ratio_best_delay: rms_m / best_delay_naive_rms_m,
        worst_ratio: parts.iter().map(|p| p.ratio).fold(0.0, f64::max),
        worst_ratio_best_delay: parts.iter().map(|p| p.ratio_best_delay).fold(0.0, f64::max),
    }
}

/// Leave-one-flight-out cross-validation: the pooled fit, then one fit per held-out flight on the
/// others, started from the pooled fit, folds in parallel (results in flight order).
pub fn cross_validate_cascade(
    logs: &[DroneLog],
    settings: &CascadeFitSettings,
    cancel: Option<&CancelToken>,
) -> Result<CascadeCrossValidation, CalibrationError> {
    let prepared = prepare_axis_logs(logs, settings)?;
    let flights = flight_names(&prepared);
    if flights.len() < 2 {
        return Err(CalibrationError::TooFewFlights { flights: flights.len() });
    }
    let pooled = fit_axis_logs(&prepared, &[settings.initial; 3], settings, cancel)?;
    let warm = pooled.params.axes;
    let folds = flights
        .par_iter()
        .map(|f| {
            let (test, train): (Vec<AxisLog>, Vec<AxisLog>) =
                prepared.iter().cloned().partition(|l| &l.prepared.flight == f);
            let warm_settings = CascadeFitSettings { multi_start: false, ..*settings };
            let fit = fit_axis_logs(&train, &warm, &warm_settings, cancel)?;
            let offsets = drone_offsets(&train, &fit.params);
            Ok(CascadeFold {
                score: score_part(f, &test, &fit.params, settings),
                score_with_offsets: score_offsets(f, &test, &fit.params, &offsets, settings),
                offsets,
                params: fit.params,
            })
        })
        .collect::<Result<Vec<_>, CalibrationError>>()?;
    let scores: Vec<HeldOutScore> = folds.iter().map(|f| f.score.clone()).collect();
    let with: Vec<HeldOutScore> = folds.iter().map(|f| f.score_with_offsets.clone()).collect();
    Ok(CascadeCrossValidation {
        pooled,
        held_out: pool_scores(&scores),
        held_out_with_offsets: pool_scores(&with),
        folds,
    })
}

/// Score `params` on `logs` per flight and pooled, without refitting.
pub fn evaluate_cascade(
    logs: &[DroneLog],
    params: &CascadeParams,
    settings: &CascadeFitSettings,
) -> Result<CascadeEvaluation, CalibrationError> {
    params.validate().map_err(|e| CalibrationError::Simulation(format!("model: {e}")))?;
    let prepared = prepare_axis_logs(logs, settings)?;
    let flights = flight_names(&prepared)
        .iter()
        .map(|f| {
            let part: Vec<AxisLog> = prepared.iter().filter(|l| &l.prepared.flight == f).cloned().collect();
            score_part(f, &part, params, settings)
        })
        .collect::<Vec<_>>();
    let disturbance = Some(score_axis_logs(&prepared, params).disturbance);
    Ok(CascadeEvaluation { pooled: pool_scores(&flights), flights, disturbance })
}

/// Score a SPEC §4 (or feed-forward) model `params` on `logs` per flight and pooled, without
/// refitting, on the same samples as [`evaluate_cascade`] (no setpoint clock offset).
pub fn evaluate_spec(
    logs: &[DroneLog],
    params: &DroneParams,
    settings: &CascadeFitSettings,
) -> Result<CascadeEvaluation, CalibrationError> {
    params.validate().map_err(|e| CalibrationError::Simulation(format!("model: {e}")))?;
    let prepared = prepare_axis_logs(logs, settings)?;
    let flights = flight_names(&prepared)
        .iter()
        .map(|f| {
            let part: Vec<Prepared> =
                prepared.iter().filter(|l| &l.prepared.flight == f).map(|l| l.prepared.clone()).collect();
            let s = simulate_all(&part, params, 0.0)
                .ok_or_else(|| CalibrationError::Simulation(format!("flight {f}: model rejected")))?;
            let naive = naive_prepared(&part, &settings.base);
            let n = s.n.max(1) as f64;
            Ok(HeldOutScore {
                name: f.clone(),
                rms_m: s.rms(),
                rms_axis_m: s.sse_axis.map(|e| (e / n).sqrt()),
                samples: s.n,
                naive,
                ratio: s.rms() / naive.rms_m,
                ratio_best_delay: s.rms() / naive.best_delay_rms_m,
            })
        })
        .collect::<Result<Vec<_>, CalibrationError>>()?;
    Ok(CascadeEvaluation { pooled: pool_scores(&flights), flights, disturbance: None })
}
