//! The whole leader: where the four legs are mounted on the body, and the leg functions expressed
//! in the body frame (forward and inverse kinematics, static torques, the robot's centre of mass).

use nalgebra::Vector3;

use super::{JointAngles, LegError, LegGeometry, RobotGeometry, STANDARD_GRAVITY, rotate_z};
use crate::Vec3;

impl Default for RobotGeometry {
    fn default() -> Self {
        Self {
            leg: LegGeometry::default(),
            mount_yaw_rad: [
                45f64.to_radians(),
                135f64.to_radians(),
                225f64.to_radians(),
                315f64.to_radians(),
            ],
            mount_radius_m: 0.12,
            body_mass_kg: 2.5,
            gravity_m_s2: STANDARD_GRAVITY,
        }
    }
}

impl RobotGeometry {
    /// Check the leg and the body fields.
    pub fn validate(&self) -> Result<(), LegError> {
        self.leg.validate()?;
        for value in self.mount_yaw_rad {
            if !value.is_finite() {
                return Err(LegError::InvalidGeometry {
                    field: "mount_yaw_rad",
                    value,
                    reason: "must be finite",
                });
            }
        }
        for (field, value) in [
            ("mount_radius_m", self.mount_radius_m),
            ("body_mass_kg", self.body_mass_kg),
            ("gravity_m_s2", self.gravity_m_s2),
        ] {
            if !value.is_finite() || value < 0.0 {
                return Err(LegError::InvalidGeometry { field, value, reason: "must be finite and ≥ 0" });
            }
        }
        Ok(())
    }

    /// Total mass of body and four legs, kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.body_mass_kg + 4.0 * self.leg.mass_kg()
    }

    /// Position of leg `leg`'s shoulder-yaw axis in the body frame, m; a leg index outside 0–3 is
    /// [`LegError::NoSuchLeg`].
    pub fn mount_position(&self, leg: usize) -> Result<Vec3, LegError> {
        let phi = *self.mount_yaw_rad.get(leg).ok_or(LegError::NoSuchLeg(leg))?;
        Ok(Vector3::new(self.mount_radius_m * phi.cos(), self.mount_radius_m * phi.sin(), 0.0))
    }

    /// A body-frame point expressed in leg `leg`'s mount frame.
    pub fn body_to_mount(&self, leg: usize, p: &Vec3) -> Result<Vec3, LegError> {
        let phi = *self.mount_yaw_rad.get(leg).ok_or(LegError::NoSuchLeg(leg))?;
        Ok(self.body_to_mount_unchecked(phi, p))
    }

    /// A mount-frame vector of leg `leg` expressed in the body frame (rotation only, no offset).
    pub fn mount_vector_to_body(&self, leg: usize, v: &Vec3) -> Result<Vec3, LegError> {
        let phi = *self.mount_yaw_rad.get(leg).ok_or(LegError::NoSuchLeg(leg))?;
        Ok(rotate_z(phi, v))
    }

    /// Forward kinematics of leg `leg`: its contact point in the body frame, m.
    pub fn foot_position(&self, leg: usize, q: &JointAngles) -> Result<Vec3, LegError> {
        let phi = *self.mount_yaw_rad.get(leg).ok_or(LegError::NoSuchLeg(leg))?;
        Ok(self.foot_position_unchecked(phi, q))
    }

    /// Inverse kinematics of leg `leg` for a body-frame target, enforcing reach and joint limits.
    pub fn inverse(&self, leg: usize, p: &Vec3) -> Result<JointAngles, LegError> {
        let local = self.body_to_mount(leg, p)?;
        self.leg.inverse_within_limits(&local)
    }

    /// Static servo torques of leg `leg` (N·m, servo order) for a ground force given in the body
    /// frame (N), with link gravity.
    pub fn static_torques(
        &self,
        leg: usize,
        q: &JointAngles,
        ground_force: &Vec3,
    ) -> Result<[f64; 3], LegError> {
        let phi = *self.mount_yaw_rad.get(leg).ok_or(LegError::NoSuchLeg(leg))?;
        let local = rotate_z(-phi, ground_force);
        Ok(self.leg.static_torques(q, &local, self.gravity_m_s2))
    }

    /// Centre of mass of the whole robot in the body frame, m (the body's own mass at the origin).
    pub fn centre_of_mass(&self, q: &[JointAngles; 4]) -> Vec3 {
        let m_leg = self.leg.mass_kg();
        let mut acc = Vec3::zeros();
        for (leg, qi) in q.iter().enumerate() {
            let phi = self.mount_yaw_rad[leg];
            let mount = Vector3::new(self.mount_radius_m * phi.cos(), self.mount_radius_m * phi.sin(), 0.0);
            acc += m_leg * (mount + rotate_z(phi, &self.leg.centre_of_mass(qi)));
        }
        let total = self.total_mass_kg();
        if total > 0.0 { acc / total } else { Vec3::zeros() }
    }

    pub(crate) fn body_to_mount_unchecked(&self, phi: f64, p: &Vec3) -> Vec3 {
        let mount = Vector3::new(self.mount_radius_m * phi.cos(), self.mount_radius_m * phi.sin(), 0.0);
        rotate_z(-phi, &(p - mount))
    }

    pub(crate) fn foot_position_unchecked(&self, phi: f64, q: &JointAngles) -> Vec3 {
        let mount = Vector3::new(self.mount_radius_m * phi.cos(), self.mount_radius_m * phi.sin(), 0.0);
        mount + rotate_z(phi, &self.leg.forward(q))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standing_on_four_legs_loads_the_upper_arm_by_weight_times_lever() {
        let robot = RobotGeometry::default();
        let b = 45f64.to_radians();
        let q = robot.leg.standing_pose(b);
        let weight = robot.total_mass_kg() * robot.gravity_m_s2 / 4.0;
        let tau = robot.static_torques(0, &q, &Vector3::new(0.0, 0.0, weight)).unwrap();
        // Forearm vertical: the elbow carries only the forearm's own weight, which is vertical too.
        assert!(tau[2].abs() < 1e-9);
        let lever = robot.leg.upper_arm_m * b.cos();
        let link = robot.gravity_m_s2
            * (robot.leg.upper_arm_mass_kg * 0.5 * lever + robot.leg.forearm_mass_kg * lever);
        assert!((tau[1] - (link - weight * lever)).abs() < 1e-9);
        assert!(tau[0].abs() < 1e-12);
    }

    #[test]
    fn body_frame_round_trip() {
        let robot = RobotGeometry::default();
        let q = JointAngles::new(-0.2, -0.6, -1.1);
        for leg in 0..4 {
            let p = robot.foot_position(leg, &q).unwrap();
            let back = robot.inverse(leg, &p).unwrap();
            assert!((back.alpha - q.alpha).abs() < 1e-9);
            assert!((back.beta - q.beta).abs() < 1e-9);
            assert!((back.gamma - q.gamma).abs() < 1e-9);
        }
        assert!(matches!(robot.foot_position(4, &q), Err(LegError::NoSuchLeg(4))));
    }
}
