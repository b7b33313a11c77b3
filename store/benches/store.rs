//! The store's throughput and latency on a 10⁶-trial study, on SQLite and (when
//! `SWARMGEAR_TEST_POSTGRES` holds a server URL) PostgreSQL: appending in batches of 512, a
//! 100-trial page at random positions by id and by objective (criterion's mean, and p50/p99 from
//! 1000 timed pages), the convergence curve, and the store's size per 10⁶ trials.
//!
//! `SWARMGEAR_BENCH_TRIALS` changes the study's size (default 1 000 000).

use std::hint::black_box;
use std::str::FromStr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use sqlx::postgres::PgPool;
use swarmgear_store::{
    NewStudy, NewTrial, PageRequest, Store, StudyKind, TrialFilter, TrialOrder, TrialState,
};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn batch(rng: &mut Rng, n: usize) -> Vec<NewTrial> {
    (0..n)
        .map(|i| {
            let failed = rng.next().is_multiple_of(20);
            NewTrial {
                scope: (i % 4) as u32,
                phase: format!("search:{}", i % 8),
                params: ["mass_kg", "damping_n_s_m", "stiffness_n_m", "velocity_gain_n_s_m"]
                    .iter()
                    .map(|n| (n.to_string(), rng.unit() * 4.0))
                    .collect(),
                objective: if failed { f64::INFINITY } else { rng.unit() * 10.0 },
                terms: ["tracking", "spacing", "effort", "smoothness", "overshoot", "settling", "collisions"]
                    .iter()
                    .map(|n| (n.to_string(), rng.unit()))
                    .collect(),
                state: if failed { TrialState::Failed } else { TrialState::Complete },
            }
        })
        .collect()
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    sorted[((sorted.len() as f64 * p) as usize).min(sorted.len() - 1)]
}

/// A 100-trial page from a random position; the bench builds the position's token itself.
fn random_page(rng: &mut Rng, trials: u64, order: TrialOrder) -> (TrialFilter, PageRequest) {
    let token = match order {
        TrialOrder::Id => format!("i1.{}", rng.next() % trials),
        TrialOrder::Objective => format!("o1.{:016x}.0", (rng.unit() * 10.0).to_bits()),
    };
    (TrialFilter { order, ..Default::default() }, PageRequest { size: 100, token })
}

fn bench_backend(
    c: &mut Criterion,
    rt: &tokio::runtime::Runtime,
    name: &str,
    store: Arc<dyn Store>,
    trials: u64,
) {
    let id = "bench";
    rt.block_on(async {
        let study = NewStudy {
            id: id.into(),
            request_id: String::new(),
            display_name: "bench".into(),
            kind: StudyKind::Formation,
            labels: Default::default(),
            seed: 1,
            request: vec![0; 64],
        };
        store.create_study(study).await.unwrap();
        let mut rng = Rng(1);
        let batches: Vec<Vec<NewTrial>> =
            (0..trials.div_ceil(512)).map(|b| batch(&mut rng, (trials - b * 512).min(512) as usize)).collect();
        let start = Instant::now();
        for b in &batches {
            store.append_trials(id, "formation", b).await.unwrap();
        }
        let took = start.elapsed();
        println!(
            "{name}: appended {trials} trials in batches of 512 in {:.1} s: {:.0} trials/s",
            took.as_secs_f64(),
            trials as f64 / took.as_secs_f64()
        );
        for order in [TrialOrder::Id, TrialOrder::Objective] {
            let mut rng = Rng(2);
            let mut times = Vec::with_capacity(1000);
            for _ in 0..1000 {
                let (filter, page) = random_page(&mut rng, trials, order);
                let start = Instant::now();
                let got = store.list_trials(id, &filter, &page).await.unwrap();
                times.push(start.elapsed());
                black_box(got);
            }
            times.sort();
            println!(
                "{name}: list_trials page of 100 by {order:?}: p50 {:.2} ms, p99 {:.2} ms (1000 random positions)",
                percentile(&times, 0.5).as_secs_f64() * 1e3,
                percentile(&times, 0.99).as_secs_f64() * 1e3
            );
        }
        let start = Instant::now();
        let curve = store.convergence(id, 1000).await.unwrap();
        println!(
            "{name}: convergence over {trials} trials: {:.0} ms ({} improvements)",
            start.elapsed().as_secs_f64() * 1e3,
            curve.len()
        );
    });
    let mut group = c.benchmark_group(name);
    group.sample_size(20).measurement_time(Duration::from_secs(5));
    for order in [TrialOrder::Id, TrialOrder::Objective] {
        let mut rng = Rng(3);
        group.bench_function(format!("list_trials_100_by_{order:?}"), |b| {
            b.iter(|| {
                let (filter, page) = random_page(&mut rng, trials, order);
                rt.block_on(store.list_trials(id, &filter, &page)).unwrap()
            })
        });
    }
    group.sample_size(10);
    group.bench_function("convergence", |b| b.iter(|| rt.block_on(store.convergence(id, 1000)).unwrap()));
    group.finish();
}

fn benches(c: &mut Criterion) {
    let trials: u64 =
        std::env::var("SWARMGEAR_BENCH_TRIALS").ok().and_then(|v| v.parse().ok()).unwrap_or(1_000_000);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.db");
    let store = rt.block_on(swarmgear_store::open(&format!("sqlite://{}", path.display()))).unwrap();
    bench_backend(c, &rt, "sqlite", store, trials);
    let size: u64 = ["", "-wal"]
        .iter()
        .filter_map(|s| std::fs::metadata(format!("{}{s}", path.display())).ok())
        .map(|m| m.len())
        .sum();
    println!("sqlite: file (with its WAL) {:.0} MB for {trials} trials", size as f64 / 1e6);

    let Ok(server) = std::env::var("SWARMGEAR_TEST_POSTGRES") else {
        println!("postgres: skipped (SWARMGEAR_TEST_POSTGRES is not set; scripts/postgres.sh start)");
        return;
    };
    let name = format!("bench_{}", std::process::id());
    let admin = rt
        .block_on(PgPool::connect_with(sqlx::postgres::PgConnectOptions::from_str(&server).unwrap()))
        .unwrap();
    let size_of = |db: &str| -> i64 {
        rt.block_on(sqlx::query_scalar("SELECT pg_database_size($1)").bind(db.to_owned()).fetch_one(&admin))
            .unwrap()
    };
    rt.block_on(sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}"))).execute(&admin)).unwrap();
    let url = format!("{}/{name}", server.rsplit_once('/').unwrap().0);
    let store = rt.block_on(swarmgear_store::open(&url)).unwrap();
    let before = size_of(&name);
    bench_backend(c, &rt, "postgres", store.clone(), trials);
    let after = size_of(&name);
    println!("postgres: pg_database_size grew {:.0} MB for {trials} trials", (after - before) as f64 / 1e6);
    drop(store);
    rt.block_on(
        sqlx::query(sqlx::AssertSqlSafe(format!("DROP DATABASE {name} WITH (FORCE)"))).execute(&admin),
    )
    .unwrap();
}

criterion_group!(store, benches);
criterion_main!(store);
