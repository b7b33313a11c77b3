//! Diagnostic: the profile of the drone fit over the latency, i.e. the best ω_d, ζ_d and RMS error
//! of SPEC §4's model with τ held at each of a list of values.
//!
//! On a smooth, slow reference the model's lag on the setpoint is about 2ζ_d/ω_d + τ, so τ trades
//! against ω_d and ζ_d along a valley of the cost; the profile shows how flat the valley is, i.e.
//! how well the data identify τ at all. On the SwarmTouch flights it is flat to a fraction of a
//! millimetre: the fitted τ = 0 and the SPEC's 0.03–0.08 s are statistically the same fit.
//!
//! ## References
//! - D. M. Bates, D. G. Watts, *Nonlinear Regression Analysis and Its Applications* (1988), §6.1
//!   (profile traces).
//! - J. A. Nelder, R. Mead, "A simplex method for function minimization", Computer Journal 7 (1965).

use swarmgear_model::drone::DroneParams;

use super::drone::{DroneFitSettings, Prepared, prepare, simulate_all};
use super::{CalibrationError, DroneLog, check_setting, nelder_mead};

/// The best linear fit at one fixed latency.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatencyPoint {
    /// The latency held fixed, s.
    pub latency_s: f64,
    /// Best natural frequency at that latency, rad/s.
    pub omega: f64,
    /// Best damping ratio at that latency.
    pub zeta: f64,
    /// RMS 3-D position error, m.
    pub rms_m: f64,
}

/// Fit ω_d, ζ_d (limits off, no clock offset) to all `logs` together at each latency of
/// `latencies_s` (each in [0, `settings.max_latency_s`]).
pub fn latency_profile(
    logs: &[DroneLog],
    settings: &DroneFitSettings,
    latencies_s: &[f64],
) -> Result<Vec<LatencyPoint>, CalibrationError> {
    for &t in latencies_s {
        check_setting("latency_s", t, (0.0..=settings.max_latency_s).contains(&t), "in [0, max_latency_s]")?;
    }
    let prepared = prepare(logs, settings)?;
    latencies_s.iter().map(|&t| fit_at(&prepared, settings, t)).collect()
}

fn fit_at(
    logs: &[Prepared],
    settings: &DroneFitSettings,
    latency: f64,
) -> Result<LatencyPoint, CalibrationError> {
    let params = |x: &[f64]| {
        let (omega, zeta) = (x[0].exp(), x[1].exp());
        ((0.1..=100.0).contains(&omega) && (0.01..=10.0).contains(&zeta)).then_some(DroneParams {
            omega,
            zeta,
            latency,
            v_max: 1e6,
            a_max: 1e9,
            noise_std: 0.0,
            ..settings.initial
        })
    };
    let cost =
        |x: &[f64]| params(x).and_then(|p| simulate_all(logs, &p, 0.0)).map_or(f64::INFINITY, |s| s.rms());
    let i = settings.initial;
    let (x, _, _) = nelder_mead(cost, &[i.omega.ln(), i.zeta.ln()], &[0.3, 0.3], settings.max_iters, None)?;
    let (x, rms_m, _) = nelder_mead(cost, &x, &[0.05, 0.05], settings.max_iters, None)?;
    Ok(LatencyPoint { latency_s: latency, omega: x[0].exp(), zeta: x[1].exp(), rms_m })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::synthetic::{SyntheticDrone, linear_drone, synthetic_drone_log};

    #[test]
    fn the_profile_is_lowest_at_the_true_latency() {
        let truth = linear_drone(3.6, 0.62, 0.065);
        let shape = SyntheticDrone { duration_s: 25.0, ..SyntheticDrone::default() };
        let log = synthetic_drone_log(&truth, &shape, "f", "d", 9).unwrap();
        let s = DroneFitSettings::default();
        let profile = latency_profile(std::slice::from_ref(&log), &s, &[0.0, 0.03, 0.065, 0.1]).unwrap();
        assert_eq!(profile.len(), 4);
        let best = profile.iter().min_by(|a, b| a.rms_m.total_cmp(&b.rms_m)).unwrap();
        assert_eq!(best.latency_s, 0.065, "{profile:?}");
        assert!((best.omega / 3.6 - 1.0).abs() < 0.02 && (best.zeta / 0.62 - 1.0).abs() < 0.02, "{best:?}");
        // Away from it ω_d compensates: less latency, slower loop (the same total lag).
        assert!(profile[0].omega < profile[3].omega, "{profile:?}");
        assert!(matches!(
            latency_profile(std::slice::from_ref(&log), &s, &[-0.01]),
            Err(CalibrationError::InvalidSetting { field: "latency_s", .. })
        ));
        assert!(latency_profile(std::slice::from_ref(&log), &s, &[f64::NAN]).is_err());
    }
}
