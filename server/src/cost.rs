//! The cost model: what a call will cost — CPU time, peak memory, the size of its answer and the
//! counts that drive them — predicted from the request's parameters alone, before anything is
//! allocated or run. The server compares the prediction with its [`Limits`] (`RESOURCE_EXHAUSTED`
//! with a `google.rpc.QuotaFailure` naming the limit and the predicted value) and uses it as the
//! call's admission weight (`admission`).
//!
//! Two passes, because conversion itself allocates what some fields ask for:
//! - [`wire`]: the sizes conversion would allocate (generated leader samples, followers of a
//!   topology preset, explicit series), read off the wire message with the model's own formulas
//!   and no allocation;
//! - this module: the whole call's cost from the converted, validated domain call (steps after
//!   resampling to the control period, follower-steps, latency buffers, evaluations × runs, QP
//!   rows, response bytes).
//!
//! The constants are per-unit costs measured on this project's reference machine (one core of a
//! 2-core AMD EPYC, release build); `cost::tests` checks the memory predictions against the
//! allocations a counting allocator measures, and `benches/cost.rs` prints predicted against
//! measured run times.

pub mod wire;

mod estimate;

pub use estimate::{calibration, formation, gait, mission, placement, swarm_simulation, walk_simulation};

use std::fmt;

use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

use crate::limits::Limits;
use crate::status::capped_quota_failure;

/// What a call is predicted to cost.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Estimate {
    /// Leader samples one simulation runs on, after resampling to the control period (the largest
    /// over the call's simulations), or the longest series a call sends.
    pub leader_samples: f64,
    /// Path of the field the sample count comes from, when narrower than the call's subject
    /// (e.g. `logs[3].positions`); the `QuotaFailure` names it.
    pub samples_field: Option<String>,
    /// Followers of the largest swarm the call simulates or places.
    pub followers: f64,
    /// Path of the field the follower count comes from (e.g. `safety_filter.positions`).
    pub followers_field: Option<String>,
    /// Simulator runs (evaluations × trials, schedules and references included).
    pub runs: f64,
    /// Evaluations the call's searches may make (what `max_evaluations` limits).
    pub evaluations: f64,
    /// CPU time, s, on one core of the reference machine.
    pub cpu_s: f64,
    /// Peak memory the call holds at once, bytes.
    pub memory_bytes: f64,
    /// Encoded size of the answer, bytes.
    pub response_bytes: f64,
}

impl Estimate {
    /// The estimate of running `self` and then `other` (peak memory is the larger one).
    #[must_use]
    pub fn then(self, other: Self) -> Self {
        let (leader_samples, samples_field) = if other.leader_samples > self.leader_samples {
            (other.leader_samples, other.samples_field)
        } else {
            (self.leader_samples, self.samples_field)
        };
        let (followers, followers_field) = if other.followers > self.followers {
            (other.followers, other.followers_field)
        } else {
            (self.followers, self.followers_field)
        };
        Self {
            leader_samples,
            samples_field,
            followers,
            followers_field,
            runs: self.runs + other.runs,
            evaluations: self.evaluations + other.evaluations,
            cpu_s: self.cpu_s + other.cpu_s,
            memory_bytes: self.memory_bytes.max(other.memory_bytes),
            response_bytes: self.response_bytes + other.response_bytes,
        }
    }

    /// Checks the estimate against the server's limits, before anything runs. `subject` names
    /// the part of the request the counts come from (e.g. `swarm`), for the `QuotaFailure`.
    pub fn check(&self, limits: &Limits, subject: &str) -> Result<(), Status> {
        let samples_at = self.samples_field.as_deref().unwrap_or(subject);
        let followers_at = self.followers_field.as_deref().unwrap_or(subject);
        let checks = [
            (
                "max_trajectory_samples",
                samples_at,
                self.leader_samples,
                limits.max_trajectory_samples as f64,
                "samples (after resampling to the control period)",
            ),
            ("max_followers", followers_at, self.followers, limits.max_followers as f64, "followers"),
            ("max_evaluations", subject, self.evaluations, limits.max_evaluations as f64, "evaluations"),
            ("max_call_cpu_s", subject, self.cpu_s, limits.max_call_cpu_s, "CPU seconds"),
            (
                "max_call_memory_bytes",
                subject,
                self.memory_bytes,
                limits.max_call_memory_bytes as f64,
                "bytes of memory",
            ),
            (
                "max_message_bytes",
                subject,
                self.response_bytes,
                limits.max_message_bytes as f64,
                "response bytes",
            ),
        ];
        // A NaN prediction is refused too, never waved through.
        let violations: Vec<(String, String)> = checks
            .iter()
            .filter(|(_, _, predicted, limit, _)| predicted.is_nan() || predicted > limit)
            .map(|(name, at, predicted, limit, unit)| {
                (
                    format!("{name}: {at}"),
                    format!("predicted {} {unit}; the limit is {}", Count(*predicted), Count(*limit)),
                )
            })
            .collect();
        if violations.is_empty() {
            return Ok(());
        }
        let summary = violations.iter().map(|(s, d)| format!("{s}: {d}")).collect::<Vec<_>>().join("; ");
        let details: ErrorDetails = capped_quota_failure(&violations);
        Err(Status::with_error_details(
            Code::ResourceExhausted,
            crate::status::cap_message(&format!("the request exceeds the server's limits: {summary}")),
            details,
        ))
    }
}

/// Largest predicted memory of a call in the small-call lane, bytes.
pub const SMALL_CALL_MEMORY_BYTES: f64 = 64.0 * 1024.0 * 1024.0;

/// A predicted count, printed whole when it is one, else in scientific notation.
struct Count(f64);

impl fmt::Display for Count {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if !v.is_finite() {
            write!(f, "{v}")
        } else if v.abs() < 1e12 && v.fract() == 0.0 {
            write!(f, "{v:.0}")
        } else if v.abs() < 1e6 {
            write!(f, "{v:.3}")
        } else {
            write!(f, "{v:.3e}")
        }
    }
}

#[cfg(test)]
mod tests;
