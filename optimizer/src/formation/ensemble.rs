//! Robust formation tuning over an ensemble of follower drones (issue 13): the objective of a
//! candidate is a risk measure over several sampled fleets instead of one perfect drone model.
//!
//! Each of `samples` fleets gives every follower a member of the ensemble, drawn once from the
//! request seed on its own stream, and flies with its own noise seed; the fleets are fixed for the
//! whole search (common random numbers), so two candidates are always compared on the same drones
//! and the same noise and the objective stays as smooth in the parameters as a single run. A
//! candidate's fleets run in parallel (rayon) and are reduced in fleet order, so the result does
//! not depend on the thread count.
//!
//! Risk measures over the fleets' objectives J_1 … J_S: the mean, the worst case, or CVaR_α, the
//! mean of the worst ⌈(1 − α)S⌉ (at least one) — between the two. The reported terms are the
//! same reduction of each term (the mean terms, the worst fleet's, or the tail's mean), so they
//! still add up to the objective.
//!
//! ## References
//! - R. T. Rockafellar, S. Uryasev, "Optimization of conditional value-at-risk", J. Risk 2 (2000).
//! - Common random numbers: A. M. Law, *Simulation Modeling and Analysis*, 5th ed. (2015), §11.2.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use swarmgear_model::drone::CascadeParams;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{FollowerModel, LANES, Simulator, SwarmConfig, SwarmError, SwarmMetrics};

use super::{FilterFactory, FormationRequest, ObjectiveTerms, Term};
use crate::error::OptimizerError;

/// Fleets per evaluation when a request does not say (scenario files, the wire).
pub const ENSEMBLE_SAMPLES: usize = 8;
/// CVaR level when a request asks for CVaR without one.
pub const CVAR_ALPHA: f64 = 0.75;

/// Most sampled fleets per evaluation (each is one simulation per evaluation).
pub const MAX_SAMPLES: usize = 256;
/// Most ensemble members.
pub const MAX_MEMBERS: usize = 4096;

/// First stream of the fleet draws in the request seed's generator (streams below are the
/// starts').
const FLEET_STREAM: u64 = 1 << 32;

/// How the sampled fleets' objectives combine into one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Risk {
    /// The mean objective.
    Mean,
    /// The largest objective.
    Worst,
    /// The mean of the worst ⌈(1 − α)S⌉ objectives, α in [0, 1).
    Cvar {
        /// The level α (0: the mean; towards 1: the worst case).
        alpha: f64,
    },
}

/// The drones a robust tuning is tuned over.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ensemble {
    /// Member models (e.g. one calibrated cascaded fit per drone and flight); at least one.
    pub members: Vec<CascadeParams>,
    /// Fleets sampled per evaluation (1 ..= [`MAX_SAMPLES`]).
    pub samples: usize,
    /// Risk measure over the fleets.
    pub risk: Risk,
}

/// One sampled fleet's score at a candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetScore {
    /// Member index flown by each follower.
    pub members: Vec<usize>,
    /// The fleet's objective J.
    pub objective: f64,
    /// Its formation RMS error, m.
    pub rms_m: f64,
    /// Its formation max error, m.
    pub max_m: f64,
}

impl Ensemble {
    /// Check members, samples and the risk level.
    pub fn validate(&self) -> Result<(), OptimizerError> {
        let count = |field, value: usize, max: usize| {
            if (1..=max).contains(&value) {
                Ok(())
            } else {
                Err(OptimizerError::InvalidSetting {
                    field,
                    value: value as f64,
                    requirement: "at least 1 and at most the documented maximum (ensemble.members 4096, ensemble.samples 256)",
                })
            }
        };
        count("ensemble.members", self.members.len(), MAX_MEMBERS)?;
        count("ensemble.samples", self.samples, MAX_SAMPLES)?;
        for m in &self.members {
            m.validate().map_err(SwarmError::from)?;
        }
        if let Risk::Cvar { alpha } = self.risk
            && !(alpha.is_finite() && (0.0..1.0).contains(&alpha))
        {
            return Err(OptimizerError::InvalidSetting {
                field: "ensemble.risk.alpha",
                value: alpha,
                requirement: "in [0, 1)",
            });
        }
        Ok(())
    }

    /// The member of each follower in each fleet: fleet s draws from the seed's stream
    /// `FLEET_STREAM + s`, uniformly over the members.
    pub fn fleets(&self, seed: u64, followers: usize) -> Vec<Vec<usize>> {
        (0..self.samples)
            .map(|s| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(FLEET_STREAM + s as u64);
                (0..followers).map(|_| rng.random_range(0..self.members.len())).collect()
            })
            .collect()
    }
}

impl Risk {
    /// The combined objective of `values` (in fleet order) and the fleets it averages.
    fn tail(self, values: &[f64]) -> Vec<usize> {
        let mut order: Vec<usize> = (0..values.len()).collect();
        // Worst first; ties keep fleet order. NaN never reaches here (objectives map it to ∞).
        order.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
        let keep = match self {
            Risk::Mean => values.len(),
            Risk::Worst => 1,
            Risk::Cvar { alpha } => {
                (((1.0 - alpha) * values.len() as f64).ceil() as usize).clamp(1, values.len())
            }
        };
        order.truncate(keep);
        order.sort_unstable();
        order
    }
}

/// The scenario of each fleet the request flies with `base` (its fidelity and seed replaced per
/// fleet), or `base` alone without an ensemble.
pub fn fleet_configs(request: &FormationRequest, base: SwarmConfig) -> Vec<SwarmConfig> {
    let Some(e) = &request.ensemble else { return vec![base] };
    e.fleets(request.seed, request.offsets.len())
        .into_iter()
        .enumerate()
        .map(|(s, members)| {
            // Only the members this fleet flies, each discretised once.
            let mut used: Vec<usize> = Vec::new();
            let assignment = members
                .iter()
                .map(|m| match used.iter().position(|u| u == m) {
                    Some(i) => i,
                    None => {
                        used.push(*m);
                        used.len() - 1
                    }
                })
                .collect();
            let models = used.iter().map(|&m| e.members[m]).collect();
            let mut c = base.clone();
            c.fidelity.followers = FollowerModel::Cascade { models, assignment };
            c.seed = request.seed.wrapping_add(s as u64);
            c
        })
        .collect()
}

/// Simulators of [`fleet_configs`].
pub(super) fn simulators(
    request: &FormationRequest,
    base: SwarmConfig,
) -> Result<Vec<Simulator>, SwarmError> {
    fleet_configs(request, base).iter().map(Simulator::new).collect()
}

/// Run every fleet with `run` (in parallel when there are several), in fleet order. Fleets of an
/// impedance candidate without a filter fly together in lanes instead
/// (`Simulator::run_metrics_fleets`, [`LANES`] fleets per chunk, the chunks in parallel): the
/// same metrics, bit for bit.
pub(super) fn run_fleets(
    sims: &mut [Simulator],
    filter: Option<&FilterFactory>,
    candidate: Option<&ImpedanceParams>,
    run: impl Fn(&mut Simulator, Option<&FilterFactory>) -> Result<SwarmMetrics, SwarmError> + Sync,
) -> Result<Vec<SwarmMetrics>, SwarmError> {
    if sims.len() == 1 {
        return Ok(vec![run(&mut sims[0], filter)?]);
    }
    // Whether the lanes take these fleets does not depend on the candidate they all hold (the
    // last one; fleets left holding different ones fly alone, which sets each), so it is asked
    // before the candidate is set once, rather than set twice on the way to flying alone.
    if let (None, Some(p)) = (filter, candidate)
        && Simulator::fleets_in_lanes(sims)
    {
        sims.iter_mut().try_for_each(|s| s.set_impedance(p))?;
        let runs: Vec<_> = sims.par_chunks_mut(LANES).flat_map_iter(Simulator::run_metrics_fleets).collect();
        return runs.into_iter().collect();
    }
    sims.par_iter_mut().map(|s| run(s, filter)).collect()
}

/// The request's risk measure over the fleets' terms (the one fleet's terms without an ensemble).
pub(super) fn combine(request: &FormationRequest, terms: &[ObjectiveTerms]) -> ObjectiveTerms {
    let (Some(e), true) = (&request.ensemble, terms.len() > 1) else { return terms[0] };
    let totals: Vec<f64> = terms.iter().map(|t| t.total).collect();
    let tail = e.risk.tail(&totals);
    let k = tail.len() as f64;
    let mean = |f: fn(&ObjectiveTerms) -> Term| {
        let (raw, weighted) =
            tail.iter().fold((0.0, 0.0), |(r, w), &i| (r + f(&terms[i]).raw, w + f(&terms[i]).weighted));
        Term { raw: raw / k, weighted: weighted / k }
    };
    let total = tail.iter().map(|&i| totals[i]).sum::<f64>() / k;
    ObjectiveTerms {
        rms: mean(|t| t.rms),
        max: mean(|t| t.max),
        accel_excess: mean(|t| t.accel_excess),
        speed_excess: mean(|t| t.speed_excess),
        separation_deficit: mean(|t| t.separation_deficit),
        overshoot: mean(|t| t.overshoot),
        total: if total.is_nan() { f64::INFINITY } else { total },
    }
}

/// Each fleet's score (empty without an ensemble).
pub(super) fn scores(
    request: &FormationRequest,
    metrics: &[SwarmMetrics],
    terms: &[ObjectiveTerms],
) -> Vec<FleetScore> {
    let Some(e) = &request.ensemble else { return Vec::new() };
    e.fleets(request.seed, request.offsets.len())
        .into_iter()
        .zip(metrics.iter().zip(terms))
        .map(|(members, (m, t))| FleetScore {
            members,
            objective: t.total,
            rms_m: m.overall_rms,
            max_m: m.anchor.max_norm,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn risk_tails_pick_the_worst_fleets_in_fleet_order() {
        let v = [0.3, 0.9, 0.1, 0.5];
        assert_eq!(Risk::Mean.tail(&v), vec![0, 1, 2, 3]);
        assert_eq!(Risk::Worst.tail(&v), vec![1]);
        // ⌈0.5·4⌉ = 2 worst: 0.9 and 0.5.
        assert_eq!(Risk::Cvar { alpha: 0.5 }.tail(&v), vec![1, 3]);
        assert_eq!(Risk::Cvar { alpha: 0.0 }.tail(&v), vec![0, 1, 2, 3]);
        assert_eq!(Risk::Cvar { alpha: 0.99 }.tail(&v), vec![1]);
    }

    #[test]
    fn fleets_are_seeded_and_cover_the_members() {
        let e = Ensemble { members: vec![CascadeParams::default(); 5], samples: 16, risk: Risk::Mean };
        let a = e.fleets(3, 4);
        assert_eq!(a, e.fleets(3, 4));
        assert_ne!(a, e.fleets(4, 4));
        assert_eq!(a.len(), 16);
        let mut seen = [false; 5];
        a.iter().flatten().for_each(|&m| seen[m] = true);
        assert!(seen.iter().all(|&s| s), "64 draws over 5 members should see them all: {a:?}");
    }

    #[test]
    fn bad_ensembles_are_refused_with_the_field() {
        let ok =
            Ensemble { members: vec![CascadeParams::default()], samples: 4, risk: Risk::Cvar { alpha: 0.8 } };
        assert!(ok.validate().is_ok());
        for (bad, field) in [
            (Ensemble { members: vec![], ..ok.clone() }, "ensemble.members"),
            (Ensemble { samples: 0, ..ok.clone() }, "ensemble.samples"),
            (Ensemble { samples: MAX_SAMPLES + 1, ..ok.clone() }, "ensemble.samples"),
            (Ensemble { risk: Risk::Cvar { alpha: 1.0 }, ..ok.clone() }, "ensemble.risk.alpha"),
            (Ensemble { risk: Risk::Cvar { alpha: f64::NAN }, ..ok.clone() }, "ensemble.risk.alpha"),
        ] {
            match bad.validate() {
                Err(OptimizerError::InvalidSetting { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }
}
