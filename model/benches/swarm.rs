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
use swarmgear_model::Vec3;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, CoupledScheme, MetricsOptions, Simulator, SwarmConfig};
use swarmgear_model::topology::Topology;
use swarmgear_model::trajectory::{ProfileSettings, waypoints};

fn optimizer(m: MetricsOptions) -> MetricsOptions {
    MetricsOptions { path_error: false, response_delay: false, per_drone_delay: false, ..m }
}

fn lean(m: MetricsOptions) -> MetricsOptions {
    MetricsOptions { separation: false, ..optimizer(m) }
}

fn paper_square(c: &mut Criterion) {
    let cfg = SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: Topology::star(3).expect("valid star"),
    });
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
    // A 60 s leader path: a 12 m square flown with the paper's profile and 1 s dwells.
    let corners = [
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(12.0, 0.0, 1.0),
        Vec3::new(12.0, 12.0, 1.0),
        Vec3::new(0.0, 12.0, 1.0),
        Vec3::new(0.0, 0.0, 1.0),
    ];
    let profile = ProfileSettings { dwell: 1.0, ..ProfileSettings::default() };
    let path = waypoints(&corners, &profile).expect("valid waypoints");
    let steps = 2401;
    let leader = swarmgear_model::trajectory::Trajectory::from_parts(
        path.times()[..steps].to_vec(),
        path.positions()[..steps].to_vec(),
        None,
    )
    .expect("prefix of a valid trajectory");
    // Followers on a circle 0.5 m apart.
    let r = n as f64 * 0.5 / std::f64::consts::TAU;
    let offsets = (0..n)
        .map(|i| {
            let a = i as f64 / n as f64 * std::f64::consts::TAU;
            Vec3::new(r * a.cos(), r * a.sin(), 0.0)
        })
        .collect();
    let mut cfg = SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: Topology::ring(n).expect("valid ring"),
    });
    cfg.leader = leader;
    cfg.offsets = offsets;
    cfg.scheme = CoupledScheme::Sparse;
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
