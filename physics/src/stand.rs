//! A robot standing on one pose for a while: the settling and holding tests, and the static
//! torques in stance compared with `swarmgear_model::leg`'s model.

use serde::{Deserialize, Serialize};
use swarmgear_model::leg::{JointAngles, RobotGeometry};
use swarmgear_model::servo::JointServos;

use crate::PhysicsError;
use crate::params::PhysicsParams;
use crate::sim::{GoalErrors, Sim};

/// One sample of a stand.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StandSample {
    /// Time, s.
    pub t: f64,
    /// Body-frame origin in the world, m.
    pub position: [f64; 3],
    /// Yaw, rad.
    pub yaw: f64,
    /// Realised joint angles.
    pub joints: [JointAngles; 4],
    /// Drive torques, N·m, `[leg][joint]`.
    pub torques_nm: [[f64; 3]; 4],
    /// The floor's force on each foot (world frame: friction in x and y, normal in z), N.
    pub contact_force_n: [[f64; 3]; 4],
    /// Feet on the floor.
    pub contact: [bool; 4],
}

/// Stand on `pose` (all four legs alike) for `duration_s`, sampled every `period_s`; the goal is
/// held from the start, so the first samples show the landing.
pub fn simulate_stand(
    robot: &RobotGeometry,
    servos: &JointServos,
    params: &PhysicsParams,
    pose: JointAngles,
    duration_s: f64,
    period_s: f64,
) -> Result<Vec<StandSample>, PhysicsError> {
    robot.validate()?;
    if !duration_s.is_finite() || duration_s <= 0.0 || duration_s > 600.0 {
        return Err(PhysicsError::Config { field: "duration_s", value: duration_s });
    }
    let q = [pose; 4];
    let profile = servos.min_no_load_speed_rad_s();
    let mut sim = Sim::new(robot, servos, params, &q, 0.0, period_s, profile, GoalErrors::none())?;
    let n = (duration_s / period_s).round().max(1.0) as usize;
    let mut out = Vec::with_capacity(n);
    for k in 1..=n {
        let r = sim.period(&q)?;
        out.push(StandSample {
            t: k as f64 * period_s,
            position: r.position,
            yaw: r.yaw_roll_pitch[0],
            joints: r.joints,
            torques_nm: r.torques_nm,
            contact_force_n: r.contact_force_n,
            contact: r.contact,
        });
    }
    Ok(out)
}
