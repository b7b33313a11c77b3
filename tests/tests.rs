//! Workspace integration tests: the real server binary on loopback, called with tonic clients.

mod cli_remote;
mod cli_remote_gait;
mod cli_remote_place;
mod cluster;
mod dashboard;
mod hostile;
mod rpc;
mod rpc_calibrate;
mod rpc_calibrate_cascade;
mod rpc_gait;
mod rpc_placement;
mod rpc_robust;
mod studies;
mod tls;
mod transport;

use swarmgear_proto::SERVICE_NAME;
use swarmgear_proto::v1::tuning_service_client::TuningServiceClient;
use swarmgear_proto::v1::{self, SimulateRequest};
use swarmgear_tests::{ServerProcess, connect, paper_square_simulate};
use tonic::Code;
use tonic::metadata::MetadataValue;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};
use tonic_reflection::pb::v1::ServerReflectionRequest;
use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
use tonic_types::StatusExt;

/// The paper-square Simulate request with a leader that goes back in time at sample 1.
fn non_monotonic_simulate() -> SimulateRequest {
    use v1::{simulate_request, trajectory};
    let sample = |t: f64| v1::TrajectorySample { t, x: 0.0, y: 0.0, z: 1.0, yaw: 0.0 };
    let mut request = paper_square_simulate(1);
    if let Some(simulate_request::Scenario::Swarm(swarm)) = request.scenario.as_mut() {
        swarm.leader = Some(v1::Trajectory {
            kind: Some(trajectory::Kind::Samples(v1::SampledTrajectory {
                samples: vec![sample(0.0), sample(-1.0)],
            })),
            sample_period_s: None,
        });
    }
    request
}

#[tokio::test]
async fn health_is_serving_and_reflection_lists_the_service() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let channel = connect(&server).await;

    let mut health = HealthClient::new(channel.clone());
    for service in ["", SERVICE_NAME] {
        let reply =
            health.check(HealthCheckRequest { service: service.into() }).await.expect("health answers");
        assert_eq!(reply.into_inner().status(), ServingStatus::Serving, "service {service:?}");
    }

    let mut reflection = ServerReflectionClient::new(channel);
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut replies = reflection
        .server_reflection_info(tokio_stream::once(request))
        .await
        .expect("reflection answers")
        .into_inner();
    let reply = replies.message().await.expect("a reply").expect("not empty");
    let Some(MessageResponse::ListServicesResponse(list)) = reply.message_response else {
        panic!("expected a service list, got {:?}", reply.message_response);
    };
    let names: Vec<&str> = list.service.iter().map(|s| s.name.as_str()).collect();
    assert!(names.contains(&SERVICE_NAME), "{names:?}");
    assert!(names.contains(&"grpc.health.v1.Health"), "{names:?}");
    drop((health, reflection, replies));

    let status = server.stop().expect("server stops");
    assert!(status.success(), "graceful shutdown exits 0, got {status}");
}

#[tokio::test]
async fn bad_input_is_invalid_argument_naming_the_field_and_the_server_keeps_serving() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = TuningServiceClient::new(connect(&server).await);
    for _ in 0..2 {
        let status = client.simulate(non_monotonic_simulate()).await.expect_err("rejected");
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        let bad = status.get_details_bad_request().expect("BadRequest details");
        let fields: Vec<&str> = bad.field_violations.iter().map(|v| v.field.as_str()).collect();
        assert_eq!(fields, ["swarm.leader.samples.samples[1].t"]);
    }
}

#[tokio::test]
async fn the_token_is_required_when_configured() {
    let server = ServerProcess::start(&["--token", "s3cret"]).expect("server starts");
    let channel = connect(&server).await;

    let mut anonymous = TuningServiceClient::new(channel.clone());
    let status = anonymous.simulate(non_monotonic_simulate()).await.expect_err("no token");
    assert_eq!(status.code(), Code::Unauthenticated);

    let token: MetadataValue<_> = "Bearer s3cret".parse().expect("ascii");
    let mut authorised =
        TuningServiceClient::with_interceptor(channel.clone(), move |mut req: tonic::Request<()>| {
            req.metadata_mut().insert("authorization", token.clone());
            Ok(req)
        });
    // Past the token check the request reaches validation.
    let status = authorised.simulate(non_monotonic_simulate()).await.expect_err("bad input");
    assert_eq!(status.code(), Code::InvalidArgument);

    // Health stays open for load balancers.
    let reply = HealthClient::new(channel).check(HealthCheckRequest { service: SERVICE_NAME.into() }).await;
    assert_eq!(reply.expect("health answers").into_inner().status(), ServingStatus::Serving);
}
