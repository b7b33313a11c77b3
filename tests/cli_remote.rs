//! The CLI's `--server` mode end to end: the built `swarmgear` binary run in-process and against
//! the real server on loopback on the same scenario and seed, their JSON results (every number,
//! every key) and their written files compared; a value the server refuses is exit 2 with the
//! field violation printed.

use std::path::{Path, PathBuf};
use std::process::Command;

use swarmgear_tests::ServerProcess;

/// The `swarmgear` binary (built once per test run, shared with the other CLI tests).
fn cli_binary() -> PathBuf {
    swarmgear_tests::swarmgear_binary().expect("the swarmgear binary builds")
}

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/paper-square.toml")
}

/// Runs the CLI with `args`, returns (exit code, parsed JSON stdout or Null, stderr).
fn run(args: &[&str]) -> (i32, serde_json::Value, String) {
    let out = Command::new(cli_binary()).args(args).output().expect("swarmgear runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let json = serde_json::from_str(stdout.trim()).unwrap_or(serde_json::Value::Null);
    (out.status.code().unwrap_or(-1), json, String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Asserts two JSON trees have the same keys everywhere and numbers equal to 1e-9 (relative,
/// absolute below 1); `path` names the spot on failure.
fn same_json(a: &serde_json::Value, b: &serde_json::Value, path: &str) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let (kx, ky): (Vec<_>, Vec<_>) = (x.keys().collect(), y.keys().collect());
            assert_eq!(kx, ky, "keys at {path}");
            for (k, v) in x {
                same_json(v, &y[k], &format!("{path}.{k}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "length at {path}");
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                same_json(u, v, &format!("{path}[{i}]"));
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap_or(f64::NAN), y.as_f64().unwrap_or(f64::NAN));
            assert!((x - y).abs() <= 1e-9 * x.abs().max(1.0), "{path}: in-process {x} vs remote {y}");
        }
        _ => assert_eq!(a, b, "at {path}"),
    }
}

fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut v = v;
    for k in path {
        v = &v[*k];
    }
    v.as_f64().unwrap_or_else(|| panic!("{path:?} is not a number: {v}"))
}

#[test]
fn remote_simulate_matches_in_process() {
    let server = ServerProcess::start(&["--token", "t0k"]).expect("server starts");
    let url = server.endpoint();
    let sc = scenario();
    let sc = sc.to_str().expect("utf-8 path");
    let (code, local, err) = run(&["simulate", sc, "--seed", "7", "--json"]);
    assert_eq!(code, 0, "in-process failed: {err}");
    let (code, remote, err) =
        run(&["simulate", sc, "--seed", "7", "--json", "--server", &url, "--token", "t0k"]);
    assert_eq!(code, 0, "remote failed: {err}");
    assert!(remote["meta"]["engine"].as_str().is_some_and(|e| e.starts_with("remote")));
    for path in [
        &["result", "swarm", "anchor", "rms_norm"][..],
        &["result", "swarm", "anchor", "max_norm"],
        &["result", "swarm", "max_speed"],
        &["result", "swarm", "mean_speed"],
        &["result", "swarm", "leader_max_speed"],
    ] {
        let (a, b) = (num(&local, path), num(&remote, path));
        assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "{path:?}: in-process {a} vs remote {b}");
    }

    // The whole result has the in-process schema and numbers.
    same_json(&local["result"], &remote["result"], "result");

    // A wrong token is a server error (exit 1) with the status printed.
    let (code, _, err) = run(&["simulate", sc, "--json", "--server", &url, "--token", "wrong"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("Unauthenticated"), "{err}");
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `tune formation` on paper-square: in-process and remote on the same seed write the same
/// parameters, metrics, objective, starts and paper-set comparison, the same drone schedule and
/// the same kind of plot.
#[test]
fn remote_tune_formation_matches_in_process() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let url = server.endpoint();
    let sc = scenario();
    let sc = sc.to_str().expect("utf-8 path");
    let dir = std::env::temp_dir().join(format!("swarmgear-cli-remote-{}", std::process::id()));
    let (local_dir, remote_dir) = (dir.join("local"), dir.join("remote"));
    let out = |d: &Path| d.to_str().expect("utf-8 path").to_owned();
    let (l_out, r_out) = (out(&local_dir), out(&remote_dir));
    let (l_plot, r_plot) = (out(&local_dir.join("run.svg")), out(&remote_dir.join("run.svg")));
    let args = |o: &str, p: &str| {
        vec!["tune", "formation", sc, "--seed", "3", "--json", "--out", o, "--plot", p]
            .into_iter()
            .map(str::to_owned)
            .collect::<Vec<_>>()
    };
    let local_args = args(&l_out, &l_plot);
    let (code, local, err) = run(&local_args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 0, "in-process failed: {err}");
    let mut remote_args = args(&r_out, &r_plot);
    remote_args.extend(["--server".to_owned(), url.clone()]);
    let (code, remote, err) = run(&remote_args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 0, "remote failed: {err}");

    assert!(remote["meta"]["engine"].as_str().is_some_and(|e| e.starts_with("remote")));
    same_json(&local["parameters"], &remote["parameters"], "parameters");
    same_json(&local["result"], &remote["result"], "result");
    assert!(num(&remote, &["result", "reference", "best", "terms", "total"]) > 0.0, "paper set compared");
    // Nelder–Mead may converge before the scenario's 200 evaluations.
    let evaluations = num(&remote, &["result", "evaluations"]);
    assert!(evaluations > 0.0 && evaluations <= 200.0, "{evaluations} evaluations");
    // Same files, same schedule (built from the same run by the same code).
    let names = |v: &serde_json::Value| -> Vec<String> {
        v["files"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|f| f.as_str())
            .filter_map(|f| Path::new(f).file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect()
    };
    assert_eq!(names(&local), names(&remote));
    assert_eq!(read(&local_dir.join("drones.csv")), read(&remote_dir.join("drones.csv")));
    let (lr, rr): (serde_json::Value, serde_json::Value) = (
        serde_json::from_str(&read(&local_dir.join("result.json"))).expect("JSON"),
        serde_json::from_str(&read(&remote_dir.join("result.json"))).expect("JSON"),
    );
    same_json(&lr["result"], &rr["result"], "result.json");
    assert!(read(&remote_dir.join("run.svg")).starts_with("<svg"), "the remote plot is an SVG");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A scenario the CLI accepts but this server refuses (a follower limit below the scenario's
/// three): the quota violation is printed as `limit: description` and the exit is an error, not a
/// silent local run. The same scenario with a `[safety]` barrier rate above 1 1/s (the model's λ)
/// goes over the wire and runs.
#[test]
fn a_server_limit_is_printed_and_a_safety_filter_goes_remote() {
    let server = ServerProcess::start(&["--max-followers", "2"]).expect("server starts");
    let url = server.endpoint();
    let (code, _, err) = run(&["tune", "formation", scenario().to_str().expect("utf-8"), "--server", &url]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("ResourceExhausted"), "{err}");
    assert!(err.lines().any(|l| l.starts_with("max_followers: ")), "no quota line in {err:?}");

    let server = ServerProcess::start(&[]).expect("server starts");
    let url = server.endpoint();
    let text = read(&scenario()) + "\n[safety]\nd_min = 0.3\nbarrier_rate = 2.0\n";
    let path = std::env::temp_dir().join(format!("swarmgear-safety-{}.toml", std::process::id()));
    std::fs::write(&path, text).expect("writes the scenario");
    let p = path.to_str().expect("utf-8 path");
    let (code, _, err) = run(&["simulate", p, "--server", &url]);
    assert_eq!(code, 0, "{err}");
    let _ = std::fs::remove_file(&path);
}
