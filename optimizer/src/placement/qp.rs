//! The one place where placement problems become clarabel problems: rows grouped in blocks named by
//! their [`ConstraintSet`], dimensions and finiteness checked when the solver is built, clarabel's
//! status mapped to a [`PlacementOutcome`], and infeasibility traced to the sets that cause it.
//!
//! A problem is `min ½ xᵀPx + qᵀx + c` subject to `A x + s = b`, `s ∈ K`, with `K` a product of
//! nonnegative orthants (rows `aᵀx ≤ b`) and second-order cones (`s = (t, v)`, `‖v‖ ≤ t`).
//!
//! Infeasibility is explained with the deletion filter: drop one set at a time and keep it dropped
//! if the rest is still infeasible. What remains is an irreducible infeasible subset of the sets.
//!
//! ## References
//! - Goulart, Chen, "Clarabel: An interior-point solver for conic programs with quadratic
//!   objectives", arXiv:2405.12762 (2024).
//! - Chinneck, Dravnieks, "Locating minimal infeasible constraint sets in linear programs",
//!   ORSA Journal on Computing 3(2), 1991 (the deletion filter).

#![allow(non_snake_case)] // P, A, q, b: the solver's own names, kept inside this module only

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use super::{ActiveConstraint, ConstraintSet, PlacementError, PlacementOutcome, Solved, SolverSettings};

/// The cone of one block of rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Cone {
    /// Each row is `aᵀx ≤ b`.
    Nonneg,
    /// Consecutive groups of `dim` rows, each group `s = b − A x` in a second-order cone.
    Soc(usize),
}

/// Where a row's coefficients were stored, for later in-place updates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct RowRef {
    /// Global row index (index into `b`).
    pub row: usize,
    /// Index of the row's first coefficient among all `A` entries, in insertion order.
    pub first_entry: usize,
}

/// A conic QP under assembly, in triplet form.
#[derive(Debug, Clone)]
pub(crate) struct Qp {
    n: usize,
    p: Vec<(usize, usize, f64)>,
    q: Vec<f64>,
    constant: f64,
    a: Vec<(usize, usize, f64)>,
    b: Vec<f64>,
    blocks: Vec<Block>,
}

/// A problem built once and re-solved with new numbers in the same sparsity pattern (no allocation
/// per solve).
pub(crate) struct ReusableQp {
    qp: Qp,
    a_map: Vec<usize>,
    a_nz: Vec<f64>,
    q_scratch: Vec<f64>,
    all_blocks: Vec<bool>,
    // Fast path: a candidate that is feasible and makes the gradient vanish is the optimum.
    fast: bool,
    x_fast: Vec<f64>,
    s_fast: Vec<f64>,
    z_zero: Vec<f64>,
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

#[derive(Debug, Clone, Copy)]
struct Block {
    set: ConstraintSet,
    cone: Cone,
    first_row: usize,
    rows: usize,
}

impl Qp {
    /// An empty problem over `n` variables.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            p: Vec::new(),
            q: vec![0.0; n],
            constant: 0.0,
            a: Vec::new(),
            b: Vec::new(),
            blocks: Vec::new(),
        }
    }

    /// Add `v` to `P[i][j]` and `P[j][i]` (so the objective gains `v·xᵢxⱼ` for i ≠ j, `½v·xᵢ²` for i = j).
    pub fn add_p(&mut self, i: usize, j: usize, v: f64) {
        self.p.push((i.min(j), i.max(j), v));
    }

    /// Add `v` to `q[i]`.
    pub fn add_q(&mut self, i: usize, v: f64) {
        if let Some(qi) = self.q.get_mut(i) {
            *qi += v;
        } else {
            // Checked at build time: remember the bad index as an out-of-range P entry.
            self.p.push((i, i, f64::NAN));
        }
    }

    /// Add a constant to the objective (so reported objectives are true squared deviations).
    pub fn add_constant(&mut self, c: f64) {
        self.constant += c;
    }

    /// Start a new block of rows of the given set and cone.
    pub fn begin(&mut self, set: ConstraintSet, cone: Cone) {
        let first_row = self.b.len();
        self.blocks.push(Block { set, cone, first_row, rows: 0 });
    }

    /// Append a row `Σ coeffs·x (+ s) = rhs` to the current block.
    pub fn row(&mut self, coeffs: &[(usize, f64)], rhs: f64) -> RowRef {
        let row = self.b.len();
        let first_entry = self.a.len();
        self.a.extend(coeffs.iter().map(|&(col, v)| (row, col, v)));
        self.b.push(rhs);
        if let Some(block) = self.blocks.last_mut() {
            block.rows += 1;
        }
        RowRef { row, first_entry }
    }

    /// Solve; on infeasibility, find an irreducible infeasible subset of the constraint sets.
    pub fn solve(&self, settings: &SolverSettings) -> Result<PlacementOutcome<Vec<f64>>, PlacementError> {
        let all = vec![true; self.blocks.len()];
        let mut solver = self.build(&all, settings, true)?;
        solver.solve();
        match map_status(&solver) {
            ReusableStatus::Solved { objective, iterations, reduced_accuracy } => {
                let mut active = Vec::new();
                self.collect_active(
                    &solver.solution.s,
                    &solver.solution.z,
                    &all,
                    settings.active_tol,
                    &mut active,
                );
                Ok(PlacementOutcome::Solved(Solved {
                    solution: solver.solution.x.clone(),
                    objective: objective + self.constant,
                    active,
                    iterations,
                    reduced_accuracy,
                }))
            }
            ReusableStatus::Infeasible => {
                Ok(PlacementOutcome::Infeasible { constraint_sets: self.infeasible_sets(settings)? })
            }
            ReusableStatus::NotConverged { iterations, reason } => {
                Ok(PlacementOutcome::NotConverged { iterations, reason })
            }
        }
    }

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
            z_zero: vec![0.0; self.b.len()],
            g_scratch: vec![0.0; self.n],
            qp: self,
            a_map,
            a_nz: vec![0.0; a_nz],
            solver,
            settings: *settings,
        })
    }

    fn build(
        &self,
        keep: &[bool],
        settings: &SolverSettings,
        equilibrate: bool,
    ) -> Result<DefaultSolver<f64>, PlacementError> {
        self.check()?;
        let mut row_map = vec![usize::MAX; self.b.len()];
        let mut b = Vec::with_capacity(self.b.len());
        let mut cones = Vec::new();
        for (block, _) in self.blocks.iter().zip(keep).filter(|(_, k)| **k) {
            let rows = block.first_row..block.first_row + block.rows;
            for (slot, &rhs) in row_map[rows.clone()].iter_mut().zip(&self.b[rows]) {
                *slot = b.len();
                b.push(rhs);
            }
            match block.cone {
                Cone::Nonneg if block.rows > 0 => cones.push(SupportedConeT::NonnegativeConeT(block.rows)),
                Cone::Soc(dim) => {
                    for _ in 0..block.rows / dim {
                        cones.push(SupportedConeT::SecondOrderConeT(dim));
                    }
                }
                Cone::Nonneg => {}
            }
        }
        let a: Vec<(usize, usize, f64)> = self
            .a
            .iter()
            .filter(|(r, _, _)| row_map[*r] != usize::MAX)
            .map(|&(r, c, v)| (row_map[r], c, v))
            .collect();
        let (A, _) = csc_with_map(b.len(), self.n, &a);
        let (P, _) = csc_with_map(self.n, self.n, &self.p);
        let s = DefaultSettings {
            max_iter: settings.max_iter,
            verbose: false,
            tol_gap_abs: settings.tol_gap,
            tol_gap_rel: settings.tol_gap,
            tol_feas: settings.tol_feas,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            equilibrate_enable: equilibrate,
            ..DefaultSettings::default()
        };
        DefaultSolver::new(&P, &self.q, &A, &b, &cones, s)
            .map_err(|e| PlacementError::Solver { reason: e.to_string() })
    }

    /// Dimension and finiteness checks, so clarabel never sees inconsistent data.
    fn check(&self) -> Result<(), PlacementError> {
        let m = self.b.len();
        let bad = |reason: String| Err(PlacementError::Solver { reason });
        if let Some(&(i, j, _)) = self.p.iter().find(|(i, j, _)| *i >= self.n || *j >= self.n) {
            return bad(format!("P entry ({i}, {j}) outside {0}×{0}", self.n));
        }
        if let Some(&(r, c, _)) = self.a.iter().find(|(r, c, _)| *r >= m || *c >= self.n) {
            return bad(format!("A entry ({r}, {c}) outside {m}×{}", self.n));
        }
        for block in &self.blocks {
            if let Cone::Soc(dim) = block.cone
                && (dim < 2 || block.rows % dim != 0)
            {
                return bad(format!("{:?}: {} rows do not fill cones of size {dim}", block.set, block.rows));
            }
        }
        let covered: usize = self.blocks.iter().map(|b| b.rows).sum();
        if covered != m || self.blocks.first().is_some_and(|b| b.first_row != 0) {
            return bad(format!("{m} rows but blocks cover {covered}"));
        }
        let finite = self.p.iter().all(|e| e.2.is_finite())
            && self.a.iter().all(|e| e.2.is_finite())
            && self.q.iter().chain(&self.b).all(|v| v.is_finite());
        if !finite {
            return Err(PlacementError::NonFinite { what: "assembled problem data".into() });
        }
        Ok(())
    }

    fn collect_active(&self, s: &[f64], z: &[f64], keep: &[bool], tol: f64, out: &mut Vec<ActiveConstraint>) {
        out.clear();
        let mut row = 0;
        for (block, _) in self.blocks.iter().zip(keep).filter(|(_, k)| **k) {
            match block.cone {
                Cone::Nonneg => {
                    for k in 0..block.rows {
                        if s[row + k] <= tol {
                            out.push(ActiveConstraint { set: block.set, index: k, multiplier: z[row + k] });
                        }
                    }
                }
                Cone::Soc(dim) => {
                    for k in 0..block.rows / dim {
                        let c = row + k * dim;
                        let tail = s[c + 1..c + dim].iter().map(|v| v * v).sum::<f64>().sqrt();
                        if s[c] - tail <= tol {
                            out.push(ActiveConstraint { set: block.set, index: k, multiplier: z[c] });
                        }
                    }
                }
            }
            row += block.rows;
        }
    }

    /// The deletion filter over constraint sets.
    fn infeasible_sets(&self, settings: &SolverSettings) -> Result<Vec<ConstraintSet>, PlacementError> {
        let mut sets: Vec<ConstraintSet> = self.blocks.iter().map(|b| b.set).collect();
        sets.sort();
        sets.dedup();
        let mut kept = sets.clone();
        for set in sets {
            let trial: Vec<ConstraintSet> = kept.iter().copied().filter(|s| *s != set).collect();
            let keep: Vec<bool> = self.blocks.iter().map(|b| trial.contains(&b.set)).collect();
            let mut solver = self.build(&keep, settings, true)?;
            solver.solve();
            if map_status(&solver) == ReusableStatus::Infeasible {
                kept = trial;
            }
        }
        Ok(kept)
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

    /// Solve with the current numbers. If `candidate` is given, satisfies every constraint and makes
    /// the objective's gradient vanish, it is the optimum (the problem is convex) and is returned
    /// without running the interior-point method; the usual case for a safety filter whose nominal
    /// commands are already safe.
    pub fn solve(&mut self, candidate: Option<&[f64]>) -> Result<ReusableStatus, PlacementError> {
        self.qp.check()?;
        self.fast = false;
        if let Some(x) = candidate
            && x.len() == self.qp.n
            && self.is_optimal(x)
        {
            self.x_fast.copy_from_slice(x);
            self.fast = true;
            let mut objective = self.qp.constant;
            for (qi, xi) in self.qp.q.iter().zip(x) {
                objective += qi * xi;
            }
            for &(i, j, v) in &self.qp.p {
                objective += if i == j { 0.5 * v * x[i] * x[i] } else { v * x[i] * x[j] };
            }
            return Ok(ReusableStatus::Solved { objective, iterations: 0, reduced_accuracy: false });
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

    /// The primal solution of the last solve.
    pub fn x(&self) -> &[f64] {
        if self.fast { &self.x_fast } else { &self.solver.solution.x }
    }

    /// The active constraints of the last solve, written into `out` (its capacity is reused). On
    /// the fast path the multipliers are zero (the constraint touches but does not push).
    pub fn active_into(&self, out: &mut Vec<ActiveConstraint>) {
        let tol = self.settings.active_tol;
        if self.fast {
            self.qp.collect_active(&self.s_fast, &self.z_zero, &self.all_blocks, tol, out);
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
        self.s_fast.copy_from_slice(&self.qp.b);
        for &(r, c, v) in &self.qp.a {
            self.s_fast[r] -= v * x[c];
        }
        self.qp.blocks.iter().all(|block| {
            let rows = &self.s_fast[block.first_row..block.first_row + block.rows];
            match block.cone {
                Cone::Nonneg => rows.iter().all(|s| *s >= 0.0),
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

fn map_status(solver: &DefaultSolver<f64>) -> ReusableStatus {
    let sol = &solver.solution;
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => ReusableStatus::Solved {
            objective: sol.obj_val,
            iterations: sol.iterations,
            reduced_accuracy: sol.status == SolverStatus::AlmostSolved,
        },
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => ReusableStatus::Infeasible,
        other => ReusableStatus::NotConverged { iterations: sol.iterations, reason: format!("{other:?}") },
    }
}

/// Compressed-sparse-column matrix from triplets (duplicates summed), and for each triplet the
/// index of the stored value it lands in.
fn csc_with_map(m: usize, n: usize, entries: &[(usize, usize, f64)]) -> (CscMatrix<f64>, Vec<usize>) {
    let mut order: Vec<usize> = (0..entries.len()).collect();
    order.sort_by_key(|&k| (entries[k].1, entries[k].0));
    let mut map = vec![0; entries.len()];
    let mut colptr = vec![0; n + 1];
    let mut rowval: Vec<usize> = Vec::with_capacity(order.len());
    let mut nzval: Vec<f64> = Vec::with_capacity(order.len());
    let mut last: Option<(usize, usize)> = None;
    for &k in &order {
        let (r, c, v) = entries[k];
        if last == Some((r, c)) {
            if let Some(tail) = nzval.last_mut() {
                *tail += v;
            }
        } else {
            rowval.push(r);
            nzval.push(v);
            colptr[c + 1] += 1;
            last = Some((r, c));
        }
        map[k] = nzval.len() - 1;
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    (CscMatrix::new(m, n, colptr, rowval, nzval), map)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min ½‖x − (2, 2)‖² s.t. x₀ + x₁ ≤ 2  →  x = (1, 1), objective 1.
    #[test]
    fn small_qp_matches_hand_solution() {
        let mut qp = Qp::new(2);
        for i in 0..2 {
            qp.add_p(i, i, 1.0);
            qp.add_q(i, -2.0);
        }
        qp.add_constant(4.0);
        qp.begin(ConstraintSet::KeepOut, Cone::Nonneg);
        qp.row(&[(0, 1.0), (1, 1.0)], 2.0);
        let out = qp.solve(&SolverSettings::default()).unwrap();
        let s = out.solved().unwrap();
        assert!((s.solution[0] - 1.0).abs() < 1e-6 && (s.solution[1] - 1.0).abs() < 1e-6);
        assert!((s.objective - 1.0).abs() < 1e-6);
        assert_eq!(s.active.len(), 1);
        assert!((s.active[0].multiplier - 1.0).abs() < 1e-5);
    }

    #[test]
    fn deletion_filter_names_the_conflicting_sets() {
        // x ≤ −1 (keep-out) with x ≥ 0 (altitude); an unrelated SOC ‖x‖ ≤ 5 (range) is feasible.
        let mut qp = Qp::new(1);
        qp.add_p(0, 0, 1.0);
        qp.begin(ConstraintSet::KeepOut, Cone::Nonneg);
        qp.row(&[(0, 1.0)], -1.0);
        qp.begin(ConstraintSet::Altitude, Cone::Nonneg);
        qp.row(&[(0, -1.0)], 0.0);
        qp.begin(ConstraintSet::Range, Cone::Soc(2));
        qp.row(&[], 5.0);
        qp.row(&[(0, -1.0)], 0.0);
        let out = qp.solve(&SolverSettings::default()).unwrap();
        assert_eq!(
            out,
            PlacementOutcome::Infeasible {
                constraint_sets: vec![ConstraintSet::KeepOut, ConstraintSet::Altitude]
            }
        );
    }

    #[test]
    fn bad_assembly_is_an_error_not_a_panic() {
        let mut qp = Qp::new(1);
        qp.begin(ConstraintSet::Range, Cone::Soc(3));
        qp.row(&[(0, 1.0)], 1.0);
        assert!(matches!(qp.solve(&SolverSettings::default()), Err(PlacementError::Solver { .. })));
        let mut qp = Qp::new(1);
        qp.begin(ConstraintSet::KeepOut, Cone::Nonneg);
        qp.row(&[(3, 1.0)], 1.0);
        assert!(matches!(qp.solve(&SolverSettings::default()), Err(PlacementError::Solver { .. })));
        let mut qp = Qp::new(1);
        qp.add_q(0, f64::NAN);
        assert!(matches!(qp.solve(&SolverSettings::default()), Err(PlacementError::NonFinite { .. })));
    }

    #[test]
    fn reusable_qp_resolves_with_new_numbers() {
        let mut qp = Qp::new(1);
        qp.add_p(0, 0, 1.0);
        qp.begin(ConstraintSet::KeepOut, Cone::Nonneg);
        let r = qp.row(&[(0, 1.0)], 1.0);
        let mut re = qp.into_reusable(&SolverSettings::default()).unwrap();
        for target in [0.5, 3.0, -2.0] {
            re.set_q(0, -target);
            re.set_b(r.row, 1.0);
            assert!(matches!(re.solve(None).unwrap(), ReusableStatus::Solved { .. }));
            assert!((re.x()[0] - target.min(1.0)).abs() < 1e-6);
            // The unconstrained minimiser is taken as is only when it is feasible.
            let status = re.solve(Some(&[target])).unwrap();
            assert_eq!(matches!(status, ReusableStatus::Solved { iterations: 0, .. }), target <= 1.0);
            assert!((re.x()[0] - target.min(1.0)).abs() < 1e-6);
        }
        re.set_a(r.first_entry, 0.0);
        re.set_b(r.row, -1.0);
        assert_eq!(re.solve(Some(&[-2.0])).unwrap(), ReusableStatus::Infeasible);
        assert_eq!(re.infeasible_sets().unwrap(), vec![ConstraintSet::KeepOut]);
    }
}
