//! The cascaded fit's settings and what it reports (per-group fits, parameter estimates with their
//! identifiability, the residual disturbance): plain data, apart from the fit itself (split out of
//! `cascade.rs`).

use swarmgear_model::drone::{CascadeAxis, CascadeParams};

use crate::calibration::drone::{DroneFitSettings, LimitEstimate, NaiveFit};
use crate::calibration::{CalibrationError, check_setting};

/// Which axes share parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisTying {
    /// x and y share one set (a quadrotor's roll and pitch loops are alike), z has its own.
    #[default]
    Horizontal,
    /// Every axis its own set.
    PerAxis,
}

impl AxisTying {
    /// The groups of axes fitted together.
    pub fn groups(self) -> &'static [&'static [usize]] {
        match self {
            AxisTying::Horizontal => &[&[0, 1], &[2]],
            AxisTying::PerAxis => &[&[0], &[1], &[2]],
        }
    }
}

/// How the cascaded model is fitted (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CascadeFitSettings {
    /// Segments, grid, warm-up, latency bound, limit rules and the naive baselines (the
    /// SPEC §4 fit's settings; its `initial` and feed-forward options are not used).
    pub base: DroneFitSettings,
    /// Axis tying. Default horizontal.
    pub tying: AxisTying,
    /// Start of the search (every axis); its limits are the fallbacks where the data do not
    /// constrain them (raised to the peak demand).
    pub initial: CascadeAxis,
    /// Levenberg–Marquardt iterations per search (≥ 1). Default 60.
    pub max_iters: u64,
    /// Also start the pooled search from a slow and a fast loop and keep the best. Default true;
    /// the leave-one-flight-out folds start from the pooled fit alone.
    pub multi_start: bool,
}

impl Default for CascadeFitSettings {
    fn default() -> Self {
        Self {
            base: DroneFitSettings::default(),
            tying: AxisTying::Horizontal,
            initial: CascadeAxis::default(),
            max_iters: 60,
            multi_start: true,
        }
    }
}

impl CascadeFitSettings {
    /// Check every field.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        self.base.validate()?;
        self.initial.validate().map_err(|e| CalibrationError::Simulation(format!("initial model: {e}")))?;
        check_setting("max_iters", self.max_iters as f64, self.max_iters >= 1, ">= 1")?;
        check_setting(
            "initial.latency",
            self.initial.latency,
            self.initial.latency <= self.base.max_latency_s,
            "<= max_latency_s",
        )
    }
}

/// Whether the data pin a fitted parameter down.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Identification {
    /// Off its bounds, standard error below half its value.
    Identified,
    /// On a bound of the search box.
    AtBound,
    /// Standard error at least half its value (e.g. an integral gain consistent with 0).
    NotIdentified,
}

/// One fitted parameter with its uncertainty.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ParamEstimate {
    /// `kp`, `kv`, `ki`, `lag_s`, `feedforward`, `latency`.
    pub name: String,
    /// Fitted value.
    pub value: f64,
    /// Standard error (autocorrelation-inflated Gauss–Newton).
    pub std_error: f64,
    /// Verdict.
    pub status: Identification,
}

/// The residual left per axis, as a first-order Gauss–Markov (AR(1)) process.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AxisDisturbance {
    /// Residual standard deviation, m.
    pub sigma_m: f64,
    /// Lag-one autocorrelation at the measurement rate.
    pub rho: f64,
    /// Mean measurement interval, s.
    pub sample_dt_s: f64,
    /// Correlation time −Δt/ln ρ, s (0 when ρ ≤ 0).
    pub correlation_time_s: f64,
}

/// The per-axis residual processes as the model's seeded Gauss–Markov disturbance. An axis whose
/// residual shows no positive correlation becomes white at the measurement rate (τ_c = Δt/10).
pub fn gauss_markov(d: &[AxisDisturbance; 3]) -> swarmgear_model::drone::GaussMarkovParams {
    swarmgear_model::drone::GaussMarkovParams {
        sigma_m: d.map(|a| a.sigma_m),
        correlation_time_s: d.map(|a| {
            if a.correlation_time_s > 0.0 { a.correlation_time_s } else { (a.sample_dt_s / 10.0).max(1e-6) }
        }),
    }
}

/// The fit of one axis group.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroupFit {
    /// Axes (0 x, 1 y, 2 z).
    pub axes: Vec<usize>,
    /// The fitted axis model (limits fitted or fallbacks).
    pub axis: CascadeAxis,
    /// The six loop parameters with their uncertainty.
    pub estimates: Vec<ParamEstimate>,
    /// Velocity-reference limit.
    pub v_max: LimitEstimate,
    /// Acceleration-command limit (horizontally g·tan(tilt)).
    pub a_max: LimitEstimate,
    /// RMS error per axis of the group, m.
    pub rms_m: f64,
    /// Levenberg–Marquardt iterations and residual evaluations.
    pub iterations: u64,
    /// Residual evaluations (simulations of every log of the fit, this group's axes).
    pub evaluations: u64,
    /// Whether a search stopped on its budget.
    pub budget_exhausted: bool,
}

/// A fitted cascaded model and how well it explains its logs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CascadeFit {
    /// The model; `noise_std` is the residual per-axis RMS.
    pub params: CascadeParams,
    /// Per group.
    pub groups: Vec<GroupFit>,
    /// Residual disturbance per axis.
    pub disturbance: [AxisDisturbance; 3],
    /// RMS 3-D error, m.
    pub rms_m: f64,
    /// Per axis, m.
    pub rms_axis_m: [f64; 3],
    /// The naive model on the same samples.
    pub naive: NaiveFit,
    /// `rms_m / naive.rms_m`.
    pub ratio_to_naive: f64,
    /// `rms_m / naive.best_delay_rms_m`.
    pub ratio_to_best_delay_naive: f64,
    /// Measurements scored.
    pub samples: usize,
    /// Steady flight used, s (sum over logs).
    pub duration_s: f64,
}
