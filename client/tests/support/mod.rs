//! What the hardware-client tests share: the schedules (three servos, two followers), the
//! test options, running them through the real transports against the emulators, and reading
//! back what the emulators recorded.

#![allow(dead_code)] // Each test crate uses its own subset.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use mavlink::dialects::common as mav;
use serial2::SerialPort;
use swarmgear_client::hardware::emulator::{
    AutopilotConfig, AutopilotEmulator, EmulatedServo, LoggedPacket, ServoEmulator, ServoFault,
};
use swarmgear_client::hardware::protocol2::{self as p2, reg};
use swarmgear_client::hardware::telemetry::Telemetry;
use swarmgear_client::hardware::{
    DroneLink, DynamixelBus, ExecuteOptions, HardwareError, MavlinkUdpLink, RunSummary, ServoBus, run,
};
use swarmgear_optimizer::schedule::{DroneSchedule, DroneTrack, ScheduleMeta, ServoSchedule, ServoTrack};

pub const SERVOS: [(u8, &str, u16, f64); 3] =
    [(1, "MX-106", 321, 8.4), (2, "MX-64", 311, 6.0), (3, "MX-28", 30, 2.5)];

/// Three servos swinging ±0.3 rad at 1 Hz for `duration` s at a 20 ms command period.
pub fn servo_schedule(duration: f64) -> ServoSchedule {
    let period = 0.02;
    let n = (duration / period).round() as usize;
    let times: Vec<f64> = (0..=n).map(|k| k as f64 * period).collect();
    let tracks = SERVOS
        .iter()
        .enumerate()
        .map(|(j, &(id, model, _, stall))| {
            let goal_rad: Vec<f64> =
                times.iter().map(|t| 0.3 * (std::f64::consts::TAU * t).sin() + 0.1 * j as f64).collect();
            ServoTrack {
                id,
                joint: format!("leg0.j{j}"),
                model: model.into(),
                times: times.clone(),
                goal_ticks: goal_rad.iter().map(|&r| p2::rad_to_ticks(r)).collect(),
                goal_rad,
                profile_velocity_rad_s: 3.0,
                min_rad: -1.0,
                max_rad: 1.0,
                max_speed_rad_s: 4.0,
                predicted_torque_nm: vec![1.0; times.len()],
                stall_torque_nm: stall,
            }
        })
        .collect();
    ServoSchedule { command_period_s: period, tracks, meta: ScheduleMeta::default() }
}

/// Followers 1 and 2 (system ids 2 and 3) moving east at 0.4 m/s for `duration` s.
pub fn drone_schedule(duration: f64) -> DroneSchedule {
    let period = 0.05;
    let n = (duration / period).round() as usize;
    let times: Vec<f64> = (0..=n).map(|k| k as f64 * period).collect();
    let tracks = [(1, 2u8, 1.0), (2, 3u8, 2.0)]
        .iter()
        .map(|&(follower, system_id, north)| DroneTrack {
            follower,
            system_id,
            times: times.clone(),
            position: times.iter().map(|t| [0.4 * t, north, 1.5]).collect(),
            velocity: times.iter().map(|_| [0.4, 0.0, 0.0]).collect(),
        })
        .collect();
    DroneSchedule { period_s: period, tracks, meta: ScheduleMeta::default() }
}

/// Test options: timeouts long enough for a loaded 2-core machine (a 60 ms reply timeout
/// and a 100 ms watchdog tripped there when other builds ran), rates as the defaults.
pub fn options() -> ExecuteOptions {
    ExecuteOptions {
        servo_timeout_ms: 200,
        servo_watchdog_ms: 400,
        servo_read_rate_hz: 25.0,
        link_timeout_s: 0.5,
        link_wait_s: 2.0,
        prestream_s: 1.0,
        ..Default::default()
    }
}

pub fn goal_writes(log: &[LoggedPacket]) -> Vec<Vec<(u8, i32)>> {
    log.iter()
        .filter_map(LoggedPacket::sync_write_items)
        .filter(|(addr, _)| *addr == reg::GOAL_POSITION.0)
        .map(|(_, items)| {
            items.into_iter().map(|(id, d)| (id, i32::from_le_bytes([d[0], d[1], d[2], d[3]]))).collect()
        })
        .collect()
}

pub struct Setpoint {
    pub system_id: u8,
    pub stamp_ms: u32,
    pub d: mav::SET_POSITION_TARGET_LOCAL_NED_DATA,
}

pub fn frames(ap: &AutopilotEmulator) -> Vec<(mavlink::MavHeader, mav::MavMessage)> {
    let log = ap.log();
    assert!(!log.is_empty());
    // Every datagram the client sent is one valid MAVLink 2 frame (STX, length and CRC checked).
    log.into_iter()
        .map(|f| {
            let (version, h, m) = f.frame.expect("valid MAVLink frame");
            assert_eq!(version, mavlink::MavlinkVersion::V2, "the client sends MAVLink 2 only");
            (h, m)
        })
        .collect()
}

pub fn setpoints(frames: &[(mavlink::MavHeader, mav::MavMessage)]) -> Vec<Setpoint> {
    frames
        .iter()
        .filter_map(|(_, m)| match m {
            mav::MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => {
                Some(Setpoint { system_id: d.target_system, stamp_ms: d.time_boot_ms, d: d.clone() })
            }
            _ => None,
        })
        .collect()
}

/// The abort/completion tail: per drone a hold setpoint (zero velocity) then NAV_LAND, and
/// nothing after the last land.
pub fn assert_hold_and_land_tail(frames: &[(mavlink::MavHeader, mav::MavMessage)], ids: &[u8]) {
    let tail = &frames[frames.len() - 2 * ids.len()..];
    for (k, &id) in ids.iter().enumerate() {
        match (&tail[2 * k].1, &tail[2 * k + 1].1) {
            (mav::MavMessage::SET_POSITION_TARGET_LOCAL_NED(h), mav::MavMessage::COMMAND_LONG(c)) => {
                assert_eq!((h.target_system, h.vx, h.vy, h.vz), (id, 0.0, 0.0, 0.0));
                assert_eq!((c.command, c.target_system), (mav::MavCmd::MAV_CMD_NAV_LAND, id));
            }
            other => panic!("tail is not hold + land for {id}: {other:?}"),
        }
    }
}

/// Run `schedule` through the real serial code against an emulator with `faults`.
pub fn run_servos(
    schedule: &ServoSchedule,
    faults: &[ServoFault],
    opts: &ExecuteOptions,
    abort: &AtomicBool,
) -> (Result<RunSummary, HardwareError>, Vec<LoggedPacket>) {
    let (client_end, emulator_end) = SerialPort::pair().expect("pseudo-terminal pair");
    let servos: Vec<EmulatedServo> = schedule
        .tracks
        .iter()
        .zip(SERVOS)
        .map(|(t, s)| EmulatedServo { id: t.id, model_number: s.2, position_ticks: t.goal_ticks[0] })
        .collect();
    let emulator = ServoEmulator::spawn(emulator_end, &servos, faults).expect("emulator");
    let mut bus = DynamixelBus::from_port(client_end, opts.servo_timeout()).expect("bus");
    let result = run(
        Some(schedule),
        None,
        Some(&mut bus as &mut dyn ServoBus),
        None,
        opts,
        abort,
        &mut Telemetry::disabled(),
    );
    // Anything sent after the safe stop would arrive within this window.
    std::thread::sleep(Duration::from_millis(150));
    (result, emulator.log())
}

pub fn run_drones(
    schedule: &DroneSchedule,
    silent: &[(u8, Duration)],
    opts: &ExecuteOptions,
) -> (Result<RunSummary, HardwareError>, AutopilotEmulator) {
    run_drones_with(schedule, silent, opts, &mut Telemetry::disabled())
}

pub fn run_drones_with(
    schedule: &DroneSchedule,
    silent: &[(u8, Duration)],
    opts: &ExecuteOptions,
    telemetry: &mut Telemetry,
) -> (Result<RunSummary, HardwareError>, AutopilotEmulator) {
    let config = AutopilotConfig { silent_after: silent.to_vec(), ..AutopilotConfig::default() };
    let (result, ap, _) = run_drones_on(schedule, config, opts, telemetry);
    (result, ap)
}

/// The drones' initial NED positions: where each track starts.
pub fn initial_ned(schedule: &DroneSchedule) -> Vec<(u8, [f64; 3])> {
    schedule
        .tracks
        .iter()
        .map(|t| (t.system_id, swarmgear_client::hardware::enu_to_ned(t.position[0])))
        .collect()
}

/// Run `schedule` through the real UDP code against an autopilot behaving as `config` says;
/// also returns the frames the link received per version, `[v1, v2]`.
pub fn run_drones_on(
    schedule: &DroneSchedule,
    config: AutopilotConfig,
    opts: &ExecuteOptions,
    telemetry: &mut Telemetry,
) -> (Result<RunSummary, HardwareError>, AutopilotEmulator, [u64; 2]) {
    let ap = AutopilotEmulator::spawn_with(&initial_ned(schedule), config).unwrap();
    let mut link = MavlinkUdpLink::bind("127.0.0.1:0".parse().unwrap(), ap.addr(), schedule, opts).unwrap();
    let result = run(
        None,
        Some(schedule),
        None,
        Some(&mut link as &mut dyn DroneLink),
        opts,
        &AtomicBool::new(false),
        telemetry,
    );
    // Anything sent after the last land would arrive within this window.
    std::thread::sleep(Duration::from_millis(150));
    (result, ap, link.frames_received())
}
