//! Gait type 1: the continuous diagonal trot with a straight stance and an Archimedean-spiral swing
//! (SPEC §2, paper §III-D-1), built as a [`JointSchedule`].
//!
//! Foot loop of a front leg, in the vertical plane parallel to the body x axis through the leg's
//! upper-arm joint U (at α = 0), x relative to U: stance from x_f = s·x0 to x_f − m·x_f at depth H;
//! swing x = x_f − u·m·x_f·cos(π − πu), z = u·c·x_f·sin(π − πu) − H for u from 1 to 0. A hind leg
//! runs the mirror image x → −x, traversed so that its stance also moves the foot backwards.
//!
//! ## References
//!
//! * SPEC §2 (MorphoGear parameterisation); paper §III-D-1, eqs. 1–3.

use std::f64::consts::PI;

use nalgebra::Vector3;

use super::{GaitError, GaitParams, GaitType, JointSchedule, PhaseContact, ScheduleBuilder, ik_error};
use crate::Vec3;
use crate::leg::{JointAngles, RobotGeometry};

/// The stroke m·s·x0, m: how far the body advances per step.
pub fn stroke_m(robot: &RobotGeometry, gait: &GaitParams) -> f64 {
    let x_f = gait.type1.stance_start_fraction * robot.leg.stance_extent(gait.beta_init_rad);
    gait.type1.stroke_fraction * x_f
}

/// The body-frame foot position of leg `leg` at phase `lambda` ∈ [0, 1] of its stance
/// (`in_stance`) or its swing.
pub fn foot_target(
    robot: &RobotGeometry,
    gait: &GaitParams,
    leg: usize,
    in_stance: bool,
    lambda: f64,
) -> Vec3 {
    let loop_ = Loop::new(robot, gait);
    loop_.foot(robot, leg, in_stance, lambda)
}

#[derive(Debug, Clone, Copy)]
struct Loop {
    x_f: f64,
    stroke: f64,
    compression: f64,
    height: f64,
}

impl Loop {
    fn new(robot: &RobotGeometry, gait: &GaitParams) -> Self {
        let x_f = gait.type1.stance_start_fraction * robot.leg.stance_extent(gait.beta_init_rad);
        Self {
            x_f,
            stroke: gait.type1.stroke_fraction * x_f,
            compression: gait.type1.spiral_compression,
            height: robot.leg.height(gait.beta_init_rad),
        }
    }

    /// (x relative to U along body x, z) of a front leg.
    fn front(&self, in_stance: bool, lambda: f64) -> (f64, f64) {
        if in_stance {
            (self.x_f - lambda * self.stroke, -self.height)
        } else {
            let u = 1.0 - lambda;
            let angle = PI - PI * u;
            (
                self.x_f - u * self.stroke * angle.cos(),
                u * self.compression * self.x_f * angle.sin() - self.height,
            )
        }
    }

    /// The same for a hind leg: the front loop mirrored, run so that stance still pushes backwards.
    fn hind(&self, in_stance: bool, lambda: f64) -> (f64, f64) {
        let (x, z) = self.front(in_stance, 1.0 - lambda);
        (-x, z)
    }

    fn foot(&self, robot: &RobotGeometry, leg: usize, in_stance: bool, lambda: f64) -> Vec3 {
        let phi = robot.mount_yaw_rad[leg];
        let reach = robot.mount_radius_m + robot.leg.shoulder_m;
        let (x, z) =
            if phi.cos() > 0.0 { self.front(in_stance, lambda) } else { self.hind(in_stance, lambda) };
        Vector3::new(reach * phi.cos() + x, reach * phi.sin(), z)
    }
}

/// Build the type-1 schedule.
pub(crate) fn build(robot: &RobotGeometry, gait: &GaitParams) -> Result<JointSchedule, GaitError> {
    for phi in robot.mount_yaw_rad {
        if phi.cos().abs() < 1e-3 {
            return Err(GaitError::MountLayout {
                gait: GaitType::Type1,
                reason: "every leg must be clearly in front of or behind the body centre",
            });
        }
    }
    let fronts = robot.mount_yaw_rad.iter().filter(|p| p.cos() > 0.0).count();
    if fronts != 2 || robot.mount_yaw_rad[0].cos().signum() == robot.mount_yaw_rad[2].cos().signum() {
        return Err(GaitError::MountLayout {
            gait: GaitType::Type1,
            reason: "need two front and two hind legs, with legs 0 and 2 (and 1 and 3) diagonal",
        });
    }
    let lp = Loop::new(robot, gait);
    let mut builder = ScheduleBuilder::new(gait, 0.0, lp.stroke, lp.height);
    let pair_a = [true, false, true, false];
    let pair_b = [false, true, false, true];
    let all = [true; 4];
    // Every half-cycle is the mirror image of the previous one: same duration.
    let mut hint = None;
    for step in 0..gait.steps {
        let stance = if step % 2 == 0 { pair_a } else { pair_b };
        let path = |lambda: f64| -> Result<[JointAngles; 4], GaitError> {
            let mut q = [JointAngles::default(); 4];
            for (leg, qi) in q.iter_mut().enumerate() {
                let phase = if stance[leg] { "type 1 stance" } else { "type 1 swing" };
                let p = lp.foot(robot, leg, stance[leg], lambda);
                *qi = robot.inverse(leg, &p).map_err(|e| ik_error(leg, phase, e))?;
            }
            Ok(q)
        };
        if step == 0 {
            builder.push(path(0.0)?, all);
            for (leg, &on_ground) in stance.iter().enumerate() {
                let p = lp.foot(robot, leg, on_ground, 0.0);
                builder.foothold(0, leg, Vector3::new(p.x, p.y, 0.0));
            }
        }
        builder.start_step();
        hint = Some(builder.phase(PhaseContact { begin: all, interior: stance, end: all }, hint, &path)?);
        // The swinging pair lands at the end of this step, with the body one more stroke ahead.
        let advance = (step + 1) as f64 * lp.stroke;
        for leg in (0..4).filter(|&l| !stance[l]) {
            let p = lp.foot(robot, leg, false, 1.0);
            builder.foothold(step + 1, leg, Vector3::new(p.x + advance, p.y, 0.0));
        }
    }
    Ok(builder.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gait::generate_schedule;
    use crate::servo::JointServos;

    #[test]
    fn loop_is_closed_and_has_the_spec_apex() {
        let robot = RobotGeometry::default();
        let gait = GaitParams::paper_type1();
        let lp = Loop::new(&robot, &gait);
        for in_stance in [true, false] {
            let (x0, _) = lp.front(in_stance, 0.0);
            let (x1, _) = lp.front(!in_stance, 1.0);
            assert!((x0 - x1).abs() < 1e-12, "phases join");
        }
        let (x_mid, z_mid) = lp.front(false, 0.5);
        assert!((x_mid - lp.x_f).abs() < 1e-12);
        assert!((z_mid + lp.height - 0.5 * lp.compression * lp.x_f).abs() < 1e-12, "apex c·x_f/2");
        // Stroke of the defaults at β_init 45°: 0.8 · 0.9 · 0.1745 m.
        assert!((stroke_m(&robot, &gait) - 0.72 * 0.174_5).abs() < 1e-4);
    }

    #[test]
    fn stance_feet_move_backwards_in_a_straight_line() {
        let robot = RobotGeometry::default();
        let gait = GaitParams::paper_type1();
        let sched = generate_schedule(&robot, &JointServos::default(), &gait).unwrap();
        let (a, b) = (sched.step_starts[0], sched.step_starts[1]);
        for leg in [0usize, 2] {
            let p0 = robot.foot_position(leg, &sched.joints[a][leg]).unwrap();
            let p1 = robot.foot_position(leg, &sched.joints[b][leg]).unwrap();
            assert!((p0.x - p1.x - sched.nominal_step_length_m).abs() < 1e-9, "leg {leg}");
            assert!((p0.y - p1.y).abs() < 1e-9 && (p0.z - p1.z).abs() < 1e-9);
            for k in a..=b {
                let p = robot.foot_position(leg, &sched.joints[k][leg]).unwrap();
                assert!((p.z + sched.rest_height_m).abs() < 1e-9 && (p.y - p0.y).abs() < 1e-9);
                assert!(sched.stance[k][leg]);
            }
        }
        // The swinging pair is off the ground inside the step.
        assert!(!sched.stance[a + 1][1] && !sched.stance[a + 1][3]);
        assert_eq!(sched.footholds.len(), 4 + 2 * gait.steps);
    }
}
