//! The per-call tower layer: a request id and tracing span for every call, the client's deadline
//! (`grpc-timeout`) turned into `DEADLINE_EXCEEDED`, a panicking handler turned into `INTERNAL`,
//! and tonic's message-size error reported as `RESOURCE_EXHAUSTED`.

use std::future::Future;
use std::panic::AssertUnwindSafe;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::time::Instant;
use tonic::Status;
use tonic::codegen::http::{self, HeaderMap, HeaderValue};
use tower::{Layer, Service};
use tracing::Instrument;

/// The id of one call: the client's `x-request-id` when it sent a usable one, else a counter.
/// Handlers find it in the request's extensions; it is echoed in the `x-request-id` response header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RequestId(pub Arc<str>);

/// When the client's deadline passes (from its `grpc-timeout` header), as a tokio instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Deadline(pub Instant);

/// The layer to install with `Server::builder().layer(CallLayer::new())`.
#[derive(Debug, Clone, Default)]
pub struct CallLayer {
    next_id: Arc<AtomicU64>,
    default_deadline: Option<Duration>,
}

/// The service [`CallLayer`] wraps around the router.
#[derive(Debug, Clone)]
pub struct CallService<S> {
    inner: S,
    next_id: Arc<AtomicU64>,
    default_deadline: Option<Duration>,
}

/// The header carrying the request id both ways.
pub const REQUEST_ID_HEADER: &str = "x-request-id";

/// How much earlier than the client's deadline the server answers `DEADLINE_EXCEEDED`: tonic's
/// client-side timer on the same header answers `CANCELLED` at the deadline, so ours must arrive
/// first. 2 ms and 10 ms both lost that race on a loaded two-core machine (the timer fired ~4 ms
/// late and the answer took a few ms more to reach the client); 20 ms wins it, and a job that
/// would need the last 20 ms of its deadline could not have returned its result in time anyway.
const DEADLINE_LEAD: Duration = Duration::from_millis(20);

impl CallLayer {
    /// A layer whose generated ids count from 1.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// The same layer, giving every call that sends no `grpc-timeout` this deadline, so no call
    /// can hold a job slot for ever.
    #[must_use]
    pub fn with_default_deadline(mut self, deadline: Duration) -> Self {
        self.default_deadline = Some(deadline);
        self
    }
}

impl<S> Layer<S> for CallLayer {
    type Service = CallService<S>;

    fn layer(&self, inner: S) -> Self::Service {
        CallService { inner, next_id: Arc::clone(&self.next_id), default_deadline: self.default_deadline }
    }
}

impl<S, B> Service<http::Request<B>> for CallService<S>
where
    S: Service<http::Request<B>, Response = http::Response<tonic::body::Body>> + Clone + Send + 'static,
    S::Future: Send + 'static,
    B: Send + 'static,
{
    type Response = http::Response<tonic::body::Body>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut req: http::Request<B>) -> Self::Future {
        let id = request_id(req.headers(), &self.next_id);
        let timeout = parse_grpc_timeout(req.headers()).or(self.default_deadline);
        let deadline = timeout.map(|t| Instant::now() + t.saturating_sub(DEADLINE_LEAD));
        req.extensions_mut().insert(id.clone());
        if let Some(d) = deadline {
            req.extensions_mut().insert(Deadline(d));
        }
        let method = req.uri().path().to_owned();
        let span = tracing::info_span!("rpc", request_id = %id.0, method = %method);

        // The readied service is the one to call; a fresh clone takes its place (tower's rule).
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        let future = inner.call(req);

        Box::pin(
            async move {
                let started = std::time::Instant::now();
                tracing::debug!(timeout_ms = timeout.map(|t| t.as_millis() as u64), "call started");
                let guarded = CatchUnwind(Box::pin(future));
                let outcome = match deadline {
                    Some(d) => match tokio::time::timeout_at(d, guarded).await {
                        Ok(outcome) => outcome,
                        Err(_) => {
                            Ok(Ok(Status::deadline_exceeded("the client's deadline passed").into_http()))
                        }
                    },
                    None => guarded.await,
                };
                let mut response = match outcome {
                    Ok(result) => result?,
                    Err(panic) => {
                        tracing::error!(panic = %panic, "handler panicked");
                        Status::internal(format!("internal error (request id {}): the handler failed", id.0))
                            .into_http()
                    }
                };
                remap_message_size(response.headers_mut());
                if let Ok(value) = HeaderValue::from_str(&id.0) {
                    response.headers_mut().insert(REQUEST_ID_HEADER, value);
                }
                let code = response.headers().get("grpc-status").and_then(|v| v.to_str().ok()).unwrap_or("0");
                let elapsed_ms = started.elapsed().as_secs_f64() * 1e3;
                // One line per refused or failed call; successful ones only at debug level (at
                // 10 000 calls/s a line each would cost more than the calls).
                match code {
                    "0" => tracing::debug!(grpc_status = code, elapsed_ms, "call answered"),
                    "2" | "13" => tracing::warn!(grpc_status = code, elapsed_ms, "call answered"),
                    _ => tracing::info!(grpc_status = code, elapsed_ms, "call answered"),
                }
                Ok(response)
            }
            .instrument(span),
        )
    }
}

/// Polls a future, turning a panic into an `Err` with the panic's message.
struct CatchUnwind<F>(Pin<Box<F>>);

impl<F: Future> Future for CatchUnwind<F> {
    type Output = Result<F::Output, String>;

    fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let inner = self.0.as_mut();
        match std::panic::catch_unwind(AssertUnwindSafe(|| inner.poll(cx))) {
            Ok(Poll::Ready(value)) => Poll::Ready(Ok(value)),
            Ok(Poll::Pending) => Poll::Pending,
            Err(payload) => Poll::Ready(Err(panic_message(payload.as_ref()))),
        }
    }
}

/// The text of a panic payload (`&str` or `String`), or a placeholder for other payloads.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a non-string panic payload".to_owned()
    }
}

/// The client's request id if it is short printable ASCII, else the next counter value.
fn request_id(headers: &HeaderMap, next: &AtomicU64) -> RequestId {
    let from_client = headers
        .get(REQUEST_ID_HEADER)
        .and_then(|v| v.to_str().ok())
        .filter(|s| !s.is_empty() && s.len() <= 64 && s.bytes().all(|b| b.is_ascii_graphic()));
    match from_client {
        Some(s) => RequestId(Arc::from(s)),
        None => RequestId(Arc::from(format!("{}", next.fetch_add(1, Ordering::Relaxed) + 1))),
    }
}

/// Parses a `grpc-timeout` header: 1 to 8 ASCII digits and a unit `H M S m u n`
/// (gRPC over HTTP/2, "Timeout"). A malformed header counts as absent, as tonic treats it.
pub fn parse_grpc_timeout(headers: &HeaderMap) -> Option<Duration> {
    let value = headers.get("grpc-timeout")?.to_str().ok()?;
    let (digits, unit) = value.split_at(value.len().checked_sub(1)?);
    if digits.is_empty() || digits.len() > 8 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n * 3600),
        "M" => Duration::from_secs(n * 60),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

/// tonic rejects an over-size request with `OUT_OF_RANGE`; gRPC's convention (and this service's
/// contract) for a message over the receive limit is `RESOURCE_EXHAUSTED`.
fn remap_message_size(headers: &mut HeaderMap) {
    let over_size = headers.get("grpc-status").is_some_and(|v| v == "11")
        && headers.get("grpc-message").and_then(|v| v.to_str().ok()).is_some_and(|m| {
            m.contains("decoded%20message%20length%20too%20large")
                || m.contains("decoded message length too large")
        });
    if over_size {
        headers.insert("grpc-status", HeaderValue::from_static("8"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &'static str)]) -> HeaderMap {
        let mut map = HeaderMap::new();
        for (k, v) in pairs {
            map.insert(*k, HeaderValue::from_static(v));
        }
        map
    }

    #[test]
    fn grpc_timeout_units_parse() {
        let t = |v| parse_grpc_timeout(&headers(&[("grpc-timeout", v)]));
        assert_eq!(t("50m"), Some(Duration::from_millis(50)));
        assert_eq!(t("2S"), Some(Duration::from_secs(2)));
        assert_eq!(t("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(t("3M"), Some(Duration::from_secs(180)));
        assert_eq!(t("7u"), Some(Duration::from_micros(7)));
        assert_eq!(t("9n"), Some(Duration::from_nanos(9)));
    }

    #[test]
    fn malformed_grpc_timeout_is_absent() {
        let t = |v| parse_grpc_timeout(&headers(&[("grpc-timeout", v)]));
        assert_eq!(t("m"), None);
        assert_eq!(t("123456789m"), None, "more than 8 digits");
        assert_eq!(t("5x"), None);
        assert_eq!(t("-5m"), None);
        assert_eq!(parse_grpc_timeout(&HeaderMap::new()), None);
    }

    #[test]
    fn request_id_prefers_a_clean_client_value() {
        let next = AtomicU64::new(0);
        assert_eq!(request_id(&headers(&[("x-request-id", "abc-1")]), &next).0.as_ref(), "abc-1");
        assert_eq!(request_id(&HeaderMap::new(), &next).0.as_ref(), "1");
        assert_eq!(request_id(&headers(&[("x-request-id", "has space")]), &next).0.as_ref(), "2");
    }

    #[test]
    fn only_the_decode_size_error_is_remapped() {
        let mut h = headers(&[
            ("grpc-status", "11"),
            ("grpc-message", "Error, decoded message length too large: found 9 bytes"),
        ]);
        remap_message_size(&mut h);
        assert_eq!(h["grpc-status"], "8");
        let mut h = headers(&[("grpc-status", "11"), ("grpc-message", "value out of range")]);
        remap_message_size(&mut h);
        assert_eq!(h["grpc-status"], "11");
    }

    #[tokio::test]
    async fn a_panicking_future_becomes_an_error() {
        let caught = CatchUnwind(Box::pin(async { panic!("boom") })).await;
        let caught: Result<(), String> = caught;
        assert_eq!(caught, Err("boom".to_owned()));
        let fine = CatchUnwind(Box::pin(async { 7 })).await;
        assert_eq!(fine, Ok(7));
    }
}
