//! Small problems without clarabel: `min ‖x − x₀‖²  s.t.  aₖᵀx ≥ bₖ` by the dual active-set
//! method of Goldfarb and Idnani, for [`super::ReusableQp`]'s problems whose Hessian is a multiple
//! of the identity. Its projections are then solves with the Gram matrix of the active rows (a
//! handful), so a two-follower safety-filter cluster costs microseconds where an interior-point
//! solve costs about a hundred, and the result is exact to rounding rather than to a solver
//! tolerance.
//!
//! Only the nonnegative-orthant rows are rows here: the caller checks the second-order cones at the
//! result, and only when they hold is it the problem's solution (the optimum of a relaxation that
//! satisfies the dropped constraints is the optimum of the whole problem, the objective being
//! strictly convex). Otherwise, and whenever this method gives up (linearly dependent rows with no
//! multiplier to release — an infeasible relaxation — a singular Gram matrix, or too many steps),
//! the caller runs clarabel.
//!
//! ## References
//! - Goldfarb, Idnani, "A numerically stable dual method for solving strictly convex quadratic
//!   programs", Math. Programming 27 (1983).
//! - Nocedal, Wright, *Numerical Optimization*, 2nd ed., Springer 2006, §16.5.

use faer::linalg::solvers::Solve;
use faer::{Col, Mat, Side};

/// Constraint violations below this (m) count as satisfied.
pub(super) const FEASIBILITY_TOL: f64 = 1e-12;

/// Active-set steps after which the method gives the cluster to clarabel.
const MAX_STEPS: u32 = 200;

/// The solution: the point, each row's multiplier for the objective ‖x − x₀‖² (so comparable
/// with clarabel's for `xᵀx − 2x₀ᵀx`), and the active-set steps taken.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Solution {
    pub x: Vec<f64>,
    pub multipliers: Vec<f64>,
    pub steps: u32,
}

/// Solves `min ‖x − x₀‖² s.t. a[k]·x ≥ b[k]`; `None` when the method gives up (see the module).
pub(super) fn solve(x0: &[f64], a: &[Vec<f64>], b: &[f64]) -> Option<Solution> {
    let dot = |u: &[f64], v: &[f64]| u.iter().zip(v).map(|(p, q)| p * q).sum::<f64>();
    let mut x = x0.to_vec();
    // Multipliers of ½‖x − x₀‖² (the method's own scaling), doubled at the end.
    let mut lambda = vec![0.0; a.len()];
    let mut active: Vec<usize> = Vec::new();
    let mut steps = 0u32;
    loop {
        // The most violated row outside the active set.
        let worst = (0..a.len())
            .filter(|k| !active.contains(k))
            .map(|k| (k, dot(&a[k], &x) - b[k]))
            .min_by(|p, q| p.1.total_cmp(&q.1));
        let Some((p, slack)) = worst else { break };
        if slack >= -FEASIBILITY_TOL {
            break;
        }
        loop {
            steps += 1;
            if steps > MAX_STEPS {
                return None;
            }
            // r: the active multipliers' change per unit of λ_p; z: the primal direction (a_p
            // projected on the null space of the active rows).
            let r = gram_solve(a, &active, &a[p])?;
            let mut z = a[p].clone();
            for (j, &w) in active.iter().enumerate() {
                for (zi, ai) in z.iter_mut().zip(&a[w]) {
                    *zi -= r[j] * ai;
                }
            }
            // The longest step that keeps every active multiplier non-negative.
            let (t_dual, blocking) = active
                .iter()
                .enumerate()
                .filter(|&(j, _)| r[j] > 0.0)
                .map(|(j, &w)| (lambda[w] / r[j], j))
                .min_by(|p, q| p.0.total_cmp(&q.0))
                .map_or((f64::INFINITY, None), |(t, j)| (t, Some(j)));
            let zz = dot(&z, &a[p]);
            let dependent = zz <= 1e-14 * dot(&a[p], &a[p]);
            let t_primal = if dependent { f64::INFINITY } else { -(dot(&a[p], &x) - b[p]) / zz };
            let t = t_dual.min(t_primal);
            if !t.is_finite() {
                return None; // a_p depends on the active rows and no multiplier can give way
            }
            if !dependent {
                for (xi, zi) in x.iter_mut().zip(&z) {
                    *xi += t * zi;
                }
            }
            for (j, &w) in active.iter().enumerate() {
                lambda[w] -= t * r[j];
            }
            lambda[p] += t;
            if t_primal <= t_dual {
                active.push(p);
                break;
            }
            let j = blocking?;
            lambda[active[j]] = 0.0;
            active.remove(j);
        }
    }
    Some(Solution { x, multipliers: lambda.iter().map(|l| 2.0 * l).collect(), steps })
}

/// Solves (N Nᵀ) r = N v for the active rows N (empty when none is active); `None` if the Gram
/// matrix is not positive definite (dependent active rows).
fn gram_solve(a: &[Vec<f64>], active: &[usize], v: &[f64]) -> Option<Vec<f64>> {
    let k = active.len();
    if k == 0 {
        return Some(Vec::new());
    }
    let dot = |u: &[f64], w: &[f64]| u.iter().zip(w).map(|(p, q)| p * q).sum::<f64>();
    let gram = Mat::from_fn(k, k, |i, j| dot(&a[active[i]], &a[active[j]]));
    let rhs = Col::from_fn(k, |i| dot(&a[active[i]], v));
    let cholesky = gram.llt(Side::Lower).ok()?;
    let r = cholesky.solve(rhs);
    let r: Vec<f64> = (0..k).map(|i| r[i]).collect();
    r.iter().all(|v| v.is_finite()).then_some(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_row_is_the_projection_on_its_half_space() {
        // x ≥ 1 from x₀ = 0 in 2-D: (1, 0), multiplier 2·1 for ‖x − x₀‖².
        let s = solve(&[0.0, 0.0], &[vec![1.0, 0.0]], &[1.0]).expect("solved");
        assert_eq!(s.x, vec![1.0, 0.0]);
        assert_eq!(s.multipliers, vec![2.0]);
    }

    #[test]
    fn a_corner_and_a_released_row_match_the_kkt_conditions() {
        // x + y ≥ 2, x ≥ 1.5, y ≥ −5 from (0, 0): the optimum is (1.5, 0.5) with both of the first
        // rows active; the third never binds.
        let a = [vec![1.0, 1.0], vec![1.0, 0.0], vec![0.0, 1.0]];
        let b = [2.0, 1.5, -5.0];
        let s = solve(&[0.0, 0.0], &a, &b).expect("solved");
        assert!((s.x[0] - 1.5).abs() < 1e-12 && (s.x[1] - 0.5).abs() < 1e-12, "{s:?}");
        // 2(x − x₀) = Σ μₖ aₖ with μ ≥ 0, μₖ = 0 on inactive rows.
        let g = [2.0 * s.x[0], 2.0 * s.x[1]];
        let sum = [s.multipliers[0] + s.multipliers[1], s.multipliers[0]];
        assert!((g[0] - sum[0]).abs() < 1e-12 && (g[1] - sum[1]).abs() < 1e-12, "{s:?}");
        assert!(s.multipliers.iter().all(|&m| m >= 0.0) && s.multipliers[2] == 0.0, "{s:?}");
        // A row added first and released later: x ≥ 3 first dominates, then x − y ≤ 0 (as
        // −x + y ≥ 0) makes y rise with it; both stay active.
        let a = [vec![1.0, 0.0], vec![-1.0, 1.0], vec![1.0, 2.0]];
        let b = [3.0, 0.0, 1.0];
        let s = solve(&[0.0, 0.0], &a, &b).expect("solved");
        assert!((s.x[0] - 3.0).abs() < 1e-12 && (s.x[1] - 3.0).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn contradictory_rows_give_up() {
        // x ≥ 1 and −x ≥ 0: infeasible, so the cluster is left to clarabel (which reports it).
        assert_eq!(solve(&[0.0], &[vec![1.0], vec![-1.0]], &[1.0, 0.0]), None);
    }
}
