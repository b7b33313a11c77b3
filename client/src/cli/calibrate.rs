//! `swarmgear calibrate drones|servos`: identify the follower-drone and servo tracking models from
//! logs (the SwarmTouch data set's CSV layout, or the hardware client's telemetry) and write a model
//! file that scenarios and requests can use.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::{CliError, Reporter};
use crate::calibrate::{
    CalibrateDronesArgs, CalibrateServosArgs, run_calibrate_drones, run_calibrate_servos,
};

/// What to calibrate.
#[derive(Debug, Clone, Subcommand)]
pub enum CalibrateTarget {
    /// The follower-drone model (ω_d, ζ_d, latency, limits where the data constrain them, and
    /// with --velocity-feedforward the feed-forward gain k).
    Drones(DronesArgs),
    /// The servo model (rate limit, deadband, latency) from hardware-client telemetry.
    Servos(ServosArgs),
}

/// `calibrate drones` options.
#[derive(Debug, Clone, Args)]
pub struct DronesArgs {
    /// Data-set flight folders (or roots holding them), e.g. ../shared/data/swarmtouch.
    #[arg(long = "dataset", value_name = "DIR")]
    pub dataset: Vec<PathBuf>,
    /// Hardware-client telemetry files (CSV or JSON lines) with drone rows.
    #[arg(long = "telemetry", value_name = "FILE")]
    pub telemetry: Vec<PathBuf>,
    /// Write the fitted model here (.toml or .json).
    #[arg(long = "model-out", value_name = "FILE")]
    pub model_out: Option<PathBuf>,
    /// Leave-one-flight-out cross-validation (needs at least two flights).
    #[arg(long)]
    pub cross_validate: bool,
    /// Largest setpoint clock offset searched, s (the fitted delay may go down to −S; 0 keeps
    /// the fit causal). Default 0.
    #[arg(long = "max-clock-offset", value_name = "S")]
    pub max_clock_offset: Option<f64>,
    /// Also fit the model's setpoint-velocity feed-forward gain k in [0, 2] (outside SPEC §4: it
    /// lets the model follow slow drifts with less lag than fast moves). Default: k = 0, SPEC §4.
    #[arg(long = "velocity-feedforward")]
    pub velocity_feedforward: bool,
    /// Fit the cascaded follower model instead (position → velocity loop with integral action,
    /// setpoint-velocity feed-forward, attitude lag, latency, limits): `cascade` ties x and y,
    /// `cascade-per-axis` fits every axis on its own. Default: the SPEC §4 family above.
    #[arg(long = "family", value_enum)]
    pub family: Option<Family>,
    /// With `--family`: also fit every log on its own (the ensemble `[drone] ensemble` tunes over)
    /// and, per drone, the pooled fit of the other drones (the single model of a
    /// leave-one-drone-out comparison); both go into the model file.
    #[arg(long = "members", requires = "family")]
    pub members: bool,
    /// Score this model file (cascaded or SPEC §4) on the logs without refitting.
    #[arg(long = "evaluate", value_name = "MODEL_FILE", conflicts_with_all = ["family", "model_out", "cross_validate"])]
    pub evaluate: Option<PathBuf>,
}

/// A follower model family fitted by `calibrate drones --family`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Family {
    /// Cascaded loops, x and y sharing parameters, z its own.
    Cascade,
    /// Cascaded loops, every axis its own parameters.
    CascadePerAxis,
}

/// `calibrate servos` options.
#[derive(Debug, Clone, Args)]
pub struct ServosArgs {
    /// Telemetry files (hardware-client CSV/JSON lines, or `t,servo_id,commanded_rad,measured_rad`).
    #[arg(long = "telemetry", value_name = "FILE", required = true)]
    pub telemetry: Vec<PathBuf>,
    /// Write the fitted model here (.toml or .json).
    #[arg(long = "model-out", value_name = "FILE")]
    pub model_out: Option<PathBuf>,
}

/// `calibrate drones --family …` or `--evaluate FILE`.
fn run_cascade(a: &DronesArgs, rep: Reporter) -> anyhow::Result<()> {
    use crate::calibrate::cascade::{read_logs, run_calibrate_cascade, run_evaluate};
    use swarmgear_optimizer::calibration::{AxisTying, CascadeFitSettings};
    let logs = read_logs(&a.dataset, &a.telemetry)?;
    let mut settings = CascadeFitSettings::default();
    if a.family == Some(Family::CascadePerAxis) {
        settings.tying = AxisTying::PerAxis;
    }
    if let Some(path) = &a.evaluate {
        let report = run_evaluate(path, &logs, &settings)?;
        if rep.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            rep.say(report.summary());
        }
        return Ok(());
    }
    let report =
        run_calibrate_cascade(&logs, &settings, a.cross_validate, a.members, a.model_out.as_deref())?;
    if rep.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        rep.say(report.summary());
    }
    Ok(())
}

/// Run `calibrate`.
pub fn run(target: &CalibrateTarget, rep: Reporter) -> Result<(), CliError> {
    // Reading logs and fitting fail only on the input: unreadable, malformed or too short logs.
    let bad = |e: anyhow::Error| CliError::Model {
        context: "calibrate".into(),
        message: format!("{e:#}"),
        bad_input: true,
    };
    let internal = |e: anyhow::Error| CliError::Model {
        context: "calibrate".into(),
        message: format!("{e:#}"),
        bad_input: false,
    };
    match target {
        CalibrateTarget::Drones(a) => {
            if a.dataset.is_empty() && a.telemetry.is_empty() {
                return Err(CliError::Usage(
                    "calibrate drones needs --dataset DIR or --telemetry FILE".into(),
                ));
            }
            if a.evaluate.is_some() || a.family.is_some() {
                return run_cascade(a, rep).map_err(bad);
            }
            let mut settings = swarmgear_optimizer::calibration::DroneFitSettings::default();
            if let Some(c) = a.max_clock_offset {
                settings.max_clock_offset_s = c;
            }
            settings.fit_velocity_feedforward = a.velocity_feedforward;
            let report = run_calibrate_drones(&CalibrateDronesArgs {
                dataset: a.dataset.clone(),
                telemetry: a.telemetry.clone(),
                output: a.model_out.clone(),
                cross_validate: a.cross_validate,
                settings,
            })
            .map_err(bad)?;
            if rep.json {
                println!("{}", report.to_json().map_err(internal)?);
            } else {
                rep.say(report.summary());
            }
        }
        CalibrateTarget::Servos(a) => {
            let report = run_calibrate_servos(&CalibrateServosArgs {
                telemetry: a.telemetry.clone(),
                output: a.model_out.clone(),
                settings: Default::default(),
            })
            .map_err(bad)?;
            if rep.json {
                println!("{}", report.to_json().map_err(internal)?);
            } else {
                rep.say(report.to_json().map_err(internal)?);
            }
        }
    }
    Ok(())
}
