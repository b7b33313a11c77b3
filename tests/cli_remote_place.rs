//! `swarmgear place` in-process and with `--server` on the same scenario: equal `result.json`
//! numbers, and an infeasible scenario exits 3 both ways.

use std::path::{Path, PathBuf};
use std::process::Command;

use swarmgear_tests::ServerProcess;

/// The `swarmgear` binary (built once per test run, shared with the other CLI tests).
fn cli() -> PathBuf {
    swarmgear_tests::swarmgear_binary().expect("the swarmgear binary builds")
}

/// A fresh directory for this test's files.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("swarmgear-cli-remote-place-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// paper-square with a `[place]` section appended.
fn scenario(dir: &Path, name: &str, place: &str) -> PathBuf {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/paper-square.toml");
    let text = std::fs::read_to_string(base).expect("example scenario");
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("{text}\n[place]\n{place}\n")).expect("scenario written");
    path
}

/// Runs `swarmgear place` (with `extra` arguments); exit code, stderr and the result.json if any.
fn place(sc: &Path, out: &Path, extra: &[&str]) -> (i32, String, serde_json::Value) {
    let output = Command::new(cli())
        .arg("place")
        .arg(sc)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(extra)
        .output()
        .expect("swarmgear runs");
    let json = std::fs::read_to_string(out.join("result.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    (output.status.code().unwrap_or(-1), String::from_utf8_lossy(&output.stderr).into_owned(), json)
}

/// Every number under `v`, with its path, in document order.
fn numbers(v: &serde_json::Value, at: &str, out: &mut Vec<(String, f64)>) {
    match v {
        serde_json::Value::Number(n) => out.push((at.to_owned(), n.as_f64().unwrap_or(f64::NAN))),
        serde_json::Value::Array(a) => {
            for (k, x) in a.iter().enumerate() {
                numbers(x, &format!("{at}[{k}]"), out);
            }
        }
        serde_json::Value::Object(o) => {
            for (k, x) in o {
                numbers(x, &format!("{at}.{k}"), out);
            }
        }
        _ => {}
    }
}

#[test]
fn remote_place_equals_in_process_and_infeasible_exits_3_both_ways() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let url = server.endpoint();
    let dir = scratch("main");
    // The range cone, a keep-in half-space and the altitude band all move the template.
    let squeezed = scenario(
        &dir,
        "squeezed",
        "d_min = 0.5\nmax_range = 0.5\naltitude = [0.9, 1.05]\nleader = [0.0, 0.0, 1.0]\n\
         keep_in = [[0.0, 1.0, 0.0, 0.4]]",
    );
    let (code, err, local) = place(&squeezed, &dir.join("local"), &[]);
    assert_eq!(code, 0, "in-process failed: {err}");
    let (code, err, remote) = place(&squeezed, &dir.join("remote"), &["--server", &url]);
    assert_eq!(code, 0, "remote failed: {err}");
    assert_eq!(local["meta"]["engine"], "in-process");
    assert_eq!(remote["meta"]["engine"], format!("remote {url}"));

    let (mut a, mut b) = (Vec::new(), Vec::new());
    numbers(&local["result"], "result", &mut a);
    numbers(&remote["result"], "result", &mut b);
    let names = |v: &[(String, f64)]| v.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "the same result fields");
    assert!(a.iter().any(|(p, _)| p == "result.objective"));
    assert!(a.iter().any(|(p, _)| p.starts_with("result.placement.slots")));
    for ((path, x), (_, y)) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-9 * x.abs().max(1.0), "{path}: in-process {x} vs remote {y}");
    }
    let objective = local["result"]["objective"].as_f64().expect("objective");
    assert!(objective > 0.01, "the constraints must move the slots (objective {objective} m²)");

    // One slot band 4 m above the leader, but at most 0.5 m away from it.
    let infeasible =
        scenario(&dir, "infeasible", "max_range = 0.5\naltitude = [5.0, 6.0]\nleader = [0.0, 0.0, 1.0]");
    let (code, local_err, _) = place(&infeasible, &dir.join("local-inf"), &[]);
    assert_eq!(code, 3, "in-process: {local_err}");
    let (code, remote_err, _) = place(&infeasible, &dir.join("remote-inf"), &["--server", &url]);
    assert_eq!(code, 3, "remote: {remote_err}");
    assert_eq!(local_err, remote_err, "the same message both ways");
    assert!(local_err.contains("Range") && local_err.contains("Altitude"), "{local_err}");
    let _ = std::fs::remove_dir_all(&dir);
}
