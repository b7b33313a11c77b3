//! Many candidates at once (issue 19): impedance candidates per second, one at a time
//! (`set_impedance` + `run_metrics`) against `run_metrics_batch` (the same bits, one candidate per
//! lane), at batches of 8 to 64, with the optimizer's metric set, measured in the same run (best of
//! `repeat`): for the paper square (a star: the symmetric-star kernel) and for a ring of ten
//! followers on the scheme the optimizer picks for it (modal; the coupled batch). And a robust
//! tuning's sampled fleets at one candidate, each alone against `run_metrics_fleets` (one fleet
//! per lane).

use std::time::Instant;

use serde::Serialize;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, CoupledScheme, MetricsOptions, Simulator, SwarmConfig, scale};
use swarmgear_model::topology::Topology;

use super::super::CliError;
use super::super::simulate::swarm_error;

/// Batch sizes of the curve.
pub const BATCHES: [usize; 4] = [8, 16, 32, 64];

/// One point: candidates per second both ways.
#[derive(Debug, Clone, Serialize)]
pub struct BatchPoint {
    /// Candidates per batch.
    pub candidates: usize,
    /// One at a time, candidates/s.
    pub one_at_a_time_per_s: f64,
    /// In lanes, candidates/s.
    pub lanes_per_s: f64,
    /// `lanes_per_s / one_at_a_time_per_s`.
    pub ratio: f64,
}

fn best<F: FnMut() -> Result<(), CliError>>(repeat: u32, mut f: F) -> Result<f64, CliError> {
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        f()?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(best)
}

/// The paper square's curve.
pub fn batch_curve(repeat: u32) -> Result<Vec<BatchPoint>, CliError> {
    let topology = Topology::star(3).map_err(|e| CliError::input("topology", e))?;
    let cfg = SwarmConfig {
        metrics: MetricsOptions::default().objective_only(),
        ..SwarmConfig::paper_square(Controller::Impedance { params: ImpedanceParams::default(), topology })
    };
    curve(&cfg, repeat)
}

/// Followers of the coupled formation's curve.
pub const COUPLED_FOLLOWERS: usize = 10;

/// The curve of a ring of [`COUPLED_FOLLOWERS`] (the scale curve's circle ring, on the scheme the
/// formation optimizer picks).
pub fn coupled_batch_curve(repeat: u32) -> Result<Vec<BatchPoint>, CliError> {
    let mut cfg =
        scale::formation(scale::Shape::Circle, scale::Links::Ring, COUPLED_FOLLOWERS).map_err(swarm_error)?;
    cfg.metrics = MetricsOptions::default().objective_only();
    cfg.scheme = CoupledScheme::Auto;
    curve(&cfg, repeat)
}

/// The paper square's curve with noise the lanes share (common random numbers): 1 cm of
/// measurement noise, a 2 cm disturbance correlated over 0.5 s, and robust-square's noisy leader
/// estimate (5 mm over 0.1 s) — the general step, as the noise makes the star no longer the
/// symmetric one.
pub fn noisy_batch_curve(repeat: u32) -> Result<Vec<BatchPoint>, CliError> {
    use swarmgear_model::drone::GaussMarkovParams;
    let topology = Topology::star(3).map_err(|e| CliError::input("topology", e))?;
    let mut cfg = SwarmConfig {
        metrics: MetricsOptions::default().objective_only(),
        ..SwarmConfig::paper_square(Controller::Impedance { params: ImpedanceParams::default(), topology })
    };
    cfg.drone.noise_std = 0.01;
    cfg.fidelity.disturbance = Some(GaussMarkovParams { sigma_m: [0.02; 3], correlation_time_s: [0.5; 3] });
    cfg.fidelity.leader_noise = Some(GaussMarkovParams { sigma_m: [0.005; 3], correlation_time_s: [0.1; 3] });
    curve(&cfg, repeat)
}

fn curve(cfg: &SwarmConfig, repeat: u32) -> Result<Vec<BatchPoint>, CliError> {
    let mut sim = Simulator::new(cfg).map_err(swarm_error)?;
    BATCHES
        .iter()
        .map(|&b| {
            let params = scale::impedance_candidates(b).map_err(swarm_error)?;
            let alone = best(repeat, || {
                for p in &params {
                    sim.set_impedance(p).map_err(swarm_error)?;
                    sim.run_metrics(&mut PassThrough).map_err(swarm_error)?;
                }
                Ok(())
            })?;
            let lanes = best(repeat, || sim.run_metrics_batch(&params).map(|_| ()).map_err(swarm_error))?;
            let (one, many) = (b as f64 / alone, b as f64 / lanes);
            Ok(BatchPoint { candidates: b, one_at_a_time_per_s: one, lanes_per_s: many, ratio: many / one })
        })
        .collect()
}

/// Fleet counts of the fleet curve (a robust tuning samples 8 by default, up to 256).
pub const FLEETS: [usize; 2] = [8, 64];

/// One point of the fleet curve: fleets per second at one candidate, both ways.
#[derive(Debug, Clone, Serialize)]
pub struct FleetPoint {
    /// What the fleets fly.
    pub scenario: &'static str,
    /// Fleets at the candidate.
    pub fleets: usize,
    /// Each fleet alone, fleets/s.
    pub one_at_a_time_per_s: f64,
    /// In lanes, fleets/s.
    pub lanes_per_s: f64,
    /// `lanes_per_s / one_at_a_time_per_s`.
    pub ratio: f64,
}

/// The robust tuning's fleets (paper square, the SwarmTouch ensemble and its fitted disturbance;
/// with the leader measured exactly and with the robust-square example's noisy estimate, 5 mm
/// correlated over 0.1 s) at the paper's link, on one thread, best of `repeat`.
pub fn fleet_batch_curve(repeat: u32) -> Result<Vec<FleetPoint>, CliError> {
    use swarmgear_model::drone::GaussMarkovParams;
    use swarmgear_optimizer::formation::fleet_configs;
    let noisy = GaussMarkovParams { sigma_m: [0.005; 3], correlation_time_s: [0.1; 3] };
    let mut out = Vec::new();
    for (scenario, leader) in [("SwarmTouch fleets", None), ("+ noisy leader estimate", Some(noisy))] {
        let mut request = super::swarmtouch_request(leader)?;
        let controller = Controller::Impedance {
            params: ImpedanceParams::paper(-12.0),
            topology: Topology::star(request.offsets.len()).map_err(|e| CliError::input("topology", e))?,
        };
        let mut base = request.scenario(controller);
        base.metrics = MetricsOptions::default().objective_only();
        for &fleets in &FLEETS {
            if let Some(e) = &mut request.ensemble {
                e.samples = fleets;
            }
            let mut sims = fleet_configs(&request, base.clone())
                .iter()
                .map(Simulator::new)
                .collect::<Result<Vec<_>, _>>()
                .map_err(swarm_error)?;
            let alone = best(repeat, || {
                for s in &mut sims {
                    s.run_metrics(&mut PassThrough).map_err(swarm_error)?;
                }
                Ok(())
            })?;
            let lanes = best(repeat, || {
                Simulator::run_metrics_fleets(&mut sims)
                    .into_iter()
                    .try_for_each(|r| r.map(|_| ()).map_err(swarm_error))
            })?;
            let (one, many) = (fleets as f64 / alone, fleets as f64 / lanes);
            out.push(FleetPoint {
                scenario,
                fleets,
                one_at_a_time_per_s: one,
                lanes_per_s: many,
                ratio: many / one,
            });
        }
    }
    Ok(out)
}
