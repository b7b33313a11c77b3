//! `swarmgear execute`: run verified schedules (from `--out DIR` of a tune or simulate) on the
//! hardware client: Dynamixel servos over a serial port, MAVLink drones over UDP, or the
//! in-memory simulation (`--simulate`); `--dry-run` prints what would be sent and opens nothing.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::Args;
use serde::de::DeserializeOwned;
use swarmgear_optimizer::schedule::{DroneSchedule, ServoSchedule};

use super::{CliError, Reporter};
use crate::hardware::{
    self, Backend, ExecuteOptions, Fault, HardwareError, RunOutcome, ServoAbortAction, TelemetryFormat,
};

/// `execute` options.
#[derive(Debug, Clone, Args)]
pub struct ExecuteArgs {
    /// A directory written by `--out` (uses its servos.json and drones.json when present).
    pub dir: Option<PathBuf>,
    /// Servo schedule (JSON), instead of or in addition to DIR.
    #[arg(long, value_name = "FILE")]
    pub servos: Option<PathBuf>,
    /// Drone schedule (JSON).
    #[arg(long, value_name = "FILE")]
    pub drones: Option<PathBuf>,
    /// Rehearse on the model crate's servo tracker and follower drone instead of real devices.
    #[arg(long)]
    pub simulate: bool,
    /// With --simulate: the follower model from a drone model file (`calibrate drones --out`,
    /// TOML or JSON) instead of the default pooled fit.
    #[arg(long, value_name = "FILE", requires = "simulate")]
    pub drone_model: Option<PathBuf>,
    /// Print what would be sent; open no port.
    #[arg(long)]
    pub dry_run: bool,
    /// Serial device of the Dynamixel bus.
    #[arg(long, value_name = "PATH")]
    pub serial_port: Option<PathBuf>,
    /// Dynamixel baud rate, bit/s.
    #[arg(long, default_value_t = 1_000_000)]
    pub baud: u32,
    /// Local UDP address for MAVLink.
    #[arg(long, default_value = "0.0.0.0:14550")]
    pub mavlink_bind: SocketAddr,
    /// Where MAVLink messages go.
    #[arg(long, default_value = "127.0.0.1:14580")]
    pub mavlink_remote: SocketAddr,
    /// What the servos do on a safe stop.
    #[arg(long, value_enum, default_value = "hold")]
    pub on_abort: AbortArg,
    /// Telemetry file (commanded vs measured).
    #[arg(long, value_name = "FILE")]
    pub telemetry: Option<PathBuf>,
    /// Telemetry as CSV instead of JSON lines.
    #[arg(long)]
    pub telemetry_csv: bool,
}

/// `--on-abort`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AbortArg {
    /// Hold the last measured position, torque on.
    Hold,
    /// Torque off.
    TorqueOff,
}

fn read<T: DeserializeOwned>(path: &Path) -> Result<T, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Usage(format!("cannot read {}: {e}", path.display())))?;
    serde_json::from_str(&text)
        .map_err(|e| CliError::Usage(format!("{}: not a schedule: {e}", path.display())))
}

pub(super) fn run(args: &ExecuteArgs, rep: Reporter) -> Result<(), CliError> {
    let pick = |explicit: &Option<PathBuf>, name: &str| -> Option<PathBuf> {
        explicit.clone().or_else(|| args.dir.as_ref().map(|d| d.join(name)).filter(|p| p.exists()))
    };
    let servos: Option<ServoSchedule> = pick(&args.servos, "servos.json").map(|p| read(&p)).transpose()?;
    let drones: Option<DroneSchedule> = pick(&args.drones, "drones.json").map(|p| read(&p)).transpose()?;
    let sim_drone = match &args.drone_model {
        Some(path) => crate::calibrate::read_drone_model(path)
            .map_err(|e| CliError::Usage(format!("drone model {}: {e:#}", path.display())))?,
        None => swarmgear_model::drone::DroneParams::default(),
    };
    let options = ExecuteOptions {
        sim_drone,
        backend: if args.simulate {
            Backend::Simulation
        } else {
            Backend::Hardware {
                serial_port: args.serial_port.clone(),
                baud_rate: args.baud,
                mavlink_bind: args.mavlink_bind,
                mavlink_remote: args.mavlink_remote,
            }
        },
        abort_action: match args.on_abort {
            AbortArg::Hold => ServoAbortAction::Hold,
            AbortArg::TorqueOff => ServoAbortAction::TorqueOff,
        },
        dry_run: args.dry_run,
        telemetry: args.telemetry.clone(),
        telemetry_format: if args.telemetry_csv { TelemetryFormat::Csv } else { TelemetryFormat::JsonLines },
        ..ExecuteOptions::default()
    };
    let abort = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&abort);
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
        if rt.block_on(tokio::signal::ctrl_c()).is_ok() {
            flag.store(true, Ordering::SeqCst);
        }
    });
    let summary =
        hardware::execute(servos.as_ref(), drones.as_ref(), &options, &abort).map_err(|e| match e {
            HardwareError::Refused(_)
            | HardwareError::BadServoTrack { .. }
            | HardwareError::InvalidOption { .. }
            | HardwareError::NothingToRun => CliError::Usage(e.to_string()),
            other => {
                CliError::Model { context: "execute".into(), message: other.to_string(), bad_input: false }
            }
        })?;
    if !args.dry_run {
        rep.say(summary.to_string());
    }
    rep.emit(&serde_json::to_value(&summary).map_err(|e| CliError::Model {
        context: "summary".into(),
        message: e.to_string(),
        bad_input: false,
    })?)?;
    match &summary.outcome {
        RunOutcome::Completed | RunOutcome::DryRun => Ok(()),
        RunOutcome::SafeStopped { cause: Fault::UserAbort, .. } => Err(CliError::Cancelled),
        RunOutcome::SafeStopped { cause, at_s, .. } => Err(CliError::Model {
            context: "execute".into(),
            message: format!("safe stop at t = {at_s:.3} s: {cause}"),
            bad_input: false,
        }),
    }
}
