//! Tests of the cascaded follower model against independent integrations, SPEC §4's fleet and
//! closed-form steady states.

use super::*;
use crate::drone::{DroneFleet, DroneParams};

fn axis() -> CascadeAxis {
    CascadeAxis {
        kp: 1.8,
        kv: 5.0,
        ki: 2.0,
        lag_s: 0.08,
        feedforward: 0.7,
        latency: 0.0,
        v_max: 50.0,
        a_max: 500.0,
    }
}

/// Right-hand side of the continuous, unlimited axis (x, v, a, I) for inputs (u, w).
fn rhs(p: &CascadeAxis, s: [f64; 4], u: f64, w: f64) -> [f64; 4] {
    let v_ref = p.kp * (u - s[0]) + p.feedforward * w;
    let a_c = p.kv * (v_ref - s[1]) + p.ki * s[3];
    [s[1], s[2], (a_c - s[2]) / p.lag_s, v_ref - s[1]]
}

/// Classical RK4 over one held-input step of `h` in `n` sub-steps.
fn rk4(p: &CascadeAxis, mut s: [f64; 4], u: f64, w: f64, h: f64, n: usize) -> [f64; 4] {
    let dt = h / n as f64;
    let add = |a: [f64; 4], b: [f64; 4], k: f64| std::array::from_fn::<f64, 4, _>(|i| a[i] + k * b[i]);
    for _ in 0..n {
        let k1 = rhs(p, s, u, w);
        let k2 = rhs(p, add(s, k1, 0.5 * dt), u, w);
        let k3 = rhs(p, add(s, k2, 0.5 * dt), u, w);
        let k4 = rhs(p, add(s, k3, dt), u, w);
        s = std::array::from_fn(|i| s[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
    }
    s
}

#[test]
fn exact_step_matches_a_fine_rk4_integration() {
    let p = axis();
    let h = 0.025;
    let step = AxisStep::new(&p, h);
    let mut s = AxisState::default();
    let mut r = [0.0; 4];
    for k in 0..400 {
        let t = k as f64 * h;
        let (u, w) = (0.05 * (0.9 * t).sin(), 0.05 * 0.9 * (0.9 * t).cos());
        step.step(&mut s, u, w);
        r = rk4(&p, r, u, w, h, 200);
        for (got, want) in [s.x, s.v, s.a, s.i].iter().zip(r) {
            assert!((got - want).abs() < 1e-10, "step {k}: {got} vs {want}");
        }
    }
}

#[test]
fn without_integral_and_lag_it_is_the_feedforward_spec_loop() {
    // k_i = 0, T_a → 0: ẍ = k_v k_p (u − x) + k_v(k_ff w − ẋ), i.e. ω² = k_v k_p, 2ζω = k_v.
    let (kp, kv, kff, tau) = (0.9, 4.2, 0.6, 0.0375);
    let c =
        CascadeAxis { kp, kv, ki: 0.0, lag_s: 1e-5, feedforward: kff, latency: tau, v_max: 1e3, a_max: 1e6 };
    let cp = CascadeParams { axes: [c; 3], noise_std: 0.0 };
    let omega = (kv * kp).sqrt();
    let spec = DroneParams {
        omega,
        zeta: kv / (2.0 * omega),
        latency: tau,
        v_max: 1e3,
        a_max: 1e6,
        velocity_feedforward: kff,
        ..DroneParams::default()
    };
    let start = Vec3::new(0.1, -0.2, 1.0);
    let mut a = CascadeFleet::new(&cp, 0.025, &[start]).unwrap();
    let mut b = DroneFleet::new(&spec, 0.025, &[start]).unwrap();
    for j in 0..800 {
        let t = j as f64 * 0.025;
        let sp = start + Vec3::new(0.4 * (0.7 * t).sin(), 0.05 * t, 0.1 * (1.3 * t).cos());
        a.step(&[sp]).unwrap();
        b.step(&[sp]).unwrap();
        assert!((a.position(0) - b.position(0)).norm() < 2e-4, "period {j}");
    }
}

#[test]
fn a_ramp_is_followed_with_the_derived_lag() {
    // Integrator settled: e_v = 0, so k_p(u − x) + k_ff s = s, lag (1 − k_ff)/k_p·s, plus τ·s and
    // the hold's T/2·s.
    let dt = 0.025;
    let speed = 0.02;
    for (kff, tau) in [(0.0, 0.05), (0.7, 0.05), (1.0, 0.0375)] {
        let c = CascadeAxis { feedforward: kff, latency: tau, ..axis() };
        let mut f =
            CascadeFleet::new(&CascadeParams { axes: [c; 3], noise_std: 0.0 }, dt, &[Vec3::zeros()]).unwrap();
        let periods = 4000;
        for n in 1..=periods {
            f.step(&[Vec3::new(speed * (n - 1) as f64 * dt, 0.0, 0.0)]).unwrap();
        }
        let lag = speed * periods as f64 * dt - f.position(0).x;
        let want = (c.ramp_lag_s() + 0.5 * dt) * speed;
        assert!((lag - want).abs() < 1e-3 * speed, "k_ff {kff}: {lag} vs {want}");
    }
}

#[test]
fn a_held_setpoint_is_reached_and_limits_hold() {
    let c = CascadeAxis { v_max: 0.8, a_max: 2.0, latency: 0.05, ..axis() };
    let mut f =
        CascadeFleet::new(&CascadeParams { axes: [c; 3], noise_std: 0.0 }, 0.02, &[Vec3::zeros()]).unwrap();
    let target = Vec3::new(3.0, -2.0, 1.0);
    let mut saturated = false;
    for _ in 0..3000 {
        f.step(&[target]).unwrap();
        for s in f.axis_states(0) {
            assert!(s.a.abs() <= c.a_max + 1e-12, "{s:?}");
            saturated |= s.a.abs() > 0.9 * c.a_max;
        }
    }
    assert!(saturated, "the move must have come near the acceleration limit");
    assert!((f.position(0) - target).norm() < 1e-6, "{:?}", f.position(0));
}

#[test]
fn bad_parameters_and_inputs_are_rejected() {
    let bad = CascadeAxis { kp: 0.0, ..axis() };
    assert!(matches!(bad.validate(), Err(DroneError::OutOfRange { name: "cascade.kp", .. })));
    let bad = CascadeAxis { ki: f64::NAN, ..axis() };
    assert!(matches!(bad.validate(), Err(DroneError::NonFinite { name: "cascade.ki", .. })));
    let bad = CascadeAxis { feedforward: 2.5, ..axis() };
    assert!(matches!(bad.validate(), Err(DroneError::OutOfRange { name: "cascade.feedforward", .. })));
    let p = CascadeParams { noise_std: -1.0, ..CascadeParams::default() };
    assert!(p.validate().is_err());
    let ok = CascadeParams::default();
    assert!(matches!(CascadeFleet::new(&ok, 0.0, &[Vec3::zeros()]), Err(DroneError::InvalidPeriod { .. })));
    let mut f = CascadeFleet::new(&ok, 0.02, &[Vec3::zeros()]).unwrap();
    assert!(matches!(f.step(&[]), Err(DroneError::SizeMismatch { .. })));
    assert!(matches!(
        f.reset(&[Vec3::new(f64::NAN, 0.0, 0.0)]),
        Err(DroneError::NonFiniteInitial { index: 0 })
    ));
    assert!((CascadeAxis { a_max: GRAVITY, ..axis() }.tilt_deg() - 45.0).abs() < 1e-12);
}
