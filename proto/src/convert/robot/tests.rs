//! Tests of the walking leader's conversions: exact round trips of walkers, gaits and trial metrics,
//! and named bad fields (split out of `robot.rs`).

use super::*;
use swarmgear_model::gait::Type2Compensation;
use swarmgear_model::leg::Joint;
use swarmgear_model::walker::ServoId;

fn walker() -> WalkerConfig {
    let mut w = WalkerConfig::default();
    w.robot.leg.foot_offset_m = 0.01;
    w.robot.body_mass_kg = 2.2;
    w.robot.mount_yaw_rad[1] = 2.4;
    w.servos.alpha = ServoSpec::of(ServoModel::Mx64);
    w.tracking.noise_std_rad = 0.001;
    w.sway.enabled = false;
    w.torque_margin = 0.7;
    w
}

#[test]
fn walker_round_trips_exactly() {
    let w = walker();
    let wire = walk_scenario_to_proto(&w, 1.5, Some(3)).expect("carried");
    let back = walk_scenario("walk", Some(&wire)).expect("converts");
    assert_eq!(
        back,
        WalkSetting {
            walker: w,
            distance_m: 1.5,
            trials: Some(3),
            fidelity: WalkerFidelity::Kinematic,
            physics: swarmgear_physics::PhysicsParams::default()
        }
    );
    let default = walk_scenario("walk", None).expect("defaults");
    assert_eq!(default.walker, WalkerConfig::default());
    assert_eq!((default.distance_m, default.trials), (1.0, None));
}

#[test]
fn gaits_round_trip_exactly() {
    let robot = RobotGeometry::default();
    let mut t2 = GaitParams::paper_type2();
    t2.type2.compensation = Type2Compensation::ExactIk;
    t2.type2.dwell_s = 0.5;
    let mut t1 = GaitParams::paper_type1();
    t1.type1.stroke_fraction = 0.55;
    for p in [t1, t2] {
        let wire = gait_params_to_proto(&p, &robot);
        assert_eq!(gait_params("gait", &wire, &robot, 1.0).expect("converts"), p);
    }
    // Without steps the gait covers the distance.
    let wire = v1::GaitParams { steps: None, ..gait_params_to_proto(&t2, &robot) };
    let p = gait_params("gait", &wire, &robot, 1.0).expect("converts");
    assert_eq!(p, t2.covering(&robot, 1.0).expect("covers"));
}

#[test]
fn bad_fields_are_named() {
    let robot = RobotGeometry::default();
    let mut g = gait_params_to_proto(&GaitParams::paper_type2(), &robot);
    g.alpha_max_rad = None;
    assert_eq!(
        gait_params("walk.gait", &g, &robot, 1.0).expect_err("missing").field(),
        "walk.gait.alpha_max_rad"
    );
    let mut g = gait_params_to_proto(&GaitParams::paper_type1(), &robot);
    g.stroke_m = Some(0.5);
    assert_eq!(gait_params("g", &g, &robot, 1.0).expect_err("disagree").field(), "g.stroke_m");
    g.stroke_m = None;
    g.servo_speed_rad_s = Some(f64::NAN);
    assert_eq!(gait_params("g", &g, &robot, 1.0).expect_err("NaN").field(), "g.servo_speed_rad_s");
    let mut w = walk_scenario_to_proto(&walker(), 1.0, None).expect("carried");
    if let Some(s) = w.robot.as_mut().and_then(|r| r.servos.as_mut()).and_then(|s| s.forearm.as_mut()) {
        s.model = "XM-430".into();
    }
    let e = walk_scenario("walk", Some(&w)).expect_err("unknown servo");
    assert_eq!(e.field(), "walk.robot.servos.forearm.model");
    let w = v1::WalkScenario { torque_margin: Some(1.5), ..v1::WalkScenario::default() };
    assert_eq!(walk_scenario("walk", Some(&w)).expect_err("margin").field(), "walk.torque_margin");
    let mut sway = walker();
    sway.sway.damping_ratio = 0.5;
    assert!(matches!(walk_scenario_to_proto(&sway, 1.0, None), Err(ConvertError::Unsupported { .. })));
}

#[test]
fn trial_metrics_round_trip() {
    let m = swarmgear_optimizer::gait_tuning::TrialMetrics {
        mean_crosstrack_m: 0.01,
        max_crosstrack_m: 0.02,
        worst_crosstrack_m: 0.03,
        yaw_std_rad: 0.004,
        time_per_metre_s: 40.0,
        mean_step_length_m: 0.19,
        end_deviation_m: 0.015,
        distance_m: 1.02,
        max_foot_slip_m: 0.002,
        max_torque_ratio: 0.6,
        max_torque_servo: Some(ServoId { leg: 2, joint: Joint::Beta }),
        trials: 4,
    };
    assert_eq!(trial_metrics_from_proto("m", &trial_metrics_to_proto(&m)).expect("converts"), m);
}

proptest::proptest! {
    #[test]
    fn any_carried_walker_and_gait_round_trip(
        beta in 0.2f64..1.3,
        speed in 0.1f64..4.0,
        period in 0.005f64..0.2,
        steps in 1usize..40,
        shape in (0.1f64..1.0, 0.1f64..1.0, 0.05f64..2.0),
        alpha in 0.05f64..1.0,
        dwell in 0.0f64..3.0,
        trot in proptest::bool::ANY,
        legs in (0.05f64..0.3, 0.05f64..0.3, 0.0f64..0.05, 0.0f64..1.0),
        tracking in (proptest::bool::ANY, 0.0f64..0.01, 0.0f64..0.01, 0.0f64..2.0),
        margin in 0.05f64..1.0,
    ) {
        let mut w = WalkerConfig::default();
        (w.robot.leg.upper_arm_m, w.robot.leg.forearm_m, w.robot.leg.foot_offset_m, w.robot.leg.forearm_mass_kg) = legs;
        (w.tracking.quantise, w.tracking.backlash_rad, w.tracking.noise_std_rad, w.tracking.noise_correlation_s) =
            tracking;
        w.torque_margin = margin;
        let wire = walk_scenario_to_proto(&w, 1.0, None).expect("carried");
        let back = walk_scenario("walk", Some(&wire)).expect("converts");
        proptest::prop_assert_eq!(back.walker, w);

        let mut p = if trot { GaitParams::paper_type1() } else { GaitParams::paper_type2() };
        (p.beta_init_rad, p.servo_speed_rad_s, p.command_period_s, p.steps) = (beta, speed, period, steps);
        if trot {
            (p.type1.stance_start_fraction, p.type1.stroke_fraction, p.type1.spiral_compression) = shape;
        } else {
            (p.type2.alpha_max_rad, p.type2.swing_height_m, p.type2.dwell_s) = (alpha, shape.0 * 0.1, dwell);
        }
        let robot = w.robot;
        if robot.leg.stance_extent(beta) > 0.0 {
            let wire = gait_params_to_proto(&p, &robot);
            proptest::prop_assert_eq!(gait_params("gait", &wire, &robot, 1.0).expect("converts"), p);
        }
    }
}
