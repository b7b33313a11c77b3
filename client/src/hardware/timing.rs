//! Fixed-rate scheduling on absolute deadlines and jitter statistics.
//!
//! Deadline k is `t0 + k·period`, computed from k rather than accumulated, so a long run does
//! not drift; a late tick is late, the next one is still on the grid.

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// One periodic activity on absolute deadlines.
#[derive(Debug, Clone, Copy)]
pub struct FixedRate {
    t0: Instant,
    period: Duration,
    k: u64,
}

impl FixedRate {
    /// First deadline at `t0`.
    pub fn new(t0: Instant, period: Duration) -> Self {
        Self { t0, period, k: 0 }
    }

    /// The next deadline.
    pub fn deadline(&self) -> Instant {
        self.t0
            + Duration::from_nanos(
                u64::try_from(self.period.as_nanos() * u128::from(self.k)).unwrap_or(u64::MAX),
            )
    }

    /// Index of the next deadline.
    pub fn index(&self) -> u64 {
        self.k
    }

    /// If the next deadline has passed at `now`, consume it and return its index and how late
    /// `now` is. Deadlines missed by more than one period are skipped (a slow bus must not cause
    /// a burst of catch-up commands).
    pub fn poll(&mut self, now: Instant) -> Option<(u64, Duration)> {
        let deadline = self.deadline();
        if now < deadline {
            return None;
        }
        let k = self.k;
        let late = now - deadline;
        let period_ns = self.period.as_nanos().max(1);
        let skip = (late.as_nanos() / period_ns) as u64;
        self.k += 1 + skip;
        Some((k, late))
    }
}

/// Sleep until `deadline` (no-op if it has passed).
pub fn sleep_until(deadline: Instant) {
    let now = Instant::now();
    if deadline > now {
        std::thread::sleep(deadline - now);
    }
}

/// Lateness samples of a loop, s; pre-allocated so recording never allocates.
#[derive(Debug, Clone)]
pub struct JitterRecorder {
    samples: Vec<f64>,
}

/// Summary of a loop's lateness against its absolute deadlines, s.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct JitterStats {
    pub samples: usize,
    pub p50_s: f64,
    pub p99_s: f64,
    pub max_s: f64,
}

impl JitterRecorder {
    pub fn with_capacity(n: usize) -> Self {
        Self { samples: Vec::with_capacity(n) }
    }

    /// Record one lateness; past the reserved capacity samples are still kept (growing).
    pub fn record(&mut self, late: Duration) {
        self.samples.push(late.as_secs_f64());
    }

    /// Nearest-rank percentiles of the samples.
    pub fn stats(&self) -> JitterStats {
        if self.samples.is_empty() {
            return JitterStats::default();
        }
        let mut s = self.samples.clone();
        s.sort_by(f64::total_cmp);
        let rank = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        JitterStats { samples: s.len(), p50_s: rank(0.50), p99_s: rank(0.99), max_s: s[s.len() - 1] }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_are_absolute_and_late_ticks_skip() {
        let t0 = Instant::now();
        let p = Duration::from_millis(10);
        let mut r = FixedRate::new(t0, p);
        assert_eq!(r.poll(t0), Some((0, Duration::ZERO)));
        assert_eq!(r.poll(t0 + Duration::from_millis(5)), None);
        // 3 ms late for tick 1: tick 2 stays at t0 + 20 ms, no drift.
        assert_eq!(r.poll(t0 + Duration::from_millis(13)), Some((1, Duration::from_millis(3))));
        assert_eq!(r.deadline(), t0 + Duration::from_millis(20));
        // 25 ms late for tick 2: ticks 3 and 4 are skipped.
        assert_eq!(r.poll(t0 + Duration::from_millis(45)), Some((2, Duration::from_millis(25))));
        assert_eq!(r.deadline(), t0 + Duration::from_millis(50));
        // After a million ticks the deadline is exactly t0 + k·period.
        let mut r = FixedRate::new(t0, Duration::from_micros(333));
        for k in 0..1_000_000u64 {
            let d = r.deadline();
            assert_eq!(r.poll(d).map(|x| x.0), Some(k));
        }
        assert_eq!(r.deadline(), t0 + Duration::from_micros(333) * 1_000_000);
    }

    #[test]
    fn percentiles() {
        let mut j = JitterRecorder::with_capacity(100);
        for ms in 1..=100u64 {
            j.record(Duration::from_millis(ms));
        }
        let s = j.stats();
        assert_eq!(s.samples, 100);
        assert!(
            (s.p50_s - 0.050).abs() < 1e-12
                && (s.p99_s - 0.099).abs() < 1e-12
                && (s.max_s - 0.1).abs() < 1e-12
        );
        assert_eq!(JitterRecorder::with_capacity(0).stats(), JitterStats::default());
    }
}
