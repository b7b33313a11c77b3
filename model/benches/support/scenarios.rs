//! The benchmark scenarios, shared by `benches/swarm.rs` (criterion) and
//! `examples/profile_swarm.rs` (callgrind / wall-clock profiling) through `#[path]`, so that both
//! measure the same runs.

use swarmgear_model::drone::{CascadeAxis, CascadeParams, GaussMarkovParams};
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, FollowerModel, MetricsOptions, SwarmConfig, scale};
use swarmgear_model::topology::Topology;

/// What the formation optimizer requests per evaluation.
pub fn optimizer(m: MetricsOptions) -> MetricsOptions {
    m.objective_only()
}

/// The optimizer's set without the minimum separation.
pub fn lean(m: MetricsOptions) -> MetricsOptions {
    MetricsOptions { separation: false, ..optimizer(m) }
}

/// The paper-square scenario: a star of 3 followers, 857 steps, with drones.
pub fn paper_square() -> Result<SwarmConfig, Box<dyn std::error::Error>> {
    Ok(SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: Topology::star(3)?,
    }))
}

/// A ring of `n` followers on a circle 0.5 m apart, flying 60 s (2401 steps) of a 12 m square with
/// the paper's profile and 1 s dwells, on the sparse scheme, with every metric: the scale curve's
/// circle-ring scenario (`swarm::scale`).
pub fn ring(n: usize) -> Result<SwarmConfig, Box<dyn std::error::Error>> {
    let mut cfg = scale::formation(scale::Shape::Circle, scale::Links::Ring, n)?;
    cfg.metrics = MetricsOptions::default();
    Ok(cfg)
}

/// `count` fleets of `base` as a robust tuning samples them (`swarm/batch/fleets.rs`): follower i
/// of fleet s flies member (i + s) mod 4 of four cascaded drones spread around
/// `CascadeAxis::default()` (gains ±30 %, latencies 0–0.06 s), fleet s seeded s; with `noisy`, a
/// 2 cm disturbance and a 5 mm leader-estimate error (robust-square's), both correlated over
/// 0.1–0.5 s. (Criterion's only: the profiling driver runs single simulations.)
#[allow(dead_code)]
pub fn cascade_fleets(base: &SwarmConfig, count: usize, noisy: bool) -> Vec<SwarmConfig> {
    let member = |j: usize| {
        let f = (j % 4) as f64;
        let a = CascadeAxis {
            kp: 1.2 + 0.2 * f,
            kv: 4.0 + 0.3 * f,
            ki: 0.5,
            latency: 0.02 * f,
            ..CascadeAxis::default()
        };
        CascadeParams { axes: [a; 3], noise_std: 0.0 }
    };
    let n = base.offsets.len();
    (0..count)
        .map(|s| {
            let mut c = base.clone();
            let models: Vec<CascadeParams> = (0..n.min(4)).map(|j| member(j + s)).collect();
            let assignment = (0..n).map(|i| (i + s) % models.len()).collect();
            c.fidelity.followers = FollowerModel::Cascade { models, assignment };
            if noisy {
                c.fidelity.disturbance =
                    Some(GaussMarkovParams { sigma_m: [0.02; 3], correlation_time_s: [0.5; 3] });
                c.fidelity.leader_noise =
                    Some(GaussMarkovParams { sigma_m: [0.005; 3], correlation_time_s: [0.1; 3] });
            }
            c.seed = s as u64;
            c
        })
        .collect()
}
