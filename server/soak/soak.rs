//! The overload and soak run shared by `benches/soak.rs` (10 minutes) and `tests/soak.rs`
//! (30 seconds): the real server in-process on loopback, many concurrent clients each on its own
//! connection mixing valid, invalid, oversized, cancelled (dropped mid-call) and deadline-bound
//! calls, while a probe client times a small paper-square Simulate and the process's RSS is
//! sampled. Every call must be answered: a transport error, `UNAVAILABLE`, `UNKNOWN`, `INTERNAL`
//! or no answer within its bound counts as lost.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use swarmgear_proto::v1::tuning_service_client::TuningServiceClient;
use swarmgear_proto::v1::{self, simulate_request, trajectory};
use swarmgear_server::app::{ServerConfig, serve};
use swarmgear_server::limits::Limits;
use swarmgear_tests::paper_square_simulate;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tonic::Code;
use tonic::transport::Channel;

/// What to run.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// Concurrent clients (one connection each).
    pub clients: usize,
    /// Length of the loaded run.
    pub duration: Duration,
    /// RSS samples before this point of the run are warm-up, not checked.
    pub warm_up: Duration,
}

/// What happened.
#[derive(Debug, Clone, Default)]
pub struct Report {
    /// Calls issued by the load clients, by kind.
    pub issued: BTreeMap<&'static str, u64>,
    /// Answers by kind and status code.
    pub answers: BTreeMap<(&'static str, String), u64>,
    /// Calls without a proper answer (transport error, UNAVAILABLE, UNKNOWN, INTERNAL, timeout).
    pub lost: Vec<String>,
    /// UNAVAILABLE answers among them.
    pub unavailable: u64,
    /// Calls the client cancelled on purpose (dropped mid-call).
    pub cancelled: u64,
    /// RSS samples (seconds into the run, KiB).
    pub rss: Vec<(f64, u64)>,
    /// Probe Simulate latencies idle, before the load.
    pub idle: Vec<Duration>,
    /// Probe Simulate latencies under the load.
    pub loaded: Vec<Duration>,
}

impl Report {
    /// RSS after warm-up, KiB: the [`RssWindows`] of the two halves of the rest of the run.
    pub fn rss_after_warm_up(&self, warm_up: Duration) -> Option<RssWindows> {
        let after: Vec<(f64, u64)> =
            self.rss.iter().copied().filter(|(t, _)| *t >= warm_up.as_secs_f64()).collect();
        let (start, end) = (after.first()?.0, after.last()?.0);
        let middle = (start + end) / 2.0;
        let half =
            |second: bool| after.iter().filter(move |(t, _)| (*t >= middle) == second).map(|(_, k)| *k);
        Some(RssWindows {
            floor: (half(false).min()?, half(true).min()?),
            peak: (half(false).max()?, half(true).max()?),
        })
    }

    /// Total calls issued.
    pub fn total(&self) -> u64 {
        self.issued.values().sum()
    }
}

/// RSS of the first and the second half after warm-up (KiB). The floor (smallest sample) is
/// what the process keeps between bursts: a leak raises it. The peak also counts the requests
/// in flight at a sampling instant (each oversized one is 1.7 MB on both sides of the
/// connection), so it swings by several MiB from sample to sample without any leak.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RssWindows {
    /// Smallest sample of (first half, second half).
    pub floor: (u64, u64),
    /// Largest sample of (first half, second half).
    pub peak: (u64, u64),
}

impl RssWindows {
    /// Whether the floor of the second half is within `fraction` of the first half's, plus
    /// `slack_kib`.
    pub fn flat_within(&self, fraction: f64, slack_kib: u64) -> bool {
        self.floor.1 as f64 <= self.floor.0 as f64 * (1.0 + fraction) + slack_kib as f64
    }
}

/// p-th quantile of sorted latencies.
pub fn percentile(sorted: &[Duration], q: f64) -> Duration {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted.get(i).copied().unwrap_or_default()
}

/// The process's resident set, KiB (Linux `/proc/self/status` VmRSS).
pub fn rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The message limit of the soak's server: 1 MiB, so oversized calls are cheap to send while a
/// small tuning's answer (with its drone schedule, about 200 KiB) still fits.
const MAX_MESSAGE: usize = 1 << 20;
/// How long past its own deadline any call may take to be answered before it counts as lost.
const ANSWER_BOUND: Duration = Duration::from_secs(20);

/// Paper-square Simulate with an explicit leader of `n` samples, 25 ms apart; `backwards` makes
/// sample 1 go back in time (INVALID_ARGUMENT).
fn sampled_simulate(n: usize, backwards: bool) -> v1::SimulateRequest {
    let mut request = paper_square_simulate(1);
    let samples = (0..n)
        .map(|k| {
            let t = if backwards && k == 1 { -1.0 } else { k as f64 * 0.025 };
            v1::TrajectorySample { t, x: 0.001 * k as f64, y: 0.0, z: 1.0, yaw: 0.0 }
        })
        .collect();
    if let Some(simulate_request::Scenario::Swarm(swarm)) = request.scenario.as_mut() {
        swarm.leader = Some(v1::Trajectory {
            kind: Some(trajectory::Kind::Samples(v1::SampledTrajectory { samples })),
            sample_period_s: None,
        });
    }
    request
}

/// A tuning that outlasts the cancelled and deadline-bound calls' 30–100 ms: a particle swarm
/// spends its whole budget (Nelder–Mead converges on paper-square within ~50 evaluations, a few
/// ms, so such a call was often answered before its deadline).
fn long_tuning() -> v1::TuneFormationRequest {
    let mut request = tuning(20_000);
    if let Some(budget) = request.tuning.as_mut().and_then(|t| t.budget.as_mut()) {
        budget.solver = v1::Solver::ParticleSwarm as i32;
    }
    // Linked as a ring: a star's particle populations run in candidate lanes, four times as fast,
    // which brings the call within reach of the shortest deadlines.
    if let Some(v1::topology::Kind::Preset(p)) =
        request.swarm.as_mut().and_then(|s| s.topology.as_mut()).and_then(|t| t.kind.as_mut())
    {
        p.preset = v1::TopologyPreset::Ring as i32;
    }
    request
}

fn tuning(evaluations: u32) -> v1::TuneFormationRequest {
    let simulate = paper_square_simulate(1);
    let Some(simulate_request::Scenario::Swarm(swarm)) = simulate.scenario else { unreachable!() };
    v1::TuneFormationRequest {
        leader: swarm.leader,
        swarm: swarm.swarm,
        tuning: Some(v1::FormationTuning {
            budget: Some(v1::Budget { evaluations: Some(evaluations), starts: Some(1), solver: 0 }),
            ..Default::default()
        }),
        seed: 1,
        schedule: None,
    }
}

/// The call kinds of the mix, with their weights.
const MIX: [(&str, u32); 6] =
    [("valid", 40), ("invalid", 20), ("oversized", 5), ("cancelled", 10), ("deadline", 15), ("tuning", 10)];

/// Runs the soak and returns what it saw.
pub async fn run(settings: Settings) -> anyhow::Result<Report> {
    let listener = TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    let shutdown = CancellationToken::new();
    let config = ServerConfig {
        limits: Limits { max_message_bytes: MAX_MESSAGE, ..Limits::default() },
        ..ServerConfig::default()
    };
    let server = tokio::spawn(serve(listener, config, shutdown.clone()));
    let url = format!("http://{addr}");
    let connect =
        || async { Channel::from_shared(url.clone())?.connect().await.map_err(anyhow::Error::from) };

    let report = Arc::new(Mutex::new(Report::default()));
    let mut probe = TuningServiceClient::new(connect().await?);
    probe.simulate(paper_square_simulate(1)).await?;
    let idle = time_simulates(&mut probe, 200, None).await?;
    let oversized = Arc::new(sampled_simulate(60_000, false));

    let started = Instant::now();
    let end = started + settings.duration;
    let rss_sampler = {
        let report = Arc::clone(&report);
        tokio::spawn(async move {
            while Instant::now() < end {
                if let Some(kib) = rss_kib() {
                    report.lock().expect("report lock").rss.push((started.elapsed().as_secs_f64(), kib));
                }
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
        })
    };
    let mut clients = Vec::with_capacity(settings.clients);
    for worker in 0..settings.clients {
        let client = TuningServiceClient::new(connect().await?);
        let (report, oversized) = (Arc::clone(&report), Arc::clone(&oversized));
        clients.push(tokio::spawn(load_client(client, worker as u64, end, report, oversized)));
    }
    let loaded = time_simulates(&mut probe, u64::MAX, Some(end)).await?;
    for c in clients {
        c.await?;
    }
    rss_sampler.await?;
    shutdown.cancel();
    server.await??;
    let mut report =
        Arc::try_unwrap(report).map_err(|_| anyhow::anyhow!("report still shared"))?.into_inner()?;
    report.idle = idle;
    report.loaded = loaded;
    report.idle.sort();
    report.loaded.sort();
    Ok(report)
}

/// Times sequential paper-square Simulate calls: `count` of them, or until `until`.
async fn time_simulates(
    client: &mut TuningServiceClient<Channel>,
    count: u64,
    until: Option<Instant>,
) -> anyhow::Result<Vec<Duration>> {
    let mut latencies = Vec::new();
    for _ in 0..count {
        if until.is_some_and(|u| Instant::now() >= u) {
            break;
        }
        let t = Instant::now();
        client.simulate(paper_square_simulate(1)).await?;
        latencies.push(t.elapsed());
        if until.is_some() {
            // A probe, not load: a few calls per second are enough for p50/p99.
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
    Ok(latencies)
}

/// One load client: weighted-random calls until `end`.
async fn load_client(
    mut client: TuningServiceClient<Channel>,
    seed: u64,
    end: Instant,
    report: Arc<Mutex<Report>>,
    oversized: Arc<v1::SimulateRequest>,
) {
    // A small LCG: the mix needs no statistical quality, and the clients differ by seed.
    let mut state = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
    let total: u32 = MIX.iter().map(|(_, w)| w).sum();
    while Instant::now() < end {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        let mut pick = ((state >> 33) % u64::from(total)) as u32;
        let kind = MIX
            .iter()
            .find(|(_, w)| {
                pick < *w || {
                    pick -= w;
                    false
                }
            })
            .map_or("valid", |(k, _)| *k);
        let outcome: Result<Result<(), tonic::Status>, tokio::time::error::Elapsed> = match kind {
            "valid" => bounded(client.simulate(paper_square_simulate(1))).await,
            "invalid" => bounded(client.simulate(sampled_simulate(3, true))).await,
            "oversized" => bounded(client.simulate((*oversized).clone())).await,
            "cancelled" => {
                // Dropped mid-call: the server must cancel the job and free its slot.
                let call = client.tune_formation(long_tuning());
                match tokio::time::timeout(Duration::from_millis(30), call).await {
                    Ok(answered) => Ok(answered.map(|_| ())),
                    Err(_) => {
                        let mut r = report.lock().expect("report lock");
                        r.cancelled += 1;
                        *r.issued.entry(kind).or_default() += 1;
                        continue;
                    }
                }
            }
            "deadline" => {
                let mut request = tonic::Request::new(long_tuning());
                request.set_timeout(Duration::from_millis(100));
                bounded(client.tune_formation(request)).await
            }
            _ => bounded(client.tune_formation(tuning(12))).await,
        };
        let mut r = report.lock().expect("report lock");
        *r.issued.entry(kind).or_default() += 1;
        let code = match outcome {
            Err(_) => {
                r.lost.push(format!("{kind}: no answer within {ANSWER_BOUND:?}"));
                continue;
            }
            Ok(Ok(())) => Code::Ok,
            Ok(Err(status)) => status.code(),
        };
        if matches!(code, Code::Unavailable | Code::Unknown | Code::Internal) {
            r.lost.push(format!("{kind}: {code:?}"));
            r.unavailable += u64::from(code == Code::Unavailable);
        }
        *r.answers.entry((kind, format!("{code:?}"))).or_default() += 1;
    }
}

async fn bounded<T>(
    call: impl Future<Output = Result<tonic::Response<T>, tonic::Status>>,
) -> Result<Result<(), tonic::Status>, tokio::time::error::Elapsed> {
    tokio::time::timeout(ANSWER_BOUND, call).await.map(|r| r.map(|_| ()))
}

/// The report as the lines the bench prints.
pub fn summary(report: &Report, settings: &Settings) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let _ = writeln!(
        s,
        "soak: {} clients, {:.0} s, {} calls ({:.0}/s), {} lost, {} UNAVAILABLE, {} cancelled by the client",
        settings.clients,
        settings.duration.as_secs_f64(),
        report.total(),
        report.total() as f64 / settings.duration.as_secs_f64(),
        report.lost.len(),
        report.unavailable,
        report.cancelled
    );
    for ((kind, code), n) in &report.answers {
        let _ = writeln!(s, "  {kind:>9} {code}: {n}");
    }
    if let Some(w) = report.rss_after_warm_up(settings.warm_up) {
        let first = report.rss.first().map_or(0, |r| r.1);
        let pct = |(a, b): (u64, u64)| (b as f64 / a as f64 - 1.0) * 100.0;
        let _ = writeln!(
            s,
            "  RSS: {first} KiB at start; after {:.0} s warm-up, floor {} -> {} KiB ({:+.1} %), peak {} -> {} KiB ({:+.1} %), first half -> second half",
            settings.warm_up.as_secs_f64(),
            w.floor.0,
            w.floor.1,
            pct(w.floor),
            w.peak.0,
            w.peak.1,
            pct(w.peak),
        );
    }
    let step = (report.rss.len() / 12).max(1);
    let trace: Vec<String> = report
        .rss
        .iter()
        .step_by(step)
        .map(|(t, kib)| format!("{t:.0}s {:.1}", *kib as f64 / 1024.0))
        .collect();
    let _ = writeln!(s, "  RSS over the run, MiB: {}", trace.join(", "));
    let _ = writeln!(
        s,
        "  Simulate(paper-square) idle: {} calls, p50 {:.2} ms, p99 {:.2} ms; under load: {} calls, p50 {:.2} ms, p99 {:.2} ms",
        report.idle.len(),
        ms(percentile(&report.idle, 0.5)),
        ms(percentile(&report.idle, 0.99)),
        report.loaded.len(),
        ms(percentile(&report.loaded, 0.5)),
        ms(percentile(&report.loaded, 0.99)),
    );
    for l in report.lost.iter().take(20) {
        let _ = writeln!(s, "  lost: {l}");
    }
    s
}
