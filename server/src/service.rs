//! The `TuningService` implementation: thin handlers that check the request's predicted cost,
//! convert it (validating), admit it by that cost, run the domain code off the async runtime
//! (with the call's cancellation wired into the simulators and optimizers) and convert back.

mod calibrate;
mod gait;
mod placement;
mod runs;
mod studies;

pub use calibrate::{calibrate_drones_job, calibration_status};
pub use gait::{simulate_walk_job, tune_gait_job, tune_mission_job};
pub use placement::plan_placement as placement_job;
pub use runs::{simulate_swarm, sweep_response, tune_formation_job, tune_sweep_candidate};
pub use studies::StudyApi;

use swarmgear_optimizer::run_control::Journal;
use swarmgear_proto::convert;
use swarmgear_proto::v1::create_study_request;
use swarmgear_proto::v1::tuning_service_server::TuningService;
use swarmgear_proto::v1::{
    CalibrateDronesRequest, CalibrateDronesResponse, PlanPlacementRequest, PlanPlacementResponse,
    SimulateRequest, SimulateResponse, TuneFormationEvent, TuneFormationRequest, TuneFormationResponse,
    TuneGaitEvent, TuneGaitRequest, TuneGaitResponse, TuneMissionEvent, TuneMissionRequest,
    TuneMissionResponse,
};
use swarmgear_proto::v1::{simulate_request, tune_formation_event, tune_gait_event, tune_mission_event};
use swarmgear_store::StudyKind;
use tonic::{Request, Response, Status};

use crate::studies::CallRecord;

use crate::cost::{self, Estimate};
use crate::jobs::{
    JobContext, JobLimiter, JobPermit, JobStream, run_blocking, run_streaming, run_streaming_then,
};
use crate::limits::Limits;
pub use crate::status::{convert_status, invalid};

/// The service's state: its limits and the admission controller.
#[derive(Debug, Clone)]
pub struct Tuner {
    limits: Limits,
    jobs: JobLimiter,
    studies: Option<crate::studies::Studies>,
}

impl Tuner {
    /// A service enforcing `limits`, admitting calls through `jobs`.
    pub fn new(limits: Limits, jobs: JobLimiter) -> Self {
        Self { limits, jobs, studies: None }
    }

    /// The same service recording its tunings as studies in `studies` (when given).
    #[must_use]
    pub fn with_studies(mut self, studies: Option<crate::studies::Studies>) -> Self {
        self.studies = studies;
        self
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The admission controller.
    pub fn jobs(&self) -> &JobLimiter {
        &self.jobs
    }

    /// Records a formation tuning call as a study, when the server keeps studies.
    async fn record_formation(
        &self,
        request: &TuneFormationRequest,
        sweep: bool,
        budget: u64,
    ) -> Option<CallRecord> {
        let studies = self.studies.as_ref()?;
        let kind = if sweep { StudyKind::Sweep } else { StudyKind::Formation };
        let stage = if sweep { "sweep" } else { "formation" };
        let spec = create_study_request::Spec::Formation(request.clone());
        studies.begin_call(spec, kind, request.seed, stage, budget).await
    }

    /// Checks a converted call's predicted cost against the limits and admits it by that cost.
    async fn admit(&self, estimate: Estimate, subject: &str, ctx: &JobContext) -> Result<JobPermit, Status> {
        estimate.check(&self.limits, subject)?;
        self.jobs.admit(&estimate, ctx).await
    }
}

/// A unary reply, after its study record (when kept) has its outcome; the reply names the study
/// in the `x-swarmgear-study` header.
async fn respond<M: prost::Message + Clone>(
    record: Option<CallRecord>,
    name: &str,
    reply: Result<M, Status>,
) -> Result<Response<M>, Status> {
    let study = record.as_ref().map(CallRecord::study_name);
    if let Some(record) = record {
        record.finish(name, reply.as_ref()).await;
    }
    let mut response = Response::new(reply?);
    if let Some(value) = study.and_then(|s| tonic::metadata::MetadataValue::try_from(s).ok()) {
        response.metadata_mut().insert(STUDY_HEADER, value);
    }
    Ok(response)
}

/// The response header naming the study a unary tuning call was recorded as.
pub const STUDY_HEADER: &str = "x-swarmgear-study";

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
                let (setting, gait) =
                    convert::walk_simulation("walk", &sim).map_err(|e| convert_status(&e))?;
                let estimate = cost::walk_simulation(&setting, &gait, trace);
                let permit = self.admit(estimate, "walk", &ctx).await?;
                run_blocking(ctx, permit, move |_| simulate_walk_job(&setting, &gait, trace, seed)).await?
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
        let estimate = cost::formation(&call);
        let budget = estimate.evaluations as u64;
        let permit = self.admit(estimate, "tuning", &ctx).await?;
        let record = self.record_formation(request.get_ref(), call.sweep.is_some(), budget).await;
        let journal = record.as_ref().map(CallRecord::journal);
        let reply = run_blocking(ctx, permit, move |cancel| {
            tune_formation_job(&call, cancel, &|_| {}, journal.as_deref().map(|j| j as &dyn Journal))
        })
        .await;
        respond(record, "TuneFormationResponse", reply).await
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
        let record = self.record_formation(request.get_ref(), call.sweep.is_some(), budget as u64).await;
        let journal = record.as_ref().map(CallRecord::journal);
        let work = move |cancel: &crate::jobs::JobCancel,
                         sink: &crate::jobs::ProgressSink<TuneFormationEvent>| {
            let started = std::time::Instant::now();
            let on_progress = |p: &swarmgear_optimizer::run_control::Progress| {
                let progress = convert::formation_progress(p, budget, "formation", started.elapsed());
                sink.send(TuneFormationEvent {
                    event: Some(tune_formation_event::Event::Progress(progress)),
                });
            };
            let journal = journal.as_deref().map(|j| j as &dyn Journal);
            let result = tune_formation_job(&call, cancel, &on_progress, journal)?;
            Ok(TuneFormationEvent { event: Some(tune_formation_event::Event::Result(result)) })
        };
        // The study's record gets the outcome before the client does.
        let stream = run_streaming_then(
            ctx,
            permit,
            work,
            move |last: Result<TuneFormationEvent, Status>| async move {
                if let Some(record) = record {
                    let outcome = match &last {
                        Ok(TuneFormationEvent { event: Some(tune_formation_event::Event::Result(r)) }) => {
                            Ok(r)
                        }
                        Ok(_) => Err(&Status::internal("the stream ended without a result")),
                        Err(s) => Err(s),
                    };
                    record.finish("TuneFormationResponse", outcome).await;
                }
                last
            },
        );
        Ok(Response::new(stream))
    }

    async fn tune_gait(
        &self,
        request: Request<TuneGaitRequest>,
    ) -> Result<Response<TuneGaitResponse>, Status> {
        let ctx = self.jobs.context(&request);
        let call = convert::gait_request(request.get_ref()).map_err(|e| convert_status(&e))?;
        let permit = self.admit(cost::gait(&call.request), "tuning", &ctx).await?;
        let reply = run_blocking(ctx, permit, move |cancel| tune_gait_job(&call, cancel, &|_| {})).await?;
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
            let result = tune_gait_job(&call, cancel, &on_progress)?;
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
        let reply = run_blocking(ctx, permit, move |cancel| tune_mission_job(&call, cancel, &|_| {})).await?;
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
            let result = tune_mission_job(&call, cancel, &on_progress)?;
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
