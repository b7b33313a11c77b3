//! The `swarmgear` binary end to end: every subcommand on the example scenarios (small budgets),
//! bad files and their exit codes, valid PNG/SVG plots, machine-readable `--json`.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use predicates::prelude::*;

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn bin() -> Command {
    Command::cargo_bin("swarmgear").expect("binary built")
}

/// A copy of an example with `extra` appended (small budgets keep the suite short).
fn variant(dir: &Path, example: &str, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(examples().join(example)).expect("example");
    let path = dir.join(example);
    std::fs::write(&path, format!("{text}\n{extra}")).expect("write");
    path
}

fn json_stdout(cmd: &mut Command) -> serde_json::Value {
    let out = cmd.output().expect("runs");
    assert!(out.status.success(), "failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON value")
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).expect("png written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG magic");
    // IHDR: width and height big-endian at bytes 16..24.
    let w = u32::from_be_bytes(bytes[16..20].try_into().expect("4 bytes"));
    let h = u32::from_be_bytes(bytes[20..24].try_into().expect("4 bytes"));
    assert!(w >= 800 && h >= 400, "{w}x{h}");
    assert!(bytes.len() > 10_000, "a real image, not a blank: {} bytes", bytes.len());
}

/// Parse the SVG as XML and collect every text node.
fn svg_texts(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).expect("svg written");
    let mut reader = quick_xml::Reader::from_str(&text);
    let mut texts = Vec::new();
    let mut saw_svg = false;
    loop {
        match reader.read_event().expect("well-formed XML") {
            quick_xml::events::Event::Start(e) if e.name().as_ref() == b"svg" => saw_svg = true,
            quick_xml::events::Event::Text(t) => {
                texts.push(String::from_utf8_lossy(t.as_ref()).trim().to_owned())
            }
            quick_xml::events::Event::Eof => break,
            _ => {}
        }
    }
    assert!(saw_svg, "root element is <svg>");
    texts
}

#[test]
fn simulate_paper_square_writes_result_schedules_and_plots() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let png = dir.path().join("square.png");
    bin()
        .args(["simulate", examples().join("paper-square.toml").to_str().expect("utf8"), "--out"])
        .arg(&out)
        .arg("--plot")
        .arg(&png)
        .assert()
        .success()
        .stdout(predicate::str::contains("paper-square").and(predicate::str::contains("path error")));
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).expect("result"))
            .expect("json");
    assert_eq!(result["meta"]["command"], "simulate");
    assert_eq!(result["result"]["swarm"]["steps"], 857);
    assert!((result["parameters"]["impedance.k"].as_f64().expect("k") - 20.88).abs() < 1e-12);
    let drones: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("drones.json")).expect("drones"))
            .expect("json");
    assert_eq!(drones["tracks"].as_array().expect("tracks").len(), 3);
    let csv = std::fs::read_to_string(out.join("drones.csv")).expect("csv");
    assert!(csv.starts_with("follower,system_id,t,x,y,z,vx,vy,vz"));
    assert_eq!(csv.lines().count(), 1 + 3 * 857);
    assert_png(&png);
}

#[test]
fn svg_plot_is_xml_with_the_series_names() {
    let dir = tempfile::tempdir().expect("tempdir");
    let svg = dir.path().join("square.svg");
    bin()
        .args(["simulate", examples().join("paper-square.toml").to_str().expect("utf8"), "--quiet", "--plot"])
        .arg(&svg)
        .assert()
        .success()
        .stdout("");
    let texts = svg_texts(&svg);
    for name in
        ["leader", "follower 1", "anchor 3", "error follower 2", "leader speed", "mean follower speed"]
    {
        assert!(texts.iter().any(|t| t == name), "series {name} missing in {texts:?}");
    }
}

#[test]
fn walks_write_servo_schedules_and_foot_plots() {
    let dir = tempfile::tempdir().expect("tempdir");
    for example in ["walk-type1.toml", "walk-type2.toml"] {
        let out = dir.path().join(example);
        let svg = dir.path().join(format!("{example}.svg"));
        let v = json_stdout(
            bin()
                .args(["simulate", examples().join(example).to_str().expect("utf8"), "--json", "--out"])
                .arg(&out)
                .arg("--plot")
                .arg(&svg),
        );
        let walk = &v["result"]["walk"];
        assert!(walk["distance_m"].as_f64().expect("distance") >= 1.0, "{walk}");
        let servos: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("servos.json")).expect("servos"))
                .expect("json");
        assert_eq!(servos["tracks"].as_array().expect("tracks").len(), 12);
        let texts = svg_texts(&svg);
        for name in ["foot leg 0", "foot leg 3", "body path"] {
            assert!(texts.iter().any(|t| t == name), "{name} missing");
        }
    }
}

#[test]
fn mission_and_lawnmower_simulate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let v = json_stdout(
        bin()
            .args([
                "simulate",
                examples().join("mission-walk-star.toml").to_str().expect("utf8"),
                "--json",
                "--out",
            ])
            .arg(dir.path().join("m")),
    );
    assert!(v["result"]["swarm"].is_object() && v["result"]["walk"].is_object());
    assert!(dir.path().join("m/servos.csv").exists() && dir.path().join("m/drones.csv").exists());
    let v = json_stdout(bin().args([
        "simulate",
        examples().join("lawnmower-12.toml").to_str().expect("utf8"),
        "--json",
    ]));
    assert_eq!(v["result"]["swarm"]["per_drone"].as_array().expect("drones").len(), 12);
    assert_eq!(v["result"]["safety_filter"], true);
    // The QP filter keeps the 0.3 m separation (with its tracking margin) between followers.
    assert!(v["result"]["swarm"]["min_separation"].as_f64().expect("sep") > 0.25);
}

#[test]
fn tune_formation_small_budget() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = variant(dir.path(), "paper-square.toml", "");
    let text = std::fs::read_to_string(&sc)
        .expect("read")
        .replace("evaluations = 200", "evaluations = 16\nstarts = 2\nreference_evaluations = 5");
    std::fs::write(&sc, text).expect("write");
    let v = json_stdout(
        bin()
            .args(["tune", "formation", sc.to_str().expect("utf8"), "--json", "--out"])
            .arg(dir.path().join("t")),
    );
    assert_eq!(v["meta"]["command"], "tune formation");
    let zeta = v["parameters"]["impedance.zeta"].as_f64().expect("zeta");
    assert!((zeta - 1.0).abs() < 1e-6, "ζ = 1 by construction, got {zeta}");
    let evals = v["result"]["evaluations"].as_u64().expect("evaluations");
    assert!(evals <= 16, "{evals}");
    assert!(dir.path().join("t/drones.json").exists());
    // Same seed, same result.
    let again = json_stdout(bin().args(["tune", "formation", sc.to_str().expect("utf8"), "--json"]));
    assert_eq!(v["parameters"], again["parameters"]);
}

#[test]
fn tune_gait_and_mission_small_budget() {
    let dir = tempfile::tempdir().expect("tempdir");
    let gait = dir.path().join("g.toml");
    std::fs::write(
        &gait,
        "[gait]\ntype = 2\ndistance = 0.4\n[tune]\nevaluations = 6\nstarts = 1\ngaits = [2]\n",
    )
    .expect("write");
    let v = json_stdout(
        bin()
            .args(["tune", "gait", gait.to_str().expect("utf8"), "--json", "--out"])
            .arg(dir.path().join("g")),
    );
    assert!(v["result"]["best"].is_object());
    assert!(dir.path().join("g/servos.csv").exists());
    let mission = variant(
        dir.path(),
        "mission-walk-star.toml",
        "[tune]\nevaluations = 6\nstarts = 1\ngaits = [2]\nreference_evaluations = 0\n",
    );
    let text = std::fs::read_to_string(&mission).expect("read").replace("distance = 1.0", "distance = 0.4");
    std::fs::write(&mission, text).expect("write");
    let v = json_stdout(bin().args(["tune", "mission", mission.to_str().expect("utf8"), "--json"]));
    let r = &v["result"];
    // The formation stage kept ζ = 1 (D = 2√(MK)) and its budget.
    let p = &r["formation"]["params"];
    let (m, d, k) = (num(&p["m"]), num(&p["d"]), num(&p["k"]));
    assert!((d - 2.0 * (m * k).sqrt()).abs() <= 1e-9 * d, "ζ = 1: D {d}, M {m}, K {k}");
    assert!(r["formation"]["evaluations"].as_u64().is_some_and(|n| (1..=6).contains(&n)), "{r}");
    // The walking swarm's figures: three followers, each RMS at most its max, and the overall
    // RMS a mean of squares of the leader's and the followers' (between the two).
    for run in ["tuned", "paper_gait"] {
        let f = &r[run]["figures"];
        let followers = f["followers"].as_array().expect("followers");
        assert_eq!(followers.len(), 3, "{run}");
        for e in followers.iter().chain([&f["leader"], &f["followers_overall"], &f["overall"]]) {
            let (rms, max) = (num(&e["rmse_m"]), num(&e["max_m"]));
            assert!(rms > 0.0 && rms <= max && max < 0.5, "{run}: {e}");
        }
        let (leader, fol, all) = (
            num(&f["leader"]["rmse_m"]),
            num(&f["followers_overall"]["rmse_m"]),
            num(&f["overall"]["rmse_m"]),
        );
        assert!(all >= leader.min(fol) - 1e-12 && all <= leader.max(fol) + 1e-12, "{run}: {f}");
    }
}

#[test]
fn tune_gait_reranks_with_the_physics_walker_and_refuses_a_rerank_of_physics() {
    let dir = tempfile::tempdir().expect("tempdir");
    let gait = dir.path().join("g.toml");
    let base = "[gait]\ntype = 2\ndistance = 0.3\n[tune]\nevaluations = 6\nstarts = 1\ngaits = [2]\n";
    std::fs::write(&gait, format!("{base}physics_rerank = 2\n")).expect("write");
    let v = json_stdout(bin().args(["tune", "gait", gait.to_str().expect("utf8"), "--json"]));
    let mf = &v["result"]["multi_fidelity"];
    let candidates = mf["candidates"].as_array().expect("re-ranked candidates");
    assert_eq!(candidates.len(), 2, "{mf}");
    for c in candidates {
        // The same gait under both walkers, the physics walk drifting where the kinematic one
        // does not.
        assert_eq!(c["kinematic"]["params"], c["physics"]["params"]);
        assert!(num(&c["physics"]["metrics"]["mean_crosstrack_m"]) > 0.0, "{c}");
    }
    // A re-ranking of a search that already walks physics is refused, naming the key.
    std::fs::write(&gait, format!("[walker]\nfidelity = \"physics\"\n{base}physics_rerank = 2\n"))
        .expect("write");
    let out = bin().args(["tune", "gait", gait.to_str().expect("utf8")]).output().expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("tune.physics_rerank"), "{err}");
}

fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn place_solves_and_infeasible_exits_3() {
    let v = json_stdout(bin().args([
        "place",
        examples().join("lawnmower-12.toml").to_str().expect("utf8"),
        "--json",
    ]));
    let sep = v["result"]["placement"]["min_separation"].as_f64().expect("sep");
    assert!(sep >= 0.6 - 1e-6, "{sep}");
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = dir.path().join("p.toml");
    std::fs::write(
        &sc,
        "[leader]\ngenerator = \"paper_square\"\n[formation]\nshape = \"circle\"\ncount = 3\nradius = 0.6\n[place]\nmax_range = 0.5\naltitude = [3.0, 4.0]\n",
    )
    .expect("write");
    bin()
        .args(["place", sc.to_str().expect("utf8")])
        .assert()
        .code(3)
        .stderr(predicate::str::contains("infeasible"));
}

#[test]
fn bad_files_exit_2_with_key_and_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = dir.path().join("bad.toml");
    std::fs::write(&sc, "[leader]\ngenerator = \"paper_square\"\n[formation]\nshape = \"circle\"\ncount = 3\nradius = 0.6\nradiuss = 1.0\n").expect("write");
    bin()
        .args(["simulate", sc.to_str().expect("utf8")])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("radiuss").and(predicate::str::contains("line 7")));
    std::fs::write(
        &sc,
        "[leader]\ngenerator = \"paper_square\"\n[formation]\nshape = \"circle\"\ncount = 3\nradius = nan\n",
    )
    .expect("write");
    bin()
        .args(["simulate", sc.to_str().expect("utf8")])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("formation.radius").and(predicate::str::contains("line 6")));
    let csv = dir.path().join("t.csv");
    std::fs::write(&csv, "t,x,y,z\n0,0,0,1\n1,1,0,1\n1,2,0,1\n").expect("write");
    std::fs::write(
        &sc,
        "[leader]\ngenerator = \"csv\"\npath = \"t.csv\"\n[formation]\noffsets = [[0.0, 1.0, 0.0]]\n",
    )
    .expect("write");
    bin()
        .args(["simulate", sc.to_str().expect("utf8")])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("t.csv, line 4"));
    bin().args(["simulate", dir.path().join("missing.toml").to_str().expect("utf8")]).assert().code(2);
    bin()
        .args(["simulate", "--plot", "x.gif", examples().join("paper-square.toml").to_str().expect("utf8")])
        .assert()
        .code(2);
    bin().args(["frobnicate"]).assert().code(2);
    bin()
        .args([
            "--server",
            "http://127.0.0.1:1",
            "simulate",
            examples().join("paper-square.toml").to_str().expect("utf8"),
        ])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("connecting to http://127.0.0.1:1"));
}

#[test]
fn reproduce_prints_the_tables_and_writes_plots() {
    let dir = tempfile::tempdir().expect("tempdir");
    bin()
        .args(["reproduce", "--trials", "1", "--out"])
        .arg(dir.path())
        .assert()
        .success()
        .stdout(predicate::str::contains("Table II").and(predicate::str::contains("Table VI")));
    let md = std::fs::read_to_string(dir.path().join("report.md")).expect("report");
    assert!(md.contains("| Impedance, star |"));
    // The simulated cells are the model's own figures for the documented fixed set, trial 1 =
    // seed 1: recompute two of them here with the model crate and compare bit for bit.
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).expect("json"))
            .expect("report.json");
    let cell = |table: usize, row: &str, col: usize| {
        let rows = report["tables"][table]["rows"].as_array().expect("rows");
        let r = rows.iter().find(|r| r["label"] == row).unwrap_or_else(|| panic!("row {row}"));
        num(&r["simulated"][col])
    };
    use swarmgear_model::command_filter::PassThrough;
    use swarmgear_model::drone::DroneParams;
    use swarmgear_model::gait::GaitParams;
    use swarmgear_model::impedance::ImpedanceParams;
    use swarmgear_model::swarm::{Controller, SwarmConfig, simulate};
    use swarmgear_model::topology::Topology;
    use swarmgear_model::walker::{WalkerConfig, simulate_walk};
    let star = Controller::Impedance {
        params: ImpedanceParams::paper(-12.0),
        topology: Topology::star(3).expect("star"),
    };
    let cfg = SwarmConfig {
        drone: DroneParams { noise_std: 0.01, ..DroneParams::default() },
        seed: 1,
        ..SwarmConfig::paper_square(star)
    };
    let m = simulate(&cfg, &mut PassThrough).expect("paper-square").metrics;
    assert_eq!(report["tables"][0]["title"].as_str().map(|t| t.starts_with("Table II")), Some(true));
    assert_eq!(cell(0, "Impedance, star", 0), m.path.mean_abs.x);
    assert_eq!(cell(0, "Impedance, star", 3), m.path.max_abs.y);
    let walker = WalkerConfig::default().with_seed(1);
    let gait = GaitParams { beta_init_rad: 30f64.to_radians(), ..GaitParams::paper_type2() }
        .covering(&walker.robot, 1.0)
        .expect("a 1 m walk");
    let walk = simulate_walk(&walker, &gait).expect("walk").metrics;
    let t4 = report["tables"]
        .as_array()
        .expect("tables")
        .iter()
        .position(|t| t["title"].as_str().is_some_and(|s| s.starts_with("Table IV")));
    let t4 = t4.expect("Table IV");
    assert_eq!(cell(t4, "Trial 1", 0), walk.mean_crosstrack_m);
    assert_eq!(cell(t4, "Trial 1", 2), walk.max_crosstrack_m);
    assert_png(&dir.path().join("square-star.png"));
    assert_png(&dir.path().join("walk-type2-beta45.png"));
}

#[test]
fn bench_json_has_the_headline_figures() {
    let dir = tempfile::tempdir().expect("tempdir");
    let plot = dir.path().join("curves.png");
    let v = json_stdout(
        bin().args(["bench", "--repeat", "1", "--curve-max-followers", "12", "--json", "--plot"]).arg(&plot),
    );
    for key in [
        "paper_square_steps_per_s",
        "ring100_steps_per_s",
        "safety_filter_us_per_step",
        "walker_1m_type2_ms",
        "formation_tuning_200_evals_s",
    ] {
        assert!(v.get(key).is_some(), "{key} missing in {v}");
    }
    // The figures are times and rates (not pinned here), but their bookkeeping is: a ring of
    // 100 takes 100 follower-steps per step, the tuning stops within its 200 evaluations, and the
    // threads are the machine's.
    let ring = num(&v["ring100_steps_per_s"]);
    assert!(ring.is_finite() && ring > 0.0, "{v}");
    assert!((num(&v["ring100_follower_steps_per_s"]) / ring - 100.0).abs() < 1e-9, "{v}");
    assert!(v["formation_tuning_evaluations"].as_u64().is_some_and(|n| (1..=200).contains(&n)), "{v}");
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    assert_eq!(v["threads"].as_u64(), Some(cores as u64));
    assert!(num(&v["paper_square_steps_per_s"]).is_finite());
    // The physics walk: 1 s settling + the 1 m walk in 0.5 ms steps, its time per step the
    // walk's time over its steps.
    let (t, n) = (num(&v["physics_walk_1m_type2_s"]), num(&v["physics_walk_steps"]));
    assert!(n > 80_000.0 && t > 0.0, "{n} steps in {t} s");
    assert!((num(&v["physics_us_per_step"]) - t * 1e6 / n).abs() < 1e-6 * num(&v["physics_us_per_step"]));
    // The curves stop at --curve-max-followers: 3 and 12 followers for each filter flight, 10 slots.
    let filter = v["safety_filter_curve"].as_array().expect("the filter curve");
    assert_eq!(
        filter.iter().map(|p| p["followers"].as_u64().expect("a count")).collect::<Vec<_>>(),
        [3, 12, 3, 12]
    );
    assert!(filter.iter().all(|p| p["us_per_step"].as_f64().is_some_and(|t| t > 0.0)), "{filter:?}");
    for p in filter {
        let (dec, cen) = (num(&p["decentralized_us_per_step"]), num(&p["us_per_step"]));
        assert!(dec > 0.0 && (num(&p["decentralized_ratio_to_decomposed"]) - dec / cen).abs() < 1e-12, "{p}");
    }
    let slots = v["slot_placement_curve"].as_array().expect("the slot curve");
    assert_eq!(slots.len(), 1);
    let (t, full) = (num(&slots[0]["seconds"]), num(&slots[0]["full_qp_seconds"]));
    assert!(
        t > 0.0 && full > 0.0 && (num(&slots[0]["ratio_to_full_qp"]) - t / full).abs() < 1e-12,
        "{slots:?}"
    );
    // The swarm curve: each links × shape at 10 followers (the only count ≤ 12), 2401 steps; the
    // rate is the time's reciprocal, a single point is its own largest, and the separation is
    // the model's for the same scenario, bit for bit.
    use swarmgear_model::command_filter::PassThrough;
    use swarmgear_model::swarm::Simulator;
    use swarmgear_model::swarm::scale::{self, Links, Shape};
    let swarm = v["swarm_curve"].as_array().expect("the swarm curve");
    assert_eq!(swarm.len(), 6, "{swarm:?}");
    let mut expected = Vec::new();
    for links in Links::ALL {
        for shape in Shape::ALL {
            expected.push((links, shape));
        }
    }
    for (p, (links, shape)) in swarm.iter().zip(expected) {
        assert_eq!((p["links"].as_str(), p["shape"].as_str()), (Some(links.name()), Some(shape.name())));
        assert_eq!((p["followers"].as_u64(), p["steps"].as_u64()), (Some(10), Some(2401)), "{p}");
        let ns = num(&p["ns_per_follower_step"]);
        assert!(ns > 0.0 && (ns * num(&p["follower_steps_per_s"]) / 1e9 - 1.0).abs() < 1e-9, "{p}");
        assert!(
            (num(&p["ratio_to_without_separation"]) - ns / num(&p["without_separation_ns"])).abs() < 1e-9
        );
        assert_eq!(num(&p["ratio_to_largest"]), 1.0, "{p}");
        let cfg = scale::formation(shape, links, 10).expect("scale scenario");
        let run = Simulator::new(&cfg).expect("valid").run_metrics(&mut PassThrough).expect("runs");
        assert_eq!(num(&p["min_separation_m"]), run.min_separation, "{p}");
    }
    // The candidate batch curve: both rates measured and the ratio theirs (how fast is the
    // benchmark's business, not a test's).
    for curve in ["candidate_batch_curve", "coupled_batch_curve", "noisy_batch_curve"] {
        let batch = v[curve].as_array().expect(curve);
        assert_eq!(
            batch.iter().map(|p| p["candidates"].as_u64().expect("count")).collect::<Vec<_>>(),
            [8, 16, 32, 64],
            "{curve}"
        );
        for p in batch {
            let (one, lanes) = (num(&p["one_at_a_time_per_s"]), num(&p["lanes_per_s"]));
            assert!(one > 0.0 && lanes > 0.0, "{curve} {p}");
            assert!((num(&p["ratio"]) - lanes / one).abs() < 1e-9, "{curve} {p}");
        }
    }
    // The fleet curve: both scenarios at 8 and 64 fleets, both rates measured, the ratio theirs.
    let fleets = v["fleet_batch_curve"].as_array().expect("fleet_batch_curve");
    assert_eq!(
        fleets
            .iter()
            .map(|p| (p["scenario"].as_str().expect("name"), p["fleets"].as_u64().expect("count")))
            .collect::<Vec<_>>(),
        [
            ("SwarmTouch fleets", 8),
            ("SwarmTouch fleets", 64),
            ("+ noisy leader estimate", 8),
            ("+ noisy leader estimate", 64)
        ]
    );
    for p in fleets {
        let (one, lanes) = (num(&p["one_at_a_time_per_s"]), num(&p["lanes_per_s"]));
        assert!(one > 0.0 && lanes > 0.0, "{p}");
        assert!((num(&p["ratio"]) - lanes / one).abs() < 1e-9, "{p}");
    }
    // The multi-start curve: both scenarios on one thread and on every thread, 2 / 8 / 16 / 32 starts
    // spending their 25 evaluations each both ways, the ratio theirs.
    let threads = v["threads"].as_u64().expect("threads");
    let multistart = v["multistart_curve"].as_array().expect("multistart_curve");
    let mut expected = Vec::new();
    for scenario in ["paper square", "ring of 10"] {
        for t in if threads > 1 { vec![1, threads] } else { vec![1] } {
            for starts in [2, 8, 16, 32] {
                expected.push((scenario, t, starts, 25 * starts));
            }
        }
    }
    let got: Vec<_> = multistart
        .iter()
        .map(|p| {
            let count = |k: &str| p[k].as_u64().expect(k);
            (p["scenario"].as_str().expect("name"), count("threads"), count("starts"), count("evaluations"))
        })
        .collect();
    assert_eq!(got, expected);
    for p in multistart {
        let (one, lanes) = (num(&p["one_at_a_time_per_s"]), num(&p["lanes_per_s"]));
        assert!(one > 0.0 && lanes > 0.0, "{p}");
        assert!((num(&p["ratio"]) - lanes / one).abs() < 1e-9, "{p}");
    }
    // The plot was drawn: a PNG of the requested size (five panels).
    let png = std::fs::read(&plot).expect("the curves' PNG");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(
        (
            u32::from_be_bytes(png[16..20].try_into().unwrap()),
            u32::from_be_bytes(png[20..24].try_into().unwrap())
        ),
        (2500, 500)
    );
    // A plot name that is neither .png nor .svg is refused before any measurement.
    bin()
        .args(["bench", "--plot", "curves.txt"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains(".png or .svg"));
}

#[test]
fn help_documents_the_exit_codes() {
    bin()
        .arg("--help")
        .assert()
        .success()
        .stdout(predicate::str::contains("Exit codes").and(predicate::str::contains("3 infeasible")));
}

#[test]
fn execute_dry_run_rehearsal_and_refusal() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sc = dir.path().join("short.toml");
    std::fs::write(
        &sc,
        "[leader]\ngenerator = \"line\"\nstart = [0.0, 0.0, 1.0]\nend = [0.3, 0.0, 1.0]\n[leader.profile]\ndwell = 0.1\n[formation]\nshape = \"circle\"\ncount = 2\nradius = 0.6\n",
    )
    .expect("write");
    let out = dir.path().join("out");
    bin().args(["simulate", sc.to_str().expect("utf8"), "--quiet", "--out"]).arg(&out).assert().success();
    bin()
        .arg("execute")
        .arg(&out)
        .arg("--dry-run")
        .assert()
        .success()
        .stdout(predicate::str::contains("dry run"));
    let v = json_stdout(bin().arg("execute").arg(&out).args(["--simulate", "--json"]));
    assert_eq!(v["outcome"], "Completed");
    assert!(v["setpoints_sent"].as_u64().expect("count") > 0);
    // A 10 m/s setpoint velocity breaks the 1 m/s limit: refused before anything opens.
    let path = out.join("drones.json");
    let mut s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("read")).expect("json");
    s["tracks"][0]["velocity"][5][0] = serde_json::json!(10.0);
    std::fs::write(&path, s.to_string()).expect("write");
    bin()
        .arg("execute")
        .arg(&out)
        .arg("--simulate")
        .assert()
        .code(2)
        .stderr(predicate::str::contains("refused"));
}
