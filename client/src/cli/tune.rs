//! `swarmgear tune formation|gait|mission`: build the optimizer's request from the scenario (its
//! `[tune]` bounds, weights and budget), run it with a progress bar and Ctrl-C cancellation, then
//! simulate the best parameters to write the result, the schedules and the plots.

mod formation;
mod robust;
mod walk;

use swarmgear_optimizer::run_control::CancelToken;

use super::{CliError, Reporter, RunArgs, load};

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
    /// Per drone of `[drone] ensemble`: a robust tuning over the other drones' fits and a
    /// single-model tuning on their pooled fit, both scored on the drone left out.
    LeaveOneDroneOut,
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
        Target::LeaveOneDroneOut => robust::leave_one_out(&sc, args, rep, &cancel),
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
