//! Server resource limits: how large a request may be and how much work it may ask for.

use std::fmt;

/// Limits the server enforces before any computation starts. A request whose *predicted* cost
/// (`crate::cost`) goes past one of them gets `RESOURCE_EXHAUSTED` with a
/// `google.rpc.QuotaFailure` naming the limit and the predicted value.
///
/// Plain data: every field is set from a flag or environment variable in the binary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest encoded request or response message, bytes; a call whose predicted answer is
    /// larger is refused before it runs. Default 16 MiB.
    pub max_message_bytes: usize,
    /// Most leader samples one simulation runs on, explicit, generated or after resampling to the
    /// control period. Default 200 000 (83 min at 25 ms).
    pub max_trajectory_samples: usize,
    /// Most followers in one swarm, placement problem or sweep candidate. Default 100.
    pub max_followers: usize,
    /// Most calls outside the small lane (tunings, long simulations) running at once. Default 4.
    pub max_concurrent_jobs: usize,
    /// Most such calls waiting for a slot; one more is refused at once. Default 16.
    pub max_queued_jobs: usize,
    /// Most small calls running at once (predicted ≤ `small_call_cpu_s`). Default 64.
    pub max_small_calls: usize,
    /// Predicted CPU time up to which a call is small, s. Default 0.05.
    pub small_call_cpu_s: f64,
    /// Most simulator evaluations one call's searches may make. Default 100 000.
    pub max_evaluations: u64,
    /// Most predicted CPU time of one call, s (one core of the reference machine). Default 3600.
    pub max_call_cpu_s: f64,
    /// Most predicted memory of one call, bytes. Default 1 GiB.
    pub max_call_memory_bytes: u64,
    /// Predicted memory of all admitted calls together, bytes. Default 4 GiB.
    pub max_total_memory_bytes: u64,
}

/// A [`Limits`] value that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimitsError {
    /// A limit is zero, which would reject every request.
    #[error("limit {name} must be at least 1, got 0")]
    Zero {
        /// The field's name.
        name: &'static str,
    },
    /// A time or fraction limit that is not a finite positive number.
    #[error("limit {name} must be finite and > 0, got {}", swarmgear_model::shown::shown(.value))]
    NotPositive {
        /// The field's name.
        name: &'static str,
        /// The configured value.
        value: f64,
    },
    /// One call may use more memory than all calls together.
    #[error("max_call_memory_bytes {call} is above max_total_memory_bytes {total}")]
    CallAboveTotal {
        /// The per-call limit, bytes.
        call: u64,
        /// The total budget, bytes.
        total: u64,
    },
    /// The message limit is below what any useful request needs.
    #[error("max_message_bytes {got} is below the minimum of {min} bytes")]
    MessageTooSmall {
        /// The configured value, bytes.
        got: usize,
        /// The smallest accepted value, bytes.
        min: usize,
    },
}

impl Limits {
    /// The smallest accepted `max_message_bytes`: room for a typical small request.
    pub const MIN_MESSAGE_BYTES: usize = 4 * 1024;

    /// Checks that every limit admits at least some requests.
    pub fn validate(&self) -> Result<(), LimitsError> {
        let counts = [
            ("max_trajectory_samples", self.max_trajectory_samples as u64),
            ("max_followers", self.max_followers as u64),
            ("max_concurrent_jobs", self.max_concurrent_jobs as u64),
            ("max_small_calls", self.max_small_calls as u64),
            ("max_evaluations", self.max_evaluations),
            ("max_call_memory_bytes", self.max_call_memory_bytes),
            ("max_total_memory_bytes", self.max_total_memory_bytes),
        ];
        if let Some((name, _)) = counts.iter().find(|(_, v)| *v == 0) {
            return Err(LimitsError::Zero { name });
        }
        for (name, value) in
            [("small_call_cpu_s", self.small_call_cpu_s), ("max_call_cpu_s", self.max_call_cpu_s)]
        {
            if !(value.is_finite() && value > 0.0) {
                return Err(LimitsError::NotPositive { name, value });
            }
        }
        if self.max_call_memory_bytes > self.max_total_memory_bytes {
            return Err(LimitsError::CallAboveTotal {
                call: self.max_call_memory_bytes,
                total: self.max_total_memory_bytes,
            });
        }
        if self.max_message_bytes < Self::MIN_MESSAGE_BYTES {
            return Err(LimitsError::MessageTooSmall {
                got: self.max_message_bytes,
                min: Self::MIN_MESSAGE_BYTES,
            });
        }
        Ok(())
    }
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_message_bytes: 16 * 1024 * 1024,
            max_trajectory_samples: 200_000,
            max_followers: 100,
            max_concurrent_jobs: 4,
            max_queued_jobs: 16,
            max_small_calls: 64,
            small_call_cpu_s: 0.05,
            max_evaluations: 100_000,
            max_call_cpu_s: 3600.0,
            max_call_memory_bytes: 1 << 30,
            max_total_memory_bytes: 4 << 30,
        }
    }
}

impl fmt::Display for Limits {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "message {} B, {} samples, {} followers, {} jobs (+{} queued), {} small calls (≤ {} s), \
             {} evaluations, {} CPU s and {} B per call, {} B in all",
            self.max_message_bytes,
            self.max_trajectory_samples,
            self.max_followers,
            self.max_concurrent_jobs,
            self.max_queued_jobs,
            self.max_small_calls,
            self.small_call_cpu_s,
            self.max_evaluations,
            self.max_call_cpu_s,
            self.max_call_memory_bytes,
            self.max_total_memory_bytes
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        assert_eq!(Limits::default().validate(), Ok(()));
    }

    #[test]
    fn zero_limits_are_rejected_by_name() {
        let limits = Limits { max_concurrent_jobs: 0, ..Limits::default() };
        assert_eq!(limits.validate(), Err(LimitsError::Zero { name: "max_concurrent_jobs" }));
        let limits = Limits { max_evaluations: 0, ..Limits::default() };
        assert_eq!(limits.validate(), Err(LimitsError::Zero { name: "max_evaluations" }));
    }

    #[test]
    fn tiny_message_limit_is_rejected() {
        let limits = Limits { max_message_bytes: 100, ..Limits::default() };
        assert_eq!(limits.validate(), Err(LimitsError::MessageTooSmall { got: 100, min: 4096 }));
    }
}
