//! Criterion benchmarks of the gait tuner: the default request (both gait types, 60 evaluations
//! each over 2 starts, 4 seeded 1 m walks per evaluation) — target ≤ 2 s — and one evaluation.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use swarmgear_optimizer::gait_tuning::{GaitTuningRequest, evaluate_gait, tune_gait};
use swarmgear_optimizer::run_control::RunControl;

fn gait_tuning(c: &mut Criterion) {
    let request = GaitTuningRequest::default();
    let mut group = c.benchmark_group("gait");
    group.sample_size(10);
    group.bench_function("tune_default_both_types", |b| {
        b.iter(|| tune_gait(black_box(&request), RunControl::default()).map(|r| r.evaluations))
    });
    let paper = request.paper_best_params();
    group.bench_function("evaluate_paper_best_4_trials", |b| {
        b.iter(|| evaluate_gait(black_box(&request), black_box(&paper)).map(|e| e.cost))
    });
    group.finish();
}

criterion_group!(benches, gait_tuning);
criterion_main!(benches);
