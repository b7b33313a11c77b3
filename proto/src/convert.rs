//! Conversion between the `swarmgear.v1` wire messages and the domain types of `swarmgear-model`
//! and `swarmgear-optimizer`, shared by the server and the CLI's remote mode.
//!
//! Requests become domain requests through the domain's validating constructors
//! (`Trajectory::new`, `Topology::custom`, …), so a value the wire lets through but the domain
//! refuses is reported as a [`ConvertError`] naming the field by its path in the request (e.g.
//! `swarm.leader.samples.samples[3].t`), the same paths the server's wire validation uses.
//! Domain results become response messages, and responses become domain-shaped reports again for
//! clients that print and compare them. Absent optional fields take the defaults documented in the
//! proto file; protobuf types never leave this layer.

mod calibration;
mod fidelity;
mod formation;
mod gait;
mod metrics;
mod mission;
mod placement;
mod robot;
mod swarm;
mod trajectory;

pub use calibration::{
    CalibrationCall, CalibrationMode, calibration_request, calibration_response,
    cascade_calibration_response, drone_fit_to_proto, evaluation_response, flight_log, flight_log_to_proto,
    held_out_score_to_proto, holdout_to_proto,
};
pub use fidelity::{
    cascade_from_proto, cascade_to_proto, ensemble_from_proto, ensemble_to_proto, fidelity_from_proto,
    fidelity_to_proto, fleet_score_from_proto, fleet_score_to_proto,
};
pub use formation::{
    BaselineReport, CandidateReport, FormationCall, FormationReply, WIRE_PARTICLES, candidate_name,
    drone_limits, drone_model_to_proto, drone_schedule_from_proto, drone_schedule_to_proto,
    formation_call_to_proto, formation_progress, formation_reply_from_proto, formation_request,
    formation_request_to_proto, formation_response, impedance_report_from_proto, safety_filter_to_proto,
    swarm_setup_to_proto, sweep_response, topology_to_proto, trajectory_to_proto,
};
pub use gait::{
    GaitCall, gait_objective, gait_progress, gait_request, gait_request_to_proto, gait_response,
    gait_result_from_proto, gait_tuning, gait_tuning_to_proto, servo_limits, servo_limits_to_proto,
    servo_schedule_from_proto, servo_schedule_to_proto,
};
pub use metrics::{
    formation_metrics, objective_from_terms, run_info, run_status_from_proto, swarm_metrics_from_proto,
    swarm_run_from_proto, swarm_trace, termination, terms_from_objective,
};
pub use mission::{
    MissionCall, mission_figures_from_proto, mission_metrics, mission_request, mission_request_to_proto,
};
pub use placement::{
    FootholdRequest, PlacementProblem, PlacementRequest, PlacementSolution, SafetyStep, SlotProblem,
    constraint_set_from_name, constraint_set_name, constraint_sets_label, infeasible_detail,
    placement_request, placement_request_to_proto, placement_response, placement_response_from_proto,
};
pub use robot::{
    WalkSetting, gait_params, gait_params_to_proto, physics_walk_simulation_to_proto, robot_to_proto,
    servo_to_proto, trial_metrics_from_proto, trial_metrics_to_proto, walk_metrics_to_proto, walk_scenario,
    walk_scenario_to_proto, walk_simulation, walk_simulation_to_proto, walk_trace,
};
pub use swarm::{
    SwarmScenario, apf_from_proto, apf_to_proto, drone_params, impedance_from_proto, impedance_to_proto,
    offsets, safety_filter_settings, swarm_simulation, topology,
};
pub use trajectory::trajectory;

use crate::v1;

/// Why a wire message does not convert into a domain value. Every variant names the field by
/// its path in the request.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConvertError {
    /// A required field is absent.
    #[error("{field}: is required")]
    Missing {
        /// Path of the field.
        field: String,
    },
    /// The field's value is refused (by the wire rules or the domain's constructor).
    #[error("{field}: {reason}")]
    Invalid {
        /// Path of the field.
        field: String,
        /// What is wrong, with the offending value.
        reason: String,
    },
    /// The field is well-formed but this server does not support it (yet).
    #[error("{field}: not supported by this server: {reason}")]
    Unsupported {
        /// Path of the field.
        field: String,
        /// What is not supported.
        reason: String,
    },
}

impl ConvertError {
    /// The path of the offending field.
    pub fn field(&self) -> &str {
        match self {
            Self::Missing { field } | Self::Invalid { field, .. } | Self::Unsupported { field, .. } => field,
        }
    }

    /// What is wrong with the field, without its path.
    pub fn description(&self) -> String {
        match self {
            Self::Missing { .. } => "is required".to_owned(),
            Self::Invalid { reason, .. } => reason.clone(),
            Self::Unsupported { reason, .. } => format!("not supported by this server: {reason}"),
        }
    }

    pub(crate) fn invalid(field: impl Into<String>, reason: impl std::fmt::Display) -> Self {
        Self::Invalid { field: field.into(), reason: reason.to_string() }
    }

    pub(crate) fn missing(field: impl Into<String>) -> Self {
        Self::Missing { field: field.into() }
    }

    pub(crate) fn unsupported(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Unsupported { field: field.into(), reason: reason.into() }
    }
}

/// `prefix.name`, or `name` when the prefix is empty.
pub(crate) fn path(prefix: &str, name: &str) -> String {
    if prefix.is_empty() { name.to_owned() } else { format!("{prefix}.{name}") }
}

/// A finite value, else an error naming the field.
pub(crate) fn finite(field: &str, v: f64) -> Result<f64, ConvertError> {
    if v.is_finite() { Ok(v) } else { Err(ConvertError::invalid(field, format!("must be finite, got {v}"))) }
}

/// Largest coordinate of a point on the wire, m: every position, offset and velocity this
/// service plans lies within 1000 km of its origin, and the solvers lose all precision on
/// differences of numbers much larger than that.
pub const MAX_COORDINATE: f64 = 1e6;

/// A wire point as a domain vector (finite components within ±[`MAX_COORDINATE`]).
pub(crate) fn vec3(field: &str, v: Option<&v1::Vec3>) -> Result<swarmgear_model::Vec3, ConvertError> {
    let v = v.ok_or_else(|| ConvertError::missing(field))?;
    if ![v.x, v.y, v.z].iter().all(|c| c.is_finite()) {
        return Err(ConvertError::invalid(field, format!("must be finite, got ({}, {}, {})", v.x, v.y, v.z)));
    }
    if ![v.x, v.y, v.z].iter().all(|c| c.abs() <= MAX_COORDINATE) {
        return Err(ConvertError::invalid(
            field,
            format!("must lie within ±{MAX_COORDINATE} m, got ({}, {}, {})", v.x, v.y, v.z),
        ));
    }
    Ok(swarmgear_model::Vec3::new(v.x, v.y, v.z))
}

/// A domain vector on the wire.
pub fn vec3_to_proto(v: &swarmgear_model::Vec3) -> v1::Vec3 {
    v1::Vec3 { x: v.x, y: v.y, z: v.z }
}
