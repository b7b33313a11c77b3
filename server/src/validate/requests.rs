//! Validation of whole requests, one function per RPC, plus the tuning settings they share
//! (budgets, bounds, weights, schedule options).

use std::collections::HashSet;
use std::f64::consts::FRAC_PI_2;

use swarmgear_proto::v1::{
    Budget, CalibrateDronesRequest, ControllerKind, DroneScheduleOptions, FormationTuning, GaitTuning,
    GaitType, PlanPlacementRequest, ServoScheduleOptions, SimulateRequest, Solver, TimedPoints,
    TuneFormationRequest, TuneGaitRequest, TuneMissionRequest, plan_placement_request, simulate_request,
    swarm_simulation,
};

use super::robot::{gait_params, robot, walk_scenario};
use super::swarm::{apf, geofence, impedance, safety_filter, swarm_setup, topology, trajectory};
use super::{Rejection, Report, path};
use crate::limits::Limits;

/// Default evaluation budget when the request gives none (as the proto documents).
const DEFAULT_EVALUATIONS: u64 = 200;
/// Most polygon sides of a foothold reach region.
const MAX_REACH_SIDES: u32 = 64;

/// Checks a `Simulate` request.
pub fn simulate(req: &SimulateRequest, limits: &Limits) -> Result<(), Rejection> {
    let mut report = Report::new();
    match &req.scenario {
        None => report.invalid("scenario", "needs one of swarm or walk"),
        Some(simulate_request::Scenario::Swarm(s)) => {
            trajectory("swarm.leader", s.leader.as_ref(), limits, &mut report);
            swarm_setup("swarm.swarm", s.swarm.as_ref(), limits, &mut report);
            match &s.controller {
                None => report.invalid("swarm.controller", "needs one of impedance or apf"),
                Some(swarm_simulation::Controller::Impedance(p)) => {
                    impedance("swarm.impedance", p, &mut report)
                }
                Some(swarm_simulation::Controller::Apf(p)) => apf("swarm.apf", p, &mut report),
            }
        }
        Some(simulate_request::Scenario::Walk(w)) => {
            walk_scenario("walk.walk", w.walk.as_ref(), &mut report);
            match &w.gait {
                Some(g) => gait_params("walk.gait", g, &mut report),
                None => report.missing("walk.gait"),
            }
        }
    }
    report.finish()
}

/// Checks a `TuneFormation` (or `TuneFormationStream`) request.
pub fn tune_formation(req: &TuneFormationRequest, limits: &Limits) -> Result<(), Rejection> {
    let mut report = Report::new();
    trajectory("leader", req.leader.as_ref(), limits, &mut report);
    let n = swarm_setup("swarm", req.swarm.as_ref(), limits, &mut report);
    formation_tuning("tuning", req.tuning.as_ref(), n, limits, &mut report);
    if let Some(s) = &req.schedule {
        drone_schedule_options("schedule", s, n, &mut report);
    }
    report.finish()
}

/// Checks a `TuneGait` (or `TuneGaitStream`) request.
pub fn tune_gait(req: &TuneGaitRequest, limits: &Limits) -> Result<(), Rejection> {
    let mut report = Report::new();
    walk_scenario("walk", req.walk.as_ref(), &mut report);
    gait_tuning("tuning", req.tuning.as_ref(), limits, &mut report);
    if let Some(s) = &req.schedule {
        servo_schedule_options("schedule", s, &mut report);
    }
    report.finish()
}

/// Checks a `TuneMission` (or `TuneMissionStream`) request.
pub fn tune_mission(req: &TuneMissionRequest, limits: &Limits) -> Result<(), Rejection> {
    let mut report = Report::new();
    walk_scenario("walk", req.walk.as_ref(), &mut report);
    gait_tuning("gait", req.gait.as_ref(), limits, &mut report);
    let n = swarm_setup("swarm", req.swarm.as_ref(), limits, &mut report);
    formation_tuning("formation", req.formation.as_ref(), n, limits, &mut report);
    if let Some(s) = &req.servo_schedule {
        servo_schedule_options("servo_schedule", s, &mut report);
    }
    if let Some(s) = &req.drone_schedule {
        drone_schedule_options("drone_schedule", s, n, &mut report);
    }
    report.finish()
}

/// Checks a `PlanPlacement` request.
pub fn plan_placement(req: &PlanPlacementRequest, limits: &Limits) -> Result<(), Rejection> {
    let mut report = Report::new();
    match &req.problem {
        None => report.invalid("problem", "needs one of safety_filter, slots or footholds"),
        Some(plan_placement_request::Problem::SafetyFilter(p)) => {
            let f = "safety_filter";
            agent_count(&path(f, "positions"), p.positions.len(), limits, &mut report);
            for (k, v) in p.positions.iter().enumerate() {
                report.vec3(&format!("{f}.positions[{k}]"), v);
            }
            if p.nominal_velocities.len() != p.positions.len() {
                report.invalid(
                    path(f, "nominal_velocities"),
                    format!(
                        "needs one per position: {}, got {}",
                        p.positions.len(),
                        p.nominal_velocities.len()
                    ),
                );
            }
            for (k, v) in p.nominal_velocities.iter().enumerate() {
                report.vec3(&format!("{f}.nominal_velocities[{k}]"), v);
            }
            match &p.settings {
                Some(s) => safety_filter(&path(f, "settings"), s, &mut report),
                None => report.missing(path(f, "settings")),
            }
            report.positive(path(f, "period_s"), p.period_s);
        }
        Some(plan_placement_request::Problem::Slots(p)) => {
            let f = "slots";
            report.req_vec3(&path(f, "leader"), p.leader.as_ref());
            agent_count(&path(f, "template_offsets"), p.template_offsets.len(), limits, &mut report);
            for (k, v) in p.template_offsets.iter().enumerate() {
                report.vec3(&format!("{f}.template_offsets[{k}]"), v);
            }
            report.positive(path(f, "max_range_m"), p.max_range_m);
            report.positive(path(f, "min_separation_m"), p.min_separation_m);
            for (k, h) in p.keep_out.iter().enumerate() {
                let hf = format!("{f}.keep_out[{k}]");
                if report.req_vec3(&path(&hf, "normal"), h.normal.as_ref())
                    && h.normal.as_ref().is_some_and(|n| n.x == 0.0 && n.y == 0.0 && n.z == 0.0)
                {
                    report.invalid(path(&hf, "normal"), "must be non-zero");
                }
                report.finite(path(&hf, "offset"), h.offset);
            }
            let lo = p.min_altitude_m.filter(|v| report.finite(path(f, "min_altitude_m"), *v));
            let hi = p.max_altitude_m.filter(|v| report.finite(path(f, "max_altitude_m"), *v));
            if let (Some(lo), Some(hi)) = (lo, hi)
                && lo > hi
            {
                report.invalid(path(f, "min_altitude_m"), format!("{lo} m is above max_altitude_m {hi} m"));
            }
        }
        Some(plan_placement_request::Problem::Footholds(p)) => {
            let f = "footholds";
            robot(&path(f, "robot"), p.robot.as_ref(), &mut report);
            report.req_vec3(&path(f, "body"), p.body.as_ref());
            report.finite(path(f, "body_yaw_rad"), p.body_yaw_rad);
            if p.nominal.len() != 4 {
                report.invalid(
                    path(f, "nominal"),
                    format!("needs 4 footholds (one per leg), got {}", p.nominal.len()),
                );
            }
            for (k, v) in p.nominal.iter().enumerate() {
                report.vec3(&format!("{f}.nominal[{k}]"), v);
            }
            if p.stance.len() != 4 {
                report.invalid(
                    path(f, "stance"),
                    format!("needs 4 flags (one per leg), got {}", p.stance.len()),
                );
            } else if p.stance.iter().filter(|&&s| s).count() < 2 {
                report.invalid(path(f, "stance"), "needs at least 2 legs in stance");
            }
            report.opt(&path(f, "com_margin_m"), p.com_margin_m, Report::non_negative);
            if let Some(s) = p.reach_polygon_sides
                && !(3..=MAX_REACH_SIDES).contains(&s)
            {
                report.invalid(
                    path(f, "reach_polygon_sides"),
                    format!("must be in 3..={MAX_REACH_SIDES}, got {s}"),
                );
            }
        }
    }
    report.finish()
}

/// Checks a `CalibrateDrones` request.
pub fn calibrate_drones(req: &CalibrateDronesRequest, limits: &Limits) -> Result<(), Rejection> {
    let mut report = Report::new();
    if req.logs.is_empty() {
        report.invalid("logs", "needs at least one flight log");
    }
    let mut flights = HashSet::new();
    for (k, log) in req.logs.iter().enumerate() {
        let f = format!("logs[{k}]");
        if log.flight.is_empty() {
            report.invalid(path(&f, "flight"), "must name the flight");
        }
        if log.drone.is_empty() {
            report.invalid(path(&f, "drone"), "must name the drone");
        }
        flights.insert(log.flight.as_str());
        timed_points(&path(&f, "setpoints"), log.setpoints.as_ref(), limits, &mut report);
        timed_points(&path(&f, "positions"), log.positions.as_ref(), limits, &mut report);
        let start = log.start_s.filter(|v| report.finite(path(&f, "start_s"), *v));
        let end = log.end_s.filter(|v| report.finite(path(&f, "end_s"), *v));
        if let (Some(s), Some(e)) = (start, end)
            && s >= e
        {
            report.invalid(path(&f, "start_s"), format!("{s} s is not before end_s {e} s"));
        }
    }
    let mut held = HashSet::new();
    for (k, flight) in req.holdout_flights.iter().enumerate() {
        if !flights.contains(flight.as_str()) {
            report
                .invalid(format!("holdout_flights[{k}]"), format!("{flight:?} is not the flight of any log"));
        }
        held.insert(flight.as_str());
    }
    if !flights.is_empty() && flights.iter().all(|f| held.contains(f)) {
        report.invalid("holdout_flights", "holds out every flight, leaving nothing to fit");
    }
    budget("budget", req.budget.as_ref(), limits, &mut report);
    report.finish()
}

fn timed_points(field: &str, t: Option<&TimedPoints>, limits: &Limits, report: &mut Report) {
    let Some(t) = t else { return report.missing(field.to_owned()) };
    if t.times_s.len() < 2 {
        report.invalid(path(field, "times_s"), format!("needs at least 2 samples, got {}", t.times_s.len()));
    }
    if t.points.len() != t.times_s.len() {
        report.invalid(
            path(field, "points"),
            format!("needs one point per time: {}, got {}", t.times_s.len(), t.points.len()),
        );
    }
    if t.times_s.len() > limits.max_trajectory_samples {
        report.over_limit(
            "max_trajectory_samples",
            field,
            format!("{} samples; the limit is {}", t.times_s.len(), limits.max_trajectory_samples),
        );
        return;
    }
    // One violation per series: a log with a bad clock is usually bad everywhere.
    if let Some(k) = t.times_s.iter().position(|v| !v.is_finite()) {
        report.invalid(format!("{field}.times_s[{k}]"), format!("must be finite, got {}", t.times_s[k]));
    } else if let Some(k) = t.times_s.windows(2).position(|w| w[1] <= w[0]) {
        report.invalid(
            format!("{field}.times_s[{}]", k + 1),
            format!("times must strictly increase: {} is not after {}", t.times_s[k + 1], t.times_s[k]),
        );
    }
    if let Some(k) = t.points.iter().position(|p| ![p.x, p.y, p.z].iter().all(|c| c.is_finite())) {
        report.vec3(&format!("{field}.points[{k}]"), &t.points[k]);
    }
}

fn agent_count(field: &str, n: usize, limits: &Limits, report: &mut Report) {
    if n == 0 {
        report.invalid(field.to_owned(), "needs at least one entry");
    } else if n > limits.max_followers {
        report.over_limit(
            "max_followers",
            field,
            format!("{n} agents; the limit is {}", limits.max_followers),
        );
    }
}

fn budget(field: &str, b: Option<&Budget>, limits: &Limits, report: &mut Report) {
    let Some(b) = b else { return };
    let evaluations = b.evaluations.map_or(DEFAULT_EVALUATIONS, u64::from);
    if b.evaluations == Some(0) {
        report.invalid(path(field, "evaluations"), "must be at least 1");
    } else if evaluations > limits.max_evaluations {
        report.over_limit(
            "max_evaluations",
            &path(field, "evaluations"),
            format!("{evaluations} evaluations; the limit is {}", limits.max_evaluations),
        );
    }
    if let Some(s) = b.starts {
        if s == 0 {
            report.invalid(path(field, "starts"), "must be at least 1");
        } else if u64::from(s) > evaluations {
            report.invalid(path(field, "starts"), format!("{s} starts exceed the {evaluations} evaluations"));
        }
    }
    report.known_enum::<Solver>(path(field, "solver"), b.solver, true);
}

fn formation_tuning(
    field: &str,
    t: Option<&FormationTuning>,
    followers: Option<usize>,
    limits: &Limits,
    report: &mut Report,
) {
    let Some(t) = t else { return };
    if let Some(b) = &t.bounds {
        let bf = path(field, "bounds");
        if let Some(r) = &b.omega_n_rad_s {
            let f = path(&bf, "omega_n_rad_s");
            report.range(&f, r, 0.0, f64::MAX);
            if r.min == 0.0 {
                report
                    .invalid(path(&f, "min"), "must be > 0 (a zero-stiffness link does not hold formation)");
            }
        }
        if let Some(r) = &b.velocity_gain_n_s_m {
            report.range(&path(&bf, "velocity_gain_n_s_m"), r, f64::MIN, f64::MAX);
        }
    }
    if let Some(w) = &t.weights {
        weights(
            &path(field, "weights"),
            &[
                ("rms_error", w.rms_error),
                ("max_error", w.max_error),
                ("speed_excess", w.speed_excess),
                ("accel_excess", w.accel_excess),
                ("separation", w.separation),
                ("overshoot", w.overshoot),
            ],
            report,
        );
    }
    budget(&path(field, "budget"), t.budget.as_ref(), limits, report);
    report.opt(&path(field, "mass_kg"), t.mass_kg, Report::positive);
    if let Some(p) = &t.initial {
        impedance(&path(field, "initial"), p, report);
    }
    if let Some(p) = &t.baseline {
        impedance(&path(field, "baseline"), p, report);
    }
    report.opt(&path(field, "min_separation_m"), t.min_separation_m, Report::positive);
    if let Some(s) = &t.sweep {
        let sf = path(field, "sweep");
        for (k, topo) in s.topologies.iter().enumerate() {
            let f = format!("{sf}.topologies[{k}]");
            let n = topology(&f, Some(topo), limits, report);
            if let (Some(n), Some(want)) = (n, followers)
                && n != want
            {
                report.invalid(f, format!("has {n} followers; the swarm has {want}"));
            }
        }
        let mut seen = HashSet::new();
        for (k, &c) in s.controllers.iter().enumerate() {
            let f = format!("{sf}.controllers[{k}]");
            report.known_enum::<ControllerKind>(f.clone(), c, false);
            if !seen.insert(c) {
                report.invalid(f, "is listed twice");
            }
        }
    }
}

fn gait_tuning(field: &str, t: Option<&GaitTuning>, limits: &Limits, report: &mut Report) {
    let Some(t) = t else { return };
    let mut seen = HashSet::new();
    for (k, &g) in t.gait_types.iter().enumerate() {
        let f = format!("{field}.gait_types[{k}]");
        report.known_enum::<GaitType>(f.clone(), g, false);
        if !seen.insert(g) {
            report.invalid(f, "is listed twice");
        }
    }
    if let Some(b) = &t.bounds {
        let bf = path(field, "bounds");
        let positive_ranges = [
            ("beta_init_rad", &b.beta_init_rad, FRAC_PI_2),
            ("stroke_m", &b.stroke_m, f64::MAX),
            ("alpha_max_rad", &b.alpha_max_rad, FRAC_PI_2),
            ("swing_height_m", &b.swing_height_m, f64::MAX),
            ("servo_speed_rad_s", &b.servo_speed_rad_s, f64::MAX),
            ("command_period_s", &b.command_period_s, f64::MAX),
        ];
        for (name, range, hi) in positive_ranges {
            if let Some(r) = range {
                let f = path(&bf, name);
                report.range(&f, r, 0.0, hi);
                if r.min == 0.0 {
                    report.invalid(path(&f, "min"), "must be > 0");
                }
            }
        }
    }
    if let Some(w) = &t.weights {
        weights(
            &path(field, "weights"),
            &[
                ("mean_crosstrack", w.mean_crosstrack),
                ("max_crosstrack", w.max_crosstrack),
                ("yaw_deviation", w.yaw_deviation),
                ("time_per_metre", w.time_per_metre),
                ("torque_excess", w.torque_excess),
            ],
            report,
        );
    }
    budget(&path(field, "budget"), t.budget.as_ref(), limits, report);
    if let Some(g) = &t.initial {
        gait_params(&path(field, "initial"), g, report);
    }
    if let Some(g) = &t.baseline {
        gait_params(&path(field, "baseline"), g, report);
    }
}

/// Each given weight >= 0, and not every weight zero (the defaults are all positive, so only
/// a request that zeroes every one of them has nothing to minimise).
fn weights(field: &str, w: &[(&str, Option<f64>)], report: &mut Report) {
    for (name, value) in w {
        report.opt(&path(field, name), *value, Report::non_negative);
    }
    if w.iter().all(|(_, v)| *v == Some(0.0)) {
        report.invalid(field.to_owned(), "every weight is zero: there is nothing to minimise");
    }
}

fn servo_schedule_options(field: &str, s: &ServoScheduleOptions, report: &mut Report) {
    for (name, value) in [("torque_margin", s.torque_margin), ("speed_margin", s.speed_margin)] {
        if let Some(m) = value
            && !(m.is_finite() && m > 0.0 && m <= 1.0)
        {
            report.invalid(path(field, name), format!("must be in (0, 1], got {m}"));
        }
    }
}

fn drone_schedule_options(
    field: &str,
    s: &DroneScheduleOptions,
    followers: Option<usize>,
    report: &mut Report,
) {
    let ids = path(field, "system_ids");
    if !s.system_ids.is_empty() {
        if let Some(n) = followers
            && s.system_ids.len() != n
        {
            report
                .invalid(ids.clone(), format!("needs one id per follower: {n}, got {}", s.system_ids.len()));
        }
        let mut seen = HashSet::new();
        for (k, &id) in s.system_ids.iter().enumerate() {
            if !(1..=255).contains(&id) {
                report.invalid(format!("{ids}[{k}]"), format!("MAVLink system id {id} is not in 1..=255"));
            } else if !seen.insert(id) {
                report.invalid(format!("{ids}[{k}]"), format!("system id {id} is used twice"));
            }
        }
    }
    report.opt(&path(field, "period_s"), s.period_s, Report::positive);
    report.opt(&path(field, "min_separation_m"), s.min_separation_m, Report::positive);
    report.opt(&path(field, "max_speed_m_s"), s.max_speed_m_s, Report::positive);
    if let Some(b) = &s.geofence {
        geofence(&path(field, "geofence"), b, report);
    }
}

#[cfg(test)]
mod tests {
    use swarmgear_proto::v1::{
        self, Edge, EdgeList, FlightLog, FormationSweep, PaperSquare, PresetTopology, SwarmSetup,
        SwarmSimulation, Topology, TopologyPreset, Trajectory, topology, trajectory as traj,
    };

    use super::*;

    fn fields(result: Result<(), Rejection>) -> Vec<String> {
        match result {
            Ok(()) => Vec::new(),
            Err(Rejection::Invalid { violations }) => violations.into_iter().map(|v| v.field).collect(),
            Err(Rejection::OverLimit { violations }) => violations.into_iter().map(|v| v.subject).collect(),
        }
    }

    fn star(n: u32) -> Topology {
        Topology {
            kind: Some(topology::Kind::Preset(PresetTopology {
                preset: TopologyPreset::Star as i32,
                followers: n,
            })),
        }
    }

    fn paper_square() -> Trajectory {
        Trajectory { kind: Some(traj::Kind::PaperSquare(PaperSquare::default())), sample_period_s: None }
    }

    fn paper_impedance() -> v1::ImpedanceParams {
        v1::ImpedanceParams {
            mass_kg: 1.9,
            damping_n_s_m: 12.6,
            stiffness_n_m: 20.88,
            velocity_gain_n_s_m: -12.0,
            ..Default::default()
        }
    }

    fn simulate_paper_square() -> SimulateRequest {
        SimulateRequest {
            scenario: Some(simulate_request::Scenario::Swarm(SwarmSimulation {
                leader: Some(paper_square()),
                swarm: Some(SwarmSetup { topology: Some(star(3)), ..SwarmSetup::default() }),
                controller: Some(swarm_simulation::Controller::Impedance(paper_impedance())),
            })),
            seed: 7,
            include_trace: false,
        }
    }

    #[test]
    fn the_paper_square_simulation_is_valid() {
        assert_eq!(fields(simulate(&simulate_paper_square(), &Limits::default())), Vec::<String>::new());
    }

    #[test]
    fn simulate_names_missing_and_bad_parts() {
        let limits = Limits::default();
        assert_eq!(fields(simulate(&SimulateRequest::default(), &limits)), ["scenario"]);
        let mut req = simulate_paper_square();
        if let Some(simulate_request::Scenario::Swarm(s)) = &mut req.scenario {
            s.controller = Some(swarm_simulation::Controller::Impedance(v1::ImpedanceParams {
                mass_kg: f64::NAN,
                ..paper_impedance()
            }));
            s.swarm = None;
        }
        assert_eq!(fields(simulate(&req, &limits)), ["swarm.swarm", "swarm.impedance.mass_kg"]);
    }

    #[test]
    fn tune_formation_checks_budget_sweep_and_schedule() {
        let limits = Limits::default();
        let req = TuneFormationRequest {
            leader: Some(paper_square()),
            swarm: Some(SwarmSetup { topology: Some(star(3)), ..SwarmSetup::default() }),
            tuning: Some(FormationTuning {
                budget: Some(Budget { evaluations: Some(10), starts: Some(11), solver: 9 }),
                sweep: Some(FormationSweep {
                    topologies: vec![star(3), star(4)],
                    controllers: vec![ControllerKind::Impedance as i32, ControllerKind::Impedance as i32],
                    ..FormationSweep::default()
                }),
                ..FormationTuning::default()
            }),
            seed: 1,
            schedule: Some(DroneScheduleOptions { system_ids: vec![1, 1, 0], ..Default::default() }),
        };
        assert_eq!(
            fields(tune_formation(&req, &limits)),
            [
                "tuning.budget.starts",
                "tuning.budget.solver",
                "tuning.sweep.topologies[1]",
                "tuning.sweep.controllers[1]",
                "schedule.system_ids[1]",
                "schedule.system_ids[2]",
            ]
        );
    }

    #[test]
    fn too_many_evaluations_is_resource_exhausted() {
        let limits = Limits { max_evaluations: 1000, ..Limits::default() };
        let req = TuneGaitRequest {
            tuning: Some(GaitTuning {
                budget: Some(Budget { evaluations: Some(1001), ..Budget::default() }),
                ..GaitTuning::default()
            }),
            ..TuneGaitRequest::default()
        };
        let status = tonic::Status::from(tune_gait(&req, &limits).expect_err("over the limit"));
        assert_eq!(status.code(), tonic::Code::ResourceExhausted);
    }

    #[test]
    fn all_zero_weights_are_rejected() {
        let req = TuneGaitRequest {
            tuning: Some(GaitTuning {
                weights: Some(v1::GaitWeights {
                    mean_crosstrack: Some(0.0),
                    max_crosstrack: Some(0.0),
                    yaw_deviation: Some(0.0),
                    time_per_metre: Some(0.0),
                    torque_excess: Some(0.0),
                }),
                ..GaitTuning::default()
            }),
            ..TuneGaitRequest::default()
        };
        assert_eq!(fields(tune_gait(&req, &Limits::default())), ["tuning.weights"]);
    }

    #[test]
    fn mission_uses_the_stage_prefixes() {
        let req = TuneMissionRequest {
            swarm: Some(SwarmSetup {
                topology: Some(Topology {
                    kind: Some(topology::Kind::Edges(EdgeList {
                        followers: 2,
                        edges: vec![Edge { a: 0, b: 1 }],
                    })),
                }),
                ..SwarmSetup::default()
            }),
            ..TuneMissionRequest::default()
        };
        assert_eq!(fields(tune_mission(&req, &Limits::default())), ["swarm.topology.edges.edges"]);
    }

    #[test]
    fn placement_problems_are_checked() {
        let limits = Limits::default();
        let slots = PlanPlacementRequest {
            problem: Some(plan_placement_request::Problem::Slots(v1::SlotPlacementProblem {
                leader: Some(v1::Vec3::default()),
                template_offsets: vec![v1::Vec3 { x: 1.0, y: 0.0, z: 0.0 }],
                max_range_m: 2.0,
                min_separation_m: 0.3,
                keep_out: vec![v1::HalfSpace { normal: Some(v1::Vec3::default()), offset: 1.0 }],
                min_altitude_m: Some(2.0),
                max_altitude_m: Some(1.0),
                neighbourhood_m: None,
            })),
            infeasible_as_status: false,
        };
        assert_eq!(
            fields(plan_placement(&slots, &limits)),
            ["slots.keep_out[0].normal", "slots.min_altitude_m"]
        );
        let footholds = PlanPlacementRequest {
            problem: Some(plan_placement_request::Problem::Footholds(v1::FootholdProblem {
                body: Some(v1::Vec3::default()),
                nominal: vec![v1::Vec3::default(); 4],
                stance: vec![true, false, false, false],
                reach_polygon_sides: Some(2),
                ..Default::default()
            })),
            infeasible_as_status: false,
        };
        assert_eq!(
            fields(plan_placement(&footholds, &limits)),
            ["footholds.stance", "footholds.reach_polygon_sides"]
        );
        let filter = PlanPlacementRequest {
            problem: Some(plan_placement_request::Problem::SafetyFilter(v1::SafetyFilterProblem {
                positions: vec![v1::Vec3::default(); 101],
                nominal_velocities: vec![v1::Vec3::default(); 101],
                settings: Some(v1::SafetyFilterSettings {
                    min_separation_m: 0.2,
                    max_speed_m_s: 1.0,
                    ..Default::default()
                }),
                period_s: 0.025,
            })),
            infeasible_as_status: false,
        };
        assert_eq!(fields(plan_placement(&filter, &limits)), ["max_followers: safety_filter.positions"]);
    }

    #[test]
    fn calibration_logs_must_be_usable() {
        let series =
            |times: Vec<f64>| TimedPoints { points: vec![v1::Vec3::default(); times.len()], times_s: times };
        let log = |flight: &str, times: Vec<f64>| FlightLog {
            flight: flight.into(),
            drone: "cf1".into(),
            setpoints: Some(series(times.clone())),
            positions: Some(series(times)),
            start_s: None,
            end_s: None,
        };
        let req = CalibrateDronesRequest {
            logs: vec![log("a", vec![0.0, 0.1, 0.2]), log("b", vec![0.0, 0.1, 0.1])],
            holdout_flights: vec!["a".into(), "b".into(), "c".into()],
            ..Default::default()
        };
        assert_eq!(
            fields(calibrate_drones(&req, &Limits::default())),
            [
                "logs[1].setpoints.times_s[2]",
                "logs[1].positions.times_s[2]",
                "holdout_flights[2]",
                "holdout_flights",
            ]
        );
    }
}
