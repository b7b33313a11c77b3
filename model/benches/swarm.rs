//! Swarm simulator speed: the paper-square star run (3 followers, 857 steps, with drones, metrics
//! path; target ≤ 50 µs) and a 1000-follower ring for 60 s (target ≥ 60 million follower-steps/s).
//!
//! Every scenario runs `Simulator::run_metrics` with three metric sets:
//! - `all_metrics`: `MetricsOptions::default()` (anchor and planned-path errors, speeds, overshoot,
//!   setpoint rates, minimum separation, swarm response delay);
//! - `optimizer_metrics`: what the formation optimizer requests per evaluation (path errors and
//!   response delay off; anchor errors, speeds, overshoot, setpoint rates and separation on);
//! - `lean_metrics`: also without separation (anchor errors, speeds, overshoot, setpoint rates).
//!
//! The paper-square runs take the symmetric-star kernel (pass-through filter, noise-free drones,
//! world frame); the ring runs the fused RK4. For load-independent instruction counts of the same
//! scenarios use `examples/profile_swarm.rs` under `valgrind --tool=callgrind`.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::swarm::{Simulator, SwarmConfig};

#[path = "support/scenarios.rs"]
mod scenarios;
use scenarios::{lean, optimizer};

fn paper_square(c: &mut Criterion) {
    let cfg = scenarios::paper_square().expect("valid paper-square scenario");
    let mut sim = Simulator::new(&cfg).expect("valid paper-square config");
    let mut g = c.benchmark_group("paper_square");
    g.bench_function("all_metrics", |b| {
        b.iter(|| black_box(sim.run_metrics(&mut PassThrough).expect("runs")))
    });
    for (name, metrics) in
        [("optimizer_metrics", optimizer(cfg.metrics)), ("lean_metrics", lean(cfg.metrics))]
    {
        let mut sim = Simulator::new(&SwarmConfig { metrics, ..cfg.clone() }).expect("valid config");
        g.bench_function(name, |b| b.iter(|| black_box(sim.run_metrics(&mut PassThrough).expect("runs"))));
    }
    g.finish();
}

fn ring_1000(c: &mut Criterion) {
    let n = 1000;
    let cfg = scenarios::ring(n).expect("valid ring scenario");
    let steps = cfg.leader.len();
    let mut g = c.benchmark_group("ring_1000_60s");
    g.sample_size(10);
    g.throughput(Throughput::Elements((n * steps) as u64));
    let mut sim = Simulator::new(&cfg).expect("valid ring config");
    g.bench_function("all_metrics", |b| {
        b.iter(|| black_box(sim.run_metrics(&mut PassThrough).expect("runs")))
    });
    for (name, metrics) in
        [("optimizer_metrics", optimizer(cfg.metrics)), ("lean_metrics", lean(cfg.metrics))]
    {
        let mut sim = Simulator::new(&SwarmConfig { metrics, ..cfg.clone() }).expect("valid ring config");
        g.bench_function(name, |b| b.iter(|| black_box(sim.run_metrics(&mut PassThrough).expect("runs"))));
    }
    g.finish();
}

criterion_group!(benches, paper_square, ring_1000);
criterion_main!(benches);
