//! The blocking work behind the handlers: swarm simulations and formation tunings (one tuning from
//! seeded or given starts, or a sweep over topologies and controllers, with the request's baseline
//! evaluated beside it) on the domain crates, with the call's cancellation token bridged into the
//! optimizer's and progress reported through a callback. Runs on the blocking pool, never on the
//! async runtime.

use std::time::Instant;

use swarmgear_model::Vec3;
use swarmgear_model::command_filter::{CommandFilter, FilterContext, FilterError, PassThrough};
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, Simulator, SwarmConfig, SwarmError, SwarmRun, simulate};
use swarmgear_optimizer::error::OptimizerError;
use swarmgear_optimizer::formation::{
    CandidateParams, ControllerFamily, Evaluated, FilterFactory, FormationRequest, FormationResult,
    TunedParams, evaluate_params, tune_formation, tune_formation_from,
};
use swarmgear_optimizer::placement::{SafetyFilter, SafetyFilterSettings};
use swarmgear_optimizer::run_control::{CancelToken, Journal, Progress, RunControl, RunStatus};
use swarmgear_optimizer::schedule::ScheduleMeta;
use swarmgear_optimizer::schedule::build::drone_schedule_from_run;
use swarmgear_optimizer::sweep::{SweepResult, sweep, tune_candidate};
use swarmgear_proto::convert::{self, FormationCall, SwarmScenario};
use swarmgear_proto::v1;
use tonic::Status;

use crate::jobs::JobCancel;

/// A filter whose construction failed: every step reports why, so the run fails loudly instead
/// of silently running unfiltered.
struct BrokenFilter(String);

impl CommandFilter for BrokenFilter {
    fn filter(&mut self, ctx: &FilterContext<'_>, _: &mut [Vec3]) -> Result<(), FilterError> {
        Err(FilterError::Solver { t: ctx.t, reason: self.0.clone() })
    }
}

/// A fresh command filter for one run.
fn new_filter(settings: Option<&SafetyFilterSettings>) -> Box<dyn CommandFilter> {
    match settings {
        None => Box::new(PassThrough),
        Some(s) => match SafetyFilter::new(s.clone()) {
            Ok(f) => Box::new(f),
            Err(e) => Box::new(BrokenFilter(format!("safety filter settings: {e}"))),
        },
    }
}

/// Checks the safety-filter settings once, before any work, so a bad set is a request error.
pub fn check_filter(field: &str, settings: Option<&SafetyFilterSettings>) -> Result<(), Status> {
    match settings.map(|s| SafetyFilter::new(s.clone())) {
        Some(Err(e)) => Err(crate::service::invalid(field, &e.to_string())),
        _ => Ok(()),
    }
}

/// A swarm run failure as a status: an infeasible filter step is FAILED_PRECONDITION with the
/// constraint set; a cancelled run CANCELLED (the runner answers with the cancellation's own
/// status); anything else the scenario's fault (INVALID_ARGUMENT on `field`).
pub fn swarm_status(field: &str, e: &SwarmError) -> Status {
    match e {
        SwarmError::Cancelled { .. } => Status::cancelled("the simulation was cancelled"),
        SwarmError::Filter(FilterError::Infeasible { t, constraint_set }) => Status::failed_precondition(
            format!("the safety filter is infeasible at t = {t:.3} s (constraint set: {constraint_set})"),
        ),
        other => crate::service::invalid(field, &other.to_string()),
    }
}

/// Simulates one swarm scenario; the response for `Simulate`. The run checks `cancel` inside its
/// step loop.
pub fn simulate_swarm(
    s: &SwarmScenario,
    include_trace: bool,
    seed: u64,
    cancel: &CancelToken,
) -> Result<v1::SimulateResponse, Status> {
    let started = Instant::now();
    let mut filter = new_filter(s.safety_filter.as_ref());
    let mut sim = Simulator::new(&s.config).map_err(|e| swarm_status("swarm", &e))?;
    sim.set_cancel(Some(cancel.clone()));
    let (metrics, trace) = if include_trace {
        let run = sim.run(filter.as_mut()).map_err(|e| swarm_status("swarm", &e))?;
        (convert::formation_metrics(&run.metrics), Some(convert::swarm_trace(&run)))
    } else {
        let metrics = sim.run_metrics(filter.as_mut()).map_err(|e| swarm_status("swarm", &e))?;
        (convert::formation_metrics(&metrics), None)
    };
    let result = v1::SwarmSimulationResult { metrics: Some(metrics), trace };
    Ok(v1::SimulateResponse {
        result: Some(v1::simulate_response::Result::Swarm(result)),
        run: Some(convert::run_info(1, RunStatus::Converged, seed, started.elapsed())),
    })
}

/// The swarm configuration a formation request flies with tuned `params` (impedance links over
/// the request's topology, or APF gains).
pub fn tuned_config(request: &FormationRequest, params: &TunedParams) -> Result<SwarmConfig, Status> {
    let controller = match (params, &request.controller) {
        (TunedParams::Impedance(r), ControllerFamily::Impedance { topology, .. }) => Controller::Impedance {
            params: ImpedanceParams { m: r.m, d: r.d, k: r.k, kv: r.kv },
            topology: topology.clone(),
        },
        (TunedParams::Apf(a), ControllerFamily::Apf { .. }) => Controller::Apf(*a),
        _ => return Err(Status::internal("the tuned parameters do not match the request's controller")),
    };
    Ok(request.scenario(controller))
}

/// Maps an optimizer error onto the request's fields.
pub fn optimizer_status(e: &OptimizerError) -> Status {
    match e {
        OptimizerError::InvalidBounds { .. } => crate::service::invalid("tuning.bounds", &e.to_string()),
        OptimizerError::InvalidSetting { .. } | OptimizerError::EmptyBudget { .. } => {
            crate::service::invalid("tuning", &e.to_string())
        }
        OptimizerError::NoCandidates => crate::service::invalid("tuning.sweep", &e.to_string()),
        OptimizerError::Scenario(s) => swarm_status("swarm", s),
        OptimizerError::NoFeasibleEvaluation { .. } | OptimizerError::NoFiniteObjective { .. } => {
            Status::failed_precondition(e.to_string())
        }
        OptimizerError::Solver { .. } => Status::internal(e.to_string()),
    }
}

/// Tunes a formation (or runs the call's sweep), evaluates the call's baseline and builds the
/// verified drone schedule of the best parameters. `token` is the call's; its cancellation
/// reaches the optimizer at the next evaluation. `on_progress` sees every report; `journal`, when
/// given, records every evaluation and answers the ones a resumed study already has.
pub fn tune_formation_job(
    call: &FormationCall,
    job: &JobCancel,
    on_progress: &(dyn Fn(&Progress) + Sync),
    journal: Option<&dyn Journal>,
) -> Result<v1::TuneFormationResponse, Status> {
    let started = Instant::now();
    check_filter("swarm.safety_filter", call.safety_filter.as_ref())?;
    let (token, cancel) = (&job.token, &job.flag);
    let sink = |p: &Progress| on_progress(p);
    let settings = call.safety_filter.clone();
    let factory = move || new_filter(settings.as_ref());
    let factory_ref: Option<&FilterFactory> =
        if call.safety_filter.is_some() { Some(&factory) } else { None };
    let control = RunControl { cancel: Some(cancel), progress: Some(&sink), journal };
    let cancelled = |status: RunStatus| {
        if status == RunStatus::Cancelled || token.is_cancelled() {
            Err(Status::cancelled("the tuning was cancelled"))
        } else {
            Ok(())
        }
    };
    let baseline = || -> Result<Option<Evaluated>, Status> {
        call.baseline
            .map(|p| evaluate_params(&call.request, &CandidateParams::Impedance(p), factory_ref))
            .transpose()
            .map_err(|e| optimizer_status(&e))
    };
    match &call.sweep {
        None => {
            let result = match call.initial {
                Some(x) => tune_formation_from(&call.request, x, factory_ref, control),
                None => tune_formation(&call.request, factory_ref, control),
            }
            .map_err(|e| optimizer_status(&e))?;
            cancelled(result.status)?;
            let schedule = schedule(call, &call.request, &result.best.params)?;
            let baseline = baseline()?;
            Ok(convert::formation_response(
                &call.request,
                &result,
                &schedule,
                baseline.as_ref(),
                started.elapsed(),
            ))
        }
        Some(s) => {
            let result = sweep(s, factory_ref, control).map_err(|e| optimizer_status(&e))?;
            cancelled(result.status)?;
            sweep_response(call, &result, started)
        }
    }
}

/// Tunes candidate `index` of the call's sweep alone (one work unit of a sweep split across
/// replicas): exactly what the whole sweep computes for it.
pub fn tune_sweep_candidate(
    call: &FormationCall,
    index: usize,
    job: &JobCancel,
    journal: Option<&dyn Journal>,
) -> Result<FormationResult, Status> {
    let s = call.sweep.as_ref().ok_or_else(|| Status::internal("a sweep unit of a call without a sweep"))?;
    check_filter("swarm.safety_filter", call.safety_filter.as_ref())?;
    let settings = call.safety_filter.clone();
    let factory = move || new_filter(settings.as_ref());
    let factory_ref: Option<&FilterFactory> =
        if call.safety_filter.is_some() { Some(&factory) } else { None };
    let control = RunControl { cancel: Some(&job.flag), progress: None, journal };
    let result = tune_candidate(s, index, factory_ref, control).map_err(|e| optimizer_status(&e))?;
    if result.status == RunStatus::Cancelled || job.token.is_cancelled() {
        return Err(Status::cancelled("the tuning was cancelled"));
    }
    Ok(result)
}

/// The response of a finished sweep: its ranking, the verified schedule of its best candidate
/// and the call's baseline (`started`: when the sweep began, for the reported wall time).
pub fn sweep_response(
    call: &FormationCall,
    result: &SweepResult,
    started: Instant,
) -> Result<v1::TuneFormationResponse, Status> {
    let settings = call.safety_filter.clone();
    let factory = move || new_filter(settings.as_ref());
    let factory_ref: Option<&FilterFactory> =
        if call.safety_filter.is_some() { Some(&factory) } else { None };
    let best = result.entries.first().ok_or_else(|| Status::internal("the sweep returned no candidate"))?;
    let request = FormationRequest { controller: best.controller.clone(), ..call.request.clone() };
    let schedule = schedule(call, &request, &best.result.best.params)?;
    let baseline = call
        .baseline
        .map(|p| evaluate_params(&call.request, &CandidateParams::Impedance(p), factory_ref))
        .transpose()
        .map_err(|e| optimizer_status(&e))?;
    Ok(convert::sweep_response(&call.request, result, &schedule, baseline.as_ref(), started.elapsed()))
}

/// The verified drone schedule of `request` flown with `params` (the call's filter in the loop).
fn schedule(
    call: &FormationCall,
    request: &FormationRequest,
    params: &TunedParams,
) -> Result<swarmgear_optimizer::schedule::DroneSchedule, Status> {
    let config = tuned_config(request, params)?;
    let mut filter = new_filter(call.safety_filter.as_ref());
    let run: SwarmRun = simulate(&config, filter.as_mut()).map_err(|e| swarm_status("swarm", &e))?;
    let parameters: Vec<(&str, f64)> = match params {
        TunedParams::Impedance(r) => vec![
            ("mass_kg", r.m),
            ("damping_n_s_m", r.d),
            ("stiffness_n_m", r.k),
            ("velocity_gain_n_s_m", r.kv),
            ("omega_n_rad_s", r.omega_n),
            ("zeta", r.zeta),
        ],
        TunedParams::Apf(a) => vec![
            ("attraction_gain_1_s", a.k_att),
            ("repulsion_gain_m3_s", a.k_rep),
            ("repulsion_range_m", a.d0),
            ("v_max_m_s", a.v_max),
        ],
    };
    let meta = ScheduleMeta {
        parameters: parameters.into_iter().map(|(k, v)| (k.to_owned(), v)).collect(),
        seed: request.seed,
        ..ScheduleMeta::default()
    };
    drone_schedule_from_run(&run, &call.system_ids, meta, &call.schedule_limits).map_err(|e| {
        Status::failed_precondition(format!("the tuned formation's drone schedule fails verification: {e}"))
    })
}
