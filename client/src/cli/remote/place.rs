//! `swarmgear --server URL place SCENARIO`: the scenario's slot-placement problem sent to the
//! server's `PlanPlacement`, its answer printed and written exactly as the in-process `place` does
//! (same summary, `result.json` and exit codes; only `meta.engine` names the server).
//!
//! The request asks for infeasibility as a status in the response, so an infeasible scenario gets
//! the in-process error message and exit code 3 rather than a transport error.

use std::time::Instant;

use swarmgear_optimizer::placement::{PlacementOutcome, SlotPlacement, Solved};
use swarmgear_proto::convert::{self, PlacementProblem, PlacementRequest, PlacementSolution, SlotProblem};

use super::super::place::{finish, leader_position, solved};
use super::super::{CliError, Reporter, RunArgs, load, meta};
use super::call;

/// Runs `place` for `args` on the server at `url`.
pub(super) fn run(url: &str, token: Option<&str>, args: &RunArgs, rep: Reporter) -> Result<(), CliError> {
    let sc = load(args)?;
    let swarm = sc.require_swarm()?;
    let leader = leader_position(&sc)?;
    let domain = PlacementRequest {
        problem: PlacementProblem::Slots(SlotProblem {
            leader,
            template: swarm.offsets.clone(),
            settings: sc.place.clone(),
        }),
        infeasible_as_status: true,
    };
    let request = convert::placement_request_to_proto(&domain)
        .map_err(|e| CliError::Usage(format!("--server {url}: {e}; run without --server")))?;
    let start = Instant::now();
    let reply = call(url, token, |mut client, req| async move { client.plan_placement(req).await }, request)?;
    let elapsed = start.elapsed().as_secs_f64();
    let outcome = convert::placement_response_from_proto(&reply).map_err(|e| CliError::Model {
        context: "remote".into(),
        message: format!("the server's reply does not convert: {e}"),
        bad_input: false,
    })?;
    let solution = solved(slots_outcome(outcome)?)?;
    let mut m = meta("place", &sc, elapsed);
    m.engine = format!("remote {url}");
    finish(args, rep, m, &sc, leader, solution)
}

/// The reply as a slot outcome; another kind of solution is the server's error.
fn slots_outcome(
    outcome: PlacementOutcome<PlacementSolution>,
) -> Result<PlacementOutcome<SlotPlacement>, CliError> {
    Ok(match outcome {
        PlacementOutcome::Solved(s) => {
            let Solved { solution, objective, active, iterations, reduced_accuracy } = s;
            let PlacementSolution::Slots(solution) = solution else {
                return Err(CliError::Model {
                    context: "remote".into(),
                    message: "the server answered a slot problem with another kind of solution".into(),
                    bad_input: false,
                });
            };
            PlacementOutcome::Solved(Solved { solution, objective, active, iterations, reduced_accuracy })
        }
        PlacementOutcome::Infeasible { constraint_sets } => PlacementOutcome::Infeasible { constraint_sets },
        PlacementOutcome::NotConverged { iterations, reason } => {
            PlacementOutcome::NotConverged { iterations, reason }
        }
    })
}
