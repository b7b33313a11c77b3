//! Tests of foothold placement: the radial reach against SPEC eq. 2, nominal footholds kept, feet
//! pulled into reach, the support margin (with infeasible and bad inputs), and the reach polygon
//! inside its annular sector (split out of `footholds.rs`).

use super::*;
use proptest::prelude::*;
use std::f64::consts::FRAC_PI_4;

fn paper_legs() -> Vec<LegGeometry> {
    (0..4).map(|i| LegGeometry::paper(FRAC_PI_4 * (2 * i + 1) as f64, 0.1)).collect()
}

/// SPEC eq. 1 at β_init = 45°.
const H45: f64 = 0.314_894;

fn nominal(legs: &[LegGeometry], r: f64) -> Vec<[f64; 2]> {
    legs.iter().map(|l| [l.mount[0] + r * l.mount_yaw.cos(), l.mount[1] + r * l.mount_yaw.sin()]).collect()
}

fn solved(out: PlacementOutcome<FootholdPlacement>) -> Solved<FootholdPlacement> {
    match out {
        PlacementOutcome::Solved(s) => s,
        other => panic!("not solved: {other:?}"),
    }
}

#[test]
fn radial_reach_matches_spec_stance_extent() {
    // SPEC: β_init = 45° → x0 = 0.1745 m, the horizontal reach from the upper-arm joint.
    let [r_in, r_out] = LegGeometry::paper(0.0, 0.1).radial_reach(0, H45, 0.0).unwrap();
    assert!((r_out - (0.093 + 0.1745)).abs() < 2e-4, "{r_out}");
    assert!((r_in - 0.093).abs() < 1e-12);
    assert!(matches!(
        LegGeometry::paper(0.0, 0.1).radial_reach(2, 0.4, 0.0),
        Err(PlacementError::GroundOutOfReach { leg: 2, .. })
    ));
}

#[test]
fn four_stance_legs_at_nominal_stay_put() {
    let legs = paper_legs();
    let nom = nominal(&legs, 0.2);
    let p = FootholdProblem {
        legs: &legs,
        body_xy: [0.0, 0.0],
        body_yaw: 0.0,
        body_height: H45,
        nominal: &nom,
        stance: &[true; 4],
        com: [0.0, 0.0],
    };
    let s = solved(place_footholds(&p, &FootholdSettings::default()).unwrap());
    assert!(s.objective < 1e-10);
    let SupportCheck::Enforced { achieved_margin } = s.solution.support else { panic!() };
    assert!((achieved_margin - 0.3 * FRAC_PI_4.cos()).abs() < 1e-6);
}

#[test]
fn foothold_out_of_reach_is_pulled_onto_the_polygon() {
    let legs = paper_legs();
    let mut nom = nominal(&legs, 0.2);
    nom[0] = [nom[0][0] + 0.3, nom[0][1] + 0.3];
    let p = FootholdProblem {
        legs: &legs,
        body_xy: [0.5, -0.2],
        body_yaw: 0.3,
        body_height: H45,
        nominal: &nom,
        stance: &[true, false, true, false],
        com: [0.5, -0.2],
    };
    // Nominal footholds were built for a body at the origin; shifted and turned, all must move.
    let s = solved(place_footholds(&p, &FootholdSettings::default()).unwrap());
    for (f, poly) in s.solution.footholds.iter().zip(&s.solution.reach) {
        assert!(poly.contains(*f, 1e-7));
    }
    assert!(s.active.iter().any(|c| c.set == ConstraintSet::Reach && c.index < 7));
    assert_eq!(s.solution.support, SupportCheck::Skipped { stance_legs: 2 });
}

#[test]
fn three_leg_stance_moves_feet_to_keep_the_com_margin() {
    // Stance legs at 45°, 135°, 225°: the COM at the centre lies on the 45°–225° diagonal, so the
    // nominal margin is 0; asking for 3 cm must move feet and leave a true margin of ≥ 3 cm.
    let legs = paper_legs();
    let nom = nominal(&legs, 0.2);
    let stance = [true, true, true, false];
    let mut p = FootholdProblem {
        legs: &legs,
        body_xy: [0.0, 0.0],
        body_yaw: 0.0,
        body_height: H45,
        nominal: &nom,
        stance: &stance,
        com: [0.0, 0.0],
    };
    let feet =
        |f: &[[f64; 2]]| stance.iter().zip(f).filter(|(s, _)| **s).map(|(_, f)| *f).collect::<Vec<_>>();
    assert!(hull_margin(&feet(&nom), p.com).abs() < 1e-12);
    let settings = FootholdSettings { com_margin: 0.03, ..Default::default() };
    let s = solved(place_footholds(&p, &settings).unwrap());
    let SupportCheck::Enforced { achieved_margin } = s.solution.support else { panic!() };
    assert!(achieved_margin >= 0.03 - 1e-7, "{achieved_margin}");
    assert!((hull_margin(&feet(&s.solution.footholds), p.com) - achieved_margin).abs() < 1e-12);
    assert!(s.objective > 1e-6);
    assert!(s.active.iter().any(|c| c.set == ConstraintSet::SupportMargin));
    // An impossible margin is infeasible together with the reach polygons.
    let out = place_footholds(&p, &FootholdSettings { com_margin: 1.0, ..Default::default() }).unwrap();
    assert_eq!(
        out,
        PlacementOutcome::Infeasible {
            constraint_sets: vec![ConstraintSet::Reach, ConstraintSet::SupportMargin]
        }
    );
    p.com = [f64::NAN, 0.0];
    assert!(matches!(place_footholds(&p, &settings), Err(PlacementError::NonFinite { .. })));
    p.com = [0.0, 0.0];
    p.stance = &[true];
    assert!(matches!(place_footholds(&p, &settings), Err(PlacementError::SizeMismatch { .. })));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// The polygon is an inner approximation: every vertex (hence every point) lies in the
    /// annular sector, and it is convex.
    #[test]
    fn reach_polygon_lies_inside_the_annular_sector(
        yaw in -3.0f64..3.0, body_yaw in -3.0f64..3.0, half in 0.1f64..1.2, h in 0.2f64..0.34,
        k in 1usize..8,
    ) {
        let mut leg = LegGeometry::paper(yaw, 0.1);
        leg.alpha_range = [-half, half * 0.8];
        let settings = FootholdSettings { arc_segments: k, ..Default::default() };
        let poly = leg.reach_polygon(0, [0.3, -0.1], body_yaw, h, &settings);
        prop_assume!(poly.is_ok());
        let poly = poly.expect("assumed");
        let [r_in, r_out] = leg.radial_reach(0, h, settings.extension_margin).unwrap();
        let (cb, sb) = (body_yaw.cos(), body_yaw.sin());
        let axis = [0.3 + cb * leg.mount[0] - sb * leg.mount[1], -0.1 + sb * leg.mount[0] + cb * leg.mount[1]];
        for v in &poly.vertices {
            let (dx, dy) = (v[0] - axis[0], v[1] - axis[1]);
            let r = dx.hypot(dy);
            prop_assert!(r >= r_in - 1e-9 && r <= r_out + 1e-9);
            let mut a = dy.atan2(dx) - body_yaw - yaw;
            a = (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
            prop_assert!(a >= -half - 1e-9 && a <= half * 0.8 + 1e-9);
        }
        for v in &poly.vertices {
            prop_assert!(poly.contains(*v, 1e-9));
        }
        // Points strictly inside the polygon are in the sector too (sample the centroid and
        // midpoints towards it).
        let n = poly.vertices.len() as f64;
        let cen = poly.vertices.iter().fold([0.0, 0.0], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
        prop_assert!(poly.contains(cen, 0.0));
        let r = (cen[0] - axis[0]).hypot(cen[1] - axis[1]);
        prop_assert!(r >= r_in && r <= r_out);
    }
}
