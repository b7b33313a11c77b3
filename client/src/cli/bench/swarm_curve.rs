//! The swarm simulator's scale curve (issue 19): follower-steps per second of the scale scenarios
//! (`swarm::scale`: circle, line and grid formations linked as a ring or a tree, 60 s of a 12 m
//! square) at 10, 100, 1000 and 10 000 followers, with the optimizer's metric set, beside the
//! same run without the minimum separation (its cost as a ratio measured in the same run).

use std::time::Instant;

use serde::Serialize;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::swarm::scale::{self, Links, Shape};
use swarmgear_model::swarm::{MetricsOptions, Simulator};

use super::super::CliError;
use super::super::simulate::swarm_error;

/// Follower counts of the curve.
pub const FOLLOWERS: [usize; 4] = [10, 100, 1000, 10_000];

/// One point of the swarm simulator's curve: best of `repeat` runs.
#[derive(Debug, Clone, Serialize)]
pub struct SwarmPoint {
    /// `ring` or `tree`.
    pub links: &'static str,
    /// `circle`, `line` or `grid`.
    pub shape: &'static str,
    /// Followers.
    pub followers: usize,
    /// Control steps of the run.
    pub steps: usize,
    /// Time per follower and step with the optimizer's metrics (separation included), ns.
    pub ns_per_follower_step: f64,
    /// The same as follower-steps per second.
    pub follower_steps_per_s: f64,
    /// The run without the minimum separation, ns per follower-step.
    pub without_separation_ns: f64,
    /// `ns_per_follower_step / without_separation_ns`: what tracking the separation costs.
    pub ratio_to_without_separation: f64,
    /// `ns_per_follower_step` over this shape and links' figure at the largest count measured
    /// (1 = a flat curve).
    pub ratio_to_largest: f64,
    /// The run's minimum separation, m (the figure the time buys).
    pub min_separation_m: f64,
}

/// The curve up to `max_followers`.
pub fn swarm_curve(repeat: u32, max_followers: usize) -> Result<Vec<SwarmPoint>, CliError> {
    let mut curve = Vec::new();
    for links in Links::ALL {
        for shape in Shape::ALL {
            let first = curve.len();
            for followers in FOLLOWERS.into_iter().filter(|&n| n <= max_followers) {
                curve.push(point(repeat, shape, links, followers)?);
            }
            let largest = curve.last().filter(|_| curve.len() > first).map(|p| p.ns_per_follower_step);
            for p in &mut curve[first..] {
                p.ratio_to_largest = largest.map_or(1.0, |l| p.ns_per_follower_step / l);
            }
        }
    }
    Ok(curve)
}

fn point(repeat: u32, shape: Shape, links: Links, followers: usize) -> Result<SwarmPoint, CliError> {
    let cfg = scale::formation(shape, links, followers).map_err(swarm_error)?;
    let best_of = |metrics: MetricsOptions| -> Result<(f64, usize, f64), CliError> {
        let mut sim = Simulator::new(&swarmgear_model::swarm::SwarmConfig { metrics, ..cfg.clone() })
            .map_err(swarm_error)?;
        let (mut best, mut min_separation) = (f64::INFINITY, f64::NAN);
        for _ in 0..repeat {
            let t = Instant::now();
            let m = sim.run_metrics(&mut PassThrough).map_err(swarm_error)?;
            best = best.min(t.elapsed().as_secs_f64());
            min_separation = m.min_separation;
        }
        Ok((best, sim.steps(), min_separation))
    };
    let (t, steps, min_separation_m) = best_of(cfg.metrics)?;
    let (t_lean, _, _) = best_of(MetricsOptions { separation: false, ..cfg.metrics })?;
    let per = |t: f64| t * 1e9 / (followers * steps) as f64;
    Ok(SwarmPoint {
        links: links.name(),
        shape: shape.name(),
        followers,
        steps,
        ns_per_follower_step: per(t),
        follower_steps_per_s: (followers * steps) as f64 / t,
        without_separation_ns: per(t_lean),
        ratio_to_without_separation: t / t_lean,
        ratio_to_largest: 1.0,
        min_separation_m,
    })
}
