//! The blocking work behind `CalibrateDrones`: the optimizer's held-out drone calibration (SPEC
//! §4), its cascaded calibration (pooled fit, leave-one-flight-out, ensemble members) or an
//! evaluation of a given model without refitting, with the call's cancellation flag checked by
//! the fits before every model evaluation or iteration.

use std::time::Instant;

use swarmgear_optimizer::calibration::{
    CalibrationError, calibrate_holdout, cross_validate_cascade, evaluate_cascade, evaluate_spec,
    fit_cascade_members, fit_cascade_with,
};
use swarmgear_optimizer::run_control::{CancelToken, RunStatus};
use swarmgear_proto::convert::{self, CalibrationCall, CalibrationMode};
use swarmgear_proto::v1;
use tonic::Status;

/// Fits the request's logs (held-out flights predicted, not fitted); the `CalibrateDrones`
/// response. `cancel` is the call's flag, checked before every model evaluation.
pub fn calibrate_drones_job(
    call: &CalibrationCall,
    cancel: &CancelToken,
) -> Result<v1::CalibrateDronesResponse, Status> {
    let started = Instant::now();
    let status = |e: CalibrationError| calibration_status(&e);
    match &call.mode {
        CalibrationMode::Spec => {}
        CalibrationMode::Cascade { settings, cross_validate, members } => {
            let (fit, cv) = if *cross_validate {
                let cv = cross_validate_cascade(&call.logs, settings, Some(cancel)).map_err(status)?;
                (cv.pooled.clone(), Some(cv))
            } else {
                (fit_cascade_with(&call.logs, settings, Some(cancel)).map_err(status)?, None)
            };
            let (members, without) = if *members {
                fit_cascade_members(&call.logs, settings, Some(cancel)).map_err(status)?
            } else {
                (Vec::new(), Vec::new())
            };
            let fits = std::iter::once(&fit).chain(cv.iter().flat_map(|c| std::iter::once(&c.pooled)));
            let evaluations: u64 = fits.flat_map(|f| &f.groups).map(|g| g.evaluations).sum();
            let exhausted = fit.groups.iter().any(|g| g.budget_exhausted);
            let status = if exhausted { RunStatus::BudgetExhausted } else { RunStatus::Converged };
            let run = convert::run_info(evaluations, status, call.seed, started.elapsed());
            return Ok(convert::cascade_calibration_response(&fit, cv.as_ref(), &members, &without, run));
        }
        CalibrationMode::EvaluateCascade { model, settings } => {
            let e = evaluate_cascade(&call.logs, model, settings).map_err(status)?;
            let run = convert::run_info(1, RunStatus::Converged, call.seed, started.elapsed());
            return Ok(convert::evaluation_response(&e, run));
        }
        CalibrationMode::EvaluateSpec { model, settings } => {
            let e = evaluate_spec(&call.logs, model, settings).map_err(status)?;
            let run = convert::run_info(1, RunStatus::Converged, call.seed, started.elapsed());
            return Ok(convert::evaluation_response(&e, run));
        }
    }
    let result = calibrate_holdout(&call.logs, &call.holdout_flights, &call.settings, Some(cancel));
    let calibration = result.map_err(|e| calibration_status(&e))?;
    let fits = std::iter::once(&calibration.pooled).chain(calibration.per_drone.iter().map(|d| &d.fit));
    let (evaluations, exhausted) =
        fits.fold((0, false), |(n, x), f| (n + f.evaluations, x || f.budget_exhausted));
    let status = if exhausted { RunStatus::BudgetExhausted } else { RunStatus::Converged };
    let run = convert::run_info(evaluations, status, call.seed, started.elapsed());
    Ok(convert::calibration_response(&calibration, run))
}

/// A calibration failure as a status: the logs' fault is `INVALID_ARGUMENT` naming the field it
/// can be traced to; a log without usable steady flight is `FAILED_PRECONDITION`.
pub fn calibration_status(e: &CalibrationError) -> Status {
    use CalibrationError as E;
    match e {
        E::Cancelled => Status::cancelled("the calibration was cancelled"),
        E::NoSteadySegment { .. } | E::TooFewSamples { .. } | E::NoOverlap { .. } => {
            Status::failed_precondition(e.to_string())
        }
        E::UnknownFlight { .. } => crate::service::invalid("holdout_flights", &e.to_string()),
        E::NoLogs { .. } | E::TooFewFlights { .. } => crate::service::invalid("logs", &e.to_string()),
        E::LengthMismatch { .. } | E::NonFinite { .. } | E::NonMonotonic { .. } => {
            crate::service::invalid("logs", &e.to_string())
        }
        E::InvalidSetting { .. } => crate::service::invalid("budget", &e.to_string()),
        E::Simulation(_) | E::Optimiser(_) => Status::internal(e.to_string()),
    }
}
