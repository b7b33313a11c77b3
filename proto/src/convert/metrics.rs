//! Results on the wire and back: swarm metrics, term-by-term objectives and run bookkeeping.
//! Every domain metric has its wire field, so a client rebuilds exactly the `SwarmMetrics` and
//! `ObjectiveTerms` the server computed; a value the run did not measure (a delay) is absent on
//! the wire, never NaN.

use std::time::Duration;

use swarmgear_model::Vec3;
use swarmgear_model::swarm::{DroneMetrics, ErrorStats, SwarmMetrics};
use swarmgear_optimizer::formation::{ObjectiveTerms, Term, Weights};
use swarmgear_optimizer::run_control::RunStatus;

use super::{ConvertError, path};
use crate::v1;

/// Per-axis statistics of one [`ErrorStats`].
fn axes(e: &ErrorStats) -> [v1::AxisStats; 3] {
    [0, 1, 2].map(|i| v1::AxisStats { mean_m: e.mean_abs[i], max_m: e.max_abs[i], rms_m: e.rms[i] })
}

/// An [`ErrorStats`] on the wire.
fn error_stats(e: &ErrorStats) -> v1::ErrorStats {
    let [x, y, z] = axes(e);
    v1::ErrorStats { x: Some(x), y: Some(y), z: Some(z), rms_norm_m: e.rms_norm, max_norm_m: e.max_norm }
}

/// Per-axis wire statistics (with the norm's RMS and max) as an [`ErrorStats`].
fn error_stats_from(
    field: &str,
    [x, y, z]: [Option<&v1::AxisStats>; 3],
    rms_norm: f64,
    max_norm: f64,
) -> Result<ErrorStats, ConvertError> {
    let get = |name: &str, a: Option<&v1::AxisStats>| {
        a.cloned().ok_or_else(|| ConvertError::missing(path(field, name)))
    };
    let (x, y, z) = (get("x", x)?, get("y", y)?, get("z", z)?);
    Ok(ErrorStats {
        mean_abs: Vec3::new(x.mean_m, y.mean_m, z.mean_m),
        max_abs: Vec3::new(x.max_m, y.max_m, z.max_m),
        rms: Vec3::new(x.rms_m, y.rms_m, z.rms_m),
        rms_norm,
        max_norm,
    })
}

fn error_stats_from_proto(field: &str, e: Option<&v1::ErrorStats>) -> Result<ErrorStats, ConvertError> {
    let e = e.ok_or_else(|| ConvertError::missing(field))?;
    error_stats_from(field, [e.x.as_ref(), e.y.as_ref(), e.z.as_ref()], e.rms_norm_m, e.max_norm_m)
}

/// A swarm run's metrics on the wire (errors against the anchors, and against the planned paths
/// in `path`). A delay the run did not measure is absent.
pub fn formation_metrics(m: &SwarmMetrics) -> v1::FormationMetrics {
    let [x, y, z] = axes(&m.anchor);
    let drones = m
        .per_drone
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let [x, y, z] = axes(&d.anchor);
            v1::DroneMetrics {
                follower: i as u32 + 1,
                x: Some(x),
                y: Some(y),
                z: Some(z),
                rms_error_m: d.anchor.rms_norm,
                max_error_m: d.anchor.max_norm,
                mean_speed_m_s: d.mean_speed,
                max_speed_m_s: d.max_speed,
                delay_s: d.response_delay,
                path: Some(error_stats(&d.path)),
                overshoot_m: d.overshoot,
                max_setpoint_speed_m_s: d.max_setpoint_speed,
                max_setpoint_accel_m_s2: d.max_setpoint_accel,
            }
        })
        .collect();
    v1::FormationMetrics {
        drones,
        x: Some(x),
        y: Some(y),
        z: Some(z),
        rms_error_m: m.anchor.rms_norm,
        max_error_m: m.anchor.max_norm,
        mean_speed_m_s: m.mean_speed,
        max_speed_m_s: m.max_speed,
        leader_mean_speed_m_s: m.leader_mean_speed,
        leader_max_speed_m_s: m.leader_max_speed,
        delay_s: m.response_delay,
        min_separation_m: m.min_separation,
        overshoot_m: m.overshoot,
        // The model's safety filter fails the run at an infeasible step instead of keeping the
        // nominal command, so a returned run never has one.
        safety_filter_infeasible_steps: 0,
        path: Some(error_stats(&m.path)),
        max_setpoint_speed_m_s: m.max_setpoint_speed,
        max_setpoint_accel_m_s2: m.max_setpoint_accel,
        steps: u32::try_from(m.steps).unwrap_or(u32::MAX),
    }
}

/// The wire metrics at `field` as the model's [`SwarmMetrics`] (the inverse of
/// [`formation_metrics`]; the pooled `overall_rms` is the anchor error's RMS norm, as in the model).
pub fn swarm_metrics_from_proto(field: &str, m: &v1::FormationMetrics) -> Result<SwarmMetrics, ConvertError> {
    let per_drone = m
        .drones
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let f = format!("{field}.drones[{i}]");
            Ok(DroneMetrics {
                anchor: error_stats_from(
                    &f,
                    [d.x.as_ref(), d.y.as_ref(), d.z.as_ref()],
                    d.rms_error_m,
                    d.max_error_m,
                )?,
                path: error_stats_from_proto(&path(&f, "path"), d.path.as_ref())?,
                max_speed: d.max_speed_m_s,
                mean_speed: d.mean_speed_m_s,
                response_delay: d.delay_s,
                overshoot: d.overshoot_m,
                max_setpoint_speed: d.max_setpoint_speed_m_s,
                max_setpoint_accel: d.max_setpoint_accel_m_s2,
            })
        })
        .collect::<Result<_, ConvertError>>()?;
    Ok(SwarmMetrics {
        per_drone,
        anchor: error_stats_from(
            field,
            [m.x.as_ref(), m.y.as_ref(), m.z.as_ref()],
            m.rms_error_m,
            m.max_error_m,
        )?,
        path: error_stats_from_proto(&path(field, "path"), m.path.as_ref())?,
        overall_rms: m.rms_error_m,
        max_speed: m.max_speed_m_s,
        mean_speed: m.mean_speed_m_s,
        leader_max_speed: m.leader_max_speed_m_s,
        leader_mean_speed: m.leader_mean_speed_m_s,
        response_delay: m.delay_s,
        min_separation: m.min_separation_m,
        overshoot: m.overshoot_m,
        max_setpoint_speed: m.max_setpoint_speed_m_s,
        max_setpoint_accel: m.max_setpoint_accel_m_s2,
        steps: m.steps as usize,
    })
}

/// The wire objective at `field` as the optimizer's [`ObjectiveTerms`] (every term by its name).
pub fn terms_from_objective(field: &str, o: &v1::Objective) -> Result<ObjectiveTerms, ConvertError> {
    let term = |name: &str| {
        o.terms
            .iter()
            .find(|t| t.name == name)
            .map(|t| Term { raw: t.value, weighted: t.weighted })
            .ok_or_else(|| ConvertError::invalid(path(field, "terms"), format!("has no term {name:?}")))
    };
    Ok(ObjectiveTerms {
        rms: term("rms_error")?,
        max: term("max_error")?,
        accel_excess: term("accel_excess")?,
        speed_excess: term("speed_excess")?,
        separation_deficit: term("separation")?,
        overshoot: term("overshoot")?,
        total: o.total,
    })
}

/// The run status of a wire termination (the inverse of [`termination`]: a cancelled run is the
/// only one reported as UNSPECIFIED).
pub fn run_status_from_proto(termination: i32) -> RunStatus {
    match v1::Termination::try_from(termination) {
        Ok(v1::Termination::Converged) => RunStatus::Converged,
        Ok(v1::Termination::BudgetExhausted) => RunStatus::BudgetExhausted,
        _ => RunStatus::Cancelled,
    }
}

/// The formation objective term by term, with the weights that produced it.
pub fn objective_from_terms(t: &ObjectiveTerms, w: &Weights) -> v1::Objective {
    let term = |name: &str, raw: f64, weight: f64, weighted: f64| v1::ObjectiveTerm {
        name: name.to_owned(),
        value: raw,
        weight,
        weighted,
    };
    v1::Objective {
        total: t.total,
        terms: vec![
            term("rms_error", t.rms.raw, w.rms, t.rms.weighted),
            term("max_error", t.max.raw, w.max, t.max.weighted),
            term("speed_excess", t.speed_excess.raw, w.speed, t.speed_excess.weighted),
            term("accel_excess", t.accel_excess.raw, w.accel, t.accel_excess.weighted),
            term("separation", t.separation_deficit.raw, w.separation, t.separation_deficit.weighted),
            term("overshoot", t.overshoot.raw, w.overshoot, t.overshoot.weighted),
        ],
    }
}

/// The wire termination of a finished run (a cancelled run has no response: the server answers
/// CANCELLED or DEADLINE_EXCEEDED instead).
pub fn termination(status: RunStatus) -> v1::Termination {
    match status {
        RunStatus::Converged => v1::Termination::Converged,
        RunStatus::BudgetExhausted => v1::Termination::BudgetExhausted,
        RunStatus::Cancelled => v1::Termination::Unspecified,
    }
}

/// The `RunInfo` of a finished computation.
pub fn run_info(evaluations: u64, status: RunStatus, seed: u64, elapsed: Duration) -> v1::RunInfo {
    v1::RunInfo {
        evaluations,
        termination: termination(status) as i32,
        seed,
        software_version: env!("CARGO_PKG_VERSION").to_owned(),
        elapsed_s: elapsed.as_secs_f64(),
    }
}

/// A swarm run's time series on the wire.
pub fn swarm_trace(run: &swarmgear_model::swarm::SwarmRun) -> v1::SwarmTrace {
    let points = |ps: &[swarmgear_model::Vec3]| ps.iter().map(super::vec3_to_proto).collect::<Vec<_>>();
    v1::SwarmTrace {
        times_s: run.times.clone(),
        leader: points(&run.leader),
        followers: (0..run.positions.len())
            .map(|i| v1::FollowerTrace {
                follower: i as u32 + 1,
                anchor: points(&run.anchors[i]),
                setpoint: points(&run.setpoints[i]),
                position: points(&run.positions[i]),
                velocity: points(&run.velocities[i]),
            })
            .collect(),
    }
}

/// A wire trace with its run's metrics as the model's [`SwarmRun`](swarmgear_model::swarm::SwarmRun)
/// (the inverse of [`swarm_trace`]); a follower series of another length than the times names
/// its field.
pub fn swarm_run_from_proto(
    field: &str,
    t: &v1::SwarmTrace,
    metrics: SwarmMetrics,
) -> Result<swarmgear_model::swarm::SwarmRun, ConvertError> {
    let n = t.times_s.len();
    let points = |f: String, ps: &[v1::Vec3]| {
        if ps.len() != n {
            return Err(ConvertError::invalid(f, format!("has {} points for {n} times", ps.len())));
        }
        Ok(ps.iter().map(|p| Vec3::new(p.x, p.y, p.z)).collect::<Vec<_>>())
    };
    let mut run = swarmgear_model::swarm::SwarmRun {
        times: t.times_s.clone(),
        leader: points(path(field, "leader"), &t.leader)?,
        anchors: Vec::with_capacity(t.followers.len()),
        setpoints: Vec::with_capacity(t.followers.len()),
        positions: Vec::with_capacity(t.followers.len()),
        velocities: Vec::with_capacity(t.followers.len()),
        metrics,
    };
    for (i, f) in t.followers.iter().enumerate() {
        let at = |name: &str| format!("{field}.followers[{i}].{name}");
        run.anchors.push(points(at("anchor"), &f.anchor)?);
        run.setpoints.push(points(at("setpoint"), &f.setpoint)?);
        run.positions.push(points(at("position"), &f.position)?);
        run.velocities.push(points(at("velocity"), &f.velocity)?);
    }
    Ok(run)
}
