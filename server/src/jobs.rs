//! Admission and CPU-heavy work off the async runtime.
//!
//! Admission ([`JobLimiter::admit`]) uses the call's predicted cost (`crate::cost`) as its
//! weight. Calls predicted small (at most `Limits::small_call_cpu_s` of CPU and 64 MiB) run in
//! their own lane of `max_small_calls` slots, so a small `Simulate` never waits behind a giant
//! tuning; every other call takes one of `max_concurrent_jobs` job slots and its predicted memory
//! from a shared budget of `max_total_memory_bytes`, waiting in a queue of at most
//! `max_queued_jobs` calls (then `RESOURCE_EXHAUSTED`) until its deadline or cancellation.
//!
//! The runners put a closure on tokio's blocking pool with a [`JobCancel`] whose flags fire when
//! the client goes away, its deadline passes or the server shuts down: the simulators check the
//! model's flag inside their step loops, the optimizers between evaluations. Whatever the closure
//! returns after a cancellation is discarded in favour of the cancellation's status.

mod runners;

pub use runners::{JobStream, ProgressSink, run_blocking, run_streaming, run_streaming_then};

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use swarmgear_model::cancel::CancelToken;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tonic::{Request, Status};

use crate::call::{Deadline, RequestId};
use crate::cost::Estimate;
use crate::limits::Limits;

/// Admits calls by their predicted cost (see the module docs).
#[derive(Debug, Clone)]
pub struct JobLimiter {
    jobs: Arc<Semaphore>,
    max_jobs: usize,
    small: Arc<Semaphore>,
    max_small: usize,
    memory_mib: Arc<Semaphore>,
    memory_mib_total: usize,
    queued: Arc<AtomicUsize>,
    max_queued: usize,
    small_queued: Arc<AtomicUsize>,
    small_cpu_s: f64,
    shutdown: CancellationToken,
}

/// Which lane a call was admitted to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lane {
    /// A call predicted small: its own slots, no queue behind large calls.
    Small,
    /// Everything else: a job slot and a share of the memory budget.
    Large,
}

/// One admitted call's slot (and memory share); free again when the permit is dropped, which the
/// runners do only when the blocking work has really stopped (not when the client stopped
/// waiting).
#[derive(Debug)]
pub struct JobPermit {
    lane: Lane,
    /// Predicted to take at most [`INLINE_CPU_S`]: run on the runtime thread.
    inline: bool,
    _slot: OwnedSemaphorePermit,
    _memory: Option<OwnedSemaphorePermit>,
}

/// What a job needs to know about its call.
#[derive(Debug, Clone)]
pub struct JobContext {
    /// Cancelled when the client goes away, its deadline passes or the server shuts down.
    pub token: CancellationToken,
    /// The client's deadline (or the server's default), if any.
    pub deadline: Option<Instant>,
    /// The call's request id (for logs and error messages).
    pub request_id: Option<RequestId>,
    shutdown: CancellationToken,
}

/// The cancellation a blocking job sees: the call's token (for code that polls it) and the
/// model's flag (for the simulators' step loops), set when the runner stops waiting.
#[derive(Debug, Clone)]
pub struct JobCancel {
    /// The call's token.
    pub token: CancellationToken,
    /// Set as soon as the call stops waiting for the job (the simulators check it in their loops).
    pub flag: CancelToken,
}

/// Predicted CPU time up to which an admitted call runs on the runtime thread itself, s: a
/// paper-square `Simulate` (≈ 50 µs) costs less than the hand-off to the blocking pool.
pub const INLINE_CPU_S: f64 = 1e-3;

/// One mebibyte, the unit of the memory budget's permits.
const MIB: f64 = 1024.0 * 1024.0;

impl JobLimiter {
    /// A limiter with `max` job slots, whose jobs are cancelled when `shutdown` is; every other
    /// setting from [`Limits::default`].
    pub fn new(max: usize, shutdown: CancellationToken) -> Self {
        Self::from_limits(&Limits { max_concurrent_jobs: max, ..Limits::default() }, shutdown)
    }

    /// A limiter with the lanes, queue and memory budget of `limits`.
    pub fn from_limits(limits: &Limits, shutdown: CancellationToken) -> Self {
        let memory_mib_total = (limits.max_total_memory_bytes as f64 / MIB).ceil().max(1.0) as usize;
        Self {
            jobs: Arc::new(Semaphore::new(limits.max_concurrent_jobs)),
            max_jobs: limits.max_concurrent_jobs,
            small: Arc::new(Semaphore::new(limits.max_small_calls)),
            max_small: limits.max_small_calls,
            memory_mib: Arc::new(Semaphore::new(memory_mib_total)),
            memory_mib_total,
            queued: Arc::new(AtomicUsize::new(0)),
            max_queued: limits.max_queued_jobs,
            small_queued: Arc::new(AtomicUsize::new(0)),
            small_cpu_s: limits.small_call_cpu_s,
            shutdown,
        }
    }

    /// Takes a job slot without waiting, or fails with `RESOURCE_EXHAUSTED` when all are busy.
    pub fn try_acquire(&self) -> Result<JobPermit, Status> {
        match Arc::clone(&self.jobs).try_acquire_owned() {
            Ok(slot) => Ok(JobPermit { lane: Lane::Large, inline: false, _slot: slot, _memory: None }),
            Err(_) => Err(self.busy()),
        }
    }

    /// Admits a call predicted to cost `estimate`: at once in the small lane when it is small,
    /// else after a job slot and its memory share are free. Waits at most until the call's
    /// deadline or cancellation; a full queue is `RESOURCE_EXHAUSTED` at once.
    pub async fn admit(&self, estimate: &Estimate, ctx: &JobContext) -> Result<JobPermit, Status> {
        let small = estimate.cpu_s <= self.small_cpu_s
            && estimate.memory_bytes <= crate::cost::SMALL_CALL_MEMORY_BYTES;
        if small {
            let inline = estimate.cpu_s <= INLINE_CPU_S;
            if let Ok(slot) = Arc::clone(&self.small).try_acquire_owned() {
                return Ok(JobPermit { lane: Lane::Small, inline, _slot: slot, _memory: None });
            }
            let _waiting = self.enqueue(&self.small_queued, 4 * self.max_small)?;
            let slot = ctx.wait_for(Arc::clone(&self.small).acquire_owned()).await?;
            return Ok(JobPermit { lane: Lane::Small, inline, _slot: slot, _memory: None });
        }
        let mib = (estimate.memory_bytes / MIB).ceil().clamp(1.0, self.memory_mib_total as f64) as u32;
        let fast = Arc::clone(&self.jobs).try_acquire_owned().ok();
        let (slot, memory) =
            match fast.map(|slot| (slot, Arc::clone(&self.memory_mib).try_acquire_many_owned(mib))) {
                Some((slot, Ok(memory))) => (slot, memory),
                other => {
                    let _waiting = self.enqueue(&self.queued, self.max_queued)?;
                    let slot = match other {
                        Some((slot, _)) => slot,
                        None => ctx.wait_for(Arc::clone(&self.jobs).acquire_owned()).await?,
                    };
                    let memory = ctx.wait_for(Arc::clone(&self.memory_mib).acquire_many_owned(mib)).await?;
                    (slot, memory)
                }
            };
        Ok(JobPermit { lane: Lane::Large, inline: false, _slot: slot, _memory: Some(memory) })
    }

    /// Counts one more waiting call, or refuses it when `bound` are already waiting.
    fn enqueue(&self, counter: &Arc<AtomicUsize>, bound: usize) -> Result<QueueSpot, Status> {
        let before = counter.fetch_add(1, Ordering::SeqCst);
        let spot = QueueSpot(Arc::clone(counter));
        if before >= bound {
            return Err(self.busy());
        }
        Ok(spot)
    }

    fn busy(&self) -> Status {
        let running = self.running();
        let queued = self.queued.load(Ordering::SeqCst).saturating_sub(1);
        Status::resource_exhausted(format!(
            "the server is busy: {running} of {} jobs running and {queued} waiting (the queue holds {}); \
             retry later",
            self.max_jobs, self.max_queued
        ))
    }

    /// Large-lane jobs running now.
    pub fn running(&self) -> usize {
        self.max_jobs - self.jobs.available_permits()
    }

    /// Small calls running now.
    pub fn running_small(&self) -> usize {
        self.max_small - self.small.available_permits()
    }

    /// The context of a study's operation: no deadline and no call behind it (the operation
    /// outlives the call that started it); server shutdown cancels it.
    pub fn operation_context(&self) -> JobContext {
        JobContext {
            token: self.shutdown.child_token(),
            deadline: None,
            request_id: None,
            shutdown: self.shutdown.clone(),
        }
    }

    /// Whether the server is stopping its jobs.
    pub fn is_shutting_down(&self) -> bool {
        self.shutdown.is_cancelled()
    }

    /// The context of a call: its deadline and request id from the call layer, and a fresh
    /// token that server shutdown cancels.
    pub fn context<T>(&self, request: &Request<T>) -> JobContext {
        JobContext {
            token: self.shutdown.child_token(),
            deadline: request.extensions().get::<Deadline>().map(|d| d.0),
            request_id: request.extensions().get::<RequestId>().cloned(),
            shutdown: self.shutdown.clone(),
        }
    }
}

/// Sets the model's cancel flag when dropped.
#[derive(Debug)]
struct SetOnDrop(CancelToken);

impl Drop for SetOnDrop {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

impl JobPermit {
    /// The lane the call was admitted to.
    pub fn lane(&self) -> Lane {
        self.lane
    }
}

/// A place in the admission queue, given back on drop.
struct QueueSpot(Arc<AtomicUsize>);

impl Drop for QueueSpot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

impl JobContext {
    /// Awaits `acquire` until the deadline, cancellation or shutdown, whichever comes first.
    async fn wait_for<F>(&self, acquire: F) -> Result<OwnedSemaphorePermit, Status>
    where
        F: std::future::Future<Output = Result<OwnedSemaphorePermit, tokio::sync::AcquireError>>,
    {
        let acquired = match self.deadline {
            Some(deadline) => tokio::select! {
                acquired = acquire => acquired,
                () = tokio::time::sleep_until(deadline) => return Err(deadline_exceeded()),
                () = self.token.cancelled() => return Err(self.cancelled_status()),
            },
            None => tokio::select! {
                acquired = acquire => acquired,
                () = self.token.cancelled() => return Err(self.cancelled_status()),
            },
        };
        acquired.map_err(|_| Status::unavailable("the server is shutting down"))
    }

    /// The cancellation a job sees, and the guard that sets the model's flag when the runner
    /// stops waiting for the job, whatever the reason (deadline, cancellation, shutdown, a
    /// dropped call; after a finished job it changes nothing).
    fn cancel_for(&self) -> (JobCancel, SetOnDrop) {
        let flag = CancelToken::new();
        let guard = SetOnDrop(flag.clone());
        (JobCancel { token: self.token.clone(), flag }, guard)
    }

    /// Whether the server's shutdown (not the call) cancelled this context.
    pub fn is_shutdown(&self) -> bool {
        self.shutdown.is_cancelled()
    }

    /// A context outside any call (tests, in-process use).
    pub fn detached(deadline: Option<Instant>) -> Self {
        let shutdown = CancellationToken::new();
        Self { token: shutdown.child_token(), deadline, request_id: None, shutdown }
    }

    /// The status for a job that stopped because its token was cancelled.
    fn cancelled_status(&self) -> Status {
        if self.shutdown.is_cancelled() {
            Status::cancelled("the server is shutting down")
        } else if self.deadline.is_some_and(|d| Instant::now() >= d) {
            deadline_exceeded()
        } else {
            Status::cancelled("the call was cancelled")
        }
    }
}

fn deadline_exceeded() -> Status {
    Status::deadline_exceeded("the client's deadline passed; the computation was stopped")
}

#[cfg(test)]
mod tests;
