//! Load benchmark (not a test): the server in-process on loopback, many concurrent `Simulate`
//! calls on the SPEC's paper-square, bounded in count and time; prints throughput and p50/p99.
//! The same load then goes to `grpc.health.v1.Health/Check` on the same server and connection:
//! the transport's own ceiling, printed beside Simulate (issue 12 item 8).
//!
//! Run with `cargo bench -p swarmgear-server --bench load` (release profile). Settings through
//! the environment: `LOAD_CALLS` (default 400), `LOAD_CONCURRENCY` (default 16),
//! `LOAD_MAX_SECONDS` (default 60; the run stops issuing calls after it). With `-- --quick` the
//! defaults shrink to 100 calls and 20 s (an explicit environment setting still wins). The line
//! printed ends with the machine's 1-minute load average, since wall-clock latencies on a shared
//! machine mean little without it.

use std::time::{Duration, Instant};

use swarmgear_proto::v1::tuning_service_client::TuningServiceClient;
use swarmgear_server::app::{ServerConfig, serve};
use swarmgear_tests::paper_square_simulate;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tonic::transport::Channel;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_client::HealthClient;

fn setting(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn percentile(sorted: &[Duration], q: f64) -> Duration {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted.get(i).copied().unwrap_or_default()
}

/// The 1-minute load average (Linux `/proc/loadavg`), or "unknown".
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_owned))
        .unwrap_or_else(|| "unknown".into())
}

fn main() -> anyhow::Result<()> {
    // `cargo bench` passes `--bench`; a `--list` from a test harness must not start a server.
    if std::env::args().any(|a| a == "--list") {
        return Ok(());
    }
    let quick = std::env::args().any(|a| a == "--quick");
    let calls = setting("LOAD_CALLS", if quick { 100 } else { 400 }) as usize;
    let concurrency = setting("LOAD_CONCURRENCY", 16).max(1) as usize;
    let max_time = Duration::from_secs(setting("LOAD_MAX_SECONDS", if quick { 20 } else { 60 }));
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async move {
        let listener = TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let shutdown = CancellationToken::new();
        let server = tokio::spawn(serve(listener, ServerConfig::default(), shutdown.clone()));
        let channel = Channel::from_shared(format!("http://{addr}"))?.connect().await?;
        let client = TuningServiceClient::new(channel.clone());

        // Warm-up: one call, so connection set-up is not in the numbers.
        client.clone().simulate(paper_square_simulate(1)).await?;
        let health = HealthClient::new(channel.clone());
        health.clone().check(HealthCheckRequest::default()).await?;

        let simulate = measure(calls, concurrency, max_time, client, |mut c| async move {
            c.simulate(paper_square_simulate(1)).await.map(|_| ())
        })
        .await?;
        println!("load: {}", simulate.line("Simulate(paper-square)", concurrency));
        let check = measure(calls, concurrency, max_time, health, |mut c| async move {
            c.check(HealthCheckRequest::default()).await.map(|_| ())
        })
        .await?;
        println!("load: {}", check.line("Health/Check", concurrency));
        println!(
            "load: Simulate at {:.0} % of the transport's ceiling (Health/Check calls/s), p99 {:.1}× Health/Check's",
            100.0 * simulate.rate() / check.rate(),
            simulate.p(0.99).as_secs_f64() / check.p(0.99).as_secs_f64().max(1e-9),
        );
        shutdown.cancel();
        server.await??;
        anyhow::Ok(())
    })
}

/// One measured load: latencies of the successful calls, failures, wall time.
struct Measured {
    latencies: Vec<Duration>,
    errors: usize,
    wall: Duration,
}

impl Measured {
    fn rate(&self) -> f64 {
        self.latencies.len() as f64 / self.wall.as_secs_f64()
    }

    fn p(&self, q: f64) -> Duration {
        percentile(&self.latencies, q)
    }

    fn line(&self, what: &str, concurrency: usize) -> String {
        format!(
            "{} {what} calls ok, {} failed, concurrency {concurrency}, {:.2} s wall, {:.1} calls/s, \
             p50 {:.2} ms, p99 {:.2} ms, max {:.1} ms, load average {}",
            self.latencies.len(),
            self.errors,
            self.wall.as_secs_f64(),
            self.rate(),
            self.p(0.50).as_secs_f64() * 1e3,
            self.p(0.99).as_secs_f64() * 1e3,
            self.latencies.last().copied().unwrap_or_default().as_secs_f64() * 1e3,
            load_average(),
        )
    }
}

/// `calls` calls of `call` from `concurrency` workers sharing `client`, stopping after `max_time`.
async fn measure<C, F, Fut>(
    calls: usize,
    concurrency: usize,
    max_time: Duration,
    client: C,
    call: F,
) -> anyhow::Result<Measured>
where
    C: Clone + Send + 'static,
    F: Fn(C) -> Fut + Clone + Send + 'static,
    Fut: std::future::Future<Output = Result<(), tonic::Status>> + Send,
{
    let started = Instant::now();
    let next = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let mut workers = Vec::with_capacity(concurrency);
    for _ in 0..concurrency {
        let (client, next, call) = (client.clone(), next.clone(), call.clone());
        workers.push(tokio::spawn(async move {
            let mut latencies = Vec::new();
            let mut errors = 0usize;
            while next.fetch_add(1, std::sync::atomic::Ordering::Relaxed) < calls
                && started.elapsed() < max_time
            {
                let t = Instant::now();
                match call(client.clone()).await {
                    Ok(()) => latencies.push(t.elapsed()),
                    Err(_) => errors += 1,
                }
            }
            (latencies, errors)
        }));
    }
    let mut latencies = Vec::with_capacity(calls);
    let mut errors = 0;
    for w in workers {
        let (l, e) = w.await?;
        latencies.extend(l);
        errors += e;
    }
    let wall = started.elapsed();
    latencies.sort();
    Ok(Measured { latencies, errors, wall })
}
