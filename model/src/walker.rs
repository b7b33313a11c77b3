//! The walking-leader simulator (SPEC §2 "Leader locomotion simulation"): a gait's joint schedule
//! goes through the servo tracking model, the realised joint angles through forward kinematics, and
//! the body pose is the least-squares fit of the stance-foot constraints (stance feet fixed on the
//! ground), with the platform sway of [`sway`] on top. Outputs the body trajectory, the realised
//! joint angles and static torques of all 12 servos, and the walk metrics.
//!
//! # One command period
//!
//! Command k is sent at t_k = k·T; the servos realise it during the following period, so sample
//! k + 1 (at t_{k+1}) holds the joint angles produced by command k and the foot contacts that
//! command scheduled. Per sample: forward kinematics of the four legs; the level pose (x, y, z, yaw)
//! from the feet that stayed on the ground since the previous sample ([`fit`]), the largest residual
//! being the foot slip; feet that have just landed are anchored where they are; feet that lifted off
//! are released. Static torques share the robot's weight equally among the stance feet and add the
//! links' own weight (τ = ∂V/∂q − Jᵀ F). The sway model leans the body about its support; the
//! reported position is the level pose moved by the lean times the CoM height.
//!
//! The walk starts with the body centre at (0, 0, rest height) and the walking direction along the
//! world +x axis; the commanded line is the x axis, so the crosstrack error is |y| and the yaw
//! deviation is the yaw minus its start value. Deterministic for a given seed; no allocation per
//! command beyond the output vectors ([`simulate_walk_metrics`] has none at all).
//!
//! # Limits
//!
//! The lean enters the reported position (and roll and pitch), not the footholds: to first order a
//! rotation about a line on the ground does not move a foot that is near the ground, so the yaw and
//! crosstrack drift come from the servo model (noise, backlash, quantisation) alone. Friction-limited
//! slip, floor compliance and a swinging foot dragged when the body leans onto it are not modelled;
//! that is why the simulated drift is well below the paper's measured walks (Table IV).
//!
//! ## References
//!
//! * SPEC §2; paper §IV-B and Table IV (the measured 1 m walks).
//! * J. J. Craig, *Introduction to Robotics*, ch. 5 (static forces in manipulators).

mod fit;
mod metrics;
pub mod sway;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::Vec3;
use crate::gait::{GaitError, GaitParams, JointSchedule, generate_schedule};
use crate::leg::{Joint, JointAngles, LegError, LegState, RobotGeometry};
use crate::servo::{JointServos, ServoError, ServoTracker, TrackingSettings};
use fit::{LevelPose, fit};
use metrics::{Stats, finish, mean_stance_z};
pub use sway::SwaySettings;
use sway::{SwayFailure, SwayState};

/// Everything about the robot the walker needs besides the gait (plain data; [`Self::validate`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WalkerConfig {
    /// Legs, mounts and masses.
    pub robot: RobotGeometry,
    /// Servo of each joint.
    pub servos: JointServos,
    /// Servo imperfections and noise.
    pub tracking: TrackingSettings,
    /// Allowed fraction of each servo's stall torque. Range (0, 1]. Default 0.8.
    pub torque_margin: f64,
    /// Platform sway model.
    pub sway: SwaySettings,
    /// Seed of the servo noise.
    pub seed: u64,
}

/// The body pose at one sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BodyPose {
    /// Time, s.
    pub t: f64,
    /// Body-centre position in the world, m.
    pub position: Vec3,
    /// Yaw, rad (world frame, counter-clockwise from +x).
    pub yaw: f64,
    /// Roll from the sway lean, rad (about the body x axis).
    pub roll: f64,
    /// Pitch from the sway lean, rad (about the body y axis; positive leans forward).
    pub pitch: f64,
}

/// One of the 12 servos.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ServoId {
    /// Leg 0–3.
    pub leg: usize,
    /// Joint of that leg.
    pub joint: Joint,
}

/// Summary of a simulated walk (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WalkMetrics {
    /// Mean |crosstrack| error against the commanded straight line, m.
    pub mean_crosstrack_m: f64,
    /// Largest |crosstrack| error, m.
    pub max_crosstrack_m: f64,
    /// Standard deviation of the yaw deviation, rad.
    pub yaw_std_rad: f64,
    /// Largest |yaw deviation|, rad.
    pub yaw_max_abs_rad: f64,
    /// Mean body displacement per step, m.
    pub mean_step_length_m: f64,
    /// Standard deviation of the step length, m.
    pub step_length_std_m: f64,
    /// The step length the geometry predicts, m.
    pub nominal_step_length_m: f64,
    /// Distance covered along the commanded line by the level pose at the end, m.
    pub distance_m: f64,
    /// Duration of the walk, s.
    pub duration_s: f64,
    /// Duration per metre along the line, s/m (infinite if the robot did not advance).
    pub time_per_metre_s: f64,
    /// |Crosstrack| error at the end point, m.
    pub end_deviation_m: f64,
    /// Distance from the end point to the planned one (steps × nominal step along the line), m.
    pub end_error_m: f64,
    /// Largest stance-foot residual of the pose fit (foot slip), m.
    pub max_foot_slip_m: f64,
    /// Largest |static torque| / stall torque over all servos and samples.
    pub max_torque_ratio: f64,
    /// Largest |static torque| among all servos, N·m.
    pub max_torque_nm: f64,
    /// The servo with the largest torque ratio.
    pub max_torque_servo: ServoId,
    /// Whether every torque stayed within stall torque × margin.
    pub torque_within_margin: bool,
    /// RMS of the sway lean, rad.
    pub sway_rms_rad: f64,
    /// Largest sway lean, rad.
    pub sway_max_rad: f64,
    /// RMS of the lean across the walking direction (roll about the path: moves the body sideways
    /// off the line), rad.
    pub sway_lateral_rms_rad: f64,
    /// RMS of the lean along the walking direction (pitch about the path), rad.
    pub sway_longitudinal_rms_rad: f64,
    /// Number of samples.
    pub samples: usize,
}

/// The full output of [`simulate_walk`]. Per-sample vectors all have the length of `body`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WalkResult {
    /// The commanded schedule (what to send to the servos).
    pub schedule: JointSchedule,
    /// Body pose per sample (sample k at k·period).
    pub body: Vec<BodyPose>,
    /// Realised joint angles per sample.
    pub joints: Vec<[JointAngles; 4]>,
    /// Static servo torques per sample, N·m, `[leg][joint]`.
    pub torques_nm: Vec<[[f64; 3]; 4]>,
    /// Feet on the ground per sample.
    pub stance: Vec<[bool; 4]>,
    /// Largest foot-slip residual per sample, m.
    pub foot_slip_m: Vec<f64>,
    /// Summary.
    pub metrics: WalkMetrics,
}

/// Why a walk could not be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WalkError {
    /// A walker setting is out of range.
    #[error("invalid walker setting {field} = {value}")]
    Config { field: &'static str, value: f64 },
    /// The gait is invalid or cannot be built.
    #[error(transparent)]
    Gait(#[from] GaitError),
    /// The servo model rejected a command or setting.
    #[error(transparent)]
    Servo(#[from] ServoError),
    /// The geometry is invalid.
    #[error(transparent)]
    Leg(#[from] LegError),
    /// No foot on the ground at some sample.
    #[error("no foot on the ground at t = {t_s:.3} s")]
    LostSupport { t_s: f64 },
    /// The body leans past the fall limit with no foot to catch it.
    #[error("the robot tips over at t = {t_s:.3} s (CoM {com_offset_m:.3} m outside its support)")]
    TipsOver { t_s: f64, com_offset_m: f64 },
}

impl Default for WalkerConfig {
    fn default() -> Self {
        Self {
            robot: RobotGeometry::default(),
            servos: JointServos::default(),
            tracking: TrackingSettings::default(),
            torque_margin: 0.8,
            sway: SwaySettings::default(),
            seed: 0,
        }
    }
}

impl WalkerConfig {
    /// The defaults without noise, backlash, quantisation or sway: an ideal robot.
    pub fn ideal() -> Self {
        Self {
            tracking: TrackingSettings::ideal(),
            sway: SwaySettings { enabled: false, ..SwaySettings::default() },
            ..Self::default()
        }
    }

    /// The same configuration with another seed.
    #[must_use]
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Check every field.
    pub fn validate(&self) -> Result<(), WalkError> {
        self.robot.validate()?;
        self.tracking.validate()?;
        if !self.torque_margin.is_finite() || self.torque_margin <= 0.0 || self.torque_margin > 1.0 {
            return Err(WalkError::Config { field: "torque_margin", value: self.torque_margin });
        }
        self.sway.validate().map_err(|(field, value)| WalkError::Config { field, value })?;
        let mass = self.robot.total_mass_kg();
        if mass <= 0.0 {
            return Err(WalkError::Config { field: "robot total mass", value: mass });
        }
        Ok(())
    }
}

impl WalkResult {
    /// The realised angle series of one servo, rad.
    pub fn joint_series(&self, servo: ServoId) -> Vec<f64> {
        self.joints.iter().map(|q| q[servo.leg.min(3)].get(servo.joint)).collect()
    }

    /// The static torque series of one servo, N·m.
    pub fn torque_series(&self, servo: ServoId) -> Vec<f64> {
        self.torques_nm.iter().map(|t| t[servo.leg.min(3)][servo.joint.index()]).collect()
    }
}

/// Simulate a walk and keep every sample.
pub fn simulate_walk(cfg: &WalkerConfig, gait: &GaitParams) -> Result<WalkResult, WalkError> {
    let schedule = prepare(cfg, gait)?;
    let n = schedule.len() + 1;
    let mut rec = Recording {
        body: Vec::with_capacity(n),
        joints: Vec::with_capacity(n),
        torques_nm: Vec::with_capacity(n),
        stance: Vec::with_capacity(n),
        foot_slip_m: Vec::with_capacity(n),
    };
    let metrics = run(cfg, gait, &schedule, &mut rec)?;
    Ok(WalkResult {
        schedule,
        body: rec.body,
        joints: rec.joints,
        torques_nm: rec.torques_nm,
        stance: rec.stance,
        foot_slip_m: rec.foot_slip_m,
        metrics,
    })
}

/// Simulate a walk and return only the metrics (no per-sample storage).
pub fn simulate_walk_metrics(cfg: &WalkerConfig, gait: &GaitParams) -> Result<WalkMetrics, WalkError> {
    let schedule = prepare(cfg, gait)?;
    run(cfg, gait, &schedule, &mut NoRecording)
}

/// Simulate an already generated schedule (it must come from `gait` on `cfg.robot`), metrics only.
pub fn simulate_schedule_metrics(
    cfg: &WalkerConfig,
    gait: &GaitParams,
    schedule: &JointSchedule,
) -> Result<WalkMetrics, WalkError> {
    cfg.validate()?;
    run(cfg, gait, schedule, &mut NoRecording)
}

fn prepare(cfg: &WalkerConfig, gait: &GaitParams) -> Result<JointSchedule, WalkError> {
    cfg.validate()?;
    Ok(generate_schedule(&cfg.robot, &cfg.servos, gait)?)
}

trait Recorder {
    fn record(
        &mut self,
        pose: BodyPose,
        q: &[JointAngles; 4],
        tau: &[[f64; 3]; 4],
        stance: [bool; 4],
        slip: f64,
    );
}

struct NoRecording;

impl Recorder for NoRecording {
    fn record(&mut self, _: BodyPose, _: &[JointAngles; 4], _: &[[f64; 3]; 4], _: [bool; 4], _: f64) {}
}

struct Recording {
    body: Vec<BodyPose>,
    joints: Vec<[JointAngles; 4]>,
    torques_nm: Vec<[[f64; 3]; 4]>,
    stance: Vec<[bool; 4]>,
    foot_slip_m: Vec<f64>,
}

impl Recorder for Recording {
    fn record(
        &mut self,
        pose: BodyPose,
        q: &[JointAngles; 4],
        tau: &[[f64; 3]; 4],
        stance: [bool; 4],
        slip: f64,
    ) {
        self.body.push(pose);
        self.joints.push(*q);
        self.torques_nm.push(*tau);
        self.stance.push(stance);
        self.foot_slip_m.push(slip);
    }
}

fn run<R: Recorder>(
    cfg: &WalkerConfig,
    gait: &GaitParams,
    schedule: &JointSchedule,
    rec: &mut R,
) -> Result<WalkMetrics, WalkError> {
    let robot = &cfg.robot;
    let dt = schedule.command_period_s;
    let g = robot.gravity_m_s2;
    let mass = robot.total_mass_kg();
    let Some(first) = schedule.joints.first() else {
        return Err(WalkError::Config { field: "schedule length", value: 0.0 });
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut trackers: [[ServoTracker; 3]; 4] = {
        let mk = |leg: usize, joint: Joint| {
            ServoTracker::new(
                *cfg.servos.get(joint),
                cfg.tracking,
                first[leg].get(joint),
                schedule.servo_speed_rad_s,
            )
        };
        [
            [mk(0, Joint::Alpha)?, mk(0, Joint::Beta)?, mk(0, Joint::Gamma)?],
            [mk(1, Joint::Alpha)?, mk(1, Joint::Beta)?, mk(1, Joint::Gamma)?],
            [mk(2, Joint::Alpha)?, mk(2, Joint::Beta)?, mk(2, Joint::Gamma)?],
            [mk(3, Joint::Alpha)?, mk(3, Joint::Beta)?, mk(3, Joint::Gamma)?],
        ]
    };
    let stall =
        [cfg.servos.alpha.stall_torque_nm, cfg.servos.beta.stall_torque_nm, cfg.servos.gamma.stall_torque_nm];
    let phis = robot.mount_yaw_rad;
    let mount_trig = phis.map(f64::sin_cos);
    let mounts = mount_trig.map(|(s, c)| Vec3::new(robot.mount_radius_m * c, robot.mount_radius_m * s, 0.0));
    let leg_mass = robot.leg.mass_kg();
    let yaw0 = -schedule.walk_direction_rad;
    let walk_dir = [schedule.walk_direction_rad.cos(), schedule.walk_direction_rad.sin()];
    let mut pose = LevelPose { x: 0.0, y: 0.0, z: schedule.rest_height_m, yaw: yaw0 };
    let mut anchors = [Vec3::zeros(); 4];
    let mut anchored = [false; 4];
    let mut sway_state = SwayState::default();
    let mut stats = Stats::default();
    let n_samples = schedule.len() + 1;
    let mut boundary = schedule.step_starts.iter().map(|&k| k + 1).peekable();
    let mut q = [JointAngles::default(); 4];

    for k in 0..n_samples {
        let t = k as f64 * dt;
        // Joint angles and contacts of this sample.
        let cmd = k.saturating_sub(1);
        for leg in 0..4 {
            let mut a = [0.0; 3];
            for (j, slot) in a.iter_mut().enumerate() {
                *slot = if k == 0 {
                    trackers[leg][j].position_rad()
                } else {
                    let goal = schedule.joints[cmd][leg].to_array()[j];
                    trackers[leg][j].step(goal, dt, &mut rng)?
                };
            }
            q[leg] = JointAngles::from_array(a);
        }
        let stance = schedule.stance[cmd];
        if !stance.iter().any(|&s| s) {
            return Err(WalkError::LostSupport { t_s: t });
        }
        // One evaluation of each leg's trigonometry serves kinematics, CoM and static torques (the
        // weight shared among the stance feet; a vertical force is the same in the mount frame).
        let n_stance = stance.iter().filter(|&&s| s).count() as f64;
        let load = Vec3::new(0.0, 0.0, mass * g / n_stance);
        let mut feet = [Vec3::zeros(); 4];
        let mut com = Vec3::zeros();
        let mut tau = [[0.0; 3]; 4];
        for leg in 0..4 {
            let st: LegState = robot.leg.state(&q[leg]);
            let (s, c) = mount_trig[leg];
            feet[leg] = mounts[leg]
                + Vec3::new(c * st.foot.x - s * st.foot.y, s * st.foot.x + c * st.foot.y, st.foot.z);
            com += leg_mass
                * (mounts[leg]
                    + Vec3::new(c * st.com.x - s * st.com.y, s * st.com.x + c * st.com.y, st.com.z));
            let f = if stance[leg] { load } else { Vec3::zeros() };
            let jt_f = st.jacobian.transpose() * f;
            tau[leg] = [
                g * st.gravity_torque_per_g[0] - jt_f.x,
                g * st.gravity_torque_per_g[1] - jt_f.y,
                g * st.gravity_torque_per_g[2] - jt_f.z,
            ];
            for j in 0..3 {
                let ratio = tau[leg][j].abs() / stall[j];
                if ratio > stats.torque_ratio || stats.torque_servo.is_none() {
                    stats.torque_ratio = ratio;
                    stats.torque_servo = Some(ServoId { leg, joint: Joint::ALL[j] });
                }
                stats.torque_nm = stats.torque_nm.max(tau[leg][j].abs());
            }
        }
        com /= mass;

        // Level pose from the feet that stayed on the ground.
        let mut use_ = [false; 4];
        for leg in 0..4 {
            use_[leg] = stance[leg] && anchored[leg];
        }
        let slip = if k == 0 {
            pose.z = -mean_stance_z(&feet, &stance);
            0.0
        } else {
            let (p, r) = fit(&feet, &anchors, &use_, &pose);
            pose = p;
            r
        };
        for leg in 0..4 {
            if stance[leg] && !anchored[leg] {
                let w = pose.apply(&feet[leg]);
                anchors[leg] = Vec3::new(w.x, w.y, 0.0);
                anchored[leg] = true;
            } else if !stance[leg] {
                anchored[leg] = false;
            }
        }

        // Sway about the support.
        let mut shift = [0.0; 2];
        if cfg.sway.enabled {
            let target = sway::target(&cfg.sway, &feet, &stance, &com, mass, g)
                .map_err(|SwayFailure::Falls(e)| WalkError::TipsOver { t_s: t, com_offset_m: e })?;
            if k > 0 {
                sway::advance(&cfg.sway, &mut sway_state, &target, g, dt);
            }
            shift = [sway_state.tilt[0] * target.com_height, sway_state.tilt[1] * target.com_height];
        }
        let (s, c) = pose.yaw.sin_cos();
        let position =
            Vec3::new(pose.x + c * shift[0] - s * shift[1], pose.y + s * shift[0] + c * shift[1], pose.z);
        let lean = sway_state.tilt[0].hypot(sway_state.tilt[1]);
        let body =
            BodyPose { t, position, yaw: pose.yaw, roll: -sway_state.tilt[1], pitch: sway_state.tilt[0] };

        // Metrics.
        stats.n += 1;
        let ct = position.y.abs();
        stats.sum_ct += ct;
        stats.max_ct = stats.max_ct.max(ct);
        let dyaw = crate::leg::wrap_angle(pose.yaw - yaw0);
        let delta = dyaw - stats.yaw_mean;
        stats.yaw_mean += delta / stats.n as f64;
        stats.yaw_m2 += delta * (dyaw - stats.yaw_mean);
        stats.yaw_max = stats.yaw_max.max(dyaw.abs());
        stats.slip = stats.slip.max(slip);
        stats.sway_sq += lean * lean;
        stats.sway_max = stats.sway_max.max(lean);
        let lon = sway_state.tilt[0] * walk_dir[0] + sway_state.tilt[1] * walk_dir[1];
        let lat = -sway_state.tilt[0] * walk_dir[1] + sway_state.tilt[1] * walk_dir[0];
        stats.sway_lat_sq += lat * lat;
        stats.sway_lon_sq += lon * lon;
        while boundary.peek().is_some_and(|&b| b.min(n_samples - 1) == k) {
            boundary.next();
            // Steps are measured on the level pose: the sway is a transient lean, not progress.
            let level = Vec3::new(pose.x, pose.y, pose.z);
            if let Some(prev) = stats.last_boundary {
                let d = (level.x - prev.x).hypot(level.y - prev.y);
                stats.steps_n += 1;
                stats.step_sum += d;
                stats.step_sq += d * d;
            }
            stats.last_boundary = Some(level);
        }
        rec.record(body, &q, &tau, stance, slip);
        if k + 1 == n_samples {
            // The end point is the level pose: the robot has stopped, its lean is a transient.
            return Ok(finish(cfg, gait, schedule, &stats, Vec3::new(pose.x, pose.y, pose.z), t));
        }
    }
    Err(WalkError::Config { field: "schedule length", value: 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gait::{Type2Compensation, type2};

    fn one_metre(gait: GaitParams, cfg: &WalkerConfig) -> GaitParams {
        gait.covering(&cfg.robot, 1.0).unwrap()
    }

    fn noise_free() -> WalkerConfig {
        WalkerConfig { tracking: TrackingSettings::ideal(), ..WalkerConfig::default() }
    }

    #[test]
    fn noise_free_type2_walk_is_straight_with_the_predicted_step() {
        let cfg = noise_free();
        for comp in [Type2Compensation::PaperXi, Type2Compensation::ExactIk] {
            let mut g = GaitParams::paper_type2();
            g.type2.compensation = comp;
            let g = one_metre(g, &cfg);
            let r = simulate_walk(&cfg, &g).unwrap();
            let m = r.metrics;
            let predicted = type2::step_length_m(&cfg.robot, &g);
            assert!(m.max_crosstrack_m < 1e-9, "{comp:?}: crosstrack {}", m.max_crosstrack_m);
            assert!(m.yaw_max_abs_rad < 1e-9, "{comp:?}: yaw {}", m.yaw_max_abs_rad);
            assert!(
                (m.mean_step_length_m - predicted).abs() < 1e-6,
                "{comp:?}: {} vs {predicted}",
                m.mean_step_length_m
            );
            assert!(m.step_length_std_m < 1e-6);
            assert!(m.distance_m >= 1.0 && (m.distance_m - predicted * g.steps as f64).abs() < 1e-6);
            assert!(m.end_error_m < 1e-6);
            assert_eq!(r.body.len(), r.schedule.len() + 1);
            assert_eq!(r.joints.len(), r.body.len());
            assert_eq!(r.torques_nm.len(), r.body.len());
        }
        // The step the geometry predicts at the paper's best setting: 2·ρ(30°)·sin 30° = ρ(30°).
        let g = GaitParams::paper_type2();
        let rho = 0.093 + 0.154 * (45f64 + 13.826).to_radians().cos();
        assert!((type2::step_length_m(&cfg.robot, &g) - rho).abs() < 1e-4);
    }

    #[test]
    fn quantised_noise_free_walks_stay_within_a_millimetre() {
        let cfg = WalkerConfig {
            tracking: TrackingSettings { quantise: true, deadband: true, ..TrackingSettings::ideal() },
            ..WalkerConfig::default()
        };
        let m = simulate_walk_metrics(&cfg, &one_metre(GaitParams::paper_type2(), &cfg)).unwrap();
        assert!(m.max_crosstrack_m < 1e-3, "{}", m.max_crosstrack_m);
    }

    #[test]
    fn ideal_type1_walk_is_straight_with_the_stroke_as_step() {
        let cfg = WalkerConfig::ideal();
        let g = one_metre(GaitParams::paper_type1(), &cfg);
        let m = simulate_walk_metrics(&cfg, &g).unwrap();
        assert!(m.max_crosstrack_m < 1e-9 && m.yaw_max_abs_rad < 1e-9);
        assert!(m.max_foot_slip_m < 1e-9, "slip {}", m.max_foot_slip_m);
        let stroke = 0.8 * 0.9 * cfg.robot.leg.stance_extent(g.beta_init_rad);
        assert!((m.mean_step_length_m - stroke).abs() < 1e-9);
        assert_eq!(m.sway_rms_rad, 0.0);
    }

    #[test]
    fn servos_realise_each_command_one_period_later() {
        let cfg = WalkerConfig::ideal();
        let mut g = GaitParams::paper_type2();
        g.steps = 1;
        let r = simulate_walk(&cfg, &g).unwrap();
        for k in 0..r.schedule.len() {
            for leg in 0..4 {
                let (a, b) = (r.schedule.joints[k][leg], r.joints[k + 1][leg]);
                assert!((a.alpha - b.alpha).abs() < 1e-12 && (a.beta - b.beta).abs() < 1e-12);
                assert!((a.gamma - b.gamma).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn servo_speed_above_a_joint_servo_is_rejected() {
        let mut cfg = WalkerConfig::ideal();
        let g = GaitParams::paper_type2();
        cfg.servos.alpha.no_load_speed_rad_s = 0.5 * g.servo_speed_rad_s;
        assert!(matches!(
            simulate_walk(&cfg, &g),
            Err(WalkError::Gait(GaitError::ServoTooFast { joint: Joint::Alpha, .. }))
        ));
    }

    #[test]
    fn type1_sways_more_than_type2() {
        let mut t1_lat = 0.0;
        let mut t2_lat = 0.0;
        let mut t1_total = 0.0;
        let mut t2_total = 0.0;
        for seed in 0..4 {
            let cfg = WalkerConfig::default().with_seed(seed);
            let m1 = simulate_walk_metrics(&cfg, &one_metre(GaitParams::paper_type1(), &cfg)).unwrap();
            let m2 = simulate_walk_metrics(&cfg, &one_metre(GaitParams::paper_type2(), &cfg)).unwrap();
            t1_lat += m1.sway_lateral_rms_rad / 4.0;
            t2_lat += m2.sway_lateral_rms_rad / 4.0;
            t1_total += m1.sway_rms_rad / 4.0;
            t2_total += m2.sway_rms_rad / 4.0;
        }
        // The trot rocks across its path on the diagonal support; the type-2 step leans only along
        // it, during the push, onto its lifted legs.
        assert!(t1_lat > 0.01, "type 1 lateral sway {t1_lat}");
        assert!(t1_lat > 10.0 * t2_lat, "lateral sway: type 1 {t1_lat} vs type 2 {t2_lat}");
        assert!(t1_total > 0.0 && t2_total > 0.0);
    }

    #[test]
    fn type2_lean_is_limited_by_the_swing_height() {
        let cfg = noise_free();
        let mut low = one_metre(GaitParams::paper_type2(), &cfg);
        low.type2.swing_height_m = 0.01;
        let mut high = low;
        high.type2.swing_height_m = 0.04;
        let a = simulate_walk_metrics(&cfg, &low).unwrap();
        let b = simulate_walk_metrics(&cfg, &high).unwrap();
        assert!(b.sway_max_rad > 2.0 * a.sway_max_rad, "{} vs {}", b.sway_max_rad, a.sway_max_rad);
    }

    #[test]
    fn deterministic_for_a_seed() {
        let cfg = WalkerConfig::default().with_seed(42);
        let g = one_metre(GaitParams::paper_type2(), &cfg);
        let a = simulate_walk(&cfg, &g).unwrap();
        let b = simulate_walk(&cfg, &g).unwrap();
        assert_eq!(a, b);
        let c = simulate_walk(&cfg.with_seed(43), &g).unwrap();
        assert_ne!(a.body, c.body);
        assert_eq!(simulate_walk_metrics(&cfg, &g).unwrap(), a.metrics);
    }

    #[test]
    fn torques_stay_within_stall_for_the_paper_defaults() {
        let cfg = WalkerConfig::default();
        for g in [GaitParams::paper_type2(), GaitParams::paper_type1()] {
            let g = one_metre(g, &cfg);
            let r = simulate_walk(&cfg, &g).unwrap();
            let m = r.metrics;
            assert!(m.torque_within_margin && m.max_torque_ratio < cfg.torque_margin, "{:?}: {m:?}", g.gait);
            // The upper arm carries the largest share of the weight.
            assert_eq!(m.max_torque_servo.joint, Joint::Beta, "{:?}", g.gait);
            let series = r.torque_series(m.max_torque_servo);
            let peak = series.iter().fold(0.0f64, |a, t| a.max(t.abs()));
            assert!((peak - m.max_torque_nm).abs() < 1e-12);
            assert!(peak / cfg.servos.beta.stall_torque_nm > 0.1, "a real load: {peak} N·m");
        }
    }

    #[test]
    fn paper_xi_slips_where_exact_ik_does_not() {
        let cfg = WalkerConfig::ideal();
        let paper = one_metre(GaitParams::paper_type2(), &cfg);
        let mut exact = paper;
        exact.type2.compensation = Type2Compensation::ExactIk;
        let mp = simulate_walk_metrics(&cfg, &paper).unwrap();
        let me = simulate_walk_metrics(&cfg, &exact).unwrap();
        assert!(mp.max_foot_slip_m > 0.03, "paper ξ slip {}", mp.max_foot_slip_m);
        assert!(me.max_foot_slip_m < 1e-9, "exact slip {}", me.max_foot_slip_m);
    }

    #[test]
    fn bad_configuration_is_a_typed_error() {
        let g = GaitParams::paper_type2();
        let cfg = WalkerConfig { torque_margin: 0.0, ..WalkerConfig::default() };
        assert!(matches!(simulate_walk(&cfg, &g), Err(WalkError::Config { field: "torque_margin", .. })));
        let cfg = WalkerConfig { torque_margin: f64::NAN, ..WalkerConfig::default() };
        assert!(matches!(simulate_walk(&cfg, &g), Err(WalkError::Config { .. })));
        let mut cfg = WalkerConfig::default();
        cfg.sway.substeps = 0;
        assert!(matches!(
            simulate_walk_metrics(&cfg, &g),
            Err(WalkError::Config { field: "sway.substeps", .. })
        ));
        let mut cfg = WalkerConfig::default();
        cfg.tracking.noise_std_rad = -1.0;
        assert!(matches!(simulate_walk(&cfg, &g), Err(WalkError::Servo(_))));
        let mut bad = g;
        bad.beta_init_rad = f64::NAN;
        assert!(matches!(
            simulate_walk(&WalkerConfig::default(), &bad),
            Err(WalkError::Gait(GaitError::NonFinite { field: "beta_init_rad", .. }))
        ));
        let mut cfg = WalkerConfig::default();
        cfg.robot.leg.upper_arm_m = -0.1;
        assert!(matches!(simulate_walk(&cfg, &g), Err(WalkError::Leg(_))));
    }

    #[test]
    fn a_lean_past_the_fall_limit_is_reported() {
        let mut cfg = noise_free();
        cfg.sway.max_tilt_rad = 1e-4;
        let g = GaitParams::paper_type1();
        assert!(matches!(simulate_walk_metrics(&cfg, &g), Err(WalkError::TipsOver { .. })));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(16))]
        /// Any gait the generator accepts simulates to finite metrics or a typed error.
        #[test]
        fn walks_give_finite_metrics_or_typed_errors(
            type1 in proptest::bool::ANY,
            beta_deg in 15.0f64..70.0,
            alpha_deg in 5.0f64..45.0,
            swing in 0.005f64..0.08,
            seed in 0u64..1000,
        ) {
            let mut g = if type1 { GaitParams::paper_type1() } else { GaitParams::paper_type2() };
            g.steps = 2;
            g.beta_init_rad = beta_deg.to_radians();
            g.type2.alpha_max_rad = alpha_deg.to_radians();
            g.type2.swing_height_m = swing;
            match simulate_walk_metrics(&WalkerConfig::default().with_seed(seed), &g) {
                Ok(m) => {
                    for v in [m.mean_crosstrack_m, m.max_crosstrack_m, m.yaw_std_rad, m.mean_step_length_m,
                              m.distance_m, m.max_foot_slip_m, m.max_torque_ratio, m.sway_rms_rad] {
                        proptest::prop_assert!(v.is_finite());
                    }
                }
                Err(WalkError::Gait(_) | WalkError::TipsOver { .. }) => {}
                Err(e) => proptest::prop_assert!(false, "unexpected error {e}"),
            }
        }
    }

    /// Paper Table IV (1 m, type 2, with noise): mean / max crosstrack 0.027 / 0.104 m at β 30°,
    /// 0.021 / 0.048 m at β 45°. The simulation is compared, not fitted; the figures are in the
    /// report. What must hold: finite figures, and the paper's ordering (β 30° worse than 45°).
    #[test]
    fn table_iv_comparison() {
        let mut rows = Vec::new();
        for beta in [30.0f64, 45.0] {
            let (mut mean, mut max) = (0.0, 0.0);
            for seed in 0..4 {
                let cfg = WalkerConfig::default().with_seed(seed);
                let mut g = GaitParams::paper_type2();
                g.beta_init_rad = beta.to_radians();
                let m = simulate_walk_metrics(&cfg, &one_metre(g, &cfg)).unwrap();
                assert!(m.mean_crosstrack_m.is_finite() && m.max_crosstrack_m.is_finite());
                mean += m.mean_crosstrack_m / 4.0;
                max += m.max_crosstrack_m / 4.0;
            }
            println!("Table IV sim, type 2, beta {beta}: mean {mean:.4} m, max {max:.4} m");
            rows.push((mean, max));
        }
        assert!(rows[0].0 > rows[1].0, "β 30° should track worse than 45°: {rows:?}");
    }
}
