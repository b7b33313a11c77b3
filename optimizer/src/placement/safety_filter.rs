//! The per-step QP safety filter (SPEC §5): rewrites the followers' nominal setpoints so that the
//! setpoint trajectory keeps pairwise separation, leader clearance, a speed bound and a geofence,
//! changing the nominal commands as little as possible. Plugs into the swarm simulator through
//! [`CommandFilter`].
//!
//! # Formulation
//!
//! The decision variable is each follower's setpoint step `δᵢ = sᵢ − sᵢ⁻` (m), where `sᵢ⁻` is its
//! setpoint of the previous step (`FilterContext::previous_setpoints`). The setpoint velocity is
//! `uᵢ = δᵢ / dt`, and the objective is `Σ‖uᵢ − uᵢⁿᵒᵐ‖²` (m²/s²), `uᵢⁿᵒᵐ = (sᵢⁿᵒᵐ − sᵢ⁻)/dt`. The
//! filter acts on the setpoint trajectory (a reference governor), not on the measured positions:
//! the followers are setpoint trackers whose position lags the setpoint, so a command
//! `(s − p)/dt` is not a velocity the drone can fly, and bounding it would distort every nominal
//! command of a lagging drone. The measured positions are not used; `tracking_margin` is added to
//! `d_min` to cover the drones' tracking error.
//!
//! Constraints, each in the discrete-time barrier form `h(k+1) ≥ (1 − γ) h(k)`, `γ = min(λ·dt, 1)`
//! with the barrier rate `λ` in 1/s (so the behaviour does not depend on the control period):
//! - **separation**, for pairs whose previous setpoints are within `pair_range`:
//!   `h = nᵢⱼᵀ(sᵢ − sⱼ) − D`, `D = d_min + tracking_margin`, linearised about the previous
//!   setpoints (`nᵢⱼ` the unit vector from `sⱼ⁻` to `sᵢ⁻`), giving `nᵢⱼᵀ(δᵢ − δⱼ) ≥ −γ(‖sᵢ⁻ − sⱼ⁻‖ − D)`.
//!   As `nᵀv ≤ ‖v‖`, the linearised row is conservative: it implies `‖sᵢ − sⱼ‖ ≥ D` when `h ≥ 0`.
//! - **leader separation** (optional), the same with the leader's predicted position
//!   `p_L + v_L·dt` (`v_L` estimated by finite differences between calls) and clearance `D_L`;
//! - **speed**: `‖δᵢ‖ ≤ v_max·dt`, a second-order cone per follower;
//! - **geofence**: `h = c − aᵀs` for each half-space `aᵀs ≤ c`, so `aᵀδᵢ ≤ γ(c − aᵀsᵢ⁻)`.
//!
//! When the nominal step satisfies every row it is returned unchanged without running the solver
//! (it is then the optimum). With safe previous setpoints, `δ = 0` satisfies every row except leader
//! separation (the leader moves on its own), so the filter stays feasible step after step unless the
//! leader runs a follower down faster than `v_max` allows.
//!
//! # Three ways to solve it
//!
//! [`FilterStrategy::Decomposed`] (the default, [`decomposed`]) keeps only the separation rows that
//! can bind within the step (pairs found with a cell list, [`pairs`]) and solves one small QP per
//! cluster of followers whose rows interact; a follower with no conflict keeps its nominal command
//! with no QP. [`FilterStrategy::AllInOne`] ([`all_in_one`]) is the original single QP over all
//! n(n−1)/2 pairs with a fixed sparsity pattern; it is the reference the decomposed step is tested
//! against (same solution to solver tolerance, same active-constraint indices).
//! [`FilterStrategy::Decentralized`] ([`decentralized`]) splits every pair's margin between its
//! two followers and solves each follower's own problem exactly: not the centralised optimum but
//! a feasible point of it (the same guarantee), at a per-step cost linear in the followers.
//!
//! Active-constraint indices: separation by pair in the order (0,1), (0,2), …, (1,2), …; leader
//! separation and speed by follower; geofence by `follower · n_halfspaces + halfspace`.
//!
//! ## References
//! - Ames, Xu, Grizzle, Tabuada, "Control barrier function based quadratic programs for safety
//!   critical systems", IEEE TAC 62(8), 2017.
//! - Agrawal, Sreenath, "Discrete control barrier functions for safety-critical control of discrete
//!   systems with application to bipedal robot navigation", RSS 2017 (the `h(k+1) ≥ (1−γ)h(k)` form).
//! - Wang, Ames, Egerstedt, "Safety barrier certificates for collisions-free multirobot systems",
//!   IEEE T-RO 33(3), 2017 (pairwise linearised separation).

use serde::{Deserialize, Serialize};
use swarmgear_model::Vec3;
use swarmgear_model::command_filter::{CommandFilter, FilterContext, FilterError};

use super::{ActiveConstraint, ConstraintSet, HalfSpace, PlacementError, SolverSettings, check_positive};

mod all_in_one;
mod decentralized;
mod decomposed;
mod pairs;
#[cfg(test)]
mod tests;

/// Settings of the safety filter: plain data, validated by [`SafetyFilterSettings::validate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafetyFilterSettings {
    /// Required separation between followers, m. Default 0.3 (a Crazyflie-class drone with prop guards
    /// is about 0.1 m across; the paper's formation spacing is 1.04 m).
    pub d_min: f64,
    /// Extra separation kept between setpoints to cover the drones' tracking error, m. Default 0.1
    /// (two lagging drones circling each other cut inside their setpoints' arc by about that much).
    pub tracking_margin: f64,
    /// Pairs (and leader–follower) whose previous setpoints are farther apart than this get no row,
    /// m. Must exceed `d_min + tracking_margin`. Default 2.0.
    pub pair_range: f64,
    /// Barrier rate λ, 1/s: each step may use up the fraction `γ = min(λ·dt, 1)` of the remaining
    /// margin `h`, so margins shrink at most like `e^{−λt}` and the closing speed is at most `λ·h`.
    /// Keep it below the drones' tracking bandwidth (ω_d ≈ 3–4.5 rad/s, SPEC §4) so they can follow
    /// the braking setpoints without overshooting into each other. Default 1.0.
    pub barrier_rate: f64,
    /// Maximum setpoint speed of each follower, m/s. Default 1.0 (above the paper's peak of 0.7 m/s).
    pub v_max: f64,
    /// Clearance kept from the leader, m; `None` disables the leader-separation set. Default `Some(0.3)`.
    pub leader_clearance: Option<f64>,
    /// Geofence half-spaces every follower's setpoint must stay inside. Default none.
    pub geofence: Vec<HalfSpace>,
    /// Interior-point settings. Default [`SolverSettings::default`].
    pub solver: SolverSettings,
    /// How each step is solved. Default [`FilterStrategy::Decomposed`] (the centralised optimum).
    #[serde(default)]
    pub strategy: FilterStrategy,
}

/// What the last filter step did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// `Σ‖uᵢ − uᵢⁿᵒᵐ‖²` at the solution, m²/s² (0 when the nominal setpoints were already safe).
    pub objective: f64,
    /// Largest change applied to a setpoint, m.
    pub max_correction: f64,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Active constraints (indices as in the module docs).
    pub active: Vec<ActiveConstraint>,
    /// `true` when clarabel reached only reduced accuracy.
    pub reduced_accuracy: bool,
    /// QPs solved in the step (0 when the nominal step was safe; with the decomposed strategy,
    /// one per cluster of conflicting followers and per re-solve).
    pub qps: u32,
    /// Followers in the largest QP solved in the step.
    pub largest_qp: usize,
}

/// How the filter solves each step. `Decomposed` and `AllInOne` give the same solution (the
/// centralised QP's optimum) to solver tolerance; `Decentralized` gives a feasible point of the
/// same problem, with the same guarantee, at a cost that grows with the followers only.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum FilterStrategy {
    /// Separation rows only for pairs that can bind within the step (cell list), one QP per
    /// cluster of interacting followers, none for a follower without conflict. The default.
    #[default]
    Decomposed,
    /// One QP over all followers with a row for every pair (n² rows); the reference.
    AllInOne,
    /// One exact three-variable projection per follower in conflict, each pair's margin split
    /// in halves between its two followers (decentralised barrier certificates).
    Decentralized,
}

/// The QP safety filter; keeps its clarabel workspace between steps.
#[derive(Debug)]
pub struct SafetyFilter {
    settings: SafetyFilterSettings,
    geofence: Vec<([f64; 3], f64)>,
    strategy: FilterStrategy,
    all_in_one: Option<all_in_one::Workspace>,
    decomposed: decomposed::Decomposed,
    decentralized: decentralized::Decentralized,
    nominal: Vec<Vec3>,
    leader_prev: Option<(f64, Vec3)>,
    report: StepReport,
}

/// What both strategies need of one step.
struct StepData<'a> {
    /// Each follower's previous setpoint, m.
    prev: &'a [Vec3],
    /// Each follower's nominal step `δⁿ = sⁿ − s⁻`, m.
    nominal: &'a [Vec3],
    /// The leader's position, m.
    leader: Vec3,
    /// The leader's predicted displacement over the step, m.
    leader_step: Vec3,
    /// Barrier fraction `γ = min(λ·dt, 1)`.
    gamma: f64,
    /// Control period, s.
    dt: f64,
}

impl Default for SafetyFilterSettings {
    fn default() -> Self {
        Self {
            d_min: 0.3,
            tracking_margin: 0.1,
            pair_range: 2.0,
            barrier_rate: 1.0,
            v_max: 1.0,
            leader_clearance: Some(0.3),
            geofence: Vec::new(),
            solver: SolverSettings::default(),
            strategy: FilterStrategy::default(),
        }
    }
}

impl SafetyFilterSettings {
    /// Check every field is in range.
    pub fn validate(&self) -> Result<(), PlacementError> {
        check_positive("d_min", self.d_min)?;
        if !(self.tracking_margin.is_finite() && self.tracking_margin >= 0.0) {
            return Err(PlacementError::OutOfRange {
                what: "tracking_margin",
                value: self.tracking_margin,
                expected: "finite and ≥ 0",
            });
        }
        check_positive("pair_range", self.pair_range)?;
        let reach = self.d_min + self.tracking_margin;
        if self.pair_range <= reach.max(self.leader_clearance.unwrap_or(0.0)) {
            return Err(PlacementError::OutOfRange {
                what: "pair_range",
                value: self.pair_range,
                expected: "> d_min + tracking_margin and > leader_clearance",
            });
        }
        check_positive("barrier_rate", self.barrier_rate)?;
        check_positive("v_max", self.v_max)?;
        if let Some(c) = self.leader_clearance {
            check_positive("leader_clearance", c)?;
        }
        for (k, h) in self.geofence.iter().enumerate() {
            h.normalised("geofence half-space", k)?;
        }
        self.solver.validate()
    }
}

impl SafetyFilter {
    /// A filter with validated settings (solved by `settings.strategy`).
    pub fn new(settings: SafetyFilterSettings) -> Result<Self, PlacementError> {
        let strategy = settings.strategy;
        Self::with_strategy(settings, strategy)
    }

    /// A filter with validated settings and the given strategy (which replaces the settings').
    pub fn with_strategy(
        mut settings: SafetyFilterSettings,
        strategy: FilterStrategy,
    ) -> Result<Self, PlacementError> {
        settings.strategy = strategy;
        settings.validate()?;
        let geofence = settings
            .geofence
            .iter()
            .enumerate()
            .map(|(k, h)| h.normalised("geofence half-space", k))
            .collect::<Result<_, _>>()?;
        Ok(Self {
            settings,
            geofence,
            strategy,
            all_in_one: None,
            decomposed: decomposed::Decomposed::default(),
            decentralized: decentralized::Decentralized::default(),
            nominal: Vec::new(),
            leader_prev: None,
            report: StepReport::default(),
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &SafetyFilterSettings {
        &self.settings
    }

    /// The strategy in use.
    pub fn strategy(&self) -> FilterStrategy {
        self.strategy
    }

    /// What the last successful step did.
    pub fn last_report(&self) -> &StepReport {
        &self.report
    }

    /// Forget the leader-velocity estimate (call between independent runs).
    pub fn reset(&mut self) {
        self.leader_prev = None;
    }

    fn run(&mut self, ctx: &FilterContext<'_>, setpoints: &mut [Vec3]) -> Result<(), StepFailure> {
        let n = setpoints.len();
        check_context(ctx, setpoints).map_err(StepFailure::Input)?;
        let Self {
            settings: s,
            geofence: fence,
            strategy,
            all_in_one,
            decomposed,
            decentralized,
            nominal,
            leader_prev,
            report,
        } = self;
        if n == 0 {
            *report = StepReport::default();
            return Ok(());
        }
        let dt = ctx.dt;
        let leader_step = match *leader_prev {
            Some((t0, p0)) if ctx.t > t0 => (ctx.leader_position - p0) * (dt / (ctx.t - t0)),
            _ => Vec3::zeros(),
        };
        *leader_prev = Some((ctx.t, ctx.leader_position));
        nominal.clear();
        nominal.extend(setpoints.iter().zip(ctx.previous_setpoints).map(|(sp, prev)| sp - prev));
        let data = StepData {
            prev: ctx.previous_setpoints,
            nominal,
            leader: ctx.leader_position,
            leader_step,
            gamma: (s.barrier_rate * dt).min(1.0),
            dt,
        };
        match strategy {
            FilterStrategy::AllInOne => all_in_one::step(all_in_one, s, fence, &data, setpoints, report),
            FilterStrategy::Decomposed => decomposed.step(s, fence, &data, setpoints, report),
            FilterStrategy::Decentralized => decentralized.step(s, fence, &data, setpoints, report),
        }
    }
}

impl CommandFilter for SafetyFilter {
    /// Filter one step. Invalid input (NaN, mismatched lengths, non-positive `dt`, coincident
    /// setpoints) is reported as [`FilterError::Solver`] with the reason, since the hook's error type
    /// has no input variant; infeasibility names the conflicting constraint sets, joined by " + ".
    fn filter(&mut self, ctx: &FilterContext<'_>, setpoints: &mut [Vec3]) -> Result<(), FilterError> {
        let t = ctx.t;
        self.run(ctx, setpoints).map_err(|e| match e {
            StepFailure::Input(err) => FilterError::Solver { t, reason: format!("invalid input: {err}") },
            StepFailure::NotConverged(reason) => FilterError::Solver { t, reason },
            StepFailure::Infeasible(sets) => FilterError::Infeasible {
                t,
                constraint_set: sets.iter().map(|s| format!("{s:?}")).collect::<Vec<_>>().join(" + "),
            },
        })
    }
}

enum StepFailure {
    Input(PlacementError),
    Infeasible(Vec<ConstraintSet>),
    NotConverged(String),
}

fn check_context(ctx: &FilterContext<'_>, setpoints: &[Vec3]) -> Result<(), PlacementError> {
    let n = setpoints.len();
    for (what, got) in [
        ("positions", ctx.positions.len()),
        ("velocities", ctx.velocities.len()),
        ("previous_setpoints", ctx.previous_setpoints.len()),
    ] {
        if got != n {
            return Err(PlacementError::SizeMismatch { what, got, expected: n });
        }
    }
    if !ctx.t.is_finite() {
        return Err(PlacementError::NonFinite { what: "t".into() });
    }
    check_positive("dt", ctx.dt)?;
    let finite = |v: &Vec3| v.iter().all(|c| c.is_finite());
    if !finite(&ctx.leader_position) {
        return Err(PlacementError::NonFinite { what: "leader_position".into() });
    }
    for (what, list) in [("setpoints", setpoints), ("previous_setpoints", ctx.previous_setpoints)] {
        if let Some(i) = list.iter().position(|v| !finite(v)) {
            return Err(PlacementError::NonFinite { what: format!("{what}[{i}]") });
        }
    }
    Ok(())
}
