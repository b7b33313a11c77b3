//! The artificial-potential-field (APF) follower controller (SPEC §3), the paper's comparison
//! baseline: attraction to the anchor plus repulsion from agents closer than d_0, saturated, turned
//! into a position setpoint for the drone's inner loop.
//!
//! Velocity command v_i = sat(k_att·(a_i − x_i) + Σ_j k_rep (1/d_ij − 1/d_0) / d_ij² · n_ij, v_max)
//! over agents j (other followers and the leader) with d_ij < d_0, n_ij the unit vector from j to i.
//! The drone tracks positions, not velocities, so the command becomes the setpoint
//! x_i^cmd = x_i + T_lead·v_i with T_lead = 2ζ_d/ω_d: substituted into the drone model of SPEC §4 it
//! gives ẍ = 2ζ_d ω_d (v_i − ẋ), a first-order velocity tracker whose steady speed is v_i.
//!
//! ## References
//! - Khatib, "Real-time obstacle avoidance for manipulators and mobile robots", 1986 (the repulsive
//!   potential (1/d − 1/d_0)²).
//! - SPEC §3 "Alternative for comparison"; paper §IV-A (APF slower and less accurate).

use crate::Vec3;
use crate::drone::DroneParams;

/// APF gains (plain data). The paper gives none; defaults are a plausible hand-picked set, not fitted.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ApfParams {
    /// Attraction gain k_att, 1/s (> 0). Default 1.0.
    pub k_att: f64,
    /// Repulsion gain k_rep, m³/s (≥ 0). Default 0.02.
    pub k_rep: f64,
    /// Repulsion range d_0, m (> 0). Default 0.5.
    pub d0: f64,
    /// Saturation of the velocity command, m/s (> 0). Default 0.5.
    pub v_max: f64,
}

/// Invalid APF input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ApfError {
    /// A gain is NaN, infinite or out of range.
    #[error("APF parameter {name} = {} is invalid ({requirement})", crate::shown::shown(.value))]
    InvalidParameter { name: &'static str, value: f64, requirement: &'static str },
    /// Slices of different lengths.
    #[error("{what} has {got} entries for {followers} followers")]
    SizeMismatch { what: &'static str, got: usize, followers: usize },
}

/// The APF controller with its velocity-to-setpoint lead time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApfController {
    params: ApfParams,
    lead_time: f64,
}

impl Default for ApfParams {
    fn default() -> Self {
        Self { k_att: 1.0, k_rep: 0.02, d0: 0.5, v_max: 0.5 }
    }
}

impl ApfParams {
    /// Check every field's range.
    pub fn validate(&self) -> Result<(), ApfError> {
        let check = |name: &'static str, value: f64, strict: bool| {
            let ok = value.is_finite() && if strict { value > 0.0 } else { value >= 0.0 };
            if ok {
                Ok(())
            } else {
                let requirement = if strict { "finite and > 0" } else { "finite and >= 0" };
                Err(ApfError::InvalidParameter { name, value, requirement })
            }
        };
        check("k_att", self.k_att, true)?;
        check("k_rep", self.k_rep, false)?;
        check("d0", self.d0, true)?;
        check("v_max", self.v_max, true)
    }

    /// Velocity command of follower `i` given every follower's position and the leader's.
    /// Coincident agents (d = 0) give no repulsion: their direction is undefined.
    pub fn velocity_command(&self, i: usize, anchor: Vec3, positions: &[Vec3], leader: Vec3) -> Vec3 {
        let x = positions[i];
        let mut v = (anchor - x) * self.k_att;
        let mut repel = |other: Vec3| {
            let r = x - other;
            let d = r.norm();
            if d < self.d0 && d > 0.0 {
                v += r * (self.k_rep * (1.0 / d - 1.0 / self.d0) / (d * d * d));
            }
        };
        repel(leader);
        for (j, &p) in positions.iter().enumerate() {
            if j != i {
                repel(p);
            }
        }
        let s = v.norm();
        if s > self.v_max { v * (self.v_max / s) } else { v }
    }
}

impl ApfController {
    /// The controller for drones with the given inner loop (lead time 2ζ_d/ω_d).
    pub fn new(params: &ApfParams, drone: &DroneParams) -> Result<Self, ApfError> {
        params.validate()?;
        if !(drone.omega.is_finite() && drone.omega > 0.0 && drone.zeta.is_finite() && drone.zeta > 0.0) {
            return Err(ApfError::InvalidParameter {
                name: "drone.omega/zeta",
                value: drone.omega,
                requirement: "finite and > 0",
            });
        }
        Ok(Self { params: *params, lead_time: 2.0 * drone.zeta / drone.omega })
    }

    /// The gains.
    pub fn params(&self) -> &ApfParams {
        &self.params
    }

    /// T_lead = 2ζ_d/ω_d, s.
    pub fn lead_time(&self) -> f64 {
        self.lead_time
    }

    /// Position setpoints x_i + T_lead·v_i for every follower into `out`.
    pub fn setpoints(
        &self,
        anchors: &[Vec3],
        positions: &[Vec3],
        leader: Vec3,
        out: &mut [Vec3],
    ) -> Result<(), ApfError> {
        let n = positions.len();
        for (what, got) in [("anchors", anchors.len()), ("setpoints", out.len())] {
            if got != n {
                return Err(ApfError::SizeMismatch { what, got, followers: n });
            }
        }
        for (i, o) in out.iter_mut().enumerate() {
            let v = self.params.velocity_command(i, anchors[i], positions, leader);
            *o = positions[i] + v * self.lead_time;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attraction_is_saturated() {
        let p = ApfParams::default();
        let v = p.velocity_command(0, Vec3::new(10.0, 0.0, 0.0), &[Vec3::zeros()], Vec3::new(0.0, 5.0, 0.0));
        assert!((v.norm() - p.v_max).abs() < 1e-12);
        let v = p.velocity_command(0, Vec3::new(0.1, 0.0, 0.0), &[Vec3::zeros()], Vec3::new(0.0, 5.0, 0.0));
        assert!((v - Vec3::new(0.1 * p.k_att, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn close_agents_repel_along_their_line() {
        let p = ApfParams { k_att: 1.0, k_rep: 0.01, d0: 0.5, v_max: 10.0 };
        let pos = [Vec3::zeros(), Vec3::new(0.2, 0.0, 0.0)];
        let v = p.velocity_command(0, Vec3::zeros(), &pos, Vec3::new(0.0, 5.0, 0.0));
        let want = -0.01 * (1.0 / 0.2 - 1.0 / 0.5) / (0.2 * 0.2);
        assert!((v.x - want).abs() < 1e-12 && v.y.abs() < 1e-15);
        // Beyond d0 nothing.
        let pos = [Vec3::zeros(), Vec3::new(0.6, 0.0, 0.0)];
        assert_eq!(p.velocity_command(0, Vec3::zeros(), &pos, Vec3::new(0.0, 5.0, 0.0)), Vec3::zeros());
    }

    #[test]
    fn setpoint_gives_the_commanded_steady_speed() {
        let drone = DroneParams { latency: 0.0, ..DroneParams::default() };
        let c = ApfController::new(&ApfParams::default(), &drone).unwrap();
        // ẍ = ω²(x + T v − x) − 2ζω ẋ = 2ζω (v − ẋ): zero at ẋ = v.
        let (w, z) = (drone.omega, drone.zeta);
        let v = 0.3;
        assert!((w * w * c.lead_time() * v - 2.0 * z * w * v).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_rejected() {
        let bad = ApfParams { d0: 0.0, ..ApfParams::default() };
        assert!(matches!(bad.validate(), Err(ApfError::InvalidParameter { name: "d0", .. })));
        let c = ApfController::new(&ApfParams::default(), &DroneParams::default()).unwrap();
        let mut out = [Vec3::zeros(); 2];
        assert!(matches!(
            c.setpoints(&[Vec3::zeros()], &[Vec3::zeros(); 2], Vec3::zeros(), &mut out),
            Err(ApfError::SizeMismatch { what: "anchors", .. })
        ));
    }
}
