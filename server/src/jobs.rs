//! CPU-heavy work off the async runtime: a limiter on concurrent tuning jobs, and runners that
//! put a closure on tokio's blocking pool with a cancellation token that fires when the client
//! goes away, its deadline passes or the server shuts down.
//!
//! The closure polls the token between simulator evaluations and returns early when it is
//! cancelled; whatever it returns then is discarded in favour of the cancellation's status.

use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc};
use tokio::time::Instant;
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::{CancellationToken, DropGuard};
use tonic::{Request, Status};

use crate::call::{Deadline, RequestId, panic_message};

/// Limits how many tuning jobs run at once; one more gets `RESOURCE_EXHAUSTED`.
#[derive(Debug, Clone)]
pub struct JobLimiter {
    slots: Arc<Semaphore>,
    max: usize,
    shutdown: CancellationToken,
}

/// One running job's slot; the slot is free again when the permit is dropped, which the runners
/// do only when the blocking work has really stopped (not when the client stopped waiting).
#[derive(Debug)]
pub struct JobPermit {
    _permit: OwnedSemaphorePermit,
}

/// What a job needs to know about its call.
#[derive(Debug, Clone)]
pub struct JobContext {
    /// Cancelled when the client goes away, its deadline passes or the server shuts down.
    pub token: CancellationToken,
    /// The client's deadline, if it sent one.
    pub deadline: Option<Instant>,
    /// The call's request id (for logs and error messages).
    pub request_id: Option<RequestId>,
    shutdown: CancellationToken,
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

impl JobLimiter {
    /// A limiter admitting `max` concurrent jobs, whose jobs are cancelled when `shutdown` is.
    pub fn new(max: usize, shutdown: CancellationToken) -> Self {
        Self { slots: Arc::new(Semaphore::new(max)), max, shutdown }
    }

    /// Takes a slot, or fails with `RESOURCE_EXHAUSTED` when all are busy.
    pub fn try_acquire(&self) -> Result<JobPermit, Status> {
        match Arc::clone(&self.slots).try_acquire_owned() {
            Ok(permit) => Ok(JobPermit { _permit: permit }),
            Err(_) => Err(Status::resource_exhausted(format!(
                "{max} tuning jobs are already running (the server's limit is {max}); retry later",
                max = self.max
            ))),
        }
    }

    /// Jobs running now.
    pub fn running(&self) -> usize {
        self.max - self.slots.available_permits()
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

impl JobContext {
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

/// Runs `work` on the blocking pool and awaits it. If this future is dropped (the client went
/// away) or the deadline passes, the token is cancelled; a panic in `work` becomes `INTERNAL`.
pub async fn run_blocking<T, F>(ctx: JobContext, permit: Option<JobPermit>, work: F) -> Result<T, Status>
where
    T: Send + 'static,
    F: FnOnce(&CancellationToken) -> Result<T, Status> + Send + 'static,
{
    let guard = ctx.token.clone().drop_guard();
    let span = tracing::Span::current();
    let token = ctx.token.clone();
    let job = tokio::task::spawn_blocking(move || {
        let _entered = span.enter();
        let _permit = permit;
        work(&token)
    });
    let outcome = supervise(&ctx, job).await;
    drop(guard.disarm());
    outcome
}

/// Starts `work` on the blocking pool and returns the stream of its events: what it sends
/// through the sink, then the event it returns (or the error status). The stream ends after
/// that final item; dropping the stream cancels the job.
pub fn run_streaming<E, F>(ctx: JobContext, permit: Option<JobPermit>, work: F) -> JobStream<E>
where
    E: Send + 'static,
    F: FnOnce(&CancellationToken, &ProgressSink<E>) -> Result<E, Status> + Send + 'static,
{
    let (tx, rx) = mpsc::channel(PROGRESS_BUFFER);
    let sink = ProgressSink { tx: tx.clone() };
    let span = tracing::Span::current();
    let token = ctx.token.clone();
    let stream =
        JobStream { inner: ReceiverStream::new(rx), _cancel_on_drop: ctx.token.clone().drop_guard() };
    let job = tokio::task::spawn_blocking(move || {
        let _entered = span.enter();
        let _permit = permit;
        work(&token, &sink)
    });
    tokio::spawn(async move {
        tokio::select! {
            outcome = supervise(&ctx, job) => {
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

    /// Spins until the token is cancelled, as an optimiser checks between evaluations.
    fn spin_until_cancelled(token: &CancellationToken, stopped: &AtomicBool) {
        while !token.is_cancelled() {
            std::thread::sleep(Duration::from_millis(1));
        }
        stopped.store(true, Ordering::SeqCst);
    }

    #[test]
    fn limiter_refuses_one_past_the_limit_and_frees_on_drop() {
        let limiter = JobLimiter::new(2, CancellationToken::new());
        let a = limiter.try_acquire().expect("first slot");
        let _b = limiter.try_acquire().expect("second slot");
        assert_eq!(limiter.running(), 2);
        let refused = limiter.try_acquire().expect_err("third is over the limit");
        assert_eq!(refused.code(), Code::ResourceExhausted);
        assert!(refused.message().contains("limit is 2"), "{}", refused.message());
        drop(a);
        assert_eq!(limiter.running(), 1);
        assert!(limiter.try_acquire().is_ok());
    }

    #[tokio::test]
    async fn result_comes_back() {
        let value = run_blocking(JobContext::detached(None), None, |_| Ok(41 + 1)).await;
        assert_eq!(value.expect("job ran"), 42);
    }

    #[tokio::test]
    async fn a_panic_is_internal() {
        let result: Result<(), Status> =
            run_blocking(JobContext::detached(None), None, |_| panic!("bug in the optimiser")).await;
        let status = result.expect_err("panics are errors");
        assert_eq!(status.code(), Code::Internal);
        assert!(!status.message().contains("bug in the optimiser"), "internals stay in the log");
    }

    #[tokio::test]
    async fn the_deadline_cancels_the_work_and_frees_the_slot() {
        let limiter = JobLimiter::new(1, CancellationToken::new());
        let permit = limiter.try_acquire().expect("slot");
        let ctx = JobContext::detached(Some(Instant::now() + Duration::from_millis(30)));
        let stopped = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stopped);
        let result: Result<(), Status> = run_blocking(ctx, Some(permit), move |token| {
            spin_until_cancelled(token, &flag);
            Ok(())
        })
        .await;
        assert_eq!(result.expect_err("deadline passed").code(), Code::DeadlineExceeded);
        // The blocking work sees the token and stops; only then is its slot free again.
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
        let ctx = JobContext::detached(None);
        let token = ctx.token.clone();
        let stopped = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stopped);
        let call = tokio::spawn(run_blocking(ctx, None, move |token| {
            spin_until_cancelled(token, &flag);
            Ok(())
        }));
        tokio::time::sleep(Duration::from_millis(10)).await;
        call.abort();
        let _ = call.await;
        assert!(token.is_cancelled(), "dropping the call's future cancels its job");
    }

    #[tokio::test]
    async fn shutdown_cancels_with_its_own_message() {
        let shutdown = CancellationToken::new();
        let limiter = JobLimiter::new(1, shutdown.clone());
        let ctx = limiter.context(&Request::new(()));
        let stopped = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stopped);
        let call = tokio::spawn(run_blocking(ctx, None, move |token| {
            spin_until_cancelled(token, &flag);
            Ok(())
        }));
        shutdown.cancel();
        let status = call.await.expect("task joined").expect_err("cancelled");
        assert_eq!(status.code(), Code::Cancelled);
        assert!(status.message().contains("shutting down"), "{}", status.message());
    }

    #[tokio::test]
    async fn stream_sends_progress_then_the_result_last() {
        let stream = run_streaming(JobContext::detached(None), None, |_, sink: &ProgressSink<u32>| {
            for k in 0..5 {
                assert!(sink.send(k));
            }
            Ok(100)
        });
        let items: Vec<u32> = stream.map(|r| r.expect("no error")).collect().await;
        assert_eq!(items, [0, 1, 2, 3, 4, 100]);
    }

    #[tokio::test]
    async fn stream_ends_with_deadline_exceeded() {
        let ctx = JobContext::detached(Some(Instant::now() + Duration::from_millis(20)));
        let stream = run_streaming(ctx, None, |token, sink: &ProgressSink<u32>| {
            sink.send(1);
            while !token.is_cancelled() {
                std::thread::sleep(Duration::from_millis(1));
            }
            Ok(2)
        });
        let items: Vec<Result<u32, Code>> = stream.map(|r| r.map_err(|s| s.code())).collect().await;
        assert_eq!(items, [Ok(1), Err(Code::DeadlineExceeded)]);
    }

    #[tokio::test]
    async fn dropping_the_stream_cancels_the_job() {
        let ctx = JobContext::detached(None);
        let token = ctx.token.clone();
        let stream = run_streaming(ctx, None, |token, _: &ProgressSink<u32>| {
            while !token.is_cancelled() {
                std::thread::sleep(Duration::from_millis(1));
            }
            Ok(0)
        });
        drop(stream);
        assert!(token.is_cancelled());
    }
}
