//! The hardware client: executes verified [`ServoSchedule`]s and [`DroneSchedule`]s on Dynamixel
//! Protocol 2.0 servos and MAVLink 2 drones (or on the in-memory simulation), with run-time
//! safety monitoring, absolute-deadline timing and telemetry.
//!
//! Entry point for the CLI: [`execute`]. Tests and other front ends with their own transports
//! call [`run`] with any [`ServoBus`] / [`DroneLink`].

pub mod drone;
pub mod dry_run;
pub mod emulator;
pub mod options;
pub mod protocol2;
pub mod run;
pub mod servo;
pub mod sim;
pub mod telemetry;
pub mod timing;

use std::sync::atomic::AtomicBool;

pub use drone::{DroneLink, DroneMeasurement, LandAck, MavlinkUdpLink, NedSetpoint, enu_to_ned};
pub use options::{Backend, ExecuteOptions, ServoAbortAction, TelemetryFormat};
pub use run::{LandReport, RunOutcome, RunSummary, run};
pub use servo::{DynamixelBus, ServoBus, ServoState};
pub use sim::{SimDroneLink, SimServoBus};
pub use timing::{FixedRate, JitterStats};

use swarmgear_optimizer::schedule::{DroneSchedule, ServoSchedule, Violation};

/// A run-time fault: the reason for a safe stop, or for refusing to start.
#[derive(Debug, Clone, PartialEq, serde::Serialize, thiserror::Error)]
pub enum Fault {
    #[error("servo {id} did not answer {} ({instruction:#04x}) in time", protocol2::instruction_name(*instruction))]
    Timeout { id: u8, instruction: u8 },
    #[error("corrupted packet from servo {id}: CRC {received:#06x}, computed {computed:#06x}")]
    BadCrc { id: u8, received: u16, computed: u16 },
    #[error("malformed reply from servo {id}: {reason}")]
    Malformed { id: u8, reason: String },
    #[error("servo {id} rejected {} ({instruction:#04x}) with status error {error:#04x}", protocol2::instruction_name(*instruction))]
    StatusError { id: u8, instruction: u8, error: u8 },
    #[error("servo {id} raised its hardware-error alert")]
    HardwareAlert { id: u8 },
    #[error("servo {id} reports Hardware Error Status {status:#04x} ({})", describe_hardware_error(*status))]
    HardwareError { id: u8, status: u8 },
    #[error("servo {id} at {temperature_c:.0} °C, above the {limit_c:.0} °C limit")]
    Overheat { id: u8, temperature_c: f64, limit_c: f64 },
    #[error("servo {id} is a model {found}, the schedule expects {model} ({expected})")]
    WrongModel { id: u8, model: String, expected: u16, found: u16 },
    #[error("drone {system_id}: no heartbeat for {silent_s:.2} s (limit {limit_s:.2} s)")]
    DroneLinkTimeout { system_id: u8, silent_s: f64, limit_s: f64 },
    #[error("drone {system_id} did not acknowledge the land command after {attempts} attempts")]
    LandNotAcknowledged { system_id: u8, attempts: u32 },
    #[error("drone {system_id} refused the land command: {result}")]
    LandRefused { system_id: u8, result: String },
    #[error("MAVLink: {reason}")]
    Mavlink { reason: String },
    #[error("aborted by the operator")]
    UserAbort,
    #[error("{what}: {message}")]
    Io { what: String, message: String },
}

/// Why [`execute`] did not run a schedule at all.
#[derive(Debug, thiserror::Error)]
pub enum HardwareError {
    #[error("schedule refused: {0}")]
    Refused(#[from] Violation),
    #[error("schedule refused: servo {id} ({joint}): {reason}")]
    BadServoTrack { id: u8, joint: String, reason: String },
    #[error("invalid option {field}: {reason}")]
    InvalidOption { field: &'static str, reason: String },
    #[error("nothing to execute: no servo schedule and no drone schedule")]
    NothingToRun,
    #[error("start-up failed, nothing moved: {0}")]
    Startup(Fault),
    #[error("telemetry {path}: {message}")]
    Telemetry { path: String, message: String },
}

/// Human-readable names of the Hardware Error Status bits that are set.
pub fn describe_hardware_error(status: u8) -> String {
    const BITS: [(u8, &str); 5] = [
        (0x01, "input voltage"),
        (0x04, "overheating"),
        (0x08, "motor encoder"),
        (0x10, "electrical shock"),
        (0x20, "overload"),
    ];
    let names: Vec<&str> = BITS.iter().filter(|(b, _)| status & b != 0).map(|&(_, n)| n).collect();
    if names.is_empty() { "no known bit".into() } else { names.join(", ") }
}

/// Verify the schedules and the options, then run them on the backend the options name.
///
/// Nothing is opened before both schedules pass `verify` and the servo tracks pass the
/// client's own checks (known model, `goal_ticks` consistent with `goal_rad` and in range).
/// `abort` is polled every loop iteration (the CLI sets it on Ctrl-C).
pub fn execute(
    servos: Option<&ServoSchedule>,
    drones: Option<&DroneSchedule>,
    options: &ExecuteOptions,
    abort: &AtomicBool,
) -> Result<RunSummary, HardwareError> {
    preflight(servos, drones, options)?;
    if options.dry_run {
        let mut out = std::io::stdout().lock();
        dry_run::print(servos, drones, options, &mut out)
            .map_err(|e| HardwareError::Telemetry { path: "<stdout>".into(), message: e.to_string() })?;
        return Ok(RunSummary::dry_run());
    }
    let mut telemetry = telemetry::Telemetry::create(options.telemetry.as_deref(), options.telemetry_format)?;
    match &options.backend {
        Backend::Simulation => {
            let mut bus = servos
                .map(|s| SimServoBus::for_schedule(s, options.sim_servo_tracking))
                .transpose()
                .map_err(HardwareError::Startup)?;
            let mut link = drones
                .map(|d| SimDroneLink::for_schedule(d, &options.sim_drone, 1.0 / options.setpoint_rate_hz))
                .transpose()
                .map_err(HardwareError::Startup)?;
            run(
                servos,
                drones,
                bus.as_mut().map(|b| b as &mut dyn ServoBus),
                link.as_mut().map(|l| l as &mut dyn DroneLink),
                options,
                abort,
                &mut telemetry,
            )
        }
        Backend::Hardware { serial_port, baud_rate, mavlink_bind, mavlink_remote } => {
            let mut bus = match (servos, serial_port) {
                (Some(_), Some(path)) => Some(
                    DynamixelBus::open(path, *baud_rate, options.servo_timeout())
                        .map_err(HardwareError::Startup)?,
                ),
                (Some(_), None) => {
                    return Err(HardwareError::InvalidOption {
                        field: "serial_port",
                        reason: "a servo schedule needs a serial port".into(),
                    });
                }
                (None, _) => None,
            };
            let mut link = match drones {
                Some(d) => Some(
                    MavlinkUdpLink::bind(*mavlink_bind, *mavlink_remote, d, options)
                        .map_err(HardwareError::Startup)?,
                ),
                None => None,
            };
            run(
                servos,
                drones,
                bus.as_mut().map(|b| b as &mut dyn ServoBus),
                link.as_mut().map(|l| l as &mut dyn DroneLink),
                options,
                abort,
                &mut telemetry,
            )
        }
    }
}

/// Every check that must pass before a port is opened: options, `verify`, and the client's
/// own servo-track checks.
pub fn preflight(
    servos: Option<&ServoSchedule>,
    drones: Option<&DroneSchedule>,
    options: &ExecuteOptions,
) -> Result<(), HardwareError> {
    options.validate()?;
    if servos.is_none() && drones.is_none() {
        return Err(HardwareError::NothingToRun);
    }
    if let Some(s) = servos {
        s.verify(&options.servo_limits)?;
        check_servo_tracks(s)?;
        check_watchdog(s, options)?;
    }
    if let Some(d) = drones {
        d.verify(&options.drone_limits)?;
    }
    Ok(())
}

/// The Bus Watchdog must not fire in a healthy run: between two instructions to a servo there
/// is at most one command period plus one reply timeout (a late reply is itself a fault).
fn check_watchdog(schedule: &ServoSchedule, options: &ExecuteOptions) -> Result<(), HardwareError> {
    let window = options.watchdog_window_ms();
    let need = schedule.command_period_s * 1e3 + options.servo_timeout_ms as f64;
    if window > 0 && (window as f64) < need {
        return Err(HardwareError::InvalidOption {
            field: "servo_watchdog_ms",
            reason: format!(
                "{window} ms is shorter than the command period plus the servo timeout ({need:.0} ms): \
                 a healthy run would trip it"
            ),
        });
    }
    Ok(())
}

fn check_servo_tracks(schedule: &ServoSchedule) -> Result<(), HardwareError> {
    let mut seen = [false; 256];
    for t in &schedule.tracks {
        let bad = |reason: String| HardwareError::BadServoTrack { id: t.id, joint: t.joint.clone(), reason };
        if t.id >= protocol2::BROADCAST_ID {
            return Err(bad(format!("id {} is reserved by Protocol 2.0", t.id)));
        }
        if std::mem::replace(&mut seen[usize::from(t.id)], true) {
            return Err(bad("id appears in two tracks".into()));
        }
        if protocol2::model_number(&t.model).is_none() {
            return Err(bad(format!("unknown servo model {:?} (known: MX-106, MX-64, MX-28)", t.model)));
        }
        for (k, (&ticks, &rad)) in t.goal_ticks.iter().zip(&t.goal_rad).enumerate() {
            if !(0..=protocol2::MAX_POSITION_TICK).contains(&ticks) {
                return Err(bad(format!("goal {k} is {ticks} ticks, outside 0..=4095 of position mode")));
            }
            let expected = protocol2::rad_to_ticks(rad);
            if (ticks - expected).abs() > 1 {
                return Err(bad(format!("goal {k}: {ticks} ticks but {rad:.4} rad is {expected} ticks")));
            }
        }
    }
    Ok(())
}
