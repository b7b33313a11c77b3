//! Every wired RPC against the real server binary: results equal the in-process domain code's for
//! the same request and seed, bad input names its field and leaves the server serving, deadlines
//! stop tunings promptly, and the job limit refuses one job too many.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use prost::Message;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::simulate_metrics;
use swarmgear_optimizer::formation::{
    Budget, CandidateParams, FormationRequest, evaluate_params, tune_formation, tune_formation_from,
};
use swarmgear_optimizer::run_control::RunControl;
use swarmgear_optimizer::sweep::{SweepRequest, sweep};
use swarmgear_proto::convert::{self, BaselineReport, FormationCall};
use swarmgear_proto::v1::{self, simulate_request, trajectory, tune_formation_event};
use swarmgear_tests::{ServerProcess, client, paper_square_simulate, paper_square_tuning};
use tonic::Code;
use tonic_types::StatusExt;

fn swarm_metrics(reply: &v1::SimulateResponse) -> &v1::FormationMetrics {
    match &reply.result {
        Some(v1::simulate_response::Result::Swarm(s)) => s.metrics.as_ref().expect("metrics"),
        other => panic!("expected a swarm result, got {other:?}"),
    }
}

#[tokio::test]
async fn simulate_equals_the_in_process_model() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let request = paper_square_simulate(3);
    let reply = client.simulate(request.clone()).await.expect("simulates").into_inner();

    let Some(simulate_request::Scenario::Swarm(sim)) = &request.scenario else { unreachable!() };
    let scenario = convert::swarm_simulation("swarm", sim, 3).expect("converts");
    // The model itself, not the handler's code: the server's answer must be the simulator's.
    let local = simulate_metrics(&scenario.config, &mut PassThrough).expect("runs");
    assert_eq!(swarm_metrics(&reply), &convert::formation_metrics(&local));

    let m = swarm_metrics(&reply);
    assert_eq!(m.drones.len(), 3);
    // SPEC §6 sanity: the paper's link keeps paper-square's followers within decimetres.
    assert!(m.rms_error_m > 0.0 && m.rms_error_m < 0.3, "rms {}", m.rms_error_m);
    assert!((m.leader_max_speed_m_s - 0.65).abs() < 0.05, "leader peak {}", m.leader_max_speed_m_s);
    assert_eq!(reply.run.as_ref().map(|r| r.seed), Some(3));

    let mut traced = request.clone();
    traced.include_trace = true;
    let reply = client.simulate(traced).await.expect("simulates").into_inner();
    let Some(v1::simulate_response::Result::Swarm(s)) = reply.result else { panic!("swarm result") };
    let trace = s.trace.expect("trace requested");
    assert_eq!(trace.followers.len(), 3);
    assert_eq!(trace.times_s.len(), trace.leader.len());
    assert_eq!(trace.followers[0].position.len(), trace.times_s.len());
}

#[tokio::test]
async fn tune_formation_and_its_stream_equal_the_in_process_optimizer() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let request = paper_square_tuning(12, 5);
    let mut remote = client.tune_formation(request.clone()).await.expect("tunes").into_inner();

    let call = convert::formation_request(&request).expect("converts");
    // The optimizer itself, not the handler's code: the server's tuning must be the optimizer's.
    let local = tune_formation(&call.request, None, RunControl::default()).expect("tunes in process");
    let reply = convert::formation_reply_from_proto(&remote).expect("reads back");
    assert_eq!(reply.result, local);
    // Wall time is the only field that may differ between two runs of the server.
    remote.run.as_mut().expect("run info").elapsed_s = 0.0;
    let zeta_in_meta = remote
        .schedule
        .as_ref()
        .and_then(|s| s.meta.as_ref())
        .and_then(|m| m.parameters.get("zeta").copied());
    let params = remote.params.as_ref().expect("params");
    assert!((params.zeta - 1.0).abs() < 1e-9, "ζ = 1 by construction, got {}", params.zeta);
    let schedule = remote.schedule.as_ref().expect("schedule");
    assert_eq!(schedule.tracks.len(), 3);
    assert_eq!(schedule.tracks.iter().map(|t| t.system_id).collect::<Vec<_>>(), [1, 2, 3]);
    let meta = schedule.meta.as_ref().expect("meta");
    assert_eq!(meta.seed, 5);
    assert_eq!(zeta_in_meta, Some(params.zeta));
    assert_eq!(remote.run.as_ref().map(|r| r.evaluations), Some(12));

    let mut stream = client.tune_formation_stream(request).await.expect("streams").into_inner();
    let (mut progress, mut last_done, mut result) = (0, 0, None);
    while let Some(event) = stream.message().await.expect("stream ok") {
        match event.event.expect("event") {
            tune_formation_event::Event::Progress(p) => {
                assert!(result.is_none(), "progress after the result");
                // 12 search evaluations and the default 40 of the paper-set reference search.
                assert!(p.evaluations_done > last_done && p.evaluations_budget == 52, "{p:?}");
                last_done = p.evaluations_done;
                progress += 1;
            }
            tune_formation_event::Event::Result(r) => result = Some(r),
        }
    }
    assert!(progress > 0, "no progress events");
    let mut streamed = result.expect("a final result");
    streamed.run.as_mut().expect("run info").elapsed_s = 0.0;
    same_response(&mut streamed, &mut remote.clone());
}

/// Asserts two responses are equal. The schedule's metadata maps are compared as sorted maps (a
/// prost map is a `HashMap`, encoded in its iteration order), the rest as encoded bytes.
fn same_response(a: &mut v1::TuneFormationResponse, b: &mut v1::TuneFormationResponse) {
    let maps = |r: &mut v1::TuneFormationResponse| {
        let meta = r.schedule.as_mut().and_then(|s| s.meta.as_mut()).expect("schedule meta");
        let p: BTreeMap<String, f64> = std::mem::take(&mut meta.parameters).into_iter().collect();
        let m: BTreeMap<String, f64> = std::mem::take(&mut meta.predicted_metrics).into_iter().collect();
        (p, m)
    };
    let (ma, mb) = (maps(a), maps(b));
    assert_eq!(ma, mb);
    assert!(!ma.0.is_empty() && !ma.1.is_empty(), "metadata is filled");
    assert_eq!(a.encode_to_vec(), b.encode_to_vec());
}

/// Each bad request, the code it must get and the field its violation must name.
fn bad_requests() -> Vec<(&'static str, v1::SimulateRequest, &'static str)> {
    let with_samples = |samples: Vec<(f64, f64)>| {
        let mut r = paper_square_simulate(1);
        if let Some(simulate_request::Scenario::Swarm(s)) = &mut r.scenario {
            s.leader = Some(v1::Trajectory {
                kind: Some(trajectory::Kind::Samples(v1::SampledTrajectory {
                    samples: samples
                        .into_iter()
                        .map(|(t, x)| v1::TrajectorySample { t, x, y: 0.0, z: 1.0, yaw: 0.0 })
                        .collect(),
                })),
                sample_period_s: None,
            });
        }
        r
    };
    let mut disconnected = paper_square_simulate(1);
    if let Some(simulate_request::Scenario::Swarm(s)) = &mut disconnected.scenario {
        s.swarm.as_mut().expect("setup").topology = Some(v1::Topology {
            kind: Some(v1::topology::Kind::Edges(v1::EdgeList {
                followers: 3,
                edges: vec![v1::Edge { a: 0, b: 1 }, v1::Edge { a: 1, b: 2 }],
            })),
        });
    }
    let mut nan_gain = paper_square_simulate(1);
    if let Some(simulate_request::Scenario::Swarm(s)) = &mut nan_gain.scenario {
        s.controller = Some(v1::swarm_simulation::Controller::Impedance(v1::ImpedanceParams {
            mass_kg: 1.9,
            damping_n_s_m: 12.6,
            stiffness_n_m: f64::NAN,
            velocity_gain_n_s_m: 0.0,
            ..Default::default()
        }));
    }
    vec![
        ("NaN position", with_samples(vec![(0.0, 0.0), (1.0, f64::NAN)]), "swarm.leader.samples.samples[1]"),
        ("NaN gain", nan_gain, "swarm.impedance.stiffness_n_m"),
        ("empty trajectory", with_samples(vec![]), "swarm.leader.samples.samples"),
        ("non-monotonic", with_samples(vec![(0.0, 0.0), (-1.0, 0.0)]), "swarm.leader.samples.samples[1].t"),
        ("disconnected", disconnected, "swarm.swarm.topology"),
    ]
}

#[tokio::test]
async fn every_bad_input_names_its_field_and_the_server_keeps_serving() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    for (name, request, field) in bad_requests() {
        let status = client.simulate(request).await.expect_err(name);
        assert_eq!(status.code(), Code::InvalidArgument, "{name}: {status:?}");
        let bad = status.get_details_bad_request().expect("BadRequest details");
        assert!(
            bad.field_violations.iter().any(|v| v.field.starts_with(field)),
            "{name}: expected a violation on {field}, got {:?}",
            bad.field_violations
        );
        assert!(status.message().contains(field), "{name}: message {:?} names no field", status.message());
        client.simulate(paper_square_simulate(1)).await.unwrap_or_else(|e| panic!("after {name}: {e:?}"));
    }

    // Out-of-range tuning bounds.
    let mut request = paper_square_tuning(12, 1);
    if let Some(t) = &mut request.tuning {
        t.bounds = Some(v1::FormationBounds {
            omega_n_rad_s: Some(v1::Range { min: 5.0, max: 1.0 }),
            ..Default::default()
        });
    }
    let status = client.tune_formation(request).await.expect_err("bounds");
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    let bad = status.get_details_bad_request().expect("BadRequest details");
    assert!(
        bad.field_violations.iter().any(|v| v.field.starts_with("tuning.bounds.omega_n_rad_s")),
        "{bad:?}"
    );
    client.simulate(paper_square_simulate(1)).await.expect("still serving");
}

#[tokio::test]
async fn a_50_ms_deadline_stops_a_long_tuning_promptly() {
    let server = ServerProcess::start(&["--max-concurrent-jobs", "1"]).expect("server starts");
    let mut client = client(&server).await;
    // Particle swarm spends its whole budget (Nelder–Mead may converge before the deadline).
    let mut long = paper_square_tuning(50_000, 1);
    if let Some(budget) = long.tuning.as_mut().and_then(|t| t.budget.as_mut()) {
        budget.solver = v1::Solver::ParticleSwarm as i32;
    }
    let mut request = tonic::Request::new(long);
    // The header alone, without tonic's client-side timer, so the code seen is the server's.
    request.metadata_mut().insert("grpc-timeout", "50m".parse().expect("ascii"));
    let started = Instant::now();
    let status = client.tune_formation(request).await.expect_err("deadline");
    let elapsed = started.elapsed();
    // The server answers DEADLINE_EXCEEDED shortly before the deadline; tonic's client runs its
    // own timer on the same header and, when that wins the race on a loaded machine, reports
    // CANCELLED "Timeout expired" instead. Either way the call ends at the deadline, and the slot
    // check below proves the server really stopped the job.
    let client_timer = status.code() == Code::Cancelled && status.message() == "Timeout expired";
    assert!(status.code() == Code::DeadlineExceeded || client_timer, "{status:?} after {elapsed:?}");
    assert!(elapsed < Duration::from_millis(200), "answered after {elapsed:?}");
    // The job really stopped: with one slot, the next tuning is admitted.
    let mut admitted = false;
    for _ in 0..100 {
        match client.tune_formation(paper_square_tuning(4, 1)).await {
            // Admitted: a tuning this short may end with a schedule that fails verification.
            Ok(_) => {
                admitted = true;
                break;
            }
            Err(s) if s.code() == Code::FailedPrecondition => {
                admitted = true;
                break;
            }
            Err(s) if s.code() == Code::ResourceExhausted => {
                tokio::time::sleep(Duration::from_millis(20)).await
            }
            Err(s) => panic!("unexpected {s:?}"),
        }
    }
    assert!(admitted, "the cancelled job never released its slot");
}

#[tokio::test]
async fn one_job_more_than_the_limit_is_resource_exhausted() {
    let server = ServerProcess::start(&["--max-concurrent-jobs", "1", "--max-queued-jobs", "0"])
        .expect("server starts");
    let mut client = client(&server).await;
    let mut long = paper_square_tuning(50_000, 1);
    if let Some(budget) = long.tuning.as_mut().and_then(|t| t.budget.as_mut()) {
        budget.solver = v1::Solver::ParticleSwarm as i32; // spends its whole budget
    }
    let mut running = client.tune_formation_stream(long).await.expect("admitted").into_inner();
    // The first event proves the job holds its slot.
    running.message().await.expect("stream ok").expect("an event");
    // A tuning predicted large (a few seconds of CPU) needs a job slot; a 12-evaluation one would
    // run in the small-call lane beside it.
    let status = client.tune_formation(paper_square_tuning(20_000, 1)).await.expect_err("over the limit");
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    // Not a tuning job: Simulate is still served.
    client.simulate(paper_square_simulate(1)).await.expect("simulate is not a job");
    drop(running);
}

/// A start point, a baseline and the paper-set reference over gRPC equal the optimizer run
/// in-process on the same domain request (sent domain → wire, so the server's request is it).
#[tokio::test]
async fn start_point_baseline_and_reference_equal_the_in_process_optimizer() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let request = FormationRequest {
        budget: Budget { max_evaluations: 16, starts: 2, reference_evaluations: 6 },
        seed: 11,
        ..FormationRequest::default()
    };
    let initial = [3.0, 4.5];
    let paper = ImpedanceParams { m: 1.9, d: 12.6, k: 20.88, kv: -12.0 };
    let call = FormationCall {
        initial: Some(initial),
        baseline: Some(paper),
        ..convert::formation_request(&convert::formation_request_to_proto(&request).expect("wire"))
            .expect("back")
    };
    let wire = convert::formation_call_to_proto(&call).expect("representable");
    let remote = client.tune_formation(wire).await.expect("tunes").into_inner();
    let reply = convert::formation_reply_from_proto(&remote).expect("reads back");

    let local = tune_formation_from(&call.request, initial, None, RunControl::default()).expect("in process");
    assert_eq!(reply.result, local);
    let reference = local.reference.as_ref().expect("reference_evaluations > 0 runs the paper set");
    assert_eq!(reference.evaluations, 6);
    let baseline = evaluate_params(&call.request, &CandidateParams::Impedance(paper), None).expect("runs");
    assert_eq!(reply.baseline, Some(BaselineReport { metrics: baseline.metrics, terms: baseline.terms }));
    // The baseline is the paper's own link; the tuned one is at least as good on the same objective.
    assert!(local.best.terms.total <= baseline.terms.total + 1e-12);
    assert!(remote.metrics.iter().flat_map(|m| &m.drones).all(|d| d.delay_s.is_none()));

    // Without a reference budget the comparison is absent.
    let mut off = call.clone();
    off.request.budget.reference_evaluations = 0;
    off.baseline = None;
    let remote =
        client.tune_formation(convert::formation_call_to_proto(&off).expect("wire")).await.expect("tunes");
    let remote = remote.into_inner();
    assert!(remote.reference.is_none() && remote.baseline_metrics.is_none());
}

/// A sweep over gRPC equals `optimizer::sweep` in-process: the same candidates, ranked the same,
/// with the same tuned gains, metrics and objectives.
#[tokio::test]
async fn a_sweep_equals_the_in_process_sweep() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let base = FormationRequest {
        budget: Budget { max_evaluations: 10, starts: 1, reference_evaluations: 0 },
        seed: 2,
        ..FormationRequest::default()
    };
    let request = SweepRequest::standard(base.clone()).expect("standard sweep");
    let call = FormationCall {
        sweep: Some(request.clone()),
        ..convert::formation_request(&paper_square_tuning(10, 2)).expect("call")
    };
    let call = FormationCall { request: base, ..call };
    let wire = convert::formation_call_to_proto(&call).expect("representable");
    let remote = client.tune_formation(wire).await.expect("sweeps").into_inner();
    let reply = convert::formation_reply_from_proto(&remote).expect("reads back");
    let local = sweep(&request, None, RunControl::default()).expect("in process");

    assert_eq!(reply.candidates.len(), 4);
    for (r, l) in reply.candidates.iter().zip(&local.entries) {
        assert_eq!(r.name, l.name);
        assert_eq!(r.controller, l.controller);
        assert_eq!(r.best, l.result.best, "{}", r.name);
        assert_eq!(r.active_bounds, l.result.active_bounds, "{}", r.name);
        assert_eq!(r.evaluations, l.result.evaluations);
    }
    assert_eq!(reply.result.best, local.entries[0].result.best);
    assert_eq!(reply.result.evaluations, local.evaluations);
    assert_eq!(remote.run.as_ref().map(|r| r.evaluations), Some(40));
    assert!(remote.schedule.is_some_and(|s| s.tracks.len() == 3));
}

/// A sweep whose total work passes the server's evaluation limit is refused before it starts.
#[tokio::test]
async fn a_sweep_over_the_evaluation_limit_is_resource_exhausted() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let mut request = paper_square_tuning(30_000, 1);
    if let Some(t) = request.tuning.as_mut() {
        t.sweep = Some(v1::FormationSweep {
            controllers: vec![v1::ControllerKind::Impedance as i32, v1::ControllerKind::Apf as i32],
            ..Default::default()
        });
        t.reference_evaluations = Some(0);
    }
    // Three topologies and the APF: 4 candidates × 30 000 passes the default limit of 100 000,
    // though each budget alone is within it.
    if let Some(t) = request.tuning.as_mut().and_then(|t| t.sweep.as_mut()) {
        t.topologies = [v1::TopologyPreset::Star, v1::TopologyPreset::Ring, v1::TopologyPreset::Tree]
            .map(|p| v1::Topology {
                kind: Some(v1::topology::Kind::Preset(v1::PresetTopology { preset: p as i32, followers: 3 })),
            })
            .to_vec();
    }
    let status = client.tune_formation(request).await.expect_err("over the limit");
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    assert!(status.message().contains("120000"), "{}", status.message());
    client.simulate(paper_square_simulate(1)).await.expect("still serving");
}
