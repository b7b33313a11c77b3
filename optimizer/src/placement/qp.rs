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

mod active_set;
pub(crate) mod projection;
mod reusable;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use super::{ActiveConstraint, ConstraintSet, PlacementError, PlacementOutcome, Solved, SolverSettings};
pub(crate) use reusable::{ReusableQp, ReusableStatus};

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
mod tests;
