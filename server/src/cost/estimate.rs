//! The second pass of the cost model: a converted, validated call's whole cost. Every figure is a
//! count the request fixes (steps after resampling, followers, evaluations, commands, QP rows)
//! times a per-unit cost measured on the reference machine (see the constants' docs).

use swarmgear_model::gait::{GaitParams, GaitType, generate_schedule};
use swarmgear_model::swarm::{Controller, SwarmConfig};
use swarmgear_model::topology::{Topology, TopologyKind};
use swarmgear_model::walker::WalkerConfig;
use swarmgear_optimizer::calibration::AxisTying;
use swarmgear_optimizer::formation::{ControllerFamily, FormationRequest};
use swarmgear_optimizer::gait_tuning::{GaitTuningRequest, WalkerFidelity, physics_trials};
use swarmgear_physics::PhysicsParams;
use swarmgear_proto::convert::WalkSetting;
use swarmgear_proto::convert::{
    CalibrationCall, CalibrationMode, FormationCall, MissionCall, PlacementProblem, PlacementRequest,
};

use super::Estimate;

/// CPU per simulated step of a swarm, s (leader interpolation, metrics bookkeeping).
const STEP_S: f64 = 40e-9;
/// CPU per follower and step of a swarm with the optimizer's metrics, s (≈ 50 M follower-steps/s).
const FOLLOWER_STEP_S: f64 = 20e-9;
/// Extra CPU per follower and step of a cascaded follower model (its 4-state exact step per axis
/// against SPEC §4's 2-state one, and the disturbance), s.
const CASCADE_FOLLOWER_STEP_S: f64 = 40e-9;
/// CPU per follower² and step of an exact per-mode coupled topology (≤ 48 followers), s.
const MODAL_STEP_S: f64 = 2e-9;
/// Extra CPU per follower and step of a run that keeps its traces and turns them into messages, s.
const TRACE_FOLLOWER_STEP_S: f64 = 60e-9;
/// CPU of one safety-filter QP, s: a fixed part and a part per follower pair.
const QP_FIXED_S: f64 = 12e-6;
const QP_PAIR_S: f64 = 60e-9;
/// CPU per walk command of the walker (servo model, FK, stance fit, sway), s (1 m type 2: 1.6 ms).
const WALK_COMMAND_S: f64 = 1.2e-6;
/// CPU per physics step of the rigid-body walker, s (the 1 m type-2 walk: 7.4 µs per step on
/// average over 83 950 steps of 0.5 ms, idle; 4.4 µs standing, 6.3 µs with twelve contacts).
const PHYSICS_STEP_S: f64 = 9e-6;
/// CPU per row of a slot-placement SOCP (interior-point iterations included), s.
const SLOT_ROW_S: f64 = 25e-6;
/// CPU per simulated data step of one calibration search evaluation, s.
const CALIBRATION_STEP_S: f64 = 25e-9;

/// Bytes held per step of the resampled leader and what the simulator derives from it (time,
/// position, velocity, speed, heading, the planned path).
const LEADER_SAMPLE_BYTES: f64 = 96.0;
/// Bytes per follower and step of the per-drone response-delay metric (each drone's track is
/// kept for the correlation).
const DELAY_FOLLOWER_STEP_BYTES: f64 = 8.0;
/// Bytes per follower of the simulator's state, metrics accumulators and scratch.
const FOLLOWER_STATE_BYTES: f64 = 2048.0;
/// Bytes per latency-buffer slot (a position).
const LATENCY_SLOT_BYTES: f64 = 24.0;
/// Bytes per follower and step of a kept run: four positions in the run and the same again in
/// the trace message (measured peak: the encoding is not held at the same time).
const TRACE_FOLLOWER_STEP_BYTES: f64 = 4.0 * 50.0;
/// Encoded bytes per follower and step of a `SwarmTrace` (anchor, setpoint, position, velocity).
const TRACE_FOLLOWER_STEP_WIRE: f64 = 4.0 * 29.0;
/// Encoded bytes per step of a `SwarmTrace` outside the followers (time, leader).
const TRACE_STEP_WIRE: f64 = 8.0 + 29.0;
/// Bytes per drone and sample of a drone schedule: time, position, velocity in the schedule, in
/// its message, and encoded.
const DRONE_SAMPLE_BYTES: f64 = 56.0 + 56.0 + 66.0;
/// Encoded bytes per drone and sample of a `DroneTrack`.
const DRONE_SAMPLE_WIRE: f64 = 66.0;
/// Bytes per walk command of a recorded walk (body pose, 12 joints, 12 torques, stance, slip).
const WALK_COMMAND_BYTES: f64 = 330.0;
/// Encoded bytes per command of a servo schedule (12 tracks: time, goal, ticks, torque) and of
/// a walk trace (time, body, yaw, four feet).
const SERVO_COMMAND_WIRE: f64 = 12.0 * 27.0;
const WALK_TRACE_COMMAND_WIRE: f64 = 8.0 + 29.0 + 8.0 + 4.0 * 29.0;
/// Bytes per row of a placement QP (sparse matrix entries, solver vectors and factors).
const QP_ROW_BYTES: f64 = 600.0;
/// Fixed cost of any call: the answer's small fields and per-call bookkeeping.
const CALL_BYTES: f64 = 64.0 * 1024.0;
const CALL_WIRE: f64 = 4096.0;

/// The steps a swarm run takes: the leader resampled to the control period.
fn steps(duration_s: f64, dt: f64) -> f64 {
    (duration_s / dt + 1e-9).floor() + 1.0
}

/// CPU of one run of `config` with metrics only (what an optimizer evaluation costs).
fn run_cpu(steps: f64, followers: f64, modal: bool, filter: bool) -> f64 {
    let modal = if modal { MODAL_STEP_S * followers * followers } else { 0.0 };
    let qp = if filter { QP_FIXED_S + QP_PAIR_S * followers * followers } else { 0.0 };
    steps * (STEP_S + FOLLOWER_STEP_S * followers + modal + qp)
}

/// Memory of one metrics-only run.
fn run_memory(steps: f64, followers: f64, latency_s: f64, dt: f64, filter: bool) -> f64 {
    let slots = latency_s / dt + 3.0;
    let qp = if filter { QP_ROW_BYTES * followers * followers } else { 0.0 };
    CALL_BYTES
        + steps * LEADER_SAMPLE_BYTES
        + followers * (FOLLOWER_STATE_BYTES + slots * LATENCY_SLOT_BYTES)
        + qp
}

/// A coupled topology integrated by exact per-mode updates (the simulator's choice up to 48).
fn is_modal(topology: &Topology) -> bool {
    (2..=48).contains(&topology.followers()) && topology.kind() != TopologyKind::Star
}

/// One `Simulate` of a swarm: a run with per-drone metrics and, when asked, its trace.
pub fn swarm_simulation(config: &SwarmConfig, filter: bool, include_trace: bool) -> Estimate {
    let n = config.offsets.len() as f64;
    let k = steps(config.leader.duration(), config.dt);
    let modal = matches!(&config.controller, Controller::Impedance { topology, .. } if is_modal(topology));
    let mut cpu = run_cpu(k, n, modal, filter);
    if !config.fidelity.is_spec() {
        cpu += k * n * CASCADE_FOLLOWER_STEP_S;
    }
    let mut memory = run_memory(k, n, config.drone.latency, config.dt, filter);
    if config.metrics.per_drone_delay {
        memory += k * n * DELAY_FOLLOWER_STEP_BYTES;
    }
    let mut response = CALL_WIRE;
    if include_trace {
        cpu += k * n * TRACE_FOLLOWER_STEP_S;
        memory += k * (2.0 * LEADER_SAMPLE_BYTES + n * TRACE_FOLLOWER_STEP_BYTES);
        response += k * (TRACE_STEP_WIRE + n * TRACE_FOLLOWER_STEP_WIRE);
    }
    Estimate {
        samples_field: None,
        followers_field: None,
        leader_samples: k,
        followers: n,
        runs: 1.0,
        evaluations: 0.0,
        cpu_s: cpu,
        memory_bytes: memory,
        response_bytes: response,
    }
}

/// A formation tuning (or sweep): every candidate's search and reference evaluations, the
/// baseline, and the kept run behind the returned drone schedule.
pub fn formation(call: &FormationCall) -> Estimate {
    let filter = call.safety_filter.is_some();
    let candidates: Vec<&ControllerFamily> = match &call.sweep {
        Some(s) => s.candidates.iter().map(|c| &c.controller).collect(),
        None => vec![&call.request.controller],
    };
    let mut e = Estimate::default();
    for controller in candidates {
        e = e.then(formation_search(&call.request, controller, filter));
    }
    e.then(scheduled_run(&call.request, filter, call.baseline.is_some()))
}

/// One candidate's search: its budget (plus the paper-set reference for impedance links).
fn formation_search(request: &FormationRequest, controller: &ControllerFamily, filter: bool) -> Estimate {
    let b = &request.budget;
    let (evaluations, followers, modal) = match controller {
        ControllerFamily::Impedance { topology, .. } => (
            (b.max_evaluations + b.reference_evaluations) as f64,
            topology.followers() as f64,
            is_modal(topology),
        ),
        ControllerFamily::Apf { .. } => (b.max_evaluations as f64, request.offsets.len() as f64, false),
    };
    let k = steps(request.leader.duration(), request.dt);
    // A robust tuning flies every sampled fleet at every evaluation, and each start holds one
    // simulator per fleet.
    let fleets = request.ensemble.as_ref().map_or(1.0, |e| e.samples as f64);
    let cascaded = request.ensemble.is_some() || !request.fidelity.is_spec();
    let extra = if cascaded { k * followers * CASCADE_FOLLOWER_STEP_S } else { 0.0 };
    Estimate {
        samples_field: None,
        followers_field: None,
        leader_samples: k,
        followers,
        runs: evaluations * fleets,
        evaluations,
        cpu_s: evaluations * fleets * (run_cpu(k, followers, modal, filter) + extra),
        // Starts run in parallel, one run each at a time.
        memory_bytes: PARALLEL_RUNS
            * fleets
            * run_memory(k, followers, request.drone.latency, request.dt, filter),
        response_bytes: 1024.0 + fleets * (64.0 + 4.0 * followers),
    }
}

/// Runs in flight at once in a parallel search (rayon's pool on the reference machine, with room).
const PARALLEL_RUNS: f64 = 4.0;

/// The kept run of the winning parameters and its drone schedule (and the baseline's run).
fn scheduled_run(request: &FormationRequest, filter: bool, baseline: bool) -> Estimate {
    let n = request.offsets.len() as f64;
    let k = steps(request.leader.duration(), request.dt);
    let runs = if baseline { 2.0 } else { 1.0 };
    let one = run_cpu(k, n, false, filter) + k * n * TRACE_FOLLOWER_STEP_S;
    Estimate {
        samples_field: None,
        followers_field: None,
        leader_samples: k,
        followers: n,
        runs,
        evaluations: 0.0,
        cpu_s: runs * one,
        memory_bytes: run_memory(k, n, request.drone.latency, request.dt, filter)
            + k * n * (TRACE_FOLLOWER_STEP_BYTES + DRONE_SAMPLE_BYTES),
        response_bytes: CALL_WIRE + k * n * DRONE_SAMPLE_WIRE,
    }
}

/// Commands of a walk of `gait` as tuned for `distance_m` (its steps covering it), from the
/// schedules of one and two steps (a schedule is an opening plus equal steps), without
/// generating the whole walk. `None` when the gait does not generate (conversion checked it,
/// so only a search candidate could).
fn walk_commands(walker: &WalkerConfig, gait: &GaitParams) -> Option<f64> {
    let one = generate_schedule(&walker.robot, &walker.servos, &GaitParams { steps: 1, ..*gait }).ok()?;
    let two = generate_schedule(&walker.robot, &walker.servos, &GaitParams { steps: 2, ..*gait }).ok()?;
    let per_step = two.len() as f64 - one.len() as f64;
    Some(one.len() as f64 + per_step * (gait.steps as f64 - 1.0))
}

/// One `Simulate` of a walk on the setting's walker, with its trace when asked.
pub fn walk_simulation(setting: &WalkSetting, gait: &GaitParams, include_trace: bool) -> Estimate {
    let commands = walk_commands(&setting.walker, gait).unwrap_or(0.0);
    let response = CALL_WIRE + if include_trace { commands * WALK_TRACE_COMMAND_WIRE } else { 0.0 };
    let cpu_s = match setting.fidelity {
        WalkerFidelity::Kinematic => commands * WALK_COMMAND_S,
        WalkerFidelity::Physics => physics_walk_s(&setting.physics, commands, gait.command_period_s),
    };
    Estimate {
        samples_field: None,
        followers_field: None,
        leader_samples: 0.0,
        followers: 0.0,
        runs: 1.0,
        evaluations: 0.0,
        cpu_s,
        memory_bytes: CALL_BYTES + commands * (WALK_COMMAND_BYTES + WALK_TRACE_COMMAND_WIRE),
        response_bytes: response,
    }
}

/// A gait tuning: per gait type its budget of evaluations, each `trials` walks, at worst at the
/// shortest command period the bounds allow; then the kept walk and its servo schedule.
pub fn gait(request: &GaitTuningRequest) -> Estimate {
    let mut e = Estimate::default();
    let mut longest = 0.0_f64;
    for &gait_type in &request.gaits {
        let base = match gait_type {
            GaitType::Type1 => request.base_type1,
            GaitType::Type2 => request.base_type2,
        };
        let base = base.covering(&request.walker.robot, request.distance_m).unwrap_or(base);
        let at_base = walk_commands(&request.walker, &base).unwrap_or(0.0);
        let shortest = request.bounds.command_period_s.min.max(1e-3);
        let commands = at_base * (base.command_period_s / shortest).max(1.0);
        longest = longest.max(commands);
        let evaluations = request.budget.max_evaluations as f64 + 1.0;
        let (walks, per_walk) = match request.fidelity.inner {
            WalkerFidelity::Kinematic => (evaluations * request.trials as f64, commands * WALK_COMMAND_S),
            WalkerFidelity::Physics => (
                evaluations * physics_trials(request) as f64,
                physics_walk_s(&request.fidelity.physics, commands, shortest),
            ),
        };
        e = e.then(Estimate {
            runs: walks,
            evaluations,
            cpu_s: walks * per_walk,
            memory_bytes: CALL_BYTES + PARALLEL_RUNS * commands * WALK_COMMAND_BYTES,
            ..Estimate::default()
        });
    }
    let rerank = request.fidelity.rerank_top_k as f64;
    if rerank > 0.0 && request.fidelity.inner == WalkerFidelity::Kinematic {
        let shortest = request.bounds.command_period_s.min.max(1e-3);
        e = e.then(Estimate {
            runs: rerank,
            evaluations: rerank,
            cpu_s: rerank
                * physics_trials(request) as f64
                * physics_walk_s(&request.fidelity.physics, longest, shortest),
            memory_bytes: CALL_BYTES + PARALLEL_RUNS * longest * WALK_COMMAND_BYTES,
            ..Estimate::default()
        });
    }
    e.then(Estimate {
        runs: 1.0,
        cpu_s: longest * WALK_COMMAND_S,
        memory_bytes: CALL_BYTES + longest * (2.0 * WALK_COMMAND_BYTES + SERVO_COMMAND_WIRE),
        response_bytes: CALL_WIRE + longest * SERVO_COMMAND_WIRE,
        ..Estimate::default()
    })
}

/// CPU of one physics walk of `commands` commands at `period_s`: every command is its whole
/// sub-steps of at most `max_dt_s`, plus the settling before the walk.
fn physics_walk_s(p: &PhysicsParams, commands: f64, period_s: f64) -> f64 {
    let substeps = (period_s / p.max_dt_s).ceil().max(1.0);
    let settle = (p.settle_s / period_s).ceil();
    (commands + settle) * substeps * PHYSICS_STEP_S
}

/// A mission: the gait stage, then a formation tuning on the walked leader (as long as the
/// longest walk the gait stage may return, sampled at the control period).
pub fn mission(call: &MissionCall) -> Estimate {
    let r = &call.request;
    let gait_stage = gait(&r.gait);
    let walk_s = mission_walk_duration(&r.gait);
    let k = steps(walk_s, r.dt);
    let n = r.offsets.len() as f64;
    let modal = is_modal(&r.topology);
    let evaluations =
        (call.formation.budget.max_evaluations + call.formation.budget.reference_evaluations) as f64;
    let formation_stage = Estimate {
        samples_field: None,
        followers_field: None,
        leader_samples: k,
        followers: n,
        runs: evaluations + 1.0,
        evaluations,
        cpu_s: evaluations * run_cpu(k, n, modal, false) + k * n * TRACE_FOLLOWER_STEP_S,
        memory_bytes: PARALLEL_RUNS * run_memory(k, n, r.drone.latency, r.dt, false)
            + k * n * (TRACE_FOLLOWER_STEP_BYTES + DRONE_SAMPLE_BYTES),
        response_bytes: k * n * DRONE_SAMPLE_WIRE,
    };
    // The tuned and the paper's gait are walked again for the leader trajectories: by the
    // physics walker when the gait stage used it (kinematic walks are in the gait stage's last part).
    let fidelity = &r.gait.fidelity;
    let shortest = r.gait.bounds.command_period_s.min.max(1e-3);
    let leader_walks = Estimate {
        runs: 2.0,
        cpu_s: if fidelity.uses_physics() {
            2.0 * physics_walk_s(&fidelity.physics, walk_s / shortest, shortest)
        } else {
            0.0
        },
        ..Estimate::default()
    };
    gait_stage.then(formation_stage).then(leader_walks)
}

/// The longest walk the gait stage may return, s: the base gaits' walks at their duration, or
/// stretched to the slowest servo speed the bounds allow.
fn mission_walk_duration(request: &GaitTuningRequest) -> f64 {
    let mut longest = 0.0_f64;
    for &gait_type in &request.gaits {
        let base = match gait_type {
            GaitType::Type1 => request.base_type1,
            GaitType::Type2 => request.base_type2,
        };
        let base = base.covering(&request.walker.robot, request.distance_m).unwrap_or(base);
        let commands = walk_commands(&request.walker, &base).unwrap_or(0.0);
        let slowest = request.bounds.servo_speed_rad_s.min;
        let stretch = if slowest > 0.0 { (base.servo_speed_rad_s / slowest).max(1.0) } else { 1.0 };
        longest = longest.max(commands * base.command_period_s * stretch);
    }
    longest
}

/// A placement problem: one QP (safety-filter step or slots) or a small foothold QP.
pub fn placement(call: &PlacementRequest) -> Estimate {
    let (n, rows, cpu, field) = match &call.problem {
        PlacementProblem::SafetyFilter(step) => {
            let n = step.positions.len() as f64;
            let rows = n * (n - 1.0) / 2.0 + 3.0 * n + step.settings.geofence.len() as f64 * n;
            (n, rows, QP_FIXED_S + QP_PAIR_S * n * n, "safety_filter.positions")
        }
        PlacementProblem::Slots(p) => {
            // Slot placement solves a working set of its rows (the rows the template violates,
            // then any violated row, until none is): on a feasible template that is about the
            // per-slot rows, not the n²/2 separation pairs (measured peak at 100 slots 219 kB,
            // 1000 slots 0.12 s). A working set that turns out infeasible falls back to the full
            // problem, which this does not predict; the follower limit bounds that case.
            let n = p.template.len() as f64;
            let rows = n * (p.settings.keep_out.len() as f64 + 4.0);
            (n, rows, SLOT_ROW_S * rows, "slots.template_offsets")
        }
        PlacementProblem::Footholds(f) => (0.0, 64.0 * f.nominal.len() as f64, 2e-3, "footholds.nominal"),
    };
    Estimate {
        samples_field: None,
        followers_field: Some(field.to_owned()),
        leader_samples: 0.0,
        followers: n,
        runs: 1.0,
        evaluations: 0.0,
        cpu_s: cpu,
        memory_bytes: CALL_BYTES + rows * QP_ROW_BYTES,
        response_bytes: CALL_WIRE + n * 29.0 + rows * 16.0,
    }
}

/// A drone calibration: every search simulates the fitted drones over their logs on the fit's
/// grid; the pooled fit, one per drone, the limit fits and a held-out prediction each search.
pub fn calibration(call: &CalibrationCall) -> Estimate {
    let s = &call.settings;
    let data_steps: f64 = call
        .logs
        .iter()
        .map(|l| {
            let t = &l.positions.t;
            match (t.first(), t.last()) {
                (Some(a), Some(b)) if b > a => (b - a) / s.sim_dt,
                _ => 0.0,
            }
        })
        .sum();
    let samples: f64 = call.logs.iter().map(|l| (l.positions.t.len() + l.setpoints.t.len()) as f64).sum();
    // The longest series is what `max_trajectory_samples` limits (one log's setpoints or positions).
    let (longest, longest_at) = call
        .logs
        .iter()
        .enumerate()
        .flat_map(|(i, l)| [(l.setpoints.t.len(), i, "setpoints"), (l.positions.t.len(), i, "positions")])
        .max_by_key(|&(len, i, _)| (len, std::cmp::Reverse(i)))
        .map_or((0, String::new()), |(len, i, name)| (len, format!("logs[{i}].{name}")));
    let drones =
        call.logs.iter().map(|l| l.drone.as_str()).collect::<std::collections::HashSet<_>>().len() as f64;
    // Each search: about two evaluations per iteration, each over the data it fits. Per-drone fits
    // cover the data once between them; the pooled fit once more; the limit fits (if asked) and
    // the feed-forward fit repeat the pooled one.
    let searches =
        2.0 + if s.fit_limits { 2.0 } else { 0.0 } + if s.fit_velocity_feedforward { 2.0 } else { 0.0 };
    let folds = if call.holdout_flights.is_empty() { 1.0 } else { 2.0 };
    let flights =
        call.logs.iter().map(|l| l.flight.as_str()).collect::<std::collections::HashSet<_>>().len() as f64;
    let evaluations = match &call.mode {
        CalibrationMode::Spec => searches * folds * s.max_iters as f64 * 2.0,
        // Levenberg–Marquardt: per iteration one residual and one Jacobian column per loop
        // parameter (6) per axis group (2 or 3); the pooled fit from three starts, each fold and
        // each member fit from one; the data are covered once by the pooled fit and by the folds,
        // once more by the members and once per drone left out.
        CalibrationMode::Cascade { settings, cross_validate, members } => {
            let groups = if settings.tying == AxisTying::PerAxis { 3.0 } else { 2.0 };
            let per_search = settings.max_iters as f64 * 7.0 * groups;
            let passes = 3.0
                + if *cross_validate { flights } else { 0.0 }
                + if *members { 1.0 + drones.max(2.0) } else { 0.0 };
            per_search * passes
        }
        CalibrationMode::EvaluateCascade { .. } | CalibrationMode::EvaluateSpec { .. } => 1.0,
    };
    Estimate {
        samples_field: Some(longest_at),
        followers_field: None,
        leader_samples: longest as f64,
        followers: drones,
        runs: evaluations,
        evaluations,
        cpu_s: evaluations * data_steps * CALIBRATION_STEP_S,
        memory_bytes: CALL_BYTES + samples * 4.0 * 32.0 + data_steps * 24.0,
        // The SPEC fit's per-drone fits, or the cascade's folds and members.
        response_bytes: CALL_WIRE + (drones + call.logs.len() as f64 + flights) * 512.0,
    }
}
