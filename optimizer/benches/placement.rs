//! Criterion benchmarks of constrained placement: the per-step safety filter for three followers
//! (target ≤ 100 µs per step), the filter at scale (a grid flying a 4 m line and a grid of
//! neighbour swaps at 3, 12, 100 and 1000 followers, decomposed against the all-in-one QP; targets
//! ≤ 1 ms per step at 100 and ≤ 15 ms at 1000) and formation slot placement (target ≤ 50 ms at 100
//! followers, ≤ 1 s at 1000).

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use swarmgear_model::Vec3;
use swarmgear_model::command_filter::{CommandFilter, FilterContext};
use swarmgear_optimizer::placement::scenarios::{FilterScenario, slot_grid};
use swarmgear_optimizer::placement::{
    FilterStrategy, HalfSpace, SafetyFilter, SafetyFilterSettings, SlotSettings, place_slots,
};

/// Three followers on the paper-square triangle (circumradius 0.6 m), two of them squeezed so the
/// separation row is active, with a geofence ceiling; nominal setpoints pull them together.
fn safety_filter_3(c: &mut Criterion) {
    let settings = SafetyFilterSettings {
        geofence: vec![HalfSpace::new([0.0, 0.0, 1.0], 2.5), HalfSpace::new([0.0, 0.0, -1.0], -0.2)],
        ..Default::default()
    };
    let mut filter = SafetyFilter::new(settings).expect("valid settings");
    let prev = [Vec3::new(0.6, 0.0, 1.0), Vec3::new(-0.3, 0.52, 1.0), Vec3::new(-0.3, 0.08, 1.0)];
    let nominal = [Vec3::new(0.58, 0.0, 1.0), Vec3::new(-0.3, 0.49, 1.0), Vec3::new(-0.3, 0.11, 1.0)];
    let step = |filter: &mut SafetyFilter, t: f64, nominal: &[Vec3; 3]| {
        let ctx = FilterContext {
            t,
            dt: 0.025,
            leader_position: Vec3::new(0.0, 0.0, 0.0),
            positions: &prev,
            velocities: &prev,
            previous_setpoints: &prev,
        };
        let mut sp = *nominal;
        filter.filter(&ctx, &mut sp).expect("feasible step");
        sp
    };
    step(&mut filter, 0.0, &nominal);
    let report = filter.last_report();
    eprintln!(
        "safety filter, constrained step: {} iterations, {} active constraints, max correction {:.4} m",
        report.iterations,
        report.active.len(),
        report.max_correction
    );
    // Median of single calls: on a shared, loaded machine criterion's mean includes the time the
    // thread is preempted, the median of short calls does not.
    let mut calls: Vec<std::time::Duration> = (0..2000)
        .map(|k| {
            let t0 = std::time::Instant::now();
            black_box(step(&mut filter, 1.0 + k as f64 * 0.025, black_box(&nominal)));
            t0.elapsed()
        })
        .collect();
    calls.sort();
    eprintln!("safety filter, constrained step: median of 2000 single calls {:?}", calls[1000]);
    let mut t = 100.0;
    c.bench_function("safety_filter_3_followers_step_constrained", |b| {
        b.iter(|| {
            t += 0.025;
            black_box(step(&mut filter, t, black_box(&nominal)))
        })
    });
    // Nominal steps that are already safe (the usual case in formation flight) skip the solver.
    let safe = [prev[0] + Vec3::new(0.005, 0.0, 0.0), prev[1], prev[2] + Vec3::new(0.0, -0.005, 0.0)];
    c.bench_function("safety_filter_3_followers_step_safe_nominal", |b| {
        b.iter(|| {
            t += 0.025;
            black_box(step(&mut filter, t, black_box(&safe)))
        })
    });
}

/// The filter over whole flights: µs per step of each strategy, and the ratio to the all-in-one
/// QP where that is affordable (its n² rows make it minutes per flight at 1000 followers).
fn safety_filter_scale(c: &mut Criterion) {
    let settings = SafetyFilterSettings { leader_clearance: None, ..Default::default() };
    let mut group = c.benchmark_group("safety_filter_flight");
    group.sample_size(10).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_millis(500));
    let strategies = [FilterStrategy::Decomposed, FilterStrategy::Decentralized, FilterStrategy::AllInOne];
    for (name, make, steps) in [
        ("formation_line", FilterScenario::formation_line as fn(usize) -> FilterScenario, 394),
        ("swap", FilterScenario::swap, 160),
    ] {
        for n in [3usize, 12, 100, 1000] {
            let scenario = make(n);
            let mut per_step = [f64::NAN; 3];
            for (k, strategy) in strategies.into_iter().enumerate() {
                if strategy == FilterStrategy::AllInOne && n > 100 {
                    continue;
                }
                let fly = || {
                    let mut f =
                        SafetyFilter::with_strategy(settings.clone(), strategy).expect("valid settings");
                    scenario.fly(&mut f, 0.025, steps).expect("feasible flight")
                };
                let flight = fly();
                per_step[k] = flight.filter_time.as_secs_f64() * 1e6 / steps as f64;
                group.bench_function(BenchmarkId::new(format!("{name}/{strategy:?}"), n), |b| {
                    b.iter(|| black_box(fly()))
                });
            }
            eprintln!(
                "safety filter {name:>14} n = {n:>4}: decomposed {:>9.1}, decentralised {:>8.1}, all-in-one {:>9.1} µs/step; ratios to all-in-one {:.3} / {:.3}",
                per_step[0],
                per_step[1],
                per_step[2],
                per_step[0] / per_step[2],
                per_step[1] / per_step[2]
            );
        }
    }
    group.finish();
}

/// Slot placement at 10, 100 and 1000 followers.
fn slots_curve(c: &mut Criterion) {
    let leader = Vec3::new(0.0, 0.0, 1.5);
    let mut group = c.benchmark_group("slot_placement");
    group.sample_size(10).measurement_time(Duration::from_secs(5));
    for n in [10usize, 100, 1000] {
        let (template, settings) = slot_grid(n);
        let t0 = std::time::Instant::now();
        let out = place_slots(leader, &template, &settings).expect("valid input");
        let seconds = t0.elapsed().as_secs_f64();
        match out.solved() {
            Some(s) => eprintln!(
                "slots n = {n:>4}: {seconds:.4} s, {} separation rows, {} active, min separation {:.4} m, {} iterations",
                s.solution.pairs.len(),
                s.active.len(),
                s.solution.min_separation,
                s.iterations
            ),
            None => eprintln!("slots n = {n:>4}: {seconds:.4} s, {out:?}"),
        }
        group.bench_function(BenchmarkId::from_parameter(n), |b| {
            b.iter(|| black_box(place_slots(leader, black_box(&template), &settings)))
        });
    }
    group.finish();
}

/// 100 followers on a jittered 10 × 10 grid of 0.5 m pitch, asked to keep 0.6 m apart within 4.5 m of
/// the leader and between 0.5 and 3 m altitude: most neighbour rows and the outer range cones bind.
fn slots_100(c: &mut Criterion) {
    let template: Vec<Vec3> = (0..100)
        .map(|k| {
            let (i, j) = ((k / 10) as f64, (k % 10) as f64);
            let jitter = ((k * 37 % 11) as f64 - 5.0) * 0.01;
            Vec3::new(0.5 * (i - 4.5) + jitter, 0.5 * (j - 4.5) - jitter, 0.3 * jitter)
        })
        .collect();
    let settings = SlotSettings {
        d_min: 0.6,
        neighbourhood: 1.2,
        max_range: Some(4.5),
        altitude: Some([0.5, 3.0]),
        ..Default::default()
    };
    let leader = Vec3::new(0.0, 0.0, 1.5);
    let out = place_slots(leader, &template, &settings).expect("valid input");
    let solved = out.solved().expect("solved");
    eprintln!(
        "slots_100: {} separation rows, {} active, min separation {:.4} m, iterations {}",
        solved.solution.pairs.len(),
        solved.active.len(),
        solved.solution.min_separation,
        solved.iterations
    );
    c.bench_function("slot_placement_100_followers", |b| {
        b.iter(|| black_box(place_slots(leader, black_box(&template), &settings)))
    });
}

criterion_group!(benches, safety_filter_3, safety_filter_scale, slots_100, slots_curve);
criterion_main!(benches);
