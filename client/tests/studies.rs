//! Studies end to end: an in-process `tune formation` records a study in the default store
//! (`SWARMGEAR_HOME` in a tempdir), and `studies list|show|compare|export|rm` read it back; the
//! values are checked against the tuning's own result.json, not against the code that prints
//! them. One test does the same over a real `swarmgear-server` with `--server`.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, Stdio};
use std::time::Duration;

use assert_cmd::Command;

/// Evaluations per tuning (small, so the suite is quick; no reference run, so every trial is the
/// search's and the best trial is the tuning's result).
const EVALUATIONS: usize = 12;

fn bin(home: &Path) -> Command {
    let mut c = Command::cargo_bin("swarmgear").expect("binary built");
    c.env("SWARMGEAR_HOME", home).env_remove("SWARMGEAR_SERVER").env_remove("SWARMGEAR_TOKEN");
    c
}

/// paper-square with a small budget, in `dir`.
fn scenario(dir: &Path) -> PathBuf {
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/paper-square.toml");
    let text = std::fs::read_to_string(examples).expect("example");
    assert!(text.contains("evaluations = 200"), "the example's [tune] budget moved; update this test");
    let text =
        text.replace("evaluations = 200", &format!("evaluations = {EVALUATIONS}\nreference_evaluations = 0"));
    let path = dir.join("paper-square.toml");
    std::fs::write(&path, text).expect("write scenario");
    path
}

struct Run {
    stdout: String,
    stderr: String,
}

fn ok(cmd: &mut Command) -> Run {
    let out = cmd.output().expect("runs");
    let run = Run {
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    };
    assert!(out.status.success(), "failed ({:?}):\n{}\n{}", out.status, run.stdout, run.stderr);
    run
}

fn fails(cmd: &mut Command, code: i32) -> String {
    let out = cmd.output().expect("runs");
    assert_eq!(out.status.code(), Some(code), "stdout: {}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Tunes in-process into `out`; the study name from stderr and the result.json.
fn tune(home: &Path, scenario: &Path, out: &Path) -> (String, serde_json::Value) {
    let run = ok(bin(home).args(["tune", "formation"]).arg(scenario).arg("--out").arg(out));
    let name = run
        .stderr
        .lines()
        .find_map(|l| l.strip_prefix("study: "))
        .unwrap_or_else(|| panic!("no `study:` line in {}", run.stderr))
        .to_owned();
    (name, result_json(out))
}

fn result_json(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).expect("result.json"))
        .expect("JSON")
}

/// `key = value` lines of `studies show`, as numbers.
fn show_values(text: &str) -> Vec<(String, f64)> {
    text.lines()
        .filter_map(|l| l.trim().split_once(" = "))
        .map(|(k, v)| (k.to_owned(), v.parse().unwrap_or_else(|_| panic!("{k} = {v} is not a number"))))
        .collect()
}

fn value(values: &[(String, f64)], key: &str) -> f64 {
    values.iter().find(|v| v.0 == key).unwrap_or_else(|| panic!("no {key} in {values:?}")).1
}

/// The tuning's best impedance from result.json, under the trial's parameter names.
fn expected_params(result: &serde_json::Value) -> [(&'static str, f64); 4] {
    let p = &result["parameters"];
    let f = |k: &str| p[k].as_f64().unwrap_or_else(|| panic!("result.json parameters.{k}"));
    [
        ("mass_kg", f("impedance.m")),
        ("damping_n_s_m", f("impedance.d")),
        ("stiffness_n_m", f("impedance.k")),
        ("velocity_gain_n_s_m", f("impedance.kv")),
    ]
}

fn best_objective(result: &serde_json::Value) -> f64 {
    result["result"]["best"]["terms"]["total"].as_f64().expect("result.best.terms.total")
}

/// Checks `studies show` output against the tuning's result.json.
fn assert_show_matches(show: &str, result: &serde_json::Value) {
    let objective = best_objective(result);
    let line = show.lines().find(|l| l.starts_with("best objective")).expect("best objective line");
    let shown: f64 = line.trim_start_matches("best objective").trim().parse().expect("a number");
    assert_eq!(shown, objective, "{show}");
    let values = show_values(show);
    for (name, expected) in expected_params(result) {
        assert_eq!(value(&values, name), expected, "{name} in\n{show}");
    }
    // The terms of the best trial add up to its objective (the `.raw` ones are unweighted).
    let total: f64 = values
        .iter()
        .filter(|(k, _)| {
            ["rms", "max", "accel_excess", "speed_excess", "separation_deficit", "overshoot"]
                .contains(&k.as_str())
        })
        .map(|v| v.1)
        .sum();
    assert!((total - objective).abs() < 1e-12, "terms sum {total}, objective {objective}");
}

#[test]
fn a_recorded_tuning_is_listed_shown_exported_compared_and_removed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let home = dir.path().join("home");
    let sc = scenario(dir.path());
    let (name, result) = tune(&home, &sc, &dir.path().join("out1"));
    let id = name.strip_prefix("studies/").expect("studies/ID").to_owned();
    assert_eq!(id.len(), 32, "a simple UUID: {id}");
    assert!(home.join("studies.db").is_file(), "the default store is $SWARMGEAR_HOME/studies.db");

    // list: one row, the study's fields.
    let list = ok(bin(&home).args(["studies", "list"])).stdout;
    let rows: Vec<Vec<&str>> = list.lines().skip(1).map(|l| l.split_whitespace().collect()).collect();
    assert_eq!(rows.len(), 1, "{list}");
    assert_eq!(rows[0][..4], [name.as_str(), "formation", "succeeded", &EVALUATIONS.to_string()], "{list}");
    assert_eq!(rows[0][4], format!("{:.6}", best_objective(&result)));
    let listed =
        ok(bin(&home).args(["--json", "studies", "list", "--kind", "formation", "--state", "succeeded"]));
    let listed: serde_json::Value = serde_json::from_str(&listed.stdout).expect("JSON");
    assert_eq!(listed[0]["name"], name.as_str());
    assert_eq!(listed[0]["display_name"], "paper-square");
    let none = ok(bin(&home).args(["--json", "studies", "list", "--state", "failed"])).stdout;
    assert_eq!(none.trim(), "[]");

    // show (by id and by name), with the convergence plot.
    let svg = dir.path().join("convergence.svg");
    let show = ok(bin(&home).args(["studies", "show", &id, "--plot"]).arg(&svg)).stdout;
    assert_show_matches(&show, &result);
    assert_eq!(
        ok(bin(&home).args(["studies", "show", &name])).stdout,
        show.replace(&format!("wrote {}\n", svg.display()), "")
    );
    let svg_text = std::fs::read_to_string(&svg).expect("svg");
    assert!(svg_text.starts_with("<svg") && svg_text.contains("best objective"), "an SVG with its axis");

    // export: one CSV row per evaluation, the best row equal to the result.
    let csv_path = dir.path().join("trials.csv");
    ok(bin(&home).args(["studies", "export", &id, "--csv"]).arg(&csv_path));
    let mut reader = csv::Reader::from_path(&csv_path).expect("CSV");
    let header = reader.headers().expect("header").clone();
    let col =
        |n: &str| header.iter().position(|h| h == n).unwrap_or_else(|| panic!("no column {n}: {header:?}"));
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.expect("row")).collect();
    assert_eq!(rows.len(), EVALUATIONS);
    let ids: Vec<u64> = rows.iter().map(|r| r[col("id")].parse().expect("id")).collect();
    assert_eq!(ids, (1..=EVALUATIONS as u64).collect::<Vec<_>>());
    let objective = |r: &csv::StringRecord| r[col("objective")].parse::<f64>().expect("objective");
    let best = rows.iter().min_by(|a, b| objective(a).total_cmp(&objective(b))).expect("rows");
    assert_eq!(objective(best), best_objective(&result));
    for (name, expected) in expected_params(&result) {
        assert_eq!(best[col(name)].parse::<f64>().expect("param"), expected, "{name}");
    }
    assert!(rows.iter().all(|r| &r[col("state")] == "complete" && r[col("term.rms")].parse::<f64>().is_ok()));
    let json_path = dir.path().join("trials.json");
    ok(bin(&home).args(["studies", "export", &name, "--json"]).arg(&json_path));
    let exported: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).expect("json")).expect("JSON");
    assert_eq!(exported["study"]["name"], name.as_str());
    assert_eq!(exported["trials"].as_array().map(Vec::len), Some(EVALUATIONS));
    assert_eq!(exported["trials"][0]["params"]["mass_kg"], 1.9);

    // compare: an identical second run is a tie, parameter for parameter.
    let (name2, result2) = tune(&home, &sc, &dir.path().join("out2"));
    assert_ne!(name2, name);
    assert_eq!(expected_params(&result2), expected_params(&result));
    let cmp = ok(bin(&home).args(["studies", "compare", &name, &name2])).stdout;
    assert!(cmp.lines().any(|l| l.starts_with("better: tie")), "{cmp}");
    let delta_line = cmp.lines().find(|l| l.starts_with("best objective")).expect("objective row");
    assert_eq!(delta_line.split_whitespace().last(), Some("0"), "{cmp}");
    let cmp: serde_json::Value =
        serde_json::from_str(&ok(bin(&home).args(["--json", "studies", "compare", &name, &name2])).stdout)
            .expect("JSON");
    assert_eq!(cmp["better"], "tie");
    assert_eq!(cmp["params"].as_array().map(Vec::len), Some(4));

    // rm: gone, and then unknown.
    ok(bin(&home).args(["studies", "rm", &name]));
    let err = fails(bin(&home).args(["studies", "show", &name]), 2);
    assert!(err.contains(&format!("no study {id}")), "{err}");
    let err = fails(bin(&home).args(["studies", "rm", &id]), 2);
    assert!(err.contains(&format!("no study {id}")), "{err}");
    let left: serde_json::Value =
        serde_json::from_str(&ok(bin(&home).args(["--json", "studies", "list"])).stdout).expect("JSON");
    assert_eq!(
        left.as_array().map(|a| a.iter().map(|s| s["name"].clone()).collect::<Vec<_>>()),
        Some(vec![name2.into()])
    );
}

#[test]
fn no_record_records_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let home = dir.path().join("home");
    let sc = scenario(dir.path());
    let run = ok(bin(&home).args(["tune", "formation", "--no-record"]).arg(&sc));
    assert!(!run.stderr.contains("study:"), "{}", run.stderr);
    let list = ok(bin(&home).args(["--json", "studies", "list"])).stdout;
    assert_eq!(list.trim(), "[]");
}

#[test]
fn a_corrupt_store_costs_the_record_not_the_tuning() {
    let dir = tempfile::tempdir().expect("tempdir");
    let home = dir.path().join("home");
    std::fs::create_dir_all(&home).expect("home");
    std::fs::write(home.join("studies.db"), vec![0x5a; 8192]).expect("garbage");
    let sc = scenario(dir.path());
    let out = dir.path().join("out");
    let run = ok(bin(&home).args(["tune", "formation"]).arg(&sc).arg("--out").arg(&out));
    assert!(run.stderr.contains("warning: the study store failed"), "{}", run.stderr);
    assert!(!run.stderr.contains("study:"), "{}", run.stderr);
    assert_eq!(result_json(&out)["result"]["evaluations"], EVALUATIONS);
    // Reading the corrupt store is an error (not an empty list).
    fails(bin(&home).args(["studies", "list"]), 1);
    // An explicit unusable store URL is the same warning.
    let other = dir.path().join("no-such-dir/sub/studies.db");
    let run = ok(bin(&home)
        .args(["tune", "formation", "--store", &format!("sqlite://{}", other.display())])
        .arg(&sc));
    assert!(run.stderr.contains("warning: the study store failed"), "{}", run.stderr);
}

#[test]
fn a_running_study_is_not_removed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("studies.db");
    let url = format!("sqlite://{}", db.display());
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    rt.block_on(async {
        let store = swarmgear_store::open(&url).await.expect("store");
        let study = swarmgear_store::NewStudy {
            id: "0123abcd".into(),
            request_id: String::new(),
            display_name: "running".into(),
            kind: swarmgear_store::StudyKind::Formation,
            labels: [("team".to_owned(), "blue".to_owned())].into(),
            seed: 7,
            request: Vec::new(),
        };
        store.create_study(study).await.expect("create");
        store.mark_running("0123abcd", "formation", 10, false).await.expect("running");
    });
    let home = dir.path().join("unused-home");
    let err = fails(bin(&home).args(["studies", "rm", "studies/0123abcd", "--store", &url]), 2);
    assert!(err.contains("study 0123abcd is running"), "{err}");
    let list =
        ok(bin(&home).args(["--json", "studies", "list", "--label", "team=blue", "--store", &url])).stdout;
    let list: serde_json::Value = serde_json::from_str(&list).expect("JSON");
    assert_eq!(list[0]["state"], "running");
    let list =
        ok(bin(&home).args(["--json", "studies", "list", "--label", "team=red", "--store", &url])).stdout;
    assert_eq!(list.trim(), "[]");
    assert!(!home.exists(), "--store does not touch the default store");
}

/// A `swarmgear-server` on 127.0.0.1:0 with its own store home; killed on drop.
struct Server {
    child: Child,
    url: String,
    _home: tempfile::TempDir,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts the server binary the workspace tests use (`swarmgear_tests::server_binary`: the one
/// `cargo test --workspace` links, never a second build with other features).
fn start_server() -> Server {
    let binary = swarmgear_tests::server_binary().expect("the server binary");
    let home = tempfile::tempdir().expect("tempdir");
    let mut child = Process::new(binary)
        .args(["--addr", "127.0.0.1:0"])
        .env("SWARMGEAR_HOME", home.path())
        .env_remove("SWARMGEAR_STORE")
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("server starts");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut reader = BufReader::new(stdout);
        let mut line = String::new();
        let _ = tx.send(reader.read_line(&mut line).map(|_| line));
        let _ = std::io::copy(&mut reader, &mut std::io::sink());
    });
    let line =
        rx.recv_timeout(Duration::from_secs(30)).expect("the server printed its address").expect("read");
    let addr =
        line.trim().strip_prefix("listening on ").unwrap_or_else(|| panic!("first line {line:?}")).to_owned();
    Server { child, url: format!("http://{addr}"), _home: home }
}

#[test]
fn studies_over_the_server() {
    let server = start_server();
    let dir = tempfile::tempdir().expect("tempdir");
    let home = dir.path().join("client-home");
    let sc = scenario(dir.path());
    let out = dir.path().join("out");
    ok(bin(&home).args(["--server", &server.url, "tune", "formation"]).arg(&sc).arg("--out").arg(&out));
    let result = result_json(&out);
    assert!(!home.join("studies.db").exists(), "a --server run is recorded by the server only");

    let list = ok(bin(&home).args(["--server", &server.url, "--json", "studies", "list"])).stdout;
    let list: serde_json::Value = serde_json::from_str(&list).expect("JSON");
    let studies = list.as_array().expect("array");
    assert_eq!(studies.len(), 1, "{list}");
    assert_eq!(studies[0]["kind"], "formation");
    assert_eq!(studies[0]["state"], "succeeded");
    assert_eq!(studies[0]["evaluations"], EVALUATIONS);
    let name = studies[0]["name"].as_str().expect("name").to_owned();
    let table = ok(bin(&home).args(["--server", &server.url, "studies", "list"])).stdout;
    assert!(table.lines().nth(1).is_some_and(|l| l.starts_with(&name)), "{table}");

    let show = ok(bin(&home).args(["--server", &server.url, "studies", "show", &name])).stdout;
    assert_show_matches(&show, &result);
    let csv_path = dir.path().join("remote.csv");
    ok(bin(&home).args(["--server", &server.url, "studies", "export", &name, "--csv"]).arg(&csv_path));
    assert_eq!(csv::Reader::from_path(&csv_path).expect("csv").records().count(), EVALUATIONS);

    let err = fails(bin(&home).args(["--server", &server.url, "studies", "show", "0123abcd"]), 2);
    assert!(err.contains("no study 0123abcd"), "{err}");
    ok(bin(&home).args(["--server", &server.url, "studies", "rm", &name]));
    let list = ok(bin(&home).args(["--server", &server.url, "--json", "studies", "list"])).stdout;
    assert_eq!(list.trim(), "[]");
}

#[test]
fn the_dashboard_command_serves_the_local_store_read_only() {
    let home = tempfile::tempdir().expect("tempdir");
    let sc = scenario(home.path());
    let (name, result) = tune(home.path(), &sc, &home.path().join("out"));
    let mut child = Process::new(env!("CARGO_BIN_EXE_swarmgear"))
        .args(["dashboard", "--listen", "127.0.0.1:0"])
        .env("SWARMGEAR_HOME", home.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("dashboard starts");
    let mut line = String::new();
    // Kept open until the end: the command's stdout must not turn into a broken pipe.
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
    stdout.read_line(&mut line).expect("the URL line");
    let addr = line
        .trim()
        .strip_prefix("http://")
        .and_then(|a| a.strip_suffix('/'))
        .expect("an http URL")
        .to_owned();

    let (status, study) = swarmgear_tests::http::request(&addr, "GET", &format!("/api/v1/{name}"), None);
    assert_eq!(status, 200, "{study}");
    assert_eq!(
        study["bestObjective"].as_f64(),
        Some(best_objective(&result)),
        "the store's best is the tuning's"
    );
    let (_, info) = swarmgear_tests::http::request(&addr, "GET", "/api/v1/info", None);
    assert_eq!(info["changesAllowed"], false);
    let (status, _) = swarmgear_tests::http::request(&addr, "DELETE", &format!("/api/v1/{name}"), None);
    assert_eq!(status, 403, "read-only: nothing is deleted");
    let (status, _) = swarmgear_tests::http::request(&addr, "GET", &format!("/api/v1/{name}"), None);
    assert_eq!(status, 200, "the study is still there");
    drop(stdout);
    let _ = child.kill();
    let _ = child.wait();
}
