//! The requests of ~100 bytes that used to abort the whole server (a failed allocation is a
//! SIGABRT no panic guard catches) or occupy it for seconds, sent to the real binary: each gets a
//! precise status naming its limit or field, and the server keeps serving. The time bound in each
//! assertion only guards against a hang; the measured answer times are in ARCHITECTURE.md.

use std::time::{Duration, Instant};

use swarmgear_proto::v1::{self, simulate_request};
use swarmgear_tests::{ServerProcess, client, paper_square_simulate};
use tonic::Code;
use tonic_types::StatusExt;

/// A hang guard, far above the sub-second answers measured.
const HANG: Duration = Duration::from_secs(20);

fn with_swarm(edit: impl FnOnce(&mut v1::SwarmSimulation)) -> v1::SimulateRequest {
    let mut request = paper_square_simulate(1);
    if let Some(simulate_request::Scenario::Swarm(s)) = &mut request.scenario {
        edit(s);
    }
    request
}

fn two_samples(t_end: f64) -> v1::SimulateRequest {
    with_swarm(|s| {
        s.leader = Some(v1::Trajectory {
            kind: Some(v1::trajectory::Kind::Samples(v1::SampledTrajectory {
                samples: [0.0, t_end]
                    .map(|t| v1::TrajectorySample { t, x: t.min(1.0), y: 0.0, z: 1.0, yaw: 0.0 })
                    .to_vec(),
            })),
            sample_period_s: None,
        });
    })
}

/// Each hostile request, the code it must get and what the status must name (a limit or field).
fn hostile() -> Vec<(&'static str, v1::SimulateRequest, Code, &'static str)> {
    vec![
        ("two samples 1e12 s apart", two_samples(1e12), Code::ResourceExhausted, "max_trajectory_samples"),
        ("two samples 1e5 s apart", two_samples(1e5), Code::ResourceExhausted, "max_trajectory_samples"),
        (
            "control period 1e-12 s",
            with_swarm(|s| s.swarm.as_mut().expect("setup").control_period_s = Some(1e-12)),
            Code::InvalidArgument,
            "swarm.swarm.control_period_s",
        ),
        (
            "4e9 lanes of 1e-300 m",
            with_swarm(|s| {
                s.leader = Some(v1::Trajectory {
                    kind: Some(v1::trajectory::Kind::Lawnmower(v1::Lawnmower {
                        origin: Some(v1::Vec3 { x: 0.0, y: 0.0, z: 1.0 }),
                        lane_length_m: 1e-300,
                        lane_spacing_m: 1e-300,
                        lanes: 4_000_000_000,
                        heading_rad: None,
                        profile: Some(v1::SpeedProfile { dwell_s: Some(0.0), ..Default::default() }),
                    })),
                    sample_period_s: None,
                })
            }),
            Code::InvalidArgument,
            "swarm.leader.lawnmower.lanes",
        ),
        (
            "latency 1e12 s",
            with_swarm(|s| {
                s.swarm.as_mut().expect("setup").drone =
                    Some(v1::DroneModel { latency_s: Some(1e12), ..Default::default() })
            }),
            Code::InvalidArgument,
            "swarm.swarm.drone.latency_s",
        ),
        (
            "a trace of 100 followers for 2 h",
            {
                let mut r = two_samples(7200.0);
                r.include_trace = true;
                if let Some(simulate_request::Scenario::Swarm(s)) = &mut r.scenario {
                    let setup = s.swarm.as_mut().expect("setup");
                    setup.topology = swarmgear_tests::star_setup(100).topology;
                }
                r
            },
            Code::ResourceExhausted,
            "max_message_bytes",
        ),
        (
            "u32::MAX followers",
            with_swarm(|s| {
                s.swarm.as_mut().expect("setup").topology = swarmgear_tests::star_setup(u32::MAX).topology
            }),
            Code::ResourceExhausted,
            "max_followers",
        ),
    ]
}

#[tokio::test]
async fn hostile_requests_get_a_precise_status_and_the_server_keeps_serving() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    for (name, request, code, names) in hostile() {
        let started = Instant::now();
        let status = client.simulate(request).await.expect_err(name);
        let elapsed = started.elapsed();
        println!("{name}: {:?} in {:.1} ms", status.code(), elapsed.as_secs_f64() * 1e3);
        assert_eq!(status.code(), code, "{name}: {status:?}");
        assert!(elapsed < HANG, "{name}: answered after {elapsed:?}");
        let named = match code {
            Code::ResourceExhausted => {
                let quota = status.get_details_quota_failure().expect("QuotaFailure");
                quota
                    .violations
                    .iter()
                    .any(|v| v.subject.starts_with(names) && v.description.contains("predicted"))
            }
            _ => {
                let bad = status.get_details_bad_request().expect("BadRequest");
                bad.field_violations.iter().any(|v| v.field == names)
            }
        };
        assert!(named, "{name}: the status does not name {names}: {status:?}");
        client.simulate(paper_square_simulate(1)).await.unwrap_or_else(|e| panic!("after {name}: {e:?}"));
    }
}

/// 500 000 empty flight logs (about 1 MB): refused on the first bad log, in a trailer every
/// client reads, without walking or allocating per log first.
#[tokio::test]
async fn half_a_million_empty_flight_logs_are_refused_quickly() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let request =
        v1::CalibrateDronesRequest { logs: vec![v1::FlightLog::default(); 500_000], ..Default::default() };
    let started = Instant::now();
    let status = client.calibrate_drones(request).await.expect_err("empty logs");
    let elapsed = started.elapsed();
    println!("500 000 empty logs: {:?} in {:.1} ms", status.code(), elapsed.as_secs_f64() * 1e3);
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    assert!(elapsed < HANG);
    let bad = status.get_details_bad_request().expect("BadRequest");
    assert!(bad.field_violations.len() <= 51, "{} violations", bad.field_violations.len());
    assert!(bad.field_violations[0].field.starts_with("logs[0]"), "{:?}", bad.field_violations[0]);
    client.simulate(paper_square_simulate(1)).await.expect("still serving");
}
