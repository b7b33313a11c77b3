//! The optimizer crate's error type for tuning requests: bad input is a typed error carrying the
//! offending values; infeasible, cancelled and not-converged runs are statuses, not errors.

use swarmgear_model::swarm::SwarmError;

/// Why a tuning request could not be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimizerError {
    /// A bound interval is not finite, empty (lo ≥ hi) or outside the variable's domain.
    #[error("bounds of {variable} are invalid: [{lo}, {hi}] ({requirement})")]
    InvalidBounds { variable: &'static str, lo: f64, hi: f64, requirement: &'static str },
    /// A scalar setting (weight, limit fraction, gauge mass, tolerance, ...) is out of range.
    #[error("{field} = {} is invalid ({requirement})", swarmgear_model::shown::shown(.value))]
    InvalidSetting { field: &'static str, value: f64, requirement: &'static str },
    /// A budget or count is zero or too small to run the solver.
    #[error("budget {field} = {value} is too small (needs at least {minimum})")]
    EmptyBudget { field: &'static str, value: usize, minimum: usize },
    /// A sweep was given no candidates.
    #[error("a sweep needs at least one candidate")]
    NoCandidates,
    /// The scenario does not build a valid swarm simulation.
    #[error("invalid scenario: {0}")]
    Scenario(#[from] SwarmError),
    /// Every evaluation of a run failed in the simulator (e.g. the command filter was infeasible
    /// at every parameter set tried); `last` is the last failure.
    #[error("all {failures} evaluations failed; last: {last}")]
    NoFeasibleEvaluation { failures: usize, last: SwarmError },
    /// Every evaluation ran but scored +∞: a metric overflowed (setpoints or their rates past
    /// double precision), which only the request's fixed parts or bounds can cause — a virtual
    /// mass of 1e-300 kg makes K_v/M overflow at every candidate. Not an internal error: the
    /// request cannot be tuned as given.
    #[error(
        "all {evaluations} evaluations scored +∞ (a metric overflowed double precision at every candidate): \
         check the controller's fixed parts and the bounds, e.g. a virtual mass far from 1 kg"
    )]
    NoFiniteObjective { evaluations: usize },
    /// The solver library reported an internal error (not a bad input).
    #[error("solver error: {reason}")]
    Solver { reason: String },
}
