//! `[drone] model / ensemble / realistic_noise`, `[leader] measurement_noise_*` and `[tune] risk…`
//! → the swarm's [`Fidelity`] and the robust tuning's ensemble.

use std::path::Path;

use swarmgear_model::drone::GaussMarkovParams;
use swarmgear_model::swarm::{Fidelity, FollowerModel};
use swarmgear_optimizer::calibration::gauss_markov;
use swarmgear_optimizer::formation::{CVAR_ALPHA, ENSEMBLE_SAMPLES, Ensemble, Risk};

use super::Ctx;
use crate::calibrate::cascade::{CascadeModelFile, read_cascade_model};
use crate::scenario::spec::ScenarioFile;
use crate::scenario::{EnsembleSetup, ScenarioError};

/// Default correlation time of the leader's measurement error, s: a motion-capture or estimator
/// error a few frames long.
pub const LEADER_NOISE_CORRELATION_S: f64 = 0.1;

pub(super) fn fidelity(
    cx: &Ctx<'_>,
    file: &ScenarioFile,
) -> Result<(Fidelity, Option<EnsembleSetup>), ScenarioError> {
    let base = cx.path.parent().unwrap_or(Path::new("."));
    let drone = file.drone.clone().unwrap_or_default();
    let load = |key: &str, rel: &str| -> Result<CascadeModelFile, ScenarioError> {
        read_cascade_model(&base.join(rel)).map_err(|e| cx.err(key, format!("{e:#}")))
    };
    let model = drone.model.as_deref().map(|p| load("drone.model", p)).transpose()?;
    let ensemble_file = drone.ensemble.as_deref().map(|p| load("drone.ensemble", p)).transpose()?;
    let mut fidelity = Fidelity::default();
    if let Some(m) = &model {
        fidelity.followers = FollowerModel::Cascade { models: vec![m.cascade], assignment: Vec::new() };
    }
    let ensemble = match &ensemble_file {
        Some(f) => {
            if f.members.is_empty() {
                return Err(cx.err(
                    "drone.ensemble",
                    "the model file has no per-log fits: write it with `calibrate drones --family cascade --members`",
                ));
            }
            let members: Vec<_> = f.members.iter().map(|m| m.cascade).collect();
            if model.is_none() {
                fidelity.followers =
                    FollowerModel::Cascade { models: members.clone(), assignment: Vec::new() };
            }
            let setup = EnsembleSetup {
                ensemble: Ensemble { members, samples: samples(cx, file)?, risk: risk(cx, file)? },
                drones: f.members.iter().map(|m| m.drone.clone()).collect(),
                logs: f.members.iter().map(|m| m.log.clone()).collect(),
                without_drone: f.without_drone.iter().map(|w| (w.drone.clone(), w.cascade)).collect(),
            };
            setup.ensemble.validate().map_err(|e| cx.err("drone.ensemble", e))?;
            Some(setup)
        }
        None => {
            let tune = file.tune.clone().unwrap_or_default();
            for (key, set) in [
                ("tune.risk", tune.risk.is_some()),
                ("tune.risk_alpha", tune.risk_alpha.is_some()),
                ("tune.ensemble_samples", tune.ensemble_samples.is_some()),
            ] {
                if set {
                    return Err(cx.err(key, "needs `[drone] ensemble`"));
                }
            }
            None
        }
    };
    if drone.realistic_noise.unwrap_or(false) {
        let source = model.as_ref().or(ensemble_file.as_ref()).ok_or_else(|| {
            cx.err(
                "drone.realistic_noise",
                "needs `model` or `ensemble`: the disturbance is the model file's fitted residual",
            )
        })?;
        fidelity.disturbance = Some(gauss_markov(&source.disturbance));
    }
    let leader = file.leader.clone().unwrap_or_default();
    match (leader.measurement_noise_std, leader.measurement_noise_correlation_s) {
        (Some(sigma), tau) => {
            let p = GaussMarkovParams {
                sigma_m: [sigma; 3],
                correlation_time_s: [tau.unwrap_or(LEADER_NOISE_CORRELATION_S); 3],
            };
            p.validate().map_err(|e| {
                let key = if tau.is_some_and(|t| t.is_nan() || t <= 0.0) {
                    "leader.measurement_noise_correlation_s"
                } else {
                    "leader.measurement_noise_std"
                };
                cx.err(key, e)
            })?;
            if sigma > 0.0 {
                fidelity.leader_noise = Some(p);
            }
        }
        (None, Some(_)) => {
            return Err(cx.err("leader.measurement_noise_correlation_s", "needs `measurement_noise_std`"));
        }
        (None, None) => {}
    }
    Ok((fidelity, ensemble))
}

fn samples(cx: &Ctx<'_>, file: &ScenarioFile) -> Result<usize, ScenarioError> {
    let s = file.tune.as_ref().and_then(|t| t.ensemble_samples).unwrap_or(ENSEMBLE_SAMPLES);
    if s == 0 {
        return Err(cx.err("tune.ensemble_samples", "at least one fleet per evaluation"));
    }
    Ok(s)
}

fn risk(cx: &Ctx<'_>, file: &ScenarioFile) -> Result<Risk, ScenarioError> {
    let tune = file.tune.clone().unwrap_or_default();
    let alpha = tune.risk_alpha;
    let risk = match tune.risk.as_deref().unwrap_or("mean") {
        "mean" => Risk::Mean,
        "worst" => Risk::Worst,
        "cvar" => {
            let alpha = alpha.unwrap_or(CVAR_ALPHA);
            if !(0.0..1.0).contains(&alpha) {
                return Err(cx.err("tune.risk_alpha", format!("α = {alpha} must be in [0, 1)")));
            }
            return Ok(Risk::Cvar { alpha });
        }
        other => {
            return Err(cx.err("tune.risk", format!("unknown risk `{other}`; expected mean, worst or cvar")));
        }
    };
    if alpha.is_some() {
        return Err(cx.err("tune.risk_alpha", "only `risk = \"cvar\"` takes a level"));
    }
    Ok(risk)
}
