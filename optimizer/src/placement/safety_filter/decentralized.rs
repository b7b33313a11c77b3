//! The decentralised filter step: every follower solves its own three-variable problem, so the
//! cost grows with the followers and their close neighbours only, whatever the formation's shape.
//!
//! Each separation row `nᵢⱼᵀ(δᵢ − δⱼ) ≥ −γ(dᵢⱼ − D)` is split in halves, one per follower:
//! `nᵢⱼᵀδᵢ ≥ −γ(dᵢⱼ − D)/2` for i and `−nᵢⱼᵀδⱼ ≥ −γ(dᵢⱼ − D)/2` for j; two steps that satisfy their
//! halves satisfy the row (their sum). Follower i then projects its nominal step onto its half
//! rows, its leader and geofence rows and its speed ball (`qp::projection`, exact), or keeps the
//! nominal step when it already satisfies them. Every row of the full problem holds at the result,
//! so the guarantee is the same as the centralised filter's (and `δ = 0` still satisfies every
//! half row when the previous setpoints were safe, so the steps stay feasible unless the leader
//! runs a follower down); the solution is not the centralised optimum but a feasible point of
//! the same problem, so its objective is never lower (tested). Each follower gives way by half a
//! pair's margin, also to a neighbour that is not moving: the price of deciding alone.
//!
//! Which pairs get rows is the decomposed step's pruning (cell list, rows within reach of the
//! step). Multipliers in the report are the follower problems' (a pair's is the sum of its two
//! halves').
//!
//! ## References
//! - Wang, Ames, Egerstedt, "Safety barrier certificates for collisions-free multirobot systems",
//!   IEEE T-RO 33(3), 2017 (§IV: the decentralised certificates with split responsibility).

use swarmgear_model::Vec3;

use super::super::qp::projection::{HalfSpaceRow, ProjectionError, project};
use super::super::qp::{Cone, Qp};
use super::super::{ConstraintSet, PlacementOutcome};
use super::decomposed::{CandidateRows, Multipliers, Rows, Solves, StepResult};
use super::{SafetyFilterSettings, StepData, StepFailure, StepReport};

/// Buffers kept between steps.
#[derive(Debug, Default)]
pub(super) struct Decentralized {
    candidates: CandidateRows,
    /// Per follower, its half rows: `(pair index, sign of n)` from `start[i]` to `start[i + 1]`.
    start: Vec<usize>,
    halves: Vec<(usize, f64)>,
    delta: Vec<Vec3>,
    rows: Vec<HalfSpaceRow>,
    sets: Vec<ConstraintSet>,
    multipliers: Multipliers,
}

impl Decentralized {
    /// One step; `setpoints` holds the nominal setpoints on entry and the filtered ones on return.
    pub(super) fn step(
        &mut self,
        s: &SafetyFilterSettings,
        fence: &[([f64; 3], f64)],
        d: &StepData<'_>,
        setpoints: &mut [Vec3],
        report: &mut StepReport,
    ) -> Result<(), StepFailure> {
        let n = setpoints.len();
        let rows = Rows { s, fence, d };
        self.candidates.find(&rows)?;
        self.index_halves(n);
        self.multipliers.reset(self.candidates.pairs.len(), n, fence.len());
        self.delta.clear();
        self.delta.extend_from_slice(d.nominal);
        let radius = s.v_max * d.dt;
        let (mut solved, mut iterations) = (0u32, 0u32);
        for i in 0..n {
            let nominal = d.nominal[i];
            if self.nominal_holds(&rows, i, nominal) {
                continue;
            }
            self.follower_rows(&rows, i);
            let p = match project(&nominal, &self.rows, radius) {
                Ok(p) => p,
                Err(ProjectionError::Infeasible) => {
                    return Err(self.conflict(s, radius));
                }
                Err(ProjectionError::NotConverged) => {
                    return Err(StepFailure::NotConverged(format!(
                        "follower {i}'s projection did not finish (degenerate rows)"
                    )));
                }
            };
            solved += 1;
            iterations += p.iterations;
            self.delta[i] = p.x;
            // The report's multipliers are of Σ‖δ − δⁿ‖² (twice the projection's ½‖x − a‖²).
            let m = &mut self.multipliers;
            for (k, (&set, &l)) in self.sets.iter().zip(&p.row_multipliers).enumerate() {
                match set {
                    ConstraintSet::Separation => m.pairs[self.halves[self.start[i] + k].0] += 2.0 * l,
                    ConstraintSet::LeaderSeparation => m.leader[i] = 2.0 * l,
                    ConstraintSet::Geofence => {
                        let first = self.start[i + 1] - self.start[i]
                            + usize::from(self.candidates.leader[i].is_some());
                        m.fence[i * fence.len() + (k - first)] = 2.0 * l;
                    }
                    _ => {}
                }
            }
            // The ball ½μ(‖x‖² − r²) as the cone ‖x‖ ≤ r: multiplier μ·r, doubled likewise.
            m.speed[i] = 2.0 * p.ball_multiplier * radius;
        }
        let solves =
            Solves { iterations, reduced_accuracy: false, qps: solved, largest_qp: usize::from(solved > 0) };
        let result =
            StepResult { pairs: &self.candidates.pairs, leader: &self.candidates.leader, delta: &self.delta };
        result.write(&rows, &self.multipliers, solves, setpoints, report);
        Ok(())
    }

    /// Every follower's half rows, in CSR form.
    fn index_halves(&mut self, n: usize) {
        self.start.clear();
        self.start.resize(n + 1, 0);
        for r in &self.candidates.pairs {
            self.start[r.i + 1] += 1;
            self.start[r.j + 1] += 1;
        }
        for i in 0..n {
            self.start[i + 1] += self.start[i];
        }
        self.halves.clear();
        self.halves.resize(self.start[n], (0, 0.0));
        let mut fill = self.start[..n].to_vec();
        for (k, r) in self.candidates.pairs.iter().enumerate() {
            self.halves[fill[r.i]] = (k, 1.0);
            fill[r.i] += 1;
            self.halves[fill[r.j]] = (k, -1.0);
            fill[r.j] += 1;
        }
    }

    /// Whether follower `i`'s nominal step satisfies its half rows and its own rows (the usual
    /// case: checked without building its problem).
    fn nominal_holds(&self, rows: &Rows<'_>, i: usize, nominal: Vec3) -> bool {
        self.halves[self.start[i]..self.start[i + 1]].iter().all(|&(k, sign)| {
            let r = &self.candidates.pairs[k];
            sign * r.n.dot(&nominal) >= -0.5 * r.rhs
        }) && rows.own_rows_hold(i, nominal, self.candidates.leader[i])
    }

    /// Follower `i`'s rows `gᵀδ ≥ h` (half separation rows, then leader, then geofence) and the
    /// set of each.
    fn follower_rows(&mut self, rows: &Rows<'_>, i: usize) {
        self.rows.clear();
        self.sets.clear();
        for &(k, sign) in &self.halves[self.start[i]..self.start[i + 1]] {
            let r = &self.candidates.pairs[k];
            self.rows.push(HalfSpaceRow { g: r.n * sign, h: -0.5 * r.rhs });
            self.sets.push(ConstraintSet::Separation);
        }
        if let Some((n, rhs)) = self.candidates.leader[i] {
            self.rows.push(HalfSpaceRow { g: n, h: -rhs });
            self.sets.push(ConstraintSet::LeaderSeparation);
        }
        for h in 0..rows.fence.len() {
            let (a, _) = rows.fence[h];
            // γ(c − aᵀs⁻) − aᵀδ ≥ 0.
            let g = -Vec3::new(a[0], a[1], a[2]);
            self.rows.push(HalfSpaceRow { g, h: -rows.fence_slack(i, h, Vec3::zeros()) });
            self.sets.push(ConstraintSet::Geofence);
        }
    }

    /// Why the current follower's problem has no solution: its rows and speed cone as a QP, whose
    /// deletion filter (`Qp::solve`, the one every placement problem uses) names the sets that
    /// remain infeasible together.
    fn conflict(&self, s: &SafetyFilterSettings, radius: f64) -> StepFailure {
        let mut qp = Qp::new(3);
        for k in 0..3 {
            qp.add_p(k, k, 2.0);
        }
        for set in [ConstraintSet::Separation, ConstraintSet::LeaderSeparation, ConstraintSet::Geofence] {
            qp.begin(set, Cone::Nonneg);
            // gᵀδ ≥ h as the QP's −gᵀδ ≤ −h.
            for (r, _) in self.rows.iter().zip(&self.sets).filter(|(_, rs)| **rs == set) {
                qp.row(&[(0, -r.g.x), (1, -r.g.y), (2, -r.g.z)], -r.h);
            }
        }
        qp.begin(ConstraintSet::Speed, Cone::Soc(4));
        qp.row(&[], radius);
        for k in 0..3 {
            qp.row(&[(k, -1.0)], 0.0);
        }
        match qp.solve(&s.solver) {
            Ok(PlacementOutcome::Infeasible { constraint_sets }) => StepFailure::Infeasible(constraint_sets),
            Ok(PlacementOutcome::Solved(_)) => StepFailure::NotConverged(
                "the projection found the follower's rows infeasible, the interior-point check did not"
                    .into(),
            ),
            Ok(PlacementOutcome::NotConverged { iterations, reason }) => {
                StepFailure::NotConverged(format!("{reason} after {iterations} iterations"))
            }
            Err(e) => StepFailure::Input(e),
        }
    }
}
