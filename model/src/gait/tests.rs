//! Tests of the gait parameters and schedules: the ξ compensation, validation, servo-speed and reach
//! errors, schedule timing and length, tick conversion (split out of `gait.rs`).

use super::*;
use proptest::prelude::*;

fn robot() -> RobotGeometry {
    RobotGeometry::default()
}

#[test]
fn xi_matches_spec_references() {
    let cases = [
        (45.0, 10.0, 1.715),
        (45.0, 20.0, 6.551),
        (45.0, 30.0, 13.826),
        (30.0, 10.0, 2.890),
        (30.0, 20.0, 10.397),
        (30.0, 30.0, 20.656),
    ];
    for (beta, alpha, expected) in cases {
        let got = xi(f64::to_radians(alpha), f64::to_radians(beta)).unwrap().to_degrees();
        assert!((got - expected).abs() < 6e-4, "ξ(α {alpha}°, β {beta}°) = {got}° vs {expected}°");
    }
    assert!(xi(0.0, 0.7).unwrap().abs() < 1e-12);
}

#[test]
fn xi_satisfies_eq_7_equal_to_eq_6() {
    // (cos β − cos(β + ξ))·l_UA = 2(1 − cos α)·l_UA cos β.
    let (alpha, beta, l_ua) = (0.4f64, 0.6f64, 0.154);
    let x = xi(alpha, beta).unwrap();
    let lhs = (beta.cos() - (beta + x).cos()) * l_ua;
    assert!((lhs - horizontal_shift(alpha, l_ua * beta.cos())).abs() < 1e-12);
}

#[test]
fn xi_rejects_bad_input() {
    assert!(matches!(xi(f64::NAN, 0.5), Err(GaitError::NonFinite { .. })));
    assert!(matches!(xi(2.0, 0.5), Err(GaitError::OutOfRange { field: "alpha_sh", .. })));
    assert!(matches!(xi(0.2, 0.0), Err(GaitError::OutOfRange { field: "beta_init", .. })));
}

#[test]
fn validation_errors_name_the_field() {
    let s = JointServos::default();
    let mut g = GaitParams::paper_type2();
    assert!(g.validate_ranges(&s).is_ok());
    g.beta_init_rad = f64::NAN;
    assert!(matches!(g.validate_ranges(&s), Err(GaitError::NonFinite { field: "beta_init_rad", .. })));
    let mut g = GaitParams::paper_type2();
    g.beta_init_rad = 1.5;
    assert!(matches!(g.validate_ranges(&s), Err(GaitError::OutOfRange { field: "beta_init_rad", .. })));
    let mut g = GaitParams::paper_type2();
    g.command_period_s = 0.0;
    assert!(matches!(g.validate_ranges(&s), Err(GaitError::OutOfRange { field: "command_period_s", .. })));
    let mut g = GaitParams::paper_type2();
    g.steps = 0;
    assert!(matches!(g.validate_ranges(&s), Err(GaitError::OutOfRange { field: "steps", .. })));
    let mut g = GaitParams::paper_type2();
    g.type2.alpha_max_rad = -0.1;
    assert!(matches!(g.validate_ranges(&s), Err(GaitError::OutOfRange { field: "type2.alpha_max_rad", .. })));
    let mut g = GaitParams::paper_type1();
    g.type1.stroke_fraction = 1.5;
    assert!(matches!(
        g.validate_ranges(&s),
        Err(GaitError::OutOfRange { field: "type1.stroke_fraction", .. })
    ));
    let mut g = GaitParams::paper_type1();
    g.type1.spiral_compression = f64::INFINITY;
    assert!(matches!(g.validate_ranges(&s), Err(GaitError::NonFinite { .. })));
}

#[test]
fn servo_speed_above_no_load_speed_is_rejected() {
    let s = JointServos::default();
    let mut g = GaitParams::paper_type2();
    // MX-106 (β) is the slowest at 45 rpm = 4.71 rad/s.
    g.servo_speed_rad_s = 5.0;
    match g.validate_ranges(&s) {
        Err(GaitError::ServoTooFast { joint: Joint::Beta, max_rad_s, .. }) => {
            assert!((max_rad_s - 45.0 * 2.0 * std::f64::consts::PI / 60.0).abs() < 1e-12)
        }
        other => panic!("expected ServoTooFast, got {other:?}"),
    }
    g.servo_speed_rad_s = -1.0;
    assert!(matches!(g.validate_ranges(&s), Err(GaitError::OutOfRange { field: "servo_speed_rad_s", .. })));
}

#[test]
fn unreachable_gait_is_reported_with_distance() {
    // s = 1 puts the stance start on the straight leg; the spiral then overshoots it by 14 %
    // of x_f close to the ground, out of reach.
    let r = robot();
    let mut g = GaitParams::paper_type1();
    g.type1.stance_start_fraction = 1.0;
    g.type1.spiral_compression = 0.05;
    match g.validate(&r, &JointServos::default()) {
        Err(GaitError::Unreachable { distance_m, phase, .. }) => {
            assert!(distance_m > 0.0 && distance_m < 0.05, "{distance_m}");
            assert_eq!(phase, "type 1 swing");
        }
        other => panic!("expected a reach error, got {other:?}"),
    }
    // The same gait with the default margin s = 0.9 is reachable.
    g.type1.stance_start_fraction = 0.9;
    assert!(g.validate(&r, &JointServos::default()).is_ok());
}

#[test]
fn schedules_respect_the_servo_speed() {
    let r = robot();
    let s = JointServos::default();
    for g in [GaitParams::paper_type1(), GaitParams::paper_type2()] {
        let sched = generate_schedule(&r, &s, &g).unwrap();
        assert!(sched.max_joint_speed_rad_s() <= g.servo_speed_rad_s * (1.0 + 1e-9));
        // The fastest joint runs close to the servo speed (the duration is not padded).
        assert!(sched.max_joint_speed_rad_s() > 0.8 * g.servo_speed_rad_s, "{:?}", g.gait);
        assert_eq!(sched.steps(), g.steps);
        assert_eq!(sched.times.len(), sched.joints.len());
        assert_eq!(sched.stance.len(), sched.joints.len());
        assert!(sched.stance[0].iter().all(|&s| s) && sched.stance.last().unwrap().iter().all(|&s| s));
    }
}

#[test]
fn absurdly_long_schedules_are_refused() {
    let mut g = GaitParams::paper_type2();
    g.servo_speed_rad_s = 1e-6;
    g.command_period_s = 0.001;
    assert!(matches!(
        generate_schedule(&robot(), &JointServos::default(), &g),
        Err(GaitError::OutOfRange { field: "commands in the schedule", .. })
    ));
}

#[test]
fn goals_convert_to_ticks() {
    let s = JointServos::default();
    let sched = generate_schedule(&robot(), &s, &GaitParams::paper_type2()).unwrap();
    let ticks = sched.goal_ticks(&s).unwrap();
    assert_eq!(ticks.len(), sched.len());
    let q = sched.joints[0][1];
    assert_eq!(ticks[0][1][1], s.beta.rad_to_ticks(q.beta).unwrap());
    assert!((s.beta.ticks_to_rad(ticks[0][1][1]) - q.beta).abs() <= 0.5 * s.beta.resolution_rad());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// Any parameters give either a schedule that respects the servo speed and the joint
    /// limits, or a typed error; never a panic.
    #[test]
    fn schedules_are_valid_or_typed_errors(
        type1 in any::<bool>(),
        beta_deg in 0.0f64..90.0,
        speed in 0.05f64..6.0,
        period in 0.0005f64..0.2,
        s in 0.5f64..1.1,
        m in 0.2f64..1.1,
        c in 0.1f64..1.5,
        alpha_deg in 0.0f64..70.0,
        swing in 0.0f64..0.2,
        exact in any::<bool>(),
    ) {
        let mut g = if type1 { GaitParams::paper_type1() } else { GaitParams::paper_type2() };
        g.steps = 1;
        g.beta_init_rad = beta_deg.to_radians();
        g.servo_speed_rad_s = speed;
        g.command_period_s = period;
        g.type1 = Type1Params { stance_start_fraction: s, stroke_fraction: m, spiral_compression: c };
        g.type2.alpha_max_rad = alpha_deg.to_radians();
        g.type2.swing_height_m = swing;
        g.type2.compensation = if exact { Type2Compensation::ExactIk } else { Type2Compensation::PaperXi };
        let r = robot();
        if let Ok(sched) = generate_schedule(&r, &JointServos::default(), &g) {
            prop_assert!(sched.max_joint_speed_rad_s() <= speed * (1.0 + 1e-9));
            for q in &sched.joints {
                for qi in q {
                    prop_assert!(r.leg.limits.check(qi).is_ok());
                }
            }
            prop_assert!(sched.nominal_step_length_m > 0.0);
        }
    }
}
