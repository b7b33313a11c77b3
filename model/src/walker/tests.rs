//! Tests of the walker: whole walks of both gait types, the metrics, the recorded series, sway and
//! input errors (split out of `walker.rs`).

use super::*;
use crate::gait::{Type2Compensation, type2};

fn one_metre(gait: GaitParams, cfg: &WalkerConfig) -> GaitParams {
    gait.covering(&cfg.robot, 1.0).unwrap()
}

fn noise_free() -> WalkerConfig {
    WalkerConfig { tracking: TrackingSettings::ideal(), ..WalkerConfig::default() }
}

#[test]
fn noise_free_type2_walk_is_straight_with_the_predicted_step() {
    let cfg = noise_free();
    for comp in [Type2Compensation::PaperXi, Type2Compensation::ExactIk] {
        let mut g = GaitParams::paper_type2();
        g.type2.compensation = comp;
        let g = one_metre(g, &cfg);
        let r = simulate_walk(&cfg, &g).unwrap();
        let m = r.metrics;
        let predicted = type2::step_length_m(&cfg.robot, &g);
        assert!(m.max_crosstrack_m < 1e-9, "{comp:?}: crosstrack {}", m.max_crosstrack_m);
        assert!(m.yaw_max_abs_rad < 1e-9, "{comp:?}: yaw {}", m.yaw_max_abs_rad);
        assert!(
            (m.mean_step_length_m - predicted).abs() < 1e-6,
            "{comp:?}: {} vs {predicted}",
            m.mean_step_length_m
        );
        assert!(m.step_length_std_m < 1e-6);
        assert!(m.distance_m >= 1.0 && (m.distance_m - predicted * g.steps as f64).abs() < 1e-6);
        assert!(m.end_error_m < 1e-6);
        assert_eq!(r.body.len(), r.schedule.len() + 1);
        assert_eq!(r.joints.len(), r.body.len());
        assert_eq!(r.torques_nm.len(), r.body.len());
    }
    // The step the geometry predicts at the paper's best setting: 2·ρ(30°)·sin 30° = ρ(30°).
    let g = GaitParams::paper_type2();
    let rho = 0.093 + 0.154 * (45f64 + 13.826).to_radians().cos();
    assert!((type2::step_length_m(&cfg.robot, &g) - rho).abs() < 1e-4);
}

#[test]
fn quantised_noise_free_walks_stay_within_a_millimetre() {
    let cfg = WalkerConfig {
        tracking: TrackingSettings { quantise: true, deadband: true, ..TrackingSettings::ideal() },
        ..WalkerConfig::default()
    };
    let m = simulate_walk_metrics(&cfg, &one_metre(GaitParams::paper_type2(), &cfg)).unwrap();
    assert!(m.max_crosstrack_m < 1e-3, "{}", m.max_crosstrack_m);
}

#[test]
fn ideal_type1_walk_is_straight_with_the_stroke_as_step() {
    let cfg = WalkerConfig::ideal();
    let g = one_metre(GaitParams::paper_type1(), &cfg);
    let m = simulate_walk_metrics(&cfg, &g).unwrap();
    assert!(m.max_crosstrack_m < 1e-9 && m.yaw_max_abs_rad < 1e-9);
    assert!(m.max_foot_slip_m < 1e-9, "slip {}", m.max_foot_slip_m);
    let stroke = 0.8 * 0.9 * cfg.robot.leg.stance_extent(g.beta_init_rad);
    assert!((m.mean_step_length_m - stroke).abs() < 1e-9);
    assert_eq!(m.sway_rms_rad, 0.0);
}

#[test]
fn servos_realise_each_command_one_period_later() {
    let cfg = WalkerConfig::ideal();
    let mut g = GaitParams::paper_type2();
    g.steps = 1;
    let r = simulate_walk(&cfg, &g).unwrap();
    for k in 0..r.schedule.len() {
        for leg in 0..4 {
            let (a, b) = (r.schedule.joints[k][leg], r.joints[k + 1][leg]);
            assert!((a.alpha - b.alpha).abs() < 1e-12 && (a.beta - b.beta).abs() < 1e-12);
            assert!((a.gamma - b.gamma).abs() < 1e-12);
        }
    }
}

#[test]
fn servo_speed_above_a_joint_servo_is_rejected() {
    let mut cfg = WalkerConfig::ideal();
    let g = GaitParams::paper_type2();
    cfg.servos.alpha.no_load_speed_rad_s = 0.5 * g.servo_speed_rad_s;
    assert!(matches!(
        simulate_walk(&cfg, &g),
        Err(WalkError::Gait(GaitError::ServoTooFast { joint: Joint::Alpha, .. }))
    ));
}

#[test]
fn type1_sways_more_than_type2() {
    let mut t1_lat = 0.0;
    let mut t2_lat = 0.0;
    let mut t1_total = 0.0;
    let mut t2_total = 0.0;
    for seed in 0..4 {
        let cfg = WalkerConfig::default().with_seed(seed);
        let m1 = simulate_walk_metrics(&cfg, &one_metre(GaitParams::paper_type1(), &cfg)).unwrap();
        let m2 = simulate_walk_metrics(&cfg, &one_metre(GaitParams::paper_type2(), &cfg)).unwrap();
        t1_lat += m1.sway_lateral_rms_rad / 4.0;
        t2_lat += m2.sway_lateral_rms_rad / 4.0;
        t1_total += m1.sway_rms_rad / 4.0;
        t2_total += m2.sway_rms_rad / 4.0;
    }
    // The trot rocks across its path on the diagonal support; the type-2 step leans only along
    // it, during the push, onto its lifted legs.
    assert!(t1_lat > 0.01, "type 1 lateral sway {t1_lat}");
    assert!(t1_lat > 10.0 * t2_lat, "lateral sway: type 1 {t1_lat} vs type 2 {t2_lat}");
    assert!(t1_total > 0.0 && t2_total > 0.0);
}

#[test]
fn type2_lean_is_limited_by_the_swing_height() {
    let cfg = noise_free();
    let mut low = one_metre(GaitParams::paper_type2(), &cfg);
    low.type2.swing_height_m = 0.01;
    let mut high = low;
    high.type2.swing_height_m = 0.04;
    let a = simulate_walk_metrics(&cfg, &low).unwrap();
    let b = simulate_walk_metrics(&cfg, &high).unwrap();
    assert!(b.sway_max_rad > 2.0 * a.sway_max_rad, "{} vs {}", b.sway_max_rad, a.sway_max_rad);
}

#[test]
fn deterministic_for_a_seed() {
    let cfg = WalkerConfig::default().with_seed(42);
    let g = one_metre(GaitParams::paper_type2(), &cfg);
    let a = simulate_walk(&cfg, &g).unwrap();
    let b = simulate_walk(&cfg, &g).unwrap();
    assert_eq!(a, b);
    let c = simulate_walk(&cfg.with_seed(43), &g).unwrap();
    assert_ne!(a.body, c.body);
    assert_eq!(simulate_walk_metrics(&cfg, &g).unwrap(), a.metrics);
}

#[test]
fn torques_stay_within_stall_for_the_paper_defaults() {
    let cfg = WalkerConfig::default();
    for g in [GaitParams::paper_type2(), GaitParams::paper_type1()] {
        let g = one_metre(g, &cfg);
        let r = simulate_walk(&cfg, &g).unwrap();
        let m = r.metrics;
        assert!(m.torque_within_margin && m.max_torque_ratio < cfg.torque_margin, "{:?}: {m:?}", g.gait);
        // The upper arm carries the largest share of the weight.
        assert_eq!(m.max_torque_servo.joint, Joint::Beta, "{:?}", g.gait);
        let series = r.torque_series(m.max_torque_servo);
        let peak = series.iter().fold(0.0f64, |a, t| a.max(t.abs()));
        assert!((peak - m.max_torque_nm).abs() < 1e-12);
        assert!(peak / cfg.servos.beta.stall_torque_nm > 0.1, "a real load: {peak} N·m");
    }
}

#[test]
fn paper_xi_slips_where_exact_ik_does_not() {
    let cfg = WalkerConfig::ideal();
    let paper = one_metre(GaitParams::paper_type2(), &cfg);
    let mut exact = paper;
    exact.type2.compensation = Type2Compensation::ExactIk;
    let mp = simulate_walk_metrics(&cfg, &paper).unwrap();
    let me = simulate_walk_metrics(&cfg, &exact).unwrap();
    assert!(mp.max_foot_slip_m > 0.03, "paper ξ slip {}", mp.max_foot_slip_m);
    assert!(me.max_foot_slip_m < 1e-9, "exact slip {}", me.max_foot_slip_m);
}

#[test]
fn bad_configuration_is_a_typed_error() {
    let g = GaitParams::paper_type2();
    let cfg = WalkerConfig { torque_margin: 0.0, ..WalkerConfig::default() };
    assert!(matches!(simulate_walk(&cfg, &g), Err(WalkError::Config { field: "torque_margin", .. })));
    let cfg = WalkerConfig { torque_margin: f64::NAN, ..WalkerConfig::default() };
    assert!(matches!(simulate_walk(&cfg, &g), Err(WalkError::Config { .. })));
    let mut cfg = WalkerConfig::default();
    cfg.sway.substeps = 0;
    assert!(matches!(simulate_walk_metrics(&cfg, &g), Err(WalkError::Config { field: "sway.substeps", .. })));
    let mut cfg = WalkerConfig::default();
    cfg.tracking.noise_std_rad = -1.0;
    assert!(matches!(simulate_walk(&cfg, &g), Err(WalkError::Servo(_))));
    let mut bad = g;
    bad.beta_init_rad = f64::NAN;
    assert!(matches!(
        simulate_walk(&WalkerConfig::default(), &bad),
        Err(WalkError::Gait(GaitError::NonFinite { field: "beta_init_rad", .. }))
    ));
    let mut cfg = WalkerConfig::default();
    cfg.robot.leg.upper_arm_m = -0.1;
    assert!(matches!(simulate_walk(&cfg, &g), Err(WalkError::Leg(_))));
}

#[test]
fn a_lean_past_the_fall_limit_is_reported() {
    let mut cfg = noise_free();
    cfg.sway.max_tilt_rad = 1e-4;
    let g = GaitParams::paper_type1();
    assert!(matches!(simulate_walk_metrics(&cfg, &g), Err(WalkError::TipsOver { .. })));
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(16))]
    /// Any gait the generator accepts simulates to finite metrics or a typed error.
    #[test]
    fn walks_give_finite_metrics_or_typed_errors(
        type1 in proptest::bool::ANY,
        beta_deg in 15.0f64..70.0,
        alpha_deg in 5.0f64..45.0,
        swing in 0.005f64..0.08,
        seed in 0u64..1000,
    ) {
        let mut g = if type1 { GaitParams::paper_type1() } else { GaitParams::paper_type2() };
        g.steps = 2;
        g.beta_init_rad = beta_deg.to_radians();
        g.type2.alpha_max_rad = alpha_deg.to_radians();
        g.type2.swing_height_m = swing;
        match simulate_walk_metrics(&WalkerConfig::default().with_seed(seed), &g) {
            Ok(m) => {
                for v in [m.mean_crosstrack_m, m.max_crosstrack_m, m.yaw_std_rad, m.mean_step_length_m,
                          m.distance_m, m.max_foot_slip_m, m.max_torque_ratio, m.sway_rms_rad] {
                    proptest::prop_assert!(v.is_finite());
                }
            }
            Err(WalkError::Gait(_) | WalkError::TipsOver { .. }) => {}
            Err(e) => proptest::prop_assert!(false, "unexpected error {e}"),
        }
    }
}

/// Paper Table IV (1 m, type 2, with noise): mean / max crosstrack 0.027 / 0.104 m at β 30°,
/// 0.021 / 0.048 m at β 45°. The simulation is compared, not fitted; the figures are in the
/// report. What must hold: finite figures, and the paper's ordering (β 30° worse than 45°).
#[test]
fn table_iv_comparison() {
    let mut rows = Vec::new();
    for beta in [30.0f64, 45.0] {
        let (mut mean, mut max) = (0.0, 0.0);
        for seed in 0..4 {
            let cfg = WalkerConfig::default().with_seed(seed);
            let mut g = GaitParams::paper_type2();
            g.beta_init_rad = beta.to_radians();
            let m = simulate_walk_metrics(&cfg, &one_metre(g, &cfg)).unwrap();
            assert!(m.mean_crosstrack_m.is_finite() && m.max_crosstrack_m.is_finite());
            mean += m.mean_crosstrack_m / 4.0;
            max += m.max_crosstrack_m / 4.0;
        }
        println!("Table IV sim, type 2, beta {beta}: mean {mean:.4} m, max {max:.4} m");
        rows.push((mean, max));
    }
    assert!(rows[0].0 > rows[1].0, "β 30° should track worse than 45°: {rows:?}");
}
