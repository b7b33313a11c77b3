//! Diagnostic outside SPEC §4: the follower model with setpoint-velocity feed-forward, fitted and
//! cross-validated, to measure how much of what SPEC §4's model leaves unexplained is its ramp lag.
//!
//! SPEC §4's drone, ẍ = ω²(x_cmd(t − τ) − x) − 2ζω ẋ, follows a setpoint moving at constant speed v
//! a fixed (2ζ/ω)·v + τ·v behind, the same lag with which it follows fast moves. The SwarmTouch
//! flights do not: the Crazyflies follow the slow drift of the formation (x, at 0.05–0.2 m/s) with
//! almost no lag but the hand's quick moves about 0.3–0.5 s late, so the SPEC fit leaves a residual
//! in x whose mean grows with the drift speed. A position loop with velocity feed-forward,
//!
//! ẍ = ω²(x_cmd(t − τ) − x) + 2ζω(k ẋ_cmd(t − τ) − ẋ),
//!
//! has ramp lag (2ζ(1 − k)/ω + τ)·v, zero at k = 1 + ωτ/(2ζ), independent of the lag on fast moves.
//! It is not what the simulator runs, and this module does not change the model; it only scores it.
//!
//! No second simulator is needed: if w is SPEC §4's response to the same delayed setpoint, then
//! y = w + c ẇ with c = 2ζk/ω satisfies ÿ + 2ζω ẏ + ω² y = ω² u + 2ζωk u̇ (differentiate the
//! equation of w once and add c times it), i.e. the feed-forward model. So the fit runs the model
//! crate's own simulator and reads its position `c` seconds ahead along its velocity. With k = 0
//! the fit is exactly the SPEC model's. The start is w at rest at the measured position, so y
//! starts there too but with velocity cω²(x_cmd − x); when the loop has a slow mode (as the
//! SwarmTouch fit does) that start error outlasts the warm-up, which can only raise the scores.
//!
//! ## References
//! - K. J. Åström, R. M. Murray, *Feedback Systems*, 2nd ed. (2021), §12.4 (feedforward design) and
//!   §5.3 (steady-state error to a ramp).
//! - L. Ljung, *System Identification: Theory for the User*, 2nd ed. (1999), §16 (model structure
//!   validation).

use rayon::prelude::*;
use swarmgear_model::drone::DroneParams;

use super::drone::{DroneFitSettings, Prepared, SimSums, naive_prepared, prepare};
use super::holdout::flight_names;
use super::{CalibrationError, DroneLog, nelder_mead};

/// One fit of the feed-forward model (limits off).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeedForwardFit {
    /// Natural frequency ω, rad/s.
    pub omega: f64,
    /// Damping ratio ζ.
    pub zeta: f64,
    /// Latency τ, s (≥ 0).
    pub latency_s: f64,
    /// Velocity feed-forward gain k (0: SPEC §4's model; 1: full feed-forward).
    pub velocity_gain: f64,
    /// Ramp lag (2ζ(1 − k)/ω + τ), s: how far behind a setpoint moving at constant speed the model
    /// settles, per m/s of speed.
    pub ramp_lag_s: f64,
    /// RMS 3-D position error, m.
    pub rms_m: f64,
    /// RMS error per axis (x, y, z), m.
    pub rms_axis_m: [f64; 3],
}

/// One held-out flight predicted by the feed-forward model fitted on the others.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeedForwardFold {
    /// The held-out flight.
    pub held_out: String,
    /// The fit on the other flights.
    pub fit: FeedForwardFit,
    /// RMS 3-D position error on the held-out flight, m.
    pub held_out_rms_m: f64,
    /// The naive model without clock offset on the same samples, m.
    pub naive_rms_m: f64,
    /// `held_out_rms_m / naive_rms_m`.
    pub ratio: f64,
}

/// Fit the feed-forward model to all `logs` together.
pub fn fit_feedforward(
    logs: &[DroneLog],
    settings: &DroneFitSettings,
) -> Result<FeedForwardFit, CalibrationError> {
    let prepared = prepare(logs, settings)?;
    fit_prepared_ff(&prepared, settings)
}

/// Leave-one-flight-out prediction with the feed-forward model.
pub fn cross_validate_feedforward(
    logs: &[DroneLog],
    settings: &DroneFitSettings,
) -> Result<Vec<FeedForwardFold>, CalibrationError> {
    let prepared = prepare(logs, settings)?;
    let flights = flight_names(&prepared);
    if flights.len() < 2 {
        return Err(CalibrationError::TooFewFlights { flights: flights.len() });
    }
    flights
        .iter()
        .map(|f| {
            let (test, train): (Vec<Prepared>, Vec<Prepared>) =
                prepared.iter().cloned().partition(|l| &l.flight == f);
            let fit = fit_prepared_ff(&train, settings)?;
            let s = simulate_ff(&test, &fit, settings)
                .ok_or_else(|| CalibrationError::Simulation(format!("feed-forward fold {f}")))?;
            let naive_rms_m = naive_prepared(&test, settings).rms_m;
            Ok(FeedForwardFold {
                held_out: f.clone(),
                fit,
                held_out_rms_m: s.rms(),
                naive_rms_m,
                ratio: s.rms() / naive_rms_m,
            })
        })
        .collect()
}

/// The linear model (limits far above any flight's demand) with ω, ζ, τ.
fn linear(settings: &DroneFitSettings, omega: f64, zeta: f64, latency: f64) -> DroneParams {
    DroneParams { omega, zeta, latency, v_max: 1e6, a_max: 1e9, noise_std: 0.0, ..settings.initial }
}

/// Search vector [ln ω, ln ζ, τ, k] to a fit (without its scores); `None` outside the search box.
fn decode_ff(x: &[f64], settings: &DroneFitSettings) -> Option<FeedForwardFit> {
    let (omega, zeta, latency_s, velocity_gain) = (x[0].exp(), x[1].exp(), x[2], x[3]);
    let ok = (0.1..=100.0).contains(&omega)
        && (0.01..=10.0).contains(&zeta)
        && (0.0..=settings.max_latency_s).contains(&latency_s)
        && (-2.0..=2.0).contains(&velocity_gain);
    ok.then(|| FeedForwardFit {
        omega,
        zeta,
        latency_s,
        velocity_gain,
        ramp_lag_s: 2.0 * zeta * (1.0 - velocity_gain) / omega + latency_s,
        rms_m: f64::NAN,
        rms_axis_m: [f64::NAN; 3],
    })
}

fn simulate_ff(logs: &[Prepared], fit: &FeedForwardFit, settings: &DroneFitSettings) -> Option<SimSums> {
    let p = linear(settings, fit.omega, fit.zeta, fit.latency_s);
    let c = 2.0 * fit.zeta * fit.velocity_gain / fit.omega;
    // In parallel, summed in order (the result does not depend on the thread count).
    let sums: Vec<SimSums> =
        logs.par_iter().map(|l| l.simulate_read_ahead(&p, 0.0, c)).collect::<Option<_>>()?;
    Some(sums.into_iter().fold(SimSums::default(), SimSums::add))
}

fn fit_prepared_ff(
    logs: &[Prepared],
    settings: &DroneFitSettings,
) -> Result<FeedForwardFit, CalibrationError> {
    let cost = |x: &[f64]| {
        decode_ff(x, settings)
            .and_then(|f| simulate_ff(logs, &f, settings))
            .map_or(f64::INFINITY, |s| s.rms())
    };
    let i = settings.initial;
    // Two starts, the SPEC model (k = 0) and full feed-forward (k = 1); the better one wins.
    let mut best: Option<(Vec<f64>, f64)> = None;
    for k in [0.0, 1.0] {
        let x0 = [i.omega.ln(), i.zeta.ln(), i.latency, k];
        let (x, _, _) = nelder_mead(cost, &x0, &[0.3, 0.3, 0.03, 0.2], 2 * settings.max_iters, None)?;
        let (x, c, _) = nelder_mead(cost, &x, &[0.05, 0.05, 0.005, 0.05], 2 * settings.max_iters, None)?;
        if best.as_ref().is_none_or(|b| c < b.1) {
            best = Some((x, c));
        }
    }
    let (x, _) = best.ok_or_else(|| CalibrationError::Optimiser("no feed-forward start".into()))?;
    let mut fit = decode_ff(&x, settings)
        .ok_or_else(|| CalibrationError::Optimiser("feed-forward fit left the search box".into()))?;
    let s = simulate_ff(logs, &fit, settings)
        .ok_or_else(|| CalibrationError::Simulation("feed-forward fit".into()))?;
    fit.rms_m = s.rms();
    fit.rms_axis_m = s.rms_axis();
    Ok(fit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::Track;
    use crate::calibration::drone::fit_drones;
    use crate::calibration::synthetic::{SyntheticDrone, synthetic_drone_log};

    fn truth() -> DroneParams {
        DroneParams {
            omega: 3.6,
            zeta: 0.62,
            latency: 0.065,
            v_max: 50.0,
            a_max: 500.0,
            noise_std: 0.0,
            substeps: 1,
        }
    }

    /// Positions of the feed-forward model with gain `k` on the setpoints of `log` (1 ms grid,
    /// 100 Hz samples), by integrating its equation directly (semi-implicit Euler on the delayed,
    /// held setpoint and its finite-difference velocity), not through the read-ahead identity.
    fn feedforward_log(log: &DroneLog, p: &DroneParams, k: f64) -> DroneLog {
        let h = 1e-4;
        let sp = &log.setpoints;
        let u = |t: f64| sp.p[sp.index_at(t - p.latency)];
        let (mut x, mut v) = (sp.p[0], [0.0; 3]);
        let mut pos = Track::default();
        let end = log.positions.t[log.positions.t.len() - 1];
        let (w, z) = (p.omega, p.zeta);
        let mut j = 0_usize;
        loop {
            let t = j as f64 * h;
            if t > end {
                break;
            }
            if j.is_multiple_of(100) {
                pos.t.push(t);
                pos.p.push(x);
            }
            let (a, b) = (u(t), u(t - h));
            for ax in 0..3 {
                // A held setpoint's velocity is an impulse of its jump: over one step, jump / h.
                let du = (a[ax] - b[ax]) / h;
                let acc = w * w * (a[ax] - x[ax]) + 2.0 * z * w * (k * du - v[ax]);
                v[ax] += acc * h;
                x[ax] += v[ax] * h;
            }
            j += 1;
        }
        DroneLog { positions: pos, ..log.clone() }
    }

    #[test]
    fn zero_gain_is_the_spec_model() {
        let shape = SyntheticDrone { duration_s: 25.0, ..SyntheticDrone::default() };
        let log = synthetic_drone_log(&truth(), &shape, "f", "d", 5).unwrap();
        let s = DroneFitSettings { fit_limits: false, ..DroneFitSettings::default() };
        let prepared = prepare(std::slice::from_ref(&log), &s).unwrap();
        let fit = FeedForwardFit {
            omega: 3.6,
            zeta: 0.62,
            latency_s: 0.065,
            velocity_gain: 0.0,
            ramp_lag_s: 0.0,
            rms_m: 0.0,
            rms_axis_m: [0.0; 3],
        };
        let ff = simulate_ff(&prepared, &fit, &s).unwrap();
        let spec = prepared[0].simulate(&linear(&s, 3.6, 0.62, 0.065), 0.0).unwrap();
        assert_eq!(ff.rms(), spec.rms());
        // And the SPEC fit itself finds no feed-forward in SPEC-model data.
        let ffit = fit_feedforward(std::slice::from_ref(&log), &s).unwrap();
        assert!(ffit.velocity_gain.abs() < 0.02, "{ffit:?}");
        assert!((ffit.omega / 3.6 - 1.0).abs() < 0.02 && (ffit.zeta / 0.62 - 1.0).abs() < 0.02, "{ffit:?}");
        let spec_fit = fit_drones(std::slice::from_ref(&log), &s).unwrap();
        assert!(ffit.rms_m <= spec_fit.rms_m * 1.0001, "{ffit:?} vs {}", spec_fit.rms_m);
    }

    #[test]
    fn feedforward_logs_recover_their_gain_and_zero_ramp_lag() {
        let p = DroneParams { omega: 2.5, zeta: 0.9, latency: 0.05, ..truth() };
        let k = 1.0 + p.omega * p.latency / (2.0 * p.zeta); // ramp lag 0
        let shape = SyntheticDrone { duration_s: 30.0, ..SyntheticDrone::default() };
        let logs: Vec<DroneLog> = (0..2)
            .map(|s| {
                let base = synthetic_drone_log(&truth(), &shape, &format!("f{s}"), "d", 30 + s).unwrap();
                feedforward_log(&base, &p, k)
            })
            .collect();
        let s = DroneFitSettings { fit_limits: false, ..DroneFitSettings::default() };
        let fit = fit_feedforward(&logs, &s).unwrap();
        assert!((fit.omega / 2.5 - 1.0).abs() < 0.02, "{fit:?}");
        assert!((fit.zeta / 0.9 - 1.0).abs() < 0.02, "{fit:?}");
        assert!((fit.velocity_gain / k - 1.0).abs() < 0.02, "{fit:?}");
        assert!((fit.latency_s / 0.05 - 1.0).abs() < 0.05, "{fit:?}");
        assert!(fit.ramp_lag_s.abs() < 0.01, "{fit:?}");
        // SPEC §4's model cannot follow a ramp without lag: it explains these logs far worse.
        let spec = fit_drones(&logs, &s).unwrap();
        assert!(fit.rms_m < 0.2 * spec.rms_m, "{fit:?} vs SPEC {}", spec.rms_m);
        let folds = cross_validate_feedforward(&logs, &s).unwrap();
        assert_eq!(folds.len(), 2);
        assert!(folds.iter().all(|f| f.ratio < 0.1), "{folds:?}");
        let one = &logs[..1];
        assert!(matches!(
            cross_validate_feedforward(one, &s),
            Err(CalibrationError::TooFewFlights { flights: 1 })
        ));
    }
}
