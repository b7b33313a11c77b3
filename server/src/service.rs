//! The `TuningService` implementation: thin handlers that check the request's predicted cost,
//! convert it (validating), admit it by that cost, run the domain code off the async runtime
//! (with the call's cancellation wired into the simulators and optimizers) and convert back.

mod calibrate;
mod gait;
mod placement;
mod runs;

pub use calibrate::{calibrate_drones_job, calibration_status};
pub use gait::{simulate_walk_job, tune_gait_job, tune_mission_job};
pub use placement::plan_placement as placement_job;
pub use runs::{simulate_swarm, tune_formation_job};

use swarmgear_proto::convert;
use swarmgear_proto::v1::tuning_service_server::TuningService;
use swarmgear_proto::v1::{
    CalibrateDronesRequest, CalibrateDronesResponse, PlanPlacementRequest, PlanPlacementResponse,
    SimulateRequest, SimulateResponse, TuneFormationEvent, TuneFormationRequest, TuneFormationResponse,
    TuneGaitEvent, TuneGaitRequest, TuneGaitResponse, TuneMissionEvent, TuneMissionRequest,
    TuneMissionResponse,
};
use swarmgear_proto::v1::{simulate_request, tune_formation_event, tune_gait_event, tune_mission_event};
use tonic::{Request, Response, Status};

use crate::cost::{self, Estimate};
use crate::jobs::{JobContext, JobLimiter, JobPermit, JobStream, run_blocking, run_streaming};
use crate::limits::Limits;
pub use crate::status::{convert_status, invalid};

/// The service's state: its limits and the admission controller.
#[derive(Debug, Clone)]
pub struct Tuner {
    limits: Limits,
    jobs: JobLimiter,
}

impl Tuner {
    /// A service enforcing `limits`, admitting calls through `jobs`.
    pub fn new(limits: Limits, jobs: JobLimiter) -> Self {
        Self { limits, jobs }
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The admission controller.
    pub fn jobs(&self) -> &JobLimiter {
        &self.jobs
    }

    /// Checks a converted call's predicted cost against the limits and admits it by that cost.
    async fn admit(&self, estimate: Estimate, subject: &str, ctx: &JobContext) -> Result<JobPermit, Status> {
        estimate.check(&self.limits, subject)?;
        self.jobs.admit(&estimate, ctx).await
    }
}

/// Every RPC runs the same four steps: the sizes conversion would allocate are checked on the
/// wire (`cost::wire`), the request is converted (the one home of validity: `proto::convert` and
/// the domain constructors), the converted call's whole cost is predicted and checked, and the
/// call is admitted by that prediction and run cancellably.
#[tonic::async_trait]
impl TuningService for Tuner {
    type TuneFormationStreamStream = JobStream<TuneFormationEvent>;
    type TuneGaitStreamStream = JobStream<TuneGaitEvent>;
    type TuneMissionStreamStream = JobStream<TuneMissionEvent>;

    async fn simulate(
        &self,
        request: Request<SimulateRequest>,
    ) -> Result<Response<SimulateResponse>, Status> {
        cost::wire::simulate(request.get_ref()).check(&self.limits, "swarm")?;
        let ctx = self.jobs.context(&request);
        let req = request.into_inner();
        let (trace, seed) = (req.include_trace, req.seed);
        let reply = match req.scenario {
            Some(simulate_request::Scenario::Swarm(sim)) => {
                let scenario =
                    convert::swarm_simulation("swarm", &sim, seed).map_err(|e| convert_status(&e))?;
                runs::check_filter("swarm.swarm.safety_filter", scenario.safety_filter.as_ref())?;
                let estimate =
                    cost::swarm_simulation(&scenario.config, scenario.safety_filter.is_some(), trace);
                let permit = self.admit(estimate, "swarm", &ctx).await?;
                run_blocking(ctx, permit, move |cancel| simulate_swarm(&scenario, trace, seed, &cancel.flag))
                    .await?
            }
            Some(simulate_request::Scenario::Walk(sim)) => {
                let (walker, gait) =
                    convert::walk_simulation("walk", &sim).map_err(|e| convert_status(&e))?;
                let estimate = cost::walk_simulation(&walker, &gait, trace);
                let permit = self.admit(estimate, "walk", &ctx).await?;
                run_blocking(ctx, permit, move |_| simulate_walk_job(&walker, &gait, trace, seed)).await?
            }
            None => return Err(invalid("scenario", "is required (one of swarm or walk)")),
        };
        Ok(Response::new(reply))
    }

    async fn tune_formation(
        &self,
        request: Request<TuneFormationRequest>,
    ) -> Result<Response<TuneFormationResponse>, Status> {
        cost::wire::formation(request.get_ref()).check(&self.limits, "swarm")?;
        let ctx = self.jobs.context(&request);
        let call = convert::formation_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let permit = self.admit(cost::formation(&call), "tuning", &ctx).await?;
        let reply =
            run_blocking(ctx, permit, move |cancel| tune_formation_job(&call, cancel, &|_| {})).await?;
        Ok(Response::new(reply))
    }

    async fn tune_formation_stream(
        &self,
        request: Request<TuneFormationRequest>,
    ) -> Result<Response<Self::TuneFormationStreamStream>, Status> {
        cost::wire::formation(request.get_ref()).check(&self.limits, "swarm")?;
        let ctx = self.jobs.context(&request);
        let call = convert::formation_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let estimate = cost::formation(&call);
        // Everything the meter counts: every candidate's search and reference evaluations.
        let budget = estimate.evaluations as usize;
        let permit = self.admit(estimate, "tuning", &ctx).await?;
        let stream = run_streaming(ctx, permit, move |cancel, sink| {
            let started = std::time::Instant::now();
            let on_progress = |p: &swarmgear_optimizer::run_control::Progress| {
                let progress = convert::formation_progress(p, budget, "formation", started.elapsed());
                sink.send(TuneFormationEvent {
                    event: Some(tune_formation_event::Event::Progress(progress)),
                });
            };
            let result = tune_formation_job(&call, cancel, &on_progress)?;
            Ok(TuneFormationEvent { event: Some(tune_formation_event::Event::Result(result)) })
        });
        Ok(Response::new(stream))
    }

    async fn tune_gait(
        &self,
        request: Request<TuneGaitRequest>,
    ) -> Result<Response<TuneGaitResponse>, Status> {
        let ctx = self.jobs.context(&request);
        let call = convert::gait_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let permit = self.admit(cost::gait(&call.request), "tuning", &ctx).await?;
        let reply =
            run_blocking(ctx, permit, move |cancel| tune_gait_job(&call, &cancel.token, &|_| {})).await?;
        Ok(Response::new(reply))
    }

    async fn tune_gait_stream(
        &self,
        request: Request<TuneGaitRequest>,
    ) -> Result<Response<Self::TuneGaitStreamStream>, Status> {
        let ctx = self.jobs.context(&request);
        let call = convert::gait_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let permit = self.admit(cost::gait(&call.request), "tuning", &ctx).await?;
        let stream = run_streaming(ctx, permit, move |cancel, sink| {
            let on_progress = |p: swarmgear_proto::v1::Progress| {
                sink.send(TuneGaitEvent { event: Some(tune_gait_event::Event::Progress(p)) });
            };
            let result = tune_gait_job(&call, &cancel.token, &on_progress)?;
            Ok(TuneGaitEvent { event: Some(tune_gait_event::Event::Result(result)) })
        });
        Ok(Response::new(stream))
    }

    async fn tune_mission(
        &self,
        request: Request<TuneMissionRequest>,
    ) -> Result<Response<TuneMissionResponse>, Status> {
        cost::wire::mission(request.get_ref()).check(&self.limits, "swarm")?;
        let ctx = self.jobs.context(&request);
        let call = convert::mission_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let permit = self.admit(cost::mission(&call), "mission", &ctx).await?;
        let reply =
            run_blocking(ctx, permit, move |cancel| tune_mission_job(&call, &cancel.token, &|_| {})).await?;
        Ok(Response::new(reply))
    }

    async fn tune_mission_stream(
        &self,
        request: Request<TuneMissionRequest>,
    ) -> Result<Response<Self::TuneMissionStreamStream>, Status> {
        cost::wire::mission(request.get_ref()).check(&self.limits, "swarm")?;
        let ctx = self.jobs.context(&request);
        let call = convert::mission_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let permit = self.admit(cost::mission(&call), "mission", &ctx).await?;
        let stream = run_streaming(ctx, permit, move |cancel, sink| {
            let on_progress = |p: swarmgear_proto::v1::Progress| {
                sink.send(TuneMissionEvent { event: Some(tune_mission_event::Event::Progress(p)) });
            };
            let result = tune_mission_job(&call, &cancel.token, &on_progress)?;
            Ok(TuneMissionEvent { event: Some(tune_mission_event::Event::Result(result)) })
        });
        Ok(Response::new(stream))
    }

    async fn plan_placement(
        &self,
        request: Request<PlanPlacementRequest>,
    ) -> Result<Response<PlanPlacementResponse>, Status> {
        let ctx = self.jobs.context(&request);
        let call = convert::placement_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let permit = self.admit(cost::placement(&call), "problem", &ctx).await?;
        let reply = run_blocking(ctx, permit, move |_| placement::plan_placement(&call)).await?;
        Ok(Response::new(reply))
    }

    async fn calibrate_drones(
        &self,
        request: Request<CalibrateDronesRequest>,
    ) -> Result<Response<CalibrateDronesResponse>, Status> {
        let ctx = self.jobs.context(&request);
        let call = convert::calibration_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let permit = self.admit(cost::calibration(&call), "logs", &ctx).await?;
        let reply =
            run_blocking(ctx, permit, move |cancel| calibrate_drones_job(&call, &cancel.flag)).await?;
        Ok(Response::new(reply))
    }
}
