//! `swarmgear calibrate drones|servos`: read flight logs and hardware telemetry, fit the simulators'
//! drone and servo models (`swarmgear_optimizer::calibration`), and write model files that
//! scenarios and gRPC requests can load.
//!
//! Inputs:
//! - the SwarmTouch data-set layout: a flight folder holds `<drone>.csv` (measured positions) and
//!   `<drone>_sp.csv` (setpoints sent), columns `t,x,y,z` (s, m); a data-set root holds flight
//!   folders;
//! - the hardware client's telemetry, CSV (`t_s,kind,id,cmd_x,cmd_y,cmd_z,meas_x,meas_y,meas_z,…`)
//!   or JSON lines (`{"t_s":…,"kind":"drone"|"servo","id":…,"cmd":[…],"meas":[…]|null,…}`): drone
//!   rows give setpoints (`cmd`) and positions (`meas`, ENU m), servo rows goal and present angle
//!   (rad, first component);
//! - for servos also a plain CSV `t,servo_id,commanded_rad,measured_rad`.
//!
//! Outputs: a report (JSON via serde, or [`DroneCalibrationReport::summary`]) and, if asked, a
//! model file, TOML or JSON by the output's extension ([`DroneModelFile`], [`ServoModelFile`]).

pub mod cascade;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use swarmgear_model::drone::DroneParams;
use swarmgear_optimizer::calibration::{
    DroneCalibration, DroneFitSettings, DroneLog, ServoCalibration, ServoFitSettings, ServoLog, Track,
    calibrate_drones, calibrate_servos, ramp_lag_s,
};

/// Arguments of `swarmgear calibrate drones`.
#[derive(Debug, Clone, Default)]
pub struct CalibrateDronesArgs {
    /// Data-set flight folders, or data-set roots holding flight folders.
    pub dataset: Vec<PathBuf>,
    /// Hardware-client telemetry files (CSV or JSON lines) with drone rows.
    pub telemetry: Vec<PathBuf>,
    /// Where to write the model file (`.toml` or `.json`); none: no file.
    pub output: Option<PathBuf>,
    /// Run leave-one-flight-out cross-validation (needs ≥ 2 flights).
    pub cross_validate: bool,
    /// Fit settings.
    pub settings: DroneFitSettings,
}

/// Arguments of `swarmgear calibrate servos`.
#[derive(Debug, Clone, Default)]
pub struct CalibrateServosArgs {
    /// Telemetry files (hardware-client CSV/JSON lines, or `t,servo_id,commanded_rad,measured_rad`).
    pub telemetry: Vec<PathBuf>,
    /// Where to write the model file (`.toml` or `.json`); none: no file.
    pub output: Option<PathBuf>,
    /// Fit settings.
    pub settings: ServoFitSettings,
}

/// What `calibrate drones` found.
#[derive(Debug, Clone, Serialize)]
pub struct DroneCalibrationReport {
    /// Logs used, as `flight/drone`.
    pub logs: Vec<String>,
    /// The fits.
    pub calibration: DroneCalibration,
    /// Whether the setpoint-velocity feed-forward gain k was fitted (else held at the initial
    /// model's, 0: SPEC §4's model).
    pub velocity_feedforward_fitted: bool,
    /// The pooled model's ramp lag 2ζ_d(1 − k)/ω_d + τ, s per m/s of setpoint speed.
    pub ramp_lag_s: f64,
    /// The model file written, if any.
    pub model_file: Option<PathBuf>,
}

/// What `calibrate servos` found.
#[derive(Debug, Clone, Serialize)]
pub struct ServoCalibrationReport {
    /// The fits.
    pub calibration: ServoCalibration,
    /// The model file written, if any.
    pub model_file: Option<PathBuf>,
}

/// The drone model file: the pooled fit's parameters and where they came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroneModelFile {
    /// Always `"swarmgear-drone-model"`.
    pub kind: String,
    /// Format version, 1.
    pub version: u32,
    /// The model (`noise_std` = the residual per-axis RMS of the fit).
    pub drone: DroneParams,
    /// Provenance and quality of the fit.
    pub fit: DroneModelProvenance,
}

/// Where a drone model came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroneModelProvenance {
    /// Logs fitted (`flight/drone`).
    pub logs: Vec<String>,
    /// RMS 3-D position error of the model on them, m.
    pub rms_m: f64,
    /// RMS error of the naive model (drone at its setpoint, at the logs' own timestamps), m.
    pub naive_rms_m: f64,
    /// RMS error of the naive model at its best clock offset, m (a stricter baseline).
    pub naive_best_delay_rms_m: f64,
    /// Setpoint clock offset of the fit, s (≤ 0; not part of the drone model: it belongs to the
    /// logging pipeline).
    pub clock_offset_s: f64,
    /// Whether the model's velocity feed-forward gain was fitted (`drone.velocity_feedforward`);
    /// false: held at 0, SPEC §4's model. Absent in older files.
    #[serde(default)]
    pub velocity_feedforward_fitted: bool,
    /// The model's ramp lag 2ζ_d(1 − k)/ω_d + τ, s per m/s. Absent (0) in older files.
    #[serde(default)]
    pub ramp_lag_s: f64,
    /// Whether v_max / a_max were constrained by the data (else fallbacks).
    pub v_max_fitted: bool,
    /// See `v_max_fitted`.
    pub a_max_fitted: bool,
    /// Worst leave-one-flight-out ratio to naive, if cross-validated.
    pub cross_validation_worst_ratio: Option<f64>,
}

/// The servo model file: one entry per servo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServoModelFile {
    /// Always `"swarmgear-servo-model"`.
    pub kind: String,
    /// Format version, 1.
    pub version: u32,
    /// Fitted servos.
    pub servos: Vec<ServoModelEntry>,
}

/// One servo's fitted model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServoModelEntry {
    /// Servo name (bus id).
    pub servo: String,
    /// Rate limit, rad/s.
    pub rate_limit_rad_s: f64,
    /// Deadband, rad.
    pub deadband_rad: f64,
    /// Latency, s.
    pub latency_s: f64,
    /// RMS error of the fit, rad.
    pub rms_rad: f64,
}

const DRONE_KIND: &str = "swarmgear-drone-model";
const SERVO_KIND: &str = "swarmgear-servo-model";

/// Read the logs, fit per drone and pooled (and cross-validate if asked), write the model file.
pub fn run_calibrate_drones(args: &CalibrateDronesArgs) -> anyhow::Result<DroneCalibrationReport> {
    let mut logs = Vec::new();
    for p in &args.dataset {
        logs.extend(read_dataset(p)?);
    }
    for p in &args.telemetry {
        logs.extend(read_drone_telemetry(p)?);
    }
    if logs.is_empty() {
        bail!("no drone logs given: pass data-set folders or telemetry files");
    }
    let calibration =
        calibrate_drones(&logs, &args.settings, args.cross_validate).context("drone calibration failed")?;
    let names = logs.iter().map(DroneLog::name).collect::<Vec<_>>();
    if let Some(out) = &args.output {
        let pooled = &calibration.pooled;
        let file = DroneModelFile {
            kind: DRONE_KIND.into(),
            version: 1,
            drone: pooled.params,
            fit: DroneModelProvenance {
                logs: names.clone(),
                rms_m: pooled.rms_m,
                naive_rms_m: pooled.naive.rms_m,
                naive_best_delay_rms_m: pooled.naive.best_delay_rms_m,
                clock_offset_s: pooled.clock_offset_s,
                velocity_feedforward_fitted: args.settings.fit_velocity_feedforward,
                ramp_lag_s: ramp_lag_s(&pooled.params),
                v_max_fitted: matches!(
                    pooled.v_max,
                    swarmgear_optimizer::calibration::LimitEstimate::Fitted { .. }
                ),
                a_max_fitted: matches!(
                    pooled.a_max,
                    swarmgear_optimizer::calibration::LimitEstimate::Fitted { .. }
                ),
                cross_validation_worst_ratio: calibration.cross_validation.as_ref().map(|c| c.worst_ratio),
            },
        };
        write_model(out, &file)?;
    }
    let ramp_lag = ramp_lag_s(&calibration.pooled.params);
    Ok(DroneCalibrationReport {
        logs: names,
        calibration,
        velocity_feedforward_fitted: args.settings.fit_velocity_feedforward,
        ramp_lag_s: ramp_lag,
        model_file: args.output.clone(),
    })
}

/// Read the telemetry, fit every servo, write the model file.
pub fn run_calibrate_servos(args: &CalibrateServosArgs) -> anyhow::Result<ServoCalibrationReport> {
    let mut logs = Vec::new();
    for p in &args.telemetry {
        logs.extend(read_servo_telemetry(p)?);
    }
    if logs.is_empty() {
        bail!("no servo rows in the telemetry given");
    }
    let calibration = calibrate_servos(&logs, &args.settings).context("servo calibration failed")?;
    if let Some(out) = &args.output {
        let file = ServoModelFile {
            kind: SERVO_KIND.into(),
            version: 1,
            servos: calibration
                .servos
                .iter()
                .map(|s| ServoModelEntry {
                    servo: s.servo.clone(),
                    rate_limit_rad_s: s.rate_limit_rad_s,
                    deadband_rad: s.deadband_rad,
                    latency_s: s.latency_s,
                    rms_rad: s.rms_rad,
                })
                .collect(),
        };
        write_model(out, &file)?;
    }
    Ok(ServoCalibrationReport { calibration, model_file: args.output.clone() })
}

/// Load a drone model file (TOML or JSON by extension) and validate its parameters.
pub fn read_drone_model(path: &Path) -> anyhow::Result<DroneParams> {
    let file: DroneModelFile = read_model(path)?;
    if file.kind != DRONE_KIND {
        bail!("{}: kind is {:?}, expected {DRONE_KIND:?}", path.display(), file.kind);
    }
    file.drone.validate().with_context(|| format!("{}: invalid drone model", path.display()))?;
    Ok(file.drone)
}

/// Load a servo model file (TOML or JSON by extension).
pub fn read_servo_model(path: &Path) -> anyhow::Result<ServoModelFile> {
    let file: ServoModelFile = read_model(path)?;
    if file.kind != SERVO_KIND {
        bail!("{}: kind is {:?}, expected {SERVO_KIND:?}", path.display(), file.kind);
    }
    for s in &file.servos {
        let ok = [s.rate_limit_rad_s, s.deadband_rad, s.latency_s].iter().all(|v| v.is_finite() && *v >= 0.0);
        if !ok || s.rate_limit_rad_s <= 0.0 {
            bail!("{}: servo {} has an invalid model", path.display(), s.servo);
        }
    }
    Ok(file)
}

/// Logs of a data-set flight folder, or of every flight folder below a data-set root.
pub fn read_dataset(path: &Path) -> anyhow::Result<Vec<DroneLog>> {
    let flight = read_flight(path)?;
    if !flight.is_empty() {
        return Ok(flight);
    }
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(path)
        .with_context(|| format!("reading {}", path.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    let mut logs = Vec::new();
    for d in dirs {
        logs.extend(read_flight(&d)?);
    }
    if logs.is_empty() {
        bail!("{}: no `<drone>.csv` + `<drone>_sp.csv` pairs found (nor in its subfolders)", path.display());
    }
    Ok(logs)
}

impl DroneCalibrationReport {
    /// The report as pretty JSON.
    pub fn to_json(&self) -> anyhow::Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    /// A plain-text table: per-drone and pooled fits beside the naive model, and the folds.
    pub fn summary(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let row = |s: &mut String, name: &str, f: &swarmgear_optimizer::calibration::DroneFit| {
            let p = &f.params;
            let _ = writeln!(
                s,
                "{name:<46} ω {:6.3} ζ {:5.3} τ {:5.3} s  k {:5.3}  ramp lag {:5.3} s  c {:6.3} s  rms {:6.4} m  \
                 naive {:6.4} m  ratio {:4.2}  best-offset naive {:6.4} m ({:4.2} s)  ratio {:4.2}",
                p.omega,
                p.zeta,
                p.latency,
                p.velocity_feedforward,
                ramp_lag_s(p),
                f.clock_offset_s,
                f.rms_m,
                f.naive.rms_m,
                f.ratio_to_naive,
                f.naive.best_delay_rms_m,
                f.naive.best_delay_s,
                f.ratio_to_best_delay_naive
            );
        };
        for d in &self.calibration.per_drone {
            row(&mut s, &d.name, &d.fit);
        }
        let pooled = &self.calibration.pooled;
        row(&mut s, "pooled", pooled);
        let _ = writeln!(s, "pooled limits: v_max {:?}, a_max {:?}", pooled.v_max, pooled.a_max);
        let _ = writeln!(
            s,
            "pooled velocity feed-forward k {:.3} ({}); ramp lag 2ζ(1 − k)/ω + τ = {:.3} s per m/s",
            pooled.params.velocity_feedforward,
            if self.velocity_feedforward_fitted { "fitted" } else { "held: SPEC §4 model" },
            ramp_lag_s(&pooled.params)
        );
        if let Some(cv) = &self.calibration.cross_validation {
            for f in &cv.folds {
                let _ = writeln!(
                    s,
                    "held out {:<40} rms {:6.4} m  naive {:6.4} m  ratio {:5.3}  best-offset naive {:6.4} m  ratio {:5.3}  \
                     (fitted on the others: ω {:.3} ζ {:.3} τ {:.3} s k {:.3})",
                    f.held_out,
                    f.held_out_rms_m,
                    f.naive.rms_m,
                    f.ratio,
                    f.naive.best_delay_rms_m,
                    f.ratio_best_delay,
                    f.params.omega,
                    f.params.zeta,
                    f.params.latency,
                    f.params.velocity_feedforward
                );
            }
            let _ = writeln!(
                s,
                "cross-validation: worst ratio {:.3}, mean {:.3} (naive without offset); worst {:.3} against the \
                 best-offset naive",
                cv.worst_ratio, cv.mean_ratio, cv.worst_ratio_best_delay
            );
        }
        s
    }
}

impl ServoCalibrationReport {
    /// The report as pretty JSON.
    pub fn to_json(&self) -> anyhow::Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }
}

/// The drone logs of one flight folder (empty if it holds no pairs).
fn read_flight(dir: &Path) -> anyhow::Result<Vec<DroneLog>> {
    let flight =
        dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned());
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().and_then(|n| n.strip_suffix("_sp.csv")).map(str::to_owned))
        .filter(|d| dir.join(format!("{d}.csv")).is_file())
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|d| {
            Ok(DroneLog {
                flight: flight.clone(),
                setpoints: read_xyz_csv(&dir.join(format!("{d}_sp.csv")))?,
                positions: read_xyz_csv(&dir.join(format!("{d}.csv")))?,
                drone: d,
            })
        })
        .collect()
}

/// A `t,x,y,z` CSV (columns found by header name).
fn read_xyz_csv(path: &Path) -> anyhow::Result<Track> {
    let mut r = csv::Reader::from_path(path).with_context(|| format!("opening {}", path.display()))?;
    let headers = r.headers().with_context(|| format!("{}: no header", path.display()))?.clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h.trim() == name)
            .with_context(|| format!("{}: no column {name:?}", path.display()))
    };
    let cols = [col("t")?, col("x")?, col("y")?, col("z")?];
    let mut track = Track::default();
    for (i, rec) in r.records().enumerate() {
        let rec = rec.with_context(|| format!("{}: row {}", path.display(), i + 2))?;
        let v = parse_fields(&rec, &cols).with_context(|| format!("{}: row {}", path.display(), i + 2))?;
        track.t.push(v[0]);
        track.p.push([v[1], v[2], v[3]]);
    }
    Ok(track)
}

fn parse_fields<const N: usize>(rec: &csv::StringRecord, cols: &[usize; N]) -> anyhow::Result<[f64; N]> {
    let mut out = [0.0; N];
    for (o, &c) in out.iter_mut().zip(cols) {
        let s = rec.get(c).map(str::trim).unwrap_or("");
        *o = s.parse().with_context(|| format!("column {}: {s:?} is not a number", c + 1))?;
    }
    Ok(out)
}

/// One telemetry row, whichever format it came in.
#[derive(Debug, Clone, Deserialize)]
struct TelemetryRow {
    t_s: f64,
    kind: String,
    id: u32,
    cmd: [f64; 3],
    meas: Option<[f64; 3]>,
}

/// All rows of a hardware-client telemetry file (CSV with its header, or JSON lines).
fn read_telemetry_rows(path: &Path) -> anyhow::Result<Vec<TelemetryRow>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    if text.trim_start().starts_with('{') {
        return text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| {
                serde_json::from_str(l).with_context(|| format!("{}: line {}", path.display(), i + 1))
            })
            .collect();
    }
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let headers = r.headers().with_context(|| format!("{}: no header", path.display()))?.clone();
    let col = |name: &str| headers.iter().position(|h| h.trim() == name);
    let need = |name: &str| col(name).with_context(|| format!("{}: no column {name:?}", path.display()));
    let (t, kind, id) = (need("t_s")?, need("kind")?, need("id")?);
    let cmd = [need("cmd_x")?, need("cmd_y")?, need("cmd_z")?];
    let meas = [need("meas_x")?, need("meas_y")?, need("meas_z")?];
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let ctx = || format!("{}: row {}", path.display(), i + 2);
        let rec = rec.with_context(ctx)?;
        let [t_s] = parse_fields(&rec, &[t]).with_context(ctx)?;
        let id: u32 = rec.get(id).unwrap_or("").trim().parse().with_context(ctx)?;
        let cmd = parse_fields(&rec, &cmd).with_context(ctx)?;
        let meas = if rec.get(meas[0]).is_some_and(|s| !s.trim().is_empty()) {
            Some(parse_fields(&rec, &meas).with_context(ctx)?)
        } else {
            None
        };
        rows.push(TelemetryRow { t_s, kind: rec.get(kind).unwrap_or("").trim().to_string(), id, cmd, meas });
    }
    Ok(rows)
}

/// Drone logs of a telemetry file, one per MAVLink system id; flight = the file's stem.
///
/// Each row carries the setpoint sent and the last position known at that time; a position that
/// has not changed since the previous row is stale (no new measurement arrived) and is dropped, so
/// that repeats do not pose as a late response.
pub fn read_drone_telemetry(path: &Path) -> anyhow::Result<Vec<DroneLog>> {
    let flight =
        path.file_stem().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into_owned());
    let mut by_id: BTreeMap<u32, DroneLog> = BTreeMap::new();
    for row in read_telemetry_rows(path)?.into_iter().filter(|r| r.kind == "drone") {
        let log = by_id.entry(row.id).or_insert_with(|| DroneLog {
            flight: flight.clone(),
            drone: format!("drone{}", row.id),
            setpoints: Track::default(),
            positions: Track::default(),
        });
        log.setpoints.t.push(row.t_s);
        log.setpoints.p.push(row.cmd);
        if let Some(m) = row.meas
            && log.positions.p.last() != Some(&m)
        {
            log.positions.t.push(row.t_s);
            log.positions.p.push(m);
        }
    }
    Ok(by_id.into_values().collect())
}

/// Servo logs of a telemetry file, one per bus id: hardware-client CSV/JSON lines, or a plain
/// `t,servo_id,commanded_rad,measured_rad` CSV. Rows without a measurement are skipped.
pub fn read_servo_telemetry(path: &Path) -> anyhow::Result<Vec<ServoLog>> {
    let mut by_id: BTreeMap<u32, ServoLog> = BTreeMap::new();
    let mut push = |id: u32, t: f64, c: f64, m: f64| {
        let log = by_id.entry(id).or_insert_with(|| ServoLog {
            servo: format!("servo{id}"),
            t: vec![],
            commanded: vec![],
            measured: vec![],
        });
        log.t.push(t);
        log.commanded.push(c);
        log.measured.push(m);
    };
    let plain = csv::Reader::from_path(path)
        .ok()
        .and_then(|mut r| r.headers().ok().map(|h| h.iter().any(|c| c.trim() == "servo_id")))
        .unwrap_or(false);
    if plain {
        let mut r = csv::Reader::from_path(path).with_context(|| format!("opening {}", path.display()))?;
        let headers = r.headers()?.clone();
        let col = |name: &str| {
            headers
                .iter()
                .position(|h| h.trim() == name)
                .with_context(|| format!("{}: no column {name:?}", path.display()))
        };
        let cols = [col("t")?, col("servo_id")?, col("commanded_rad")?, col("measured_rad")?];
        for (i, rec) in r.records().enumerate() {
            let ctx = || format!("{}: row {}", path.display(), i + 2);
            let v = parse_fields(&rec.with_context(ctx)?, &cols).with_context(ctx)?;
            if v[1] < 0.0 || v[1].fract() != 0.0 || v[1] > f64::from(u32::MAX) {
                bail!("{}: servo_id {} is not a whole number", ctx(), v[1]);
            }
            push(v[1] as u32, v[0], v[2], v[3]);
        }
    } else {
        for row in read_telemetry_rows(path)?.into_iter().filter(|r| r.kind == "servo") {
            if let Some(m) = row.meas {
                push(row.id, row.t_s, row.cmd[0], m[0]);
            }
        }
    }
    Ok(by_id.into_values().collect())
}

fn write_model<T: Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let text =
        if is_json(path) { serde_json::to_string_pretty(value)? } else { toml::to_string_pretty(value)? };
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn read_model<T: for<'de> Deserialize<'de>>(path: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    if is_json(path) {
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    } else {
        toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }
}

fn is_json(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"))
}
