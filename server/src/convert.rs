//! Conversion between the wire types and the domain: for now the parts that need no domain
//! crate (run bookkeeping); request → model and result → response conversions join them when the
//! model and optimizer APIs land.

use std::time::Duration;

use swarmgear_proto::v1::{RunInfo, Termination};

/// The server's version, reported in every result's `RunInfo`.
pub const SOFTWARE_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The `RunInfo` of a finished computation.
pub fn run_info(evaluations: u64, converged: bool, seed: u64, elapsed: Duration) -> RunInfo {
    let termination = if converged { Termination::Converged } else { Termination::BudgetExhausted };
    RunInfo {
        evaluations,
        termination: termination as i32,
        seed,
        software_version: SOFTWARE_VERSION.to_owned(),
        elapsed_s: elapsed.as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_info_reports_termination_and_version() {
        let info = run_info(200, false, 7, Duration::from_millis(1500));
        assert_eq!(info.termination(), Termination::BudgetExhausted);
        assert_eq!(info.software_version, env!("CARGO_PKG_VERSION"));
        assert!((info.elapsed_s - 1.5).abs() < 1e-12);
        assert_eq!(run_info(3, true, 0, Duration::ZERO).termination(), Termination::Converged);
    }
}
