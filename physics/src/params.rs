//! The physical parameters of the rigid-body walker that the kinematic model does not have:
//! foot–floor contact, the Dynamixel position loop, rotor inertia, the body's shape, the time step.
//! Every default is written down with its source; none is fitted to the paper's walks.

use serde::{Deserialize, Serialize};
use swarmgear_model::servo::{ServoModel, ServoSpec};

use crate::PhysicsError;

/// Position-loop gain of a Dynamixel in position mode, as a fraction of full PWM per radian of
/// position error.
///
/// MX series (Protocol 2.0): the control table's Position P Gain (address 84) defaults to 800 and
/// the firmware uses K_PP = gain / 128 on the error in ticks, against a PWM limit of 885
/// (ROBOTIS e-manual, MX-28/64/106 (2.0) control tables): 800/128 · 4096/(2π) / 885 = 4.60 per rad.
/// AX-12A (Protocol 1.0) has a compliance slope instead (default 32 ticks of 0.29°): full output is
/// reached over 32 ticks, 1/(32 · 300°/1024) = 6.11 per rad.
pub fn default_position_gain_per_rad(model: ServoModel) -> f64 {
    match model {
        ServoModel::Mx106 | ServoModel::Mx64 | ServoModel::Mx28 => {
            800.0 / 128.0 * 4096.0 / std::f64::consts::TAU / 885.0
        }
        ServoModel::Ax12 => 1.0 / (32.0 * 300f64.to_radians() / 1024.0),
    }
}

/// Reflected rotor inertia (armature) J_rotor·N² at the joint output, kg·m².
///
/// Gear ratios from the ROBOTIS e-manual (MX-106 225:1, MX-64 200:1, MX-28 193:1, AX-12A 254:1).
/// Rotor inertia: **assumption** 8.7e-8 kg·m² for all of them, the rotor of the Maxon coreless motor
/// class these servos use (Maxon RE-max 17 datasheet: 0.868 g·cm²); ROBOTIS publishes no rotor data.
pub fn default_armature_kg_m2(model: ServoModel) -> f64 {
    const ROTOR: f64 = 8.68e-8;
    let ratio: f64 = match model {
        ServoModel::Mx106 => 225.0,
        ServoModel::Mx64 => 200.0,
        ServoModel::Mx28 => 193.0,
        ServoModel::Ax12 => 254.0,
    };
    ROTOR * ratio * ratio
}

/// The drive of one joint as the physics walker applies it (derived from a [`ServoSpec`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointDrive {
    /// Position stiffness, N·m/rad: stall torque × position gain (full PWM is stall torque).
    pub stiffness_nm_rad: f64,
    /// Back-EMF damping, N·m·s/rad: the DC motor's torque–speed line, stall torque / no-load
    /// speed (the torque falls to zero at the no-load speed).
    pub damping_nm_s_rad: f64,
    /// Torque limit, N·m: the stall torque.
    pub max_torque_nm: f64,
    /// Reflected rotor inertia, kg·m².
    pub armature_kg_m2: f64,
}

impl JointDrive {
    /// The drive of a servo under `params`.
    pub fn of(spec: &ServoSpec, params: &PhysicsParams) -> Self {
        Self {
            stiffness_nm_rad: spec.stall_torque_nm
                * default_position_gain_per_rad(spec.model)
                * params.position_gain_scale,
            damping_nm_s_rad: spec.stall_torque_nm / spec.no_load_speed_rad_s,
            max_torque_nm: spec.stall_torque_nm,
            armature_kg_m2: if params.armature { default_armature_kg_m2(spec.model) } else { 0.0 },
        }
    }

    /// The torque this drive produces with position error `error_rad` (goal − position) at joint
    /// speed `speed_rad_s`: proportional, back-EMF damped, limited at the stall torque. (The
    /// physics step applies this law implicitly in the new velocity, `solver`'s drive rows.)
    pub fn torque_nm(&self, error_rad: f64, speed_rad_s: f64) -> f64 {
        (self.stiffness_nm_rad * error_rad - self.damping_nm_s_rad * speed_rad_s)
            .clamp(-self.max_torque_nm, self.max_torque_nm)
    }
}

/// Everything the physics walker needs besides the kinematic [`swarmgear_model::walker::WalkerConfig`]
/// (plain data; [`Self::validate`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhysicsParams {
    /// Coulomb friction coefficient foot–floor. Default 0.6: rubber on a smooth hard floor (dry
    /// rubber on concrete 0.6–0.85, Engineering ToolBox "Friction and Friction Coefficients"; the
    /// low end for sealed lab floors and vinyl). 0 is a frictionless floor.
    pub friction: f64,
    /// Coefficient of restitution foot–floor. Default 0.2 (solid rubber pads on a hard floor at
    /// landing speeds below 0.1 m/s bounce little).
    pub restitution: f64,
    /// Radius of the spherical foot pad, m. Default 0.01 (the footrest's rubber cap). The contact
    /// point is the pad's bottom, so the body stands this much higher than the kinematic model.
    pub foot_radius_m: f64,
    /// Half extents of the body box (x, y, z), m. Default 0.10 × 0.10 × 0.04 (a frame that fits
    /// inside the 0.12 m mount radius); only its inertia and the belly's collision use it.
    pub body_half_extents_m: [f64; 3],
    /// Largest physics time step, s; the step is the command period divided into whole sub-steps
    /// no longer than this. Default 0.0005: the 1 m type-2 walk's metrics at 0.5 ms are within
    /// 2 % of those at 0.25 ms, while 1 and 2 ms move the mean crosstrack by 10–20 %
    /// (`examples/convergence.rs`).
    pub max_dt_s: f64,
    /// Largest number of projected Gauss–Seidel sweeps per step (the solver stops earlier once
    /// no impulse changes by more than 1e-9 N·s; the 1 m walk averages ~15). Default 50: 100
    /// gives the same walk, 20 cuts some steps short.
    pub solver_iterations: usize,
    /// Multiplier on the control table's default position gain (1 = the default). Default 1.
    pub position_gain_scale: f64,
    /// Include the servos' reflected rotor inertia. Default true.
    pub armature: bool,
    /// Time the robot stands on the first command before the walk starts (its landing and
    /// sag are not part of the walk), s. Default 1.0.
    pub settle_s: f64,
    /// Body tilt beyond which the robot has tipped over, rad. Default 0.6 (34°).
    pub tip_tilt_rad: f64,
}

impl Default for PhysicsParams {
    fn default() -> Self {
        Self {
            friction: 0.6,
            restitution: 0.2,
            foot_radius_m: 0.01,
            body_half_extents_m: [0.10, 0.10, 0.04],
            max_dt_s: 0.0005,
            solver_iterations: 50,
            position_gain_scale: 1.0,
            armature: true,
            settle_s: 1.0,
            tip_tilt_rad: 0.6,
        }
    }
}

impl PhysicsParams {
    /// Check every field; a bad one is [`PhysicsError::Config`].
    pub fn validate(&self) -> Result<(), PhysicsError> {
        let ranges: [(&'static str, f64, f64, f64); 9] = [
            ("friction", self.friction, 0.0, 5.0),
            ("restitution", self.restitution, 0.0, 1.0),
            ("foot_radius_m", self.foot_radius_m, 1e-4, 0.05),
            ("body_half_extents_m[0]", self.body_half_extents_m[0], 1e-3, 1.0),
            ("body_half_extents_m[1]", self.body_half_extents_m[1], 1e-3, 1.0),
            ("body_half_extents_m[2]", self.body_half_extents_m[2], 1e-3, 1.0),
            ("max_dt_s", self.max_dt_s, 1e-5, 0.01),
            ("position_gain_scale", self.position_gain_scale, 1e-3, 100.0),
            ("settle_s", self.settle_s, 0.0, 60.0),
        ];
        for (field, value, min, max) in ranges {
            if !value.is_finite() || value < min || value > max {
                return Err(PhysicsError::Config { field, value });
            }
        }
        if !self.tip_tilt_rad.is_finite() || self.tip_tilt_rad <= 0.0 || self.tip_tilt_rad > 1.5 {
            return Err(PhysicsError::Config { field: "tip_tilt_rad", value: self.tip_tilt_rad });
        }
        if self.solver_iterations == 0 || self.solver_iterations > 1000 {
            return Err(PhysicsError::Config {
                field: "solver_iterations",
                value: self.solver_iterations as f64,
            });
        }
        Ok(())
    }

    /// The same parameters on a frictionless floor.
    #[must_use]
    pub fn frictionless(mut self) -> Self {
        self.friction = 0.0;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mx_gain_is_the_control_table_default() {
        // 800/128 per tick of 2π/4096 rad, over the PWM limit 885.
        let k = default_position_gain_per_rad(ServoModel::Mx106);
        assert!((k - 6.25 * 651.8986 / 885.0).abs() < 1e-3, "{k}");
    }

    #[test]
    fn drive_torque_falls_to_zero_at_no_load_speed() {
        let spec = ServoSpec::mx106();
        let d = JointDrive::of(&spec, &PhysicsParams::default());
        // Saturated PWM (error large) minus back-EMF at the no-load speed: the clamp holds stall,
        // and at exactly stall-equivalent error the torque vanishes at the no-load speed.
        let e = spec.stall_torque_nm / d.stiffness_nm_rad;
        assert!(d.torque_nm(e, spec.no_load_speed_rad_s).abs() < 1e-9);
        assert_eq!(d.torque_nm(10.0, 0.0), spec.stall_torque_nm);
    }

    #[test]
    fn bad_values_are_refused() {
        let p = PhysicsParams { friction: -0.1, ..PhysicsParams::default() };
        assert!(matches!(p.validate(), Err(PhysicsError::Config { field: "friction", .. })));
        let p = PhysicsParams { max_dt_s: f64::NAN, ..PhysicsParams::default() };
        assert!(p.validate().is_err());
        assert!(PhysicsParams::default().validate().is_ok());
    }
}
