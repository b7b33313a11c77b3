//! `swarmgear --server URL tune gait|mission`: the real CLI binary in-process and against the
//! real server on the same scenario (an example with a small `[tune]` budget appended) and
//! seed; the result.json files have the same schema and the same numbers, and the schedules
//! written are the same.

use std::path::{Path, PathBuf};
use std::process::Command;

use swarmgear_tests::{ServerProcess, swarmgear_binary};

/// A scratch directory for one test, emptied first.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("swarmgear-cli-remote-gait-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// The example scenario with `extra` TOML appended, written into `dir`.
fn scenario(example: &str, extra: &str, dir: &Path) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples").join(example);
    let text = std::fs::read_to_string(&path).expect("example readable");
    let out = dir.join(example);
    std::fs::write(&out, format!("{text}\n{extra}")).expect("scenario written");
    out
}

/// Runs the CLI; returns the exit code and stderr.
fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(swarmgear_binary().expect("swarmgear builds")).args(args).output().expect("runs");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn result_json(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("result.json")).expect("result.json written");
    serde_json::from_str(&text).expect("result.json parses")
}

/// Same shape and, within 1e-9, the same numbers; `skip` lists paths (joined by `.`) that may
/// differ in value (not in presence).
fn same(a: &serde_json::Value, b: &serde_json::Value, at: &str, skip: &[&str]) {
    use serde_json::Value;
    if skip.contains(&at) {
        return;
    }
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let kx: Vec<_> = x.keys().collect();
            let ky: Vec<_> = y.keys().collect();
            assert_eq!(kx, ky, "keys at {at}");
            for (k, v) in x {
                same(v, &y[k], &format!("{at}.{k}"), skip);
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "length at {at}");
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                same(u, v, &format!("{at}[{i}]"), skip);
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap_or(f64::NAN), y.as_f64().unwrap_or(f64::NAN));
            assert!((x - y).abs() <= 1e-9 * x.abs().max(1.0), "{at}: in-process {x} vs remote {y}");
        }
        _ => assert_eq!(a, b, "at {at}"),
    }
}

/// Tunes `scenario` in-process and remotely; compares result.json and the written files.
fn compare(
    target: &str,
    scenario: &Path,
    dir: &Path,
    skip: &[&str],
) -> (serde_json::Value, serde_json::Value) {
    let server = ServerProcess::start(&[]).expect("server starts");
    let url = server.endpoint();
    let sc = scenario.to_str().expect("utf-8 path");
    let (local_dir, remote_dir) = (dir.join("local"), dir.join("remote"));
    let (ld, rd) = (local_dir.to_str().expect("utf-8"), remote_dir.to_str().expect("utf-8"));
    let (code, err) = run(&["tune", target, sc, "--quiet", "--out", ld]);
    assert_eq!(code, 0, "in-process failed: {err}");
    let (code, err) = run(&["tune", target, sc, "--quiet", "--out", rd, "--server", &url]);
    assert_eq!(code, 0, "remote failed: {err}");
    let (local, remote) = (result_json(&local_dir), result_json(&remote_dir));
    assert!(remote["meta"]["engine"].as_str().is_some_and(|e| e.starts_with("remote")), "{}", remote["meta"]);
    same(&local["parameters"], &remote["parameters"], "parameters", &[]);
    same(&local["result"], &remote["result"], "result", skip);
    let files = |d: &Path| {
        let mut names: Vec<String> = std::fs::read_dir(d)
            .expect("out dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    };
    assert_eq!(files(&local_dir), files(&remote_dir));
    for name in files(&local_dir).iter().filter(|n| n.ends_with(".csv")) {
        let read = |d: &Path| std::fs::read_to_string(d.join(name)).expect("csv readable");
        assert_eq!(read(&local_dir), read(&remote_dir), "{name} differs");
    }
    (local, remote)
}

#[test]
fn remote_gait_tuning_matches_in_process() {
    let dir = scratch("gait");
    let sc = scenario("walk-type2.toml", "[tune]\nevaluations = 8\nstarts = 1\ngaits = [2]\n", &dir);
    let (local, _) = compare("gait", &sc, &dir, &[]);
    // The tuned gait is feasible and at least as good as the paper's best (its first start).
    let best = local["result"]["best"]["cost"].as_f64().expect("best cost");
    let paper = local["result"]["paper_best"]["cost"].as_f64().expect("paper cost");
    assert!(best <= paper + 1e-12, "tuned {best} vs paper's {paper}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn remote_mission_tuning_matches_in_process() {
    let dir = scratch("mission");
    let extra = "[tune]\nevaluations = 8\nstarts = 1\ngaits = [2]\nreference_evaluations = 0\n";
    let sc = scenario("mission-walk-star.toml", extra, &dir);
    // The formation stage's description names the solver on the server.
    let (local, remote) = compare("mission", &sc, &dir, &["result.formation.source"]);
    assert!(local["result"]["tuned"]["figures"]["overall"]["rmse_m"].as_f64().is_some_and(|v| v > 0.0));
    assert!(
        remote["result"]["formation"]["source"].as_str().is_some_and(|s| s.starts_with("formation tuner"))
    );
    let _ = std::fs::remove_dir_all(&dir);
}
