//! Fault injection for the hardware client's robustness, on the real transports against the
//! emulators: an autopilot announcing itself in MAVLink 1, a servo bus that hangs while the
//! drones fly, land commands lost or never acknowledged, and the Dynamixel Bus Watchdog
//! stopping the servos when the client dies.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use mavlink::MavlinkVersion;
use mavlink::dialects::common as mav;
use serial2::SerialPort;
use swarmgear_client::hardware::emulator::{
    AutopilotConfig, AutopilotEmulator, EmulatedServo, ServoEmulator, ServoFault,
};
use swarmgear_client::hardware::protocol2::{self as p2, instruction, reg};
use swarmgear_client::hardware::telemetry::Telemetry;
use swarmgear_client::hardware::{
    DroneLink, DynamixelBus, ExecuteOptions, Fault, HardwareError, LandAck, MavlinkUdpLink, RunOutcome,
    ServoBus, ServoState, run,
};

mod support;
use support::*;

/// The land commands the autopilot received for `id`.
fn lands(frames: &[(mavlink::MavHeader, mav::MavMessage)], id: u8) -> usize {
    frames
        .iter()
        .filter(|(_, m)| {
            matches!(m, mav::MavMessage::COMMAND_LONG(c)
                if c.command == mav::MavCmd::MAV_CMD_NAV_LAND && c.target_system == id)
        })
        .count()
}

#[test]
fn mavlink1_autopilot_is_accepted_and_setpoints_stay_mavlink2() {
    let schedule = drone_schedule(0.3);
    let config = AutopilotConfig { version: MavlinkVersion::V1, ..AutopilotConfig::default() };
    let (r, ap, received) = run_drones_on(&schedule, config, &options(), &mut Telemetry::disabled());
    let summary = r.unwrap();
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary}");
    // Everything the client understood came in v1 (heartbeats, positions, acks) ...
    assert!(received[0] > 0 && received[1] == 0, "{received:?}");
    // ... and everything it sent is MAVLink 2 (`frames` checks the version of every datagram).
    let frames = frames(&ap);
    assert!(!setpoints(&frames).is_empty());
    assert_hold_and_land_tail(&frames, &[2, 3]);
    assert!(summary.land.iter().all(|l| l.ack == Some(LandAck::Accepted)), "{summary}");
}

#[test]
fn hanging_servo_does_not_delay_setpoints() {
    let (servos, drones) = (servo_schedule(1.5), drone_schedule(1.5));
    let (client_end, emulator_end) = SerialPort::pair().unwrap();
    let emulated: Vec<EmulatedServo> = servos
        .tracks
        .iter()
        .zip(SERVOS)
        .map(|(t, s)| EmulatedServo { id: t.id, model_number: s.2, position_ticks: t.goal_ticks[0] })
        .collect();
    // After start-up, servo 2 answers every instruction 100 ms late (well within the 1 s
    // timeout, so the run goes on, with a servo loop that can do little else than wait for it).
    let slow = [ServoFault::Slow { id: 2, delay_ms: 100, after_sync_reads: 1 }];
    let _servo_emulator = ServoEmulator::spawn(emulator_end, &emulated, &slow).unwrap();
    // A generous link timeout: this test is about the setpoint rate, not a loaded machine.
    let opts =
        ExecuteOptions { servo_timeout_ms: 1000, servo_watchdog_ms: 0, link_timeout_s: 2.0, ..options() };
    let mut bus = DynamixelBus::from_port(client_end, opts.servo_timeout()).unwrap();
    let ap = AutopilotEmulator::spawn_with(&initial_ned(&drones), AutopilotConfig::default()).unwrap();
    let mut link = MavlinkUdpLink::bind("127.0.0.1:0".parse().unwrap(), ap.addr(), &drones, &opts).unwrap();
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
    // The hang was real: the servo loop managed well under half of its 50 Hz command ticks.
    let run_s = opts.prestream_s + 1.5;
    let servo_ticks = run_s / servos.command_period_s;
    assert!((summary.servo_commands as f64) < 0.5 * servo_ticks, "{} goal writes", summary.servo_commands);
    // The setpoints were not held back: per drone, the autopilot received (nearly) every 30 Hz
    // tick over the time it was streamed to. A loop sharing its thread with the servos would
    // send at most one per servo reply (10 Hz), a third; 0.7 leaves room for a loaded machine.
    let all = setpoints(&frames(&ap));
    for id in [2u8, 3] {
        let sp: Vec<&Setpoint> = all.iter().filter(|s| s.system_id == id).collect();
        let sp = &sp[..sp.len() - 1]; // without the final hold
        let span_s = f64::from(sp[sp.len() - 1].stamp_ms - sp[0].stamp_ms) / 1e3;
        let ticks = span_s * opts.setpoint_rate_hz + 1.0;
        assert!(span_s > run_s - 0.1, "streamed for {span_s:.3} s");
        assert!(sp.len() as f64 >= 0.7 * ticks, "drone {id}: {} setpoints of {ticks:.0} ticks", sp.len());
    }
}

#[test]
fn land_is_retried_until_acknowledged() {
    let schedule = drone_schedule(0.2);
    let opts = ExecuteOptions { land_retry_s: 0.1, ..options() };
    // The first two land commands to each drone are lost.
    let config = AutopilotConfig { drop_first_lands: 2, ..AutopilotConfig::default() };
    let (r, ap, _) = run_drones_on(&schedule, config, &opts, &mut Telemetry::disabled());
    let summary = r.unwrap();
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary}");
    let frames = frames(&ap);
    for (k, id) in [2u8, 3].into_iter().enumerate() {
        assert_eq!(lands(&frames, id), 3);
        assert_eq!(summary.land[k].system_id, id);
        assert_eq!(summary.land[k].attempts, 3);
        assert_eq!(summary.land[k].ack, Some(LandAck::Accepted));
    }
    assert!(summary.to_string().contains("land: drone 3 acknowledged after 3 attempts"), "{summary}");
    // Nothing but land commands after the first one.
    let first_land = frames.iter().position(|(_, m)| matches!(m, mav::MavMessage::COMMAND_LONG(_))).unwrap();
    assert!(frames[first_land..].iter().all(|(_, m)| matches!(
        m,
        mav::MavMessage::COMMAND_LONG(_) | mav::MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
    )));
}

#[test]
fn land_never_acknowledged_is_reported_after_the_bound() {
    let schedule = drone_schedule(0.2);
    let opts = ExecuteOptions { land_retry_s: 0.05, land_attempts: 4, ..options() };
    let config = AutopilotConfig { ack_land: false, ..AutopilotConfig::default() };
    let (r, ap, _) = run_drones_on(&schedule, config, &opts, &mut Telemetry::disabled());
    let summary = r.unwrap();
    let RunOutcome::SafeStopped { cause, stop_errors, .. } = &summary.outcome else { panic!("{summary}") };
    assert_eq!(*cause, Fault::LandNotAcknowledged { system_id: 2, attempts: 4 });
    assert_eq!(stop_errors.len(), 2);
    let frames = frames(&ap);
    for id in [2u8, 3] {
        assert_eq!(lands(&frames, id), 4, "exactly the bound, then nothing");
    }
    assert!(summary.land.iter().all(|l| l.attempts == 4 && l.ack.is_none()));
    assert!(summary.to_string().contains("land: drone 2 NOT acknowledged after 4 attempts"), "{summary}");
}

#[test]
fn watchdog_is_armed_at_start_and_disarmed_on_a_clean_end() {
    let schedule = servo_schedule(0.3);
    let (r, log) = run_servos(&schedule, &[], &options(), &AtomicBool::new(false));
    let summary = r.unwrap();
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary}");
    assert_eq!(summary.servo_watchdog_ms, 400);
    let torque_on = log
        .iter()
        .position(|p| p.sync_write_items().is_some_and(|(a, _)| a == reg::TORQUE_ENABLE.0))
        .unwrap();
    for (id, ..) in SERVOS {
        // 400 ms = 20 units of 20 ms, written (and acknowledged) before torque on.
        assert!(log[..torque_on].iter().any(|p| p.id == id
            && p.instruction == instruction::WRITE
            && p.params == [reg::BUS_WATCHDOG.0 as u8, 0, 20]));
    }
    // The last packet of a clean end clears every watchdog.
    let (addr, items) = log.last().unwrap().sync_write_items().unwrap();
    assert_eq!(addr, reg::BUS_WATCHDOG.0);
    assert_eq!(items, vec![(1, vec![0]), (2, vec![0]), (3, vec![0])]);
}

#[test]
fn watchdog_shorter_than_a_healthy_gap_is_refused() {
    // 20 ms period + 200 ms timeout: a 200 ms window could trip in a healthy run.
    let opts = ExecuteOptions { servo_watchdog_ms: 200, ..options() };
    let err = swarmgear_client::hardware::preflight(Some(&servo_schedule(0.2)), None, &opts).unwrap_err();
    assert!(matches!(err, HardwareError::InvalidOption { field: "servo_watchdog_ms", .. }), "{err}");
    let opts = ExecuteOptions { servo_watchdog_ms: 3000, ..options() };
    assert!(matches!(opts.validate(), Err(HardwareError::InvalidOption { field: "servo_watchdog_ms", .. })));
}

/// A client that dies after `writes_left` goal writes: a panic unwinds the servo loop without
/// any safe stop, as a killed process sends none.
struct DyingBus {
    inner: DynamixelBus,
    writes_left: u32,
}

impl ServoBus for DyingBus {
    fn ping(&mut self, id: u8) -> Result<u16, Fault> {
        self.inner.ping(id)
    }
    fn configure(&mut self, id: u8, profile_velocity_raw: u32) -> Result<(), Fault> {
        self.inner.configure(id, profile_velocity_raw)
    }
    fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), Fault> {
        self.inner.set_torque(ids, on)
    }
    fn write_goals(&mut self, goals: &[(u8, i32)]) -> Result<(), Fault> {
        assert!(self.writes_left > 0, "the client dies here");
        self.writes_left -= 1;
        self.inner.write_goals(goals)
    }
    fn read_states(&mut self, ids: &[u8], out: &mut [ServoState]) -> Result<(), Fault> {
        self.inner.read_states(ids, out)
    }
    fn hardware_error_status(&mut self, id: u8) -> Result<u8, Fault> {
        self.inner.hardware_error_status(id)
    }
    fn arm_watchdog(&mut self, id: u8, units: u8) -> Result<(), Fault> {
        self.inner.arm_watchdog(id, units)
    }
    fn disarm_watchdogs(&mut self, ids: &[u8]) -> Result<(), Fault> {
        self.inner.disarm_watchdogs(ids)
    }
}

#[test]
fn servos_stop_by_themselves_when_the_client_dies() {
    // A fast swing (±0.3 rad at 1 Hz) the servos are in the middle of when the client dies.
    let schedule = servo_schedule(2.0);
    let (client_end, emulator_end) = SerialPort::pair().unwrap();
    let emulated: Vec<EmulatedServo> = schedule
        .tracks
        .iter()
        .zip(SERVOS)
        .map(|(t, s)| EmulatedServo { id: t.id, model_number: s.2, position_ticks: t.goal_ticks[0] })
        .collect();
    let emulator = ServoEmulator::spawn(emulator_end, &emulated, &[]).unwrap();
    let opts = options();
    let mut bus = DyingBus {
        inner: DynamixelBus::from_port(client_end, opts.servo_timeout()).unwrap(),
        writes_left: 12,
    };
    let died = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run(
            Some(&schedule),
            None,
            Some(&mut bus as &mut dyn ServoBus),
            None,
            &opts,
            &AtomicBool::new(false),
            &mut Telemetry::disabled(),
        )
    }));
    assert!(died.is_err(), "the client loop died");
    let writes_before = goal_writes(&emulator.log()).len();
    assert_eq!(writes_before, 12, "no safe stop was sent");
    // Past the 400 ms window every servo has fired its watchdog and stopped where it was.
    std::thread::sleep(Duration::from_millis(700));
    let mut frozen = Vec::new();
    for (id, ..) in SERVOS {
        assert_eq!(
            emulator.register(id, reg::BUS_WATCHDOG),
            Some(u32::from(p2::WATCHDOG_FIRED)),
            "servo {id}"
        );
        let goal = emulator.register(id, reg::GOAL_POSITION).unwrap();
        let present = emulator.register(id, reg::PRESENT_POSITION).unwrap();
        assert!(goal.abs_diff(present) <= 1, "servo {id}: goal {goal}, present {present}");
        frozen.push(present);
    }
    std::thread::sleep(Duration::from_millis(150));
    for (k, (id, ..)) in SERVOS.iter().enumerate() {
        assert_eq!(emulator.register(*id, reg::PRESENT_POSITION), Some(frozen[k]), "servo {id} still moves");
    }
    // A client that comes back cannot move a stopped servo before clearing the watchdog.
    let away: Vec<(u8, i32)> = SERVOS.iter().map(|s| (s.0, 1000)).collect();
    bus.inner.write_goals(&away).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(emulator.register(1, reg::GOAL_POSITION), Some(frozen[0]), "goal refused while fired");
    bus.inner.disarm_watchdogs(&[1, 2, 3]).unwrap();
    bus.inner.write_goals(&away).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(emulator.register(1, reg::BUS_WATCHDOG), Some(0));
    assert_eq!(emulator.register(1, reg::GOAL_POSITION), Some(1000), "accepted once cleared");
}

#[test]
fn a_dying_servo_loop_still_lands_the_drones() {
    let (servos, drones) = (servo_schedule(2.0), drone_schedule(2.0));
    let (client_end, emulator_end) = SerialPort::pair().unwrap();
    let emulated: Vec<EmulatedServo> = servos
        .tracks
        .iter()
        .zip(SERVOS)
        .map(|(t, s)| EmulatedServo { id: t.id, model_number: s.2, position_ticks: t.goal_ticks[0] })
        .collect();
    let _servo_emulator = ServoEmulator::spawn(emulator_end, &emulated, &[]).unwrap();
    let opts = options();
    let inner = DynamixelBus::from_port(client_end, opts.servo_timeout()).unwrap();
    let mut bus = DyingBus { inner, writes_left: 20 };
    let ap = AutopilotEmulator::spawn_with(&initial_ned(&drones), AutopilotConfig::default()).unwrap();
    let mut link = MavlinkUdpLink::bind("127.0.0.1:0".parse().unwrap(), ap.addr(), &drones, &opts).unwrap();
    let died = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run(
            Some(&servos),
            Some(&drones),
            Some(&mut bus as &mut dyn ServoBus),
            Some(&mut link as &mut dyn DroneLink),
            &opts,
            &AtomicBool::new(false),
            &mut Telemetry::disabled(),
        )
    }));
    assert!(died.is_err(), "the servo loop died");
    std::thread::sleep(Duration::from_millis(150));
    // The drone loop saw the stop and ended with hold + land for each drone, long before the
    // 3 s the schedule would have streamed (20 goal writes are 0.4 s).
    let frames = frames(&ap);
    assert_hold_and_land_tail(&frames, &[2, 3]);
    let streamed = setpoints(&frames).len();
    assert!(streamed < 2 * 60, "{streamed} setpoints after the servo loop died");
}
