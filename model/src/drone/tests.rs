//! Tests of the SPEC §4 follower model and its feed-forward variant (split out of `drone.rs`).

use super::*;
use rand::SeedableRng;

fn fleet(params: DroneParams, dt: f64) -> DroneFleet {
    DroneFleet::new(&params, dt, &[Vec3::zeros()]).unwrap()
}

#[test]
fn small_step_matches_analytic_second_order_response_after_latency() {
    // Small step: no limit is reached, so the response is the exact underdamped step response
    // delayed by τ (two whole periods here).
    let p = DroneParams::default();
    let dt = 0.025;
    let mut f = fleet(p, dt);
    let target = Vec3::new(0.01, 0.0, 0.0);
    let (w, z) = (p.omega, p.zeta);
    let wd = w * (1.0 - z * z).sqrt();
    for k in 1..=200 {
        f.step(&[target]).unwrap();
        let t = k as f64 * dt - p.latency;
        let want = if t <= 0.0 {
            0.0
        } else {
            let env = (-z * w * t).exp();
            0.01 * (1.0 - env * ((wd * t).cos() + z / (1.0 - z * z).sqrt() * (wd * t).sin()))
        };
        assert!((f.position(0).x - want).abs() < 1e-12, "k = {k}");
    }
}

#[test]
fn fractional_latency_interpolates_commands() {
    let p = DroneParams { latency: 0.0375, ..DroneParams::default() };
    let mut f = fleet(p, 0.025);
    assert_eq!(f.delay_steps, 1);
    assert!((f.delay_frac - 0.5).abs() < 1e-12);
    f.step(&[Vec3::new(0.01, 0.0, 0.0)]).unwrap();
    // The first period still flies the initial setpoint.
    assert_eq!(f.position(0).x, 0.0);
    f.step(&[Vec3::new(0.01, 0.0, 0.0)]).unwrap();
    assert!(f.position(0).x > 0.0);
}

#[test]
fn limits_hold_on_large_steps() {
    let p = DroneParams::default();
    let mut f = fleet(p, 0.025);
    let mut prev_v = Vec3::zeros();
    for _ in 0..400 {
        f.step(&[Vec3::new(10.0, 5.0, 0.0)]).unwrap();
        let v = f.velocity(0);
        assert!(v.norm() <= p.v_max + 1e-12);
        assert!((v - prev_v).norm() / 0.025 <= p.a_max + 1e-9);
        prev_v = v;
    }
    // 400 periods at ≤ 1 m/s cover at most 10 m: the drone is still cruising at the limit.
    assert!((f.velocity(0).norm() - p.v_max).abs() < 1e-9);
}

#[test]
fn converges_to_a_held_setpoint() {
    let mut f = fleet(DroneParams::default(), 0.025);
    for _ in 0..2000 {
        f.step(&[Vec3::new(1.0, -0.5, 0.3)]).unwrap();
    }
    assert!((f.position(0) - Vec3::new(1.0, -0.5, 0.3)).norm() < 1e-9);
}

#[test]
fn substeps_do_not_change_the_linear_response() {
    let mut one = fleet(DroneParams::default(), 0.025);
    let mut four = fleet(DroneParams { substeps: 4, ..DroneParams::default() }, 0.025);
    for _ in 0..100 {
        one.step(&[Vec3::new(0.02, 0.0, 0.0)]).unwrap();
        four.step(&[Vec3::new(0.02, 0.0, 0.0)]).unwrap();
    }
    assert!((one.position(0) - four.position(0)).norm() < 1e-12);
}

#[test]
fn noise_is_seeded() {
    let p = DroneParams { noise_std: 0.02, ..DroneParams::default() };
    let f = fleet(p, 0.025);
    let mut a = [Vec3::zeros()];
    let mut b = [Vec3::zeros()];
    f.measure_into(&mut rand_chacha::ChaCha8Rng::seed_from_u64(7), &mut a);
    f.measure_into(&mut rand_chacha::ChaCha8Rng::seed_from_u64(7), &mut b);
    assert_eq!(a, b);
    assert!(a[0].norm() > 0.0);
}

#[test]
fn zero_feedforward_is_the_spec_model_bit_for_bit() {
    // Several drones (the vector path), a fractional latency and sub-steps: every branch of the
    // SPEC update. k = 0 spelled out must fly exactly as the default parameters.
    let base = DroneParams { latency: 0.0375, substeps: 2, ..DroneParams::default() };
    let starts = [Vec3::zeros(), Vec3::new(0.1, -0.2, 1.0), Vec3::new(-0.3, 0.0, 0.5)];
    let mut spec = DroneFleet::new(&base, 0.025, &starts).unwrap();
    let k0 = DroneParams { velocity_feedforward: 0.0, ..base };
    let mut zero = DroneFleet::new(&k0, 0.025, &starts).unwrap();
    assert_eq!(zero.slots, spec.slots);
    assert_eq!(zero.ff, 0.0);
    for j in 0..300 {
        let t = j as f64 * 0.025;
        let sp: Vec<Vec3> = starts.iter().map(|s| s + Vec3::new(0.4 * t.sin(), 0.2 * t, 0.0)).collect();
        spec.step(&sp).unwrap();
        zero.step(&sp).unwrap();
        assert_eq!(spec.positions_soa(), zero.positions_soa(), "period {j}");
        assert_eq!(spec.velocities_soa(), zero.velocities_soa(), "period {j}");
    }
}

/// Steady lag behind a setpoint ramp at speed `v` (position of the ramp at the end of the
/// period minus the drone's), after the transient has died.
fn ramp_lag(p: DroneParams, dt: f64, v: f64) -> f64 {
    let mut f = fleet(p, dt);
    let periods = 4000;
    for n in 1..=periods {
        // The setpoint sent at the start of period n is the ramp at (n − 1)·T, held over it.
        f.step(&[Vec3::new(v * (n - 1) as f64 * dt, 0.0, 0.0)]).unwrap();
    }
    v * periods as f64 * dt - f.position(0).x
}

#[test]
fn feedforward_shortens_the_ramp_lag_as_derived() {
    // For a ramp u = v·t, SPEC §4's loop tracking u_eff = u + (2ζk/ω)·u̇ settles where
    // ω²(u_eff − x) = 2ζω·v, i.e. x = u − (2ζ(1 − k)/ω)·v; the latency delays u by τ and the
    // zero-order hold by T/2 on average. So the lag is (2ζ(1 − k)/ω + τ + T/2)·v, up to the
    // hold's ripple (O(ω²T²) of the lag at the sample instants).
    let dt = 0.025;
    let v = 0.01; // far below the limits
    for (latency, k) in [(0.05, 0.0), (0.05, 0.5), (0.05, 1.0), (0.0375, 0.8), (0.0, 2.0)] {
        let p = DroneParams { latency, velocity_feedforward: k, ..DroneParams::default() };
        let want = (2.0 * p.zeta * (1.0 - k) / p.omega + latency + 0.5 * dt) * v;
        let got = ramp_lag(p, dt, v);
        assert!((got - want).abs() < 2e-3 * v, "τ {latency} k {k}: lag {got} vs {want}");
    }
    // k = 1 removes the loop's own lag: what is left is the latency and the hold.
    let p = DroneParams { latency: 0.05, velocity_feedforward: 1.0, ..DroneParams::default() };
    let spec = DroneParams { velocity_feedforward: 0.0, ..p };
    assert!(ramp_lag(p, dt, v) < 0.3 * ramp_lag(spec, dt, v));
}

#[test]
fn one_drone_equals_the_fleet_with_feedforward() {
    for latency in [0.05, 0.0375] {
        let p = DroneParams { latency, velocity_feedforward: 0.8, substeps: 2, ..DroneParams::default() };
        let start = Vec3::new(0.2, -0.1, 1.0);
        let mut fleet = DroneFleet::new(&p, 0.025, &[start]).unwrap();
        let mut one = fleet.take(0);
        for j in 0..400 {
            let t = j as f64 * 0.025;
            // Large moves too, so the limits engage on u_eff.
            let sp = start + Vec3::new(1.5 * (0.8 * t).sin(), 0.3 * t, 0.2 * (2.0 * t).cos());
            fleet.step(&[sp]).unwrap();
            one.step([sp.x, sp.y, sp.z]);
            let (pos, vel) = one.state();
            assert_eq!(pos, [fleet.pos[0][0], fleet.pos[1][0], fleet.pos[2][0]], "τ {latency} period {j}");
            assert_eq!(vel, [fleet.vel[0][0], fleet.vel[1][0], fleet.vel[2][0]], "τ {latency} period {j}");
        }
        // Written back, the fleet carries on from the single drone's state and buffer.
        let mut other = fleet.clone();
        other.put_one(&one);
        assert_eq!(other.positions_soa(), fleet.positions_soa());
    }
}

#[test]
fn feedforward_gain_is_validated() {
    for (k, nonfinite) in [(f64::NAN, true), (f64::INFINITY, true), (-0.1, false), (2.01, false)] {
        let p = DroneParams { velocity_feedforward: k, ..DroneParams::default() };
        let e = p.validate().unwrap_err();
        if nonfinite {
            assert!(matches!(e, DroneError::NonFinite { name: "velocity_feedforward", .. }), "{e}");
        } else {
            assert!(matches!(e, DroneError::OutOfRange { name: "velocity_feedforward", .. }), "{e}");
        }
        assert!(DroneFleet::new(&p, 0.025, &[Vec3::zeros()]).is_err());
    }
    let ok = DroneParams { velocity_feedforward: 2.0, ..DroneParams::default() };
    assert!(ok.validate().is_ok());
}

#[test]
fn bad_input_is_rejected() {
    let bad = DroneParams { omega: f64::NAN, ..DroneParams::default() };
    assert!(matches!(bad.validate(), Err(DroneError::NonFinite { name: "omega", .. })));
    let bad = DroneParams { latency: -0.1, ..DroneParams::default() };
    assert!(matches!(bad.validate(), Err(DroneError::OutOfRange { name: "latency", .. })));
    assert!(matches!(
        DroneFleet::new(&DroneParams::default(), 0.0, &[Vec3::zeros()]),
        Err(DroneError::InvalidPeriod { .. })
    ));
    let mut f = fleet(DroneParams::default(), 0.025);
    assert!(matches!(f.step(&[]), Err(DroneError::SizeMismatch { .. })));
    assert!(matches!(
        f.reset(&[Vec3::new(f64::NAN, 0.0, 0.0)]),
        Err(DroneError::NonFiniteInitial { index: 0 })
    ));
}
