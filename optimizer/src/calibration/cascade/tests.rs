//! Tests of the cascaded-model fit on synthetic logs: the recovered loop and its identifiability,
//! the residual disturbance and leave-one-flight-out prediction (split out of `cascade.rs`).

use super::*;
use crate::calibration::synthetic::{SyntheticDrone, synthetic_cascade_log};

fn truth() -> CascadeAxis {
    CascadeAxis {
        kp: 1.6,
        kv: 4.5,
        ki: 1.5,
        lag_s: 0.09,
        feedforward: 0.6,
        latency: 0.05,
        v_max: 50.0,
        a_max: 500.0,
    }
}

#[test]
fn synthetic_logs_recover_the_loop_and_say_z_is_not_identified() {
    // x and y differ; z holds altitude, never excited: its gains must not be claimed.
    let y = CascadeAxis { kp: 2.2, kv: 6.0, feedforward: 0.9, ..truth() };
    let params = CascadeParams { axes: [truth(), y, truth()], noise_std: 0.0 };
    let shape = SyntheticDrone { duration_s: 60.0, setpoint_period_s: 0.025, ..SyntheticDrone::default() };
    let logs: Vec<DroneLog> = (0..2)
        .map(|s| synthetic_cascade_log(&params, &shape, &format!("f{s}"), "d", 3 + s).unwrap())
        .collect();
    let settings = CascadeFitSettings { tying: AxisTying::PerAxis, ..CascadeFitSettings::default() };
    let fit = fit_cascade(&logs, &settings).unwrap();
    for (ax, want) in [(0, truth()), (1, y)] {
        let g = &fit.groups[ax];
        let got = g.axis;
        for (name, a, b) in [
            ("kp", got.kp, want.kp),
            ("kv", got.kv, want.kv),
            ("ki", got.ki, want.ki),
            ("lag", got.lag_s, want.lag_s),
            ("kff", got.feedforward, want.feedforward),
            ("tau", got.latency, want.latency),
        ] {
            assert!((a - b).abs() < 0.02 * b, "axis {ax} {name}: {a} vs {b}");
        }
        assert!(g.estimates.iter().all(|e| e.status == Identification::Identified), "{g:?}");
        assert!(matches!(g.a_max, LimitEstimate::NotConstrained { .. }), "{g:?}");
    }
    let z = &fit.groups[2];
    assert!(z.estimates.iter().any(|e| e.status != Identification::Identified), "{z:?}");
    assert!(fit.rms_m < 1e-3 && fit.ratio_to_naive < 0.05, "{} vs naive {:?}", fit.rms_m, fit.naive);
}

#[test]
fn the_residual_process_round_trips_through_the_disturbance_model() {
    // A Gauss–Markov series with known σ and τ_c: its lag-one estimate gives back τ_c, and
    // gauss_markov turns the description into exactly those model parameters.
    use rand::SeedableRng;
    use swarmgear_model::drone::{GaussMarkov, GaussMarkovParams};
    let truth = GaussMarkovParams { sigma_m: [0.012; 3], correlation_time_s: [0.8; 3] };
    let dt = 1.0 / 60.0;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut g = GaussMarkov::new(&truth, dt, 1, &mut rng).unwrap();
    let series: Vec<f64> = (0..200_000)
        .map(|_| {
            g.step(&mut rng);
            g.value(0)[0]
        })
        .collect();
    let rho = lag_one(&series);
    let tau = -dt / rho.ln();
    assert!((tau / 0.8 - 1.0).abs() < 0.05, "τ_c {tau}");
    let d = AxisDisturbance { sigma_m: 0.012, rho, sample_dt_s: dt, correlation_time_s: tau };
    let back = gauss_markov(&[d; 3]);
    assert_eq!(back.correlation_time_s, [tau; 3]);
    let white = AxisDisturbance { rho: -0.1, correlation_time_s: 0.0, ..d };
    assert!(gauss_markov(&[white; 3]).validate().is_ok());
}

#[test]
fn leave_one_flight_out_predicts_unseen_flights_and_evaluation_matches() {
    let params = CascadeParams { axes: [truth(); 3], noise_std: 0.0 };
    let shape = SyntheticDrone { duration_s: 40.0, setpoint_period_s: 0.025, ..SyntheticDrone::default() };
    let logs: Vec<DroneLog> = (0..3)
        .map(|s| {
            synthetic_cascade_log(&params, &shape, &format!("f{s}"), &format!("d{}", s % 2), 20 + s).unwrap()
        })
        .collect();
    let settings = CascadeFitSettings::default();
    let cv = crate::calibration::cross_validate_cascade(&logs, &settings, None).unwrap();
    assert_eq!(cv.folds.len(), 3);
    for f in &cv.folds {
        assert!(f.score.ratio < 0.05 && f.score.ratio_best_delay < 0.1, "{:?}", f.score);
        assert!((f.params.axes[0].kp - 1.6).abs() < 0.03, "{:?}", f.params.axes[0]);
    }
    // Scoring the true model without refitting: near-zero error on every flight (what is left
    // is the start at rest mid-flight, decayed over the warm-up), and the pooled error is the
    // samples-weighted root mean square of the flights'.
    let eval = crate::calibration::evaluate_cascade(&logs, &params, &settings).unwrap();
    assert!(eval.pooled.rms_m < 1e-3 && eval.pooled.worst_ratio < 0.01, "{:?}", eval.pooled);
    let n: usize = eval.flights.iter().map(|f| f.samples).sum();
    let want =
        (eval.flights.iter().map(|f| f.rms_m.powi(2) * f.samples as f64).sum::<f64>() / n as f64).sqrt();
    assert!((eval.pooled.rms_m - want).abs() < 1e-15);
    let one = &logs[..1];
    assert!(matches!(
        crate::calibration::cross_validate_cascade(one, &settings, None),
        Err(CalibrationError::TooFewFlights { flights: 1 })
    ));
    let bad = CascadeParams { noise_std: f64::NAN, ..params };
    assert!(crate::calibration::evaluate_cascade(&logs, &bad, &settings).is_err());
}
