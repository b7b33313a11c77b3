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
mod run;
pub mod sway;

use serde::{Deserialize, Serialize};

use crate::Vec3;
use crate::gait::{GaitError, GaitParams, JointSchedule, generate_schedule};
use crate::leg::{Joint, JointAngles, LegError, RobotGeometry};
use crate::servo::{JointServos, ServoError, TrackingSettings};
use run::{NoRecording, Recording, run};
pub use sway::SwaySettings;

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
    #[error("invalid walker setting {field} = {}", crate::shown::shown(.value))]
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

#[cfg(test)]
mod tests;
