//! `swarmgear --server URL tune formation`: the scenario's formation request (the one the
//! in-process command builds) sent whole over `TuneFormationStream` with a progress bar, the reply
//! read back into the optimizer's `FormationResult`, and the tuned parameters simulated by the
//! server with their trace, so result.json, the drone schedule and the plots are written by the
//! same code as in-process.

use std::time::Instant;

use swarmgear_model::swarm::{OffsetFrame, SwarmConfig};
use swarmgear_optimizer::run_control::RunStatus;
use swarmgear_proto::convert::{
    ConvertError, FormationCall, formation_call_to_proto, formation_reply_from_proto,
};
use swarmgear_proto::v1;

use super::super::run_output::finish;
use super::super::tune::{best_controller, formation_request, report_formation};
use super::super::{CliError, Reporter, RunArgs, load, meta};
use super::{Server, remote_run, runtime, status_error};
use crate::scenario::Scenario;

pub(super) fn run(server: &Server<'_>, args: &RunArgs, rep: Reporter) -> Result<(), CliError> {
    let sc = load(args)?;
    let config = sc.require_swarm()?;
    let call = formation_call(&sc)?;
    let wire = formation_wire(&call).map_err(|e| server.refused(&e))?;
    let total = (call.request.budget.max_evaluations + call.request.budget.reference_evaluations) as u64;
    let bar = rep.progress(total, "formation");
    let start = Instant::now();
    let (response, run) = runtime()?.block_on(async {
        let mut client = server.connect().await?;
        let mut stream = client
            .tune_formation_stream(server.request(wire)?)
            .await
            .map_err(|s| status_error(&s))?
            .into_inner();
        let mut result = None;
        while let Some(event) = stream.message().await.map_err(|s| status_error(&s))? {
            match event.event {
                Some(v1::tune_formation_event::Event::Progress(p)) => {
                    bar.set_length(p.evaluations_budget);
                    bar.set_position(p.evaluations_done);
                }
                Some(v1::tune_formation_event::Event::Result(r)) => result = Some(r),
                None => {}
            }
        }
        let response = result.ok_or_else(|| CliError::Model {
            context: format!("the reply of {}", server.url),
            message: "the stream ended without a result".into(),
            bad_input: false,
        })?;
        let reply = formation_reply_from_proto(&response).map_err(|e| server.bad_reply(&e))?;
        let tuned = SwarmConfig { controller: best_controller(&reply.result, config), ..config.clone() };
        let run = remote_run(server, &mut client, &tuned, sc.safety.as_ref(), sc.seed).await?;
        Ok::<_, CliError>((reply, run))
    })?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    let result = response.result;
    let params = report_formation(rep, &call.request, &result, elapsed);
    let status = result.status;
    let mut m = meta("tune formation", &sc, elapsed);
    m.engine = format!("remote {}", server.url);
    finish(m, &sc, args, rep, params, &result, Some(&run), None)?;
    if status == RunStatus::Cancelled { Err(CliError::Cancelled) } else { Ok(()) }
}

/// The formation call `--server` makes for a scenario: the in-process request with the ids and
/// limits the in-process outputs use (so the server verifies the same schedule).
pub(crate) fn formation_call(sc: &Scenario) -> Result<FormationCall, CliError> {
    let config = sc.require_swarm()?;
    let request = formation_request(sc, config, &sc.tune)?;
    let system_ids = (0..config.offsets.len()).map(|i| u8::try_from(i + 2).unwrap_or(u8::MAX)).collect();
    Ok(FormationCall {
        request,
        initial: None,
        baseline: None,
        sweep: None,
        safety_filter: sc.safety.clone(),
        system_ids,
        schedule_limits: sc.drone_limits,
    })
}

/// `call` as the wire's `TuneFormationRequest`; a leader-heading formation on a yaw-less leader
/// (the wire would run it in the world frame) is refused with the other values the wire lacks.
pub(crate) fn formation_wire(call: &FormationCall) -> Result<v1::TuneFormationRequest, ConvertError> {
    if call.request.frame == OffsetFrame::LeaderHeading && call.request.leader.yaws().is_none() {
        return Err(ConvertError::Unsupported {
            field: "swarm.formation.frame".into(),
            reason: "a leader-heading formation needs leader yaws on the wire".into(),
        });
    }
    formation_call_to_proto(call)
}
