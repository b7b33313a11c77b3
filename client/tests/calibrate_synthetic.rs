//! `calibrate drones|servos` end to end on synthetic telemetry written in the hardware client's
//! layouts (CSV and JSON lines): the files are read, the models recovered within 2 %, and the
//! model files written and read back. Also: malformed files give errors, not panics.

use std::fmt::Write as _;
use std::path::Path;

use swarmgear_client::calibrate::{
    CalibrateDronesArgs, CalibrateServosArgs, read_drone_model, read_drone_telemetry, read_servo_model,
    read_servo_telemetry, run_calibrate_drones, run_calibrate_servos,
};
use swarmgear_model::drone::DroneParams;
use swarmgear_model::servo::{ServoSpec, TrackingSettings};
use swarmgear_optimizer::calibration::DroneLog;
use swarmgear_optimizer::calibration::synthetic::{
    SyntheticDrone, linear_drone, synthetic_drone_log, synthetic_servo_log,
};

const HEADER: &str = "t_s,kind,id,cmd_x,cmd_y,cmd_z,meas_x,meas_y,meas_z,goal_ticks,present_ticks,load_raw,voltage_v,temperature_c";

fn truth() -> DroneParams {
    linear_drone(4.2, 0.55, 0.045)
}

/// One telemetry row per position sample, carrying the setpoint in force then (as the hardware
/// client logs the setpoint it sends beside the last measurement).
fn drone_rows(log: &DroneLog, id: u8, json: bool, out: &mut String) {
    for (&t, p) in log.positions.t.iter().zip(&log.positions.p) {
        let c = log.setpoints.p[log.setpoints.index_at(t)];
        if json {
            let _ = writeln!(
                out,
                r#"{{"t_s":{t},"kind":"drone","id":{id},"cmd":[{},{},{}],"meas":[{},{},{}],"goal_ticks":null,"present_ticks":null,"load_raw":null,"voltage_v":null,"temperature_c":null}}"#,
                c[0], c[1], c[2], p[0], p[1], p[2]
            );
        } else {
            let _ =
                writeln!(out, "{t},drone,{id},{},{},{},{},{},{},,,,,", c[0], c[1], c[2], p[0], p[1], p[2]);
        }
    }
}

#[test]
fn drone_telemetry_csv_and_jsonl_recover_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let shape = SyntheticDrone { duration_s: 30.0, ..SyntheticDrone::default() };
    let a = synthetic_drone_log(&truth(), &shape, "a", "1", 1).unwrap();
    let b = synthetic_drone_log(&truth(), &shape, "b", "2", 2).unwrap();
    let mut csv = format!("{HEADER}\n");
    drone_rows(&a, 1, false, &mut csv);
    std::fs::write(dir.path().join("run_a.csv"), csv).unwrap();
    let mut jsonl = String::new();
    drone_rows(&b, 2, true, &mut jsonl);
    std::fs::write(dir.path().join("run_b.jsonl"), jsonl).unwrap();

    let logs = read_drone_telemetry(&dir.path().join("run_b.jsonl")).unwrap();
    assert_eq!((logs.len(), logs[0].flight.as_str(), logs[0].drone.as_str()), (1, "run_b", "drone2"));

    let out = dir.path().join("drone.json");
    let args = CalibrateDronesArgs {
        telemetry: vec![dir.path().join("run_a.csv"), dir.path().join("run_b.jsonl")],
        output: Some(out.clone()),
        cross_validate: true,
        ..CalibrateDronesArgs::default()
    };
    let report = run_calibrate_drones(&args).unwrap();
    println!("{}", report.summary());
    let p = report.calibration.pooled.params;
    let t = truth();
    // The rows re-sample the setpoints onto the 10 ms position clock, which shows each setpoint
    // change on average 5 ms late: the latency seen in these files is the truth minus 5 ms.
    let seen = t.latency - 0.005;
    approx::assert_relative_eq!(p.omega, t.omega, max_relative = 0.02);
    approx::assert_relative_eq!(p.zeta, t.zeta, max_relative = 0.02);
    assert!((p.latency - seen).abs() < 0.02 * t.latency, "{p:?}");
    assert_eq!(report.calibration.per_drone.len(), 2);
    let cv = report.calibration.cross_validation.as_ref().unwrap();
    assert!(cv.worst_ratio < 0.2, "{cv:?}");
    assert_eq!(read_drone_model(&out).unwrap(), p);
    let json: serde_json::Value = serde_json::from_str(&report.to_json().unwrap()).unwrap();
    assert!(json["calibration"]["pooled"]["params"]["omega"].as_f64().is_some());
}

/// A `t,x,y,z` CSV of the data set's layout.
fn xyz_csv(track: &swarmgear_optimizer::calibration::Track) -> String {
    let mut out = String::from("t,x,y,z\n");
    for (t, p) in track.t.iter().zip(&track.p) {
        let _ = writeln!(out, "{t},{},{},{}", p[0], p[1], p[2]);
    }
    out
}

#[test]
fn velocity_feedforward_is_fitted_on_request_and_carried_by_the_model_file() {
    // Limits out of reach: a fed-forward setpoint jump is an acceleration impulse.
    let t = DroneParams { velocity_feedforward: 0.6, v_max: 1e3, a_max: 1e6, ..truth() };
    let dir = tempfile::tempdir().unwrap();
    let shape = SyntheticDrone { duration_s: 30.0, ..SyntheticDrone::default() };
    for (k, flight) in ["f1", "f2"].iter().enumerate() {
        let log = synthetic_drone_log(&t, &shape, flight, "cf1", 20 + k as u64).unwrap();
        let d = dir.path().join("set").join(flight);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("cf1_sp.csv"), xyz_csv(&log.setpoints)).unwrap();
        std::fs::write(d.join("cf1.csv"), xyz_csv(&log.positions)).unwrap();
    }
    let out = dir.path().join("drone.toml");
    let mut args = CalibrateDronesArgs {
        dataset: vec![dir.path().join("set")],
        output: Some(out.clone()),
        cross_validate: true,
        ..CalibrateDronesArgs::default()
    };
    args.settings.fit_velocity_feedforward = true;
    let report = run_calibrate_drones(&args).unwrap();
    let summary = report.summary();
    println!("{summary}");
    let p = report.calibration.pooled.params;
    approx::assert_relative_eq!(p.omega, t.omega, max_relative = 0.02);
    approx::assert_relative_eq!(p.zeta, t.zeta, max_relative = 0.02);
    approx::assert_relative_eq!(p.velocity_feedforward, 0.6, max_relative = 0.02);
    // The default 5 ms grid holds a fed-forward jump 4 ms longer than the 1 ms generator: τ comes
    // out about 2 ms short.
    assert!((p.latency - (t.latency - 0.002)).abs() < 0.0015, "{p:?}");
    let lag = 2.0 * p.zeta * (1.0 - p.velocity_feedforward) / p.omega + p.latency;
    assert!(report.velocity_feedforward_fitted && (report.ramp_lag_s - lag).abs() < 1e-12);
    let shown = format!("k {:5.3}  ramp lag {:5.3} s", p.velocity_feedforward, lag);
    assert!(summary.contains(&shown) && summary.contains("(fitted)"), "{shown} in {summary}");
    for f in &report.calibration.cross_validation.as_ref().unwrap().folds {
        approx::assert_relative_eq!(f.params.velocity_feedforward, 0.6, max_relative = 0.03);
        assert!(f.ratio < 0.1, "{f:?}");
    }
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("velocity_feedforward"), "{text}");
    assert!(text.contains("velocity_feedforward_fitted = true"), "{text}");
    assert_eq!(read_drone_model(&out).unwrap(), p);
    // Without the option the same logs give SPEC §4's model (k = 0), which fits them worse.
    args.settings.fit_velocity_feedforward = false;
    args.output = None;
    let spec = run_calibrate_drones(&args).unwrap();
    assert_eq!(spec.calibration.pooled.params.velocity_feedforward, 0.0);
    assert!(!spec.velocity_feedforward_fitted);
    assert!(spec.calibration.pooled.rms_m > 2.0 * report.calibration.pooled.rms_m);
    // A model file written before the gain existed loads with k = 0.
    let old: String = text
        .lines()
        .filter(|l| !l.starts_with("velocity_feedforward") && !l.starts_with("ramp_lag_s"))
        .map(|l| format!("{l}\n"))
        .collect();
    let old_path = dir.path().join("old.toml");
    std::fs::write(&old_path, old).unwrap();
    let loaded = read_drone_model(&old_path).unwrap();
    assert_eq!(loaded.velocity_feedforward, 0.0);
    assert_eq!(loaded.omega, p.omega);
}

#[test]
fn servo_telemetry_recovers_the_model_and_writes_toml() {
    let dir = tempfile::tempdir().unwrap();
    let spec = ServoSpec::ax12();
    let settings = TrackingSettings { deadband: true, ..TrackingSettings::ideal() };
    let log = synthetic_servo_log(spec, settings, 1.5, 2, 0.025, 90.0, 4).unwrap();
    let mut csv = format!("{HEADER}\n");
    for k in 0..log.t.len() {
        let _ =
            writeln!(csv, "{},servo,7,{},0,0,{},0,0,,,,12,35", log.t[k], log.commanded[k], log.measured[k]);
    }
    let path = dir.path().join("servo.csv");
    std::fs::write(&path, csv).unwrap();
    let out = dir.path().join("servo.toml");
    let args = CalibrateServosArgs {
        telemetry: vec![path],
        output: Some(out.clone()),
        ..CalibrateServosArgs::default()
    };
    let report = run_calibrate_servos(&args).unwrap();
    let fit = &report.calibration.servos[0];
    assert_eq!(fit.servo, "servo7");
    approx::assert_relative_eq!(fit.rate_limit_rad_s, 1.5, max_relative = 0.02);
    approx::assert_relative_eq!(fit.latency_s, 0.05, max_relative = 0.02);
    approx::assert_relative_eq!(fit.deadband_rad, spec.resolution_rad(), max_relative = 0.02);
    let file = read_servo_model(&out).unwrap();
    assert_eq!(file.servos[0].rate_limit_rad_s, fit.rate_limit_rad_s);

    // The plain layout gives the same fit.
    let mut plain = String::from("t,servo_id,commanded_rad,measured_rad\n");
    for k in 0..log.t.len() {
        let _ = writeln!(plain, "{},7,{},{}", log.t[k], log.commanded[k], log.measured[k]);
    }
    let p2 = dir.path().join("plain.csv");
    std::fs::write(&p2, plain).unwrap();
    let logs = read_servo_telemetry(&p2).unwrap();
    assert_eq!(logs[0].t.len(), log.t.len());
    assert_eq!(logs[0].measured, log.measured);
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn malformed_inputs_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let missing = write(d, "m.csv", "t_s,kind,id,cmd_x\n0,drone,1,0\n");
    let e = read_drone_telemetry(&missing).unwrap_err();
    assert!(format!("{e:#}").contains("cmd_y"), "{e:#}");
    let nan = write(d, "n.csv", &format!("{HEADER}\n0,drone,1,abc,0,0,0,0,0,,,,,\n"));
    assert!(format!("{:#}", read_drone_telemetry(&nan).unwrap_err()).contains("row 2"));
    let bad_json = write(d, "b.jsonl", "{\"t_s\":0}\n");
    assert!(read_drone_telemetry(&bad_json).is_err());
    // Times going backwards are reported by the calibration with the sample index.
    let back = write(
        d,
        "back.csv",
        &format!(
            "{HEADER}\n0,drone,1,0,0,1,0,0,1,,,,,\n1,drone,1,0,0,1,0.1,0,1,,,,,\n0.5,drone,1,0,0,1,0.2,0,1,,,,,\n"
        ),
    );
    let args = CalibrateDronesArgs { telemetry: vec![back], ..CalibrateDronesArgs::default() };
    let e = run_calibrate_drones(&args).unwrap_err();
    assert!(format!("{e:#}").contains("does not increase"), "{e:#}");
    let args = CalibrateDronesArgs::default();
    assert!(run_calibrate_drones(&args).is_err());
    let args = CalibrateServosArgs {
        telemetry: vec![write(d, "e.csv", &format!("{HEADER}\n"))],
        ..Default::default()
    };
    assert!(format!("{:#}", run_calibrate_servos(&args).unwrap_err()).contains("no servo rows"));
    let wrong = write(d, "w.toml", "kind = \"something\"\nversion = 1\nservos = []\n");
    assert!(read_servo_model(&wrong).is_err());
    assert!(read_drone_model(&wrong).is_err());
}
