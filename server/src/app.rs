//! Assembles the server: the tuning service behind the token check, health checking, reflection
//! (v1 and v1alpha), the per-call layer, optional TLS (and mutual TLS), the transport's limits
//! (streams per connection, connections, keepalives, handshake timeout), the dashboard on the
//! same port (HTTP/1.1 and HTTP/2; see `dashboard::GrpcOrWeb`) and graceful shutdown.

use std::sync::Arc;
use std::time::Duration;

use swarmgear_proto::google::longrunning::operations_server::OperationsServer;
use swarmgear_proto::v1::study_service_server::StudyServiceServer;
use swarmgear_proto::v1::tuning_service_server::TuningServiceServer;
use swarmgear_proto::{FILE_DESCRIPTOR_SET, OPERATIONS_SERVICE_NAME, SERVICE_NAME, STUDY_SERVICE_NAME};
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tonic::service::Routes;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Identity, Server, ServerTlsConfig};
use tonic_health::ServingStatus;

use crate::auth::{BearerAuth, TokenError};
use crate::call::CallLayer;
use crate::cluster::{Cluster, ClusterConfig, ClusterError};
use crate::connections::LimitedIncoming;
use crate::dashboard::{Dashboard, GrpcOrWeb};
use crate::jobs::JobLimiter;
use crate::limits::{Limits, LimitsError};
use crate::service::{StudyApi, Tuner};
use crate::studies::Studies;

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
    /// The transport's limits and timers.
    pub transport: Transport,
    /// The deadline of a call whose client sent no `grpc-timeout`; default 3600 s (the call layer
    /// applies it, so no call runs unbounded).
    pub default_call_deadline: Duration,
    /// The study store's URL (`sqlite://PATH` or `postgres://…`); default none (no studies:
    /// the study and operations services answer FAILED_PRECONDITION).
    pub store: Option<String>,
    /// Serve the dashboard (the page and `/api/v1/…`) on the gRPC port; default true.
    pub dashboard: bool,
    /// Be one replica of several sharing the (PostgreSQL) store's studies through its job
    /// queue; default none (this process runs its studies itself).
    pub cluster: Option<ClusterConfig>,
}

/// HTTP/2 and TCP settings that bound what one client can hold open.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transport {
    /// Most concurrent HTTP/2 streams (calls) one connection may open (SETTINGS_MAX_CONCURRENT_
    /// STREAMS); default 100, gRPC's usual figure. Further calls queue in the client.
    pub max_concurrent_streams: u32,
    /// Most open connections; past it the server stops accepting until one closes (new clients
    /// wait in the kernel's backlog). Default 1024.
    pub max_connections: usize,
    /// Interval of HTTP/2 PING frames on an idle connection; default 60 s. `None` sends none.
    pub http2_keepalive_interval: Option<Duration>,
    /// How long a PING may go unanswered before the connection is closed; default 20 s.
    pub http2_keepalive_timeout: Duration,
    /// Idle time before TCP keepalive probes start (SO_KEEPALIVE); default 60 s. `None` disables.
    pub tcp_keepalive: Option<Duration>,
    /// How long a TLS handshake may take before the connection is dropped; default 10 s.
    pub tls_handshake_timeout: Duration,
    /// Largest header block a client may send (HTTP/2 SETTINGS_MAX_HEADER_LIST_SIZE); default
    /// 64 KiB, so a flood of metadata cannot cost memory before the handler runs.
    pub max_header_list_bytes: u32,
}

impl Default for Transport {
    fn default() -> Self {
        Self {
            max_concurrent_streams: 100,
            max_connections: 1024,
            http2_keepalive_interval: Some(Duration::from_secs(60)),
            http2_keepalive_timeout: Duration::from_secs(20),
            tcp_keepalive: Some(Duration::from_secs(60)),
            tls_handshake_timeout: Duration::from_secs(10),
            max_header_list_bytes: 64 * 1024,
        }
    }
}

/// A [`Transport`] or deadline setting that cannot work.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    /// A count or a duration is zero, which would refuse every call or connection.
    #[error("{name} must be greater than zero")]
    Zero {
        /// The setting's name.
        name: &'static str,
    },
}

impl Transport {
    /// Checks that every setting admits some traffic.
    pub fn validate(&self) -> Result<(), TransportError> {
        let zero = [
            ("max_concurrent_streams", self.max_concurrent_streams == 0),
            ("max_connections", self.max_connections == 0),
            ("http2_keepalive_interval", self.http2_keepalive_interval == Some(Duration::ZERO)),
            ("http2_keepalive_timeout", self.http2_keepalive_timeout.is_zero()),
            ("tcp_keepalive", self.tcp_keepalive == Some(Duration::ZERO)),
            ("tls_handshake_timeout", self.tls_handshake_timeout.is_zero()),
            ("max_header_list_bytes", self.max_header_list_bytes == 0),
        ];
        match zero.iter().find(|(_, z)| *z) {
            Some((name, _)) => Err(TransportError::Zero { name }),
            None => Ok(()),
        }
    }
}

/// A PEM certificate chain and its private key.
#[derive(Clone)]
pub struct TlsPem {
    /// Certificate chain, PEM.
    pub cert: Vec<u8>,
    /// Private key, PEM.
    pub key: Vec<u8>,
    /// CA certificate(s), PEM, that must have signed every client's certificate (mutual TLS);
    /// default none (clients are not asked for a certificate).
    pub client_ca: Option<Vec<u8>>,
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
    /// A transport setting cannot work.
    #[error("bad transport setting")]
    Transport(#[from] TransportError),
    /// The reflection service could not be built from the descriptor set.
    #[error("building the reflection service")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// The transport failed (TLS set-up or serving).
    #[error("serving gRPC")]
    Serve(#[from] tonic::transport::Error),
    /// The replica settings cannot work (no PostgreSQL store, a lease too short).
    #[error("bad replica settings")]
    Cluster(#[from] ClusterError),
    /// The listener's address could not be read.
    #[error("reading the listener's address")]
    Listener(#[from] std::io::Error),
}

/// A store URL without its password, for logs.
pub fn redact_url(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(scheme), Some(at)) if at > scheme => {
            let credentials = &url[scheme + 3..at];
            match credentials.split_once(':') {
                Some((user, _)) => format!("{}{user}:***{}", &url[..scheme + 3], &url[at..]),
                None => url.to_owned(),
            }
        }
        _ => url.to_owned(),
    }
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            limits: Limits::default(),
            token: None,
            tls: None,
            shutdown_grace: Duration::from_secs(5),
            transport: Transport::default(),
            default_call_deadline: Duration::from_secs(3600),
            store: None,
            dashboard: true,
            cluster: None,
        }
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
            .field("transport", &self.transport)
            .field("default_call_deadline", &self.default_call_deadline)
            .field("store", &self.store.as_ref().map(|u| redact_url(u)))
            .field("dashboard", &self.dashboard)
            .field("cluster", &self.cluster)
            .finish()
    }
}

impl std::fmt::Debug for TlsPem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlsPem")
            .field("cert_bytes", &self.cert.len())
            .field("client_ca", &self.client_ca.is_some())
            .finish_non_exhaustive()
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
    config.transport.validate()?;
    if config.default_call_deadline.is_zero() {
        return Err(TransportError::Zero { name: "default_call_deadline" }.into());
    }
    warn_if_exposed(&listener, &config)?;
    if let Some(cluster) = &config.cluster {
        let url = config.store.as_deref().unwrap_or("no store");
        if !(url.starts_with("postgres:") || url.starts_with("postgresql:")) {
            return Err(ClusterError::NotPostgres(redact_url(url)).into());
        }
        if cluster.lease < Duration::from_secs(1) {
            return Err(ClusterError::Lease(cluster.lease).into());
        }
    }
    let auth = BearerAuth::new(config.token.as_deref())?;
    let limits = config.limits;

    let jobs_root = CancellationToken::new();
    let jobs = JobLimiter::from_limits(&limits, jobs_root.clone());
    // A store that cannot be opened costs the studies, not the service: tuning calls go on
    // unrecorded and the study services answer with the reason.
    let (studies, store_problem) = match &config.store {
        Some(url) => {
            match open_studies(url, &jobs, limits, config.cluster, &shutdown, config.shutdown_grace).await {
                Ok(studies) => (Some(studies), None),
                Err(e) => {
                    let reason = format!("the study store {} cannot be used: {e}", redact_url(url));
                    tracing::error!("{reason}; serving without studies");
                    (None, Some(reason))
                }
            }
        }
        None => (None, None),
    };
    let tuner = Tuner::new(limits, jobs).with_studies(studies.clone());
    let tuning = TuningServiceServer::new(tuner.clone())
        .max_decoding_message_size(limits.max_message_bytes)
        .max_encoding_message_size(limits.max_message_bytes);
    let study_api = StudyApi::new(studies, store_problem);
    let dashboard =
        config.dashboard.then(|| Dashboard { studies: study_api.clone(), tuner, auth: auth.clone() });
    let study_service = StudyServiceServer::new(study_api.clone())
        .max_decoding_message_size(limits.max_message_bytes)
        .max_encoding_message_size(limits.max_message_bytes);
    let operations = OperationsServer::new(study_api)
        .max_decoding_message_size(limits.max_message_bytes)
        .max_encoding_message_size(limits.max_message_bytes);

    let (reporter, health) = tonic_health::server::health_reporter();
    for name in [SERVICE_NAME, STUDY_SERVICE_NAME, OPERATIONS_SERVICE_NAME] {
        reporter.set_service_status(name, ServingStatus::Serving).await;
    }

    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_v1 = reflection().build_v1()?;
    let reflection_v1alpha = reflection().build_v1alpha()?;

    let transport = config.transport;
    let mut builder = Server::builder()
        .max_concurrent_streams(transport.max_concurrent_streams)
        .http2_keepalive_interval(transport.http2_keepalive_interval)
        .http2_keepalive_timeout(Some(transport.http2_keepalive_timeout))
        .http2_max_header_list_size(transport.max_header_list_bytes);
    if let Some(tls) = &config.tls {
        // tonic's acceptor runs each handshake under this timeout on the connection's own task,
        // so a client that opens a socket and never speaks TLS holds one connection place for
        // at most that long (and never blocks the accept loop).
        let mut tls_config = ServerTlsConfig::new()
            .identity(Identity::from_pem(&tls.cert, &tls.key))
            .timeout(transport.tls_handshake_timeout);
        if let Some(ca) = &tls.client_ca {
            tls_config = tls_config.client_ca_root(Certificate::from_pem(ca));
        }
        builder = builder.tls_config(tls_config)?;
    }
    let grpc = Routes::new(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(InterceptedService::new(tuning, auth.clone()))
        .add_service(InterceptedService::new(study_service, auth.clone()))
        .add_service(InterceptedService::new(operations, auth));
    let routes = match dashboard {
        // Browsers speak HTTP/1.1 (and HTTP/2 only over TLS): accept both on the one port.
        Some(dashboard) => {
            builder = builder.accept_http1(true);
            let web = crate::dashboard::router(dashboard);
            let both = GrpcOrWeb::new(grpc.into_axum_router(), web);
            Routes::from(axum::Router::new().fallback_service(both))
        }
        None => grpc,
    };
    let router = builder
        .layer(CallLayer::new().with_default_deadline(config.default_call_deadline))
        .add_routes(routes);

    tracing::info!(
        limits = %limits,
        tls = config.tls.is_some(),
        mutual_tls = config.tls.as_ref().is_some_and(|t| t.client_ca.is_some()),
        token = config.token.is_some(),
        max_concurrent_streams = transport.max_concurrent_streams,
        max_connections = transport.max_connections,
        dashboard = config.dashboard,
        "serving swarmgear.v1.TuningService"
    );

    let grace = config.shutdown_grace;
    let drain = {
        let shutdown = shutdown.clone();
        let jobs_root = jobs_root.clone();
        async move {
            shutdown.cancelled().await;
            tracing::info!(grace_s = grace.as_secs_f64(), "shutting down: no new connections");
            for name in [SERVICE_NAME, STUDY_SERVICE_NAME, OPERATIONS_SERVICE_NAME] {
                reporter.set_service_status(name, ServingStatus::NotServing).await;
            }
            reporter.set_service_status("", ServingStatus::NotServing).await;
            tokio::spawn(async move {
                tokio::time::sleep(grace).await;
                jobs_root.cancel();
            });
        }
    };
    // TCP_NODELAY: without it small unary replies wait for the peer's delayed ACK (~40 ms each).
    let incoming = tonic::transport::server::TcpIncoming::from(listener)
        .with_nodelay(Some(true))
        .with_keepalive(transport.tcp_keepalive);
    let incoming = LimitedIncoming::new(incoming, transport.max_connections);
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

/// Opens the store (as a replica: joins its queue) and resumes its unfinished studies.
async fn open_studies(
    url: &str,
    jobs: &JobLimiter,
    limits: Limits,
    cluster: Option<ClusterConfig>,
    shutdown: &CancellationToken,
    grace: Duration,
) -> Result<Studies, ClusterError> {
    let studies = match cluster {
        None => {
            let store = swarmgear_store::open(url).await?;
            tracing::info!(store = %redact_url(url), backend = store.backend(), "study store open");
            Studies::new(store, jobs.clone(), limits)
        }
        Some(config) => {
            let pg = swarmgear_store::postgres::PgStore::open(url).await?;
            tracing::info!(store = %redact_url(url), backend = "postgres", "study store open (shared)");
            let store: Arc<dyn swarmgear_store::Store> = Arc::new(pg.clone());
            let cluster =
                Cluster::start(url, &pg, jobs.clone(), limits, config, shutdown.clone(), grace).await?;
            Studies::new(store, jobs.clone(), limits).with_cluster(cluster)
        }
    };
    let resumed = studies.resume_unfinished().await?;
    if resumed > 0 {
        tracing::info!(resumed, "resumed unfinished studies");
    }
    Ok(studies)
}

/// Time between cancelling the jobs left at the end of the grace period and closing the
/// connections, so their callers receive CANCELLED rather than a reset stream.
const CANCELLED_JOBS_ANSWER: Duration = Duration::from_millis(500);

/// The start-up warning for a server reachable from other machines with its traffic in clear
/// text or its service open to anyone (a mutual-TLS client certificate counts as a credential).
fn warn_if_exposed(listener: &TcpListener, config: &ServerConfig) -> Result<(), ServeError> {
    let addr = listener.local_addr()?;
    if addr.ip().is_loopback() {
        return Ok(());
    }
    if config.tls.is_none() {
        tracing::warn!(
            %addr,
            "{EXPOSED_WARNING}: listening on a non-loopback address without TLS (--tls-cert/--tls-key): \
             requests, results and any bearer token cross the network in clear text"
        );
    }
    let client_certs = config.tls.as_ref().is_some_and(|t| t.client_ca.is_some());
    if config.token.is_none() && !client_certs {
        tracing::warn!(
            %addr,
            "{EXPOSED_WARNING}: listening on a non-loopback address without a token (--token/--token-file) \
             or client certificates (--tls-client-ca): anyone who reaches the port can run jobs"
        );
    }
    Ok(())
}

/// The start of the exposure warnings (tests look for it on stderr).
pub const EXPOSED_WARNING: &str = "insecure exposure";
