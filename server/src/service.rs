//! The `TuningService` implementation: thin handlers that validate the request, take a job slot
//! where the call is a tuning job, and (once the domain crates land) convert, run the domain code
//! on the blocking pool and convert back.

use swarmgear_proto::v1::tuning_service_server::TuningService;
use swarmgear_proto::v1::{
    CalibrateDronesRequest, CalibrateDronesResponse, PlanPlacementRequest, PlanPlacementResponse,
    SimulateRequest, SimulateResponse, TuneFormationEvent, TuneFormationRequest, TuneFormationResponse,
    TuneGaitEvent, TuneGaitRequest, TuneGaitResponse, TuneMissionEvent, TuneMissionRequest,
    TuneMissionResponse,
};
use tonic::{Request, Response, Status};

use crate::jobs::{JobLimiter, JobStream};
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

/// TEMPORARY until the model and optimizer crates are merged: every RPC validates its request
/// and then answers UNIMPLEMENTED. The lead replaces this with the domain calls.
fn not_wired(method: &str) -> Status {
    Status::unimplemented(format!(
        "{method}: the request is valid, but this server build is not yet wired to the optimizer \
         (the handlers land with the domain crates)"
    ))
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
        Err(not_wired("Simulate"))
    }

    async fn tune_formation(
        &self,
        request: Request<TuneFormationRequest>,
    ) -> Result<Response<TuneFormationResponse>, Status> {
        validate::tune_formation(request.get_ref(), &self.limits)?;
        Err(not_wired("TuneFormation"))
    }

    async fn tune_formation_stream(
        &self,
        request: Request<TuneFormationRequest>,
    ) -> Result<Response<Self::TuneFormationStreamStream>, Status> {
        validate::tune_formation(request.get_ref(), &self.limits)?;
        Err(not_wired("TuneFormationStream"))
    }

    async fn tune_gait(
        &self,
        request: Request<TuneGaitRequest>,
    ) -> Result<Response<TuneGaitResponse>, Status> {
        validate::tune_gait(request.get_ref(), &self.limits)?;
        Err(not_wired("TuneGait"))
    }

    async fn tune_gait_stream(
        &self,
        request: Request<TuneGaitRequest>,
    ) -> Result<Response<Self::TuneGaitStreamStream>, Status> {
        validate::tune_gait(request.get_ref(), &self.limits)?;
        Err(not_wired("TuneGaitStream"))
    }

    async fn tune_mission(
        &self,
        request: Request<TuneMissionRequest>,
    ) -> Result<Response<TuneMissionResponse>, Status> {
        validate::tune_mission(request.get_ref(), &self.limits)?;
        Err(not_wired("TuneMission"))
    }

    async fn tune_mission_stream(
        &self,
        request: Request<TuneMissionRequest>,
    ) -> Result<Response<Self::TuneMissionStreamStream>, Status> {
        validate::tune_mission(request.get_ref(), &self.limits)?;
        Err(not_wired("TuneMissionStream"))
    }

    async fn plan_placement(
        &self,
        request: Request<PlanPlacementRequest>,
    ) -> Result<Response<PlanPlacementResponse>, Status> {
        validate::plan_placement(request.get_ref(), &self.limits)?;
        Err(not_wired("PlanPlacement"))
    }

    async fn calibrate_drones(
        &self,
        request: Request<CalibrateDronesRequest>,
    ) -> Result<Response<CalibrateDronesResponse>, Status> {
        validate::calibrate_drones(request.get_ref(), &self.limits)?;
        Err(not_wired("CalibrateDrones"))
    }
}
