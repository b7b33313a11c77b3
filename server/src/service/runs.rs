//! The blocking work behind the handlers: swarm simulations and formation tunings on the domain
//! crates, with the call's cancellation token bridged into the optimizer's and progress reported
//! through a callback. Runs on the blocking pool, never on the async runtime.

use std::time::Instant;

use swarmgear_model::Vec3;
use swarmgear_model::command_filter::{CommandFilter, FilterContext, FilterError, PassThrough};
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{
    Controller, CoupledScheme, MetricsOptions, SwarmConfig, SwarmError, SwarmRun, simulate,
};
use swarmgear_optimizer::error::OptimizerError;
use swarmgear_optimizer::formation::{
    ControllerFamily, FilterFactory, FormationRequest, TunedParams, tune_formation,
};
use swarmgear_optimizer::placement::{SafetyFilter, SafetyFilterSettings};
use swarmgear_optimizer::run_control::{CancelToken, Progress, RunControl, RunStatus};
use swarmgear_optimizer::schedule::ScheduleMeta;
use swarmgear_optimizer::schedule::build::drone_schedule_from_run;
use swarmgear_proto::convert::{self, FormationCall, SwarmScenario};
use swarmgear_proto::v1;
use tokio_util::sync::CancellationToken;
use tonic::Status;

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
/// constraint set; anything else the scenario's fault (INVALID_ARGUMENT on `field`).
pub fn swarm_status(field: &str, e: &SwarmError) -> Status {
    match e {
        SwarmError::Filter(FilterError::Infeasible { t, constraint_set }) => Status::failed_precondition(
            format!("the safety filter is infeasible at t = {t:.3} s (constraint set: {constraint_set})"),
        ),
        other => crate::service::invalid(field, &other.to_string()),
    }
}

/// Simulates one swarm scenario; the response for `Simulate`.
pub fn simulate_swarm(
    s: &SwarmScenario,
    include_trace: bool,
    seed: u64,
) -> Result<v1::SimulateResponse, Status> {
    let started = Instant::now();
    let mut filter = new_filter(s.safety_filter.as_ref());
    let run = simulate(&s.config, filter.as_mut()).map_err(|e| swarm_status("swarm", &e))?;
    let result = v1::SwarmSimulationResult {
        metrics: Some(convert::formation_metrics(&run.metrics)),
        trace: include_trace.then(|| convert::swarm_trace(&run)),
    };
    Ok(v1::SimulateResponse {
        result: Some(v1::simulate_response::Result::Swarm(result)),
        run: Some(convert::run_info(1, RunStatus::Converged, seed, started.elapsed())),
    })
}

/// The swarm configuration a formation request's tuned link flies.
pub fn tuned_config(request: &FormationRequest, params: &ImpedanceParams) -> Result<SwarmConfig, Status> {
    let ControllerFamily::Impedance { topology, .. } = &request.controller else {
        return Err(Status::internal("only impedance formations are tuned by this server"));
    };
    Ok(SwarmConfig {
        leader: request.leader.clone(),
        offsets: request.offsets.clone(),
        frame: request.frame,
        controller: Controller::Impedance { params: *params, topology: topology.clone() },
        drone: request.drone,
        dt: request.dt,
        seed: request.seed,
        scheme: CoupledScheme::Auto,
        metrics: MetricsOptions::default(),
    })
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
        OptimizerError::NoFeasibleEvaluation { .. } => Status::failed_precondition(e.to_string()),
        OptimizerError::Solver { .. } => Status::internal(e.to_string()),
    }
}

/// Tunes a formation and builds its verified drone schedule. `token` is the call's; its
/// cancellation reaches the optimizer at the next evaluation. `on_progress` sees every report.
pub fn tune_formation_job(
    call: &FormationCall,
    token: &CancellationToken,
    on_progress: &(dyn Fn(&Progress) + Sync),
) -> Result<v1::TuneFormationResponse, Status> {
    let started = Instant::now();
    check_filter("swarm.safety_filter", call.safety_filter.as_ref())?;
    let cancel = CancelToken::new();
    let sink = |p: &Progress| {
        if token.is_cancelled() {
            cancel.cancel();
        }
        on_progress(p);
    };
    if token.is_cancelled() {
        cancel.cancel();
    }
    let settings = call.safety_filter.clone();
    let factory = move || new_filter(settings.as_ref());
    let factory_ref: Option<&FilterFactory> =
        if call.safety_filter.is_some() { Some(&factory) } else { None };
    let control = RunControl { cancel: Some(&cancel), progress: Some(&sink) };
    let result = tune_formation(&call.request, factory_ref, control).map_err(|e| optimizer_status(&e))?;
    if result.status == RunStatus::Cancelled || token.is_cancelled() {
        return Err(Status::cancelled("the tuning was cancelled"));
    }
    let TunedParams::Impedance(report) = result.best.params else {
        return Err(Status::internal("the impedance tuning returned APF gains"));
    };
    let params = ImpedanceParams { m: report.m, d: report.d, k: report.k, kv: report.kv };
    let config = tuned_config(&call.request, &params)?;
    let mut filter = new_filter(call.safety_filter.as_ref());
    let run: SwarmRun = simulate(&config, filter.as_mut()).map_err(|e| swarm_status("swarm", &e))?;
    let meta = ScheduleMeta {
        parameters: [
            ("mass_kg", report.m),
            ("damping_n_s_m", report.d),
            ("stiffness_n_m", report.k),
            ("velocity_gain_n_s_m", report.kv),
            ("omega_n_rad_s", report.omega_n),
            ("zeta", report.zeta),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect(),
        seed: call.request.seed,
        ..ScheduleMeta::default()
    };
    let schedule =
        drone_schedule_from_run(&run, &call.system_ids, meta, &call.schedule_limits).map_err(|e| {
            Status::failed_precondition(format!(
                "the tuned formation's drone schedule fails verification: {e}"
            ))
        })?;
    Ok(convert::formation_response(&call.request, &result, &schedule, started.elapsed()))
}
