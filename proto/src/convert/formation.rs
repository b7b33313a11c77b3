//! Formation tuning: a `TuneFormationRequest` as the optimizer's `FormationRequest` (with the
//! safety filter and drone-schedule options beside it), and a `FormationResult` with its verified
//! drone schedule as a `TuneFormationResponse`.

use std::time::Duration;

use swarmgear_optimizer::formation::{
    ActiveBound, Bounds, Budget, ControllerFamily, FormationRequest, FormationResult, ImpedanceReport,
    Interval, Limits, Side, SolverChoice, TunedParams, Variable, Weights,
};
use swarmgear_optimizer::placement::SafetyFilterSettings;
use swarmgear_optimizer::run_control::Progress;
use swarmgear_optimizer::schedule::{DroneLimits, DroneSchedule, Geofence};

use super::metrics::{formation_metrics, objective_from_terms, run_info};
use super::swarm::setup;
use super::trajectory::{positive, positive_or, trajectory};
use super::{ConvertError, finite, path, vec3};
use crate::v1;

/// Everything a formation-tuning call needs beyond the optimizer's request.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationCall {
    /// The optimizer's request.
    pub request: FormationRequest,
    /// The QP safety filter in the loop of every evaluation; `None` = none.
    pub safety_filter: Option<SafetyFilterSettings>,
    /// MAVLink system id per follower of the returned schedule.
    pub system_ids: Vec<u8>,
    /// Limits the returned schedule is verified against.
    pub schedule_limits: DroneLimits,
}

/// A `TuneFormationRequest` as a formation-tuning call. The defaults of absent fields are the
/// optimizer's (`Bounds`, `Weights`, `Limits`, `Budget` defaults), as the proto comments state.
pub fn formation_request(r: &v1::TuneFormationRequest) -> Result<FormationCall, ConvertError> {
    let leader = trajectory("leader", r.leader.as_ref())?;
    let s = setup("swarm", r.swarm.as_ref())?;
    let followers = s.topology.followers();
    let default_tuning = v1::FormationTuning::default();
    let t = r.tuning.as_ref().unwrap_or(&default_tuning);
    if t.initial.is_some() {
        return Err(ConvertError::unsupported("tuning.initial", "the optimizer draws its own start points"));
    }
    if t.baseline.is_some() {
        return Err(ConvertError::unsupported("tuning.baseline", "baseline comparison is not wired yet"));
    }
    if t.sweep.is_some() {
        return Err(ConvertError::unsupported("tuning.sweep", "sweeps are not wired yet"));
    }
    let mass = positive_or("tuning.mass_kg", t.mass_kg, 1.9)?;
    let request = FormationRequest {
        leader,
        offsets: s.offsets,
        frame: s.frame,
        controller: ControllerFamily::Impedance { topology: s.topology, mass },
        drone: s.drone,
        dt: s.dt,
        bounds: bounds("tuning.bounds", t.bounds.as_ref())?,
        weights: weights("tuning.weights", t.weights.as_ref())?,
        limits: Limits {
            d_min: positive_or("tuning.min_separation_m", t.min_separation_m, Limits::default().d_min)?,
            ..Limits::default()
        },
        budget: budget("tuning.budget", t.budget.as_ref())?,
        solver: solver("tuning.budget.solver", t.budget.as_ref())?,
        seed: r.seed,
    };
    request.validate().map_err(|e| ConvertError::invalid("tuning", e))?;
    let (system_ids, schedule_limits) = drone_limits("schedule", r.schedule.as_ref(), followers, s.dt)?;
    Ok(FormationCall { request, safety_filter: s.safety_filter, system_ids, schedule_limits })
}

/// The schedule options: system ids (default 1..=n) and the limits the schedule must keep.
/// The setpoint period must be the control period (resampling is not supported).
pub fn drone_limits(
    field: &str,
    o: Option<&v1::DroneScheduleOptions>,
    followers: usize,
    control_period_s: f64,
) -> Result<(Vec<u8>, DroneLimits), ConvertError> {
    let default = v1::DroneScheduleOptions::default();
    let o = o.unwrap_or(&default);
    let ids: Vec<u8> = if o.system_ids.is_empty() {
        (1..=followers)
            .map(|i| {
                u8::try_from(i)
                    .map_err(|_| ConvertError::invalid(path(field, "system_ids"), "more than 255 followers"))
            })
            .collect::<Result<_, _>>()?
    } else {
        if o.system_ids.len() != followers {
            return Err(ConvertError::invalid(
                path(field, "system_ids"),
                format!("needs one id per follower ({followers}), got {}", o.system_ids.len()),
            ));
        }
        o.system_ids
            .iter()
            .enumerate()
            .map(|(i, &id)| match u8::try_from(id) {
                Ok(v) if v >= 1 => Ok(v),
                _ => Err(ConvertError::invalid(
                    format!("{field}.system_ids[{i}]"),
                    format!("must be in 1..=255, got {id}"),
                )),
            })
            .collect::<Result<_, _>>()?
    };
    if let Some(p) = o.period_s {
        let p = positive(&path(field, "period_s"), p)?;
        if (p - control_period_s).abs() > 1e-9 * control_period_s {
            return Err(ConvertError::unsupported(
                path(field, "period_s"),
                format!("the setpoint period must equal the control period {control_period_s} s, got {p}"),
            ));
        }
    }
    let d = DroneLimits::default();
    let geofence = match &o.geofence {
        Some(b) => {
            let f = path(field, "geofence");
            let lo = vec3(&path(&f, "min"), b.min.as_ref())?;
            let hi = vec3(&path(&f, "max"), b.max.as_ref())?;
            if (0..3).any(|i| lo[i] > hi[i]) {
                return Err(ConvertError::invalid(path(&f, "max"), "every component must be >= min's"));
            }
            Some(Geofence { min: [lo.x, lo.y, lo.z], max: [hi.x, hi.y, hi.z] })
        }
        None => None,
    };
    let limits = DroneLimits {
        min_separation_m: positive_or(
            &path(field, "min_separation_m"),
            o.min_separation_m,
            d.min_separation_m,
        )?,
        max_speed_m_s: positive_or(&path(field, "max_speed_m_s"), o.max_speed_m_s, d.max_speed_m_s)?,
        geofence,
    };
    Ok((ids, limits))
}

fn interval(field: &str, r: Option<&v1::Range>, default: Interval) -> Result<Interval, ConvertError> {
    let Some(r) = r else { return Ok(default) };
    let lo = finite(&path(field, "min"), r.min)?;
    let hi = finite(&path(field, "max"), r.max)?;
    if lo >= hi {
        return Err(ConvertError::invalid(field, format!("min {lo} must be < max {hi}")));
    }
    Ok(Interval::new(lo, hi))
}

fn bounds(field: &str, b: Option<&v1::FormationBounds>) -> Result<Bounds, ConvertError> {
    let d = Bounds::default();
    let Some(b) = b else { return Ok(d) };
    let omega_n = interval(&path(field, "omega_n_rad_s"), b.omega_n_rad_s.as_ref(), d.omega_n)?;
    if omega_n.lo <= 0.0 {
        return Err(ConvertError::invalid(
            path(field, "omega_n_rad_s.min"),
            format!("must be > 0, got {}", omega_n.lo),
        ));
    }
    Ok(Bounds {
        omega_n,
        kv: interval(&path(field, "velocity_gain_n_s_m"), b.velocity_gain_n_s_m.as_ref(), d.kv)?,
        ..d
    })
}

fn weights(field: &str, w: Option<&v1::FormationWeights>) -> Result<Weights, ConvertError> {
    let d = Weights::default();
    let Some(w) = w else { return Ok(d) };
    let get = |name: &str, v: Option<f64>, default: f64| {
        let v = v.unwrap_or(default);
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(ConvertError::invalid(path(field, name), format!("must be >= 0, got {v}")))
        }
    };
    let weights = Weights {
        rms: get("rms_error", w.rms_error, d.rms)?,
        max: get("max_error", w.max_error, d.max)?,
        speed: get("speed_excess", w.speed_excess, d.speed)?,
        accel: get("accel_excess", w.accel_excess, d.accel)?,
        separation: get("separation", w.separation, d.separation)?,
        overshoot: get("overshoot", w.overshoot, d.overshoot)?,
    };
    let all = [weights.rms, weights.max, weights.speed, weights.accel, weights.separation, weights.overshoot];
    if all.iter().all(|&v| v == 0.0) {
        return Err(ConvertError::invalid(field, "at least one weight must be > 0"));
    }
    Ok(weights)
}

fn budget(field: &str, b: Option<&v1::Budget>) -> Result<Budget, ConvertError> {
    let d = Budget::default();
    let Some(b) = b else { return Ok(Budget { reference_evaluations: 0, ..d }) };
    let evaluations = b.evaluations.map_or(d.max_evaluations, |v| v as usize);
    let starts = b.starts.map_or(d.starts, |v| v as usize);
    if starts == 0 {
        return Err(ConvertError::invalid(path(field, "starts"), "must be >= 1"));
    }
    if evaluations < 4 * starts {
        return Err(ConvertError::invalid(
            path(field, "evaluations"),
            format!("needs at least 4 per start ({} for {starts} starts), got {evaluations}", 4 * starts),
        ));
    }
    // The paper-set reference search answers a different question than the request's
    // `baseline`; the server does not run it.
    Ok(Budget { max_evaluations: evaluations, starts, reference_evaluations: 0 })
}

fn solver(field: &str, b: Option<&v1::Budget>) -> Result<SolverChoice, ConvertError> {
    match b.map(|b| v1::Solver::try_from(b.solver)) {
        None | Some(Ok(v1::Solver::Unspecified | v1::Solver::NelderMead)) => Ok(SolverChoice::default()),
        Some(Ok(v1::Solver::ParticleSwarm)) => Ok(SolverChoice::ParticleSwarm { particles: 10 }),
        Some(Err(_)) => Err(ConvertError::invalid(field, "unknown solver")),
    }
}

/// A tuned link's report from the wire (for clients comparing results).
pub fn impedance_report_from_proto(p: &v1::ImpedanceParams) -> ImpedanceReport {
    ImpedanceReport {
        m: p.mass_kg,
        d: p.damping_n_s_m,
        k: p.stiffness_n_m,
        kv: p.velocity_gain_n_s_m,
        omega_n: p.omega_n_rad_s,
        zeta: p.zeta,
    }
}

/// A verified drone schedule on the wire.
pub fn drone_schedule_to_proto(s: &DroneSchedule) -> v1::DroneSchedule {
    let v = |p: &[f64; 3]| v1::Vec3 { x: p[0], y: p[1], z: p[2] };
    v1::DroneSchedule {
        period_s: s.period_s,
        tracks: s
            .tracks
            .iter()
            .map(|t| v1::DroneTrack {
                follower: t.follower as u32,
                system_id: u32::from(t.system_id),
                times_s: t.times.clone(),
                position: t.position.iter().map(v).collect(),
                velocity: t.velocity.iter().map(v).collect(),
            })
            .collect(),
        meta: Some(v1::ScheduleMeta {
            parameters: s.meta.parameters.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            predicted_metrics: s.meta.predicted_metrics.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            seed: s.meta.seed,
            software_version: s.meta.software_version.clone(),
        }),
    }
}

fn active_bound(a: &ActiveBound) -> v1::ActiveBound {
    let variable = match a.variable {
        Variable::OmegaN => "omega_n_rad_s",
        Variable::Kv => "velocity_gain_n_s_m",
        Variable::KAtt => "attraction_gain_1_s",
        Variable::ApfVMax => "v_max_m_s",
    };
    let side = match a.side {
        Side::Lower => v1::BoundSide::Lower,
        Side::Upper => v1::BoundSide::Upper,
    };
    v1::ActiveBound { variable: variable.to_owned(), side: side as i32, value: a.bound }
}

/// A finished (not cancelled) formation tuning as a response, with its verified schedule.
pub fn formation_response(
    request: &FormationRequest,
    result: &FormationResult,
    schedule: &DroneSchedule,
    elapsed: Duration,
) -> v1::TuneFormationResponse {
    let params = match &result.best.params {
        TunedParams::Impedance(r) => Some(v1::ImpedanceParams {
            mass_kg: r.m,
            damping_n_s_m: r.d,
            stiffness_n_m: r.k,
            velocity_gain_n_s_m: r.kv,
            omega_n_rad_s: r.omega_n,
            zeta: r.zeta,
        }),
        // `params` holds impedance links only; tuned APF gains are reported as sweep candidates.
        TunedParams::Apf(_) => None,
    };
    v1::TuneFormationResponse {
        params,
        metrics: Some(formation_metrics(&result.best.metrics)),
        objective: Some(objective_from_terms(&result.best.terms, &request.weights)),
        active_bounds: result.active_bounds.iter().map(active_bound).collect(),
        candidates: Vec::new(),
        schedule: Some(drone_schedule_to_proto(schedule)),
        baseline_metrics: None,
        baseline_objective: None,
        run: Some(run_info(result.evaluations as u64, result.status, request.seed, elapsed)),
    }
}

/// A progress report of a formation stage on the wire.
pub fn formation_progress(p: &Progress, budget: usize, stage: &str, elapsed: Duration) -> v1::Progress {
    v1::Progress {
        evaluations_done: p.evaluations as u64,
        evaluations_budget: budget as u64,
        best_objective: p.best_objective,
        stage: stage.to_owned(),
        elapsed_s: elapsed.as_secs_f64(),
    }
}
