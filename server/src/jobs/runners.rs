//! The runners: put an admitted call's closure on tokio's blocking pool (or run a tiny one
//! inline), supervise it against the deadline and cancellation, and for streaming calls carry its
//! progress events and final item to the client.
//!
//! Separate from admission (`jobs.rs`: lanes, slots, memory budget, queue, contexts) because the
//! two change for different reasons; the runners only consume a [`JobPermit`] and a [`JobContext`].

use std::pin::Pin;
use std::task::{Context, Poll};

use swarmgear_model::cancel::CancelToken;
use tokio::sync::mpsc;
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::DropGuard;
use tonic::Status;

use super::{JobCancel, JobContext, JobPermit, deadline_exceeded};
use crate::call::panic_message;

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
/// [`INLINE_CPU_S`](super::INLINE_CPU_S) runs right here on the runtime thread (handing it to the blocking pool would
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
