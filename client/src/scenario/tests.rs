//! Scenario parsing: the examples load, bad input names its key and line.

use std::path::{Path, PathBuf};

use swarmgear_model::swarm::{Controller, paper_square_offsets};
use swarmgear_model::topology::TopologyKind;

use super::{Scenario, ScenarioError};

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::parse(text, Path::new("/tmp/test.toml"))
}

fn invalid(text: &str) -> (String, usize, String) {
    match parse(text) {
        Err(ScenarioError::Invalid { key, line, message, .. }) => (key, line, message),
        other => panic!("expected an Invalid error, got {other:?}"),
    }
}

#[test]
fn paper_square_example_is_the_spec_scenario() {
    let s = Scenario::load(&examples().join("paper-square.toml")).expect("loads");
    let sw = s.swarm.expect("a swarm");
    assert_eq!(sw.leader.len(), 857);
    assert_eq!(sw.offsets.len(), 3);
    for (a, b) in sw.offsets.iter().zip(paper_square_offsets()) {
        assert!((a - b).norm() < 1e-12, "{a:?} vs {b:?}");
    }
    assert!((sw.dt - 0.025).abs() < 1e-12);
    match sw.controller {
        Controller::Impedance { params, topology } => {
            assert_eq!(topology.kind(), TopologyKind::Star);
            assert!((params.m - 1.9).abs() < 1e-12 && (params.d - 12.6).abs() < 1e-12);
            assert!((params.k - 20.88).abs() < 1e-12 && (params.kv + 12.0).abs() < 1e-12);
        }
        Controller::Apf(_) => panic!("impedance expected"),
    }
    assert_eq!(s.tune.evaluations, Some(200));
}

#[test]
fn every_example_loads() {
    for name in ["paper-square", "walk-type1", "walk-type2", "lawnmower-12", "mission-walk-star"] {
        let s = Scenario::load(&examples().join(format!("{name}.toml")))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.name, name);
    }
    let lawn = Scenario::load(&examples().join("lawnmower-12.toml")).expect("loads");
    assert_eq!(lawn.swarm.expect("swarm").offsets.len(), 12);
    assert!(lawn.safety.is_some());
}

#[test]
fn unknown_key_names_the_key_and_line() {
    let err = parse("seed = 1\n[drone]\nomega = 3.0\nomegaa = 2.0\n").expect_err("unknown key");
    let msg = err.to_string();
    assert!(msg.contains("omegaa"), "{msg}");
    assert!(msg.contains("line 4"), "{msg}");
}

#[test]
fn nan_and_infinity_are_rejected_with_their_key() {
    let (key, line, _) =
        invalid("[leader]\ngenerator = \"paper_square\"\n[formation]\noffsets = [[0.0, nan, 0.0]]\n");
    assert_eq!((key.as_str(), line), ("formation.offsets[0][1]", 4));
    let (key, line, _) = invalid("[gait]\nbeta_init_deg = inf\n");
    assert_eq!((key.as_str(), line), ("gait.beta_init_deg", 2));
}

#[test]
fn out_of_range_values_name_their_key() {
    let base =
        "[leader]\ngenerator = \"paper_square\"\n[formation]\nshape = \"circle\"\ncount = 3\nradius = 0.6\n";
    let (key, line, msg) = invalid(&format!("{base}[drone]\nomega = -1.0\n"));
    assert_eq!((key.as_str(), line), ("drone.omega", 8), "{msg}");
    let (key, _, _) = invalid(&format!("{base}[controller]\nkind = \"impedance\"\nk_att = 1.0\n"));
    assert_eq!(key, "controller.k_att");
    let (key, _, _) = invalid("[gait]\ntype = 3\n");
    assert_eq!(key, "gait.type");
    let (key, _, _) = invalid("[gait]\nbeta_init_deg = 5.0\n");
    assert_eq!(key, "gait.beta_init_deg");
    let (key, _, _) = invalid(
        "[leader]\ngenerator = \"line\"\nstart = [0.0, 0.0, 1.0]\n[formation]\nshape = \"circle\"\ncount = 2\nradius = 1.0\n",
    );
    assert_eq!(key, "leader.end");
    let (key, _, _) = invalid(
        "[leader]\ngenerator = \"paper_square\"\nlength = 3.0\n[formation]\noffsets = [[1.0, 0.0, 0.0]]\n",
    );
    assert_eq!(key, "leader.length");
    let (key, _, _) = invalid("[leader]\ngenerator = \"spiral\"\n[formation]\noffsets = [[1.0, 0.0, 0.0]]\n");
    assert_eq!(key, "leader.generator");
}

#[test]
fn csv_trajectories_load_and_report_bad_lines() {
    let dir = tempfile::tempdir().expect("tempdir");
    let good = dir.path().join("mocap.csv");
    std::fs::write(&good, "t,x,y,z,yaw\n0.0,0,0,1,0\n0.5,0.1,0,1,0.1\n1.0,0.2,0,1,0.2\n").expect("write");
    let sc = dir.path().join("s.toml");
    let toml =
        "[leader]\ngenerator = \"csv\"\npath = \"mocap.csv\"\n[formation]\noffsets = [[0.0, 1.0, 0.0]]\n";
    std::fs::write(&sc, toml).expect("write");
    let s = Scenario::load(&sc).expect("loads");
    let leader = &s.swarm.expect("swarm").leader;
    assert_eq!(leader.len(), 3);
    assert!(leader.yaws().is_some());

    std::fs::write(&good, "t,x,y,z\n0.0,0,0,1\n0.5,0.1,0,1\n0.4,0.2,0,1\n").expect("write");
    match Scenario::load(&sc) {
        Err(ScenarioError::Csv { line, message, .. }) => {
            assert_eq!(line, 4, "{message}");
            assert!(message.contains("increase"), "{message}");
        }
        other => panic!("expected a CSV error, got {other:?}"),
    }
    std::fs::write(&good, "0.0,0,0,1\n0.5,NaN,0,1\n").expect("write");
    match Scenario::load(&sc) {
        Err(ScenarioError::Csv { line, message, .. }) => assert_eq!(line, 2, "{message}"),
        other => panic!("expected a CSV error, got {other:?}"),
    }
}

#[test]
fn shapes_make_the_expected_offsets() {
    let s = parse("[leader]\ngenerator = \"paper_square\"\n[formation]\nshape = \"grid\"\ncount = 5\ncolumns = 3\nspacing = 1.0\naltitude = 0.5\n").expect("ok");
    let o = s.swarm.expect("swarm").offsets;
    assert_eq!(o.len(), 5);
    assert!(o.iter().all(|p| (p.z - 0.5).abs() < 1e-12));
    // Pairwise at least one spacing apart.
    for i in 0..o.len() {
        for j in i + 1..o.len() {
            assert!((o[i] - o[j]).norm() >= 1.0 - 1e-12);
        }
    }
}

#[test]
fn the_safety_strategy_is_chosen_by_name_and_a_bad_one_names_its_key() {
    use swarmgear_optimizer::placement::FilterStrategy;
    let base = include_str!("../../../examples/lawnmower-12.toml");
    let with = |value: &str| base.replace("[safety]\n", &format!("[safety]\nstrategy = \"{value}\"\n"));
    let strategy = |sc: &Scenario| sc.safety.as_ref().expect("filter on").strategy;
    assert_eq!(strategy(&parse(base).expect("parses")), FilterStrategy::Decomposed);
    assert_eq!(strategy(&parse(&with("decentralized")).expect("parses")), FilterStrategy::Decentralized);
    let (key, line, message) = invalid(&with("greedy"));
    assert_eq!(key, "safety.strategy");
    assert!(line > 0 && message.contains("greedy"), "{line}: {message}");
}

#[test]
fn walker_fidelity_selects_the_walker_and_bad_values_name_their_key() {
    use swarmgear_optimizer::gait_tuning::WalkerFidelity;
    let base = "[gait]\ntype = 2\nsteps = 1\n";
    let kin = parse(base).expect("parses");
    assert_eq!(kin.walk.as_ref().expect("walk").fidelity, WalkerFidelity::Kinematic);
    let phys = parse(&format!("{base}[walker]\nfidelity = \"physics\"\nfriction = 0.3\n")).expect("parses");
    let w = phys.walk.expect("walk");
    assert_eq!(w.fidelity, WalkerFidelity::Physics);
    assert_eq!(w.physics.friction, 0.3);
    let (key, _, message) = invalid(&format!("{base}[walker]\nfidelity = \"warp\"\n"));
    assert_eq!(key, "walker.fidelity", "{message}");
    let (key, _, _) = invalid(&format!("{base}[walker]\nfriction = 0.3\n"));
    assert_eq!(key, "walker.friction");
    let (key, _, _) = invalid(&format!("{base}[walker]\nfidelity = \"physics\"\nfriction = -1.0\n"));
    assert_eq!(key, "walker.friction");
}

#[test]
fn robust_square_flies_the_calibrated_drones_with_their_noise() {
    use swarmgear_model::swarm::FollowerModel;
    use swarmgear_optimizer::formation::Risk;
    let s = Scenario::load(&examples().join("robust-square.toml")).expect("loads");
    let sw = s.swarm.expect("a swarm");
    let FollowerModel::Cascade { models, assignment } = &sw.fidelity.followers else {
        panic!("cascaded followers expected: {:?}", sw.fidelity.followers)
    };
    assert_eq!(models.len(), 1, "`model` gives the pooled fit");
    assert!(assignment.is_empty());
    let d = sw.fidelity.disturbance.expect("realistic noise");
    assert!(d.sigma_m.iter().all(|&s| s > 0.0) && d.correlation_time_s.iter().all(|&t| t > 1.0), "{d:?}");
    let l = sw.fidelity.leader_noise.expect("leader noise");
    assert_eq!((l.sigma_m, l.correlation_time_s), ([0.005; 3], [0.1; 3]));
    let e = s.ensemble.expect("an ensemble");
    assert_eq!(e.ensemble.members.len(), 12);
    assert_eq!((e.ensemble.samples, e.ensemble.risk), (8, Risk::Mean));
    assert_eq!(e.drones.iter().filter(|d| *d == "cf2").count(), 4);
    assert_eq!(e.without_drone.len(), 3);
}

#[test]
fn fidelity_keys_are_checked_with_their_line() {
    let model = examples().join("models/swarmtouch-cascade.json");
    let base =
        "[leader]\ngenerator = \"paper_square\"\n[formation]\nshape = \"circle\"\ncount = 3\nradius = 0.6\n";
    let (key, line, _) = invalid(&format!("{base}[drone]\nrealistic_noise = true\n"));
    assert_eq!((key.as_str(), line), ("drone.realistic_noise", 8));
    let (key, _, message) = invalid(&format!("{base}[drone]\nmodel = \"nowhere.json\"\n"));
    assert!(key == "drone.model" && message.contains("nowhere.json"), "{message}");
    let (key, _, _) = invalid(&format!("{base}[tune]\nrisk = \"worst\"\n"));
    assert_eq!(key, "tune.risk");
    let with = format!("{base}[drone]\nensemble = {:?}\n", model.display().to_string());
    let (key, _, message) = invalid(&format!("{with}[tune]\nrisk = \"median\"\n"));
    assert!(key == "tune.risk" && message.contains("median"), "{message}");
    let (key, _, _) = invalid(&format!("{with}[tune]\nrisk = \"mean\"\nrisk_alpha = 0.5\n"));
    assert_eq!(key, "tune.risk_alpha");
    let (key, _, _) = invalid(&format!("{with}[tune]\nrisk = \"cvar\"\nrisk_alpha = 1.0\n"));
    assert_eq!(key, "tune.risk_alpha");
    let (key, _, _) = invalid(&format!("{with}[tune]\nensemble_samples = 0\n"));
    assert_eq!(key, "tune.ensemble_samples");
    let leader = base.replace(
        "generator = \"paper_square\"\n",
        "generator = \"paper_square\"\nmeasurement_noise_std = -0.01\n",
    );
    let (key, line, _) = invalid(&leader);
    assert_eq!((key.as_str(), line), ("leader.measurement_noise_std", 3));
    let leader = base.replace(
        "generator = \"paper_square\"\n",
        "generator = \"paper_square\"\nmeasurement_noise_correlation_s = 0.2\n",
    );
    assert_eq!(invalid(&leader).0, "leader.measurement_noise_correlation_s");
    // A pooled-only model file is no ensemble.
    let dir = tempfile::tempdir().unwrap();
    let mut file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    file["members"] = serde_json::json!([]);
    let pooled = dir.path().join("pooled.json");
    std::fs::write(&pooled, file.to_string()).unwrap();
    let (key, _, message) =
        invalid(&format!("{base}[drone]\nensemble = {:?}\n", pooled.display().to_string()));
    assert!(key == "drone.ensemble" && message.contains("--members"), "{message}");
}

#[test]
fn a_formation_too_big_to_record_is_refused_before_it_is_built() {
    // 10¹² followers over the 857 steps of the paper square need about 89 PB: more than any
    // machine has, so the key is named at once instead of the offsets being generated.
    let base = "[leader]\ngenerator = \"paper_square\"\n[formation]\nshape = \"circle\"\nradius = 0.6\n";
    let (key, line, msg) = invalid(&format!("{base}count = 1000000000000\n"));
    assert_eq!((key.as_str(), line), ("formation.count", 6), "{msg}");
    assert!(msg.contains("1000000000000 followers × 857 steps"), "{msg}");
    assert!(msg.contains("104 B per follower-step"), "{msg}");
    // The same formation at a size that fits loads.
    assert_eq!(parse(&format!("{base}count = 3\n")).expect("fits").swarm.expect("swarm").offsets.len(), 3);
}

#[test]
fn a_leader_log_too_long_to_record_names_the_period_not_the_count() {
    // Two samples 10¹⁵ s apart at 25 ms: 4·10¹⁶ steps, exabytes for a single follower.
    let dir = std::env::temp_dir().join(format!("swarmgear-long-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    std::fs::write(dir.join("long.csv"), "t,x,y,z\n0,0,0,1\n1e15,1,0,1\n").expect("csv");
    let text = "[leader]\ngenerator = \"csv\"\npath = \"long.csv\"\n[formation]\nshape = \"circle\"\ncount = 3\nradius = 0.6\n[simulation]\ndt = 0.025\n";
    let err = Scenario::parse(text, &dir.join("long.toml")).expect_err("too long");
    let _ = std::fs::remove_dir_all(&dir);
    let ScenarioError::Invalid { key, message, .. } = err else { panic!("expected Invalid, got {err:?}") };
    assert_eq!(key, "simulation.dt", "{message}");
    assert!(message.contains("is 4e16 steps"), "{message}");
}

#[test]
fn the_memory_check_compares_the_recorded_run_with_what_is_available() {
    use swarmgear_model::trajectory::Trajectory;
    let leader = Trajectory::from_parts(vec![0.0, 10.0], vec![Default::default(); 2], None).expect("leader");
    // 10 s at 0.1 s: 101 steps × 104 B = 10 504 B per follower.
    let per: u64 = 101 * 104;
    use super::convert::{TooBig, fits_in_memory};
    assert_eq!(fits_in_memory(100, &leader, 0.1, Some(100 * per)), Ok(()));
    let Err(TooBig::Formation(msg)) = fits_in_memory(101, &leader, 0.1, Some(100 * per)) else {
        panic!("one follower too many")
    };
    assert!(msg.contains("101 followers × 101 steps"), "{msg}");
    assert!(msg.contains("at most 100 followers fit"), "{msg}");
    // Not even one follower fits: the duration is to blame, not the count.
    let Err(TooBig::Duration(msg)) = fits_in_memory(1, &leader, 0.1, Some(per - 1)) else {
        panic!("one follower does not fit")
    };
    assert!(msg.contains("the leader's 10 s at dt = 0.1 s is 101 steps"), "{msg}");
    // Where the available memory is unknown nothing is refused.
    assert_eq!(fits_in_memory(usize::MAX, &leader, 0.1, None), Ok(()));
}
