//! A gait's 12-servo joint schedule walked by the rigid-body robot: the same inputs as
//! `swarmgear_model::walker` (a [`WalkerConfig`] and [`GaitParams`]), the same [`WalkMetrics`],
//! plus the measured foot contacts and contact forces and a tip-over check.
//!
//! Sample k is read at the end of command period k − 1 (sample 0 right after settling), as in the
//! kinematic walker. The commanded line starts at the settled body position and runs along the
//! walking direction the settled body faces; crosstrack and yaw are measured against it. Foot slip
//! is measured, not fitted: the horizontal distance a pad travels from where it touched down while
//! it stays in contact. Torques are the drives' (proportional, back-EMF damped, stall-limited) at
//! every physics sub-step.

use serde::{Deserialize, Serialize};
use swarmgear_model::gait::{GaitParams, JointSchedule, generate_schedule};
use swarmgear_model::leg::{Joint, JointAngles};
use swarmgear_model::walker::{BodyPose, ServoId, WalkMetrics, WalkResult, WalkerConfig};

use crate::PhysicsError;
use crate::params::PhysicsParams;
use crate::sim::{GoalErrors, Reading, Sim, first_command};

/// What only the physics walker measures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactSummary {
    /// Largest normal force on one foot, N.
    pub max_normal_force_n: f64,
    /// Fraction of foot-samples where the measured contact differs from the schedule's stance.
    pub contact_mismatch_fraction: f64,
    /// Summed horizontal sliding of all stance pads, m.
    pub total_slip_m: f64,
    /// Largest body tilt from upright, rad.
    pub max_tilt_rad: f64,
    /// Lowest body-frame height above the floor, m.
    pub min_body_height_m: f64,
    /// Horizontal drift of the body during the settling before the walk, m.
    pub settle_drift_m: f64,
    /// Physics time step, s.
    pub dt_s: f64,
    /// Physics steps taken (settling included).
    pub physics_steps: usize,
}

/// Metrics of a physics walk.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhysicsWalkMetrics {
    /// The metrics the kinematic walker also reports.
    pub walk: WalkMetrics,
    /// Contact measurements.
    pub contacts: ContactSummary,
}

/// A physics walk with every sample. Per-sample vectors have the length of `body`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysicsWalkResult {
    /// The commanded schedule.
    pub schedule: JointSchedule,
    /// Body pose per sample, in the frame of the commanded line.
    pub body: Vec<BodyPose>,
    /// Realised joint angles per sample.
    pub joints: Vec<[JointAngles; 4]>,
    /// Drive torques per sample, N·m, `[leg][joint]`.
    pub torques_nm: Vec<[[f64; 3]; 4]>,
    /// Measured foot contact per sample (the contact phases).
    pub contact: Vec<[bool; 4]>,
    /// The schedule's stance per sample.
    pub scheduled_stance: Vec<[bool; 4]>,
    /// Normal (vertical) contact force per foot per sample, N.
    pub normal_force_n: Vec<[f64; 4]>,
    /// Largest distance a stance pad has slid since touch-down, per sample, m.
    pub foot_slip_m: Vec<f64>,
    /// Summary.
    pub metrics: PhysicsWalkMetrics,
}

/// Simulate a walk and keep every sample.
pub fn simulate_walk(
    cfg: &WalkerConfig,
    params: &PhysicsParams,
    gait: &GaitParams,
) -> Result<PhysicsWalkResult, PhysicsError> {
    cfg.validate()?;
    let schedule = generate_schedule(&cfg.robot, &cfg.servos, gait)?;
    let mut rec = Vec::with_capacity(schedule.len() + 1);
    let metrics = run(cfg, params, gait, &schedule, Some(&mut rec))?;
    let mut out = PhysicsWalkResult {
        schedule,
        body: Vec::with_capacity(rec.len()),
        joints: Vec::with_capacity(rec.len()),
        torques_nm: Vec::with_capacity(rec.len()),
        contact: Vec::with_capacity(rec.len()),
        scheduled_stance: Vec::with_capacity(rec.len()),
        normal_force_n: Vec::with_capacity(rec.len()),
        foot_slip_m: Vec::with_capacity(rec.len()),
        metrics,
    };
    for (pose, r, stance, slip) in rec {
        out.foot_slip_m.push(slip);
        out.body.push(pose);
        out.joints.push(r.joints);
        out.torques_nm.push(r.torques_nm);
        out.contact.push(r.contact);
        out.scheduled_stance.push(stance);
        out.normal_force_n.push(r.contact_force_n.map(|f| f[2]));
    }
    Ok(out)
}

impl PhysicsWalkResult {
    /// The walk in the kinematic walker's result type, for plots and reports that take one: the
    /// stance is the *measured* foot contact (the contact phases), the torques the drives'.
    pub fn to_walk_result(&self) -> WalkResult {
        WalkResult {
            schedule: self.schedule.clone(),
            body: self.body.clone(),
            joints: self.joints.clone(),
            torques_nm: self.torques_nm.clone(),
            stance: self.contact.clone(),
            foot_slip_m: self.foot_slip_m.clone(),
            metrics: self.metrics.walk,
        }
    }
}

/// Simulate a walk and return only the metrics.
pub fn simulate_walk_metrics(
    cfg: &WalkerConfig,
    params: &PhysicsParams,
    gait: &GaitParams,
) -> Result<PhysicsWalkMetrics, PhysicsError> {
    cfg.validate()?;
    let schedule = generate_schedule(&cfg.robot, &cfg.servos, gait)?;
    run(cfg, params, gait, &schedule, None)
}

/// Simulate an already generated schedule (from `gait` on `cfg.robot`), metrics only.
pub fn simulate_schedule_metrics(
    cfg: &WalkerConfig,
    params: &PhysicsParams,
    gait: &GaitParams,
    schedule: &JointSchedule,
) -> Result<PhysicsWalkMetrics, PhysicsError> {
    cfg.validate()?;
    run(cfg, params, gait, schedule, None)
}

/// The commanded line: origin and heading of the settled body.
#[derive(Debug, Default, Clone, Copy)]
struct LineFrame {
    origin: [f64; 2],
    heading: f64,
    yaw0: f64,
}

impl LineFrame {
    /// (along, across) of a world point.
    fn project(&self, p: [f64; 3]) -> [f64; 2] {
        let (s, c) = self.heading.sin_cos();
        let (dx, dy) = (p[0] - self.origin[0], p[1] - self.origin[1]);
        [c * dx + s * dy, -s * dx + c * dy]
    }
}

type Sample = (BodyPose, Reading, [bool; 4], f64);

/// An angle wrapped into (−π, π].
fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI { w - std::f64::consts::TAU } else { w }
}

#[derive(Debug, Default)]
struct Acc {
    n: usize,
    sum_ct: f64,
    max_ct: f64,
    yaw_mean: f64,
    yaw_m2: f64,
    yaw_max: f64,
    torque_ratio: f64,
    torque_nm: f64,
    torque_servo: Option<ServoId>,
    tilt_sq: f64,
    tilt_max: f64,
    lat_sq: f64,
    lon_sq: f64,
    steps_n: usize,
    step_sum: f64,
    step_sq: f64,
    last_boundary: Option<[f64; 2]>,
    slip_max: f64,
    slip_total: f64,
    max_normal: f64,
    mismatch: usize,
    min_height: f64,
}

// (leg, joint) index readings, stall torques, anchors and the schedule's stance alike.
#[allow(clippy::needless_range_loop)]
fn run(
    cfg: &WalkerConfig,
    params: &PhysicsParams,
    gait: &GaitParams,
    schedule: &JointSchedule,
    mut rec: Option<&mut Vec<Sample>>,
) -> Result<PhysicsWalkMetrics, PhysicsError> {
    let q0 = first_command(schedule)?;
    let yaw_placed = -schedule.walk_direction_rad;
    let mut sim = Sim::new(
        &cfg.robot,
        &cfg.servos,
        params,
        &q0,
        yaw_placed,
        schedule.command_period_s,
        schedule.servo_speed_rad_s,
        GoalErrors::of(cfg),
    )?;
    let dt_cmd = schedule.command_period_s;
    let settle_periods = (params.settle_s / dt_cmd).round() as usize;
    let mut reading = sim.period(&q0)?;
    let start = reading.position;
    for _ in 1..settle_periods {
        reading = sim.period(&q0)?;
    }
    let settle_drift = (reading.position[0] - start[0]).hypot(reading.position[1] - start[1]);
    let yaw_settled = reading.yaw_roll_pitch[0];
    let frame = LineFrame {
        origin: [reading.position[0], reading.position[1]],
        heading: yaw_settled + schedule.walk_direction_rad,
        yaw0: yaw_settled,
    };
    let rest_z = reading.position[2];
    let cos_tip = params.tip_tilt_rad.cos();
    let stall =
        [cfg.servos.alpha.stall_torque_nm, cfg.servos.beta.stall_torque_nm, cfg.servos.gamma.stall_torque_nm];
    let mut acc = Acc { min_height: f64::INFINITY, ..Acc::default() };
    let mut anchors: [Option<[f64; 2]>; 4] = [None; 4];
    let mut last_feet = reading.feet;
    let n_samples = schedule.len() + 1;
    let mut last_pos = [0.0, 0.0];
    let mut boundary = schedule.step_starts.iter().map(|&k| k + 1).peekable();
    for k in 0..n_samples {
        let t = k as f64 * dt_cmd;
        let stance = schedule.stance[k.saturating_sub(1)];
        if k > 0 {
            reading = sim.period(&schedule.joints[k - 1])?;
        }
        let r = &reading;
        // Tip-over: tilted past the limit, belly on the floor, or sunk to a third of its height.
        if r.up[2] < cos_tip || r.belly_contact || r.position[2] < rest_z / 3.0 {
            return Err(PhysicsError::TipsOver {
                t_s: t,
                tilt_rad: r.up[2].clamp(-1.0, 1.0).acos(),
                height_m: r.position[2],
            });
        }
        let [along, across] = frame.project(r.position);
        last_pos = [along, across];
        let yaw = r.yaw_roll_pitch[0];
        let body = BodyPose {
            t,
            position: swarmgear_model::Vec3::new(along, across, r.position[2]),
            yaw: wrap_angle(yaw - frame.yaw0 - schedule.walk_direction_rad),
            roll: r.yaw_roll_pitch[1],
            pitch: r.yaw_roll_pitch[2],
        };
        acc.n += 1;
        let ct = across.abs();
        acc.sum_ct += ct;
        acc.max_ct = acc.max_ct.max(ct);
        let dyaw = wrap_angle(yaw - frame.yaw0);
        let delta = dyaw - acc.yaw_mean;
        acc.yaw_mean += delta / acc.n as f64;
        acc.yaw_m2 += delta * (dyaw - acc.yaw_mean);
        acc.yaw_max = acc.yaw_max.max(dyaw.abs());
        let tilt = r.up[2].clamp(-1.0, 1.0).acos();
        acc.tilt_sq += tilt * tilt;
        acc.tilt_max = acc.tilt_max.max(tilt);
        // Lean along the line (up axis tipped forward) and across it.
        let (s, c) = frame.heading.sin_cos();
        let lon = c * r.up[0] + s * r.up[1];
        let lat = -s * r.up[0] + c * r.up[1];
        acc.lon_sq += lon.asin().powi(2);
        acc.lat_sq += lat.asin().powi(2);
        acc.min_height = acc.min_height.min(r.position[2]);
        let mut sample_slip: f64 = 0.0;
        for leg in 0..4 {
            for j in 0..3 {
                let ratio = r.peak_torque_ratio[leg][j];
                if ratio > acc.torque_ratio || acc.torque_servo.is_none() {
                    acc.torque_ratio = ratio;
                    acc.torque_servo = Some(ServoId { leg, joint: Joint::ALL[j] });
                }
                acc.torque_nm = acc.torque_nm.max(ratio * stall[j]);
            }
            if k > 0 && r.contact[leg] != stance[leg] {
                acc.mismatch += 1;
            }
            let f = r.contact_force_n[leg];
            if r.contact[leg] {
                acc.max_normal = acc.max_normal.max(f[2]);
                let foot = [r.feet[leg][0], r.feet[leg][1]];
                let anchor = *anchors[leg].get_or_insert(foot);
                sample_slip = sample_slip.max((foot[0] - anchor[0]).hypot(foot[1] - anchor[1]));
                if k > 0 {
                    acc.slip_total += (foot[0] - last_feet[leg][0]).hypot(foot[1] - last_feet[leg][1]);
                }
            } else {
                anchors[leg] = None;
            }
        }
        last_feet = r.feet;
        acc.slip_max = acc.slip_max.max(sample_slip);
        while boundary.peek().is_some_and(|&b| b.min(n_samples - 1) == k) {
            boundary.next();
            let p = [along, across];
            if let Some(prev) = acc.last_boundary {
                let d = (p[0] - prev[0]).hypot(p[1] - prev[1]);
                acc.steps_n += 1;
                acc.step_sum += d;
                acc.step_sq += d * d;
            }
            acc.last_boundary = Some(p);
        }
        if let Some(rec) = rec.as_deref_mut() {
            rec.push((body, *r, stance, sample_slip));
        }
    }
    let end = last_pos;
    let duration = (n_samples - 1) as f64 * dt_cmd;
    let n = acc.n.max(1) as f64;
    let steps = acc.steps_n.max(1) as f64;
    let mean_step = acc.step_sum / steps;
    let planned = schedule.nominal_step_length_m * gait.steps as f64;
    let walk = WalkMetrics {
        mean_crosstrack_m: acc.sum_ct / n,
        max_crosstrack_m: acc.max_ct,
        yaw_std_rad: (acc.yaw_m2 / n).max(0.0).sqrt(),
        yaw_max_abs_rad: acc.yaw_max,
        mean_step_length_m: mean_step,
        step_length_std_m: (acc.step_sq / steps - mean_step * mean_step).max(0.0).sqrt(),
        nominal_step_length_m: schedule.nominal_step_length_m,
        distance_m: end[0],
        duration_s: duration,
        time_per_metre_s: if end[0] > 1e-9 { duration / end[0] } else { f64::INFINITY },
        end_deviation_m: end[1].abs(),
        end_error_m: (end[0] - planned).hypot(end[1]),
        max_foot_slip_m: acc.slip_max,
        max_torque_ratio: acc.torque_ratio,
        max_torque_nm: acc.torque_nm,
        max_torque_servo: acc.torque_servo.unwrap_or(ServoId { leg: 0, joint: Joint::Alpha }),
        torque_within_margin: acc.torque_ratio <= cfg.torque_margin,
        sway_rms_rad: (acc.tilt_sq / n).sqrt(),
        sway_max_rad: acc.tilt_max,
        sway_lateral_rms_rad: (acc.lat_sq / n).sqrt(),
        sway_longitudinal_rms_rad: (acc.lon_sq / n).sqrt(),
        samples: acc.n,
    };
    let contacts = ContactSummary {
        max_normal_force_n: acc.max_normal,
        contact_mismatch_fraction: acc.mismatch as f64 / (4.0 * (n - 1.0).max(1.0)),
        total_slip_m: acc.slip_total,
        max_tilt_rad: acc.tilt_max,
        min_body_height_m: acc.min_height,
        settle_drift_m: settle_drift,
        dt_s: sim.dt(),
        physics_steps: sim.steps(),
    };
    Ok(PhysicsWalkMetrics { walk, contacts })
}
