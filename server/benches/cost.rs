//! The cost model's CPU predictions against measured run times (a benchmark, not a test: wall
//! time depends on the machine's load). Each request is converted and run the way the handler
//! runs it, on one thread where the work allows it; the line printed per request gives the
//! predicted CPU time, the measured wall time (median of `COST_RUNS`, default 5) and their ratio.
//!
//! Run with `cargo bench -p swarmgear-server --bench cost`.

use std::time::{Duration, Instant};

use swarmgear_model::cancel::CancelToken;
use swarmgear_proto::convert;
use swarmgear_proto::v1;
use swarmgear_server::cost;
use swarmgear_server::service::{placement_job, simulate_swarm};

#[path = "../tests/fixtures/mod.rs"]
mod fixtures;
use fixtures::{hundred_slots, line, swarm};

fn median(f: &mut dyn FnMut(), runs: usize) -> Duration {
    let mut times: Vec<Duration> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    times.sort();
    times[runs / 2]
}

fn report(name: &str, predicted_s: f64, measured: Duration) {
    let m = measured.as_secs_f64();
    println!(
        "cost: {name}: predicted {:.3} ms CPU, measured {:.3} ms, ratio {:.2}",
        predicted_s * 1e3,
        m * 1e3,
        predicted_s / m
    );
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let runs = std::env::var("COST_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(5usize).max(1);
    let square = v1::Trajectory {
        kind: Some(v1::trajectory::Kind::PaperSquare(v1::PaperSquare::default())),
        sample_period_s: None,
    };
    let cases = [
        ("paper-square star of 3", swarm(v1::TopologyPreset::Star, 3, square), false),
        ("ring of 100, 400 m line", swarm(v1::TopologyPreset::Ring, 100, line(400.0, 1.0)), false),
        ("ring of 100, 400 m line, trace", swarm(v1::TopologyPreset::Ring, 100, line(400.0, 1.0)), true),
        ("tree of 30, 200 m line", swarm(v1::TopologyPreset::Tree, 30, line(200.0, 1.0)), false),
    ];
    for (name, sim, trace) in cases {
        let scenario = convert::swarm_simulation("swarm", &sim, 1).expect("valid");
        let estimate = cost::swarm_simulation(&scenario.config, false, trace);
        let measured = median(
            &mut || {
                simulate_swarm(&scenario, trace, 1, &CancelToken::new()).expect("runs");
            },
            runs,
        );
        report(name, estimate.cpu_s, measured);
    }
    let slots = hundred_slots();
    let call = convert::placement_request(&slots).expect("valid");
    let estimate = cost::placement(&call);
    let measured = median(
        &mut || {
            placement_job(&call).expect("solves");
        },
        runs,
    );
    report("100 slots", estimate.cpu_s, measured);
}
