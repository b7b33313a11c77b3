//! Re-solving one problem with new numbers: [`ReusableQp`] keeps clarabel's solver and the
//! coefficient map of a [`Qp`]'s sparsity pattern, with two fast paths: a candidate that is already
//! optimal, and (opted into per solver, for small problems with an identity-like Hessian) the exact
//! dual active-set method over the linear rows when its solution satisfies the cones
//! ([`super::active_set`]). Split out of `qp.rs`, which assembles, checks and solves problems once.

use clarabel::solver::{DefaultSolver, IPSolver};

use super::{Cone, Qp, active_set, csc_with_map, map_status};
use crate::placement::{ActiveConstraint, ConstraintSet, PlacementError, SolverSettings};

/// A problem built once and re-solved with new numbers in the same sparsity pattern (no allocation
/// per solve).
pub(crate) struct ReusableQp {
    qp: Qp,
    a_map: Vec<usize>,
    a_nz: Vec<f64>,
    q_scratch: Vec<f64>,
    all_blocks: Vec<bool>,
    // Fast paths: a candidate that is feasible and makes the gradient vanish is the optimum; so
    // is the active-set solution of the linear rows when it satisfies the cones.
    fast: bool,
    x_fast: Vec<f64>,
    s_fast: Vec<f64>,
    z_fast: Vec<f64>,
    /// Problems of at most this many variables try the active-set method first (0: never).
    active_set_max_vars: usize,
    g_scratch: Vec<f64>,
    solver: DefaultSolver<f64>,
    settings: SolverSettings,
}

/// How a re-solve ended; the solution itself stays in the [`ReusableQp`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum ReusableStatus {
    Solved { objective: f64, iterations: u32, reduced_accuracy: bool },
    Infeasible,
    NotConverged { iterations: u32, reason: String },
}

impl Qp {
    /// Build a solver that can be re-solved with new values in the same pattern. Equilibration is
    /// off: the scaling computed for the first data would be reapplied to all later data, which
    /// is wrong when rows change from dormant (all zeros) to live; callers keep rows well scaled.
    pub fn into_reusable(self, settings: &SolverSettings) -> Result<ReusableQp, PlacementError> {
        let all = vec![true; self.blocks.len()];
        let solver = self.build(&all, settings, false)?;
        let (a_csc, a_map) = csc_with_map(self.b.len(), self.n, &self.a);
        let a_nz = a_csc.nzval.len();
        Ok(ReusableQp {
            q_scratch: self.q.clone(),
            all_blocks: vec![true; self.blocks.len()],
            fast: false,
            x_fast: vec![0.0; self.n],
            s_fast: vec![0.0; self.b.len()],
            z_fast: vec![0.0; self.b.len()],
            active_set_max_vars: 0,
            g_scratch: vec![0.0; self.n],
            qp: self,
            a_map,
            a_nz: vec![0.0; a_nz],
            solver,
            settings: *settings,
        })
    }
}

impl std::fmt::Debug for ReusableQp {
    // clarabel's solver has no Debug; show the problem instead.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReusableQp")
            .field("qp", &self.qp)
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

impl ReusableQp {
    /// Whether `qp` has this problem's variables, blocks, `P` (values included: they are not
    /// updated) and `A` pattern, so its numbers can be [`ReusableQp::load`]ed.
    pub fn same_pattern(&self, qp: &Qp) -> bool {
        let (a, b) = (&self.qp, qp);
        a.n == b.n
            && a.b.len() == b.b.len()
            && a.a.len() == b.a.len()
            && a.p == b.p
            && a.blocks.len() == b.blocks.len()
            && a.blocks
                .iter()
                .zip(&b.blocks)
                .all(|(x, y)| (x.set, x.cone, x.first_row, x.rows) == (y.set, y.cone, y.first_row, y.rows))
            && a.a.iter().zip(&b.a).all(|(x, y)| (x.0, x.1) == (y.0, y.1))
    }

    /// Take `q`, the constant, `A`'s values and `b` from `qp` for the next solve; false (and
    /// nothing changed) unless [`ReusableQp::same_pattern`].
    pub fn load(&mut self, qp: Qp) -> bool {
        if !self.same_pattern(&qp) {
            return false;
        }
        self.qp = qp;
        true
    }

    /// Set `q[i]` (the linear objective term) for the next solve.
    pub fn set_q(&mut self, i: usize, v: f64) {
        if let Some(qi) = self.qp.q.get_mut(i) {
            *qi = v;
        }
    }

    /// Set the objective constant for the next solve.
    pub fn set_constant(&mut self, c: f64) {
        self.qp.constant = c;
    }

    /// Set the `k`-th `A` entry (insertion order) for the next solve.
    pub fn set_a(&mut self, k: usize, v: f64) {
        if let Some(e) = self.qp.a.get_mut(k) {
            e.2 = v;
        }
    }

    /// Set `b[row]` for the next solve.
    pub fn set_b(&mut self, row: usize, v: f64) {
        if let Some(b) = self.qp.b.get_mut(row) {
            *b = v;
        }
    }

    /// Let [`ReusableQp::solve`] try the exact dual active-set method before clarabel when the
    /// problem has at most `max_vars` variables (and its Hessian is a positive multiple of the
    /// identity). Off by default.
    pub fn with_active_set_up_to(mut self, max_vars: usize) -> Self {
        self.active_set_max_vars = max_vars;
        self
    }

    /// Solve with the current numbers. If `candidate` is given, satisfies every constraint and makes
    /// the objective's gradient vanish, it is the optimum (the problem is convex) and is returned
    /// without running the interior-point method; the usual case for a safety filter whose nominal
    /// commands are already safe. Then, where enabled, the active-set method
    /// ([`ReusableQp::with_active_set_up_to`]); then clarabel.
    pub fn solve(&mut self, candidate: Option<&[f64]>) -> Result<ReusableStatus, PlacementError> {
        self.qp.check()?;
        self.fast = false;
        if let Some(x) = candidate
            && x.len() == self.qp.n
            && self.is_optimal(x)
        {
            self.x_fast.copy_from_slice(x);
            self.z_fast.iter_mut().for_each(|z| *z = 0.0);
            self.fast = true;
            let objective = self.objective_at(x);
            return Ok(ReusableStatus::Solved { objective, iterations: 0, reduced_accuracy: false });
        }
        if self.qp.n <= self.active_set_max_vars
            && let Some(steps) = self.active_set()
        {
            self.fast = true;
            let objective = self.objective_at(&self.x_fast.clone());
            return Ok(ReusableStatus::Solved { objective, iterations: steps, reduced_accuracy: false });
        }
        self.a_nz.iter_mut().for_each(|v| *v = 0.0);
        for (&nz, e) in self.a_map.iter().zip(&self.qp.a) {
            self.a_nz[nz] += e.2;
        }
        self.q_scratch.copy_from_slice(&self.qp.q);
        let update = self
            .solver
            .update_A(&self.a_nz)
            .and_then(|()| self.solver.update_q(&self.q_scratch))
            .and_then(|()| self.solver.update_b(&self.qp.b));
        update.map_err(|e| PlacementError::Solver { reason: e.to_string() })?;
        self.solver.solve();
        Ok(match map_status(&self.solver) {
            ReusableStatus::Solved { objective, iterations, reduced_accuracy } => ReusableStatus::Solved {
                objective: objective + self.qp.constant,
                iterations,
                reduced_accuracy,
            },
            other => other,
        })
    }

    /// `½ xᵀPx + qᵀx + c`.
    fn objective_at(&self, x: &[f64]) -> f64 {
        let mut objective = self.qp.constant;
        for (qi, xi) in self.qp.q.iter().zip(x) {
            objective += qi * xi;
        }
        for &(i, j, v) in &self.qp.p {
            objective += if i == j { 0.5 * v * x[i] * x[i] } else { v * x[i] * x[j] };
        }
        objective
    }

    /// The active-set method over the nonnegative rows (`aᵀx ≤ b` as `−aᵀx ≥ −b`) from the
    /// unconstrained minimum `x₀ = −q/α` of `P = αI`; on success `x_fast`, `s_fast` and `z_fast`
    /// hold the solution, slacks and multipliers (clarabel's scaling: `Px + q + Aᵀz = 0`) and the
    /// steps are returned. `None` when `P` is not such a multiple, the method gives up, or a cone
    /// does not hold at its solution.
    fn active_set(&mut self) -> Option<u32> {
        let n = self.qp.n;
        let mut diagonal = vec![0.0; n];
        for &(i, j, v) in &self.qp.p {
            if i != j {
                return None;
            }
            diagonal[i] += v;
        }
        let alpha = diagonal[0];
        if alpha.is_nan() || alpha <= 0.0 || diagonal.iter().any(|&d| d != alpha) {
            return None;
        }
        let x0: Vec<f64> = self.qp.q.iter().map(|q| -q / alpha).collect();
        let mut dense = vec![vec![0.0; n]; self.qp.b.len()];
        for &(r, c, v) in &self.qp.a {
            dense[r][c] -= v;
        }
        let (mut rows, mut rhs, mut index) = (Vec::new(), Vec::new(), Vec::new());
        for block in self.qp.blocks.iter().filter(|b| b.cone == Cone::Nonneg) {
            let span = block.first_row..block.first_row + block.rows;
            for (r, row) in span.clone().zip(&mut dense[span]) {
                rows.push(std::mem::take(row));
                rhs.push(-self.qp.b[r]);
                index.push(r);
            }
        }
        let solution = active_set::solve(&x0, &rows, &rhs)?;
        if !self.feasible(&solution.x, active_set::FEASIBILITY_TOL) {
            return None;
        }
        self.x_fast.copy_from_slice(&solution.x);
        self.z_fast.iter_mut().for_each(|z| *z = 0.0);
        // The method's multipliers are those of ‖x − x₀‖² = (2/α)(½xᵀPx + qᵀx) + const.
        for (&r, mu) in index.iter().zip(&solution.multipliers) {
            self.z_fast[r] = 0.5 * alpha * mu;
        }
        Some(solution.steps)
    }

    /// The primal solution of the last solve.
    pub fn x(&self) -> &[f64] {
        if self.fast { &self.x_fast } else { &self.solver.solution.x }
    }

    /// The active constraints of the last solve, written into `out` (its capacity is reused). On
    /// the candidate path the multipliers are zero (the constraint touches but does not push).
    pub fn active_into(&self, out: &mut Vec<ActiveConstraint>) {
        let tol = self.settings.active_tol;
        if self.fast {
            self.qp.collect_active(&self.s_fast, &self.z_fast, &self.all_blocks, tol, out);
        } else {
            self.qp.collect_active(
                &self.solver.solution.s,
                &self.solver.solution.z,
                &self.all_blocks,
                tol,
                out,
            );
        }
    }

    /// Whether `x` is feasible and stationary (‖Px + q‖∞ ≤ 1e-12·(1 + ‖q‖∞)); fills `s_fast`.
    fn is_optimal(&mut self, x: &[f64]) -> bool {
        self.g_scratch.copy_from_slice(&self.qp.q);
        for &(i, j, v) in &self.qp.p {
            self.g_scratch[i] += v * x[j];
            if i != j {
                self.g_scratch[j] += v * x[i];
            }
        }
        let qmax = self.qp.q.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        if self.g_scratch.iter().any(|g| g.abs() > 1e-12 * (1.0 + qmax)) {
            return false;
        }
        self.feasible(x, 0.0)
    }

    /// Whether `x` satisfies every row (the nonnegative ones to within `nonneg_tol`) and cone;
    /// fills `s_fast` with the slacks.
    fn feasible(&mut self, x: &[f64], nonneg_tol: f64) -> bool {
        self.s_fast.copy_from_slice(&self.qp.b);
        for &(r, c, v) in &self.qp.a {
            self.s_fast[r] -= v * x[c];
        }
        self.qp.blocks.iter().all(|block| {
            let rows = &self.s_fast[block.first_row..block.first_row + block.rows];
            match block.cone {
                Cone::Nonneg => rows.iter().all(|s| *s >= -nonneg_tol),
                Cone::Soc(dim) => {
                    rows.chunks_exact(dim).all(|c| c[0] >= c[1..].iter().map(|v| v * v).sum::<f64>().sqrt())
                }
            }
        })
    }

    /// Trace an infeasible last solve to its constraint sets (allocates; failure path only).
    pub fn infeasible_sets(&self) -> Result<Vec<ConstraintSet>, PlacementError> {
        self.qp.infeasible_sets(&self.settings)
    }
}
