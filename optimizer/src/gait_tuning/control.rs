//! Run control of the gait tuner: a cancellation check between evaluations and a progress report
//! after each. A minimal local trait until the crate's shared `run_control` module (cancel token,
//! progress callback, run status) is merged; it is implemented for closures and atomics so callers
//! need no adapter.

use std::sync::atomic::{AtomicBool, Ordering};

/// What the tuner reports after each evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TuningProgress {
    /// Evaluations done so far in this run (all gait types and starts; monotone per call site).
    pub evaluations: usize,
    /// Lowest feasible objective so far (∞ before the first feasible one).
    pub best_objective: f64,
    /// What is running, e.g. `"gait type 2"`.
    pub phase: &'static str,
}

/// Cancellation and progress for a tuning run. Called from rayon worker threads, hence `Sync`.
pub trait TuningControl: Sync {
    /// Checked before every evaluation; once true the run stops and returns what it has.
    fn is_cancelled(&self) -> bool {
        false
    }

    /// Called after every evaluation.
    fn on_progress(&self, _progress: &TuningProgress) {}
}

/// No cancellation, no progress.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoControl;

impl TuningControl for NoControl {}

/// An `AtomicBool` is a cancel flag (set it to `true` to cancel).
impl TuningControl for AtomicBool {
    fn is_cancelled(&self) -> bool {
        self.load(Ordering::Relaxed)
    }
}

/// A cancel flag and a progress callback.
pub struct Callbacks<'a, F: Fn(&TuningProgress) + Sync> {
    /// Set to cancel.
    pub cancel: &'a AtomicBool,
    /// Called after each evaluation.
    pub progress: F,
}

impl<F: Fn(&TuningProgress) + Sync> std::fmt::Debug for Callbacks<'_, F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Callbacks").field("cancel", &self.cancel).finish_non_exhaustive()
    }
}

impl<F: Fn(&TuningProgress) + Sync> TuningControl for Callbacks<'_, F> {
    fn is_cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    fn on_progress(&self, progress: &TuningProgress) {
        (self.progress)(progress);
    }
}
