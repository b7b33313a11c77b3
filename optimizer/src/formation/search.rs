//! The tuning run: parallel seeded starts (Nelder–Mead or particle swarm through argmin's
//! executor), their reduction in index order, the 1-D Brent search of K_v for the paper's set, and
//! the final full-metrics evaluation of both.

use argmin::core::{CostFunction, Error as ArgminError, Executor, State, TerminationReason};
use argmin::solver::brent::BrentOpt;
use argmin::solver::particleswarm::ParticleSwarm;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use swarmgear_model::apf::ApfParams;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, Simulator, SwarmError};

use super::ensemble;
use super::lockstep::{self, SimplexStart};
use super::problem::{Stop, controller_of, metrics_config, score};
use super::simplex::{Ending, Simplex};
use super::{
    CandidateParams, ControllerFamily, Coordinates, Evaluated, FilterFactory, FormationProblem,
    FormationRequest, FormationResult, ImpedanceReport, ReferenceResult, SolverChoice, StartSummary,
    TunedParams,
};
use crate::error::OptimizerError;
use crate::run_control::{EvaluationMeter, Phase, RunControl, RunStatus, split_budget};

/// Half-width of Nelder–Mead's initial simplex in sine coordinates (the full interval spans π).
const SIMPLEX_STEP: f64 = 0.4;

/// Absolute tolerance of the 1-D K_v search, N·s/m.
const KV_TOLERANCE: f64 = 1e-3;

struct StartOutcome {
    best: Option<(CandidateParams, f64)>,
    initial: CandidateParams,
    used: usize,
    failures: usize,
    last_failure: Option<SwarmError>,
    status: RunStatus,
}

impl StartOutcome {
    /// How a start over `problem`, begun at `initial`, ended with `status`.
    fn of(problem: &FormationProblem<'_>, initial: CandidateParams, status: RunStatus) -> Self {
        let (used, failures, last_failure) = problem.usage();
        Self { best: problem.best(), initial, used, failures, last_failure, status }
    }
}

/// The paper's set along the K_v line: the 1-D problem Brent solves.
struct KvLine<'p, 'a> {
    problem: &'p FormationProblem<'a>,
    base: ImpedanceParams,
}

impl CostFunction for KvLine<'_, '_> {
    type Param = f64;
    type Output = f64;

    fn cost(&self, kv: &f64) -> Result<f64, ArgminError> {
        Ok(self.problem.evaluate(&CandidateParams::Impedance(ImpedanceParams { kv: *kv, ..self.base }))?)
    }
}

pub(super) fn tune(
    request: &FormationRequest,
    initial: Option<[f64; 2]>,
    filter: Option<&FilterFactory>,
    control: RunControl<'_>,
) -> Result<FormationResult, OptimizerError> {
    tune_metered_from(request, initial, filter, &EvaluationMeter::new(control), 0)
}

/// [`tune`] counting into a meter shared with other runs (a sweep's candidates), journalled under
/// `scope` (the candidate's index).
pub(crate) fn tune_metered(
    request: &FormationRequest,
    filter: Option<&FilterFactory>,
    meter: &EvaluationMeter<'_>,
    scope: u32,
) -> Result<FormationResult, OptimizerError> {
    tune_metered_from(request, None, filter, meter, scope)
}

/// [`tune_metered`] with start 0 beginning at the physical decision values `initial`.
fn tune_metered_from(
    request: &FormationRequest,
    initial: Option<[f64; 2]>,
    filter: Option<&FilterFactory>,
    meter: &EvaluationMeter<'_>,
    scope: u32,
) -> Result<FormationResult, OptimizerError> {
    request.validate()?;
    if let Some(x) = initial {
        check_initial(request, x)?;
    }
    let initial_controller = match &request.controller {
        ControllerFamily::Impedance { topology, mass } => Controller::Impedance {
            params: ImpedanceParams { m: *mass, ..ImpedanceParams::default() },
            topology: topology.clone(),
        },
        ControllerFamily::Apf { k_rep, d0 } => Controller::Apf(ApfParams {
            k_att: request.bounds.k_att.lo,
            k_rep: *k_rep,
            d0: *d0,
            v_max: request.bounds.apf_v_max.hi,
        }),
    };
    let mut simulator = ensemble::simulators(request, metrics_config(request, initial_controller, false))?;
    // Each start's copy stops inside its run, not only between evaluations, once cancelled.
    for s in &mut simulator {
        s.set_cancel(meter.cancel_token().cloned());
    }
    let (outcomes, reference) = rayon::join(
        || run_starts(request, &simulator, filter, meter, initial, scope),
        || reference_search(request, &simulator, filter, meter, scope),
    );
    let outcomes = outcomes?;
    let reference = reference?;

    let mut status = RunStatus::Converged;
    let (mut evaluations, mut failed) = (0, 0);
    let mut best: Option<(CandidateParams, f64)> = None;
    let mut last_failure = None;
    for o in &outcomes {
        status = status.combine(o.status);
        evaluations += o.used;
        failed += o.failures;
        if o.last_failure.is_some() {
            last_failure.clone_from(&o.last_failure);
        }
        if let Some((c, v)) = o.best
            && best.as_ref().is_none_or(|b| v < b.1)
        {
            best = Some((c, v));
        }
    }
    let chosen = match (best, status) {
        (Some((c, v)), _) if v.is_finite() => c,
        // Cancelled before anything finite was found: report start 0's initial point.
        (_, RunStatus::Cancelled) => outcomes[0].initial,
        _ => {
            return Err(match last_failure {
                Some(last) => OptimizerError::NoFeasibleEvaluation { failures: failed, last },
                None => OptimizerError::NoFiniteObjective { evaluations },
            });
        }
    };
    let best = evaluate_full(request, &chosen, filter)?;
    let probe =
        FormationProblem::new(request, &simulator, filter, meter, Phase::Reference, 0, Coordinates::Unit);
    let active_bounds = probe.active_bounds(decision_values(&chosen));
    let starts = outcomes
        .iter()
        .map(|o| StartSummary {
            objective: o.best.map_or(f64::INFINITY, |b| b.1),
            evaluations: o.used,
            status: o.status,
        })
        .collect();
    Ok(FormationResult {
        best,
        active_bounds,
        evaluations,
        failed_evaluations: failed,
        starts,
        status,
        reference,
    })
}

/// A given start point must be finite and inside the request's bounds (never silently clamped).
fn check_initial(request: &FormationRequest, x: [f64; 2]) -> Result<(), OptimizerError> {
    let b = &request.bounds;
    let (names, intervals) = match request.controller {
        ControllerFamily::Impedance { .. } => (["initial.omega_n", "initial.kv"], [b.omega_n, b.kv]),
        ControllerFamily::Apf { .. } => (["initial.k_att", "initial.apf_v_max"], [b.k_att, b.apf_v_max]),
    };
    for i in 0..2 {
        if !(x[i].is_finite() && intervals[i].lo <= x[i] && x[i] <= intervals[i].hi) {
            return Err(OptimizerError::InvalidSetting {
                field: names[i],
                value: x[i],
                requirement: "a start point must be finite and within the bounds",
            });
        }
    }
    Ok(())
}

/// The physical decision values of a candidate: (ω_n, K_v) or (k_att, v_max).
pub(super) fn decision_values(c: &CandidateParams) -> [f64; 2] {
    match c {
        CandidateParams::Impedance(p) => [p.omega_n(), p.kv],
        CandidateParams::Apf(p) => [p.k_att, p.v_max],
    }
}

/// Simulate a candidate with every metric and score it.
pub(super) fn evaluate_full(
    request: &FormationRequest,
    c: &CandidateParams,
    filter: Option<&FilterFactory>,
) -> Result<Evaluated, OptimizerError> {
    let mut sims = ensemble::simulators(request, metrics_config(request, controller_of(request, c), true))?;
    let (terms, mut metrics, fleet_terms) = score(request, &mut sims, c, filter)?;
    let fleets = ensemble::scores(request, &metrics, &fleet_terms);
    let metrics = metrics.swap_remove(0);
    let params = match c {
        CandidateParams::Impedance(p) => TunedParams::Impedance(ImpedanceReport::new(p)),
        CandidateParams::Apf(p) => TunedParams::Apf(*p),
    };
    Ok(Evaluated { params, metrics, terms, fleets })
}

/// Where start `index` begins: its objective (its budget share, its progress phase), its first
/// point in the solver's coordinates and that point's candidate, and its generator (the particle
/// swarm's, after the draw of the first point).
pub(super) fn start_problem<'a>(
    request: &'a FormationRequest,
    simulator: &'a [Simulator],
    filter: Option<&'a FilterFactory>,
    meter: &'a EvaluationMeter<'a>,
    (index, initial, scope): (usize, Option<[f64; 2]>, u32),
    starts: usize,
    budget: usize,
) -> Result<(FormationProblem<'a>, Vec<f64>, CandidateParams, ChaCha8Rng), OptimizerError> {
    let mut rng = ChaCha8Rng::seed_from_u64(request.seed);
    rng.set_stream(index as u64);
    let phase = Phase::Search { start: index, starts };
    let s0 = [rng.random::<f64>(), rng.random::<f64>()];
    let coordinates = match request.solver {
        SolverChoice::NelderMead { .. } => Coordinates::Sine,
        SolverChoice::ParticleSwarm { .. } => Coordinates::Unit,
    };
    let problem = FormationProblem::new(request, simulator, filter, meter, phase, budget, coordinates)
        .with_scope(scope);
    // The draw is made even when `initial` replaces it, so the particle swarm's stream is the
    // same with and without a given start point.
    let p0: Vec<f64> = match (initial, coordinates) {
        (Some(x), _) => problem.encode(x),
        (None, Coordinates::Sine) => s0.iter().map(|s| (2.0 * s - 1.0).asin()).collect(),
        (None, Coordinates::Unit) => s0.to_vec(),
    };
    let first = problem.candidate(problem.decode(&p0))?;
    Ok((problem, p0, first, rng))
}

/// Nelder–Mead's first vertices around the start point `u0`: it, and it moved by
/// [`SIMPLEX_STEP`] along each coordinate.
pub(super) fn initial_simplex(u0: &[f64]) -> Vec<Vec<f64>> {
    let mut vertices = vec![u0.to_vec()];
    for d in 0..u0.len() {
        let mut v = u0.to_vec();
        v[d] += SIMPLEX_STEP;
        vertices.push(v);
    }
    vertices
}

/// Every start of the search, each over its budget share: Nelder–Mead's starts in lock-step (their
/// points simulated together, [`lockstep`]), particle swarms side by side in parallel.
fn run_starts(
    request: &FormationRequest,
    simulator: &[Simulator],
    filter: Option<&FilterFactory>,
    meter: &EvaluationMeter<'_>,
    initial: Option<[f64; 2]>,
    scope: u32,
) -> Result<Vec<StartOutcome>, OptimizerError> {
    let shares = split_budget(request.budget.max_evaluations, request.budget.starts);
    let starts = shares.len();
    let begin = |i: usize, budget: usize| {
        let start = if i == 0 { initial } else { None };
        start_problem(request, simulator, filter, meter, (i, start, scope), starts, budget)
    };
    match request.solver {
        SolverChoice::NelderMead { sd_tolerance } => {
            let mut runs = Vec::with_capacity(starts);
            let mut initials = Vec::with_capacity(starts);
            for (i, &budget) in shares.iter().enumerate() {
                let (problem, u0, first, _) = begin(i, budget)?;
                let vertices = initial_simplex(&u0);
                // At most `budget` evaluations, and each iteration takes at least one: the cap
                // on iterations is never what ends a start.
                let simplex = Simplex::new(vertices, sd_tolerance, budget as u64 + 1);
                runs.push(SimplexStart::new(problem, simplex, 3));
                initials.push(first);
            }
            lockstep::run_starts(&mut runs, &simulator[0])?;
            Ok(runs
                .into_iter()
                .zip(initials)
                .map(|(run, initial)| {
                    let status = match (run.refused, run.simplex.ending()) {
                        (Some(Stop::Cancelled), _) => RunStatus::Cancelled,
                        (None, Some(Ending::Converged)) => RunStatus::Converged,
                        _ => RunStatus::BudgetExhausted,
                    };
                    StartOutcome::of(&run.problem, initial, status)
                })
                .collect())
        }
        SolverChoice::ParticleSwarm { particles } => shares
            .par_iter()
            .enumerate()
            .map(|(i, &budget)| {
                let (problem, _, initial, rng) = begin(i, budget)?;
                let solver =
                    ParticleSwarm::new((vec![0.0; 2], vec![1.0; 2]), particles).with_rng_generator(rng);
                let run = Executor::new(&problem, solver)
                    .configure(|s| s.max_iters(budget as u64 + 1))
                    .timer(false)
                    .run()
                    .map(|r| r.state().get_termination_reason().cloned());
                Ok(StartOutcome::of(&problem, initial, run_status(run)?))
            })
            .collect(),
    }
}

/// The paper's M, D, K with the K_v that minimises the same objective (impedance requests only).
fn reference_search(
    request: &FormationRequest,
    simulator: &[Simulator],
    filter: Option<&FilterFactory>,
    meter: &EvaluationMeter<'_>,
    scope: u32,
) -> Result<Option<ReferenceResult>, OptimizerError> {
    let budget = request.budget.reference_evaluations;
    if budget == 0 || !matches!(request.controller, ControllerFamily::Impedance { .. }) {
        return Ok(None);
    }
    let problem =
        FormationProblem::new(request, simulator, filter, meter, Phase::Reference, budget, Coordinates::Unit)
            .with_scope(scope);
    let line = KvLine { problem: &problem, base: ImpedanceParams::paper(0.0) };
    let kv = request.bounds.kv;
    let solver = BrentOpt::new(kv.lo, kv.hi).set_tolerance(f64::EPSILON.sqrt(), KV_TOLERANCE);
    let run = Executor::new(line, solver)
        .configure(|s| s.max_iters(budget as u64 + 1))
        .timer(false)
        .run()
        .map(|r| r.state().get_termination_reason().cloned());
    let status = run_status(run)?;
    let (evaluations, ..) = problem.usage();
    match problem.best() {
        Some((c, v)) if v.is_finite() => {
            Ok(Some(ReferenceResult { best: evaluate_full(request, &c, filter)?, evaluations, status }))
        }
        _ => Ok(None),
    }
}

/// Map an executor outcome onto a run status; errors other than our own stops are solver errors.
fn run_status(run: Result<Option<TerminationReason>, ArgminError>) -> Result<RunStatus, OptimizerError> {
    match run {
        Ok(Some(TerminationReason::SolverConverged)) => Ok(RunStatus::Converged),
        Ok(_) => Ok(RunStatus::BudgetExhausted),
        Err(e) => match e.downcast_ref::<Stop>() {
            Some(Stop::Cancelled) => Ok(RunStatus::Cancelled),
            Some(Stop::BudgetExhausted) => Ok(RunStatus::BudgetExhausted),
            None => match e.downcast::<OptimizerError>() {
                Ok(inner) => Err(inner),
                Err(e) => Err(solver_error(e)),
            },
        },
    }
}

fn solver_error(e: ArgminError) -> OptimizerError {
    OptimizerError::Solver { reason: format!("{e:#}") }
}
