//! Hardware-client tests without hardware: the real Dynamixel serial code against a Protocol
//! 2.0 emulator on a pseudo-terminal pair, the real MAVLink UDP code against an emulated
//! autopilot on 127.0.0.1, fault injection, refusal before any port is opened, and dry-run.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use mavlink::dialects::common as mav;
use serial2::SerialPort;
use swarmgear_client::hardware::emulator::{EmulatedServo, LoggedPacket, ServoEmulator, ServoFault};
use swarmgear_client::hardware::protocol2::{self as p2, instruction, reg};
use swarmgear_client::hardware::telemetry::Telemetry;
use swarmgear_client::hardware::{
    Backend, DynamixelBus, ExecuteOptions, Fault, HardwareError, RunOutcome, RunSummary, ServoAbortAction,
    ServoBus, TelemetryFormat, dry_run, execute, run,
};
use swarmgear_optimizer::schedule::Violation;

mod support;
use support::*;

#[test]
fn servo_run_on_emulated_bus_sends_the_schedule() {
    let schedule = servo_schedule(1.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("servo.jsonl");
    let (client_end, emulator_end) = SerialPort::pair().unwrap();
    let servos: Vec<EmulatedServo> = schedule
        .tracks
        .iter()
        .zip(SERVOS)
        .map(|(t, s)| EmulatedServo { id: t.id, model_number: s.2, position_ticks: t.goal_ticks[0] })
        .collect();
    let emulator = ServoEmulator::spawn(emulator_end, &servos, &[]).unwrap();
    let opts = ExecuteOptions { telemetry: Some(path.clone()), ..options() };
    let mut bus = DynamixelBus::from_port(client_end, opts.servo_timeout()).unwrap();
    let mut telemetry = Telemetry::create(Some(&path), TelemetryFormat::JsonLines).unwrap();
    let summary = run(
        Some(&schedule),
        None,
        Some(&mut bus as &mut dyn ServoBus),
        None,
        &opts,
        &AtomicBool::new(false),
        &mut telemetry,
    )
    .unwrap();
    eprintln!("{summary}");
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary}");
    let log = emulator.log();

    // Start-up order: ping + model check, hardware error status, mode, profile velocity; torque last.
    let first_torque = log
        .iter()
        .position(|p| p.sync_write_items().is_some_and(|(a, _)| a == reg::TORQUE_ENABLE.0))
        .unwrap();
    for (id, ..) in SERVOS {
        assert!(log[..first_torque].iter().any(|p| p.id == id && p.instruction == instruction::PING));
        let pv = log[..first_torque]
            .iter()
            .find(|p| {
                p.id == id
                    && p.instruction == instruction::WRITE
                    && p.params[..2] == reg::PROFILE_VELOCITY.0.to_le_bytes()
            })
            .unwrap();
        assert_eq!(
            u32::from_le_bytes([pv.params[2], pv.params[3], pv.params[4], pv.params[5]]),
            p2::profile_velocity_raw(3.0)
        );
        assert_eq!(emulator.register(id, reg::TORQUE_ENABLE), Some(1));
    }
    let (_, torque) = log[first_torque].sync_write_items().unwrap();
    assert!(torque.iter().all(|(_, d)| d == &[1]));
    assert!(goal_writes(&log[..first_torque]).is_empty(), "no goal before torque on");

    // One Sync Write per command tick, carrying the schedule's ticks (zero-order hold).
    let writes = goal_writes(&log);
    assert_eq!(writes.len() as u64, summary.servo_commands);
    // Every one of the ≥ 51 ticks was sent, or skipped for being a period late (a loaded machine).
    assert!(summary.servo_commands + summary.servo_ticks_missed >= 51, "{summary}");
    let last = writes.last().unwrap();
    for (k, t) in schedule.tracks.iter().enumerate() {
        assert_eq!(last[k], (t.id, *t.goal_ticks.last().unwrap()));
        assert_eq!(emulator.register(t.id, reg::GOAL_POSITION), Some(*t.goal_ticks.last().unwrap() as u32));
        assert!(writes.iter().all(|w| t.goal_ticks.contains(&w[k].1)));
    }
    // Sync Reads of the 21-byte state block.
    let reads: Vec<&LoggedPacket> = log.iter().filter(|p| p.instruction == instruction::SYNC_READ).collect();
    // One reading at start-up (before torque on), then the in-loop ones.
    assert_eq!(reads.len() as u64, summary.servo_reads + 1);
    assert!(reads.iter().all(|p| p.params == [126, 0, 21, 0, 1, 2, 3]));
    // Telemetry: one row per servo per read, commanded vs measured; jitter reported.
    let text = std::fs::read_to_string(&path).unwrap();
    let rows: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len() as u64, 3 * summary.servo_reads);
    assert!(
        rows.iter().all(|r| r["voltage_v"].as_f64().is_some_and(|v| (v - 12.0).abs() < 1e-9)
            && r["temperature_c"] == 35.0)
    );
    assert_eq!(summary.servo_jitter.samples as u64, summary.servo_commands);
    assert!(
        summary.servo_jitter.p50_s <= summary.servo_jitter.p99_s
            && summary.servo_jitter.p99_s <= summary.servo_jitter.max_s
    );
    assert!(summary.to_string().contains("jitter"), "{summary}");
}

/// A fault must end in exactly one safe-stop packet, with nothing logged after it.
fn assert_safe_stop(
    result: Result<RunSummary, HardwareError>,
    log: &[LoggedPacket],
    expect: impl Fn(&Fault) -> bool,
    action: ServoAbortAction,
) -> Fault {
    let summary = result.unwrap();
    let RunOutcome::SafeStopped { cause, stop_errors, .. } = &summary.outcome else {
        panic!("no safe stop: {summary}")
    };
    assert!(expect(cause), "unexpected cause {cause}");
    assert!(stop_errors.is_empty(), "{stop_errors:?}");
    let last = log.last().unwrap();
    let (addr, items) = last.sync_write_items().expect("last packet is the safe-stop Sync Write");
    match action {
        ServoAbortAction::Hold => {
            assert_eq!(addr, reg::GOAL_POSITION.0);
            assert_eq!(items.len(), 3);
        }
        ServoAbortAction::TorqueOff => {
            assert_eq!(addr, reg::TORQUE_ENABLE.0);
            assert!(items.iter().all(|(_, d)| d == &[0]));
        }
    }
    // The report names the servo.
    assert!(summary.to_string().contains("SAFE STOP"), "{summary}");
    cause.clone()
}

#[test]
fn silent_servo_leads_to_hold() {
    let (r, log) = run_servos(
        &servo_schedule(1.0),
        &[ServoFault::Silent { id: 2, after_sync_reads: 3 }],
        &options(),
        &AtomicBool::new(false),
    );
    let cause = assert_safe_stop(
        r,
        &log,
        |c| matches!(c, Fault::Timeout { id: 2, instruction: 0x82 }),
        ServoAbortAction::Hold,
    );
    assert_eq!(cause.to_string(), "servo 2 did not answer Sync Read (0x82) in time");
    // The hold goal is the last measured position, not a scheduled goal.
    let hold = goal_writes(&log).pop().unwrap();
    assert!(hold.iter().all(|&(_, t)| (0..=4095).contains(&t)));
}

#[test]
fn corrupted_reply_leads_to_safe_stop() {
    let (r, log) = run_servos(
        &servo_schedule(1.0),
        &[ServoFault::CorruptCrc { id: 3, after_sync_reads: 2 }],
        &options(),
        &AtomicBool::new(false),
    );
    assert_safe_stop(r, &log, |c| matches!(c, Fault::BadCrc { id: 3, .. }), ServoAbortAction::Hold);
}

#[test]
fn hardware_error_bit_leads_to_torque_off() {
    let opts = ExecuteOptions { abort_action: ServoAbortAction::TorqueOff, ..options() };
    let (r, log) = run_servos(
        &servo_schedule(1.0),
        &[ServoFault::HardwareError { id: 1, status: 0x20, after_sync_reads: 2 }],
        &opts,
        &AtomicBool::new(false),
    );
    let cause = assert_safe_stop(
        r,
        &log,
        |c| matches!(c, Fault::HardwareError { id: 1, status: 0x20 }),
        ServoAbortAction::TorqueOff,
    );
    assert!(cause.to_string().contains("overload"), "{cause}");
    // The client read Hardware Error Status (70) before stopping.
    assert!(log.iter().any(|p| p.id == 1 && p.instruction == instruction::READ && p.params[..2] == [70, 0]));
}

#[test]
fn overheating_servo_leads_to_safe_stop() {
    let opts = ExecuteOptions { max_temperature_c: 60.0, ..options() };
    let (r, log) = run_servos(
        &servo_schedule(1.0),
        &[ServoFault::Overheat { id: 3, temperature_c: 75, after_sync_reads: 2 }],
        &opts,
        &AtomicBool::new(false),
    );
    assert_safe_stop(r, &log, |c| matches!(c, Fault::Overheat { id: 3, .. }), ServoAbortAction::Hold);
}

#[test]
fn operator_abort_leads_to_safe_stop() {
    let abort = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&abort);
    let setter = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        flag.store(true, Ordering::Relaxed);
    });
    let (r, log) = run_servos(&servo_schedule(2.0), &[], &options(), &abort);
    setter.join().unwrap();
    assert_safe_stop(r, &log, |c| *c == Fault::UserAbort, ServoAbortAction::Hold);
}

#[test]
fn wrong_model_is_refused_before_torque_on() {
    let mut schedule = servo_schedule(0.2);
    schedule.tracks[1].model = "MX-28".into();
    let (r, log) = run_servos(&schedule, &[], &options(), &AtomicBool::new(false));
    match r {
        Err(HardwareError::Startup(Fault::WrongModel { id: 2, expected: 30, found: 311, .. })) => {}
        other => panic!("{other:?}"),
    }
    assert!(log.iter().all(|p| p.instruction != instruction::SYNC_WRITE), "nothing moved");
}

#[test]
fn hot_servo_is_refused_before_torque_on() {
    let faults = [ServoFault::Overheat { id: 1, temperature_c: 80, after_sync_reads: 0 }];
    let (r, log) = run_servos(&servo_schedule(0.2), &faults, &options(), &AtomicBool::new(false));
    match r {
        Err(HardwareError::Startup(Fault::Overheat { id: 1, .. })) => {}
        other => panic!("{other:?}"),
    }
    assert!(log.iter().all(|p| p.instruction != instruction::SYNC_WRITE), "nothing moved");
}

#[test]
fn violating_schedule_is_refused_before_any_port_is_opened() {
    let mut schedule = servo_schedule(0.2);
    schedule.tracks[0].goal_rad[4] = 1.2;
    schedule.tracks[0].goal_ticks[4] = p2::rad_to_ticks(1.2);
    let opts = ExecuteOptions {
        backend: Backend::Hardware {
            serial_port: Some("/nonexistent/ttyUSB9".into()),
            baud_rate: 1_000_000,
            mavlink_bind: "127.0.0.1:0".parse().unwrap(),
            mavlink_remote: "127.0.0.1:9".parse().unwrap(),
        },
        ..options()
    };
    // Opening the port would fail with an I/O error; refusal must come first and name the joint.
    let err = execute(Some(&schedule), None, &opts, &AtomicBool::new(false)).unwrap_err();
    assert!(matches!(err, HardwareError::Refused(Violation::JointLimit { id: 1, .. })), "{err}");
    assert!(err.to_string().contains("servo 1 (leg0.j0)"), "{err}");

    let mut drones = drone_schedule(0.5);
    drones.tracks[1].position = drones.tracks[0].position.clone();
    let err = execute(None, Some(&drones), &opts, &AtomicBool::new(false)).unwrap_err();
    assert!(matches!(err, HardwareError::Refused(Violation::Separation { .. })), "{err}");

    // goal_ticks disagreeing with goal_rad is the client's own check.
    let mut schedule = servo_schedule(0.2);
    schedule.tracks[2].goal_ticks[3] += 40;
    let err = execute(Some(&schedule), None, &opts, &AtomicBool::new(false)).unwrap_err();
    assert!(matches!(err, HardwareError::BadServoTrack { id: 3, .. }), "{err}");
}

#[test]
fn dry_run_prints_packets_without_opening_ports() {
    let opts = ExecuteOptions {
        dry_run: true,
        backend: Backend::Hardware {
            serial_port: Some("/nonexistent/ttyUSB9".into()),
            baud_rate: 1,
            mavlink_bind: "127.0.0.1:0".parse().unwrap(),
            mavlink_remote: "127.0.0.1:9".parse().unwrap(),
        },
        ..options()
    };
    let summary =
        execute(Some(&servo_schedule(0.2)), Some(&drone_schedule(0.2)), &opts, &AtomicBool::new(false))
            .unwrap();
    assert_eq!(summary.outcome, RunOutcome::DryRun);
    let mut out = Vec::new();
    dry_run::print(Some(&servo_schedule(0.2)), Some(&drone_schedule(0.2)), &opts, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(text.contains("FF FF FD 00 01 03 00 01 19 4E"), "ping of id 1");
    assert!(text.contains("servo goals: FF FF FD 00 FE"));
    // ENU (0, 1, 1.5) → NED (1, 0, −1.5).
    assert!(text.contains("drone 2 SET_POSITION_TARGET_LOCAL_NED x=1.000 y=0.000 z=-1.500"), "{text}");
    assert!(text.contains("MAV_CMD_NAV_LAND"));
    // The Bus Watchdog write of id 1: Write (0x03) of 20 units to address 98.
    assert!(text.contains("servo id 1 bus watchdog 400 ms (20 × 20 ms"), "{text}");
    assert!(text.contains("FF FF FD 00 01 06 00 03 62 00 14"), "{text}");
}

#[test]
fn simulation_backend_rehearses_both_schedules() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sim.csv");
    let opts = ExecuteOptions {
        backend: Backend::Simulation,
        telemetry: Some(path.clone()),
        telemetry_format: TelemetryFormat::Csv,
        ..options()
    };
    let summary =
        execute(Some(&servo_schedule(0.5)), Some(&drone_schedule(0.5)), &opts, &AtomicBool::new(false))
            .unwrap();
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary}");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.lines().any(|l| l.contains(",servo,")) && text.lines().any(|l| l.contains(",drone,")));
    assert_eq!(text.lines().count() as u64, summary.telemetry_rows + 1);
    // A 20 ms-lag servo following ±0.3 rad at 1 Hz, and a 4 rad/s drone following 0.4 m/s.
    assert!(summary.max_servo_error_rad < 0.2, "{summary}");
    assert!(summary.max_drone_error_m < 0.3, "{summary}");
}

// ---- MAVLink ----

#[test]
fn mavlink_stream_has_prestream_rate_and_ned_values() {
    let schedule = drone_schedule(0.5);
    let opts = ExecuteOptions { heartbeat_rate_hz: 2.0, ..options() };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drones.jsonl");
    let mut telemetry = Telemetry::create(Some(&path), TelemetryFormat::JsonLines).unwrap();
    let (r, ap) = run_drones_with(&schedule, &[], &opts, &mut telemetry);
    let summary = r.unwrap();
    eprintln!("{summary}");
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary}");
    let frames = frames(&ap);
    assert!(frames.iter().all(|(h, _)| h.system_id == 255 && h.component_id == 190));
    let beats = frames.iter().filter(|(_, m)| matches!(m, mav::MavMessage::HEARTBEAT(_))).count();
    assert!(beats >= 3, "{beats} heartbeats over ≥ 1.5 s at 2 Hz");
    assert_hold_and_land_tail(&frames, &[2, 3]);

    let all = setpoints(&frames);
    for (id, east0, north) in [(2u8, 0.0f32, 1.0f32), (3, 0.0, 2.0)] {
        // Drop the final hold setpoint (checked above) from the stream analysis.
        let sp: Vec<&Setpoint> = all.iter().filter(|s| s.system_id == id).collect();
        let sp = &sp[..sp.len() - 1];
        assert!(sp.iter().all(|s| s.d.coordinate_frame == mav::MavFrame::MAV_FRAME_LOCAL_NED));
        assert!(sp.iter().all(|s| {
            s.d.type_mask.contains(mav::PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        }));
        assert!(!sp[0].d.type_mask.contains(mav::PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE));
        // Rate from the stream's own timestamps: ≥ 20 Hz on average, no gap of two 20 Hz periods.
        let span = f64::from(sp[sp.len() - 1].stamp_ms - sp[0].stamp_ms) / 1e3;
        let rate = (sp.len() - 1) as f64 / span;
        assert!(rate >= 20.0, "{rate:.1} Hz");
        let max_gap = sp.windows(2).map(|w| w[1].stamp_ms - w[0].stamp_ms).max().unwrap();
        assert!(max_gap < 100, "gap {max_gap} ms");
        // ENU (0.4 t, north, 1.5) → NED (north, 0.4 t, −1.5); velocity (0.4, 0, 0) → (0, 0.4, 0).
        assert!(sp.iter().all(|s| (s.d.x - north).abs() < 1e-6
            && (s.d.z + 1.5).abs() < 1e-6
            && s.d.y >= east0 - 1e-6
            && s.d.y <= 0.2 + 1e-6));
        assert!(
            sp.iter()
                .all(|s| s.d.vx == 0.0 && s.d.vz == 0.0 && (s.d.vy == 0.0 || (s.d.vy - 0.4).abs() < 1e-6))
        );
        // Pre-stream: setpoints held at the first one for ≥ 1 s before the schedule moves.
        let first_move = sp.iter().position(|s| s.d.y > 1e-6 || s.d.vy != 0.0).unwrap();
        let held = f64::from(sp[first_move].stamp_ms - sp[0].stamp_ms) / 1e3;
        assert!(held >= 1.0, "pre-stream {held:.3} s");
        // The schedule's end is reached.
        assert!(sp.iter().any(|s| (s.d.y - 0.2).abs() < 1e-6));
    }
    assert_eq!(summary.setpoint_jitter.samples as u64 * 2, summary.setpoints_sent);
    // Telemetry: commanded vs measured (the autopilot's LOCAL_POSITION_NED, back in ENU).
    let rows: Vec<serde_json::Value> =
        std::fs::read_to_string(&path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len() as u64, summary.setpoints_sent);
    let measured: Vec<&serde_json::Value> = rows.iter().filter(|r| !r["meas"].is_null()).collect();
    assert!(measured.len() * 2 > rows.len(), "most rows carry a measurement");
    for r in measured {
        let (c, m) = (&r["cmd"], &r["meas"]);
        // ENU up stays 1.5 m and north stays on the follower's line: the frame round trip is right.
        assert!(
            (m[2].as_f64().unwrap() - 1.5).abs() < 0.05
                && (m[1].as_f64().unwrap() - c[1].as_f64().unwrap()).abs() < 0.05,
            "{r}"
        );
    }
    assert!(summary.max_drone_error_m < 0.3, "{summary}");
}

#[test]
fn late_drone_link_leads_to_hold_and_land() {
    let schedule = drone_schedule(1.0);
    // Drone 3 stops its heartbeats 0.6 s after start (during the pre-stream).
    let (r, ap) = run_drones(&schedule, &[(3, Duration::from_millis(600))], &options());
    let summary = r.unwrap();
    let RunOutcome::SafeStopped { cause, stop_errors, .. } = &summary.outcome else { panic!("{summary}") };
    assert!(matches!(cause, Fault::DroneLinkTimeout { system_id: 3, .. }), "{cause}");
    assert!(stop_errors.is_empty());
    assert!(summary.to_string().contains("drone 3: no heartbeat"), "{summary}");
    let frames = frames(&ap);
    assert_hold_and_land_tail(&frames, &[2, 3]);
}

#[test]
fn silent_drone_at_start_up_is_refused() {
    let schedule = drone_schedule(0.5);
    let opts = ExecuteOptions { link_wait_s: 0.3, ..options() };
    let (r, ap) = run_drones(&schedule, &[(3, Duration::ZERO)], &opts);
    match r {
        Err(HardwareError::Startup(Fault::DroneLinkTimeout { system_id: 3, .. })) => {}
        other => panic!("{other:?}"),
    }
    assert!(setpoints(&frames(&ap)).is_empty(), "no setpoint before every link is up");
}
