//! The filter step at scale: the same QP as the all-in-one step, solved as independent small QPs.
//!
//! 1. **Pruning.** A separation row `nᵢⱼᵀ(δᵢ − δⱼ) ≥ −γ(dᵢⱼ − D)` can only bind when
//!    `γ(dᵢⱼ − D) < 2·v_max·dt`: the speed cones already bound its left side below by
//!    `−2·v_max·dt`. Rows farther apart than `r = min(pair_range, D + (2·v_max·dt + active_tol)/γ)`
//!    are implied by the speed cones, so dropping them changes neither the solution nor the
//!    reported active set; the pairs within `r` (the candidates) come from a cell list
//!    ([`super::pairs`]) in O(n log n + pairs).
//! 2. **Working set.** The QP's objective is a sum over followers and every row other than a
//!    separation row involves one follower, so followers joined by no separation row are
//!    independent problems. The working set starts with the candidate rows the nominal step
//!    violates; a follower with none and with its own rows (speed, leader, geofence) satisfied
//!    keeps its nominal step with no QP at all.
//! 3. **Clusters.** The connected components of the working rows (union–find) are solved as
//!    separate QPs, each with its members' own rows: a cluster of up to eight followers first by
//!    the exact dual active-set method over its linear rows, kept when its solution leaves every
//!    speed cone inactive ([`ReusableQp::with_active_set_up_to`]); otherwise, and for larger
//!    clusters, by clarabel.
//! 4. **Check.** Every candidate row outside the working set is evaluated at the result; any that
//!    is violated joins the working set, and only the clusters it touches are solved again.
//!
//! The result solves a relaxation of the full problem (fewer rows) and satisfies every row of
//! it, so it is the full problem's optimum (the objective is strictly convex): the same solution,
//! to solver tolerance, as the all-in-one step, with the same guarantees. The loop ends because
//! the working set only grows; in practice after one or two rounds.
//!
//! ## References
//! - Wang, Ames, Egerstedt, "Safety barrier certificates for collisions-free multirobot systems",
//!   IEEE T-RO 33(3), 2017 (decentralised filters on the pairs that can conflict).
//! - Nocedal, Wright, *Numerical Optimization*, 2nd ed., Springer 2006, §16.5 (working sets).

use swarmgear_model::Vec3;

use super::super::qp::{Cone, Qp, ReusableQp, ReusableStatus};
use super::super::{ActiveConstraint, ConstraintSet};
use super::pairs::{CellList, Near};
use super::{SafetyFilterSettings, StepData, StepFailure, StepReport};

/// Buffers kept between steps (the no-conflict path allocates nothing once they have grown).
#[derive(Debug, Default)]
pub(super) struct Decomposed {
    candidates: CandidateRows,
    delta: Vec<Vec3>,
    needs_qp: Vec<bool>,
    involved: Vec<bool>,
    parent: Vec<usize>,
    dirty: Vec<bool>,
    cluster_of: Vec<usize>,
    multipliers: Multipliers,
    solvers: Vec<ReusableQp>,
    active: Vec<ActiveConstraint>,
}

/// Cluster shapes whose solvers are kept between steps.
const SOLVER_CACHE: usize = 32;

/// Clusters of at most this many followers (three variables each) try the exact active-set
/// method before clarabel ([`ReusableQp::with_active_set_up_to`]).
const SMALL_CLUSTER: usize = 8;

/// A candidate separation row `rhs + nᵀ(δᵢ − δⱼ) ≥ 0` (n from j's previous setpoint to i's).
#[derive(Debug, Clone, Copy)]
pub(super) struct PairRow {
    pub(super) i: usize,
    pub(super) j: usize,
    pub(super) n: Vec3,
    pub(super) rhs: f64,
    /// In the decomposed step's working set.
    working: bool,
}

/// Multipliers of every row, for the report (zero for rows no problem held).
#[derive(Debug, Default)]
pub(super) struct Multipliers {
    pub(super) pairs: Vec<f64>,
    pub(super) leader: Vec<f64>,
    pub(super) speed: Vec<f64>,
    pub(super) fence: Vec<f64>,
}

impl Multipliers {
    /// Zero multipliers for `pairs` pair rows, `n` followers and `halfspaces` geofence rows each.
    pub(super) fn reset(&mut self, pairs: usize, n: usize, halfspaces: usize) {
        self.pairs.clear();
        self.pairs.resize(pairs, 0.0);
        for v in [&mut self.leader, &mut self.speed] {
            v.clear();
            v.resize(n, 0.0);
        }
        self.fence.clear();
        self.fence.resize(n * halfspaces, 0.0);
    }
}

/// A cluster's members (follower indices, ascending) and its working rows (indices into `pairs`).
#[derive(Debug, Default)]
struct Cluster {
    members: Vec<usize>,
    rows: Vec<usize>,
    dirty: bool,
}

/// One step's settings, geofence and data: what every row is computed from.
pub(super) struct Rows<'a> {
    pub(super) s: &'a SafetyFilterSettings,
    pub(super) fence: &'a [([f64; 3], f64)],
    pub(super) d: &'a StepData<'a>,
}

impl Rows<'_> {
    pub(super) fn pair_slack(&self, r: &PairRow, delta: &[Vec3]) -> f64 {
        r.rhs + r.n.dot(&(delta[r.i] - delta[r.j]))
    }

    pub(super) fn speed_slack(&self, delta: Vec3) -> f64 {
        self.s.v_max * self.d.dt - delta.norm()
    }

    pub(super) fn fence_slack(&self, i: usize, h: usize, delta: Vec3) -> f64 {
        let (a, c) = self.fence[h];
        let a = Vec3::new(a[0], a[1], a[2]);
        self.d.gamma * (c - a.dot(&self.d.prev[i])) - a.dot(&delta)
    }

    pub(super) fn own_rows_hold(&self, i: usize, delta: Vec3, leader: Option<(Vec3, f64)>) -> bool {
        self.speed_slack(delta) >= 0.0
            && leader.is_none_or(|(n, rhs)| rhs + n.dot(&delta) >= 0.0)
            && (0..self.fence.len()).all(|h| self.fence_slack(i, h, delta) >= 0.0)
    }
}

impl Decomposed {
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
        self.delta.clear();
        self.delta.extend_from_slice(d.nominal);
        self.needs_qp.clear();
        self.needs_qp.extend((0..n).map(|i| !rows.own_rows_hold(i, d.nominal[i], self.candidates.leader[i])));
        for r in &mut self.candidates.pairs {
            r.working = rows.pair_slack(r, d.nominal) < 0.0;
        }
        // A heuristic that saves rounds, not a condition of exactness (the check below is): the
        // rows of a follower that gets a QP that are within v_max·dt of binding at the nominal
        // step are likely to bind once it is corrected, so they join now rather than in a second
        // round. Followers without a QP are not touched.
        let margin = s.v_max * d.dt;
        self.involved.clear();
        self.involved.extend_from_slice(&self.needs_qp);
        for r in self.candidates.pairs.iter().filter(|r| r.working) {
            self.involved[r.i] = true;
            self.involved[r.j] = true;
        }
        for r in &mut self.candidates.pairs {
            if !r.working && (self.involved[r.i] || self.involved[r.j]) {
                r.working = rows.pair_slack(r, d.nominal) < margin;
            }
        }
        self.multipliers.reset(self.candidates.pairs.len(), n, fence.len());

        let (mut qps, mut largest, mut iterations, mut reduced) = (0u32, 0usize, 0u32, false);
        let mut clusters: Vec<Cluster> = Vec::new();
        self.dirty.clear();
        self.dirty.resize(n, true);
        while self.group(n, &mut clusters) {
            for c in clusters.iter().filter(|c| c.dirty) {
                let (its, almost) = self.solve_cluster(&rows, c)?;
                qps += 1;
                largest = largest.max(c.members.len());
                iterations += its;
                reduced |= almost;
            }
            // Rows outside the working set that the result violates join it.
            self.dirty.clear();
            self.dirty.resize(n, false);
            let mut added = false;
            for k in 0..self.candidates.pairs.len() {
                let r = self.candidates.pairs[k];
                if !r.working && rows.pair_slack(&r, &self.delta) < 0.0 {
                    self.candidates.pairs[k].working = true;
                    self.dirty[r.i] = true;
                    self.dirty[r.j] = true;
                    added = true;
                }
            }
            if !added {
                break;
            }
        }

        let solves = Solves { iterations, reduced_accuracy: reduced, qps, largest_qp: largest };
        let result =
            StepResult { pairs: &self.candidates.pairs, leader: &self.candidates.leader, delta: &self.delta };
        result.write(&rows, &self.multipliers, solves, setpoints, report);
        Ok(())
    }

    /// Union–find over the working rows; fills `clusters` (members ascending, clusters ordered by
    /// their smallest member) and marks those touching a dirty follower. False when there is
    /// nothing to solve.
    fn group(&mut self, n: usize, clusters: &mut Vec<Cluster>) -> bool {
        self.parent.clear();
        self.parent.extend(0..n);
        fn find(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        let involved = &mut self.involved;
        involved.clear();
        involved.extend_from_slice(&self.needs_qp);
        for r in self.candidates.pairs.iter().filter(|r| r.working) {
            involved[r.i] = true;
            involved[r.j] = true;
            let (a, b) = (find(&mut self.parent, r.i), find(&mut self.parent, r.j));
            if a != b {
                self.parent[a.max(b)] = a.min(b);
            }
        }
        clusters.clear();
        self.cluster_of.clear();
        self.cluster_of.resize(n, usize::MAX);
        for i in (0..n).filter(|&i| involved[i]) {
            let root = find(&mut self.parent, i);
            if self.cluster_of[root] == usize::MAX {
                self.cluster_of[root] = clusters.len();
                clusters.push(Cluster::default());
            }
            let c = &mut clusters[self.cluster_of[root]];
            c.members.push(i);
            c.dirty |= self.dirty[i];
        }
        for (k, r) in self.candidates.pairs.iter().enumerate().filter(|(_, r)| r.working) {
            let root = find(&mut self.parent, r.i);
            clusters[self.cluster_of[root]].rows.push(k);
        }
        clusters.iter().any(|c| c.dirty)
    }

    /// Solve one cluster's QP; write its members' steps and its rows' multipliers. Returns the
    /// iterations and whether clarabel reached only reduced accuracy.
    fn solve_cluster(&mut self, rows: &Rows<'_>, c: &Cluster) -> Result<(u32, bool), StepFailure> {
        let (s, d, fence) = (rows.s, rows.d, rows.fence);
        let m = c.members.len();
        let local = |i: usize| c.members.binary_search(&i).unwrap_or(0);
        let x = |l: usize, k: usize| 3 * l + k;
        let mut qp = Qp::new(3 * m);
        for (l, &i) in c.members.iter().enumerate() {
            let nominal = d.nominal[i];
            for k in 0..3 {
                qp.add_p(x(l, k), x(l, k), 2.0);
                qp.add_q(x(l, k), -2.0 * nominal[k]);
            }
            qp.add_constant(nominal.norm_squared());
        }
        let mut coeffs = Vec::with_capacity(6);
        qp.begin(ConstraintSet::Separation, Cone::Nonneg);
        for &k in &c.rows {
            let r = self.candidates.pairs[k];
            let (li, lj) = (local(r.i), local(r.j));
            coeffs.clear();
            coeffs.extend((0..3).map(|a| (x(li, a), -r.n[a])));
            coeffs.extend((0..3).map(|a| (x(lj, a), r.n[a])));
            qp.row(&coeffs, r.rhs);
        }
        let mut leader_rows = Vec::new();
        qp.begin(ConstraintSet::LeaderSeparation, Cone::Nonneg);
        for (l, &i) in c.members.iter().enumerate() {
            if let Some((n, rhs)) = self.candidates.leader[i] {
                coeffs.clear();
                coeffs.extend((0..3).map(|a| (x(l, a), -n[a])));
                qp.row(&coeffs, rhs);
                leader_rows.push(i);
            }
        }
        qp.begin(ConstraintSet::Speed, Cone::Soc(4));
        for l in 0..m {
            qp.row(&[], s.v_max * d.dt);
            for a in 0..3 {
                qp.row(&[(x(l, a), -1.0)], 0.0);
            }
        }
        qp.begin(ConstraintSet::Geofence, Cone::Nonneg);
        for (l, &i) in c.members.iter().enumerate() {
            for (h, _) in fence.iter().enumerate() {
                let (a, _) = fence[h];
                coeffs.clear();
                coeffs.extend((0..3).map(|k| (x(l, k), a[k])));
                qp.row(&coeffs, rows.fence_slack(i, h, Vec3::zeros()));
            }
        }
        // Clusters of one shape (two followers and one pair, above all) share one clarabel solver,
        // updated in place: building a solver costs more than solving so small a problem.
        let k = match self.solvers.iter().position(|re| re.same_pattern(&qp)) {
            Some(k) => {
                self.solvers[k].load(qp);
                k
            }
            None => {
                if self.solvers.len() >= SOLVER_CACHE {
                    self.solvers.remove(0);
                }
                let solver = qp.into_reusable(&s.solver).map_err(StepFailure::Input)?;
                self.solvers.push(solver.with_active_set_up_to(3 * SMALL_CLUSTER));
                self.solvers.len() - 1
            }
        };
        let re = &mut self.solvers[k];
        let (iterations, reduced) = match re.solve(None).map_err(StepFailure::Input)? {
            ReusableStatus::Solved { iterations, reduced_accuracy, .. } => (iterations, reduced_accuracy),
            ReusableStatus::Infeasible => {
                return Err(StepFailure::Infeasible(re.infeasible_sets().map_err(StepFailure::Input)?));
            }
            ReusableStatus::NotConverged { iterations, reason } => {
                return Err(StepFailure::NotConverged(format!("{reason} after {iterations} iterations")));
            }
        };
        let solution = re.x();
        for (l, &i) in c.members.iter().enumerate() {
            self.delta[i] = Vec3::new(solution[x(l, 0)], solution[x(l, 1)], solution[x(l, 2)]);
        }
        re.active_into(&mut self.active);
        let mult = &mut self.multipliers;
        for &k in &c.rows {
            mult.pairs[k] = 0.0;
        }
        let nh = fence.len();
        for &i in &c.members {
            mult.leader[i] = 0.0;
            mult.speed[i] = 0.0;
            mult.fence[i * nh..(i + 1) * nh].iter_mut().for_each(|v| *v = 0.0);
        }
        for a in &self.active {
            match a.set {
                ConstraintSet::Separation => mult.pairs[c.rows[a.index]] = a.multiplier,
                ConstraintSet::LeaderSeparation => mult.leader[leader_rows[a.index]] = a.multiplier,
                ConstraintSet::Speed => mult.speed[c.members[a.index]] = a.multiplier,
                ConstraintSet::Geofence => {
                    mult.fence[c.members[a.index / nh] * nh + a.index % nh] = a.multiplier;
                }
                _ => {}
            }
        }
        Ok((iterations, reduced))
    }
}

/// Candidate separation rows (pairs within the pruning radius, from the cell list) and the live
/// leader rows, and the buffers that find them: where the decomposed and the decentralised steps
/// both start.
#[derive(Debug, Default)]
pub(super) struct CandidateRows {
    cells: CellList,
    near: Vec<Near>,
    pub(super) pairs: Vec<PairRow>,
    /// Per follower: the live leader row's direction and right-hand side.
    pub(super) leader: Vec<Option<(Vec3, f64)>>,
}

impl CandidateRows {
    /// This step's candidate rows, from the previous setpoints.
    pub(super) fn find(&mut self, rows: &Rows<'_>) -> Result<(), StepFailure> {
        let Self { cells, near, pairs, leader } = self;
        let (s, d) = (rows.s, rows.d);
        let big_d = s.d_min + s.tracking_margin;
        let reach = big_d + (2.0 * s.v_max * d.dt + s.solver.active_tol) / d.gamma;
        let radius = s.pair_range.min(reach) * (1.0 + 1e-12);
        cells.pairs_within(d.prev, radius, near);
        pairs.clear();
        for nb in near.iter() {
            if nb.dist < 1e-9 {
                let what = "previous setpoints";
                return Err(StepFailure::Input(super::PlacementError::Coincident { what, i: nb.i, j: nb.j }));
            }
            if nb.dist > s.pair_range {
                continue;
            }
            let n = (d.prev[nb.i] - d.prev[nb.j]) / nb.dist;
            pairs.push(PairRow { i: nb.i, j: nb.j, n, rhs: d.gamma * (nb.dist - big_d), working: false });
        }
        leader.clear();
        for (i, p) in d.prev.iter().enumerate() {
            let row = match s.leader_clearance {
                None => None,
                Some(clearance) => {
                    let diff = p - d.leader;
                    let dist = diff.norm();
                    if dist < 1e-9 {
                        let what = "follower setpoint and the leader";
                        return Err(StepFailure::Input(super::PlacementError::Coincident { what, i, j: i }));
                    }
                    (dist <= s.pair_range).then(|| {
                        let n = diff / dist;
                        (n, d.gamma * (dist - clearance) - n.dot(&d.leader_step))
                    })
                }
            };
            leader.push(row);
        }
        Ok(())
    }
}

/// What the step's problems took.
pub(super) struct Solves {
    pub(super) iterations: u32,
    pub(super) reduced_accuracy: bool,
    pub(super) qps: u32,
    pub(super) largest_qp: usize,
}

/// A step's rows and its solution `δ`, as the decomposed and decentralised steps end with them.
pub(super) struct StepResult<'a> {
    pub(super) pairs: &'a [PairRow],
    pub(super) leader: &'a [Option<(Vec3, f64)>],
    pub(super) delta: &'a [Vec3],
}

impl StepResult<'_> {
    /// Write the filtered setpoints `s⁻ + δ` and the report: objective Σ‖uᵢ − uᵢⁿᵒᵐ‖², largest
    /// correction, the active rows and the problems' counts.
    pub(super) fn write(
        &self,
        rows: &Rows<'_>,
        mult: &Multipliers,
        solves: Solves,
        setpoints: &mut [Vec3],
        report: &mut StepReport,
    ) {
        let d = rows.d;
        let (mut objective, mut max_correction) = (0.0, 0.0_f64);
        for (i, (sp, sprev)) in setpoints.iter_mut().zip(d.prev).enumerate() {
            let change = self.delta[i] - d.nominal[i];
            objective += change.norm_squared();
            max_correction = max_correction.max(change.norm());
            *sp = sprev + self.delta[i];
        }
        collect_active(rows, self.pairs, self.leader, self.delta, mult, &mut report.active);
        report.objective = objective / (d.dt * d.dt);
        report.max_correction = max_correction;
        report.iterations = solves.iterations;
        report.reduced_accuracy = solves.reduced_accuracy;
        report.qps = solves.qps;
        report.largest_qp = solves.largest_qp;
    }
}

/// Every row with slack at most `active_tol` at the result, indexed as the all-in-one step
/// indexes it; multipliers from the cluster QPs (zero for rows no QP held).
fn collect_active(
    rows: &Rows<'_>,
    pairs: &[PairRow],
    leader: &[Option<(Vec3, f64)>],
    delta: &[Vec3],
    mult: &Multipliers,
    out: &mut Vec<ActiveConstraint>,
) {
    let n = delta.len();
    out.clear();
    let tol = rows.s.solver.active_tol;
    for (k, r) in pairs.iter().enumerate() {
        if rows.pair_slack(r, delta) <= tol {
            // Pairs (0,1), (0,2), …, (1,2), …: row i starts after Σ_{a<i} (n − 1 − a) pairs.
            let index = r.i * (2 * n - r.i - 1) / 2 + (r.j - r.i - 1);
            out.push(ActiveConstraint { set: ConstraintSet::Separation, index, multiplier: mult.pairs[k] });
        }
    }
    for (i, row) in leader.iter().enumerate() {
        if let Some((nrm, rhs)) = row
            && rhs + nrm.dot(&delta[i]) <= tol
        {
            let set = ConstraintSet::LeaderSeparation;
            out.push(ActiveConstraint { set, index: i, multiplier: mult.leader[i] });
        }
    }
    for (i, &d) in delta.iter().enumerate() {
        if rows.speed_slack(d) <= tol {
            out.push(ActiveConstraint { set: ConstraintSet::Speed, index: i, multiplier: mult.speed[i] });
        }
    }
    let nh = rows.fence.len();
    for (i, &d) in delta.iter().enumerate() {
        for h in 0..nh {
            if rows.fence_slack(i, h, d) <= tol {
                let (set, index) = (ConstraintSet::Geofence, i * nh + h);
                out.push(ActiveConstraint { set, index, multiplier: mult.fence[index] });
            }
        }
    }
}
