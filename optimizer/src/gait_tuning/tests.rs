//! Tests of the gait tuner: the paper's best is representable and evaluated, the tuned result is no
//! worse and respects every constraint, infeasible candidates never win, determinism across thread
//! counts, cancellation and progress, typed input errors, the bounded transform.

use std::sync::Mutex;

use proptest::prelude::*;
use swarmgear_model::gait::{GaitType, generate_schedule};

use super::problem::Space;
use super::*;
use crate::run_control::{CancelToken, Phase, Progress, RunControl};

/// A small but real run: both gait types, 2 trials, 2 starts of 15 evaluations each, 0.6 m walks.
fn small_request() -> GaitTuningRequest {
    GaitTuningRequest {
        trials: 2,
        distance_m: 0.6,
        budget: GaitBudget { max_evaluations: 30, starts: 2, ..GaitBudget::default() },
        seed: 7,
        ..GaitTuningRequest::default()
    }
}

fn assert_feasible_and_in_bounds(req: &GaitTuningRequest, e: &GaitEvaluation) {
    assert!(e.infeasible.is_none(), "{:?}", e.infeasible);
    assert!(e.cost < INFEASIBLE_COST);
    assert!(Space::new(req, e.params.gait).contains(&e.params), "{:?}", e.params);
    // Reach and joint limits along the whole gait, servo speed within the data sheet.
    let cfg = &req.walker;
    assert!(generate_schedule(&cfg.robot, &cfg.servos, &e.params).is_ok());
    assert!(e.params.servo_speed_rad_s <= cfg.servos.min_no_load_speed_rad_s());
    // Torques within stall × margin in every trial.
    assert!(e.metrics.max_torque_ratio <= cfg.torque_margin, "{}", e.metrics.max_torque_ratio);
    let t = &e.terms;
    let sum = t.mean_crosstrack + t.max_crosstrack + t.yaw_std + t.time_per_metre;
    assert!((sum - t.total).abs() < 1e-12);
}

#[test]
fn the_paper_best_is_representable_evaluated_and_beaten_by_the_tuned_result() {
    let req = small_request();
    let r = tune_gait(&req, RunControl::default()).unwrap();
    assert!(r.paper_best_in_bounds);
    let p = &r.paper_best.params;
    assert_eq!(p.gait, GaitType::Type2);
    assert!((p.beta_init_rad.to_degrees() - 45.0).abs() < 1e-9);
    assert!((p.servo_speed_rad_s.to_degrees() - 45.0).abs() < 1e-9);
    assert!((p.command_period_s - 0.025).abs() < 1e-12);
    assert_feasible_and_in_bounds(&req, &r.paper_best);
    // The same simulator gives the same figure when asked directly.
    assert_eq!(evaluate_gait(&req, &req.paper_best_params()).unwrap(), r.paper_best);

    let best = r.best.as_ref().expect("a feasible tuned gait");
    assert_feasible_and_in_bounds(&req, best);
    // The paper's set is start 0, so "no worse" holds by construction; 30 evaluations must find
    // a strictly better gait elsewhere in the box (a search that never moves fails here).
    assert!(
        best.terms.total < r.paper_best.terms.total,
        "{} vs {}",
        best.terms.total,
        r.paper_best.terms.total
    );
    assert_ne!(best.params, r.paper_best.params);
    assert!(r.improvement_over_paper().is_some_and(|d| d < 0.0));
    assert_eq!(r.per_gait.len(), 2);
    for g in &r.per_gait {
        let b = g.best.as_ref().expect("each type finds a feasible gait");
        assert_eq!(b.params.gait, g.gait);
        assert_feasible_and_in_bounds(&req, b);
        assert!(g.evaluations <= req.budget.max_evaluations);
        assert!(b.cost >= best.cost);
    }
    let type2 = r.per_gait.iter().find(|g| g.gait == GaitType::Type2).and_then(|g| g.best.as_ref());
    assert!(type2.is_some_and(|b| b.terms.total < r.paper_best.terms.total));
    assert_eq!(r.evaluations, 1 + r.per_gait.iter().map(|g| g.evaluations).sum::<usize>());
}

#[test]
fn infeasible_candidates_are_never_reported() {
    // A torque margin that the paper's walk meets but that rules out much of the box: type 1 and
    // the low-β_init type-2 stances load the upper-arm servos harder.
    let mut req = small_request();
    req.walker.torque_margin = 0.33;
    let r = tune_gait(&req, RunControl::default()).unwrap();
    let infeasible: usize = r.per_gait.iter().map(|g| g.infeasible_evaluations).sum();
    assert!(infeasible > 0, "the margin should bite");
    for g in &r.per_gait {
        if let Some(b) = &g.best {
            assert_feasible_and_in_bounds(&req, b);
        }
    }
    if let Some(b) = &r.best {
        assert!(b.metrics.max_torque_ratio <= 0.33);
    }
    // A margin nothing meets: no best at all, never an infeasible one.
    req.walker.torque_margin = 0.01;
    let r = tune_gait(&req, RunControl::default()).unwrap();
    assert!(r.best.is_none());
    assert!(r.per_gait.iter().all(|g| g.best.is_none() && g.infeasible_evaluations == g.evaluations));
    assert!(matches!(r.paper_best.infeasible, Some(Infeasibility::Torque { .. })));
    assert_eq!(r.improvement_over_paper(), None);
}

#[test]
fn an_unreachable_gait_is_infeasible_with_the_reason() {
    let req = small_request();
    let mut p = req.paper_best_params();
    p.type2.alpha_max_rad = 59f64.to_radians();
    p.beta_init_rad = 12f64.to_radians();
    let e = evaluate_gait(&req, &p).unwrap();
    assert!(matches!(e.infeasible, Some(Infeasibility::Gait { .. })), "{:?}", e.infeasible);
    assert!(e.cost > INFEASIBLE_COST);
}

#[test]
fn the_result_does_not_depend_on_the_thread_count() {
    let req = GaitTuningRequest { gaits: vec![GaitType::Type2], ..small_request() };
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| tune_gait(&req, RunControl::default()).unwrap())
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a, b);
    // A different seed changes the trials and so the figures.
    let c = tune_gait(&GaitTuningRequest { seed: 8, ..req.clone() }, RunControl::default()).unwrap();
    assert_ne!(a.paper_best.metrics, c.paper_best.metrics);
}

#[test]
fn cancellation_stops_promptly_and_progress_counts_rise_by_one() {
    let req = small_request();
    let cancel = CancelToken::new();
    cancel.cancel();
    let r = tune_gait(&req, RunControl { cancel: Some(&cancel), ..RunControl::default() }).unwrap();
    assert_eq!(r.status, RunStatus::Cancelled);
    assert!(r.per_gait.iter().all(|g| g.evaluations == 0 && g.status == RunStatus::Cancelled));
    assert_eq!(r.evaluations, 1, "only the reference evaluation ran");

    // Cancel from the progress callback after 10 evaluations.
    let seen = Mutex::new(Vec::new());
    let cancel = CancelToken::new();
    let sink = |p: &Progress| {
        if let Ok(mut s) = seen.lock() {
            s.push((p.evaluations, p.best_objective, p.phase));
        }
        if p.evaluations >= 10 {
            cancel.cancel();
        }
    };
    let control = RunControl { cancel: Some(&cancel), progress: Some(&sink), journal: None };
    let r = tune_gait(&req, control).unwrap();
    assert_eq!(r.status, RunStatus::Cancelled);
    let seen = seen.into_inner().unwrap();
    assert!(r.evaluations < 16, "{} evaluations after cancel", r.evaluations);
    assert_eq!(seen.len(), r.evaluations);
    for (k, w) in seen.windows(2).enumerate() {
        assert_eq!(w[1].0, w[0].0 + 1, "at report {k}");
        assert!(w[1].1 <= w[0].1, "best so far never rises");
    }
    // The paper's set first, then the gait types' searches.
    assert_eq!(seen[0].2, Phase::Reference);
    assert!(seen[1..].iter().all(|r| matches!(r.2, Phase::Gait { .. })), "{seen:?}");
    // The best found before the cancel is still reported, feasible.
    if let Some(b) = &r.best {
        assert_feasible_and_in_bounds(&req, b);
    }
}

#[test]
fn bad_requests_get_typed_errors() {
    let ok = GaitTuningRequest::default();
    assert!(ok.validate().is_ok());
    let mut r = ok.clone();
    r.bounds.beta_init_rad = Bound::new(0.9, 0.5);
    assert!(matches!(
        tune_gait(&r, RunControl::default()),
        Err(GaitTuningError::InvalidBound { name: "beta_init_rad", .. })
    ));
    let mut r = ok.clone();
    r.bounds.servo_speed_rad_s.max = 6.0; // above the MX-106's 4.71 rad/s
    assert!(matches!(r.validate(), Err(GaitTuningError::InvalidBound { name: "servo_speed_rad_s", .. })));
    let mut r = ok.clone();
    r.bounds.command_period_s.min = f64::NAN;
    assert!(matches!(r.validate(), Err(GaitTuningError::InvalidBound { name: "command_period_s", .. })));
    let mut r = ok.clone();
    r.trials = 0;
    assert!(matches!(r.validate(), Err(GaitTuningError::InvalidSetting { field: "trials", .. })));
    let mut r = ok.clone();
    r.weights.yaw_std_per_rad = f64::NAN;
    assert!(matches!(r.validate(), Err(GaitTuningError::InvalidSetting { .. })));
    let mut r = ok.clone();
    r.weights = GaitWeights {
        mean_crosstrack_per_m: 0.0,
        max_crosstrack_per_m: 0.0,
        yaw_std_per_rad: 0.0,
        time_per_metre_per_s_m: 0.0,
    };
    assert!(matches!(r.validate(), Err(GaitTuningError::InvalidSetting { field: "weights", .. })));
    let mut r = ok.clone();
    r.budget.max_evaluations = 5;
    assert!(matches!(
        r.validate(),
        Err(GaitTuningError::InvalidSetting { field: "budget.max_evaluations", .. })
    ));
    let mut r = ok.clone();
    r.gaits.clear();
    assert!(matches!(r.validate(), Err(GaitTuningError::NoGaits)));
    let mut r = ok.clone();
    r.distance_m = -1.0;
    assert!(matches!(r.validate(), Err(GaitTuningError::InvalidSetting { field: "distance_m", .. })));
    let mut r = ok.clone();
    r.base_type2.gait = GaitType::Type1;
    assert!(matches!(r.validate(), Err(GaitTuningError::BaseGait { gait: GaitType::Type2, .. })));
    let mut r = ok;
    r.walker.torque_margin = 1.5;
    assert!(matches!(evaluate_gait(&r, &r.paper_best_params()), Err(GaitTuningError::Walker(_))));
}

proptest! {
    #[test]
    fn the_transform_never_leaves_the_box(x in proptest::collection::vec(-60.0f64..60.0, 5), type1 in any::<bool>()) {
        let req = GaitTuningRequest::default();
        let space = Space::new(&req, if type1 { GaitType::Type1 } else { GaitType::Type2 });
        let p = space.to_params(&x);
        prop_assert!(space.contains(&p));
        // And it inverts on the interior.
        let u = space.unit(&p);
        if u.iter().all(|v| (1e-3..=1.0 - 1e-3).contains(v)) {
            let back = space.internal_from_unit(&u);
            for (a, b) in back.iter().zip(&x) {
                prop_assert!((a - b).abs() < 1e-6 * (1.0 + b.abs()));
            }
        }
    }
}

/// A small multi-fidelity run: type 2 only, one kinematic trial, 0.4 m walks, 12 evaluations in one
/// start, the physics walker re-ranking the best 3.
fn multi_fidelity_request(k: usize) -> GaitTuningRequest {
    GaitTuningRequest {
        gaits: vec![GaitType::Type2],
        trials: 1,
        distance_m: 0.4,
        budget: GaitBudget { max_evaluations: 12, starts: 1, ..GaitBudget::default() },
        seed: 3,
        fidelity: FidelitySettings { rerank_top_k: k, ..FidelitySettings::default() },
        ..GaitTuningRequest::default()
    }
}

#[test]
fn physics_reranks_the_kinematic_top_k() {
    let req = multi_fidelity_request(3);
    let r = tune_gait(&req, RunControl::default()).unwrap();
    let mf = r.multi_fidelity.as_ref().expect("re-ranking requested");
    assert!(!mf.candidates.is_empty() && mf.candidates.len() <= 3);
    // Kinematic order is the search's cost order, and the first is the search's best.
    for w in mf.candidates.windows(2) {
        assert!(w[0].kinematic.cost <= w[1].kinematic.cost);
        assert_ne!(w[0].kinematic.params, w[1].kinematic.params);
    }
    assert_eq!(Some(&mf.candidates[0].kinematic), r.best.as_ref());
    // The physics evaluation of each candidate is what an independent physics evaluation of the
    // same parameters gives.
    let physics_req = GaitTuningRequest {
        fidelity: FidelitySettings { inner: WalkerFidelity::Physics, ..req.fidelity },
        ..req.clone()
    };
    for c in &mf.candidates {
        let again = evaluate_gait(&physics_req, &c.kinematic.params).unwrap();
        assert_eq!(again, c.physics);
    }
    // The winner has the lowest physics cost among the physics-feasible; ranks are a permutation.
    let (_, winner) = mf.winner_evaluations().expect("a physics-feasible candidate");
    for c in &mf.candidates {
        if c.physics.infeasible.is_none() {
            assert!(winner.cost <= c.physics.cost);
        }
    }
    let mut ranks: Vec<usize> = mf.candidates.iter().map(|c| c.physics_rank).collect();
    ranks.sort_unstable();
    assert_eq!(ranks, (1..=mf.candidates.len()).collect::<Vec<_>>());
    if let Some(rho) = mf.spearman_rho {
        assert!((-1.0..=1.0).contains(&rho));
    }
    eprintln!(
        "re-ranked {} candidates, ρ = {:?}, winner {:?} kinematic ranks {:?}",
        mf.candidates.len(),
        mf.spearman_rho,
        mf.winner,
        mf.candidates.iter().map(|c| (c.kinematic.cost, c.physics.cost)).collect::<Vec<_>>()
    );
    // Deterministic for a seed, whatever the thread count.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let again = pool.install(|| tune_gait(&req, RunControl::default()).unwrap());
    assert_eq!(again, r);
}

#[test]
fn no_reranking_unless_asked_and_a_bad_k_is_refused() {
    let r = evaluate_gait(&multi_fidelity_request(0), &GaitParams::paper_type2()).unwrap();
    assert!(r.infeasible.is_none());
    let bad = multi_fidelity_request(65);
    assert!(matches!(
        bad.validate(),
        Err(GaitTuningError::InvalidSetting { field: "fidelity.rerank_top_k", .. })
    ));
    let bad_physics = GaitTuningRequest {
        fidelity: FidelitySettings {
            physics: swarmgear_physics::PhysicsParams { friction: -1.0, ..Default::default() },
            ..FidelitySettings::default()
        },
        ..multi_fidelity_request(1)
    };
    assert!(matches!(bad_physics.validate(), Err(GaitTuningError::InvalidSetting { field: "friction", .. })));
}

#[test]
fn physics_can_be_the_inner_loop() {
    let req = GaitTuningRequest {
        distance_m: 0.3,
        budget: GaitBudget { max_evaluations: 6, starts: 1, ..GaitBudget::default() },
        fidelity: FidelitySettings {
            inner: WalkerFidelity::Physics,
            rerank_top_k: 2,
            ..FidelitySettings::default()
        },
        ..multi_fidelity_request(0)
    };
    let r = tune_gait(&req, RunControl::default()).unwrap();
    // Nothing to re-rank when physics already scored the search.
    assert!(r.multi_fidelity.is_none());
    let best = r.best.expect("a feasible gait");
    // Physics has no noise model: one walk per evaluation.
    assert_eq!(best.metrics.trials, 1);
    let kin = evaluate_gait(
        &GaitTuningRequest { fidelity: FidelitySettings::default(), ..req.clone() },
        &best.params,
    )
    .unwrap();
    assert_ne!(kin.metrics, best.metrics, "the two walkers must differ");
}
