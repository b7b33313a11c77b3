//! Durable studies. A *study* is one tuning request (its encoded wire message, kind, labels and
//! seed) with its state, its *trials* (one per objective evaluation, in evaluation order), its
//! *checkpoints* (one per committed batch of trials) and the *operation* that runs it. The
//! [`Store`] trait is the one interface; [`sqlite::SqliteStore`] (embedded default, one writer
//! connection, WAL so readers never block it) and [`postgres::PgStore`] (shared deployments)
//! implement it with the same schema and the same semantics, which `tests/` checks by running one
//! suite against both.
//!
//! Trials are appended in batches (one transaction per batch: the trials, the study's running
//! totals and a checkpoint row), never one transaction per evaluation.
//!
//! Errors are classified for the caller ([`StoreError`]): a store that cannot be reached or is
//! busy is `Unavailable` (retry later; nothing committed is lost), one that refuses the write
//! (full disk, read-only or corrupt file) is `Refused`, and a missing study `NotFound`.

#[macro_use]
mod sql;
mod codec;

pub use codec::now_ms;
pub mod compare;
pub mod journal;
pub mod postgres;
pub mod sqlite;
mod types;

pub use types::*;

use async_trait::async_trait;

/// What can go wrong with a store, classified by what the caller should do.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The store cannot be reached, or is locked or busy: retry later.
    #[error("the study store is unavailable: {0}")]
    Unavailable(String),
    /// The store refuses the operation (disk full, read-only, corrupt, schema too new).
    #[error("the study store refused the operation: {0}")]
    Refused(String),
    /// No such study.
    #[error("no study {0}")]
    NotFound(String),
    /// The request is not valid for the store (a bad page token, a running study to delete).
    #[error("{0}")]
    Invalid(String),
}

/// The default store: the SQLite file `studies.db` in `$SWARMGEAR_HOME`, else
/// `$XDG_DATA_HOME/swarmgear`, else `$HOME/.local/share/swarmgear` (the directory is created).
pub fn default_url() -> Result<String, StoreError> {
    let env = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(std::path::PathBuf::from);
    let dir = env("SWARMGEAR_HOME")
        .or_else(|| env("XDG_DATA_HOME").map(|d| d.join("swarmgear")))
        .or_else(|| env("HOME").map(|h| h.join(".local/share/swarmgear")))
        .ok_or_else(|| {
            StoreError::Invalid(
                "no default study store: set SWARMGEAR_HOME or HOME, or pass a store URL".into(),
            )
        })?;
    std::fs::create_dir_all(&dir).map_err(|e| {
        StoreError::Refused(format!("cannot create the study directory {}: {e}", dir.display()))
    })?;
    Ok(format!("sqlite://{}", dir.join("studies.db").display()))
}

/// The google.rpc.Code a cancelled study's error carries.
pub const CANCELLED: i32 = 1;

/// Classifies a migration failure: the database's errors by the backend's `classify`, a
/// schema this build does not know as `Refused`.
pub(crate) fn migrate_error(
    e: sqlx::migrate::MigrateError,
    classify: impl Fn(sqlx::Error) -> StoreError,
) -> StoreError {
    use sqlx::migrate::MigrateError;
    match e {
        MigrateError::Execute(e) | MigrateError::ExecuteMigration(e, _) => classify(e),
        MigrateError::VersionMissing(v) => StoreError::Refused(format!(
            "the store's schema has migration {v}, which this build does not know (a newer version wrote it)"
        )),
        other => StoreError::Refused(format!("the store's schema cannot be brought up to date: {other}")),
    }
}

/// A store URL's backend.
pub async fn open(url: &str) -> Result<std::sync::Arc<dyn Store>, StoreError> {
    if url.starts_with("sqlite:") {
        Ok(std::sync::Arc::new(sqlite::SqliteStore::open(url).await?))
    } else if url.starts_with("postgres:") || url.starts_with("postgresql:") {
        Ok(std::sync::Arc::new(postgres::PgStore::open(url).await?))
    } else {
        Err(StoreError::Invalid(format!(
            "unknown store URL {url:?}: use sqlite://PATH or postgres://USER@HOST:PORT/DB"
        )))
    }
}

/// The one interface to a study store. Every method is one transaction.
#[async_trait]
pub trait Store: Send + Sync + std::fmt::Debug {
    /// Which backend, for logs: "sqlite" or "postgres".
    fn backend(&self) -> &'static str;

    /// Records a new study in state `Queued`. When `study.request_id` is non-empty and a study
    /// with that request id exists, returns the existing one with `created == false` and writes
    /// nothing (a retried start is idempotent).
    async fn create_study(&self, study: NewStudy) -> Result<Created, StoreError>;

    /// One study (without its trials).
    async fn get_study(&self, id: &str) -> Result<Study, StoreError>;

    /// The encoded request a study was started with.
    async fn study_request(&self, id: &str) -> Result<Vec<u8>, StoreError>;

    /// Studies, newest first (by creation time, then id), matching `filter`, one page.
    async fn list_studies(&self, filter: &StudyFilter, page: &PageRequest)
    -> Result<Page<Study>, StoreError>;

    /// Deletes a study with its trials, checkpoints and operation. Refuses (`Invalid`) a study
    /// that is queued or running.
    async fn delete_study(&self, id: &str) -> Result<(), StoreError>;

    /// Marks a study running (stage, predicted budget) — at start and at every resume (which
    /// also increments `resumed` when `resume` is true).
    async fn mark_running(&self, id: &str, stage: &str, budget: u64, resume: bool) -> Result<(), StoreError>;

    /// Appends a batch of trials (ids continue the study's log: the first gets
    /// `study.evaluations + 1`), updates the study's evaluation count, best objective and stage,
    /// and writes one checkpoint row — in one transaction.
    async fn append_trials(
        &self,
        id: &str,
        stage: &str,
        trials: &[NewTrial],
    ) -> Result<Checkpoint, StoreError>;

    /// Every trial of a study in id order (what a resumed run replays).
    async fn all_trials(&self, id: &str) -> Result<Vec<Trial>, StoreError>;

    /// The `(id, objective)` of every trial after trial `after` (0: all), in id order: the one
    /// column a long log's overview needs, without decoding its parameters.
    async fn trial_objectives(&self, id: &str, after: u64) -> Result<Vec<(u64, f64)>, StoreError>;

    /// The trials of a study with these ids (ids it does not have are left out), in id order.
    async fn trials_by_id(&self, id: &str, ids: &[u64]) -> Result<Vec<Trial>, StoreError>;

    /// A study's trials matching `filter`, one page, with the total matching count.
    async fn list_trials(
        &self,
        id: &str,
        filter: &TrialFilter,
        page: &PageRequest,
    ) -> Result<TrialPage, StoreError>;

    /// The study's best trial (lowest finite objective, ties by id), if any.
    async fn best_trial(&self, id: &str) -> Result<Option<Trial>, StoreError>;

    /// The evaluations at which the best objective improved, in order, the last `limit`.
    async fn convergence(&self, id: &str, limit: usize) -> Result<Vec<ConvergencePoint>, StoreError>;

    /// Ends a study: its final state, and the encoded response or the error.
    async fn finish(&self, id: &str, outcome: &Outcome) -> Result<(), StoreError>;

    /// The encoded response of a succeeded study.
    async fn study_result(&self, id: &str) -> Result<Option<Vec<u8>>, StoreError>;

    /// Studies a restarted server must resume: queued or running, oldest first.
    async fn unfinished(&self) -> Result<Vec<Study>, StoreError>;

    /// Asks for a study's cancellation (a durable flag its runner, on any replica, polls).
    async fn request_cancel(&self, id: &str) -> Result<(), StoreError>;

    /// Whether cancellation was asked for.
    async fn cancel_requested(&self, id: &str) -> Result<bool, StoreError>;

    /// Checks the store answers (a trivial query).
    async fn ping(&self) -> Result<(), StoreError>;
}
