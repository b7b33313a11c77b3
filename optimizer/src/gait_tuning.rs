//! Gait tuning by simulation in the loop: for each gait type separately, Nelder–Mead (multi-start,
//! argmin) over β_init, the stroke (type 1) or α_max (type 2), the swing height, the servo speed and
//! the command period, scored by the walker with its noise model over seeded trials run in parallel.
//!
//! # Problem
//!
//! The gait type is discrete, so each requested type is tuned on its own and the results compared.
//! Per type there are five continuous variables; each lives in a box given by [`GaitBounds`] and is
//! reached through the logistic transform p = lo + (hi − lo)/(1 + e^{−x}), so the unconstrained
//! solver can never leave the box (the same device as the formation tuner). A bound is reported as
//! *active* when the optimum lies within 1 % of the range from it.
//!
//! # Constraints (rejections, never penalties that could win)
//!
//! * reach and joint limits along the whole gait: the model's schedule generator refuses a gait
//!   whose foot targets leave a leg's workspace or need a joint beyond its limits;
//! * servo speed within the data sheet: the speed bound is validated against the slowest joint
//!   servo's no-load speed, and the generator re-checks every candidate;
//! * static joint torques within stall torque × `walker.torque_margin` in every trial;
//! * the walk itself must succeed (the robot must not tip over or lose support).
//!
//! A candidate that breaks one is *infeasible*: the solver sees the finite cost
//! [`INFEASIBLE_COST`] plus a measure of the violation (so the simplex is pushed back towards the
//! feasible region), and the tuner never reports it as the best — the best is tracked among
//! feasible evaluations only, whatever argmin's own state says.
//!
//! # Objective
//!
//! J = w_mean·ē_mean + w_max·ē_max + w_yaw·σ̄_ψ + w_time·t̄_m, where ē_mean and ē_max are the mean and
//! max |crosstrack| error of a straight walk of `distance_m`, σ̄_ψ the yaw standard deviation and
//! t̄_m the time per metre, each averaged over `trials` seeded walks. Trial j uses seed
//! `mix(seed, j)` for *every* candidate (common random numbers), so two candidates are compared on
//! the same noise and the objective is a deterministic function of the parameters. Trials run in
//! parallel (rayon) and are reduced in index order; starts run in parallel and are reduced in
//! start order: the result does not depend on the thread count.
//!
//! The paper's best setting (type 2, β_init 45°, 45 °/s, 0.025 s, the base type-2 shape) is
//! evaluated on the same simulator and returned next to the tuned result; when it lies inside the
//! bounds it is also the first start of the type-2 search, so the tuned objective can only be lower
//! or equal.
//!
//! ## References
//!
//! * J. A. Nelder, R. Mead, "A simplex method for function minimization", *Computer Journal* 7
//!   (1965); argmin's `NelderMead`.
//! * F. James, M. Roos, MINUIT (1975): bounded parameters through a smooth internal transform.
//! * SwarmGear paper §IV-B, Table IV (the tuned walk: β 45°, 45 °/s, 0.025 s); SPEC §2.

pub mod fidelity;
mod problem;
mod solve;
#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};
use swarmgear_model::gait::{GaitError, GaitParams, GaitType};
use swarmgear_model::walker::{ServoId, WalkError, WalkerConfig};

use crate::run_control::{RunControl, RunStatus};

pub use fidelity::{FidelitySettings, MultiFidelityResult, RerankedCandidate, WalkerFidelity, spearman};
pub use problem::physics_trials;

/// The cost the solver sees for an infeasible candidate (plus the violation measure).
pub const INFEASIBLE_COST: f64 = 1.0e6;

/// A closed interval of one decision variable (SI units, angles in rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bound {
    /// Lower end.
    pub min: f64,
    /// Upper end (> `min`).
    pub max: f64,
}

/// The box of the continuous decision variables.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaitBounds {
    /// β_init, rad. Default 25°–65° (the model accepts 10°–80°; the paper tried 30° and 45°).
    pub beta_init_rad: Bound,
    /// Type 2: α_max, rad. Default 5°–40°.
    pub alpha_max_rad: Bound,
    /// Type 2: swing height, m. Default 0.01–0.08.
    pub swing_height_m: Bound,
    /// Type 1: stroke as the fraction m of the stance start x_f. Default 0.3–1.0.
    pub stroke_fraction: Bound,
    /// Type 1: swing height as the spiral compression c (apex c·x_f/2). Default 0.2–1.2.
    pub spiral_compression: Bound,
    /// Servo speed (profile velocity), rad/s. Default 15–180 °/s; the upper end must not exceed the
    /// slowest joint servo's no-load speed (MX-106: 270 °/s).
    pub servo_speed_rad_s: Bound,
    /// Command period, s. Default 0.01–0.1.
    pub command_period_s: Bound,
}

/// Weights of the objective terms (each term is weight × value, so a weight's unit is the inverse
/// of its term's unit). The defaults scale each term by the paper's measured magnitudes (Table IV
/// and §IV-B: 2 cm mean and 5 cm max crosstrack, 3° yaw standard deviation) and a 50 s/m walk, so
/// each would score 1 on the real robot. The simulated walker is far straighter than the measured
/// robot, so with these weights the time term dominates the simulated objective.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaitWeights {
    /// Per metre of mean |crosstrack|. Default 50 (2 cm → 1).
    pub mean_crosstrack_per_m: f64,
    /// Per metre of max |crosstrack|. Default 20 (5 cm → 1).
    pub max_crosstrack_per_m: f64,
    /// Per radian of yaw standard deviation. Default 19.1 (3° → 1).
    pub yaw_std_per_rad: f64,
    /// Per s/m of time per metre. Default 0.02 (50 s/m → 1).
    pub time_per_metre_per_s_m: f64,
}

/// How much work the solver may do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaitBudget {
    /// Objective evaluations per gait type, shared equally among the starts (≥ 6 per start, the
    /// size of the initial simplex). Default 60.
    pub max_evaluations: usize,
    /// Nelder–Mead starts per gait type (≥ 1). Default 2.
    pub starts: usize,
    /// Convergence: standard deviation of the simplex costs below this (> 0). Default 1e-3.
    pub sd_tolerance: f64,
    /// Size of the initial simplex in transformed coordinates (> 0). Default 0.8.
    pub initial_step: f64,
}

/// A gait-tuning request (plain data; [`GaitTuningRequest::validate`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaitTuningRequest {
    /// Robot, servos, noise model and torque margin of the walker. Its `seed` is ignored: trial
    /// seeds come from [`Self::seed`].
    pub walker: WalkerConfig,
    /// Gait types to tune (each separately). Default both.
    pub gaits: Vec<GaitType>,
    /// Type-1 fields that are not tuned (the stance start fraction s). Default the MorphoGear set.
    pub base_type1: GaitParams,
    /// Type-2 fields that are not tuned (compensation, dwell) and the paper's shape. Default
    /// [`GaitParams::paper_type2`].
    pub base_type2: GaitParams,
    /// Length of the straight walk, m (> 0). Default 1.0 (the paper's trials).
    pub distance_m: f64,
    /// Seeded walks per evaluation (1–64). Default 4 (the paper ran 4 trials per setting).
    pub trials: usize,
    /// Decision-variable box.
    pub bounds: GaitBounds,
    /// Objective weights.
    pub weights: GaitWeights,
    /// Solver budget.
    pub budget: GaitBudget,
    /// Seed of the trials and of the random starts.
    pub seed: u64,
    /// Which walker scores the search and whether the physics walker re-ranks its top
    /// candidates (issue 14). Default: kinematic, no re-ranking.
    #[serde(default)]
    pub fidelity: FidelitySettings,
}

/// The objective terms of one evaluation, each already weighted; `total` is their sum.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ObjectiveTerms {
    pub mean_crosstrack: f64,
    pub max_crosstrack: f64,
    pub yaw_std: f64,
    pub time_per_metre: f64,
    pub total: f64,
}

/// Walk metrics averaged over the trials (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TrialMetrics {
    /// Mean |crosstrack|, m (trial average).
    pub mean_crosstrack_m: f64,
    /// Max |crosstrack|, m (trial average).
    pub max_crosstrack_m: f64,
    /// The largest max |crosstrack| of any trial, m.
    pub worst_crosstrack_m: f64,
    /// Yaw standard deviation, rad (trial average).
    pub yaw_std_rad: f64,
    /// Time per metre, s/m (trial average).
    pub time_per_metre_s: f64,
    /// Mean step length, m (trial average).
    pub mean_step_length_m: f64,
    /// |Crosstrack| at the end point, m (trial average).
    pub end_deviation_m: f64,
    /// Distance walked, m (trial average).
    pub distance_m: f64,
    /// Largest foot slip of any trial, m.
    pub max_foot_slip_m: f64,
    /// Largest |static torque| / stall torque of any trial.
    pub max_torque_ratio: f64,
    /// The servo with that ratio.
    pub max_torque_servo: Option<ServoId>,
    /// Number of trials.
    pub trials: usize,
}

/// Which constraint an infeasible candidate breaks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Infeasibility {
    /// The gait generator refused it (reach, joint limit, servo speed): the model's message.
    Gait { reason: String },
    /// A static joint torque above stall torque × margin.
    Torque { ratio: f64, margin: f64, servo: ServoId },
    /// The walk failed (tipped over, lost support): the model's message.
    Walk { reason: String },
}

/// One evaluated candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaitEvaluation {
    /// The full gait parameters (steps set to cover the distance).
    pub params: GaitParams,
    /// Weighted objective terms (zero when infeasible).
    pub terms: ObjectiveTerms,
    /// Trial-averaged metrics (default when the gait could not be built).
    pub metrics: TrialMetrics,
    /// `None` when feasible.
    pub infeasible: Option<Infeasibility>,
    /// What the solver saw: `terms.total` when feasible, else [`INFEASIBLE_COST`] + violation.
    pub cost: f64,
}

/// Which bounds the optimum touches (within 1 % of the range).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ActiveBounds {
    /// Names of variables at their lower bound.
    pub at_min: Vec<String>,
    /// Names of variables at their upper bound.
    pub at_max: Vec<String>,
}

/// The outcome for one gait type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaitTypeResult {
    /// Which gait.
    pub gait: GaitType,
    /// The best feasible evaluation, if any was found.
    pub best: Option<GaitEvaluation>,
    /// Bounds active at `best`.
    pub active_bounds: ActiveBounds,
    /// Objective evaluations spent on this type.
    pub evaluations: usize,
    /// Of which infeasible.
    pub infeasible_evaluations: usize,
    /// Why the search stopped.
    pub status: RunStatus,
}

/// The outcome of [`tune_gait`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaitTuningResult {
    /// The best feasible candidate over all gait types (lowest objective), if any.
    pub best: Option<GaitEvaluation>,
    /// Per gait type, in request order.
    pub per_gait: Vec<GaitTypeResult>,
    /// The paper's best (type 2, β_init 45°, 45 °/s, 0.025 s) on the same simulator and trials.
    pub paper_best: GaitEvaluation,
    /// Whether the paper's best lies inside the bounds (it is representable).
    pub paper_best_in_bounds: bool,
    /// Total evaluations (the paper's best included).
    pub evaluations: usize,
    /// Cancelled if any type was cancelled, else budget exhausted if any was, else converged.
    pub status: RunStatus,
    /// The request seed.
    pub seed: u64,
    /// The physics re-ranking of the kinematic search's top candidates, when requested
    /// (`fidelity.rerank_top_k > 0` with the kinematic inner loop).
    #[serde(default)]
    pub multi_fidelity: Option<MultiFidelityResult>,
}

/// Bad tuning input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GaitTuningError {
    /// A bound is not finite or not ordered.
    #[error("bound {name} = [{min}, {max}] is invalid ({reason})")]
    InvalidBound { name: &'static str, min: f64, max: f64, reason: &'static str },
    /// A scalar setting is out of range.
    #[error("{field} = {} is invalid ({requirement})", swarmgear_model::shown::shown(.value))]
    InvalidSetting { field: &'static str, value: f64, requirement: &'static str },
    /// No gait type to tune.
    #[error("no gait type to tune")]
    NoGaits,
    /// A base gait has the wrong type or invalid ranges.
    #[error("base gait for {gait:?}: {source}")]
    BaseGait { gait: GaitType, source: GaitError },
    /// The walker configuration is invalid.
    #[error("walker configuration: {0}")]
    Walker(WalkError),
}

impl Bound {
    /// An interval from its ends.
    pub fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// Whether `v` lies inside (closed).
    pub fn contains(self, v: f64) -> bool {
        v >= self.min && v <= self.max
    }
}

impl Default for GaitBounds {
    fn default() -> Self {
        let deg = f64::to_radians;
        Self {
            beta_init_rad: Bound::new(deg(25.0), deg(65.0)),
            alpha_max_rad: Bound::new(deg(5.0), deg(40.0)),
            swing_height_m: Bound::new(0.01, 0.08),
            stroke_fraction: Bound::new(0.3, 1.0),
            spiral_compression: Bound::new(0.2, 1.2),
            servo_speed_rad_s: Bound::new(deg(15.0), deg(180.0)),
            command_period_s: Bound::new(0.01, 0.1),
        }
    }
}

impl Default for GaitWeights {
    fn default() -> Self {
        Self {
            mean_crosstrack_per_m: 50.0,
            max_crosstrack_per_m: 20.0,
            yaw_std_per_rad: 1.0 / 3f64.to_radians(),
            time_per_metre_per_s_m: 0.02,
        }
    }
}

impl Default for GaitBudget {
    fn default() -> Self {
        Self { max_evaluations: 60, starts: 2, sd_tolerance: 1e-3, initial_step: 0.8 }
    }
}

impl Default for GaitTuningRequest {
    fn default() -> Self {
        Self {
            walker: WalkerConfig::default(),
            gaits: vec![GaitType::Type1, GaitType::Type2],
            base_type1: GaitParams::paper_type1(),
            base_type2: GaitParams::paper_type2(),
            distance_m: 1.0,
            trials: 4,
            bounds: GaitBounds::default(),
            weights: GaitWeights::default(),
            budget: GaitBudget::default(),
            seed: 0,
            fidelity: FidelitySettings::default(),
        }
    }
}

impl GaitBounds {
    /// Check every interval: finite, min < max, inside the model's ranges; the speed bound at most
    /// the slowest joint servo's no-load speed (`max_speed_rad_s`).
    pub fn validate(&self, max_speed_rad_s: f64) -> Result<(), GaitTuningError> {
        let deg = f64::to_radians;
        let ranges = [
            ("beta_init_rad", self.beta_init_rad, deg(10.0), deg(80.0)),
            ("alpha_max_rad", self.alpha_max_rad, deg(0.5), deg(60.0)),
            ("swing_height_m", self.swing_height_m, 1e-3, 0.15),
            ("stroke_fraction", self.stroke_fraction, 1e-3, 1.0),
            ("spiral_compression", self.spiral_compression, 1e-3, 2.0),
            ("servo_speed_rad_s", self.servo_speed_rad_s, 1e-6, max_speed_rad_s),
            ("command_period_s", self.command_period_s, 0.001, 1.0),
        ];
        for (name, b, lo, hi) in ranges {
            if !(b.min.is_finite() && b.max.is_finite()) {
                return Err(GaitTuningError::InvalidBound {
                    name,
                    min: b.min,
                    max: b.max,
                    reason: "not finite",
                });
            }
            if b.min >= b.max {
                return Err(GaitTuningError::InvalidBound {
                    name,
                    min: b.min,
                    max: b.max,
                    reason: "need min < max",
                });
            }
            if b.min < lo || b.max > hi {
                return Err(GaitTuningError::InvalidBound {
                    name,
                    min: b.min,
                    max: b.max,
                    reason: "outside the model's range (servo speed: above the no-load speed)",
                });
            }
        }
        Ok(())
    }
}

impl GaitWeights {
    /// Check every weight is finite and ≥ 0, and not all are 0.
    pub fn validate(&self) -> Result<(), GaitTuningError> {
        let all = [
            ("weights.mean_crosstrack_per_m", self.mean_crosstrack_per_m),
            ("weights.max_crosstrack_per_m", self.max_crosstrack_per_m),
            ("weights.yaw_std_per_rad", self.yaw_std_per_rad),
            ("weights.time_per_metre_per_s_m", self.time_per_metre_per_s_m),
        ];
        for (field, value) in all {
            if !(value.is_finite() && value >= 0.0) {
                return Err(GaitTuningError::InvalidSetting { field, value, requirement: "finite and >= 0" });
            }
        }
        if all.iter().all(|(_, v)| *v == 0.0) {
            return Err(GaitTuningError::InvalidSetting {
                field: "weights",
                value: 0.0,
                requirement: "at least one weight > 0",
            });
        }
        Ok(())
    }
}

impl GaitBudget {
    /// Check the budget: ≥ 1 start, ≥ 6 evaluations per start, positive tolerance and step.
    pub fn validate(&self) -> Result<(), GaitTuningError> {
        if self.starts == 0 || self.starts > 64 {
            return Err(GaitTuningError::InvalidSetting {
                field: "budget.starts",
                value: self.starts as f64,
                requirement: "1..=64",
            });
        }
        if self.max_evaluations < 6 * self.starts {
            return Err(GaitTuningError::InvalidSetting {
                field: "budget.max_evaluations",
                value: self.max_evaluations as f64,
                requirement: ">= 6 per start (the initial simplex)",
            });
        }
        for (field, value) in
            [("budget.sd_tolerance", self.sd_tolerance), ("budget.initial_step", self.initial_step)]
        {
            if !(value.is_finite() && value > 0.0) {
                return Err(GaitTuningError::InvalidSetting { field, value, requirement: "finite and > 0" });
            }
        }
        Ok(())
    }
}

impl GaitTuningRequest {
    /// Check everything: walker, bounds, weights, budget, trials, distance, base gaits.
    pub fn validate(&self) -> Result<(), GaitTuningError> {
        self.walker.validate().map_err(GaitTuningError::Walker)?;
        if self.gaits.is_empty() {
            return Err(GaitTuningError::NoGaits);
        }
        self.bounds.validate(self.walker.servos.min_no_load_speed_rad_s())?;
        self.weights.validate()?;
        self.budget.validate()?;
        if self.trials == 0 || self.trials > 64 {
            return Err(GaitTuningError::InvalidSetting {
                field: "trials",
                value: self.trials as f64,
                requirement: "1..=64",
            });
        }
        if !(self.distance_m.is_finite() && self.distance_m > 0.0 && self.distance_m <= 100.0) {
            return Err(GaitTuningError::InvalidSetting {
                field: "distance_m",
                value: self.distance_m,
                requirement: "finite, > 0 and <= 100",
            });
        }
        self.fidelity.validate()?;
        for (gait, base) in [(GaitType::Type1, &self.base_type1), (GaitType::Type2, &self.base_type2)] {
            if base.gait != gait {
                return Err(GaitTuningError::BaseGait {
                    gait,
                    source: GaitError::MountLayout {
                        gait: base.gait,
                        reason: "base gait has the other type",
                    },
                });
            }
            base.validate_ranges(&self.walker.servos)
                .map_err(|source| GaitTuningError::BaseGait { gait, source })?;
        }
        Ok(())
    }

    /// The paper's best setting within this request: the base type-2 shape with β_init 45°,
    /// 45 °/s and 0.025 s.
    pub fn paper_best_params(&self) -> GaitParams {
        GaitParams {
            beta_init_rad: 45f64.to_radians(),
            servo_speed_rad_s: 45f64.to_radians(),
            command_period_s: 0.025,
            ..self.base_type2
        }
    }
}

impl GaitTuningResult {
    /// The tuned gait's objective minus the paper's best's (≤ 0 when tuning helped); `None` without
    /// a feasible tuned gait or when the paper's best is infeasible.
    pub fn improvement_over_paper(&self) -> Option<f64> {
        let best = self.best.as_ref()?;
        if self.paper_best.infeasible.is_some() {
            return None;
        }
        Some(best.terms.total - self.paper_best.terms.total)
    }

    /// The gait the run recommends and whether the physics re-ranking chose it: the re-ranking's
    /// winner (its physics evaluation) when there is one, else the search's best (evaluated by
    /// the search's walker). `None` without a feasible gait.
    pub fn recommended(&self) -> Option<(&GaitEvaluation, bool)> {
        match self.multi_fidelity.as_ref().and_then(|mf| mf.winner_evaluations()) {
            Some((_, physics)) => Some((physics, true)),
            None => self.best.as_ref().map(|b| (b, false)),
        }
    }
}

/// Evaluate one gait on the request's simulator and trials (steps set to cover `distance_m`).
pub fn evaluate_gait(
    request: &GaitTuningRequest,
    params: &GaitParams,
) -> Result<GaitEvaluation, GaitTuningError> {
    request.validate()?;
    Ok(problem::evaluate(request, params))
}

/// Tune every requested gait type; see the module docs.
pub fn tune_gait(
    request: &GaitTuningRequest,
    control: RunControl<'_>,
) -> Result<GaitTuningResult, GaitTuningError> {
    request.validate()?;
    Ok(solve::run(request, control))
}
