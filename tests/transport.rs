//! The server binary's start-up and shutdown contract: the exposure warning on a non-loopback
//! address, `--token-file`, bad transport flags, and SIGTERM ending the process within the grace
//! period while a tuning job runs.

use std::process::Command;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use swarmgear_proto::v1;
use swarmgear_proto::v1::tuning_service_client::TuningServiceClient;
use swarmgear_server::app::EXPOSED_WARNING;
use swarmgear_tests::{ServerProcess, paper_square_simulate, server_binary};
use tonic::Code;
use tonic::metadata::MetadataValue;

/// Every stderr line the server printed until it exited (it is stopped first).
fn stderr_after_stop(server: ServerProcess, lines: &mpsc::Receiver<String>) -> String {
    let status = server.stop().expect("server stops");
    assert!(status.success(), "{status}");
    lines.iter().collect::<Vec<_>>().join("\n")
}

#[tokio::test]
async fn binding_a_non_loopback_address_without_tls_or_token_warns() {
    let (server, lines) = ServerProcess::start_capturing("0.0.0.0:0", &[]).expect("server starts");
    let stderr = stderr_after_stop(server, &lines);
    let warnings: Vec<&str> = stderr.lines().filter(|l| l.contains(EXPOSED_WARNING)).collect();
    assert_eq!(warnings.len(), 2, "one warning for TLS, one for the token:\n{stderr}");
    assert!(warnings.iter().any(|w| w.contains("without TLS")), "{stderr}");
    assert!(warnings.iter().any(|w| w.contains("without a token")), "{stderr}");

    // With a token only the TLS warning remains; on loopback there is none.
    let (server, lines) = ServerProcess::start_capturing("0.0.0.0:0", &["--token", "t0ken"]).expect("starts");
    let stderr = stderr_after_stop(server, &lines);
    assert_eq!(stderr.matches(EXPOSED_WARNING).count(), 1, "{stderr}");
    assert!(stderr.contains("without TLS"), "{stderr}");
    let (server, lines) = ServerProcess::start_capturing("127.0.0.1:0", &[]).expect("starts");
    let stderr = stderr_after_stop(server, &lines);
    assert!(!stderr.contains(EXPOSED_WARNING), "{stderr}");
}

fn temp_file(name: &str, contents: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("swarmgear-{}-{name}", std::process::id()));
    std::fs::write(&path, contents).expect("write temp file");
    path
}

#[tokio::test]
async fn the_token_file_sets_the_token_without_its_trailing_newline() {
    let path = temp_file("token", "s3cret\n");
    let server = ServerProcess::start(&["--token-file", path.to_str().expect("UTF-8")]).expect("starts");
    let channel =
        tonic::transport::Channel::from_shared(server.endpoint()).expect("URL").connect().await.expect("up");
    let status = TuningServiceClient::new(channel.clone())
        .simulate(paper_square_simulate(1))
        .await
        .expect_err("no token");
    assert_eq!(status.code(), Code::Unauthenticated);
    for (value, code) in [("Bearer s3cret\n", None), ("Bearer s3cret", Some(Code::Ok))] {
        let Ok(token) = value.parse::<MetadataValue<_>>() else {
            assert!(code.is_none(), "{value:?} must be a valid header");
            continue; // a newline cannot even be sent as metadata
        };
        let mut client =
            TuningServiceClient::with_interceptor(channel.clone(), move |mut req: tonic::Request<()>| {
                req.metadata_mut().insert("authorization", token.clone());
                Ok(req)
            });
        let answer = client.simulate(paper_square_simulate(1)).await;
        assert_eq!(answer.map(|_| Code::Ok).unwrap_or_else(|s| s.code()), code.expect("code"), "{value:?}");
    }
    let _ = std::fs::remove_file(path);
}

#[test]
fn an_empty_token_file_or_both_token_flags_are_refused() {
    let empty = temp_file("empty-token", "\n");
    let out = Command::new(server_binary().expect("binary"))
        .args(["--addr", "127.0.0.1:0", "--token-file"])
        .arg(&empty)
        .output()
        .expect("runs");
    assert!(!out.status.success(), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("is empty"), "{out:?}");
    assert!(out.stdout.is_empty(), "no `listening on` line: {out:?}");

    let out = Command::new(server_binary().expect("binary"))
        .args(["--addr", "127.0.0.1:0", "--token", "a", "--token-file"])
        .arg(&empty)
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2), "clap's usage error: {out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be used with"), "{out:?}");
    let _ = std::fs::remove_file(empty);
}

#[test]
fn bad_transport_flags_are_refused_by_name() {
    for (flag, value) in [
        ("--max-concurrent-streams", "0"),
        ("--max-connections", "0"),
        ("--http2-keepalive-timeout-s", "0"),
        ("--tls-handshake-timeout-s", "NaN"),
        ("--default-call-deadline-s", "-1"),
        ("--shutdown-grace-s", "nan"),
        ("--tcp-keepalive-s", "inf"),
    ] {
        let out = Command::new(server_binary().expect("binary"))
            .args(["--addr", "127.0.0.1:0", &format!("{flag}={value}")])
            .output()
            .expect("runs");
        assert!(!out.status.success(), "{flag} {value}: {out:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(flag), "{flag} {value}: the error does not name the flag: {stderr}");
        assert!(out.stdout.is_empty(), "{flag} {value}: started anyway: {out:?}");
    }
}

#[tokio::test]
async fn sigterm_ends_the_process_within_the_grace_period_while_a_job_runs() {
    let grace = Duration::from_secs(1);
    let server = ServerProcess::start(&["--shutdown-grace-s", "1"]).expect("starts");
    let channel =
        tonic::transport::Channel::from_shared(server.endpoint()).expect("URL").connect().await.expect("up");
    // A gait tuning of 2 000 walks of 3 m runs for far longer than the test.
    let mut client = TuningServiceClient::new(channel);
    let request = v1::TuneGaitRequest {
        walk: Some(v1::WalkScenario { distance_m: Some(3.0), ..Default::default() }),
        tuning: Some(v1::GaitTuning {
            budget: Some(v1::Budget { evaluations: Some(2_000), starts: Some(1), solver: 0 }),
            sd_tolerance: Some(1e-12),
            ..Default::default()
        }),
        seed: 1,
        schedule: None,
    };
    let job = tokio::spawn(async move { client.tune_gait(request).await });
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(!job.is_finished(), "the tuning finished before SIGTERM; it must be longer");

    let started = Instant::now();
    let status = tokio::task::spawn_blocking(move || server.stop()).await.expect("joined").expect("stops");
    let took = started.elapsed();
    assert!(status.success(), "{status}");
    assert!(took <= grace + Duration::from_secs(1), "exit took {took:?} (grace {grace:?})");
    let answer =
        tokio::time::timeout(Duration::from_secs(5), job).await.expect("the call ended").expect("joined");
    let status = answer.expect_err("the job was cut short");
    assert!(
        matches!(status.code(), Code::Cancelled | Code::Unavailable | Code::Unknown),
        "the running call ends when the server stops: {status:?}"
    );
}
