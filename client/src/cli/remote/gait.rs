//! `swarmgear --server URL tune gait|mission SCENARIO`: the scenario's domain request (built
//! exactly as the in-process run builds it) sent through the proto converters, the reply
//! converted back to the optimizer's result types, then printed and written by the same code as
//! an in-process run, so result.json has the same schema and, for the same seed, the same numbers.
//!
//! A mission's reply carries the tuned gait and formation and the walking swarm's figures; the
//! walking swarms themselves (trajectory, full swarm metrics) are rebuilt here from the tuned
//! parameters with the same deterministic simulators and checked against the server's figures
//! to 1e-9 — a disagreement is an error, never silently reported.

use std::time::Instant;

use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::Controller;
use swarmgear_optimizer::mission::{FormationChoice, MissionResult, TunedFormation, walking_swarm};
use swarmgear_optimizer::schedule::{DroneLimits, ServoLimits};
use swarmgear_proto::convert::{self, ConvertError, GaitCall, MissionCall};

use super::super::tune::{self, Target};
use super::super::{CliError, Reporter, RunArgs, load};

/// Run a gait or mission tuning on the server at `url`.
pub(super) fn tune(
    url: &str,
    token: Option<&str>,
    target: Target,
    args: &RunArgs,
    rep: Reporter,
) -> Result<(), CliError> {
    match target {
        Target::Gait => gait(url, token, args, rep),
        Target::Mission => mission(url, token, args, rep),
        Target::Formation => Err(CliError::Usage(format!(
            "--server {url}: `tune formation` does not run remotely in this build; run without --server"
        ))),
        Target::LeaveOneDroneOut => Err(CliError::Usage(format!(
            "--server {url}: `tune leave-one-drone-out` runs in-process only (it is several tunings); run \
             without --server"
        ))),
    }
}

/// A request the wire cannot carry is bad input for remote mode (the in-process run can do it).
fn not_carried(url: &str, e: &ConvertError) -> CliError {
    CliError::Usage(format!("--server {url}: the scenario cannot be sent: {e}; run without --server"))
}

/// A reply that does not convert back is the server's fault.
fn bad_reply(e: &ConvertError) -> CliError {
    CliError::Model { context: "remote reply".into(), message: e.to_string(), bad_input: false }
}

fn engine(url: &str) -> String {
    format!("remote {url}")
}

fn gait(url: &str, token: Option<&str>, args: &RunArgs, rep: Reporter) -> Result<(), CliError> {
    let sc = load(args)?;
    let call = gait_call(&sc)?;
    let wire = convert::gait_request_to_proto(&call).map_err(|e| not_carried(url, &e))?;
    let start = Instant::now();
    let reply = super::call(url, token, |mut c, req| async move { c.tune_gait(req).await }, wire)?;
    let elapsed = start.elapsed().as_secs_f64();
    let result =
        convert::gait_result_from_proto(&reply, &call.request.walker.robot).map_err(|e| bad_reply(&e))?;
    rep.say(format!("scenario {} (seed {}), tuned remotely on {url} in {elapsed:.2} s", sc.name, sc.seed));
    tune::gait_outputs(&sc, args, rep, &call.request, &result, elapsed, Some(&engine(url)))
}

/// The gait call `--server` makes for a scenario: the in-process request, default servo limits.
pub(crate) fn gait_call(sc: &crate::scenario::Scenario) -> Result<GaitCall, CliError> {
    let request = tune::gait_request(sc, &sc.tune)?;
    Ok(GaitCall { request, schedule_limits: ServoLimits::default() })
}

/// The mission call `--server` makes for a scenario: the in-process request, its formation stage,
/// system ids 1..=n and default limits.
pub(crate) fn mission_call(sc: &crate::scenario::Scenario) -> Result<MissionCall, CliError> {
    let request = tune::mission_request(sc)?;
    if !matches!(sc.require_swarm()?.controller, Controller::Impedance { .. }) {
        return Err(sc.invalid("controller.kind", "a mission flies impedance links").into());
    }
    let followers = request.offsets.len();
    let system_ids = (1..=followers)
        .map(|i| u8::try_from(i).map_err(|_| CliError::Usage("more than 255 followers".into())))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(MissionCall {
        request,
        formation: formation_stage(sc)?,
        servo_limits: ServoLimits::default(),
        system_ids,
        drone_limits: DroneLimits::default(),
    })
}

/// The mission's formation stage as the in-process run configures it (the scenario's `[tune]`
/// bounds, weights and budget on the formation tuner's defaults).
fn formation_stage(sc: &crate::scenario::Scenario) -> Result<TunedFormation, CliError> {
    let config = sc.require_swarm()?;
    let f = tune::formation_request(sc, config, &sc.tune)?;
    Ok(TunedFormation {
        bounds: f.bounds,
        weights: f.weights,
        limits: f.limits,
        budget: f.budget,
        solver: f.solver,
        seed: f.seed,
    })
}

fn mission(url: &str, token: Option<&str>, args: &RunArgs, rep: Reporter) -> Result<(), CliError> {
    let sc = load(args)?;
    let call = mission_call(&sc)?;
    let wire = convert::mission_request_to_proto(&call).map_err(|e| not_carried(url, &e))?;
    let start = Instant::now();
    let reply = super::call(url, token, |mut c, req| async move { c.tune_mission(req).await }, wire)?;
    let elapsed = start.elapsed().as_secs_f64();
    let request = &call.request;
    let missing = |f: &str| bad_reply(&ConvertError::Missing { field: f.into() });
    let gait_reply = reply.gait.as_ref().ok_or_else(|| missing("gait"))?;
    let gait =
        convert::gait_result_from_proto(gait_reply, &request.gait.walker.robot).map_err(|e| bad_reply(&e))?;
    let formation = reply.formation.as_ref().ok_or_else(|| missing("formation"))?;
    let p = formation.params.as_ref().ok_or_else(|| missing("formation.params"))?;
    let params =
        ImpedanceParams { m: p.mass_kg, d: p.damping_n_s_m, k: p.stiffness_n_m, kv: p.velocity_gain_n_s_m };
    let choice = FormationChoice {
        params,
        source: reply.formation_source.clone(),
        evaluations: formation.run.as_ref().map_or(0, |r| r.evaluations as usize),
    };
    let best = gait.best.as_ref().ok_or_else(|| missing("gait.params"))?;
    let local = |e: swarmgear_optimizer::mission::MissionError| CliError::Model {
        context: "rebuilding the remote mission's walking swarm".into(),
        message: e.to_string(),
        bad_input: false,
    };
    let tuned = walking_swarm(request, &best.params, params).map_err(local)?;
    let paper_gait = walking_swarm(request, &gait.paper_best.params, params).map_err(local)?;
    let server =
        convert::mission_figures_from_proto(reply.metrics.as_ref().ok_or_else(|| missing("metrics"))?);
    let pairs = [
        (tuned.figures.leader.rmse_m, server.leader.rmse_m),
        (tuned.figures.followers_overall.rmse_m, server.followers_overall.rmse_m),
        (tuned.figures.overall.rmse_m, server.overall.rmse_m),
        (tuned.figures.overall.max_m, server.overall.max_m),
    ];
    if pairs.iter().any(|(a, b)| (a - b).abs() > 1e-9 * a.abs().max(1.0)) {
        return Err(CliError::Model {
            context: "remote mission".into(),
            message: format!(
                "the server's walking-swarm figures {server:?} differ from the rebuilt {:?}",
                tuned.figures
            ),
            bad_input: false,
        });
    }
    let result = MissionResult { gait, formation: choice, tuned, paper_gait };
    rep.say(format!("scenario {} (seed {}), tuned remotely on {url} in {elapsed:.2} s", sc.name, sc.seed));
    tune::mission_outputs(&sc, args, rep, request, &result, elapsed, Some(&engine(url)))
}
