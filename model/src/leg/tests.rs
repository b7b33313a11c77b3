//! Tests of the leg geometry: paper eqs. 1–2, FK/IK round trips, the Jacobian and the statics
//! (split out of `leg.rs`).

use super::*;
use proptest::prelude::*;

fn leg() -> LegGeometry {
    LegGeometry::default()
}

#[test]
fn height_and_extent_match_spec_references() {
    let g = leg();
    let b30 = 30f64.to_radians();
    let b45 = 45f64.to_radians();
    assert!((g.height(b30) - 0.2830).abs() < 5e-5, "H(30°) = {}", g.height(b30));
    assert!((g.stance_extent(b30) - 0.2225).abs() < 5e-5, "x0(30°) = {}", g.stance_extent(b30));
    assert!((g.height(b45) - 0.3149).abs() < 5e-5, "H(45°) = {}", g.height(b45));
    assert!((g.stance_extent(b45) - 0.1745).abs() < 5e-5, "x0(45°) = {}", g.stance_extent(b45));
}

#[test]
fn standing_pose_puts_the_foot_at_depth_h_under_the_elbow() {
    let g = leg();
    for deg in [30.0f64, 45.0] {
        let b = deg.to_radians();
        let q = g.standing_pose(b);
        let p = g.forward(&q);
        assert!((p.z + g.height(b)).abs() < 1e-12);
        assert!((p.x - (g.shoulder_m + g.upper_arm_m * b.cos())).abs() < 1e-12);
        assert!(p.y.abs() < 1e-12);
        // The planar IK recovers the same branch.
        let back = g.inverse(&p).unwrap();
        assert!((back.beta - q.beta).abs() < 1e-9 && (back.gamma - q.gamma).abs() < 1e-9);
    }
}

#[test]
fn straight_leg_at_height_h_reaches_x0() {
    let g = leg();
    let b = 45f64.to_radians();
    let (beta, gamma) = g.planar_inverse(g.stance_extent(b), -g.height(b)).unwrap();
    assert!(gamma.abs() < 1e-6, "straight leg: γ = {gamma}");
    let (x, y) = g.planar_forward(beta, gamma);
    assert!((x - g.stance_extent(b)).abs() < 1e-9 && (y + g.height(b)).abs() < 1e-9);
}

#[test]
fn unreachable_target_reports_the_distance() {
    let g = leg();
    let reach = g.upper_arm_m + g.forearm_m;
    match g.planar_inverse(reach + 0.05, 0.0) {
        Err(LegError::Unreachable { distance_m, .. }) => assert!((distance_m - 0.05).abs() < 1e-12),
        other => panic!("expected Unreachable, got {other:?}"),
    }
    // Too close: inside the inner radius |l_UA − l_FA| = 0.052 m.
    match g.planar_inverse(0.02, 0.0) {
        Err(LegError::Unreachable { distance_m, .. }) => assert!((distance_m - 0.032).abs() < 1e-12),
        other => panic!("expected Unreachable, got {other:?}"),
    }
    // 3-D: radial 0.093 + 0.4 at height 0 → planar 0.4, 0.04 beyond reach.
    match g.inverse(&Vector3::new(0.093 + 0.4, 0.0, 0.0)) {
        Err(LegError::Unreachable { distance_m, .. }) => assert!((distance_m - 0.04).abs() < 1e-12),
        other => panic!("expected Unreachable, got {other:?}"),
    }
}

#[test]
fn nan_target_is_an_error() {
    let g = leg();
    assert!(matches!(g.inverse(&Vector3::new(f64::NAN, 0.0, -0.3)), Err(LegError::NonFinite { .. })));
    assert!(matches!(g.planar_inverse(0.1, f64::INFINITY), Err(LegError::NonFinite { .. })));
}

#[test]
fn joint_limits_are_enforced() {
    let g = leg();
    // A target far to the side needs α = 90°, beyond the ±60° default.
    let p = Vector3::new(0.0, 0.3, -0.25);
    assert!(g.inverse(&p).is_ok());
    match g.inverse_within_limits(&p) {
        Err(LegError::JointLimit { joint: Joint::Alpha, value, .. }) => {
            assert!((value - FRAC_PI_2).abs() < 1e-12)
        }
        other => panic!("expected an α limit error, got {other:?}"),
    }
}

#[test]
fn jacobian_matches_finite_differences() {
    let g = leg();
    let q = JointAngles::new(0.3, -0.7, -1.2);
    let j = g.jacobian(&q);
    let h = 1e-6;
    for (col, joint) in Joint::ALL.iter().enumerate() {
        let mut a = q.to_array();
        let mut b = q.to_array();
        a[joint.index()] += h;
        b[joint.index()] -= h;
        let d = (g.forward(&JointAngles::from_array(a)) - g.forward(&JointAngles::from_array(b))) / (2.0 * h);
        for row in 0..3 {
            assert!(
                (j[(row, col)] - d[row]).abs() < 1e-8,
                "J[{row},{col}] = {} vs {}",
                j[(row, col)],
                d[row]
            );
        }
    }
}

#[test]
fn static_torques_match_virtual_work() {
    // τ·δq must equal the work of the ground force and gravity on a small displacement δq.
    let g = leg();
    let q = JointAngles::new(0.2, -0.8, -0.9);
    let f = Vector3::new(1.5, -0.5, 12.0);
    let tau = g.static_torques(&q, &f, STANDARD_GRAVITY);
    let h = 1e-6;
    let potential = |q: &JointAngles| {
        let m = g.mass_kg();
        m * STANDARD_GRAVITY * g.centre_of_mass(q).z - f.dot(&g.forward(q))
    };
    for joint in Joint::ALL {
        let mut a = q.to_array();
        let mut b = q.to_array();
        a[joint.index()] += h;
        b[joint.index()] -= h;
        let dv =
            (potential(&JointAngles::from_array(a)) - potential(&JointAngles::from_array(b))) / (2.0 * h);
        assert!((tau[joint.index()] - dv).abs() < 1e-6, "{joint:?}: {} vs {}", tau[joint.index()], dv);
    }
}

#[test]
fn leg_state_agrees_with_the_separate_functions() {
    let g = leg();
    let q = JointAngles::new(0.4, -0.9, -0.7);
    let st = g.state(&q);
    assert!((st.foot - g.forward(&q)).norm() < 1e-15);
    assert!((st.jacobian - g.jacobian(&q)).norm() < 1e-15);
    assert!((st.com - g.centre_of_mass(&q)).norm() < 1e-15);
    let f = Vector3::new(0.3, 0.2, 11.0);
    let tau = g.static_torques(&q, &f, STANDARD_GRAVITY);
    let jt_f = st.jacobian.transpose() * f;
    for j in 0..3 {
        assert!((st.gravity_torque_per_g[j] * STANDARD_GRAVITY - jt_f[j] - tau[j]).abs() < 1e-12);
    }
}

#[test]
fn invalid_geometry_is_rejected() {
    let mut g = leg();
    g.forearm_m = f64::NAN;
    assert!(matches!(g.validate(), Err(LegError::InvalidGeometry { field: "forearm_m", .. })));
    let r = RobotGeometry { body_mass_kg: -1.0, ..RobotGeometry::default() };
    assert!(matches!(r.validate(), Err(LegError::InvalidGeometry { field: "body_mass_kg", .. })));
    assert!(RobotGeometry::default().validate().is_ok());
}

proptest! {
    #[test]
    fn ik_after_fk_is_identity(alpha in -1.5f64..1.5, beta in -1.5f64..1.5, gamma in -3.0f64..-0.05) {
        let g = leg();
        let q = JointAngles::new(alpha, beta, gamma);
        let p = g.forward(&q);
        // Exclude the degenerate pose with the contact point on the yaw axis (α undefined).
        prop_assume!(p.x.hypot(p.y) > 1e-3);
        prop_assume!(g.shoulder_m + g.planar_forward(beta, gamma).0 > 1e-3);
        let back = g.inverse(&p).unwrap();
        prop_assert!((wrap_angle(back.alpha - q.alpha)).abs() < 1e-8);
        prop_assert!((wrap_angle(back.beta - q.beta)).abs() < 1e-8);
        prop_assert!((back.gamma - q.gamma).abs() < 1e-8);
    }

    #[test]
    fn fk_after_ik_is_identity(x in 0.0f64..0.5, y in -0.4f64..0.4, z in -0.4f64..0.2) {
        let g = leg();
        let p = Vector3::new(x, y, z);
        match g.inverse(&p) {
            Ok(q) => {
                let back = g.forward(&q);
                prop_assert!((back - p).norm() < 1e-9, "{back:?} vs {p:?}");
            }
            Err(LegError::Unreachable { distance_m, planar_distance_m, .. }) => {
                prop_assert!(distance_m > 0.0);
                let rho = x.hypot(y) - g.shoulder_m;
                prop_assert!((rho.hypot(z) - planar_distance_m).abs() < 1e-12);
            }
            Err(e) => prop_assert!(false, "unexpected error {e:?}"),
        }
    }
}
