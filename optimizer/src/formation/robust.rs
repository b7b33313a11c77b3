//! Leave-one-drone-out: does tuning over an ensemble of drones hold better on a drone it has not
//! seen than tuning on one model? For each drone of a calibration, two tunings are run without it
//! — the robust one over the other drones' per-log fits (the request's ensemble and risk measure)
//! and the single-model one on the pooled fit of the other drones — and both tuned links are then
//! scored on fleets sampled from the left-out drone's fits alone (same samples and risk measure).
//!
//! Both tunings see the same scenario, seed, budget and filter; the unseen fleets are the same for
//! both, so the comparison is paired.

use serde::{Deserialize, Serialize};
use swarmgear_model::drone::CascadeParams;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::FollowerModel;

use super::search::evaluate_full;
use super::{
    CandidateParams, Ensemble, FilterFactory, FleetScore, FormationRequest, TunedParams, tune_formation,
};
use crate::error::OptimizerError;
use crate::run_control::{RunControl, RunStatus};

/// One drone left out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroneFold {
    /// The drone left out.
    pub drone: String,
    /// Per-log fits of the other drones (the robust tuning's members).
    pub train: Vec<CascadeParams>,
    /// The pooled fit of the other drones (the single-model tuning's drone).
    pub single: CascadeParams,
    /// Per-log fits of the drone left out (the unseen fleets' members).
    pub unseen: Vec<CascadeParams>,
}

/// One tuning of a fold and how it does on the unseen drone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FoldTuning {
    /// The tuned link.
    pub params: TunedParams,
    /// Its objective on what it was tuned on.
    pub trained_objective: f64,
    /// The risk measure of its objective over the unseen drone's fleets.
    pub unseen_objective: f64,
    /// The unseen fleets' scores.
    pub unseen: Vec<FleetScore>,
    /// Mean formation RMS over the unseen fleets, m.
    pub unseen_mean_rms_m: f64,
    /// Search evaluations.
    pub evaluations: usize,
    /// How the search ended.
    pub status: RunStatus,
}

/// A fold's two tunings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FoldOutcome {
    /// The drone left out.
    pub drone: String,
    /// Tuned over the other drones' fits.
    pub robust: FoldTuning,
    /// Tuned on the other drones' pooled fit.
    pub single: FoldTuning,
}

/// Run every fold of `base` (whose ensemble gives the samples and the risk measure; its members are
/// replaced per fold). Folds run one after another; each tuning is parallel as usual.
pub fn leave_one_drone_out(
    base: &FormationRequest,
    folds: &[DroneFold],
    filter: Option<&FilterFactory>,
    control: RunControl<'_>,
) -> Result<Vec<FoldOutcome>, OptimizerError> {
    let Some(ensemble) = &base.ensemble else {
        return Err(OptimizerError::InvalidSetting {
            field: "ensemble",
            value: 0.0,
            requirement: "a leave-one-drone-out comparison needs an ensemble (its samples and risk)",
        });
    };
    if folds.len() < 2 {
        return Err(OptimizerError::InvalidSetting {
            field: "folds",
            value: folds.len() as f64,
            requirement: "at least two drones",
        });
    }
    let with_members = |members: &[CascadeParams]| FormationRequest {
        ensemble: Some(Ensemble { members: members.to_vec(), ..ensemble.clone() }),
        ..base.clone()
    };
    let mut out = Vec::with_capacity(folds.len());
    for fold in folds {
        let robust_request = with_members(&fold.train);
        let mut single_request = FormationRequest { ensemble: None, ..base.clone() };
        single_request.fidelity.followers =
            FollowerModel::Cascade { models: vec![fold.single], assignment: Vec::new() };
        let unseen_request = with_members(&fold.unseen);
        let score = |request: &FormationRequest| -> Result<FoldTuning, OptimizerError> {
            // One journal cannot hold several tunings' evaluations: cancel and progress only.
            let run = RunControl { cancel: control.cancel, progress: control.progress, journal: None };
            let result = tune_formation(request, filter, run)?;
            let candidate = match &result.best.params {
                TunedParams::Impedance(r) => {
                    CandidateParams::Impedance(ImpedanceParams { m: r.m, d: r.d, k: r.k, kv: r.kv })
                }
                TunedParams::Apf(a) => CandidateParams::Apf(*a),
            };
            let unseen = evaluate_full(&unseen_request, &candidate, filter)?;
            let n = unseen.fleets.len().max(1) as f64;
            Ok(FoldTuning {
                params: result.best.params,
                trained_objective: result.best.terms.total,
                unseen_objective: unseen.terms.total,
                unseen_mean_rms_m: unseen.fleets.iter().map(|f| f.rms_m).sum::<f64>() / n,
                unseen: unseen.fleets,
                evaluations: result.evaluations,
                status: result.status,
            })
        };
        let robust = score(&robust_request)?;
        let single = score(&single_request)?;
        out.push(FoldOutcome { drone: fold.drone.clone(), robust, single });
    }
    Ok(out)
}
