//! A cancellation flag the simulators check inside their step loops, so a long run stops within
//! a few hundred steps of being asked, not only between runs. Pure: a shared atomic flag, set by
//! whoever holds a clone (a server's call, a CLI's Ctrl-C handler); no IO, no async.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A cheaply clonable cancellation flag: every clone sees the same flag.
#[derive(Debug, Clone, Default)]
pub struct CancelToken(Arc<AtomicBool>);

/// Steps between two checks of the flag in a simulator loop (a power of two; a check costs one
/// relaxed load, so the hot loops pay nothing measurable).
pub const CHECK_EVERY_STEPS: usize = 256;

impl CancelToken {
    /// A token that is not cancelled.
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask every holder of a clone to stop at its next check.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether [`CancelToken::cancel`] was called on any clone.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Whether a loop at step `k` should stop: checks the flag every [`CHECK_EVERY_STEPS`] steps.
    #[inline]
    pub fn stop_at(token: Option<&Self>, k: usize) -> bool {
        k.is_multiple_of(CHECK_EVERY_STEPS) && token.is_some_and(Self::is_cancelled)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clones_share_the_flag_and_checks_are_spaced() {
        let a = CancelToken::new();
        let b = a.clone();
        assert!(!CancelToken::stop_at(Some(&b), 0));
        a.cancel();
        assert!(b.is_cancelled());
        assert!(CancelToken::stop_at(Some(&b), 0));
        assert!(!CancelToken::stop_at(Some(&b), 1), "checked only every {CHECK_EVERY_STEPS} steps");
        assert!(CancelToken::stop_at(Some(&b), CHECK_EVERY_STEPS));
        assert!(!CancelToken::stop_at(None, 0));
    }
}
