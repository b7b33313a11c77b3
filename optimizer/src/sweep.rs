//! Sweeps over formation topologies and controllers: every candidate (star, ring, tree, custom
//! graphs, APF) tuned on the same scenario with the same objective, in parallel, ranked best first.
//!
//! Each candidate is a [`FormationRequest`] equal to the base but for its controller family, tuned
//! by [`tune_formation`](crate::formation::tune_formation)'s machinery with one shared evaluation
//! meter, so progress counts rise monotonically over the whole sweep and one cancel token stops all
//! of it. Candidates are independent and deterministic, so the ranking does not depend on the thread
//! count; ties in the objective keep candidate order.
//!
//! ## References
//! - Paper §IV-A, Tables II–III (star, ring, tree and APF on the square); SPEC §3 (topologies, APF).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use swarmgear_model::swarm::SwarmError;
use swarmgear_model::topology::Topology;

use crate::error::OptimizerError;
use crate::formation::{ControllerFamily, FilterFactory, FormationRequest, FormationResult, tune_metered};
use crate::run_control::{EvaluationMeter, RunControl, RunStatus};

/// One candidate of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepCandidate {
    /// A label for reports ("star", "ring", ...).
    pub name: String,
    /// The controller family it tunes.
    pub controller: ControllerFamily,
}

/// A sweep: the base scenario and search settings, and the candidates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRequest {
    /// Scenario, bounds, weights, budget (per candidate), solver and seed; its controller is
    /// replaced by each candidate's.
    pub base: FormationRequest,
    /// The candidates, in report order for ties.
    pub candidates: Vec<SweepCandidate>,
}

/// One candidate's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepEntry {
    /// Position of the candidate in the request.
    pub index: usize,
    /// The candidate's label.
    pub name: String,
    /// Its controller family.
    pub controller: ControllerFamily,
    /// Its tuning result (best parameters, full metrics, objective terms, active bounds).
    pub result: FormationResult,
}

/// A sweep's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepResult {
    /// Every candidate, lowest objective first (ties in candidate order).
    pub entries: Vec<SweepEntry>,
    /// Search evaluations over all candidates.
    pub evaluations: usize,
    /// Combined status of all candidates.
    pub status: RunStatus,
}

impl SweepRequest {
    /// The paper's comparison on `base`'s scenario: impedance over star, ring and tree (with the
    /// base's gauge mass, 1.9 if the base is APF) and APF (with the base's k_rep and d_0, or the
    /// model defaults).
    pub fn standard(base: FormationRequest) -> Result<Self, OptimizerError> {
        let n = base.offsets.len();
        let (mass, apf) = match &base.controller {
            ControllerFamily::Impedance { mass, .. } => (*mass, ControllerFamily::apf()),
            c @ ControllerFamily::Apf { .. } => (1.9, c.clone()),
        };
        let topo = |t: Result<Topology, _>| t.map_err(|e| OptimizerError::Scenario(SwarmError::Topology(e)));
        let imp = |name: &str, topology: Topology| SweepCandidate {
            name: name.into(),
            controller: ControllerFamily::Impedance { topology, mass },
        };
        let candidates = vec![
            imp("star", topo(Topology::star(n))?),
            imp("ring", topo(Topology::ring(n))?),
            imp("tree", topo(Topology::tree(n))?),
            SweepCandidate { name: "apf".into(), controller: apf },
        ];
        Ok(Self { base, candidates })
    }

    /// Add an impedance candidate over a custom edge list (node 0 = leader).
    pub fn with_custom(mut self, name: &str, edges: &[(usize, usize)]) -> Result<Self, OptimizerError> {
        let topology = Topology::custom(self.base.offsets.len(), edges)
            .map_err(|e| OptimizerError::Scenario(SwarmError::Topology(e)))?;
        let mass = match &self.base.controller {
            ControllerFamily::Impedance { mass, .. } => *mass,
            ControllerFamily::Apf { .. } => 1.9,
        };
        self.candidates.push(SweepCandidate {
            name: name.into(),
            controller: ControllerFamily::Impedance { topology, mass },
        });
        Ok(self)
    }
}

/// Tune every candidate of `request` (in parallel) and rank them, lowest objective first.
pub fn sweep(
    request: &SweepRequest,
    filter: Option<&FilterFactory>,
    control: RunControl<'_>,
) -> Result<SweepResult, OptimizerError> {
    if request.candidates.is_empty() {
        return Err(OptimizerError::NoCandidates);
    }
    let meter = EvaluationMeter::new(control);
    let results = (0..request.candidates.len())
        .into_par_iter()
        .map(|index| tune_candidate_metered(request, index, filter, &meter))
        .collect::<Result<Vec<_>, _>>()?;
    rank(request, results)
}

/// Tunes candidate `index` of `request` alone: exactly what [`sweep`] computes for it (a
/// candidate's tuning depends on nothing but its request, its journal scope being its index),
/// so a sweep split into one work unit per candidate, run anywhere and [`rank`]ed in candidate
/// order, gives [`sweep`]'s result bit for bit.
pub fn tune_candidate(
    request: &SweepRequest,
    index: usize,
    filter: Option<&FilterFactory>,
    control: RunControl<'_>,
) -> Result<FormationResult, OptimizerError> {
    tune_candidate_metered(request, index, filter, &EvaluationMeter::new(control))
}

fn tune_candidate_metered(
    request: &SweepRequest,
    index: usize,
    filter: Option<&FilterFactory>,
    meter: &EvaluationMeter<'_>,
) -> Result<FormationResult, OptimizerError> {
    let c = request.candidates.get(index).ok_or(OptimizerError::NoCandidates)?;
    let r = FormationRequest { controller: c.controller.clone(), ..request.base.clone() };
    // Each candidate is its own objective: its index scopes its journal entries.
    tune_metered(&r, filter, meter, u32::try_from(index).unwrap_or(u32::MAX))
}

/// Ranks the candidates' results (`results[i]` is candidate `i`'s), lowest objective first,
/// ties in candidate order. Refuses a result count other than the candidate count.
pub fn rank(request: &SweepRequest, results: Vec<FormationResult>) -> Result<SweepResult, OptimizerError> {
    if results.len() != request.candidates.len() || results.is_empty() {
        return Err(OptimizerError::NoCandidates);
    }
    let mut entries: Vec<SweepEntry> = request
        .candidates
        .iter()
        .zip(results)
        .enumerate()
        .map(|(index, (c, result))| SweepEntry {
            index,
            name: c.name.clone(),
            controller: c.controller.clone(),
            result,
        })
        .collect();
    let evaluations = entries.iter().map(|e| e.result.evaluations).sum();
    let status = entries.iter().fold(RunStatus::Converged, |s, e| s.combine(e.result.status));
    // Stable sort: equal objectives keep candidate order.
    entries.sort_by(|a, b| a.result.best.terms.total.total_cmp(&b.result.best.terms.total));
    Ok(SweepResult { entries, evaluations, status })
}

#[cfg(test)]
mod tests {
    use swarmgear_model::command_filter::PassThrough;
    use swarmgear_model::impedance::ImpedanceParams;
    use swarmgear_model::swarm::{Controller, SwarmConfig, simulate_metrics};

    use super::*;
    use crate::formation::Budget;

    fn base() -> FormationRequest {
        FormationRequest {
            budget: Budget { max_evaluations: 200, starts: 2, reference_evaluations: 0 },
            ..Default::default()
        }
    }

    fn pool(threads: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap()
    }

    fn objective(s: &SweepResult, name: &str) -> f64 {
        s.entries.iter().find(|e| e.name == name).map(|e| e.result.best.terms.total).unwrap()
    }

    /// What the model does on paper-square once every candidate is tuned (not what the paper found;
    /// see the module docs of `formation` and the report): the tuned APF beats every impedance
    /// topology (it closes the loop on measured positions; the impedance link is feed-forward on
    /// the leader's velocity), and within the default bounds star beats ring, which beats tree,
    /// as in the paper. Every impedance candidate ends on the K_v upper bound (reported active).
    #[test]
    fn paper_square_sweep_ranks_every_candidate() {
        let request = SweepRequest::standard(base()).unwrap();
        let s = sweep(&request, None, RunControl::default()).unwrap();
        assert_eq!(s.entries.len(), 4);
        let totals: Vec<f64> = s.entries.iter().map(|e| e.result.best.terms.total).collect();
        assert!(totals.windows(2).all(|w| w[0] <= w[1]), "{totals:?}");
        let names: Vec<&str> = s.entries.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names[0], "apf", "{names:?}");
        assert!(objective(&s, "star") < objective(&s, "ring"));
        assert!(objective(&s, "ring") < objective(&s, "tree"));
        for e in s.entries.iter().filter(|e| e.name != "apf") {
            assert!(!e.result.active_bounds.is_empty(), "{}: the K_v bound should be active", e.name);
        }
        // The impedance topologies end within 10 % of each other once tuned.
        let (star, ring, tree) = (objective(&s, "star"), objective(&s, "ring"), objective(&s, "tree"));
        assert!(star.max(ring).max(tree) < 1.1 * star.min(ring).min(tree));
        assert_eq!(s.evaluations, s.entries.iter().map(|e| e.result.evaluations).sum::<usize>());
    }

    /// At the paper's fixed set (its best star K_v), star beats ring and tree, as in the paper's
    /// Tables II–III; with K_v = 0 the topology makes no difference at all (no force, no displacement).
    #[test]
    fn at_the_paper_set_star_beats_ring_and_tree() {
        let n = 3;
        let rms = |topology: Topology, kv: f64| {
            let config = SwarmConfig::paper_square(Controller::Impedance {
                params: ImpedanceParams::paper(kv),
                topology,
            });
            simulate_metrics(&config, &mut PassThrough).unwrap().overall_rms
        };
        let kv = 5.32;
        let star = rms(Topology::star(n).unwrap(), kv);
        let ring = rms(Topology::ring(n).unwrap(), kv);
        let tree = rms(Topology::tree(n).unwrap(), kv);
        assert!(star < ring && ring < tree, "star {star}, ring {ring}, tree {tree}");
        let star0 = rms(Topology::star(n).unwrap(), 0.0);
        let tree0 = rms(Topology::tree(n).unwrap(), 0.0);
        assert!((star0 - tree0).abs() < 1e-12);
    }

    #[test]
    fn sweep_is_deterministic_over_thread_counts_and_takes_custom_graphs() {
        let mut b = base();
        b.budget.max_evaluations = 24;
        let request =
            SweepRequest::standard(b).unwrap().with_custom("chain", &[(0, 1), (1, 2), (2, 3)]).unwrap();
        assert_eq!(request.candidates.len(), 5);
        let one = pool(1).install(|| sweep(&request, None, RunControl::default())).unwrap();
        let two = pool(2).install(|| sweep(&request, None, RunControl::default())).unwrap();
        assert_eq!(one, two);
        assert!(one.entries.iter().any(|e| e.name == "chain"));
        // One candidate at a time, last first (as units finishing on other machines would),
        // ranked in candidate order: the same result.
        let mut results: Vec<(usize, FormationResult)> = (0..request.candidates.len())
            .rev()
            .map(|i| (i, tune_candidate(&request, i, None, RunControl::default()).unwrap()))
            .collect();
        results.sort_by_key(|(i, _)| *i);
        let split = rank(&request, results.into_iter().map(|(_, r)| r).collect()).unwrap();
        assert_eq!(split, one);
        assert_eq!(rank(&request, Vec::new()).unwrap_err(), OptimizerError::NoCandidates);
    }

    #[test]
    fn bad_sweeps_are_errors() {
        let empty = SweepRequest { base: base(), candidates: Vec::new() };
        assert_eq!(sweep(&empty, None, RunControl::default()).unwrap_err(), OptimizerError::NoCandidates);
        let disconnected = SweepRequest::standard(base()).unwrap().with_custom("island", &[(0, 1), (2, 3)]);
        assert!(matches!(disconnected, Err(OptimizerError::Scenario(SwarmError::Topology(_)))));
    }

    #[test]
    fn a_cancelled_sweep_reports_cancelled() {
        let token = crate::run_control::CancelToken::new();
        token.cancel();
        let request = SweepRequest::standard(base()).unwrap();
        let s = sweep(&request, None, RunControl { cancel: Some(&token), ..RunControl::default() }).unwrap();
        assert_eq!(s.status, RunStatus::Cancelled);
        assert_eq!(s.evaluations, 0);
    }
}
