//! `execute --simulate` rehearses on the model crate's hardware models: the run loop's commands,
//! replayed on `ServoTracker` and `DroneFleet` directly, give the rehearsal's states exactly,
//! and the commands are the schedules' own.

use std::sync::atomic::AtomicBool;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use swarmgear_client::hardware::protocol2 as p2;
use swarmgear_client::hardware::run::{drone_setpoint_at, goal_index};
use swarmgear_client::hardware::sim::servo_model;
use swarmgear_client::hardware::telemetry::Telemetry;
use swarmgear_client::hardware::{
    Backend, DroneLink, ExecuteOptions, RunOutcome, ServoBus, SimDroneLink, SimServoBus, run,
};
use swarmgear_model::Vec3;
use swarmgear_model::drone::{DroneFleet, DroneParams};
use swarmgear_model::servo::{ServoSpec, ServoTracker};

mod support;
use support::*;

#[test]
fn rehearsal_matches_the_model_crates_simulation() {
    let (servos, drones) = (servo_schedule(0.6), drone_schedule(0.6));
    // A calibrated-looking follower (with latency and feed-forward) rather than the default.
    let params =
        DroneParams { omega: 4.0, zeta: 0.7, latency: 0.05, velocity_feedforward: 0.5, ..Default::default() };
    let opts = ExecuteOptions { backend: Backend::Simulation, sim_drone: params, ..options() };
    let dt = 1.0 / opts.setpoint_rate_hz;
    let mut bus = SimServoBus::for_schedule(&servos, opts.sim_servo_tracking).unwrap();
    let mut link = SimDroneLink::for_schedule(&drones, &params, dt).unwrap();
    let summary = run(
        Some(&servos),
        Some(&drones),
        Some(&mut bus as &mut dyn ServoBus),
        Some(&mut link as &mut dyn DroneLink),
        &opts,
        &AtomicBool::new(false),
        &mut Telemetry::disabled(),
    )
    .unwrap();
    eprintln!("{summary}");
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary}");

    // Servos: the walker's tracker, seeded with the schedule's seed, stepped once per command
    // period with the goal held over it, gives every rehearsed angle.
    let trace = bus.trace();
    assert_eq!(trace.len() as u64 + 1, summary.servo_commands);
    let mut rng = ChaCha8Rng::seed_from_u64(servos.meta.seed);
    let mut trackers: Vec<ServoTracker> = servos
        .tracks
        .iter()
        .map(|t| {
            let spec = ServoSpec::of(servo_model(&t.model).unwrap());
            ServoTracker::new(
                spec,
                opts.sim_servo_tracking,
                p2::ticks_to_rad(t.goal_ticks[0]),
                t.profile_velocity_rad_s,
            )
            .unwrap()
        })
        .collect();
    for (k, (goals, angles)) in trace.iter().enumerate() {
        for (j, tracker) in trackers.iter_mut().enumerate() {
            let angle = tracker.step(goals[j], servos.command_period_s, &mut rng).unwrap();
            assert!((angle - angles[j]).abs() < 1e-12, "period {k}, servo {j}: {angle} vs {}", angles[j]);
        }
        // The goal held over period k is the schedule's (zero-order hold at the tick's time).
        if summary.servo_ticks_missed == 0 {
            let t = k as f64 * servos.command_period_s - opts.prestream_s;
            for (j, track) in servos.tracks.iter().enumerate() {
                assert_eq!(goals[j], p2::ticks_to_rad(track.goal_ticks[goal_index(&track.times, t)]));
            }
        }
    }

    // Drones: one DroneFleet at the setpoint period, stepped with the setpoints held over each
    // period, gives every rehearsed position.
    let trace = link.trace();
    let initial: Vec<Vec3> = drones.tracks.iter().map(|t| Vec3::from(t.position[0])).collect();
    let mut fleet = DroneFleet::new(&params, dt, &initial).unwrap();
    let ticks = (summary.setpoints_sent / 2) as usize;
    assert!(trace.len() + 1 >= ticks, "{} periods for {ticks} ticks", trace.len());
    for (k, (held, positions)) in trace.iter().enumerate() {
        let setpoints: Vec<Vec3> = held.iter().map(|&p| Vec3::from(p)).collect();
        fleet.step(&setpoints).unwrap();
        assert_eq!(positions.len(), drones.tracks.len());
        for (i, &rehearsed) in positions.iter().enumerate() {
            let d = (fleet.position(i) - Vec3::from(rehearsed)).norm();
            assert!(d < 1e-12, "period {k}, drone {i}: off by {d:e} m");
        }
        // The setpoint held over period k is the schedule's at tick k (interpolated at the
        // client's 30 Hz); the land's periods at the end hold other setpoints.
        if summary.setpoint_ticks_missed == 0 && k < ticks {
            let t = k as f64 * dt - opts.prestream_s;
            for (i, track) in drones.tracks.iter().enumerate() {
                let (want, _) = drone_setpoint_at(track, t);
                // Up to the nanosecond rounding of the 1/30 s period in the loop's deadlines.
                let d = (Vec3::from(want) - setpoints[i]).norm();
                assert!(d < 1e-6, "period {k}, drone {i}: setpoint off by {d:e} m");
            }
        }
    }

    // The report sets the rehearsed deviation from the schedule beside what it predicted.
    assert!(summary.rms_drone_error_m > 0.0 && summary.rms_drone_error_m <= summary.max_drone_error_m);
    assert!(summary.rms_servo_error_rad > 0.0 && summary.rms_servo_error_rad <= summary.max_servo_error_rad);
    assert!(summary.to_string().contains("deviation from the schedule: servos RMS"), "{summary}");
}

#[test]
fn a_drone_model_file_is_what_the_rehearsal_flies() {
    let dir = tempfile::tempdir().unwrap();
    let schedule = dir.path().join("drones.json");
    std::fs::write(&schedule, serde_json::to_string(&drone_schedule(1.0)).unwrap()).unwrap();
    // A sluggish calibrated drone (ramp lag 2ζ/ω = 2 s per m/s, against 0.35 for the default fit).
    let slow = DroneParams { omega: 1.0, zeta: 1.0, ..Default::default() };
    let model = dir.path().join("slow.json");
    let file = serde_json::json!({
        "kind": "swarmgear-drone-model",
        "version": 1,
        "drone": slow,
        "fit": {
            "logs": [], "rms_m": 0.0, "naive_rms_m": 0.0, "naive_best_delay_rms_m": 0.0,
            "clock_offset_s": 0.0, "v_max_fitted": false, "a_max_fitted": false,
            "cross_validation_worst_ratio": null
        }
    });
    std::fs::write(&model, file.to_string()).unwrap();
    let rehearse = |extra: &[&std::ffi::OsStr]| -> serde_json::Value {
        let out = assert_cmd::Command::cargo_bin("swarmgear")
            .unwrap()
            .arg("execute")
            .arg("--drones")
            .arg(&schedule)
            .args(["--simulate", "--json"])
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let default = rehearse(&[]);
    let calibrated = rehearse(&["--drone-model".as_ref(), model.as_os_str()]);
    for v in [&default, &calibrated] {
        assert_eq!(v["outcome"], "Completed", "{v}");
    }
    // After 1 s of the 0.4 m/s ramp: ≈ 0.13 m behind for the default fit, ≈ 0.36 m for ω = 1,
    // ζ = 1 (e(t) = v·(2/ω)·(1 − e^{−ωt}(1 + ωt/2)) for a critically damped loop).
    let (a, b) =
        (default["max_drone_error_m"].as_f64().unwrap(), calibrated["max_drone_error_m"].as_f64().unwrap());
    assert!(b > 2.0 * a, "max deviation {a} m with the default fit, {b} m with the slow model");
    assert!((0.3..0.42).contains(&b), "{b} m");
}
