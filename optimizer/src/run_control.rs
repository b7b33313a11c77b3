//! Run control shared by every tuner (formation, sweep, gait, mission): a cancellation token checked between evaluations, a progress
//! sink that sees monotone evaluation counts, and the status a tuner returns with its data.
//!
//! A tuner counts its objective evaluations through an [`EvaluationMeter`]: one call to
//! [`EvaluationMeter::begin`] before each evaluation (it refuses once the token is cancelled or the
//! budget is spent) and one to [`EvaluationMeter::finish`] after it (it updates the best objective
//! and reports progress). The meter serialises progress reports under a lock, so a sink sees the
//! evaluation count rise by exactly one per report even when starts run on several threads.
//!
//! A run can also keep a [`Journal`]: every evaluation is offered to it (parameters by name,
//! objective, terms), and before simulating a candidate the run asks it for an objective recorded
//! earlier for the same parameters in the same scope. That is how a study resumes after a crash:
//! the optimizer is deterministic, so a resumed run asks for the same candidates in the same
//! order; the recorded ones are answered from the journal and the run continues with real
//! evaluations from where the journal ends, ending with exactly the result of an uninterrupted
//! run.
//!
//! Determinism does not depend on the meter: parallel starts each get their own budget share and
//! the shared meter only reports. The best objective in a [`Progress`] report is the best seen so
//! far over all threads, so its sequence may differ between runs; the tuner's result does not.

use std::sync::{Mutex, PoisonError};

use swarmgear_model::gait::GaitType;

/// The model's cancellation flag: the same token reaches the simulators' step loops.
pub use swarmgear_model::cancel::CancelToken;

/// Which part of a run an evaluation belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Phase {
    /// Start `start` (0-based) of `starts` of a multi-start search.
    Search {
        /// Index of the start.
        start: usize,
        /// Number of starts.
        starts: usize,
    },
    /// Evaluating a reference parameter set for comparison (e.g. the paper's).
    Reference,
    /// Candidate `index` (0-based) of `candidates` in a sweep.
    Candidate {
        /// Index of the candidate.
        index: usize,
        /// Number of candidates.
        candidates: usize,
    },
    /// The search over one gait type's parameters (all its starts).
    Gait {
        /// The gait type searched.
        gait: GaitType,
    },
    /// The formation stage of a mission, after its gait stage (the formation tuner's own phases
    /// folded into one; its evaluation counts start again from 1).
    MissionFormation,
}

/// One progress report.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Progress {
    /// Evaluations finished so far in this run (all phases and threads); rises by one per report.
    pub evaluations: usize,
    /// The lowest objective seen so far (∞ before the first finite one).
    pub best_objective: f64,
    /// The phase of the evaluation just finished.
    pub phase: Phase,
}

/// How a tuner's run ended. Every tuner returns it with its data (the best found so far).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum RunStatus {
    /// The solver met its convergence criterion (in every start).
    Converged,
    /// The evaluation budget ran out before convergence (in at least one start).
    BudgetExhausted,
    /// The caller cancelled the run; the data are the best found before cancellation.
    Cancelled,
}

/// Receives progress reports. Implemented for every `Fn(&Progress) + Sync` closure.
pub trait ProgressSink: Sync {
    /// Called once after each evaluation, with monotone evaluation counts.
    fn report(&self, progress: &Progress);
}

/// One evaluation as a [`Journal`] sees it.
#[derive(Debug, Clone, Copy)]
pub struct JournalEntry<'a> {
    /// Which objective: a sweep candidate's index, or 0 (each scope is one deterministic function
    /// of the parameters).
    pub scope: u32,
    /// The phase the evaluation belongs to.
    pub phase: Phase,
    /// The candidate's parameters by name, in a fixed order per controller.
    pub params: &'a [(&'static str, f64)],
    /// The objective (+∞ when the simulator failed the candidate).
    pub objective: f64,
    /// The objective's terms by name (empty when failed).
    pub terms: &'a [(&'static str, f64)],
    /// Whether the simulator refused or failed the candidate.
    pub failed: bool,
}

/// Records a run's evaluations and answers the ones recorded before (see the module docs).
pub trait Journal: Sync {
    /// The objective recorded earlier for exactly these parameter values (compared bit for bit,
    /// in [`JournalEntry::params`] order) in `scope`. Return `None` for a failed evaluation, so
    /// that it is simulated again and its error reported.
    fn recorded(&self, scope: u32, params: &[f64]) -> Option<f64>;

    /// Called once after each evaluation that was simulated (not after replayed ones).
    fn record(&self, entry: &JournalEntry<'_>);
}

/// What a run is told from outside: cancellation, an optional progress sink and an optional
/// journal.
#[derive(Clone, Copy, Default)]
pub struct RunControl<'a> {
    /// Checked before every evaluation.
    pub cancel: Option<&'a CancelToken>,
    /// Called after every evaluation.
    pub progress: Option<&'a dyn ProgressSink>,
    /// Offered every evaluation; answers recorded ones.
    pub journal: Option<&'a dyn Journal>,
}

/// Why the meter refused another evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The token was cancelled.
    Cancelled,
    /// The budget given to [`EvaluationMeter::begin`] is spent.
    BudgetExhausted,
}

/// Counts evaluations for one run, shared by all its threads.
pub struct EvaluationMeter<'a> {
    control: RunControl<'a>,
    state: Mutex<MeterState>,
}

#[derive(Debug, Clone, Copy)]
struct MeterState {
    evaluations: usize,
    best: f64,
}

impl<F: Fn(&Progress) + Sync> ProgressSink for F {
    fn report(&self, progress: &Progress) {
        self(progress);
    }
}

impl std::fmt::Debug for RunControl<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunControl")
            .field("cancel", &self.cancel)
            .field("progress", &self.progress.map(|_| "<sink>"))
            .field("journal", &self.journal.map(|_| "<journal>"))
            .finish()
    }
}

impl RunStatus {
    /// The status of several independent parts (starts, candidates) together: cancelled if any was
    /// cancelled, else budget exhausted if any ran out, else converged.
    pub fn combine(self, other: Self) -> Self {
        use RunStatus::*;
        match (self, other) {
            (Cancelled, _) | (_, Cancelled) => Cancelled,
            (BudgetExhausted, _) | (_, BudgetExhausted) => BudgetExhausted,
            _ => Converged,
        }
    }
}

impl<'a> EvaluationMeter<'a> {
    /// The run's cancel token, for simulators to check inside their step loops.
    pub fn cancel_token(&self) -> Option<&'a CancelToken> {
        self.control.cancel
    }

    /// A meter with no evaluations yet.
    pub fn new(control: RunControl<'a>) -> Self {
        Self { control, state: Mutex::new(MeterState { evaluations: 0, best: f64::INFINITY }) }
    }

    /// The run's journal, if it keeps one.
    pub fn journal(&self) -> Option<&'a dyn Journal> {
        self.control.journal
    }

    /// Whether the run was cancelled.
    pub fn is_cancelled(&self) -> bool {
        self.control.cancel.is_some_and(CancelToken::is_cancelled)
    }

    /// Permission for one more evaluation, given how many the caller's own budget share has used
    /// (`used`) out of `budget`. Refuses when cancelled or when `used >= budget`.
    pub fn begin(&self, used: usize, budget: usize) -> Result<(), Refusal> {
        if self.is_cancelled() {
            Err(Refusal::Cancelled)
        } else if used >= budget {
            Err(Refusal::BudgetExhausted)
        } else {
            Ok(())
        }
    }

    /// Record one finished evaluation with objective `value` and report progress.
    pub fn finish(&self, value: f64, phase: Phase) {
        // The state is two plain numbers: a panic in another thread's sink cannot leave it torn.
        let mut s = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        s.evaluations += 1;
        if value < s.best {
            s.best = value;
        }
        if let Some(sink) = self.control.progress {
            sink.report(&Progress { evaluations: s.evaluations, best_objective: s.best, phase });
        }
    }

    /// Evaluations finished so far.
    pub fn evaluations(&self) -> usize {
        self.state.lock().unwrap_or_else(PoisonError::into_inner).evaluations
    }
}

impl std::fmt::Debug for EvaluationMeter<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = *self.state.lock().unwrap_or_else(PoisonError::into_inner);
        f.debug_struct("EvaluationMeter")
            .field("control", &self.control)
            .field("evaluations", &s.evaluations)
            .field("best", &s.best)
            .finish()
    }
}

/// Split `total` into `parts` shares that differ by at most one, larger shares first. Tuners use it
/// to give each start a fixed budget so the result does not depend on thread scheduling.
pub fn split_budget(total: usize, parts: usize) -> Vec<usize> {
    if parts == 0 {
        return Vec::new();
    }
    let (q, r) = (total / parts, total % parts);
    (0..parts).map(|i| q + usize::from(i < r)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_clones_share_the_flag() {
        let a = CancelToken::new();
        let b = a.clone();
        assert!(!b.is_cancelled());
        a.cancel();
        assert!(b.is_cancelled());
    }

    #[test]
    fn meter_refuses_when_cancelled_or_spent() {
        let token = CancelToken::new();
        let meter = EvaluationMeter::new(RunControl { cancel: Some(&token), ..RunControl::default() });
        assert_eq!(meter.begin(0, 2), Ok(()));
        assert_eq!(meter.begin(2, 2), Err(Refusal::BudgetExhausted));
        token.cancel();
        assert_eq!(meter.begin(0, 2), Err(Refusal::Cancelled));
    }

    #[test]
    fn meter_reports_monotone_counts_and_best() {
        let seen = Mutex::new(Vec::new());
        let sink = |p: &Progress| seen.lock().unwrap().push(*p);
        let meter = EvaluationMeter::new(RunControl { progress: Some(&sink), ..RunControl::default() });
        let phase = Phase::Reference;
        for v in [3.0, 1.0, 2.0] {
            meter.finish(v, phase);
        }
        assert_eq!(meter.evaluations(), 3);
        let seen = seen.into_inner().unwrap();
        let counts: Vec<usize> = seen.iter().map(|p| p.evaluations).collect();
        let best: Vec<f64> = seen.iter().map(|p| p.best_objective).collect();
        assert_eq!(counts, vec![1, 2, 3]);
        assert_eq!(best, vec![3.0, 1.0, 1.0]);
    }

    #[test]
    fn status_combination_prefers_the_worst() {
        use RunStatus::*;
        assert_eq!(Converged.combine(Converged), Converged);
        assert_eq!(Converged.combine(BudgetExhausted), BudgetExhausted);
        assert_eq!(BudgetExhausted.combine(Cancelled), Cancelled);
    }

    #[test]
    fn budget_split_sums_and_is_balanced() {
        assert_eq!(split_budget(200, 3), vec![67, 67, 66]);
        assert_eq!(split_budget(5, 0), Vec::<usize>::new());
        assert_eq!(split_budget(7, 7).iter().sum::<usize>(), 7);
    }
}
