//! Slot placement's QP solved on a working set of its rows.
//!
//! The unconstrained optimum is the template itself, and at a good template most rows are slack:
//! of a 1000-follower grid's separation, range, keep-out and altitude rows only the pairs closer
//! than `d_min` and the slots outside the range bind. So the QP is first solved with the rows the
//! template violates; every other row is then evaluated at the result, the violated ones join, and
//! the QP is solved again, until no row outside the set is violated. The result solves a relaxation
//! and satisfies every row, so it is the full problem's optimum (the objective is strictly convex):
//! the same solution, to solver tolerance, with a fraction of the rows in each factorisation.
//! Clarabel 0.11 has no warm start (every solve starts from its own initial point), so a round
//! costs a full interior-point solve; rounds are few (two or three on a grid) because a round adds
//! every row its result violates. When a working set is infeasible the full problem is solved, so
//! the infeasible sets reported are exactly those of the full problem's deletion filter.
//!
//! ## References
//! - Nocedal, Wright, *Numerical Optimization*, 2nd ed., Springer 2006, §16.5 (working sets);
//!   Dantzig, Wolfe, "Decomposition principle for linear programs", Oper. Res. 8(1), 1960
//!   (constraint generation).

use swarmgear_model::Vec3;

use super::super::qp::{Cone, Qp};
use super::super::{ActiveConstraint, ConstraintSet, PlacementError, PlacementOutcome, Solved};
use super::SlotSettings;

/// Every row of a slot-placement problem, in the variables `yᵢ = xᵢ − p_L`.
pub(super) struct Rows<'a> {
    leader: Vec3,
    template: &'a [Vec3],
    settings: &'a SlotSettings,
    /// Separation rows: pair and unit direction `nᵢⱼ` of the template.
    pairs: Vec<(usize, usize, Vec3)>,
    halfspaces: &'a [([f64; 3], f64)],
}

/// Which rows are in the QP, by set and index (as the active constraints are indexed).
#[derive(Debug, Clone)]
struct Working {
    pairs: Vec<bool>,
    range: Vec<bool>,
    keep_out: Vec<bool>,
    altitude: Vec<bool>,
}

impl<'a> Rows<'a> {
    pub(super) fn new(
        leader: Vec3,
        template: &'a [Vec3],
        settings: &'a SlotSettings,
        pairs: &[(usize, usize)],
        halfspaces: &'a [([f64; 3], f64)],
    ) -> Self {
        let pairs = pairs
            .iter()
            .map(|&(i, j)| {
                let d = template[i] - template[j];
                (i, j, d / d.norm())
            })
            .collect();
        Self { leader, template, settings, pairs, halfspaces }
    }

    /// Solve by working sets; the solution is the stacked `yᵢ`.
    pub(super) fn solve(&self) -> Result<PlacementOutcome<Vec<f64>>, PlacementError> {
        let y: Vec<f64> = self.template.iter().flat_map(|o| [o.x, o.y, o.z]).collect();
        let mut working = self.empty_working();
        self.add_violated(&y, &mut working);
        let (mut iterations, mut reduced) = (0, false);
        loop {
            let solved = match self.qp(&working).solve(&self.settings.solver)? {
                PlacementOutcome::Solved(s) => s,
                // The infeasible sets (and any failure) are the full problem's.
                _ => return self.qp(&Working::all(&working)).solve(&self.settings.solver),
            };
            iterations += solved.iterations;
            reduced |= solved.reduced_accuracy;
            if !self.add_violated(&solved.solution, &mut working) {
                let active = self.active(&solved.solution, &working, &solved.active);
                return Ok(PlacementOutcome::Solved(Solved {
                    solution: solved.solution,
                    objective: solved.objective,
                    active,
                    iterations,
                    reduced_accuracy: reduced,
                }));
            }
        }
    }

    /// No row working yet.
    fn empty_working(&self) -> Working {
        let n = self.template.len();
        Working {
            pairs: vec![false; self.pairs.len()],
            range: vec![false; if self.settings.max_range.is_some() { n } else { 0 }],
            keep_out: vec![false; n * self.halfspaces.len()],
            altitude: vec![false; if self.settings.altitude.is_some() { 2 * n } else { 0 }],
        }
    }

    /// Solve the full problem in one QP (every row), the reference the working set is measured
    /// against.
    pub(super) fn solve_full(&self) -> Result<PlacementOutcome<Vec<f64>>, PlacementError> {
        let all = Working::all(&self.empty_working());
        Ok(match self.qp(&all).solve(&self.settings.solver)? {
            PlacementOutcome::Solved(s) => {
                let active = self.active(&s.solution, &all, &s.active);
                PlacementOutcome::Solved(Solved { active, ..s })
            }
            other => other,
        })
    }

    fn y(x: &[f64], i: usize) -> Vec3 {
        Vec3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2])
    }

    /// The slack of every row at `x`, in index order within each set.
    fn slacks(&self, x: &[f64], mut visit: impl FnMut(ConstraintSet, usize, f64)) {
        let s = self.settings;
        for (k, &(i, j, nrm)) in self.pairs.iter().enumerate() {
            visit(ConstraintSet::Separation, k, nrm.dot(&(Self::y(x, i) - Self::y(x, j))) - s.d_min);
        }
        let n = self.template.len();
        if let Some(r) = s.max_range {
            for i in 0..n {
                visit(ConstraintSet::Range, i, r - Self::y(x, i).norm());
            }
        }
        let nh = self.halfspaces.len();
        for i in 0..n {
            let p = self.leader + Self::y(x, i);
            for (h, (a, c)) in self.halfspaces.iter().enumerate() {
                visit(ConstraintSet::KeepOut, i * nh + h, c - (a[0] * p.x + a[1] * p.y + a[2] * p.z));
            }
        }
        if let Some([lo, hi]) = s.altitude {
            for i in 0..n {
                let z = self.leader.z + x[3 * i + 2];
                visit(ConstraintSet::Altitude, 2 * i, z - lo);
                visit(ConstraintSet::Altitude, 2 * i + 1, hi - z);
            }
        }
    }

    /// Add every row violated at `x` to the working set; whether any was added.
    fn add_violated(&self, x: &[f64], w: &mut Working) -> bool {
        let mut added = false;
        self.slacks(x, |set, k, slack| {
            let slot = w.slot(set, k);
            if slack < 0.0 && !*slot {
                *slot = true;
                added = true;
            }
        });
        added
    }

    /// Active rows at the solution: the QP's (with its multipliers) mapped to the full problem's
    /// indices, and the rows outside the working set that touch (multiplier zero).
    fn active(&self, x: &[f64], w: &Working, qp_active: &[ActiveConstraint]) -> Vec<ActiveConstraint> {
        let mut index_of: Vec<(ConstraintSet, Vec<usize>)> = Vec::new();
        for (set, flags) in w.sets() {
            index_of.push((set, flags.iter().enumerate().filter(|(_, f)| **f).map(|(k, _)| k).collect()));
        }
        let mut out: Vec<ActiveConstraint> = qp_active
            .iter()
            .filter_map(|a| {
                let (_, idx) = index_of.iter().find(|(set, _)| *set == a.set)?;
                Some(ActiveConstraint { set: a.set, index: *idx.get(a.index)?, multiplier: a.multiplier })
            })
            .collect();
        let tol = self.settings.solver.active_tol;
        let mut w = w.clone();
        self.slacks(x, |set, k, slack| {
            let slot = w.slot(set, k);
            if !*slot && slack <= tol {
                out.push(ActiveConstraint { set, index: k, multiplier: 0.0 });
            }
            *slot = true;
        });
        out.sort_by_key(|a| (a.set, a.index));
        out
    }

    /// The QP with the working set's rows, blocks in the same order as the full problem's.
    fn qp(&self, w: &Working) -> Qp {
        let n = self.template.len();
        let x = |i: usize, k: usize| 3 * i + k;
        let mut qp = Qp::new(3 * n);
        for (i, o) in self.template.iter().enumerate() {
            for k in 0..3 {
                qp.add_p(x(i, k), x(i, k), 2.0);
                qp.add_q(x(i, k), -2.0 * o[k]);
            }
            qp.add_constant(o.norm_squared());
        }
        let s = self.settings;
        let leader = self.leader;
        qp.begin(ConstraintSet::Separation, Cone::Nonneg);
        let mut coeffs = Vec::with_capacity(6);
        for (&(i, j, nrm), _) in self.pairs.iter().zip(&w.pairs).filter(|(_, on)| **on) {
            coeffs.clear();
            coeffs.extend((0..3).map(|k| (x(i, k), -nrm[k])));
            coeffs.extend((0..3).map(|k| (x(j, k), nrm[k])));
            qp.row(&coeffs, -s.d_min);
        }
        if let Some(r) = s.max_range {
            qp.begin(ConstraintSet::Range, Cone::Soc(4));
            for i in (0..n).filter(|&i| w.range[i]) {
                qp.row(&[], r);
                for k in 0..3 {
                    qp.row(&[(x(i, k), -1.0)], 0.0);
                }
            }
        }
        let nh = self.halfspaces.len();
        if nh > 0 {
            qp.begin(ConstraintSet::KeepOut, Cone::Nonneg);
            for i in 0..n {
                for (h, (a, c)) in self.halfspaces.iter().enumerate() {
                    if w.keep_out[i * nh + h] {
                        let rhs = c - (a[0] * leader.x + a[1] * leader.y + a[2] * leader.z);
                        coeffs.clear();
                        coeffs.extend((0..3).map(|k| (x(i, k), a[k])));
                        qp.row(&coeffs, rhs);
                    }
                }
            }
        }
        if let Some([lo, hi]) = s.altitude {
            qp.begin(ConstraintSet::Altitude, Cone::Nonneg);
            for i in 0..n {
                if w.altitude[2 * i] {
                    qp.row(&[(x(i, 2), -1.0)], leader.z - lo);
                }
                if w.altitude[2 * i + 1] {
                    qp.row(&[(x(i, 2), 1.0)], hi - leader.z);
                }
            }
        }
        qp
    }
}

impl Working {
    fn all(w: &Working) -> Working {
        let on = |v: &Vec<bool>| vec![true; v.len()];
        Working {
            pairs: on(&w.pairs),
            range: on(&w.range),
            keep_out: on(&w.keep_out),
            altitude: on(&w.altitude),
        }
    }

    fn sets(&self) -> [(ConstraintSet, &Vec<bool>); 4] {
        [
            (ConstraintSet::Separation, &self.pairs),
            (ConstraintSet::Range, &self.range),
            (ConstraintSet::KeepOut, &self.keep_out),
            (ConstraintSet::Altitude, &self.altitude),
        ]
    }

    fn slot(&mut self, set: ConstraintSet, k: usize) -> &mut bool {
        match set {
            ConstraintSet::Separation => &mut self.pairs[k],
            ConstraintSet::Range => &mut self.range[k],
            ConstraintSet::KeepOut => &mut self.keep_out[k],
            _ => &mut self.altitude[k],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::placement::scenarios::slot_grid;
    use crate::placement::slots::neighbour_pairs;

    /// The working-set solve against the full QP on grids where separation, range and altitude
    /// bind: same slots, objective and active rows.
    #[test]
    fn working_set_matches_the_full_problem() {
        for (n, range, ceiling) in [(16, 1.2, 3.0), (49, 2.5, 1.505)] {
            let (template, mut settings) = slot_grid(n);
            settings.altitude = Some([0.5, ceiling]);
            settings.max_range = Some(range);
            // Tight tolerances, so "the same solution to solver tolerance" is a sharp statement.
            settings.solver.tol_gap = 1e-10;
            settings.solver.tol_feas = 1e-10;
            let leader = Vec3::new(0.0, 0.0, 1.5);
            let pairs = neighbour_pairs(&template, settings.neighbourhood).unwrap();
            let rows = Rows::new(leader, &template, &settings, &pairs, &[]);
            let fast = rows.solve().unwrap();
            let full = rows.solve_full().unwrap();
            let (Some(a), Some(b)) = (fast.solved(), full.solved()) else {
                panic!("n = {n}: {fast:?} / {full:?}")
            };
            let gap = a.solution.iter().zip(&b.solution).fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()));
            // Interior-point primal accuracy is about the square root of the gap tolerance.
            assert!(gap < 1e-5, "n = {n}: slots differ by {gap} m");
            assert!((a.objective - b.objective).abs() < 1e-6 * (1.0 + b.objective));
            let key = |s: &Solved<Vec<f64>>| s.active.iter().map(|c| (c.set, c.index)).collect::<Vec<_>>();
            assert_eq!(key(a), key(b), "n = {n}");
            assert!(key(a).iter().any(|c| c.0 == ConstraintSet::Separation));
            assert!(key(a).iter().any(|c| c.0 == ConstraintSet::Range));
        }
    }
}
