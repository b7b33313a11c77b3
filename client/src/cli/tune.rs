//! `swarmgear tune formation|gait|mission`: build the optimizer's request from the scenario (its
//! `[tune]` bounds, weights and budget), run it with a progress bar and Ctrl-C cancellation, then
//! simulate the best parameters to write the result, the schedules and the plots.

mod formation;
mod walk;

use std::collections::BTreeMap;

use serde::Serialize;
use swarmgear_optimizer::run_control::CancelToken;

use super::{CliError, Reporter, RunArgs, load, meta};
use crate::output::{self, RunResult};
use crate::scenario::Scenario;

use formation::{begin_formation_study, formation};
pub(super) use formation::{best_controller, formation_request, report_formation};
use walk::{gait, mission};
pub(super) use walk::{gait_outputs, gait_request, mission_outputs, mission_request};

/// What to tune.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Target {
    /// The formation controller (impedance ω_n, K_v at ζ = 1; or APF gains).
    Formation,
    /// The walking leader's gait.
    Gait,
    /// Gait, then formation on the walked trajectory.
    Mission,
}

/// Whether and where an in-process formation tuning is recorded as a study.
#[derive(Debug, Clone, Default)]
pub(super) struct Record {
    /// `--store URL`; `None` for the default store.
    pub store: Option<String>,
    /// False with `--no-record`.
    pub enabled: bool,
}

pub(super) fn run(target: Target, args: &RunArgs, rep: Reporter, record: &Record) -> Result<(), CliError> {
    let sc = load(args)?;
    let cancel = CancelToken::new();
    watch_ctrl_c(cancel.clone());
    match target {
        Target::Formation => {
            let recorder =
                if record.enabled { begin_formation_study(&sc, record.store.as_deref())? } else { None };
            formation(&sc, args, rep, &cancel, recorder)
        }
        Target::Gait => gait(&sc, args, rep, &cancel),
        Target::Mission => mission(&sc, args, rep, &cancel),
    }
}

/// Set the token on Ctrl-C (a detached thread with a one-thread tokio runtime for the signal).
fn watch_ctrl_c(token: CancelToken) {
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
        if rt.block_on(tokio::signal::ctrl_c()).is_ok() {
            token.cancel();
        }
    });
}
/// Write the result, schedules and plots of a run (tuning or simulation), and the JSON to stdout.
#[allow(clippy::too_many_arguments)]
pub(super) fn finish<T: Serialize>(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    command: &str,
    elapsed: f64,
    parameters: BTreeMap<String, f64>,
    result: &T,
    run: Option<&swarmgear_model::swarm::SwarmRun>,
    walk: Option<&swarmgear_model::walker::WalkResult>,
) -> Result<(), CliError> {
    finish_on(None, sc, args, rep, command, elapsed, parameters, result, run, walk)
}

/// [`finish`], with the engine recorded in the metadata when the run was remote.
#[allow(clippy::too_many_arguments)]
pub(super) fn finish_on<T: Serialize>(
    engine: Option<&str>,
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    command: &str,
    elapsed: f64,
    parameters: BTreeMap<String, f64>,
    result: &T,
    run: Option<&swarmgear_model::swarm::SwarmRun>,
    walk: Option<&swarmgear_model::walker::WalkResult>,
) -> Result<(), CliError> {
    let mut m = meta(command, sc, elapsed);
    if let Some(e) = engine {
        m.engine = e.to_owned();
    }
    finish_meta(m, sc, args, rep, parameters, result, run, walk)
}

/// [`finish`] with the run metadata given (the remote mode names its engine).
#[allow(clippy::too_many_arguments)]
pub(super) fn finish_meta<T: Serialize>(
    meta: crate::output::RunMeta,
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    parameters: BTreeMap<String, f64>,
    result: &T,
    run: Option<&swarmgear_model::swarm::SwarmRun>,
    walk: Option<&swarmgear_model::walker::WalkResult>,
) -> Result<(), CliError> {
    let mut files = Vec::new();
    if let Some(dir) = &args.out {
        output::ensure_dir(dir)?;
        files.extend(super::simulate::write_schedules(dir, sc, &parameters, run, walk)?);
    }
    if let Some(plot) = &args.plot {
        files.extend(super::simulate::draw(plot, sc, run, walk)?);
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
