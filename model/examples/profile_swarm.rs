//! Profiling driver for the swarm simulator: runs one benchmark scenario a given number of times so
//! that `valgrind --tool=callgrind` or `perf stat -e instructions` give load-independent counts.
//!
//! Usage: `profile_swarm <paper|ring|SHAPE-LINKS> <all|optimizer|lean> [runs] [followers]` (release
//! build); it also prints the wall time per run (use criterion for benchmark figures) and the
//! simulator's peak heap (building it and one run, under a counting allocator). The scenarios
//! and metric sets are `benches/support/scenarios.rs`, shared with `benches/swarm.rs`; per-follower-step figures divide by
//! followers × steps × runs.

use std::hint::black_box;
use std::process::ExitCode;

use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::swarm::{MetricsOptions, Simulator, scale};

#[path = "../benches/support/scenarios.rs"]
mod scenarios;

#[path = "../benches/support/memory.rs"]
mod memory;

#[global_allocator]
static ALLOCATOR: memory::Counting = memory::Counting;

/// `circle-ring`, `grid-tree`, …: the scale curve's scenarios.
fn scale_scenario(name: &str) -> Option<(scale::Shape, scale::Links)> {
    let (shape, links) = name.split_once('-')?;
    let shape = scale::Shape::ALL.into_iter().find(|s| s.name() == shape)?;
    let links = scale::Links::ALL.into_iter().find(|l| l.name() == links)?;
    Some((shape, links))
}

fn metrics(set: &str, m: MetricsOptions) -> Option<MetricsOptions> {
    match set {
        "all" => Some(m),
        "optimizer" => Some(scenarios::optimizer(m)),
        "lean" => Some(scenarios::lean(m)),
        _ => None,
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: profile_swarm <paper|ring|SHAPE-LINKS> <all|optimizer|lean> [runs] [followers, default 1000]\n  SHAPE-LINKS: circle|line|grid - ring|tree (the scale curve's scenarios)";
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
        "paper" => scenarios::paper_square(),
        "ring" => scenarios::ring(followers),
        other => match scale_scenario(other) {
            Some((shape, links)) => scale::formation(shape, links, followers).map_err(Into::into),
            None => Err(format!("unknown scenario {other}").into()),
        },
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
    // The simulator's heap: what building it and its first run hold at their peak.
    let (first, heap) = memory::peak_of(|| {
        let mut sim = Simulator::new(&cfg)?;
        let m = sim.run_metrics(&mut PassThrough)?;
        Ok::<_, swarmgear_model::swarm::SwarmError>((sim, m))
    });
    let (mut sim, first) = match first {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let mut last = Some(first);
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
        "wall {:.3} ms per run, {:.1} M follower-steps/s; heap {:.0} kB at peak, {:.0} B per follower",
        1e3 * elapsed / runs.max(1) as f64,
        follower_steps / elapsed / 1e6,
        heap as f64 / 1e3,
        heap as f64 / sim.followers().max(1) as f64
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
