//! Formation tuning by simulation in the loop: the impedance link (ω_n, K_v with ζ = 1 by
//! construction) or the APF gains (k_att, v_max) that minimise a weighted, term-by-term objective
//! of the swarm simulator, by multi-start Nelder–Mead or particle swarm (argmin), starts in
//! parallel (rayon), with the paper's set evaluated on the same simulator for comparison.
//!
//! # Decision variables
//!
//! Impedance: ω_n (rad/s) and K_v (N·s/m); the gauge M is fixed by the request (default 1.9, the
//! paper's), K = M ω_n² and D = 2√(MK), so ζ = 1 holds by construction (up to rounding) for every
//! candidate. APF: k_att (1/s) and v_max (m/s); k_rep and d_0 are fixed by the request. ω_n and
//! k_att are searched on a log scale, K_v and v_max on a linear one.
//!
//! # Bounds
//!
//! Nelder–Mead is unconstrained, so each bounded variable is mapped through the smooth sine
//! transform x = lo + (hi − lo)·(1 + sin u)/2 (on the log scale for ω_n, k_att): every u is a
//! feasible x, bounds are reachable exactly, and no penalty distorts the objective. Particle swarm
//! runs on the unit box s ∈ [0, 1]² (x = lo + (hi − lo)·s) and argmin clamps its particles to it.
//! A bound is reported active when the optimum lies within [`ACTIVE_BOUND_TOLERANCE`] of the
//! interval's width (on the variable's search scale) from it.
//!
//! # Objective
//!
//! J = w_rms·RMS + w_max·max + w_acc·e_a² + w_v·e_v² + w_sep·e_d² + w_over·overshoot, with RMS and
//! max the pooled formation error of the simulated drones against their anchors (m), e_a and e_v
//! the relative excess of the setpoint acceleration and speed over the limits (fractions of the
//! drone model's a_max and v_max), e_d the relative deficit of the minimum separation below d_min,
//! and the overshoot past the anchor at the leader's stops (m). Every term is reported. Without
//! the limit terms the optimum degenerates into a very stiff link with K_v/K equal to the drones'
//! lag (the setpoint simply leads by it): the RMS keeps falling as ω_n grows (0.098 m at the
//! paper's ω_n = 3.3, 0.062 m at 12, 0.047 m at 40 rad/s on paper-square), so the default limit on
//! the setpoint acceleration is half the drone's a_max, leaving the other half to the tracking
//! loop. A simulator failure at a candidate (the command filter infeasible) scores +∞.
//!
//! # Determinism
//!
//! The evaluation budget is split over the starts in fixed shares; start i draws its initial point
//! from ChaCha8 seeded with the request seed on stream i; starts are reduced in index order (ties
//! to the lower index). The result is the same for any rayon thread count (cancellation aside).
//!
//! ## References
//! - Nelder & Mead, "A simplex method for function minimization", Computer Journal 7, 1965.
//! - Kennedy & Eberhart, "Particle swarm optimization", ICNN 1995 (argmin's `ParticleSwarm`).
//! - Brent, "Algorithms for minimization without derivatives", 1973 (the 1-D K_v search).
//! - James, "MINUIT" reference manual, CERN D506 (the sine transform for bounded parameters).
//! - SPEC §3, §4, §6; Tsykunov et al., "SwarmTouch", 2019.

mod ensemble;
mod lockstep;
mod problem;
pub mod robust;
#[cfg(test)]
mod robust_tests;
mod search;
mod simplex;
#[cfg(test)]
mod tests;
mod validate;

pub use ensemble::{
    CVAR_ALPHA, ENSEMBLE_SAMPLES, Ensemble, FleetScore, MAX_MEMBERS, MAX_SAMPLES, Risk, fleet_configs,
};
pub use problem::{CandidateParams, Coordinates, FormationProblem};
pub(crate) use search::tune_metered;

use serde::{Deserialize, Serialize};
use swarmgear_model::Vec3;
use swarmgear_model::apf::ApfParams;
use swarmgear_model::command_filter::CommandFilter;
use swarmgear_model::drone::DroneParams;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{
    Controller, CoupledScheme, Fidelity, MetricsOptions, OffsetFrame, SwarmConfig, SwarmMetrics,
};
use swarmgear_model::topology::Topology;
use swarmgear_model::trajectory::Trajectory;

use crate::error::OptimizerError;
use crate::run_control::{RunControl, RunStatus};

/// Relative distance (fraction of the interval's width on the search scale) within which an
/// optimum counts as sitting on a bound.
pub const ACTIVE_BOUND_TOLERANCE: f64 = 1e-3;

/// Builds a fresh command filter for one simulation (e.g. the QP `SafetyFilter`); called once per
/// evaluation so filter state never leaks between candidates.
pub type FilterFactory = dyn Fn() -> Box<dyn CommandFilter> + Send + Sync;

/// A closed interval [lo, hi] of a decision variable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound (> lo).
    pub hi: f64,
}

/// Search bounds (plain data; defaults documented per field).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// Link natural frequency ω_n, rad/s (lo > 0). Default [0.5, 8]: from a link much slower than
    /// the drones (ω_d ≈ 3.8) to one about twice as fast. A virtual link far stiffer than the
    /// drones can follow is the degenerate optimum (a stiff link plus a large K_v that merely
    /// leads the drones' lag, which over-fits the drone model); widen it deliberately if wanted.
    pub omega_n: Interval,
    /// Leader-speed gain K_v, N·s/m, either sign. Default [−30, 30] (for M = 1.9): a steady
    /// lead or lag |K_v/K| of up to 0.25 s at the paper's K = 20.88 (the drones' own lag is about
    /// 0.37 s), and room for a trailing swarm as in SwarmTouch (−12). Scale it with M.
    pub kv: Interval,
    /// APF attraction gain k_att, 1/s (lo > 0). Default [0.2, 10].
    pub k_att: Interval,
    /// APF velocity saturation, m/s (lo > 0). Default [0.1, 1.5] (the paper's followers peaked at
    /// 0.47 m/s under APF; the drone model limits at its own v_max).
    pub apf_v_max: Interval,
}

/// Weights of the objective terms (plain data; all ≥ 0, not all zero).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Weights {
    /// Formation RMS error, per m. Default 1.
    pub rms: f64,
    /// Formation max error, per m. Default 0.25.
    pub max: f64,
    /// Squared relative setpoint-acceleration excess. Default 10.
    pub accel: f64,
    /// Squared relative setpoint-speed excess. Default 10.
    pub speed: f64,
    /// Squared relative minimum-separation deficit. Default 10.
    pub separation: f64,
    /// Overshoot, per m. Default 0.1.
    pub overshoot: f64,
}

/// Limits the penalty terms measure against (plain data).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Setpoint-acceleration limit as a fraction of the drone model's a_max (> 0). Default 0.5:
    /// half the authority stays with the tracking loop, which must also absorb the lag the setpoint
    /// lead asks it to make up.
    pub accel_fraction: f64,
    /// Setpoint-speed limit as a fraction of the drone model's v_max (> 0). Default 1.0: a faster
    /// setpoint cannot be flown at all.
    pub speed_fraction: f64,
    /// Minimum separation between any two agents (leader included), m (> 0). Default 0.3, the
    /// safety filter's default d_min.
    pub d_min: f64,
}

/// Evaluation budget (plain data).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Budget {
    /// Objective evaluations for the search, split evenly over the starts (≥ 4 per start). Default 200.
    pub max_evaluations: usize,
    /// Independent starts, run in parallel (≥ 1). Default 2.
    pub starts: usize,
    /// Evaluations of the 1-D K_v search for the paper's set (0 disables the comparison; ≥ 3
    /// otherwise). Default 40. Not part of `max_evaluations`.
    pub reference_evaluations: usize,
}

/// Which argmin solver each start runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SolverChoice {
    /// Nelder–Mead on the sine-transformed variables; converged when the standard deviation of the
    /// simplex's objective values falls below `sd_tolerance` (> 0).
    NelderMead {
        /// Convergence tolerance on the objective, same unit as J. Default 1e−6.
        sd_tolerance: f64,
    },
    /// Particle swarm on the unit box (global; runs until its budget share is spent).
    ParticleSwarm {
        /// Particles per swarm (≥ 2). Default 10.
        particles: usize,
    },
}

/// The controller family to tune, with the parts that stay fixed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ControllerFamily {
    /// Impedance links over `topology`; tunes ω_n and K_v at ζ = 1.
    Impedance {
        /// Which agents are linked.
        topology: Topology,
        /// The gauge M, kg (> 0). Default 1.9 (the paper's).
        mass: f64,
    },
    /// The APF baseline; tunes k_att and v_max.
    Apf {
        /// Repulsion gain, m³/s (≥ 0). Default 0.02.
        k_rep: f64,
        /// Repulsion range, m (> 0). Default 0.5.
        d0: f64,
    },
}

/// A formation-tuning request: the scenario, the search space and the search settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationRequest {
    /// The leader's trajectory. Default the SPEC's paper-square.
    pub leader: Trajectory,
    /// Follower offsets from the leader, m. Default the paper-square triangle (r = 0.6 m).
    pub offsets: Vec<Vec3>,
    /// Frame of the offsets. Default world.
    pub frame: OffsetFrame,
    /// What to tune. Default impedance over the star, M = 1.9.
    pub controller: ControllerFamily,
    /// Follower drone model. Default [`DroneParams::default`].
    pub drone: DroneParams,
    /// What the simulated world adds to SPEC §4 (cascaded followers, disturbance, leader
    /// measurement noise). Default nothing.
    #[serde(default)]
    pub fidelity: Fidelity,
    /// Tune over an ensemble of drones instead of one model (its fleets replace the follower
    /// model of `fidelity`). Default none.
    #[serde(default)]
    pub ensemble: Option<Ensemble>,
    /// Control period, s. Default 0.025.
    pub dt: f64,
    /// Search bounds.
    pub bounds: Bounds,
    /// Objective weights.
    pub weights: Weights,
    /// Limits of the penalty terms.
    pub limits: Limits,
    /// Evaluation budget.
    pub budget: Budget,
    /// Solver of each start. Default Nelder–Mead.
    pub solver: SolverChoice,
    /// Seed of the starts and of the simulator's position noise. Default 0.
    pub seed: u64,
}

/// The impedance link in every form the paper and the SPEC quote it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImpedanceReport {
    /// Gauge mass M, kg.
    pub m: f64,
    /// Damping D, N·s/m.
    pub d: f64,
    /// Stiffness K, N/m.
    pub k: f64,
    /// Leader-speed gain K_v, N·s/m.
    pub kv: f64,
    /// Natural frequency √(K/M), rad/s.
    pub omega_n: f64,
    /// Damping ratio D / (2√(MK)).
    pub zeta: f64,
}

/// Tuned parameters of either family.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum TunedParams {
    /// An impedance link.
    Impedance(ImpedanceReport),
    /// APF gains.
    Apf(ApfParams),
}

/// One objective term: its raw value and its weighted contribution to J.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Term {
    /// The raw quantity (m, or a dimensionless relative excess).
    pub raw: f64,
    /// Its contribution to J.
    pub weighted: f64,
}

/// The objective, term by term.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ObjectiveTerms {
    /// Pooled formation RMS error against the anchors, m.
    pub rms: Term,
    /// Pooled formation max error, m.
    pub max: Term,
    /// Relative setpoint-acceleration excess (0 within the limit).
    pub accel_excess: Term,
    /// Relative setpoint-speed excess.
    pub speed_excess: Term,
    /// Relative minimum-separation deficit.
    pub separation_deficit: Term,
    /// Overshoot, m.
    pub overshoot: Term,
    /// J, the sum of the weighted terms.
    pub total: f64,
}

impl ObjectiveTerms {
    /// The sum of the weighted terms (what `total` is, NaN aside: a NaN sum is scored +∞).
    pub fn weighted_sum(&self) -> f64 {
        self.rms.weighted
            + self.max.weighted
            + self.accel_excess.weighted
            + self.speed_excess.weighted
            + self.separation_deficit.weighted
            + self.overshoot.weighted
    }

    /// The terms by name, as a study records them: each term's weighted contribution to J under
    /// its name and its raw value under `<name>.raw`.
    pub fn named(&self) -> Vec<(&'static str, f64)> {
        let terms = [
            ("rms", "rms.raw", self.rms),
            ("max", "max.raw", self.max),
            ("accel_excess", "accel_excess.raw", self.accel_excess),
            ("speed_excess", "speed_excess.raw", self.speed_excess),
            ("separation_deficit", "separation_deficit.raw", self.separation_deficit),
            ("overshoot", "overshoot.raw", self.overshoot),
        ];
        terms.iter().flat_map(|&(w, r, t)| [(w, t.weighted), (r, t.raw)]).collect()
    }
}

/// A decision variable, for reporting active bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Variable {
    /// ω_n, rad/s.
    OmegaN,
    /// K_v, N·s/m.
    Kv,
    /// k_att, 1/s.
    KAtt,
    /// APF v_max, m/s.
    ApfVMax,
}

/// Which side of an interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Side {
    /// The lower bound.
    Lower,
    /// The upper bound.
    Upper,
}

/// A bound the optimum sits on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActiveBound {
    /// Which variable.
    pub variable: Variable,
    /// Which side.
    pub side: Side,
    /// The bound's value.
    pub bound: f64,
    /// The optimum's value.
    pub value: f64,
}

/// A fully evaluated parameter set (full simulator metrics, path error and delay included).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluated {
    /// The parameters.
    pub params: TunedParams,
    /// The simulator's metrics with them.
    pub metrics: SwarmMetrics,
    /// The objective, term by term (with an ensemble: the risk measure's reduction of the fleets'
    /// terms; `metrics` are then the first fleet's).
    pub terms: ObjectiveTerms,
    /// Each sampled fleet's score (empty without an ensemble).
    #[serde(default)]
    pub fleets: Vec<FleetScore>,
}

/// What one start did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StartSummary {
    /// Best objective of the start (∞ if every evaluation failed or none ran).
    pub objective: f64,
    /// Evaluations it used.
    pub evaluations: usize,
    /// How it ended.
    pub status: RunStatus,
}

/// The paper's set (M 1.9, D 12.6, K 20.88) with its best K_v on the same simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceResult {
    /// The evaluated paper set at its best K_v.
    pub best: Evaluated,
    /// Evaluations of the 1-D search.
    pub evaluations: usize,
    /// How the 1-D search ended.
    pub status: RunStatus,
}

/// The outcome of a formation tuning run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationResult {
    /// The best parameters, their full metrics and objective terms.
    pub best: Evaluated,
    /// Bounds active at the optimum.
    pub active_bounds: Vec<ActiveBound>,
    /// Search evaluations (all starts; the reference search and final re-evaluations excluded).
    pub evaluations: usize,
    /// Search evaluations at which the simulator failed (scored +∞).
    pub failed_evaluations: usize,
    /// Per start, in start order.
    pub starts: Vec<StartSummary>,
    /// How the search ended (combined over starts).
    pub status: RunStatus,
    /// The paper's set for comparison (impedance only, when the reference budget is > 0).
    pub reference: Option<ReferenceResult>,
}

impl Interval {
    /// [lo, hi].
    pub fn new(lo: f64, hi: f64) -> Self {
        Self { lo, hi }
    }
}

impl Default for Bounds {
    fn default() -> Self {
        Self {
            omega_n: Interval::new(0.5, 8.0),
            kv: Interval::new(-30.0, 30.0),
            k_att: Interval::new(0.2, 10.0),
            apf_v_max: Interval::new(0.1, 1.5),
        }
    }
}

impl Default for Weights {
    fn default() -> Self {
        Self { rms: 1.0, max: 0.25, accel: 10.0, speed: 10.0, separation: 10.0, overshoot: 0.1 }
    }
}

impl Default for Limits {
    fn default() -> Self {
        Self { accel_fraction: 0.5, speed_fraction: 1.0, d_min: 0.3 }
    }
}

impl Default for Budget {
    fn default() -> Self {
        Self { max_evaluations: 200, starts: 2, reference_evaluations: 40 }
    }
}

impl Default for SolverChoice {
    fn default() -> Self {
        Self::NelderMead { sd_tolerance: 1e-6 }
    }
}

impl ControllerFamily {
    /// Impedance over `topology` with the paper's gauge M = 1.9.
    pub fn impedance(topology: Topology) -> Self {
        Self::Impedance { topology, mass: 1.9 }
    }

    /// APF with the model's default k_rep and d_0.
    pub fn apf() -> Self {
        let d = ApfParams::default();
        Self::Apf { k_rep: d.k_rep, d0: d.d0 }
    }
}

impl Default for FormationRequest {
    fn default() -> Self {
        Self::paper_square(ControllerFamily::Impedance {
            // Three followers is a valid constant topology.
            topology: Topology::star(3).unwrap_or_else(|_| unreachable!("star(3) is valid")),
            mass: 1.9,
        })
    }
}

impl FormationRequest {
    /// The SPEC §6 paper-square scenario (`SwarmConfig::paper_square`, the one definition) with
    /// default search settings and the given family.
    pub fn paper_square(controller: ControllerFamily) -> Self {
        // The scenario's own controller is never flown: every run flies a candidate's.
        let scenario = SwarmConfig::paper_square(Controller::Apf(ApfParams::default()));
        Self {
            leader: scenario.leader,
            offsets: scenario.offsets,
            frame: scenario.frame,
            controller,
            drone: scenario.drone,
            fidelity: scenario.fidelity,
            ensemble: None,
            dt: scenario.dt,
            bounds: Bounds::default(),
            weights: Weights::default(),
            limits: Limits::default(),
            budget: Budget::default(),
            solver: SolverChoice::default(),
            seed: scenario.seed,
        }
    }

    /// The swarm this request flies with `controller` (the one mapping from a request to a
    /// simulator configuration; full metrics).
    pub fn scenario(&self, controller: Controller) -> SwarmConfig {
        SwarmConfig {
            leader: self.leader.clone(),
            offsets: self.offsets.clone(),
            frame: self.frame,
            controller,
            drone: self.drone,
            fidelity: self.fidelity.clone(),
            dt: self.dt,
            seed: self.seed,
            scheme: CoupledScheme::Auto,
            metrics: MetricsOptions::default(),
        }
    }

    /// Check the search settings (the scenario itself is checked when its simulator is built).
    pub fn validate(&self) -> Result<(), OptimizerError> {
        validate::validate_request(self)
    }
}

impl ActiveBound {
    /// Why the optimum may sit on this bound: the effects that make such a link costly on real
    /// drones which `request`'s simulated world leaves out (empty when every one is on: then the
    /// bound itself is what limits the optimum).
    pub fn missing_effects(&self, request: &FormationRequest) -> Vec<&'static str> {
        let f = &request.fidelity;
        let cascaded = request.ensemble.is_some()
            || matches!(f.followers, swarmgear_model::swarm::FollowerModel::Cascade { .. });
        let mut missing = Vec::new();
        let stiffness =
            matches!((self.variable, self.side), (Variable::OmegaN, Side::Upper) | (Variable::Kv, _));
        if stiffness && f.leader_noise.is_none() {
            missing.push(
                "the leader is measured exactly: a noisy leader estimate ([leader] measurement_noise_std) is what \
                 stiff, high-gain links pass on to the followers",
            );
        }
        if f.disturbance.is_none() {
            missing.push(
                "the followers track without disturbance: the calibrated residual ([drone] realistic_noise) gives \
                 the tracking error a real spectrum",
            );
        }
        if !cascaded {
            missing.push(
                "SPEC §4's followers have one lag for slow and fast moves: the calibrated cascaded model \
                 ([drone] model) follows drift closely and quick moves late, with tilt limits",
            );
        }
        missing
    }
}

impl ImpedanceReport {
    /// Every derived figure of a link.
    pub fn new(p: &ImpedanceParams) -> Self {
        Self { m: p.m, d: p.d, k: p.k, kv: p.kv, omega_n: p.omega_n(), zeta: p.zeta() }
    }
}

/// Tune the formation controller of `request`. `filter`, when given, builds the command filter
/// (e.g. the QP safety filter) put in the loop of every evaluation.
///
/// Bad input is an error; cancellation and an exhausted budget are statuses of the result, which
/// then holds the best found so far.
pub fn tune_formation(
    request: &FormationRequest,
    filter: Option<&FilterFactory>,
    control: RunControl<'_>,
) -> Result<FormationResult, OptimizerError> {
    search::tune(request, None, filter, control)
}

/// [`tune_formation`] with the first start beginning at `initial`, the physical decision values
/// (ω_n rad/s, K_v N·s/m) for impedance or (k_att 1/s, v_max m/s) for APF, instead of its seeded
/// draw; the other starts keep theirs. `initial` must be finite and within the request's bounds
/// (an [`OptimizerError::InvalidSetting`] otherwise, never a clamp).
pub fn tune_formation_from(
    request: &FormationRequest,
    initial: [f64; 2],
    filter: Option<&FilterFactory>,
    control: RunControl<'_>,
) -> Result<FormationResult, OptimizerError> {
    search::tune(request, Some(initial), filter, control)
}

/// Simulate one parameter set on `request`'s scenario (impedance over the request's topology, or
/// APF) with every metric, scored by the request's objective: the comparison a caller's own
/// baseline gets. A simulator failure (e.g. the filter infeasible) is an error here, not +∞.
pub fn evaluate_params(
    request: &FormationRequest,
    params: &CandidateParams,
    filter: Option<&FilterFactory>,
) -> Result<Evaluated, OptimizerError> {
    request.validate()?;
    search::evaluate_full(request, params, filter)
}
