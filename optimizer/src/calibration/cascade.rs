//! Identification of the cascaded follower model ([`swarmgear_model::drone::cascade`]) from
//! setpoint and position logs, by Levenberg–Marquardt on the output error.
//!
//! # Method
//!
//! The same steady segments, warm-up and simulation grid as the SPEC §4 fit ([`super::drone`]).
//! Per axis the model is linear between limits, so each axis (or the tied x/y pair) is fitted on
//! its own: far fewer parameters per search and no cross-talk between z's thrust loop and the
//! horizontal attitude loop. The input over each grid step is the logged setpoint's average over
//! the step delayed by τ (exactly computed from the zero-order-hold track, so the cost is
//! continuous in τ), and the setpoint velocity spreads each logged setpoint change evenly over the
//! nominal setpoint period after it (the log's median interval), averaged alike — on a regular
//! stream exactly what [`swarmgear_model::drone::CascadeFleet`] feeds forward at its period. (A
//! difference quotient held until the next sample would not integrate to the setpoint's change on
//! an irregular stream: on the SwarmTouch logs that alone made the fit several times worse.)
//! Each step is advanced with [`AxisStep`], the simulator's own exact update.
//!
//! The residuals are the simulated minus the measured positions at the scored measurement times
//! (the simulation runs free over the segment). Levenberg–Marquardt with forward-difference
//! Jacobians ([`super::lm`]) minimises their squares over a physical box.
//!
//! # Identifiability
//!
//! A parameter is reported `identified` when it is off its bounds and its standard error is below
//! half its value. The standard error is the Gauss–Newton one, σ²(JᵀJ)⁻¹, inflated by
//! (1 + ρ)/(1 − ρ) for the residuals' lag-one autocorrelation ρ (correlated residuals carry fewer
//! independent samples than their count). Limits are fitted only where they improve the fit
//! (the same rule as the SPEC §4 fit); otherwise they are reported as not constrained with the
//! linear fit's peak demand.
//!
//! ## References
//! - L. Ljung, *System Identification: Theory for the User*, 2nd ed. (1999), §7.3, §9.
//! - D. W. Marquardt, J. SIAM 11 (1963).

mod settings;

use faer::Side;
use faer::linalg::solvers::DenseSolveCore;
use rayon::prelude::*;
use swarmgear_model::drone::{AxisState, AxisStep, CascadeAxis, CascadeParams};

use super::drone::{DroneFitSettings, LimitEstimate, Prepared, naive_prepared, prepare};
use super::lm::levenberg_marquardt;
use super::{CalibrationError, DroneLog};
use crate::run_control::CancelToken;
pub use settings::{
    AxisDisturbance, AxisTying, CascadeFit, CascadeFitSettings, GroupFit, Identification, ParamEstimate,
    gauss_markov,
};

/// A log ready for the per-axis simulation.
#[derive(Debug, Clone)]
pub(super) struct AxisLog {
    pub(super) prepared: Prepared,
    t0: f64,
    h: f64,
    steps: usize,
    /// Setpoint sample times, values and changes (p_i − p_{i−1}; 0 for the first).
    ts: Vec<f64>,
    sp: Vec<[f64; 3]>,
    jump: Vec<[f64; 3]>,
    /// The nominal setpoint period (median interval), s: each change is spread over one.
    period: f64,
    /// ∫ of the held setpoint from ts[0] to ts[i].
    cum_sp: Vec<[f64; 3]>,
}

/// Sums and peaks of one axis simulation.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct AxisRun {
    pub(super) peak_v_ref: f64,
    pub(super) peak_a_c: f64,
}

impl AxisLog {
    pub(super) fn new(prepared: Prepared, log: &DroneLog, settings: &DroneFitSettings) -> Self {
        let t0 = prepared.segment.t_start;
        let h = settings.sim_dt;
        let last_obs = prepared.obs.last().map_or(0.0, |o| o.0);
        let steps = (last_obs / h).floor() as usize + 2;
        let sp = &log.setpoints;
        let ts = sp.t.clone();
        let mut jump = vec![[0.0; 3]; ts.len()];
        let mut cum_sp = vec![[0.0; 3]; ts.len()];
        for i in 1..ts.len() {
            let dt = ts[i] - ts[i - 1];
            jump[i] = std::array::from_fn(|a| sp.p[i][a] - sp.p[i - 1][a]);
            cum_sp[i] = std::array::from_fn(|a| cum_sp[i - 1][a] + sp.p[i - 1][a] * dt);
        }
        let mut gaps: Vec<f64> = ts.windows(2).map(|w| w[1] - w[0]).collect();
        gaps.sort_by(f64::total_cmp);
        let period = gaps.get(gaps.len() / 2).copied().unwrap_or(h).max(h);
        Self { prepared, t0, h, steps, ts, sp: sp.p.clone(), jump, period, cum_sp }
    }

    /// Held inputs (u, w) of axis `ax` on every grid step for latency `tau`: the averages over
    /// [t0 + jh − τ, t0 + (j + 1)h − τ] of the held setpoint and of the setpoint velocity, each
    /// change spread evenly over the nominal period after it (so w integrates to the setpoint's
    /// change however irregular the stream; on a regular stream it is the fleet's (u_k − u_{k−1})/T).
    fn inputs(&self, ax: usize, tau: f64) -> Vec<(f64, f64)> {
        let mut out = Vec::with_capacity(self.steps);
        let mut k = 0;
        let integral = |t: f64, k: &mut usize| -> (f64, f64) {
            let ts = &self.ts;
            if t <= ts[0] {
                return (self.sp[0][ax] * (t - ts[0]), 0.0);
            }
            while *k + 1 < ts.len() && ts[*k + 1] <= t {
                *k += 1;
            }
            let d = t - ts[*k];
            // ∫w = Σ_i jump_i · min(1, (t − t_i)/T): the full changes minus the unfinished spreads.
            let mut w = self.sp[*k][ax] - self.sp[0][ax];
            let mut i = *k;
            while i >= 1 && t - ts[i] < self.period {
                w -= self.jump[i][ax] * (1.0 - (t - ts[i]) / self.period);
                i -= 1;
            }
            (self.cum_sp[*k][ax] + self.sp[*k][ax] * d, w)
        };
        let inv_h = 1.0 / self.h;
        let mut prev = integral(self.t0 - tau, &mut k);
        for j in 0..self.steps {
            let next = integral(self.t0 + (j + 1) as f64 * self.h - tau, &mut k);
            out.push(((next.0 - prev.0) * inv_h, (next.1 - prev.1) * inv_h));
            prev = next;
        }
        out
    }

    /// Simulate axis `ax` with `axis`; residuals (simulated − measured) appended to `res`.
    pub(super) fn simulate(&self, ax: usize, axis: &CascadeAxis, res: &mut Vec<f64>) -> AxisRun {
        let step = AxisStep::new(axis, self.h);
        let inputs = self.inputs(ax, axis.latency);
        let mut s = AxisState { x: self.prepared.start[ax], ..AxisState::default() };
        let mut run = AxisRun::default();
        let mut xs = Vec::with_capacity(self.steps + 1);
        xs.push(s.x);
        for &(u, w) in &inputs {
            let (v_ref, a_c) = step.demands(&s, u, w);
            run.peak_v_ref = run.peak_v_ref.max(v_ref.abs());
            run.peak_a_c = run.peak_a_c.max(a_c.abs());
            step.step(&mut s, u, w);
            xs.push(s.x);
        }
        let inv_h = 1.0 / self.h;
        for &(t, m) in &self.prepared.obs {
            let x = t * inv_h;
            let j = (x.floor() as usize).min(xs.len() - 2);
            let f = x - j as f64;
            res.push(xs[j] + f * (xs[j + 1] - xs[j]) - m[ax]);
        }
        run
    }
}

/// Prepare every log for the per-axis fit.
pub(super) fn prepare_axis_logs(
    logs: &[DroneLog],
    settings: &CascadeFitSettings,
) -> Result<Vec<AxisLog>, CalibrationError> {
    settings.validate()?;
    let prepared = prepare(logs, &settings.base)?;
    Ok(prepared.into_iter().zip(logs).map(|(p, l)| AxisLog::new(p, l, &settings.base)).collect())
}

/// Residuals of `axis` on axes `axes` of every log (in log then axis order; logs in parallel) and
/// the peak demands.
pub(super) fn residuals(logs: &[AxisLog], axes: &[usize], axis: &CascadeAxis) -> (Vec<f64>, AxisRun) {
    let parts: Vec<(Vec<f64>, AxisRun)> = logs
        .par_iter()
        .map(|l| {
            let mut r = Vec::with_capacity(l.prepared.obs.len() * axes.len());
            let mut run = AxisRun::default();
            for &ax in axes {
                let a = l.simulate(ax, axis, &mut r);
                run.peak_v_ref = run.peak_v_ref.max(a.peak_v_ref);
                run.peak_a_c = run.peak_a_c.max(a.peak_a_c);
            }
            (r, run)
        })
        .collect();
    let mut all = Vec::with_capacity(parts.iter().map(|p| p.0.len()).sum());
    let mut run = AxisRun::default();
    for (r, a) in parts {
        all.extend(r);
        run.peak_v_ref = run.peak_v_ref.max(a.peak_v_ref);
        run.peak_a_c = run.peak_a_c.max(a.peak_a_c);
    }
    (all, run)
}

const NAMES: [&str; 6] = ["kp", "kv", "ki", "lag_s", "feedforward", "latency"];

fn to_vec(a: &CascadeAxis) -> Vec<f64> {
    vec![a.kp, a.kv, a.ki, a.lag_s, a.feedforward, a.latency]
}

fn from_vec(x: &[f64], base: &CascadeAxis) -> CascadeAxis {
    CascadeAxis { kp: x[0], kv: x[1], ki: x[2], lag_s: x[3], feedforward: x[4], latency: x[5], ..*base }
}

/// Fit one axis group from `start` (its limits are the fallbacks).
fn fit_group(
    logs: &[AxisLog],
    axes: &[usize],
    start: &CascadeAxis,
    settings: &CascadeFitSettings,
    cancel: Option<&CancelToken>,
) -> Result<GroupFit, CalibrationError> {
    let unlimited = CascadeAxis { v_max: 1e6, a_max: 1e9, ..*start };
    // Physical box: loop gains of a small quadrotor, a response faster than 1 s, causal latency.
    let lower = [0.05, 0.2, 0.0, 0.01, 0.0, 0.0];
    let upper = [20.0, 60.0, 100.0, 1.0, 2.0, settings.base.max_latency_s];
    let steps = [1e-4, 1e-4, 1e-4, 1e-5, 1e-5, 1e-5];
    let r = |x: &[f64]| {
        let a = from_vec(x, &unlimited);
        a.validate().ok()?;
        Some(residuals(logs, axes, &a).0)
    };
    // Several starts (the given one first, then a slow and a fast loop): the output-error cost has
    // separate valleys for "slow loop, long latency" and "fast loop, short latency". Warm-started
    // fits (the folds) use only their start.
    let mut starts = vec![to_vec(start)];
    if settings.multi_start {
        starts.push(vec![0.2, 2.5, 0.0, 0.02, 1.0, 0.13_f64.min(settings.base.max_latency_s)]);
        starts.push(vec![3.0, 8.0, 2.0, 0.05, 0.5, 0.05_f64.min(settings.base.max_latency_s)]);
    }
    let mut best: Option<super::lm::LmResult> = None;
    let (mut iterations, mut evaluations, mut budget) = (0, 0, false);
    for x0 in &starts {
        let fit = levenberg_marquardt(r, x0, &lower, &upper, &steps, settings.max_iters, cancel)?;
        iterations += fit.iterations;
        evaluations += fit.evaluations;
        if best.as_ref().is_none_or(|b| fit.sse < b.sse) {
            budget = fit.budget_exhausted;
            best = Some(fit);
        }
    }
    let lin = best.ok_or_else(|| CalibrationError::Optimiser("no start".into()))?;
    let linear = from_vec(&lin.x, &unlimited);
    let (res, peaks) = residuals(logs, axes, &linear);
    let m = res.len().max(1) as f64;
    let linear_rms = (lin.sse / m).sqrt();

    // Identification: autocorrelation-inflated Gauss–Newton standard errors.
    let rho = lag_one(&res);
    let inflate = ((1.0 + rho) / (1.0 - rho).max(1e-3)).max(1.0);
    let sigma2 = lin.sse / (m - 6.0).max(1.0) * inflate;
    // JᵀJ is positive definite unless a parameter is held (a zero row): then no covariance.
    let cov = lin.jtj.llt(Side::Lower).ok().map(|c| c.inverse());
    let estimates = (0..6)
        .map(|j| {
            let value = lin.x[j];
            let se = cov.as_ref().map_or(f64::INFINITY, |c| (c[(j, j)].max(0.0) * sigma2).sqrt());
            let span = upper[j] - lower[j];
            let status = if (value - lower[j]).abs() < 1e-6 * span || (upper[j] - value).abs() < 1e-6 * span {
                Identification::AtBound
            } else if se < 0.5 * value.abs() {
                Identification::Identified
            } else {
                Identification::NotIdentified
            };
            ParamEstimate { name: NAMES[j].to_string(), value, std_error: se, status }
        })
        .collect();

    let mut v_max = LimitEstimate::NotConstrained { peak_demand: peaks.peak_v_ref };
    let mut a_max = LimitEstimate::NotConstrained { peak_demand: peaks.peak_a_c };
    let mut axis = CascadeAxis {
        v_max: start.v_max.max(peaks.peak_v_ref),
        a_max: start.a_max.max(peaks.peak_a_c),
        ..linear
    };
    let mut rms = linear_rms;
    let b = &settings.base;
    // Demands below 1 mm/s (1 mm/s²) are an unexcited axis: nothing to fit a limit to.
    if b.fit_limits && peaks.peak_v_ref > 1e-3 && peaks.peak_a_c > 1e-3 {
        // Only the two limits are searched, the loop held at the linear fit: a limit the data
        // constrain shows up as a clear drop of the error on its own.
        let rl = |x: &[f64]| {
            let a = CascadeAxis { v_max: x[0], a_max: x[1], ..linear };
            a.validate().ok()?;
            Some(residuals(logs, axes, &a).0)
        };
        let x2 = [0.9 * peaks.peak_v_ref, 0.9 * peaks.peak_a_c];
        let lo2 = [0.1 * peaks.peak_v_ref, 0.1 * peaks.peak_a_c];
        let hi2 = [peaks.peak_v_ref, peaks.peak_a_c];
        let lim = levenberg_marquardt(
            rl,
            &x2,
            &lo2,
            &hi2,
            &[1e-4 * peaks.peak_v_ref, 1e-4 * peaks.peak_a_c],
            settings.max_iters,
            cancel,
        )?;
        iterations += lim.iterations;
        evaluations += lim.evaluations;
        let rms2 = (lim.sse / m).sqrt();
        if rms2 <= linear_rms * (1.0 - b.limit_min_improvement)
            && rms2 <= linear_rms - b.limit_min_improvement_m
        {
            budget |= lim.budget_exhausted;
            if lim.x[0] < 0.999 * peaks.peak_v_ref {
                v_max = LimitEstimate::Fitted { value: lim.x[0] };
                axis.v_max = lim.x[0];
            }
            if lim.x[1] < 0.999 * peaks.peak_a_c {
                a_max = LimitEstimate::Fitted { value: lim.x[1] };
                axis.a_max = lim.x[1];
            }
            rms = rms2;
        }
    }
    Ok(GroupFit {
        axes: axes.to_vec(),
        axis,
        estimates,
        v_max,
        a_max,
        rms_m: rms,
        iterations,
        evaluations,
        budget_exhausted: budget,
    })
}

/// Lag-one autocorrelation of a series (0 for fewer than 3 samples or no variance).
pub(super) fn lag_one(r: &[f64]) -> f64 {
    if r.len() < 3 {
        return 0.0;
    }
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    let var: f64 = r.iter().map(|e| (e - mean).powi(2)).sum();
    if var <= 0.0 {
        return 0.0;
    }
    r.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum::<f64>() / var
}

/// Fit the cascaded model to prepared logs; every group starts from `start` (per axis).
pub(super) fn fit_axis_logs(
    logs: &[AxisLog],
    start: &[CascadeAxis; 3],
    settings: &CascadeFitSettings,
    cancel: Option<&CancelToken>,
) -> Result<CascadeFit, CalibrationError> {
    let groups = settings
        .tying
        .groups()
        .par_iter()
        .map(|g| fit_group(logs, g, &start[g[0]], settings, cancel))
        .collect::<Result<Vec<_>, _>>()?;
    let mut axes = [settings.initial; 3];
    for g in &groups {
        for &a in &g.axes {
            axes[a] = g.axis;
        }
    }
    let mut params = CascadeParams { axes, noise_std: 0.0 };
    let score = score_axis_logs(logs, &params);
    params.noise_std = (score.sse_axis.iter().sum::<f64>() / (3.0 * score.n.max(1) as f64)).sqrt();
    let prepared: Vec<Prepared> = logs.iter().map(|l| l.prepared.clone()).collect();
    let naive = naive_prepared(&prepared, &settings.base);
    Ok(CascadeFit {
        params,
        groups,
        disturbance: score.disturbance,
        rms_m: score.rms(),
        rms_axis_m: score.rms_axis(),
        naive,
        ratio_to_naive: score.rms() / naive.rms_m,
        ratio_to_best_delay_naive: score.rms() / naive.best_delay_rms_m,
        samples: score.n,
        duration_s: logs.iter().map(|l| l.prepared.segment.duration()).sum(),
    })
}

/// Error sums of a model on logs.
#[derive(Debug, Clone, Copy)]
pub(super) struct Score {
    pub(super) sse_axis: [f64; 3],
    pub(super) n: usize,
    pub(super) disturbance: [AxisDisturbance; 3],
}

impl Score {
    pub(super) fn rms(&self) -> f64 {
        (self.sse_axis.iter().sum::<f64>() / self.n.max(1) as f64).sqrt()
    }
    pub(super) fn rms_axis(&self) -> [f64; 3] {
        self.sse_axis.map(|s| (s / self.n.max(1) as f64).sqrt())
    }
}

/// Score `params` on `logs` (no fitting), with the residuals' AR(1) description per axis (ρ pooled
/// over logs, each log's series taken separately).
pub(super) fn score_axis_logs(logs: &[AxisLog], params: &CascadeParams) -> Score {
    let mut sse_axis = [0.0; 3];
    let mut disturbance =
        [AxisDisturbance { sigma_m: 0.0, rho: 0.0, sample_dt_s: 0.0, correlation_time_s: 0.0 }; 3];
    let n: usize = logs.iter().map(|l| l.prepared.obs.len()).sum();
    for (ax, d) in disturbance.iter_mut().enumerate() {
        let per_log: Vec<Vec<f64>> = logs
            .par_iter()
            .map(|l| {
                let mut r = Vec::new();
                l.simulate(ax, &params.axes[ax], &mut r);
                r
            })
            .collect();
        let (mut num, mut den, mut span, mut gaps) = (0.0, 0.0, 0.0, 0usize);
        for (r, l) in per_log.iter().zip(logs) {
            let mean = r.iter().sum::<f64>() / r.len().max(1) as f64;
            sse_axis[ax] += r.iter().map(|e| e * e).sum::<f64>();
            den += r.iter().map(|e| (e - mean).powi(2)).sum::<f64>();
            num += r.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum::<f64>();
            let obs = &l.prepared.obs;
            if obs.len() > 1 {
                span += obs[obs.len() - 1].0 - obs[0].0;
                gaps += obs.len() - 1;
            }
        }
        let rho = if den > 0.0 { num / den } else { 0.0 };
        let dt = span / gaps.max(1) as f64;
        *d = AxisDisturbance {
            sigma_m: (sse_axis[ax] / n.max(1) as f64).sqrt(),
            rho,
            sample_dt_s: dt,
            correlation_time_s: if rho > 0.0 && rho < 1.0 { -dt / rho.ln() } else { 0.0 },
        };
    }
    Score { sse_axis, n, disturbance }
}

/// Fit the cascaded model to all `logs` together.
pub fn fit_cascade(logs: &[DroneLog], settings: &CascadeFitSettings) -> Result<CascadeFit, CalibrationError> {
    fit_cascade_with(logs, settings, None)
}

/// [`fit_cascade`] stopping with [`CalibrationError::Cancelled`] once `cancel` is set (checked
/// every Levenberg–Marquardt iteration).
pub fn fit_cascade_with(
    logs: &[DroneLog],
    settings: &CascadeFitSettings,
    cancel: Option<&CancelToken>,
) -> Result<CascadeFit, CalibrationError> {
    let prepared = prepare_axis_logs(logs, settings)?;
    fit_axis_logs(&prepared, &[settings.initial; 3], settings, cancel)
}

#[cfg(test)]
mod tests;
