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

/// What a closed-loop flight measured.
struct Loop {
    /// Smallest distance between two drones and between two setpoints over the flight, m.
    min_drones: f64,
    min_setpoints: f64,
    /// The last setpoints.
    last: Vec<Vec3>,
}

/// Closed loop with `f` for `steps` steps (lagging drones tracking the filtered setpoints, the
/// leader far above); `each` sees every step's context, nominal and filtered setpoints.
fn closed_loop(
    sc: &Scenario,
    steps: usize,
    f: &mut SafetyFilter,
    mut each: impl FnMut(usize, &FilterContext<'_>, &[Vec3], &[Vec3]),
) -> Loop {
    let dt = 0.025;
    let mut drones: Vec<Drone> = sc.starts.iter().map(|&p| Drone { p, v: Vec3::zeros() }).collect();
    let mut prev = sc.starts.clone();
    let (mut min_drones, mut min_setpoints) = (f64::INFINITY, f64::INFINITY);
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
        each(k, &ctx, &nominal, &setpoints);
        for (d, s) in drones.iter_mut().zip(&setpoints) {
            d.step(*s, dt);
        }
        min_drones = min_drones.min(min_distance(drones.iter().map(|d| d.p)));
        min_setpoints = min_setpoints.min(min_distance(setpoints.iter().copied()));
        prev = setpoints;
    }
    Loop { min_drones, min_setpoints, last: prev }
}

/// Tight tolerances, so "the same solution to solver tolerance" is a sharp statement.
fn tight() -> SafetyFilterSettings {
    let solver = SolverSettings { tol_gap: 1e-11, tol_feas: 1e-11, ..Default::default() };
    SafetyFilterSettings { leader_clearance: None, solver, ..Default::default() }
}

/// Closed loop with the decomposed filter for `steps` steps; for the steps in `compare` an
/// all-in-one filter sees the same inputs and the largest difference of their setpoints is
/// returned. Returns (min drone distance, min setpoint distance, largest difference).
fn fly(sc: &Scenario, steps: usize, compare: std::ops::Range<usize>) -> (f64, f64, f64) {
    let [mut f, mut reference] = both(tight());
    let mut worst = 0.0_f64;
    let run = closed_loop(sc, steps, &mut f, |k, ctx, nominal, setpoints| {
        if compare.contains(&k) {
            let mut r = nominal.to_vec();
            reference.filter(ctx, &mut r).unwrap_or_else(|e| panic!("reference step {k}: {e}"));
            worst = setpoints.iter().zip(&r).fold(worst, |w, (a, b)| w.max((a - b).norm()));
        }
    });
    (run.min_drones, run.min_setpoints, worst)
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
    let settings = tight();
    let mut f = SafetyFilter::with_strategy(settings.clone(), FilterStrategy::Decentralized).unwrap();
    let mut optimum = SafetyFilter::with_strategy(settings.clone(), FilterStrategy::Decomposed).unwrap();
    let gamma = settings.barrier_rate * 0.025;
    let big_d = settings.d_min + settings.tracking_margin;
    let (mut violation, mut excess) = (0.0_f64, f64::INFINITY);
    let run = closed_loop(sc, steps, &mut f, |k, ctx, nominal, setpoints| {
        let prev = ctx.previous_setpoints;
        // Every row of the full problem holds: pairs (brute force over all of them) and speed.
        for i in 0..prev.len() {
            let di = setpoints[i] - prev[i];
            violation = violation.max(di.norm() - settings.v_max * ctx.dt);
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
            let mut r = nominal.to_vec();
            optimum.filter(ctx, &mut r).unwrap_or_else(|e| panic!("optimum step {k}: {e}"));
            let opt = optimum.last_report().objective;
            excess = excess.min((f_objective(setpoints, nominal, ctx.dt) - opt) / (1.0 + opt));
        }
    });
    let at_goal =
        run.last.iter().zip(&sc.goals).map(|(p, g)| (p - g).norm()).sum::<f64>() / run.last.len() as f64;
    (run.min_drones, run.min_setpoints, violation, excess, at_goal)
}

/// The filter's objective Σ‖uᵢ − uᵢⁿᵒᵐ‖² of filtered against nominal setpoints.
fn f_objective(setpoints: &[Vec3], nominal: &[Vec3], dt: f64) -> f64 {
    setpoints.iter().zip(nominal).map(|(s, n)| (s - n).norm_squared()).sum::<f64>() / (dt * dt)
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
