//! Identification of the follower-drone tracking model (SPEC §4) from setpoint and position logs.
//!
//! # Method (output error)
//!
//! Each log is cut to its steady segment ([`super::segment`]). The model — [`DroneFleet`] itself, so
//! the fit is of exactly the simulator the tuner runs — is started at rest at the first measured
//! position of the segment and driven by the logged setpoints, held between samples (zero-order
//! hold), on a grid of `sim_dt`. The setpoint pushed for a grid step is the one in force at the
//! step's midpoint, so the grid adds no mean delay of its own. The simulated position, interpolated
//! to each measurement time after the first `warmup_s` (where the unknown initial velocity and the
//! latency buffer still matter), is compared with the measurement; the cost is the RMS 3-D position
//! error, pooled over all logs of the fit. The simulation runs free over the whole segment: it is
//! never reset to the measurements, so the score is a prediction, not a one-step fit.
//!
//! # Delay: latency and setpoint clock offset
//!
//! The only delay the data identify is the total one, d, between a setpoint's logged time and the
//! drone's reaction to it. A drone's latency τ cannot be negative, but the logs' clocks can be off:
//! a setpoint logged after it was sent makes the drone seem to react before its logged time. The
//! search therefore runs over d ∈ [−`max_clock_offset_s`, `max_latency_s`] and splits it as
//! τ = max(d, 0) (a property of the drone, it goes into the model) and a setpoint clock offset
//! c = min(d, 0) (a property of the log, reported beside the model and applied when the same
//! logging pipeline is predicted, never put into the simulator). A negative c is realised by
//! comparing each measurement at t with the simulation at t − c.
//!
//! The offset is off by default (`max_clock_offset_s` = 0). On the SwarmTouch flights it does not
//! settle at a plausible clock error: with a bound of 0.3 s the pooled fit sits on the bound with
//! ω_d ≈ 1.7 rad/s, with 1 s at c ≈ −0.83 s and ω_d ≈ 1.0 rad/s — a slower, look-ahead smoother of the
//! setpoints that predicts better but is no drone model. The data's real structure is per axis
//! (y lags its setpoint about 0.2 s more than x in every log), which SPEC §4's one ω_d, ζ_d cannot
//! express.
//!
//! Nelder–Mead (argmin) minimises the cost over (ln ω_d, ln ζ_d, d) with the limits off, restarting
//! once from its best point. With `fit_velocity_feedforward` the search also runs over the model's
//! setpoint-velocity feed-forward gain k ∈ [0, 2] (outside SPEC §4, see
//! `swarmgear_model::drone`), from two starts (the initial k and full feed-forward, k = 1; the
//! better wins), still through [`DroneFleet`] itself. The limits are then tried: a second search over all five parameters
//! starts with v_max and a_max just below the peak speed and acceleration the linear fit demands. A
//! limit is reported as fitted only if the five-parameter fit lowers the RMS by at least
//! `limit_min_improvement` (relative) and `limit_min_improvement_m` (absolute), and the limit is
//! below the linear fit's peak demand (it saturates somewhere); otherwise the data do not constrain
//! it, the report says so with the peak demand (a lower bound for the limit), and the model gets the
//! larger of that peak and the prior.
//!
//! # Feed-forward: why it is an option
//!
//! SPEC §4's loop follows a setpoint ramp at speed v a fixed (2ζ_d/ω_d + τ)·v behind, the same lag
//! with which it follows fast moves. The SwarmTouch Crazyflies follow the formation's slow drift
//! with far less lag than their quick moves; the SPEC fit compromises and leaves a residual that
//! grows with the drift speed (held-out ratios 0.55–0.67 to the naive model). The gain k makes the
//! ramp lag 2ζ_d(1 − k)/ω_d + τ independent of the fast-move dynamics. Off by default: the default
//! model stays SPEC §4's fit. The model's u̇ is the delayed command's change over one period, so a
//! setpoint jump is fed forward over one grid step: on a coarser grid it arrives half a step later
//! and the fit takes that out of τ (synthetic logs flown on 1 ms and fitted on the default 5 ms grid
//! give τ 2 ms short, ω_d, ζ_d and k within 1 %).
//!
//! # Baseline
//!
//! The naive model "the drone is at its setpoint" is scored on the same samples at the log's own
//! timestamps (no clock offset): that is the baseline of the ratios. As a stricter second baseline
//! the same model is also scored with the setpoint track shifted by the delay (searched on a grid)
//! that minimises its RMS — a delay that the naive model can only get from the data it is scored on.
//!
//! ## References
//! - L. Ljung, *System Identification: Theory for the User*, 2nd ed. (1999), §7.3 (output-error
//!   methods).
//! - J. A. Nelder, R. Mead, "A simplex method for function minimization", Computer Journal 7 (1965).

use rayon::prelude::*;
use swarmgear_model::Vec3;
use swarmgear_model::drone::{DroneFleet, DroneParams};

use super::segment::{Segment, SegmentSettings, segment_steady};
use super::{CalibrationError, DroneLog, check_setting, nelder_mead};
use crate::run_control::CancelToken;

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
    pub cross_validation: Option<super::CrossValidation>,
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

/// Fit one model to all `logs` together (one log: a per-drone fit).
pub fn fit_drones(logs: &[DroneLog], settings: &DroneFitSettings) -> Result<DroneFit, CalibrationError> {
    let prepared = prepare(logs, settings)?;
    fit_prepared(&prepared, settings, None)
}

/// RMS 3-D position error of `params` (with setpoint clock offset `clock_offset_s` ≤ 0) on the
/// steady segment of `log` (after the warm-up), m.
pub fn simulate_rms(
    log: &DroneLog,
    params: &DroneParams,
    clock_offset_s: f64,
    settings: &DroneFitSettings,
) -> Result<f64, CalibrationError> {
    settings.validate()?;
    params.validate().map_err(|e| CalibrationError::Simulation(e.to_string()))?;
    check_setting(
        "clock_offset_s",
        clock_offset_s,
        (-settings.max_clock_offset_s..=0.0).contains(&clock_offset_s),
        "in [-max_clock_offset_s, 0]",
    )?;
    let p = Prepared::new(log, settings)?;
    let s = p
        .simulate(params, -clock_offset_s)
        .ok_or_else(|| CalibrationError::Simulation(format!("{}: model rejected", p.name)))?;
    Ok(s.rms())
}

/// The naive model's error on `logs` pooled (best clock offset shared by all logs).
pub fn naive_error(logs: &[DroneLog], settings: &DroneFitSettings) -> Result<NaiveFit, CalibrationError> {
    let prepared = prepare(logs, settings)?;
    Ok(naive_prepared(&prepared, settings))
}

/// Per-drone fits, the pooled fit and (when `with_cross_validation` and ≥ 2 flights) the
/// leave-one-flight-out validation.
pub fn calibrate_drones(
    logs: &[DroneLog],
    settings: &DroneFitSettings,
    with_cross_validation: bool,
) -> Result<DroneCalibration, CalibrationError> {
    let prepared = prepare(logs, settings)?;
    let per_drone = prepared
        .par_iter()
        .map(|p| {
            let fit = fit_prepared(std::slice::from_ref(p), settings, None)?;
            Ok(NamedDroneFit { name: p.name.clone(), segment: p.segment, fit })
        })
        .collect::<Result<Vec<_>, CalibrationError>>()?;
    let pooled = fit_prepared(&prepared, settings, None)?;
    let flights = super::holdout::flight_names(&prepared).len();
    let cross_validation = if with_cross_validation && flights >= 2 {
        Some(super::holdout::cross_validate_prepared(&prepared, settings)?)
    } else {
        None
    };
    Ok(DroneCalibration { per_drone, pooled, cross_validation })
}

/// A log ready for repeated simulation: grid setpoints and the scored measurements.
#[derive(Debug, Clone)]
pub(super) struct Prepared {
    pub(super) name: String,
    pub(super) flight: String,
    pub(super) drone: String,
    pub(super) segment: Segment,
    dt: f64,
    pub(super) start: Vec3,
    /// Setpoint pushed at each grid step (the grid runs `max_clock_offset_s` past the segment so
    /// that a shifted measurement time still falls on it).
    cmd: Vec<Vec3>,
    /// Scored measurements: time since the segment start, s, and position.
    pub(super) obs: Vec<(f64, [f64; 3])>,
    /// Setpoint track (for the naive model) and scored measurement times.
    pub(super) setpoints: super::Track,
    obs_t: Vec<f64>,
}

/// Sums of one simulation.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SimSums {
    sse: f64,
    pub(super) sse_axis: [f64; 3],
    pub(super) n: usize,
    peak_speed: f64,
    peak_accel: f64,
}

/// Validate the settings and prepare every log.
pub(super) fn prepare(
    logs: &[DroneLog],
    settings: &DroneFitSettings,
) -> Result<Vec<Prepared>, CalibrationError> {
    settings.validate()?;
    if logs.is_empty() {
        return Err(CalibrationError::NoLogs { what: "drone" });
    }
    logs.iter().map(|l| Prepared::new(l, settings)).collect()
}

impl Prepared {
    fn new(log: &DroneLog, settings: &DroneFitSettings) -> Result<Self, CalibrationError> {
        let segment = segment_steady(log, &settings.segment)?;
        let h = settings.sim_dt;
        let t0 = segment.t_start;
        let steps = ((segment.t_end - t0 + settings.max_clock_offset_s) / h).floor() as usize + 1;
        let sp = &log.setpoints;
        let cmd = (0..steps)
            .map(|j| {
                let p = sp.p[sp.index_at(t0 + (j as f64 + 0.5) * h)];
                Vec3::new(p[0], p[1], p[2])
            })
            .collect();
        let pos = &log.positions;
        let mut obs = Vec::new();
        let mut obs_t = Vec::new();
        for (&t, &p) in pos.t.iter().zip(&pos.p) {
            if t < t0 + settings.warmup_s || t > segment.t_end {
                continue;
            }
            obs.push((t - t0, p));
            obs_t.push(t);
        }
        if obs.len() < 10 {
            return Err(CalibrationError::TooFewSamples {
                what: format!("{} scored positions", log.name()),
                got: obs.len(),
                need: 10,
            });
        }
        let s = pos.lerp_at(t0);
        Ok(Self {
            name: log.name(),
            flight: log.flight.clone(),
            drone: log.drone.clone(),
            segment,
            dt: h,
            start: Vec3::new(s[0], s[1], s[2]),
            cmd,
            obs,
            setpoints: sp.clone(),
            obs_t,
        })
    }

    /// Simulate `params` over the segment, comparing the measurement at t with the simulation at
    /// t + `lead` (lead = −clock offset ≥ 0); `None` if the model rejects the parameters.
    pub(super) fn simulate(&self, params: &DroneParams, lead: f64) -> Option<SimSums> {
        let mut fleet = DroneFleet::new(params, self.dt, &[self.start]).ok()?;
        let mut sums = SimSums::default();
        let mut prev_v = Vec3::zeros();
        // Position at the previous grid point (the start is at rest).
        let mut prev = self.start;
        let mut k = 0;
        let inv_h = 1.0 / self.dt;
        let last = self.cmd.len() - 1;
        for (j, c) in self.cmd.iter().enumerate() {
            fleet.step(std::slice::from_ref(c)).ok()?;
            let v = fleet.velocity(0);
            let cur = fleet.position(0);
            sums.peak_speed = sums.peak_speed.max(v.norm());
            sums.peak_accel = sums.peak_accel.max((v - prev_v).norm() * inv_h);
            // Measurements whose (shifted) time falls in this step's interval [j h, (j + 1) h].
            while let Some(&(tr, m)) = self.obs.get(k) {
                let x = (tr + lead) * inv_h;
                let oj = (x.floor() as usize).min(last);
                if oj != j {
                    break;
                }
                let f = x - j as f64;
                let mut e2 = 0.0;
                for ax in 0..3 {
                    let e = prev[ax] + f * (cur[ax] - prev[ax]) - m[ax];
                    sums.sse_axis[ax] += e * e;
                    e2 += e * e;
                }
                sums.sse += e2;
                sums.n += 1;
                k += 1;
            }
            prev = cur;
            prev_v = v;
        }
        Some(sums)
    }

    /// Naive squared-error sum at clock offset `delay`: each measurement against the setpoint in
    /// force at t − delay.
    fn naive_sse(&self, delay: f64) -> f64 {
        self.obs
            .iter()
            .zip(&self.obs_t)
            .map(|(&(_, m), &t)| {
                let s = self.setpoints.p[self.setpoints.index_at(t - delay)];
                (0..3).map(|a| (s[a] - m[a]).powi(2)).sum::<f64>()
            })
            .sum()
    }
}

impl SimSums {
    pub(super) fn add(mut self, o: SimSums) -> SimSums {
        self.sse += o.sse;
        for a in 0..3 {
            self.sse_axis[a] += o.sse_axis[a];
        }
        self.n += o.n;
        self.peak_speed = self.peak_speed.max(o.peak_speed);
        self.peak_accel = self.peak_accel.max(o.peak_accel);
        self
    }

    pub(super) fn rms(&self) -> f64 {
        (self.sse / self.n.max(1) as f64).sqrt()
    }
}

/// Pooled simulation of all logs; `None` if the model rejects the parameters. The logs run in
/// parallel but are summed in order, so the result does not depend on the thread count (a server
/// and an in-process fit agree to the last bit).
pub(super) fn simulate_all(logs: &[Prepared], params: &DroneParams, lead: f64) -> Option<SimSums> {
    if let [one] = logs {
        return one.simulate(params, lead);
    }
    let sums: Vec<SimSums> = logs.par_iter().map(|l| l.simulate(params, lead)).collect::<Option<_>>()?;
    Some(sums.into_iter().fold(SimSums::default(), SimSums::add))
}

/// The lag behind a setpoint ramp per m/s of its speed, s: 2ζ_d(1 − k)/ω_d + τ (SPEC §4's loop
/// has k = 0). The zero-order hold of the setpoints adds half their period on top.
pub fn ramp_lag_s(params: &DroneParams) -> f64 {
    2.0 * params.zeta * (1.0 - params.velocity_feedforward) / params.omega + params.latency
}

/// Decode a search vector [ln ω, ln ζ, d, (k), (ln v_max, ln a_max)] into the model and the lead
/// (−clock offset): 3 entries SPEC §4, 4 with the feed-forward gain k, 5 or 6 with the limits;
/// `None` outside the search box.
pub(super) fn decode(
    x: &[f64],
    base: &DroneParams,
    settings: &DroneFitSettings,
) -> Option<(DroneParams, f64)> {
    let (omega, zeta, delay) = (x[0].exp(), x[1].exp(), x[2]);
    let ok = (0.1..=100.0).contains(&omega)
        && (0.01..=10.0).contains(&zeta)
        && (-settings.max_clock_offset_s..=settings.max_latency_s).contains(&delay);
    if !ok {
        return None;
    }
    let mut p = DroneParams { omega, zeta, latency: delay.max(0.0), noise_std: 0.0, ..*base };
    let core = if x.len() == 4 || x.len() == 6 {
        p.velocity_feedforward = x[3];
        if !(0.0..=2.0).contains(&x[3]) {
            return None;
        }
        4
    } else {
        3
    };
    if x.len() == core + 2 {
        p.v_max = x[core].exp();
        p.a_max = x[core + 1].exp();
        if !(p.v_max > 1e-3 && p.a_max > 1e-3 && p.v_max.is_finite() && p.a_max.is_finite()) {
            return None;
        }
    }
    Some((p, (-delay).max(0.0)))
}

/// Fit one model to `logs`; stops with [`CalibrationError::Cancelled`] when `cancel` fires.
pub(super) fn fit_prepared(
    logs: &[Prepared],
    settings: &DroneFitSettings,
    cancel: Option<&CancelToken>,
) -> Result<DroneFit, CalibrationError> {
    let init = settings.initial;
    // Limits far above anything a flight demands: the linear model.
    let unlimited = DroneParams { v_max: 1e6, a_max: 1e9, ..init };
    let evaluations = std::cell::Cell::new(0_u64);
    let cost = |x: &[f64]| {
        evaluations.set(evaluations.get() + 1);
        decode(x, &unlimited, settings)
            .and_then(|(p, lead)| simulate_all(logs, &p, lead))
            .map_or(f64::INFINITY, |s| s.rms())
    };
    let (mut iterations, mut budget_exhausted) = (0, false);
    let mut x0 = vec![init.omega.ln(), init.zeta.ln(), init.latency];
    let (mut coarse, mut fine) = (vec![0.3, 0.3, 0.03], vec![0.05, 0.05, 0.005]);
    // Feed-forward: the gain joins the search, from the initial gain and from k = 1 (a fit started
    // at SPEC §4's k = 0 can stall on the bound).
    let mut starts = vec![init.velocity_feedforward];
    if settings.fit_velocity_feedforward {
        x0.push(init.velocity_feedforward);
        coarse.push(0.2);
        fine.push(0.05);
        if init.velocity_feedforward != 1.0 {
            starts.push(1.0);
        }
    }
    let mut best: Option<(Vec<f64>, f64)> = None;
    for k in starts {
        if settings.fit_velocity_feedforward {
            x0[3] = k;
        }
        let (x, _, it) = nelder_mead(cost, &x0, &coarse, settings.max_iters, cancel)?;
        iterations += it;
        let (x, c, it) = nelder_mead(cost, &x, &fine, settings.max_iters, cancel)?;
        iterations += it;
        budget_exhausted |= it >= settings.max_iters;
        if best.as_ref().is_none_or(|b| c < b.1) {
            best = Some((x, c));
        }
    }
    let (x, _) = best.ok_or_else(|| CalibrationError::Optimiser("no start".into()))?;
    let (linear, lin_lead) = decode(&x, &unlimited, settings)
        .ok_or_else(|| CalibrationError::Optimiser("linear fit left the search box".into()))?;
    let lin = simulate_all(logs, &linear, lin_lead)
        .ok_or_else(|| CalibrationError::Simulation("linear fit".into()))?;
    let linear_rms = lin.rms();

    let mut v_max = LimitEstimate::NotConstrained { peak_demand: lin.peak_speed };
    let mut a_max = LimitEstimate::NotConstrained { peak_demand: lin.peak_accel };
    let mut params = DroneParams {
        v_max: init.v_max.max(lin.peak_speed),
        a_max: init.a_max.max(lin.peak_accel),
        ..linear
    };
    let mut lead = lin_lead;
    if settings.fit_limits && lin.peak_speed > 0.0 && lin.peak_accel > 0.0 {
        let mut x5 = x.clone();
        x5.extend([(0.9 * lin.peak_speed).ln(), (0.9 * lin.peak_accel).ln()]);
        let mut steps = fine.clone();
        steps.extend([0.2, 0.2]);
        let (y, rms5, it) = nelder_mead(cost, &x5, &steps, settings.max_iters, cancel)?;
        iterations += it;
        budget_exhausted |= it >= settings.max_iters;
        if rms5 <= linear_rms * (1.0 - settings.limit_min_improvement)
            && rms5 <= linear_rms - settings.limit_min_improvement_m
            && let Some((p5, lead5)) = decode(&y, &unlimited, settings)
        {
            params = DroneParams {
                omega: p5.omega,
                zeta: p5.zeta,
                latency: p5.latency,
                velocity_feedforward: p5.velocity_feedforward,
                ..params
            };
            lead = lead5;
            if p5.v_max < lin.peak_speed {
                v_max = LimitEstimate::Fitted { value: p5.v_max };
                params.v_max = p5.v_max;
            }
            if p5.a_max < lin.peak_accel {
                a_max = LimitEstimate::Fitted { value: p5.a_max };
                params.a_max = p5.a_max;
            }
        }
    }
    let fin =
        simulate_all(logs, &params, lead).ok_or_else(|| CalibrationError::Simulation("final fit".into()))?;
    let n = fin.n.max(1) as f64;
    let rms_axis_m = fin.sse_axis.map(|s| (s / n).sqrt());
    params.noise_std = (fin.sse / (3.0 * n)).sqrt();
    let naive = naive_prepared(logs, settings);
    Ok(DroneFit {
        params,
        clock_offset_s: if lead > 0.0 { -lead } else { 0.0 },
        rms_m: fin.rms(),
        rms_axis_m,
        linear_rms_m: linear_rms,
        naive,
        ratio_to_naive: fin.rms() / naive.rms_m,
        ratio_to_best_delay_naive: fin.rms() / naive.best_delay_rms_m,
        v_max,
        a_max,
        samples: fin.n,
        duration_s: logs.iter().map(|l| l.segment.duration()).sum(),
        iterations,
        evaluations: evaluations.get(),
        budget_exhausted,
    })
}

/// The naive model on `logs` pooled: at no offset, and at the best offset shared by all logs.
pub(super) fn naive_prepared(logs: &[Prepared], settings: &DroneFitSettings) -> NaiveFit {
    let n: usize = logs.iter().map(|l| l.obs.len()).sum();
    let rms = |d: f64| (logs.iter().map(|l| l.naive_sse(d)).sum::<f64>() / n.max(1) as f64).sqrt();
    let steps = (settings.naive_max_delay_s / settings.naive_delay_step_s).floor() as usize;
    let (best_delay_s, best_delay_rms_m) = (0..=steps)
        .into_par_iter()
        .map(|k| {
            let d = k as f64 * settings.naive_delay_step_s;
            (d, rms(d))
        })
        .reduce(|| (0.0, f64::INFINITY), |a, b| if b.1 < a.1 || (b.1 == a.1 && b.0 < a.0) { b } else { a });
    NaiveFit { rms_m: rms(0.0), best_delay_s, best_delay_rms_m }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::Track;
    use crate::calibration::synthetic::{SyntheticDrone, linear_drone, synthetic_drone_log};

    fn truth() -> DroneParams {
        linear_drone(3.6, 0.62, 0.065)
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn synthetic_logs_recover_the_true_parameters() {
        let shape = SyntheticDrone { duration_s: 40.0, ..SyntheticDrone::default() };
        let logs: Vec<DroneLog> = (0..2)
            .map(|s| synthetic_drone_log(&truth(), &shape, "synthetic", &format!("d{s}"), s).unwrap())
            .collect();
        let fit = fit_drones(&logs, &DroneFitSettings::default()).unwrap();
        let p = fit.params;
        let t = truth();
        assert!(rel(p.omega, t.omega) < 0.02, "omega {} vs {}", p.omega, t.omega);
        assert!(rel(p.zeta, t.zeta) < 0.02, "zeta {} vs {}", p.zeta, t.zeta);
        assert!(rel(p.latency, t.latency) < 0.02, "latency {} vs {}", p.latency, t.latency);
        assert_eq!(fit.clock_offset_s, 0.0, "a positive delay is all latency");
        // Limits far above the flight's demands: reported as not constrained.
        assert!(matches!(fit.v_max, LimitEstimate::NotConstrained { .. }), "{:?}", fit.v_max);
        assert!(matches!(fit.a_max, LimitEstimate::NotConstrained { .. }), "{:?}", fit.a_max);
        assert!(fit.rms_m < 0.1 * fit.naive.rms_m, "{} vs naive {}", fit.rms_m, fit.naive.rms_m);
        assert!(fit.naive.best_delay_rms_m <= fit.naive.rms_m);
    }

    #[test]
    fn synthetic_feedforward_logs_recover_all_four_parameters() {
        // Limits far out of reach: fed forward, each setpoint jump is an acceleration impulse of
        // ω²·(2ζk/ω)·jump/T, which a 1 ms generator grid makes hundreds of m/s².
        let t = DroneParams { velocity_feedforward: 0.7, v_max: 1e3, a_max: 1e6, ..truth() };
        let shape = SyntheticDrone { duration_s: 40.0, ..SyntheticDrone::default() };
        let logs: Vec<DroneLog> =
            (0..2).map(|s| synthetic_drone_log(&t, &shape, &format!("f{s}"), "d", 40 + s).unwrap()).collect();
        // On the generator's own 1 ms grid the fit is of exactly the model that made the logs.
        let settings =
            DroneFitSettings { fit_velocity_feedforward: true, sim_dt: 0.001, ..DroneFitSettings::default() };
        let fit = fit_drones(&logs, &settings).unwrap();
        let p = fit.params;
        assert!(rel(p.omega, t.omega) < 0.02, "omega {} vs {}", p.omega, t.omega);
        assert!(rel(p.zeta, t.zeta) < 0.02, "zeta {} vs {}", p.zeta, t.zeta);
        assert!(rel(p.latency, t.latency) < 0.02, "latency {} vs {}", p.latency, t.latency);
        assert!(rel(p.velocity_feedforward, 0.7) < 0.02, "k {}", p.velocity_feedforward);
        assert!(rel(ramp_lag_s(&p), ramp_lag_s(&t)) < 0.02, "{p:?}");
        assert!(fit.rms_m < 0.1 * fit.naive.rms_m, "{} vs naive {}", fit.rms_m, fit.naive.rms_m);
        // On the default 5 ms grid the fed-forward impulse of a jump is held 5 ms instead of 1 ms,
        // i.e. arrives 2 ms later on average; the fit takes that out of τ, the rest stays put.
        let coarse = DroneFitSettings { sim_dt: 0.005, ..settings };
        let c = fit_drones(&logs, &coarse).unwrap().params;
        assert!(rel(c.omega, t.omega) < 0.02 && rel(c.zeta, t.zeta) < 0.02, "{c:?}");
        assert!(rel(c.velocity_feedforward, 0.7) < 0.02, "{c:?}");
        assert!((c.latency - (t.latency - 0.002)).abs() < 0.001, "{c:?}");
        // SPEC §4's model (k held at 0) cannot express the short ramp lag: it explains them worse.
        let spec_settings = DroneFitSettings { fit_velocity_feedforward: false, ..settings };
        let spec = fit_drones(&logs, &spec_settings).unwrap();
        assert_eq!(spec.params.velocity_feedforward, 0.0);
        assert!(fit.rms_m < 0.5 * spec.rms_m, "{} vs SPEC {}", fit.rms_m, spec.rms_m);
        // The held-out folds fit k too, and predict the other flight better than SPEC §4's folds.
        let cv = crate::calibration::cross_validate(&logs, &settings).unwrap();
        let cv_spec = crate::calibration::cross_validate(&logs, &spec_settings).unwrap();
        for (f, g) in cv.folds.iter().zip(&cv_spec.folds) {
            assert!(rel(f.params.velocity_feedforward, 0.7) < 0.02, "{f:?}");
            assert!(f.ratio < g.ratio, "{} vs {}", f.ratio, g.ratio);
        }
    }

    #[test]
    fn spec_logs_fit_no_feedforward() {
        // Logs of SPEC §4's model: the free gain stays at (or within noise of) 0 and the fit is the
        // SPEC fit's, no worse.
        let shape = SyntheticDrone { duration_s: 30.0, ..SyntheticDrone::default() };
        let log = synthetic_drone_log(&truth(), &shape, "f", "d", 5).unwrap();
        let spec_settings = DroneFitSettings { fit_limits: false, ..DroneFitSettings::default() };
        let settings = DroneFitSettings { fit_velocity_feedforward: true, ..spec_settings };
        let fit = fit_drones(std::slice::from_ref(&log), &settings).unwrap();
        let spec = fit_drones(std::slice::from_ref(&log), &spec_settings).unwrap();
        assert!(fit.params.velocity_feedforward < 0.01, "{:?}", fit.params);
        assert!(rel(fit.params.omega, 3.6) < 0.02 && rel(fit.params.zeta, 0.62) < 0.02, "{:?}", fit.params);
        assert!(fit.rms_m <= spec.rms_m * 1.0001, "{} vs SPEC {}", fit.rms_m, spec.rms_m);
        // Without the option the gain is held at the initial one: k = 0.3 fixed, not fitted.
        let fixed = DroneFitSettings {
            initial: DroneParams { velocity_feedforward: 0.3, ..spec_settings.initial },
            ..spec_settings
        };
        let held = fit_drones(std::slice::from_ref(&log), &fixed).unwrap();
        assert_eq!(held.params.velocity_feedforward, 0.3);
        assert!(held.rms_m > spec.rms_m);
    }

    #[test]
    fn late_setpoint_timestamps_are_recovered_as_a_clock_offset() {
        // Latency 0.02 s, setpoints logged 0.07 s after they were sent: total delay −0.05 s.
        let shape = SyntheticDrone { duration_s: 40.0, ..SyntheticDrone::default() };
        let t = DroneParams { latency: 0.02, ..truth() };
        let logs: Vec<DroneLog> = (0..2)
            .map(|s| {
                let mut log = synthetic_drone_log(&t, &shape, "synthetic", &format!("d{s}"), 10 + s).unwrap();
                log.setpoints.t.iter_mut().for_each(|x| *x += 0.07);
                log
            })
            .collect();
        let settings = DroneFitSettings { max_clock_offset_s: 0.3, ..DroneFitSettings::default() };
        let fit = fit_drones(&logs, &settings).unwrap();
        assert!(rel(fit.params.omega, t.omega) < 0.02, "{:?}", fit.params);
        assert!(rel(fit.params.zeta, t.zeta) < 0.02, "{:?}", fit.params);
        assert_eq!(fit.params.latency, 0.0);
        assert!(rel(fit.clock_offset_s, -0.05) < 0.02, "clock offset {}", fit.clock_offset_s);
        let rms = simulate_rms(&logs[0], &fit.params, fit.clock_offset_s, &settings).unwrap();
        assert!(rms < 0.1 * fit.naive.rms_m, "{rms}");
    }

    #[test]
    fn measurement_noise_shows_up_as_the_residual() {
        let shape = SyntheticDrone { duration_s: 30.0, ..SyntheticDrone::default() };
        let noisy = DroneParams { noise_std: 0.01, ..truth() };
        let log = synthetic_drone_log(&noisy, &shape, "synthetic", "n", 7).unwrap();
        let fit = fit_drones(&[log], &DroneFitSettings::default()).unwrap();
        assert!(rel(fit.params.noise_std, 0.01) < 0.05, "noise {}", fit.params.noise_std);
        assert!(
            rel(fit.params.omega, 3.6) < 0.03 && rel(fit.params.latency, 0.065) < 0.05,
            "{:?}",
            fit.params
        );
    }

    #[test]
    fn an_active_speed_limit_is_detected() {
        let shape = SyntheticDrone { duration_s: 40.0, amplitude_m: 1.5, ..SyntheticDrone::default() };
        let limited = DroneParams { v_max: 0.6, ..truth() };
        let log = synthetic_drone_log(&limited, &shape, "synthetic", "v", 3).unwrap();
        let fit = fit_drones(&[log], &DroneFitSettings::default()).unwrap();
        match fit.v_max {
            LimitEstimate::Fitted { value } => assert!(rel(value, 0.6) < 0.02, "v_max {value}"),
            other => panic!("speed limit not detected: {other:?}"),
        }
        assert!(rel(fit.params.omega, 3.6) < 0.02, "{:?}", fit.params);
    }

    #[test]
    fn naive_model_finds_the_clock_offset_of_a_delayed_copy() {
        // Positions are the setpoints 0.2 s late: the naive model with that offset is exact.
        let t: Vec<f64> = (0..3000).map(|i| i as f64 * 0.01).collect();
        let f = |t: f64| [0.5 * (0.7 * t).sin(), 0.3 * (0.4 * t).cos(), 1.0];
        let setpoints = Track { t: t.clone(), p: t.iter().map(|&s| f(s)).collect() };
        let positions = Track { t: t.clone(), p: t.iter().map(|&s| f(s - 0.2)).collect() };
        let log = DroneLog { flight: "f".into(), drone: "d".into(), setpoints, positions };
        let n = naive_error(&[log], &DroneFitSettings::default()).unwrap();
        // Setpoints every 0.01 s held: any offset in (0.19, 0.2] picks the same samples.
        assert!(n.best_delay_s > 0.19 && n.best_delay_s <= 0.2 + 1e-9 && n.best_delay_rms_m < 1e-9, "{n:?}");
        assert!(n.rms_m > 0.05, "no offset: {n:?}");
    }

    #[test]
    fn bad_input_is_rejected() {
        let s = DroneFitSettings::default();
        assert!(matches!(fit_drones(&[], &s), Err(CalibrationError::NoLogs { .. })));
        let bad = DroneFitSettings { sim_dt: 0.0, ..s };
        assert!(matches!(bad.validate(), Err(CalibrationError::InvalidSetting { field: "sim_dt", .. })));
        let bad = DroneFitSettings { limit_min_improvement: f64::NAN, ..s };
        assert!(bad.validate().is_err());
        let bad = DroneFitSettings { max_clock_offset_s: -0.1, ..s };
        assert!(matches!(
            bad.validate(),
            Err(CalibrationError::InvalidSetting { field: "max_clock_offset_s", .. })
        ));
        let shape = SyntheticDrone { duration_s: 20.0, ..SyntheticDrone::default() };
        let mut log = synthetic_drone_log(&truth(), &shape, "f", "d", 1).unwrap();
        assert!(matches!(
            simulate_rms(&log, &truth(), 0.1, &s),
            Err(CalibrationError::InvalidSetting { field: "clock_offset_s", .. })
        ));
        let mut repeated = log.clone();
        repeated.positions.t[10] = repeated.positions.t[9];
        assert!(matches!(fit_drones(&[repeated], &s), Err(CalibrationError::NonMonotonic { index: 10, .. })));
        log.positions.t.iter_mut().for_each(|t| *t += 100.0);
        assert!(matches!(fit_drones(&[log], &s), Err(CalibrationError::NoOverlap { .. })));
    }
}
