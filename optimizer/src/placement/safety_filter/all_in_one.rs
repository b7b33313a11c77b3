//! The original formulation of the filter step: one QP over every follower and every pair, with a
//! fixed sparsity pattern (pairs out of range keep zero rows with right-hand side 1) so the clarabel
//! solver is built once per follower count and updated in place. Its rows grow as n², so it is no
//! longer the default ([`FilterStrategy::Decomposed`](super::FilterStrategy) is); it stays as the
//! reference the decomposed step is tested and benchmarked against.

use swarmgear_model::Vec3;

use super::super::qp::{Cone, Qp, ReusableQp, ReusableStatus, RowRef};
use super::super::{ConstraintSet, PlacementError};
use super::{SafetyFilterSettings, StepData, StepFailure, StepReport};

#[derive(Debug)]
pub(super) struct Workspace {
    n: usize,
    qp: ReusableQp,
    pairs: Vec<(usize, usize, RowRef)>,
    leader: Vec<RowRef>,
    speed: Vec<RowRef>,
    fence: Vec<RowRef>,
    nominal: Vec<f64>,
}

/// One step of the all-in-one filter; `work` is (re)built when the follower count changes.
pub(super) fn step(
    work: &mut Option<Workspace>,
    s: &SafetyFilterSettings,
    fence: &[([f64; 3], f64)],
    d: &StepData<'_>,
    setpoints: &mut [Vec3],
    report: &mut StepReport,
) -> Result<(), StepFailure> {
    let n = setpoints.len();
    if work.as_ref().is_none_or(|w| w.n != n) {
        *work = Some(build_workspace(n, s, fence).map_err(StepFailure::Input)?);
    }
    let Some(w) = work.as_mut() else {
        return Err(StepFailure::NotConverged("workspace missing".into()));
    };
    let prev = d.prev;

    let mut constant = 0.0;
    for (i, nominal) in d.nominal.iter().enumerate() {
        for k in 0..3 {
            w.qp.set_q(3 * i + k, -2.0 * nominal[k]);
        }
        constant += nominal.norm_squared();
        w.nominal[3 * i..3 * i + 3].copy_from_slice(nominal.as_slice());
    }
    w.qp.set_constant(constant);

    let gamma = d.gamma;
    let big_d = s.d_min + s.tracking_margin;
    for &(i, j, r) in &w.pairs {
        let diff = prev[i] - prev[j];
        let dist = diff.norm();
        if dist < 1e-9 {
            return Err(StepFailure::Input(PlacementError::Coincident { what: "previous setpoints", i, j }));
        }
        let live = dist <= s.pair_range;
        let nrm = diff / dist;
        for k in 0..3 {
            let c = if live { nrm[k] } else { 0.0 };
            w.qp.set_a(r.first_entry + k, -c);
            w.qp.set_a(r.first_entry + 3 + k, c);
        }
        w.qp.set_b(r.row, if live { gamma * (dist - big_d) } else { 1.0 });
    }
    if let Some(clearance) = s.leader_clearance {
        for (i, r) in w.leader.iter().enumerate() {
            let diff = prev[i] - d.leader;
            let dist = diff.norm();
            if dist < 1e-9 {
                let what = "follower setpoint and the leader";
                return Err(StepFailure::Input(PlacementError::Coincident { what, i, j: i }));
            }
            let live = dist <= s.pair_range;
            let nrm = if live { diff / dist } else { Vec3::zeros() };
            for k in 0..3 {
                w.qp.set_a(r.first_entry + k, -nrm[k]);
            }
            let rhs = gamma * (dist - clearance) - nrm.dot(&d.leader_step);
            w.qp.set_b(r.row, if live { rhs } else { 1.0 });
        }
    }
    for r in &w.speed {
        w.qp.set_b(r.row, s.v_max * d.dt);
    }
    let nh = fence.len();
    for (idx, r) in w.fence.iter().enumerate() {
        let (a, c) = fence[idx % nh];
        let sp = prev[idx / nh];
        w.qp.set_b(r.row, gamma * (c - (a[0] * sp.x + a[1] * sp.y + a[2] * sp.z)));
    }

    match w.qp.solve(Some(&w.nominal)).map_err(StepFailure::Input)? {
        ReusableStatus::Solved { objective, iterations, reduced_accuracy } => {
            let x = w.qp.x();
            let mut max_correction = 0.0_f64;
            for (i, (sp, sprev)) in setpoints.iter_mut().zip(prev).enumerate() {
                let filtered = sprev + Vec3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]);
                max_correction = max_correction.max((filtered - *sp).norm());
                *sp = filtered;
            }
            w.qp.active_into(&mut report.active);
            report.objective = objective.max(0.0) / (d.dt * d.dt);
            report.max_correction = max_correction;
            report.iterations = iterations;
            report.reduced_accuracy = reduced_accuracy;
            report.qps = u32::from(iterations > 0);
            report.largest_qp = if iterations > 0 { n } else { 0 };
            Ok(())
        }
        ReusableStatus::Infeasible => {
            Err(StepFailure::Infeasible(w.qp.infeasible_sets().map_err(StepFailure::Input)?))
        }
        ReusableStatus::NotConverged { iterations, reason } => {
            Err(StepFailure::NotConverged(format!("{reason} after {iterations} iterations")))
        }
    }
}

/// The fixed sparsity pattern for `n` followers; numbers are written each step.
fn build_workspace(
    n: usize,
    s: &SafetyFilterSettings,
    fence: &[([f64; 3], f64)],
) -> Result<Workspace, PlacementError> {
    let mut qp = Qp::new(3 * n);
    for v in 0..3 * n {
        qp.add_p(v, v, 2.0);
    }
    let x = |i: usize, k: usize| 3 * i + k;
    qp.begin(ConstraintSet::Separation, Cone::Nonneg);
    let mut pairs = Vec::with_capacity(n * n.saturating_sub(1) / 2);
    for i in 0..n {
        for j in i + 1..n {
            let coeffs: Vec<(usize, f64)> =
                (0..3).map(|k| (x(i, k), 0.0)).chain((0..3).map(|k| (x(j, k), 0.0))).collect();
            pairs.push((i, j, qp.row(&coeffs, 1.0)));
        }
    }
    let mut leader = Vec::new();
    if s.leader_clearance.is_some() {
        qp.begin(ConstraintSet::LeaderSeparation, Cone::Nonneg);
        for i in 0..n {
            let coeffs: Vec<(usize, f64)> = (0..3).map(|k| (x(i, k), 0.0)).collect();
            leader.push(qp.row(&coeffs, 1.0));
        }
    }
    qp.begin(ConstraintSet::Speed, Cone::Soc(4));
    let mut speed = Vec::with_capacity(n);
    for i in 0..n {
        speed.push(qp.row(&[], s.v_max));
        for k in 0..3 {
            qp.row(&[(x(i, k), -1.0)], 0.0);
        }
    }
    let mut fence_rows = Vec::with_capacity(n * fence.len());
    if !fence.is_empty() {
        qp.begin(ConstraintSet::Geofence, Cone::Nonneg);
        for i in 0..n {
            for (a, _) in fence {
                let coeffs: Vec<(usize, f64)> = (0..3).map(|k| (x(i, k), a[k])).collect();
                fence_rows.push(qp.row(&coeffs, 1.0));
            }
        }
    }
    Ok(Workspace {
        n,
        qp: qp.into_reusable(&s.solver)?,
        pairs,
        leader,
        speed,
        fence: fence_rows,
        nominal: vec![0.0; 3 * n],
    })
}
