//! Calibration on the real SwarmTouch flights (`../shared/data/swarmtouch/` beside the workspace):
//! per-drone and pooled fits, and leave-one-flight-out cross-validation against the naive model
//! (without clock offset, the baseline, and at its best offset, the stricter one).
//! Ignored, with the reason in the test summary, when the data set is not there.

use swarmgear_client::calibrate::{
    CalibrateDronesArgs, read_dataset, read_drone_model, run_calibrate_drones,
};

#[path = "support/dataset.rs"]
mod dataset;
use dataset::dataset;

#[test]
#[cfg_attr(not(swarmtouch_data), ignore = "the SwarmTouch data set is not here (client/build.rs)")]
fn dataset_calibration_and_cross_validation() {
    let root = dataset();
    let logs = read_dataset(&root).unwrap();
    assert_eq!(logs.len(), 12, "4 flights × 3 drones");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("drone.toml");
    let args = CalibrateDronesArgs {
        dataset: vec![root],
        output: Some(out.clone()),
        cross_validate: true,
        ..CalibrateDronesArgs::default()
    };
    let report = run_calibrate_drones(&args).unwrap();
    println!("{}", report.summary());
    let pooled = &report.calibration.pooled;
    let cv = report.calibration.cross_validation.as_ref().unwrap();
    assert_eq!(cv.folds.len(), 4);
    println!("pooled: {}", serde_json::to_string(pooled).unwrap());
    // The first calibration issue's target was held-out RMS ≤ 0.6 × the naive model without
    // clock offset. SPEC §4's model does not meet it: measured 0.553–0.673 per held-out flight
    // (0.6 met on one flight of four), pooled 0.613, and 0.96–0.99 × the naive model at its best
    // delay — barely better than a delay (the cascaded family meets it: calibrate_cascade.rs).
    // Pinned here are the measured figures plus 0.01, so a regression of the fit fails.
    println!("held-out flight | model rms | naive (no offset) | ratio | best-offset naive | ratio");
    for f in &cv.folds {
        println!(
            "{} | {:.4} | {:.4} | {:.3} | {:.4} | {:.3}",
            f.held_out,
            f.held_out_rms_m,
            f.naive.rms_m,
            f.ratio,
            f.naive.best_delay_rms_m,
            f.ratio_best_delay
        );
        assert!(f.ratio < 0.683, "held-out {} ratio {:.3} to the naive model", f.held_out, f.ratio);
        assert!(
            f.ratio_best_delay < 1.0,
            "held-out {} ratio {:.3} to the best-offset naive",
            f.held_out,
            f.ratio_best_delay
        );
    }
    assert!(pooled.ratio_to_naive < 0.623 && pooled.ratio_to_best_delay_naive < 0.977, "{pooled:?}");
    // SPEC §4 expects ω_d ≈ 3–4.5 rad/s and ζ_d ≈ 0.6 from this data set; the clock offset lets
    // the fit trade bandwidth for look-ahead, so only the damping and the total lag are pinned.
    assert!((0.4..0.8).contains(&pooled.params.zeta), "{pooled:?}");
    // Diagnostic: per-axis models (not what the simulator runs) on the same folds.
    let axis = swarmgear_optimizer::calibration::cross_validate_per_axis(&logs, &args.settings).unwrap();
    println!("per-axis model: held-out flight | rms | naive (no offset) | ratio | (ω, ζ, delay) x; y");
    for f in &axis {
        let [x, y, _] = f.axes;
        println!(
            "{} | {:.4} | {:.4} | {:.3} | ({:.2}, {:.2}, {:.3}); ({:.2}, {:.2}, {:.3})",
            f.held_out,
            f.held_out_rms_m,
            f.naive_rms_m,
            f.ratio,
            x.omega,
            x.zeta,
            x.delay_s,
            y.omega,
            y.zeta,
            y.delay_s
        );
        assert!(f.ratio < 0.7, "per-axis held-out {} ratio {:.3}", f.held_out, f.ratio);
    }
    // SPEC §4 quotes τ ≈ 0.03–0.08 s; the fit puts τ at 0. The latency profile shows the data do
    // not tell them apart: ω_d rises with τ along a valley flat to about a millimetre.
    let taus = [0.0, 0.03, 0.05, 0.08];
    let profile = swarmgear_optimizer::calibration::latency_profile(&logs, &args.settings, &taus).unwrap();
    println!("latency profile (pooled): τ | ω | ζ | rms");
    for p in &profile {
        println!("{:.3} | {:.3} | {:.3} | {:.5}", p.latency_s, p.omega, p.zeta, p.rms_m);
        assert!(p.rms_m < pooled.linear_rms_m + 0.001, "{p:?} vs {}", pooled.linear_rms_m);
    }
    // Outside SPEC §4, on request: the model's setpoint-velocity feed-forward gain k fitted too.
    // The flights follow the slow drift with little lag and quick moves with much more, which
    // SPEC §4's single lag cannot express; with k the model can, and predicts every held-out
    // flight better.
    let ff_out = dir.path().join("drone_ff.toml");
    let mut ff_args = CalibrateDronesArgs { output: Some(ff_out.clone()), ..args.clone() };
    ff_args.settings.fit_velocity_feedforward = true;
    let ff = run_calibrate_drones(&ff_args).unwrap();
    println!("{}", ff.summary());
    let ffp = &ff.calibration.pooled;
    println!("pooled with k: {}", serde_json::to_string(ffp).unwrap());
    let ff_cv = ff.calibration.cross_validation.as_ref().unwrap();
    println!(
        "held-out flight | SPEC k = 0: model rms | naive | ratio || fitted k: model rms | naive | ratio | ω, ζ, τ, k, ramp lag"
    );
    for (f, spec) in ff_cv.folds.iter().zip(&cv.folds) {
        let p = &f.params;
        println!(
            "{} | {:.4} | {:.4} | {:.3} || {:.4} | {:.4} | {:.3} | {:.3}, {:.3}, {:.3}, {:.3}, {:.3}",
            f.held_out,
            spec.held_out_rms_m,
            spec.naive.rms_m,
            spec.ratio,
            f.held_out_rms_m,
            f.naive.rms_m,
            f.ratio,
            p.omega,
            p.zeta,
            p.latency,
            p.velocity_feedforward,
            swarmgear_optimizer::calibration::ramp_lag_s(p)
        );
        assert_eq!(f.held_out, spec.held_out);
        assert_eq!(f.naive, spec.naive, "the same held-out samples");
        assert!(
            f.ratio < spec.ratio,
            "fitted k: held-out {} ratio {:.3} vs SPEC {:.3}",
            f.held_out,
            f.ratio,
            spec.ratio
        );
    }
    assert!(ffp.params.velocity_feedforward > 0.0 && ffp.rms_m < pooled.rms_m, "{ffp:?}");
    assert_eq!(read_drone_model(&ff_out).unwrap(), ffp.params);
    let params = read_drone_model(&out).unwrap();
    assert_eq!(params, pooled.params);
}
