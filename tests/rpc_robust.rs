//! Robust formation tuning and the swarm's fidelity over gRPC: a tuning over an ensemble of
//! cascaded drones with disturbance and leader noise equals the optimizer in-process, and the cost
//! model counts every sampled fleet (a request whose fleets would outrun the CPU limit is refused
//! before it runs, the same request with one fleet is not).

use swarmgear_model::drone::{CascadeAxis, CascadeParams, GaussMarkovParams};
use swarmgear_model::swarm::{Fidelity, FollowerModel};
use swarmgear_optimizer::formation::{Budget, Ensemble, FormationRequest, Risk, tune_formation};
use swarmgear_optimizer::run_control::RunControl;
use swarmgear_proto::convert;
use swarmgear_tests::{ServerProcess, client};
use tonic::Code;

fn drone(kp: f64, latency: f64) -> CascadeParams {
    let a =
        CascadeAxis { kp, kv: 2.1, ki: 0.1, lag_s: 0.02, feedforward: 1.02, latency, v_max: 3.2, a_max: 7.0 };
    CascadeParams { axes: [a; 3], noise_std: 0.01 }
}

fn robust(samples: usize, evaluations: usize) -> FormationRequest {
    FormationRequest {
        fidelity: Fidelity {
            followers: FollowerModel::Cascade { models: vec![drone(0.2, 0.066)], assignment: Vec::new() },
            disturbance: Some(GaussMarkovParams {
                sigma_m: [0.011, 0.013, 0.006],
                correlation_time_s: [8.0, 11.7, 3.9],
            }),
            leader_noise: Some(GaussMarkovParams { sigma_m: [0.005; 3], correlation_time_s: [0.1; 3] }),
        },
        ensemble: Some(Ensemble {
            members: vec![drone(0.1, 0.0), drone(0.25, 0.13), drone(0.15, 0.06)],
            samples,
            risk: Risk::Cvar { alpha: 0.5 },
        }),
        budget: Budget { max_evaluations: evaluations, starts: 2, reference_evaluations: 0 },
        seed: 4,
        ..FormationRequest::default()
    }
}

#[tokio::test]
async fn a_robust_tuning_over_grpc_equals_the_in_process_one() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let request = robust(4, 24);
    let wire = convert::formation_request_to_proto(&request).expect("representable");
    let remote = client.tune_formation(wire.clone()).await.expect("tunes").into_inner();
    let reply = convert::formation_reply_from_proto(&remote).expect("reads back");
    // The server's request is the wire's, whose leader comes back with yaws: tune that one here.
    let local_request = convert::formation_request(&wire).expect("converts").request;
    let local = tune_formation(&local_request, None, RunControl::default()).expect("in process");
    assert_eq!(reply.result, local);
    assert_eq!(remote.fleets.len(), 4);
    assert!(remote.fleets.iter().all(|f| f.members.len() == 3 && f.members.iter().all(|&m| m < 3)));
}

#[tokio::test]
async fn every_sampled_fleet_counts_against_the_cpu_limit() {
    let server = ServerProcess::start(&["--max-call-cpu-s", "2"]).expect("server starts");
    let mut client = client(&server).await;
    // 2 000 evaluations of paper-square: about 0.5 s predicted with one fleet, 128× that with 128.
    let wire = |samples| convert::formation_request_to_proto(&robust(samples, 2000)).expect("representable");
    let refused = client.tune_formation(wire(128)).await.expect_err("refused");
    assert_eq!(refused.code(), Code::ResourceExhausted, "{refused:?}");
    assert!(refused.message().contains("max_call_cpu_s"), "{}", refused.message());
    let mut small = wire(1);
    small.tuning.as_mut().expect("tuning").budget.as_mut().expect("budget").evaluations = Some(8);
    client.tune_formation(small).await.expect("one fleet fits");
}
