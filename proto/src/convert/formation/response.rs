//! Formation results on the wire and back: a `FormationResult` (or a sweep's ranked candidates)
//! with its verified drone schedule and optional baseline as a `TuneFormationResponse`, and such a
//! response as the same `FormationResult` the in-process tuner returns ([`FormationReply`]).

use std::time::Duration;

use swarmgear_model::swarm::SwarmMetrics;
use swarmgear_optimizer::formation::{
    ActiveBound, ControllerFamily, Evaluated, FormationRequest, FormationResult, ImpedanceReport,
    ObjectiveTerms, ReferenceResult, Side, StartSummary, TunedParams, Variable,
};
use swarmgear_optimizer::run_control::Progress;
use swarmgear_optimizer::run_control::RunStatus;
use swarmgear_optimizer::schedule::{DroneSchedule, DroneTrack, ScheduleMeta};
use swarmgear_optimizer::sweep::SweepResult;

use super::to_proto::topology_to_proto;
use crate::convert::metrics::{
    formation_metrics, objective_from_terms, run_info, run_status_from_proto, swarm_metrics_from_proto,
    termination, terms_from_objective,
};
use crate::convert::swarm::{apf_to_proto, topology};
use crate::convert::{ConvertError, path};
use crate::v1;

/// A `TuneFormationResponse` in the optimizer's terms.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationReply {
    /// The result as the in-process tuner reports it. For a sweep: the best candidate's best
    /// parameters, metrics, objective and active bounds, with the sweep's evaluations and status;
    /// its starts and reference are empty (the wire reports them for a single tuning only).
    pub result: FormationResult,
    /// A sweep's candidates, best first (empty without a sweep).
    pub candidates: Vec<CandidateReport>,
    /// The request's baseline parameters evaluated on the same simulator, when one was given.
    pub baseline: Option<BaselineReport>,
    /// The verified drone schedule of the best parameters.
    pub schedule: Option<DroneSchedule>,
    /// The server's wall time, s.
    pub elapsed_s: f64,
}

/// The figures of a request's baseline parameters (the parameters are the request's own).
#[derive(Debug, Clone, PartialEq)]
pub struct BaselineReport {
    /// The simulator's metrics with them.
    pub metrics: SwarmMetrics,
    /// The objective, term by term.
    pub terms: ObjectiveTerms,
}

/// One sweep candidate from the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateReport {
    /// Rank, 0 = best.
    pub rank: usize,
    /// Its label ("star", "ring", "tree", "edges<k>", "apf").
    pub name: String,
    /// The controller family it tuned (the impedance gauge is the tuned M).
    pub controller: ControllerFamily,
    /// Its best parameters, metrics and objective.
    pub best: Evaluated,
    /// Bounds active at its optimum.
    pub active_bounds: Vec<ActiveBound>,
    /// Search evaluations it used.
    pub evaluations: usize,
    /// How its search ended.
    pub status: RunStatus,
}

/// A tuned link's report from the wire (for clients comparing results).
pub fn impedance_report_from_proto(p: &v1::ImpedanceParams) -> ImpedanceReport {
    ImpedanceReport {
        m: p.mass_kg,
        d: p.damping_n_s_m,
        k: p.stiffness_n_m,
        kv: p.velocity_gain_n_s_m,
        omega_n: p.omega_n_rad_s,
        zeta: p.zeta,
    }
}

/// A verified drone schedule on the wire.
pub fn drone_schedule_to_proto(s: &DroneSchedule) -> v1::DroneSchedule {
    let v = |p: &[f64; 3]| v1::Vec3 { x: p[0], y: p[1], z: p[2] };
    v1::DroneSchedule {
        period_s: s.period_s,
        tracks: s
            .tracks
            .iter()
            .map(|t| v1::DroneTrack {
                follower: t.follower as u32,
                system_id: u32::from(t.system_id),
                times_s: t.times.clone(),
                position: t.position.iter().map(v).collect(),
                velocity: t.velocity.iter().map(v).collect(),
            })
            .collect(),
        meta: Some(v1::ScheduleMeta {
            parameters: s.meta.parameters.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            predicted_metrics: s.meta.predicted_metrics.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            seed: s.meta.seed,
            software_version: s.meta.software_version.clone(),
        }),
    }
}

/// A wire drone schedule as the optimizer's (not re-verified: run `verify` before flying it).
pub fn drone_schedule_from_proto(field: &str, s: &v1::DroneSchedule) -> Result<DroneSchedule, ConvertError> {
    let v = |p: &v1::Vec3| [p.x, p.y, p.z];
    let tracks = s
        .tracks
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let system_id = u8::try_from(t.system_id).map_err(|_| {
                ConvertError::invalid(
                    format!("{field}.tracks[{i}].system_id"),
                    format!("{} > 255", t.system_id),
                )
            })?;
            Ok(DroneTrack {
                follower: t.follower as usize,
                system_id,
                times: t.times_s.clone(),
                position: t.position.iter().map(v).collect(),
                velocity: t.velocity.iter().map(v).collect(),
            })
        })
        .collect::<Result<_, ConvertError>>()?;
    let meta = s.meta.as_ref().ok_or_else(|| ConvertError::missing(path(field, "meta")))?;
    Ok(DroneSchedule {
        period_s: s.period_s,
        tracks,
        meta: ScheduleMeta {
            parameters: meta.parameters.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            predicted_metrics: meta.predicted_metrics.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            seed: meta.seed,
            software_version: meta.software_version.clone(),
        },
    })
}

const VARIABLES: [(Variable, &str); 4] = [
    (Variable::OmegaN, "omega_n_rad_s"),
    (Variable::Kv, "velocity_gain_n_s_m"),
    (Variable::KAtt, "attraction_gain_1_s"),
    (Variable::ApfVMax, "apf_v_max_m_s"),
];

fn active_bound(a: &ActiveBound) -> v1::ActiveBound {
    let variable = VARIABLES.iter().find(|(v, _)| *v == a.variable).map_or("", |(_, n)| n);
    let side = match a.side {
        Side::Lower => v1::BoundSide::Lower,
        Side::Upper => v1::BoundSide::Upper,
    };
    v1::ActiveBound { variable: variable.to_owned(), side: side as i32, value: a.bound, optimum: a.value }
}

fn active_bound_from(field: &str, a: &v1::ActiveBound) -> Result<ActiveBound, ConvertError> {
    let variable = VARIABLES.iter().find(|(_, n)| *n == a.variable).map(|(v, _)| *v).ok_or_else(|| {
        ConvertError::invalid(path(field, "variable"), format!("unknown variable {:?}", a.variable))
    })?;
    let side = match v1::BoundSide::try_from(a.side) {
        Ok(v1::BoundSide::Lower) => Side::Lower,
        Ok(v1::BoundSide::Upper) => Side::Upper,
        _ => {
            return Err(ConvertError::invalid(
                path(field, "side"),
                format!("must be LOWER or UPPER, got {}", a.side),
            ));
        }
    };
    Ok(ActiveBound { variable, side, bound: a.value, value: a.optimum })
}

fn impedance_params(r: &ImpedanceReport) -> v1::ImpedanceParams {
    v1::ImpedanceParams {
        mass_kg: r.m,
        damping_n_s_m: r.d,
        stiffness_n_m: r.k,
        velocity_gain_n_s_m: r.kv,
        omega_n_rad_s: r.omega_n,
        zeta: r.zeta,
    }
}

/// A finished (not cancelled) formation tuning as a response, with its verified schedule and the
/// request's baseline evaluated beside it.
pub fn formation_response(
    request: &FormationRequest,
    result: &FormationResult,
    schedule: &DroneSchedule,
    baseline: Option<&Evaluated>,
    elapsed: Duration,
) -> v1::TuneFormationResponse {
    let w = &request.weights;
    let params = match &result.best.params {
        TunedParams::Impedance(r) => Some(impedance_params(r)),
        // `params` holds impedance links only; tuned APF gains are reported as sweep candidates.
        TunedParams::Apf(_) => None,
    };
    let starts = result
        .starts
        .iter()
        .map(|s| v1::StartSummary {
            objective: s.objective,
            evaluations: s.evaluations as u64,
            termination: termination(s.status) as i32,
        })
        .collect();
    let reference = result.reference.as_ref().and_then(|r| match &r.best.params {
        TunedParams::Impedance(p) => Some(v1::ReferenceSet {
            params: Some(impedance_params(p)),
            metrics: Some(formation_metrics(&r.best.metrics)),
            objective: Some(objective_from_terms(&r.best.terms, w)),
            evaluations: r.evaluations as u64,
            termination: termination(r.status) as i32,
        }),
        TunedParams::Apf(_) => None,
    });
    v1::TuneFormationResponse {
        params,
        metrics: Some(formation_metrics(&result.best.metrics)),
        objective: Some(objective_from_terms(&result.best.terms, w)),
        active_bounds: result.active_bounds.iter().map(active_bound).collect(),
        candidates: Vec::new(),
        schedule: Some(drone_schedule_to_proto(schedule)),
        baseline_metrics: baseline.map(|b| formation_metrics(&b.metrics)),
        baseline_objective: baseline.map(|b| objective_from_terms(&b.terms, w)),
        run: Some(run_info(result.evaluations as u64, result.status, request.seed, elapsed)),
        failed_evaluations: result.failed_evaluations as u64,
        starts,
        reference,
        fleets: result.best.fleets.iter().map(crate::convert::fidelity::fleet_score_to_proto).collect(),
    }
}

/// A finished sweep as a response: the candidates best first, and the best candidate's
/// parameters, metrics, objective and active bounds at the top level with its schedule.
pub fn sweep_response(
    base: &FormationRequest,
    sweep: &SweepResult,
    schedule: &DroneSchedule,
    baseline: Option<&Evaluated>,
    elapsed: Duration,
) -> v1::TuneFormationResponse {
    let w = &base.weights;
    let candidates: Vec<v1::Candidate> = sweep
        .entries
        .iter()
        .enumerate()
        .map(|(rank, e)| {
            let (topology, controller) = match &e.controller {
                ControllerFamily::Impedance { topology, .. } => {
                    (Some(topology_to_proto(topology)), v1::ControllerKind::Impedance)
                }
                ControllerFamily::Apf { .. } => (None, v1::ControllerKind::Apf),
            };
            let gains = match &e.result.best.params {
                TunedParams::Impedance(r) => v1::candidate::Gains::Impedance(impedance_params(r)),
                TunedParams::Apf(a) => v1::candidate::Gains::Apf(apf_to_proto(a)),
            };
            v1::Candidate {
                rank: rank as u32,
                topology,
                controller: controller as i32,
                gains: Some(gains),
                metrics: Some(formation_metrics(&e.result.best.metrics)),
                objective: Some(objective_from_terms(&e.result.best.terms, w)),
                name: e.name.clone(),
                active_bounds: e.result.active_bounds.iter().map(active_bound).collect(),
                evaluations: e.result.evaluations as u64,
                termination: termination(e.result.status) as i32,
            }
        })
        .collect();
    let best = sweep.entries.first().map(|e| &e.result);
    v1::TuneFormationResponse {
        params: best.and_then(|r| match &r.best.params {
            TunedParams::Impedance(p) => Some(impedance_params(p)),
            TunedParams::Apf(_) => None,
        }),
        metrics: best.map(|r| formation_metrics(&r.best.metrics)),
        objective: best.map(|r| objective_from_terms(&r.best.terms, w)),
        active_bounds: best.map(|r| r.active_bounds.iter().map(active_bound).collect()).unwrap_or_default(),
        candidates,
        schedule: Some(drone_schedule_to_proto(schedule)),
        baseline_metrics: baseline.map(|b| formation_metrics(&b.metrics)),
        baseline_objective: baseline.map(|b| objective_from_terms(&b.terms, w)),
        run: Some(run_info(sweep.evaluations as u64, sweep.status, base.seed, elapsed)),
        failed_evaluations: sweep.entries.iter().map(|e| e.result.failed_evaluations as u64).sum(),
        starts: Vec::new(),
        reference: None,
        fleets: Vec::new(),
    }
}

fn evaluated(
    field: &str,
    params: TunedParams,
    m: Option<&v1::FormationMetrics>,
    o: Option<&v1::Objective>,
) -> Result<Evaluated, ConvertError> {
    let m = m.ok_or_else(|| ConvertError::missing(path(field, "metrics")))?;
    let o = o.ok_or_else(|| ConvertError::missing(path(field, "objective")))?;
    Ok(Evaluated {
        params,
        metrics: swarm_metrics_from_proto(&path(field, "metrics"), m)?,
        terms: terms_from_objective(&path(field, "objective"), o)?,
        fleets: Vec::new(),
    })
}

fn candidate_from(field: &str, c: &v1::Candidate) -> Result<CandidateReport, ConvertError> {
    let (params, controller) = match &c.gains {
        Some(v1::candidate::Gains::Impedance(p)) => {
            let t = topology(&path(field, "topology"), c.topology.as_ref())?;
            (
                TunedParams::Impedance(impedance_report_from_proto(p)),
                ControllerFamily::Impedance { topology: t, mass: p.mass_kg },
            )
        }
        Some(v1::candidate::Gains::Apf(a)) => {
            let params = swarmgear_model::apf::ApfParams {
                k_att: a.attraction_gain_1_s,
                k_rep: a.repulsion_gain_m2_s,
                d0: a.repulsion_range_m,
                v_max: a.v_max_m_s,
            };
            (TunedParams::Apf(params), ControllerFamily::Apf { k_rep: params.k_rep, d0: params.d0 })
        }
        None => return Err(ConvertError::missing(path(field, "gains"))),
    };
    Ok(CandidateReport {
        rank: c.rank as usize,
        name: c.name.clone(),
        controller,
        best: evaluated(field, params, c.metrics.as_ref(), c.objective.as_ref())?,
        active_bounds: c
            .active_bounds
            .iter()
            .enumerate()
            .map(|(i, a)| active_bound_from(&format!("{field}.active_bounds[{i}]"), a))
            .collect::<Result<_, _>>()?,
        evaluations: c.evaluations as usize,
        status: run_status_from_proto(c.termination),
    })
}

/// A `TuneFormationResponse` as the optimizer's result (the inverse of [`formation_response`]
/// and, for the best candidate, of [`sweep_response`]); a missing part names its field.
pub fn formation_reply_from_proto(r: &v1::TuneFormationResponse) -> Result<FormationReply, ConvertError> {
    let candidates = r
        .candidates
        .iter()
        .enumerate()
        .map(|(i, c)| candidate_from(&format!("candidates[{i}]"), c))
        .collect::<Result<Vec<_>, _>>()?;
    let params = match (&r.params, candidates.first()) {
        (_, Some(best)) => best.best.params,
        (Some(p), None) => TunedParams::Impedance(impedance_report_from_proto(p)),
        (None, None) => return Err(ConvertError::missing("params")),
    };
    let run = r.run.as_ref().ok_or_else(|| ConvertError::missing("run"))?;
    let reference = r
        .reference
        .as_ref()
        .map(|s| {
            let p = s.params.as_ref().ok_or_else(|| ConvertError::missing("reference.params"))?;
            let params = TunedParams::Impedance(impedance_report_from_proto(p));
            Ok::<_, ConvertError>(ReferenceResult {
                best: evaluated("reference", params, s.metrics.as_ref(), s.objective.as_ref())?,
                evaluations: s.evaluations as usize,
                status: run_status_from_proto(s.termination),
            })
        })
        .transpose()?;
    let baseline = match (&r.baseline_metrics, &r.baseline_objective) {
        (None, None) => None,
        (m, o) => {
            let m = m.as_ref().ok_or_else(|| ConvertError::missing("baseline_metrics"))?;
            let o = o.as_ref().ok_or_else(|| ConvertError::missing("baseline_objective"))?;
            Some(BaselineReport {
                metrics: swarm_metrics_from_proto("baseline_metrics", m)?,
                terms: terms_from_objective("baseline_objective", o)?,
            })
        }
    };
    let mut best = evaluated("", params, r.metrics.as_ref(), r.objective.as_ref())?;
    best.fleets = r.fleets.iter().map(crate::convert::fidelity::fleet_score_from_proto).collect();
    let result = FormationResult {
        best,
        active_bounds: r
            .active_bounds
            .iter()
            .enumerate()
            .map(|(i, a)| active_bound_from(&format!("active_bounds[{i}]"), a))
            .collect::<Result<_, _>>()?,
        evaluations: run.evaluations as usize,
        failed_evaluations: r.failed_evaluations as usize,
        starts: r
            .starts
            .iter()
            .map(|s| StartSummary {
                objective: s.objective,
                evaluations: s.evaluations as usize,
                status: run_status_from_proto(s.termination),
            })
            .collect(),
        status: run_status_from_proto(run.termination),
        reference,
    };
    let schedule = r.schedule.as_ref().map(|s| drone_schedule_from_proto("schedule", s)).transpose()?;
    Ok(FormationReply { result, candidates, baseline, schedule, elapsed_s: run.elapsed_s })
}

/// A progress report of a formation stage on the wire.
pub fn formation_progress(p: &Progress, budget: usize, stage: &str, elapsed: Duration) -> v1::Progress {
    v1::Progress {
        evaluations_done: p.evaluations as u64,
        evaluations_budget: budget as u64,
        best_objective: p.best_objective,
        stage: stage.to_owned(),
        elapsed_s: elapsed.as_secs_f64(),
    }
}
