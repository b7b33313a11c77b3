//! Swarm simulator speed: the paper-square star run (3 followers, 857 steps, with drones, metrics
//! path; target ≤ 50 µs), a 1000-follower ring for 60 s (target ≥ 60 million follower-steps/s)
//! and the scale curve (`formation_scale`: circle, line and grid formations as a ring or a tree at
//! 10 to 10 000 followers; target ≥ 50 M follower-steps/s with the optimizer's metrics, flat).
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
use swarmgear_model::drone::GaussMarkovParams;
use swarmgear_model::swarm::scale::{self, Links, Shape};
use swarmgear_model::swarm::{Simulator, SwarmConfig};

#[path = "support/scenarios.rs"]
mod scenarios;

#[path = "support/memory.rs"]
mod memory;

#[global_allocator]
static ALLOCATOR: memory::Counting = memory::Counting;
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

/// The scale curve (issue 19): every shape and links of `swarm::scale` at 10 to 10 000 followers
/// with the optimizer's metric set; throughput in follower-steps. The simulator's peak heap per
/// follower (building it and one run) is printed first, since criterion has no column for it.
fn formation_scale(c: &mut Criterion) {
    let mut g = c.benchmark_group("formation_scale");
    g.sample_size(10);
    for links in Links::ALL {
        for shape in Shape::ALL {
            for n in [10usize, 100, 1000, 10_000] {
                let cfg = scale::formation(shape, links, n).expect("valid scale scenario");
                let (sim, heap) = memory::peak_of(|| {
                    let mut sim = Simulator::new(&cfg).expect("valid scale config");
                    sim.run_metrics(&mut PassThrough).expect("runs");
                    sim
                });
                let mut sim = sim;
                let name = format!("{}_{}/{n}", shape.name(), links.name());
                println!(
                    "{name}: heap {:.0} kB at peak, {:.0} B per follower",
                    heap as f64 / 1e3,
                    heap as f64 / n as f64
                );
                g.throughput(Throughput::Elements((n * sim.steps()) as u64));
                g.bench_function(name, |b| {
                    b.iter(|| black_box(sim.run_metrics(&mut PassThrough).expect("runs")))
                });
            }
        }
    }
    g.finish();
}

/// Many candidates at once (issue 19): `batch/one_at_a_time/B` runs B impedance candidates through
/// `set_impedance` + `run_metrics` (the symmetric-star kernel, one after the other), `batch/lanes/B`
/// the same B through `run_metrics_batch` (the same bits, one candidate per lane), with the
/// optimizer's metrics; `batch_ring10/…` the same for the scale curve's circle ring of ten
/// followers on the scheme the formation optimizer picks (modal; the coupled batch);
/// `batch_noisy_square/…` the paper square with measurement noise, a disturbance and a noisy
/// leader estimate, which the lanes share (the coupled batch's general step). Throughput
/// is in candidates, so the two rates compare directly.
fn candidates(c: &mut Criterion) {
    let base = scenarios::paper_square().expect("paper-square");
    let square = SwarmConfig { metrics: optimizer(base.metrics), ..base };
    let mut ring = scale::formation(scale::Shape::Circle, scale::Links::Ring, 10).expect("ring of 10");
    ring.metrics = optimizer(ring.metrics);
    ring.scheme = swarmgear_model::swarm::CoupledScheme::Auto;
    // The paper square with noise the lanes share (measurement noise, a disturbance, a noisy
    // leader estimate): the coupled batch's general step.
    let mut noisy = square.clone();
    noisy.drone.noise_std = 0.01;
    noisy.fidelity.disturbance = Some(GaussMarkovParams { sigma_m: [0.02; 3], correlation_time_s: [0.5; 3] });
    noisy.fidelity.leader_noise =
        Some(GaussMarkovParams { sigma_m: [0.005; 3], correlation_time_s: [0.1; 3] });
    for (group, cfg) in [("batch", square), ("batch_ring10", ring), ("batch_noisy_square", noisy)] {
        let mut sim = Simulator::new(&cfg).expect("valid config");
        let mut g = c.benchmark_group(group);
        for b in [8usize, 16, 32, 64] {
            let params = scale::impedance_candidates(b).expect("valid links");
            g.throughput(Throughput::Elements(b as u64));
            g.bench_function(format!("one_at_a_time/{b}"), |bench| {
                bench.iter(|| {
                    for p in &params {
                        sim.set_impedance(p).expect("valid");
                        black_box(sim.run_metrics(&mut PassThrough).expect("runs"));
                    }
                })
            });
            g.bench_function(format!("lanes/{b}"), |bench| {
                bench.iter(|| black_box(sim.run_metrics_batch(&params).expect("runs")))
            });
        }
        g.finish();
    }
}

/// A robust tuning's fleets at one candidate (issue 19): `fleets/alone/…` flies 8 sampled fleets
/// of cascaded followers one after the other (`run_metrics` each), `fleets/lanes/…` the same 8
/// through `run_metrics_fleets` (one fleet per lane, the same bits), with the optimizer's metrics,
/// on the paper square and the scale curve's ring of 10, without noise and with a disturbance and a
/// noisy leader estimate. Throughput is in fleets.
fn fleets(c: &mut Criterion) {
    let square = scenarios::paper_square().expect("paper-square");
    let square = SwarmConfig { metrics: optimizer(square.metrics), ..square };
    let mut ring = scale::formation(Shape::Circle, Links::Ring, 10).expect("ring of 10");
    ring.metrics = optimizer(ring.metrics);
    let mut g = c.benchmark_group("fleets");
    for (name, base) in [("square", &square), ("ring10", &ring)] {
        for noisy in [false, true] {
            let label = format!("{name}{}", if noisy { "_noisy" } else { "" });
            let new = || -> Vec<Simulator> {
                scenarios::cascade_fleets(base, 8, noisy)
                    .iter()
                    .map(|c| Simulator::new(c).expect("valid"))
                    .collect()
            };
            let (mut alone, mut lanes) = (new(), new());
            g.throughput(Throughput::Elements(8));
            g.bench_function(format!("alone/{label}"), |b| {
                b.iter(|| {
                    for s in &mut alone {
                        black_box(s.run_metrics(&mut PassThrough).expect("runs"));
                    }
                })
            });
            g.bench_function(format!("lanes/{label}"), |b| {
                b.iter(|| black_box(Simulator::run_metrics_fleets(&mut lanes)))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, paper_square, ring_1000, formation_scale, candidates, fleets);
criterion_main!(benches);
