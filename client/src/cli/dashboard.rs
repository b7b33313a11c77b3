//! `swarmgear dashboard`: the server's dashboard page over the local study store (or `--store
//! URL`), for people who never start a server. The same router `swarmgear-server` puts on its
//! gRPC port (`swarmgear_server::dashboard`), served read-only on a loopback address by default.

use std::net::SocketAddr;

use clap::Args;
use tokio_util::sync::CancellationToken;

use super::studies::open_store;
use super::{CliError, GlobalArgs, Reporter};

/// `swarmgear dashboard` options.
#[derive(Debug, Clone, Args)]
pub struct DashboardArgs {
    /// Address to serve on (port 0: any free port). The page is read-only and unauthenticated:
    /// keep it on loopback unless the studies are public.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
}

/// Serves until Ctrl-C.
pub(super) fn run(args: &DashboardArgs, global: &GlobalArgs, rep: Reporter) -> Result<(), CliError> {
    let failed = |context: &str, e: &dyn std::fmt::Display| CliError::Model {
        context: context.into(),
        message: e.to_string(),
        bad_input: false,
    };
    let rt = tokio::runtime::Runtime::new().map_err(|e| failed("tokio runtime", &e))?;
    rt.block_on(async {
        let store = open_store(global.store.as_deref()).await?;
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .map_err(|e| CliError::Usage(format!("--listen {}: {e}", args.listen)))?;
        let addr = listener.local_addr().map_err(|e| failed("listening socket", &e))?;
        // The URL on stdout (even with --quiet: it is what the command is for), the rest on stderr.
        println!("http://{addr}/");
        if !rep.quiet {
            eprintln!("dashboard over the {} store; Ctrl-C stops it", store.backend());
        }
        let shutdown = CancellationToken::new();
        let stop = shutdown.clone();
        tokio::spawn(async move {
            let _ = tokio::signal::ctrl_c().await;
            stop.cancel();
        });
        swarmgear_server::dashboard::serve_local(listener, store, shutdown)
            .await
            .map_err(|e| failed("serving", &e))
    })
}
