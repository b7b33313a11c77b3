//! Dashboard benchmark (not a test): a real 10⁵-evaluation study (a particle swarm over
//! paper-square, recorded by the server in a fresh SQLite store), then
//! - the study page's data requests over HTTP (`GET /api/v1/studies/{id}`, `/operation`,
//!   `/history`, `/swarm`), each timed cold and warm (median of 5);
//! - the whole page in headless Chromium (navigation → the page's `data-ready` marker, median and
//!   worst of 5 loads), when chromedriver and chromium are installed (scripts/chromium.sh).
//!
//! Run with `cargo bench -p swarmgear-server --bench dashboard`. `DASHBOARD_EVALUATIONS` changes
//! the study's size (default 100000). Target (issue 17): the page under 1 s at 10⁵ evaluations.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::ClientBuilder;
use swarmgear_proto::google::longrunning::WaitOperationRequest;
use swarmgear_proto::google::longrunning::operations_client::OperationsClient;
use swarmgear_proto::v1::study_service_client::StudyServiceClient;
use swarmgear_proto::v1::{self, create_study_request::Spec};
use swarmgear_server::app::{ServerConfig, serve};
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

fn request(evaluations: u32) -> v1::CreateStudyRequest {
    let mut tuning = swarmgear_tests::paper_square_tuning(evaluations, 11);
    tuning.tuning = Some(v1::FormationTuning {
        budget: Some(v1::Budget {
            evaluations: Some(evaluations),
            starts: Some(4),
            solver: v1::Solver::ParticleSwarm as i32,
        }),
        reference_evaluations: Some(0),
        ..Default::default()
    });
    v1::CreateStudyRequest {
        display_name: "dashboard bench".into(),
        spec: Some(Spec::Formation(tuning)),
        ..Default::default()
    }
}

/// Milliseconds of one HTTP/1.1 GET on a fresh connection, and the body's length.
fn get(addr: SocketAddr, path: &str) -> (f64, usize) {
    let started = Instant::now();
    let mut stream = TcpStream::connect(addr).expect("server reachable");
    write!(stream, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").expect("sent");
    let mut body = Vec::new();
    stream.read_to_end(&mut body).expect("read");
    assert!(
        body.starts_with(b"HTTP/1.1 200"),
        "{path}: {}",
        String::from_utf8_lossy(&body[..body.len().min(300)])
    );
    (started.elapsed().as_secs_f64() * 1e3, body.len())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

async fn page_loads(addr: SocketAddr, id: &str) -> Result<Vec<f64>, String> {
    let driver =
        PathBuf::from(std::env::var("SWARMGEAR_TEST_CHROMEDRIVER").unwrap_or("/usr/bin/chromedriver".into()));
    let chromium = std::env::var("SWARMGEAR_TEST_CHROMIUM").unwrap_or("/usr/bin/chromium".into());
    if !driver.is_file() || !PathBuf::from(&chromium).is_file() {
        return Err("chromium/chromedriver not installed (scripts/chromium.sh)".into());
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map_err(|e| e.to_string())?
        .port();
    let mut child = Command::new(&driver)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| e.to_string())?;
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let profile = tempfile::tempdir().map_err(|e| e.to_string())?;
    let serde_json::Value::Object(caps) = serde_json::json!({ "goog:chromeOptions": { "binary": chromium, "args": [
        "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--window-size=1400,1800",
        format!("--user-data-dir={}", profile.path().display())] } })
    else {
        unreachable!()
    };
    let browser = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{port}"))
        .await
        .map_err(|e| e.to_string())?;
    let mut times = Vec::new();
    for _ in 0..5 {
        browser.goto("about:blank").await.map_err(|e| e.to_string())?;
        let started = Instant::now();
        browser.goto(&format!("http://{addr}/#/study/{id}")).await.map_err(|e| e.to_string())?;
        loop {
            let ready = browser
                .execute("return document.body && document.body.dataset.ready;", vec![])
                .await
                .map_err(|e| e.to_string())?;
            if ready == "study" {
                break;
            }
            if ready == "error" {
                return Err("the page reported an error".into());
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        times.push(started.elapsed().as_secs_f64() * 1e3);
    }
    let _ = browser.close().await;
    let _ = child.kill();
    let _ = child.wait();
    Ok(times)
}

#[tokio::main]
async fn main() {
    let evaluations: u32 =
        std::env::var("DASHBOARD_EVALUATIONS").ok().and_then(|v| v.parse().ok()).unwrap_or(100_000);
    let home = tempfile::tempdir().expect("a store directory");
    let store = format!("sqlite://{}", home.path().join("studies.db").display());
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr");
    let shutdown = CancellationToken::new();
    let config = ServerConfig { store: Some(store), ..ServerConfig::default() };
    let server = tokio::spawn(serve(listener, config, shutdown.clone()));
    let channel = tonic::transport::Channel::from_shared(format!("http://{addr}"))
        .expect("url")
        .connect()
        .await
        .expect("connect");

    let started = Instant::now();
    let op = StudyServiceClient::new(channel.clone())
        .create_study(request(evaluations))
        .await
        .expect("created")
        .into_inner();
    let mut ops = OperationsClient::new(channel);
    loop {
        let now = ops
            .wait_operation(WaitOperationRequest {
                name: op.name.clone(),
                timeout: Some(prost_types::Duration { seconds: 30, nanos: 0 }),
            })
            .await
            .expect("wait")
            .into_inner();
        if now.done {
            break;
        }
    }
    let id = op.name.trim_start_matches("operations/").to_owned();
    println!(
        "dashboard: study of {evaluations} evaluations tuned and recorded in {:.1} s",
        started.elapsed().as_secs_f64()
    );

    for path in ["", "/operation", "/history", "/swarm"] {
        let url = format!("/api/v1/studies/{id}{path}");
        let (cold, bytes) = get(addr, &url);
        let warm = median((0..5).map(|_| get(addr, &url).0).collect());
        println!("dashboard: GET {url:<60} cold {cold:7.1} ms, warm median {warm:7.1} ms, {bytes} bytes");
    }
    match page_loads(addr, &id).await {
        Ok(times) => {
            let worst = times.iter().copied().fold(0.0, f64::max);
            println!(
                "dashboard: study page in Chromium (navigation → data-ready), 5 loads: median {:.0} ms, worst {worst:.0} ms (target < 1000 ms)",
                median(times.clone())
            );
        }
        Err(why) => println!("dashboard: page load not measured: {why}"),
    }
    shutdown.cancel();
    let _ = server.await;
}
