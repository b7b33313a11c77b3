//! The gait-tuning problem: the bounded variable space of one gait type (logistic transform), the
//! trial-averaged evaluation of a candidate on the walker, and its constraint checks.

use rayon::prelude::*;
use swarmgear_model::gait::{GaitError, GaitParams, GaitType, generate_schedule};
use swarmgear_model::walker::{WalkMetrics, simulate_schedule_metrics};

use super::fidelity::WalkerFidelity;
use super::{
    ActiveBounds, Bound, GaitEvaluation, GaitTuningRequest, INFEASIBLE_COST, Infeasibility, ObjectiveTerms,
    TrialMetrics,
};

/// Number of continuous variables per gait type.
pub(super) const DIM: usize = 5;

/// The box of one gait type and the map between the solver's ℝ⁵ and gait parameters.
#[derive(Debug, Clone)]
pub(super) struct Space {
    pub gait: GaitType,
    pub names: [&'static str; DIM],
    pub bounds: [Bound; DIM],
    pub base: GaitParams,
}

impl Space {
    /// Variables: β_init, stroke/α_max, swing (spiral compression / swing height), servo speed,
    /// command period.
    pub fn new(request: &GaitTuningRequest, gait: GaitType) -> Self {
        let b = &request.bounds;
        match gait {
            GaitType::Type1 => Self {
                gait,
                names: [
                    "beta_init_rad",
                    "stroke_fraction",
                    "spiral_compression",
                    "servo_speed_rad_s",
                    "command_period_s",
                ],
                bounds: [
                    b.beta_init_rad,
                    b.stroke_fraction,
                    b.spiral_compression,
                    b.servo_speed_rad_s,
                    b.command_period_s,
                ],
                base: request.base_type1,
            },
            GaitType::Type2 => Self {
                gait,
                names: [
                    "beta_init_rad",
                    "alpha_max_rad",
                    "swing_height_m",
                    "servo_speed_rad_s",
                    "command_period_s",
                ],
                bounds: [
                    b.beta_init_rad,
                    b.alpha_max_rad,
                    b.swing_height_m,
                    b.servo_speed_rad_s,
                    b.command_period_s,
                ],
                base: request.base_type2,
            },
        }
    }

    /// The variable values of a gait, in space order.
    pub fn values(&self, p: &GaitParams) -> [f64; DIM] {
        match self.gait {
            GaitType::Type1 => [
                p.beta_init_rad,
                p.type1.stroke_fraction,
                p.type1.spiral_compression,
                p.servo_speed_rad_s,
                p.command_period_s,
            ],
            GaitType::Type2 => [
                p.beta_init_rad,
                p.type2.alpha_max_rad,
                p.type2.swing_height_m,
                p.servo_speed_rad_s,
                p.command_period_s,
            ],
        }
    }

    /// Gait parameters from variable values (steps untouched).
    pub fn with_values(&self, v: &[f64; DIM]) -> GaitParams {
        let mut p = self.base;
        p.beta_init_rad = v[0];
        p.servo_speed_rad_s = v[3];
        p.command_period_s = v[4];
        match self.gait {
            GaitType::Type1 => {
                p.type1.stroke_fraction = v[1];
                p.type1.spiral_compression = v[2];
            }
            GaitType::Type2 => {
                p.type2.alpha_max_rad = v[1];
                p.type2.swing_height_m = v[2];
            }
        }
        p
    }

    /// The logistic map from the solver's coordinates into the box.
    pub fn to_params(&self, x: &[f64]) -> GaitParams {
        let mut v = [0.0; DIM];
        for (i, (vi, b)) in v.iter_mut().zip(&self.bounds).enumerate() {
            let xi = x.get(i).copied().unwrap_or(0.0);
            // A NaN coordinate (never produced by Nelder–Mead from finite costs) maps to the centre.
            let s = if xi.is_finite() { 1.0 / (1.0 + (-xi).exp()) } else { 0.5 };
            *vi = b.min + (b.max - b.min) * s;
        }
        self.with_values(&v)
    }

    /// Solver coordinates of normalised positions u ∈ (0, 1) in the box (clamped away from 0, 1).
    pub fn internal_from_unit(&self, u: &[f64; DIM]) -> Vec<f64> {
        u.iter()
            .map(|&ui| {
                let s = ui.clamp(1e-4, 1.0 - 1e-4);
                (s / (1.0 - s)).ln()
            })
            .collect()
    }

    /// Normalised position of a gait's values in the box (may lie outside [0, 1]).
    pub fn unit(&self, p: &GaitParams) -> [f64; DIM] {
        let v = self.values(p);
        let mut u = [0.0; DIM];
        for i in 0..DIM {
            let b = self.bounds[i];
            u[i] = (v[i] - b.min) / (b.max - b.min);
        }
        u
    }

    /// Whether a gait's values all lie inside the box.
    pub fn contains(&self, p: &GaitParams) -> bool {
        self.values(p).iter().zip(&self.bounds).all(|(v, b)| b.contains(*v))
    }

    /// Variables within 1 % of the range from a bound.
    pub fn active_bounds(&self, p: &GaitParams) -> ActiveBounds {
        let mut a = ActiveBounds::default();
        for (i, u) in self.unit(p).iter().enumerate() {
            if *u <= 0.01 {
                a.at_min.push(self.names[i].to_owned());
            } else if *u >= 0.99 {
                a.at_max.push(self.names[i].to_owned());
            }
        }
        a
    }
}

/// Seed of trial `j` (or of any other stream `j`) derived from the request seed (SplitMix64).
pub(super) fn mix(seed: u64, j: u64) -> u64 {
    let mut z = seed ^ j.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Evaluate a candidate on the request's inner-loop walker.
pub(super) fn evaluate(request: &GaitTuningRequest, params: &GaitParams) -> GaitEvaluation {
    evaluate_with(request, params, request.fidelity.inner)
}

/// Evaluate a candidate on the walker of `fidelity`: cover the distance, build the schedule once,
/// walk every trial in parallel (the physics walker has no noise: one walk), reduce in trial
/// order, check the torque constraint, weigh the terms.
/// Physics walks per evaluation: the request's trials when the servos have tracking noise,
/// else one.
pub fn physics_trials(request: &GaitTuningRequest) -> usize {
    if request.walker.tracking.noise_std_rad > 0.0 { request.trials } else { 1 }
}

pub(super) fn evaluate_with(
    request: &GaitTuningRequest,
    params: &GaitParams,
    fidelity: WalkerFidelity,
) -> GaitEvaluation {
    let cfg = &request.walker;
    let infeasible = |params: GaitParams, why: Infeasibility, violation: f64| GaitEvaluation {
        params,
        terms: ObjectiveTerms::default(),
        metrics: TrialMetrics::default(),
        infeasible: Some(why),
        cost: INFEASIBLE_COST + violation,
    };
    let p = match params.covering(&cfg.robot, request.distance_m) {
        Ok(p) => p,
        Err(e) => return infeasible(*params, Infeasibility::Gait { reason: e.to_string() }, 1.0),
    };
    let schedule = match generate_schedule(&cfg.robot, &cfg.servos, &p) {
        Ok(s) => s,
        Err(e) => {
            let violation = gait_violation(&e);
            return infeasible(p, Infeasibility::Gait { reason: e.to_string() }, violation);
        }
    };
    // Seeded trials; the physics walker walks one when the servos have no tracking noise (every
    // trial would be the same walk).
    let count = match fidelity {
        WalkerFidelity::Kinematic => request.trials,
        WalkerFidelity::Physics => physics_trials(request),
    };
    let trials: Vec<Result<WalkMetrics, String>> = (0..count)
        .into_par_iter()
        .map(|j| {
            let seeded = cfg.with_seed(mix(request.seed, j as u64));
            match fidelity {
                WalkerFidelity::Kinematic => {
                    simulate_schedule_metrics(&seeded, &p, &schedule).map_err(|e| e.to_string())
                }
                WalkerFidelity::Physics => swarmgear_physics::simulate_schedule_metrics(
                    &seeded,
                    &request.fidelity.physics,
                    &p,
                    &schedule,
                )
                .map(|m| m.walk)
                .map_err(|e| e.to_string()),
            }
        })
        .collect();
    let mut runs: Vec<WalkMetrics> = Vec::with_capacity(trials.len());
    for t in trials {
        match t {
            Ok(m) => runs.push(m),
            Err(reason) => return infeasible(p, Infeasibility::Walk { reason }, 1.0),
        }
    }
    let metrics = average(&runs);
    if let Some(worst) = runs.iter().max_by(|a, b| a.max_torque_ratio.total_cmp(&b.max_torque_ratio))
        && worst.max_torque_ratio > cfg.torque_margin
    {
        let why = Infeasibility::Torque {
            ratio: worst.max_torque_ratio,
            margin: cfg.torque_margin,
            servo: worst.max_torque_servo,
        };
        let mut e = infeasible(p, why, worst.max_torque_ratio - cfg.torque_margin);
        e.metrics = metrics;
        return e;
    }
    let w = &request.weights;
    let mut terms = ObjectiveTerms {
        mean_crosstrack: w.mean_crosstrack_per_m * metrics.mean_crosstrack_m,
        max_crosstrack: w.max_crosstrack_per_m * metrics.max_crosstrack_m,
        yaw_std: w.yaw_std_per_rad * metrics.yaw_std_rad,
        time_per_metre: w.time_per_metre_per_s_m * metrics.time_per_metre_s,
        total: 0.0,
    };
    terms.total = terms.mean_crosstrack + terms.max_crosstrack + terms.yaw_std + terms.time_per_metre;
    if !terms.total.is_finite() {
        // A walk that does not advance has an infinite time per metre: no usable gait.
        let why = Infeasibility::Walk { reason: "the robot does not advance".into() };
        let mut e = infeasible(p, why, 1.0);
        e.metrics = metrics;
        return e;
    }
    GaitEvaluation { params: p, terms, metrics, infeasible: None, cost: terms.total }
}

/// A size of a gait-generation failure, so the simplex can tell worse from less bad.
fn gait_violation(e: &GaitError) -> f64 {
    match e {
        GaitError::Unreachable { distance_m, .. } => 1.0 + 100.0 * distance_m,
        GaitError::JointLimit { value, min, max, .. } => 1.0 + (min - value).max(value - max).max(0.0),
        _ => 1.0,
    }
}

fn average(runs: &[WalkMetrics]) -> TrialMetrics {
    let n = runs.len().max(1) as f64;
    let mean = |f: fn(&WalkMetrics) -> f64| runs.iter().map(f).sum::<f64>() / n;
    let max = |f: fn(&WalkMetrics) -> f64| runs.iter().map(f).fold(0.0, f64::max);
    let worst_torque = runs.iter().max_by(|a, b| a.max_torque_ratio.total_cmp(&b.max_torque_ratio));
    TrialMetrics {
        mean_crosstrack_m: mean(|m| m.mean_crosstrack_m),
        max_crosstrack_m: mean(|m| m.max_crosstrack_m),
        worst_crosstrack_m: max(|m| m.max_crosstrack_m),
        yaw_std_rad: mean(|m| m.yaw_std_rad),
        time_per_metre_s: mean(|m| m.time_per_metre_s),
        mean_step_length_m: mean(|m| m.mean_step_length_m),
        end_deviation_m: mean(|m| m.end_deviation_m),
        distance_m: mean(|m| m.distance_m),
        max_foot_slip_m: max(|m| m.max_foot_slip_m),
        max_torque_ratio: max(|m| m.max_torque_ratio),
        max_torque_servo: worst_torque.map(|m| m.max_torque_servo),
        trials: runs.len(),
    }
}
