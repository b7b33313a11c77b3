//! The blocking work behind the walking leader's calls: one walk for `Simulate`, gait tuning and
//! mission tuning on the domain crates, with the call's cancel flag checked by the optimizer
//! through its `RunControl` (before every evaluation) and progress reported as monotone wire
//! events. Runs on the blocking pool, never on the async runtime.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::gait::{GaitError, GaitParams};
use swarmgear_model::swarm::{SwarmConfig, simulate};
use swarmgear_model::walker::{WalkError, WalkResult, WalkerConfig, simulate_walk};
use swarmgear_optimizer::formation::{FormationRequest, FormationResult};
use swarmgear_optimizer::gait_tuning::{GaitTuningResult, WalkerFidelity, tune_gait};
use swarmgear_optimizer::mission::{
    FormationChoice, FormationStage, MissionError, TunedFormation, tune_mission,
};
use swarmgear_optimizer::run_control::{Phase, Progress, ProgressSink, RunControl, RunStatus};
use swarmgear_optimizer::schedule::build::{drone_schedule_from_run, servo_schedule_from_walk};
use swarmgear_optimizer::schedule::{ScheduleMeta, ServoLimits, ServoSchedule};
use swarmgear_physics::PhysicsError;
use swarmgear_proto::convert::{self, GaitCall, MissionCall};
use swarmgear_proto::v1;
use tokio_util::sync::CancellationToken;
use tonic::Status;

use crate::jobs::JobCancel;
use crate::service::invalid;

/// A progress callback on the wire (the stream variants send it; unary calls drop it).
pub type ProgressFn<'a> = &'a (dyn Fn(v1::Progress) + Sync);

/// The call's progress sink as the tuner's. The tuner's meter serialises its reports; a later
/// stage (the mission's formation, whose count starts again) continues the gait's count, and
/// only reports that advance the count are passed on, so the events are monotone.
struct CallProgress<'a> {
    started: Instant,
    budget: usize,
    gait_evaluations: AtomicUsize,
    last_sent: Mutex<usize>,
    sink: ProgressFn<'a>,
}

impl<'a> CallProgress<'a> {
    fn new(budget: usize, sink: ProgressFn<'a>) -> Self {
        Self {
            started: Instant::now(),
            budget,
            gait_evaluations: AtomicUsize::new(0),
            last_sent: Mutex::new(0),
            sink,
        }
    }
}

impl ProgressSink for CallProgress<'_> {
    fn report(&self, p: &Progress) {
        let offset = if p.phase == Phase::MissionFormation {
            self.gait_evaluations.load(Ordering::Relaxed)
        } else {
            self.gait_evaluations.fetch_max(p.evaluations, Ordering::Relaxed);
            0
        };
        let done = offset + p.evaluations;
        // A poisoned lock only means another report panicked; the count is still usable.
        let mut last = self.last_sent.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if done > *last {
            *last = done;
            (self.sink)(convert::gait_progress(p, offset, self.budget, self.started.elapsed()));
        }
    }
}

/// A walk failure: a bad walker or gait is the request's fault (named at `field`); a walk that
/// falls over or loses support is infeasible.
fn walk_status(walker_field: &str, gait_field: &str, e: &WalkError) -> Status {
    match e {
        WalkError::LostSupport { .. } | WalkError::TipsOver { .. } => {
            Status::failed_precondition(format!("the walk is infeasible: {e}"))
        }
        WalkError::Gait(g) => gait_status(gait_field, g),
        WalkError::Config { .. } | WalkError::Servo(_) | WalkError::Leg(_) => {
            invalid(walker_field, &e.to_string())
        }
    }
}

/// A gait the model refuses, on the gait field it is about.
fn gait_status(field: &str, e: &GaitError) -> Status {
    let sub = match e {
        GaitError::NonFinite { field, .. } | GaitError::OutOfRange { field, .. } => Some(*field),
        GaitError::ServoTooFast { .. } => Some("servo_speed_rad_s"),
        // Reach and joint limits depend on the whole gait and robot: the gait is named.
        _ => None,
    };
    let name = match sub {
        Some(f) => format!("{field}.{}", f.rsplit('.').next().unwrap_or(f)),
        None => field.to_owned(),
    };
    invalid(&name, &e.to_string())
}

/// One walk with the request's seed on the setting's walker; the response for `Simulate`.
pub fn simulate_walk_job(
    setting: &convert::WalkSetting,
    gait: &GaitParams,
    include_trace: bool,
    seed: u64,
) -> Result<v1::SimulateResponse, Status> {
    let started = Instant::now();
    let walker = &setting.walker;
    gait.validate(&walker.robot, &walker.servos).map_err(|e| gait_status("walk.gait", &e))?;
    let walk = match setting.fidelity {
        WalkerFidelity::Kinematic => simulate_walk(&walker.with_seed(seed), gait)
            .map_err(|e| walk_status("walk.walk.robot", "walk.gait", &e))?,
        WalkerFidelity::Physics => {
            swarmgear_physics::simulate_walk(&walker.with_seed(seed), &setting.physics, gait)
                .map_err(|e| physics_status("walk.walk", "walk.gait", &e))?
                .to_walk_result()
        }
    };
    let result = v1::WalkSimulationResult {
        metrics: Some(convert::walk_metrics_to_proto(&walk.metrics, &walk.foot_slip_m)),
        trace: include_trace.then(|| convert::walk_trace(&walk, &walker.robot)),
    };
    Ok(v1::SimulateResponse {
        result: Some(v1::simulate_response::Result::Walk(result)),
        run: Some(convert::run_info(1, RunStatus::Converged, seed, started.elapsed())),
    })
}

/// A physics walk that failed: a fall is the walk's outcome (FAILED_PRECONDITION), anything else
/// names the field it is about (under `walk_field`, the walk scenario, and `gait_field`).
fn physics_status(walk_field: &str, gait_field: &str, e: &PhysicsError) -> Status {
    match e {
        PhysicsError::TipsOver { .. } => Status::failed_precondition(format!("the walk is infeasible: {e}")),
        PhysicsError::Walk(w) => walk_status(&format!("{walk_field}.robot"), gait_field, w),
        PhysicsError::Gait(g) => gait_status(gait_field, g),
        PhysicsError::Config { field, .. } => {
            invalid(&format!("{walk_field}.physics.{field}"), &e.to_string())
        }
        PhysicsError::Leg(_) | PhysicsError::Servo(_) => {
            invalid(&format!("{walk_field}.robot"), &e.to_string())
        }
    }
}

/// Why no gait was returned: the rejections per gait type and the baseline's reason.
fn infeasible_gait(r: &GaitTuningResult) -> Status {
    let per: Vec<String> = r
        .per_gait
        .iter()
        .map(|g| {
            format!("{:?}: {} of {} evaluations rejected", g.gait, g.infeasible_evaluations, g.evaluations)
        })
        .collect();
    let baseline =
        r.paper_best.infeasible.as_ref().map_or_else(String::new, |i| format!("; the paper's best: {i:?}"));
    Status::failed_precondition(format!(
        "no feasible gait: every candidate broke the reach, joint, torque or walk limits ({}){baseline}",
        per.join(", ")
    ))
}

/// The walk of a tuned gait and its verified servo schedule.
fn servo_schedule(
    walker: &WalkerConfig,
    gait: &GaitParams,
    seed: u64,
    limits: &ServoLimits,
) -> Result<(WalkResult, ServoSchedule), Status> {
    let walk = simulate_walk(&walker.with_seed(seed), gait)
        .map_err(|e| Status::failed_precondition(format!("the tuned gait cannot be walked: {e}")))?;
    let meta = ScheduleMeta { seed, ..ScheduleMeta::default() };
    let schedule =
        servo_schedule_from_walk(&walk, &walker.robot, &walker.servos, meta, limits).map_err(|e| {
            Status::failed_precondition(format!("the tuned gait's servo schedule fails verification: {e}"))
        })?;
    Ok((walk, schedule))
}

fn cancelled(token: &CancellationToken, status: RunStatus) -> Result<(), Status> {
    if status == RunStatus::Cancelled || token.is_cancelled() {
        Err(Status::cancelled("the tuning was cancelled"))
    } else {
        Ok(())
    }
}

/// Tunes a gait and builds its verified servo schedule. The tuner checks the call's `cancel`
/// flag before every evaluation. `on_progress` sees monotone progress events.
pub fn tune_gait_job(
    call: &GaitCall,
    cancel: &JobCancel,
    on_progress: ProgressFn<'_>,
) -> Result<v1::TuneGaitResponse, Status> {
    let started = Instant::now();
    let r = &call.request;
    let budget = r.budget.max_evaluations * r.gaits.len() + 1;
    let progress = CallProgress::new(budget, on_progress);
    let control = RunControl { cancel: Some(&cancel.flag), progress: Some(&progress), journal: None };
    let result = tune_gait(r, control).map_err(|e| invalid("tuning", &e.to_string()))?;
    cancelled(&cancel.token, result.status)?;
    let Some(best) = &result.best else { return Err(infeasible_gait(&result)) };
    let (_, schedule) = servo_schedule(&r.walker, &best.params, r.seed, &call.schedule_limits)?;
    convert::gait_response(r, &result, &schedule, started.elapsed())
        .ok_or_else(|| Status::internal("the gait tuning lost its best candidate"))
}

/// The formation stage of a mission: the optimizer's `TunedFormation`, keeping the formation
/// tuner's full result for the response.
struct RecordingStage<'a> {
    stage: &'a TunedFormation,
    record: Mutex<Option<(FormationRequest, FormationResult)>>,
}

impl FormationStage for RecordingStage<'_> {
    fn choose(
        &self,
        scenario: &SwarmConfig,
        control: RunControl<'_>,
    ) -> Result<FormationChoice, MissionError> {
        let (request, result) = self.stage.tune(scenario, control)?;
        let choice = self.stage.choice(&result)?;
        *self.record.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some((request, result));
        Ok(choice)
    }
}

fn mission_status(e: &MissionError) -> Status {
    match e {
        MissionError::NoFeasibleGait { .. } => Status::failed_precondition(e.to_string()),
        MissionError::Gait(g) => invalid("gait", &g.to_string()),
        MissionError::InvalidSetting { field, .. } => invalid(field, &e.to_string()),
        MissionError::Walk(w) => walk_status("walk.robot", "gait", w),
        MissionError::Physics(p) => physics_status("walk", "gait", p),
        MissionError::Swarm(s) => crate::service::runs::swarm_status("swarm", s),
        MissionError::Trajectory(_) | MissionError::Formation(_) => {
            Status::failed_precondition(e.to_string())
        }
    }
}

/// Tunes a mission: the gait, then the formation on the tuned gait's walk; returns both
/// verified schedules and the walking swarm's figures.
pub fn tune_mission_job(
    call: &MissionCall,
    cancel: &JobCancel,
    on_progress: ProgressFn<'_>,
) -> Result<v1::TuneMissionResponse, Status> {
    let token = &cancel.token;
    let started = Instant::now();
    let r = &call.request;
    let g = &r.gait;
    let budget = g.budget.max_evaluations * g.gaits.len() + 1 + call.formation.budget.max_evaluations;
    let progress = CallProgress::new(budget, on_progress);
    let control = RunControl { cancel: Some(&cancel.flag), progress: Some(&progress), journal: None };
    let stage = RecordingStage { stage: &call.formation, record: Mutex::new(None) };
    let result = tune_mission(r, &stage, control);
    if token.is_cancelled() {
        return Err(Status::cancelled("the tuning was cancelled"));
    }
    let result = result.map_err(|e| mission_status(&e))?;
    cancelled(token, result.gait.status)?;
    let (_, servos) = servo_schedule(&g.walker, &result.tuned.gait, r.seed, &call.servo_limits)?;
    let gait = convert::gait_response(g, &result.gait, &servos, started.elapsed())
        .ok_or_else(|| Status::internal("the mission's gait stage lost its best candidate"))?;
    let record = stage.record.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take();
    let Some((formation_request, formation_result)) = record else {
        return Err(Status::internal("the mission's formation stage left no result"));
    };
    if formation_result.status == RunStatus::Cancelled {
        return Err(Status::cancelled("the tuning was cancelled"));
    }
    let run = simulate(&result.tuned.scenario, &mut PassThrough)
        .map_err(|e| crate::service::runs::swarm_status("swarm", &e))?;
    let p = &result.formation.params;
    let meta = ScheduleMeta {
        parameters: [
            ("mass_kg", p.m),
            ("damping_n_s_m", p.d),
            ("stiffness_n_m", p.k),
            ("velocity_gain_n_s_m", p.kv),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect(),
        seed: r.seed,
        ..ScheduleMeta::default()
    };
    let drones = drone_schedule_from_run(&run, &call.system_ids, meta, &call.drone_limits).map_err(|e| {
        Status::failed_precondition(format!("the tuned formation's drone schedule fails verification: {e}"))
    })?;
    let elapsed = started.elapsed();
    let formation =
        convert::formation_response(&formation_request, &formation_result, &drones, None, elapsed);
    let evaluations = result.gait.evaluations + result.formation.evaluations;
    let status = match result.gait.status {
        RunStatus::Converged if formation_result.status == RunStatus::Converged => RunStatus::Converged,
        _ => RunStatus::BudgetExhausted,
    };
    Ok(v1::TuneMissionResponse {
        gait: Some(gait),
        formation: Some(formation),
        metrics: Some(convert::mission_metrics(&result.tuned.figures)),
        run: Some(convert::run_info(evaluations as u64, status, r.seed, elapsed)),
        formation_source: result.formation.source.clone(),
        paper_gait_metrics: Some(convert::mission_metrics(&result.paper_gait.figures)),
        walk_metrics: Some(convert::walk_metrics_to_proto(&result.tuned.walk, &[])),
    })
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use tonic::Code;
    use tonic_types::StatusExt;

    use super::*;

    fn field(status: &Status) -> String {
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        status.get_details_bad_request().expect("BadRequest").field_violations[0].field.clone()
    }

    #[test]
    fn progress_is_monotone_and_the_formation_continues_the_count() {
        let seen = Mutex::new(Vec::new());
        let sink = |p: v1::Progress| seen.lock().expect("lock").push((p.evaluations_done, p.stage));
        let progress = CallProgress::new(30, &sink);
        let report = |evaluations, phase| {
            progress.report(&Progress { evaluations, best_objective: 1.0, phase });
        };
        let gait = Phase::Gait { gait: swarmgear_model::gait::GaitType::Type2 };
        report(2, gait);
        report(1, gait); // late report from another worker: dropped
        report(5, gait);
        report(1, Phase::MissionFormation);
        report(3, Phase::MissionFormation);
        let seen = seen.lock().expect("lock").clone();
        let counts: Vec<u64> = seen.iter().map(|(n, _)| *n).collect();
        assert_eq!(counts, [2, 5, 6, 8]);
        assert_eq!(seen[0].1, "gait");
        assert_eq!(seen[3].1, "formation");
    }

    fn kinematic(walker: WalkerConfig) -> convert::WalkSetting {
        convert::WalkSetting {
            walker,
            distance_m: 1.0,
            trials: None,
            fidelity: WalkerFidelity::Kinematic,
            physics: swarmgear_physics::PhysicsParams::default(),
        }
    }

    #[test]
    fn model_gait_errors_name_the_gait_field() {
        let walker = kinematic(WalkerConfig::default());
        let mut g = GaitParams::paper_type2();
        g.servo_speed_rad_s = 100.0;
        let e = simulate_walk_job(&walker, &g, false, 0).expect_err("too fast");
        assert_eq!(field(&e), "walk.gait.servo_speed_rad_s");
        let mut g = GaitParams::paper_type1();
        g.type1.stance_start_fraction = 1.0;
        g.type1.spiral_compression = 0.05;
        let e = simulate_walk_job(&walker, &g, false, 0).expect_err("unreachable");
        assert_eq!(field(&e), "walk.gait");
        let e = walk_status("w", "g", &WalkError::TipsOver { t_s: 1.0, com_offset_m: 0.1 });
        assert_eq!(e.code(), Code::FailedPrecondition);
    }

    #[test]
    fn a_physics_walk_is_simulated_and_a_fall_is_its_outcome() {
        let mut setting = kinematic(WalkerConfig::ideal());
        setting.fidelity = WalkerFidelity::Physics;
        let gait = GaitParams { steps: 1, ..GaitParams::paper_type2() };
        let reply = simulate_walk_job(&setting, &gait, true, 0).expect("walks");
        let Some(v1::simulate_response::Result::Walk(walk)) = reply.result else { panic!("a walk") };
        // The same walk as the physics crate's (deterministic, no seed).
        let direct =
            swarmgear_physics::simulate_walk(&setting.walker, &setting.physics, &gait).expect("walks");
        let m = walk.metrics.expect("metrics");
        assert_eq!(m.mean_crosstrack_m, direct.metrics.walk.mean_crosstrack_m);
        assert!(m.mean_crosstrack_m > 0.0, "a physics walk drifts");
        // AX-12A servos cannot carry the robot at 90 °/s: it falls, and the call says so.
        let ax = swarmgear_model::servo::ServoSpec::ax12();
        setting.walker.servos = swarmgear_model::servo::JointServos { alpha: ax, beta: ax, gamma: ax };
        let fast =
            GaitParams { steps: 2, servo_speed_rad_s: 90f64.to_radians(), ..GaitParams::paper_type2() };
        let e = simulate_walk_job(&setting, &fast, false, 0).expect_err("falls");
        assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
        assert!(e.message().contains("tips over"), "{}", e.message());
    }
}
