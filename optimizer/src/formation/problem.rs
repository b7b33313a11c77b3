//! The formation objective as an argmin [`CostFunction`]: decision coordinates → controller
//! parameters → one swarm simulation (optionally with a command filter in the loop) → the weighted
//! objective, counted by the run's [`EvaluationMeter`], with the best candidate kept.

use std::sync::{Mutex, PoisonError};

use argmin::core::{CostFunction, Error as ArgminError};
use swarmgear_model::apf::ApfParams;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, MetricsOptions, Simulator, SwarmConfig, SwarmError, SwarmMetrics};

use super::{
    ACTIVE_BOUND_TOLERANCE, ActiveBound, ControllerFamily, FilterFactory, FormationRequest, Interval,
    ObjectiveTerms, Side, Term, Variable,
};
use crate::error::OptimizerError;
use crate::run_control::{EvaluationMeter, JournalEntry, Phase};

/// How a solver's parameter vector maps onto the bounded variables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coordinates {
    /// u ∈ ℝ², x = lo + (hi − lo)(1 + sin u)/2 on each variable's scale (Nelder–Mead).
    Sine,
    /// s ∈ [0, 1]², x = lo + (hi − lo)s on each variable's scale (particle swarm).
    Unit,
}

/// The parameters of one candidate controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CandidateParams {
    /// An impedance link (any ζ: the paper's reference set is 1.0002).
    Impedance(ImpedanceParams),
    /// APF gains.
    Apf(ApfParams),
}

/// One simulation-in-the-loop objective over a scenario it borrows. Owns its simulator (behind a
/// lock, as argmin's `cost` takes `&self`), so each start builds its own and they run in parallel.
pub struct FormationProblem<'a> {
    request: &'a FormationRequest,
    filter: Option<&'a FilterFactory>,
    meter: &'a EvaluationMeter<'a>,
    phase: Phase,
    /// The journal scope of this objective (a sweep candidate's index, or 0).
    scope: u32,
    budget: usize,
    coordinates: Coordinates,
    space: [Axis; 2],
    /// The scenario's simulators, one per fleet ([`ProblemState::sims`] copies them).
    template: &'a [Simulator],
    state: Mutex<ProblemState>,
}

/// Why an evaluation was refused or failed, carried through argmin's error channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub(super) enum Stop {
    #[error("cancelled")]
    Cancelled,
    #[error("evaluation budget exhausted")]
    BudgetExhausted,
}

/// Candidates admitted for evaluation ([`FormationProblem::admit`]), waiting for their runs.
pub(super) struct Admission {
    candidates: Vec<CandidateParams>,
    named: Vec<[(&'static str, f64); 4]>,
    /// The journal's value of each candidate, where a resumed run already has it.
    recorded: Vec<Option<f64>>,
    refusal: Option<Stop>,
}

impl Admission {
    /// The impedance links still to simulate (admitted, not in the journal), in order.
    pub(super) fn to_run(&self) -> impl Iterator<Item = ImpedanceParams> + '_ {
        self.candidates.iter().zip(&self.recorded).filter(|(_, r)| r.is_none()).filter_map(|(c, _)| match c {
            CandidateParams::Impedance(p) => Some(*p),
            CandidateParams::Apf(_) => None,
        })
    }
}

/// One bounded variable and its search scale.
#[derive(Debug, Clone, Copy)]
struct Axis {
    variable: Variable,
    interval: Interval,
    log: bool,
}

struct ProblemState {
    /// This objective's copy of the scenario's simulators (one per sampled fleet, one without an
    /// ensemble), made the first time it simulates on its own: a lock-step start whose points fly
    /// in shared lanes never does.
    sims: Vec<Simulator>,
    used: usize,
    failures: usize,
    last_failure: Option<SwarmError>,
    best: Option<(CandidateParams, f64)>,
}

impl<'a> FormationProblem<'a> {
    /// A problem over `request`'s scenario whose evaluations count against `budget` in `meter`.
    /// `simulators` (one per fleet) must have been built from [`metrics_config`] of the same
    /// request, through the ensemble's fleets; the problem copies them when it first simulates.
    pub fn new(
        request: &'a FormationRequest,
        simulators: &'a [Simulator],
        filter: Option<&'a FilterFactory>,
        meter: &'a EvaluationMeter<'a>,
        phase: Phase,
        budget: usize,
        coordinates: Coordinates,
    ) -> Self {
        let b = &request.bounds;
        let space = match request.controller {
            ControllerFamily::Impedance { .. } => [
                Axis { variable: Variable::OmegaN, interval: b.omega_n, log: true },
                Axis { variable: Variable::Kv, interval: b.kv, log: false },
            ],
            ControllerFamily::Apf { .. } => [
                Axis { variable: Variable::KAtt, interval: b.k_att, log: true },
                Axis { variable: Variable::ApfVMax, interval: b.apf_v_max, log: false },
            ],
        };
        let state = ProblemState { sims: Vec::new(), used: 0, failures: 0, last_failure: None, best: None };
        Self {
            request,
            filter,
            meter,
            phase,
            scope: 0,
            budget,
            coordinates,
            space,
            template: simulators,
            state: Mutex::new(state),
        }
    }

    /// Record and replay this objective's evaluations under journal scope `scope` (a sweep
    /// candidate's index; 0 by default).
    #[must_use]
    pub fn with_scope(mut self, scope: u32) -> Self {
        self.scope = scope;
        self
    }

    /// The physical decision values (ω_n, K_v) or (k_att, v_max) of solver coordinates `p`.
    pub fn decode(&self, p: &[f64]) -> [f64; 2] {
        [0, 1].map(|i| self.space[i].decode(self.coordinates, p.get(i).copied().unwrap_or(0.0)))
    }

    /// Solver coordinates of physical decision values (clamped into the bounds).
    pub fn encode(&self, x: [f64; 2]) -> Vec<f64> {
        (0..2).map(|i| self.space[i].encode(self.coordinates, x[i])).collect()
    }

    /// The candidate controller of physical decision values.
    pub fn candidate(&self, x: [f64; 2]) -> Result<CandidateParams, OptimizerError> {
        match self.request.controller {
            ControllerFamily::Impedance { mass, .. } => {
                let k = mass * x[0] * x[0];
                let p = ImpedanceParams::critically_damped(mass, k, x[1]).map_err(SwarmError::from)?;
                Ok(CandidateParams::Impedance(p))
            }
            ControllerFamily::Apf { k_rep, d0 } => {
                Ok(CandidateParams::Apf(ApfParams { k_att: x[0], k_rep, d0, v_max: x[1] }))
            }
        }
    }

    /// Evaluate one candidate: Err only when refused (cancelled or this problem's budget spent); a
    /// simulator failure scores +∞ and is counted.
    pub(super) fn evaluate(&self, c: &CandidateParams) -> Result<f64, Stop> {
        let mut s = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        self.meter.begin(s.used, self.budget).map_err(|r| match r {
            crate::run_control::Refusal::Cancelled => Stop::Cancelled,
            crate::run_control::Refusal::BudgetExhausted => Stop::BudgetExhausted,
        })?;
        s.used += 1;
        let journal = self.meter.journal();
        let params = named_params(c);
        let values = params.map(|(_, v)| v);
        let value = match journal.and_then(|j| j.recorded(self.scope, &values)) {
            Some(recorded) => recorded,
            None => {
                let run = score(self.request, self.own_simulators(&mut s), c, self.filter).map(|(t, ..)| t);
                self.settle(&mut s, &params, run)
            }
        };
        self.conclude(&mut s, c, value);
        Ok(value)
    }

    /// This objective's simulators, copied from the scenario's on first use.
    fn own_simulators<'s>(&self, s: &'s mut ProblemState) -> &'s mut [Simulator] {
        if s.sims.is_empty() {
            s.sims = self.template.to_vec();
        }
        &mut s.sims
    }

    /// The value of a simulated candidate — its objective, or +∞ for a failed simulation (counted,
    /// the error kept) — recorded in the run's journal.
    fn settle(
        &self,
        s: &mut ProblemState,
        params: &[(&'static str, f64); 4],
        run: Result<ObjectiveTerms, SwarmError>,
    ) -> f64 {
        let terms = match run {
            Ok(t) => Some(t),
            Err(e) => {
                s.failures += 1;
                s.last_failure = Some(e);
                None
            }
        };
        let value = terms.as_ref().map_or(f64::INFINITY, |t| t.total);
        if let Some(j) = self.meter.journal() {
            // Only a journal needs the terms by name (no allocation per evaluation otherwise).
            let named = terms.as_ref().map(ObjectiveTerms::named).unwrap_or_default();
            j.record(&JournalEntry {
                scope: self.scope,
                phase: self.phase,
                params,
                objective: value,
                failed: terms.is_none(),
                terms: &named,
            });
        }
        value
    }

    /// Keep `c` if it is the best so far and report the finished evaluation.
    fn conclude(&self, s: &mut ProblemState, c: &CandidateParams, value: f64) {
        if value < s.best.as_ref().map_or(f64::INFINITY, |b| b.1) {
            s.best = Some((*c, value));
        }
        self.meter.finish(value, self.phase);
    }

    /// Evaluate candidates in order, as [`FormationProblem::evaluate`] on each would — the same
    /// admissions, journal, best and progress, the same values bit for bit — with the simulations
    /// of an impedance problem without filter or ensemble run at once in lanes
    /// (`Simulator::run_metrics_batch`). Returns the values of the admitted candidates and, when
    /// one was refused, why (the candidates after it were not evaluated).
    pub(super) fn evaluate_batch(&self, cs: &[CandidateParams]) -> (Vec<f64>, Option<Stop>) {
        if !self.fits_lanes(cs) {
            return self.evaluate_each(cs);
        }
        let admission = self.admit(cs);
        let to_run: Vec<ImpedanceParams> = admission.to_run().collect();
        let runs = {
            let mut s = self.state.lock().unwrap_or_else(PoisonError::into_inner);
            run_lanes(&mut self.own_simulators(&mut s)[0], &to_run)
        };
        self.settle_admitted(admission, &mut runs.into_iter())
    }

    /// [`FormationProblem::evaluate`] on each candidate in order, up to the first refusal.
    pub(super) fn evaluate_each(&self, cs: &[CandidateParams]) -> (Vec<f64>, Option<Stop>) {
        let mut values = Vec::with_capacity(cs.len());
        for c in cs {
            match self.evaluate(c) {
                Ok(v) => values.push(v),
                Err(stop) => return (values, Some(stop)),
            }
        }
        (values, None)
    }

    /// Whether these candidates' simulations can run in lanes: impedance links, no filter in the
    /// loop, one fleet (an ensemble's fleets take the lanes themselves, `ensemble::run_fleets`).
    pub(super) fn fits_lanes(&self, cs: &[CandidateParams]) -> bool {
        self.filter.is_none()
            && cs.iter().all(|c| matches!(c, CandidateParams::Impedance(_)))
            && self.template.len() == 1
    }

    /// The first half of a batch's evaluation: admit candidates in order against this problem's
    /// budget (until the first refusal) and look each up in the run's journal. The simulations of
    /// [`Admission::to_run`] may run anywhere (any simulator of this request's scenario), then
    /// [`FormationProblem::settle_admitted`] takes their results.
    pub(super) fn admit(&self, cs: &[CandidateParams]) -> Admission {
        let mut s = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        let mut refusal = None;
        let mut candidates = Vec::with_capacity(cs.len());
        for c in cs {
            match self.meter.begin(s.used, self.budget) {
                Ok(()) => {
                    s.used += 1;
                    candidates.push(*c);
                }
                Err(r) => {
                    refusal = Some(match r {
                        crate::run_control::Refusal::Cancelled => Stop::Cancelled,
                        crate::run_control::Refusal::BudgetExhausted => Stop::BudgetExhausted,
                    });
                    break;
                }
            }
        }
        let journal = self.meter.journal();
        let named: Vec<[(&'static str, f64); 4]> = candidates.iter().map(named_params).collect();
        let recorded =
            named.iter().map(|p| journal.and_then(|j| j.recorded(self.scope, &p.map(|(_, v)| v)))).collect();
        Admission { candidates, named, recorded, refusal }
    }

    /// The second half: each admitted candidate's value — recorded, or from the next of `runs`
    /// (the results of [`Admission::to_run`], in order) — journalled, kept if best and reported,
    /// as [`FormationProblem::evaluate`] does. Returns the values and the refusal, if any.
    pub(super) fn settle_admitted(
        &self,
        admission: Admission,
        runs: &mut impl Iterator<Item = Result<SwarmMetrics, SwarmError>>,
    ) -> (Vec<f64>, Option<Stop>) {
        let mut s = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        let mut values = Vec::with_capacity(admission.candidates.len());
        for ((c, params), recorded) in
            admission.candidates.iter().zip(&admission.named).zip(admission.recorded)
        {
            let value = match recorded {
                Some(v) => v,
                None => {
                    let run = runs.next().unwrap_or(Err(SwarmError::NotImpedance));
                    self.settle(&mut s, params, run.map(|m| objective_terms(self.request, &m)))
                }
            };
            self.conclude(&mut s, c, value);
            values.push(value);
        }
        (values, admission.refusal)
    }

    /// Bounds the physical decision values `x` sit on.
    pub fn active_bounds(&self, x: [f64; 2]) -> Vec<ActiveBound> {
        let mut out = Vec::new();
        for (axis, &v) in self.space.iter().zip(&x) {
            let (lo, hi) = (axis.interval.lo, axis.interval.hi);
            let scaled = |t: f64| if axis.log { t.ln() } else { t };
            let tol = ACTIVE_BOUND_TOLERANCE * (scaled(hi) - scaled(lo));
            for (side, bound) in [(Side::Lower, lo), (Side::Upper, hi)] {
                if (scaled(v) - scaled(bound)).abs() <= tol {
                    out.push(ActiveBound { variable: axis.variable, side, bound, value: v });
                }
            }
        }
        out
    }

    /// Evaluations used, failures, and the last failure.
    pub(super) fn usage(&self) -> (usize, usize, Option<SwarmError>) {
        let s = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        (s.used, s.failures, s.last_failure.clone())
    }

    /// The best candidate evaluated so far and its objective.
    pub fn best(&self) -> Option<(CandidateParams, f64)> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner).best
    }
}

impl CostFunction for &FormationProblem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    /// A particle swarm's population at once ([`FormationProblem::evaluate_batch`]).
    fn bulk_cost<P>(&self, params: &[P]) -> Result<Vec<f64>, ArgminError>
    where
        P: std::borrow::Borrow<Vec<f64>> + argmin::core::SyncAlias,
        f64: argmin::core::SendAlias,
        Self: argmin::core::SyncAlias,
    {
        let candidates = params
            .iter()
            .map(|p| self.candidate(self.decode(p.borrow())))
            .collect::<Result<Vec<_>, _>>()
            .map_err(ArgminError::new)?;
        match self.evaluate_batch(&candidates) {
            (values, None) => Ok(values),
            (_, Some(stop)) => Err(ArgminError::new(stop)),
        }
    }

    fn cost(&self, p: &Self::Param) -> Result<f64, ArgminError> {
        let c = self.candidate(self.decode(p)).map_err(ArgminError::new)?;
        self.evaluate(&c).map_err(ArgminError::new)
    }
}

impl std::fmt::Debug for FormationProblem<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FormationProblem")
            .field("phase", &self.phase)
            .field("budget", &self.budget)
            .field("coordinates", &self.coordinates)
            .field("filter", &self.filter.map(|_| "<factory>"))
            .finish_non_exhaustive()
    }
}

impl Axis {
    fn scaled(&self) -> (f64, f64) {
        let Interval { lo, hi } = self.interval;
        if self.log { (lo.ln(), hi.ln()) } else { (lo, hi) }
    }

    fn decode(&self, coordinates: Coordinates, u: f64) -> f64 {
        let s = match coordinates {
            Coordinates::Sine => 0.5 * (1.0 + u.sin()),
            Coordinates::Unit => u.clamp(0.0, 1.0),
        };
        let (a, b) = self.scaled();
        let y = a + (b - a) * s;
        // Rounding must not step outside the interval, or a bound would read as violated.
        let x = if self.log { y.exp() } else { y };
        x.clamp(self.interval.lo, self.interval.hi)
    }

    fn encode(&self, coordinates: Coordinates, x: f64) -> f64 {
        let (a, b) = self.scaled();
        let y = if self.log { x.max(self.interval.lo).ln() } else { x };
        let s = ((y - a) / (b - a)).clamp(0.0, 1.0);
        match coordinates {
            Coordinates::Sine => (2.0 * s - 1.0).asin(),
            Coordinates::Unit => s,
        }
    }
}

/// The scenario's swarm configuration with `controller`, and the metrics the objective needs.
/// A candidate's parameters by name, as journals record them (a fixed order per controller).
pub fn named_params(c: &CandidateParams) -> [(&'static str, f64); 4] {
    match c {
        CandidateParams::Impedance(p) => {
            [("mass_kg", p.m), ("damping_n_s_m", p.d), ("stiffness_n_m", p.k), ("velocity_gain_n_s_m", p.kv)]
        }
        CandidateParams::Apf(p) => [
            ("attraction_gain_1_s", p.k_att),
            ("repulsion_gain_m3_s", p.k_rep),
            ("repulsion_range_m", p.d0),
            ("v_max_m_s", p.v_max),
        ],
    }
}

pub(super) fn metrics_config(request: &FormationRequest, controller: Controller, full: bool) -> SwarmConfig {
    let mut config = request.scenario(controller);
    if !full {
        config.metrics = MetricsOptions::default().objective_only();
    }
    config
}

/// The model controller of a candidate over the request's topology.
pub(super) fn controller_of(request: &FormationRequest, c: &CandidateParams) -> Controller {
    match (c, &request.controller) {
        (CandidateParams::Impedance(p), ControllerFamily::Impedance { topology, .. }) => {
            Controller::Impedance { params: *p, topology: topology.clone() }
        }
        // The reference set is impedance over the request's topology; an APF request has none.
        (CandidateParams::Impedance(p), ControllerFamily::Apf { .. }) => Controller::Impedance {
            params: *p,
            topology: swarmgear_model::topology::Topology::star(request.offsets.len().max(1))
                .unwrap_or_else(|_| unreachable!("star with ≥ 1 follower is valid")),
        },
        (CandidateParams::Apf(p), _) => Controller::Apf(*p),
    }
}

/// Run every fleet's simulator with candidate `c` and score it: the combined terms, and each
/// fleet's metrics and terms.
pub(super) fn score(
    request: &FormationRequest,
    sims: &mut [Simulator],
    c: &CandidateParams,
    filter: Option<&FilterFactory>,
) -> Result<(ObjectiveTerms, Vec<SwarmMetrics>, Vec<ObjectiveTerms>), SwarmError> {
    let impedance = match c {
        CandidateParams::Impedance(p) => Some(p),
        CandidateParams::Apf(_) => None,
    };
    let metrics = super::ensemble::run_fleets(sims, filter, impedance, |s, f| simulate(s, c, f))?;
    let terms: Vec<ObjectiveTerms> = metrics.iter().map(|m| objective_terms(request, m)).collect();
    Ok((super::ensemble::combine(request, &terms), metrics, terms))
}

/// Simulate impedance links on `sim` (a simulator of the request's scenario) through
/// `Simulator::run_metrics_batch`: in lanes where a chunk pays, alone otherwise.
pub(super) fn run_lanes(
    sim: &mut Simulator,
    params: &[ImpedanceParams],
) -> Vec<Result<SwarmMetrics, SwarmError>> {
    match sim.run_metrics_batch(params) {
        Ok(runs) => runs,
        // Cancelled inside the batch: every candidate of it fails, as the running one would.
        Err(e) => params.iter().map(|_| Err(e.clone())).collect(),
    }
}

/// Run `sim` with candidate `c` (its controller kind must match the simulator's).
pub(super) fn simulate(
    sim: &mut Simulator,
    c: &CandidateParams,
    filter: Option<&FilterFactory>,
) -> Result<SwarmMetrics, SwarmError> {
    match c {
        CandidateParams::Impedance(p) => sim.set_impedance(p)?,
        CandidateParams::Apf(p) => {
            // APF gains live in the controller, which only a rebuild replaces; set-up is a few
            // buffers for one run (the APF path is not the tight 200-evaluation target).
            let mut config = sim.config().clone();
            config.controller = Controller::Apf(*p);
            let cancel = sim.cancel_token().cloned();
            *sim = Simulator::new(&config)?;
            sim.set_cancel(cancel);
        }
    }
    match filter {
        Some(factory) => sim.run_metrics(factory().as_mut()),
        None => sim.run_metrics(&mut PassThrough),
    }
}

/// The objective of `m` under the request's weights and limits, term by term.
pub(super) fn objective_terms(request: &FormationRequest, m: &SwarmMetrics) -> ObjectiveTerms {
    let w = &request.weights;
    let l = &request.limits;
    let a_lim = l.accel_fraction * request.drone.a_max;
    let v_lim = l.speed_fraction * request.drone.v_max;
    let excess = |x: f64, lim: f64| (x / lim - 1.0).max(0.0);
    let accel = excess(m.max_setpoint_accel, a_lim);
    let speed = excess(m.max_setpoint_speed, v_lim);
    let deficit = ((l.d_min - m.min_separation) / l.d_min).max(0.0);
    let t = ObjectiveTerms {
        rms: Term { raw: m.overall_rms, weighted: w.rms * m.overall_rms },
        max: Term { raw: m.anchor.max_norm, weighted: w.max * m.anchor.max_norm },
        accel_excess: Term { raw: accel, weighted: w.accel * accel * accel },
        speed_excess: Term { raw: speed, weighted: w.speed * speed * speed },
        separation_deficit: Term { raw: deficit, weighted: w.separation * deficit * deficit },
        overshoot: Term { raw: m.overshoot, weighted: w.overshoot * m.overshoot },
        total: 0.0,
    };
    let total = t.weighted_sum();
    // A NaN metric (it cannot come from a finite run, but never let it poison the solver's ordering).
    ObjectiveTerms { total: if total.is_nan() { f64::INFINITY } else { total }, ..t }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn axis(lo: f64, hi: f64, log: bool) -> Axis {
        Axis { variable: Variable::Kv, interval: Interval::new(lo, hi), log }
    }

    proptest! {
        #[test]
        fn decoded_values_stay_in_bounds(u in -100.0f64..100.0, lo in 0.01f64..10.0, w in 0.01f64..50.0, log: bool) {
            let a = axis(lo, lo + w, log);
            for c in [Coordinates::Sine, Coordinates::Unit] {
                let x = a.decode(c, u);
                prop_assert!(x >= lo && x <= lo + w);
            }
        }

        #[test]
        fn encode_inverts_decode(s in 0.0f64..1.0, lo in 0.01f64..10.0, w in 0.01f64..50.0, log: bool) {
            let a = axis(lo, lo + w, log);
            let x = a.decode(Coordinates::Unit, s);
            for c in [Coordinates::Sine, Coordinates::Unit] {
                let back = a.decode(c, a.encode(c, x));
                prop_assert!((back - x).abs() <= 1e-9 * (1.0 + x.abs()), "{c:?}: {back} vs {x}");
            }
        }
    }

    #[test]
    fn sine_transform_reaches_both_bounds_exactly() {
        let a = axis(-200.0, 200.0, false);
        assert_eq!(a.decode(Coordinates::Sine, -std::f64::consts::FRAC_PI_2), -200.0);
        assert_eq!(a.decode(Coordinates::Sine, std::f64::consts::FRAC_PI_2), 200.0);
        let g = axis(0.5, 20.0, true);
        assert!((g.decode(Coordinates::Sine, 0.0) - (0.5f64 * 20.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn hinge_terms_vanish_within_the_limits_and_grow_quadratically() {
        let request = FormationRequest::default();
        let mut m = SwarmMetrics {
            overall_rms: 0.1,
            max_setpoint_accel: 1.0,
            max_setpoint_speed: 0.5,
            min_separation: 0.5,
            ..Default::default()
        };
        m.anchor.max_norm = 0.2;
        let t = objective_terms(&request, &m);
        assert_eq!((t.accel_excess.raw, t.speed_excess.raw, t.separation_deficit.raw), (0.0, 0.0, 0.0));
        assert!((t.total - (0.1 + 0.25 * 0.2)).abs() < 1e-15);
        // a_lim = 0.5·4 = 2 m/s²: 3 m/s² is a 50 % excess; d_min 0.3 m: 0.15 m is a 50 % deficit.
        m.max_setpoint_accel = 3.0;
        m.min_separation = 0.15;
        m.max_setpoint_speed = 1.2;
        let t = objective_terms(&request, &m);
        assert!((t.accel_excess.raw - 0.5).abs() < 1e-12 && (t.accel_excess.weighted - 2.5).abs() < 1e-12);
        assert!((t.separation_deficit.raw - 0.5).abs() < 1e-12);
        assert!((t.speed_excess.raw - 0.2).abs() < 1e-12 && (t.speed_excess.weighted - 0.4).abs() < 1e-12);
    }
}
