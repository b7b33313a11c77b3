//! Diagnostic: the follower model fitted per axis (its own ω, ζ and delay for x, y and z), and its
//! leave-one-flight-out prediction error.
//!
//! SPEC §4 gives the drone one ω_d, ζ_d for all axes, and that is what the simulator runs; this
//! module does not change the model. It measures how much a per-axis model would explain, so that
//! the cost of the shared-parameter structure is a number rather than a guess. With the limits off
//! the model is separable per axis, so each axis is fitted with the simulator itself, scoring only
//! that axis's error.
//!
//! ## References
//! - L. Ljung, *System Identification: Theory for the User*, 2nd ed. (1999), §16 (model structure
//!   selection and validation).

use swarmgear_model::drone::DroneParams;

use super::drone::{DroneFitSettings, Prepared, decode, naive_prepared, prepare, simulate_all};
use super::holdout::flight_names;
use super::{CalibrationError, DroneLog, nelder_mead};

/// One axis's linear fit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AxisFit {
    /// Natural frequency, rad/s.
    pub omega: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Total delay, s (latency when ≥ 0, setpoint clock offset when < 0).
    pub delay_s: f64,
    /// RMS error on this axis, m.
    pub rms_m: f64,
}

/// One held-out flight predicted by per-axis models fitted on the others.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AxisFold {
    /// The held-out flight.
    pub held_out: String,
    /// The per-axis fits (x, y, z) on the other flights.
    pub axes: [AxisFit; 3],
    /// RMS 3-D position error on the held-out flight, m.
    pub held_out_rms_m: f64,
    /// The naive model without clock offset on the same samples, m.
    pub naive_rms_m: f64,
    /// `held_out_rms_m / naive_rms_m`.
    pub ratio: f64,
}

/// Fit each axis on all `logs` together.
pub fn fit_per_axis(
    logs: &[DroneLog],
    settings: &DroneFitSettings,
) -> Result<[AxisFit; 3], CalibrationError> {
    let prepared = prepare(logs, settings)?;
    fit_axes(&prepared, settings)
}

/// Leave-one-flight-out prediction with per-axis models.
pub fn cross_validate_per_axis(
    logs: &[DroneLog],
    settings: &DroneFitSettings,
) -> Result<Vec<AxisFold>, CalibrationError> {
    let prepared = prepare(logs, settings)?;
    let flights = flight_names(&prepared);
    if flights.len() < 2 {
        return Err(CalibrationError::TooFewFlights { flights: flights.len() });
    }
    flights
        .iter()
        .map(|f| {
            let (test, train): (Vec<Prepared>, Vec<Prepared>) =
                prepared.iter().cloned().partition(|l| &l.flight == f);
            let axes = fit_axes(&train, settings)?;
            let (mut sse, mut n) = (0.0, 0);
            for (a, fit) in axes.iter().enumerate() {
                let (p, lead) = axis_params(fit, settings)?;
                let s = simulate_all(&test, &p, lead)
                    .ok_or_else(|| CalibrationError::Simulation(format!("axis fold {f}")))?;
                sse += s.sse_axis[a];
                n = s.n;
            }
            let held_out_rms_m = (sse / n.max(1) as f64).sqrt();
            let naive_rms_m = naive_prepared(&test, settings).rms_m;
            Ok(AxisFold {
                held_out: f.clone(),
                axes,
                held_out_rms_m,
                naive_rms_m,
                ratio: held_out_rms_m / naive_rms_m,
            })
        })
        .collect()
}

/// The linear model and lead of one axis's fit.
fn axis_params(fit: &AxisFit, settings: &DroneFitSettings) -> Result<(DroneParams, f64), CalibrationError> {
    decode(&[fit.omega.ln(), fit.zeta.ln(), fit.delay_s], &unlimited(settings), settings)
        .ok_or_else(|| CalibrationError::Optimiser("axis fit left the search box".into()))
}

fn unlimited(settings: &DroneFitSettings) -> DroneParams {
    DroneParams { v_max: 1e6, a_max: 1e9, ..settings.initial }
}

fn fit_axes(logs: &[Prepared], settings: &DroneFitSettings) -> Result<[AxisFit; 3], CalibrationError> {
    let base = unlimited(settings);
    let mut out = [AxisFit { omega: 0.0, zeta: 0.0, delay_s: 0.0, rms_m: 0.0 }; 3];
    for (a, slot) in out.iter_mut().enumerate() {
        let cost = |x: &[f64]| {
            decode(x, &base, settings)
                .and_then(|(p, lead)| simulate_all(logs, &p, lead))
                .map_or(f64::INFINITY, |s| (s.sse_axis[a] / s.n.max(1) as f64).sqrt())
        };
        let i = settings.initial;
        let x0 = [i.omega.ln(), i.zeta.ln(), i.latency];
        let (x, _, _) = nelder_mead(cost, &x0, &[0.3, 0.3, 0.03], settings.max_iters, None)?;
        let (x, rms, _) = nelder_mead(cost, &x, &[0.05, 0.05, 0.005], settings.max_iters, None)?;
        *slot = AxisFit { omega: x[0].exp(), zeta: x[1].exp(), delay_s: x[2], rms_m: rms };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::synthetic::{SyntheticDrone, linear_drone, synthetic_drone_log};

    #[test]
    fn a_shared_model_is_recovered_on_the_horizontal_axes() {
        let truth = linear_drone(3.6, 0.62, 0.065);
        let shape = SyntheticDrone { duration_s: 30.0, ..SyntheticDrone::default() };
        let logs: Vec<DroneLog> = ["a", "b"]
            .iter()
            .enumerate()
            .map(|(k, f)| synthetic_drone_log(&truth, &shape, f, "d", 20 + k as u64).unwrap())
            .collect();
        let axes = fit_per_axis(&logs, &DroneFitSettings::default()).unwrap();
        // z holds its altitude in these logs, so only x and y constrain the model.
        for fit in &axes[..2] {
            assert!((fit.omega / 3.6 - 1.0).abs() < 0.02, "{fit:?}");
            assert!((fit.zeta / 0.62 - 1.0).abs() < 0.02, "{fit:?}");
            assert!((fit.delay_s / 0.065 - 1.0).abs() < 0.02, "{fit:?}");
        }
        let folds = cross_validate_per_axis(&logs, &DroneFitSettings::default()).unwrap();
        assert_eq!(folds.len(), 2);
        assert!(folds.iter().all(|f| f.ratio < 0.1), "{folds:?}");
    }
}
