//! Profiling driver for the swarm simulator: runs one benchmark scenario a given number of times so
//! that `valgrind --tool=callgrind` or `perf stat -e instructions` give load-independent counts.
//!
//! Usage: `profile_swarm <paper|ring> <all|optimizer|lean> [runs] [ring followers]` (release
//! build); it also prints the wall time per run (use criterion for benchmark figures). The scenarios
//! and metric sets are those of `benches/swarm.rs`; per-follower-step figures divide by
//! followers × steps × runs.

use std::hint::black_box;
use std::process::ExitCode;

use swarmgear_model::Vec3;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, CoupledScheme, MetricsOptions, Simulator, SwarmConfig};
use swarmgear_model::topology::Topology;
use swarmgear_model::trajectory::{ProfileSettings, Trajectory, waypoints};

fn metrics(set: &str, m: MetricsOptions) -> Option<MetricsOptions> {
    let optimizer = MetricsOptions { path_error: false, response_delay: false, per_drone_delay: false, ..m };
    match set {
        "all" => Some(m),
        "optimizer" => Some(optimizer),
        "lean" => Some(MetricsOptions { separation: false, ..optimizer }),
        _ => None,
    }
}

fn paper_square() -> SwarmConfig {
    SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: Topology::star(3).expect("a star of 3 is valid"),
    })
}

fn ring(n: usize) -> Result<SwarmConfig, Box<dyn std::error::Error>> {
    let corners = [
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(12.0, 0.0, 1.0),
        Vec3::new(12.0, 12.0, 1.0),
        Vec3::new(0.0, 12.0, 1.0),
        Vec3::new(0.0, 0.0, 1.0),
    ];
    let profile = ProfileSettings { dwell: 1.0, ..ProfileSettings::default() };
    let path = waypoints(&corners, &profile)?;
    let steps = 2401.min(path.len());
    let leader =
        Trajectory::from_parts(path.times()[..steps].to_vec(), path.positions()[..steps].to_vec(), None)?;
    let r = n as f64 * 0.5 / std::f64::consts::TAU;
    let offsets = (0..n)
        .map(|i| {
            let a = i as f64 / n as f64 * std::f64::consts::TAU;
            Vec3::new(r * a.cos(), r * a.sin(), 0.0)
        })
        .collect();
    let mut cfg = SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: Topology::ring(n)?,
    });
    cfg.leader = leader;
    cfg.offsets = offsets;
    cfg.scheme = CoupledScheme::Sparse;
    Ok(cfg)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let usage =
        "usage: profile_swarm <paper|ring> <all|optimizer|lean> [runs] [ring followers, default 1000]";
    let (Some(scenario), Some(set)) = (args.get(1), args.get(2)) else {
        eprintln!("{usage}");
        return ExitCode::FAILURE;
    };
    let runs: usize = match args.get(3).map(|s| s.parse()) {
        None => 1,
        Some(Ok(r)) => r,
        Some(Err(e)) => {
            eprintln!("bad run count: {e}\n{usage}");
            return ExitCode::FAILURE;
        }
    };
    let followers: usize = match args.get(4).map(|s| s.parse()) {
        None => 1000,
        Some(Ok(n)) => n,
        Some(Err(e)) => {
            eprintln!("bad follower count: {e}\n{usage}");
            return ExitCode::FAILURE;
        }
    };
    let base = match scenario.as_str() {
        "paper" => Ok(paper_square()),
        "ring" => ring(followers),
        other => Err(format!("unknown scenario {other}").into()),
    };
    let mut cfg = match base {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}\n{usage}");
            return ExitCode::FAILURE;
        }
    };
    let Some(m) = metrics(set, cfg.metrics) else {
        eprintln!("unknown metric set {set}\n{usage}");
        return ExitCode::FAILURE;
    };
    cfg.metrics = m;
    let mut sim = match Simulator::new(&cfg) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let mut last = None;
    let start = std::time::Instant::now();
    for _ in 0..runs {
        match sim.run_metrics(&mut PassThrough) {
            Ok(m) => last = Some(black_box(m)),
            Err(e) => {
                eprintln!("{e}");
                return ExitCode::FAILURE;
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    let follower_steps = (sim.followers() * sim.steps() * runs) as f64;
    println!(
        "wall {:.3} ms per run, {:.1} M follower-steps/s",
        1e3 * elapsed / runs.max(1) as f64,
        follower_steps / elapsed / 1e6
    );
    if let Some(m) = last {
        println!(
            "{scenario}/{set}: {} followers x {} steps x {runs} runs; overall RMS {:.9} m, max speed {:.9} m/s, min separation {:.9} m",
            sim.followers(),
            sim.steps(),
            m.overall_rms,
            m.max_speed,
            m.min_separation
        );
    }
    ExitCode::SUCCESS
}
