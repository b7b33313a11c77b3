//! Store records ↔ wire messages: studies, trials, operations and their metadata, and the
//! `studies/{id}` / `operations/{id}` names.

use swarmgear_proto::google::longrunning::{Operation, operation};
use swarmgear_proto::google::rpc;
use swarmgear_proto::v1;
use swarmgear_store::{
    ConvergencePoint, Study, StudyError, StudyKind, StudyState, Trial, TrialOrder, TrialState,
};
use tonic::Status;

use crate::service::invalid;

/// The name of study `id`.
pub fn study_name(id: &str) -> String {
    format!("studies/{id}")
}

/// The name of study `id`'s operation.
pub fn operation_name(id: &str) -> String {
    format!("operations/{id}")
}

/// The id in a `studies/{id}` (or, with `prefix = "operations/"`, an operation) name; `field`
/// names the request field in the error.
pub fn parse_name<'a>(name: &'a str, prefix: &str, field: &str) -> Result<&'a str, Status> {
    match name.strip_prefix(prefix) {
        Some(id)
            if !id.is_empty()
                && id.len() <= 64
                && id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-') =>
        {
            Ok(id)
        }
        _ => Err(invalid(field, &format!("must be {prefix}ID, got {:?}", truncate(name)))),
    }
}

fn truncate(s: &str) -> &str {
    let mut end = s.len().min(80);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

pub fn kind_to_proto(k: StudyKind) -> v1::StudyKind {
    match k {
        StudyKind::Formation => v1::StudyKind::Formation,
        StudyKind::Sweep => v1::StudyKind::Sweep,
        StudyKind::Gait => v1::StudyKind::Gait,
        StudyKind::Mission => v1::StudyKind::Mission,
        StudyKind::Calibration => v1::StudyKind::Calibration,
    }
}

/// A wire kind filter (UNSPECIFIED: any).
pub fn kind_from_proto(k: i32, field: &str) -> Result<Option<StudyKind>, Status> {
    Ok(match v1::StudyKind::try_from(k) {
        Ok(v1::StudyKind::Unspecified) => None,
        Ok(v1::StudyKind::Formation) => Some(StudyKind::Formation),
        Ok(v1::StudyKind::Sweep) => Some(StudyKind::Sweep),
        Ok(v1::StudyKind::Gait) => Some(StudyKind::Gait),
        Ok(v1::StudyKind::Mission) => Some(StudyKind::Mission),
        Ok(v1::StudyKind::Calibration) => Some(StudyKind::Calibration),
        Err(_) => return Err(invalid(field, &format!("unknown study kind {k}"))),
    })
}

pub fn state_to_proto(s: StudyState) -> v1::StudyState {
    match s {
        StudyState::Queued => v1::StudyState::Queued,
        StudyState::Running => v1::StudyState::Running,
        StudyState::Succeeded => v1::StudyState::Succeeded,
        StudyState::Failed => v1::StudyState::Failed,
        StudyState::Cancelled => v1::StudyState::Cancelled,
    }
}

/// A wire state filter (UNSPECIFIED: any).
pub fn state_from_proto(s: i32, field: &str) -> Result<Option<StudyState>, Status> {
    Ok(match v1::StudyState::try_from(s) {
        Ok(v1::StudyState::Unspecified) => None,
        Ok(v1::StudyState::Queued) => Some(StudyState::Queued),
        Ok(v1::StudyState::Running) => Some(StudyState::Running),
        Ok(v1::StudyState::Succeeded) => Some(StudyState::Succeeded),
        Ok(v1::StudyState::Failed) => Some(StudyState::Failed),
        Ok(v1::StudyState::Cancelled) => Some(StudyState::Cancelled),
        Err(_) => return Err(invalid(field, &format!("unknown study state {s}"))),
    })
}

/// A wire trial-state filter (UNSPECIFIED: any).
pub fn trial_state_from_proto(s: i32, field: &str) -> Result<Option<TrialState>, Status> {
    Ok(match v1::TrialState::try_from(s) {
        Ok(v1::TrialState::Unspecified) => None,
        Ok(v1::TrialState::Complete) => Some(TrialState::Complete),
        Ok(v1::TrialState::Failed) => Some(TrialState::Failed),
        Err(_) => return Err(invalid(field, &format!("unknown trial state {s}"))),
    })
}

pub fn order_from_proto(o: i32, field: &str) -> Result<TrialOrder, Status> {
    match v1::TrialOrder::try_from(o) {
        Ok(v1::TrialOrder::Id) => Ok(TrialOrder::Id),
        Ok(v1::TrialOrder::Objective) => Ok(TrialOrder::Objective),
        Err(_) => Err(invalid(field, &format!("unknown trial order {o}"))),
    }
}

pub fn timestamp(ms: i64) -> prost_types::Timestamp {
    prost_types::Timestamp { seconds: ms.div_euclid(1000), nanos: (ms.rem_euclid(1000) * 1_000_000) as i32 }
}

fn error_to_proto(e: &StudyError) -> rpc::Status {
    rpc::Status { code: e.code, message: e.message.clone(), details: Vec::new() }
}

pub fn study_to_proto(s: &Study) -> v1::Study {
    v1::Study {
        name: study_name(&s.id),
        display_name: s.display_name.clone(),
        labels: s.labels.clone().into_iter().collect(),
        kind: kind_to_proto(s.kind) as i32,
        state: state_to_proto(s.state) as i32,
        operation: operation_name(&s.id),
        create_time: Some(timestamp(s.created_ms)),
        update_time: Some(timestamp(s.updated_ms)),
        evaluations: s.evaluations,
        best_objective: s.best_objective,
        stage: s.stage.clone(),
        error: s.error.as_ref().map(error_to_proto),
        resumed: s.resumed,
        seed: s.seed,
    }
}

pub fn trial_to_proto(t: &Trial) -> v1::Trial {
    let named = |v: &[(String, f64)]| {
        v.iter().map(|(name, value)| v1::NamedValue { name: name.clone(), value: *value }).collect()
    };
    v1::Trial {
        id: t.id,
        scope: t.trial.scope,
        phase: t.trial.phase.clone(),
        params: named(&t.trial.params),
        objective: t.trial.objective,
        terms: named(&t.trial.terms),
        state: match t.trial.state {
            TrialState::Complete => v1::TrialState::Complete,
            TrialState::Failed => v1::TrialState::Failed,
        } as i32,
        create_time: Some(timestamp(t.created_ms)),
    }
}

pub fn convergence_to_proto(points: &[ConvergencePoint]) -> Vec<v1::ConvergencePoint> {
    points
        .iter()
        .map(|p| v1::ConvergencePoint { evaluation: p.evaluation, best_objective: p.best_objective })
        .collect()
}

/// The live view of a study's progress (what the metadata reports while it runs).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Progress {
    /// Evaluations done, replayed ones included.
    pub evaluations: u64,
    /// Predicted budget.
    pub budget: u64,
    /// Best objective so far.
    pub best: Option<f64>,
    /// Stage.
    pub stage: String,
}

/// A study's operation: its metadata from the record (overlaid with `live` progress when it
/// runs here), and when done its response (`result`, an encoded `Any`) or its error.
pub fn operation(s: &Study, live: Option<&Progress>, result: Option<Vec<u8>>) -> Result<Operation, Status> {
    let (evaluations, budget, best, stage) = match live {
        Some(p) => (p.evaluations.max(s.evaluations), p.budget, p.best.or(s.best_objective), p.stage.clone()),
        None => (s.evaluations, s.budget, s.best_objective, s.stage.clone()),
    };
    let metadata = v1::OperationMetadata {
        study: study_name(&s.id),
        state: state_to_proto(s.state) as i32,
        stage,
        evaluations_done: evaluations,
        evaluations_budget: budget,
        best_objective: best,
        create_time: Some(timestamp(s.created_ms)),
        update_time: Some(timestamp(s.updated_ms)),
        resumed: s.resumed,
    };
    let result = match (s.state, result, &s.error) {
        (StudyState::Succeeded, Some(bytes), _) => {
            let any = <prost_types::Any as prost::Message>::decode(bytes.as_slice()).map_err(|e| {
                Status::internal(format!("the stored result of {} does not decode: {e}", s.id))
            })?;
            Some(operation::Result::Response(any))
        }
        (StudyState::Failed | StudyState::Cancelled, _, Some(e)) => {
            Some(operation::Result::Error(error_to_proto(e)))
        }
        _ => None,
    };
    Ok(Operation {
        name: operation_name(&s.id),
        metadata: Some(crate::studies::spec::pack("OperationMetadata", &metadata)),
        done: s.state.is_done(),
        result,
    })
}
