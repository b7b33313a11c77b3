//! `swarmgear --server URL simulate`: the scenario's swarm (with its `[safety]` filter) simulated
//! by the server with its trace, written through the same `finish` as the in-process command, so
//! result.json, the drone schedule and the plots have the in-process schema.

use std::time::Instant;

use swarmgear_model::swarm::MetricsOptions;

use super::super::run_output::finish;
use super::super::simulate::{SimulateResult, parameters, summary};
use super::super::{CliError, Reporter, RunArgs, load, meta};
use super::{Server, remote_run, runtime};

pub(super) fn run(server: &Server<'_>, args: &RunArgs, rep: Reporter) -> Result<(), CliError> {
    let sc = load(args)?;
    if sc.walk.is_some() {
        return Err(CliError::Usage(format!(
            "--server {}: walk simulation ([gait]) does not run remotely in this build; run without --server",
            server.url
        )));
    }
    let config = sc.require_swarm()?;
    // The server measures every metric (per-follower delays and path errors included); a
    // scenario that turns some off would get a different result, so it stays in-process.
    let served = MetricsOptions { per_drone_delay: true, ..MetricsOptions::default() };
    if config.metrics != served {
        return Err(CliError::Usage(format!(
            "--server {}: the server computes every metric; [simulation] per_drone_delay/path_error = false run only without --server",
            server.url
        )));
    }
    let start = Instant::now();
    let run = runtime()?.block_on(async {
        let mut client = server.connect().await?;
        remote_run(server, &mut client, config, sc.safety.as_ref(), sc.seed).await
    })?;
    let elapsed = start.elapsed().as_secs_f64();
    let result =
        SimulateResult { swarm: Some(run.metrics.clone()), walk: None, safety_filter: sc.safety.is_some() };
    summary(&sc, &result, rep, elapsed);
    let mut m = meta("simulate", &sc, elapsed);
    m.engine = format!("remote {}", server.url);
    finish(m, &sc, args, rep, parameters(&sc), &result, Some(&run), None)
}
