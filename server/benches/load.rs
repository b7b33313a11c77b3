//! Load benchmark (not a test): the server in-process on loopback, many concurrent `Simulate`
//! calls on the SPEC's paper-square, bounded in count and time; prints throughput and p50/p99.
//!
//! Run with `cargo bench -p swarmgear-server --bench load` (release profile). Settings through
//! the environment: `LOAD_CALLS` (default 400), `LOAD_CONCURRENCY` (default 16),
//! `LOAD_MAX_SECONDS` (default 60; the run stops issuing calls after it). With `-- --quick` the
//! defaults shrink to 100 calls and 20 s (an explicit environment setting still wins). The line
//! printed ends with the machine's 1-minute load average, since wall-clock latencies on a shared
//! machine mean little without it.

use std::time::{Duration, Instant};

use swarmgear_proto::v1::tuning_service_client::TuningServiceClient;
use swarmgear_proto::v1::{self, simulate_request, swarm_simulation};
use swarmgear_server::app::{ServerConfig, serve};
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tonic::transport::Channel;

fn paper_square() -> v1::SimulateRequest {
    v1::SimulateRequest {
        scenario: Some(simulate_request::Scenario::Swarm(v1::SwarmSimulation {
            leader: Some(v1::Trajectory {
                kind: Some(v1::trajectory::Kind::PaperSquare(v1::PaperSquare::default())),
                sample_period_s: None,
            }),
            swarm: Some(v1::SwarmSetup {
                topology: Some(v1::Topology {
                    kind: Some(v1::topology::Kind::Preset(v1::PresetTopology {
                        preset: v1::TopologyPreset::Star as i32,
                        followers: 3,
                    })),
                }),
                ..Default::default()
            }),
            controller: Some(swarm_simulation::Controller::Impedance(v1::ImpedanceParams {
                mass_kg: 1.9,
                damping_n_s_m: 12.6,
                stiffness_n_m: 20.88,
                velocity_gain_n_s_m: -12.0,
                ..Default::default()
            })),
        })),
        seed: 1,
        include_trace: false,
    }
}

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
        let client = TuningServiceClient::new(channel);

        // Warm-up: one call, so connection set-up is not in the numbers.
        client.clone().simulate(paper_square()).await?;

        let started = Instant::now();
        let next = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let mut workers = Vec::with_capacity(concurrency);
        for _ in 0..concurrency {
            let (mut client, next) = (client.clone(), next.clone());
            workers.push(tokio::spawn(async move {
                let mut latencies = Vec::new();
                let mut errors = 0usize;
                while next.fetch_add(1, std::sync::atomic::Ordering::Relaxed) < calls
                    && started.elapsed() < max_time
                {
                    let t = Instant::now();
                    match client.simulate(paper_square()).await {
                        Ok(_) => latencies.push(t.elapsed()),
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
        let done = latencies.len();
        println!(
            "load: {done} Simulate(paper-square) calls ok, {errors} failed, concurrency {concurrency}, \
             {:.2} s wall, {:.1} calls/s, p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms, load average {}",
            wall.as_secs_f64(),
            done as f64 / wall.as_secs_f64(),
            percentile(&latencies, 0.50).as_secs_f64() * 1e3,
            percentile(&latencies, 0.99).as_secs_f64() * 1e3,
            latencies.last().copied().unwrap_or_default().as_secs_f64() * 1e3,
            load_average(),
        );
        shutdown.cancel();
        server.await??;
        anyhow::Ok(())
    })
}
