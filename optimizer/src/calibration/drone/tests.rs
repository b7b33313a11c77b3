//! Tests of the SPEC §4 drone fit on synthetic logs: recovered parameters, the delay and clock
//! offset, feed-forward, noise, limits and the naive baselines (split out of `drone.rs`).

use super::*;
use crate::calibration::Track;
use crate::calibration::synthetic::{SyntheticDrone, linear_drone, synthetic_drone_log};

fn truth() -> DroneParams {
    linear_drone(3.6, 0.62, 0.065)
}

#[test]
fn synthetic_logs_recover_the_true_parameters() {
    let shape = SyntheticDrone { duration_s: 40.0, ..SyntheticDrone::default() };
    let logs: Vec<DroneLog> = (0..2)
        .map(|s| synthetic_drone_log(&truth(), &shape, "synthetic", &format!("d{s}"), s).unwrap())
        .collect();
    let fit = fit_drones(&logs, &DroneFitSettings::default()).unwrap();
    let p = fit.params;
    let t = truth();
    approx::assert_relative_eq!(p.omega, t.omega, max_relative = 0.02);
    approx::assert_relative_eq!(p.zeta, t.zeta, max_relative = 0.02);
    approx::assert_relative_eq!(p.latency, t.latency, max_relative = 0.02);
    assert_eq!(fit.clock_offset_s, 0.0, "a positive delay is all latency");
    // Limits far above the flight's demands: reported as not constrained.
    assert!(matches!(fit.v_max, LimitEstimate::NotConstrained { .. }), "{:?}", fit.v_max);
    assert!(matches!(fit.a_max, LimitEstimate::NotConstrained { .. }), "{:?}", fit.a_max);
    assert!(fit.rms_m < 0.1 * fit.naive.rms_m, "{} vs naive {}", fit.rms_m, fit.naive.rms_m);
    assert!(fit.naive.best_delay_rms_m <= fit.naive.rms_m);
}

#[test]
fn synthetic_feedforward_logs_recover_all_four_parameters() {
    // Limits far out of reach: fed forward, each setpoint jump is an acceleration impulse of
    // ω²·(2ζk/ω)·jump/T, which a 1 ms generator grid makes hundreds of m/s².
    let t = DroneParams { velocity_feedforward: 0.7, v_max: 1e3, a_max: 1e6, ..truth() };
    let shape = SyntheticDrone { duration_s: 40.0, ..SyntheticDrone::default() };
    let logs: Vec<DroneLog> =
        (0..2).map(|s| synthetic_drone_log(&t, &shape, &format!("f{s}"), "d", 40 + s).unwrap()).collect();
    // On the generator's own 1 ms grid the fit is of exactly the model that made the logs.
    let settings =
        DroneFitSettings { fit_velocity_feedforward: true, sim_dt: 0.001, ..DroneFitSettings::default() };
    let fit = fit_drones(&logs, &settings).unwrap();
    let p = fit.params;
    approx::assert_relative_eq!(p.omega, t.omega, max_relative = 0.02);
    approx::assert_relative_eq!(p.zeta, t.zeta, max_relative = 0.02);
    approx::assert_relative_eq!(p.latency, t.latency, max_relative = 0.02);
    approx::assert_relative_eq!(p.velocity_feedforward, 0.7, max_relative = 0.02);
    approx::assert_relative_eq!(ramp_lag_s(&p), ramp_lag_s(&t), max_relative = 0.02);
    assert!(fit.rms_m < 0.1 * fit.naive.rms_m, "{} vs naive {}", fit.rms_m, fit.naive.rms_m);
    // On the default 5 ms grid the fed-forward impulse of a jump is held 5 ms instead of 1 ms,
    // i.e. arrives 2 ms later on average; the fit takes that out of τ, the rest stays put.
    let coarse = DroneFitSettings { sim_dt: 0.005, ..settings };
    let c = fit_drones(&logs, &coarse).unwrap().params;
    approx::assert_relative_eq!(c.omega, t.omega, max_relative = 0.02);
    approx::assert_relative_eq!(c.zeta, t.zeta, max_relative = 0.02);
    approx::assert_relative_eq!(c.velocity_feedforward, 0.7, max_relative = 0.02);
    assert!((c.latency - (t.latency - 0.002)).abs() < 0.001, "{c:?}");
    // SPEC §4's model (k held at 0) cannot express the short ramp lag: it explains them worse.
    let spec_settings = DroneFitSettings { fit_velocity_feedforward: false, ..settings };
    let spec = fit_drones(&logs, &spec_settings).unwrap();
    assert_eq!(spec.params.velocity_feedforward, 0.0);
    assert!(fit.rms_m < 0.5 * spec.rms_m, "{} vs SPEC {}", fit.rms_m, spec.rms_m);
    // The held-out folds fit k too, and predict the other flight better than SPEC §4's folds.
    let cv = crate::calibration::cross_validate(&logs, &settings).unwrap();
    let cv_spec = crate::calibration::cross_validate(&logs, &spec_settings).unwrap();
    for (f, g) in cv.folds.iter().zip(&cv_spec.folds) {
        approx::assert_relative_eq!(f.params.velocity_feedforward, 0.7, max_relative = 0.02);
        assert!(f.ratio < g.ratio, "{} vs {}", f.ratio, g.ratio);
    }
}

#[test]
fn spec_logs_fit_no_feedforward() {
    // Logs of SPEC §4's model: the free gain stays at (or within noise of) 0 and the fit is the
    // SPEC fit's, no worse.
    let shape = SyntheticDrone { duration_s: 30.0, ..SyntheticDrone::default() };
    let log = synthetic_drone_log(&truth(), &shape, "f", "d", 5).unwrap();
    let spec_settings = DroneFitSettings { fit_limits: false, ..DroneFitSettings::default() };
    let settings = DroneFitSettings { fit_velocity_feedforward: true, ..spec_settings };
    let fit = fit_drones(std::slice::from_ref(&log), &settings).unwrap();
    let spec = fit_drones(std::slice::from_ref(&log), &spec_settings).unwrap();
    assert!(fit.params.velocity_feedforward < 0.01, "{:?}", fit.params);
    approx::assert_relative_eq!(fit.params.omega, 3.6, max_relative = 0.02);
    approx::assert_relative_eq!(fit.params.zeta, 0.62, max_relative = 0.02);
    assert!(fit.rms_m <= spec.rms_m * 1.0001, "{} vs SPEC {}", fit.rms_m, spec.rms_m);
    // Without the option the gain is held at the initial one: k = 0.3 fixed, not fitted.
    let fixed = DroneFitSettings {
        initial: DroneParams { velocity_feedforward: 0.3, ..spec_settings.initial },
        ..spec_settings
    };
    let held = fit_drones(std::slice::from_ref(&log), &fixed).unwrap();
    assert_eq!(held.params.velocity_feedforward, 0.3);
    assert!(held.rms_m > spec.rms_m);
}

#[test]
fn late_setpoint_timestamps_are_recovered_as_a_clock_offset() {
    // Latency 0.02 s, setpoints logged 0.07 s after they were sent: total delay −0.05 s.
    let shape = SyntheticDrone { duration_s: 40.0, ..SyntheticDrone::default() };
    let t = DroneParams { latency: 0.02, ..truth() };
    let logs: Vec<DroneLog> = (0..2)
        .map(|s| {
            let mut log = synthetic_drone_log(&t, &shape, "synthetic", &format!("d{s}"), 10 + s).unwrap();
            log.setpoints.t.iter_mut().for_each(|x| *x += 0.07);
            log
        })
        .collect();
    let settings = DroneFitSettings { max_clock_offset_s: 0.3, ..DroneFitSettings::default() };
    let fit = fit_drones(&logs, &settings).unwrap();
    approx::assert_relative_eq!(fit.params.omega, t.omega, max_relative = 0.02);
    approx::assert_relative_eq!(fit.params.zeta, t.zeta, max_relative = 0.02);
    assert_eq!(fit.params.latency, 0.0);
    approx::assert_relative_eq!(fit.clock_offset_s, -0.05, max_relative = 0.02);
    let rms = simulate_rms(&logs[0], &fit.params, fit.clock_offset_s, &settings).unwrap();
    assert!(rms < 0.1 * fit.naive.rms_m, "{rms}");
}

#[test]
fn measurement_noise_shows_up_as_the_residual() {
    let shape = SyntheticDrone { duration_s: 30.0, ..SyntheticDrone::default() };
    let noisy = DroneParams { noise_std: 0.01, ..truth() };
    let log = synthetic_drone_log(&noisy, &shape, "synthetic", "n", 7).unwrap();
    let fit = fit_drones(&[log], &DroneFitSettings::default()).unwrap();
    approx::assert_relative_eq!(fit.params.noise_std, 0.01, max_relative = 0.05);
    approx::assert_relative_eq!(fit.params.omega, 3.6, max_relative = 0.03);
    approx::assert_relative_eq!(fit.params.latency, 0.065, max_relative = 0.05);
}

#[test]
fn an_active_speed_limit_is_detected() {
    let shape = SyntheticDrone { duration_s: 40.0, amplitude_m: 1.5, ..SyntheticDrone::default() };
    let limited = DroneParams { v_max: 0.6, ..truth() };
    let log = synthetic_drone_log(&limited, &shape, "synthetic", "v", 3).unwrap();
    let fit = fit_drones(&[log], &DroneFitSettings::default()).unwrap();
    match fit.v_max {
        LimitEstimate::Fitted { value } => approx::assert_relative_eq!(value, 0.6, max_relative = 0.02),
        other => panic!("speed limit not detected: {other:?}"),
    }
    approx::assert_relative_eq!(fit.params.omega, 3.6, max_relative = 0.02);
}

#[test]
fn naive_model_finds_the_clock_offset_of_a_delayed_copy() {
    // Positions are the setpoints 0.2 s late: the naive model with that offset is exact.
    let t: Vec<f64> = (0..3000).map(|i| i as f64 * 0.01).collect();
    let f = |t: f64| [0.5 * (0.7 * t).sin(), 0.3 * (0.4 * t).cos(), 1.0];
    let setpoints = Track { t: t.clone(), p: t.iter().map(|&s| f(s)).collect() };
    let positions = Track { t: t.clone(), p: t.iter().map(|&s| f(s - 0.2)).collect() };
    let log = DroneLog { flight: "f".into(), drone: "d".into(), setpoints, positions };
    let n = naive_error(&[log], &DroneFitSettings::default()).unwrap();
    // Setpoints every 0.01 s held: any offset in (0.19, 0.2] picks the same samples.
    assert!(n.best_delay_s > 0.19 && n.best_delay_s <= 0.2 + 1e-9 && n.best_delay_rms_m < 1e-9, "{n:?}");
    assert!(n.rms_m > 0.05, "no offset: {n:?}");
}

#[test]
fn bad_input_is_rejected() {
    let s = DroneFitSettings::default();
    assert!(matches!(fit_drones(&[], &s), Err(CalibrationError::NoLogs { .. })));
    let bad = DroneFitSettings { sim_dt: 0.0, ..s };
    assert!(matches!(bad.validate(), Err(CalibrationError::InvalidSetting { field: "sim_dt", .. })));
    let bad = DroneFitSettings { limit_min_improvement: f64::NAN, ..s };
    assert!(bad.validate().is_err());
    let bad = DroneFitSettings { max_clock_offset_s: -0.1, ..s };
    assert!(matches!(
        bad.validate(),
        Err(CalibrationError::InvalidSetting { field: "max_clock_offset_s", .. })
    ));
    let shape = SyntheticDrone { duration_s: 20.0, ..SyntheticDrone::default() };
    let mut log = synthetic_drone_log(&truth(), &shape, "f", "d", 1).unwrap();
    assert!(matches!(
        simulate_rms(&log, &truth(), 0.1, &s),
        Err(CalibrationError::InvalidSetting { field: "clock_offset_s", .. })
    ));
    let mut repeated = log.clone();
    repeated.positions.t[10] = repeated.positions.t[9];
    assert!(matches!(fit_drones(&[repeated], &s), Err(CalibrationError::NonMonotonic { index: 10, .. })));
    log.positions.t.iter_mut().for_each(|t| *t += 100.0);
    assert!(matches!(fit_drones(&[log], &s), Err(CalibrationError::NoOverlap { .. })));
}
