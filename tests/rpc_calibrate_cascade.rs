//! `CalibrateDrones` with the cascaded family and with a model to evaluate, against the real
//! server: the fit, its folds and its ensemble members equal the optimizer in-process; a model
//! scored without refitting gives the in-process scores; SPEC-only settings are refused naming
//! their field.

use swarmgear_model::drone::{CascadeAxis, CascadeParams};
use swarmgear_optimizer::calibration::synthetic::{SyntheticDrone, synthetic_cascade_log};
use swarmgear_optimizer::calibration::{
    CascadeFitSettings, cross_validate_cascade, evaluate_cascade, fit_cascade_members,
};
use swarmgear_proto::convert;
use swarmgear_proto::v1::{self, CalibrateDronesRequest};
use swarmgear_tests::{ServerProcess, client};
use tonic::Code;
use tonic_types::StatusExt;

fn truth(kp: f64) -> CascadeParams {
    let a = CascadeAxis {
        kp,
        kv: 2.2,
        ki: 0.1,
        lag_s: 0.05,
        feedforward: 0.9,
        latency: 0.05,
        v_max: 50.0,
        a_max: 500.0,
    };
    CascadeParams { axes: [a; 3], noise_std: 0.0 }
}

/// Two flights of two drones (20 s each), the drones' loops a little apart.
fn logs() -> Vec<swarmgear_optimizer::calibration::DroneLog> {
    let shape = SyntheticDrone { duration_s: 20.0, setpoint_period_s: 0.025, ..SyntheticDrone::default() };
    let mut logs = Vec::new();
    for (k, flight) in ["a", "b"].iter().enumerate() {
        for (j, (drone, kp)) in [("cf1", 1.2), ("cf2", 1.6)].iter().enumerate() {
            logs.push(
                synthetic_cascade_log(&truth(*kp), &shape, flight, drone, 10 * k as u64 + j as u64)
                    .expect("log"),
            );
        }
    }
    logs
}

fn request() -> CalibrateDronesRequest {
    CalibrateDronesRequest {
        logs: logs().iter().map(convert::flight_log_to_proto).collect(),
        family: v1::DroneFamily::Cascade as i32,
        cross_validate: true,
        fit_members: true,
        seed: 3,
        ..Default::default()
    }
}

#[tokio::test]
async fn a_cascaded_calibration_over_grpc_equals_the_in_process_one() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let remote = client.calibrate_drones(request()).await.expect("calibrates").into_inner();
    assert!(remote.pooled.is_none() && remote.per_drone.is_empty() && remote.evaluation.is_none());
    let c = remote.cascade.expect("a cascaded calibration");
    // In process, on the logs the server converted (the wire's).
    let call = convert::calibration_request(&request()).expect("converts");
    let settings = CascadeFitSettings::default();
    let cv = cross_validate_cascade(&call.logs, &settings, None).expect("in process");
    assert_eq!(c.model, Some(convert::cascade_to_proto(&cv.pooled.params)));
    assert_eq!(c.folds.len(), 2);
    for (w, f) in c.folds.iter().zip(&cv.folds) {
        assert_eq!(w, &convert::held_out_score_to_proto(&f.score));
    }
    assert_eq!(c.held_out.expect("pooled held out").rms_error_m, cv.held_out.rms_m);
    let (members, without) = fit_cascade_members(&call.logs, &settings, None).expect("members");
    assert_eq!(c.members.len(), 4);
    for (w, m) in c.members.iter().zip(&members) {
        assert_eq!(
            (w.log.as_str(), w.model.as_ref()),
            (m.log.as_str(), Some(&convert::cascade_to_proto(&m.cascade)))
        );
    }
    assert_eq!(c.without_drone.iter().map(|w| w.drone.as_str()).collect::<Vec<_>>(), ["cf1", "cf2"]);
    assert_eq!(c.without_drone[0].model, Some(convert::cascade_to_proto(&without[0].cascade)));
    // The synthetic drones are noise-free: the fit explains them far better than the naive model.
    let fit = c.fit.expect("fit score");
    assert!(fit.rms_error_m < 0.1 * fit.naive_rms_error_m, "{fit:?}");
}

#[tokio::test]
async fn a_model_is_scored_without_refitting_and_spec_settings_are_refused() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let model = truth(1.4);
    let evaluate = CalibrateDronesRequest {
        logs: request().logs,
        evaluate: Some(v1::calibrate_drones_request::Evaluate::EvaluateCascade(convert::cascade_to_proto(
            &model,
        ))),
        ..Default::default()
    };
    let remote = client.calibrate_drones(evaluate.clone()).await.expect("scores").into_inner();
    let e = remote.evaluation.expect("an evaluation");
    let call = convert::calibration_request(&evaluate).expect("converts");
    let local = evaluate_cascade(&call.logs, &model, &CascadeFitSettings::default()).expect("in process");
    assert_eq!(e.flights, local.flights.iter().map(convert::held_out_score_to_proto).collect::<Vec<_>>());
    assert_eq!(e.pooled.expect("pooled").rms_error_m, local.pooled.rms_m);

    let field = |status: tonic::Status| -> Vec<String> {
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        let bad = status.get_details_bad_request().expect("BadRequest details");
        bad.field_violations.iter().map(|v| v.field.clone()).collect()
    };
    let mut bad = request();
    bad.holdout_flights = vec!["a".into()];
    assert_eq!(field(client.calibrate_drones(bad).await.expect_err("refused")), ["holdout_flights"]);
    let mut bad = evaluate.clone();
    bad.fit_members = true;
    assert_eq!(field(client.calibrate_drones(bad).await.expect_err("refused")), ["fit_members"]);
    let mut bad = request();
    bad.family = v1::DroneFamily::Spec as i32;
    assert_eq!(field(client.calibrate_drones(bad).await.expect_err("refused")), ["cross_validate"]);
    let mut bad = evaluate;
    if let Some(v1::calibrate_drones_request::Evaluate::EvaluateCascade(m)) = bad.evaluate.as_mut() {
        m.x.as_mut().expect("x").lag_s = 0.0;
    }
    assert_eq!(field(client.calibrate_drones(bad).await.expect_err("refused")), ["evaluate_cascade.x.lag_s"]);
}
