//! The last step every run command shares (`simulate`, `tune`, their remote modes): build and
//! verify the schedules and write them with `result.json` under `--out`, draw the plots for
//! `--plot`, and print the run's JSON to stdout.
//!
//! A module of its own so that `simulate` and `tune` both depend on it and not on each other; the
//! file formats themselves are `crate::output`'s.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;
use swarmgear_model::swarm::SwarmRun;
use swarmgear_model::walker::WalkResult;
use swarmgear_optimizer::schedule::build::{
    ScheduleBuildError, drone_schedule_from_run, servo_schedule_from_walk,
};
use swarmgear_optimizer::schedule::{ScheduleMeta, ServoLimits};

use super::{CliError, Reporter, RunArgs};
use crate::output::{self, RunMeta, RunResult};
use crate::scenario::Scenario;

/// Write the result, schedules and plots of a run (tuning or simulation), and the JSON to stdout;
/// `meta` names the command, the scenario and the engine (`RunMeta::on` for a remote one).
#[allow(clippy::too_many_arguments)]
pub(super) fn finish<T: Serialize>(
    meta: RunMeta,
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    parameters: BTreeMap<String, f64>,
    result: &T,
    run: Option<&SwarmRun>,
    walk: Option<&WalkResult>,
) -> Result<(), CliError> {
    let mut files = Vec::new();
    if let Some(dir) = &args.out {
        output::ensure_dir(dir)?;
        files.extend(write_schedules(dir, sc, &parameters, run, walk)?);
    }
    if let Some(plot) = &args.plot {
        files.extend(draw(plot, sc, run, walk)?);
    }
    let full = RunResult { meta, parameters, result, files };
    if let Some(dir) = &args.out {
        output::write_json(&dir.join("result.json"), &full)?;
        rep.say(format!("wrote {}", dir.join("result.json").display()));
    }
    rep.emit(&serde_json::to_value(&full).map_err(|e| CliError::Model {
        context: "result".into(),
        message: e.to_string(),
        bad_input: false,
    })?)
}

/// Build, verify and write the drone and servo schedules of a run (a limit broken is exit 3).
fn write_schedules(
    dir: &Path,
    sc: &Scenario,
    parameters: &BTreeMap<String, f64>,
    swarm: Option<&SwarmRun>,
    walk: Option<&WalkResult>,
) -> Result<Vec<String>, CliError> {
    let meta = ScheduleMeta {
        parameters: parameters.clone(),
        predicted_metrics: BTreeMap::new(),
        seed: sc.seed,
        software_version: env!("CARGO_PKG_VERSION").into(),
    };
    let refused = |e: ScheduleBuildError| match e {
        ScheduleBuildError::Unverified(v) => {
            CliError::Infeasible(format!("the schedule breaks a limit: {v}"))
        }
        other => CliError::Model { context: "schedule".into(), message: other.to_string(), bad_input: false },
    };
    let mut files = Vec::new();
    if let Some(r) = swarm {
        let ids: Vec<u8> = (0..r.setpoints.len()).map(|i| u8::try_from(i + 2).unwrap_or(u8::MAX)).collect();
        let s = drone_schedule_from_run(r, &ids, meta.clone(), &sc.drone_limits).map_err(refused)?;
        files.extend(output::write_drone_schedule(dir, &s)?);
    }
    if let (Some(w), Some(setup)) = (walk, &sc.walk) {
        let limits = ServoLimits { torque_margin: setup.walker.torque_margin, ..ServoLimits::default() };
        let s = servo_schedule_from_walk(w, &setup.walker.robot, &setup.walker.servos, meta, &limits)
            .map_err(refused)?;
        files.extend(output::write_servo_schedule(dir, &s)?);
    }
    Ok(files)
}

/// Draw the swarm to `plot` and the walk beside it (`<stem>-walk.<ext>` when both exist).
fn draw(
    plot: &Path,
    sc: &Scenario,
    swarm: Option<&SwarmRun>,
    walk: Option<&WalkResult>,
) -> Result<Vec<String>, CliError> {
    crate::plot::Format::of(plot)?;
    let mut files = Vec::new();
    if let Some(r) = swarm {
        crate::plot::swarm(plot, r, &sc.name)?;
        files.push(plot.display().to_string());
    }
    if let (Some(w), Some(setup)) = (walk, &sc.walk) {
        let path = if swarm.is_some() { sibling(plot, "walk") } else { plot.to_owned() };
        crate::plot::walk(&path, w, &setup.walker, &sc.name)?;
        files.push(path.display().to_string());
    }
    Ok(files)
}

/// `dir/stem-suffix.ext` beside `path`.
fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let stem = path.file_stem().map_or("plot".into(), |s| s.to_string_lossy().into_owned());
    let ext = path.extension().map_or("png".into(), |s| s.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}-{suffix}.{ext}"))
}
