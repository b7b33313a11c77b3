//! Studies: every tuning as a durable record. [`Studies`] starts a `CreateStudyRequest` as an
//! operation (recorded first, then admitted by its predicted cost like any call, then run on the
//! blocking pool with a journal that writes its trials in batches), answers the operations'
//! state from the store overlaid with live progress, cancels, and on start-up resumes every
//! study the store holds as queued or running: the journal replays its committed trials, so the
//! deterministic tuner continues from its last checkpoint to exactly the result of an
//! uninterrupted run.
//!
//! Alone, one server process owns the studies of its store. As a replica of a shared
//! PostgreSQL store (`--workers K`, [`crate::cluster`]) it plans a study's work units instead of
//! running it, and answers Get/Wait/Cancel from the store, whichever replica runs the units.

pub mod spec;
pub mod wire;

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use prost::Message;
use swarmgear_proto::google::longrunning::Operation;
use swarmgear_proto::v1;
use swarmgear_store::journal as recorder;
use swarmgear_store::{NewStudy, Outcome, Store, StoreError, Study, StudyError};
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;
use tonic::{Code, Status};

use crate::cluster::Cluster;
use crate::jobs::{JobContext, JobLimiter, run_blocking};
use crate::limits::Limits;
use crate::service::invalid;
use spec::Prepared;
use wire::Progress;

/// Longest idempotency key, characters.
pub const MAX_REQUEST_ID_LEN: usize = 128;
/// Longest display name, characters.
pub const MAX_DISPLAY_NAME_LEN: usize = 256;
/// Most labels on a study.
pub const MAX_LABELS: usize = 32;
/// Longest label key or value, characters.
pub const MAX_LABEL_LEN: usize = 128;

/// The studies of one store, and the ones running in this process.
#[derive(Debug, Clone)]
pub struct Studies {
    store: Arc<dyn Store>,
    jobs: JobLimiter,
    limits: Limits,
    live: Arc<Mutex<HashMap<String, Live>>>,
    /// The shared queue, when this server is one replica of several.
    cluster: Option<Cluster>,
}

/// A study running (or waiting for admission) in this process.
#[derive(Debug, Clone)]
struct Live {
    /// Cancelled by CancelOperation.
    cancel: CancellationToken,
    /// Progress, and `done` once the outcome is known (the store may still be catching up).
    progress: watch::Sender<LiveState>,
}

#[derive(Debug, Clone, Default)]
struct LiveState {
    progress: Progress,
    /// The outcome, once known; kept until the store has it.
    outcome: Option<Outcome>,
}

/// A store error as the status a client sees.
pub fn store_status(e: &StoreError) -> Status {
    let message = crate::status::cap_message(&e.to_string());
    match e {
        StoreError::Unavailable(_) => Status::unavailable(message),
        StoreError::Refused(_) => Status::failed_precondition(message),
        StoreError::NotFound(_) => Status::not_found(message),
        StoreError::Invalid(_) => Status::invalid_argument(message),
    }
}

fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

/// Checks a start's idempotency key, name and labels.
fn check_meta(r: &v1::CreateStudyRequest) -> Result<(), Status> {
    let too_long = |field: &str, max: usize| invalid(field, &format!("is longer than {max} characters"));
    if r.request_id.chars().count() > MAX_REQUEST_ID_LEN {
        return Err(too_long("request_id", MAX_REQUEST_ID_LEN));
    }
    if r.display_name.chars().count() > MAX_DISPLAY_NAME_LEN {
        return Err(too_long("display_name", MAX_DISPLAY_NAME_LEN));
    }
    if r.labels.len() > MAX_LABELS {
        return Err(invalid("labels", &format!("has {} labels, at most {MAX_LABELS}", r.labels.len())));
    }
    for (k, v) in &r.labels {
        if k.is_empty() || k.chars().count() > MAX_LABEL_LEN || v.chars().count() > MAX_LABEL_LEN {
            return Err(invalid(
                &format!("labels[{k:?}]"),
                &format!("keys must be 1 to {MAX_LABEL_LEN} characters and values at most {MAX_LABEL_LEN}"),
            ));
        }
    }
    Ok(())
}

impl Studies {
    /// The studies of `store`, run through `jobs` under `limits`.
    pub fn new(store: Arc<dyn Store>, jobs: JobLimiter, limits: Limits) -> Self {
        Self { store, jobs, limits, live: Arc::new(Mutex::new(HashMap::new())), cluster: None }
    }

    /// Runs studies as work units on the shared queue rather than in this process.
    #[must_use]
    pub fn with_cluster(mut self, cluster: Cluster) -> Self {
        self.cluster = Some(cluster);
        self
    }

    /// The store.
    pub fn store(&self) -> &Arc<dyn Store> {
        &self.store
    }

    fn live(&self, id: &str) -> Option<Live> {
        self.live.lock().unwrap_or_else(PoisonError::into_inner).get(id).cloned()
    }

    /// Records and starts a study; its operation (the existing one for a known request id).
    pub async fn create(&self, request: &v1::CreateStudyRequest) -> Result<Operation, Status> {
        check_meta(request)?;
        let prepared = spec::prepare(request.spec.as_ref(), &self.limits)?;
        let new = NewStudy {
            id: uuid::Uuid::now_v7().simple().to_string(),
            request_id: request.request_id.clone(),
            display_name: request.display_name.clone(),
            kind: prepared.kind,
            labels: request.labels.clone().into_iter().collect::<BTreeMap<_, _>>(),
            seed: prepared.seed,
            request: request.encode_to_vec(),
        };
        let created = self.store.create_study(new).await.map_err(|e| store_status(&e))?;
        if created.created {
            tracing::info!(study = %created.study.id, kind = created.study.kind.as_str(), "study created");
            match &self.cluster {
                // A plan that fails (the store went away) leaves the study queued: any
                // replica's reconciler plans it within a lease.
                Some(cluster) => {
                    if let Err(e) = cluster.plan(&created.study.id, &prepared).await {
                        tracing::warn!(study = %created.study.id, error = %e, "planning the study failed; it stays queued");
                    }
                }
                None => self.spawn(created.study.clone(), prepared, false),
            }
        }
        self.operation(&created.study.id).await
    }

    /// Resumes every study the store holds as queued or running (at start-up). A study whose
    /// request this server can no longer run (tighter limits) fails with the reason. A replica
    /// reconciles the shared queue instead (see [`Cluster::reconcile`]).
    pub async fn resume_unfinished(&self) -> Result<usize, StoreError> {
        if let Some(cluster) = &self.cluster {
            return cluster.reconcile().await;
        }
        let studies = self.store.unfinished().await?;
        let count = studies.len();
        for study in studies {
            let bytes = self.store.study_request(&study.id).await?;
            let prepared = v1::CreateStudyRequest::decode(bytes.as_slice())
                .map_err(|e| Status::internal(format!("the stored request does not decode: {e}")))
                .and_then(|r| spec::prepare(r.spec.as_ref(), &self.limits));
            match prepared {
                Ok(p) => {
                    tracing::info!(study = %study.id, evaluations = study.evaluations, "resuming study");
                    self.spawn(study, p, true);
                }
                Err(status) => self.store.finish(&study.id, &outcome_of(Err(&status))).await?,
            }
        }
        Ok(count)
    }

    /// Runs a recorded study in the background.
    fn spawn(&self, study: Study, prepared: Prepared, resume: bool) {
        let budget = prepared.estimate.evaluations.max(0.0) as u64;
        let initial = LiveState {
            progress: Progress {
                evaluations: study.evaluations,
                budget,
                best: study.best_objective,
                stage: prepared.work.stage().to_owned(),
            },
            outcome: None,
        };
        let live = Live { cancel: CancellationToken::new(), progress: watch::channel(initial).0 };
        self.live.lock().unwrap_or_else(PoisonError::into_inner).insert(study.id.clone(), live.clone());
        let this = self.clone();
        tokio::spawn(async move {
            let id = study.id.clone();
            let outcome = this.run(&study, prepared, budget, resume, &live).await;
            match outcome {
                Some(outcome) => {
                    live.progress.send_modify(|s| s.outcome = Some(outcome.clone()));
                    this.finish_durably(&id, &outcome).await;
                }
                // The server is shutting down: the study stays unfinished, to be resumed.
                None => {
                    tracing::info!(study = %id, "study interrupted by shutdown; it resumes at the next start")
                }
            }
            this.live.lock().unwrap_or_else(PoisonError::into_inner).remove(&id);
        });
    }

    /// Admits and runs a study; its outcome, or `None` when the server shut down under it.
    async fn run(
        &self,
        study: &Study,
        prepared: Prepared,
        budget: u64,
        resume: bool,
        live: &Live,
    ) -> Option<Outcome> {
        let ctx = self.jobs.operation_context();
        // A client's CancelOperation reaches the job through the context's token.
        let client_cancel = live.cancel.clone();
        let token = ctx.token.clone();
        let forward = tokio::spawn(async move {
            client_cancel.cancelled().await;
            token.cancel();
        });
        let outcome = self.admitted_run(study, prepared, budget, resume, live, ctx.clone()).await;
        forward.abort();
        match outcome {
            Err(status)
                if status.code() == Code::Cancelled && !live.cancel.is_cancelled() && ctx.is_shutdown() =>
            {
                None
            }
            other => Some(outcome_of(other.as_ref().map(Message::encode_to_vec))),
        }
    }

    async fn admitted_run(
        &self,
        study: &Study,
        prepared: Prepared,
        budget: u64,
        resume: bool,
        live: &Live,
        ctx: JobContext,
    ) -> Result<prost_types::Any, Status> {
        let permit = self.jobs.admit(&prepared.estimate, &ctx).await?;
        let stage = prepared.work.stage();
        self.retry("mark running", || self.store.mark_running(&study.id, stage, budget, resume)).await?;
        let trials = if resume {
            self.retry("read trials", || self.store.all_trials(&study.id)).await?
        } else {
            Vec::new()
        };
        let (journal, writer) =
            recorder::start(Arc::clone(&self.store), study.id.clone(), stage.to_owned(), &trials);
        if resume {
            tracing::info!(study = %study.id, replayable = journal.replayable(), "replaying the study's checkpoint");
        }
        let sender = live.progress.clone();
        let job_journal = Arc::clone(&journal);
        let work = prepared.work;
        let result = run_blocking(ctx, permit, move |cancel| {
            let progress = |p: v1::Progress| {
                sender.send_modify(|s| {
                    s.progress.evaluations = p.evaluations_done;
                    s.progress.best = p.best_objective.is_finite().then_some(p.best_objective);
                    p.stage.clone_into(&mut s.progress.stage);
                });
            };
            let journal: &dyn swarmgear_optimizer::run_control::Journal = &*job_journal;
            work.run(cancel, Some(journal), budget, &progress)
        })
        .await;
        journal.close();
        writer.finished().await;
        result
    }

    /// Retries a store call while the store is unavailable (with back-off, until the server
    /// shuts down); other errors are returned as statuses.
    async fn retry<T, F, Fut>(&self, what: &str, mut call: F) -> Result<T, Status>
    where
        F: FnMut() -> Fut,
        Fut: std::future::Future<Output = Result<T, StoreError>>,
    {
        let mut backoff = Duration::from_millis(100);
        loop {
            match call().await {
                Ok(v) => return Ok(v),
                Err(StoreError::Unavailable(e)) => {
                    tracing::warn!(error = %e, "{what}: the study store is unavailable; retrying");
                    if self.jobs.is_shutting_down() {
                        return Err(Status::cancelled("the server is shutting down"));
                    }
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(Duration::from_secs(2));
                }
                Err(e) => return Err(store_status(&e)),
            }
        }
    }

    /// Writes a study's outcome, retrying while the store is away (the outcome stays visible
    /// from memory meanwhile).
    async fn finish_durably(&self, id: &str, outcome: &Outcome) {
        let mut backoff = Duration::from_millis(100);
        loop {
            match self.store.finish(id, outcome).await {
                Ok(()) => return,
                Err(e) => {
                    tracing::warn!(study = %id, error = %e, "recording the study's outcome failed; retrying");
                    if self.jobs.is_shutting_down() {
                        return;
                    }
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(Duration::from_secs(5));
                }
            }
        }
    }

    /// Records a unary or streaming tuning call as a study, running (the call runs it itself).
    /// A store that fails here only costs the record: the call goes on unrecorded, with a
    /// warning in the log.
    pub async fn begin_call(
        &self,
        spec: v1::create_study_request::Spec,
        kind: swarmgear_store::StudyKind,
        seed: u64,
        stage: &str,
        budget: u64,
    ) -> Option<CallRecord> {
        let request = v1::CreateStudyRequest { spec: Some(spec), ..Default::default() };
        let new = NewStudy {
            id: uuid::Uuid::now_v7().simple().to_string(),
            request_id: String::new(),
            display_name: String::new(),
            kind,
            labels: BTreeMap::new(),
            seed,
            request: request.encode_to_vec(),
        };
        let id = new.id.clone();
        let begun = async {
            self.store.create_study(new).await?;
            self.store.mark_running(&id, stage, budget, false).await
        };
        if let Err(e) = begun.await {
            tracing::warn!(error = %e, "the study store failed: this call is not recorded");
            return None;
        }
        let (journal, writer) = recorder::start(Arc::clone(&self.store), id.clone(), stage.to_owned(), &[]);
        Some(CallRecord { studies: self.clone(), id, journal, writer })
    }

    /// A study's operation as the store and, while it runs here, its live progress give it.
    pub async fn operation(&self, id: &str) -> Result<Operation, Status> {
        let stored = self.store.get_study(id).await.map_err(|e| store_status(&e))?;
        let (study, live, applied) = self.overlay(id, stored);
        let result = match applied {
            Some(result) => result,
            None if study.state == swarmgear_store::StudyState::Succeeded => {
                self.store.study_result(id).await.map_err(|e| store_status(&e))?
            }
            None => None,
        };
        wire::operation(&study, live.as_ref().map(|l| &l.progress), result)
    }

    /// A study as the store has it, with an outcome already published here but not yet durable
    /// applied (as [`Studies::operation`] answers): a client that saw its operation end reads the
    /// study's final state too, not RUNNING until the store catches up.
    pub async fn study(&self, id: &str) -> Result<Study, Status> {
        let stored = self.store.get_study(id).await.map_err(|e| store_status(&e))?;
        Ok(self.overlay(id, stored).0)
    }

    /// `study` from the store with the live state of its run here, and an outcome that is done
    /// here but not yet in the store applied to it (then also the result that outcome carries).
    fn overlay(&self, id: &str, mut study: Study) -> (Study, Option<LiveState>, Option<Option<Vec<u8>>>) {
        let live = self.live(id).map(|l| l.progress.borrow().clone());
        let applied = match &live {
            Some(LiveState { outcome: Some(outcome), .. }) if !study.state.is_done() => {
                Some(apply_outcome(&mut study, outcome))
            }
            _ => None,
        };
        (study, live, applied)
    }

    /// Asks for a study's cancellation: at once when it runs here, and durably in the store.
    pub async fn cancel(&self, id: &str) -> Result<(), Status> {
        let study = self.store.get_study(id).await.map_err(|e| store_status(&e))?;
        if study.state.is_done() {
            return Ok(());
        }
        self.store.request_cancel(id).await.map_err(|e| store_status(&e))?;
        if let Some(live) = self.live(id) {
            live.cancel.cancel();
        }
        Ok(())
    }

    /// Waits until the study is done or `timeout` passes; its operation then.
    pub async fn wait(&self, id: &str, timeout: Duration) -> Result<Operation, Status> {
        let deadline = tokio::time::Instant::now() + timeout;
        if let Some(live) = self.live(id) {
            let mut rx = live.progress.subscribe();
            let _ = tokio::time::timeout_at(deadline, rx.wait_for(|s| s.outcome.is_some())).await;
            return self.operation(id).await;
        }
        loop {
            let op = self.operation(id).await?;
            if op.done || tokio::time::Instant::now() >= deadline {
                return Ok(op);
            }
            tokio::time::sleep_until(
                (tokio::time::Instant::now() + Duration::from_millis(250)).min(deadline),
            )
            .await;
        }
    }

    /// Deletes a finished study; a queued or running one is FAILED_PRECONDITION.
    pub async fn delete(&self, id: &str) -> Result<(), Status> {
        // A study whose outcome is already published (what a client's Wait saw) is still live
        // until its outcome is durable: wait that moment out rather than refuse the delete.
        let finishing = |this: &Self| this.live(id).is_some_and(|l| l.progress.borrow().outcome.is_some());
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        while finishing(self) && tokio::time::Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let study = self.store.get_study(id).await.map_err(|e| store_status(&e))?;
        if !study.state.is_done() || self.live(id).is_some() {
            return Err(Status::failed_precondition(format!(
                "study {id} is {}: cancel it and wait for it to end before deleting it",
                study.state.as_str()
            )));
        }
        self.store.delete_study(id).await.map_err(|e| store_status(&e))
    }
}

/// A call being recorded as a study (see [`Studies::begin_call`]).
#[derive(Debug)]
pub struct CallRecord {
    studies: Studies,
    id: String,
    journal: Arc<recorder::StudyJournal>,
    writer: recorder::Writer,
}

impl CallRecord {
    /// The journal the call's tuner records into.
    pub fn journal(&self) -> Arc<recorder::StudyJournal> {
        Arc::clone(&self.journal)
    }

    /// The study's name (`studies/{id}`).
    pub fn study_name(&self) -> String {
        wire::study_name(&self.id)
    }

    /// Waits for the call's trials to be committed and records its outcome (`response` packed
    /// under its message name).
    pub async fn finish<M: Message>(self, name: &str, outcome: Result<&M, &Status>) {
        self.journal.close();
        self.writer.finished().await;
        let outcome = outcome_of(outcome.map(|m| spec::pack(name, m).encode_to_vec()));
        self.studies.finish_durably(&self.id, &outcome).await;
    }
}

/// A study's outcome from its encoded response or its error status: CANCELLED is a cancellation,
/// any other status a failure with its code and message.
pub(crate) fn outcome_of(result: Result<Vec<u8>, &Status>) -> Outcome {
    match result {
        Ok(bytes) => Outcome::Succeeded(bytes),
        Err(s) if s.code() == Code::Cancelled => Outcome::Cancelled(s.message().to_owned()),
        Err(s) => Outcome::Failed(StudyError { code: s.code() as i32, message: s.message().to_owned() }),
    }
}

/// `study` as it is once `outcome` is recorded; the encoded result when it succeeded.
fn apply_outcome(study: &mut Study, outcome: &Outcome) -> Option<Vec<u8>> {
    study.updated_ms = now_ms();
    match outcome {
        Outcome::Succeeded(bytes) => {
            study.state = swarmgear_store::StudyState::Succeeded;
            Some(bytes.clone())
        }
        Outcome::Failed(e) => {
            study.state = swarmgear_store::StudyState::Failed;
            study.error = Some(e.clone());
            None
        }
        Outcome::Cancelled(message) => {
            study.state = swarmgear_store::StudyState::Cancelled;
            study.error = Some(StudyError { code: Code::Cancelled as i32, message: message.clone() });
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_study_whose_outcome_is_not_yet_durable_reads_as_finished() {
        let dir = std::env::temp_dir().join(format!("swarmgear-studies-{}", uuid::Uuid::now_v7().simple()));
        std::fs::create_dir_all(&dir).expect("a temporary directory");
        let url = format!("sqlite://{}", dir.join("studies.db").display());
        let store = swarmgear_store::open(&url).await.expect("a SQLite store");
        let studies = Studies::new(store, JobLimiter::new(1, CancellationToken::new()), Limits::default());
        let new = NewStudy {
            id: "s1".to_owned(),
            request_id: String::new(),
            display_name: String::new(),
            kind: swarmgear_store::StudyKind::Formation,
            labels: BTreeMap::new(),
            seed: 1,
            request: Vec::new(),
        };
        studies.store.create_study(new).await.expect("created");
        studies.store.mark_running("s1", "formation", 10, false).await.expect("running");
        let running = swarmgear_store::StudyState::Running;
        assert_eq!(studies.study("s1").await.expect("read").state, running);
        // The run's task has published its outcome (what Wait answers) but not yet written it.
        let live =
            Live { cancel: CancellationToken::new(), progress: watch::channel(LiveState::default()).0 };
        live.progress.send_modify(|s| s.outcome = Some(Outcome::Cancelled("cancelled by the client".into())));
        studies.live.lock().unwrap_or_else(PoisonError::into_inner).insert("s1".to_owned(), live);
        let seen = studies.study("s1").await.expect("read");
        assert_eq!(seen.state, swarmgear_store::StudyState::Cancelled);
        assert_eq!(seen.error.map(|e| e.code), Some(Code::Cancelled as i32));
        assert_eq!(studies.store.get_study("s1").await.expect("read").state, running, "the store lags");
        std::fs::remove_dir_all(&dir).ok();
    }
}
