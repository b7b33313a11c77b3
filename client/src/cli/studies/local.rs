//! The local study store: opening it (the default SQLite file or `--store URL`), its errors as
//! CLI errors, and [`Recorder`], which records an in-process tuning as a study with the same
//! journal the server uses (`swarmgear_store::journal`).
//!
//! Recording never costs the tuning: a store that cannot be opened or written is a warning on
//! stderr and the run goes on unrecorded (or partly recorded, and the warning says so).

use std::sync::Arc;
use std::time::Duration;

use swarmgear_store::journal::{self, StudyJournal, Writer};
use swarmgear_store::{NewStudy, Outcome, Store, StoreError};

use super::super::CliError;

/// Longest wait for the journal's last batches and the outcome at the end of a run: a store
/// that stopped taking writes must not hold the command forever.
const FINISH_TIMEOUT: Duration = Duration::from_secs(10);

/// Opens `url`, or the default store.
pub(super) async fn open(url: Option<&str>) -> Result<Arc<dyn Store>, CliError> {
    let url = match url {
        Some(u) => u.to_owned(),
        None => swarmgear_store::default_url().map_err(|e| error("", &e))?,
    };
    swarmgear_store::open(&url).await.map_err(|e| match e {
        StoreError::Invalid(m) => CliError::Usage(format!("--store: {m}")),
        other => store_failed(&url, &other),
    })
}

fn store_failed(url: &str, e: &StoreError) -> CliError {
    CliError::Model { context: format!("study store {url}"), message: e.to_string(), bad_input: false }
}

/// A store error about study `id` as a CLI error: a missing study and a refused request are bad
/// input (exit 2), an unreachable or refusing store internal (exit 1).
pub(super) fn error(id: &str, e: &StoreError) -> CliError {
    match e {
        StoreError::NotFound(_) => CliError::Usage(format!("no study {id}")),
        StoreError::Invalid(m) => CliError::Usage(m.clone()),
        other => {
            CliError::Model { context: "study store".into(), message: other.to_string(), bad_input: false }
        }
    }
}

/// An in-process run being recorded as a study.
#[derive(Debug)]
pub(in crate::cli) struct Recorder {
    /// Runs the journal's writer while the tuner blocks the calling thread.
    rt: tokio::runtime::Runtime,
    store: Arc<dyn Store>,
    id: String,
    journal: Arc<StudyJournal>,
    writer: Writer,
}

/// Prints the warning that a run goes unrecorded.
fn unrecorded(reason: &str) {
    eprintln!("warning: the study store failed ({reason}); this run is not recorded");
}

impl Recorder {
    /// Records `study` as running `stage` with `budget` evaluations in the store `url` (default:
    /// the local SQLite file). `None`, after a warning on stderr, when the store fails.
    pub(in crate::cli) fn begin(
        url: Option<&str>,
        study: NewStudy,
        stage: &str,
        budget: u64,
    ) -> Option<Self> {
        let rt = match tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build() {
            Ok(rt) => rt,
            Err(e) => {
                unrecorded(&format!("no tokio runtime: {e}"));
                return None;
            }
        };
        let id = study.id.clone();
        let begun = rt.block_on(async {
            let store = open(url).await.map_err(|e| e.to_string())?;
            store.create_study(study).await.map_err(|e| e.to_string())?;
            store.mark_running(&id, stage, budget, false).await.map_err(|e| e.to_string())?;
            Ok::<_, String>(store)
        });
        let store = match begun {
            Ok(store) => store,
            Err(reason) => {
                unrecorded(&reason);
                return None;
            }
        };
        let (journal, writer) = {
            let _entered = rt.enter();
            journal::start(Arc::clone(&store), id.clone(), stage.to_owned(), &[])
        };
        Some(Self { rt, store, id, journal, writer })
    }

    /// The journal the tuner records its evaluations into.
    pub(in crate::cli) fn journal(&self) -> &StudyJournal {
        &self.journal
    }

    /// Commits the remaining trials and the outcome; the study's name, or `None` (after a
    /// warning) when the store did not take them in time.
    pub(in crate::cli) fn finish(self, outcome: &Outcome) -> Option<String> {
        let Self { rt, store, id, journal, writer } = self;
        journal.close();
        let done = rt.block_on(async {
            if tokio::time::timeout(FINISH_TIMEOUT, writer.finished()).await.is_err() {
                return Err("the store did not take the last trials in time; some are missing".to_owned());
            }
            match tokio::time::timeout(FINISH_TIMEOUT, store.finish(&id, outcome)).await {
                Ok(Ok(())) => Ok(()),
                Ok(Err(e)) => Err(format!("recording the outcome: {e}")),
                Err(_) => Err("recording the outcome timed out".to_owned()),
            }
        });
        // Do not wait for a writer still retrying against a broken store.
        rt.shutdown_background();
        match done {
            Ok(()) => Some(format!("studies/{id}")),
            Err(reason) => {
                eprintln!("warning: study studies/{id} is incompletely recorded: {reason}");
                None
            }
        }
    }
}
