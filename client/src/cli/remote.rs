//! The CLI's `--server URL` mode: the scenario's domain request sent to a `swarmgear-server`
//! over gRPC, the reply printed and written like an in-process run, and gRPC status codes mapped
//! to the CLI's exit codes.
//!
//! Remote so far: the swarm part of `simulate`, and `tune gait|mission` ([`gait`]); every other
//! subcommand (and a `simulate` scenario with a `[safety]` filter or a `[gait]`) is refused as bad
//! input with the reason, never silently run in-process.

mod gait;
mod place;

use std::time::Instant;

use swarmgear_model::swarm::{Controller, OffsetFrame, SwarmConfig};
use swarmgear_model::topology::{Topology, TopologyKind};
use swarmgear_proto::convert::{apf_to_proto, impedance_to_proto, vec3_to_proto};
use swarmgear_proto::v1;
use swarmgear_proto::v1::tuning_service_client::TuningServiceClient;

use super::{CliError, Reporter, RunArgs, exit, load, meta};
use crate::output;

/// The CLI exit code for a gRPC status code.
pub fn exit_code(code: tonic::Code) -> u8 {
    match code {
        tonic::Code::InvalidArgument => exit::BAD_INPUT,
        tonic::Code::FailedPrecondition => exit::INFEASIBLE,
        tonic::Code::Cancelled | tonic::Code::DeadlineExceeded => exit::CANCELLED,
        _ => exit::INTERNAL,
    }
}

/// A gRPC status as the CLI error whose exit code [`exit_code`] gives, keeping the message.
pub fn status_error(s: &tonic::Status) -> CliError {
    let message = format!("server: {:?}: {}", s.code(), s.message());
    match exit_code(s.code()) {
        exit::BAD_INPUT => CliError::Usage(message),
        exit::INFEASIBLE => CliError::Infeasible(message),
        exit::CANCELLED => {
            eprintln!("{message}");
            CliError::Cancelled
        }
        _ => CliError::Model { context: "remote".into(), message, bad_input: false },
    }
}

/// Run `command` against the server at `url`.
pub(super) fn run(
    url: &str,
    token: Option<&str>,
    command: &super::Command,
    rep: Reporter,
) -> Result<(), CliError> {
    match command {
        super::Command::Simulate(a) => simulate(url, token, a, rep),
        super::Command::Place(a) => place::run(url, token, a, rep),
        super::Command::Tune { target, args } => gait::tune(url, token, *target, args, rep),
        _ => Err(CliError::Usage(format!(
            "--server {url}: only `simulate` and `tune gait|mission` run remotely in this build; run without --server"
        ))),
    }
}

/// The domain swarm configuration as the wire's `SwarmSimulation` (leader as explicit samples,
/// topology as an edge list, offsets as a list), so the server runs exactly this scenario.
pub fn swarm_simulation_to_proto(c: &SwarmConfig) -> v1::SwarmSimulation {
    let yaws = c.leader.yaws();
    let samples = c
        .leader
        .times()
        .iter()
        .zip(c.leader.positions())
        .enumerate()
        .map(|(i, (&t, p))| v1::TrajectorySample {
            t,
            x: p.x,
            y: p.y,
            z: p.z,
            yaw: yaws.and_then(|y| y.get(i).copied()).unwrap_or(0.0),
        })
        .collect();
    let leader = v1::Trajectory {
        kind: Some(v1::trajectory::Kind::Samples(v1::SampledTrajectory { samples })),
        sample_period_s: None,
    };
    let followers = c.offsets.len() as u32;
    let (topology, controller) = match &c.controller {
        Controller::Impedance { params, topology } => (
            topology_to_proto(topology),
            v1::swarm_simulation::Controller::Impedance(impedance_to_proto(params)),
        ),
        Controller::Apf(a) => (
            v1::topology::Kind::Preset(v1::PresetTopology {
                preset: v1::TopologyPreset::Star as i32,
                followers,
            }),
            v1::swarm_simulation::Controller::Apf(apf_to_proto(a)),
        ),
    };
    let frame = match c.frame {
        OffsetFrame::World => v1::OffsetFrame::World,
        OffsetFrame::LeaderHeading => v1::OffsetFrame::LeaderHeading,
    };
    let d = &c.drone;
    let swarm = v1::SwarmSetup {
        topology: Some(v1::Topology { kind: Some(topology) }),
        formation: Some(v1::Formation {
            kind: Some(v1::formation::Kind::Offsets(v1::OffsetList {
                offsets: c.offsets.iter().map(vec3_to_proto).collect(),
            })),
            frame: frame as i32,
        }),
        drone: Some(v1::DroneModel {
            omega_d_rad_s: Some(d.omega),
            zeta_d: Some(d.zeta),
            latency_s: Some(d.latency),
            v_max_m_s: Some(d.v_max),
            a_max_m_s2: Some(d.a_max),
            noise_std_m: Some(d.noise_std),
        }),
        control_period_s: Some(c.dt),
        safety_filter: None,
    };
    v1::SwarmSimulation { leader: Some(leader), swarm: Some(swarm), controller: Some(controller) }
}

/// A preset by name (the server rebuilds the same graph), a custom graph as its edge list.
fn topology_to_proto(t: &Topology) -> v1::topology::Kind {
    let followers = t.followers() as u32;
    let preset = |p: v1::TopologyPreset| {
        v1::topology::Kind::Preset(v1::PresetTopology { preset: p as i32, followers })
    };
    match t.kind() {
        TopologyKind::Star => preset(v1::TopologyPreset::Star),
        TopologyKind::Ring => preset(v1::TopologyPreset::Ring),
        TopologyKind::Tree => preset(v1::TopologyPreset::Tree),
        _ => v1::topology::Kind::Edges(v1::EdgeList {
            followers,
            edges: t.edges().iter().map(|&(a, b)| v1::Edge { a: a as u32, b: b as u32 }).collect(),
        }),
    }
}

fn simulate(url: &str, token: Option<&str>, args: &RunArgs, rep: Reporter) -> Result<(), CliError> {
    let sc = load(args)?;
    if sc.safety.is_some() || sc.walk.is_some() {
        return Err(CliError::Usage(format!(
            "--server {url}: [safety] and [gait] do not run remotely in this build; run without --server"
        )));
    }
    let config = sc.require_swarm()?;
    // The wire always carries a yaw per sample; a heading-frame formation on a yaw-less leader
    // would get heading 0 on the server instead of the model's fallback, so refuse it.
    if config.frame == OffsetFrame::LeaderHeading && config.leader.yaws().is_none() {
        return Err(CliError::Usage(format!(
            "--server {url}: a leader-heading formation needs leader yaws to run remotely; run without --server"
        )));
    }
    let request = v1::SimulateRequest {
        scenario: Some(v1::simulate_request::Scenario::Swarm(swarm_simulation_to_proto(config))),
        seed: sc.seed,
        include_trace: false,
    };
    let start = Instant::now();
    let reply = call(url, token, |mut client, req| async move { client.simulate(req).await }, request)?;
    let elapsed = start.elapsed().as_secs_f64();
    let Some(v1::simulate_response::Result::Swarm(swarm)) = reply.result else {
        return Err(CliError::Model {
            context: "remote".into(),
            message: "the server's reply has no swarm result".into(),
            bad_input: false,
        });
    };
    let metrics = swarm.metrics.unwrap_or_default();
    rep.say(format!(
        "scenario {} (seed {}), simulated remotely on {url} in {elapsed:.2} s",
        sc.name, sc.seed
    ));
    rep.say(format!(
        "swarm: {} followers; anchor RMS {:.3} m, max {:.3} m; speed max {:.2} m/s",
        metrics.drones.len(),
        metrics.rms_error_m,
        metrics.max_error_m,
        metrics.max_speed_m_s
    ));
    let mut m = meta("simulate", &sc, elapsed);
    m.engine = format!("remote {url}");
    let full = serde_json::json!({
        "meta": m,
        "result": { "swarm": metrics_json(&metrics), "safety_filter": false },
    });
    if let Some(dir) = &args.out {
        output::ensure_dir(dir)?;
        output::write_json(&dir.join("result.json"), &full)?;
        rep.say(format!("wrote {}", dir.join("result.json").display()));
    }
    rep.emit(&full)
}

/// The wire metrics as JSON, named as the in-process `SwarmMetrics` names them where they match.
fn metrics_json(m: &v1::FormationMetrics) -> serde_json::Value {
    let num = |v: f64| if v.is_finite() { serde_json::json!(v) } else { serde_json::Value::Null };
    serde_json::json!({
        "overall_rms": num(m.rms_error_m),
        "anchor": { "rms_norm": num(m.rms_error_m), "max_norm": num(m.max_error_m) },
        "mean_speed": num(m.mean_speed_m_s),
        "max_speed": num(m.max_speed_m_s),
        "leader_mean_speed": num(m.leader_mean_speed_m_s),
        "leader_max_speed": num(m.leader_max_speed_m_s),
        "response_delay": num(m.delay_s),
        "min_separation": num(m.min_separation_m),
        "overshoot": num(m.overshoot_m),
        "followers": m.drones.len(),
    })
}

/// Connect, attach the bearer token, make one unary call on a current-thread runtime.
fn call<Req, Resp, F, Fut>(url: &str, token: Option<&str>, f: F, request: Req) -> Result<Resp, CliError>
where
    F: FnOnce(TuningServiceClient<tonic::transport::Channel>, tonic::Request<Req>) -> Fut,
    Fut: std::future::Future<Output = Result<tonic::Response<Resp>, tonic::Status>>,
{
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| {
        CliError::Model { context: "tokio runtime".into(), message: e.to_string(), bad_input: false }
    })?;
    let mut req = tonic::Request::new(request);
    if let Some(t) = token {
        let value = format!("Bearer {t}")
            .parse()
            .map_err(|_| CliError::Usage("--token: not a valid header value".into()))?;
        req.metadata_mut().insert("authorization", value);
    }
    rt.block_on(async move {
        let endpoint = tonic::transport::Endpoint::from_shared(url.to_owned())
            .map_err(|e| CliError::Usage(format!("--server {url}: {e}")))?;
        let channel = endpoint.connect().await.map_err(|e| CliError::Model {
            context: format!("connecting to {url}"),
            message: e.to_string(),
            bad_input: false,
        })?;
        f(TuningServiceClient::new(channel), req)
            .await
            .map(tonic::Response::into_inner)
            .map_err(|s| status_error(&s))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_codes_map_to_exit_codes() {
        assert_eq!(exit_code(tonic::Code::InvalidArgument), 2);
        assert_eq!(exit_code(tonic::Code::FailedPrecondition), 3);
        assert_eq!(exit_code(tonic::Code::Cancelled), 4);
        assert_eq!(exit_code(tonic::Code::DeadlineExceeded), 4);
        assert_eq!(exit_code(tonic::Code::Unavailable), 1);
        let e = status_error(&tonic::Status::invalid_argument("swarm.dt: must be > 0"));
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("swarm.dt"));
    }

    #[test]
    fn paper_square_round_trips_through_the_wire() {
        let topology = swarmgear_model::topology::Topology::star(3).expect("star of 3");
        let params = swarmgear_model::impedance::ImpedanceParams { m: 1.9, d: 12.6, k: 20.88, kv: -12.0 };
        let config = SwarmConfig::paper_square(Controller::Impedance { params, topology });
        let wire = swarm_simulation_to_proto(&config);
        let back = swarmgear_proto::convert::swarm_simulation("swarm", &wire, config.seed).expect("converts");
        assert_eq!(back.config.leader.times(), config.leader.times());
        assert_eq!(back.config.leader.positions(), config.leader.positions());
        assert_eq!(back.config.offsets, config.offsets);
        assert_eq!(back.config.controller, config.controller);
        assert_eq!(back.config.drone, config.drone);
    }
}
