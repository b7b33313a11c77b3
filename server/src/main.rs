//! `swarmgear-server`: serves `swarmgear.v1.TuningService` over gRPC. Prints
//! `listening on ADDR` as its first stdout line (so a test can start it on port 0), logs to stderr.

use std::io::{IsTerminal, Write};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, ValueEnum};
use swarmgear_server::app::{ServerConfig, TlsPem, serve};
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
    #[arg(long, env = "SWARMGEAR_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// PEM certificate chain for TLS (with --tls-key).
    #[arg(long, env = "SWARMGEAR_TLS_CERT", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// PEM private key for TLS (with --tls-cert).
    #[arg(long, env = "SWARMGEAR_TLS_KEY", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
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

fn run(args: Args) -> anyhow::Result<()> {
    if !(args.shutdown_grace_s.is_finite() && args.shutdown_grace_s >= 0.0) {
        anyhow::bail!("--shutdown-grace-s must be a finite number >= 0, got {}", args.shutdown_grace_s);
    }
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(cert), Some(key)) => Some(TlsPem {
            cert: std::fs::read(cert).with_context(|| format!("reading --tls-cert {}", cert.display()))?,
            key: std::fs::read(key).with_context(|| format!("reading --tls-key {}", key.display()))?,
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
        token: args.token,
        tls,
        shutdown_grace: Duration::from_secs_f64(args.shutdown_grace_s),
    };
    config.limits.validate().context("checking the limits")?;

    let runtime = tokio::runtime::Runtime::new().context("starting the tokio runtime")?;
    runtime.block_on(async move {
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
        tokio::spawn(stop_on_signal(shutdown.clone()));
        serve(listener, config, shutdown).await.context("running the server")
    })
}

/// Cancels `shutdown` on SIGINT or SIGTERM.
async fn stop_on_signal(shutdown: CancellationToken) {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => tracing::info!("SIGINT received"),
        () = terminate => tracing::info!("SIGTERM received"),
    }
    shutdown.cancel();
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
