//! The leader's two gaits (SPEC §2, paper §III-D) as joint command schedules for all 12 servos at
//! the command period: validated parameters, the ξ compensation of paper eq. 8, and the schedule
//! generator that the walker simulator and the optimizer consume.
//!
//! # Timing
//!
//! Neither gait has a free cycle period: the parameters give a servo speed ω (the profile velocity,
//! paper's best 45 °/s) and a command period T. Each phase of a gait is a path in joint space
//! parameterised by λ ∈ [0, 1]; its duration is the smallest whole number of command periods for
//! which no joint moves more than ω·T between consecutive commands. The fastest joint therefore
//! moves at the servo speed, and a rate-limited servo can follow the schedule with one period of lag.
//!
//! # Type 1 (continuous trot, [`type1`])
//!
//! Walks along the body x axis. Each foot runs a loop in the vertical plane parallel to x through
//! its upper-arm joint's neutral position: a straight stance line from x_f = s·x0 back by the stroke
//! m·x_f, and an Archimedean-spiral swing back (SPEC §2 parameterisation, apex c·x_f/2). Hind legs
//! run the loop mirrored in x about their upper-arm joint, traversed so that stance still moves the
//! foot backwards. The diagonal pairs (legs 0 & 2, 1 & 3) alternate, duty factor 0.5; one step is
//! one half-cycle, and the body advances one stroke per step.
//!
//! # Type 2 (shoulder-rotation step, [`type2`])
//!
//! Walks along the axis of leg 0 (the "front" limb; leg 2 is "behind", legs 1 and 3 the fulcrums on
//! the left and right). One step: (1) lift legs 0 and 2 by the swing height; (2) push: the fulcrum
//! shoulders sweep from −α_max to +α_max (mirrored on the right), which carries the body forward by
//! 2·ρ·sin α_max (ρ the horizontal distance from the shoulder axis to the foot); (3) put legs 0 and
//! 2 down; (4) lift the fulcrums, swing them back to −α_max and put them down; (5) optional dwell.
//! With [`Type2Compensation::PaperXi`] the fulcrums follow paper eq. 8 (upper arm β_init + ξ(|α|)
//! below the horizontal, forearm vertical); with [`Type2Compensation::ExactIk`] their feet follow
//! the straight line that keeps them fixed on the ground, by inverse kinematics. The paper's ξ
//! changes the horizontal reach in the opposite sense to what holding the feet still requires, so
//! the walker sees foot slip with it (reported, not hidden).
//!
//! ## References
//!
//! * SwarmGear paper §III-D, eqs. 1–8 (`shared/paper/swarmgear.tex`); SPEC §2.
//! * MorphoGear (the same group's predecessor): the s, m, c parameterisation quoted in SPEC §2.

mod builder;
pub mod type1;
pub mod type2;

use serde::{Deserialize, Serialize};

use crate::Vec3;
use crate::leg::{Joint, JointAngles, LegError, RobotGeometry};
use crate::servo::{JointServos, ServoError};
use builder::{PhaseContact, ScheduleBuilder, ik_error, max_delta};

/// Which gait.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum GaitType {
    /// Continuous diagonal trot with a straight stance and a spiral swing.
    Type1,
    /// Shoulder-rotation step on two fulcrum legs; stops after each step.
    Type2,
}

/// The MorphoGear parameterisation of the type-1 loop (SPEC §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Type1Params {
    /// s: the stance starts at x_f = s·x0. Range (0, 1]. Default 0.9.
    pub stance_start_fraction: f64,
    /// m: the stroke is m·x_f, m. Range (0, 1]. Default 0.8.
    pub stroke_fraction: f64,
    /// c: vertical compression of the spiral; apex c·x_f/2 above the ground. Range (0, 2].
    /// Default 0.7.
    pub spiral_compression: f64,
}

/// How the type-2 fulcrum legs keep their feet on the ground while the shoulders turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Type2Compensation {
    /// Paper eq. 8: upper arm at β_init + ξ(|α|) below the horizontal, forearm vertical.
    PaperXi,
    /// Inverse kinematics of the foot held on its straight line (no slip by construction).
    ExactIk,
}

/// Parameters of the type-2 step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Type2Params {
    /// α_max: the fulcrum shoulders sweep ±α_max, rad. Range (0, 60°]. Default 30° (the largest
    /// angle of the paper's ξ references; gives a step close to the paper's 190–195 mm).
    pub alpha_max_rad: f64,
    /// How high the lifted legs clear the ground, m. Range (0, 0.15]. Default 0.03.
    pub swing_height_m: f64,
    /// Fulcrum compensation. Default [`Type2Compensation::PaperXi`] (SPEC).
    pub compensation: Type2Compensation,
    /// Rest after each step ("waits for the next command"), s. Range [0, 10]. Default 0.
    pub dwell_s: f64,
}

/// Validated description of a walk (plain data; check with [`GaitParams::validate`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaitParams {
    /// Which gait.
    pub gait: GaitType,
    /// β_init: the standing angle of the upper arm below the horizontal, rad. Range [10°, 80°].
    /// Default 45° (the paper's best).
    pub beta_init_rad: f64,
    /// Servo speed (profile velocity) of the fastest joint, rad/s. At most every joint servo's
    /// no-load speed. Default 45 °/s (the paper's best).
    pub servo_speed_rad_s: f64,
    /// Command period, s. Range [0.001, 1]. Default 0.025 (the paper's best).
    pub command_period_s: f64,
    /// Number of steps (type 1: half-cycles; type 2: pushes). Range 1–10 000. Default 6.
    pub steps: usize,
    /// Type-1 loop shape (ignored by type 2).
    pub type1: Type1Params,
    /// Type-2 step shape (ignored by type 1).
    pub type2: Type2Params,
}

/// One nominal foothold: where a foot is put down in an ideal walk.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Foothold {
    /// The step during which the foot lands (0 = the initial stance).
    pub step: usize,
    /// Which leg, 0–3.
    pub leg: usize,
    /// Position in the walk frame, m: origin on the ground under the body centre at the start, x
    /// along the walking direction, z up.
    pub position: Vec3,
}

/// The joint command of all 12 servos at the command period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointSchedule {
    /// Which gait produced it.
    pub gait: GaitType,
    /// Command period, s.
    pub command_period_s: f64,
    /// Servo speed the schedule was timed for, rad/s.
    pub servo_speed_rad_s: f64,
    /// Command times, s (k·period).
    pub times: Vec<f64>,
    /// Joint goals of legs 0–3 at each command.
    pub joints: Vec<[JointAngles; 4]>,
    /// Which feet are on the ground at each command (at phase boundaries both the landing and the
    /// lifting feet are).
    pub stance: Vec<[bool; 4]>,
    /// Command index at which each step starts, followed by the index of the last command
    /// (`steps + 1` entries).
    pub step_starts: Vec<usize>,
    /// Nominal footholds, in landing order.
    pub footholds: Vec<Foothold>,
    /// Walking direction in the body frame, rad (type 1: 0; type 2: leg 0's mount yaw).
    pub walk_direction_rad: f64,
    /// The step length the geometry predicts, m.
    pub nominal_step_length_m: f64,
    /// Height of the body frame (upper-arm joints) above the ground at rest, m.
    pub rest_height_m: f64,
}

/// Why gait parameters are invalid or a schedule cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GaitError {
    /// A parameter is NaN or infinite.
    #[error("gait parameter {field} is not finite: {value}")]
    NonFinite { field: &'static str, value: f64 },
    /// A parameter is outside its range.
    #[error("gait parameter {field} = {} is outside [{min}, {max}]", crate::shown::shown(.value))]
    OutOfRange { field: &'static str, value: f64, min: f64, max: f64 },
    /// The servo speed exceeds a joint servo's no-load speed.
    #[error(
        "servo speed {requested_rad_s:.4} rad/s exceeds the {joint:?} servo's no-load speed {max_rad_s:.4} rad/s"
    )]
    ServoTooFast { joint: Joint, requested_rad_s: f64, max_rad_s: f64 },
    /// A foot target of the gait is out of the leg's reach.
    #[error("leg {leg}: gait target out of reach by {distance_m:.4} m ({phase})")]
    Unreachable { leg: usize, phase: &'static str, distance_m: f64 },
    /// A foot target of the gait needs a joint beyond its limits.
    #[error("leg {leg}: joint {joint:?} at {value:.4} rad is outside [{min:.4}, {max:.4}] ({phase})")]
    JointLimit { leg: usize, phase: &'static str, joint: Joint, value: f64, min: f64, max: f64 },
    /// The robot's mount layout does not suit the gait.
    #[error("mount layout unsuitable for {gait:?}: {reason}")]
    MountLayout { gait: GaitType, reason: &'static str },
    /// The geometry itself is invalid.
    #[error("invalid robot geometry: {0}")]
    Geometry(LegError),
}

impl Default for Type1Params {
    fn default() -> Self {
        Self { stance_start_fraction: 0.9, stroke_fraction: 0.8, spiral_compression: 0.7 }
    }
}

impl Default for Type2Params {
    fn default() -> Self {
        Self {
            alpha_max_rad: 30f64.to_radians(),
            swing_height_m: 0.03,
            compensation: Type2Compensation::PaperXi,
            dwell_s: 0.0,
        }
    }
}

impl Default for GaitParams {
    fn default() -> Self {
        Self::paper_type2()
    }
}

impl GaitParams {
    /// The paper's best type-2 setting: β_init 45°, 45 °/s, 0.025 s, α_max 30°, 6 steps.
    pub fn paper_type2() -> Self {
        Self {
            gait: GaitType::Type2,
            beta_init_rad: 45f64.to_radians(),
            servo_speed_rad_s: 45f64.to_radians(),
            command_period_s: 0.025,
            steps: 6,
            type1: Type1Params::default(),
            type2: Type2Params::default(),
        }
    }

    /// A type-1 trot with the MorphoGear defaults (s 0.9, m 0.8, c 0.7), β_init 45°, 45 °/s,
    /// 0.025 s, 8 steps.
    pub fn paper_type1() -> Self {
        Self { gait: GaitType::Type1, steps: 8, ..Self::paper_type2() }
    }

    /// Check ranges, servo speed against every joint servo, and reach and joint limits along the
    /// whole gait (by building the schedule).
    pub fn validate(&self, robot: &RobotGeometry, servos: &JointServos) -> Result<(), GaitError> {
        generate_schedule(robot, servos, self).map(|_| ())
    }

    /// Check the ranges of every field and the servo speed, without the geometry-dependent reach.
    pub fn validate_ranges(&self, servos: &JointServos) -> Result<(), GaitError> {
        let deg = f64::to_radians;
        check("beta_init_rad", self.beta_init_rad, deg(10.0), deg(80.0))?;
        check("command_period_s", self.command_period_s, 0.001, 1.0)?;
        if !self.servo_speed_rad_s.is_finite() {
            return Err(GaitError::NonFinite { field: "servo_speed_rad_s", value: self.servo_speed_rad_s });
        }
        if self.servo_speed_rad_s <= 0.0 {
            return Err(GaitError::OutOfRange {
                field: "servo_speed_rad_s",
                value: self.servo_speed_rad_s,
                min: 0.0,
                max: servos.min_no_load_speed_rad_s(),
            });
        }
        for joint in Joint::ALL {
            let max = servos.get(joint).no_load_speed_rad_s;
            if self.servo_speed_rad_s > max {
                return Err(GaitError::ServoTooFast {
                    joint,
                    requested_rad_s: self.servo_speed_rad_s,
                    max_rad_s: max,
                });
            }
        }
        if self.steps == 0 || self.steps > MAX_STEPS {
            return Err(GaitError::OutOfRange {
                field: "steps",
                value: self.steps as f64,
                min: 1.0,
                max: MAX_STEPS as f64,
            });
        }
        match self.gait {
            GaitType::Type1 => {
                check("type1.stance_start_fraction", self.type1.stance_start_fraction, 1e-3, 1.0)?;
                check("type1.stroke_fraction", self.type1.stroke_fraction, 1e-3, 1.0)?;
                check("type1.spiral_compression", self.type1.spiral_compression, 1e-3, 2.0)?;
            }
            GaitType::Type2 => {
                check("type2.alpha_max_rad", self.type2.alpha_max_rad, deg(0.5), deg(60.0))?;
                check("type2.swing_height_m", self.type2.swing_height_m, 1e-3, 0.15)?;
                check("type2.dwell_s", self.type2.dwell_s, 0.0, 10.0)?;
            }
        }
        Ok(())
    }

    /// The step length the geometry predicts, m (type 1: the stroke m·s·x0; type 2:
    /// 2·ρ(α_max)·sin α_max).
    pub fn nominal_step_length_m(&self, robot: &RobotGeometry) -> f64 {
        match self.gait {
            GaitType::Type1 => type1::stroke_m(robot, self),
            GaitType::Type2 => type2::step_length_m(robot, self),
        }
    }

    /// The number of steps that covers at least `distance_m` with the nominal step length.
    pub fn steps_for_distance(&self, robot: &RobotGeometry, distance_m: f64) -> Result<usize, GaitError> {
        check("distance_m", distance_m, 1e-6, 1e4)?;
        let step = self.nominal_step_length_m(robot);
        if !step.is_finite() || step <= 0.0 {
            return Err(GaitError::OutOfRange {
                field: "nominal step length",
                value: step,
                min: 0.0,
                max: f64::MAX,
            });
        }
        let n = (distance_m / step - 1e-9).ceil().max(1.0);
        if n > MAX_STEPS as f64 {
            return Err(GaitError::OutOfRange { field: "steps", value: n, min: 1.0, max: MAX_STEPS as f64 });
        }
        Ok(n as usize)
    }

    /// The same parameters with `steps` set to cover `distance_m`.
    #[must_use = "returns a new value"]
    pub fn covering(mut self, robot: &RobotGeometry, distance_m: f64) -> Result<Self, GaitError> {
        self.steps = self.steps_for_distance(robot, distance_m)?;
        Ok(self)
    }
}

/// Horizontal shift of paper eq. 6: δ = 2(1 − cos α_sh)·l_p, m.
pub fn horizontal_shift(alpha_sh: f64, l_p: f64) -> f64 {
    2.0 * (1.0 - alpha_sh.cos()) * l_p
}

/// The compensating angle of paper eq. 8: ξ = arccos((2 cos α_sh − 1) cos β_init) − β_init, rad.
///
/// Defined for α_sh ∈ [0, 90°] and β_init ∈ (0, 90°); other inputs are an error.
pub fn xi(alpha_sh: f64, beta_init: f64) -> Result<f64, GaitError> {
    check("alpha_sh", alpha_sh, 0.0, std::f64::consts::FRAC_PI_2)?;
    check("beta_init", beta_init, 1e-9, std::f64::consts::FRAC_PI_2 - 1e-9)?;
    let arg = (2.0 * alpha_sh.cos() - 1.0) * beta_init.cos();
    Ok(arg.clamp(-1.0, 1.0).acos() - beta_init)
}

/// Build the joint schedule of `gait` for `robot` (validates everything first).
pub fn generate_schedule(
    robot: &RobotGeometry,
    servos: &JointServos,
    gait: &GaitParams,
) -> Result<JointSchedule, GaitError> {
    robot.validate().map_err(GaitError::Geometry)?;
    gait.validate_ranges(servos)?;
    match gait.gait {
        GaitType::Type1 => type1::build(robot, gait),
        GaitType::Type2 => type2::build(robot, gait),
    }
}

impl JointSchedule {
    /// Number of commands.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether the schedule has no commands (never true for a generated schedule).
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Duration from the first to the last command, s.
    pub fn duration_s(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.step_starts.len().saturating_sub(1)
    }

    /// The goals as servo position register values (ticks), `[command][leg][joint]`; an angle
    /// outside a servo's range is an error.
    pub fn goal_ticks(&self, servos: &JointServos) -> Result<Vec<[[i32; 3]; 4]>, ServoError> {
        let mut out = Vec::with_capacity(self.joints.len());
        for q in &self.joints {
            let mut t = [[0i32; 3]; 4];
            for (leg, qi) in q.iter().enumerate() {
                for joint in Joint::ALL {
                    t[leg][joint.index()] = servos.get(joint).rad_to_ticks(qi.get(joint))?;
                }
            }
            out.push(t);
        }
        Ok(out)
    }

    /// The largest joint change between consecutive commands divided by the period, rad/s.
    pub fn max_joint_speed_rad_s(&self) -> f64 {
        let mut max: f64 = 0.0;
        for w in self.joints.windows(2) {
            max = max.max(max_delta(&w[0], &w[1]));
        }
        max / self.command_period_s
    }
}

const MAX_STEPS: usize = 10_000;

fn check(field: &'static str, value: f64, min: f64, max: f64) -> Result<(), GaitError> {
    if !value.is_finite() {
        return Err(GaitError::NonFinite { field, value });
    }
    if value < min || value > max {
        return Err(GaitError::OutOfRange { field, value, min, max });
    }
    Ok(())
}

#[cfg(test)]
mod tests;
