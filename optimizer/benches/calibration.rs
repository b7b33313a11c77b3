//! Calibration speed: one model evaluation over a 60 s synthetic flight (the inner cost of the
//! Nelder–Mead search), the same with setpoint-velocity feed-forward, and a whole per-drone fit.

use criterion::{Criterion, criterion_group, criterion_main};
use swarmgear_model::drone::DroneParams;
use swarmgear_optimizer::calibration::synthetic::{SyntheticDrone, linear_drone, synthetic_drone_log};
use swarmgear_optimizer::calibration::{DroneFitSettings, fit_drones, simulate_rms};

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
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
