//! Geometry of the leader's four 3-DoF legs (SPEC §1): forward and inverse kinematics, the Jacobian,
//! static joint torques, joint limits, and the standing height and stance extent of paper eqs. 1–2.
//!
//! # Frames and sign conventions
//!
//! * **Body frame**: origin at the body centre, at the height of the shoulder and upper-arm joints;
//!   x forward, y left, z up.
//! * **Mount frame** of leg i: origin on the shoulder-yaw axis at `mount_radius_m` from the centre,
//!   rotated by the mount yaw φ_i, so x points radially outward and z up.
//! * `alpha` is the shoulder yaw about the vertical axis (0 = radially outward, positive
//!   counter-clockwise seen from above). `beta` is the upper-arm pitch **above** the horizontal and
//!   `gamma` the forearm pitch relative to the upper arm, both in the planar convention of paper eq. 3
//!   (y up), `gamma ≤ 0` on the IK branch the paper uses.
//! * The paper's standing angle β_init of eqs. 1–2 is an angle of the upper arm **below** the
//!   horizontal (that is what makes H = sin β_init·l_UA + l_FA), so the standing pose with the forearm
//!   vertical is `beta = −β_init`, `gamma = β_init − π/2` (see [`LegGeometry::standing_pose`]).
//!
//! ## References
//!
//! * SwarmGear paper, §III-C, eqs. 1–3 (`shared/paper/swarmgear.tex`); SPEC §1 and its **Resolved**
//!   sign of eq. 3.
//! * J. J. Craig, *Introduction to Robotics: Mechanics and Control*, 3rd ed., ch. 4 (planar two-link
//!   inverse kinematics) and ch. 5 (static forces, τ = Jᵀ F).

mod robot;
mod statics;

pub use statics::LegState;

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::Vec3;

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// The three joints of one leg.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Joint {
    /// Shoulder yaw α (vertical axis).
    Alpha,
    /// Upper-arm pitch β.
    Beta,
    /// Forearm pitch γ.
    Gamma,
}

/// One leg's joint angles, rad (conventions in the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct JointAngles {
    /// Shoulder yaw, rad (0 = radially outward).
    pub alpha: f64,
    /// Upper-arm pitch above the horizontal, rad.
    pub beta: f64,
    /// Forearm pitch relative to the upper arm, rad (≤ 0 on the paper's branch).
    pub gamma: f64,
}

/// A closed interval of joint angles, rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AngleRange {
    /// Lower bound, rad.
    pub min: f64,
    /// Upper bound, rad.
    pub max: f64,
}

/// Joint limits of one leg.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// Shoulder yaw. Default ±60°: neighbouring legs are 90° apart.
    pub alpha: AngleRange,
    /// Upper-arm pitch. Default −100° … +100°.
    pub beta: AngleRange,
    /// Forearm pitch. Default −160° … 0° (0 = straight leg; the paper's branch has γ ≤ 0).
    pub gamma: AngleRange,
}

/// The links and masses of one leg (paper Table 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LegGeometry {
    /// Shoulder link l_SH from the yaw axis to the upper-arm joint, m. Default 0.093.
    pub shoulder_m: f64,
    /// Upper arm l_UA, m. Default 0.154.
    pub upper_arm_m: f64,
    /// Forearm l_FA, m. Default 0.206.
    pub forearm_m: f64,
    /// Wrist / passive footrest l_W, m. Default 0.044. Documented only: the paper's equations ignore
    /// it, and so do the kinematics unless `foot_offset_m` is set.
    pub wrist_m: f64,
    /// Extension of the forearm to the ground contact point, along the forearm, m. Default 0.
    pub foot_offset_m: f64,
    /// Mass lumped at the middle of the shoulder link (MX-28 yaw servo, MX-106 housing), kg.
    /// Default 0.20.
    pub shoulder_mass_kg: f64,
    /// Mass at the middle of the upper arm (with the MX-64 elbow servo), kg. Default 0.24.
    pub upper_arm_mass_kg: f64,
    /// Mass at the middle of the forearm (forearm, torque sensor, footrest), kg. Default 0.14.
    /// The three defaults add up to the paper's 0.58 kg per leg; the split is an assumption.
    pub forearm_mass_kg: f64,
    /// Joint limits.
    pub limits: JointLimits,
}

/// The whole leader: four identical legs on a body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotGeometry {
    /// The leg (all four are identical).
    pub leg: LegGeometry,
    /// Mount yaw φ_i of legs 0–3, rad. Default 45°, 135°, 225°, 315° (between the rotor arms).
    /// Legs i and i+2 are opposite each other (the diagonal pairs of the gaits).
    pub mount_yaw_rad: [f64; 4],
    /// Distance of each shoulder-yaw axis from the body centre, m. Default 0.12 (not in the paper:
    /// a 3 mm carbon base disk of about 0.25 m diameter carrying the legs at its rim).
    pub mount_radius_m: f64,
    /// Body mass without the legs, kg. Default 2.5 (not in the paper: frame, four MN4010 motors with
    /// ESCs, the 8000 mAh 6S battery of about 1 kg, Raspberry Pi 4 and STM32). With four 0.58 kg
    /// legs the robot weighs 4.82 kg, within the four rotors' 8.8 kg maximum load.
    pub body_mass_kg: f64,
    /// Gravity, m/s². Default 9.80665.
    pub gravity_m_s2: f64,
}

/// Why a kinematic or geometric computation failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LegError {
    /// An input was NaN or infinite.
    #[error("{what} is not finite: {value}")]
    NonFinite { what: &'static str, value: f64 },
    /// The target is outside the leg's annular workspace; `distance_m` is how far outside (m).
    #[error(
        "target out of reach by {distance_m:.4} m (planar distance {planar_distance_m:.4} m, reach {min_reach_m:.4}–{max_reach_m:.4} m)"
    )]
    Unreachable { distance_m: f64, planar_distance_m: f64, min_reach_m: f64, max_reach_m: f64 },
    /// A joint angle is outside its limits.
    #[error("joint {joint:?} at {value:.4} rad is outside its limits [{min:.4}, {max:.4}]")]
    JointLimit { joint: Joint, value: f64, min: f64, max: f64 },
    /// A geometry field is invalid.
    #[error("invalid geometry: {field} = {} ({reason})", crate::shown::shown(.value))]
    InvalidGeometry { field: &'static str, value: f64, reason: &'static str },
    /// A leg index is not 0–3.
    #[error("leg index {0} is not in 0..4")]
    NoSuchLeg(usize),
}

impl Joint {
    /// All joints in servo order (α, β, γ).
    pub const ALL: [Joint; 3] = [Joint::Alpha, Joint::Beta, Joint::Gamma];

    /// Index 0, 1, 2 in servo order.
    pub fn index(self) -> usize {
        match self {
            Joint::Alpha => 0,
            Joint::Beta => 1,
            Joint::Gamma => 2,
        }
    }

    /// Short name: `"shoulder"`, `"upper_arm"`, `"forearm"`.
    pub fn name(self) -> &'static str {
        match self {
            Joint::Alpha => "shoulder",
            Joint::Beta => "upper_arm",
            Joint::Gamma => "forearm",
        }
    }
}

impl JointAngles {
    /// Angles from their components, rad.
    pub fn new(alpha: f64, beta: f64, gamma: f64) -> Self {
        Self { alpha, beta, gamma }
    }

    /// As an array in servo order (α, β, γ).
    pub fn to_array(self) -> [f64; 3] {
        [self.alpha, self.beta, self.gamma]
    }

    /// From an array in servo order (α, β, γ).
    pub fn from_array(a: [f64; 3]) -> Self {
        Self { alpha: a[0], beta: a[1], gamma: a[2] }
    }

    /// The angle of one joint.
    pub fn get(self, joint: Joint) -> f64 {
        self.to_array()[joint.index()]
    }

    /// Whether every angle is finite.
    pub fn is_finite(self) -> bool {
        self.alpha.is_finite() && self.beta.is_finite() && self.gamma.is_finite()
    }
}

impl AngleRange {
    /// A range from its bounds, rad.
    pub fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// Whether `value` lies in the closed interval.
    pub fn contains(self, value: f64) -> bool {
        value >= self.min && value <= self.max
    }
}

impl Default for JointLimits {
    fn default() -> Self {
        Self {
            alpha: AngleRange::new(-60f64.to_radians(), 60f64.to_radians()),
            beta: AngleRange::new(-100f64.to_radians(), 100f64.to_radians()),
            gamma: AngleRange::new(-160f64.to_radians(), 0.0),
        }
    }
}

impl JointLimits {
    /// The range of one joint.
    pub fn get(&self, joint: Joint) -> AngleRange {
        match joint {
            Joint::Alpha => self.alpha,
            Joint::Beta => self.beta,
            Joint::Gamma => self.gamma,
        }
    }

    /// `Ok` if every angle is inside its range, else the first joint that is not.
    pub fn check(&self, q: &JointAngles) -> Result<(), LegError> {
        for joint in Joint::ALL {
            let value = q.get(joint);
            if !value.is_finite() {
                return Err(LegError::NonFinite { what: "joint angle", value });
            }
            let r = self.get(joint);
            if !r.contains(value) {
                return Err(LegError::JointLimit { joint, value, min: r.min, max: r.max });
            }
        }
        Ok(())
    }
}

impl Default for LegGeometry {
    fn default() -> Self {
        Self {
            shoulder_m: 0.093,
            upper_arm_m: 0.154,
            forearm_m: 0.206,
            wrist_m: 0.044,
            foot_offset_m: 0.0,
            shoulder_mass_kg: 0.20,
            upper_arm_mass_kg: 0.24,
            forearm_mass_kg: 0.14,
            limits: JointLimits::default(),
        }
    }
}

impl LegGeometry {
    /// Check every field: lengths positive (foot offset ≥ 0), masses ≥ 0, limits ordered and finite.
    pub fn validate(&self) -> Result<(), LegError> {
        let positive = [
            ("shoulder_m", self.shoulder_m),
            ("upper_arm_m", self.upper_arm_m),
            ("forearm_m", self.forearm_m),
        ];
        for (field, value) in positive {
            if !value.is_finite() || value <= 0.0 {
                return Err(LegError::InvalidGeometry { field, value, reason: "must be finite and > 0" });
            }
        }
        let non_negative = [
            ("wrist_m", self.wrist_m),
            ("foot_offset_m", self.foot_offset_m),
            ("shoulder_mass_kg", self.shoulder_mass_kg),
            ("upper_arm_mass_kg", self.upper_arm_mass_kg),
            ("forearm_mass_kg", self.forearm_mass_kg),
        ];
        for (field, value) in non_negative {
            if !value.is_finite() || value < 0.0 {
                return Err(LegError::InvalidGeometry { field, value, reason: "must be finite and ≥ 0" });
            }
        }
        for (field, r) in [
            ("limits.alpha", self.limits.alpha),
            ("limits.beta", self.limits.beta),
            ("limits.gamma", self.limits.gamma),
        ] {
            if !r.min.is_finite() || !r.max.is_finite() || r.min >= r.max {
                return Err(LegError::InvalidGeometry {
                    field,
                    value: r.min,
                    reason: "need finite min < max",
                });
            }
        }
        Ok(())
    }

    /// Effective forearm length to the contact point, m (`forearm_m + foot_offset_m`).
    pub fn contact_forearm_m(&self) -> f64 {
        self.forearm_m + self.foot_offset_m
    }

    /// Total leg mass, kg.
    pub fn mass_kg(&self) -> f64 {
        self.shoulder_mass_kg + self.upper_arm_mass_kg + self.forearm_mass_kg
    }

    /// Robot height H = sin(β_init)·l_UA + l_FA of paper eq. 1: the height of the upper-arm joint
    /// above the ground with the forearm vertical, m.
    pub fn height(&self, beta_init: f64) -> f64 {
        beta_init.sin() * self.upper_arm_m + self.contact_forearm_m()
    }

    /// Stance extent x0 = sqrt((l_UA + l_FA)² − H²) of paper eq. 2: the horizontal reach of the
    /// straightened leg at height H, m.
    pub fn stance_extent(&self, beta_init: f64) -> f64 {
        let reach = self.upper_arm_m + self.contact_forearm_m();
        let h = self.height(beta_init);
        (reach * reach - h * h).max(0.0).sqrt()
    }

    /// The standing pose of eqs. 1–2: shoulder outward, upper arm β_init below the horizontal,
    /// forearm vertical.
    pub fn standing_pose(&self, beta_init: f64) -> JointAngles {
        JointAngles { alpha: 0.0, beta: -beta_init, gamma: beta_init - FRAC_PI_2 }
    }

    /// Planar forward kinematics in the leg's vertical plane: the contact point relative to the
    /// upper-arm joint, (x outward, y up), m.
    pub fn planar_forward(&self, beta: f64, gamma: f64) -> (f64, f64) {
        let l1 = self.upper_arm_m;
        let l2 = self.contact_forearm_m();
        let (s1, c1) = beta.sin_cos();
        let (s12, c12) = (beta + gamma).sin_cos();
        (l1 * c1 + l2 * c12, l1 * s1 + l2 * s12)
    }

    /// Planar inverse kinematics, paper eq. 3 with SPEC's resolved sign: returns (β, γ) with γ ≤ 0.
    ///
    /// A target outside the annulus |l_UA − l_FA| ≤ r ≤ l_UA + l_FA is
    /// [`LegError::Unreachable`] with the distance to the annulus.
    pub fn planar_inverse(&self, x: f64, y: f64) -> Result<(f64, f64), LegError> {
        for (what, value) in [("planar target x", x), ("planar target y", y)] {
            if !value.is_finite() {
                return Err(LegError::NonFinite { what, value });
            }
        }
        let l1 = self.upper_arm_m;
        let l2 = self.contact_forearm_m();
        let r = x.hypot(y);
        let max_reach = l1 + l2;
        let min_reach = (l1 - l2).abs();
        let distance_m = if r > max_reach {
            r - max_reach
        } else if r < min_reach {
            min_reach - r
        } else {
            0.0
        };
        if distance_m > 0.0 {
            return Err(LegError::Unreachable {
                distance_m,
                planar_distance_m: r,
                min_reach_m: min_reach,
                max_reach_m: max_reach,
            });
        }
        // Inside the annulus the cosine is within [−1, 1] up to rounding; clamp only the rounding.
        let cos_g = ((x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
        let s = (1.0 - cos_g * cos_g).sqrt();
        let gamma = -cos_g.acos();
        let beta = y.atan2(x) + (l2 * s).atan2(l1 + l2 * cos_g);
        Ok((wrap_angle(beta), gamma))
    }

    /// Forward kinematics: the contact point in the leg's mount frame, m.
    pub fn forward(&self, q: &JointAngles) -> Vec3 {
        let (u, v) = self.planar_forward(q.beta, q.gamma);
        let rho = self.shoulder_m + u;
        let (sa, ca) = q.alpha.sin_cos();
        Vector3::new(rho * ca, rho * sa, v)
    }

    /// 3-D inverse kinematics in the mount frame: α from the horizontal direction of the target,
    /// then the planar IK on (radial distance − l_SH, z). Reach only; see [`JointLimits::check`].
    pub fn inverse(&self, p: &Vec3) -> Result<JointAngles, LegError> {
        for value in [p.x, p.y, p.z] {
            if !value.is_finite() {
                return Err(LegError::NonFinite { what: "foot target", value });
            }
        }
        let alpha = p.y.atan2(p.x);
        let rho = p.x.hypot(p.y);
        let (beta, gamma) = self.planar_inverse(rho - self.shoulder_m, p.z)?;
        Ok(JointAngles { alpha, beta, gamma })
    }

    /// Inverse kinematics that also enforces the joint limits.
    pub fn inverse_within_limits(&self, p: &Vec3) -> Result<JointAngles, LegError> {
        let q = self.inverse(p)?;
        self.limits.check(&q)?;
        Ok(q)
    }
}

/// Rotate a vector about the vertical axis by `angle` rad.
pub(crate) fn rotate_z(angle: f64, v: &Vec3) -> Vec3 {
    let (s, c) = angle.sin_cos();
    Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

/// Wrap an angle to (−π, π].
pub(crate) fn wrap_angle(a: f64) -> f64 {
    let mut w = a % (2.0 * PI);
    if w > PI {
        w -= 2.0 * PI;
    } else if w <= -PI {
        w += 2.0 * PI;
    }
    w
}

#[cfg(test)]
mod tests;
