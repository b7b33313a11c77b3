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

use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::task::{Context, Poll};

use swarmgear_model::cancel::CancelToken;
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc};
use tokio::time::Instant;
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::{CancellationToken, DropGuard};
use tonic::{Request, Status};

use crate::call::{Deadline, RequestId, panic_message};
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

/// The response stream of a streaming job: events, then exactly one final item (the result or
/// an error status). Dropping it (the client went away) cancels the job.
#[derive(Debug)]
pub struct JobStream<E> {
    inner: ReceiverStream<Result<E, Status>>,
    _cancel_on_drop: DropGuard,
}

/// Where a streaming job sends its progress events from the blocking thread.
#[derive(Debug, Clone)]
pub struct ProgressSink<E> {
    tx: mpsc::Sender<Result<E, Status>>,
}

/// Progress events buffered per stream before newer ones are dropped (a slow reader never
/// blocks the optimisation; only the final result is always delivered).
const PROGRESS_BUFFER: usize = 32;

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

impl<E> ProgressSink<E> {
    /// Sends a progress event unless the stream's buffer is full (then the event is dropped);
    /// returns false once the client has gone away.
    pub fn send(&self, event: E) -> bool {
        match self.tx.try_send(Ok(event)) {
            Ok(()) | Err(mpsc::error::TrySendError::Full(_)) => true,
            Err(mpsc::error::TrySendError::Closed(_)) => false,
        }
    }
}

impl<E> Stream for JobStream<E> {
    type Item = Result<E, Status>;

    fn poll_next(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        Pin::new(&mut self.inner).poll_next(cx)
    }
}

/// Runs `work` for an admitted call and awaits it. A call predicted to take at most
/// [`INLINE_CPU_S`] runs right here on the runtime thread (handing it to the blocking pool would
/// cost more than the work); anything else runs on the blocking pool, where dropping this future
/// (the client went away) or the deadline cancels it. A panic in `work` becomes `INTERNAL`.
pub async fn run_blocking<T, F>(ctx: JobContext, permit: JobPermit, work: F) -> Result<T, Status>
where
    T: Send + 'static,
    F: FnOnce(&JobCancel) -> Result<T, Status> + Send + 'static,
{
    if permit.inline {
        let cancel = JobCancel { token: ctx.token.clone(), flag: CancelToken::new() };
        let result = work(&cancel);
        drop(permit);
        return result;
    }
    let guard = ctx.token.clone().drop_guard();
    let span = tracing::Span::current();
    let (cancel, _stop) = ctx.cancel_for();
    let job = tokio::task::spawn_blocking(move || {
        let _entered = span.enter();
        let _permit = permit;
        work(&cancel)
    });
    let outcome = supervise(&ctx, job).await;
    drop(guard.disarm());
    outcome
}

/// Starts `work` on the blocking pool and returns the stream of its events: what it sends
/// through the sink, then the event it returns (or the error status). The stream ends after
/// that final item; dropping the stream cancels the job.
pub fn run_streaming<E, F>(ctx: JobContext, permit: JobPermit, work: F) -> JobStream<E>
where
    E: Send + 'static,
    F: FnOnce(&JobCancel, &ProgressSink<E>) -> Result<E, Status> + Send + 'static,
{
    run_streaming_then(ctx, permit, work, std::future::ready)
}

/// [`run_streaming`] with `before_final` run on the final item before it is sent (a study
/// record commits it there, so a client that has the result can find it recorded).
pub fn run_streaming_then<E, F, H, Fut>(
    ctx: JobContext,
    permit: JobPermit,
    work: F,
    before_final: H,
) -> JobStream<E>
where
    E: Send + 'static,
    F: FnOnce(&JobCancel, &ProgressSink<E>) -> Result<E, Status> + Send + 'static,
    H: FnOnce(Result<E, Status>) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = Result<E, Status>> + Send,
{
    let (tx, rx) = mpsc::channel(PROGRESS_BUFFER);
    let sink = ProgressSink { tx: tx.clone() };
    let span = tracing::Span::current();
    let (cancel, stop) = ctx.cancel_for();
    let stream =
        JobStream { inner: ReceiverStream::new(rx), _cancel_on_drop: ctx.token.clone().drop_guard() };
    let job = tokio::task::spawn_blocking(move || {
        let _entered = span.enter();
        let _permit = permit;
        work(&cancel, &sink)
    });
    tokio::spawn(async move {
        let _stop = stop;
        tokio::select! {
            outcome = supervise(&ctx, job) => {
                let outcome = before_final(outcome).await;
                // The final item waits for buffer room, so it is never dropped like progress is.
                let _ = tx.send(outcome).await;
            }
            () = tx.closed() => ctx.token.cancel(),
        }
    });
    stream
}

/// Awaits the blocking job, cancelling it at the deadline; maps panics and cancellation.
async fn supervise<T>(
    ctx: &JobContext,
    job: tokio::task::JoinHandle<Result<T, Status>>,
) -> Result<T, Status> {
    let joined = match ctx.deadline {
        Some(deadline) => tokio::select! {
            joined = job => joined,
            () = tokio::time::sleep_until(deadline) => {
                ctx.token.cancel();
                return Err(deadline_exceeded());
            }
            () = ctx.token.cancelled() => return Err(ctx.cancelled_status()),
        },
        None => tokio::select! {
            joined = job => joined,
            () = ctx.token.cancelled() => return Err(ctx.cancelled_status()),
        },
    };
    match joined {
        Ok(_) if ctx.token.is_cancelled() => Err(ctx.cancelled_status()),
        Ok(result) => result,
        Err(e) if e.is_panic() => {
            let message = panic_message(e.into_panic().as_ref());
            tracing::error!(panic = %message, "job panicked");
            let id = ctx.request_id.as_ref().map_or("-", |r| r.0.as_ref());
            Err(Status::internal(format!("internal error (request id {id}): the computation failed")))
        }
        Err(_) => Err(Status::internal("the computation was aborted")),
    }
}

fn deadline_exceeded() -> Status {
    Status::deadline_exceeded("the client's deadline passed; the computation was stopped")
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Duration;

    use tokio_stream::StreamExt;
    use tonic::Code;

    use super::*;

    /// Spins until the flag is set, as a simulator checks inside its step loop.
    fn spin_until_cancelled(cancel: &JobCancel, stopped: &AtomicBool) {
        while !cancel.flag.is_cancelled() {
            std::thread::sleep(Duration::from_millis(1));
        }
        stopped.store(true, Ordering::SeqCst);
    }

    /// A call predicted large: 10 s of CPU, 100 MiB.
    fn large() -> Estimate {
        Estimate { cpu_s: 10.0, memory_bytes: 100.0 * MIB, ..Estimate::default() }
    }

    /// A call predicted small but not inline: 10 ms of CPU.
    fn small() -> Estimate {
        Estimate { cpu_s: 0.01, memory_bytes: MIB, ..Estimate::default() }
    }

    fn limiter(jobs: usize, queued: usize) -> JobLimiter {
        let limits = Limits { max_concurrent_jobs: jobs, max_queued_jobs: queued, ..Limits::default() };
        JobLimiter::from_limits(&limits, CancellationToken::new())
    }

    async fn permit(limiter: &JobLimiter) -> JobPermit {
        limiter.admit(&small(), &JobContext::detached(None)).await.expect("admitted")
    }

    #[tokio::test]
    async fn a_full_queue_refuses_at_once_and_small_calls_pass_large_ones() {
        let limiter = limiter(1, 1);
        let ctx = JobContext::detached(None);
        let running = limiter.admit(&large(), &ctx).await.expect("first job runs");
        assert_eq!(limiter.running(), 1);
        // The second waits in the queue (its future is pending) ...
        let waiting = tokio::spawn({
            let limiter = limiter.clone();
            async move { limiter.admit(&large(), &JobContext::detached(None)).await.map(|_| ()) }
        });
        tokio::time::sleep(Duration::from_millis(20)).await;
        assert!(!waiting.is_finished(), "the second job waits for the slot");
        // ... the third finds the queue full.
        let refused = limiter.admit(&large(), &ctx).await.expect_err("queue full");
        assert_eq!(refused.code(), Code::ResourceExhausted);
        assert!(refused.message().contains("1 of 1 jobs running and 1 waiting"), "{}", refused.message());
        // A small call does not wait behind them.
        let quick = limiter.admit(&small(), &ctx).await.expect("small lane");
        assert_eq!(quick.lane, Lane::Small);
        drop(running);
        waiting.await.expect("joined").expect("admitted once the slot is free");
    }

    #[tokio::test]
    async fn a_queued_call_ends_at_its_deadline() {
        let limiter = limiter(1, 4);
        let _running = limiter.admit(&large(), &JobContext::detached(None)).await.expect("runs");
        let ctx = JobContext::detached(Some(Instant::now() + Duration::from_millis(30)));
        let status = limiter.admit(&large(), &ctx).await.expect_err("deadline while queued");
        assert_eq!(status.code(), Code::DeadlineExceeded);
        assert_eq!(limiter.queued.load(Ordering::SeqCst), 0, "the queue spot is given back");
    }

    #[tokio::test]
    async fn memory_is_a_shared_budget() {
        let limits = Limits {
            max_total_memory_bytes: 150 << 20,
            max_call_memory_bytes: 150 << 20,
            ..Limits::default()
        };
        let limiter = JobLimiter::from_limits(&limits, CancellationToken::new());
        let first = limiter.admit(&large(), &JobContext::detached(None)).await.expect("100 MiB of 150");
        let ctx = JobContext::detached(Some(Instant::now() + Duration::from_millis(30)));
        let status = limiter.admit(&large(), &ctx).await.expect_err("another 100 MiB does not fit");
        assert_eq!(status.code(), Code::DeadlineExceeded);
        assert_eq!(limiter.running(), 1, "the waiting call gave its job slot back");
        drop(first);
        limiter.admit(&large(), &JobContext::detached(None)).await.expect("fits again");
    }

    #[tokio::test]
    async fn try_acquire_refuses_one_past_the_limit_and_frees_on_drop() {
        let limiter = JobLimiter::new(2, CancellationToken::new());
        let a = limiter.try_acquire().expect("first slot");
        let _b = limiter.try_acquire().expect("second slot");
        assert_eq!(limiter.running(), 2);
        let refused = limiter.try_acquire().expect_err("third is over the limit");
        assert_eq!(refused.code(), Code::ResourceExhausted);
        drop(a);
        assert_eq!(limiter.running(), 1);
        assert!(limiter.try_acquire().is_ok());
    }

    #[tokio::test]
    async fn result_comes_back_inline_and_from_the_pool() {
        let limiter = limiter(1, 1);
        let tiny = Estimate { cpu_s: 1e-5, ..Estimate::default() };
        let inline = limiter.admit(&tiny, &JobContext::detached(None)).await.expect("admitted");
        assert!(inline.inline);
        let value = run_blocking(JobContext::detached(None), inline, |_| Ok(41 + 1)).await;
        assert_eq!(value.expect("job ran"), 42);
        let pooled = permit(&limiter).await;
        assert!(!pooled.inline);
        let value = run_blocking(JobContext::detached(None), pooled, |_| Ok(7)).await;
        assert_eq!(value.expect("job ran"), 7);
    }

    #[tokio::test]
    async fn a_panic_is_internal() {
        let limiter = limiter(1, 1);
        let result: Result<(), Status> =
            run_blocking(JobContext::detached(None), permit(&limiter).await, |_| {
                panic!("bug in the optimiser")
            })
            .await;
        let status = result.expect_err("panics are errors");
        assert_eq!(status.code(), Code::Internal);
        assert!(!status.message().contains("bug in the optimiser"), "internals stay in the log");
    }

    #[tokio::test]
    async fn the_deadline_sets_the_models_flag_and_frees_the_slot() {
        let limiter = limiter(1, 0);
        let permit = limiter.admit(&large(), &JobContext::detached(None)).await.expect("slot");
        let ctx = JobContext::detached(Some(Instant::now() + Duration::from_millis(30)));
        let stopped = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stopped);
        let result: Result<(), Status> = run_blocking(ctx, permit, move |cancel| {
            spin_until_cancelled(cancel, &flag);
            Ok(())
        })
        .await;
        assert_eq!(result.expect_err("deadline passed").code(), Code::DeadlineExceeded);
        // The blocking work sees the flag and stops; only then is its slot free again.
        for _ in 0..1000 {
            if stopped.load(Ordering::SeqCst) && limiter.running() == 0 {
                return;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        panic!("the job did not stop after its deadline");
    }

    #[tokio::test]
    async fn dropping_the_caller_cancels_the_work() {
        let limiter = limiter(1, 0);
        let permit = limiter.admit(&large(), &JobContext::detached(None)).await.expect("slot");
        let ctx = JobContext::detached(None);
        let token = ctx.token.clone();
        let stopped = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stopped);
        let call = tokio::spawn(run_blocking(ctx, permit, move |cancel| {
            spin_until_cancelled(cancel, &flag);
            Ok(())
        }));
        tokio::time::sleep(Duration::from_millis(10)).await;
        call.abort();
        let _ = call.await;
        assert!(token.is_cancelled(), "dropping the call's future cancels its job");
        for _ in 0..1000 {
            if stopped.load(Ordering::SeqCst) {
                return;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        panic!("the model's flag was never set");
    }

    #[tokio::test]
    async fn shutdown_cancels_with_its_own_message() {
        let shutdown = CancellationToken::new();
        let limiter = JobLimiter::new(1, shutdown.clone());
        let permit = limiter.admit(&large(), &JobContext::detached(None)).await.expect("slot");
        let ctx = limiter.context(&Request::new(()));
        let stopped = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stopped);
        let call = tokio::spawn(run_blocking(ctx, permit, move |cancel| {
            spin_until_cancelled(cancel, &flag);
            Ok(())
        }));
        shutdown.cancel();
        let status = call.await.expect("task joined").expect_err("cancelled");
        assert_eq!(status.code(), Code::Cancelled);
        assert!(status.message().contains("shutting down"), "{}", status.message());
    }

    #[tokio::test]
    async fn stream_sends_progress_then_the_result_last() {
        let limiter = limiter(1, 1);
        let stream = run_streaming(
            JobContext::detached(None),
            permit(&limiter).await,
            |_, sink: &ProgressSink<u32>| {
                for k in 0..5 {
                    assert!(sink.send(k));
                }
                Ok(100)
            },
        );
        let items: Vec<u32> = stream.map(|r| r.expect("no error")).collect().await;
        assert_eq!(items, [0, 1, 2, 3, 4, 100]);
    }

    #[tokio::test]
    async fn stream_ends_with_deadline_exceeded() {
        let limiter = limiter(1, 1);
        let permit = limiter.admit(&large(), &JobContext::detached(None)).await.expect("slot");
        let ctx = JobContext::detached(Some(Instant::now() + Duration::from_millis(20)));
        let stream = run_streaming(ctx, permit, |cancel, sink: &ProgressSink<u32>| {
            sink.send(1);
            while !cancel.flag.is_cancelled() {
                std::thread::sleep(Duration::from_millis(1));
            }
            Ok(2)
        });
        let items: Vec<Result<u32, Code>> = stream.map(|r| r.map_err(|s| s.code())).collect().await;
        assert_eq!(items, [Ok(1), Err(Code::DeadlineExceeded)]);
    }

    #[tokio::test]
    async fn dropping_the_stream_cancels_the_job() {
        let limiter = limiter(1, 1);
        let ctx = JobContext::detached(None);
        let token = ctx.token.clone();
        let stream = run_streaming(ctx, permit(&limiter).await, |cancel, _: &ProgressSink<u32>| {
            while !cancel.token.is_cancelled() {
                std::thread::sleep(Duration::from_millis(1));
            }
            Ok(0)
        });
        drop(stream);
        assert!(token.is_cancelled());
    }
}
