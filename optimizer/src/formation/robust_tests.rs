//! Tests of robust tuning over an ensemble and of the leave-one-drone-out comparison: an ensemble
//! of one drone is the single-model tuning, the result does not depend on the thread count, the
//! risk measures are ordered, and the comparison scores both tunings on the unseen drone.

use swarmgear_model::drone::{CascadeAxis, CascadeParams};
use swarmgear_model::swarm::FollowerModel;

use super::robust::{DroneFold, leave_one_drone_out};
use super::*;
use crate::run_control::RunControl;

fn drone(kp: f64, kv: f64, latency: f64) -> CascadeParams {
    let a = CascadeAxis { kp, kv, ki: 0.1, lag_s: 0.05, feedforward: 1.0, latency, v_max: 3.0, a_max: 7.0 };
    CascadeParams { axes: [a; 3], noise_std: 0.0 }
}

fn members() -> Vec<CascadeParams> {
    vec![drone(0.1, 1.9, 0.0), drone(0.3, 2.5, 0.1), drone(0.2, 2.0, 0.05), drone(0.8, 3.0, 0.12)]
}

fn request(members: Vec<CascadeParams>, samples: usize, risk: Risk) -> FormationRequest {
    FormationRequest {
        budget: Budget { max_evaluations: 40, starts: 2, reference_evaluations: 0 },
        ensemble: Some(Ensemble { members, samples, risk }),
        ..FormationRequest::default()
    }
}

#[test]
fn an_ensemble_of_one_drone_is_the_single_model_tuning() {
    let d = drone(0.2, 2.0, 0.05);
    let robust = tune_formation(&request(vec![d], 1, Risk::Mean), None, RunControl::default()).unwrap();
    let mut single = request(vec![d], 1, Risk::Mean);
    single.ensemble = None;
    single.fidelity.followers = FollowerModel::Cascade { models: vec![d], assignment: Vec::new() };
    let single = tune_formation(&single, None, RunControl::default()).unwrap();
    assert_eq!(robust.best.params, single.best.params);
    assert_eq!(robust.best.terms, single.best.terms);
    assert_eq!(robust.best.metrics, single.best.metrics);
    assert_eq!(robust.best.fleets.len(), 1);
    assert_eq!(robust.best.fleets[0].objective, single.best.terms.total);
}

#[test]
fn robust_tuning_is_the_same_for_any_thread_count() {
    let r = request(members(), 6, Risk::Cvar { alpha: 0.5 });
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| tune_formation(&r, None, RunControl::default()).unwrap())
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one, two);
    assert_eq!(one.best.fleets.len(), 6);
    // The fleets are the seed's draws, each follower a member.
    let fleets = r.ensemble.as_ref().unwrap().fleets(r.seed, 3);
    assert_eq!(one.best.fleets.iter().map(|f| f.members.clone()).collect::<Vec<_>>(), fleets);
}

#[test]
fn risk_measures_order_the_same_fleets() {
    // One candidate, the same fleets: worst ≥ CVaR ≥ mean, and each is its fleets' reduction.
    let candidate = CandidateParams::Impedance(swarmgear_model::impedance::ImpedanceParams::paper(-12.0));
    let score = |risk: Risk| {
        let r = request(members(), 8, risk);
        search::evaluate_full(&r, &candidate, None).unwrap()
    };
    let (mean, cvar, worst) = (score(Risk::Mean), score(Risk::Cvar { alpha: 0.75 }), score(Risk::Worst));
    let objectives: Vec<f64> = mean.fleets.iter().map(|f| f.objective).collect();
    let avg = objectives.iter().sum::<f64>() / 8.0;
    let max = objectives.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut sorted = objectives.clone();
    sorted.sort_by(|a, b| b.total_cmp(a));
    assert!((mean.terms.total - avg).abs() < 1e-12);
    assert_eq!(worst.terms.total, max);
    assert!((cvar.terms.total - (sorted[0] + sorted[1]) / 2.0).abs() < 1e-12, "⌈0.25·8⌉ = 2 worst");
    assert!(worst.terms.total >= cvar.terms.total && cvar.terms.total >= mean.terms.total);
    assert!(max > avg, "the fleets differ: {objectives:?}");
    // The reduced terms still add up to the objective.
    let t = &cvar.terms;
    assert!((t.weighted_sum() - t.total).abs() < 1e-12);
}

#[test]
fn leave_one_drone_out_scores_both_tunings_on_the_unseen_drone() {
    let m = members();
    let folds = vec![
        DroneFold { drone: "a".into(), train: vec![m[2], m[3]], single: m[2], unseen: vec![m[0], m[1]] },
        DroneFold { drone: "b".into(), train: vec![m[0], m[1]], single: m[0], unseen: vec![m[2], m[3]] },
    ];
    let base = request(m.clone(), 4, Risk::Mean);
    let out = leave_one_drone_out(&base, &folds, None, RunControl::default()).unwrap();
    assert_eq!(out.iter().map(|o| o.drone.as_str()).collect::<Vec<_>>(), ["a", "b"]);
    for (o, fold) in out.iter().zip(&folds) {
        for t in [&o.robust, &o.single] {
            // The unseen score is the tuned link flown by fleets of the unseen drone's fits only.
            assert_eq!(t.unseen.len(), 4);
            assert!(t.unseen.iter().flat_map(|f| &f.members).all(|&i| i < fold.unseen.len()));
            let mean = t.unseen.iter().map(|f| f.objective).sum::<f64>() / 4.0;
            assert!((t.unseen_objective - mean).abs() < 1e-12);
            assert!(t.trained_objective.is_finite() && t.evaluations > 0);
        }
    }
    // Bad comparisons are refused.
    let mut no_ensemble = base.clone();
    no_ensemble.ensemble = None;
    assert!(leave_one_drone_out(&no_ensemble, &folds, None, RunControl::default()).is_err());
    assert!(leave_one_drone_out(&base, &folds[..1], None, RunControl::default()).is_err());
}

#[test]
fn a_candidates_fleets_in_lanes_score_as_each_fleet_alone() {
    use super::problem::{controller_of, metrics_config, score, simulate};
    use swarmgear_model::drone::GaussMarkovParams;
    use swarmgear_model::swarm::Simulator;
    // Nine fleets (a chunk of eight and one alone) with a disturbance and measurement noise.
    let mut r = request(members(), 9, Risk::Cvar { alpha: 0.5 });
    r.fidelity.disturbance = Some(GaussMarkovParams { sigma_m: [0.02; 3], correlation_time_s: [0.5; 3] });
    r.drone.noise_std = 0.01;
    let c = CandidateParams::Impedance(swarmgear_model::impedance::ImpedanceParams::paper(8.0));
    // The simulators hold another candidate before: the batch must fly this one.
    let before = CandidateParams::Impedance(swarmgear_model::impedance::ImpedanceParams::paper(-3.0));
    let config = metrics_config(&r, controller_of(&r, &before), false);
    let mut sims = ensemble::simulators(&r, config.clone()).unwrap();
    assert!(Simulator::fleets_in_lanes(&sims), "a robust tuning's fleets fly in lanes");
    let (terms, metrics, _) = score(&r, &mut sims, &c, None).unwrap();
    let mut alone = ensemble::simulators(&r, config).unwrap();
    let each: Vec<_> = alone.iter_mut().map(|s| simulate(s, &c, None).unwrap()).collect();
    assert_eq!(format!("{metrics:?}"), format!("{each:?}"));
    let each_terms: Vec<_> = each.iter().map(|m| super::problem::objective_terms(&r, m)).collect();
    assert_eq!(terms, ensemble::combine(&r, &each_terms));
}
