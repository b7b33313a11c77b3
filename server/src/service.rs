//! The `TuningService` implementation: thin handlers that validate the request, take a job slot
//! where the call is a tuning job, convert, run the domain code on the blocking pool (with the
//! call's cancellation wired into the optimizer) and convert back.

mod calibrate;
mod gait;
mod placement;
mod runs;

pub use calibrate::{calibrate_drones_job, calibration_status};
pub use gait::{simulate_walk_job, tune_gait_job, tune_mission_job};
pub use runs::{simulate_swarm, tune_formation_job};

use swarmgear_proto::convert::{self, ConvertError};
use swarmgear_proto::v1::tuning_service_server::TuningService;
use swarmgear_proto::v1::{
    CalibrateDronesRequest, CalibrateDronesResponse, PlanPlacementRequest, PlanPlacementResponse,
    SimulateRequest, SimulateResponse, TuneFormationEvent, TuneFormationRequest, TuneFormationResponse,
    TuneGaitEvent, TuneGaitRequest, TuneGaitResponse, TuneMissionEvent, TuneMissionRequest,
    TuneMissionResponse,
};
use swarmgear_proto::v1::{simulate_request, tune_formation_event, tune_gait_event, tune_mission_event};
use tonic::{Code, Request, Response, Status};
use tonic_types::{ErrorDetails, StatusExt};

use crate::jobs::{JobLimiter, JobStream, run_blocking, run_streaming};
use crate::limits::Limits;
use crate::validate;

/// The service's state: its limits and the tuning-job limiter.
#[derive(Debug, Clone)]
pub struct Tuner {
    limits: Limits,
    jobs: JobLimiter,
}

impl Tuner {
    /// A service enforcing `limits`, running tuning jobs under `jobs`.
    pub fn new(limits: Limits, jobs: JobLimiter) -> Self {
        Self { limits, jobs }
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The job limiter.
    pub fn jobs(&self) -> &JobLimiter {
        &self.jobs
    }
}

/// A bad field as `INVALID_ARGUMENT` with a `google.rpc.BadRequest` naming it.
pub fn invalid(field: &str, description: &str) -> Status {
    let details = ErrorDetails::with_bad_request_violation(field, description);
    Status::with_error_details(
        Code::InvalidArgument,
        format!("invalid request: {field}: {description}"),
        details,
    )
}

/// A conversion error as a status: bad fields are `INVALID_ARGUMENT` with field violations; a
/// well-formed feature this server does not run is `UNIMPLEMENTED`, naming the field.
pub fn convert_status(e: &ConvertError) -> Status {
    match e {
        ConvertError::Unsupported { .. } => Status::unimplemented(e.to_string()),
        _ => invalid(e.field(), &e.description()),
    }
}

#[tonic::async_trait]
impl TuningService for Tuner {
    type TuneFormationStreamStream = JobStream<TuneFormationEvent>;
    type TuneGaitStreamStream = JobStream<TuneGaitEvent>;
    type TuneMissionStreamStream = JobStream<TuneMissionEvent>;

    async fn simulate(
        &self,
        request: Request<SimulateRequest>,
    ) -> Result<Response<SimulateResponse>, Status> {
        validate::simulate(request.get_ref(), &self.limits)?;
        let ctx = self.jobs.context(&request);
        let req = request.into_inner();
        match req.scenario {
            Some(simulate_request::Scenario::Swarm(sim)) => {
                let scenario =
                    convert::swarm_simulation("swarm", &sim, req.seed).map_err(|e| convert_status(&e))?;
                runs::check_filter("swarm.swarm.safety_filter", scenario.safety_filter.as_ref())?;
                let (trace, seed) = (req.include_trace, req.seed);
                let reply = run_blocking(ctx, None, move |_| simulate_swarm(&scenario, trace, seed)).await?;
                Ok(Response::new(reply))
            }
            Some(simulate_request::Scenario::Walk(sim)) => {
                let (walker, gait) =
                    convert::walk_simulation("walk", &sim).map_err(|e| convert_status(&e))?;
                let (trace, seed) = (req.include_trace, req.seed);
                let reply =
                    run_blocking(ctx, None, move |_| simulate_walk_job(&walker, &gait, trace, seed)).await?;
                Ok(Response::new(reply))
            }
            None => Err(invalid("scenario", "is required")),
        }
    }

    async fn tune_formation(
        &self,
        request: Request<TuneFormationRequest>,
    ) -> Result<Response<TuneFormationResponse>, Status> {
        validate::tune_formation(request.get_ref(), &self.limits)?;
        let permit = self.jobs.try_acquire()?;
        let ctx = self.jobs.context(&request);
        let call = convert::formation_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        runs::check_work(&call, self.limits.max_evaluations)?;
        let reply =
            run_blocking(ctx, Some(permit), move |token| tune_formation_job(&call, token, &|_| {})).await?;
        Ok(Response::new(reply))
    }

    async fn tune_formation_stream(
        &self,
        request: Request<TuneFormationRequest>,
    ) -> Result<Response<Self::TuneFormationStreamStream>, Status> {
        validate::tune_formation(request.get_ref(), &self.limits)?;
        let permit = self.jobs.try_acquire()?;
        let ctx = self.jobs.context(&request);
        let call = convert::formation_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        runs::check_work(&call, self.limits.max_evaluations)?;
        // Everything the meter counts: every candidate's search and reference evaluations.
        let budget = runs::evaluation_budget(&call) as usize;
        let stream = run_streaming(ctx, Some(permit), move |token, sink| {
            let started = std::time::Instant::now();
            let on_progress = |p: &swarmgear_optimizer::run_control::Progress| {
                let progress = convert::formation_progress(p, budget, "formation", started.elapsed());
                sink.send(TuneFormationEvent {
                    event: Some(tune_formation_event::Event::Progress(progress)),
                });
            };
            let result = tune_formation_job(&call, token, &on_progress)?;
            Ok(TuneFormationEvent { event: Some(tune_formation_event::Event::Result(result)) })
        });
        Ok(Response::new(stream))
    }

    async fn tune_gait(
        &self,
        request: Request<TuneGaitRequest>,
    ) -> Result<Response<TuneGaitResponse>, Status> {
        validate::tune_gait(request.get_ref(), &self.limits)?;
        let permit = self.jobs.try_acquire()?;
        let ctx = self.jobs.context(&request);
        let call = convert::gait_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let reply =
            run_blocking(ctx, Some(permit), move |token| tune_gait_job(&call, token, &|_| {})).await?;
        Ok(Response::new(reply))
    }

    async fn tune_gait_stream(
        &self,
        request: Request<TuneGaitRequest>,
    ) -> Result<Response<Self::TuneGaitStreamStream>, Status> {
        validate::tune_gait(request.get_ref(), &self.limits)?;
        let permit = self.jobs.try_acquire()?;
        let ctx = self.jobs.context(&request);
        let call = convert::gait_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let stream = run_streaming(ctx, Some(permit), move |token, sink| {
            let on_progress = |p: swarmgear_proto::v1::Progress| {
                sink.send(TuneGaitEvent { event: Some(tune_gait_event::Event::Progress(p)) });
            };
            let result = tune_gait_job(&call, token, &on_progress)?;
            Ok(TuneGaitEvent { event: Some(tune_gait_event::Event::Result(result)) })
        });
        Ok(Response::new(stream))
    }

    async fn tune_mission(
        &self,
        request: Request<TuneMissionRequest>,
    ) -> Result<Response<TuneMissionResponse>, Status> {
        validate::tune_mission(request.get_ref(), &self.limits)?;
        let permit = self.jobs.try_acquire()?;
        let ctx = self.jobs.context(&request);
        let call = convert::mission_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let reply =
            run_blocking(ctx, Some(permit), move |token| tune_mission_job(&call, token, &|_| {})).await?;
        Ok(Response::new(reply))
    }

    async fn tune_mission_stream(
        &self,
        request: Request<TuneMissionRequest>,
    ) -> Result<Response<Self::TuneMissionStreamStream>, Status> {
        validate::tune_mission(request.get_ref(), &self.limits)?;
        let permit = self.jobs.try_acquire()?;
        let ctx = self.jobs.context(&request);
        let call = convert::mission_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let stream = run_streaming(ctx, Some(permit), move |token, sink| {
            let on_progress = |p: swarmgear_proto::v1::Progress| {
                sink.send(TuneMissionEvent { event: Some(tune_mission_event::Event::Progress(p)) });
            };
            let result = tune_mission_job(&call, token, &on_progress)?;
            Ok(TuneMissionEvent { event: Some(tune_mission_event::Event::Result(result)) })
        });
        Ok(Response::new(stream))
    }

    async fn plan_placement(
        &self,
        request: Request<PlanPlacementRequest>,
    ) -> Result<Response<PlanPlacementResponse>, Status> {
        validate::plan_placement(request.get_ref(), &self.limits)?;
        let ctx = self.jobs.context(&request);
        let call = convert::placement_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let reply = run_blocking(ctx, None, move |_| placement::plan_placement(&call)).await?;
        Ok(Response::new(reply))
    }

    async fn calibrate_drones(
        &self,
        request: Request<CalibrateDronesRequest>,
    ) -> Result<Response<CalibrateDronesResponse>, Status> {
        validate::calibrate_drones(request.get_ref(), &self.limits)?;
        let permit = self.jobs.try_acquire()?;
        let ctx = self.jobs.context(&request);
        let call = convert::calibration_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let reply = run_blocking(ctx, Some(permit), move |token| calibrate_drones_job(&call, token)).await?;
        Ok(Response::new(reply))
    }
}
