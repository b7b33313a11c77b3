//! Tests of admission (lanes, queue, deadlines, memory budget) and of the runners (inline and
//! pooled results, cancellation, streams).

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
    let limits =
        Limits { max_total_memory_bytes: 150 << 20, max_call_memory_bytes: 150 << 20, ..Limits::default() };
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
        run_blocking(JobContext::detached(None), permit(&limiter).await, |_| panic!("bug in the optimiser"))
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
    let stream =
        run_streaming(JobContext::detached(None), permit(&limiter).await, |_, sink: &ProgressSink<u32>| {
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
