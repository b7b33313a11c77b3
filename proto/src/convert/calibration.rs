//! `CalibrateDrones` on the wire: flight logs and the request become the optimizer's calibration
//! inputs (`swarmgear_optimizer::calibration`), the held-out calibration becomes the response, and
//! back again for clients that compare a server's answer with an in-process fit.
//!
//! Field paths in errors follow the request, e.g. `logs[0].setpoints.times_s[3]`. A log's
//! `start_s`/`end_s` window keeps the position samples inside it and the setpoints in force inside
//! it (the last one before `start_s` included, since it is held).

use swarmgear_model::drone::{CascadeParams, DroneParams};
use swarmgear_optimizer::calibration::{
    AxisTying, CascadeCrossValidation, CascadeEvaluation, CascadeFit, CascadeFitSettings, DroneFit,
    DroneFitSettings, DroneHoldoutFit, DroneLog, HeldOutLog, HeldOutScore, HoldoutCalibration, MemberFit,
    NaiveFit, PooledScore, Track, gauss_markov, ramp_lag_s,
};

use super::{ConvertError, finite, path, vec3};
use crate::v1;

/// A converted `CalibrateDrones` request.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationCall {
    /// The logs, windows applied.
    pub logs: Vec<DroneLog>,
    /// Flights predicted, not fitted.
    pub holdout_flights: Vec<String>,
    /// Fit settings (defaults with the request's limits and feed-forward switches, budget and
    /// clock-offset bound).
    pub settings: DroneFitSettings,
    /// The request's seed (echoed).
    pub seed: u64,
    /// What the call does: SPEC §4's held-out fit (the fields above), a cascaded fit, or an
    /// evaluation without refitting.
    pub mode: CalibrationMode,
}

/// What a `CalibrateDrones` call does.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationMode {
    /// SPEC §4's held-out calibration (`holdout_flights`, `settings`).
    Spec,
    /// The cascaded family: the pooled fit, leave-one-flight-out if asked, members if asked.
    Cascade {
        /// Fit settings (axis tying from the family).
        settings: CascadeFitSettings,
        /// Leave-one-flight-out.
        cross_validate: bool,
        /// Every log on its own and every drone left out.
        members: bool,
    },
    /// Score a cascaded model without refitting.
    EvaluateCascade {
        /// The model.
        model: CascadeParams,
        /// Scoring settings (segments, grid, naive baselines).
        settings: CascadeFitSettings,
    },
    /// Score a SPEC §4 model without refitting, on the cascaded scoring's samples.
    EvaluateSpec {
        /// The model.
        model: DroneParams,
        /// Scoring settings.
        settings: CascadeFitSettings,
    },
}

/// The domain inputs of a `CalibrateDrones` request.
pub fn calibration_request(req: &v1::CalibrateDronesRequest) -> Result<CalibrationCall, ConvertError> {
    if req.logs.is_empty() {
        return Err(ConvertError::invalid("logs", "needs at least one flight log"));
    }
    let logs = req
        .logs
        .iter()
        .enumerate()
        .map(|(k, l)| flight_log(&format!("logs[{k}]"), l))
        .collect::<Result<Vec<_>, _>>()?;
    let mut settings = DroneFitSettings {
        fit_limits: req.fit_limits,
        fit_velocity_feedforward: req.fit_velocity_feedforward,
        ..DroneFitSettings::default()
    };
    if let Some(b) = &req.budget {
        if let Some(e) = b.evaluations {
            if e < 10 {
                return Err(ConvertError::invalid(
                    "budget.evaluations",
                    format!("a calibration search needs >= 10 iterations, got {e}"),
                ));
            }
            settings.max_iters = u64::from(e);
        }
        if let Some(s) = b.starts
            && s != 1
        {
            return Err(ConvertError::unsupported(
                "budget.starts",
                format!("calibration runs 1 start, got {s}"),
            ));
        }
        if b.solver() == v1::Solver::ParticleSwarm {
            return Err(ConvertError::unsupported("budget.solver", "calibration uses Nelder–Mead"));
        }
    }
    if let Some(c) = req.max_clock_offset_s {
        if !(c.is_finite() && (0.0..=5.0).contains(&c)) {
            return Err(ConvertError::invalid("max_clock_offset_s", format!("must be in [0, 5] s, got {c}")));
        }
        settings.max_clock_offset_s = c;
    }
    for (k, f) in req.holdout_flights.iter().enumerate() {
        if !logs.iter().any(|l| &l.flight == f) {
            return Err(ConvertError::invalid(
                format!("holdout_flights[{k}]"),
                format!("{f:?} is not the flight of any log"),
            ));
        }
    }
    if logs.iter().all(|l| req.holdout_flights.contains(&l.flight)) {
        return Err(ConvertError::invalid(
            "holdout_flights",
            "holds out every flight, leaving nothing to fit",
        ));
    }
    let mode = mode(req)?;
    Ok(CalibrationCall { logs, holdout_flights: req.holdout_flights.clone(), settings, seed: req.seed, mode })
}

/// The call's mode; the SPEC-only fields are refused outside SPEC §4's fit, naming the field.
fn mode(req: &v1::CalibrateDronesRequest) -> Result<CalibrationMode, ConvertError> {
    let family = v1::DroneFamily::try_from(req.family)
        .map_err(|_| ConvertError::invalid("family", format!("unknown drone family {}", req.family)))?;
    let cascade_settings = |tying| CascadeFitSettings { tying, ..CascadeFitSettings::default() };
    let spec_only = [
        ("holdout_flights", !req.holdout_flights.is_empty()),
        ("budget", req.budget.is_some()),
        ("fit_limits", req.fit_limits),
        ("max_clock_offset_s", req.max_clock_offset_s.is_some()),
        ("fit_velocity_feedforward", req.fit_velocity_feedforward),
    ];
    let refuse = |fields: &[(&str, bool)], why: &str| match fields.iter().find(|(_, set)| *set) {
        Some((field, _)) => Err(ConvertError::invalid(*field, why.to_owned())),
        None => Ok(()),
    };
    if let Some(e) = &req.evaluate {
        refuse(&spec_only, "an evaluation scores a model as given: no fit settings")?;
        refuse(
            &[
                ("family", family != v1::DroneFamily::Unspecified),
                ("cross_validate", req.cross_validate),
                ("fit_members", req.fit_members),
            ],
            "an evaluation scores a model as given: no fit settings",
        )?;
        let settings = cascade_settings(AxisTying::Horizontal);
        return Ok(match e {
            v1::calibrate_drones_request::Evaluate::EvaluateCascade(m) => CalibrationMode::EvaluateCascade {
                model: super::fidelity::cascade_from_proto("evaluate_cascade", m)?,
                settings,
            },
            v1::calibrate_drones_request::Evaluate::EvaluateDrone(m) => CalibrationMode::EvaluateSpec {
                model: super::swarm::drone_params("evaluate_drone", Some(m))?,
                settings,
            },
        });
    }
    let tying = match family {
        v1::DroneFamily::Unspecified | v1::DroneFamily::Spec => {
            refuse(
                &[("cross_validate", req.cross_validate), ("fit_members", req.fit_members)],
                "only the cascaded families take this (SPEC §4 cross-validates through holdout_flights)",
            )?;
            return Ok(CalibrationMode::Spec);
        }
        v1::DroneFamily::Cascade => AxisTying::Horizontal,
        v1::DroneFamily::CascadePerAxis => AxisTying::PerAxis,
    };
    refuse(&spec_only, "a SPEC §4 fit setting: the cascaded families do not take it")?;
    Ok(CalibrationMode::Cascade {
        settings: cascade_settings(tying),
        cross_validate: req.cross_validate,
        members: req.fit_members,
    })
}

/// A score on the wire.
pub fn held_out_score_to_proto(h: &HeldOutScore) -> v1::HeldOutScore {
    score_fields(&h.name, h.rms_m, &h.naive, h.samples)
}

fn score_fields(name: &str, rms_m: f64, naive: &NaiveFit, samples: usize) -> v1::HeldOutScore {
    v1::HeldOutScore {
        name: name.to_owned(),
        rms_error_m: rms_m,
        naive_rms_error_m: naive.rms_m,
        naive_best_delay_rms_error_m: naive.best_delay_rms_m,
        naive_best_delay_s: naive.best_delay_s,
        samples: samples as u64,
    }
}

fn pooled_to_proto(p: &PooledScore) -> v1::PooledScore {
    v1::PooledScore {
        rms_error_m: p.rms_m,
        ratio: p.ratio,
        ratio_best_delay: p.ratio_best_delay,
        worst_ratio: p.worst_ratio,
        worst_ratio_best_delay: p.worst_ratio_best_delay,
    }
}

/// The response of a cascaded calibration (its fit, the folds when cross-validated, the members
/// when fitted), with the run bookkeeping `run`.
pub fn cascade_calibration_response(
    fit: &CascadeFit,
    cross_validation: Option<&CascadeCrossValidation>,
    members: &[MemberFit],
    without_drone: &[DroneHoldoutFit],
    run: v1::RunInfo,
) -> v1::CalibrateDronesResponse {
    let gm = gauss_markov(&fit.disturbance);
    let cascade = v1::CascadeCalibration {
        model: Some(super::fidelity::cascade_to_proto(&fit.params)),
        disturbance: Some(super::fidelity::gauss_markov_to_proto(&gm)),
        fit: Some(score_fields("pooled", fit.rms_m, &fit.naive, fit.samples)),
        duration_s: fit.duration_s,
        folds: cross_validation
            .map(|c| c.folds.iter().map(|f| held_out_score_to_proto(&f.score)).collect())
            .unwrap_or_default(),
        held_out: cross_validation.map(|c| pooled_to_proto(&c.held_out)),
        members: members
            .iter()
            .map(|m| v1::CascadeMember {
                log: m.log.clone(),
                drone: m.drone.clone(),
                model: Some(super::fidelity::cascade_to_proto(&m.cascade)),
                rms_error_m: m.rms_m,
            })
            .collect(),
        without_drone: without_drone
            .iter()
            .map(|w| v1::CascadeWithout {
                drone: w.drone.clone(),
                model: Some(super::fidelity::cascade_to_proto(&w.cascade)),
            })
            .collect(),
    };
    v1::CalibrateDronesResponse { cascade: Some(cascade), run: Some(run), ..Default::default() }
}

/// The response of an evaluation without refitting.
pub fn evaluation_response(e: &CascadeEvaluation, run: v1::RunInfo) -> v1::CalibrateDronesResponse {
    let evaluation = v1::ModelEvaluation {
        flights: e.flights.iter().map(held_out_score_to_proto).collect(),
        pooled: Some(pooled_to_proto(&e.pooled)),
        disturbance: e.disturbance.as_ref().map(|d| super::fidelity::gauss_markov_to_proto(&gauss_markov(d))),
    };
    v1::CalibrateDronesResponse { evaluation: Some(evaluation), run: Some(run), ..Default::default() }
}

/// One wire log as a domain log (window applied; times finite and strictly increasing, points
/// finite, at least 2 samples per track after the window).
pub fn flight_log(field: &str, l: &v1::FlightLog) -> Result<DroneLog, ConvertError> {
    if l.flight.is_empty() {
        return Err(ConvertError::invalid(path(field, "flight"), "must name the flight"));
    }
    if l.drone.is_empty() {
        return Err(ConvertError::invalid(path(field, "drone"), "must name the drone"));
    }
    let start = l.start_s.map(|v| finite(&path(field, "start_s"), v)).transpose()?;
    let end = l.end_s.map(|v| finite(&path(field, "end_s"), v)).transpose()?;
    if let (Some(s), Some(e)) = (start, end)
        && s >= e
    {
        return Err(ConvertError::invalid(
            path(field, "start_s"),
            format!("{s} s is not before end_s {e} s"),
        ));
    }
    let (lo, hi) = (start.unwrap_or(f64::NEG_INFINITY), end.unwrap_or(f64::INFINITY));
    let setpoints = track(&path(field, "setpoints"), l.setpoints.as_ref())?;
    let positions = track(&path(field, "positions"), l.positions.as_ref())?;
    // The setpoint in force at `lo` is the last one at or before it.
    let first_sp = setpoints.t.partition_point(|&t| t <= lo).saturating_sub(1);
    let setpoints = window(&setpoints, |i, t| i >= first_sp && t <= hi);
    let positions = window(&positions, |_, t| t >= lo && t <= hi);
    for (name, t) in [("setpoints", &setpoints), ("positions", &positions)] {
        if t.t.len() < 2 {
            return Err(ConvertError::invalid(
                path(field, name),
                format!("needs at least 2 samples inside [start_s, end_s], got {}", t.t.len()),
            ));
        }
    }
    Ok(DroneLog { flight: l.flight.clone(), drone: l.drone.clone(), setpoints, positions })
}

/// A domain log on the wire (no window).
pub fn flight_log_to_proto(log: &DroneLog) -> v1::FlightLog {
    v1::FlightLog {
        flight: log.flight.clone(),
        drone: log.drone.clone(),
        setpoints: Some(track_to_proto(&log.setpoints)),
        positions: Some(track_to_proto(&log.positions)),
        start_s: None,
        end_s: None,
    }
}

/// One fit on the wire, named `drone` (a drone name or `"pooled"`).
pub fn drone_fit_to_proto(drone: &str, f: &DroneFit) -> v1::DroneFit {
    v1::DroneFit {
        drone: drone.to_owned(),
        model: Some(super::formation::drone_model_fields(&f.params)),
        rms_error_m: f.rms_m,
        naive_rms_error_m: f.naive.rms_m,
        samples: f.samples as u64,
        naive_best_offset_rms_error_m: f.naive.best_delay_rms_m,
        naive_best_offset_s: f.naive.best_delay_s,
        setpoint_clock_offset_s: f.clock_offset_s,
        duration_s: f.duration_s,
        ramp_lag_s: ramp_lag_s(&f.params),
    }
}

/// One held-out log on the wire.
pub fn holdout_to_proto(h: &HeldOutLog) -> v1::HoldoutResult {
    v1::HoldoutResult {
        flight: h.flight.clone(),
        drone: h.drone.clone(),
        rms_error_m: h.rms_m,
        naive_rms_error_m: h.naive.rms_m,
        naive_best_offset_rms_error_m: h.naive.best_delay_rms_m,
        samples: h.samples as u64,
    }
}

/// The response for a held-out calibration, with the run bookkeeping `run`.
pub fn calibration_response(c: &HoldoutCalibration, run: v1::RunInfo) -> v1::CalibrateDronesResponse {
    v1::CalibrateDronesResponse {
        per_drone: c.per_drone.iter().map(|d| drone_fit_to_proto(&d.drone, &d.fit)).collect(),
        pooled: Some(drone_fit_to_proto("pooled", &c.pooled)),
        holdout: c.held_out.iter().map(holdout_to_proto).collect(),
        run: Some(run),
        cascade: None,
        evaluation: None,
    }
}

fn track(field: &str, t: Option<&v1::TimedPoints>) -> Result<Track, ConvertError> {
    let t = t.ok_or_else(|| ConvertError::missing(field))?;
    if t.points.len() != t.times_s.len() {
        return Err(ConvertError::invalid(
            path(field, "points"),
            format!("needs one point per time: {}, got {}", t.times_s.len(), t.points.len()),
        ));
    }
    if t.times_s.len() < 2 {
        return Err(ConvertError::invalid(
            path(field, "times_s"),
            format!("needs at least 2 samples, got {}", t.times_s.len()),
        ));
    }
    for (i, &v) in t.times_s.iter().enumerate() {
        let f = format!("{field}.times_s[{i}]");
        finite(&f, v)?;
        if i > 0 && v <= t.times_s[i - 1] {
            return Err(ConvertError::invalid(
                f,
                format!("{v} s does not increase (previous {} s)", t.times_s[i - 1]),
            ));
        }
    }
    let p = t
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| vec3(&format!("{field}.points[{i}]"), Some(p)).map(|v| [v.x, v.y, v.z]))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Track { t: t.times_s.clone(), p })
}

fn window(t: &Track, keep: impl Fn(usize, f64) -> bool) -> Track {
    let idx: Vec<usize> = (0..t.t.len()).filter(|&i| keep(i, t.t[i])).collect();
    Track { t: idx.iter().map(|&i| t.t[i]).collect(), p: idx.iter().map(|&i| t.p[i]).collect() }
}

fn track_to_proto(t: &Track) -> v1::TimedPoints {
    v1::TimedPoints {
        times_s: t.t.clone(),
        points: t.p.iter().map(|p| v1::Vec3 { x: p[0], y: p[1], z: p[2] }).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(flight: &str, n: usize) -> v1::FlightLog {
        let times: Vec<f64> = (0..n).map(|i| i as f64 * 0.1).collect();
        let series = |times: &[f64]| v1::TimedPoints {
            points: times.iter().map(|&t| v1::Vec3 { x: t, y: 0.0, z: 1.0 }).collect(),
            times_s: times.to_vec(),
        };
        v1::FlightLog {
            flight: flight.into(),
            drone: "cf1".into(),
            setpoints: Some(series(&times)),
            positions: Some(series(&times)),
            start_s: None,
            end_s: None,
        }
    }

    fn field(r: Result<CalibrationCall, ConvertError>) -> String {
        r.expect_err("rejected").field().to_owned()
    }

    #[test]
    fn logs_round_trip_and_windows_keep_the_held_setpoint() {
        let req = v1::CalibrateDronesRequest { logs: vec![log("a", 10), log("b", 10)], ..Default::default() };
        let call = calibration_request(&req).unwrap();
        assert_eq!(flight_log_to_proto(&call.logs[0]), req.logs[0]);
        assert!(!call.settings.fit_limits && !call.settings.fit_velocity_feedforward);
        let ff = v1::CalibrateDronesRequest { fit_velocity_feedforward: true, ..req.clone() };
        assert!(calibration_request(&ff).unwrap().settings.fit_velocity_feedforward);
        assert_eq!(call.settings.max_iters, DroneFitSettings::default().max_iters);
        let mut w = log("a", 10);
        w.start_s = Some(0.25);
        w.end_s = Some(0.65);
        let d = flight_log("logs[0]", &w).unwrap();
        assert_eq!(d.positions.t.len(), 4);
        assert!((d.setpoints.t[0] - 0.2).abs() < 1e-12 && d.setpoints.t.len() == 5, "{:?}", d.setpoints.t);
    }

    #[test]
    fn bad_fields_are_named() {
        let mut req = v1::CalibrateDronesRequest { logs: vec![log("a", 10)], ..Default::default() };
        if let Some(s) = req.logs[0].setpoints.as_mut() {
            s.times_s[3] = s.times_s[2];
        }
        assert_eq!(field(calibration_request(&req)), "logs[0].setpoints.times_s[3]");
        let mut req = v1::CalibrateDronesRequest { logs: vec![log("a", 10)], ..Default::default() };
        if let Some(p) = req.logs[0].positions.as_mut() {
            p.points[4].y = f64::NAN;
        }
        assert_eq!(field(calibration_request(&req)), "logs[0].positions.points[4]");
        assert_eq!(field(calibration_request(&v1::CalibrateDronesRequest::default())), "logs");
        let req = v1::CalibrateDronesRequest {
            logs: vec![log("a", 10)],
            holdout_flights: vec!["a".into()],
            ..Default::default()
        };
        assert_eq!(field(calibration_request(&req)), "holdout_flights");
        let req = v1::CalibrateDronesRequest {
            logs: vec![log("a", 10)],
            max_clock_offset_s: Some(-1.0),
            ..Default::default()
        };
        assert_eq!(field(calibration_request(&req)), "max_clock_offset_s");
        let req = v1::CalibrateDronesRequest {
            logs: vec![log("a", 10)],
            budget: Some(v1::Budget { evaluations: Some(3), ..Default::default() }),
            ..Default::default()
        };
        assert_eq!(field(calibration_request(&req)), "budget.evaluations");
    }
}
