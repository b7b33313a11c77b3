//! The CI-sized soak: the bench's run (`soak/soak.rs`) for 30 s (`SOAK_TEST_SECONDS`) with 16
//! clients, asserting its invariants: every call answered (0 lost, 0 UNAVAILABLE) and RSS flat
//! after the first half of the run (warm-up: allocator arenas and tokio's blocking threads grow
//! to the load's concurrency): the RSS floor of the last quarter at most 10 % + 8 MiB above the
//! floor of the third quarter (`soak::RssWindows` says why floors, not peaks). The 8 MiB are
//! slack: in the 30 s debug runs on a loaded two-core machine the floor moved by up to 8 MiB of
//! 40–50 MiB while the peaks stayed within 3 %; whether that is allocator warm-up or growth is for
//! the 10-minute bench (which asserts the plain 10 %) to tell.

#[allow(dead_code)]
#[path = "../soak/soak.rs"]
mod soak;

use std::time::Duration;

#[test]
fn thirty_seconds_of_mixed_load_lose_no_call_and_hold_memory_flat() {
    let seconds = std::env::var("SOAK_TEST_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(30);
    let settings = soak::Settings {
        clients: 16,
        duration: Duration::from_secs(seconds),
        warm_up: Duration::from_secs(seconds / 2),
    };
    let report =
        tokio::runtime::Runtime::new().expect("runtime").block_on(soak::run(settings)).expect("soak ran");
    let summary = soak::summary(&report, &settings);
    eprintln!("{summary}");
    assert!(report.lost.is_empty(), "calls lost:\n{summary}");
    assert_eq!(report.unavailable, 0, "{summary}");
    for kind in ["valid", "invalid", "oversized", "deadline", "tuning"] {
        assert!(report.issued.get(kind).copied().unwrap_or(0) > 0, "no {kind} call issued:\n{summary}");
    }
    // The mix's expected answers arrived (the server told the cases apart).
    let answered =
        |kind: &'static str, code: &str| report.answers.get(&(kind, code.to_owned())).copied().unwrap_or(0);
    assert!(answered("valid", "Ok") > 0, "{summary}");
    assert!(answered("invalid", "InvalidArgument") > 0, "{summary}");
    assert!(answered("oversized", "ResourceExhausted") > 0, "{summary}");
    // A deadline-bound call ends DEADLINE_EXCEEDED from the server, or CANCELLED from tonic's
    // client-side timer when that fires first on a loaded machine.
    assert!(answered("deadline", "DeadlineExceeded") + answered("deadline", "Cancelled") > 0, "{summary}");
    assert!(answered("tuning", "Ok") > 0, "{summary}");
    let rss = report.rss_after_warm_up(settings.warm_up).expect("RSS samples");
    assert!(rss.flat_within(0.10, 8 * 1024), "RSS grew more than 10 % after warm-up:\n{summary}");
}
