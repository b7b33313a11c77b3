//! The physics walker against physics it must obey and against the kinematic model: a standing
//! robot holds still, friction is what moves it, stance torques follow `leg`'s static model, an
//! overloaded robot falls, and a noise-free type-2 walk matches the kinematic step length.

use swarmgear_model::gait::GaitParams;
use swarmgear_model::leg::JointAngles;
use swarmgear_model::servo::{JointServos, ServoSpec};
use swarmgear_model::walker::{WalkerConfig, simulate_walk_metrics};
use swarmgear_physics::{
    PhysicsError, PhysicsParams, simulate_stand, simulate_walk, simulate_walk_metrics as physics_metrics,
};

fn beta(deg: f64) -> f64 {
    deg.to_radians()
}

#[test]
fn a_standing_robot_settles_and_holds_still() {
    let cfg = WalkerConfig::ideal();
    let pose = cfg.robot.leg.standing_pose(beta(45.0));
    let s = simulate_stand(&cfg.robot, &cfg.servos, &PhysicsParams::default(), pose, 11.0, 0.025).unwrap();
    // 1 s to land and sag onto the servos' compliance, then 10 s of holding.
    let settled = s[39];
    assert!((settled.t - 1.0).abs() < 1e-9);
    let mut drift: f64 = 0.0;
    for x in &s[40..] {
        let d = (x.position[0] - settled.position[0])
            .hypot(x.position[1] - settled.position[1])
            .hypot(x.position[2] - settled.position[2]);
        drift = drift.max(d);
    }
    eprintln!("standing drift over 10 s: {drift:.2e} m");
    assert!(drift <= 1e-3, "drift {drift} m");
    // All four feet carry the weight: the normal forces add up to m·g within 1 %.
    let last = s.last().unwrap();
    let total: f64 = last.contact_force_n.iter().map(|f| f[2]).sum();
    let weight = cfg.robot.total_mass_kg() * cfg.robot.gravity_m_s2;
    assert!(last.contact.iter().all(|&c| c));
    assert!((total - weight).abs() < 0.01 * weight, "{total} vs {weight}");
}

#[test]
fn stance_torques_match_the_static_model() {
    // On a frictionless floor the feet carry only normal forces; on a rough floor the four splayed
    // legs also push against each other through friction, which the static model takes as the
    // measured foot force (friction included) turned into the leg's mount frame.
    let cfg = WalkerConfig::ideal();
    let leg = &cfg.robot.leg;
    let g = cfg.robot.gravity_m_s2;
    for (floor, params) in
        [("frictionless", PhysicsParams::default().frictionless()), ("rough", PhysicsParams::default())]
    {
        for b in [30.0, 45.0] {
            let pose = leg.standing_pose(beta(b));
            let s = simulate_stand(&cfg.robot, &cfg.servos, &params, pose, 3.0, 0.025).unwrap();
            let last = s.last().unwrap();
            let mut friction: f64 = 0.0;
            for i in 0..4 {
                let q: JointAngles = last.joints[i];
                let [fx, fy, fz] = last.contact_force_n[i];
                friction = friction.max(fx.hypot(fy));
                let (sin, cos) = (cfg.robot.mount_yaw_rad[i] + last.yaw).sin_cos();
                let f = nalgebra::Vector3::new(cos * fx + sin * fy, -sin * fx + cos * fy, fz);
                let want = leg.static_torques(&q, &f, g);
                let got = last.torques_nm[i];
                let scale = want.iter().fold(0.0f64, |m, t| m.max(t.abs()));
                eprintln!("{floor}, β {b}° leg {i}: physics {got:.3?} static {want:.3?}");
                for j in 0..3 {
                    assert!(
                        (got[j] - want[j]).abs() <= 0.1 * scale,
                        "{floor}, β {b}° leg {i} joint {j}: {} vs {}",
                        got[j],
                        want[j]
                    );
                }
                // The dominant (upper-arm) torque itself within 10 %.
                assert!((got[1] - want[1]).abs() <= 0.1 * want[1].abs(), "{} vs {}", got[1], want[1]);
            }
            // The rough floor does carry friction (else its case would repeat the other).
            if floor == "rough" {
                assert!(friction > 0.05, "largest friction force {friction} N");
            } else {
                assert!(friction == 0.0, "{friction}");
            }
        }
    }
}

fn short_type2(b: f64, steps: usize) -> GaitParams {
    GaitParams { beta_init_rad: beta(b), steps, ..GaitParams::paper_type2() }
}

#[test]
fn friction_moves_the_robot_and_a_frictionless_floor_does_not() {
    let cfg = WalkerConfig::ideal();
    let gait = short_type2(45.0, 2);
    let rough = physics_metrics(&cfg, &PhysicsParams::default(), &gait).unwrap();
    let ice = physics_metrics(&cfg, &PhysicsParams::default().frictionless(), &gait).unwrap();
    let nominal = 2.0 * rough.walk.nominal_step_length_m;
    eprintln!(
        "distance on a rough floor {:.4} m, on a frictionless one {:.4} m (nominal {nominal:.4}); slip {:.4} / {:.4} m",
        rough.walk.distance_m, ice.walk.distance_m, rough.contacts.total_slip_m, ice.contacts.total_slip_m
    );
    assert!(rough.walk.distance_m > 0.8 * nominal);
    // Without friction no horizontal force acts on the robot: its centre of mass cannot travel
    // (only the body moves against the legs' shifting mass).
    assert!(ice.walk.distance_m.abs() < 0.15 * nominal);
    assert!(ice.contacts.total_slip_m > 3.0 * rough.contacts.total_slip_m);
}

#[test]
fn a_gait_beyond_the_servos_torque_tips_over() {
    // AX-12A (1.5 N·m) in every joint: holding the body on two feet needs about 2.6 N·m at the
    // upper arm.
    let ax = ServoSpec::ax12();
    let cfg =
        WalkerConfig { servos: JointServos { alpha: ax, beta: ax, gamma: ax }, ..WalkerConfig::ideal() };
    // At 90°/s the fall comes 3.4–3.6 s in at every step size from 0.25 to 1 ms; at 45°/s and
    // 135°/s the overloaded robot sometimes catches itself on a dragging swing foot (whether it
    // does is decided by millimetres, so those speeds make a poor test).
    let gait = GaitParams { servo_speed_rad_s: beta(90.0), ..short_type2(45.0, 2) };
    let kin = simulate_walk_metrics(&cfg, &gait).unwrap();
    assert!(kin.max_torque_ratio > 1.0, "the static model also says too weak: {}", kin.max_torque_ratio);
    let r = simulate_walk(&cfg, &PhysicsParams::default(), &gait);
    eprintln!("AX-12 walk: {:?}", r.as_ref().map(|w| w.metrics.contacts));
    assert!(matches!(r, Err(PhysicsError::TipsOver { .. })), "{r:?}");
}

#[test]
fn a_noise_free_type2_walk_matches_the_kinematic_step_length() {
    let cfg = WalkerConfig::ideal();
    for b in [30.0, 45.0] {
        let gait = short_type2(b, 3);
        let kin = simulate_walk_metrics(&cfg, &gait).unwrap();
        let phys = physics_metrics(&cfg, &PhysicsParams::default(), &gait).unwrap();
        let rel = (phys.walk.mean_step_length_m - kin.mean_step_length_m) / kin.mean_step_length_m;
        eprintln!(
            "β {b}°: step physics {:.4} m, kinematic {:.4} m ({:+.1} %)",
            phys.walk.mean_step_length_m,
            kin.mean_step_length_m,
            100.0 * rel
        );
        assert!(phys.walk.distance_m > 0.0);
        assert!(rel.abs() <= 0.15, "β {b}°: {rel}");
    }
}

#[test]
fn the_same_walk_twice_is_identical() {
    let cfg = WalkerConfig::ideal();
    let gait = short_type2(45.0, 1);
    let a = physics_metrics(&cfg, &PhysicsParams::default(), &gait).unwrap();
    let b = physics_metrics(&cfg, &PhysicsParams::default(), &gait).unwrap();
    assert_eq!(a, b);
}

#[test]
fn servo_tracking_noise_is_seeded() {
    let ideal = WalkerConfig::ideal();
    let noisy = WalkerConfig { tracking: WalkerConfig::default().tracking, ..ideal };
    let gait = short_type2(45.0, 1);
    let walk = |cfg: &WalkerConfig| physics_metrics(cfg, &PhysicsParams::default(), &gait).unwrap().walk;
    let (a, b, c) = (walk(&noisy.with_seed(1)), walk(&noisy.with_seed(1)), walk(&noisy.with_seed(2)));
    assert_eq!(a, b, "one seed, one walk");
    assert_ne!(a.mean_crosstrack_m, c.mean_crosstrack_m, "another seed, another walk");
    // Ideal servos: the seed does not matter.
    assert_eq!(walk(&ideal.with_seed(1)), walk(&ideal.with_seed(2)));
}

#[test]
fn bad_physics_parameters_are_refused() {
    let cfg = WalkerConfig::ideal();
    let gait = short_type2(45.0, 1);
    let p = PhysicsParams { friction: f64::NAN, ..PhysicsParams::default() };
    assert!(matches!(physics_metrics(&cfg, &p, &gait), Err(PhysicsError::Config { field: "friction", .. })));
    let p = PhysicsParams { solver_iterations: 0, ..PhysicsParams::default() };
    assert!(matches!(physics_metrics(&cfg, &p, &gait), Err(PhysicsError::Config { .. })));
}
