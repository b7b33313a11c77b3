//! The CLI's `--server URL` mode: the scenario's domain request sent to a `swarmgear-server`
//! over gRPC, the reply converted back into the in-process result types and written exactly like
//! an in-process run (result.json, schedules, plots), and gRPC status codes mapped to the CLI's
//! exit codes, with every `google.rpc.BadRequest` field violation printed as `field: description`.
//!
//! Remote: `simulate` (swarm and walk scenarios, [`simulate`]), `tune formation` ([`formation`]),
//! `tune gait|mission` ([`gait`]) and `place` ([`place`]). `execute`, `calibrate`, `reproduce` and
//! `bench` run locally only, and any scenario value the wire cannot carry exactly is refused as bad
//! input with the reason, never silently run in-process.

pub(super) mod formation;
pub(super) mod gait;
mod place;
mod simulate;

use swarmgear_model::swarm::{Controller, OffsetFrame, SwarmConfig};
use swarmgear_optimizer::placement::SafetyFilterSettings;
use swarmgear_proto::convert::{
    ConvertError, apf_to_proto, impedance_to_proto, swarm_setup_to_proto, topology_to_proto,
    trajectory_to_proto,
};
use swarmgear_proto::v1;
use swarmgear_proto::v1::tuning_service_client::TuningServiceClient;
use tonic::transport::Channel;
use tonic_types::StatusExt;

use super::{CliError, Reporter, exit};

/// The CLI exit code for a gRPC status code.
pub fn exit_code(code: tonic::Code) -> u8 {
    match code {
        tonic::Code::InvalidArgument => exit::BAD_INPUT,
        tonic::Code::FailedPrecondition => exit::INFEASIBLE,
        tonic::Code::Cancelled | tonic::Code::DeadlineExceeded => exit::CANCELLED,
        _ => exit::INTERNAL,
    }
}

/// A gRPC status as the CLI error whose exit code [`exit_code`] gives, keeping the message and
/// adding one `field: description` line per `google.rpc.BadRequest` field violation and one
/// `limit: description` line per `google.rpc.QuotaFailure` violation.
pub fn status_error(s: &tonic::Status) -> CliError {
    let mut message = format!("server: {:?}: {}", s.code(), s.message());
    if let Some(bad) = s.get_details_bad_request() {
        for v in &bad.field_violations {
            message.push_str(&format!("\n{}: {}", v.field, v.description));
        }
    }
    if let Some(quota) = s.get_details_quota_failure() {
        for v in &quota.violations {
            message.push_str(&format!("\n{}: {}", v.subject, v.description));
        }
    }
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
    let server = Server { url, token };
    match command {
        super::Command::Simulate(a) => simulate::run(&server, a, rep),
        super::Command::Place(a) => place::run(url, token, a, rep),
        super::Command::Tune { target: super::tune::Target::Formation, args } => {
            formation::run(&server, args, rep)
        }
        super::Command::Tune { target, args } => gait::tune(url, token, *target, args, rep),
        _ => Err(CliError::Usage(format!(
            "--server {url}: only `simulate`, `tune` and `place` run remotely; run this command without --server"
        ))),
    }
}

/// Where and how to call.
#[derive(Debug, Clone, Copy)]
struct Server<'a> {
    url: &'a str,
    token: Option<&'a str>,
}

impl Server<'_> {
    /// `request` with the bearer token attached.
    fn request<T>(&self, message: T) -> Result<tonic::Request<T>, CliError> {
        let mut req = tonic::Request::new(message);
        if let Some(t) = self.token {
            let value = format!("Bearer {t}")
                .parse()
                .map_err(|_| CliError::Usage("--token: not a valid header value".into()))?;
            req.metadata_mut().insert("authorization", value);
        }
        Ok(req)
    }

    async fn connect(&self) -> Result<TuningServiceClient<Channel>, CliError> {
        let channel = super::channel::connect(self.url).await?;
        Ok(TuningServiceClient::new(channel))
    }

    /// A scenario value the wire cannot carry, as bad input naming the wire field.
    fn refused(&self, e: &ConvertError) -> CliError {
        let reason = match e {
            ConvertError::Unsupported { reason, .. } => reason.clone(),
            other => other.description(),
        };
        CliError::Usage(format!(
            "--server {}: this scenario cannot go over the wire ({}: {reason}); run without --server",
            self.url,
            e.field()
        ))
    }

    /// The server's reply could not be read back.
    fn bad_reply(&self, e: &ConvertError) -> CliError {
        CliError::Model {
            context: format!("the reply of {}", self.url),
            message: e.to_string(),
            bad_input: false,
        }
    }
}

/// Connect, attach the bearer token and make one unary call on a current-thread runtime; a
/// refusing status becomes the CLI error [`status_error`] gives.
fn call<Req, Resp, F, Fut>(url: &str, token: Option<&str>, f: F, request: Req) -> Result<Resp, CliError>
where
    F: FnOnce(TuningServiceClient<Channel>, tonic::Request<Req>) -> Fut,
    Fut: std::future::Future<Output = Result<tonic::Response<Resp>, tonic::Status>>,
{
    let server = Server { url, token };
    let req = server.request(request)?;
    runtime()?.block_on(async move {
        let client = server.connect().await?;
        f(client, req).await.map(tonic::Response::into_inner).map_err(|s| status_error(&s))
    })
}

/// A current-thread runtime for one remote command.
fn runtime() -> Result<tokio::runtime::Runtime, CliError> {
    tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| CliError::Model {
        context: "tokio runtime".into(),
        message: e.to_string(),
        bad_input: false,
    })
}

/// The domain swarm configuration (with its safety filter) as the wire's `SwarmSimulation`:
/// leader as explicit samples, topology as a preset or edge list, offsets as a list, every drone
/// field explicit, so the server runs exactly this scenario. A heading-frame formation on a
/// yaw-less leader, drone sub-steps or filter settings the wire lacks are refused.
pub fn swarm_simulation_to_proto(
    c: &SwarmConfig,
    safety: Option<&SafetyFilterSettings>,
) -> Result<v1::SwarmSimulation, ConvertError> {
    if c.frame == OffsetFrame::LeaderHeading && c.leader.yaws().is_none() {
        return Err(ConvertError::Unsupported {
            field: "swarm.leader".into(),
            reason: "a leader-heading formation needs leader yaws on the wire".into(),
        });
    }
    let followers = c.offsets.len() as u32;
    let (topology, controller) = match &c.controller {
        Controller::Impedance { params, topology } => (
            topology_to_proto(topology),
            v1::swarm_simulation::Controller::Impedance(impedance_to_proto(params)),
        ),
        // The APF has no link graph; the wire still wants one with the follower count.
        Controller::Apf(a) => (
            v1::Topology {
                kind: Some(v1::topology::Kind::Preset(v1::PresetTopology {
                    preset: v1::TopologyPreset::Star as i32,
                    followers,
                })),
            },
            v1::swarm_simulation::Controller::Apf(apf_to_proto(a)),
        ),
    };
    let swarm = swarm_setup_to_proto(topology, &c.offsets, c.frame, &c.drone, &c.fidelity, c.dt, safety)?;
    Ok(v1::SwarmSimulation {
        leader: Some(trajectory_to_proto(&c.leader)),
        swarm: Some(swarm),
        controller: Some(controller),
    })
}

/// Simulate `config` on the server with its trace: the run behind a remote command's outputs.
async fn remote_run(
    server: &Server<'_>,
    client: &mut TuningServiceClient<Channel>,
    config: &SwarmConfig,
    safety: Option<&SafetyFilterSettings>,
    seed: u64,
) -> Result<swarmgear_model::swarm::SwarmRun, CliError> {
    let sim = swarm_simulation_to_proto(config, safety).map_err(|e| server.refused(&e))?;
    let request = v1::SimulateRequest {
        scenario: Some(v1::simulate_request::Scenario::Swarm(sim)),
        seed,
        include_trace: true,
    };
    let reply = client.simulate(server.request(request)?).await.map_err(|s| status_error(&s))?.into_inner();
    let Some(v1::simulate_response::Result::Swarm(swarm)) = reply.result else {
        return Err(server.bad_reply(&ConvertError::Missing { field: "result.swarm".into() }));
    };
    let metrics = swarm
        .metrics
        .ok_or_else(|| server.bad_reply(&ConvertError::Missing { field: "result.swarm.metrics".into() }))?;
    let metrics = swarmgear_proto::convert::swarm_metrics_from_proto("swarm.metrics", &metrics)
        .map_err(|e| server.bad_reply(&e))?;
    let trace = swarm
        .trace
        .ok_or_else(|| server.bad_reply(&ConvertError::Missing { field: "result.swarm.trace".into() }))?;
    swarmgear_proto::convert::swarm_run_from_proto("swarm.trace", &trace, metrics)
        .map_err(|e| server.bad_reply(&e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_codes_map_to_exit_codes_and_violations_are_listed() {
        assert_eq!(exit_code(tonic::Code::InvalidArgument), 2);
        assert_eq!(exit_code(tonic::Code::FailedPrecondition), 3);
        assert_eq!(exit_code(tonic::Code::Cancelled), 4);
        assert_eq!(exit_code(tonic::Code::DeadlineExceeded), 4);
        assert_eq!(exit_code(tonic::Code::Unavailable), 1);
        let e = status_error(&tonic::Status::invalid_argument("swarm.dt: must be > 0"));
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("swarm.dt"));
        let mut details =
            tonic_types::ErrorDetails::with_bad_request_violation("tuning.mass_kg", "must be > 0");
        details.add_bad_request_violation("swarm.drone.zeta_d", "must be > 0, got -1");
        let s = tonic::Status::with_error_details(tonic::Code::InvalidArgument, "invalid request", details);
        let e = status_error(&s);
        assert_eq!(e.exit_code(), 2);
        let lines: Vec<String> = e.to_string().lines().skip(1).map(str::to_owned).collect();
        assert_eq!(lines, ["tuning.mass_kg: must be > 0", "swarm.drone.zeta_d: must be > 0, got -1"]);
    }

    #[test]
    fn paper_square_round_trips_through_the_wire() {
        let topology = swarmgear_model::topology::Topology::star(3).expect("star of 3");
        let params = swarmgear_model::impedance::ImpedanceParams { m: 1.9, d: 12.6, k: 20.88, kv: -12.0 };
        let config = SwarmConfig::paper_square(Controller::Impedance { params, topology });
        let safety = SafetyFilterSettings::default();
        let wire = swarm_simulation_to_proto(&config, Some(&safety)).expect("representable");
        let back = swarmgear_proto::convert::swarm_simulation("swarm", &wire, config.seed).expect("converts");
        assert_eq!(back.config.leader.times(), config.leader.times());
        assert_eq!(back.config.leader.positions(), config.leader.positions());
        assert_eq!(back.config.offsets, config.offsets);
        assert_eq!(back.config.controller, config.controller);
        assert_eq!(back.config.drone, config.drone);
        assert_eq!(back.safety_filter, Some(safety));
    }
}
