//! The dashboard: a page to watch studies converge and see the swarm move, and the JSON API under
//! `/api/v1/…` it reads. `app::serve` puts it on the gRPC port (requests whose content type is not
//! `application/grpc…` come here, see [`GrpcOrWeb`]); `swarmgear dashboard` serves the same
//! router over a local store with no gRPC at all.
//!
//! The API calls the study and tuning services' own handlers (no second implementation): its
//! resources are the gRPC messages in proto3 JSON ([`json`]), plus two views made for the page,
//! a study's trial history ([`history`]) and the winner re-simulated with its trace ([`swarm`]).
//!
//! Access: with a bearer token configured every API call needs `Authorization: Bearer <token>`
//! (the page asks for it once and keeps it for the tab); without one, reads are open and cancel /
//! delete are refused — read-only by default. The page's files carry no data and are always open.

mod api;
mod assets;
mod history;
pub mod json;
mod swarm;

use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};

use axum::Router;
use axum::body::Body;
use axum::http::{HeaderMap, Request, StatusCode, header};
use axum::response::{IntoResponse, Response};
use tonic::Code;
use tower::Service;

use crate::auth::BearerAuth;
use crate::service::{StudyApi, Tuner};

/// What the dashboard serves from.
#[derive(Debug, Clone)]
pub struct Dashboard {
    /// The study services' handlers.
    pub studies: StudyApi,
    /// The tuning service, for re-simulating a study's winner (admitted like any Simulate call).
    pub tuner: Tuner,
    /// The server's bearer token check.
    pub auth: BearerAuth,
}

/// The dashboard's routes (the page, its files and the JSON API), with a 404 for anything else.
pub fn router(dashboard: Dashboard) -> Router {
    api::routes().merge(assets::routes()).fallback(not_found).with_state(dashboard)
}

/// Serves the dashboard alone over `store` on `listener` (HTTP/1.1 and HTTP/2, no gRPC) until
/// `shutdown` is cancelled: `swarmgear dashboard` for people who never start a server. Read-only
/// (no token, so no cancel or delete); unfinished studies are shown, not resumed; a re-simulation
/// is admitted under the default limits.
pub async fn serve_local(
    listener: tokio::net::TcpListener,
    store: std::sync::Arc<dyn swarmgear_store::Store>,
    shutdown: tokio_util::sync::CancellationToken,
) -> std::io::Result<()> {
    let limits = crate::limits::Limits::default();
    let jobs = crate::jobs::JobLimiter::from_limits(&limits, shutdown.clone());
    let studies = crate::studies::Studies::new(store, jobs.clone(), limits);
    let dashboard = Dashboard {
        studies: StudyApi::new(Some(studies), None),
        tuner: Tuner::new(limits, jobs),
        auth: BearerAuth::default(),
    };
    axum::serve(listener, router(dashboard)).with_graceful_shutdown(shutdown.cancelled_owned()).await
}

async fn not_found() -> ApiError {
    ApiError { status: StatusCode::NOT_FOUND, code: "NOT_FOUND", message: "no such page or resource".into() }
}

/// An API error: an HTTP status and a JSON body `{"error": {"code", "message"}}` with the gRPC
/// code's name, so a script sees the same reasons a gRPC client would.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ApiError {
    /// The HTTP status.
    pub status: StatusCode,
    /// The gRPC code's name, e.g. `NOT_FOUND`.
    pub code: &'static str,
    /// What went wrong.
    pub message: String,
}

impl ApiError {
    /// A fault of the server itself.
    pub fn internal(message: String) -> Self {
        Self { status: StatusCode::INTERNAL_SERVER_ERROR, code: "INTERNAL", message }
    }

    /// A bad query parameter.
    pub fn invalid(field: &str, problem: &str) -> Self {
        Self {
            status: StatusCode::BAD_REQUEST,
            code: "INVALID_ARGUMENT",
            message: format!("{field}: {problem}"),
        }
    }
}

impl From<tonic::Status> for ApiError {
    fn from(status: tonic::Status) -> Self {
        let (http, code) = match status.code() {
            Code::InvalidArgument | Code::OutOfRange => (StatusCode::BAD_REQUEST, "INVALID_ARGUMENT"),
            Code::NotFound => (StatusCode::NOT_FOUND, "NOT_FOUND"),
            Code::AlreadyExists => (StatusCode::CONFLICT, "ALREADY_EXISTS"),
            Code::FailedPrecondition => (StatusCode::CONFLICT, "FAILED_PRECONDITION"),
            Code::Unauthenticated => (StatusCode::UNAUTHORIZED, "UNAUTHENTICATED"),
            Code::PermissionDenied => (StatusCode::FORBIDDEN, "PERMISSION_DENIED"),
            Code::ResourceExhausted => (StatusCode::TOO_MANY_REQUESTS, "RESOURCE_EXHAUSTED"),
            Code::Unavailable => (StatusCode::SERVICE_UNAVAILABLE, "UNAVAILABLE"),
            Code::DeadlineExceeded => (StatusCode::GATEWAY_TIMEOUT, "DEADLINE_EXCEEDED"),
            Code::Cancelled => (StatusCode::SERVICE_UNAVAILABLE, "CANCELLED"),
            Code::Unimplemented => (StatusCode::NOT_IMPLEMENTED, "UNIMPLEMENTED"),
            _ => (StatusCode::INTERNAL_SERVER_ERROR, "INTERNAL"),
        };
        Self { status: http, code, message: status.message().to_owned() }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::json!({ "error": { "code": self.code, "message": self.message } });
        (self.status, [(header::CACHE_CONTROL, "no-store")], axum::Json(body)).into_response()
    }
}

/// What a request may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Access {
    Read,
    Change,
}

/// The access rule above: `Ok` or the error to answer with.
fn authorize(auth: &BearerAuth, headers: &HeaderMap, access: Access) -> Result<(), ApiError> {
    if !auth.is_enabled() {
        return match access {
            Access::Read => Ok(()),
            Access::Change => Err(ApiError {
                status: StatusCode::FORBIDDEN,
                code: "PERMISSION_DENIED",
                message:
                    "the dashboard is read-only: start the server with --token to allow cancel and delete"
                        .into(),
            }),
        };
    }
    let header = headers.get(header::AUTHORIZATION).map(|v| v.as_bytes());
    auth.check(header).map_err(|reason| ApiError {
        status: StatusCode::UNAUTHORIZED,
        code: "UNAUTHENTICATED",
        message: reason.to_owned(),
    })
}

/// The server's one HTTP service: gRPC calls (content type `application/grpc`, `+proto` and the
/// like) go to the gRPC routes, everything else to the dashboard. Routing on the content type
/// rather than the path keeps the two apart even for a path both could claim.
#[derive(Debug, Clone)]
pub struct GrpcOrWeb {
    grpc: Router,
    web: Router,
}

impl GrpcOrWeb {
    /// Dispatches between `grpc` (the tonic routes as an axum router) and `web`.
    pub fn new(grpc: Router, web: Router) -> Self {
        Self { grpc, web }
    }
}

/// Whether `headers` announce a gRPC call.
fn is_grpc(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|ct| ct.starts_with("application/grpc"))
}

impl Service<Request<Body>> for GrpcOrWeb {
    type Response = Response;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<Response, Infallible>> + Send>>;

    fn poll_ready(&mut self, _cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        // axum routers are always ready (each call clones the route it takes).
        Poll::Ready(Ok(()))
    }

    fn call(&mut self, request: Request<Body>) -> Self::Future {
        let mut target = if is_grpc(request.headers()) { self.grpc.clone() } else { self.web.clone() };
        Box::pin(async move { target.call(request).await })
    }
}

#[cfg(test)]
mod tests {
    use axum::http::HeaderValue;

    use super::*;

    fn headers(authorization: Option<&'static str>) -> HeaderMap {
        let mut h = HeaderMap::new();
        if let Some(v) = authorization {
            h.insert(header::AUTHORIZATION, HeaderValue::from_static(v));
        }
        h
    }

    #[test]
    fn without_a_token_reads_are_open_and_changes_refused() {
        let auth = BearerAuth::new(None).expect("no token");
        assert_eq!(authorize(&auth, &headers(None), Access::Read), Ok(()));
        let err = authorize(&auth, &headers(Some("Bearer x")), Access::Change).expect_err("read-only");
        assert_eq!(err.status, StatusCode::FORBIDDEN);
    }

    #[test]
    fn with_a_token_everything_needs_it() {
        let auth = BearerAuth::new(Some("s3cret")).expect("valid token");
        for access in [Access::Read, Access::Change] {
            assert_eq!(authorize(&auth, &headers(Some("Bearer s3cret")), access), Ok(()));
            for wrong in [None, Some("Bearer s3cre"), Some("s3cret"), Some("Basic s3cret")] {
                let err = authorize(&auth, &headers(wrong), access).expect_err("refused");
                assert_eq!(err.status, StatusCode::UNAUTHORIZED, "{wrong:?}");
            }
        }
    }

    #[test]
    fn grpc_is_told_apart_by_content_type() {
        let mut h = HeaderMap::new();
        assert!(!is_grpc(&h));
        h.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/grpc+proto"));
        assert!(is_grpc(&h));
        h.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/json"));
        assert!(!is_grpc(&h));
    }

    #[test]
    fn status_codes_map_to_http() {
        let e = ApiError::from(tonic::Status::not_found("no study x"));
        assert_eq!(
            (e.status, e.code, e.message.as_str()),
            (StatusCode::NOT_FOUND, "NOT_FOUND", "no study x")
        );
        let e = ApiError::from(tonic::Status::resource_exhausted("too big"));
        assert_eq!(e.status, StatusCode::TOO_MANY_REQUESTS);
    }
}
