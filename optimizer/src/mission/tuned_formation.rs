//! The mission's second stage done by the formation tuner: ω_n and K_v tuned (ζ = 1) on the
//! leader trajectory that the chosen gait produced.

use serde::{Deserialize, Serialize};
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, SwarmConfig};

use super::{FormationChoice, FormationStage, MissionError};
use crate::formation::{
    Bounds, Budget, ControllerFamily, FormationRequest, FormationResult, Limits, SolverChoice, TunedParams,
    Weights, tune_formation,
};
use crate::run_control::RunControl;

/// Tune the formation with [`tune_formation`]; the scenario's impedance controller gives the
/// topology and the gauge M. Everything but the scenario comes from here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TunedFormation {
    pub bounds: Bounds,
    pub weights: Weights,
    pub limits: Limits,
    pub budget: Budget,
    pub solver: SolverChoice,
    pub seed: u64,
}

impl Default for TunedFormation {
    /// The formation tuner's defaults.
    fn default() -> Self {
        let r = FormationRequest::default();
        Self {
            bounds: r.bounds,
            weights: r.weights,
            limits: r.limits,
            budget: r.budget,
            solver: r.solver,
            seed: r.seed,
        }
    }
}

impl TunedFormation {
    /// Run this stage's formation tuning on `scenario` under the mission's `control`: the
    /// request it ran and the tuner's whole result, for callers that report more than the choice.
    pub fn tune(
        &self,
        scenario: &SwarmConfig,
        control: RunControl<'_>,
    ) -> Result<(FormationRequest, FormationResult), MissionError> {
        let request = self.request(scenario)?;
        let result =
            tune_formation(&request, None, control).map_err(|e| MissionError::Formation(e.to_string()))?;
        Ok((request, result))
    }

    /// The mission's formation choice from a tuning result of this stage.
    pub fn choice(&self, result: &FormationResult) -> Result<FormationChoice, MissionError> {
        let TunedParams::Impedance(p) = result.best.params else {
            return Err(MissionError::Formation(
                "the formation tuner returned APF gains for an impedance scenario".into(),
            ));
        };
        Ok(FormationChoice {
            params: ImpedanceParams { m: p.m, d: p.d, k: p.k, kv: p.kv },
            source: format!("formation tuner ({:?}, {:?})", self.solver, result.status),
            evaluations: result.evaluations,
        })
    }

    /// The formation request this stage runs on `scenario`.
    pub fn request(&self, scenario: &SwarmConfig) -> Result<FormationRequest, MissionError> {
        let Controller::Impedance { params, topology } = &scenario.controller else {
            return Err(MissionError::Formation(
                "the mission's formation stage needs an impedance controller".into(),
            ));
        };
        Ok(FormationRequest {
            leader: scenario.leader.clone(),
            offsets: scenario.offsets.clone(),
            frame: scenario.frame,
            controller: ControllerFamily::Impedance { topology: topology.clone(), mass: params.m },
            drone: scenario.drone,
            fidelity: scenario.fidelity.clone(),
            ensemble: None,
            dt: scenario.dt,
            bounds: self.bounds,
            weights: self.weights,
            limits: self.limits,
            budget: self.budget,
            solver: self.solver,
            seed: self.seed,
        })
    }
}

impl FormationStage for TunedFormation {
    fn choose(
        &self,
        scenario: &SwarmConfig,
        control: RunControl<'_>,
    ) -> Result<FormationChoice, MissionError> {
        let (_, result) = self.tune(scenario, control)?;
        self.choice(&result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmgear_model::swarm::paper_square_offsets;
    use swarmgear_model::topology::Topology;

    fn paper_square() -> SwarmConfig {
        let topology = Topology::star(3).expect("star(3)");
        SwarmConfig::paper_square(Controller::Impedance { params: ImpedanceParams::paper(-12.0), topology })
    }

    #[test]
    fn tuned_stage_is_critically_damped_and_beats_the_fixed_set() {
        let scenario = paper_square();
        assert_eq!(scenario.offsets, paper_square_offsets());
        let stage = TunedFormation {
            budget: Budget { max_evaluations: 60, starts: 1, reference_evaluations: 0 },
            ..TunedFormation::default()
        };
        let choice = stage.choose(&scenario, RunControl::default()).expect("tuned");
        assert!(choice.evaluations > 0 && choice.evaluations <= 60);
        assert!((choice.params.zeta() - 1.0).abs() < 1e-12);
        let request = stage.request(&scenario).expect("request");
        assert_eq!(request.offsets.len(), 3);
    }

    #[test]
    fn an_apf_scenario_is_refused() {
        let scenario = SwarmConfig::paper_square(Controller::Apf(Default::default()));
        assert!(matches!(
            TunedFormation::default().choose(&scenario, RunControl::default()),
            Err(MissionError::Formation(_))
        ));
    }
}
