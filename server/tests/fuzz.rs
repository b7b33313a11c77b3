//! The fuzzer in CI: a seeded 10 000-input slice (`FUZZ_CI_INPUTS` to change it) through every
//! handler in-process, the regression corpus (`server/fuzz/corpus/*.bin`: every finding so far,
//! each fixed) replayed, and the issue-12 requests, each of which must get a precise status within
//! a second while its work stops too. A new finding goes to `corpus/` with its fix.

#[allow(dead_code)] // shared with the harness, which uses other parts
#[path = "../fuzz/drive.rs"]
mod drive;
#[allow(dead_code)]
#[path = "../fuzz/generate.rs"]
mod generate;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::Duration;

use drive::{Driver, Outcome, fuzz_limits, read_corpus};
use generate::{Input, Method, Schema};
use prost::Message;
use swarmgear_proto::v1;
use swarmgear_tests::paper_square_simulate;
use tonic::Code;

/// The CI slice's seed (the release harness defaults to seed 1, so the two cover different inputs).
const CI_SEED: u64 = 12;

#[test]
fn a_seeded_slice_of_fuzz_inputs_finds_nothing() {
    let inputs: u64 = std::env::var("FUZZ_CI_INPUTS").ok().and_then(|v| v.parse().ok()).unwrap_or(10_000);
    let schema = Schema::new();
    // 1 ms deadlines keep the slice inside a minute in a debug build; 1 s of slack tolerates a
    // loaded CI machine while still catching work that ignores its deadline. A 64 KiB message
    // limit (the release harness has 1 MiB): unoptimised decoding and validation of a 1 MiB
    // request alone take about a second in a debug build.
    let limits = swarmgear_server::limits::Limits { max_message_bytes: 64 << 10, ..fuzz_limits() };
    let driver = Driver::new(limits, Duration::from_millis(1), Duration::from_secs(1));
    let mut findings = Vec::new();
    let mut answered: BTreeMap<&str, BTreeSet<String>> = BTreeMap::new();
    drive::runtime().expect("runtime").block_on(async {
        for index in 0..inputs {
            let input = schema.input(CI_SEED, index);
            match driver.run(&input).await {
                Outcome::Finding(f) => {
                    findings.push(format!("input {index} ({}): {f:?}", input.method.name()))
                }
                Outcome::Answered(code) => {
                    answered.entry(input.method.name()).or_default().insert(format!("{code:?}"));
                }
                Outcome::Undecodable | Outcome::Oversize => {}
            }
        }
    });
    assert!(findings.is_empty(), "fuzz findings (seed {CI_SEED}):\n{}", findings.join("\n"));
    // The generator must reach the handlers of every method, past decoding and past validation
    // (a degenerate generator would pass the check above without testing anything).
    for method in Method::ALL {
        let codes = answered.get(method.name()).cloned().unwrap_or_default();
        assert!(
            codes.contains("InvalidArgument"),
            "{}: no input was refused as invalid: {codes:?}",
            method.name()
        );
        assert!(codes.len() >= 2, "{}: every answer had one code: {codes:?}", method.name());
    }
}

fn fuzz_dir(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz").join(name)
}

/// Replays `inputs` with a 200 ms deadline and 1 s of slack; the failures.
fn replay(inputs: &[(String, Input)]) -> Vec<String> {
    let driver = Driver::new(fuzz_limits(), Duration::from_millis(200), Duration::from_secs(1));
    drive::runtime().expect("runtime").block_on(async {
        let mut failures = Vec::new();
        for (name, input) in inputs {
            if let Outcome::Finding(f) = driver.run(input).await {
                failures.push(format!("{name}: {f:?}"));
            }
        }
        failures
    })
}

#[test]
fn the_regression_corpus_replays_cleanly() {
    let dir = fuzz_dir("corpus");
    let corpus = read_corpus(&dir).expect("corpus readable");
    assert!(!corpus.is_empty(), "no corpus in {}", dir.display());
    let failures = replay(&corpus);
    assert!(failures.is_empty(), "corpus entries failing:\n{}", failures.join("\n"));
}

/// The small requests issue 12 reports as aborting the process or costing seconds and gigabytes.
fn issue_12_requests() -> Vec<(&'static str, Input)> {
    use v1::{simulate_request::Scenario, trajectory::Kind};
    let with_swarm = |f: &dyn Fn(&mut v1::SwarmSimulation)| {
        let mut request = paper_square_simulate(1);
        if let Some(Scenario::Swarm(swarm)) = request.scenario.as_mut() {
            f(swarm);
        }
        Input { method: Method::Simulate, bytes: request.encode_to_vec() }
    };
    let two_samples = |end: f64| {
        with_swarm(&|s| {
            let sample = |t| v1::TrajectorySample { t, x: 0.0, y: 0.0, z: 1.0, yaw: 0.0 };
            let samples = v1::SampledTrajectory { samples: vec![sample(0.0), sample(end)] };
            s.leader = Some(v1::Trajectory { kind: Some(Kind::Samples(samples)), sample_period_s: None });
        })
    };
    let lawnmower = with_swarm(&|s| {
        let mower = v1::Lawnmower {
            lane_length_m: 1e-300,
            lane_spacing_m: 1e-300,
            lanes: 4_000_000_000,
            profile: Some(v1::SpeedProfile { dwell_s: Some(0.0), ..Default::default() }),
            ..Default::default()
        };
        s.leader = Some(v1::Trajectory { kind: Some(Kind::Lawnmower(mower)), sample_period_s: None });
    });
    let period = with_swarm(&|s| s.swarm.get_or_insert_default().control_period_s = Some(1e-12));
    let latency = with_swarm(&|s| {
        s.swarm.get_or_insert_default().drone.get_or_insert_default().latency_s = Some(1e12);
    });
    let logs =
        v1::CalibrateDronesRequest { logs: vec![v1::FlightLog::default(); 500_000], ..Default::default() };
    vec![
        ("samples at 0 and 1e12 s", two_samples(1e12)),
        ("samples at 0 and 1e5 s", two_samples(1e5)),
        ("control period 1e-12 s", period),
        ("lawnmower 4e9 lanes of 1e-300 m", lawnmower),
        ("drone latency 1e12 s", latency),
        ("500 000 empty flight logs", Input { method: Method::CalibrateDrones, bytes: logs.encode_to_vec() }),
    ]
}

/// Before the cost model and the single validation layer these aborted the test process or ran
/// for seconds.
#[test]
fn issue_12_requests_get_a_precise_status_within_a_second() {
    // The default limits: the server's own, with its 16 MiB message limit (the logs request is
    // about 1 MB).
    let limits = swarmgear_server::limits::Limits::default();
    let driver = Driver::new(limits, Duration::from_secs(30), Duration::from_secs(1));
    drive::runtime().expect("runtime").block_on(async {
        for (what, input) in issue_12_requests() {
            let started = std::time::Instant::now();
            let outcome = driver.run(&input).await;
            let elapsed = started.elapsed();
            assert!(
                matches!(outcome, Outcome::Answered(Code::InvalidArgument | Code::ResourceExhausted)),
                "{what}: {outcome:?}"
            );
            assert!(elapsed < Duration::from_secs(1), "{what}: answered and drained after {elapsed:?}");
        }
    });
}
