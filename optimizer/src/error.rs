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
    /// The solver library reported an internal error (not a bad input).
    #[error("solver error: {reason}")]
    Solver { reason: String },
}
