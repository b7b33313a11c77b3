//! The journal of a running study (the optimizer's `Journal`, kept in a store): every evaluation the tuner simulates goes over a channel to
//! one writer task that appends them to the store in batches (one transaction per batch, at most
//! [`MAX_BATCH`] trials or [`FLUSH_INTERVAL`] apart), and the trials a resumed study already has
//! answer the tuner's `recorded` questions so it does not simulate them again.
//!
//! While the store is unavailable or refuses writes, the tuner goes on and the trials wait in
//! memory; the writer retries with back-off until the store takes them, so no trial is lost
//! while the process lives, and every committed batch survives a crash.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use crate::{NewTrial, Store, Trial, TrialState};
use swarmgear_optimizer::run_control::{Journal, JournalEntry, Phase};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tokio::time::Instant;

/// Most trials in one transaction.
pub const MAX_BATCH: usize = 2048;
/// Longest time a finished evaluation waits before its batch is written.
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(100);
/// Longest wait between retries of a failed write.
const MAX_BACKOFF: Duration = Duration::from_secs(2);

/// Replay key: the scope and the parameters' bits.
type Key = (u32, Vec<u64>);

/// The tuner's side: records into the channel, answers from the replayed trials.
#[derive(Debug)]
pub struct StudyJournal {
    tx: Mutex<Option<mpsc::UnboundedSender<NewTrial>>>,
    replay: HashMap<Key, f64>,
}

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
    }
}

/// A journal for study `id` replaying `trials` (the study's log so far), and its writer.
pub fn start(
    store: Arc<dyn Store>,
    id: String,
    stage: String,
    trials: &[Trial],
) -> (Arc<StudyJournal>, Writer) {
    let replay = trials
        .iter()
        .filter(|t| t.trial.state == TrialState::Complete && t.trial.objective.is_finite())
        .map(|t| (key(t.trial.scope, t.trial.params.iter().map(|p| p.1)), t.trial.objective))
        .collect();
    let (tx, rx) = mpsc::unbounded_channel();
    let journal = Arc::new(StudyJournal { tx: Mutex::new(Some(tx)), replay });
    let task = tokio::spawn(write_loop(store, id, stage, rx));
    (journal, Writer { task })
}

impl StudyJournal {
    /// Ends recording: the writer flushes what is left and stops.
    pub fn close(&self) {
        self.tx.lock().unwrap_or_else(PoisonError::into_inner).take();
    }

    /// Trials the journal can answer without simulating.
    pub fn replayable(&self) -> usize {
        self.replay.len()
    }
}

impl Journal for StudyJournal {
    fn recorded(&self, scope: u32, params: &[f64]) -> Option<f64> {
        if self.replay.is_empty() {
            return None;
        }
        self.replay.get(&key(scope, params.iter().copied())).copied()
    }

    fn record(&self, e: &JournalEntry<'_>) {
        let trial = NewTrial {
            scope: e.scope,
            phase: phase_name(e.phase),
            params: e.params.iter().map(|&(n, v)| (n.to_owned(), v)).collect(),
            objective: e.objective,
            terms: e.terms.iter().map(|&(n, v)| (n.to_owned(), v)).collect(),
            state: if e.failed { TrialState::Failed } else { TrialState::Complete },
        };
        if let Some(tx) = self.tx.lock().unwrap_or_else(PoisonError::into_inner).as_ref() {
            // The receiver lives until every sender is gone: a send cannot fail while open.
            let _ = tx.send(trial);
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

async fn write_loop(
    store: Arc<dyn Store>,
    id: String,
    stage: String,
    mut rx: mpsc::UnboundedReceiver<NewTrial>,
) {
    let mut pending: Vec<NewTrial> = Vec::new();
    let mut open = true;
    let mut backoff = Duration::from_millis(50);
    loop {
        if open && pending.is_empty() {
            match rx.recv().await {
                Some(t) => pending.push(t),
                None => open = false,
            }
        }
        if open {
            let deadline = Instant::now() + FLUSH_INTERVAL;
            while pending.len() < MAX_BATCH {
                match tokio::time::timeout_at(deadline, rx.recv()).await {
                    Ok(Some(t)) => pending.push(t),
                    Ok(None) => {
                        open = false;
                        break;
                    }
                    Err(_) => break,
                }
            }
        }
        if pending.is_empty() {
            if open {
                continue;
            }
            return;
        }
        let n = pending.len().min(MAX_BATCH);
        match store.append_trials(&id, &stage, &pending[..n]).await {
            Ok(_) => {
                pending.drain(..n);
                backoff = Duration::from_millis(50);
            }
            Err(e) => {
                tracing::warn!(study = %id, pending = pending.len(), error = %e, "recording trials failed; retrying");
                // Keep collecting while waiting, so the channel does not grow unseen.
                let until = Instant::now() + backoff;
                while open {
                    match tokio::time::timeout_at(until, rx.recv()).await {
                        Ok(Some(t)) => pending.push(t),
                        Ok(None) => open = false,
                        Err(_) => break,
                    }
                }
                if !open {
                    tokio::time::sleep_until(until).await;
                }
                backoff = (backoff * 2).min(MAX_BACKOFF);
            }
        }
    }
}
