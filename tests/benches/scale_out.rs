//! Scale-out figures against the PostgreSQL test server (`SWARMGEAR_TEST_POSTGRES`, as
//! `scripts/postgres.sh start` prints it; without it the bench says so and stops):
//!
//! 1. speed-up of a compute-bound 24-candidate sweep on one replica from `--workers 1` to
//!    `--workers 2` (the server binary `cargo test --workspace` builds, or the one
//!    `SWARMGEAR_SERVER_BINARY` names, e.g. `target/release/swarmgear-server`);
//! 2. per-unit queue overhead of units that do no compute: from the handler's start (graphile
//!    has fetched and locked the job) through the fenced claim to the outcome committed, p50/p99;
//! 3. the queue's throughput with 100 worker tasks doing no compute (units/s).
//!
//! `cargo bench -p swarmgear-tests --bench scale_out`

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use graphile_worker::{IntoTaskHandlerResult, TaskHandler, WorkerContext, WorkerOptions};
use serde::{Deserialize, Serialize};
use swarmgear_proto::google::longrunning::WaitOperationRequest;
use swarmgear_proto::google::longrunning::operations_client::OperationsClient;
use swarmgear_proto::v1::study_service_client::StudyServiceClient;
use swarmgear_proto::v1::{self, create_study_request::Spec};
use swarmgear_server::cluster::units::{UnitOutcome, Units};
use swarmgear_store::{NewStudy, Store, StudyKind};
use swarmgear_tests::ServerProcess;

const NOOP_UNITS: u32 = 2000;
const NOOP_WORKERS: usize = 100;

async fn fresh_database(server: &str, tag: &str) -> String {
    let name = format!("bench_{tag}_{}", std::process::id());
    let admin = sqlx::PgPool::connect(server).await.expect("the PostgreSQL test server answers");
    let _ = sqlx::query(sqlx::AssertSqlSafe(format!("DROP DATABASE IF EXISTS {name}"))).execute(&admin).await;
    sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
        .execute(&admin)
        .await
        .expect("created");
    admin.close().await;
    let (base, _) = server.rsplit_once('/').expect("a URL with a database");
    format!("{base}/{name}")
}

/// 23 link graphs over three followers and the APF, `evaluations` per candidate in 20 starts.
fn sweep(evaluations: u32) -> v1::TuneFormationRequest {
    let mut request = swarmgear_tests::paper_square_sweep(23, evaluations, 3);
    if let Some(b) = request.tuning.as_mut().and_then(|t| t.budget.as_mut()) {
        b.starts = Some(20);
    }
    request
}

async fn sweep_seconds(server: &str, workers: usize, env: &[(&str, &str)]) -> f64 {
    let store = fresh_database(server, &format!("speedup{workers}_{}", env.len())).await;
    let args = ["--store", &store, "--workers", &workers.to_string(), "--lease-s", "5"];
    let replica = ServerProcess::start_with_env(&args, env).expect("replica starts");
    let channel =
        tonic::transport::Channel::from_shared(replica.endpoint()).unwrap().connect().await.unwrap();
    let mut studies = StudyServiceClient::new(channel.clone());
    let mut ops = OperationsClient::new(channel);
    let started = Instant::now();
    let op = studies
        .create_study(v1::CreateStudyRequest {
            spec: Some(Spec::Formation(sweep(2000))),
            ..Default::default()
        })
        .await
        .expect("starts")
        .into_inner();
    loop {
        let op = ops
            .wait_operation(WaitOperationRequest {
                name: op.name.clone(),
                timeout: Some(prost_types::Duration { seconds: 5, nanos: 0 }),
            })
            .await
            .expect("wait answers")
            .into_inner();
        if op.done {
            assert!(matches!(
                op.result,
                Some(swarmgear_proto::google::longrunning::operation::Result::Response(_))
            ));
            return started.elapsed().as_secs_f64();
        }
    }
}

/// Per-unit latencies of the no-op handler, s.
#[derive(Debug, Clone, Default)]
struct Latencies(Arc<Mutex<Vec<f64>>>);

#[derive(Clone, Debug)]
struct Noop {
    units: Units,
    latencies: Latencies,
}

/// A unit that does no compute: claim, record, done (what the real handler costs beside its work).
#[derive(Debug, Serialize, Deserialize)]
struct NoopUnit {
    study: String,
    index: u32,
}

impl TaskHandler for NoopUnit {
    const IDENTIFIER: &'static str = swarmgear_server::cluster::units::UNIT_TASK;

    async fn run(self, ctx: WorkerContext) -> impl IntoTaskHandlerResult {
        let noop = ctx.get_ext::<Noop>().cloned().ok_or("no extension")?;
        let started = Instant::now();
        let token =
            noop.units.claim(&self.study, self.index, ctx.worker_id()).await.map_err(|e| e.to_string())?;
        if let Some(token) = token {
            noop.units
                .record(&self.study, self.index, token, &UnitOutcome::Succeeded(Vec::new()))
                .await
                .map_err(|e| e.to_string())?;
        }
        noop.latencies.0.lock().unwrap().push(started.elapsed().as_secs_f64());
        Ok::<(), String>(())
    }
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// `studies × per_study` no-op units run by `workers` worker tasks (the store's pool sized for
/// them): the wall time and the sorted per-unit latencies, s.
async fn noop_queue(
    server: &str,
    tag: &str,
    workers: usize,
    studies: u32,
    per_study: u32,
) -> (f64, Vec<f64>) {
    let url = fresh_database(server, tag).await;
    let options = swarmgear_store::postgres::PgOptions {
        max_connections: u32::try_from(workers).unwrap_or(100).clamp(2, 60),
        ..Default::default()
    };
    let store = swarmgear_store::postgres::PgStore::open_with(&url, &options).await.expect("store");
    let mut ids = Vec::new();
    for s in 0..studies {
        let study = store
            .create_study(NewStudy {
                id: format!("noop{s}"),
                request_id: String::new(),
                display_name: "no-op units".into(),
                kind: StudyKind::Sweep,
                labels: Default::default(),
                seed: 0,
                request: Vec::new(),
            })
            .await
            .expect("study");
        ids.push(study.study.id);
    }
    let units = Units::new(store.pool().clone(), store.location().to_owned());
    let latencies = Latencies::default();
    let pool = sqlx::postgres::PgPoolOptions::new().max_connections(20).connect(&url).await.unwrap();
    let shutdown = tokio_util::sync::CancellationToken::new();
    let worker = WorkerOptions::default()
        .pg_pool(pool)
        .schema("graphile_worker")
        .concurrency(workers)
        .define_job::<NoopUnit>()
        .add_extension(Noop { units: units.clone(), latencies: latencies.clone() })
        .listen_os_shutdown_signals(false)
        .shutdown_signal(shutdown.clone().cancelled_owned())
        .init()
        .await
        .expect("queue");
    let started = Instant::now();
    for id in &ids {
        units.plan(id, per_study).await.expect("planned");
    }
    let run = tokio::spawn(async move { worker.run().await });
    let total = (studies * per_study) as usize;
    while latencies.0.lock().unwrap().len() < total {
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let wall = started.elapsed().as_secs_f64();
    shutdown.cancel();
    let _ = run.await;
    let mut l = latencies.0.lock().unwrap().clone();
    l.sort_by(f64::total_cmp);
    (wall, l)
}

fn main() {
    let Ok(server) = std::env::var("SWARMGEAR_TEST_POSTGRES") else {
        println!("scale_out bench skipped: SWARMGEAR_TEST_POSTGRES is not set (scripts/postgres.sh start)");
        return;
    };
    let runtime = tokio::runtime::Runtime::new().expect("runtime");
    runtime.block_on(async {
        let (wall, l) = noop_queue(&server, "overhead", 1, 1, 300).await;
        println!(
            "queue overhead, one worker, no compute: 300 units in {wall:.2} s; claim→outcome committed \
             p50 {:.2} ms, p99 {:.2} ms; {:.2} ms per unit end to end (fetch, claim, record, complete)",
            quantile(&l, 0.5) * 1e3,
            quantile(&l, 0.99) * 1e3,
            wall / 300.0 * 1e3
        );
        let (wall, l) = noop_queue(&server, "throughput", NOOP_WORKERS, 20, NOOP_UNITS / 20).await;
        println!(
            "queue throughput, {NOOP_WORKERS} worker tasks, no compute: {NOOP_UNITS} units of 20 studies in {wall:.2} s \
             = {:.0} units/s; claim→outcome committed p50 {:.2} ms, p99 {:.2} ms",
            f64::from(NOOP_UNITS) / wall,
            quantile(&l, 0.5) * 1e3,
            quantile(&l, 0.99) * 1e3
        );
        for rayon in ["default", "1"] {
            let env: &[(&str, &str)] = if rayon == "1" { &[("RAYON_NUM_THREADS", "1")] } else { &[] };
            let one = sweep_seconds(&server, 1, env).await;
            let two = sweep_seconds(&server, 2, env).await;
            println!(
                "24-candidate sweep on one replica (rayon threads per unit: {rayon}): --workers 1 {one:.2} s, \
                 --workers 2 {two:.2} s, speed-up {:.2}x",
                one / two
            );
        }
    });
}
