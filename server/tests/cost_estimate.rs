//! The cost model against what the calls really use: each request below is converted and run
//! the way the handler runs it, under a counting allocator, and the peak memory the run holds is
//! compared with the prediction (within 2×, as the cost model promises). Run times are compared in
//! `benches/cost.rs` (a benchmark, not a test: wall time here depends on the machine's load).
//!
//! One test function runs every case in turn: the allocator counts the whole process.

use swarmgear_model::cancel::CancelToken;
use swarmgear_proto::convert;
use swarmgear_proto::v1;
use swarmgear_server::cost::{self, Estimate};
use swarmgear_server::service::{placement_job, simulate_swarm};

mod fixtures;
#[path = "../../model/benches/support/memory.rs"]
mod memory;
use fixtures::{hundred_slots, line, swarm};

#[global_allocator]
static ALLOCATOR: memory::Counting = memory::Counting;

/// Peak bytes held above the level at the start while `f` runs.
fn peak_of<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let (out, peak) = memory::peak_of(f);
    (out, peak as f64)
}

/// Runs one `Simulate` the way the handler does; returns (predicted, measured peak bytes).
fn simulate_case(sim: &v1::SwarmSimulation, trace: bool) -> (Estimate, f64) {
    let scenario = convert::swarm_simulation("swarm", sim, 1).expect("valid");
    let estimate = cost::swarm_simulation(&scenario.config, scenario.safety_filter.is_some(), trace);
    let (reply, peak) = peak_of(|| {
        let reply = simulate_swarm(&scenario, trace, 1, &CancelToken::new()).expect("runs");
        let bytes = prost::Message::encode_to_vec(&reply);
        (reply, bytes.len())
    });
    let ((_, encoded), _) = (reply, ());
    if trace {
        let ratio = estimate.response_bytes / encoded as f64;
        assert!(
            (0.5..=2.0).contains(&ratio),
            "response predicted {} vs {encoded} B",
            estimate.response_bytes
        );
    }
    (estimate, peak)
}

fn within_2x(name: &str, predicted: f64, measured: f64) {
    let ratio = predicted / measured;
    println!("{name}: predicted {predicted:.0} B, measured {measured:.0} B, ratio {ratio:.2}");
    assert!((0.5..=2.0).contains(&ratio), "{name}: predicted {predicted:.0} B vs measured {measured:.0} B");
}

#[test]
fn predicted_memory_is_within_twice_the_measured_peak() {
    let long_ring = swarm(v1::TopologyPreset::Ring, 100, line(400.0, 1.0));
    let (e, peak) = simulate_case(&long_ring, true);
    within_2x("ring of 100, 400 m line, trace", e.memory_bytes, peak);

    let (e, peak) = simulate_case(&long_ring, false);
    within_2x("ring of 100, 400 m line, metrics", e.memory_bytes, peak);

    let star = swarm(v1::TopologyPreset::Star, 50, line(600.0, 0.5));
    let (e, peak) = simulate_case(&star, true);
    within_2x("star of 50, 600 m line, trace", e.memory_bytes, peak);

    let slots = hundred_slots();
    let call = convert::placement_request(&slots).expect("valid");
    let e = cost::placement(&call);
    let (_, peak) = peak_of(|| placement_job(&call).expect("solves"));
    within_2x("100 slots", e.memory_bytes, peak);
}
