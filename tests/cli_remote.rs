//! The CLI's `--server` mode end to end: the built `swarmgear` binary run in-process and against
//! the real server on loopback on the same scenario and seed, their JSON results compared.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use swarmgear_tests::ServerProcess;

/// Builds the `swarmgear` binary once (the same way `server_binary` builds the server).
fn cli_binary() -> PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    BUILT
        .get_or_init(|| {
            let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
            let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
            let status = Command::new(cargo)
                .args([
                    "build",
                    "--locked",
                    "-p",
                    "swarmgear-client",
                    "--bin",
                    "swarmgear",
                    "--manifest-path",
                ])
                .arg(&manifest)
                .status()
                .expect("cargo runs");
            assert!(status.success(), "building swarmgear failed: {status}");
            let target = std::env::var_os("CARGO_TARGET_DIR")
                .map_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../target"), PathBuf::from);
            target.join("debug").join(format!("swarmgear{}", std::env::consts::EXE_SUFFIX))
        })
        .clone()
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

    // A wrong token is a server error (exit 1) with the status printed.
    let (code, _, err) = run(&["simulate", sc, "--json", "--server", &url, "--token", "wrong"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("Unauthenticated"), "{err}");
}
