//! Unit tests of formation tuning on the paper-square: ζ = 1 by construction, the comparison with
//! the paper's set, determinism over thread counts, run control, validation, and the filter hook.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use swarmgear_model::Vec3;
use swarmgear_model::command_filter::{CommandFilter, FilterContext, FilterError};
use swarmgear_model::topology::Topology;

use super::*;
use crate::run_control::{CancelToken, Phase, Progress};

fn star_request() -> FormationRequest {
    FormationRequest::default()
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap()
}

fn impedance(p: &TunedParams) -> ImpedanceReport {
    match p {
        TunedParams::Impedance(r) => *r,
        TunedParams::Apf(_) => panic!("expected impedance parameters"),
    }
}

#[test]
fn paper_square_star_is_critically_damped_and_beats_the_paper_set() {
    let r = tune_formation(&star_request(), None, RunControl::default()).unwrap();
    let tuned = impedance(&r.best.params);
    assert!((tuned.zeta - 1.0).abs() < 1e-12, "ζ = {}", tuned.zeta);
    assert!((tuned.d - 2.0 * (tuned.m * tuned.k).sqrt()).abs() < 1e-12 * tuned.d);
    assert_eq!(tuned.m, 1.9);
    assert!((tuned.omega_n - (tuned.k / tuned.m).sqrt()).abs() < 1e-12);

    let reference = r.reference.as_ref().expect("impedance requests compare with the paper's set");
    let paper = impedance(&reference.best.params);
    assert_eq!((paper.m, paper.d, paper.k), (1.9, 12.6, 20.88));
    // SPEC §3: ω_n = 3.315 rad/s, ζ = 1.0002.
    assert!((paper.omega_n - 3.315).abs() < 1e-3);
    assert!((paper.zeta - 1.0002).abs() < 1e-4);
    assert!(
        reference.evaluations >= 3 && reference.evaluations <= star_request().budget.reference_evaluations
    );

    let (tuned_rms, paper_rms) = (r.best.metrics.overall_rms, reference.best.metrics.overall_rms);
    assert!(tuned_rms < paper_rms, "tuned {tuned_rms} vs paper {paper_rms}");
    assert!(r.best.terms.total < reference.best.terms.total);
    // A finite, positive error: the drones' lag cannot be led away entirely.
    assert!(tuned_rms > 0.01 && tuned_rms < 0.2);
    assert!(r.evaluations <= 200 && r.evaluations >= 8);
    assert_eq!(r.starts.len(), 2);
    assert_eq!(r.starts.iter().map(|s| s.evaluations).sum::<usize>(), r.evaluations);
}

#[test]
fn terms_add_up_and_match_the_metrics() {
    let mut req = star_request();
    req.budget = Budget { max_evaluations: 12, starts: 1, reference_evaluations: 0 };
    let r = tune_formation(&req, None, RunControl::default()).unwrap();
    let t = &r.best.terms;
    assert!((t.weighted_sum() - t.total).abs() < 1e-12);
    assert_eq!(t.rms.raw, r.best.metrics.overall_rms);
    assert_eq!(t.max.raw, r.best.metrics.anchor.max_norm);
    let a_lim = 0.5 * req.drone.a_max;
    let expected = (r.best.metrics.max_setpoint_accel / a_lim - 1.0).max(0.0);
    assert!((t.accel_excess.raw - expected).abs() < 1e-12);
    assert!(r.reference.is_none());
    assert_eq!(r.status, RunStatus::BudgetExhausted);
    assert_eq!(r.evaluations, 12);
}

#[test]
fn same_seed_same_result_on_one_and_two_threads() {
    for solver in [SolverChoice::default(), SolverChoice::ParticleSwarm { particles: 6 }] {
        let mut req = star_request();
        req.solver = solver;
        req.seed = 7;
        req.budget = Budget { max_evaluations: 48, starts: 3, reference_evaluations: 10 };
        let one = pool(1).install(|| tune_formation(&req, None, RunControl::default())).unwrap();
        let two = pool(2).install(|| tune_formation(&req, None, RunControl::default())).unwrap();
        assert_eq!(one, two, "{solver:?}");
        // A different seed starts elsewhere.
        req.seed = 8;
        let other = pool(2).install(|| tune_formation(&req, None, RunControl::default())).unwrap();
        assert_ne!(one.starts, other.starts);
    }
}

#[test]
fn particle_swarm_spends_its_budget_within_bounds() {
    let mut req = star_request();
    req.solver = SolverChoice::ParticleSwarm { particles: 5 };
    req.bounds.omega_n = Interval::new(1.0, 6.0);
    req.bounds.kv = Interval::new(-20.0, 40.0);
    req.budget = Budget { max_evaluations: 40, starts: 2, reference_evaluations: 0 };
    let r = tune_formation(&req, None, RunControl::default()).unwrap();
    assert_eq!(r.status, RunStatus::BudgetExhausted);
    assert_eq!(r.evaluations, 40);
    let p = impedance(&r.best.params);
    assert!((1.0..=6.0).contains(&p.omega_n) && (-20.0..=40.0).contains(&p.kv));
    assert!((p.zeta - 1.0).abs() < 1e-12);
}

#[test]
fn a_tight_bound_is_reported_active() {
    // The unconstrained optimum is near ω_n ≈ 14 rad/s; cap it at 3.
    let mut req = star_request();
    req.bounds.omega_n = Interval::new(0.5, 3.0);
    req.budget.reference_evaluations = 0;
    let r = tune_formation(&req, None, RunControl::default()).unwrap();
    let p = impedance(&r.best.params);
    assert!((p.omega_n - 3.0).abs() < 0.01, "ω_n = {}", p.omega_n);
    assert!(
        r.active_bounds
            .iter()
            .any(|b| b.variable == Variable::OmegaN && b.side == Side::Upper && b.bound == 3.0),
        "{:?}",
        r.active_bounds
    );
    assert!(r.active_bounds.iter().all(|b| b.variable != Variable::Kv));
}

#[test]
fn cancelled_token_stops_promptly() {
    let token = CancelToken::new();
    token.cancel();
    let control = RunControl { cancel: Some(&token), ..RunControl::default() };
    let r = tune_formation(&star_request(), None, control).unwrap();
    assert_eq!(r.status, RunStatus::Cancelled);
    assert_eq!(r.evaluations, 0);
    assert!(r.reference.is_none());
    assert!(r.starts.iter().all(|s| s.status == RunStatus::Cancelled));

    // Cancelled from the progress sink after ten evaluations: at most the in-flight ones follow.
    let token = CancelToken::new();
    let sink = |p: &Progress| {
        if p.evaluations >= 10 {
            token.cancel();
        }
    };
    let control = RunControl { cancel: Some(&token), progress: Some(&sink), journal: None };
    let r = tune_formation(&star_request(), None, control).unwrap();
    assert_eq!(r.status, RunStatus::Cancelled);
    let total = r.evaluations + r.reference.as_ref().map_or(0, |x| x.evaluations);
    assert!((10..=13).contains(&total), "{total} evaluations");
    assert!(r.best.terms.total.is_finite());
}

#[test]
fn progress_counts_rise_by_one_to_the_total() {
    let seen = Mutex::new(Vec::new());
    let sink = |p: &Progress| seen.lock().unwrap().push(*p);
    let mut req = star_request();
    req.budget = Budget { max_evaluations: 30, starts: 2, reference_evaluations: 10 };
    let r =
        tune_formation(&req, None, RunControl { progress: Some(&sink), ..RunControl::default() }).unwrap();
    let seen = seen.into_inner().unwrap();
    let counts: Vec<usize> = seen.iter().map(|p| p.evaluations).collect();
    assert_eq!(counts, (1..=counts.len()).collect::<Vec<_>>());
    let reference = r.reference.as_ref().map_or(0, |x| x.evaluations);
    assert_eq!(counts.len(), r.evaluations + reference);
    assert!(seen.windows(2).all(|w| w[1].best_objective <= w[0].best_objective));
    assert!(seen.iter().any(|p| p.phase == Phase::Reference));
    assert!(seen.iter().any(|p| p.phase == Phase::Search { start: 1, starts: 2 }));
}

/// A test double that counts its steps and can refuse every step.
struct CountingFilter {
    steps: &'static AtomicUsize,
    infeasible: bool,
}

impl CommandFilter for CountingFilter {
    fn filter(&mut self, ctx: &FilterContext<'_>, _setpoints: &mut [Vec3]) -> Result<(), FilterError> {
        self.steps.fetch_add(1, Ordering::Relaxed);
        if self.infeasible {
            return Err(FilterError::Infeasible { t: ctx.t, constraint_set: "test".into() });
        }
        Ok(())
    }
}

#[test]
fn a_request_that_overflows_at_every_candidate_is_a_typed_error_not_a_solver_fault() {
    // Found by the server's fuzz harness (seed 20261224): a virtual mass of 1e-300 kg passes the
    // "> 0" check, every run finishes, and every objective is +∞ (K_v/M overflows).
    let mut req = star_request();
    let ControllerFamily::Impedance { mass, .. } = &mut req.controller else { panic!("impedance") };
    *mass = 1e-300;
    req.budget = Budget { max_evaluations: 8, starts: 1, reference_evaluations: 0 };
    match tune_formation(&req, None, RunControl::default()) {
        Err(e @ OptimizerError::NoFiniteObjective { evaluations: 8 }) => {
            assert!(e.to_string().contains("virtual mass"), "{e}")
        }
        other => panic!("expected NoFiniteObjective, got {other:?}"),
    }
}

#[test]
fn the_filter_runs_in_the_loop_of_every_evaluation() {
    static STEPS: AtomicUsize = AtomicUsize::new(0);
    let factory = || Box::new(CountingFilter { steps: &STEPS, infeasible: false }) as Box<dyn CommandFilter>;
    let mut req = star_request();
    req.budget = Budget { max_evaluations: 8, starts: 1, reference_evaluations: 0 };
    let r = tune_formation(&req, Some(&factory), RunControl::default()).unwrap();
    // Every search evaluation plus the final full-metrics run simulates every step once.
    assert_eq!(STEPS.load(Ordering::Relaxed), (r.evaluations + 1) * r.best.metrics.steps);

    static REFUSED: AtomicUsize = AtomicUsize::new(0);
    let refusing =
        || Box::new(CountingFilter { steps: &REFUSED, infeasible: true }) as Box<dyn CommandFilter>;
    match tune_formation(&req, Some(&refusing), RunControl::default()) {
        Err(OptimizerError::NoFeasibleEvaluation { failures, .. }) => assert_eq!(failures, 8),
        other => panic!("expected NoFeasibleEvaluation, got {other:?}"),
    }
}

#[test]
fn the_qp_safety_filter_can_be_in_the_loop() {
    use crate::placement::{SafetyFilter, SafetyFilterSettings};
    let factory = || -> Box<dyn CommandFilter> {
        Box::new(SafetyFilter::new(SafetyFilterSettings::default()).expect("default settings are valid"))
    };
    let mut req = star_request();
    req.budget = Budget { max_evaluations: 6, starts: 1, reference_evaluations: 0 };
    let r = tune_formation(&req, Some(&factory), RunControl::default()).unwrap();
    assert_eq!(r.evaluations, 6);
    assert!(r.best.terms.total.is_finite());
    assert!(r.best.metrics.min_separation >= 0.3 - 0.05);
}

#[test]
fn apf_family_tunes_gain_and_speed() {
    let mut req = FormationRequest::paper_square(ControllerFamily::apf());
    req.budget = Budget { max_evaluations: 30, starts: 1, reference_evaluations: 40 };
    let r = tune_formation(&req, None, RunControl::default()).unwrap();
    match r.best.params {
        TunedParams::Apf(p) => {
            assert!((0.2..=10.0).contains(&p.k_att) && (0.1..=1.5).contains(&p.v_max));
            assert_eq!((p.k_rep, p.d0), (0.02, 0.5));
        }
        TunedParams::Impedance(_) => panic!("expected APF gains"),
    }
    // No paper set for APF.
    assert!(r.reference.is_none());
}

#[test]
fn bad_requests_are_typed_errors() {
    let base = star_request();
    let run = |r: &FormationRequest| tune_formation(r, None, RunControl::default()).unwrap_err();

    let mut r = base.clone();
    r.bounds.omega_n = Interval::new(5.0, 5.0);
    assert!(matches!(run(&r), OptimizerError::InvalidBounds { variable: "omega_n", .. }));
    r.bounds.omega_n = Interval::new(0.0, 5.0);
    assert!(matches!(run(&r), OptimizerError::InvalidBounds { requirement: "lo > 0", .. }));
    let mut r = base.clone();
    r.bounds.kv = Interval::new(f64::NAN, 1.0);
    assert!(matches!(run(&r), OptimizerError::InvalidBounds { variable: "kv", .. }));

    let mut r = base.clone();
    r.budget.starts = 0;
    assert!(matches!(run(&r), OptimizerError::EmptyBudget { field: "budget.starts", .. }));
    let mut r = base.clone();
    r.budget.max_evaluations = 7;
    assert!(matches!(
        run(&r),
        OptimizerError::EmptyBudget { field: "budget.max_evaluations", minimum: 8, .. }
    ));
    let mut r = base.clone();
    r.budget.reference_evaluations = 2;
    assert!(matches!(run(&r), OptimizerError::EmptyBudget { field: "budget.reference_evaluations", .. }));
    let mut r = base.clone();
    r.solver = SolverChoice::ParticleSwarm { particles: 1 };
    assert!(matches!(run(&r), OptimizerError::EmptyBudget { field: "solver.particles", .. }));
    let mut r = base.clone();
    r.solver = SolverChoice::NelderMead { sd_tolerance: -1.0 };
    assert!(matches!(run(&r), OptimizerError::InvalidSetting { field: "solver.sd_tolerance", .. }));

    let mut r = base.clone();
    r.weights.rms = -1.0;
    assert!(matches!(run(&r), OptimizerError::InvalidSetting { field: "weights.rms", .. }));
    let mut r = base.clone();
    r.weights = Weights { rms: 0.0, max: 0.0, accel: 0.0, speed: 0.0, separation: 0.0, overshoot: 0.0 };
    assert!(matches!(run(&r), OptimizerError::InvalidSetting { field: "weights", .. }));
    let mut r = base.clone();
    r.limits.d_min = f64::NAN;
    assert!(matches!(run(&r), OptimizerError::InvalidSetting { field: "limits.d_min", .. }));
    let mut r = base.clone();
    r.controller = ControllerFamily::Impedance { topology: Topology::star(3).unwrap(), mass: 0.0 };
    assert!(matches!(run(&r), OptimizerError::InvalidSetting { field: "controller.mass", .. }));

    // The scenario: a topology of 4 followers for 3 offsets.
    let mut r = base.clone();
    r.controller = ControllerFamily::impedance(Topology::star(4).unwrap());
    assert!(matches!(run(&r), OptimizerError::Scenario(_)));
    let mut r = base;
    r.dt = -0.025;
    assert!(matches!(run(&r), OptimizerError::Scenario(_)));
}

/// A given start point is where start 0 begins (its first evaluation is that point, so the start
/// can only improve on it), the other starts keep their seeded draws, and a point outside the
/// bounds is an error, never a clamp.
#[test]
fn a_given_start_point_begins_the_first_start() {
    let request = FormationRequest {
        budget: Budget { max_evaluations: 24, starts: 2, reference_evaluations: 0 },
        seed: 5,
        ..star_request()
    };
    let x = [2.5, 6.0];
    let from = tune_formation_from(&request, x, None, RunControl::default()).unwrap();
    let mass = 1.9;
    let at = ImpedanceParams::critically_damped(mass, mass * x[0] * x[0], x[1]).unwrap();
    let start = evaluate_params(&request, &CandidateParams::Impedance(at), None).unwrap();
    assert!(
        from.starts[0].objective <= start.terms.total + 1e-12,
        "{:?} vs {}",
        from.starts[0],
        start.terms.total
    );
    let drawn = tune_formation(&request, None, RunControl::default()).unwrap();
    assert_eq!(from.starts[1], drawn.starts[1], "start 1 keeps its seeded draw");
    assert_ne!(from.starts[0], drawn.starts[0]);

    for bad in [[9.0, 0.0], [2.0, -31.0], [f64::NAN, 0.0]] {
        let e = tune_formation_from(&request, bad, None, RunControl::default()).unwrap_err();
        assert!(matches!(e, OptimizerError::InvalidSetting { .. }), "{bad:?}: {e:?}");
    }
}

/// A journal key: the scope and the parameters' bits.
type JournalKey = (u32, [u64; 4]);

/// A journal in memory: what a study store keeps, as keys and objectives in arrival order.
#[derive(Default)]
struct MemoryJournal {
    replay: std::collections::HashMap<JournalKey, f64>,
    recorded: Mutex<Vec<(JournalKey, f64)>>,
}

fn journal_key(scope: u32, params: &[f64]) -> JournalKey {
    let mut bits = [0; 4];
    for (b, v) in bits.iter_mut().zip(params) {
        *b = v.to_bits();
    }
    (scope, bits)
}

impl crate::run_control::Journal for MemoryJournal {
    fn recorded(&self, scope: u32, params: &[f64]) -> Option<f64> {
        self.replay.get(&journal_key(scope, params)).copied()
    }

    fn record(&self, e: &crate::run_control::JournalEntry<'_>) {
        let values: Vec<f64> = e.params.iter().map(|p| p.1).collect();
        assert!(["mass_kg", "attraction_gain_1_s"].contains(&e.params[0].0));
        assert_eq!(e.failed, !e.objective.is_finite());
        let total: f64 = e.terms.iter().filter(|t| !t.0.ends_with(".raw")).map(|t| t.1).sum();
        assert!(e.failed || (total - e.objective).abs() <= 1e-12 * e.objective.abs().max(1.0));
        self.recorded.lock().unwrap().push((journal_key(e.scope, &values), e.objective));
    }
}

#[test]
fn a_run_resumed_from_any_journal_prefix_ends_exactly_like_an_uninterrupted_one() {
    let mut req = star_request();
    req.budget = Budget { max_evaluations: 60, starts: 3, reference_evaluations: 12 };
    let full_journal = MemoryJournal::default();
    let full =
        tune_formation(&req, None, RunControl { journal: Some(&full_journal), ..RunControl::default() })
            .unwrap();
    let log = full_journal.recorded.into_inner().unwrap();
    assert_eq!(log.len(), full.evaluations + full.reference.as_ref().map_or(0, |r| r.evaluations));

    // A crash after k committed evaluations (in arrival order, as a store commits them).
    for k in [0, 1, 17, log.len() / 2, log.len() - 1, log.len()] {
        let journal =
            MemoryJournal { replay: log[..k].iter().copied().collect(), ..MemoryJournal::default() };
        let resumed =
            tune_formation(&req, None, RunControl { journal: Some(&journal), ..RunControl::default() })
                .unwrap();
        assert_eq!(resumed, full, "resumed after {k} evaluations");
        // Only the evaluations the prefix does not hold were simulated again.
        let simulated = journal.recorded.into_inner().unwrap();
        let expected = log.iter().filter(|(key, _)| !journal.replay.contains_key(key)).count();
        assert_eq!(simulated.len(), expected, "after {k}");
    }
}

#[test]
fn a_sweep_journals_each_candidate_under_its_own_scope() {
    let mut base = star_request();
    base.budget = Budget { max_evaluations: 12, starts: 1, reference_evaluations: 0 };
    let request = crate::sweep::SweepRequest::standard(base).unwrap();
    let journal = MemoryJournal::default();
    let full =
        crate::sweep::sweep(&request, None, RunControl { journal: Some(&journal), ..RunControl::default() })
            .unwrap();
    let log = journal.recorded.into_inner().unwrap();
    let scopes: std::collections::BTreeSet<u32> = log.iter().map(|(k, _)| k.0).collect();
    assert_eq!(scopes.into_iter().collect::<Vec<_>>(), vec![0, 1, 2, 3]);
    let half =
        MemoryJournal { replay: log[..log.len() / 2].iter().copied().collect(), ..MemoryJournal::default() };
    let resumed =
        crate::sweep::sweep(&request, None, RunControl { journal: Some(&half), ..RunControl::default() })
            .unwrap();
    assert_eq!(resumed, full);
}

#[test]
fn a_particle_swarm_population_in_lanes_equals_it_one_by_one() {
    // The swarm's populations go to `run_metrics_batch`; a pass-through filter factory makes every
    // evaluation run alone. Same result, journal order and progress aside, bit for bit.
    use swarmgear_model::command_filter::PassThrough;
    let request = FormationRequest {
        solver: SolverChoice::ParticleSwarm { particles: 12 },
        budget: Budget { max_evaluations: 96, starts: 2, reference_evaluations: 0 },
        seed: 5,
        ..star_request()
    };
    let lanes = tune_formation(&request, None, RunControl::default()).unwrap();
    let alone = || -> Box<dyn CommandFilter> { Box::new(PassThrough) };
    let one_by_one = tune_formation(&request, Some(&alone), RunControl::default()).unwrap();
    assert_eq!(lanes, one_by_one);
    assert_eq!(lanes.evaluations, 96);
}

#[test]
fn a_coupled_formations_particle_swarm_in_lanes_equals_it_one_by_one() {
    // A ring of the paper's three followers: its populations run in the coupled batch's lanes
    // (the modal scheme), the pass-through factory's one by one; the same result bit for bit.
    use swarmgear_model::command_filter::PassThrough;
    let mut request = FormationRequest {
        solver: SolverChoice::ParticleSwarm { particles: 10 },
        budget: Budget { max_evaluations: 60, starts: 2, reference_evaluations: 0 },
        seed: 11,
        ..star_request()
    };
    let ControllerFamily::Impedance { mass, .. } = request.controller else { panic!("impedance") };
    request.controller = ControllerFamily::Impedance { topology: Topology::ring(3).unwrap(), mass };
    let lanes = tune_formation(&request, None, RunControl::default()).unwrap();
    let alone = || -> Box<dyn CommandFilter> { Box::new(PassThrough) };
    let one_by_one = tune_formation(&request, Some(&alone), RunControl::default()).unwrap();
    assert_eq!(lanes, one_by_one);
    assert_eq!(lanes.evaluations, 60);
    // And with noise (measurement noise, a disturbance, a noisy leader estimate), which the
    // lanes share: the star, no longer the symmetric one, and the ring.
    let gm = |sigma: f64| {
        Some(swarmgear_model::drone::GaussMarkovParams { sigma_m: [sigma; 3], correlation_time_s: [0.3; 3] })
    };
    for topology in [Topology::star(3).unwrap(), Topology::ring(3).unwrap()] {
        let mut noisy = request.clone();
        noisy.controller = ControllerFamily::Impedance { topology, mass };
        noisy.drone.noise_std = 0.01;
        noisy.fidelity.disturbance = gm(0.02);
        noisy.fidelity.leader_noise = gm(0.005);
        let lanes = tune_formation(&noisy, None, RunControl::default()).unwrap();
        assert_eq!(lanes, tune_formation(&noisy, Some(&alone), RunControl::default()).unwrap());
    }
}

/// A journal that keeps every simulated evaluation's phase and parameters in arrival order.
#[derive(Default)]
struct OrderJournal(Mutex<Vec<(Phase, [u64; 4], u64)>>);

impl crate::run_control::Journal for OrderJournal {
    fn recorded(&self, _: u32, _: &[f64]) -> Option<f64> {
        None
    }

    fn record(&self, e: &crate::run_control::JournalEntry<'_>) {
        let mut bits = [0; 4];
        for (b, p) in bits.iter_mut().zip(e.params) {
            *b = p.1.to_bits();
        }
        self.0.lock().unwrap().push((e.phase, bits, e.objective.to_bits()));
    }
}

impl OrderJournal {
    /// Start `i`'s evaluations, in its order.
    fn start(&self, i: usize) -> Evaluations {
        let log = self.0.lock().unwrap();
        log.iter()
            .filter(|(p, ..)| matches!(p, Phase::Search { start, .. } if *start == i))
            .map(|e| (e.1, e.2))
            .collect()
    }
}

/// A start's evaluations in order: each candidate's parameter bits and objective bits.
type Evaluations = Vec<([u64; 4], u64)>;

/// Each start run alone by argmin's `NelderMead` and `Executor` (how the search ran before its
/// starts went in lock-step): its summary, best candidate, and evaluations in order.
fn argmin_start(
    request: &FormationRequest,
    i: usize,
    budget: usize,
) -> (StartSummary, Option<(CandidateParams, f64)>, Evaluations) {
    use argmin::core::{Executor, State, TerminationReason};
    use argmin::solver::neldermead::NelderMead;
    let SolverChoice::NelderMead { sd_tolerance } = request.solver else { panic!("Nelder–Mead") };
    let journal = OrderJournal::default();
    let meter = crate::run_control::EvaluationMeter::new(RunControl {
        journal: Some(&journal),
        ..RunControl::default()
    });
    let controller = problem::controller_of(request, &CandidateParams::Impedance(Default::default()));
    let sims = ensemble::simulators(request, problem::metrics_config(request, controller, false)).unwrap();
    let starts = request.budget.starts;
    let (problem, u0, ..) =
        search::start_problem(request, &sims, None, &meter, (i, None, 0), starts, budget).unwrap();
    let solver = NelderMead::new(search::initial_simplex(&u0)).with_sd_tolerance(sd_tolerance).unwrap();
    let run =
        Executor::new(&problem, solver).configure(|s| s.max_iters(budget as u64 + 1)).timer(false).run();
    let status = match run.as_ref().map(|r| r.state().get_termination_reason().cloned()) {
        Ok(Some(TerminationReason::SolverConverged)) => RunStatus::Converged,
        _ => RunStatus::BudgetExhausted,
    };
    let best = problem.best();
    let (used, ..) = problem.usage();
    let summary = StartSummary { objective: best.map_or(f64::INFINITY, |b| b.1), evaluations: used, status };
    (summary, best, journal.start(i))
}

#[test]
fn nelder_mead_starts_in_lock_step_take_the_steps_argmin_takes_alone() {
    // Eight starts of the paper square (their points in lanes, two chunks of four on two
    // threads) and five of a ring of three (the coupled batch), against each start run alone by
    // argmin: the same points in the same order, the same values, summaries and best.
    let mut ring = star_request();
    let ControllerFamily::Impedance { mass, .. } = ring.controller else { panic!("impedance") };
    ring.controller = ControllerFamily::Impedance { topology: Topology::ring(3).unwrap(), mass };
    for (request, starts, budget) in [(star_request(), 8, 8 * 24), (ring, 5, 5 * 30 + 2)] {
        let request = FormationRequest {
            budget: Budget { max_evaluations: budget, starts, reference_evaluations: 0 },
            // Loose enough that some starts converge within their share and others do not.
            solver: SolverChoice::NelderMead { sd_tolerance: 2e-3 },
            seed: 3,
            ..request
        };
        let journal = OrderJournal::default();
        let r = pool(2)
            .install(|| {
                tune_formation(
                    &request,
                    None,
                    RunControl { journal: Some(&journal), ..RunControl::default() },
                )
            })
            .unwrap();
        let shares = crate::run_control::split_budget(budget, starts);
        let mut best: Option<(CandidateParams, f64)> = None;
        for (i, &share) in shares.iter().enumerate() {
            let (summary, start_best, steps) = argmin_start(&request, i, share);
            assert_eq!(journal.start(i), steps, "start {i}: evaluated points or values differ");
            assert_eq!(r.starts[i], summary, "start {i}");
            if let Some((c, v)) = start_best
                && best.is_none_or(|b| v < b.1)
            {
                best = Some((c, v));
            }
        }
        let statuses: Vec<RunStatus> = r.starts.iter().map(|s| s.status).collect();
        assert!(statuses.contains(&RunStatus::Converged), "{statuses:?}");
        assert!(statuses.contains(&RunStatus::BudgetExhausted), "{statuses:?}");
        let Some((CandidateParams::Impedance(p), _)) = best else { panic!("an impedance best") };
        assert_eq!(r.best.params, TunedParams::Impedance(ImpedanceReport::new(&p)));
    }
}
