//! The blocking work behind `CalibrateDrones`: the optimizer's held-out drone calibration, with
//! the call's cancellation flag checked by the fit before every model evaluation.

use std::time::Instant;

use swarmgear_optimizer::calibration::{CalibrationError, calibrate_holdout};
use swarmgear_optimizer::run_control::{CancelToken, RunStatus};
use swarmgear_proto::convert::{self, CalibrationCall};
use swarmgear_proto::v1;
use tonic::Status;

/// Fits the request's logs (held-out flights predicted, not fitted); the `CalibrateDrones`
/// response. `cancel` is the call's flag, checked before every model evaluation.
pub fn calibrate_drones_job(
    call: &CalibrationCall,
    cancel: &CancelToken,
) -> Result<v1::CalibrateDronesResponse, Status> {
    let started = Instant::now();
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
