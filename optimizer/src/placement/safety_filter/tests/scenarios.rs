//! Crossing, swap and converging flights of 3, 12 and 100 followers in closed loop with the
//! decomposed filter: the minimum separation of the setpoints and of the lagging drones over the
//! whole run, and the decomposed step against the all-in-one reference on the same inputs.

use super::*;
use crate::placement::scenarios::{FilterScenario as Scenario, brute_min_distance};

fn crossing(n: usize) -> Scenario {
    Scenario::crossing(n)
}

fn swap(n: usize) -> Scenario {
    Scenario::swap(n)
}

fn converging(n: usize) -> Scenario {
    Scenario::converging(n)
}

/// Closed loop with the decomposed filter for `steps` steps; for the steps in `compare` an
/// all-in-one filter sees the same inputs and the largest difference of their setpoints is
/// returned. Returns (min drone distance, min setpoint distance, largest difference).
fn fly(sc: &Scenario, steps: usize, compare: std::ops::Range<usize>) -> (f64, f64, f64) {
    // Tight tolerances, so "the same solution to solver tolerance" is a sharp statement.
    let solver = SolverSettings { tol_gap: 1e-11, tol_feas: 1e-11, ..Default::default() };
    let settings = SafetyFilterSettings { leader_clearance: None, solver, ..Default::default() };
    let [mut f, mut reference] = both(settings);
    let dt = 0.025;
    let mut drones: Vec<Drone> = sc.starts.iter().map(|&p| Drone { p, v: Vec3::zeros() }).collect();
    let mut prev = sc.starts.clone();
    let (mut min_p, mut min_s, mut worst) = (f64::INFINITY, f64::INFINITY, 0.0_f64);
    for k in 0..steps {
        let t = k as f64 * dt;
        let positions: Vec<Vec3> = drones.iter().map(|d| d.p).collect();
        let ctx = FilterContext {
            t,
            dt,
            leader_position: Vec3::new(0.0, 0.0, 50.0),
            positions: &positions,
            velocities: &positions,
            previous_setpoints: &prev,
        };
        let nominal: Vec<Vec3> = (0..drones.len()).map(|i| sc.nominal(t, i)).collect();
        let mut setpoints = nominal.clone();
        f.filter(&ctx, &mut setpoints).unwrap_or_else(|e| panic!("step {k}: {e}"));
        if compare.contains(&k) {
            let mut r = nominal;
            reference.filter(&ctx, &mut r).unwrap_or_else(|e| panic!("reference step {k}: {e}"));
            worst = setpoints.iter().zip(&r).fold(worst, |w, (a, b)| w.max((a - b).norm()));
        }
        for (d, s) in drones.iter_mut().zip(&setpoints) {
            d.step(*s, dt);
        }
        min_p = min_p.min(min_distance(drones.iter().map(|d| d.p)));
        min_s = min_s.min(min_distance(setpoints.iter().copied()));
        prev = setpoints;
    }
    (min_p, min_s, worst)
}

fn min_distance(points: impl Iterator<Item = Vec3>) -> f64 {
    brute_min_distance(&points.collect::<Vec<_>>())
}

/// The unfiltered run's minimum drone distance (the scenario must need the filter).
fn unfiltered(sc: &Scenario, steps: usize) -> f64 {
    let starts = &sc.starts;
    run(starts, |t, i| sc.nominal(t, i), None, steps).map(|(p, _)| p).unwrap_or(f64::NAN)
}

fn check(name: &str, sc: &Scenario, steps: usize, compare: std::ops::Range<usize>) {
    let bare = unfiltered(sc, steps);
    assert!(bare < 0.3, "{name}: the scenario must violate d_min without the filter ({bare})");
    let (min_p, min_s, worst) = fly(sc, steps, compare);
    eprintln!(
        "{name}: unfiltered {bare:.3} m, setpoints ≥ {min_s:.4} m, drones ≥ {min_p:.4} m, Δ {worst:.1e} m"
    );
    assert!(min_s >= 0.4 - 1e-6, "{name}: setpoints came within {min_s} m");
    assert!(min_p >= 0.3, "{name}: drones came within {min_p} m");
    // Interior-point primal accuracy is about the square root of the gap tolerance (1e-11 here);
    // the mutations tried (a pair dropped, no working-set check) differ by 2e-3 to 3e-2 m.
    assert!(worst < 1e-5, "{name}: decomposed and all-in-one setpoints differ by {worst} m");
}

#[test]
fn crossing_keeps_d_min_at_3_12_100() {
    check("crossing 3", &crossing(3), 320, 0..320);
    check("crossing 12", &crossing(12), 320, 0..320);
    check("crossing 100", &crossing(100), 320, 60..90);
}

#[test]
fn swap_keeps_d_min_at_3_12_100() {
    check("swap 3", &swap(3), 280, 0..280);
    check("swap 12", &swap(12), 280, 0..280);
    check("swap 100", &swap(100), 280, 20..50);
}

#[test]
fn converging_keeps_d_min_at_3_12_100() {
    check("converging 3", &converging(3), 200, 0..200);
    check("converging 12", &converging(12), 200, 0..200);
    check("converging 100", &converging(100), 200, 20..40);
}

#[test]
fn followers_without_conflict_keep_their_nominal_step_bit_for_bit() {
    // Two followers closing in (one cluster) and ten hovering far from them and from each other.
    let mut prev = vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.45, 0.0, 1.0)];
    prev.extend((0..10).map(|k| Vec3::new(10.0 + 3.0 * k as f64, 5.0, 1.0)));
    let mut nominal = prev.clone();
    nominal[0].x += 0.02;
    nominal[1].x -= 0.02;
    for (k, p) in nominal.iter_mut().enumerate().skip(2) {
        p.y += 0.001 * k as f64;
    }
    let [mut f, mut reference] = both(SafetyFilterSettings { leader_clearance: None, ..Default::default() });
    let mut sp = nominal.clone();
    f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap();
    assert_eq!(sp[2..], nominal[2..]);
    let report = f.last_report().clone();
    assert_eq!((report.qps, report.largest_qp), (1, 2));
    let mut r = nominal.clone();
    reference.filter(&ctx_step(&prev, 0.025), &mut r).unwrap();
    for (a, b) in sp.iter().zip(&r) {
        assert!((a - b).norm() < 1e-6, "{a:?} vs {b:?}");
    }
    let sets = |rep: &StepReport| rep.active.iter().map(|c| (c.set, c.index)).collect::<Vec<_>>();
    assert_eq!(sets(&report), sets(reference.last_report()));
    assert!((report.objective - reference.last_report().objective).abs() < 1e-4 * (1.0 + report.objective));
    let m = |rep: &StepReport| {
        rep.active.iter().find(|c| c.set == ConstraintSet::Separation).map(|c| c.multiplier)
    };
    let (a, b) = (m(&report).unwrap(), m(reference.last_report()).unwrap());
    assert!((a - b).abs() < 1e-4 * (1.0 + b), "multipliers {a} vs {b}");
}

/// Closed loop with the decentralised filter; on the steps in `compare` the decomposed
/// (centralised-optimum) filter sees the same inputs. Returns (min drone distance, min setpoint
/// distance, largest full-row violation of the decentralised step, smallest objective excess over
/// the optimum relative to 1 + the optimum, mean distance to the goals at the end).
fn fly_decentralized(
    sc: &Scenario,
    steps: usize,
    compare: std::ops::Range<usize>,
) -> (f64, f64, f64, f64, f64) {
    let solver = SolverSettings { tol_gap: 1e-11, tol_feas: 1e-11, ..Default::default() };
    let settings = SafetyFilterSettings { leader_clearance: None, solver, ..Default::default() };
    let mut f = SafetyFilter::with_strategy(settings.clone(), FilterStrategy::Decentralized).unwrap();
    let mut optimum = SafetyFilter::with_strategy(settings.clone(), FilterStrategy::Decomposed).unwrap();
    let dt = 0.025;
    let gamma = settings.barrier_rate * dt;
    let big_d = settings.d_min + settings.tracking_margin;
    let mut drones: Vec<Drone> = sc.starts.iter().map(|&p| Drone { p, v: Vec3::zeros() }).collect();
    let mut prev = sc.starts.clone();
    let (mut min_p, mut min_s, mut violation, mut excess) =
        (f64::INFINITY, f64::INFINITY, 0.0_f64, f64::INFINITY);
    for k in 0..steps {
        let t = k as f64 * dt;
        let positions: Vec<Vec3> = drones.iter().map(|d| d.p).collect();
        let ctx = FilterContext {
            t,
            dt,
            leader_position: Vec3::new(0.0, 0.0, 50.0),
            positions: &positions,
            velocities: &positions,
            previous_setpoints: &prev,
        };
        let nominal: Vec<Vec3> = (0..drones.len()).map(|i| sc.nominal(t, i)).collect();
        let mut setpoints = nominal.clone();
        f.filter(&ctx, &mut setpoints).unwrap_or_else(|e| panic!("step {k}: {e}"));
        // Every row of the full problem holds: pairs (brute force over all of them) and speed.
        for i in 0..prev.len() {
            let di = setpoints[i] - prev[i];
            violation = violation.max(di.norm() - settings.v_max * dt);
            for j in i + 1..prev.len() {
                let dist = (prev[i] - prev[j]).norm();
                if dist <= settings.pair_range {
                    let n = (prev[i] - prev[j]) / dist;
                    let slack = gamma * (dist - big_d) + n.dot(&(di - (setpoints[j] - prev[j])));
                    violation = violation.max(-slack);
                }
            }
        }
        if compare.contains(&k) {
            let mut r = nominal;
            optimum.filter(&ctx, &mut r).unwrap_or_else(|e| panic!("optimum step {k}: {e}"));
            let (dec, opt) = (f.last_report().objective, optimum.last_report().objective);
            excess = excess.min((dec - opt) / (1.0 + opt));
        }
        for (d, s) in drones.iter_mut().zip(&setpoints) {
            d.step(*s, dt);
        }
        min_p = min_p.min(min_distance(drones.iter().map(|d| d.p)));
        min_s = min_s.min(min_distance(setpoints.iter().copied()));
        prev = setpoints;
    }
    let at_goal = prev.iter().zip(&sc.goals).map(|(p, g)| (p - g).norm()).sum::<f64>() / prev.len() as f64;
    (min_p, min_s, violation, excess, at_goal)
}

fn check_decentralized(name: &str, sc: &Scenario, steps: usize, compare: std::ops::Range<usize>) {
    let (min_p, min_s, violation, excess, at_goal) = fly_decentralized(sc, steps, compare);
    eprintln!(
        "{name} (decentralised): setpoints ≥ {min_s:.4} m, drones ≥ {min_p:.4} m, worst row violation {violation:.1e}, (objective − optimum)/(1 + optimum) ≥ {excess:.1e}, {at_goal:.3} m from the goals at the end"
    );
    assert!(violation <= 1e-9, "{name}: a row of the full problem is violated by {violation}");
    assert!(min_s >= 0.4 - 1e-6, "{name}: setpoints came within {min_s} m");
    assert!(min_p >= 0.3, "{name}: drones came within {min_p} m");
    // A feasible point of the centralised problem is never better than its optimum (to the
    // optimum's solver tolerance).
    assert!(excess >= -1e-6, "{name}: the decentralised step beat the optimum by {}", -excess);
}

#[test]
fn decentralized_keeps_d_min_at_3_12_100() {
    for (kind, make, steps) in [
        ("crossing", crossing as fn(usize) -> Scenario, 320),
        ("swap", swap, 280),
        ("converging", converging, 200),
    ] {
        check_decentralized(&format!("{kind} 3"), &make(3), steps, 0..steps);
        check_decentralized(&format!("{kind} 12"), &make(12), steps, 0..steps);
        check_decentralized(&format!("{kind} 100"), &make(100), steps, 20..50);
    }
}
