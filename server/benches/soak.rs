//! Overload and soak benchmark (not a test): 16–64 concurrent clients on loopback against the
//! in-process server for `SOAK_SECONDS` (default 600), mixing valid, invalid, oversized,
//! cancelled and deadline-bound calls; prints calls, answers by code, lost and UNAVAILABLE calls
//! (both must be 0), RSS after warm-up (must stay within 10 %), and the p50/p99 of a small
//! paper-square Simulate idle and under the load. Exits non-zero when an invariant fails.
//!
//! `cargo bench -p swarmgear-server --bench soak`; `SOAK_CLIENTS` (default 32, clamped to
//! 16..=64), `SOAK_WARM_UP_SECONDS` (default a third of the run).

#[path = "../soak/soak.rs"]
mod soak;

use std::time::Duration;

fn setting(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn main() -> anyhow::Result<()> {
    if std::env::args().any(|a| a == "--list") {
        return Ok(());
    }
    let seconds = setting("SOAK_SECONDS", 600);
    let settings = soak::Settings {
        clients: setting("SOAK_CLIENTS", 32).clamp(16, 64) as usize,
        duration: Duration::from_secs(seconds),
        warm_up: Duration::from_secs(setting("SOAK_WARM_UP_SECONDS", seconds / 3)),
    };
    let report = tokio::runtime::Runtime::new()?.block_on(soak::run(settings))?;
    print!("{}", soak::summary(&report, &settings));
    let flat = report.rss_after_warm_up(settings.warm_up).is_some_and(|w| w.flat_within(0.10, 0));
    if !report.lost.is_empty() || report.unavailable > 0 || !flat {
        anyhow::bail!("soak invariant failed (lost {}, RSS flat {flat})", report.lost.len());
    }
    Ok(())
}
