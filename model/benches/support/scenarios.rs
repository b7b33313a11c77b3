//! The benchmark scenarios, shared by `benches/swarm.rs` (criterion) and
//! `examples/profile_swarm.rs` (callgrind / wall-clock profiling) through `#[path]`, so that both
//! measure the same runs.

use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, MetricsOptions, SwarmConfig, scale};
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
