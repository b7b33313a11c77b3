//! Nelder–Mead's starts in lock-step (issue 19): a whole formation tuning of 2 (the default), 8, 16
//! and 32 starts, 25 evaluations each (a tolerance the simplex cannot meet, so every start spends
//! its share), with the starts' points simulated together in lanes, against the same tuning with
//! each evaluation flown alone — a pass-through command filter in the loop, which the lanes do not
//! take, so each round's starts run side by side, one simulation each, as the starts ran before
//! the lock-step. Both give the same result (the optimizer's tests); on one thread and on every
//! thread, best of `repeat`, for the paper square and a ring of ten followers.

use std::time::Instant;

use serde::Serialize;
use swarmgear_model::command_filter::{CommandFilter, PassThrough};
use swarmgear_model::swarm::scale;
use swarmgear_model::topology::Topology;
use swarmgear_optimizer::formation::{
    Budget, ControllerFamily, FilterFactory, FormationRequest, SolverChoice, tune_formation,
};
use swarmgear_optimizer::run_control::RunControl;

use super::super::CliError;

/// Start counts of the curve: the default request's two, then many.
pub const STARTS: [usize; 4] = [2, 8, 16, 32];

/// Evaluations per start.
pub const EVALUATIONS_PER_START: usize = 25;

/// One point: search evaluations per second of a whole tuning, both ways.
#[derive(Debug, Clone, Serialize)]
pub struct MultistartPoint {
    /// `paper square` or `ring of 10`.
    pub scenario: &'static str,
    /// Threads the tuning ran on.
    pub threads: usize,
    /// Nelder–Mead starts.
    pub starts: usize,
    /// Search evaluations the tuning spent (both ways the same).
    pub evaluations: usize,
    /// Each evaluation alone, evaluations/s (whole tuning, final full evaluation included).
    pub one_at_a_time_per_s: f64,
    /// The starts' points in lanes, evaluations/s.
    pub lanes_per_s: f64,
    /// `lanes_per_s / one_at_a_time_per_s`.
    pub ratio: f64,
}

/// The scenarios: the paper square (a star) and the same flight by a ring of ten followers.
const SCENARIOS: [(&str, bool); 2] = [("paper square", false), ("ring of 10", true)];

fn request(ring: bool, starts: usize) -> Result<FormationRequest, CliError> {
    let mut request = FormationRequest {
        budget: Budget { max_evaluations: EVALUATIONS_PER_START * starts, starts, reference_evaluations: 0 },
        solver: SolverChoice::NelderMead { sd_tolerance: 1e-300 },
        ..FormationRequest::default()
    };
    if ring {
        let ControllerFamily::Impedance { mass, .. } = request.controller else {
            unreachable!("the default request tunes an impedance link")
        };
        let topology = Topology::ring(10).map_err(|e| CliError::input("topology", e))?;
        request.controller = ControllerFamily::Impedance { topology, mass };
        request.offsets = scale::Shape::Circle.offsets(10);
    }
    Ok(request)
}

/// The curve, on one thread and on `threads` (when more than one).
pub fn multistart_curve(repeat: u32, threads: usize) -> Result<Vec<MultistartPoint>, CliError> {
    let alone = || -> Box<dyn CommandFilter> { Box::new(PassThrough) };
    let mut out = Vec::new();
    let mut thread_counts = vec![1];
    if threads > 1 {
        thread_counts.push(threads);
    }
    for (scenario, ring) in SCENARIOS {
        for &t in &thread_counts {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .map_err(|e| CliError::input("bench threads", e))?;
            for &starts in &STARTS {
                let request = request(ring, starts)?;
                let (mut lanes, mut one, mut evaluations) = (f64::INFINITY, f64::INFINITY, 0);
                for _ in 0..repeat.max(1) {
                    for in_lanes in [true, false] {
                        let filter: Option<&FilterFactory> = if in_lanes { None } else { Some(&alone) };
                        let clock = Instant::now();
                        let r = pool
                            .install(|| tune_formation(&request, filter, RunControl::default()))
                            .map_err(|e| CliError::input("multi-start tuning", e))?;
                        let s = clock.elapsed().as_secs_f64();
                        evaluations = r.evaluations;
                        if in_lanes {
                            lanes = lanes.min(s);
                        } else {
                            one = one.min(s);
                        }
                    }
                }
                let (one, many) = (evaluations as f64 / one, evaluations as f64 / lanes);
                out.push(MultistartPoint {
                    scenario,
                    threads: t,
                    starts,
                    evaluations,
                    one_at_a_time_per_s: one,
                    lanes_per_s: many,
                    ratio: many / one,
                });
            }
        }
    }
    Ok(out)
}
