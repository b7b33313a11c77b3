//! Unit tests of the formation conversions: defaults, named errors, and the round trips
//! domain → wire → domain of requests (start point, baseline, sweep, safety filter, schedule)
//! and of results.

use std::collections::BTreeMap;
use std::time::Duration;

use swarmgear_model::Vec3;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::OffsetFrame;
use swarmgear_model::topology::Topology;
use swarmgear_model::trajectory::{Sample, Trajectory};
use swarmgear_optimizer::formation::CandidateParams;
use swarmgear_optimizer::formation::{FormationResult, SolverChoice, evaluate_params, tune_formation};
use swarmgear_optimizer::placement::HalfSpace;
use swarmgear_optimizer::run_control::RunControl;
use swarmgear_optimizer::schedule::{DroneSchedule, DroneTrack, ScheduleMeta};

use super::*;

fn request() -> v1::TuneFormationRequest {
    v1::TuneFormationRequest {
        leader: Some(v1::Trajectory {
            kind: Some(v1::trajectory::Kind::PaperSquare(v1::PaperSquare::default())),
            sample_period_s: None,
        }),
        swarm: Some(v1::SwarmSetup {
            topology: Some(v1::Topology {
                kind: Some(v1::topology::Kind::Preset(v1::PresetTopology {
                    preset: v1::TopologyPreset::Star as i32,
                    followers: 3,
                })),
            }),
            ..Default::default()
        }),
        tuning: None,
        seed: 9,
        schedule: None,
    }
}

fn with(t: v1::FormationTuning) -> v1::TuneFormationRequest {
    v1::TuneFormationRequest { tuning: Some(t), ..request() }
}

#[test]
fn absent_tuning_takes_the_optimizer_defaults_on_paper_square() {
    let call = formation_request(&request()).expect("valid");
    let d = FormationRequest::default();
    // The in-process default, the paper-set comparison included.
    assert_eq!(call.request.budget, d.budget);
    assert_eq!(call.request.budget.reference_evaluations, 40);
    let mut expected = FormationRequest { seed: 9, ..d };
    // The polygon's offsets equal the paper triangle up to rounding of the angles.
    for (a, b) in call.request.offsets.iter().zip(&expected.offsets) {
        assert!((a - b).norm() < 1e-12, "{a:?} vs {b:?}");
    }
    expected.offsets.clone_from(&call.request.offsets);
    assert_eq!(call.request, expected);
    assert_eq!(call.system_ids, [1, 2, 3]);
    assert_eq!(call.schedule_limits, DroneLimits::default());
    assert!(call.safety_filter.is_none() && call.initial.is_none() && call.baseline.is_none());
    assert!(call.sweep.is_none());
}

#[test]
fn reference_evaluations_are_honoured() {
    let t = v1::FormationTuning { reference_evaluations: Some(0), ..Default::default() };
    assert_eq!(formation_request(&with(t)).expect("valid").request.budget.reference_evaluations, 0);
    let t = v1::FormationTuning { reference_evaluations: Some(2), ..Default::default() };
    assert_eq!(formation_request(&with(t)).expect_err("too few").field(), "tuning");
}

#[test]
fn bad_tuning_fields_are_named() {
    let range = |min, max| Some(v1::Range { min, max });
    let bounds = |omega| v1::FormationBounds { omega_n_rad_s: omega, ..Default::default() };
    let e = formation_request(&with(v1::FormationTuning {
        bounds: Some(bounds(range(3.0, 1.0))),
        ..Default::default()
    }));
    assert_eq!(e.expect_err("empty range").field(), "tuning.bounds.omega_n_rad_s");
    let e = formation_request(&with(v1::FormationTuning {
        bounds: Some(bounds(range(0.0, 1.0))),
        ..Default::default()
    }));
    assert_eq!(e.expect_err("ω_n = 0").field(), "tuning.bounds.omega_n_rad_s.min");
    let budget = v1::Budget { evaluations: Some(3), starts: Some(1), solver: 0 };
    let e = formation_request(&with(v1::FormationTuning { budget: Some(budget), ..Default::default() }));
    assert_eq!(e.expect_err("too few").field(), "tuning.budget.evaluations");
    let zero = v1::FormationWeights {
        rms_error: Some(0.0),
        max_error: Some(0.0),
        speed_excess: Some(0.0),
        accel_excess: Some(0.0),
        separation: Some(0.0),
        overshoot: Some(0.0),
    };
    let e = formation_request(&with(v1::FormationTuning { weights: Some(zero), ..Default::default() }));
    assert_eq!(e.expect_err("all zero").field(), "tuning.weights");

    // A start point outside the default ω_n bounds [0.5, 8] (ω_n = 10) or K_v bounds is refused.
    let link = |k: f64, kv: f64| v1::ImpedanceParams {
        mass_kg: 1.0,
        stiffness_n_m: k,
        velocity_gain_n_s_m: kv,
        ..Default::default()
    };
    let e = formation_request(&with(v1::FormationTuning {
        initial: Some(link(100.0, 0.0)),
        ..Default::default()
    }));
    assert_eq!(e.expect_err("ω_n = 10").field(), "tuning.initial.stiffness_n_m");
    let e = formation_request(&with(v1::FormationTuning {
        initial: Some(link(4.0, 31.0)),
        ..Default::default()
    }));
    assert_eq!(e.expect_err("K_v = 31").field(), "tuning.initial.velocity_gain_n_s_m");
    let ok = formation_request(&with(v1::FormationTuning {
        initial: Some(link(4.0, -3.0)),
        ..Default::default()
    }));
    assert_eq!(ok.expect("valid").initial, Some([2.0, -3.0]));
    let both = v1::FormationTuning {
        initial: Some(link(4.0, 0.0)),
        sweep: Some(v1::FormationSweep::default()),
        ..Default::default()
    };
    assert_eq!(formation_request(&with(both)).expect_err("initial + sweep").field(), "tuning.initial");
    let nan = v1::ImpedanceParams { stiffness_n_m: f64::NAN, ..link(1.0, 0.0) };
    let e = formation_request(&with(v1::FormationTuning { baseline: Some(nan), ..Default::default() }));
    assert_eq!(e.expect_err("NaN baseline").field(), "tuning.baseline.stiffness_n_m");

    let twice = v1::FormationSweep {
        controllers: vec![v1::ControllerKind::Apf as i32, v1::ControllerKind::Apf as i32],
        ..Default::default()
    };
    let e = formation_request(&with(v1::FormationTuning { sweep: Some(twice), ..Default::default() }));
    assert_eq!(e.expect_err("duplicate").field(), "tuning.sweep.controllers[1]");
}

#[test]
fn sweeps_default_to_the_requests_topology_and_label_their_candidates() {
    let ring = v1::Topology {
        kind: Some(v1::topology::Kind::Preset(v1::PresetTopology {
            preset: v1::TopologyPreset::Ring as i32,
            followers: 3,
        })),
    };
    let chain = v1::Topology {
        kind: Some(v1::topology::Kind::Edges(v1::EdgeList {
            followers: 3,
            edges: vec![v1::Edge { a: 0, b: 1 }, v1::Edge { a: 1, b: 2 }, v1::Edge { a: 2, b: 3 }],
        })),
    };
    let sweep = v1::FormationSweep {
        topologies: vec![ring, chain],
        controllers: vec![v1::ControllerKind::Impedance as i32, v1::ControllerKind::Apf as i32],
        ..Default::default()
    };
    let call = formation_request(&with(v1::FormationTuning { sweep: Some(sweep), ..Default::default() }))
        .expect("valid");
    let names: Vec<_> =
        call.sweep.as_ref().expect("sweep").candidates.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["ring", "edges1", "apf"]);
    let call = formation_request(&with(v1::FormationTuning {
        sweep: Some(Default::default()),
        ..Default::default()
    }))
    .expect("valid");
    let s = call.sweep.expect("sweep");
    assert_eq!(s.candidates.len(), 1);
    assert_eq!(s.candidates[0].controller, call.request.controller);
}

#[test]
fn schedule_ids_are_checked() {
    let mut r = request();
    r.schedule = Some(v1::DroneScheduleOptions { system_ids: vec![4, 0, 6], ..Default::default() });
    assert_eq!(formation_request(&r).expect_err("id 0").field(), "schedule.system_ids[1]");
    r.schedule = Some(v1::DroneScheduleOptions { system_ids: vec![4, 5], ..Default::default() });
    assert_eq!(formation_request(&r).expect_err("count").field(), "schedule.system_ids");
    r.schedule = Some(v1::DroneScheduleOptions { system_ids: vec![7, 8, 9], ..Default::default() });
    assert_eq!(formation_request(&r).expect("valid").system_ids, [7, 8, 9]);
}

/// A leader with yaws, a custom graph, non-default everything the wire carries.
fn full_call() -> FormationCall {
    let samples: Vec<Sample> = (0..200)
        .map(|i| {
            let t = 0.025 * f64::from(i);
            Sample { t, position: Vec3::new(0.1 * t, 0.05 * t * t, 1.0), yaw: Some(0.01 * t) }
        })
        .collect();
    let leader = Trajectory::new(&samples).expect("valid leader");
    let topology = Topology::custom(3, &[(0, 1), (1, 2), (2, 3)]).expect("connected");
    let mut request = FormationRequest {
        leader,
        frame: OffsetFrame::LeaderHeading,
        controller: ControllerFamily::Impedance { topology, mass: 2.5 },
        dt: 0.02,
        seed: 77,
        ..FormationRequest::default()
    };
    request.bounds.omega_n = Interval::new(1.0, 6.0);
    request.bounds.k_att = Interval::new(0.3, 4.0);
    request.weights.overshoot = 0.7;
    request.limits.accel_fraction = 0.8;
    request.limits.d_min = 0.25;
    request.budget = Budget { max_evaluations: 60, starts: 3, reference_evaluations: 5 };
    request.solver = SolverChoice::ParticleSwarm { particles: WIRE_PARTICLES };
    request.drone.noise_std = 0.01;
    let mut filter =
        SafetyFilterSettings { d_min: 0.35, barrier_rate: 0.8, ..SafetyFilterSettings::default() };
    for axis in 0..3 {
        let mut n = [0.0; 3];
        n[axis] = 1.0;
        filter.geofence.push(HalfSpace::new(n, 5.0));
        n[axis] = -1.0;
        filter.geofence.push(HalfSpace::new(n, 4.0));
    }
    FormationCall {
        request,
        initial: Some([2.0, 3.5]),
        baseline: Some(ImpedanceParams { m: 1.9, d: 12.6, k: 20.88, kv: -12.0 }),
        sweep: None,
        safety_filter: Some(filter),
        system_ids: vec![4, 5, 6],
        schedule_limits: DroneLimits {
            min_separation_m: 0.3,
            max_speed_m_s: 1.4,
            geofence: Some(Geofence { min: [-4.0; 3], max: [5.0; 3] }),
        },
    }
}

#[test]
fn a_whole_call_round_trips_through_the_wire() {
    let call = full_call();
    let wire = formation_call_to_proto(&call).expect("representable");
    let mut back = formation_request(&wire).expect("converts back");
    // ω_n → K = M ω_n² → sqrt(K/M) may differ in the last bit.
    let (a, b) = (call.initial.expect("set"), back.initial.expect("set"));
    assert!((a[0] - b[0]).abs() < 1e-12 && a[1] == b[1], "{a:?} vs {b:?}");
    back.initial = call.initial;
    assert_eq!(back, call);

    // The plain request: default schedule options, nothing else.
    let plain = FormationRequest::default();
    let back = formation_request(&formation_request_to_proto(&plain).expect("representable")).expect("back");
    let mut expected = plain.clone();
    // Samples always carry a yaw on the wire: a yaw-less leader comes back with yaw 0 (only a
    // heading-frame formation reads it, and that combination is refused below).
    expected.leader = back.request.leader.clone();
    assert_eq!(back.request, expected);
    assert_eq!(back.request.leader.positions(), plain.leader.positions());
    assert_eq!(back.request.leader.times(), plain.leader.times());
    assert_eq!(back.system_ids, [1, 2, 3]);
}

#[test]
fn a_sweep_round_trips_and_unrepresentable_requests_are_refused() {
    // A leader with yaws, so the base comes back identical.
    let base =
        FormationRequest { leader: full_call().request.leader, seed: 4, ..FormationRequest::default() };
    let sweep = SweepRequest::standard(base.clone()).expect("standard");
    let call = FormationCall { request: base, sweep: Some(sweep), initial: None, ..full_call() };
    let back = formation_request(&formation_call_to_proto(&call).expect("representable")).expect("back");
    let names: Vec<_> =
        back.sweep.as_ref().expect("sweep").candidates.iter().map(|c| c.name.clone()).collect();
    assert_eq!(names, ["star", "ring", "tree", "apf"]);
    assert_eq!(back.sweep, call.sweep);

    let refused = |c: &FormationCall| formation_call_to_proto(c).expect_err("refused");
    let mut c = full_call();
    c.request.controller = ControllerFamily::apf();
    assert_eq!(refused(&c).field(), "tuning");
    let mut c = full_call();
    c.request.solver = SolverChoice::NelderMead { sd_tolerance: 1e-3 };
    assert_eq!(refused(&c).field(), "tuning.budget.solver");
    let mut c = full_call();
    c.request.leader = swarmgear_model::trajectory::paper_square();
    assert_eq!(refused(&c).field(), "leader");
    let mut c = full_call();
    if let Some(f) = c.safety_filter.as_mut() {
        f.tracking_margin = 0.5;
    }
    assert_eq!(refused(&c).field(), "swarm.safety_filter");
}

#[test]
fn a_result_round_trips_through_the_wire() {
    let request = FormationRequest {
        budget: Budget { max_evaluations: 12, starts: 2, reference_evaluations: 4 },
        seed: 3,
        ..FormationRequest::default()
    };
    let result: FormationResult = tune_formation(&request, None, RunControl::default()).expect("tunes");
    assert!(result.reference.is_some());
    let baseline =
        evaluate_params(&request, &CandidateParams::Impedance(ImpedanceParams::paper(-12.0)), None)
            .expect("runs");
    let schedule = DroneSchedule {
        period_s: 0.025,
        tracks: vec![DroneTrack {
            follower: 1,
            system_id: 2,
            times: vec![0.0, 0.025],
            position: vec![[0.0, 0.0, 1.0], [0.01, 0.0, 1.0]],
            velocity: vec![[0.4, 0.0, 0.0]; 2],
        }],
        meta: ScheduleMeta {
            parameters: BTreeMap::from([("zeta".to_owned(), 1.0)]),
            predicted_metrics: BTreeMap::new(),
            seed: 3,
            software_version: "0".into(),
        },
    };
    let wire = formation_response(&request, &result, &schedule, Some(&baseline), Duration::from_millis(5));
    // Nothing the run did not measure travels as NaN.
    let m = wire.metrics.as_ref().expect("metrics");
    assert!(m.drones.iter().all(|d| d.delay_s.is_none()), "per-follower delays are not measured");
    assert!(m.delay_s.is_some_and(f64::is_finite));
    let reply = formation_reply_from_proto(&wire).expect("converts back");
    assert_eq!(reply.result, result);
    assert_eq!(reply.schedule, Some(schedule));
    assert_eq!(reply.baseline, Some(BaselineReport { metrics: baseline.metrics, terms: baseline.terms }));
    assert!(reply.candidates.is_empty());
}

fn cascade(kp: f64) -> swarmgear_model::drone::CascadeParams {
    let a = swarmgear_model::drone::CascadeAxis {
        kp,
        kv: 2.1,
        ki: 0.05,
        lag_s: 0.01,
        feedforward: 1.02,
        latency: 0.066,
        v_max: 3.25,
        a_max: 7.0,
    };
    swarmgear_model::drone::CascadeParams { axes: [a; 3], noise_std: 0.012 }
}

fn robust_request() -> FormationRequest {
    use swarmgear_model::drone::GaussMarkovParams;
    use swarmgear_model::swarm::{Fidelity, FollowerModel};
    use swarmgear_optimizer::formation::{Ensemble, Risk};
    FormationRequest {
        fidelity: Fidelity {
            followers: FollowerModel::Cascade {
                models: vec![cascade(0.2), cascade(0.15)],
                assignment: vec![1, 0, 1],
            },
            disturbance: Some(GaussMarkovParams {
                sigma_m: [0.011, 0.013, 0.006],
                correlation_time_s: [8.0, 11.7, 3.9],
            }),
            leader_noise: Some(GaussMarkovParams { sigma_m: [0.005; 3], correlation_time_s: [0.1; 3] }),
        },
        ensemble: Some(Ensemble {
            members: vec![cascade(0.1), cascade(0.3)],
            samples: 3,
            risk: Risk::Cvar { alpha: 0.6 },
        }),
        budget: Budget { max_evaluations: 12, starts: 2, reference_evaluations: 0 },
        seed: 5,
        ..FormationRequest::default()
    }
}

#[test]
fn fidelity_and_ensemble_round_trip_and_bad_ones_are_named() {
    let r = robust_request();
    let wire = formation_request_to_proto(&r).expect("representable");
    let back = formation_request(&wire).expect("converts back");
    let mut expected = r.clone();
    expected.leader = back.request.leader.clone();
    assert_eq!(back.request, expected);
    // The result's fleets travel too.
    let result = tune_formation(&r, None, RunControl::default()).expect("tunes");
    assert_eq!(result.best.fleets.len(), 3);
    let schedule = DroneSchedule { period_s: 0.025, tracks: Vec::new(), meta: ScheduleMeta::default() };
    let reply = formation_reply_from_proto(&formation_response(&r, &result, &schedule, None, Duration::ZERO))
        .expect("converts back");
    assert_eq!(reply.result, result);

    let named = |edit: &dyn Fn(&mut v1::TuneFormationRequest)| {
        let mut w = wire.clone();
        edit(&mut w);
        formation_request(&w).expect_err("refused").field().to_owned()
    };
    fn fid(w: &mut v1::TuneFormationRequest) -> &mut v1::SwarmFidelity {
        w.swarm.as_mut().unwrap().fidelity.as_mut().unwrap()
    }
    assert_eq!(named(&|w| fid(w).assignment = vec![0, 2, 0]), "swarm.fidelity.assignment[1]");
    assert_eq!(named(&|w| fid(w).assignment = vec![0]), "swarm.fidelity.assignment");
    assert_eq!(
        named(&|w| {
            let m = fid(w).cascade_models[0];
            fid(w).cascade_models.extend([m, m]);
            fid(w).assignment.clear();
        }),
        "swarm.fidelity",
        "four models for three followers"
    );
    assert_eq!(
        named(&|w| fid(w).cascade_models[1].y.as_mut().unwrap().kv_1_s = -1.0),
        "swarm.fidelity.cascade_models[1].y.kv_1_s"
    );
    assert_eq!(named(&|w| fid(w).cascade_models[0].x = None), "swarm.fidelity.cascade_models[0].x");
    assert_eq!(
        named(&|w| fid(w).leader_noise.as_mut().unwrap().correlation_time_s.as_mut().unwrap().z = 0.0),
        "swarm.fidelity.leader_noise.correlation_time_s"
    );
    assert_eq!(
        named(&|w| fid(w).disturbance.as_mut().unwrap().sigma_m.as_mut().unwrap().x = f64::NAN),
        "swarm.fidelity.disturbance.sigma_m"
    );
    fn ens(w: &mut v1::TuneFormationRequest) -> &mut v1::Ensemble {
        w.tuning.as_mut().unwrap().ensemble.as_mut().unwrap()
    }
    assert_eq!(named(&|w| ens(w).samples = Some(0)), "tuning.ensemble.samples");
    assert_eq!(named(&|w| ens(w).members.clear()), "tuning.ensemble.members");
    assert_eq!(named(&|w| ens(w).cvar_alpha = Some(1.0)), "tuning.ensemble.cvar_alpha");
    assert_eq!(named(&|w| ens(w).risk = v1::RiskMeasure::Worst as i32), "tuning.ensemble.cvar_alpha");
    assert_eq!(named(&|w| ens(w).risk = 17), "tuning.ensemble.risk");
    assert_eq!(
        named(&|w| ens(w).members[1].z.as_mut().unwrap().feedforward = 2.5),
        "tuning.ensemble.members[1].z.feedforward"
    );
    assert_eq!(
        named(&|w| w.tuning.as_mut().unwrap().sweep = Some(v1::FormationSweep::default())),
        "tuning.ensemble"
    );
}
