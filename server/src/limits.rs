//! Server resource limits: how large a request may be and how much work it may ask for.

use std::fmt;

/// Limits the server enforces before any computation starts; a request past one of them gets
/// `RESOURCE_EXHAUSTED` (with a `google.rpc.QuotaFailure` naming the limit).
///
/// Plain data: every field is set from a flag or environment variable in the binary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest encoded request or response message, bytes. Default 16 MiB (a 200 000-sample
    /// trajectory is about 9 MiB on the wire).
    pub max_message_bytes: usize,
    /// Most leader trajectory samples, explicit or generated. Default 200 000 (83 min at 25 ms).
    pub max_trajectory_samples: usize,
    /// Most followers in one swarm, placement problem or sweep candidate. Default 100.
    pub max_followers: usize,
    /// Most tuning jobs (the Tune* and CalibrateDrones calls) running at once. Default 4.
    pub max_concurrent_jobs: usize,
    /// Most simulator evaluations one tuning may request. Default 100 000.
    pub max_evaluations: u64,
}

/// A [`Limits`] value that cannot work.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LimitsError {
    /// A limit is zero, which would reject every request.
    #[error("limit {name} must be at least 1, got 0")]
    Zero {
        /// The field's name.
        name: &'static str,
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
            ("max_evaluations", self.max_evaluations),
        ];
        if let Some((name, _)) = counts.iter().find(|(_, v)| *v == 0) {
            return Err(LimitsError::Zero { name });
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
            max_evaluations: 100_000,
        }
    }
}

impl fmt::Display for Limits {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "message {} B, {} samples, {} followers, {} jobs, {} evaluations",
            self.max_message_bytes,
            self.max_trajectory_samples,
            self.max_followers,
            self.max_concurrent_jobs,
            self.max_evaluations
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
