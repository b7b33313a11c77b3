//! Gait-tuning results on the wire: a `GaitTuningResult` with its verified servo schedule as a
//! `TuneGaitResponse` and back (every candidate, per-type outcome and infeasibility carried
//! exactly), servo schedules both ways, and progress events.

use std::time::Duration;

use swarmgear_model::gait::GaitType;
use swarmgear_model::leg::RobotGeometry;
use swarmgear_optimizer::gait_tuning::{
    ActiveBounds, GaitBounds, GaitEvaluation, GaitTuningRequest, GaitTuningResult, GaitTypeResult,
    Infeasibility, MultiFidelityResult, ObjectiveTerms, RerankedCandidate,
};
use swarmgear_optimizer::run_control::{Phase, Progress, RunStatus};
use swarmgear_optimizer::schedule::{ScheduleMeta, ServoSchedule, ServoTrack};

use super::super::metrics::{run_info, termination};
use super::super::robot::{
    gait_params, gait_params_to_proto, servo_id, trial_metrics_from_proto, trial_metrics_to_proto,
};
use super::super::{ConvertError, path};
use crate::v1;

fn status_from(field: &str, t: i32) -> Result<RunStatus, ConvertError> {
    match v1::Termination::try_from(t) {
        Ok(v1::Termination::Converged) => Ok(RunStatus::Converged),
        Ok(v1::Termination::BudgetExhausted) => Ok(RunStatus::BudgetExhausted),
        _ => Err(ConvertError::invalid(field, format!("a finished run has a termination, got {t}"))),
    }
}

/// The gait objective term by term; `value` is the raw trial-averaged metric.
pub fn gait_objective(
    e: &GaitEvaluation,
    w: &swarmgear_optimizer::gait_tuning::GaitWeights,
) -> v1::Objective {
    let m = &e.metrics;
    let t = &e.terms;
    let term = |name: &str, value, weight, weighted| v1::ObjectiveTerm {
        name: name.to_owned(),
        value,
        weight,
        weighted,
    };
    v1::Objective {
        total: t.total,
        terms: vec![
            term("mean_crosstrack", m.mean_crosstrack_m, w.mean_crosstrack_per_m, t.mean_crosstrack),
            term("max_crosstrack", m.max_crosstrack_m, w.max_crosstrack_per_m, t.max_crosstrack),
            term("yaw_deviation", m.yaw_std_rad, w.yaw_std_per_rad, t.yaw_std),
            term("time_per_metre", m.time_per_metre_s, w.time_per_metre_per_s_m, t.time_per_metre),
        ],
    }
}

fn terms_from(field: &str, o: Option<&v1::Objective>) -> Result<ObjectiveTerms, ConvertError> {
    let o = o.ok_or_else(|| ConvertError::missing(field))?;
    let get = |name: &str| {
        o.terms
            .iter()
            .find(|t| t.name == name)
            .map(|t| t.weighted)
            .ok_or_else(|| ConvertError::invalid(path(field, "terms"), format!("no {name} term")))
    };
    Ok(ObjectiveTerms {
        mean_crosstrack: get("mean_crosstrack")?,
        max_crosstrack: get("max_crosstrack")?,
        yaw_std: get("yaw_deviation")?,
        time_per_metre: get("time_per_metre")?,
        total: o.total,
    })
}

fn infeasibility_to_proto(i: &Infeasibility) -> v1::GaitInfeasibility {
    use v1::gait_infeasibility::Kind;
    let kind = match i {
        Infeasibility::Gait { reason } => Kind::Gait(reason.clone()),
        Infeasibility::Walk { reason } => Kind::Walk(reason.clone()),
        Infeasibility::Torque { ratio, margin, servo } => Kind::Torque(v1::TorqueViolation {
            ratio: *ratio,
            margin: *margin,
            leg: servo.leg as u32,
            joint: servo.joint.name().to_owned(),
        }),
    };
    v1::GaitInfeasibility { kind: Some(kind) }
}

fn infeasibility_from(field: &str, i: &v1::GaitInfeasibility) -> Result<Infeasibility, ConvertError> {
    use v1::gait_infeasibility::Kind;
    match &i.kind {
        Some(Kind::Gait(reason)) => Ok(Infeasibility::Gait { reason: reason.clone() }),
        Some(Kind::Walk(reason)) => Ok(Infeasibility::Walk { reason: reason.clone() }),
        Some(Kind::Torque(t)) => Ok(Infeasibility::Torque {
            ratio: t.ratio,
            margin: t.margin,
            servo: servo_id(&path(field, "torque"), t.leg, &t.joint)?,
        }),
        None => Err(ConvertError::missing(path(field, "kind"))),
    }
}

fn candidate(e: &GaitEvaluation, r: &GaitTuningRequest) -> v1::GaitCandidate {
    v1::GaitCandidate {
        params: Some(gait_params_to_proto(&e.params, &r.walker.robot)),
        metrics: Some(trial_metrics_to_proto(&e.metrics)),
        objective: Some(gait_objective(e, &r.weights)),
        cost: e.cost,
        infeasible: e.infeasible.as_ref().map(infeasibility_to_proto),
    }
}

fn evaluation(
    field: &str,
    params: Option<&v1::GaitParams>,
    metrics: Option<&v1::WalkMetrics>,
    objective: Option<&v1::Objective>,
    cost: f64,
    infeasible: Option<&v1::GaitInfeasibility>,
    robot: &RobotGeometry,
) -> Result<GaitEvaluation, ConvertError> {
    let pf = path(field, "params");
    let params = params.ok_or_else(|| ConvertError::missing(&pf))?;
    let mf = path(field, "metrics");
    Ok(GaitEvaluation {
        // The response always carries the steps, so the distance is not used.
        params: gait_params(&pf, params, robot, 1.0)?,
        terms: terms_from(&path(field, "objective"), objective)?,
        metrics: trial_metrics_from_proto(&mf, metrics.ok_or_else(|| ConvertError::missing(&mf))?)?,
        infeasible: infeasible.map(|i| infeasibility_from(&path(field, "infeasible"), i)).transpose()?,
        cost,
    })
}

fn bound_value(b: &GaitBounds, name: &str, upper: bool) -> f64 {
    let bound = match name {
        "beta_init_rad" => b.beta_init_rad,
        "alpha_max_rad" => b.alpha_max_rad,
        "swing_height_m" => b.swing_height_m,
        "stroke_fraction" => b.stroke_fraction,
        "spiral_compression" => b.spiral_compression,
        "servo_speed_rad_s" => b.servo_speed_rad_s,
        "command_period_s" => b.command_period_s,
        _ => return f64::NAN,
    };
    if upper { bound.max } else { bound.min }
}

fn active_bounds(a: &ActiveBounds, b: &GaitBounds) -> Vec<v1::ActiveBound> {
    // The gait tuner reports which bounds the optimum sits on, not its raw value there, so the
    // optimum is the bound itself.
    let one = |name: &String, side: v1::BoundSide, upper| {
        let value = bound_value(b, name, upper);
        v1::ActiveBound { variable: name.clone(), side: side as i32, value, optimum: value }
    };
    a.at_min
        .iter()
        .map(|n| one(n, v1::BoundSide::Lower, false))
        .chain(a.at_max.iter().map(|n| one(n, v1::BoundSide::Upper, true)))
        .collect()
}

fn active_bounds_from(a: &[v1::ActiveBound]) -> ActiveBounds {
    let names = |side: v1::BoundSide| {
        a.iter().filter(|b| b.side == side as i32).map(|b| b.variable.clone()).collect()
    };
    ActiveBounds { at_min: names(v1::BoundSide::Lower), at_max: names(v1::BoundSide::Upper) }
}

/// A finished (not cancelled) gait tuning with a feasible best as a response; `None` when it
/// found no feasible gait (the caller reports that as infeasible).
pub fn gait_response(
    r: &GaitTuningRequest,
    result: &GaitTuningResult,
    schedule: &ServoSchedule,
    elapsed: Duration,
) -> Option<v1::TuneGaitResponse> {
    let best = result.best.as_ref()?;
    let status = result.status;
    let top = result.per_gait.iter().find(|g| g.best.as_ref() == Some(best));
    let paper = &result.paper_best;
    Some(v1::TuneGaitResponse {
        params: Some(gait_params_to_proto(&best.params, &r.walker.robot)),
        metrics: Some(trial_metrics_to_proto(&best.metrics)),
        objective: Some(gait_objective(best, &r.weights)),
        active_bounds: top.map(|g| active_bounds(&g.active_bounds, &r.bounds)).unwrap_or_default(),
        schedule: Some(servo_schedule_to_proto(schedule)),
        baseline: Some(gait_params_to_proto(&paper.params, &r.walker.robot)),
        baseline_metrics: Some(trial_metrics_to_proto(&paper.metrics)),
        baseline_objective: Some(gait_objective(paper, &r.weights)),
        run: Some(run_info(result.evaluations as u64, status, result.seed, elapsed)),
        per_gait: result
            .per_gait
            .iter()
            .map(|g| v1::GaitTypeOutcome {
                r#type: match g.gait {
                    GaitType::Type1 => v1::GaitType::Trot,
                    GaitType::Type2 => v1::GaitType::ShoulderStep,
                } as i32,
                best: g.best.as_ref().map(|b| candidate(b, r)),
                active_bounds: active_bounds(&g.active_bounds, &r.bounds),
                evaluations: g.evaluations as u64,
                infeasible_evaluations: g.infeasible_evaluations as u64,
                termination: termination(g.status) as i32,
            })
            .collect(),
        baseline_in_bounds: result.paper_best_in_bounds,
        baseline_cost: paper.cost,
        baseline_infeasible: paper.infeasible.as_ref().map(infeasibility_to_proto),
        physics_rerank: result.multi_fidelity.as_ref().map(|mf| rerank_to_proto(mf, r)),
    })
}

fn rerank_to_proto(mf: &MultiFidelityResult, r: &GaitTuningRequest) -> v1::PhysicsRerank {
    v1::PhysicsRerank {
        candidates: mf
            .candidates
            .iter()
            .map(|c| v1::RerankedGait {
                kinematic_rank: c.kinematic_rank as u32,
                physics_rank: c.physics_rank as u32,
                kinematic: Some(candidate(&c.kinematic, r)),
                physics: Some(candidate(&c.physics, r)),
            })
            .collect(),
        winner: mf.winner.map(|w| w as u32),
        spearman_rho: mf.spearman_rho,
        physics_feasible: mf.physics_feasible as u32,
    }
}

fn candidate_from(
    field: &str,
    c: Option<&v1::GaitCandidate>,
    robot: &RobotGeometry,
) -> Result<GaitEvaluation, ConvertError> {
    let c = c.ok_or_else(|| ConvertError::missing(field))?;
    evaluation(
        field,
        c.params.as_ref(),
        c.metrics.as_ref(),
        c.objective.as_ref(),
        c.cost,
        c.infeasible.as_ref(),
        robot,
    )
}

fn rerank_from_proto(
    p: &v1::PhysicsRerank,
    robot: &RobotGeometry,
) -> Result<MultiFidelityResult, ConvertError> {
    let candidates = p
        .candidates
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let f = format!("physics_rerank.candidates[{k}]");
            Ok(RerankedCandidate {
                kinematic_rank: c.kinematic_rank as usize,
                physics_rank: c.physics_rank as usize,
                kinematic: candidate_from(&path(&f, "kinematic"), c.kinematic.as_ref(), robot)?,
                physics: candidate_from(&path(&f, "physics"), c.physics.as_ref(), robot)?,
            })
        })
        .collect::<Result<Vec<_>, ConvertError>>()?;
    let winner = p.winner.map(|w| w as usize);
    if winner.is_some_and(|w| w >= candidates.len()) {
        return Err(ConvertError::invalid("physics_rerank.winner", "is not a candidate's index"));
    }
    Ok(MultiFidelityResult {
        candidates,
        winner,
        spearman_rho: p.spearman_rho,
        physics_feasible: p.physics_feasible as usize,
    })
}

/// A response as the optimizer's result (for clients that report it like an in-process run);
/// `robot` is the request's.
pub fn gait_result_from_proto(
    resp: &v1::TuneGaitResponse,
    robot: &RobotGeometry,
) -> Result<GaitTuningResult, ConvertError> {
    let run = resp.run.as_ref().ok_or_else(|| ConvertError::missing("run"))?;
    let objective = resp.objective.as_ref();
    let best = evaluation(
        "",
        resp.params.as_ref(),
        resp.metrics.as_ref(),
        objective,
        objective.map_or(f64::NAN, |o| o.total),
        None,
        robot,
    )?;
    let paper_best = evaluation(
        "baseline",
        resp.baseline.as_ref(),
        resp.baseline_metrics.as_ref(),
        resp.baseline_objective.as_ref(),
        resp.baseline_cost,
        resp.baseline_infeasible.as_ref(),
        robot,
    )
    .map_err(|e| match e {
        // The baseline's parts are named `baseline`, `baseline_metrics`, `baseline_objective`.
        ConvertError::Missing { field } => ConvertError::missing(field.replace("baseline.", "baseline_")),
        other => other,
    })?;
    let per_gait = resp
        .per_gait
        .iter()
        .enumerate()
        .map(|(k, g)| {
            let f = format!("per_gait[{k}]");
            let gait = match v1::GaitType::try_from(g.r#type) {
                Ok(v1::GaitType::Trot) => GaitType::Type1,
                Ok(v1::GaitType::ShoulderStep) => GaitType::Type2,
                _ => return Err(ConvertError::invalid(path(&f, "type"), "unknown gait type")),
            };
            let best =
                g.best.as_ref().map(|c| candidate_from(&path(&f, "best"), Some(c), robot)).transpose()?;
            Ok(GaitTypeResult {
                gait,
                best,
                active_bounds: active_bounds_from(&g.active_bounds),
                evaluations: g.evaluations as usize,
                infeasible_evaluations: g.infeasible_evaluations as usize,
                status: status_from(&path(&f, "termination"), g.termination)?,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(GaitTuningResult {
        best: Some(best),
        per_gait,
        paper_best,
        paper_best_in_bounds: resp.baseline_in_bounds,
        evaluations: run.evaluations as usize,
        status: status_from("run.termination", run.termination)?,
        seed: run.seed,
        multi_fidelity: resp.physics_rerank.as_ref().map(|p| rerank_from_proto(p, robot)).transpose()?,
    })
}

/// A verified servo schedule on the wire.
pub fn servo_schedule_to_proto(s: &ServoSchedule) -> v1::ServoSchedule {
    v1::ServoSchedule {
        command_period_s: s.command_period_s,
        tracks: s
            .tracks
            .iter()
            .map(|t| v1::ServoTrack {
                id: u32::from(t.id),
                joint: t.joint.clone(),
                model: t.model.clone(),
                times_s: t.times.clone(),
                goal_rad: t.goal_rad.clone(),
                goal_ticks: t.goal_ticks.clone(),
                profile_velocity_rad_s: t.profile_velocity_rad_s,
                min_rad: t.min_rad,
                max_rad: t.max_rad,
                max_speed_rad_s: t.max_speed_rad_s,
                predicted_torque_nm: t.predicted_torque_nm.clone(),
                stall_torque_nm: t.stall_torque_nm,
            })
            .collect(),
        meta: Some(schedule_meta_to_proto(&s.meta)),
    }
}

fn schedule_meta_to_proto(m: &ScheduleMeta) -> v1::ScheduleMeta {
    v1::ScheduleMeta {
        parameters: m.parameters.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        predicted_metrics: m.predicted_metrics.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        seed: m.seed,
        software_version: m.software_version.clone(),
    }
}

/// A servo schedule from the wire (for clients; verify it before use).
pub fn servo_schedule_from_proto(s: &v1::ServoSchedule) -> Result<ServoSchedule, ConvertError> {
    let tracks = s
        .tracks
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let id = u8::try_from(t.id).map_err(|_| {
                ConvertError::invalid(format!("tracks[{k}].id"), format!("bus id {} is above 255", t.id))
            })?;
            Ok(ServoTrack {
                id,
                joint: t.joint.clone(),
                model: t.model.clone(),
                times: t.times_s.clone(),
                goal_rad: t.goal_rad.clone(),
                goal_ticks: t.goal_ticks.clone(),
                profile_velocity_rad_s: t.profile_velocity_rad_s,
                min_rad: t.min_rad,
                max_rad: t.max_rad,
                max_speed_rad_s: t.max_speed_rad_s,
                predicted_torque_nm: t.predicted_torque_nm.clone(),
                stall_torque_nm: t.stall_torque_nm,
            })
        })
        .collect::<Result<Vec<_>, ConvertError>>()?;
    let meta = s.meta.as_ref().map_or_else(ScheduleMeta::default, |m| ScheduleMeta {
        parameters: m.parameters.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        predicted_metrics: m.predicted_metrics.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        seed: m.seed,
        software_version: m.software_version.clone(),
    });
    Ok(ServoSchedule { command_period_s: s.command_period_s, tracks, meta })
}

/// A gait-tuner progress report on the wire; `offset` is added to its evaluations (a later
/// stage continues the count of an earlier one).
pub fn gait_progress(p: &Progress, offset: usize, budget: usize, elapsed: Duration) -> v1::Progress {
    v1::Progress {
        evaluations_done: (offset + p.evaluations) as u64,
        evaluations_budget: budget as u64,
        best_objective: p.best_objective,
        // The contract names stages "gait" and "formation"; the gait tuner's phases (the paper's
        // set, each gait type's search) are all the gait stage.
        stage: if p.phase == Phase::MissionFormation { "formation" } else { "gait" }.to_owned(),
        elapsed_s: elapsed.as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use swarmgear_model::gait::GaitParams;
    use swarmgear_model::leg::Joint;
    use swarmgear_model::walker::ServoId;
    use swarmgear_optimizer::gait_tuning::{Bound, TrialMetrics};

    use super::*;

    fn request() -> GaitTuningRequest {
        let mut r =
            GaitTuningRequest { gaits: vec![GaitType::Type2], seed: 11, ..GaitTuningRequest::default() };
        r.bounds.beta_init_rad = Bound::new(0.6, 0.9);
        r.base_type2.type2.dwell_s = 0.2;
        r
    }

    #[test]
    fn results_round_trip_exactly() {
        let r = request();
        let metrics = TrialMetrics {
            mean_crosstrack_m: 0.004,
            max_crosstrack_m: 0.01,
            worst_crosstrack_m: 0.012,
            yaw_std_rad: 0.002,
            time_per_metre_s: 30.0,
            mean_step_length_m: 0.18,
            end_deviation_m: 0.003,
            distance_m: 0.9,
            max_foot_slip_m: 0.001,
            max_torque_ratio: 0.5,
            max_torque_servo: Some(ServoId { leg: 1, joint: Joint::Gamma }),
            trials: 2,
        };
        let eval = |beta: f64| {
            let params = GaitParams { beta_init_rad: beta, ..r.base_type2 };
            let terms = ObjectiveTerms {
                mean_crosstrack: 0.2,
                max_crosstrack: 0.2,
                yaw_std: 0.04,
                time_per_metre: 1.5,
                total: 1.94,
            };
            GaitEvaluation { params, terms, metrics, infeasible: None, cost: terms.total }
        };
        let best = eval(0.7);
        let mut paper = eval(45f64.to_radians());
        paper.infeasible = Some(Infeasibility::Torque {
            ratio: 0.9,
            margin: 0.8,
            servo: ServoId { leg: 0, joint: Joint::Beta },
        });
        paper.cost = 1e6 + 0.1;
        let result = GaitTuningResult {
            best: Some(best.clone()),
            per_gait: vec![GaitTypeResult {
                gait: GaitType::Type2,
                best: Some(best),
                active_bounds: ActiveBounds {
                    at_min: vec!["beta_init_rad".into()],
                    at_max: vec!["command_period_s".into()],
                },
                evaluations: 12,
                infeasible_evaluations: 3,
                status: RunStatus::BudgetExhausted,
            }],
            paper_best: paper,
            paper_best_in_bounds: false,
            evaluations: 13,
            status: RunStatus::BudgetExhausted,
            seed: 11,
            multi_fidelity: None,
        };
        // With a physics re-ranking: two candidates, the second infeasible in physics.
        let mut fallen = eval(0.8);
        fallen.infeasible = Some(Infeasibility::Walk { reason: "the robot tips over".into() });
        fallen.cost = 1e6 + 1.0;
        let reranked = GaitTuningResult {
            multi_fidelity: Some(MultiFidelityResult {
                candidates: vec![
                    RerankedCandidate {
                        kinematic_rank: 1,
                        physics_rank: 1,
                        kinematic: eval(0.7),
                        physics: eval(0.71),
                    },
                    RerankedCandidate {
                        kinematic_rank: 2,
                        physics_rank: 2,
                        kinematic: eval(0.8),
                        physics: fallen,
                    },
                ],
                winner: Some(0),
                spearman_rho: None,
                physics_feasible: 1,
            }),
            ..result.clone()
        };
        let schedule0 =
            ServoSchedule { command_period_s: 0.025, tracks: Vec::new(), meta: ScheduleMeta::default() };
        let wire = gait_response(&r, &reranked, &schedule0, Duration::from_millis(5)).expect("has a best");
        assert_eq!(gait_result_from_proto(&wire, &r.walker.robot).expect("converts"), reranked);
        let mut bad = wire.clone();
        bad.physics_rerank.as_mut().expect("re-ranked").winner = Some(2);
        assert_eq!(
            gait_result_from_proto(&bad, &r.walker.robot).expect_err("no such candidate").field(),
            "physics_rerank.winner"
        );
        let schedule =
            ServoSchedule { command_period_s: 0.025, tracks: Vec::new(), meta: ScheduleMeta::default() };
        let wire = gait_response(&r, &result, &schedule, Duration::from_millis(5)).expect("has a best");
        assert_eq!(wire.active_bounds[0].value, 0.6);
        assert_eq!(gait_result_from_proto(&wire, &r.walker.robot).expect("converts"), result);
        let back = servo_schedule_from_proto(wire.schedule.as_ref().expect("schedule")).expect("converts");
        assert_eq!(back, schedule);
    }
}
