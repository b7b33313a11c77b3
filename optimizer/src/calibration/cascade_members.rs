//! The ensemble a robust tuning samples: every log fitted on its own, and per drone the pooled fit
//! of every other drone's logs (the single model a leave-one-drone-out comparison tunes on). The
//! fits run in parallel (rayon) and come back in the order of the logs and of the drones' first
//! appearance, so the result does not depend on the thread count.

use rayon::prelude::*;
use swarmgear_model::drone::CascadeParams;

use super::{CalibrationError, CascadeFitSettings, DroneLog, fit_cascade_with};
use crate::run_control::CancelToken;

/// One log's own fit.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MemberFit {
    /// The log (`flight/drone`).
    pub log: String,
    /// The drone's name.
    pub drone: String,
    /// The fitted model.
    pub cascade: CascadeParams,
    /// RMS 3-D error on its log, m.
    pub rms_m: f64,
}

/// The pooled fit of every drone but one.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DroneHoldoutFit {
    /// The drone left out.
    pub drone: String,
    /// The fit of the other drones' logs.
    pub cascade: CascadeParams,
}

/// Every log's own fit, and per drone (when there are at least two) the fit without it; stops with
/// [`CalibrationError::Cancelled`] once `cancel` is set.
pub fn fit_cascade_members(
    logs: &[DroneLog],
    settings: &CascadeFitSettings,
    cancel: Option<&CancelToken>,
) -> Result<(Vec<MemberFit>, Vec<DroneHoldoutFit>), CalibrationError> {
    let members = logs
        .par_iter()
        .map(|log| {
            let fit = fit_cascade_with(std::slice::from_ref(log), settings, cancel)?;
            Ok(MemberFit { log: log.name(), drone: log.drone.clone(), cascade: fit.params, rms_m: fit.rms_m })
        })
        .collect::<Result<Vec<_>, CalibrationError>>()?;
    let mut drones: Vec<&str> = Vec::new();
    for l in logs {
        if !drones.contains(&l.drone.as_str()) {
            drones.push(&l.drone);
        }
    }
    if drones.len() < 2 {
        return Ok((members, Vec::new()));
    }
    let without = drones
        .par_iter()
        .map(|&d| {
            let others: Vec<DroneLog> = logs.iter().filter(|l| l.drone != d).cloned().collect();
            Ok(DroneHoldoutFit {
                drone: d.to_owned(),
                cascade: fit_cascade_with(&others, settings, cancel)?.params,
            })
        })
        .collect::<Result<Vec<_>, CalibrationError>>()?;
    Ok((members, without))
}
