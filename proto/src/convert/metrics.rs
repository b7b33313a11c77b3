//! Results on the wire: swarm metrics, term-by-term objectives and run bookkeeping.

use std::time::Duration;

use swarmgear_model::swarm::{ErrorStats, SwarmMetrics};
use swarmgear_optimizer::formation::{ObjectiveTerms, Weights};
use swarmgear_optimizer::run_control::RunStatus;

use crate::v1;

/// Per-axis statistics of one [`ErrorStats`].
fn axes(e: &ErrorStats) -> [v1::AxisStats; 3] {
    [0, 1, 2].map(|i| v1::AxisStats { mean_m: e.mean_abs[i], max_m: e.max_abs[i], rms_m: e.rms[i] })
}

/// A swarm run's metrics on the wire (errors against the anchors). A delay the run could not
/// measure (the leader never moved) is NaN.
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
                delay_s: d.response_delay.unwrap_or(f64::NAN),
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
        delay_s: m.response_delay.unwrap_or(f64::NAN),
        min_separation_m: m.min_separation,
        overshoot_m: m.overshoot,
        // The model's safety filter fails the run at an infeasible step instead of keeping the
        // nominal command, so a returned run never has one.
        safety_filter_infeasible_steps: 0,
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
