//! The walking leader's RPCs against the real server binary: `Simulate` with a walk, `TuneGait`
//! and `TuneMission` (unary and streaming) equal the in-process optimizer's results for the same
//! request and seed; bad gait fields name themselves and leave the server serving; an
//! infeasible gait is FAILED_PRECONDITION; a 50 ms deadline stops a long gait tuning.

use std::collections::BTreeMap;

use prost::Message;
use swarmgear_model::gait::GaitParams;
use swarmgear_model::walker::simulate_walk;
use swarmgear_optimizer::gait_tuning::tune_gait;
use swarmgear_optimizer::mission::tune_mission;
use swarmgear_optimizer::run_control::RunControl;
use swarmgear_proto::convert;
use swarmgear_proto::v1::{self, simulate_request, tune_gait_event, tune_mission_event};
use swarmgear_server::jobs::JobCancel;
use swarmgear_tests::{ServerProcess, assert_close, client, small_gait_call, small_mission_call};
use tokio_util::sync::CancellationToken;
use tonic::Code;
use tonic_types::StatusExt;

/// The schedule metadata maps (hash maps on the wire, so compared as sorted maps) and a zero
/// wall time, so the rest can be compared byte for byte (NaN fields included).
fn strip_meta(meta: Option<&mut v1::ScheduleMeta>) -> Vec<BTreeMap<String, f64>> {
    let Some(m) = meta else { return Vec::new() };
    let out = vec![m.parameters.drain().collect(), m.predicted_metrics.drain().collect()];
    m.software_version.clear();
    out
}

fn strip_gait(r: &mut v1::TuneGaitResponse) -> Vec<BTreeMap<String, f64>> {
    if let Some(run) = r.run.as_mut() {
        run.elapsed_s = 0.0;
    }
    strip_meta(r.schedule.as_mut().and_then(|s| s.meta.as_mut()))
}

fn strip_mission(r: &mut v1::TuneMissionResponse) -> Vec<BTreeMap<String, f64>> {
    if let Some(run) = r.run.as_mut() {
        run.elapsed_s = 0.0;
    }
    let mut maps = r.gait.as_mut().map(strip_gait).unwrap_or_default();
    if let Some(f) = r.formation.as_mut() {
        if let Some(run) = f.run.as_mut() {
            run.elapsed_s = 0.0;
        }
        maps.extend(strip_meta(f.schedule.as_mut().and_then(|s| s.meta.as_mut())));
    }
    maps
}

fn assert_same_gait(remote: &v1::TuneGaitResponse, local: &v1::TuneGaitResponse) {
    let (mut a, mut b) = (remote.clone(), local.clone());
    assert_eq!(strip_gait(&mut a), strip_gait(&mut b));
    assert_eq!(a.encode_to_vec(), b.encode_to_vec(), "responses differ:\n{a:?}\nvs\n{b:?}");
}

/// The server's tuned gait against the optimizer run directly: parameters, metrics, objective,
/// and the servo schedule (length, first and last frames) of a walk of the tuned gait.
fn check_against_optimizer(reply: &v1::TuneGaitResponse, call: &convert::GaitCall) {
    let local = tune_gait(&call.request, RunControl::default()).expect("tunes in process");
    let best = local.best.expect("a feasible gait");
    let robot = &call.request.walker.robot;
    let params: GaitParams =
        convert::gait_params("params", reply.params.as_ref().expect("params"), robot, 1.0).expect("converts");
    assert_eq!(params.gait, best.params.gait);
    assert_eq!(params.steps, best.params.steps);
    for (a, b, what) in [
        (params.beta_init_rad, best.params.beta_init_rad, "beta_init"),
        (params.servo_speed_rad_s, best.params.servo_speed_rad_s, "servo speed"),
        (params.command_period_s, best.params.command_period_s, "period"),
        (params.type2.alpha_max_rad, best.params.type2.alpha_max_rad, "alpha_max"),
        (params.type2.swing_height_m, best.params.type2.swing_height_m, "swing height"),
    ] {
        assert_close(a, b, what);
    }
    let m = reply.metrics.as_ref().expect("metrics");
    assert_close(m.mean_crosstrack_m, best.metrics.mean_crosstrack_m, "mean crosstrack");
    assert_close(m.max_crosstrack_m, best.metrics.max_crosstrack_m, "max crosstrack");
    assert_close(m.time_per_metre_s, best.metrics.time_per_metre_s, "time per metre");
    assert_close(reply.objective.as_ref().expect("objective").total, best.terms.total, "objective");
    assert_eq!(reply.run.as_ref().map(|r| r.evaluations), Some(local.evaluations as u64));
    let walk = simulate_walk(&call.request.walker.with_seed(call.request.seed), &best.params).expect("walks");
    let schedule = reply.schedule.as_ref().expect("schedule");
    assert_eq!(schedule.tracks.len(), 12);
    for (track, leg_joint) in schedule.tracks.iter().zip(0..) {
        let (leg, joint) = (leg_joint / 3, swarmgear_model::leg::Joint::ALL[leg_joint % 3]);
        assert_eq!(track.goal_rad.len(), walk.schedule.joints.len());
        let first = walk.schedule.joints.first().expect("frames")[leg].get(joint);
        let last = walk.schedule.joints.last().expect("frames")[leg].get(joint);
        assert_close(track.goal_rad[0], first, "first frame");
        assert_close(*track.goal_rad.last().expect("frames"), last, "last frame");
    }
}

/// The cancellation of an in-process job that nothing cancels.
fn never_cancelled() -> JobCancel {
    JobCancel { token: CancellationToken::new(), flag: swarmgear_model::cancel::CancelToken::new() }
}

#[tokio::test]
async fn simulate_walk_equals_the_model() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let call = small_gait_call(6, 3);
    let walker = call.request.walker;
    let gait = GaitParams::paper_type2().covering(&walker.robot, 0.5).expect("covers");
    let sim = convert::walk_simulation_to_proto(&walker, &gait, 0.5).expect("carried");
    let request = v1::SimulateRequest {
        scenario: Some(simulate_request::Scenario::Walk(sim)),
        seed: 3,
        include_trace: true,
    };
    let reply = client.simulate(request).await.expect("simulates").into_inner();
    let Some(v1::simulate_response::Result::Walk(w)) = reply.result else { panic!("a walk result") };
    let local = simulate_walk(&walker.with_seed(3), &gait).expect("walks");
    let m = w.metrics.expect("metrics");
    let l = &local.metrics;
    for (a, b, what) in [
        (m.mean_crosstrack_m, l.mean_crosstrack_m, "mean crosstrack"),
        (m.max_crosstrack_m, l.max_crosstrack_m, "max crosstrack"),
        (m.yaw_std_rad, l.yaw_std_rad, "yaw std"),
        (m.step_length_m, l.mean_step_length_m, "step"),
        (m.distance_m, l.distance_m, "distance"),
        (m.duration_s.expect("a single walk has a duration"), l.duration_s, "duration"),
        (m.max_torque_ratio, l.max_torque_ratio, "torque"),
    ] {
        assert_close(a, b, what);
    }
    // SPEC §2 sanity: a type-2 step advances by about the paper's 0.19 m, and 0.5 m is covered.
    assert!(m.step_length_m > 0.1 && m.step_length_m < 0.3, "step {}", m.step_length_m);
    assert!(m.distance_m >= 0.45, "distance {}", m.distance_m);
    let trace = w.trace.expect("trace requested");
    assert_eq!(trace.times_s.len(), local.body.len());
    assert_eq!(trace.feet.len(), 4);
    assert_eq!(trace.feet[3].position.len(), trace.times_s.len());
}

#[tokio::test]
async fn tune_gait_and_its_stream_equal_the_in_process_optimizer() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let call = small_gait_call(8, 5);
    let request = convert::gait_request_to_proto(&call).expect("carried");
    let remote = client.tune_gait(request.clone()).await.expect("tunes").into_inner();

    let local_call = convert::gait_request(&request).expect("converts");
    assert_eq!(local_call, call);
    let local = swarmgear_server::service::tune_gait_job(&local_call, &never_cancelled(), &|_| {})
        .expect("tunes in process");
    assert_same_gait(&remote, &local);
    check_against_optimizer(&remote, &call);
    assert_eq!(remote.per_gait.len(), 1);
    let back = convert::gait_result_from_proto(&remote, &call.request.walker.robot).expect("converts back");
    assert_eq!(back.evaluations as u64, remote.run.as_ref().map_or(0, |r| r.evaluations));

    let mut stream = client.tune_gait_stream(request).await.expect("admitted").into_inner();
    let mut events = Vec::new();
    while let Some(e) = stream.message().await.expect("stream ok") {
        events.push(e.event.expect("an event"));
    }
    let Some(tune_gait_event::Event::Result(last)) = events.pop() else {
        panic!("the last event is the result")
    };
    assert_same_gait(&last, &remote);
    assert!(!events.is_empty(), "progress events arrive");
    let mut previous = 0;
    for e in &events {
        let tune_gait_event::Event::Progress(p) = e else { panic!("only the last event is a result") };
        assert!(p.evaluations_done > previous, "monotone: {} after {previous}", p.evaluations_done);
        assert!(p.evaluations_done <= p.evaluations_budget);
        previous = p.evaluations_done;
    }
}

#[tokio::test]
async fn a_physics_reranking_and_a_physics_walk_over_grpc_equal_in_process() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let mut call = small_gait_call(8, 5);
    call.request.fidelity.rerank_top_k = 2;
    call.request.distance_m = 0.3;
    call.request.fidelity.physics.friction = 0.5;
    let request = convert::gait_request_to_proto(&call).expect("carried");
    let remote = client.tune_gait(request.clone()).await.expect("tunes").into_inner();
    let local = swarmgear_server::service::tune_gait_job(&call, &never_cancelled(), &|_| {})
        .expect("tunes in process");
    assert_same_gait(&remote, &local);
    let rerank = remote.physics_rerank.as_ref().expect("re-ranked");
    assert_eq!(rerank.candidates.len(), 2);
    let back = convert::gait_result_from_proto(&remote, &call.request.walker.robot).expect("converts back");
    let direct = tune_gait(&call.request, RunControl::default()).expect("tunes");
    assert_eq!(back.multi_fidelity, direct.multi_fidelity);

    // The physics walker in Simulate: the same walk as the physics crate's.
    let walker = call.request.walker;
    let gait = GaitParams::paper_type2().covering(&walker.robot, 0.3).expect("covers");
    let physics = call.request.fidelity.physics;
    let sim = convert::physics_walk_simulation_to_proto(&walker, &physics, &gait, 0.3).expect("carried");
    let request = v1::SimulateRequest {
        scenario: Some(simulate_request::Scenario::Walk(sim)),
        seed: 3,
        include_trace: false,
    };
    let reply = client.simulate(request).await.expect("simulates").into_inner();
    let Some(v1::simulate_response::Result::Walk(w)) = reply.result else { panic!("a walk result") };
    // The default servos have tracking noise: the call's seed picks the walk.
    let local = swarmgear_physics::simulate_walk(&walker.with_seed(3), &physics, &gait).expect("walks");
    let other = swarmgear_physics::simulate_walk(&walker.with_seed(4), &physics, &gait).expect("walks");
    let m = w.metrics.expect("metrics");
    assert_eq!(m.mean_crosstrack_m, local.metrics.walk.mean_crosstrack_m);
    assert_eq!(m.distance_m, local.metrics.walk.distance_m);
    assert_ne!(m.mean_crosstrack_m, other.metrics.walk.mean_crosstrack_m);
}

#[tokio::test]
async fn tune_mission_and_its_stream_equal_the_in_process_optimizer() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let call = small_mission_call(6, 8, 2);
    let request = convert::mission_request_to_proto(&call).expect("carried");
    let mut remote = client.tune_mission(request.clone()).await.expect("tunes").into_inner();

    let local_call = convert::mission_request(&request).expect("converts");
    assert_eq!(local_call, call);
    let mut local = swarmgear_server::service::tune_mission_job(&local_call, &never_cancelled(), &|_| {})
        .expect("tunes in process");
    let mut stripped = remote.clone();
    assert_eq!(strip_mission(&mut stripped), strip_mission(&mut local));
    assert_eq!(stripped.encode_to_vec(), local.encode_to_vec());

    // The optimizer itself, with its own formation stage, gives the same figures.
    let direct =
        tune_mission(&call.request, &call.formation, RunControl::default()).expect("tunes in process");
    let m = remote.metrics.as_ref().expect("metrics");
    let f = &direct.tuned.figures;
    assert_close(m.leader_rmse_m, f.leader.rmse_m, "leader rmse");
    assert_close(m.followers_rmse_m, f.followers_overall.rmse_m, "followers rmse");
    assert_close(m.overall_rmse_m, f.overall.rmse_m, "overall rmse");
    assert_close(m.overall_max_error_m, f.overall.max_m, "overall max");
    let formation = remote.formation.as_ref().expect("formation");
    let p = formation.params.as_ref().expect("params");
    assert_close(p.stiffness_n_m, direct.formation.params.k, "K");
    assert_close(p.velocity_gain_n_s_m, direct.formation.params.kv, "K_v");
    assert_eq!(remote.formation_source, direct.formation.source);
    let drones = formation.schedule.as_ref().expect("drone schedule");
    assert_eq!(drones.tracks.len(), 3);
    assert!(!drones.tracks[0].times_s.is_empty());

    let mut stream = client.tune_mission_stream(request).await.expect("admitted").into_inner();
    let mut events = Vec::new();
    while let Some(e) = stream.message().await.expect("stream ok") {
        events.push(e.event.expect("an event"));
    }
    let Some(tune_mission_event::Event::Result(mut last)) = events.pop() else { panic!("result last") };
    assert_eq!(strip_mission(&mut last), strip_mission(&mut remote));
    assert_eq!(last.encode_to_vec(), remote.encode_to_vec());
    let mut previous = 0;
    let mut stages = Vec::new();
    for e in &events {
        let tune_mission_event::Event::Progress(p) = e else { panic!("only the last event is a result") };
        assert!(p.evaluations_done > previous, "monotone: {} after {previous}", p.evaluations_done);
        previous = p.evaluations_done;
        stages.push(p.stage.clone());
    }
    assert!(stages.iter().any(|s| s == "gait"), "{stages:?}");
    assert!(stages.iter().any(|s| s == "formation"), "{stages:?}");
}

#[tokio::test]
async fn bad_gait_fields_are_named_and_the_server_keeps_serving() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    let call = small_gait_call(6, 1);
    let walker = call.request.walker;
    let gait = GaitParams::paper_type2().covering(&walker.robot, 0.5).expect("covers");
    let good = convert::walk_simulation_to_proto(&walker, &gait, 0.5).expect("carried");
    let simulate = |sim: v1::WalkSimulation| v1::SimulateRequest {
        scenario: Some(simulate_request::Scenario::Walk(sim)),
        seed: 1,
        include_trace: false,
    };
    let expect_field = |status: tonic::Status, field: &str| {
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        let bad = status.get_details_bad_request().expect("BadRequest detail");
        assert!(bad.field_violations.iter().any(|v| v.field == field), "{field} not in {bad:?}");
    };

    // Out of the wire's range: refused by validation.
    let mut sim = good.clone();
    sim.gait.as_mut().expect("gait").beta_init_rad = 2.0;
    expect_field(client.simulate(simulate(sim)).await.expect_err("β ≥ π/2"), "walk.gait.beta_init_rad");
    // Inside the wire's range but past the model's (α_max ≤ 60°): refused by the model.
    let mut sim = good.clone();
    sim.gait.as_mut().expect("gait").alpha_max_rad = Some(1.2);
    expect_field(client.simulate(simulate(sim)).await.expect_err("α_max 69°"), "walk.gait.alpha_max_rad");
    // Foot targets out of reach (SPEC §2: s = 1 with a flat spiral overshoots the straight leg).
    let mut trot = GaitParams::paper_type1();
    trot.type1.stance_start_fraction = 1.0;
    trot.type1.spiral_compression = 0.05;
    let sim = convert::walk_simulation_to_proto(&walker, &trot, 0.5).expect("carried");
    let status = client.simulate(simulate(sim)).await.expect_err("unreachable");
    assert!(status.message().contains("out of reach"), "{}", status.message());
    expect_field(status, "walk.gait");
    // A tuning bound below the model's β range.
    let mut request = convert::gait_request_to_proto(&call).expect("carried");
    if let Some(b) = request.tuning.as_mut().and_then(|t| t.bounds.as_mut()) {
        b.beta_init_rad = Some(v1::Range { min: 0.05, max: 0.9 });
    }
    expect_field(client.tune_gait(request).await.expect_err("β bound"), "tuning.bounds.beta_init_rad");

    // Every candidate over a 5 % torque margin: infeasible, with the reason.
    let mut request = convert::gait_request_to_proto(&call).expect("carried");
    request.walk.as_mut().expect("walk").torque_margin = Some(0.05);
    let status = client.tune_gait(request).await.expect_err("infeasible");
    assert_eq!(status.code(), Code::FailedPrecondition, "{status:?}");
    assert!(status.message().contains("no feasible gait"), "{}", status.message());

    let reply = client.simulate(simulate(good)).await.expect("still serving").into_inner();
    assert!(matches!(reply.result, Some(v1::simulate_response::Result::Walk(_))));
}

#[tokio::test]
async fn a_50_ms_deadline_stops_a_long_gait_tuning() {
    let server = ServerProcess::start(&["--max-concurrent-jobs", "1"]).expect("server starts");
    let mut client = client(&server).await;
    let mut long = small_gait_call(5_000, 1);
    long.request.trials = 8;
    long.request.budget.sd_tolerance = 1e-300;
    let wire = convert::gait_request_to_proto(&long).expect("carried");
    let mut request = tonic::Request::new(wire);
    // The header alone, without tonic's client-side timer, so the code seen is the server's.
    request.metadata_mut().insert("grpc-timeout", "50m".parse().expect("ascii"));
    let status = client.tune_gait(request).await.expect_err("deadline");
    // As in rpc.rs: tonic's own timer on the same header may win the race and say CANCELLED.
    let client_timer = status.code() == Code::Cancelled && status.message() == "Timeout expired";
    assert!(status.code() == Code::DeadlineExceeded || client_timer, "{status:?}");
    // The job stops at its next evaluation and frees the single slot for the next tuning.
    let small = convert::gait_request_to_proto(&small_gait_call(6, 1)).expect("carried");
    for _ in 0..500 {
        match client.tune_gait(small.clone()).await {
            Ok(_) => return,
            Err(s) if s.code() == Code::ResourceExhausted => {
                tokio::time::sleep(std::time::Duration::from_millis(20)).await;
            }
            Err(s) => panic!("unexpected {s:?}"),
        }
    }
    panic!("the cancelled gait tuning never released its slot");
}
