//! Calibration speed: one model evaluation over a 60 s synthetic flight (the inner cost of the
//! Nelder–Mead search), the same with setpoint-velocity feed-forward, a whole per-drone fit, and
//! the cascaded model's leave-one-flight-out cross-validation.

use criterion::{Criterion, criterion_group, criterion_main};
use swarmgear_model::drone::{CascadeAxis, CascadeParams, DroneParams};
use swarmgear_optimizer::calibration::synthetic::{
    SyntheticDrone, linear_drone, synthetic_cascade_log, synthetic_drone_log,
};
use swarmgear_optimizer::calibration::{
    CascadeFitSettings, DroneFitSettings, cross_validate_cascade, fit_drones, simulate_rms,
};

fn bench(c: &mut Criterion) {
    let truth = linear_drone(3.6, 0.62, 0.065);
    let log =
        synthetic_drone_log(&truth, &SyntheticDrone::default(), "bench", "d", 1).expect("synthetic log");
    let settings = DroneFitSettings::default();
    c.bench_function("drone_simulate_rms_60s", |b| {
        b.iter(|| simulate_rms(std::hint::black_box(&log), &truth, 0.0, &settings).expect("simulate"))
    });
    let ff = DroneParams { velocity_feedforward: 0.7, ..truth };
    c.bench_function("drone_simulate_rms_60s_feedforward", |b| {
        b.iter(|| simulate_rms(std::hint::black_box(&log), &ff, 0.0, &settings).expect("simulate"))
    });
    let mut g = c.benchmark_group("fit");
    g.sample_size(10);
    g.bench_function("drone_fit_60s", |b| {
        b.iter(|| fit_drones(std::slice::from_ref(&log), &settings).expect("fit"))
    });
    // The cascaded model: a pooled multi-start fit and leave-one-flight-out over three 60 s
    // synthetic flights (folds in parallel, warm-started).
    let cascade = CascadeParams {
        axes: [CascadeAxis { v_max: 50.0, a_max: 500.0, ..CascadeAxis::default() }; 3],
        noise_std: 0.0,
    };
    let shape = SyntheticDrone { setpoint_period_s: 0.025, ..SyntheticDrone::default() };
    let logs: Vec<_> = (0..3)
        .map(|s| {
            synthetic_cascade_log(&cascade, &shape, &format!("f{s}"), "d", 7 + s).expect("synthetic log")
        })
        .collect();
    let cs = CascadeFitSettings::default();
    g.bench_function("cascade_cross_validate_3x60s", |b| {
        b.iter(|| cross_validate_cascade(std::hint::black_box(&logs), &cs, None).expect("cv"))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
