//! Many candidates at once (issue 19): paper-square impedance candidates per second, one at a time
//! (`set_impedance` + `run_metrics`, the symmetric-star kernel) against `run_metrics_batch` (the
//! same bits, one candidate per lane), at batches of 8 to 64, with the optimizer's metric set,
//! measured in the same run (best of `repeat`).

use std::time::Instant;

use serde::Serialize;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, MetricsOptions, Simulator, SwarmConfig};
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

/// The curve.
pub fn batch_curve(repeat: u32) -> Result<Vec<BatchPoint>, CliError> {
    let topology = Topology::star(3).map_err(|e| CliError::input("topology", e))?;
    let cfg = SwarmConfig {
        metrics: MetricsOptions::default().objective_only(),
        ..SwarmConfig::paper_square(Controller::Impedance { params: ImpedanceParams::default(), topology })
    };
    let mut sim = Simulator::new(&cfg).map_err(swarm_error)?;
    BATCHES
        .iter()
        .map(|&b| {
            let params = swarmgear_model::swarm::scale::impedance_candidates(b).map_err(swarm_error)?;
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
