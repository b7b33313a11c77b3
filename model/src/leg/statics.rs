//! The leg's differential kinematics and statics: the Jacobian, the static joint torques of
//! τ = ∂V/∂q − Jᵀ F, the centre of mass and the walker's one-pass [`LegState`] (split out of
//! `leg.rs`, which keeps the geometry, the limits and the position kinematics).

use nalgebra::{Matrix3, Vector3};

use super::{JointAngles, LegGeometry};
use crate::Vec3;

/// Everything the statics need about one leg in one pose, from a single evaluation of its
/// trigonometry (mount frame). Built by [`LegGeometry::state`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegState {
    /// Contact point, m.
    pub foot: Vec3,
    /// ∂foot/∂(α, β, γ).
    pub jacobian: Matrix3<f64>,
    /// Centre of mass of the leg's links, m.
    pub com: Vec3,
    /// ∂(link potential energy)/∂q per unit gravity, kg·m (multiply by g for N·m).
    pub gravity_torque_per_g: [f64; 3],
}

impl LegGeometry {
    /// Jacobian ∂p/∂q of the contact point (mount frame) with respect to (α, β, γ); columns in servo
    /// order.
    pub fn jacobian(&self, q: &JointAngles) -> Matrix3<f64> {
        let l2 = self.contact_forearm_m();
        let (u, v) = self.planar_forward(q.beta, q.gamma);
        let rho = self.shoulder_m + u;
        let (sa, ca) = q.alpha.sin_cos();
        let (s12, c12) = (q.beta + q.gamma).sin_cos();
        Matrix3::new(-rho * sa, -v * ca, -l2 * s12 * ca, rho * ca, -v * sa, -l2 * s12 * sa, 0.0, u, l2 * c12)
    }

    /// Static torques the three servos must apply (N·m, servo order) to hold the leg still while
    /// the ground pushes the contact point with `ground_force` (mount frame, N), including the
    /// weight of the links under gravity `g` (m/s²).
    ///
    /// Equilibrium of virtual work: τ = ∂V/∂q − Jᵀ F with V the links' potential energy.
    pub fn static_torques(&self, q: &JointAngles, ground_force: &Vec3, g: f64) -> [f64; 3] {
        let jt_f = self.jacobian(q).transpose() * ground_force;
        let l1 = self.upper_arm_m;
        let l2 = self.forearm_m;
        let c1 = q.beta.cos();
        let c12 = (q.beta + q.gamma).cos();
        // Link centres at mid-length; the shoulder link is horizontal, so its weight loads no joint.
        let dv_dbeta =
            g * (self.upper_arm_mass_kg * 0.5 * l1 * c1 + self.forearm_mass_kg * (l1 * c1 + 0.5 * l2 * c12));
        let dv_dgamma = g * self.forearm_mass_kg * 0.5 * l2 * c12;
        [-jt_f.x, dv_dbeta - jt_f.y, dv_dgamma - jt_f.z]
    }

    /// Foot, Jacobian, centre of mass and link gravity torques of one pose, sharing one evaluation
    /// of the joint trigonometry (the walker's inner loop).
    pub fn state(&self, q: &JointAngles) -> LegState {
        let (sa, ca) = q.alpha.sin_cos();
        let (s1, c1) = q.beta.sin_cos();
        let (s12, c12) = (q.beta + q.gamma).sin_cos();
        let l1 = self.upper_arm_m;
        let l2 = self.contact_forearm_m();
        let lf = self.forearm_m;
        let sh = self.shoulder_m;
        let u = l1 * c1 + l2 * c12;
        let v = l1 * s1 + l2 * s12;
        let rho = sh + u;
        let jacobian = Matrix3::new(
            -rho * sa,
            -v * ca,
            -l2 * s12 * ca,
            rho * ca,
            -v * sa,
            -l2 * s12 * sa,
            0.0,
            u,
            l2 * c12,
        );
        let (mu, mf) = (self.upper_arm_mass_kg, self.forearm_mass_kg);
        let m = self.mass_kg();
        let com = if m > 0.0 {
            let r = (self.shoulder_mass_kg * 0.5 * sh
                + mu * (sh + 0.5 * l1 * c1)
                + mf * (sh + l1 * c1 + 0.5 * lf * c12))
                / m;
            let z = (mu * 0.5 * l1 * s1 + mf * (l1 * s1 + 0.5 * lf * s12)) / m;
            Vector3::new(r * ca, r * sa, z)
        } else {
            Vec3::zeros()
        };
        LegState {
            foot: Vector3::new(rho * ca, rho * sa, v),
            jacobian,
            com,
            gravity_torque_per_g: [
                0.0,
                mu * 0.5 * l1 * c1 + mf * (l1 * c1 + 0.5 * lf * c12),
                mf * 0.5 * lf * c12,
            ],
        }
    }

    /// Centre of mass of the leg in its mount frame, m (each link's mass at its mid-length).
    pub fn centre_of_mass(&self, q: &JointAngles) -> Vec3 {
        let m = self.mass_kg();
        if m <= 0.0 {
            return Vec3::zeros();
        }
        let (sa, ca) = q.alpha.sin_cos();
        let l1 = self.upper_arm_m;
        let l2 = self.forearm_m;
        let (s1, c1) = q.beta.sin_cos();
        let (s12, c12) = (q.beta + q.gamma).sin_cos();
        let sh = self.shoulder_m;
        // (radial, vertical) of each link centre in the leg plane.
        let parts = [
            (self.shoulder_mass_kg, 0.5 * sh, 0.0),
            (self.upper_arm_mass_kg, sh + 0.5 * l1 * c1, 0.5 * l1 * s1),
            (self.forearm_mass_kg, sh + l1 * c1 + 0.5 * l2 * c12, l1 * s1 + 0.5 * l2 * s12),
        ];
        let (mut rho, mut z) = (0.0, 0.0);
        for (mass, r, h) in parts {
            rho += mass * r;
            z += mass * h;
        }
        Vector3::new(rho / m * ca, rho / m * sa, z / m)
    }
}
