//! Tests of trajectories and their generators: the SPEC's paper-square against the shared reference
//! data, the trapezoidal profile, lawnmower coverage, interpolation and resampling (split out of
//! `trajectory.rs`).

use super::generators::{WaypointPlan, distance_along, move_duration};
use super::*;
use proptest::prelude::*;

fn read_reference() -> Vec<(f64, Vec3)> {
    // The shared data sit beside the repository (`../shared/data/`); worktrees nest deeper than
    // the main checkout, so look upwards from the crate.
    let rel = "shared/data/paper-square/leader.csv";
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .map(|a| a.join(rel))
        .find(|p| p.exists())
        .expect("../shared/data/paper-square/leader.csv exists above the crate");
    let mut reader = csv::Reader::from_path(path).expect("paper-square reference CSV is readable");
    reader
        .records()
        .map(|r| {
            let r = r.expect("well-formed CSV row");
            let f = |i: usize| r[i].parse::<f64>().expect("numeric field");
            (f(0), Vec3::new(f(1), f(2), f(3)))
        })
        .collect()
}

#[test]
fn paper_square_reproduces_reference_csv() {
    let reference = read_reference();
    let sq = paper_square();
    assert_eq!(sq.len(), 857);
    assert_eq!(reference.len(), 857);
    for (k, (t, p)) in reference.iter().enumerate() {
        assert!((sq.times()[k] - t).abs() < 1e-9, "time {k}");
        let err = (sq.positions()[k] - p).abs().max();
        assert!(err <= 1e-6, "sample {k} at t = {t}: error {err}");
    }
    assert!((sq.end_time() - 21.4).abs() < 1e-9);
}

#[test]
fn finite_difference_velocity_is_consistent_with_generator() {
    let p = ProfileSettings::default();
    let corners = paper_square_corners();
    let sq = paper_square();
    let v = sq.sample_velocities();
    // Central differences are exact on each quadratic piece; at a profile kink the error is at
    // most a_max·period/2.
    for (k, &t) in sq.times().iter().enumerate() {
        let want = waypoints_velocity(&corners, &p, t).unwrap();
        assert!((v[k] - want).norm() <= 0.5 * p.a_max * p.period + 1e-12, "t = {t}");
    }
    let max = v.iter().map(|x| x.norm()).fold(0.0, f64::max);
    assert!((max - 0.65).abs() < 1e-9);
}

#[test]
fn interpolation_holds_ends_and_is_linear_inside() {
    let tr = straight_line(Vec3::zeros(), Vec3::new(2.0, 0.0, 0.0), &ProfileSettings::default()).unwrap();
    assert_eq!(tr.position_at(-5.0).unwrap(), Vec3::zeros());
    assert_eq!(tr.position_at(1e6).unwrap(), Vec3::new(2.0, 0.0, 0.0));
    let mid = tr.position_at(0.5 * (tr.times()[10] + tr.times()[11])).unwrap();
    let want = 0.5 * (tr.positions()[10] + tr.positions()[11]);
    assert!((mid - want).norm() < 1e-15);
    assert_eq!(tr.velocity_at(1e6).unwrap(), Vec3::zeros());
    assert!(matches!(tr.position_at(f64::NAN), Err(TrajectoryError::NonFiniteQuery { .. })));
}

#[test]
fn short_leg_uses_triangular_profile() {
    let p = ProfileSettings { dwell: 0.0, ..ProfileSettings::default() };
    let d = 0.2; // < v_max²/a_max = 0.528 m
    let dur = move_duration(d, &p);
    assert!((dur - 2.0 * (d / p.a_max).sqrt()).abs() < 1e-12);
    assert!((distance_along(dur, dur, d, &p) - d).abs() < 1e-15);
}

#[test]
fn resampling_preserves_the_path() {
    let sq = paper_square();
    let r = sq.resample(0.01).unwrap();
    assert!(r.is_uniform(0.01, 1e-9));
    for k in (0..r.len()).step_by(37) {
        let t = r.times()[k];
        assert!((r.positions()[k] - sq.position_at(t).unwrap()).norm() < 1e-12);
    }
    assert!(matches!(sq.resample(0.0), Err(TrajectoryError::InvalidParameter { .. })));
    assert!(matches!(sq.resample(100.0), Err(TrajectoryError::TooFewSamples { .. })));
}

#[test]
fn lawnmower_covers_all_lanes() {
    let area = LawnmowerSettings::default();
    let tr = lawnmower(&area, &ProfileSettings { dwell: 0.5, ..ProfileSettings::default() }).unwrap();
    let end = tr.positions()[tr.len() - 1];
    // 5 lanes (y = 0, 0.5, …, 2.0): the odd count ends at the far x end.
    assert!((end - Vec3::new(4.0, 2.0, 1.0)).norm() < 1e-9);
    let max_y = tr.positions().iter().map(|p| p.y).fold(f64::MIN, f64::max);
    assert!((max_y - 2.0).abs() < 1e-12);
}

#[test]
fn yaw_interpolates_along_the_short_arc() {
    let s = |t: f64, yaw: f64| Sample { t, position: Vec3::zeros(), yaw: Some(yaw) };
    let tr = Trajectory::new(&[s(0.0, 3.0), s(1.0, -3.0)]).unwrap();
    let mid = tr.yaw_at(0.5).unwrap().unwrap();
    assert!(
        (wrap_angle(mid) - std::f64::consts::PI).abs() < 1e-9
            || (wrap_angle(mid) + std::f64::consts::PI).abs() < 1e-9
    );
}

#[test]
fn bad_input_is_rejected() {
    let p = |x: f64| Vec3::new(x, 0.0, 0.0);
    assert_eq!(Trajectory::from_parts(vec![], vec![], None), Err(TrajectoryError::TooFewSamples { len: 0 }));
    assert!(matches!(
        Trajectory::from_parts(vec![0.0, f64::NAN], vec![p(0.0), p(1.0)], None),
        Err(TrajectoryError::NonFiniteTime { index: 1, .. })
    ));
    assert!(matches!(
        Trajectory::from_parts(vec![0.0, 1.0], vec![p(0.0), p(f64::NAN)], None),
        Err(TrajectoryError::NonFinitePosition { index: 1 })
    ));
    assert!(matches!(
        Trajectory::from_parts(vec![0.0, 1.0, 1.0], vec![p(0.0), p(1.0), p(2.0)], None),
        Err(TrajectoryError::NonMonotonic { index: 2, .. })
    ));
    assert!(matches!(
        Trajectory::from_parts(vec![0.0, 1.0], vec![p(0.0)], None),
        Err(TrajectoryError::LengthMismatch { .. })
    ));
    let mixed =
        [Sample { t: 0.0, position: p(0.0), yaw: None }, Sample { t: 1.0, position: p(1.0), yaw: Some(0.0) }];
    assert_eq!(Trajectory::new(&mixed), Err(TrajectoryError::MixedYaw { index: 1 }));
    assert!(matches!(
        waypoints(&[p(0.0)], &ProfileSettings::default()),
        Err(TrajectoryError::TooFewWaypoints { len: 1 })
    ));
    let bad = ProfileSettings { a_max: -1.0, ..ProfileSettings::default() };
    assert!(matches!(
        waypoints(&[p(0.0), p(1.0)], &bad),
        Err(TrajectoryError::InvalidParameter { name: "a_max", .. })
    ));
}

proptest! {
    #[test]
    fn waypoint_paths_reach_every_point(
        xs in proptest::collection::vec(-3.0f64..3.0, 2..6),
        v in 0.1f64..2.0,
        a in 0.1f64..3.0,
    ) {
        let pts: Vec<Vec3> = xs.iter().enumerate().map(|(i, &x)| Vec3::new(x, i as f64 * 0.3, 1.0)).collect();
        let prof = ProfileSettings { v_max: v, a_max: a, dwell: 0.5, period: 0.02 };
        let tr = waypoints(&pts, &prof).unwrap();
        let plan = WaypointPlan::new(&pts, &prof).unwrap();
        for (i, &(start, dur)) in plan.legs.iter().enumerate() {
            let at = plan.position(start + dur);
            prop_assert!((at - pts[i + 1]).norm() < 1e-9);
        }
        let vmax = tr.sample_velocities().iter().map(|x| x.norm()).fold(0.0, f64::max);
        prop_assert!(vmax <= v + 1e-9);
    }
}
