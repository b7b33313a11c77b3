//! The benchmark scenarios, shared by `benches/swarm.rs` (criterion) and
//! `examples/profile_swarm.rs` (callgrind / wall-clock profiling) through `#[path]`, so that both
//! measure the same runs.

use swarmgear_model::Vec3;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, CoupledScheme, MetricsOptions, SwarmConfig};
use swarmgear_model::topology::Topology;
use swarmgear_model::trajectory::{ProfileSettings, Trajectory, waypoints};

/// What the formation optimizer requests per evaluation: path errors and response delays off;
/// anchor errors, speeds, overshoot, setpoint rates and separation on.
pub fn optimizer(m: MetricsOptions) -> MetricsOptions {
    MetricsOptions { path_error: false, response_delay: false, per_drone_delay: false, ..m }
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
/// the paper's profile and 1 s dwells, on the sparse scheme.
pub fn ring(n: usize) -> Result<SwarmConfig, Box<dyn std::error::Error>> {
    let corners = [
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(12.0, 0.0, 1.0),
        Vec3::new(12.0, 12.0, 1.0),
        Vec3::new(0.0, 12.0, 1.0),
        Vec3::new(0.0, 0.0, 1.0),
    ];
    let profile = ProfileSettings { dwell: 1.0, ..ProfileSettings::default() };
    let path = waypoints(&corners, &profile)?;
    let steps = 2401.min(path.len());
    let leader =
        Trajectory::from_parts(path.times()[..steps].to_vec(), path.positions()[..steps].to_vec(), None)?;
    let r = n as f64 * 0.5 / std::f64::consts::TAU;
    let offsets = (0..n)
        .map(|i| {
            let a = i as f64 / n as f64 * std::f64::consts::TAU;
            Vec3::new(r * a.cos(), r * a.sin(), 0.0)
        })
        .collect();
    let mut cfg = SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: Topology::ring(n)?,
    });
    cfg.leader = leader;
    cfg.offsets = offsets;
    cfg.scheme = CoupledScheme::Sparse;
    Ok(cfg)
}
