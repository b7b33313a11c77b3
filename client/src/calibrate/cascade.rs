//! `calibrate drones --family cascade|cascade-per-axis` and `calibrate drones --evaluate FILE`:
//! fit the cascaded follower model from logs (with leave-one-flight-out validation), write its
//! model file, and score an existing model file (cascaded or SPEC §4) on logs without refitting.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use swarmgear_model::drone::CascadeParams;
use swarmgear_optimizer::calibration::{
    AxisDisturbance, AxisTying, CascadeCrossValidation, CascadeEvaluation, CascadeFit, CascadeFitSettings,
    DroneHoldoutFit, DroneLog, LimitEstimate, MemberFit, cross_validate_cascade, evaluate_cascade,
    evaluate_spec, fit_cascade, fit_cascade_members,
};

use super::{DRONE_KIND, DroneModelFile, read_model, write_model};

/// Kind string of a cascaded-model file.
pub const CASCADE_KIND: &str = "swarmgear-cascade-drone-model";

/// The cascaded model file: the pooled fit and where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CascadeModelFile {
    /// Always [`CASCADE_KIND`].
    pub kind: String,
    /// Format version, 1.
    pub version: u32,
    /// The model (`noise_std` = the residual per-axis RMS of the fit).
    pub cascade: CascadeParams,
    /// The residual as a Gauss–Markov disturbance per axis (x, y, z).
    pub disturbance: [AxisDisturbance; 3],
    /// Logs fitted (`flight/drone`).
    pub logs: Vec<String>,
    /// Axis tying of the fit.
    pub tying: AxisTying,
    /// RMS 3-D error on the fitted logs, m.
    pub rms_m: f64,
    /// Pooled leave-one-flight-out RMS, m, if cross-validated.
    pub held_out_rms_m: Option<f64>,
    /// Every log fitted on its own (`--members`): the ensemble a robust tuning samples.
    #[serde(default)]
    pub members: Vec<MemberFit>,
    /// Per drone, the pooled fit of every other drone's logs (`--members`): the single model a
    /// leave-one-drone-out comparison tunes on.
    #[serde(default)]
    pub without_drone: Vec<DroneHoldoutFit>,
}

/// What `calibrate drones --family cascade…` found.
#[derive(Debug, Clone, Serialize)]
pub struct CascadeCalibrationReport {
    /// Logs used.
    pub logs: Vec<String>,
    /// Steady flight scored, minutes (sum over logs).
    pub flight_minutes: f64,
    /// The pooled fit.
    pub fit: CascadeFit,
    /// Leave-one-flight-out validation, if asked.
    pub cross_validation: Option<CascadeCrossValidation>,
    /// Wall time of the whole calibration (fit and validation), s.
    pub elapsed_s: f64,
    /// The model file written.
    pub model_file: Option<PathBuf>,
    /// Per-log fits (`--members`).
    pub members: Vec<MemberFit>,
    /// Per drone, the fit without it (`--members`).
    pub without_drone: Vec<DroneHoldoutFit>,
}

/// What `calibrate drones --evaluate FILE` found.
#[derive(Debug, Clone, Serialize)]
pub struct EvaluationReport {
    /// The model file scored.
    pub model_file: PathBuf,
    /// Its kind.
    pub kind: String,
    /// Scores per flight and pooled.
    pub evaluation: CascadeEvaluation,
}

/// Read logs from data-set folders and telemetry files.
pub fn read_logs(dataset: &[PathBuf], telemetry: &[PathBuf]) -> anyhow::Result<Vec<DroneLog>> {
    let mut logs = Vec::new();
    for p in dataset {
        logs.extend(super::read_dataset(p)?);
    }
    for p in telemetry {
        logs.extend(super::read_drone_telemetry(p)?);
    }
    if logs.is_empty() {
        bail!("no drone logs given: pass data-set folders or telemetry files");
    }
    Ok(logs)
}

/// Fit the cascaded model (and cross-validate if asked); write the model file if asked.
pub fn run_calibrate_cascade(
    logs: &[DroneLog],
    settings: &CascadeFitSettings,
    cross_validate: bool,
    members: bool,
    output: Option<&Path>,
) -> anyhow::Result<CascadeCalibrationReport> {
    let started = Instant::now();
    let (fit, cross_validation) = if cross_validate {
        let cv = cross_validate_cascade(logs, settings, None).context("cascaded calibration failed")?;
        (cv.pooled.clone(), Some(cv))
    } else {
        (fit_cascade(logs, settings).context("cascaded calibration failed")?, None)
    };
    let (members, without_drone) = if members {
        fit_cascade_members(logs, settings, None).context("fitting the ensemble members")?
    } else {
        (Vec::new(), Vec::new())
    };
    let elapsed_s = started.elapsed().as_secs_f64();
    let names: Vec<String> = logs.iter().map(DroneLog::name).collect();
    if let Some(out) = output {
        let file = CascadeModelFile {
            kind: CASCADE_KIND.into(),
            version: 1,
            cascade: fit.params,
            disturbance: fit.disturbance,
            logs: names.clone(),
            tying: settings.tying,
            rms_m: fit.rms_m,
            held_out_rms_m: cross_validation.as_ref().map(|c| c.held_out.rms_m),
            members: members.clone(),
            without_drone: without_drone.clone(),
        };
        write_model(out, &file)?;
    }
    let flight_minutes = fit.duration_s / 60.0;
    Ok(CascadeCalibrationReport {
        logs: names,
        flight_minutes,
        fit,
        cross_validation,
        elapsed_s,
        model_file: output.map(Path::to_path_buf),
        members,
        without_drone,
    })
}

/// The SwarmTouch Crazyflies' calibrated model file (`examples/models/swarmtouch-cascade.json`,
/// pooled fit, per-log members and the fits without each drone), built into the binary for
/// `reproduce` and `bench`.
pub fn swarmtouch_model() -> anyhow::Result<CascadeModelFile> {
    const TEXT: &str = include_str!("../../../examples/models/swarmtouch-cascade.json");
    let file: CascadeModelFile = serde_json::from_str(TEXT).context("the built-in SwarmTouch model")?;
    file.cascade.validate().context("the built-in SwarmTouch model")?;
    Ok(file)
}

/// Load a cascaded model file and validate it.
pub fn read_cascade_model(path: &Path) -> anyhow::Result<CascadeModelFile> {
    let file: CascadeModelFile = read_model(path)?;
    if file.kind != CASCADE_KIND {
        bail!("{}: kind is {:?}, expected {CASCADE_KIND:?}", path.display(), file.kind);
    }
    file.cascade.validate().with_context(|| format!("{}: invalid cascaded model", path.display()))?;
    for m in &file.members {
        m.cascade.validate().with_context(|| format!("{}: invalid member {}", path.display(), m.log))?;
    }
    for m in &file.without_drone {
        m.cascade
            .validate()
            .with_context(|| format!("{}: invalid fit without {}", path.display(), m.drone))?;
    }
    Ok(file)
}

/// Score a model file (cascaded or SPEC §4 kind) on `logs` without refitting.
pub fn run_evaluate(
    path: &Path,
    logs: &[DroneLog],
    settings: &CascadeFitSettings,
) -> anyhow::Result<EvaluationReport> {
    #[derive(Deserialize)]
    struct Kind {
        kind: String,
    }
    let kind: Kind = read_model(path)?;
    let evaluation = match kind.kind.as_str() {
        CASCADE_KIND => {
            let file = read_cascade_model(path)?;
            evaluate_cascade(logs, &file.cascade, settings)?
        }
        DRONE_KIND => {
            let file: DroneModelFile = read_model(path)?;
            file.drone.validate().with_context(|| format!("{}: invalid drone model", path.display()))?;
            evaluate_spec(logs, &file.drone, settings)?
        }
        other => bail!(
            "{}: kind {other:?} is not a drone model ({DRONE_KIND:?} or {CASCADE_KIND:?})",
            path.display()
        ),
    };
    Ok(EvaluationReport { model_file: path.to_path_buf(), kind: kind.kind, evaluation })
}

fn limit(l: &LimitEstimate) -> String {
    match l {
        LimitEstimate::Fitted { value } => format!("fitted {value:.3}"),
        LimitEstimate::NotConstrained { peak_demand } => {
            format!("not identified (≥ {peak_demand:.3} demanded)")
        }
    }
}

impl CascadeCalibrationReport {
    /// A plain-text table: the pooled fit per axis group with identifiability, the residual
    /// disturbance and the held-out folds against both baselines.
    pub fn summary(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let f = &self.fit;
        for g in &f.groups {
            let _ = write!(s, "axes {:?}:", g.axes);
            for e in &g.estimates {
                let _ = write!(s, "  {} {:.4} ± {:.4} ({:?})", e.name, e.value, e.std_error, e.status);
            }
            let _ = writeln!(
                s,
                "\n    v_max {}  a_max {} (tilt {:.1}°)  rms {:.4} m  iterations {} evaluations {}{}",
                limit(&g.v_max),
                limit(&g.a_max),
                g.axis.tilt_deg(),
                g.rms_m,
                g.iterations,
                g.evaluations,
                if g.budget_exhausted { "  BUDGET EXHAUSTED" } else { "" }
            );
        }
        for (ax, d) in ["x", "y", "z"].iter().zip(&f.disturbance) {
            let _ = writeln!(
                s,
                "residual {ax}: σ {:.4} m, ρ {:.4} at {:.4} s, correlation time {:.3} s",
                d.sigma_m, d.rho, d.sample_dt_s, d.correlation_time_s
            );
        }
        let _ = writeln!(
            s,
            "pooled fit: rms {:.4} m  naive {:.4} m (ratio {:.3})  best-delay naive {:.4} m at {:.3} s (ratio {:.3})",
            f.rms_m,
            f.naive.rms_m,
            f.ratio_to_naive,
            f.naive.best_delay_rms_m,
            f.naive.best_delay_s,
            f.ratio_to_best_delay_naive
        );
        if let Some(cv) = &self.cross_validation {
            for fold in &cv.folds {
                let h = &fold.score;
                let _ = writeln!(
                    s,
                    "held out {:<40} rms {:.4} m  naive {:.4} m  ratio {:.3}  best-delay naive {:.4} m  ratio {:.3}",
                    h.name, h.rms_m, h.naive.rms_m, h.ratio, h.naive.best_delay_rms_m, h.ratio_best_delay
                );
            }
            for (label, p) in [("", &cv.held_out), (" with per-drone offsets", &cv.held_out_with_offsets)] {
                let _ = writeln!(
                    s,
                    "held out pooled{label}: rms {:.4} m  ratio {:.3} (worst {:.3}) to naive; {:.3} (worst {:.3}) to \
                     best-delay naive",
                    p.rms_m, p.ratio, p.worst_ratio, p.ratio_best_delay, p.worst_ratio_best_delay
                );
            }
            for fold in &cv.folds {
                let _ = writeln!(s, "fold {} offsets {:?}", fold.score.name, fold.offsets);
            }
        }
        for m in &self.members {
            let a = &m.cascade.axes[0];
            let _ = writeln!(
                s,
                "member {:<40} k_p {:.3} k_v {:.3} k_i {:.3} k_ff {:.3} τ {:.3} s  rms {:.4} m",
                m.log, a.kp, a.kv, a.ki, a.feedforward, a.latency, m.rms_m
            );
        }
        for m in &self.without_drone {
            let a = &m.cascade.axes[0];
            let _ = writeln!(
                s,
                "without {:<8} k_p {:.3} k_v {:.3} k_i {:.3} k_ff {:.3} τ {:.3} s",
                m.drone, a.kp, a.kv, a.ki, a.feedforward, a.latency
            );
        }
        let _ = writeln!(
            s,
            "{:.2} min of steady flight in {:.2} s ({:.2} s per minute)",
            self.flight_minutes,
            self.elapsed_s,
            self.elapsed_s / self.flight_minutes.max(1e-9)
        );
        s
    }
}

impl EvaluationReport {
    /// Per-flight and pooled scores against both baselines.
    pub fn summary(&self) -> String {
        use std::fmt::Write;
        let mut s = format!("{} ({}) scored without refitting\n", self.model_file.display(), self.kind);
        for h in &self.evaluation.flights {
            let _ = writeln!(
                s,
                "{:<40} rms {:.4} m  naive {:.4} m  ratio {:.3}  best-delay naive {:.4} m  ratio {:.3}",
                h.name, h.rms_m, h.naive.rms_m, h.ratio, h.naive.best_delay_rms_m, h.ratio_best_delay
            );
        }
        let p = &self.evaluation.pooled;
        let _ = writeln!(
            s,
            "pooled: rms {:.4} m  ratio {:.3} (worst {:.3}) to naive; {:.3} (worst {:.3}) to best-delay naive",
            p.rms_m, p.ratio, p.worst_ratio, p.ratio_best_delay, p.worst_ratio_best_delay
        );
        s
    }
}
