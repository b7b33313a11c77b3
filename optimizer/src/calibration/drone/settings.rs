//! The drone fit's settings and what it reports (fitted model, limit estimates, the naive baseline,
//! per-drone and pooled calibrations): plain data, apart from the fit itself (split out of
//! `drone.rs`).

use swarmgear_model::drone::DroneParams;

use crate::calibration::segment::{Segment, SegmentSettings};
use crate::calibration::{CalibrationError, check_setting};

/// How drone models are fitted (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DroneFitSettings {
    /// Steady-segment detection.
    pub segment: SegmentSettings,
    /// Simulation grid step, s (> 0, ≤ 0.05). Default 0.005.
    pub sim_dt: f64,
    /// Start of each segment not scored, s (≥ 0). Default 2.0.
    pub warmup_s: f64,
    /// Starting point of the search (ω_d, ζ_d, τ) and the limits used where the data do not
    /// constrain them (raised to the peak demand). Default ω 4 rad/s, ζ 0.7, τ 0.05 s, v_max 1 m/s,
    /// a_max 4 m/s², no noise, 1 substep.
    pub initial: DroneParams,
    /// Largest latency searched, s (> 0). Default 0.5.
    pub max_latency_s: f64,
    /// Largest setpoint clock offset searched, s (in [0, 5]; the offset is searched in
    /// [−max_clock_offset_s, 0]). Default 0: the fit stays causal, so the fitted model is exactly
    /// what the simulator runs. On the SwarmTouch flights a free offset does not settle at a clock
    /// error but runs to its bound, trading bandwidth for look-ahead (see the module docs).
    pub max_clock_offset_s: f64,
    /// Try to fit v_max and a_max. Default true.
    pub fit_limits: bool,
    /// Also fit the setpoint-velocity feed-forward gain k ∈ [0, 2] (outside SPEC §4). Default false:
    /// k is held at `initial.velocity_feedforward` (0 by default, SPEC §4's model).
    #[serde(default)]
    pub fit_velocity_feedforward: bool,
    /// Relative RMS improvement a limit must bring to count as constrained by the data. Default 0.01.
    pub limit_min_improvement: f64,
    /// Absolute RMS improvement a limit must also bring, m (≥ 0); keeps numerical noise of a
    /// near-perfect fit from posing as a limit. Default 0.0005.
    pub limit_min_improvement_m: f64,
    /// Nelder–Mead iterations per search (≥ 10). Default 300.
    pub max_iters: u64,
    /// Largest clock offset tried for the best-offset naive model, s (≥ 0). Default 1.0.
    pub naive_max_delay_s: f64,
    /// Clock-offset grid step for the best-offset naive model, s (> 0). Default 0.005.
    pub naive_delay_step_s: f64,
}

/// A fitted speed or acceleration limit, or why there is none.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum LimitEstimate {
    /// The data constrain the limit; its value (m/s or m/s²).
    Fitted { value: f64 },
    /// The data do not constrain it: the linear model never needs more than `peak_demand`, so the
    /// limit is at least that (or has no visible effect).
    NotConstrained { peak_demand: f64 },
}

/// The naive model's error: "the drone is at its setpoint".
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NaiveFit {
    /// RMS 3-D position error at the log's own timestamps (no clock offset), m: the baseline.
    pub rms_m: f64,
    /// The clock offset that minimises the naive RMS on the scored data itself, s.
    pub best_delay_s: f64,
    /// RMS 3-D position error at that offset, m (the stricter baseline).
    pub best_delay_rms_m: f64,
}

/// One fitted drone model (per drone or pooled) and how well it explains its logs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DroneFit {
    /// The fitted model; `noise_std` is the residual per-axis RMS (what the model leaves
    /// unexplained), the limits are fitted or fallbacks (see `v_max`, `a_max`).
    pub params: DroneParams,
    /// Setpoint clock offset, s (≤ 0): the part of the fitted delay below zero, which belongs to
    /// the logs' clocks rather than the drone (see the module docs). Total delay = latency + this.
    pub clock_offset_s: f64,
    /// RMS 3-D position error of the fitted model, m.
    pub rms_m: f64,
    /// RMS error per axis (x, y, z), m.
    pub rms_axis_m: [f64; 3],
    /// RMS error of the linear model (limits off), m.
    pub linear_rms_m: f64,
    /// The naive model on the same samples.
    pub naive: NaiveFit,
    /// `rms_m / naive.rms_m` (against the naive model without clock offset).
    pub ratio_to_naive: f64,
    /// `rms_m / naive.best_delay_rms_m` (against the naive model at its best clock offset).
    pub ratio_to_best_delay_naive: f64,
    /// Speed limit estimate.
    pub v_max: LimitEstimate,
    /// Acceleration limit estimate.
    pub a_max: LimitEstimate,
    /// Measurements scored.
    pub samples: usize,
    /// Steady flight used, s (sum over logs).
    pub duration_s: f64,
    /// Nelder–Mead iterations used (all searches).
    pub iterations: u64,
    /// Cost evaluations (simulations of every log of the fit) used, all searches.
    pub evaluations: u64,
    /// Whether a final search (the restart, or the limits search) stopped on `max_iters` rather
    /// than converging (the first, coarse search is always restarted, so its limit does not count).
    pub budget_exhausted: bool,
}

/// A fit with the name of its log (`flight/drone`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NamedDroneFit {
    /// `flight/drone`.
    pub name: String,
    /// The steady segment used.
    pub segment: Segment,
    /// The fit.
    pub fit: DroneFit,
}

/// Everything a drone calibration reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DroneCalibration {
    /// One fit per log.
    pub per_drone: Vec<NamedDroneFit>,
    /// One fit over all logs: the model to use.
    pub pooled: DroneFit,
    /// Leave-one-flight-out validation, when asked for and there are ≥ 2 flights.
    pub cross_validation: Option<crate::calibration::CrossValidation>,
}

impl Default for DroneFitSettings {
    fn default() -> Self {
        Self {
            segment: SegmentSettings::default(),
            sim_dt: 0.005,
            warmup_s: 2.0,
            initial: DroneParams {
                omega: 4.0,
                zeta: 0.7,
                latency: 0.05,
                v_max: 1.0,
                a_max: 4.0,
                noise_std: 0.0,
                substeps: 1,
                velocity_feedforward: 0.0,
            },
            max_latency_s: 0.5,
            max_clock_offset_s: 0.0,
            fit_limits: true,
            fit_velocity_feedforward: false,
            limit_min_improvement: 0.01,
            limit_min_improvement_m: 0.0005,
            max_iters: 300,
            naive_max_delay_s: 1.0,
            naive_delay_step_s: 0.005,
        }
    }
}

impl DroneFitSettings {
    /// Check every field.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        self.segment.validate()?;
        self.initial.validate().map_err(|e| CalibrationError::Simulation(format!("initial model: {e}")))?;
        check_setting("sim_dt", self.sim_dt, self.sim_dt > 0.0 && self.sim_dt <= 0.05, "in (0, 0.05]")?;
        check_setting("warmup_s", self.warmup_s, self.warmup_s >= 0.0, ">= 0")?;
        check_setting("max_latency_s", self.max_latency_s, self.max_latency_s > 0.0, "> 0")?;
        check_setting(
            "max_clock_offset_s",
            self.max_clock_offset_s,
            (0.0..=5.0).contains(&self.max_clock_offset_s),
            "in [0, 5]",
        )?;
        check_setting(
            "initial.latency",
            self.initial.latency,
            self.initial.latency <= self.max_latency_s,
            "<= max_latency_s",
        )?;
        check_setting(
            "limit_min_improvement",
            self.limit_min_improvement,
            (0.0..1.0).contains(&self.limit_min_improvement),
            "in [0, 1)",
        )?;
        check_setting(
            "limit_min_improvement_m",
            self.limit_min_improvement_m,
            self.limit_min_improvement_m >= 0.0,
            ">= 0",
        )?;
        check_setting("max_iters", self.max_iters as f64, self.max_iters >= 10, ">= 10")?;
        check_setting("naive_max_delay_s", self.naive_max_delay_s, self.naive_max_delay_s >= 0.0, ">= 0")?;
        check_setting("naive_delay_step_s", self.naive_delay_step_s, self.naive_delay_step_s > 0.0, "> 0")?;
        Ok(())
    }
}
