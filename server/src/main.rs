//! `swarmgear-server`: serves `swarmgear.v1.TuningService` over gRPC. Prints
//! `listening on ADDR` as its first stdout line (so a test can start it on port 0), logs to stderr.

use std::io::{IsTerminal, Write};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, ValueEnum};
use swarmgear_server::app::{ServerConfig, TlsPem, Transport, TransportError, serve};
use swarmgear_server::limits::Limits;
use tokio_util::sync::CancellationToken;
use tracing_subscriber::EnvFilter;

/// The SwarmGear tuning service (gRPC).
#[derive(Debug, Parser)]
#[command(name = "swarmgear-server", version, about)]
struct Args {
    /// Address to listen on; port 0 picks a free port (the bound address is printed).
    #[arg(long, env = "SWARMGEAR_ADDR", default_value = "127.0.0.1:50051")]
    addr: SocketAddr,
    /// Require `authorization: Bearer TOKEN` on TuningService calls.
    #[arg(long, env = "SWARMGEAR_TOKEN", hide_env_values = true, conflicts_with = "token_file")]
    token: Option<String>,
    /// Read the bearer token from this file (one trailing newline is dropped), so it does not
    /// appear in the process list; excludes --token.
    #[arg(long, env = "SWARMGEAR_TOKEN_FILE")]
    token_file: Option<PathBuf>,
    /// PEM certificate chain for TLS (with --tls-key).
    #[arg(long, env = "SWARMGEAR_TLS_CERT", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// PEM private key for TLS (with --tls-cert).
    #[arg(long, env = "SWARMGEAR_TLS_KEY", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// PEM CA certificate(s): require every client to present a certificate signed by one
    /// (mutual TLS; needs --tls-cert/--tls-key).
    #[arg(long, env = "SWARMGEAR_TLS_CLIENT_CA", requires = "tls_cert")]
    tls_client_ca: Option<PathBuf>,
    /// Seconds a TLS handshake may take before the connection is dropped.
    #[arg(long, env = "SWARMGEAR_TLS_HANDSHAKE_TIMEOUT_S", default_value_t = secs(Transport::default().tls_handshake_timeout))]
    tls_handshake_timeout_s: f64,
    /// Most concurrent calls (HTTP/2 streams) on one connection.
    #[arg(long, env = "SWARMGEAR_MAX_CONCURRENT_STREAMS", default_value_t = Transport::default().max_concurrent_streams)]
    max_concurrent_streams: u32,
    /// Most open connections; further clients wait until one closes.
    #[arg(long, env = "SWARMGEAR_MAX_CONNECTIONS", default_value_t = Transport::default().max_connections)]
    max_connections: usize,
    /// Seconds between HTTP/2 keepalive PINGs; 0 sends none.
    #[arg(long, env = "SWARMGEAR_HTTP2_KEEPALIVE_INTERVAL_S", default_value_t = 60.0)]
    http2_keepalive_interval_s: f64,
    /// Seconds a keepalive PING may go unanswered before the connection is closed.
    #[arg(long, env = "SWARMGEAR_HTTP2_KEEPALIVE_TIMEOUT_S", default_value_t = secs(Transport::default().http2_keepalive_timeout))]
    http2_keepalive_timeout_s: f64,
    /// Seconds of idleness before TCP keepalive probes; 0 disables them.
    #[arg(long, env = "SWARMGEAR_TCP_KEEPALIVE_S", default_value_t = 60.0)]
    tcp_keepalive_s: f64,
    /// Largest header block (metadata) a client may send, bytes.
    #[arg(long, env = "SWARMGEAR_MAX_HEADER_LIST_BYTES", default_value_t = Transport::default().max_header_list_bytes)]
    max_header_list_bytes: u32,
    /// Seconds a call may run when its client sent no deadline (grpc-timeout).
    #[arg(long, env = "SWARMGEAR_DEFAULT_CALL_DEADLINE_S", default_value_t = secs(ServerConfig::default().default_call_deadline))]
    default_call_deadline_s: f64,
    /// Largest request or response message, bytes.
    #[arg(long, env = "SWARMGEAR_MAX_MESSAGE_BYTES", default_value_t = Limits::default().max_message_bytes)]
    max_message_bytes: usize,
    /// Most leader trajectory samples (explicit or generated).
    #[arg(long, env = "SWARMGEAR_MAX_TRAJECTORY_SAMPLES", default_value_t = Limits::default().max_trajectory_samples)]
    max_trajectory_samples: usize,
    /// Most followers in one request.
    #[arg(long, env = "SWARMGEAR_MAX_FOLLOWERS", default_value_t = Limits::default().max_followers)]
    max_followers: usize,
    /// Most calls outside the small lane (tunings, long simulations) running at once.
    #[arg(long, env = "SWARMGEAR_MAX_CONCURRENT_JOBS", default_value_t = Limits::default().max_concurrent_jobs)]
    max_concurrent_jobs: usize,
    /// Most calls outside the small lane waiting for a slot (then RESOURCE_EXHAUSTED).
    #[arg(long, env = "SWARMGEAR_MAX_QUEUED_JOBS", default_value_t = Limits::default().max_queued_jobs)]
    max_queued_jobs: usize,
    /// Most small calls (predicted CPU ≤ --small-call-cpu-s) running at once.
    #[arg(long, env = "SWARMGEAR_MAX_SMALL_CALLS", default_value_t = Limits::default().max_small_calls)]
    max_small_calls: usize,
    /// Predicted CPU seconds up to which a call runs in the small lane.
    #[arg(long, env = "SWARMGEAR_SMALL_CALL_CPU_S", default_value_t = Limits::default().small_call_cpu_s)]
    small_call_cpu_s: f64,
    /// Most simulator evaluations one call's searches may make.
    #[arg(long, env = "SWARMGEAR_MAX_EVALUATIONS", default_value_t = Limits::default().max_evaluations)]
    max_evaluations: u64,
    /// Most predicted CPU seconds of one call.
    #[arg(long, env = "SWARMGEAR_MAX_CALL_CPU_S", default_value_t = Limits::default().max_call_cpu_s)]
    max_call_cpu_s: f64,
    /// Most predicted memory of one call, bytes.
    #[arg(long, env = "SWARMGEAR_MAX_CALL_MEMORY_BYTES", default_value_t = Limits::default().max_call_memory_bytes)]
    max_call_memory_bytes: u64,
    /// Predicted memory of all admitted calls together, bytes.
    #[arg(long, env = "SWARMGEAR_MAX_TOTAL_MEMORY_BYTES", default_value_t = Limits::default().max_total_memory_bytes)]
    max_total_memory_bytes: u64,
    /// Seconds running calls may finish after SIGINT/SIGTERM before their jobs are cancelled.
    #[arg(long, env = "SWARMGEAR_SHUTDOWN_GRACE_S", default_value_t = 5.0)]
    shutdown_grace_s: f64,
    /// Log format on stderr (filter with RUST_LOG, default info).
    #[arg(long, env = "SWARMGEAR_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    /// Study store: `sqlite://PATH` (embedded; created when missing) or
    /// `postgres://USER@HOST:PORT/DB` (shared). Default: the SQLite file
    /// `$SWARMGEAR_HOME/studies.db` (else `$XDG_DATA_HOME/swarmgear/`, else
    /// `~/.local/share/swarmgear/`). Unfinished studies resume at start-up.
    #[arg(long, env = "SWARMGEAR_STORE", conflicts_with = "no_store")]
    store: Option<String>,
    /// Run without a study store: tunings are not recorded and the study and operations
    /// services answer FAILED_PRECONDITION.
    #[arg(long, env = "SWARMGEAR_NO_STORE")]
    no_store: bool,
    /// Do not serve the dashboard (the page at `/` and the JSON API under `/api/v1/`) on the
    /// gRPC port; the port then speaks HTTP/2 gRPC only.
    #[arg(long, env = "SWARMGEAR_NO_DASHBOARD")]
    no_dashboard: bool,
    /// Be one replica of several sharing a `postgres://` store: run this many of the shared
    /// queue's work units at once (0: serve and plan, run none). Without it this process runs
    /// its studies itself.
    #[arg(long, env = "SWARMGEAR_WORKERS")]
    workers: Option<usize>,
    /// Seconds a replica may miss heartbeats before its units are run by the others (with
    /// --workers); cancellation reaches running units within one lease.
    #[arg(long, env = "SWARMGEAR_LEASE_S", default_value_t = 10.0, requires = "workers")]
    lease_s: f64,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    init_tracing(args.log_format);
    match run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarmgear-server: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// A default duration as the seconds a flag shows.
fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

/// Seconds from a flag: finite, ≥ 0 and (unless `zero_ok`) > 0.
fn duration_flag(name: &str, value: f64, zero_ok: bool) -> anyhow::Result<Duration> {
    if !(value.is_finite() && (0.0..=1e9).contains(&value)) || (!zero_ok && value == 0.0) {
        let bound = if zero_ok { ">= 0" } else { "> 0" };
        anyhow::bail!("--{name} must be a finite number of seconds {bound} (at most 1e9), got {value}");
    }
    Ok(Duration::from_secs_f64(value))
}

/// Seconds from a flag where 0 means "off".
fn optional_duration_flag(name: &str, value: f64) -> anyhow::Result<Option<Duration>> {
    let d = duration_flag(name, value, true)?;
    Ok((!d.is_zero()).then_some(d))
}

/// The token in a `--token-file`: its contents without one trailing newline (`\n` or `\r\n`);
/// an empty token is refused rather than silently disabling the check.
fn read_token_file(path: &std::path::Path) -> anyhow::Result<String> {
    let raw =
        std::fs::read_to_string(path).with_context(|| format!("reading --token-file {}", path.display()))?;
    let token = raw.strip_suffix('\n').map_or(raw.as_str(), |t| t.strip_suffix('\r').unwrap_or(t));
    if token.is_empty() {
        anyhow::bail!("--token-file {} is empty", path.display());
    }
    Ok(token.to_owned())
}

fn run(args: Args) -> anyhow::Result<()> {
    let shutdown_grace = duration_flag("shutdown-grace-s", args.shutdown_grace_s, true)?;
    let transport = Transport {
        max_concurrent_streams: args.max_concurrent_streams,
        max_connections: args.max_connections,
        http2_keepalive_interval: optional_duration_flag(
            "http2-keepalive-interval-s",
            args.http2_keepalive_interval_s,
        )?,
        http2_keepalive_timeout: duration_flag(
            "http2-keepalive-timeout-s",
            args.http2_keepalive_timeout_s,
            false,
        )?,
        tcp_keepalive: optional_duration_flag("tcp-keepalive-s", args.tcp_keepalive_s)?,
        tls_handshake_timeout: duration_flag("tls-handshake-timeout-s", args.tls_handshake_timeout_s, false)?,
        max_header_list_bytes: args.max_header_list_bytes,
    };
    transport.validate().map_err(|e| {
        let TransportError::Zero { name } = &e;
        anyhow::anyhow!("--{}: {e}", name.replace('_', "-"))
    })?;
    let default_call_deadline =
        duration_flag("default-call-deadline-s", args.default_call_deadline_s, false)?;
    let token = match (&args.token, &args.token_file) {
        (_, Some(path)) => Some(read_token_file(path)?),
        (token, None) => token.clone(),
    };
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(cert), Some(key)) => Some(TlsPem {
            cert: std::fs::read(cert).with_context(|| format!("reading --tls-cert {}", cert.display()))?,
            key: std::fs::read(key).with_context(|| format!("reading --tls-key {}", key.display()))?,
            client_ca: match &args.tls_client_ca {
                Some(ca) => Some(
                    std::fs::read(ca).with_context(|| format!("reading --tls-client-ca {}", ca.display()))?,
                ),
                None => None,
            },
        }),
        _ => None,
    };
    let config = ServerConfig {
        limits: Limits {
            max_message_bytes: args.max_message_bytes,
            max_trajectory_samples: args.max_trajectory_samples,
            max_followers: args.max_followers,
            max_concurrent_jobs: args.max_concurrent_jobs,
            max_queued_jobs: args.max_queued_jobs,
            max_small_calls: args.max_small_calls,
            small_call_cpu_s: args.small_call_cpu_s,
            max_evaluations: args.max_evaluations,
            max_call_cpu_s: args.max_call_cpu_s,
            max_call_memory_bytes: args.max_call_memory_bytes,
            max_total_memory_bytes: args.max_total_memory_bytes,
        },
        token,
        tls,
        shutdown_grace,
        transport,
        default_call_deadline,
        store: if args.no_store {
            None
        } else {
            Some(match &args.store {
                Some(url) => url.clone(),
                None => swarmgear_store::default_url().context("choosing the default study store")?,
            })
        },
        dashboard: !args.no_dashboard,
        cluster: match args.workers {
            Some(workers) => Some(swarmgear_server::cluster::ClusterConfig {
                workers,
                lease: duration_flag("lease-s", args.lease_s, false)?,
            }),
            None => None,
        },
    };
    config.limits.validate().context("checking the limits")?;

    let runtime = tokio::runtime::Runtime::new().context("starting the tokio runtime")?;
    let served = runtime.block_on(async move {
        // Handlers first, then the address: a SIGTERM sent as soon as the address is printed
        // must find them installed (else the default action kills the process at once).
        let signals = Signals::install().context("installing the SIGINT/SIGTERM handlers")?;
        let listener = tokio::net::TcpListener::bind(args.addr)
            .await
            .with_context(|| format!("binding {}", args.addr))?;
        let bound = listener.local_addr().context("reading the bound address")?;
        let mut stdout = std::io::stdout().lock();
        writeln!(stdout, "listening on {bound}")
            .and_then(|()| stdout.flush())
            .context("writing to stdout")?;
        drop(stdout);

        let shutdown = CancellationToken::new();
        tokio::spawn(signals.stop_on_signal(shutdown.clone()));
        serve(listener, config, shutdown).await.context("running the server")
    });
    // `serve` has returned, past the grace period if it had to wait: a blocking job that ignored
    // its cancellation must not keep the process alive (dropping a runtime waits for its
    // blocking tasks without bound).
    runtime.shutdown_timeout(Duration::from_millis(100));
    served
}

/// The SIGINT and SIGTERM handlers, installed before the server announces its address.
struct Signals {
    #[cfg(unix)]
    interrupt: tokio::signal::unix::Signal,
    #[cfg(unix)]
    terminate: tokio::signal::unix::Signal,
}

impl Signals {
    #[cfg(unix)]
    fn install() -> std::io::Result<Self> {
        use tokio::signal::unix::{SignalKind, signal};
        Ok(Self { interrupt: signal(SignalKind::interrupt())?, terminate: signal(SignalKind::terminate())? })
    }

    #[cfg(not(unix))]
    fn install() -> std::io::Result<Self> {
        Ok(Self {})
    }

    /// Cancels `shutdown` on SIGINT or SIGTERM.
    #[cfg(unix)]
    async fn stop_on_signal(mut self, shutdown: CancellationToken) {
        tokio::select! {
            _ = self.interrupt.recv() => tracing::info!("SIGINT received"),
            _ = self.terminate.recv() => tracing::info!("SIGTERM received"),
        }
        shutdown.cancel();
    }

    /// Cancels `shutdown` on Ctrl-C.
    #[cfg(not(unix))]
    async fn stop_on_signal(self, shutdown: CancellationToken) {
        if tokio::signal::ctrl_c().await.is_ok() {
            tracing::info!("Ctrl-C received");
        }
        shutdown.cancel();
    }
}

fn init_tracing(format: LogFormat) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal());
    match format {
        LogFormat::Text => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
}
