//! The blocking work behind `PlanPlacement`: one of the optimizer's placement QPs (a safety-filter
//! step, formation slots, footholds) solved with clarabel, and its outcome as a response or status.
//!
//! An infeasible problem fails the call with FAILED_PRECONDITION and a `google.rpc.PreconditionFailure`
//! naming the conflicting constraint sets, unless the request asks for the status in the response.
//! Bad input the domain finds (coincident template slots, a leg that cannot reach the ground, …)
//! is INVALID_ARGUMENT on the problem's field; a solver that stops without an answer is INTERNAL.

use swarmgear_model::Vec3;
use swarmgear_model::command_filter::{CommandFilter, FilterContext, FilterError};
use swarmgear_optimizer::placement::{
    ConstraintSet, FootholdProblem, PlacementError, PlacementOutcome, SafetyFilter, Solved, SupportCheck,
    place_footholds, place_slots,
};
use swarmgear_proto::convert::{
    self, FootholdRequest, PlacementProblem, PlacementRequest, PlacementSolution, SafetyStep,
    constraint_set_from_name, constraint_sets_label, infeasible_detail,
};
use swarmgear_proto::v1;
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

use super::invalid;

/// Solves the request's problem; the response for `PlanPlacement`.
pub fn plan_placement(request: &PlacementRequest) -> Result<v1::PlanPlacementResponse, Status> {
    let outcome = solve(&request.problem)?;
    match &outcome {
        PlacementOutcome::Infeasible { constraint_sets } if !request.infeasible_as_status => {
            Err(infeasible_status(constraint_sets))
        }
        // A valid, bounded problem the interior-point solver cannot settle (numerical trouble on
        // badly scaled data): the client must change the problem, so not a server fault.
        PlacementOutcome::NotConverged { iterations, reason } => Err(Status::failed_precondition(format!(
            "the placement solver stopped without a solution or an infeasibility certificate after \
             {iterations} iterations: {reason}; rescale or simplify the problem"
        ))),
        _ => convert::placement_response(&outcome).map_err(|e| Status::internal(e.to_string())),
    }
}

/// Solves one placement problem in-process, as the server does.
pub fn solve(problem: &PlacementProblem) -> Result<PlacementOutcome<PlacementSolution>, Status> {
    match problem {
        PlacementProblem::SafetyFilter(step) => safety_step(step),
        PlacementProblem::Slots(s) => {
            let outcome =
                place_slots(s.leader, &s.template, &s.settings).map_err(|e| placement_error("slots", &e))?;
            Ok(map_solved(outcome, PlacementSolution::Slots))
        }
        PlacementProblem::Footholds(f) => footholds(f),
    }
}

/// FAILED_PRECONDITION naming each conflicting set in a `PreconditionFailure`.
pub fn infeasible_status(sets: &[ConstraintSet]) -> Status {
    let mut details = ErrorDetails::new();
    for &set in sets {
        details.add_precondition_failure_violation(
            "constraint_set",
            convert::constraint_set_name(set),
            infeasible_detail(std::slice::from_ref(&set)),
        );
    }
    Status::with_error_details(
        Code::FailedPrecondition,
        format!(
            "the placement problem is infeasible (constraint set: {}): {}",
            constraint_sets_label(sets),
            infeasible_detail(sets)
        ),
        details,
    )
}

/// One step of the safety filter from rest: the previous setpoints are the positions, the nominal
/// setpoints `p + u·dt`, and the filtered velocities `(s − p)/dt`.
fn safety_step(step: &SafetyStep) -> Result<PlacementOutcome<PlacementSolution>, Status> {
    let field = "safety_filter";
    let mut filter = SafetyFilter::new(step.settings.clone())
        .map_err(|e| invalid(&format!("{field}.settings"), &e.to_string()))?;
    let dt = step.period_s;
    let mut setpoints: Vec<Vec3> =
        step.positions.iter().zip(&step.nominal_velocities).map(|(p, u)| p + u * dt).collect();
    let ctx = FilterContext {
        t: 0.0,
        dt,
        // Unused: the leader-clearance set is off for a problem without a leader.
        leader_position: Vec3::zeros(),
        positions: &step.positions,
        velocities: &step.nominal_velocities,
        previous_setpoints: &step.positions,
    };
    match filter.filter(&ctx, &mut setpoints) {
        Ok(()) => {
            let report = filter.last_report();
            let velocities = setpoints.iter().zip(&step.positions).map(|(s, p)| (s - p) / dt).collect();
            Ok(PlacementOutcome::Solved(Solved {
                solution: PlacementSolution::Velocities { velocities, max_correction: report.max_correction },
                objective: report.objective,
                active: report.active.clone(),
                iterations: report.iterations,
                reduced_accuracy: report.reduced_accuracy,
            }))
        }
        Err(FilterError::Infeasible { constraint_set, .. }) => {
            // The filter joins the sets' names with " + " (its hook has only a string).
            let constraint_sets = constraint_set
                .split('+')
                .map(|name| {
                    constraint_set_from_name(name).ok_or_else(|| {
                        Status::internal(format!("the safety filter named an unknown set {name:?}"))
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            Ok(PlacementOutcome::Infeasible { constraint_sets })
        }
        Err(FilterError::Solver { reason, .. }) if reason.starts_with("invalid input") => {
            Err(invalid(field, &reason))
        }
        Err(FilterError::Solver { reason, .. }) => {
            Ok(PlacementOutcome::NotConverged { iterations: 0, reason })
        }
    }
}

fn footholds(f: &FootholdRequest) -> Result<PlacementOutcome<PlacementSolution>, Status> {
    let legs = f.legs();
    let nominal = f.nominal_xy();
    let problem = FootholdProblem {
        legs: &legs,
        body_xy: [f.body.x, f.body.y],
        body_yaw: f.body_yaw,
        body_height: f.body_height(),
        nominal: &nominal,
        stance: &f.stance,
        com: f.com,
    };
    let outcome = place_footholds(&problem, &f.settings).map_err(|e| placement_error("footholds", &e))?;
    let ground = f.ground_z();
    Ok(map_solved(outcome, |p| PlacementSolution::Footholds {
        footholds: p.footholds.iter().map(|q| Vec3::new(q[0], q[1], ground)).collect(),
        support_margin: match p.support {
            SupportCheck::Enforced { achieved_margin } => Some(achieved_margin),
            SupportCheck::Skipped { .. } => None,
        },
    }))
}

fn map_solved<S>(
    outcome: PlacementOutcome<S>,
    f: impl FnOnce(S) -> PlacementSolution,
) -> PlacementOutcome<PlacementSolution> {
    match outcome {
        PlacementOutcome::Solved(s) => PlacementOutcome::Solved(Solved {
            solution: f(s.solution),
            objective: s.objective,
            active: s.active,
            iterations: s.iterations,
            reduced_accuracy: s.reduced_accuracy,
        }),
        PlacementOutcome::Infeasible { constraint_sets } => PlacementOutcome::Infeasible { constraint_sets },
        PlacementOutcome::NotConverged { iterations, reason } => {
            PlacementOutcome::NotConverged { iterations, reason }
        }
    }
}

/// A domain error on the problem's field; the assembly's own failure is a bug (INTERNAL).
fn placement_error(problem: &str, e: &PlacementError) -> Status {
    let field = match (problem, e) {
        (_, PlacementError::Solver { .. }) => return Status::internal(e.to_string()),
        ("slots", PlacementError::Coincident { j, .. }) => format!("slots.template_offsets[{j}]"),
        ("footholds", PlacementError::GroundOutOfReach { .. }) => "footholds.body".to_owned(),
        _ => problem.to_owned(),
    };
    invalid(&field, &e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmgear_optimizer::placement::{SafetyFilterSettings, SlotSettings};
    use swarmgear_proto::convert::SlotProblem;

    fn step(positions: Vec<Vec3>, velocities: Vec<Vec3>) -> PlacementProblem {
        let settings = SafetyFilterSettings { leader_clearance: None, ..SafetyFilterSettings::default() };
        PlacementProblem::SafetyFilter(SafetyStep {
            positions,
            nominal_velocities: velocities,
            settings,
            period_s: 0.1,
        })
    }

    #[test]
    fn a_safe_nominal_step_passes_unchanged_and_a_closing_one_is_slowed() {
        let far = step(
            vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(5.0, 0.0, 1.0)],
            vec![Vec3::new(0.2, 0.0, 0.0), Vec3::new(0.0, 0.3, 0.0)],
        );
        let Ok(PlacementOutcome::Solved(s)) = solve(&far) else { panic!("solved") };
        let PlacementSolution::Velocities { velocities, .. } = &s.solution else { panic!("velocities") };
        assert!((velocities[0] - Vec3::new(0.2, 0.0, 0.0)).norm() < 1e-12);
        assert!(s.objective.abs() < 1e-12);

        // 0.5 m apart, closing at 1.6 m/s: the barrier allows closing at most γ(d − D)/dt.
        let near = step(
            vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.5, 0.0, 1.0)],
            vec![Vec3::new(0.8, 0.0, 0.0), Vec3::new(-0.8, 0.0, 0.0)],
        );
        let Ok(PlacementOutcome::Solved(s)) = solve(&near) else { panic!("solved") };
        let PlacementSolution::Velocities { velocities, .. } = &s.solution else { panic!("velocities") };
        let closing = velocities[0].x - velocities[1].x;
        // γ = λ·dt = 0.1 of the margin h = d − (d_min + tracking margin) = 0.1 m per 0.1 s step.
        let allowed = 0.1 * (0.5 - 0.4) / 0.1;
        assert!(closing <= allowed + 1e-6, "closing {closing} m/s");
        assert!(closing > allowed - 1e-3, "the filter keeps as much of the nominal as it may");
        assert!(s.objective > 0.0);
    }

    #[test]
    fn infeasible_slots_fail_with_the_sets_unless_asked_for_a_status() {
        let settings =
            SlotSettings { max_range: Some(1.0), altitude: Some([5.0, 6.0]), ..SlotSettings::default() };
        let problem = PlacementProblem::Slots(SlotProblem {
            leader: Vec3::new(0.0, 0.0, 1.0),
            template: vec![Vec3::new(-1.0, 0.0, 0.0)],
            settings,
        });
        let request = PlacementRequest { problem: problem.clone(), infeasible_as_status: false };
        let status = plan_placement(&request).expect_err("infeasible");
        assert_eq!(status.code(), Code::FailedPrecondition);
        assert!(status.message().contains("range + altitude"), "{}", status.message());
        let pf = status.get_details_precondition_failure().expect("PreconditionFailure");
        let subjects: Vec<&str> = pf.violations.iter().map(|v| v.subject.as_str()).collect();
        assert_eq!(subjects, ["range", "altitude"]);

        let request = PlacementRequest { problem, infeasible_as_status: true };
        let reply = plan_placement(&request).expect("status in the response");
        let status = reply.status.expect("status");
        assert_eq!(status.code, v1::PlacementStatusCode::Infeasible as i32);
        assert_eq!(status.constraint_set, "range + altitude");
    }
}
