//! Assembles the server: the tuning service behind the token check, health checking, reflection
//! (v1 and v1alpha), the per-call layer, optional TLS, and graceful shutdown.

use std::time::Duration;

use swarmgear_proto::v1::tuning_service_server::TuningServiceServer;
use swarmgear_proto::{FILE_DESCRIPTOR_SET, SERVICE_NAME};
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Identity, Server, ServerTlsConfig};
use tonic_health::ServingStatus;

use crate::auth::{BearerAuth, TokenError};
use crate::call::CallLayer;
use crate::jobs::JobLimiter;
use crate::limits::{Limits, LimitsError};
use crate::service::Tuner;

/// Everything the server is started with. Plain data, filled from flags and environment.
#[derive(Clone)]
pub struct ServerConfig {
    /// Request limits; default [`Limits::default`].
    pub limits: Limits,
    /// Bearer token required on `TuningService` calls; default none (no check).
    pub token: Option<String>,
    /// PEM certificate chain and private key; default none (plaintext HTTP/2).
    pub tls: Option<TlsPem>,
    /// After SIGINT/SIGTERM, how long running calls may finish before their jobs are cancelled;
    /// default 5 s.
    pub shutdown_grace: Duration,
}

/// A PEM certificate chain and its private key.
#[derive(Clone)]
pub struct TlsPem {
    /// Certificate chain, PEM.
    pub cert: Vec<u8>,
    /// Private key, PEM.
    pub key: Vec<u8>,
}

/// Why the server could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The limits cannot work.
    #[error("bad limits")]
    Limits(#[from] LimitsError),
    /// The bearer token cannot work.
    #[error("bad bearer token")]
    Token(#[from] TokenError),
    /// The reflection service could not be built from the descriptor set.
    #[error("building the reflection service")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// The transport failed (TLS set-up or serving).
    #[error("serving gRPC")]
    Transport(#[from] tonic::transport::Error),
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self { limits: Limits::default(), token: None, tls: None, shutdown_grace: Duration::from_secs(5) }
    }
}

impl std::fmt::Debug for ServerConfig {
    // The token and the key are secrets: show only whether they are set.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServerConfig")
            .field("limits", &self.limits)
            .field("token", &self.token.as_ref().map(|_| "<set>"))
            .field("tls", &self.tls.as_ref().map(|_| "<set>"))
            .field("shutdown_grace", &self.shutdown_grace)
            .finish()
    }
}

impl std::fmt::Debug for TlsPem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlsPem").field("cert_bytes", &self.cert.len()).finish_non_exhaustive()
    }
}

/// Serves on `listener` until `shutdown` is cancelled, then stops accepting, reports
/// NOT_SERVING, lets running calls finish for the grace period, cancels what is left and returns.
pub async fn serve(
    listener: TcpListener,
    config: ServerConfig,
    shutdown: CancellationToken,
) -> Result<(), ServeError> {
    config.limits.validate()?;
    let auth = BearerAuth::new(config.token.as_deref())?;
    let limits = config.limits;

    let jobs_root = CancellationToken::new();
    let tuner = Tuner::new(limits, JobLimiter::from_limits(&limits, jobs_root.clone()));
    let tuning = TuningServiceServer::new(tuner)
        .max_decoding_message_size(limits.max_message_bytes)
        .max_encoding_message_size(limits.max_message_bytes);

    let (reporter, health) = tonic_health::server::health_reporter();
    reporter.set_service_status(SERVICE_NAME, ServingStatus::Serving).await;

    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_v1 = reflection().build_v1()?;
    let reflection_v1alpha = reflection().build_v1alpha()?;

    let mut builder = Server::builder();
    if let Some(tls) = &config.tls {
        builder =
            builder.tls_config(ServerTlsConfig::new().identity(Identity::from_pem(&tls.cert, &tls.key)))?;
    }
    let router = builder
        .layer(CallLayer::new())
        .add_service(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(InterceptedService::new(tuning, auth));

    tracing::info!(
        limits = %limits,
        tls = config.tls.is_some(),
        token = config.token.is_some(),
        "serving swarmgear.v1.TuningService"
    );

    let grace = config.shutdown_grace;
    let drain = {
        let shutdown = shutdown.clone();
        let jobs_root = jobs_root.clone();
        async move {
            shutdown.cancelled().await;
            tracing::info!(grace_s = grace.as_secs_f64(), "shutting down: no new connections");
            reporter.set_service_status(SERVICE_NAME, ServingStatus::NotServing).await;
            reporter.set_service_status("", ServingStatus::NotServing).await;
            tokio::spawn(async move {
                tokio::time::sleep(grace).await;
                jobs_root.cancel();
            });
        }
    };
    // TCP_NODELAY: without it small unary replies wait for the peer's delayed ACK (~40 ms each).
    let incoming = tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true));
    let served = router.serve_with_incoming_shutdown(incoming, drain);
    // A graceful drain waits for every connection to close, and an idle client may keep its
    // connection open for ever: past the grace period (plus time for cancelled jobs to answer)
    // the server stops anyway, dropping what is left.
    let forced = async {
        shutdown.cancelled().await;
        tokio::time::sleep(grace + CANCELLED_JOBS_ANSWER).await;
    };
    let result = tokio::select! {
        served = served => served,
        () = forced => {
            tracing::warn!("connections still open after the grace period; closing them");
            Ok(())
        }
    };
    jobs_root.cancel();
    tracing::info!("stopped");
    Ok(result?)
}

/// Time between cancelling the jobs left at the end of the grace period and closing the
/// connections, so their callers receive CANCELLED rather than a reset stream.
const CANCELLED_JOBS_ANSWER: Duration = Duration::from_millis(500);
