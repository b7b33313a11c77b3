//! The multi-start Nelder–Mead driver of the gait tuner: one argmin run per start (in parallel),
//! each with its own share of the evaluation budget, the best *feasible* evaluation tracked outside
//! argmin, results reduced in start order.

use std::sync::Mutex;

use argmin::core::{
    CostFunction, Error, Executor, IterState, KV, Problem, Solver, State, TerminationReason,
    TerminationStatus,
};
use argmin::solver::neldermead::NelderMead;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use swarmgear_model::gait::GaitType;

use super::fidelity::{self, WalkerFidelity};
use super::problem::{DIM, Space, evaluate, mix};
use super::{GaitEvaluation, GaitTuningRequest, GaitTuningResult, GaitTypeResult};
use crate::run_control::{EvaluationMeter, Phase, RunControl, RunStatus};

/// Why a start stopped before argmin decided to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stop {
    Cancelled,
    Budget,
}

#[derive(Debug, Default)]
struct StartState {
    evaluations: usize,
    infeasible: usize,
    best: Option<GaitEvaluation>,
    /// Every feasible evaluation, in evaluation order (the pool the physics walker re-ranks).
    feasible: Vec<GaitEvaluation>,
    stop: Option<Stop>,
}

/// One start's cost function: borrows the request, the space and its state.
struct StartProblem<'a> {
    request: &'a GaitTuningRequest,
    space: &'a Space,
    meter: &'a EvaluationMeter<'a>,
    phase: Phase,
    budget: usize,
    keep_feasible: bool,
    state: &'a Mutex<StartState>,
}

impl CostFunction for StartProblem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, x: &Vec<f64>) -> Result<f64, Error> {
        // argmin's Nelder–Mead unwraps cost errors during its initial simplex, so a stop is not an
        // error: the start is flagged, [`Guarded`] ends the run after this iteration, and the
        // placeholder cost below (worse than any evaluation) is never recorded.
        const STOPPED: f64 = 10.0 * super::INFEASIBLE_COST;
        let Ok(mut st) = self.state.lock() else {
            return Ok(STOPPED);
        };
        if st.stop.is_some() {
            return Ok(STOPPED);
        }
        if self.meter.is_cancelled() {
            st.stop = Some(Stop::Cancelled);
            return Ok(STOPPED);
        }
        if st.evaluations >= self.budget {
            st.stop = Some(Stop::Budget);
            return Ok(STOPPED);
        }
        drop(st);
        let ev = evaluate(self.request, &self.space.to_params(x));
        let cost = ev.cost;
        let feasible = ev.infeasible.is_none();
        if let Ok(mut st) = self.state.lock() {
            st.evaluations += 1;
            if !feasible {
                st.infeasible += 1;
            } else {
                if self.keep_feasible {
                    st.feasible.push(ev.clone());
                }
                if st.best.as_ref().is_none_or(|b| ev.cost < b.cost) {
                    st.best = Some(ev);
                }
            }
        }
        // The best objective reported is the best feasible one (∞ before the first).
        self.meter.finish(if feasible { cost } else { f64::INFINITY }, self.phase);
        Ok(cost)
    }
}

type NmState = IterState<Vec<f64>, (), (), (), (), f64>;

/// Nelder–Mead that also terminates once its start is flagged (cancelled or out of budget).
struct Guarded<'a> {
    inner: NelderMead<Vec<f64>, f64>,
    state: &'a Mutex<StartState>,
}

impl<'a> Solver<StartProblem<'a>, NmState> for Guarded<'a> {
    fn name(&self) -> &str {
        "Nelder-Mead (guarded)"
    }

    fn init(
        &mut self,
        problem: &mut Problem<StartProblem<'a>>,
        state: NmState,
    ) -> Result<(NmState, Option<KV>), Error> {
        self.inner.init(problem, state)
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<StartProblem<'a>>,
        state: NmState,
    ) -> Result<(NmState, Option<KV>), Error> {
        self.inner.next_iter(problem, state)
    }

    fn terminate(&mut self, state: &NmState) -> TerminationStatus {
        if self.state.lock().map(|s| s.stop.is_some()).unwrap_or(true) {
            return TerminationStatus::Terminated(TerminationReason::SolverExit("stopped".into()));
        }
        Solver::<StartProblem<'a>, NmState>::terminate(&mut self.inner, state)
    }
}

/// Run every gait type of a validated request.
pub(super) fn run(request: &GaitTuningRequest, control: RunControl<'_>) -> GaitTuningResult {
    let meter = EvaluationMeter::new(control);
    let paper = request.paper_best_params();
    let paper_best = evaluate(request, &paper);
    let paper_cost = if paper_best.infeasible.is_none() { paper_best.cost } else { f64::INFINITY };
    meter.finish(paper_cost, Phase::Reference);
    let type2_space = Space::new(request, GaitType::Type2);
    let paper_best_in_bounds = type2_space.contains(&paper);

    let mut per_gait = Vec::with_capacity(request.gaits.len());
    let mut pool = Vec::new();
    for &gait in &request.gaits {
        let (result, feasible) = tune_type(request, gait, &meter);
        per_gait.push(result);
        pool.extend(feasible);
    }
    let k = request.fidelity.rerank_top_k;
    let multi_fidelity =
        (k > 0 && request.fidelity.inner == WalkerFidelity::Kinematic && !meter.is_cancelled())
            .then(|| fidelity::rerank(request, &pool, k));
    let best = per_gait
        .iter()
        .filter_map(|r| r.best.as_ref())
        .fold(None::<&GaitEvaluation>, |acc, e| match acc {
            Some(a) if a.cost <= e.cost => Some(a),
            _ => Some(e),
        })
        .cloned();
    let status = if per_gait.iter().any(|r| r.status == RunStatus::Cancelled) {
        RunStatus::Cancelled
    } else if per_gait.iter().any(|r| r.status == RunStatus::BudgetExhausted) {
        RunStatus::BudgetExhausted
    } else {
        RunStatus::Converged
    };
    GaitTuningResult {
        best,
        per_gait,
        paper_best,
        paper_best_in_bounds,
        evaluations: meter.evaluations(),
        status,
        seed: request.seed,
        multi_fidelity,
    }
}

/// Tune one gait type; also the feasible evaluations of all its starts, in start order, when a
/// re-ranking will need them.
fn tune_type(
    request: &GaitTuningRequest,
    gait: GaitType,
    meter: &EvaluationMeter<'_>,
) -> (GaitTypeResult, Vec<GaitEvaluation>) {
    let keep_feasible = request.fidelity.rerank_top_k > 0;
    let space = Space::new(request, gait);
    let phase = Phase::Gait { gait };
    let budget = &request.budget;
    let per_start = budget.max_evaluations / budget.starts;
    let starts = start_points(request, &space);
    let outcomes: Vec<(StartState, RunStatus)> = starts
        .into_par_iter()
        .map(|x0| {
            let state = Mutex::new(StartState::default());
            let problem = StartProblem {
                request,
                space: &space,
                meter,
                phase,
                budget: per_start,
                keep_feasible,
                state: &state,
            };
            let status = run_start(problem, &state, x0, budget.initial_step, budget.sd_tolerance, per_start);
            let mut st = state.into_inner().unwrap_or_default();
            let status = match st.stop.take() {
                Some(Stop::Cancelled) => RunStatus::Cancelled,
                Some(Stop::Budget) => RunStatus::BudgetExhausted,
                None => status,
            };
            (st, status)
        })
        .collect();
    let mut result = GaitTypeResult {
        gait,
        best: None,
        active_bounds: Default::default(),
        evaluations: 0,
        infeasible_evaluations: 0,
        status: RunStatus::Converged,
    };
    let mut feasible = Vec::new();
    for (mut st, status) in outcomes {
        feasible.append(&mut st.feasible);
        result.evaluations += st.evaluations;
        result.infeasible_evaluations += st.infeasible;
        if let Some(b) = st.best
            && result.best.as_ref().is_none_or(|r| b.cost < r.cost)
        {
            result.best = Some(b);
        }
        result.status = match (result.status, status) {
            (RunStatus::Cancelled, _) | (_, RunStatus::Cancelled) => RunStatus::Cancelled,
            (RunStatus::BudgetExhausted, _) | (_, RunStatus::BudgetExhausted) => RunStatus::BudgetExhausted,
            _ => RunStatus::Converged,
        };
    }
    if let Some(b) = &result.best {
        result.active_bounds = space.active_bounds(&b.params);
    }
    (result, feasible)
}

/// Run argmin's Nelder–Mead from `x0`; the status argmin reached on its own.
fn run_start<'a>(
    problem: StartProblem<'a>,
    state: &'a Mutex<StartState>,
    x0: Vec<f64>,
    step: f64,
    tol: f64,
    budget: usize,
) -> RunStatus {
    let mut simplex = Vec::with_capacity(DIM + 1);
    simplex.push(x0.clone());
    for i in 0..DIM {
        let mut v = x0.clone();
        // Step towards the box centre (x = 0) so no vertex starts pinned against a bound.
        v[i] += if x0[i] > 0.0 { -step } else { step };
        simplex.push(v);
    }
    let Ok(inner) = NelderMead::new(simplex).with_sd_tolerance(tol) else {
        return RunStatus::Converged;
    };
    let solver = Guarded { inner, state };
    match Executor::new(problem, solver).configure(|s| s.max_iters(budget as u64)).run() {
        Ok(res) => match res.state().get_termination_status() {
            TerminationStatus::Terminated(TerminationReason::SolverConverged) => RunStatus::Converged,
            _ => RunStatus::BudgetExhausted,
        },
        // Not produced by this cost function; treat as a start that did not finish.
        Err(_) => RunStatus::BudgetExhausted,
    }
}

/// Start 0: the paper's best for type 2 (when inside the box; else its projection), the base gait
/// at the paper's speed and period for type 1. Further starts: seeded uniform in the middle 70 %
/// of the box.
fn start_points(request: &GaitTuningRequest, space: &Space) -> Vec<Vec<f64>> {
    let first = match space.gait {
        GaitType::Type2 => request.paper_best_params(),
        GaitType::Type1 => super::GaitParams {
            beta_init_rad: 45f64.to_radians(),
            servo_speed_rad_s: 45f64.to_radians(),
            command_period_s: 0.025,
            ..request.base_type1
        },
    };
    let mut u0 = space.unit(&first);
    for u in &mut u0 {
        *u = u.clamp(0.02, 0.98);
    }
    let gait_index = match space.gait {
        GaitType::Type1 => 1,
        GaitType::Type2 => 2,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(mix(request.seed, 1000 + gait_index));
    let mut out = vec![space.internal_from_unit(&u0)];
    for _ in 1..request.budget.starts {
        let mut u = [0.0; DIM];
        for ui in &mut u {
            *ui = rng.random_range(0.15..0.85);
        }
        out.push(space.internal_from_unit(&u));
    }
    out
}
