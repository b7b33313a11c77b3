//! Nelder–Mead starts in lock-step: every round, each running start's simplex says which points it
//! wants evaluated next ([`Simplex::asks`]: its initial vertices, a reflected, expanded or
//! contracted point, or a shrink's vertices), and the points of all starts are simulated together
//! — in SIMD lanes across candidates when the problem allows it (`Simulator::run_metrics_batch`),
//! one share of the round per thread — before each simplex is told its costs.
//!
//! Each start keeps its own [`FormationProblem`]: its budget share, journal scope, best, failures
//! and progress phase are those it has when run on its own, and a candidate's value is the same
//! bits in lanes as alone, so every start takes exactly the steps it takes alone (and that argmin's
//! `NelderMead` takes, [`super::simplex`]). When the problem does not fit the lanes (a command
//! filter in the loop, APF candidates, an ensemble — whose fleets take the lanes themselves) the
//! round's starts are evaluated side by side in parallel, each one candidate at a time.

use rayon::prelude::*;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Simulator, SwarmError, SwarmMetrics};

use super::CandidateParams;
use super::problem::{FormationProblem, Stop, run_lanes};
use super::simplex::Simplex;
use crate::error::OptimizerError;

/// One Nelder–Mead start: its objective and its simplex.
pub(super) struct SimplexStart<'a> {
    pub problem: FormationProblem<'a>,
    pub simplex: Simplex,
    /// Points asked so far: the first `grace` score a refused or invalid evaluation as +∞ (the
    /// initial simplex's, as argmin's `NelderMead` unwraps them) rather than ending the start.
    asked: usize,
    grace: usize,
    /// The refusal that ended the start, if one did (otherwise it ends with its simplex).
    pub refused: Option<Stop>,
}

impl<'a> SimplexStart<'a> {
    /// A start of `problem` from `simplex`, whose first `grace` points never end it.
    pub(super) fn new(problem: FormationProblem<'a>, simplex: Simplex, grace: usize) -> Self {
        Self { problem, simplex, asked: 0, grace, refused: None }
    }
}

/// Run every start to its end, rounds in lock-step; `lane_simulator` is a simulator of the
/// request's scenario (copied once per thread for the rounds' shares). Errs only when a point cannot be made into a
/// candidate past the grace (the error a start alone returns).
pub(super) fn run_starts(
    starts: &mut [SimplexStart<'_>],
    lane_simulator: &Simulator,
) -> Result<(), OptimizerError> {
    let mut simulators = vec![lane_simulator.clone()];
    loop {
        let mut round: Vec<(usize, Vec<Option<CandidateParams>>)> = Vec::new();
        for (i, start) in starts.iter_mut().enumerate() {
            if start.refused.is_some() || start.simplex.ending().is_some() {
                continue;
            }
            let mut slots = Vec::with_capacity(start.simplex.asks().len());
            for (k, p) in start.simplex.asks().iter().enumerate() {
                match start.problem.candidate(start.problem.decode(p)) {
                    Ok(c) => slots.push(Some(c)),
                    // Within the grace an invalid point scores +∞, as a refused one does.
                    Err(_) if start.asked + k < start.grace => slots.push(None),
                    Err(e) => return Err(e),
                }
            }
            round.push((i, slots));
        }
        if round.is_empty() {
            return Ok(());
        }
        let candidates: Vec<Vec<CandidateParams>> =
            round.iter().map(|(_, slots)| slots.iter().flatten().copied().collect()).collect();
        let outcomes = evaluate_round(starts, &round, &candidates, &mut simulators);
        for ((i, slots), (values, stop)) in round.into_iter().zip(outcomes) {
            let start = &mut starts[i];
            let mut values = values.into_iter();
            let mut costs = Vec::with_capacity(slots.len());
            for (k, slot) in slots.iter().enumerate() {
                let value = match slot {
                    None => Some(f64::INFINITY),
                    Some(_) => values.next(),
                };
                match (value, stop) {
                    (Some(v), _) => costs.push(v),
                    // Refused: within the grace it scores +∞ (and so does every later point, as
                    // the refusal stands); past it the start ends here.
                    (None, _) if start.asked + k < start.grace => costs.push(f64::INFINITY),
                    (None, Some(stop)) => {
                        start.refused = Some(stop);
                        break;
                    }
                    (None, None) => unreachable!("a candidate without a value was refused"),
                }
            }
            start.asked += slots.len();
            if start.refused.is_none() {
                start.simplex.tell(&costs);
            }
        }
    }
}

/// The values (and refusal) of each start's candidates this round, in `round`'s order.
fn evaluate_round(
    starts: &[SimplexStart<'_>],
    round: &[(usize, Vec<Option<CandidateParams>>)],
    candidates: &[Vec<CandidateParams>],
    simulators: &mut Vec<Simulator>,
) -> Vec<(Vec<f64>, Option<Stop>)> {
    let lanes = round.iter().zip(candidates).all(|((i, _), cs)| starts[*i].problem.fits_lanes(cs));
    if !lanes {
        return round
            .par_iter()
            .zip(candidates)
            .map(|((i, _), cs)| starts[*i].problem.evaluate_each(cs))
            .collect();
    }
    let admissions: Vec<_> =
        round.iter().zip(candidates).map(|((i, _), cs)| starts[*i].problem.admit(cs)).collect();
    let to_run: Vec<ImpedanceParams> = admissions.iter().flat_map(|a| a.to_run()).collect();
    let mut runs = run_spread(&to_run, simulators).into_iter();
    round
        .iter()
        .zip(admissions)
        .map(|((i, _), admission)| starts[*i].problem.settle_admitted(admission, &mut runs))
        .collect()
}

/// Simulate `params` spread over the threads: one contiguous share per thread, each on its own
/// simulator ([`run_lanes`]: in lanes, eight per chunk, where a chunk pays).
fn run_spread(
    params: &[ImpedanceParams],
    simulators: &mut Vec<Simulator>,
) -> Vec<Result<SwarmMetrics, SwarmError>> {
    if params.is_empty() {
        return Vec::new();
    }
    let share = params.len().div_ceil(rayon::current_num_threads());
    let shares = params.len().div_ceil(share);
    while simulators.len() < shares {
        simulators.push(simulators[0].clone());
    }
    let per_share: Vec<Vec<Result<SwarmMetrics, SwarmError>>> = params
        .par_chunks(share)
        .zip(simulators.par_iter_mut())
        .map(|(part, sim)| run_lanes(sim, part))
        .collect();
    per_share.into_iter().flatten().collect()
}
