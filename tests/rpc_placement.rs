//! `PlanPlacement` against the real server binary: each problem kind equals the optimizer's solution
//! computed in-process from the same numbers, infeasible problems are FAILED_PRECONDITION naming the
//! constraint sets (or a status in the response when asked), and bad or oversized requests get
//! their codes while the server keeps serving.

use swarmgear_model::Vec3;
use swarmgear_model::command_filter::{CommandFilter, FilterContext};
use swarmgear_optimizer::placement::{
    FilterStrategy, FootholdProblem, FootholdSettings, HalfSpace, LegGeometry, PlacementOutcome,
    SafetyFilter, SafetyFilterSettings, SlotSettings, SupportCheck, place_footholds, place_slots,
};
use swarmgear_proto::v1::{self, plan_placement_request::Problem, plan_placement_response::Solution};
use swarmgear_tests::{ServerProcess, client};
use tonic::Code;
use tonic_types::StatusExt;

const TOL: f64 = 1e-9;

fn w(p: Vec3) -> v1::Vec3 {
    v1::Vec3 { x: p.x, y: p.y, z: p.z }
}

fn request(problem: Problem, infeasible_as_status: bool) -> v1::PlanPlacementRequest {
    v1::PlanPlacementRequest { problem: Some(problem), infeasible_as_status }
}

fn values(reply: &v1::PlanPlacementResponse) -> Vec<Vec3> {
    let v = match &reply.solution {
        Some(Solution::Velocities(v)) => &v.values,
        Some(Solution::Slots(p) | Solution::Footholds(p)) => &p.values,
        None => panic!("no solution in {reply:?}"),
    };
    v.iter().map(|p| Vec3::new(p.x, p.y, p.z)).collect()
}

fn assert_points_close(what: &str, got: &[Vec3], want: &[Vec3]) {
    assert_eq!(got.len(), want.len(), "{what}: count");
    for (k, (a, b)) in got.iter().zip(want).enumerate() {
        assert!((a - b).norm() <= TOL, "{what}[{k}]: server {a:?} vs in-process {b:?}");
    }
}

fn assert_solved(reply: &v1::PlanPlacementResponse) {
    let status = reply.status.as_ref().expect("status");
    assert_eq!(status.code, v1::PlacementStatusCode::Solved as i32, "{status:?}");
}

/// Five followers converging on each other (the filter must slow them) inside a box.
fn crowded_positions() -> (Vec<Vec3>, Vec<Vec3>) {
    let positions = vec![
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(0.6, 0.0, 1.0),
        Vec3::new(0.0, 0.6, 1.1),
        Vec3::new(0.6, 0.6, 0.9),
        Vec3::new(2.9, 0.0, 1.0),
    ];
    let centre = Vec3::new(0.3, 0.3, 1.0);
    let mut velocities: Vec<Vec3> = positions.iter().map(|p| (centre - p) * 2.0).collect();
    velocities[4] = Vec3::new(0.9, 0.0, 0.0); // toward the geofence at x = 3
    (positions, velocities)
}

#[tokio::test]
async fn every_problem_kind_equals_the_in_process_solver() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;

    // Safety filter: one step with the simulator's settings and no leader, by each strategy the
    // server offers; the decentralised step is a feasible point of the decomposed step's problem.
    let (positions, velocities) = crowded_positions();
    let dt = 0.05;
    let mut objectives = Vec::new();
    for (wire_strategy, strategy) in [
        (v1::SafetyFilterStrategy::Decomposed, FilterStrategy::Decomposed),
        (v1::SafetyFilterStrategy::Decentralized, FilterStrategy::Decentralized),
    ] {
        let wire = v1::SafetyFilterProblem {
            positions: positions.iter().copied().map(w).collect(),
            nominal_velocities: velocities.iter().copied().map(w).collect(),
            settings: Some(v1::SafetyFilterSettings {
                min_separation_m: 0.3,
                max_speed_m_s: 1.0,
                activation_range_m: Some(1.5),
                barrier_rate: Some(0.8),
                geofence: Some(v1::Box {
                    min: Some(w(Vec3::new(-3.0, -3.0, 0.2))),
                    max: Some(w(Vec3::new(3.0, 3.0, 3.0))),
                }),
                strategy: wire_strategy as i32,
            }),
            period_s: dt,
        };
        let reply = client
            .plan_placement(request(Problem::SafetyFilter(wire), false))
            .await
            .expect("safety step solves")
            .into_inner();
        assert_solved(&reply);
        let mut geofence = Vec::new();
        for axis in 0..3 {
            let (lo, hi) = ([-3.0, -3.0, 0.2][axis], [3.0, 3.0, 3.0][axis]);
            let mut n = [0.0; 3];
            n[axis] = 1.0;
            geofence.push(HalfSpace::new(n, hi));
            n[axis] = -1.0;
            geofence.push(HalfSpace::new(n, -lo));
        }
        let settings = SafetyFilterSettings {
            d_min: 0.3,
            v_max: 1.0,
            pair_range: 1.5,
            barrier_rate: 0.8,
            leader_clearance: None,
            geofence,
            strategy,
            ..SafetyFilterSettings::default()
        };
        let mut filter = SafetyFilter::new(settings).expect("valid settings");
        let mut setpoints: Vec<Vec3> = positions.iter().zip(&velocities).map(|(p, u)| p + u * dt).collect();
        let ctx = FilterContext {
            t: 0.0,
            dt,
            leader_position: Vec3::zeros(),
            positions: &positions,
            velocities: &velocities,
            previous_setpoints: &positions,
        };
        filter.filter(&ctx, &mut setpoints).expect("feasible in-process");
        let want: Vec<Vec3> = setpoints.iter().zip(&positions).map(|(s, p)| (s - p) / dt).collect();
        assert_points_close("velocities", &values(&reply), &want);
        let report = filter.last_report();
        assert!(report.objective > 0.0, "the step must be corrected for the test to mean anything");
        assert!((reply.objective - report.objective).abs() <= TOL * report.objective.max(1.0));
        assert!((reply.max_correction_m - report.max_correction).abs() <= TOL);
        assert_eq!(reply.iterations, report.iterations);
        assert_eq!(reply.active_constraints.len(), report.active.len());
        objectives.push(report.objective);
    }
    assert!(objectives[1] >= objectives[0] * (1.0 - 1e-6), "decentralised {objectives:?}");

    // Slots: a 4-slot template squeezed by the range cone, a keep-in half-space and altitude.
    let leader = Vec3::new(1.0, -2.0, 1.5);
    let template = vec![
        Vec3::new(-1.2, 1.0, 0.0),
        Vec3::new(-1.2, -1.0, 0.0),
        Vec3::new(-2.0, 0.0, 0.3),
        Vec3::new(0.0, 1.8, -0.4),
    ];
    let wire = v1::SlotPlacementProblem {
        leader: Some(w(leader)),
        template_offsets: template.iter().copied().map(w).collect(),
        max_range_m: 1.8,
        min_separation_m: 0.5,
        keep_out: vec![v1::HalfSpace { normal: Some(w(Vec3::new(0.0, 2.0, 0.0))), offset: -2.0 }],
        min_altitude_m: Some(1.3),
        max_altitude_m: Some(1.7),
        neighbourhood_m: Some(2.5),
    };
    let reply =
        client.plan_placement(request(Problem::Slots(wire), false)).await.expect("slots solve").into_inner();
    assert_solved(&reply);
    let settings = SlotSettings {
        d_min: 0.5,
        neighbourhood: 2.5,
        max_range: Some(1.8),
        altitude: Some([1.3, 1.7]),
        keep_out: vec![HalfSpace::new([0.0, 2.0, 0.0], -2.0)],
        ..SlotSettings::default()
    };
    let PlacementOutcome::Solved(s) = place_slots(leader, &template, &settings).expect("valid") else {
        panic!("the in-process slots are not solved")
    };
    assert_points_close("slots", &values(&reply), &s.solution.slots);
    assert!(s.objective > 0.0 && !s.active.is_empty(), "constraints must bite");
    assert!((reply.objective - s.objective).abs() <= TOL * s.objective.max(1.0));
    assert!((reply.min_separation_m - s.solution.min_separation).abs() <= TOL);
    assert!((reply.max_range_m - s.solution.max_range).abs() <= TOL);
    let pairs: Vec<(usize, usize)> =
        reply.separation_pairs.iter().map(|p| (p.i as usize, p.j as usize)).collect();
    assert_eq!(pairs, s.solution.pairs);
    assert_eq!(reply.active_constraints.len(), s.active.len());

    // Footholds: the default robot standing on three legs, nominal feet pulled out of reach.
    let body = Vec3::new(0.5, 0.2, 0.30);
    let yaw = 0.2;
    let nominal: Vec<Vec3> = [45f64, 135.0, 225.0, 315.0]
        .iter()
        .map(|d| {
            let a = d.to_radians() + yaw;
            Vec3::new(body.x + 0.45 * a.cos(), body.y + 0.45 * a.sin(), 0.0)
        })
        .collect();
    let stance = vec![true, true, false, true];
    let wire = v1::FootholdProblem {
        robot: None,
        body: Some(w(body)),
        body_yaw_rad: yaw,
        nominal: nominal.iter().copied().map(w).collect(),
        stance: stance.clone(),
        com_margin_m: Some(0.03),
        reach_polygon_sides: Some(8),
        com: Some(w(Vec3::new(0.52, 0.21, 0.0))),
    };
    let reply = client
        .plan_placement(request(Problem::Footholds(wire), false))
        .await
        .expect("footholds solve")
        .into_inner();
    assert_solved(&reply);
    let alpha = 60f64.to_radians();
    let legs: Vec<LegGeometry> = [45f64, 135.0, 225.0, 315.0]
        .iter()
        .map(|d| {
            let phi = d.to_radians();
            LegGeometry {
                mount: [0.12 * phi.cos(), 0.12 * phi.sin()],
                mount_yaw: phi,
                l_sh: 0.093,
                l_ua: 0.154,
                l_fa: 0.206,
                alpha_range: [-alpha, alpha],
            }
        })
        .collect();
    let nominal_xy: Vec<[f64; 2]> = nominal.iter().map(|p| [p.x, p.y]).collect();
    let problem = FootholdProblem {
        legs: &legs,
        body_xy: [body.x, body.y],
        body_yaw: yaw,
        body_height: body.z,
        nominal: &nominal_xy,
        stance: &stance,
        com: [0.52, 0.21],
    };
    let settings = FootholdSettings { com_margin: 0.03, arc_segments: 5, ..FootholdSettings::default() };
    let PlacementOutcome::Solved(s) = place_footholds(&problem, &settings).expect("valid") else {
        panic!("the in-process footholds are not solved")
    };
    let want: Vec<Vec3> = s.solution.footholds.iter().map(|f| Vec3::new(f[0], f[1], 0.0)).collect();
    assert_points_close("footholds", &values(&reply), &want);
    assert!(s.objective > 1e-4, "the nominal feet must be out of reach for the test to mean anything");
    assert!((reply.objective - s.objective).abs() <= TOL * s.objective.max(1.0));
    let SupportCheck::Enforced { achieved_margin } = s.solution.support else { panic!("3 legs stand") };
    let got = reply.support_margin_m.expect("support margin reported");
    assert!((got - achieved_margin).abs() <= TOL);
}

fn infeasible_slots() -> Problem {
    // One slot 4 m above the leader's altitude band but at most 1 m from it.
    Problem::Slots(v1::SlotPlacementProblem {
        leader: Some(w(Vec3::new(0.0, 0.0, 1.0))),
        template_offsets: vec![w(Vec3::new(-1.0, 0.0, 0.0))],
        max_range_m: 1.0,
        min_separation_m: 0.4,
        keep_out: vec![],
        min_altitude_m: Some(5.0),
        max_altitude_m: Some(6.0),
        neighbourhood_m: None,
    })
}

fn feasible_slots() -> Problem {
    Problem::Slots(v1::SlotPlacementProblem {
        leader: Some(w(Vec3::new(0.0, 0.0, 1.0))),
        template_offsets: vec![w(Vec3::new(-1.0, 0.0, 0.0)), w(Vec3::new(-1.0, 0.5, 0.0))],
        max_range_m: 3.0,
        min_separation_m: 0.4,
        keep_out: vec![],
        min_altitude_m: None,
        max_altitude_m: None,
        neighbourhood_m: None,
    })
}

#[tokio::test]
async fn infeasible_is_failed_precondition_naming_the_sets_and_the_next_call_is_served() {
    let server = ServerProcess::start(&[]).expect("server starts");
    let mut client = client(&server).await;
    for _ in 0..2 {
        let status = client.plan_placement(request(infeasible_slots(), false)).await.expect_err("infeasible");
        assert_eq!(status.code(), Code::FailedPrecondition, "{status:?}");
        assert!(status.message().contains("range + altitude"), "{}", status.message());
        let failure = status.get_details_precondition_failure().expect("PreconditionFailure details");
        let subjects: Vec<&str> = failure.violations.iter().map(|v| v.subject.as_str()).collect();
        assert_eq!(subjects, ["range", "altitude"]);

        let reply =
            client.plan_placement(request(feasible_slots(), false)).await.expect("served").into_inner();
        assert_solved(&reply);
    }

    // With infeasible_as_status the call succeeds and the status carries the sets.
    let reply = client
        .plan_placement(request(infeasible_slots(), true))
        .await
        .expect("status in the response")
        .into_inner();
    let status = reply.status.expect("status");
    assert_eq!(status.code, v1::PlacementStatusCode::Infeasible as i32);
    assert_eq!(status.constraint_set, "range + altitude");
    assert!(reply.solution.is_none());

    // Footholds whose centre of mass sits far outside any reachable support polygon.
    let body = Vec3::new(0.0, 0.0, 0.3);
    let nominal: Vec<v1::Vec3> = [45f64, 135.0, 225.0, 315.0]
        .iter()
        .map(|d| w(Vec3::new(0.3 * d.to_radians().cos(), 0.3 * d.to_radians().sin(), 0.0)))
        .collect();
    let problem = Problem::Footholds(v1::FootholdProblem {
        body: Some(w(body)),
        nominal,
        stance: vec![true; 4],
        com: Some(w(Vec3::new(2.0, 0.0, 0.0))),
        ..Default::default()
    });
    let status = client.plan_placement(request(problem, false)).await.expect_err("infeasible");
    assert_eq!(status.code(), Code::FailedPrecondition, "{status:?}");
    assert!(status.message().contains("reach + support_polygon"), "{}", status.message());
}

#[tokio::test]
async fn nan_and_oversized_requests_get_their_codes() {
    let server = ServerProcess::start(&["--max-followers", "8"]).expect("server starts");
    let mut client = client(&server).await;
    let (positions, velocities) = crowded_positions();
    let safety = |positions: Vec<v1::Vec3>, velocities: Vec<v1::Vec3>| {
        Problem::SafetyFilter(v1::SafetyFilterProblem {
            positions,
            nominal_velocities: velocities,
            settings: Some(v1::SafetyFilterSettings {
                min_separation_m: 0.3,
                max_speed_m_s: 1.0,
                ..Default::default()
            }),
            period_s: 0.05,
        })
    };
    let mut bad: Vec<v1::Vec3> = positions.iter().copied().map(w).collect();
    bad[1].y = f64::NAN;
    let vel: Vec<v1::Vec3> = velocities.iter().copied().map(w).collect();
    let status = client.plan_placement(request(safety(bad, vel.clone()), false)).await.expect_err("NaN");
    assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
    let bad_request = status.get_details_bad_request().expect("BadRequest details");
    let fields: Vec<&str> = bad_request.field_violations.iter().map(|v| v.field.as_str()).collect();
    assert_eq!(fields, ["safety_filter.positions[1]"]);

    // Nine followers against a limit of eight.
    let many: Vec<v1::Vec3> = (0..9).map(|k| w(Vec3::new(k as f64, 0.0, 1.0))).collect();
    let zero = vec![v1::Vec3::default(); 9];
    let status = client.plan_placement(request(safety(many, zero), false)).await.expect_err("too many");
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    let quota = status.get_details_quota_failure().expect("QuotaFailure details");
    assert_eq!(quota.violations[0].subject, "max_followers: safety_filter.positions");

    // Still serving, and the same five followers are fine.
    let ok: Vec<v1::Vec3> = positions.iter().copied().map(w).collect();
    let reply = client.plan_placement(request(safety(ok, vel), false)).await.expect("served").into_inner();
    assert_solved(&reply);
}
