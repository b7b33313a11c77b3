//! `/api/v1/…`: the study resources as the gRPC services return them (in proto3 JSON), each route
//! a thin call of the service's own handler, and the page's two views (history, swarm).
//!
//! | Route | gRPC |
//! |---|---|
//! | `GET /api/v1/info` | — (what this server offers: auth, store) |
//! | `GET /api/v1/studies?kind=&state=&label=k=v&page_size=&page_token=` | `ListStudies` |
//! | `GET /api/v1/studies/{id}` | `GetStudy` |
//! | `DELETE /api/v1/studies/{id}` (token) | `DeleteStudy` |
//! | `GET /api/v1/studies/{id}/operation` | `Operations.GetOperation` (metadata, result) |
//! | `POST /api/v1/studies/{id}/cancel` (token) | `Operations.CancelOperation` |
//! | `GET /api/v1/studies/{id}/trials?page_size=&page_token=&order=&state=&scope=&phase_prefix=&min_objective=&max_objective=` | `ListTrials` |
//! | `GET /api/v1/compare?a=&b=` | `CompareStudies` |
//! | `GET /api/v1/studies/{id}/history?after=&max_points=` | — (see `history`) |
//! | `GET /api/v1/studies/{id}/swarm` | `Simulate` of the winner (see `swarm`) |

use axum::extract::{Path, Query, State};
use axum::http::HeaderMap;
use axum::routing::{get, post};
use axum::{Json, Router};
use serde_json::{Value, json};
use swarmgear_proto::google::longrunning::operations_server::Operations;
use swarmgear_proto::google::longrunning::{CancelOperationRequest, GetOperationRequest};
use swarmgear_proto::v1;
use swarmgear_proto::v1::study_service_server::StudyService;
use tonic::Request;

use super::json::to_json;
use super::{Access, ApiError, Dashboard, authorize, history, swarm};

/// A route's answer.
pub(super) type ApiResult = Result<Json<Value>, ApiError>;

pub(super) fn routes() -> Router<Dashboard> {
    Router::new()
        .route("/api/v1/info", get(info))
        .route("/api/v1/studies", get(list_studies))
        .route("/api/v1/studies/{id}", get(get_study).delete(delete_study))
        .route("/api/v1/studies/{id}/operation", get(get_operation))
        .route("/api/v1/studies/{id}/cancel", post(cancel))
        .route("/api/v1/studies/{id}/trials", get(list_trials))
        .route("/api/v1/studies/{id}/history", get(history::route))
        .route("/api/v1/studies/{id}/swarm", get(swarm::route))
        .route("/api/v1/compare", get(compare))
}

/// A request's query parameters, each known name at most once (`label` may repeat); an unknown
/// or repeated one is a 400 rather than silently ignored.
#[derive(Debug)]
pub(super) struct Params(Vec<(String, String)>);

impl Params {
    /// Checks `pairs` against the `known` names.
    pub(super) fn new(pairs: Vec<(String, String)>, known: &[&str]) -> Result<Self, ApiError> {
        for (i, (name, _)) in pairs.iter().enumerate() {
            if !known.contains(&name.as_str()) {
                return Err(ApiError::invalid(
                    name,
                    &format!("unknown parameter (known: {})", known.join(", ")),
                ));
            }
            if name != "label" && pairs[..i].iter().any(|(n, _)| n == name) {
                return Err(ApiError::invalid(name, "given twice"));
            }
        }
        Ok(Self(pairs))
    }

    /// The value of `name`, if given.
    pub(super) fn get(&self, name: &str) -> Option<&str> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }

    /// `name` parsed, if given.
    pub(super) fn parse<T: std::str::FromStr>(&self, name: &str, what: &str) -> Result<Option<T>, ApiError> {
        self.get(name)
            .map(|v| v.parse().map_err(|_| ApiError::invalid(name, &format!("must be {what}, got {v:?}"))))
            .transpose()
    }
}

/// `studies/{id}` from a path segment (the service checks its form).
pub(super) fn study_name(id: &str) -> String {
    format!("studies/{id}")
}

async fn info(State(d): State<Dashboard>, headers: HeaderMap) -> ApiResult {
    authorize(&d.auth, &headers, Access::Read)?;
    let store = match d.studies.store() {
        Ok(store) => json!({ "backend": store.backend() }),
        Err(status) => json!({ "problem": status.message() }),
    };
    Ok(Json(json!({
        "version": env!("CARGO_PKG_VERSION"),
        "authRequired": d.auth.is_enabled(),
        "changesAllowed": d.auth.is_enabled(),
        "store": store,
    })))
}

/// A proto3 enum value from its name in a query (`STUDY_KIND_SWEEP`, or the short `sweep`).
fn enum_value(
    params: &Params,
    name: &str,
    prefix: &str,
    from_name: fn(&str) -> Option<i32>,
) -> Result<i32, ApiError> {
    let Some(text) = params.get(name) else { return Ok(0) };
    let full = if text.starts_with(prefix) {
        text.to_owned()
    } else {
        format!("{prefix}{}", text.to_ascii_uppercase())
    };
    from_name(&full).ok_or_else(|| ApiError::invalid(name, &format!("unknown value {text:?}")))
}

async fn list_studies(
    State(d): State<Dashboard>,
    headers: HeaderMap,
    Query(pairs): Query<Vec<(String, String)>>,
) -> ApiResult {
    authorize(&d.auth, &headers, Access::Read)?;
    let p = Params::new(pairs, &["kind", "state", "label", "page_size", "page_token"])?;
    let mut labels = std::collections::HashMap::new();
    for (name, value) in &p.0 {
        if name == "label" {
            let (k, v) =
                value.split_once('=').ok_or_else(|| ApiError::invalid("label", "must be key=value"))?;
            labels.insert(k.to_owned(), v.to_owned());
        }
    }
    let request = v1::ListStudiesRequest {
        page_size: p.parse("page_size", "an integer")?.unwrap_or(0),
        page_token: p.get("page_token").unwrap_or_default().to_owned(),
        kind: enum_value(&p, "kind", "STUDY_KIND_", |n| v1::StudyKind::from_str_name(n).map(|k| k as i32))?,
        state: enum_value(&p, "state", "STUDY_STATE_", |n| {
            v1::StudyState::from_str_name(n).map(|s| s as i32)
        })?,
        labels,
    };
    let reply = d.studies.list_studies(Request::new(request)).await?;
    Ok(Json(to_json("swarmgear.v1.ListStudiesResponse", reply.get_ref())?))
}

async fn get_study(State(d): State<Dashboard>, headers: HeaderMap, Path(id): Path<String>) -> ApiResult {
    authorize(&d.auth, &headers, Access::Read)?;
    let reply = d.studies.get_study(Request::new(v1::GetStudyRequest { name: study_name(&id) })).await?;
    Ok(Json(to_json("swarmgear.v1.Study", reply.get_ref())?))
}

async fn delete_study(State(d): State<Dashboard>, headers: HeaderMap, Path(id): Path<String>) -> ApiResult {
    authorize(&d.auth, &headers, Access::Change)?;
    d.studies.delete_study(Request::new(v1::DeleteStudyRequest { name: study_name(&id) })).await?;
    Ok(Json(json!({})))
}

async fn get_operation(State(d): State<Dashboard>, headers: HeaderMap, Path(id): Path<String>) -> ApiResult {
    authorize(&d.auth, &headers, Access::Read)?;
    let reply = d
        .studies
        .get_operation(Request::new(GetOperationRequest { name: format!("operations/{id}") }))
        .await?;
    Ok(Json(to_json("google.longrunning.Operation", reply.get_ref())?))
}

async fn cancel(State(d): State<Dashboard>, headers: HeaderMap, Path(id): Path<String>) -> ApiResult {
    authorize(&d.auth, &headers, Access::Change)?;
    d.studies
        .cancel_operation(Request::new(CancelOperationRequest { name: format!("operations/{id}") }))
        .await?;
    Ok(Json(json!({})))
}

async fn list_trials(
    State(d): State<Dashboard>,
    headers: HeaderMap,
    Path(id): Path<String>,
    Query(pairs): Query<Vec<(String, String)>>,
) -> ApiResult {
    authorize(&d.auth, &headers, Access::Read)?;
    let p = Params::new(
        pairs,
        &[
            "page_size",
            "page_token",
            "order",
            "state",
            "scope",
            "phase_prefix",
            "min_objective",
            "max_objective",
        ],
    )?;
    let request = v1::ListTrialsRequest {
        study: study_name(&id),
        page_size: p.parse("page_size", "an integer")?.unwrap_or(0),
        page_token: p.get("page_token").unwrap_or_default().to_owned(),
        state: enum_value(&p, "state", "TRIAL_STATE_", |n| {
            v1::TrialState::from_str_name(n).map(|s| s as i32)
        })?,
        min_objective: p.parse("min_objective", "a number")?,
        max_objective: p.parse("max_objective", "a number")?,
        scope: p.parse("scope", "a non-negative integer")?,
        phase_prefix: p.get("phase_prefix").unwrap_or_default().to_owned(),
        order: enum_value(&p, "order", "TRIAL_ORDER_", |n| {
            v1::TrialOrder::from_str_name(n).map(|o| o as i32)
        })?,
    };
    let reply = d.studies.list_trials(Request::new(request)).await?;
    Ok(Json(to_json("swarmgear.v1.ListTrialsResponse", reply.get_ref())?))
}

async fn compare(
    State(d): State<Dashboard>,
    headers: HeaderMap,
    Query(pairs): Query<Vec<(String, String)>>,
) -> ApiResult {
    authorize(&d.auth, &headers, Access::Read)?;
    let p = Params::new(pairs, &["a", "b"])?;
    let side = |name: &str| p.get(name).map(study_name).ok_or_else(|| ApiError::invalid(name, "is required"));
    let request = v1::CompareStudiesRequest { a: side("a")?, b: side("b")? };
    let reply = d.studies.compare_studies(Request::new(request)).await?;
    Ok(Json(to_json("swarmgear.v1.CompareStudiesResponse", reply.get_ref())?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs(list: &[(&str, &str)]) -> Vec<(String, String)> {
        list.iter().map(|(a, b)| ((*a).to_owned(), (*b).to_owned())).collect()
    }

    #[test]
    fn unknown_and_repeated_parameters_are_refused() {
        let err = Params::new(pairs(&[("sise", "3")]), &["size"]).expect_err("unknown");
        assert!(err.message.starts_with("sise: unknown parameter"), "{}", err.message);
        let err = Params::new(pairs(&[("a", "1"), ("a", "2")]), &["a"]).expect_err("twice");
        assert_eq!(err.message, "a: given twice");
        let ok =
            Params::new(pairs(&[("label", "a=1"), ("label", "b=2")]), &["label"]).expect("labels repeat");
        assert_eq!(ok.get("label"), Some("a=1"));
    }

    #[test]
    fn numbers_are_parsed_or_refused() {
        let p = Params::new(pairs(&[("n", "12"), ("x", "1e3"), ("bad", "twelve")]), &["n", "x", "bad"])
            .expect("known");
        assert_eq!(p.parse::<i32>("n", "an integer").expect("12"), Some(12));
        assert_eq!(p.parse::<f64>("x", "a number").expect("1e3"), Some(1000.0));
        assert_eq!(p.parse::<i32>("missing", "an integer").expect("absent"), None);
        let err = p.parse::<i32>("bad", "an integer").expect_err("not a number");
        assert_eq!(err.message, "bad: must be an integer, got \"twelve\"");
    }

    #[test]
    fn enums_take_full_or_short_names() {
        let p =
            Params::new(pairs(&[("kind", "sweep"), ("state", "STUDY_STATE_RUNNING")]), &["kind", "state"])
                .expect("known");
        let kind =
            enum_value(&p, "kind", "STUDY_KIND_", |n| v1::StudyKind::from_str_name(n).map(|k| k as i32));
        assert_eq!(kind, Ok(v1::StudyKind::Sweep as i32));
        let state =
            enum_value(&p, "state", "STUDY_STATE_", |n| v1::StudyState::from_str_name(n).map(|k| k as i32));
        assert_eq!(state, Ok(v1::StudyState::Running as i32));
        let p = Params::new(pairs(&[("kind", "sideways")]), &["kind"]).expect("known");
        let err =
            enum_value(&p, "kind", "STUDY_KIND_", |n| v1::StudyKind::from_str_name(n).map(|k| k as i32));
        assert!(err.is_err());
    }
}
