//! Round trips of the placement conversions and the paths named by bad fields.

use super::slots::ALTITUDE_FAR_M;
use super::*;
use swarmgear_optimizer::placement::{FilterStrategy, HalfSpace};

fn v(x: f64, y: f64, z: f64) -> v1::Vec3 {
    v1::Vec3 { x, y, z }
}

fn safety_wire() -> v1::PlanPlacementRequest {
    v1::PlanPlacementRequest {
        problem: Some(wire_problem::Problem::SafetyFilter(v1::SafetyFilterProblem {
            positions: vec![v(0.0, 0.0, 1.0), v(1.0, 0.0, 1.0), v(0.0, 1.0, 1.2)],
            nominal_velocities: vec![v(0.5, 0.0, 0.0), v(-0.5, 0.0, 0.0), v(0.0, 0.0, 0.1)],
            settings: Some(v1::SafetyFilterSettings {
                min_separation_m: 0.3,
                max_speed_m_s: 1.0,
                activation_range_m: None,
                barrier_rate: Some(0.8),
                geofence: Some(v1::Box { min: Some(v(-5.0, -5.0, 0.2)), max: Some(v(5.0, 5.0, 3.0)) }),
                strategy: 0,
            }),
            period_s: 0.025,
        })),
        infeasible_as_status: false,
    }
}

fn slots_wire() -> v1::SlotPlacementProblem {
    v1::SlotPlacementProblem {
        leader: Some(v(1.0, 2.0, 1.0)),
        template_offsets: vec![v(-0.5, 0.9, 0.0), v(-0.5, -0.9, 0.0), v(-1.0, 0.0, 0.0)],
        max_range_m: 3.0,
        min_separation_m: 0.4,
        keep_out: vec![v1::HalfSpace { normal: Some(v(0.0, 0.0, -2.0)), offset: -1.0 }],
        min_altitude_m: Some(0.5),
        max_altitude_m: None,
        neighbourhood_m: Some(2.5),
    }
}

fn footholds_wire() -> v1::FootholdProblem {
    let r = 0.12 + 0.093 + 0.17;
    let nominal = [45f64, 135.0, 225.0, 315.0]
        .iter()
        .map(|d| v(0.3 + r * d.to_radians().cos(), r * d.to_radians().sin(), 0.0))
        .collect();
    v1::FootholdProblem {
        robot: Some(v1::Robot {
            legs: Some(v1::LegGeometry { mount_radius_m: Some(0.12), ..Default::default() }),
            ..Default::default()
        }),
        body: Some(v(0.3, 0.0, 0.3)),
        body_yaw_rad: 0.1,
        nominal,
        stance: vec![true, true, true, false],
        com_margin_m: Some(0.03),
        reach_polygon_sides: Some(9),
        com: Some(v(0.31, 0.01, 0.0)),
    }
}

fn with(problem: wire_problem::Problem) -> v1::PlanPlacementRequest {
    v1::PlanPlacementRequest { problem: Some(problem), infeasible_as_status: true }
}

fn round_trip(wire: &v1::PlanPlacementRequest) -> PlacementRequest {
    let domain = placement_request(wire).expect("converts");
    let again = placement_request_to_proto(&domain).expect("goes back on the wire");
    assert_eq!(placement_request(&again).expect("converts again"), domain);
    domain
}

#[test]
fn safety_filter_problem_round_trips_with_the_simulator_settings() {
    let d = round_trip(&safety_wire());
    let PlacementProblem::SafetyFilter(s) = d.problem else { panic!("a safety step") };
    assert_eq!(s.positions.len(), 3);
    assert_eq!(s.nominal_velocities[1], Vec3::new(-0.5, 0.0, 0.0));
    assert_eq!(s.settings.d_min, 0.3);
    assert_eq!(s.settings.pair_range, 3.0 * 0.3, "default activation range 3·d_min");
    assert_eq!(s.settings.barrier_rate, 0.8);
    assert_eq!(s.settings.leader_clearance, None, "no leader in the problem");
    assert_eq!(s.settings.geofence.len(), 6);
    assert_eq!(s.period_s, 0.025);
    assert_eq!(s.settings.strategy, FilterStrategy::Decomposed, "unspecified is decomposed");
    // The decentralised strategy round-trips; an unknown number is refused, naming the field.
    let mut wire = safety_wire();
    let Some(wire_problem::Problem::SafetyFilter(p)) = wire.problem.as_mut() else { panic!("safety") };
    p.settings.as_mut().expect("settings").strategy = v1::SafetyFilterStrategy::Decentralized as i32;
    let d = round_trip(&wire);
    let PlacementProblem::SafetyFilter(s) = d.problem else { panic!("a safety step") };
    assert_eq!(s.settings.strategy, FilterStrategy::Decentralized);
    let Some(wire_problem::Problem::SafetyFilter(p)) = wire.problem.as_mut() else { panic!("safety") };
    p.settings.as_mut().expect("settings").strategy = 7;
    let e = placement_request(&wire).expect_err("unknown strategy");
    assert!(e.field().ends_with("settings.strategy"), "{}", e.field());
}

#[test]
fn slot_problem_round_trips_and_keeps_one_sided_altitude() {
    let wire = with(wire_problem::Problem::Slots(slots_wire()));
    let d = round_trip(&wire);
    let PlacementProblem::Slots(s) = &d.problem else { panic!("slots") };
    assert_eq!(s.leader, Vec3::new(1.0, 2.0, 1.0));
    assert_eq!(s.settings.max_range, Some(3.0));
    assert_eq!(s.settings.neighbourhood, 2.5);
    assert_eq!(s.settings.keep_out, vec![HalfSpace::new([0.0, 0.0, -2.0], -1.0)]);
    assert_eq!(s.settings.altitude, Some([0.5, 1.0 + ALTITUDE_FAR_M]));
    let back = placement_request_to_proto(&d).expect("on the wire");
    let Some(wire_problem::Problem::Slots(p)) = back.problem else { panic!("slots") };
    assert_eq!((p.min_altitude_m, p.max_altitude_m), (Some(0.5), None));
    assert!(back.infeasible_as_status);
}

#[test]
fn foothold_problem_round_trips_with_planar_ground() {
    let d = round_trip(&with(wire_problem::Problem::Footholds(footholds_wire())));
    let PlacementProblem::Footholds(f) = &d.problem else { panic!("footholds") };
    assert_eq!(f.settings.arc_segments, 6, "9 sides = 2 radial + inner tangent + 6 chords");
    assert_eq!(f.settings.com_margin, 0.03);
    assert_eq!(f.com, [0.31, 0.01]);
    assert!((f.body_height() - 0.3).abs() < 1e-15);
    let legs = f.legs();
    assert_eq!(legs.len(), 4);
    assert!((legs[1].mount[0] + 0.12 * std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
    assert_eq!(legs[0].l_fa, 0.206);
    assert_eq!(legs[0].alpha_range, [-60f64.to_radians(), 60f64.to_radians()]);
}

#[test]
fn foothold_defaults_follow_the_proto() {
    let mut p = footholds_wire();
    p.reach_polygon_sides = None;
    p.com = None;
    p.com_margin_m = None;
    let d = placement_request(&with(wire_problem::Problem::Footholds(p))).expect("converts");
    let PlacementProblem::Footholds(f) = d.problem else { panic!("footholds") };
    assert_eq!(f.settings.arc_segments, 5, "8 sides by default");
    assert_eq!(f.settings.com_margin, 0.02);
    assert_eq!(f.com, [0.3, 0.0], "the body's x, y");
}

fn field_of(r: &v1::PlanPlacementRequest) -> String {
    placement_request(r).expect_err("refused").field().to_owned()
}

#[test]
fn bad_fields_name_their_path() {
    let mut r = safety_wire();
    if let Some(wire_problem::Problem::SafetyFilter(p)) = r.problem.as_mut() {
        p.positions[2].y = f64::NAN;
    }
    assert_eq!(field_of(&r), "safety_filter.positions[2]");

    let mut r = safety_wire();
    if let Some(wire_problem::Problem::SafetyFilter(p)) = r.problem.as_mut() {
        p.positions[2] = p.positions[0];
    }
    assert_eq!(field_of(&r), "safety_filter.positions[2]");

    let mut r = safety_wire();
    if let Some(wire_problem::Problem::SafetyFilter(p)) = r.problem.as_mut() {
        p.nominal_velocities.pop();
    }
    assert_eq!(field_of(&r), "safety_filter.nominal_velocities");

    let mut s = slots_wire();
    s.neighbourhood_m = Some(0.3);
    assert_eq!(field_of(&with(wire_problem::Problem::Slots(s))), "slots.neighbourhood_m");
    let mut s = slots_wire();
    s.keep_out[0].normal = Some(v(0.0, 0.0, 0.0));
    assert_eq!(field_of(&with(wire_problem::Problem::Slots(s))), "slots.keep_out[0].normal");
    let mut s = slots_wire();
    s.max_altitude_m = Some(0.1);
    assert_eq!(field_of(&with(wire_problem::Problem::Slots(s))), "slots.min_altitude_m");

    let mut f = footholds_wire();
    f.nominal[3].z = 0.01;
    assert_eq!(field_of(&with(wire_problem::Problem::Footholds(f))), "footholds.nominal[3].z");
    let mut f = footholds_wire();
    f.reach_polygon_sides = Some(3);
    assert_eq!(field_of(&with(wire_problem::Problem::Footholds(f))), "footholds.reach_polygon_sides");
    let mut f = footholds_wire();
    f.robot = Some(v1::Robot {
        legs: Some(v1::LegGeometry { mount_yaw_rad: vec![0.0; 3], ..Default::default() }),
        ..Default::default()
    });
    assert_eq!(field_of(&with(wire_problem::Problem::Footholds(f))), "footholds.robot.legs.mount_yaw_rad");
    let mut f = footholds_wire();
    f.stance = vec![true, false, false, false];
    assert_eq!(field_of(&with(wire_problem::Problem::Footholds(f))), "footholds.stance");

    assert_eq!(field_of(&v1::PlanPlacementRequest::default()), "problem");
}

#[test]
fn settings_the_wire_cannot_carry_are_refused_not_dropped() {
    let mut d = placement_request(&safety_wire()).expect("converts");
    if let PlacementProblem::SafetyFilter(s) = &mut d.problem {
        s.settings.geofence[0] = HalfSpace::new([1.0, 1.0, 0.0], 3.0);
    }
    let e = placement_request_to_proto(&d).expect_err("not a box");
    assert_eq!(e.field(), "safety_filter.settings.geofence");
    if let PlacementProblem::SafetyFilter(s) = &mut d.problem {
        s.settings.geofence.clear();
        s.settings.tracking_margin = 0.0;
    }
    assert!(matches!(placement_request_to_proto(&d), Err(ConvertError::Unsupported { .. })));
}

fn solved(solution: PlacementSolution) -> PlacementOutcome<PlacementSolution> {
    PlacementOutcome::Solved(Solved {
        solution,
        objective: 0.125,
        active: vec![
            ActiveConstraint { set: ConstraintSet::Separation, index: 2, multiplier: 0.5 },
            ActiveConstraint { set: ConstraintSet::SupportMargin, index: 5, multiplier: 1.5 },
        ],
        iterations: 9,
        reduced_accuracy: false,
    })
}

#[test]
fn responses_round_trip_for_every_solution_kind() {
    let outcomes = [
        solved(PlacementSolution::Velocities {
            velocities: vec![Vec3::new(0.1, 0.2, 0.3), Vec3::new(-1.0, 0.0, 0.5)],
            max_correction: 0.004,
        }),
        solved(PlacementSolution::Slots(SlotPlacement {
            slots: vec![Vec3::new(1.0, 2.0, 3.0), Vec3::new(1.5, 2.0, 3.0)],
            pairs: vec![(0, 1)],
            min_separation: 0.5,
            max_range: 3.7,
        })),
        solved(PlacementSolution::Footholds {
            footholds: vec![Vec3::new(0.3, 0.2, 0.0); 4],
            support_margin: Some(0.021),
        }),
        solved(PlacementSolution::Footholds { footholds: vec![Vec3::zeros(); 4], support_margin: None }),
        PlacementOutcome::Infeasible { constraint_sets: vec![ConstraintSet::Range, ConstraintSet::KeepOut] },
        PlacementOutcome::Infeasible { constraint_sets: vec![ConstraintSet::SupportMargin] },
    ];
    for o in outcomes {
        let wire = placement_response(&o).expect("on the wire");
        assert_eq!(placement_response_from_proto(&wire).expect("back"), o);
    }
}

#[test]
fn infeasible_response_names_the_sets() {
    let o: PlacementOutcome<PlacementSolution> =
        PlacementOutcome::Infeasible { constraint_sets: vec![ConstraintSet::Range, ConstraintSet::KeepOut] };
    let wire = placement_response(&o).expect("on the wire");
    let status = wire.status.expect("status");
    assert_eq!(status.code, v1::PlacementStatusCode::Infeasible as i32);
    assert_eq!(status.constraint_set, "range + keep_out");
    assert!(status.detail.contains("together"), "{}", status.detail);
    assert!(wire.solution.is_none());
    let o: PlacementOutcome<PlacementSolution> =
        PlacementOutcome::NotConverged { iterations: 100, reason: "MaxIterations".into() };
    assert!(matches!(placement_response(&o), Err(ConvertError::Unsupported { .. })));
}

#[test]
fn every_set_name_parses_back_and_debug_names_too() {
    for set in ALL_SETS {
        assert_eq!(constraint_set_from_name(constraint_set_name(set)), Some(set));
        assert_eq!(constraint_set_from_name(&format!("{set:?}")), Some(set));
    }
    assert_eq!(constraint_set_from_name("gravity"), None);
}
