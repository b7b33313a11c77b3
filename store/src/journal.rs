//! The journal of a running study (the optimizer's `Journal`, kept in a store): the tuner's
//! threads push every evaluation they simulate into a shared buffer, and one writer task takes the
//! buffer every [`FLUSH_INTERVAL`] (or as soon as [`HANDOFF`] trials wait) and appends it to the
//! store in batches (one transaction per at most [`MAX_BATCH`] trials). The trials a resumed study
//! already has answer the tuner's `recorded` questions so it does not simulate them again.
//!
//! While the store is unavailable or refuses writes, the tuner goes on and the trials wait in
//! memory; the writer retries with back-off until the store takes them, so no trial is lost
//! while the process lives, and every committed batch survives a crash.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use crate::{NewTrial, Store, Trial, TrialState};
use std::sync::atomic::{AtomicBool, Ordering};
use swarmgear_optimizer::run_control::{Journal, JournalEntry, Phase};

use tokio::sync::Notify;
use tokio::task::JoinHandle;

/// Most trials in one transaction.
pub const MAX_BATCH: usize = 2048;
/// Longest time a finished evaluation waits before its batch is written.
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(100);
/// Longest wait between retries of a failed write.
const MAX_BACKOFF: Duration = Duration::from_secs(2);

/// Replay key: the scope and the parameters' bits.
type Key = (u32, Vec<u64>);

/// The tuner's side: records into a shared buffer, answers from the replayed trials.
#[derive(Debug)]
pub struct StudyJournal {
    shared: Arc<Shared>,
    /// Each recorded key's objective and how many recorded evaluations it still answers: a run
    /// that evaluates the same parameters twice (a particle pinned at a bound) has both in its
    /// log, so a resumed run replays as many as were recorded and records the rest — a set
    /// would answer a later, unrecorded repeat too and leave it out of the log.
    replay: Mutex<HashMap<Key, (f64, usize)>>,
    /// Whether the log had anything to replay: a fresh study asks per evaluation without a lock.
    replays: bool,
}

/// The buffer between the tuner's threads and the writer. The tuner only pushes (and wakes the
/// writer once per [`HANDOFF`] trials), so recording costs it no wake-up per evaluation.
#[derive(Debug, Default)]
struct Shared {
    pending: Mutex<Vec<NewTrial>>,
    closed: AtomicBool,
    wake: Notify,
}

/// Trials buffered before the tuner wakes the writer early (else it wakes every
/// [`FLUSH_INTERVAL`]).
const HANDOFF: usize = 512;

/// The async side: the writer task.
#[derive(Debug)]
pub struct Writer {
    task: JoinHandle<()>,
}

fn key(scope: u32, params: impl Iterator<Item = f64>) -> Key {
    (scope, params.map(f64::to_bits).collect())
}

/// The phase as a trial records it.
pub fn phase_name(phase: Phase) -> String {
    match phase {
        Phase::Search { start, .. } => format!("search:{start}"),
        Phase::Reference => "reference".to_owned(),
        Phase::Candidate { index, .. } => format!("candidate:{index}"),
        Phase::Gait { gait } => format!("gait:{gait:?}"),
        Phase::MissionFormation => "formation".to_owned(),
    }
}

/// A journal for study `id` replaying `trials` (the study's log so far), and its writer.
pub fn start(
    store: Arc<dyn Store>,
    id: String,
    stage: String,
    trials: &[Trial],
) -> (Arc<StudyJournal>, Writer) {
    let mut replay: HashMap<Key, (f64, usize)> = HashMap::new();
    for t in trials.iter().filter(|t| t.trial.state == TrialState::Complete && t.trial.objective.is_finite())
    {
        replay
            .entry(key(t.trial.scope, t.trial.params.iter().map(|p| p.1)))
            .or_insert((t.trial.objective, 0))
            .1 += 1;
    }
    let shared = Arc::new(Shared::default());
    let replays = !replay.is_empty();
    let journal = Arc::new(StudyJournal { shared: Arc::clone(&shared), replay: Mutex::new(replay), replays });
    let task = tokio::spawn(write_loop(store, id, stage, shared));
    (journal, Writer { task })
}

impl StudyJournal {
    /// Ends recording: the writer flushes what is left and stops.
    pub fn close(&self) {
        self.shared.closed.store(true, Ordering::Release);
        self.shared.wake.notify_one();
    }

    /// Trials the journal can answer without simulating.
    pub fn replayable(&self) -> usize {
        self.replay.lock().unwrap_or_else(PoisonError::into_inner).values().map(|&(_, n)| n).sum()
    }
}

impl Journal for StudyJournal {
    fn recorded(&self, scope: u32, params: &[f64]) -> Option<f64> {
        if !self.replays {
            return None;
        }
        let mut replay = self.replay.lock().unwrap_or_else(PoisonError::into_inner);
        let remaining = replay.get_mut(&key(scope, params.iter().copied()))?;
        if remaining.1 == 0 {
            return None;
        }
        remaining.1 -= 1;
        Some(remaining.0)
    }

    fn record(&self, e: &JournalEntry<'_>) {
        if self.shared.closed.load(Ordering::Acquire) {
            return;
        }
        let trial = NewTrial {
            scope: e.scope,
            phase: phase_name(e.phase),
            params: e.params.iter().map(|&(n, v)| (n.to_owned(), v)).collect(),
            objective: e.objective,
            terms: e.terms.iter().map(|&(n, v)| (n.to_owned(), v)).collect(),
            state: if e.failed { TrialState::Failed } else { TrialState::Complete },
        };
        let mut pending = self.shared.pending.lock().unwrap_or_else(PoisonError::into_inner);
        pending.push(trial);
        if pending.len().is_multiple_of(HANDOFF) {
            self.shared.wake.notify_one();
        }
    }
}

impl Writer {
    /// Waits until every recorded trial is committed (after [`StudyJournal::close`]).
    pub async fn finished(self) {
        if let Err(e) = self.task.await {
            tracing::error!(error = %e, "the study writer task failed");
        }
    }
}

async fn write_loop(store: Arc<dyn Store>, id: String, stage: String, shared: Arc<Shared>) {
    let mut pending: Vec<NewTrial> = Vec::new();
    let mut backoff = Duration::from_millis(50);
    let mut failing = false;
    loop {
        let wait = if failing { backoff } else { FLUSH_INTERVAL };
        // Closing is checked before waiting: its notification may have come before this wait.
        if !shared.closed.load(Ordering::Acquire) {
            let _ = tokio::time::timeout(wait, shared.wake.notified()).await;
        }
        let closed = shared.closed.load(Ordering::Acquire);
        pending.append(&mut shared.pending.lock().unwrap_or_else(PoisonError::into_inner));
        while !pending.is_empty() {
            let n = pending.len().min(MAX_BATCH);
            match store.append_trials(&id, &stage, &pending[..n]).await {
                Ok(_) => {
                    pending.drain(..n);
                    failing = false;
                    backoff = Duration::from_millis(50);
                }
                Err(e) => {
                    tracing::warn!(study = %id, pending = pending.len(), error = %e, "recording trials failed; retrying");
                    if failing {
                        backoff = (backoff * 2).min(MAX_BACKOFF);
                    }
                    failing = true;
                    break;
                }
            }
        }
        if closed
            && pending.is_empty()
            && shared.pending.lock().unwrap_or_else(PoisonError::into_inner).is_empty()
        {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(id: u64, params: &[f64], objective: f64) -> Trial {
        Trial {
            id,
            trial: NewTrial {
                scope: 0,
                phase: "search:0".into(),
                params: params.iter().map(|&v| ("x".to_owned(), v)).collect(),
                objective,
                terms: vec![],
                state: TrialState::Complete,
            },
            created_ms: 0,
        }
    }

    #[tokio::test]
    async fn a_repeated_evaluation_is_replayed_as_often_as_it_was_recorded() {
        let dir = tempfile::tempdir().expect("a directory");
        let url = format!("sqlite://{}", dir.path().join("s.db").display());
        let store = crate::open(&url).await.expect("a store");
        // The log so far: x = 1 twice, x = 2 once.
        let log = [trial(1, &[1.0], 5.0), trial(2, &[2.0], 7.0), trial(3, &[1.0], 5.0)];
        let (journal, _writer) = start(store, "s".into(), "formation".into(), &log);
        assert_eq!(journal.replayable(), 3);
        assert_eq!(journal.recorded(0, &[1.0]), Some(5.0));
        assert_eq!(journal.recorded(0, &[1.0]), Some(5.0));
        // A third x = 1 was not in the log: the run must simulate (and record) it.
        assert_eq!(journal.recorded(0, &[1.0]), None);
        assert_eq!(journal.recorded(1, &[2.0]), None, "another scope");
        assert_eq!(journal.recorded(0, &[2.0]), Some(7.0));
        assert_eq!(journal.recorded(0, &[2.0]), None);
        assert_eq!(journal.replayable(), 0);
    }
}
