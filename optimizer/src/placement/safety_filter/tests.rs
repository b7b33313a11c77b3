//! The safety filter's tests: the closed-loop scenarios and the decomposed step against the
//! all-in-one reference.

use super::*;

/// A follower that tracks its setpoint as a damped second-order system (SPEC §4 without delay):
/// ẍ = ω²(s − x) − 2ζωẋ, integrated with semi-implicit Euler in 5 substeps per control step.
#[derive(Clone, Copy)]
struct Drone {
    p: Vec3,
    v: Vec3,
}

impl Drone {
    fn step(&mut self, setpoint: Vec3, dt: f64) {
        let (omega, zeta) = (4.0, 0.7);
        let h = dt / 5.0;
        for _ in 0..5 {
            let a = (setpoint - self.p) * (omega * omega) - self.v * (2.0 * zeta * omega);
            self.v += a * h;
            self.p += self.v * h;
        }
    }
}

/// Run `steps` control steps with nominal setpoints `nominal(t, i)`; return the minimum pairwise
/// distance of the drones and of the setpoints.
fn run(
    starts: &[Vec3],
    nominal: impl Fn(f64, usize) -> Vec3,
    mut filter: Option<&mut SafetyFilter>,
    steps: usize,
) -> Result<(f64, f64), FilterError> {
    let dt = 0.025;
    let mut drones: Vec<Drone> = starts.iter().map(|&p| Drone { p, v: Vec3::zeros() }).collect();
    let mut prev: Vec<Vec3> = starts.to_vec();
    let (mut min_p, mut min_s) = (f64::INFINITY, f64::INFINITY);
    for k in 0..steps {
        let t = k as f64 * dt;
        let positions: Vec<Vec3> = drones.iter().map(|d| d.p).collect();
        let velocities: Vec<Vec3> = drones.iter().map(|d| d.v).collect();
        let mut setpoints: Vec<Vec3> = (0..drones.len()).map(|i| nominal(t, i)).collect();
        if let Some(f) = filter.as_deref_mut() {
            let ctx = FilterContext {
                t,
                dt,
                leader_position: Vec3::new(0.0, 0.0, 5.0),
                positions: &positions,
                velocities: &velocities,
                previous_setpoints: &prev,
            };
            f.filter(&ctx, &mut setpoints)?;
        }
        for (d, s) in drones.iter_mut().zip(&setpoints) {
            d.step(*s, dt);
        }
        for i in 0..drones.len() {
            for j in i + 1..drones.len() {
                min_p = min_p.min((drones[i].p - drones[j].p).norm());
                min_s = min_s.min((setpoints[i] - setpoints[j]).norm());
            }
        }
        prev = setpoints;
    }
    Ok((min_p, min_s))
}

fn ramp(from: Vec3, to: Vec3, t: f64, duration: f64) -> Vec3 {
    from + (to - from) * (t / duration).min(1.0)
}

#[test]
fn two_followers_crossing_keep_separation_only_with_the_filter() {
    let a = Vec3::new(-1.0, 0.02, 1.0);
    let b = Vec3::new(1.0, -0.02, 1.0);
    let nominal = |t: f64, i: usize| if i == 0 { ramp(a, b, t, 4.0) } else { ramp(b, a, t, 4.0) };
    let (unfiltered, _) = run(&[a, b], nominal, None, 240).unwrap();
    assert!(unfiltered < 0.1, "scenario must violate d_min without the filter: {unfiltered}");
    let settings = SafetyFilterSettings::default();
    let mut f = SafetyFilter::new(settings.clone()).unwrap();
    let (min_p, min_s) = run(&[a, b], nominal, Some(&mut f), 400).unwrap();
    assert!(min_s >= settings.d_min + settings.tracking_margin - 1e-6, "setpoints {min_s}");
    assert!(min_p >= settings.d_min, "drones {min_p}");
}

#[test]
fn three_followers_converging_keep_separation() {
    let starts: Vec<Vec3> = (0..3)
        .map(|i| {
            let th = 2.0 * std::f64::consts::PI * i as f64 / 3.0;
            Vec3::new(0.6 * th.cos(), 0.6 * th.sin(), 1.0)
        })
        .collect();
    let centre = Vec3::new(0.05, -0.03, 1.0);
    let nominal = |t: f64, i: usize| ramp(starts[i], centre, t, 2.0);
    let (unfiltered, _) = run(&starts, nominal, None, 200).unwrap();
    assert!(unfiltered < 0.3);
    let mut f =
        SafetyFilter::new(SafetyFilterSettings { leader_clearance: None, ..Default::default() }).unwrap();
    let (min_p, min_s) = run(&starts, nominal, Some(&mut f), 200).unwrap();
    assert!(min_s >= 0.4 - 1e-6, "setpoints {min_s}");
    assert!(min_p >= 0.3, "drones {min_p}");
    assert!(f.last_report().active.iter().any(|c| c.set == ConstraintSet::Separation));
}

fn ctx_step<'a>(prev: &'a [Vec3], dt: f64) -> FilterContext<'a> {
    FilterContext {
        t: 0.0,
        dt,
        leader_position: Vec3::new(0.0, 0.0, 10.0),
        positions: prev,
        velocities: prev,
        previous_setpoints: prev,
    }
}

/// One filter per strategy, decomposed first.
fn both(settings: SafetyFilterSettings) -> [SafetyFilter; 2] {
    [FilterStrategy::Decomposed, FilterStrategy::AllInOne]
        .map(|k| SafetyFilter::with_strategy(settings.clone(), k).unwrap())
}

#[test]
fn safe_nominal_passes_unchanged_and_speed_is_bounded() {
    for mut f in both(SafetyFilterSettings::default()) {
        let prev = [Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 1.0)];
        let nominal = [Vec3::new(0.0, 0.01, 1.0), Vec3::new(1.0, -0.01, 1.0)];
        let mut sp = nominal;
        f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap();
        for (a, b) in sp.iter().zip(&nominal) {
            assert!((a - b).norm() < 1e-6);
        }
        assert!(f.last_report().objective < 1e-6);
        assert_eq!(f.last_report().iterations, 0, "a safe nominal step skips the solver");
        assert_eq!(f.last_report().qps, 0);
        // A 1 m jump in one step is cut to v_max·dt along the same direction.
        let mut sp = [Vec3::new(0.0, 1.0, 1.0), Vec3::new(1.0, 0.0, 1.0)];
        f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap();
        assert!(((sp[0] - prev[0]).norm() - 0.025).abs() < 1e-6);
        assert!(sp[0].x.abs() < 1e-5, "{:?}", sp[0]);
        let active = &f.last_report().active;
        assert!(active.iter().any(|c| c.set == ConstraintSet::Speed && c.index == 0));
        // Objective: ‖u − u_nom‖² = (40 − 1)² (m/s)² for follower 0.
        assert!((f.last_report().objective - 39.0_f64.powi(2)).abs() < 1e-3);
    }
}

#[test]
fn geofence_holds_the_setpoint_inside() {
    let fence = vec![HalfSpace::new([0.0, 0.0, 1.0], 2.0)];
    for mut f in both(SafetyFilterSettings { geofence: fence, ..Default::default() }) {
        let mut prev = vec![Vec3::new(0.0, 0.0, 1.9)];
        for _ in 0..100 {
            let mut sp = [prev[0] + Vec3::new(0.0, 0.0, 0.02)];
            f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap();
            assert!(sp[0].z <= 2.0 + 1e-9);
            prev = sp.to_vec();
        }
        assert!(prev[0].z > 1.99);
    }
}

#[test]
fn squeezed_pair_is_infeasible_and_names_separation_and_geofence() {
    // Two followers on the walls of a 0.2 m corridor, closer than d_min: separation needs them to
    // move apart along x, the corridor forbids it. A third follower far away has no conflict.
    let fence = vec![HalfSpace::new([1.0, 0.0, 0.0], 0.1), HalfSpace::new([-1.0, 0.0, 0.0], 0.1)];
    let settings =
        SafetyFilterSettings { geofence: fence, v_max: 5.0, leader_clearance: None, ..Default::default() };
    for mut f in both(settings) {
        let prev = [Vec3::new(-0.1, 0.0, 1.0), Vec3::new(0.1, 0.0, 1.0), Vec3::new(0.0, 9.0, 1.0)];
        let mut sp = prev;
        let err = f.filter(&ctx_step(&prev, 0.1), &mut sp).unwrap_err();
        assert_eq!(err, FilterError::Infeasible { t: 0.0, constraint_set: "Separation + Geofence".into() });
    }
}

#[test]
fn the_decentralised_step_names_the_same_conflict() {
    // The squeezed pair above: each follower's own problem (its half of the pair row, the
    // corridor, its speed cone) is infeasible, explained by the same deletion filter.
    let fence = vec![HalfSpace::new([1.0, 0.0, 0.0], 0.1), HalfSpace::new([-1.0, 0.0, 0.0], 0.1)];
    let settings =
        SafetyFilterSettings { geofence: fence, v_max: 5.0, leader_clearance: None, ..Default::default() };
    let mut f = SafetyFilter::with_strategy(settings, FilterStrategy::Decentralized).unwrap();
    let prev = [Vec3::new(-0.1, 0.0, 1.0), Vec3::new(0.1, 0.0, 1.0), Vec3::new(0.0, 9.0, 1.0)];
    let mut sp = prev;
    let err = f.filter(&ctx_step(&prev, 0.1), &mut sp).unwrap_err();
    assert_eq!(err, FilterError::Infeasible { t: 0.0, constraint_set: "Separation + Geofence".into() });
}

#[test]
fn bad_input_is_a_typed_error() {
    for mut f in both(SafetyFilterSettings::default()) {
        let prev = [Vec3::new(0.0, 0.0, 1.0)];
        let mut sp = [Vec3::new(f64::NAN, 0.0, 1.0)];
        assert!(matches!(f.filter(&ctx_step(&prev, 0.025), &mut sp), Err(FilterError::Solver { .. })));
        let mut sp = [Vec3::zeros(), Vec3::zeros()];
        assert!(matches!(f.filter(&ctx_step(&prev, 0.025), &mut sp), Err(FilterError::Solver { .. })));
        let mut sp = [Vec3::zeros()];
        assert!(matches!(f.filter(&ctx_step(&prev, 0.0), &mut sp), Err(FilterError::Solver { .. })));
        let inf = [Vec3::new(0.0, f64::INFINITY, 1.0)];
        let mut sp = [Vec3::zeros()];
        assert!(matches!(f.filter(&ctx_step(&inf, 0.025), &mut sp), Err(FilterError::Solver { .. })));
        // Coincident previous setpoints: the separation direction is undefined.
        let prev = [Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, 1.0)];
        let mut sp = prev;
        let err = f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap_err();
        assert!(matches!(&err, FilterError::Solver { reason, .. } if reason.contains("coincide")), "{err:?}");
    }
    for bad in [
        SafetyFilterSettings { barrier_rate: 0.0, ..Default::default() },
        SafetyFilterSettings { d_min: f64::NAN, ..Default::default() },
        SafetyFilterSettings { pair_range: 0.2, ..Default::default() },
        SafetyFilterSettings { geofence: vec![HalfSpace::new([0.0; 3], 1.0)], ..Default::default() },
    ] {
        assert!(SafetyFilter::new(bad).is_err());
    }
}

#[test]
fn workspace_follows_the_follower_count() {
    for mut f in both(SafetyFilterSettings::default()) {
        for n in [1usize, 3, 2] {
            let prev: Vec<Vec3> = (0..n).map(|i| Vec3::new(i as f64, 0.0, 1.0)).collect();
            let mut sp = prev.clone();
            f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap();
            assert_eq!(sp.len(), n);
        }
    }
}

mod scenarios;
