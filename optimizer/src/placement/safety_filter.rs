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
//! (it is then the optimum). With safe previous setpoints, `δ = 0` satisfies every row except leader separation (the leader
//! moves on its own), so the filter stays feasible step after step unless the leader runs a follower
//! down faster than `v_max` allows. Pairs out of range keep their rows with zero coefficients and
//! right-hand side 1, so the sparsity pattern is fixed for a given follower count and the clarabel
//! solver is built once and updated in place.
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

use super::qp::{Cone, Qp, ReusableQp, ReusableStatus, RowRef};
use super::{ActiveConstraint, ConstraintSet, HalfSpace, PlacementError, SolverSettings, check_positive};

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
}

/// The QP safety filter; keeps its clarabel workspace between steps.
#[derive(Debug)]
pub struct SafetyFilter {
    settings: SafetyFilterSettings,
    geofence: Vec<([f64; 3], f64)>,
    work: Option<Workspace>,
    leader_prev: Option<(f64, Vec3)>,
    report: StepReport,
}

#[derive(Debug)]
struct Workspace {
    n: usize,
    qp: ReusableQp,
    pairs: Vec<(usize, usize, RowRef)>,
    leader: Vec<RowRef>,
    speed: Vec<RowRef>,
    fence: Vec<RowRef>,
    nominal: Vec<f64>,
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
    /// A filter with validated settings.
    pub fn new(settings: SafetyFilterSettings) -> Result<Self, PlacementError> {
        settings.validate()?;
        let geofence = settings
            .geofence
            .iter()
            .enumerate()
            .map(|(k, h)| h.normalised("geofence half-space", k))
            .collect::<Result<_, _>>()?;
        Ok(Self { settings, geofence, work: None, leader_prev: None, report: StepReport::default() })
    }

    /// The settings in use.
    pub fn settings(&self) -> &SafetyFilterSettings {
        &self.settings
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
        let Self { settings: s, geofence: fence, work, leader_prev, report } = self;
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
        if work.as_ref().is_none_or(|w| w.n != n) {
            *work = Some(build_workspace(n, s, fence).map_err(StepFailure::Input)?);
        }
        let Some(w) = work.as_mut() else {
            return Err(StepFailure::NotConverged("workspace missing".into()));
        };
        let prev = ctx.previous_setpoints;

        let mut constant = 0.0;
        for (i, (sp, sprev)) in setpoints.iter().zip(prev).enumerate() {
            let nominal = sp - sprev;
            for k in 0..3 {
                w.qp.set_q(3 * i + k, -2.0 * nominal[k]);
            }
            constant += nominal.norm_squared();
            w.nominal[3 * i..3 * i + 3].copy_from_slice(nominal.as_slice());
        }
        w.qp.set_constant(constant);

        let gamma = (s.barrier_rate * dt).min(1.0);
        let big_d = s.d_min + s.tracking_margin;
        for &(i, j, r) in &w.pairs {
            let diff = prev[i] - prev[j];
            let d = diff.norm();
            if d < 1e-9 {
                return Err(StepFailure::Input(PlacementError::Coincident {
                    what: "previous setpoints",
                    i,
                    j,
                }));
            }
            let live = d <= s.pair_range;
            let nrm = diff / d;
            for k in 0..3 {
                let c = if live { nrm[k] } else { 0.0 };
                w.qp.set_a(r.first_entry + k, -c);
                w.qp.set_a(r.first_entry + 3 + k, c);
            }
            w.qp.set_b(r.row, if live { gamma * (d - big_d) } else { 1.0 });
        }
        if let Some(clearance) = s.leader_clearance {
            for (i, r) in w.leader.iter().enumerate() {
                let diff = prev[i] - ctx.leader_position;
                let d = diff.norm();
                if d < 1e-9 {
                    let what = "follower setpoint and the leader";
                    return Err(StepFailure::Input(PlacementError::Coincident { what, i, j: i }));
                }
                let live = d <= s.pair_range;
                let nrm = if live { diff / d } else { Vec3::zeros() };
                for k in 0..3 {
                    w.qp.set_a(r.first_entry + k, -nrm[k]);
                }
                let rhs = gamma * (d - clearance) - nrm.dot(&leader_step);
                w.qp.set_b(r.row, if live { rhs } else { 1.0 });
            }
        }
        for r in &w.speed {
            w.qp.set_b(r.row, s.v_max * dt);
        }
        let nh = fence.len();
        for (idx, r) in w.fence.iter().enumerate() {
            let (a, c) = fence[idx % nh];
            let sp = prev[idx / nh];
            w.qp.set_b(r.row, gamma * (c - (a[0] * sp.x + a[1] * sp.y + a[2] * sp.z)));
        }

        match w.qp.solve(Some(&w.nominal)).map_err(StepFailure::Input)? {
            ReusableStatus::Solved { objective, iterations, reduced_accuracy } => {
                let x = w.qp.x();
                let mut max_correction = 0.0_f64;
                for (i, (sp, sprev)) in setpoints.iter_mut().zip(prev).enumerate() {
                    let filtered = sprev + Vec3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]);
                    max_correction = max_correction.max((filtered - *sp).norm());
                    *sp = filtered;
                }
                w.qp.active_into(&mut report.active);
                report.objective = objective.max(0.0) / (dt * dt);
                report.max_correction = max_correction;
                report.iterations = iterations;
                report.reduced_accuracy = reduced_accuracy;
                Ok(())
            }
            ReusableStatus::Infeasible => {
                Err(StepFailure::Infeasible(w.qp.infeasible_sets().map_err(StepFailure::Input)?))
            }
            ReusableStatus::NotConverged { iterations, reason } => {
                Err(StepFailure::NotConverged(format!("{reason} after {iterations} iterations")))
            }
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

/// The fixed sparsity pattern for `n` followers; numbers are written each step.
fn build_workspace(
    n: usize,
    s: &SafetyFilterSettings,
    fence: &[([f64; 3], f64)],
) -> Result<Workspace, PlacementError> {
    let mut qp = Qp::new(3 * n);
    for v in 0..3 * n {
        qp.add_p(v, v, 2.0);
    }
    let x = |i: usize, k: usize| 3 * i + k;
    qp.begin(ConstraintSet::Separation, Cone::Nonneg);
    let mut pairs = Vec::with_capacity(n * n.saturating_sub(1) / 2);
    for i in 0..n {
        for j in i + 1..n {
            let coeffs: Vec<(usize, f64)> =
                (0..3).map(|k| (x(i, k), 0.0)).chain((0..3).map(|k| (x(j, k), 0.0))).collect();
            pairs.push((i, j, qp.row(&coeffs, 1.0)));
        }
    }
    let mut leader = Vec::new();
    if s.leader_clearance.is_some() {
        qp.begin(ConstraintSet::LeaderSeparation, Cone::Nonneg);
        for i in 0..n {
            let coeffs: Vec<(usize, f64)> = (0..3).map(|k| (x(i, k), 0.0)).collect();
            leader.push(qp.row(&coeffs, 1.0));
        }
    }
    qp.begin(ConstraintSet::Speed, Cone::Soc(4));
    let mut speed = Vec::with_capacity(n);
    for i in 0..n {
        speed.push(qp.row(&[], s.v_max));
        for k in 0..3 {
            qp.row(&[(x(i, k), -1.0)], 0.0);
        }
    }
    let mut fence_rows = Vec::with_capacity(n * fence.len());
    if !fence.is_empty() {
        qp.begin(ConstraintSet::Geofence, Cone::Nonneg);
        for i in 0..n {
            for (a, _) in fence {
                let coeffs: Vec<(usize, f64)> = (0..3).map(|k| (x(i, k), a[k])).collect();
                fence_rows.push(qp.row(&coeffs, 1.0));
            }
        }
    }
    Ok(Workspace {
        n,
        qp: qp.into_reusable(&s.solver)?,
        pairs,
        leader,
        speed,
        fence: fence_rows,
        nominal: vec![0.0; 3 * n],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A follower that tracks its setpoint as a damped second-order system (SPEC §4 without delay):
    /// ẍ = ω²(s − x) − 2ζωẋ, integrated with semi-implicit Euler in 5 substeps per control step.
    #[derive(Clone, Copy)]
    struct Drone {
        p: Vec3,
        v: Vec3,
    }

    impl Drone {
        fn step(&mut self, setpoint: Vec3, dt: f64) {
            let (omega, zeta) = (4.0, 0.7);
            let h = dt / 5.0;
            for _ in 0..5 {
                let a = (setpoint - self.p) * (omega * omega) - self.v * (2.0 * zeta * omega);
                self.v += a * h;
                self.p += self.v * h;
            }
        }
    }

    /// Run `steps` control steps with nominal setpoints `nominal(t, i)`; return the minimum pairwise
    /// distance of the drones and of the setpoints.
    fn run(
        starts: &[Vec3],
        nominal: impl Fn(f64, usize) -> Vec3,
        mut filter: Option<&mut SafetyFilter>,
        steps: usize,
    ) -> Result<(f64, f64), FilterError> {
        let dt = 0.025;
        let mut drones: Vec<Drone> = starts.iter().map(|&p| Drone { p, v: Vec3::zeros() }).collect();
        let mut prev: Vec<Vec3> = starts.to_vec();
        let (mut min_p, mut min_s) = (f64::INFINITY, f64::INFINITY);
        for k in 0..steps {
            let t = k as f64 * dt;
            let positions: Vec<Vec3> = drones.iter().map(|d| d.p).collect();
            let velocities: Vec<Vec3> = drones.iter().map(|d| d.v).collect();
            let mut setpoints: Vec<Vec3> = (0..drones.len()).map(|i| nominal(t, i)).collect();
            if let Some(f) = filter.as_deref_mut() {
                let ctx = FilterContext {
                    t,
                    dt,
                    leader_position: Vec3::new(0.0, 0.0, 5.0),
                    positions: &positions,
                    velocities: &velocities,
                    previous_setpoints: &prev,
                };
                f.filter(&ctx, &mut setpoints)?;
            }
            for (d, s) in drones.iter_mut().zip(&setpoints) {
                d.step(*s, dt);
            }
            for i in 0..drones.len() {
                for j in i + 1..drones.len() {
                    min_p = min_p.min((drones[i].p - drones[j].p).norm());
                    min_s = min_s.min((setpoints[i] - setpoints[j]).norm());
                }
            }
            prev = setpoints;
        }
        Ok((min_p, min_s))
    }

    fn ramp(from: Vec3, to: Vec3, t: f64, duration: f64) -> Vec3 {
        from + (to - from) * (t / duration).min(1.0)
    }

    #[test]
    fn two_followers_crossing_keep_separation_only_with_the_filter() {
        let a = Vec3::new(-1.0, 0.02, 1.0);
        let b = Vec3::new(1.0, -0.02, 1.0);
        let nominal = |t: f64, i: usize| if i == 0 { ramp(a, b, t, 4.0) } else { ramp(b, a, t, 4.0) };
        let (unfiltered, _) = run(&[a, b], nominal, None, 240).unwrap();
        assert!(unfiltered < 0.1, "scenario must violate d_min without the filter: {unfiltered}");
        let settings = SafetyFilterSettings::default();
        let mut f = SafetyFilter::new(settings.clone()).unwrap();
        let (min_p, min_s) = run(&[a, b], nominal, Some(&mut f), 400).unwrap();
        assert!(min_s >= settings.d_min + settings.tracking_margin - 1e-6, "setpoints {min_s}");
        assert!(min_p >= settings.d_min, "drones {min_p}");
    }

    #[test]
    fn three_followers_converging_keep_separation() {
        let starts: Vec<Vec3> = (0..3)
            .map(|i| {
                let th = 2.0 * std::f64::consts::PI * i as f64 / 3.0;
                Vec3::new(0.6 * th.cos(), 0.6 * th.sin(), 1.0)
            })
            .collect();
        let centre = Vec3::new(0.05, -0.03, 1.0);
        let nominal = |t: f64, i: usize| ramp(starts[i], centre, t, 2.0);
        let (unfiltered, _) = run(&starts, nominal, None, 200).unwrap();
        assert!(unfiltered < 0.3);
        let mut f =
            SafetyFilter::new(SafetyFilterSettings { leader_clearance: None, ..Default::default() }).unwrap();
        let (min_p, min_s) = run(&starts, nominal, Some(&mut f), 200).unwrap();
        assert!(min_s >= 0.4 - 1e-6, "setpoints {min_s}");
        assert!(min_p >= 0.3, "drones {min_p}");
        assert!(f.last_report().active.iter().any(|c| c.set == ConstraintSet::Separation));
    }

    fn ctx_step<'a>(prev: &'a [Vec3], dt: f64) -> FilterContext<'a> {
        FilterContext {
            t: 0.0,
            dt,
            leader_position: Vec3::new(0.0, 0.0, 10.0),
            positions: prev,
            velocities: prev,
            previous_setpoints: prev,
        }
    }

    #[test]
    fn safe_nominal_passes_unchanged_and_speed_is_bounded() {
        let prev = [Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 1.0)];
        let mut f = SafetyFilter::new(SafetyFilterSettings::default()).unwrap();
        let nominal = [Vec3::new(0.0, 0.01, 1.0), Vec3::new(1.0, -0.01, 1.0)];
        let mut sp = nominal;
        f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap();
        for (a, b) in sp.iter().zip(&nominal) {
            assert!((a - b).norm() < 1e-6);
        }
        assert!(f.last_report().objective < 1e-6);
        assert_eq!(f.last_report().iterations, 0, "a safe nominal step skips the solver");
        // A 1 m jump in one step is cut to v_max·dt along the same direction.
        let mut sp = [Vec3::new(0.0, 1.0, 1.0), Vec3::new(1.0, 0.0, 1.0)];
        f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap();
        assert!(((sp[0] - prev[0]).norm() - 0.025).abs() < 1e-6);
        assert!(sp[0].x.abs() < 1e-5, "{:?}", sp[0]);
        let active = &f.last_report().active;
        assert!(active.iter().any(|c| c.set == ConstraintSet::Speed && c.index == 0));
        // Objective: ‖u − u_nom‖² = (40 − 1)² (m/s)² for follower 0.
        assert!((f.last_report().objective - 39.0_f64.powi(2)).abs() < 1e-3);
    }

    #[test]
    fn geofence_holds_the_setpoint_inside() {
        let fence = vec![HalfSpace::new([0.0, 0.0, 1.0], 2.0)];
        let mut f =
            SafetyFilter::new(SafetyFilterSettings { geofence: fence, ..Default::default() }).unwrap();
        let mut prev = vec![Vec3::new(0.0, 0.0, 1.9)];
        for _ in 0..100 {
            let mut sp = [prev[0] + Vec3::new(0.0, 0.0, 0.02)];
            f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap();
            assert!(sp[0].z <= 2.0 + 1e-9);
            prev = sp.to_vec();
        }
        assert!(prev[0].z > 1.99);
    }

    #[test]
    fn squeezed_pair_is_infeasible_and_names_separation_and_geofence() {
        // Two followers on the walls of a 0.2 m corridor, closer than d_min: separation needs them to
        // move apart along x, the corridor forbids it.
        let fence = vec![HalfSpace::new([1.0, 0.0, 0.0], 0.1), HalfSpace::new([-1.0, 0.0, 0.0], 0.1)];
        let settings = SafetyFilterSettings {
            geofence: fence,
            v_max: 5.0,
            leader_clearance: None,
            ..Default::default()
        };
        let mut f = SafetyFilter::new(settings).unwrap();
        let prev = [Vec3::new(-0.1, 0.0, 1.0), Vec3::new(0.1, 0.0, 1.0)];
        let mut sp = prev;
        let err = f.filter(&ctx_step(&prev, 0.1), &mut sp).unwrap_err();
        assert_eq!(err, FilterError::Infeasible { t: 0.0, constraint_set: "Separation + Geofence".into() });
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let mut f = SafetyFilter::new(SafetyFilterSettings::default()).unwrap();
        let prev = [Vec3::new(0.0, 0.0, 1.0)];
        let mut sp = [Vec3::new(f64::NAN, 0.0, 1.0)];
        assert!(matches!(f.filter(&ctx_step(&prev, 0.025), &mut sp), Err(FilterError::Solver { .. })));
        let mut sp = [Vec3::zeros(), Vec3::zeros()];
        assert!(matches!(f.filter(&ctx_step(&prev, 0.025), &mut sp), Err(FilterError::Solver { .. })));
        let mut sp = [Vec3::zeros()];
        assert!(matches!(f.filter(&ctx_step(&prev, 0.0), &mut sp), Err(FilterError::Solver { .. })));
        for bad in [
            SafetyFilterSettings { barrier_rate: 0.0, ..Default::default() },
            SafetyFilterSettings { d_min: f64::NAN, ..Default::default() },
            SafetyFilterSettings { pair_range: 0.2, ..Default::default() },
            SafetyFilterSettings { geofence: vec![HalfSpace::new([0.0; 3], 1.0)], ..Default::default() },
        ] {
            assert!(SafetyFilter::new(bad).is_err());
        }
    }

    #[test]
    fn workspace_follows_the_follower_count() {
        let mut f = SafetyFilter::new(SafetyFilterSettings::default()).unwrap();
        for n in [1usize, 3, 2] {
            let prev: Vec<Vec3> = (0..n).map(|i| Vec3::new(i as f64, 0.0, 1.0)).collect();
            let mut sp = prev.clone();
            f.filter(&ctx_step(&prev, 0.025), &mut sp).unwrap();
            assert_eq!(sp.len(), n);
        }
    }
}
