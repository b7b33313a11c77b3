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

mod settings;

use rayon::prelude::*;
use swarmgear_model::Vec3;
use swarmgear_model::drone::{DroneFleet, DroneParams};

use super::segment::{Segment, segment_steady};
use super::{CalibrationError, DroneLog, check_setting, nelder_mead};
use crate::run_control::CancelToken;
pub use settings::{DroneCalibration, DroneFit, DroneFitSettings, LimitEstimate, NaiveFit, NamedDroneFit};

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
mod tests;
