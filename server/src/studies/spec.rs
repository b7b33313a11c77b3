//! What a study runs: a `CreateStudyRequest`'s spec checked, converted and costed exactly as the
//! unary RPC of the same request would be (the same `cost::wire` pass, the same converters, the
//! same estimate), and the blocking work that runs it, journalled where the tuner supports it.

use std::time::Instant;

use prost::Message;
use swarmgear_optimizer::run_control::Journal;
use swarmgear_proto::convert::{self, CalibrationCall, FormationCall, GaitCall, MissionCall};
use swarmgear_proto::v1::{self, create_study_request::Spec};
use swarmgear_store::StudyKind;
use tonic::Status;

use crate::cost::{self, Estimate};
use crate::jobs::JobCancel;
use crate::limits::Limits;
use crate::service::{
    calibrate_drones_job, convert_status, invalid, tune_formation_job, tune_gait_job, tune_mission_job,
};

/// A checked, converted study spec and its predicted cost.
#[derive(Debug)]
pub struct Prepared {
    /// What it runs.
    pub kind: StudyKind,
    /// The request's seed.
    pub seed: u64,
    /// Its predicted cost (admission uses it; `evaluations` is the progress budget).
    pub estimate: Estimate,
    /// The converted call.
    pub work: Work,
}

/// A converted call.
#[derive(Debug)]
pub enum Work {
    /// `TuneFormation` (with or without a sweep).
    Formation(Box<FormationCall>),
    /// `TuneGait`.
    Gait(Box<GaitCall>),
    /// `TuneMission`.
    Mission(Box<MissionCall>),
    /// `CalibrateDrones`.
    Calibration(Box<CalibrationCall>),
}

/// The type URL of a packed response message.
fn type_url(name: &str) -> String {
    format!("type.googleapis.com/swarmgear.v1.{name}")
}

/// `message` packed as an `Any`.
pub fn pack<M: Message>(name: &str, message: &M) -> prost_types::Any {
    prost_types::Any { type_url: type_url(name), value: message.encode_to_vec() }
}

/// Checks, converts and costs a spec (the field paths in errors start at `spec`'s own name,
/// e.g. `formation.swarm.leader`).
pub fn prepare(spec: Option<&Spec>, limits: &Limits) -> Result<Prepared, Status> {
    let (kind, seed, estimate, work) = match spec {
        Some(Spec::Formation(r)) => {
            cost::wire::formation(r).check(limits, "formation.swarm")?;
            let call = convert::formation_request(r).map_err(|e| spec_status("formation", &e))?;
            let estimate = cost::formation(&call);
            let kind = if call.sweep.is_some() { StudyKind::Sweep } else { StudyKind::Formation };
            (kind, r.seed, estimate, Work::Formation(Box::new(call)))
        }
        Some(Spec::Gait(r)) => {
            let call = convert::gait_request(r).map_err(|e| spec_status("gait", &e))?;
            (StudyKind::Gait, r.seed, cost::gait(&call.request), Work::Gait(Box::new(call)))
        }
        Some(Spec::Mission(r)) => {
            cost::wire::mission(r).check(limits, "mission.swarm")?;
            let call = convert::mission_request(r).map_err(|e| spec_status("mission", &e))?;
            (StudyKind::Mission, r.seed, cost::mission(&call), Work::Mission(Box::new(call)))
        }
        Some(Spec::Calibration(r)) => {
            let call = convert::calibration_request(r).map_err(|e| spec_status("calibration", &e))?;
            (StudyKind::Calibration, r.seed, cost::calibration(&call), Work::Calibration(Box::new(call)))
        }
        None => return Err(invalid("spec", "is required (one of formation, gait, mission or calibration)")),
    };
    estimate.check(limits, "spec")?;
    Ok(Prepared { kind, seed, estimate, work })
}

/// A conversion error of the spec's `name` field, its path prefixed by `name.` (the unary RPC
/// reports `swarm.leader`, a study `formation.swarm.leader`).
fn spec_status(name: &str, e: &convert::ConvertError) -> Status {
    match e {
        convert::ConvertError::Unsupported { .. } => convert_status(e),
        _ => invalid(&format!("{name}.{}", e.field()), &e.description()),
    }
}

/// One progress report, already in wire form.
pub type ProgressFn<'a> = &'a (dyn Fn(v1::Progress) + Sync);

impl Work {
    /// The stage name progress starts with.
    pub fn stage(&self) -> &'static str {
        match self {
            Self::Formation(c) if c.sweep.is_some() => "sweep",
            Self::Formation(_) => "formation",
            Self::Gait(_) | Self::Mission(_) => "gait",
            Self::Calibration(_) => "calibration",
        }
    }

    /// Runs the call on this (blocking) thread; its response packed as an `Any`. Formation
    /// tunings and sweeps are journalled (recorded and replayed); the other tuners record no
    /// trials and a resumed one runs again from its start (deterministically, to the same result).
    pub fn run(
        &self,
        cancel: &JobCancel,
        journal: Option<&dyn Journal>,
        budget: u64,
        progress: ProgressFn<'_>,
    ) -> Result<prost_types::Any, Status> {
        match self {
            Self::Formation(call) => {
                let started = Instant::now();
                let stage = self.stage();
                let on_progress = |p: &swarmgear_optimizer::run_control::Progress| {
                    progress(convert::formation_progress(p, budget as usize, stage, started.elapsed()));
                };
                let r = tune_formation_job(call, cancel, &on_progress, journal)?;
                Ok(pack("TuneFormationResponse", &r))
            }
            Self::Gait(call) => Ok(pack("TuneGaitResponse", &tune_gait_job(call, cancel, progress)?)),
            Self::Mission(call) => {
                Ok(pack("TuneMissionResponse", &tune_mission_job(call, cancel, progress)?))
            }
            Self::Calibration(call) => {
                Ok(pack("CalibrateDronesResponse", &calibrate_drones_job(call, &cancel.flag)?))
            }
        }
    }
}
