//! Walker throughput: a 1 m type-2 walk with the default noise (the paper's best setting) and a
//! 1 m type-1 trot, metrics only (what the gait optimizer calls) and with full recording.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use swarmgear_model::gait::{GaitParams, generate_schedule};
use swarmgear_model::walker::{WalkerConfig, simulate_walk, simulate_walk_metrics};

fn walks(c: &mut Criterion) {
    let cfg = WalkerConfig::default().with_seed(7);
    let type2 = GaitParams::paper_type2().covering(&cfg.robot, 1.0).expect("paper type-2 gait covers 1 m");
    let type1 = GaitParams::paper_type1().covering(&cfg.robot, 1.0).expect("type-1 gait covers 1 m");
    c.bench_function("walker/type2_1m_noise_metrics", |b| {
        b.iter(|| simulate_walk_metrics(black_box(&cfg), black_box(&type2)))
    });
    c.bench_function("walker/type2_1m_noise_full", |b| {
        b.iter(|| simulate_walk(black_box(&cfg), black_box(&type2)))
    });
    c.bench_function("walker/type2_1m_schedule_only", |b| {
        b.iter(|| generate_schedule(black_box(&cfg.robot), black_box(&cfg.servos), black_box(&type2)))
    });
    c.bench_function("walker/type1_1m_noise_metrics", |b| {
        b.iter(|| simulate_walk_metrics(black_box(&cfg), black_box(&type1)))
    });
}

criterion_group!(benches, walks);
criterion_main!(benches);
