//! `swarmgear request`: the encoded wire requests decode as the contract's messages and carry
//! the scenario files' values (read here from the TOML text, not from the code that built them).

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use prost::Message;
use swarmgear_proto::v1;

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn request(args: &[&str]) -> Vec<u8> {
    let out = Command::cargo_bin("swarmgear")
        .expect("binary built")
        .arg("request")
        .args(args)
        .output()
        .expect("runs");
    assert!(out.status.success(), "failed: {}", String::from_utf8_lossy(&out.stderr));
    out.stdout
}

#[test]
fn paper_square_formation_request_carries_the_scenario() {
    let scenario = examples().join("paper-square.toml");
    let bytes = request(&["formation", scenario.to_str().expect("utf-8 path")]);
    let r = v1::TuneFormationRequest::decode(bytes.as_slice()).expect("a TuneFormationRequest");
    assert_eq!(r.seed, 0);
    let swarm = r.swarm.expect("swarm");
    let Some(v1::topology::Kind::Preset(preset)) = swarm.topology.and_then(|t| t.kind) else {
        panic!("a preset topology");
    };
    assert_eq!(preset.preset, v1::TopologyPreset::Star as i32);
    assert_eq!(preset.followers, 3);
    // `shape = "circle"`, `count = 3`, `radius = 0.6`, `start_deg = 90`.
    let Some(v1::formation::Kind::Offsets(list)) = swarm.formation.and_then(|f| f.kind) else {
        panic!("explicit offsets");
    };
    assert_eq!(list.offsets.len(), 3);
    for o in &list.offsets {
        assert!(((o.x * o.x + o.y * o.y).sqrt() - 0.6).abs() < 1e-12, "{o:?}");
    }
    assert!((list.offsets[0].x).abs() < 1e-12 && (list.offsets[0].y - 0.6).abs() < 1e-12);
    // `[drone] omega = 3.8, zeta = 0.6, latency = 0.05`.
    let drone = swarm.drone.expect("drone");
    assert_eq!(drone.omega_d_rad_s, Some(3.8));
    assert_eq!(drone.zeta_d, Some(0.6));
    assert_eq!(drone.latency_s, Some(0.05));
    // `[tune] evaluations = 200`.
    let budget = r.tuning.and_then(|t| t.budget).expect("budget");
    assert_eq!(budget.evaluations, Some(200));
    // The paper square: 1 m side at 1 m altitude, whatever form the wire carries it in.
    let leader = r.leader.and_then(|l| l.kind).expect("leader");
    match leader {
        v1::trajectory::Kind::Samples(s) => {
            let max_x = s.samples.iter().map(|p| p.x).fold(f64::MIN, f64::max);
            assert!((max_x - 1.0).abs() < 1e-9, "side {max_x}");
            assert!(s.samples.iter().all(|p| (p.z - 1.0).abs() < 1e-12));
        }
        v1::trajectory::Kind::PaperSquare(_) => {}
        other => panic!("not the paper square: {other:?}"),
    }
}

#[test]
fn seed_override_and_out_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("req.bin");
    let scenario = examples().join("paper-square.toml");
    let stdout = request(&[
        "formation",
        scenario.to_str().expect("utf-8 path"),
        "--seed",
        "7",
        "--out",
        out.to_str().expect("utf-8 path"),
        "--quiet",
    ]);
    assert!(stdout.is_empty(), "nothing on stdout with --out --quiet");
    let r =
        v1::TuneFormationRequest::decode(std::fs::read(&out).expect("written").as_slice()).expect("decodes");
    assert_eq!(r.seed, 7);
}

#[test]
fn gait_and_mission_requests_decode() {
    let walk = examples().join("walk-type2.toml");
    let r = v1::TuneGaitRequest::decode(request(&["gait", walk.to_str().expect("utf-8")]).as_slice())
        .expect("a TuneGaitRequest");
    assert_eq!(r.seed, 1);
    // `distance = 1.0`, `torque_margin = 0.8`.
    let w = r.walk.expect("walk");
    assert_eq!(w.distance_m, Some(1.0));
    assert_eq!(w.torque_margin, Some(0.8));
    let mission = examples().join("mission-walk-star.toml");
    let r =
        v1::TuneMissionRequest::decode(request(&["mission", mission.to_str().expect("utf-8")]).as_slice())
            .expect("a TuneMissionRequest");
    assert_eq!(r.seed, 2);
    assert_eq!(r.drone_schedule.expect("schedule options").system_ids, [1, 2, 3]);
}

#[test]
fn a_bad_scenario_is_bad_input_and_server_is_ignored() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\n[drone]\nomegaa = 1.0\n").expect("write");
    let out = Command::cargo_bin("swarmgear")
        .expect("binary built")
        .args(["request", "formation", bad.to_str().expect("utf-8")])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("omegaa"));
    // Nothing is sent: an unreachable server changes nothing.
    let scenario = examples().join("paper-square.toml");
    let out = Command::cargo_bin("swarmgear")
        .expect("binary built")
        .env("SWARMGEAR_SERVER", "http://127.0.0.1:1")
        .args(["request", "formation", scenario.to_str().expect("utf-8")])
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(v1::TuneFormationRequest::decode(out.stdout.as_slice()).is_ok());
}
