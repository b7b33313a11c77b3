//! Scale-out: stateless replicas (`swarmgear-server --store postgres://… --workers K`) share
//! the studies of one PostgreSQL database through graphile_worker's job queue.
//!
//! A study splits into *work units* (`units.rs`): a sweep into one unit per candidate, any other
//! study into one unit (the whole tuning). Whichever replica accepts `CreateStudy` records the
//! study and plans its units (rows in `study_units` and one queue job each, in one transaction);
//! every replica's K workers claim jobs (`FOR UPDATE SKIP LOCKED`, woken by LISTEN/NOTIFY). A
//! unit's attempt takes a fencing token (the unit's claim count), runs the unit with the study's
//! journal (trials appended to the study, a re-run replaying the ones already committed), and
//! records its outcome only while its token is the latest. The transaction that records a
//! study's last outcome queues the study's *reduce* job, which combines the outcomes in unit
//! index order (a sweep is ranked exactly as in one process) and finishes the study.
//!
//! Leases are graphile_worker's worker heartbeats: a replica that stops heartbeating for one
//! lease (killed, frozen, cut off) is swept by any other replica and its jobs run again; its
//! attempts, if they ever come back, are fenced out. Cancellation is the study's durable flag,
//! which every running unit polls four times per lease.

pub mod units;

use std::sync::Arc;
use std::time::{Duration, Instant};

use graphile_worker::{IntoTaskHandlerResult, TaskHandler, WorkerContext, WorkerOptions};
use prost::Message;
use serde::{Deserialize, Serialize};
use swarmgear_optimizer::formation::FormationResult;
use swarmgear_proto::v1;
use swarmgear_store::journal as recorder;
use swarmgear_store::postgres::PgStore;
use swarmgear_store::{Outcome, Store, StoreError, StudyError, StudyState};
use tokio_util::sync::CancellationToken;
use tonic::{Code, Status};

use crate::jobs::{JobLimiter, run_blocking};
use crate::limits::Limits;
use crate::studies::spec::{self, Prepared, Work};
use units::{Recorded, UnitOutcome, UnitRow, Units};

/// How a replica takes part in the shared queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClusterConfig {
    /// Units this replica runs at once; 0 serves the API and plans studies but runs no unit.
    pub workers: usize,
    /// How long a replica may go without a heartbeat before its units are given to others.
    pub lease: Duration,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        Self { workers: 2, lease: Duration::from_secs(10) }
    }
}

/// Why the cluster could not start.
#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    /// The replicas share studies through PostgreSQL only.
    #[error("--workers needs a postgres:// study store (the replicas share studies through it), not {0}")]
    NotPostgres(String),
    /// A lease too short to heartbeat within.
    #[error("the lease must be at least 1 s, not {0:?}")]
    Lease(Duration),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The queue could not be set up (its schema, its pool).
    #[error("the job queue: {0}")]
    Queue(String),
}

/// This replica's part of the shared queue: plans studies, runs units, reduces studies.
#[derive(Debug, Clone)]
pub struct Cluster {
    units: Units,
    store: Arc<dyn Store>,
    jobs: JobLimiter,
    limits: Limits,
    lease: Duration,
}

/// What a study's unit runs.
enum UnitKind {
    /// The whole study (index 0).
    Whole,
    /// Candidate `i` of a sweep.
    Candidate(usize),
}

/// How many units a prepared study splits into.
pub fn unit_count(prepared: &Prepared) -> u32 {
    match &prepared.work {
        Work::Formation(call) => {
            call.sweep.as_ref().map_or(1, |s| u32::try_from(s.candidates.len()).unwrap_or(u32::MAX))
        }
        _ => 1,
    }
}

impl Cluster {
    /// Joins the queue in `store`'s database: sets up the queue's schema, starts this replica's
    /// workers (none with `config.workers == 0`) and the reconciler, all stopping when
    /// `shutdown` fires (running units get `grace` to finish, then return to the queue).
    pub async fn start(
        url: &str,
        store: &PgStore,
        jobs: JobLimiter,
        limits: Limits,
        config: ClusterConfig,
        shutdown: CancellationToken,
        grace: Duration,
    ) -> Result<Self, ClusterError> {
        if config.lease < Duration::from_secs(1) {
            return Err(ClusterError::Lease(config.lease));
        }
        let cluster = Self {
            units: Units::new(store.pool().clone(), store.location().to_owned()),
            // A clone of the store shares its pool.
            store: Arc::new(store.clone()),
            jobs,
            limits,
            lease: config.lease,
        };
        // The queue's own pool: its claims and heartbeats never wait behind the store's writes.
        let pool = sqlx::postgres::PgPoolOptions::new()
            .max_connections(u32::try_from(config.workers).unwrap_or(64).saturating_add(4))
            .acquire_timeout(Duration::from_secs(5))
            .connect(url)
            .await
            .map_err(|e| ClusterError::Store(swarmgear_store::postgres::classify(store.location(), e)))?;
        let queue = Queue { pool, cluster: cluster.clone(), config, shutdown: shutdown.clone(), grace };
        // The first start sets up the queue's schema and must succeed; later ones (after the
        // database went away under a running worker) retry until it is back.
        let worker = queue.worker().await.map_err(|e| ClusterError::Queue(e.to_string()))?;
        if config.workers > 0 {
            tokio::spawn(queue.supervise(worker));
        }
        let lease = config.lease;
        let reconciler = cluster.clone();
        tokio::spawn(async move {
            loop {
                tokio::select! {
                    () = shutdown.cancelled() => break,
                    () = tokio::time::sleep(reconciler.lease) => {}
                }
                if let Err(e) = reconciler.reconcile().await {
                    tracing::warn!(error = %e, "reconciling the shared studies failed; retrying next lease");
                }
            }
        });
        tracing::info!(
            workers = config.workers,
            lease_s = lease.as_secs_f64(),
            "joined the shared study queue"
        );
        Ok(cluster)
    }

    /// Gives a recorded study its units and marks it running (idempotent: any replica may plan
    /// a study again).
    pub async fn plan(&self, id: &str, prepared: &Prepared) -> Result<(), StoreError> {
        let count = unit_count(prepared);
        let new = self.units.plan(id, count).await?;
        let budget = prepared.estimate.evaluations.max(0.0) as u64;
        self.store.mark_running(id, prepared.work.stage(), budget, false).await?;
        if new > 0 {
            tracing::info!(study = %id, units = count, "study planned");
        }
        Ok(())
    }

    /// Brings every unfinished study forward: a queued one is planned (its replica may have died
    /// between recording and planning it), a running one whose units all have outcomes gets its
    /// reduce job again. A running study without units is a unary call recorded by the replica
    /// that runs it, and is left alone. Returns how many studies it looked at.
    pub async fn reconcile(&self) -> Result<usize, StoreError> {
        let studies = self.store.unfinished().await?;
        for study in &studies {
            match study.state {
                StudyState::Queued => match self.prepare(&study.id).await? {
                    Ok(prepared) => self.plan(&study.id, &prepared).await?,
                    Err(status) => {
                        self.store.finish(&study.id, &crate::studies::outcome_of(Err(&status))).await?
                    }
                },
                _ if self.units.count(&study.id).await? > 0 => {
                    self.units.requeue_reduce_if_complete(&study.id).await?;
                }
                _ => {}
            }
        }
        Ok(studies.len())
    }

    /// A study's request, checked and converted under this replica's limits.
    async fn prepare(&self, id: &str) -> Result<Result<Prepared, Status>, StoreError> {
        let bytes = self.store.study_request(id).await?;
        Ok(v1::CreateStudyRequest::decode(bytes.as_slice())
            .map_err(|e| Status::internal(format!("the stored request does not decode: {e}")))
            .and_then(|r| spec::prepare(r.spec.as_ref(), &self.limits)))
    }

    /// One attempt at unit `index` of study `id` by `worker`; `Err` returns the job to the
    /// queue (retried with back-off), `Ok` removes it.
    async fn run_unit(&self, id: &str, index: u32, worker: &str, last_attempt: bool) -> Result<(), String> {
        // The claim names the worker and its process, so an operator (or a test) can tell
        // which replica ran which unit.
        let owner = format!("{worker}@pid{}", std::process::id());
        let claimed = self.patiently("claiming a unit", || self.units.claim(id, index, &owner)).await;
        let Some(token) = claimed.map_err(|e| e.to_string())? else {
            return Ok(()); // done already (a duplicate or recovered job), or the study is gone
        };
        let started = Instant::now();
        let outcome = self.compute(id, index, last_attempt).await?;
        let kind = match &outcome {
            UnitOutcome::Succeeded(_) => "succeeded",
            UnitOutcome::Failed { .. } => "failed",
            UnitOutcome::Cancelled(_) => "cancelled",
        };
        let recorded =
            self.patiently("recording a unit", || self.units.record(id, index, token, &outcome)).await;
        match recorded.map_err(|e| e.to_string())? {
            Recorded::Written { last } => {
                tracing::info!(study = %id, unit = index, worker, outcome = kind, last, seconds = started.elapsed().as_secs_f64(), "unit done");
                Ok(())
            }
            Recorded::Fenced => {
                let message = format!(
                    "unit {index} of study {id}: a newer attempt holds its claim (this replica lost its lease); \
                     this attempt's outcome is dropped"
                );
                tracing::warn!("{message}");
                Err(message)
            }
        }
    }

    /// Runs a unit: its outcome, or `Err` (retry) for a panic before the last attempt, a
    /// store gone away, no admission yet, or this replica shutting down.
    async fn compute(&self, id: &str, index: u32, last_attempt: bool) -> Result<UnitOutcome, String> {
        let retry = |e: StoreError| e.to_string();
        let study = self.patiently("reading a study", || self.store.get_study(id)).await.map_err(retry)?;
        if study.cancel_requested || study.state.is_done() {
            return Ok(UnitOutcome::Cancelled("the study was cancelled".into()));
        }
        let prepared = match self.patiently("reading a request", || self.prepare(id)).await.map_err(retry)? {
            Ok(p) => p,
            Err(status) => return Ok(failed(&status)),
        };
        let count = unit_count(&prepared);
        let kind = match &prepared.work {
            Work::Formation(call) if call.sweep.is_some() => UnitKind::Candidate(index as usize),
            _ => UnitKind::Whole,
        };
        if index >= count {
            return Ok(UnitOutcome::Failed {
                code: Code::Internal as i32,
                message: format!("unit {index} of a study of {count} units"),
            });
        }
        let stage = prepared.work.stage();
        let budget = prepared.estimate.evaluations.max(0.0) as u64;
        let mut trials =
            self.patiently("reading trials", || self.store.all_trials(id)).await.map_err(retry)?;
        if let UnitKind::Candidate(i) = kind {
            trials.retain(|t| t.trial.scope as usize == i);
        }
        let (journal, writer) =
            recorder::start(Arc::clone(&self.store), id.to_owned(), stage.to_owned(), &trials);
        let ctx = self.jobs.operation_context();
        // Cancellation from any replica reaches this unit through the study's durable flag.
        let cancelled_by_client = CancellationToken::new();
        let poller = {
            let (store, id, token, seen) =
                (Arc::clone(&self.store), id.to_owned(), ctx.token.clone(), cancelled_by_client.clone());
            let every = self.lease / 4;
            tokio::spawn(async move {
                loop {
                    tokio::time::sleep(every).await;
                    if store.cancel_requested(&id).await.unwrap_or(false) {
                        seen.cancel();
                        token.cancel();
                        break;
                    }
                }
            })
        };
        let estimate = unit_estimate(&prepared, count);
        let result = match self.jobs.admit(&estimate, &ctx).await {
            Ok(permit) => {
                let job_journal = Arc::clone(&journal);
                let work = prepared.work;
                run_blocking(ctx.clone(), permit, move |cancel| {
                    let journal: &dyn swarmgear_optimizer::run_control::Journal = &*job_journal;
                    match (kind, &work) {
                        (UnitKind::Candidate(i), Work::Formation(call)) => {
                            let r = crate::service::tune_sweep_candidate(call, i, cancel, Some(journal))?;
                            encode_candidate(&r)
                        }
                        _ => work.run(cancel, Some(journal), budget, &|_| {}).map(|any| any.encode_to_vec()),
                    }
                })
                .await
            }
            Err(status) => Err(status),
        };
        poller.abort();
        journal.close();
        writer.finished().await;
        disposition(result, cancelled_by_client.is_cancelled(), last_attempt)
            .map_err(|why| format!("unit {index} of study {id} {why}"))
    }

    /// Combines a study's unit outcomes in index order and finishes it.
    async fn reduce(&self, id: &str) -> Result<(), String> {
        let study = match self.patiently("reading a study", || self.store.get_study(id)).await {
            Ok(s) => s,
            Err(StoreError::NotFound(_)) => return Ok(()),
            Err(e) => return Err(e.to_string()),
        };
        if study.state.is_done() {
            return Ok(());
        }
        let rows =
            self.patiently("reading units", || self.units.rows(id)).await.map_err(|e| e.to_string())?;
        if rows.is_empty() || rows.iter().any(|r| r.outcome.is_none()) {
            return Ok(()); // the last outcome queues the reduce again
        }
        let prepared =
            self.patiently("reading a request", || self.prepare(id)).await.map_err(|e| e.to_string())?;
        let started = Instant::now()
            .checked_sub(Duration::from_millis(
                u64::try_from(swarmgear_store::now_ms() - study.created_ms).unwrap_or(0),
            ))
            .unwrap_or_else(Instant::now);
        let outcome = match prepared {
            Err(status) => crate::studies::outcome_of(Err(&status)),
            Ok(prepared) => match combine(&rows, prepared, started).await {
                Ok(bytes) => Outcome::Succeeded(bytes),
                Err(outcome) => outcome,
            },
        };
        self.patiently("finishing a study", || self.store.finish(id, &outcome))
            .await
            .map_err(|e| e.to_string())?;
        tracing::info!(study = %id, units = rows.len(), "study reduced");
        Ok(())
    }

    /// The units of study `id` (tests and the bench read who ran what).
    pub async fn unit_rows(&self, id: &str) -> Result<Vec<UnitRow>, StoreError> {
        self.units.rows(id).await
    }
}

impl Cluster {
    /// `call` again, with back-off, while the store is unavailable (a PostgreSQL restart): a
    /// unit's attempt waits the outage out rather than spending one of its attempts on it.
    /// Gives up only when the replica stops its jobs.
    async fn patiently<T, F, Fut>(&self, what: &str, mut call: F) -> Result<T, StoreError>
    where
        F: FnMut() -> Fut,
        Fut: std::future::Future<Output = Result<T, StoreError>>,
    {
        let mut backoff = Duration::from_millis(100);
        loop {
            match call().await {
                Err(StoreError::Unavailable(e)) if !self.jobs.is_shutting_down() => {
                    tracing::warn!(error = %e, "{what}: the study store is unavailable; retrying");
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(Duration::from_secs(2));
                }
                other => return other,
            }
        }
    }
}

/// The estimate admission charges one unit: a sweep's CPU and evaluations shared among its
/// candidates, its peak memory (one candidate's simulator) as it is.
fn unit_estimate(prepared: &Prepared, count: u32) -> crate::cost::Estimate {
    let mut e = prepared.estimate.clone();
    let n = f64::from(count.max(1));
    e.cpu_s /= n;
    e.runs /= n;
    e.evaluations /= n;
    e
}

/// What an attempt's result means for its unit: an outcome to record, or `Err` (why) to return
/// the job to the queue for another attempt.
fn disposition(
    result: Result<Vec<u8>, Status>,
    cancelled_by_client: bool,
    last_attempt: bool,
) -> Result<UnitOutcome, String> {
    match result {
        Ok(bytes) => Ok(UnitOutcome::Succeeded(bytes)),
        Err(s) if s.code() == Code::Cancelled && cancelled_by_client => {
            Ok(UnitOutcome::Cancelled(s.message().to_owned()))
        }
        // This replica is stopping (or could not admit the unit now): another attempt runs it.
        Err(s) if matches!(s.code(), Code::Cancelled | Code::ResourceExhausted | Code::Unavailable) => {
            Err(format!("returned to the queue: {}", s.message()))
        }
        // A panic: retried a bounded number of times (graphile's max attempts), then the study
        // reports it.
        Err(s) if s.code() == Code::Internal && !last_attempt => {
            Err(format!("failed, to be retried: {}", s.message()))
        }
        Err(s) => Ok(failed(&s)),
    }
}

fn failed(status: &Status) -> UnitOutcome {
    UnitOutcome::Failed { code: status.code() as i32, message: status.message().to_owned() }
}

/// A candidate's result with every float's bits kept (CBOR carries NaN and infinities).
fn encode_candidate(result: &FormationResult) -> Result<Vec<u8>, Status> {
    let mut bytes = Vec::new();
    ciborium::into_writer(result, &mut bytes)
        .map_err(|e| Status::internal(format!("encoding a candidate: {e}")))?;
    Ok(bytes)
}

/// The study's outcome from its units' (all recorded, in index order): the first failure, else
/// a cancellation, else the result (a sweep's candidates ranked and its response built).
async fn combine(rows: &[UnitRow], prepared: Prepared, started: Instant) -> Result<Vec<u8>, Outcome> {
    let sweep = matches!(&prepared.work, Work::Formation(c) if c.sweep.is_some());
    for row in rows {
        if let Some(UnitOutcome::Failed { code, message }) = &row.outcome {
            let message = if sweep { format!("candidate {}: {message}", row.index) } else { message.clone() };
            return Err(Outcome::Failed(StudyError { code: *code, message }));
        }
    }
    let cancelled = rows.iter().find_map(|r| match &r.outcome {
        Some(UnitOutcome::Cancelled(m)) => Some(m.clone()),
        _ => None,
    });
    if let Some(message) = cancelled {
        return Err(Outcome::Cancelled(message));
    }
    let results: Vec<&[u8]> = rows
        .iter()
        .filter_map(|r| match &r.outcome {
            Some(UnitOutcome::Succeeded(bytes)) => Some(bytes.as_slice()),
            _ => None,
        })
        .collect();
    let internal = |m: String| Outcome::Failed(StudyError { code: Code::Internal as i32, message: m });
    let Work::Formation(call) = prepared.work else {
        return results.first().map(|b| b.to_vec()).ok_or_else(|| internal("a study without units".into()));
    };
    if !sweep {
        return results.first().map(|b| b.to_vec()).ok_or_else(|| internal("a study without units".into()));
    }
    let candidates = results
        .iter()
        .map(|b| ciborium::from_reader::<FormationResult, _>(*b))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| internal(format!("a candidate's result does not decode: {e}")))?;
    let built = tokio::task::spawn_blocking(move || -> Result<Vec<u8>, Status> {
        let s = call.sweep.as_ref().ok_or_else(|| Status::internal("no sweep"))?;
        let ranked = swarmgear_optimizer::sweep::rank(s, candidates)
            .map_err(|e| Status::internal(format!("ranking the sweep: {e}")))?;
        let response = crate::service::sweep_response(&call, &ranked, started)?;
        Ok(spec::pack("TuneFormationResponse", &response).encode_to_vec())
    })
    .await
    .map_err(|e| internal(format!("building the sweep's response panicked: {e}")))?;
    built.map_err(|s| crate::studies::outcome_of(Err(&s)))
}

/// This replica's graphile_worker: built from the same options at start and after a failure.
#[derive(Debug, Clone)]
struct Queue {
    pool: sqlx::PgPool,
    cluster: Cluster,
    config: ClusterConfig,
    shutdown: CancellationToken,
    grace: Duration,
}

impl Queue {
    async fn worker(&self) -> Result<graphile_worker::Worker, graphile_worker::WorkerBuildError> {
        let lease = self.config.lease;
        WorkerOptions::default()
            .pg_pool(self.pool.clone())
            .schema("graphile_worker")
            .concurrency(self.config.workers.max(1))
            .poll_interval(lease / 4)
            .define_job::<UnitJob>()
            .define_job::<ReduceJob>()
            .add_extension(self.cluster.clone())
            // The lease: heartbeat three times per lease; a heartbeat older than one lease
            // makes any replica's sweeper (run twice per lease) return the jobs to the queue.
            .heartbeat_interval(lease / 3)
            .sweep_threshold(lease)
            .sweep_interval(lease / 2)
            .recovery_delay(Duration::ZERO)
            .listen_os_shutdown_signals(false)
            .shutdown_signal(self.shutdown.clone().cancelled_owned())
            .shutdown_grace_period(self.grace)
            .shutdown_interrupted_job_retry_delay(Duration::ZERO)
            .init()
            .await
    }

    /// Runs the worker until shutdown. graphile_worker's run loop ends at the first database
    /// error of a job slot (a PostgreSQL restart), so it is started again, with back-off, until
    /// the replica shuts down: a store outage delays the units, it does not retire the replica.
    async fn supervise(self, first: graphile_worker::Worker) {
        let mut worker = Some(first);
        let mut backoff = Duration::from_millis(200);
        while !self.shutdown.is_cancelled() {
            let run = match worker.take() {
                Some(w) => w.run().await.map_err(|e| e.to_string()),
                None => match self.worker().await {
                    Ok(w) => {
                        tracing::info!("the job queue's worker is back");
                        backoff = Duration::from_millis(200);
                        w.run().await.map_err(|e| e.to_string())
                    }
                    Err(e) => Err(e.to_string()),
                },
            };
            if self.shutdown.is_cancelled() {
                break;
            }
            tracing::warn!(error = ?run.err(), "the job queue's worker stopped; starting it again");
            tokio::select! {
                () = self.shutdown.cancelled() => break,
                () = tokio::time::sleep(backoff) => {}
            }
            backoff = (backoff * 2).min(Duration::from_secs(5));
        }
    }
}

/// A queue job: one unit of a study.
#[derive(Debug, Serialize, Deserialize)]
struct UnitJob {
    study: String,
    index: u32,
}

impl TaskHandler for UnitJob {
    const IDENTIFIER: &'static str = units::UNIT_TASK;

    async fn run(self, ctx: WorkerContext) -> impl IntoTaskHandlerResult {
        let Some(cluster) = ctx.get_ext::<Cluster>().cloned() else {
            return Err("the worker has no cluster".to_owned());
        };
        let last_attempt = ctx.job().attempts() >= ctx.job().max_attempts();
        cluster.run_unit(&self.study, self.index, ctx.worker_id(), last_attempt).await
    }
}

/// A queue job: combine a study's unit outcomes.
#[derive(Debug, Serialize, Deserialize)]
struct ReduceJob {
    study: String,
}

impl TaskHandler for ReduceJob {
    const IDENTIFIER: &'static str = units::REDUCE_TASK;

    async fn run(self, ctx: WorkerContext) -> impl IntoTaskHandlerResult {
        let Some(cluster) = ctx.get_ext::<Cluster>().cloned() else {
            return Err("the worker has no cluster".to_owned());
        };
        cluster.reduce(&self.study).await
    }
}

#[cfg(test)]
mod tests;
