//! `CalibrateDrones` on the wire: flight logs and the request become the optimizer's calibration
//! inputs (`swarmgear_optimizer::calibration`), the held-out calibration becomes the response, and
//! back again for clients that compare a server's answer with an in-process fit.
//!
//! Field paths in errors follow the request, e.g. `logs[0].setpoints.times_s[3]`. A log's
//! `start_s`/`end_s` window keeps the position samples inside it and the setpoints in force inside
//! it (the last one before `start_s` included, since it is held).

use swarmgear_optimizer::calibration::{
    DroneFit, DroneFitSettings, DroneLog, HeldOutLog, HoldoutCalibration, Track, ramp_lag_s,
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
    Ok(CalibrationCall { logs, holdout_flights: req.holdout_flights.clone(), settings, seed: req.seed })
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
