//! Tests of the clarabel wrapper: a QP against its hand solution, the deletion filter, assembly
//! errors and re-solves with new numbers (split out of `qp.rs`).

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
