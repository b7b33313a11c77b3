//! `tune formation` over an ensemble and `tune leave-one-drone-out` end to end on the
//! robust-square example (small budgets): the sampled fleets are reported, every drone of the
//! calibration is left out once, and both tunings are scored on it.

use std::path::{Path, PathBuf};

use assert_cmd::Command;

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// robust-square with a small budget, its model file named by absolute path.
fn small(dir: &Path) -> PathBuf {
    let model = examples().join("models/swarmtouch-cascade.json");
    let text = std::fs::read_to_string(examples().join("robust-square.toml"))
        .expect("example")
        .replace("\"models/swarmtouch-cascade.json\"", &format!("{:?}", model.display().to_string()))
        .replace("evaluations = 200", "evaluations = 24\nreference_evaluations = 0")
        .replace("ensemble_samples = 8", "ensemble_samples = 3");
    let path = dir.join("robust-square.toml");
    std::fs::write(&path, text).expect("write");
    path
}

fn json(args: &[&str]) -> serde_json::Value {
    let out = Command::cargo_bin("swarmgear").expect("binary").args(args).output().expect("runs");
    assert!(out.status.success(), "failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON value")
}

#[test]
fn robust_tuning_reports_its_fleets_and_leave_one_drone_out_every_drone() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = small(dir.path());
    let sc = sc.to_str().expect("utf8");
    let v = json(&["--no-record", "tune", "formation", sc, "--json"]);
    let fleets = v["result"]["best"]["fleets"].as_array().expect("fleets");
    assert_eq!(fleets.len(), 3);
    for f in fleets {
        let members = f["members"].as_array().expect("members");
        assert!(members.len() == 3 && members.iter().all(|m| m.as_u64().expect("index") < 12), "{f}");
    }
    let v = json(&["--no-record", "tune", "leave-one-drone-out", sc, "--json"]);
    let folds = v["result"].as_array().expect("folds");
    let drones: Vec<&str> = folds.iter().map(|f| f["drone"].as_str().expect("drone")).collect();
    assert_eq!(drones, ["cf1", "cf2", "cf3"]);
    for f in folds {
        for side in ["robust", "single"] {
            let t = &f[side];
            assert!(t["unseen_objective"].as_f64().expect("objective").is_finite(), "{t}");
            assert_eq!(t["unseen"].as_array().expect("unseen fleets").len(), 3);
        }
    }
    // Without an ensemble the comparison is bad input naming the key (exit 2).
    let plain = std::fs::read_to_string(sc).expect("read").replace("ensemble = ", "# ensemble = ");
    let plain_path = dir.path().join("plain.toml");
    std::fs::write(&plain_path, plain.replace("risk = \"mean\"\nensemble_samples = 3\n", "")).expect("write");
    let out = Command::cargo_bin("swarmgear")
        .expect("binary")
        .args(["--no-record", "tune", "leave-one-drone-out", plain_path.to_str().expect("utf8")])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("drone.ensemble"));
}
