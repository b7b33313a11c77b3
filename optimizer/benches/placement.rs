//! Criterion benchmarks of constrained placement: the per-step safety filter for three followers
//! (target ≤ 100 µs per step) and formation slot placement for 100 followers (target ≤ 50 ms).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use swarmgear_model::Vec3;
use swarmgear_model::command_filter::{CommandFilter, FilterContext};
use swarmgear_optimizer::placement::{
    HalfSpace, SafetyFilter, SafetyFilterSettings, SlotSettings, place_slots,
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

criterion_group!(benches, safety_filter_3, slots_100);
criterion_main!(benches);
