//! `CalibrateDrones` against the real server binary: synthetic logs flown by the model itself give
//! the same fit over gRPC as in-process, bad logs name their field, oversized logs hit the limit.

use swarmgear_model::drone::DroneParams;
use swarmgear_optimizer::calibration::calibrate_holdout;
use swarmgear_optimizer::calibration::synthetic::{SyntheticDrone, linear_drone, synthetic_drone_log};
use swarmgear_proto::convert;
use swarmgear_proto::v1::{self, CalibrateDronesRequest};
use swarmgear_tests::{ServerProcess, assert_close, client};
use tonic::Code;
use tonic_types::StatusExt;

fn truth() -> DroneParams {
    linear_drone(3.4, 0.6, 0.04)
}

/// Two flights of two drones, 20 s each; flight "b" held out.
fn request() -> CalibrateDronesRequest {
    request_of(&truth())
}

/// [`request`] with logs flown by `model`.
fn request_of(model: &DroneParams) -> CalibrateDronesRequest {
    let shape = SyntheticDrone { duration_s: 20.0, ..SyntheticDrone::default() };
    let mut logs = Vec::new();
    for (k, flight) in ["a", "b"].iter().enumerate() {
        for (j, drone) in ["cf1", "cf2"].iter().enumerate() {
            let log = synthetic_drone_log(model, &shape, flight, drone, 10 * k as u64 + j as u64)
                .expect("synthetic log");
            logs.push(convert::flight_log_to_proto(&log));
        }
    }
    CalibrateDronesRequest { logs, holdout_flights: vec!["b".into()], seed: 5, ..Default::default() }
}

/// A fit that outlasts a 100 ms deadline by an order of magnitude on any machine: four flights
/// of six drones, 60 s each, limits fitted too (18× the data of [`request`], whose fit converges
/// in about 70 ms: too fast to meet a deadline reliably).
fn long_request() -> CalibrateDronesRequest {
    let shape = SyntheticDrone::default();
    let mut logs = Vec::new();
    for (k, flight) in ["a", "b", "c", "d"].iter().enumerate() {
        for j in 0..6 {
            let log = synthetic_drone_log(&truth(), &shape, flight, &format!("cf{j}"), 10 * k as u64 + j)
                .expect("synthetic log");
            logs.push(convert::flight_log_to_proto(&log));
        }
    }
    CalibrateDronesRequest {
        logs,
        holdout_flights: vec!["d".into()],
        fit_limits: true,
        seed: 5,
        ..Default::default()
    }
}

fn same_fit(server: &v1::DroneFit, local: &v1::DroneFit) {
    assert_eq!(server.drone, local.drone);
    assert_eq!(server.samples, local.samples);
    let (m, l) = (server.model.expect("model"), local.model.expect("model"));
    for (a, b, what) in [
        (m.omega_d_rad_s, l.omega_d_rad_s, "omega"),
        (m.zeta_d, l.zeta_d, "zeta"),
        (m.latency_s, l.latency_s, "latency"),
        (m.v_max_m_s, l.v_max_m_s, "v_max"),
        (m.a_max_m_s2, l.a_max_m_s2, "a_max"),
        (m.noise_std_m, l.noise_std_m, "noise"),
        (m.velocity_feedforward, l.velocity_feedforward, "velocity feed-forward"),
    ] {
        assert_close(a.expect(what), b.expect(what), what);
    }
    assert_close(server.ramp_lag_s, local.ramp_lag_s, "ramp lag");
    assert_close(server.rms_error_m, local.rms_error_m, "rms");
    assert_close(server.naive_rms_error_m, local.naive_rms_error_m, "naive rms");
    assert_close(
        server.naive_best_offset_rms_error_m,
        local.naive_best_offset_rms_error_m,
        "best-offset naive",
    );
    assert_close(server.setpoint_clock_offset_s, local.setpoint_clock_offset_s, "clock offset");
}

#[tokio::test]
async fn calibrate_drones_equals_the_in_process_fit() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let req = request();
    let reply = client.calibrate_drones(req.clone()).await.expect("calibrates").into_inner();

    let call = convert::calibration_request(&req).expect("converts");
    let cal = calibrate_holdout(&call.logs, &call.holdout_flights, &call.settings, None).expect("fits");
    let run = reply.run.clone().expect("run info");
    let local = convert::calibration_response(&cal, run.clone());

    assert_eq!(reply.per_drone.len(), 2);
    for (s, l) in reply.per_drone.iter().zip(&local.per_drone) {
        same_fit(s, l);
    }
    same_fit(reply.pooled.as_ref().expect("pooled"), local.pooled.as_ref().expect("pooled"));
    assert_eq!(reply.holdout.len(), 2);
    for (s, l) in reply.holdout.iter().zip(&local.holdout) {
        assert_eq!((&s.flight, &s.drone, s.samples), (&l.flight, &l.drone, l.samples));
        assert_close(s.rms_error_m, l.rms_error_m, "held-out rms");
        assert_close(s.naive_rms_error_m, l.naive_rms_error_m, "held-out naive");
    }
    assert_eq!(run.seed, 5);
    assert!(run.evaluations > 0);

    // The fit recovers the model that flew the logs, and predicts the held-out flight.
    let pooled = reply.pooled.expect("pooled");
    let m = pooled.model.expect("model");
    assert!((m.omega_d_rad_s.expect("omega") / 3.4 - 1.0).abs() < 0.02, "{m:?}");
    assert!((m.latency_s.expect("latency") / 0.04 - 1.0).abs() < 0.02, "{m:?}");
    for h in &reply.holdout {
        assert_eq!(h.flight, "b");
        assert!(h.rms_error_m < 0.2 * h.naive_rms_error_m, "{h:?}");
    }
}

#[tokio::test]
async fn the_feedforward_option_fits_k_over_grpc_as_in_process() {
    // Logs flown with k = 0.7 (limits out of reach of the fed-forward jumps).
    let model = DroneParams { velocity_feedforward: 0.7, v_max: 1e3, a_max: 1e6, ..truth() };
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let req = CalibrateDronesRequest { fit_velocity_feedforward: true, ..request_of(&model) };
    let reply = client.calibrate_drones(req.clone()).await.expect("calibrates").into_inner();

    let call = convert::calibration_request(&req).expect("converts");
    assert!(call.settings.fit_velocity_feedforward);
    let cal = calibrate_holdout(&call.logs, &call.holdout_flights, &call.settings, None).expect("fits");
    let local = convert::calibration_response(&cal, reply.run.clone().expect("run info"));
    for (s, l) in reply.per_drone.iter().zip(&local.per_drone) {
        same_fit(s, l);
    }
    let pooled = reply.pooled.expect("pooled");
    same_fit(&pooled, local.pooled.as_ref().expect("pooled"));
    for (s, l) in reply.holdout.iter().zip(&local.holdout) {
        assert_close(s.rms_error_m, l.rms_error_m, "held-out rms");
        assert!(s.rms_error_m < 0.1 * s.naive_rms_error_m, "{s:?}");
    }
    let m = pooled.model.expect("model");
    let k = m.velocity_feedforward.expect("k");
    assert!((k / 0.7 - 1.0).abs() < 0.02, "{m:?}");
    let lag = 2.0 * m.zeta_d.expect("zeta") * (1.0 - k) / m.omega_d_rad_s.expect("omega")
        + m.latency_s.expect("tau");
    assert_close(pooled.ramp_lag_s, lag, "ramp lag");

    // Without the option the same logs give SPEC §4's model, k = 0.
    let spec = client
        .calibrate_drones(CalibrateDronesRequest { fit_velocity_feedforward: false, ..req })
        .await
        .expect("calibrates")
        .into_inner();
    let sp = spec.pooled.expect("pooled");
    assert_eq!(sp.model.expect("model").velocity_feedforward, Some(0.0));
    assert!(sp.rms_error_m > 2.0 * pooled.rms_error_m, "{} vs {}", sp.rms_error_m, pooled.rms_error_m);
}

fn violations(status: &tonic::Status) -> Vec<String> {
    let bad = status.get_details_bad_request().expect("BadRequest details");
    bad.field_violations.iter().map(|v| v.field.clone()).collect()
}

#[tokio::test]
async fn bad_logs_name_their_field_and_oversized_logs_hit_the_limit() {
    let server = ServerProcess::start(&["--max-trajectory-samples", "1500"]).expect("server starts");
    let mut client = client(&server).await;
    // 14 s of the 20 s logs: 1400 position samples, under the limit of 1500.
    let mut short = request();
    short.logs.iter_mut().for_each(|l| {
        let p = l.positions.as_mut().expect("positions");
        p.times_s.truncate(1400);
        p.points.truncate(1400);
    });
    let base = CalibrateDronesRequest { holdout_flights: vec![], ..short.clone() };

    let mut nan = base.clone();
    nan.logs[0].setpoints.as_mut().expect("setpoints").points[3].x = f64::NAN;
    let status = client.calibrate_drones(nan).await.expect_err("NaN rejected");
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    assert_eq!(violations(&status), ["logs[0].setpoints.points[3]"]);

    let mut back = base.clone();
    let t = &mut back.logs[1].positions.as_mut().expect("positions").times_s;
    t[7] = t[6];
    let status = client.calibrate_drones(back).await.expect_err("non-monotonic rejected");
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    assert_eq!(violations(&status), ["logs[1].positions.times_s[7]"]);

    let mut empty = base.clone();
    empty.logs[0].positions = Some(v1::TimedPoints::default());
    let status = client.calibrate_drones(empty).await.expect_err("empty rejected");
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    assert_eq!(violations(&status), ["logs[0].positions.times_s"]);

    // 20 s at 100 Hz is 2000 position samples, over the limit of 1500.
    let status = client.calibrate_drones(request()).await.expect_err("over the limit");
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    let quota = status.get_details_quota_failure().expect("QuotaFailure detail");
    assert_eq!(quota.violations[0].subject, "max_trajectory_samples: logs[0].positions");

    // The server keeps serving.
    let reply = client.calibrate_drones(short).await.expect("calibrates under the limit").into_inner();
    assert_eq!(reply.per_drone.len(), 2);
}

#[tokio::test]
async fn a_deadline_stops_the_fit_and_frees_its_slot() {
    use std::time::{Duration, Instant};
    let server = ServerProcess::start(&["--max-concurrent-jobs", "1"]).expect("server starts");
    let mut client = client(&server).await;
    let mut long = tonic::Request::new(long_request());
    // The header alone, without tonic's client-side timer, so the code seen is the server's.
    long.metadata_mut().insert("grpc-timeout", "100m".parse().expect("ascii"));
    let started = Instant::now();
    let status = client.calibrate_drones(long).await.expect_err("deadline");
    let client_timer = status.code() == Code::Cancelled && status.message() == "Timeout expired";
    assert!(
        status.code() == Code::DeadlineExceeded || client_timer,
        "{status:?} after {:?}",
        started.elapsed()
    );
    // The fit (3.7 s on this machine without the deadline) really stopped: with one slot, the next call is admitted at once.
    let mut small = request();
    small.logs.truncate(1);
    small.holdout_flights.clear();
    let mut admitted = false;
    for _ in 0..100 {
        match client.calibrate_drones(small.clone()).await {
            Ok(_) => {
                admitted = true;
                break;
            }
            Err(s) if s.code() == Code::ResourceExhausted => {
                tokio::time::sleep(Duration::from_millis(20)).await
            }
            Err(s) => panic!("unexpected {s:?}"),
        }
    }
    assert!(admitted, "the cancelled calibration never released its slot");
}
