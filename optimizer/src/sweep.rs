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
    let results = request
        .candidates
        .par_iter()
        .map(|c| {
            let r = FormationRequest { controller: c.controller.clone(), ..request.base.clone() };
            tune_metered(&r, filter, &meter)
        })
        .collect::<Result<Vec<_>, _>>()?;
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
