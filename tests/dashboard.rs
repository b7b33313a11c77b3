//! The dashboard over the real server: its JSON API on the gRPC port answers with the same numbers
//! as the gRPC services (and the re-simulated winner with the tuned metrics), refuses what it
//! must; and the page itself, in a real headless Chromium driven over WebDriver (chromedriver),
//! shows the store's numbers, follows a running study, renders a label with markup as text, and
//! leaves screenshots under the test's output directory.
//!
//! Chromium: `/usr/bin/chromium` and `/usr/bin/chromedriver` from Debian's packages (installed
//! by `scripts/test-all.sh`), or `SWARMGEAR_TEST_CHROMEDRIVER` / `SWARMGEAR_TEST_CHROMIUM`. When
//! they are absent the browser test says so and passes locally; under CI it fails.

use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::Value;
use swarmgear_proto::google::longrunning::operations_client::OperationsClient;
use swarmgear_proto::google::longrunning::{CancelOperationRequest, Operation};
use swarmgear_proto::v1::study_service_client::StudyServiceClient;
use swarmgear_proto::v1::{self, create_study_request::Spec};
use swarmgear_tests::{ServerProcess, connect, paper_square, paper_square_tuning, ring_setup};

/// A label a careless or hostile client might give: it must show as these characters.
const HOSTILE_LABEL: &str = "<script>window.__pwned=1</script><img src=x onerror=\"window.__pwned=2\">";

/// One HTTP/1.1 request to `server` (see [`swarmgear_tests::http::request`]).
fn http(server: &ServerProcess, method: &str, path: &str, token: Option<&str>) -> (u16, Value) {
    swarmgear_tests::http::request(&server.addr.to_string(), method, path, token)
}

fn number(value: &Value) -> f64 {
    match value {
        Value::Number(n) => n.as_f64().expect("a finite number"),
        Value::String(s) => s.parse().expect("a number as a string"),
        other => panic!("not a number: {other}"),
    }
}

async fn start_study(
    server: &ServerProcess,
    name: &str,
    labels: &[(&str, &str)],
    spec: v1::TuneFormationRequest,
) -> String {
    let op = StudyServiceClient::new(connect(server).await)
        .create_study(v1::CreateStudyRequest {
            request_id: String::new(),
            display_name: name.into(),
            labels: labels.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect(),
            spec: Some(Spec::Formation(spec)),
        })
        .await
        .expect("study created")
        .into_inner();
    op.name.strip_prefix("operations/").expect("an operations/ name").to_owned()
}

/// Waits for study `id` to finish (the studies tests' wait).
async fn wait_done(server: &ServerProcess, id: &str) -> Operation {
    let mut ops = OperationsClient::new(connect(server).await);
    crate::studies::wait_done(&mut ops, &format!("operations/{id}")).await
}

async fn get_study(server: &ServerProcess, id: &str) -> v1::Study {
    StudyServiceClient::new(connect(server).await)
        .get_study(v1::GetStudyRequest { name: format!("studies/{id}") })
        .await
        .expect("study found")
        .into_inner()
}

/// A tuning that runs for minutes: a particle swarm over a ring of 24 followers (a star would
/// take the one-drone run and the candidate lanes and end within seconds).
fn long_tuning() -> v1::TuneFormationRequest {
    v1::TuneFormationRequest {
        leader: Some(paper_square()),
        swarm: Some(ring_setup(24)),
        tuning: Some(v1::FormationTuning {
            budget: Some(v1::Budget {
                evaluations: Some(90_000),
                starts: Some(1),
                solver: v1::Solver::ParticleSwarm as i32,
            }),
            reference_evaluations: Some(0),
            ..Default::default()
        }),
        seed: 5,
        schedule: None,
    }
}

#[tokio::test]
async fn the_json_api_on_the_grpc_port_gives_the_services_numbers_and_refuses_what_it_must() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let id = start_study(&server, "square", &[("mission", "square")], paper_square_tuning(60, 7)).await;
    let op = wait_done(&server, &id).await;
    assert!(op.done);
    let study = get_study(&server, &id).await;
    let best = study.best_objective.expect("a best objective");

    // The resources, as gRPC gives them, on the same port.
    let (status, list) = http(&server, "GET", "/api/v1/studies", None);
    assert_eq!(status, 200, "{list}");
    assert!(list["studies"].as_array().expect("a list").iter().any(|s| s["name"] == format!("studies/{id}")));
    let (status, one) = http(&server, "GET", &format!("/api/v1/studies/{id}"), None);
    assert_eq!(status, 200, "{one}");
    assert_eq!(number(&one["bestObjective"]), best, "the JSON best objective is the gRPC one, bit for bit");
    assert_eq!(one["state"], "STUDY_STATE_SUCCEEDED");
    let (_, trials) =
        http(&server, "GET", &format!("/api/v1/studies/{id}/trials?page_size=5&order=objective"), None);
    assert_eq!(number(&trials["totalSize"]), study.evaluations as f64);
    assert_eq!(number(&trials["trials"][0]["objective"]), best, "the best trial comes first");
    let (_, history) = http(&server, "GET", &format!("/api/v1/studies/{id}/history"), None);
    assert_eq!(history["count"], study.evaluations, "{history}");
    assert_eq!(history["reduced"], false);
    let (_, later) =
        http(&server, "GET", &format!("/api/v1/studies/{id}/history?after={}", history["last"]), None);
    assert_eq!(later["count"], 0, "nothing after the last trial");

    // The swarm view re-simulates the winner: its metrics are the tuned result's.
    let (status, swarm) = http(&server, "GET", &format!("/api/v1/studies/{id}/swarm"), None);
    assert_eq!(status, 200, "{swarm}");
    assert_eq!(swarm["followers"].as_array().map(Vec::len), Some(3));
    let (_, operation) = http(&server, "GET", &format!("/api/v1/studies/{id}/operation"), None);
    let tuned = &operation["response"]["metrics"];
    assert_eq!(number(&swarm["metrics"]["rmsErrorM"]), number(&tuned["rmsErrorM"]));
    assert_eq!(number(&swarm["metrics"]["minSeparationM"]), number(&tuned["minSeparationM"]));

    // Bad queries get their reason; unknown things a 404; changes need a token.
    let (status, bad) = http(&server, "GET", "/api/v1/studies?page_sise=3", None);
    assert_eq!((status, bad["error"]["code"].as_str()), (400, Some("INVALID_ARGUMENT")), "{bad}");
    let (status, _) = http(&server, "GET", "/api/v1/studies/no-such-study", None);
    assert_eq!(status, 404);
    let (status, _) = http(&server, "GET", "/api/v1/studies/bad%20id", None);
    assert_eq!(status, 400);
    let (status, _) = http(&server, "GET", "/nowhere", None);
    assert_eq!(status, 404);
    let (status, refused) = http(&server, "DELETE", &format!("/api/v1/studies/{id}"), None);
    assert_eq!(status, 403, "{refused}");
    let (status, page) = http(&server, "GET", "/", None);
    assert_eq!(status, 200);
    assert!(page.as_str().is_some_and(|p| p.contains("/assets/app.js")));

    // gRPC is still served on the port.
    let again = get_study(&server, &id).await;
    assert_eq!(again.best_objective, Some(best));
}

#[tokio::test]
async fn with_a_token_the_api_needs_it_and_allows_changes() {
    let server = ServerProcess::start(&["--token", "s3cret"]).expect("server starts");
    let (status, _) = http(&server, "GET", "/api/v1/studies", None);
    assert_eq!(status, 401);
    let (status, _) = http(&server, "GET", "/api/v1/studies", Some("wrong"));
    assert_eq!(status, 401);
    let (status, info) = http(&server, "GET", "/api/v1/info", Some("s3cret"));
    assert_eq!((status, info["changesAllowed"].as_bool()), (200, Some(true)));
    // The page's files hold no data and need no token.
    let (status, _) = http(&server, "GET", "/assets/app.js", None);
    assert_eq!(status, 200);
}

// ---- the page in Chromium ---------------------------------------------------------------------

/// chromedriver and chromium, or why not.
fn browser_paths() -> Result<(PathBuf, PathBuf), String> {
    let driver = std::env::var_os("SWARMGEAR_TEST_CHROMEDRIVER")
        .map_or_else(|| PathBuf::from("/usr/bin/chromedriver"), PathBuf::from);
    let chromium = std::env::var_os("SWARMGEAR_TEST_CHROMIUM")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    for path in [&driver, &chromium] {
        if !path.is_file() {
            return Err(format!(
                "{} is missing (apt-get install -y chromium chromium-driver)",
                path.display()
            ));
        }
    }
    Ok((driver, chromium))
}

/// A chromedriver process on a free loopback port, killed on drop.
struct Driver {
    child: Child,
    port: u16,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_driver(path: &PathBuf) -> Driver {
    let port =
        std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port();
    let child = Command::new(path)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromedriver starts");
    let started = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(started.elapsed() < Duration::from_secs(20), "chromedriver did not listen");
        std::thread::sleep(Duration::from_millis(50));
    }
    Driver { child, port }
}

async fn open_browser(driver: &Driver, chromium: &std::path::Path, profile: &std::path::Path) -> Client {
    let capabilities = serde_json::json!({
        "goog:chromeOptions": {
            "binary": chromium,
            // As root in a sandbox with no network: no sandbox, no GPU, nothing that phones home.
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-quic",
                     "--no-first-run", "--disable-background-networking", "--disable-component-update",
                     "--disable-sync", "--window-size=1400,1800", format!("--user-data-dir={}", profile.display())],
        }
    });
    let serde_json::Value::Object(capabilities) = capabilities else { unreachable!("an object literal") };
    ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(capabilities)
        .connect(&format!("http://127.0.0.1:{}", driver.port))
        .await
        .expect("a browser session")
}

/// Waits until the page says it has drawn `view` (body[data-ready]) and returns the body's dataset.
async fn wait_ready(browser: &Client, view: &str) -> Value {
    let started = Instant::now();
    loop {
        let ready = browser
            .execute("return Object.assign({}, document.body.dataset);", vec![])
            .await
            .expect("script runs");
        if ready["ready"] == view {
            return ready;
        }
        if ready["ready"] == "error" {
            let message =
                browser.find(Locator::Id("error")).await.expect("error box").text().await.unwrap_or_default();
            panic!("the page failed: {message}");
        }
        assert!(started.elapsed() < Duration::from_secs(30), "the {view} view never became ready: {ready}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Element `id`'s attribute `name` ("" when it has none), read in one script: the page redraws a
/// running study every poll, and an element handle found before a redraw is stale after it
/// (WebDriver's StaleElementReference, seen once in a full run).
async fn attribute(browser: &Client, id: &str, name: &str) -> String {
    let script = "const e = document.getElementById(arguments[0]); \
                  return e === null ? { missing: true } : { value: e.getAttribute(arguments[1]) };";
    let got = browser.execute(script, vec![id.into(), name.into()]).await.expect("attribute read");
    assert!(got["missing"] != true, "no element {id} on the page");
    got["value"].as_str().unwrap_or_default().to_string()
}

async fn screenshot(browser: &Client, name: &str) {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dashboard");
    std::fs::create_dir_all(&dir).expect("screenshot directory");
    let png = browser.screenshot().await.expect("a screenshot");
    assert!(png.starts_with(b"\x89PNG"), "a PNG");
    std::fs::write(dir.join(format!("{name}.png")), png).expect("screenshot written");
    eprintln!("screenshot: {}", dir.join(format!("{name}.png")).display());
}

#[tokio::test]
async fn the_page_in_chromium_shows_the_stores_numbers_follows_a_running_study_and_escapes_labels() {
    let (driver_path, chromium) = match browser_paths() {
        Ok(paths) => paths,
        Err(why) if std::env::var_os("CI").is_none() => {
            eprintln!("SKIPPED the browser test: {why}; scripts/test-all.sh installs Chromium");
            return;
        }
        Err(why) => panic!("CI must have Chromium: {why}"),
    };
    let server = ServerProcess::start(&[]).expect("server starts");
    let done =
        start_study(&server, "square", &[("scenario", "paper-square")], paper_square_tuning(60, 7)).await;
    wait_done(&server, &done).await;
    let hostile =
        start_study(&server, "labelled", &[("note", HOSTILE_LABEL)], paper_square_tuning(30, 8)).await;
    wait_done(&server, &hostile).await;
    let running = start_study(&server, "long", &[], long_tuning()).await;

    let driver = start_driver(&driver_path);
    let profile = tempfile::tempdir().expect("a browser profile directory");
    let browser = open_browser(&driver, &chromium, profile.path()).await;
    let base = format!("http://{}", server.addr);

    // The list: every study, the hostile label as text, nothing run from it.
    browser.goto(&format!("{base}/#/")).await.expect("page loads");
    let ready = wait_ready(&browser, "studies").await;
    assert_eq!(ready["count"], "3", "{ready}");
    let labels = browser.find_all(Locator::Css("td.labels span")).await.expect("labels");
    let mut texts = Vec::new();
    for label in labels {
        texts.push(label.text().await.expect("label text"));
    }
    assert!(
        texts.iter().any(|t| t == &format!("note={HOSTILE_LABEL}")),
        "the label shows as text: {texts:?}"
    );
    let pwned = browser.execute("return window.__pwned === undefined;", vec![]).await.expect("script runs");
    assert_eq!(pwned, Value::Bool(true), "markup in a label ran");
    screenshot(&browser, "studies").await;

    // One study: the best objective shown is the store's, the charts hold every trial, the swarm is drawn.
    browser.goto(&format!("{base}/#/study/{done}")).await.expect("page loads");
    wait_ready(&browser, "study").await;
    let study = get_study(&server, &done).await;
    let shown: f64 = attribute(&browser, "best-objective", "data-value").await.parse().expect("a number");
    assert_eq!(
        shown,
        study.best_objective.expect("a best objective"),
        "the page's best objective is the store's"
    );
    assert_eq!(attribute(&browser, "chart-convergence", "data-points").await, study.evaluations.to_string());
    assert_eq!(attribute(&browser, "chart-xy", "data-followers").await, "3");
    assert!(browser.find(Locator::Id("chart-terms")).await.is_ok(), "the winner's terms are drawn");
    screenshot(&browser, "study").await;

    // A running study's progress advances on the page by itself.
    browser.goto(&format!("{base}/#/study/{running}")).await.expect("page loads");
    wait_ready(&browser, "study").await;
    let first: u64 = attribute(&browser, "progress", "data-done").await.parse().unwrap_or(0);
    let started = Instant::now();
    loop {
        tokio::time::sleep(Duration::from_millis(300)).await;
        let now: u64 = attribute(&browser, "progress", "data-done").await.parse().unwrap_or(0);
        if now > first {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(30), "progress stayed at {first}");
    }
    screenshot(&browser, "running").await;

    // Compare two studies.
    browser.goto(&format!("{base}/#/compare/{done}/{hostile}")).await.expect("page loads");
    wait_ready(&browser, "compare").await;
    let better = browser.find(Locator::Id("better")).await.expect("verdict").text().await.expect("text");
    assert!(better.starts_with("Better: "), "{better}");
    screenshot(&browser, "compare").await;

    browser.close().await.expect("browser closes");
    OperationsClient::new(connect(&server).await)
        .cancel_operation(CancelOperationRequest { name: format!("operations/{running}") })
        .await
        .expect("cancelled");
}
