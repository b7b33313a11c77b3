//! `PlanPlacement` on the wire and in the domain: the request's three problem kinds (one step of the
//! QP safety filter, formation slots, footholds) as the inputs of `swarmgear_optimizer::placement`,
//! and a solved or infeasible placement as the response, both ways.
//!
//! The single safety-filter step uses the same settings as the filter in the swarm simulator
//! ([`safety_filter_settings`]: the model's tracking margin is added to `min_separation_m`), with the
//! leader-clearance set off because the problem carries no leader. Footholds are planar: the ground
//! is the plane of the nominal footholds (they must share one height), the body position's height
//! above it is the height of the upper-arm joints (the model's body frame sits at that height), and
//! the reach region of a leg follows from the robot's geometry and the model's shoulder-yaw limits.
//! Constraint sets are named on the wire by [`constraint_set_name`].
//!
//! [`safety_filter_settings`]: crate::convert::safety_filter_settings

mod footholds;
mod safety;
mod slots;

use swarmgear_model::Vec3;
use swarmgear_optimizer::placement::{
    ActiveConstraint, ConstraintSet, PlacementOutcome, SlotPlacement, Solved,
};

use super::{ConvertError, vec3, vec3_to_proto};
use crate::v1;
use crate::v1::{plan_placement_request as wire_problem, plan_placement_response as wire_solution};
pub use footholds::FootholdRequest;
use footholds::{foothold_request, foothold_request_to_proto};
pub use safety::SafetyStep;
use safety::{safety_step, safety_step_to_proto};
pub use slots::SlotProblem;
use slots::{slot_problem, slot_problem_to_proto};

/// Default sides of a leg's reach polygon (the proto's default).
pub const DEFAULT_REACH_POLYGON_SIDES: u32 = 8;

/// A `PlanPlacement` request in domain terms.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacementRequest {
    /// The problem to solve.
    pub problem: PlacementProblem,
    /// Report infeasibility inside the response instead of failing the call.
    pub infeasible_as_status: bool,
}

/// One placement problem.
#[derive(Debug, Clone, PartialEq)]
pub enum PlacementProblem {
    /// One step of the per-step safety filter.
    SafetyFilter(SafetyStep),
    /// Formation slots around the leader.
    Slots(SlotProblem),
    /// Footholds for one stance.
    Footholds(FootholdRequest),
}

/// A solved placement in the terms the wire carries.
#[derive(Debug, Clone, PartialEq)]
pub enum PlacementSolution {
    /// Filtered velocity commands and the largest setpoint correction.
    Velocities {
        /// One per follower, m/s.
        velocities: Vec<Vec3>,
        /// Largest change applied to a setpoint step, m.
        max_correction: f64,
    },
    /// The slot placement.
    Slots(SlotPlacement),
    /// Footholds on the ground plane and the support margin achieved.
    Footholds {
        /// One per leg, m (z = the ground height).
        footholds: Vec<Vec3>,
        /// Distance of the centre of mass inside the support polygon, m; `None` when fewer than
        /// three legs stand.
        support_margin: Option<f64>,
    },
}

/// The wire name of a constraint set (as `PlacementStatus.constraint_set` documents them).
pub fn constraint_set_name(set: ConstraintSet) -> &'static str {
    match set {
        ConstraintSet::Separation => "separation",
        ConstraintSet::LeaderSeparation => "leader_separation",
        ConstraintSet::Speed => "speed",
        ConstraintSet::Geofence => "geofence",
        ConstraintSet::Range => "range",
        ConstraintSet::KeepOut => "keep_out",
        ConstraintSet::Altitude => "altitude",
        ConstraintSet::Reach => "reach",
        ConstraintSet::SupportMargin => "support_polygon",
    }
}

/// Every constraint set, in [`ConstraintSet`] order.
const ALL_SETS: [ConstraintSet; 9] = [
    ConstraintSet::Separation,
    ConstraintSet::LeaderSeparation,
    ConstraintSet::Speed,
    ConstraintSet::Geofence,
    ConstraintSet::Range,
    ConstraintSet::KeepOut,
    ConstraintSet::Altitude,
    ConstraintSet::Reach,
    ConstraintSet::SupportMargin,
];

/// The constraint set a wire name (or the domain's `Debug` name) stands for.
pub fn constraint_set_from_name(name: &str) -> Option<ConstraintSet> {
    let name = name.trim();
    ALL_SETS.into_iter().find(|&s| constraint_set_name(s) == name || format!("{s:?}") == name)
}

/// Conflicting sets as the wire joins them (`"range + keep_out"`).
pub fn constraint_sets_label(sets: &[ConstraintSet]) -> String {
    sets.iter().map(|&s| constraint_set_name(s)).collect::<Vec<_>>().join(" + ")
}

/// A `PlanPlacementRequest` as a domain request; every error names the field's path.
pub fn placement_request(r: &v1::PlanPlacementRequest) -> Result<PlacementRequest, ConvertError> {
    let problem = match r.problem.as_ref().ok_or_else(|| ConvertError::missing("problem"))? {
        wire_problem::Problem::SafetyFilter(p) => PlacementProblem::SafetyFilter(safety_step(p)?),
        wire_problem::Problem::Slots(p) => PlacementProblem::Slots(slot_problem(p)?),
        wire_problem::Problem::Footholds(p) => PlacementProblem::Footholds(foothold_request(p)?),
    };
    Ok(PlacementRequest { problem, infeasible_as_status: r.infeasible_as_status })
}

/// A domain request on the wire. Settings the wire cannot carry (a tracking margin or leader
/// clearance other than the conversion's, a geofence that is not an axis-aligned box, no range
/// cone, reach polygons without outer chords, a non-default extension margin or solver settings)
/// are refused with the field they would need, never dropped.
pub fn placement_request_to_proto(r: &PlacementRequest) -> Result<v1::PlanPlacementRequest, ConvertError> {
    let problem = match &r.problem {
        PlacementProblem::SafetyFilter(s) => wire_problem::Problem::SafetyFilter(safety_step_to_proto(s)?),
        PlacementProblem::Slots(s) => wire_problem::Problem::Slots(slot_problem_to_proto(s)?),
        PlacementProblem::Footholds(f) => wire_problem::Problem::Footholds(foothold_request_to_proto(f)?),
    };
    Ok(v1::PlanPlacementRequest { problem: Some(problem), infeasible_as_status: r.infeasible_as_status })
}

/// A solved or infeasible placement as the response. `NotConverged` has no wire status: it is
/// refused (the server answers it with an error status instead).
pub fn placement_response(
    outcome: &PlacementOutcome<PlacementSolution>,
) -> Result<v1::PlanPlacementResponse, ConvertError> {
    match outcome {
        PlacementOutcome::Solved(s) => Ok(solved_to_proto(s)),
        PlacementOutcome::Infeasible { constraint_sets } => Ok(v1::PlanPlacementResponse {
            status: Some(v1::PlacementStatus {
                code: v1::PlacementStatusCode::Infeasible as i32,
                constraint_set: constraint_sets_label(constraint_sets),
                detail: infeasible_detail(constraint_sets),
            }),
            ..Default::default()
        }),
        PlacementOutcome::NotConverged { iterations, reason } => Err(ConvertError::unsupported(
            "status",
            format!("the solver did not converge ({reason} after {iterations} iterations)"),
        )),
    }
}

/// Why the problem is infeasible, in words.
pub fn infeasible_detail(sets: &[ConstraintSet]) -> String {
    match sets {
        [one] => format!("the {} constraints admit no solution", constraint_set_name(*one)),
        _ => format!(
            "the constraint sets {} admit no solution together (each is feasible without the others)",
            constraint_sets_label(sets)
        ),
    }
}

/// A response as a domain outcome (for clients that print and compare results).
pub fn placement_response_from_proto(
    r: &v1::PlanPlacementResponse,
) -> Result<PlacementOutcome<PlacementSolution>, ConvertError> {
    let status = r.status.as_ref().ok_or_else(|| ConvertError::missing("status"))?;
    match v1::PlacementStatusCode::try_from(status.code) {
        Ok(v1::PlacementStatusCode::Infeasible) => {
            let constraint_sets = status
                .constraint_set
                .split('+')
                .map(|name| {
                    constraint_set_from_name(name).ok_or_else(|| {
                        ConvertError::invalid("status.constraint_set", format!("unknown set {name:?}"))
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            Ok(PlacementOutcome::Infeasible { constraint_sets })
        }
        Ok(v1::PlacementStatusCode::Solved) => Ok(PlacementOutcome::Solved(solved_from_proto(r)?)),
        _ => Err(ConvertError::invalid("status.code", format!("not SOLVED or INFEASIBLE: {}", status.code))),
    }
}

fn solved_to_proto(s: &Solved<PlacementSolution>) -> v1::PlanPlacementResponse {
    let mut r = v1::PlanPlacementResponse {
        status: Some(v1::PlacementStatus {
            code: v1::PlacementStatusCode::Solved as i32,
            constraint_set: String::new(),
            detail: if s.reduced_accuracy { "solved to reduced accuracy".into() } else { String::new() },
        }),
        objective: s.objective,
        active_constraints: s
            .active
            .iter()
            .map(|a| v1::PlacementConstraint {
                constraint_set: constraint_set_name(a.set).into(),
                index: a.index as u32,
                multiplier: a.multiplier,
            })
            .collect(),
        iterations: s.iterations,
        reduced_accuracy: s.reduced_accuracy,
        ..Default::default()
    };
    match &s.solution {
        PlacementSolution::Velocities { velocities, max_correction } => {
            r.solution = Some(wire_solution::Solution::Velocities(v1::Velocities {
                values: velocities.iter().map(vec3_to_proto).collect(),
            }));
            r.max_correction_m = *max_correction;
        }
        PlacementSolution::Slots(p) => {
            r.solution = Some(wire_solution::Solution::Slots(v1::Points {
                values: p.slots.iter().map(vec3_to_proto).collect(),
            }));
            r.separation_pairs =
                p.pairs.iter().map(|&(i, j)| v1::IndexPair { i: i as u32, j: j as u32 }).collect();
            r.min_separation_m = p.min_separation;
            r.max_range_m = p.max_range;
        }
        PlacementSolution::Footholds { footholds, support_margin } => {
            r.solution = Some(wire_solution::Solution::Footholds(v1::Points {
                values: footholds.iter().map(vec3_to_proto).collect(),
            }));
            r.support_margin_m = *support_margin;
        }
    }
    r
}

fn solved_from_proto(r: &v1::PlanPlacementResponse) -> Result<Solved<PlacementSolution>, ConvertError> {
    let pts = |f: &str, v: &[v1::Vec3]| points(&format!("{f}.values"), v);
    let solution = match r.solution.as_ref().ok_or_else(|| ConvertError::missing("solution"))? {
        wire_solution::Solution::Velocities(v) => PlacementSolution::Velocities {
            velocities: pts("velocities", &v.values)?,
            max_correction: r.max_correction_m,
        },
        wire_solution::Solution::Slots(s) => PlacementSolution::Slots(SlotPlacement {
            slots: pts("slots", &s.values)?,
            pairs: r.separation_pairs.iter().map(|p| (p.i as usize, p.j as usize)).collect(),
            min_separation: r.min_separation_m,
            max_range: r.max_range_m,
        }),
        wire_solution::Solution::Footholds(s) => PlacementSolution::Footholds {
            footholds: pts("footholds", &s.values)?,
            support_margin: r.support_margin_m,
        },
    };
    let active = r
        .active_constraints
        .iter()
        .enumerate()
        .map(|(k, a)| {
            let set = constraint_set_from_name(&a.constraint_set).ok_or_else(|| {
                ConvertError::invalid(
                    format!("active_constraints[{k}].constraint_set"),
                    format!("unknown set {:?}", a.constraint_set),
                )
            })?;
            Ok(ActiveConstraint { set, index: a.index as usize, multiplier: a.multiplier })
        })
        .collect::<Result<Vec<_>, ConvertError>>()?;
    Ok(Solved {
        solution,
        objective: r.objective,
        active,
        iterations: r.iterations,
        reduced_accuracy: r.reduced_accuracy,
    })
}

fn points(field: &str, v: &[v1::Vec3]) -> Result<Vec<Vec3>, ConvertError> {
    v.iter().enumerate().map(|(k, p)| vec3(&format!("{field}[{k}]"), Some(p))).collect()
}

#[cfg(test)]
mod tests;
