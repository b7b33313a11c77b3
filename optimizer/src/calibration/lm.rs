//! Levenberg–Marquardt least squares on a residual vector with box bounds and forward-difference
//! Jacobians (columns evaluated in parallel), for output-error fits whose residuals are simulated.
//!
//! Bounds are kept by projection: a trial point is clamped into the box; a parameter on a bound
//! takes its difference step inwards. The result carries JᵀJ at the optimum so callers can judge
//! identifiability (the Gauss–Newton covariance σ²(JᵀJ)⁻¹).
//!
//! ## References
//! - D. W. Marquardt, "An algorithm for least-squares estimation of nonlinear parameters",
//!   J. SIAM 11 (1963).
//! - J. Nocedal, S. J. Wright, *Numerical Optimization*, 2nd ed. (2006), §10.3.

use faer::linalg::solvers::Solve;
use faer::{Col, Mat, Side};
use rayon::prelude::*;

use super::CalibrationError;
use crate::run_control::CancelToken;

/// The optimum of [`levenberg_marquardt`].
#[derive(Debug, Clone)]
pub(crate) struct LmResult {
    /// Best parameters.
    pub x: Vec<f64>,
    /// Sum of squared residuals there.
    pub sse: f64,
    /// Number of residuals.
    #[cfg_attr(not(test), allow(dead_code))]
    pub residuals: usize,
    /// JᵀJ at `x` (from the last Jacobian).
    pub jtj: Mat<f64>,
    /// Outer iterations (Jacobians) used.
    pub iterations: u64,
    /// Residual evaluations used.
    pub evaluations: u64,
    /// Whether it stopped on the iteration budget rather than converging.
    pub budget_exhausted: bool,
}

/// Minimise ‖r(x)‖² over the box [lower, upper] from `x0` (clamped into the box). `r` returns
/// `None` for a point the model rejects (treated as an infinite cost). `steps` are the forward
/// difference steps per parameter.
pub(crate) fn levenberg_marquardt<F>(
    r: F,
    x0: &[f64],
    lower: &[f64],
    upper: &[f64],
    steps: &[f64],
    max_iters: u64,
    cancel: Option<&CancelToken>,
) -> Result<LmResult, CalibrationError>
where
    F: Fn(&[f64]) -> Option<Vec<f64>> + Sync,
{
    let n = x0.len();
    let clamp = |x: &mut [f64]| {
        for ((v, lo), hi) in x.iter_mut().zip(lower).zip(upper) {
            *v = v.clamp(*lo, *hi);
        }
    };
    let cancelled = || cancel.is_some_and(|c| c.is_cancelled());
    let mut x = x0.to_vec();
    clamp(&mut x);
    let mut res =
        r(&x).ok_or_else(|| CalibrationError::Optimiser("start point rejected by the model".into()))?;
    let sse_of = |v: &[f64]| v.iter().map(|e| e * e).sum::<f64>();
    let mut sse = sse_of(&res);
    let m = res.len();
    let mut evaluations = 1_u64;
    let mut lambda = 1e-3;
    let mut jtj = Mat::<f64>::zeros(n, n);
    let mut iterations = 0;
    let mut converged = false;
    while iterations < max_iters {
        if cancelled() {
            return Err(CalibrationError::Cancelled);
        }
        iterations += 1;
        // Forward differences, inwards at an upper bound.
        let cols: Vec<Option<(Vec<f64>, f64)>> = (0..n)
            .into_par_iter()
            .map(|j| {
                // Inwards at an upper bound; the other way if the model rejects the step.
                let first = if x[j] + steps[j] > upper[j] { -steps[j] } else { steps[j] };
                [first, -first].into_iter().find_map(|h| {
                    let mut xj = x.clone();
                    xj[j] += h;
                    r(&xj).map(|rj| (rj, h))
                })
            })
            .collect();
        evaluations += n as u64;
        let mut jac = Mat::<f64>::zeros(m, n);
        // A parameter the model rejects on both sides keeps a zero column: it is held.
        for (j, c) in cols.into_iter().enumerate() {
            if let Some((rj, h)) = c {
                for i in 0..m {
                    jac[(i, j)] = (rj[i] - res[i]) / h;
                }
            }
        }
        jtj = jac.transpose() * &jac;
        let mut g: Col<f64> = jac.transpose() * Col::from_fn(m, |i| res[i]);
        // Active set: a parameter on a bound whose descent direction points out of the box is
        // held this iteration (its row and column decoupled), so the others still move freely.
        let span = |j: usize| (upper[j] - lower[j]).abs().max(f64::MIN_POSITIVE);
        let held: Vec<bool> = (0..n)
            .map(|j| {
                (x[j] - lower[j] <= 1e-12 * span(j) && g[j] > 0.0)
                    || (upper[j] - x[j] <= 1e-12 * span(j) && g[j] < 0.0)
            })
            .collect();
        let mut sys = jtj.clone();
        for j in (0..n).filter(|&j| held[j]) {
            g[j] = 0.0;
            for k in 0..n {
                if k != j {
                    sys[(j, k)] = 0.0;
                    sys[(k, j)] = 0.0;
                }
            }
        }
        let mut improved = false;
        for _ in 0..12 {
            let mut a = sys.clone();
            for j in 0..n {
                a[(j, j)] += lambda * sys[(j, j)].max(1e-12);
            }
            let Ok(cholesky) = a.llt(Side::Lower) else {
                lambda *= 4.0;
                continue;
            };
            let delta = cholesky.solve(Col::from_fn(n, |j| -g[j]));
            let mut xn: Vec<f64> = x.iter().enumerate().map(|(j, a)| a + delta[j]).collect();
            clamp(&mut xn);
            evaluations += 1;
            let Some(rn) = r(&xn) else {
                lambda *= 4.0;
                continue;
            };
            let sn = sse_of(&rn);
            if sn < sse {
                let rel = (sse - sn) / sse.max(f64::MIN_POSITIVE);
                let moved = xn.iter().zip(&x).zip(steps).all(|((a, b), s)| (a - b).abs() < 1e-3 * s);
                (x, res, sse) = (xn, rn, sn);
                lambda = (lambda / 3.0).max(1e-9);
                improved = true;
                // Relative cost change of 1e-7: far below what moves a fitted parameter visibly.
                converged = rel < 1e-7 || moved;
                break;
            }
            lambda *= 4.0;
        }
        if !improved || converged {
            converged = true;
            break;
        }
    }
    Ok(LmResult { x, sse, residuals: m, jtj, iterations, evaluations, budget_exhausted: !converged })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_an_exponential_decay_exactly() {
        // y = a·exp(−b t) + c sampled without noise: the minimum is the generating parameters.
        let t: Vec<f64> = (0..50).map(|i| i as f64 * 0.1).collect();
        let y: Vec<f64> = t.iter().map(|&t| 2.0 * (-1.3 * t).exp() + 0.5).collect();
        let r =
            |p: &[f64]| Some(t.iter().zip(&y).map(|(&t, &y)| p[0] * (-p[1] * t).exp() + p[2] - y).collect());
        let fit =
            levenberg_marquardt(r, &[1.0, 0.5, 0.0], &[0.0; 3], &[10.0; 3], &[1e-7; 3], 200, None).unwrap();
        for (got, want) in fit.x.iter().zip([2.0, 1.3, 0.5]) {
            assert!((got - want).abs() < 1e-6, "{:?}", fit.x);
        }
        assert!(!fit.budget_exhausted);
        assert_eq!(fit.residuals, 50);
    }

    #[test]
    fn a_bound_holds_the_parameter() {
        // Minimum of (p − 3)² at 3, outside the box [0, 2]: the fit stops on the bound.
        let r = |p: &[f64]| Some(vec![p[0] - 3.0]);
        let fit = levenberg_marquardt(r, &[0.5], &[0.0], &[2.0], &[1e-6], 100, None).unwrap();
        assert_eq!(fit.x, vec![2.0]);
        let rejected = |_: &[f64]| None::<Vec<f64>>;
        assert!(levenberg_marquardt(rejected, &[0.5], &[0.0], &[2.0], &[1e-6], 100, None).is_err());
    }
}
