//! What recording a study costs a paper-square formation tuning — the default request (SPEC §6
//! scenario, star of three, Nelder–Mead from two starts, converging in ≈ 90 evaluations) and a
//! particle-swarm tuning of the same scenario spending 2000 evaluations: the same tuning with no
//! journal, and with a journal into a fresh study on SQLite and (when `SWARMGEAR_TEST_POSTGRES`
//! names a server) PostgreSQL, timed from the tuning's start to the last trial committed.
//! The runs alternate (plain, SQLite, PostgreSQL, plain, …) so machine noise hits all alike;
//! medians of `SWARMGEAR_BENCH_RUNS` (default 40) runs are printed with the overhead.
//!
//! `cargo bench -p swarmgear-store --bench recording`

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use swarmgear_optimizer::formation::{FormationRequest, tune_formation};
use swarmgear_optimizer::run_control::RunControl;
use swarmgear_store::{NewStudy, Store, StudyKind, journal};

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

async fn recorded(store: &Arc<dyn Store>, request: &FormationRequest, n: usize) -> (Duration, u64) {
    let id = format!("bench{n:08}{}", std::process::id());
    let study = NewStudy {
        id: id.clone(),
        request_id: String::new(),
        display_name: "recording bench".into(),
        kind: StudyKind::Formation,
        labels: BTreeMap::new(),
        seed: request.seed,
        request: vec![0; 64],
    };
    store.create_study(study).await.expect("created");
    store.mark_running(&id, "formation", 240, false).await.expect("running");
    let started = Instant::now();
    let (journal, writer) = journal::start(Arc::clone(store), id.clone(), "formation".into(), &[]);
    let tuned = {
        let journal = Arc::clone(&journal);
        let request = request.clone();
        tokio::task::spawn_blocking(move || {
            tune_formation(&request, None, RunControl { journal: Some(&*journal), ..RunControl::default() })
        })
        .await
        .expect("joined")
        .expect("tuned")
    };
    journal.close();
    writer.finished().await;
    let elapsed = started.elapsed();
    let evaluations = store.get_study(&id).await.expect("study").evaluations;
    let expected = tuned.evaluations + tuned.reference.as_ref().map_or(0, |r| r.evaluations);
    assert_eq!(evaluations, expected as u64, "every evaluation recorded");
    (elapsed, evaluations)
}

fn main() {
    let runs: usize = std::env::var("SWARMGEAR_BENCH_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(40);
    let runtime = tokio::runtime::Runtime::new().expect("runtime");
    let dir = tempfile::tempdir().expect("tempdir");
    runtime.block_on(async {
        let mut stores: Vec<(&str, Arc<dyn Store>)> = Vec::new();
        let sqlite = format!("sqlite://{}", dir.path().join("bench.db").display());
        stores.push(("SQLite", swarmgear_store::open(&sqlite).await.expect("sqlite")));
        match std::env::var("SWARMGEAR_TEST_POSTGRES") {
            Ok(url) if !url.is_empty() => {
                let admin = sqlx::PgPool::connect(&url).await.expect("PostgreSQL answers");
                let name = format!("bench_recording_{}", std::process::id());
                sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
                    .execute(&admin)
                    .await
                    .expect("db");
                let (base, _) = url.rsplit_once('/').expect("a database in the URL");
                stores.push((
                    "PostgreSQL",
                    swarmgear_store::open(&format!("{base}/{name}")).await.expect("pg"),
                ));
            }
            _ => {
                println!("PostgreSQL skipped: SWARMGEAR_TEST_POSTGRES is not set (scripts/postgres.sh start)")
            }
        }
        use swarmgear_optimizer::formation::{Budget, SolverChoice};
        let particle_swarm = FormationRequest {
            budget: Budget { max_evaluations: 2000, starts: 2, reference_evaluations: 40 },
            solver: SolverChoice::ParticleSwarm { particles: 10 },
            ..FormationRequest::default()
        };
        for (label, request) in
            [("default (Nelder–Mead)", FormationRequest::default()), ("particle swarm, 2000", particle_swarm)]
        {
            compare(label, &request, &stores, runs).await;
        }
    });
}

async fn compare(label: &str, request: &FormationRequest, stores: &[(&str, Arc<dyn Store>)], runs: usize) {
    let mut plain = Vec::new();
    let mut with: Vec<Vec<Duration>> = vec![Vec::new(); stores.len()];
    let mut evaluations = 0;
    let salt = label.len() * 1_000_000;
    for n in 0..runs + 2 {
        let started = Instant::now();
        let r = {
            let request = request.clone();
            tokio::task::spawn_blocking(move || tune_formation(&request, None, RunControl::default()))
                .await
                .expect("joined")
                .expect("tuned")
        };
        let t = started.elapsed();
        std::hint::black_box(r);
        for (k, (_, store)) in stores.iter().enumerate() {
            let (t, e) = recorded(store, request, salt + n * stores.len() + k).await;
            evaluations = e;
            if n >= 2 {
                with[k].push(t);
            }
        }
        // The first two rounds warm caches and connections.
        if n >= 2 {
            plain.push(t);
        }
    }
    let base = median(plain);
    println!("paper-square, {label}: {evaluations} evaluations, medians of {runs} alternating runs:");
    println!("  no recording      {:8.2} ms", base.as_secs_f64() * 1e3);
    for ((name, _), times) in stores.iter().zip(with) {
        let t = median(times);
        let overhead = (t.as_secs_f64() / base.as_secs_f64() - 1.0) * 100.0;
        println!(
            "  {name:<10}        {:8.2} ms   recording overhead {overhead:+.1} %",
            t.as_secs_f64() * 1e3
        );
    }
}
