//! `swarmgear place`: choose formation slots around the leader from the scenario's offsets as the
//! template, with the `[place]` constraints (separation, range cone, altitude, keep-in half-spaces).

use std::time::Instant;

use serde::Serialize;
use swarmgear_model::Vec3;
use swarmgear_optimizer::placement::{PlacementOutcome, SlotPlacement, Solved, place_slots};

use super::{CliError, Reporter, RunArgs, load, meta};
use crate::output::{self, RunMeta, RunResult};
use crate::scenario::Scenario;

/// The `result` part of `place`'s JSON.
#[derive(Debug, Clone, Serialize)]
pub struct PlaceResult {
    /// Leader position used, m.
    pub leader: Vec3,
    /// The template offsets, m.
    pub template: Vec<Vec3>,
    /// The solved placement.
    pub placement: SlotPlacement,
    /// Slots as offsets from the leader, m (paste into `formation.offsets`).
    pub offsets: Vec<Vec3>,
    /// The objective (sum of squared deviations from the template), m².
    pub objective: f64,
}

pub(super) fn run(args: &RunArgs, rep: Reporter) -> Result<(), CliError> {
    let sc = load(args)?;
    let swarm = sc.require_swarm()?;
    let leader = leader_position(&sc)?;
    let start = Instant::now();
    let outcome =
        place_slots(leader, &swarm.offsets, &sc.place).map_err(|e| CliError::input("slot placement", e))?;
    let solved = solved(outcome)?;
    let elapsed = start.elapsed().as_secs_f64();
    finish(args, rep, meta("place", &sc, elapsed), &sc, leader, solved)
}

/// The leader position of the placement: `[place] leader`, else the leader's start.
pub(super) fn leader_position(sc: &Scenario) -> Result<Vec3, CliError> {
    let swarm = sc.require_swarm()?;
    Ok(match sc.file.place.as_ref().and_then(|p| p.leader) {
        Some(p) => Vec3::new(p[0], p[1], p[2]),
        None => swarm.leader.positions()[0],
    })
}

/// The solved placement, or the error (and exit code) of an infeasible or unconverged one.
pub(super) fn solved(outcome: PlacementOutcome<SlotPlacement>) -> Result<Solved<SlotPlacement>, CliError> {
    match outcome {
        PlacementOutcome::Solved(s) => Ok(s),
        PlacementOutcome::Infeasible { constraint_sets } => Err(CliError::Infeasible(format!(
            "no slot placement satisfies the constraint sets {constraint_sets:?} together"
        ))),
        PlacementOutcome::NotConverged { iterations, reason } => Err(CliError::Model {
            context: "slot placement".into(),
            message: format!("solver stopped after {iterations} iterations: {reason}"),
            bad_input: false,
        }),
    }
}

/// Prints the summary, writes `result.json` and emits the JSON: the same for in-process and
/// `--server` runs (only `meta` differs).
pub(super) fn finish(
    args: &RunArgs,
    rep: Reporter,
    meta: RunMeta,
    sc: &Scenario,
    leader: Vec3,
    solved: Solved<SlotPlacement>,
) -> Result<(), CliError> {
    let swarm = sc.require_swarm()?;
    let offsets: Vec<Vec3> = solved.solution.slots.iter().map(|s| s - leader).collect();
    rep.say(format!("scenario {}: {} slots placed in {:.3} s", sc.name, offsets.len(), meta.elapsed_s));
    for (i, (o, t)) in offsets.iter().zip(&swarm.offsets).enumerate() {
        rep.say(format!(
            "  follower {}: [{:.3}, {:.3}, {:.3}] (template [{:.3}, {:.3}, {:.3}], moved {:.3} m)",
            i + 1,
            o.x,
            o.y,
            o.z,
            t.x,
            t.y,
            t.z,
            (o - t).norm()
        ));
    }
    rep.say(format!(
        "  min separation {:.3} m, max range {:.3} m, active constraints {}",
        solved.solution.min_separation,
        solved.solution.max_range,
        solved.active.len()
    ));
    let result = PlaceResult {
        leader,
        template: swarm.offsets.clone(),
        placement: solved.solution,
        offsets,
        objective: solved.objective,
    };
    let full = RunResult { meta, parameters: Default::default(), result, files: vec![] };
    if let Some(dir) = &args.out {
        output::ensure_dir(dir)?;
        output::write_json(&dir.join("result.json"), &full)?;
    }
    rep.emit(&serde_json::to_value(&full).map_err(|e| CliError::Model {
        context: "result".into(),
        message: e.to_string(),
        bad_input: false,
    })?)
}
