//! Gait type 2: the shoulder-rotation step (SPEC §2, paper §III-D-2), built as a [`JointSchedule`].
//!
//! Leg 0 is in front, leg 2 behind, legs 1 (left) and 3 (right) are the fulcrums; the robot walks
//! along leg 0's mount direction. A step is: lift legs 0 and 2; push (fulcrum shoulders sweep from
//! −α_max to +α_max, mirrored on the right, which carries the body forward); put legs 0 and 2 down;
//! lift the fulcrums, swing them back and put them down; dwell. See the parent module for the two
//! fulcrum compensations.
//!
//! ## References
//!
//! * Paper §III-D-2, eqs. 6–8; SPEC §2 (ξ reference values).

use std::f64::consts::FRAC_PI_2;

use nalgebra::Vector3;

use super::{
    GaitError, GaitParams, GaitType, JointSchedule, PhaseContact, ScheduleBuilder, Type2Compensation,
    ik_error, xi,
};
use crate::Vec3;
use crate::leg::{JointAngles, RobotGeometry, rotate_z, wrap_angle};

const FRONT: usize = 0;
const LEFT: usize = 1;
const BACK: usize = 2;
const RIGHT: usize = 3;

/// The step length the geometry predicts, m: 2·ρ(α_max)·sin α_max with ρ the horizontal distance
/// from the shoulder axis to a fulcrum foot at the end of the sweep.
pub fn step_length_m(robot: &RobotGeometry, gait: &GaitParams) -> f64 {
    let a = gait.type2.alpha_max_rad;
    2.0 * fulcrum_reach(robot, gait, a) * a.sin()
}

/// Horizontal distance from a fulcrum's shoulder axis to its foot with the shoulder at `alpha`, m.
fn fulcrum_reach(robot: &RobotGeometry, gait: &GaitParams, alpha: f64) -> f64 {
    let leg = &robot.leg;
    let b = gait.beta_init_rad;
    match gait.type2.compensation {
        Type2Compensation::PaperXi => {
            // Eq. 8 without the range checks of [`xi`]: the parameters were validated by the caller.
            let x = ((2.0 * alpha.cos() - 1.0) * b.cos()).clamp(-1.0, 1.0).acos() - b;
            leg.shoulder_m + leg.upper_arm_m * (b + x).cos()
        }
        Type2Compensation::ExactIk => {
            let rho0 = leg.shoulder_m + leg.upper_arm_m * b.cos();
            if alpha == 0.0 { rho0 } else { rho0 * gait.type2.alpha_max_rad.cos() / alpha.cos() }
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Step<'a> {
    robot: &'a RobotGeometry,
    gait: &'a GaitParams,
    rest_height: f64,
}

impl Step<'_> {
    /// Joint angles of fulcrum `leg` at push progress `s` ∈ [−1, 1] (left: α = s·α_max).
    fn fulcrum(&self, leg: usize, s: f64, phase: &'static str) -> Result<JointAngles, GaitError> {
        let a_max = self.gait.type2.alpha_max_rad;
        let sign = if leg == LEFT { 1.0 } else { -1.0 };
        let b = self.gait.beta_init_rad;
        let q = match self.gait.type2.compensation {
            Type2Compensation::PaperXi => {
                let alpha = sign * s * a_max;
                let x = xi(alpha.abs(), b)?;
                JointAngles { alpha, beta: -(b + x), gamma: b + x - FRAC_PI_2 }
            }
            Type2Compensation::ExactIk => {
                let rho0 = self.robot.leg.shoulder_m + self.robot.leg.upper_arm_m * b.cos();
                let p = Vector3::new(rho0 * a_max.cos(), sign * s * rho0 * a_max.sin(), -self.rest_height);
                self.robot.leg.inverse(&p).map_err(|e| ik_error(leg, phase, e))?
            }
        };
        self.robot.leg.limits.check(&q).map_err(|e| ik_error(leg, phase, e))?;
        Ok(q)
    }

    /// Height of the body above the ground while the fulcrums carry it at progress `s`, m.
    fn carried_height(&self, s: f64) -> Result<f64, GaitError> {
        match self.gait.type2.compensation {
            Type2Compensation::PaperXi => {
                let x = xi((s * self.gait.type2.alpha_max_rad).abs(), self.gait.beta_init_rad)?;
                Ok(self.robot.leg.upper_arm_m * (self.gait.beta_init_rad + x).sin()
                    + self.robot.leg.contact_forearm_m())
            }
            Type2Compensation::ExactIk => Ok(self.rest_height),
        }
    }

    /// Joint angles of the front or back leg with its foot `lift` above a ground `height` below
    /// the body.
    fn lifted(
        &self,
        leg: usize,
        height: f64,
        lift: f64,
        phase: &'static str,
    ) -> Result<JointAngles, GaitError> {
        let rho0 = self.robot.leg.shoulder_m + self.robot.leg.upper_arm_m * self.gait.beta_init_rad.cos();
        let p = Vector3::new(rho0, 0.0, -height + lift);
        self.robot.leg.inverse_within_limits(&p).map_err(|e| ik_error(leg, phase, e))
    }

    /// A fulcrum moved through the air from the end of the push back to its start: `t` ∈ [0, 3],
    /// lift for t ∈ [0, 1], traverse for [1, 2], lower for [2, 3].
    fn recock(&self, leg: usize, ends: &(Vec3, Vec3), t: f64) -> Result<JointAngles, GaitError> {
        let (end, start) = *ends;
        let h = self.gait.type2.swing_height_m;
        let up = Vector3::new(0.0, 0.0, h);
        let p = if t <= 1.0 {
            end + up * t
        } else if t <= 2.0 {
            end + (start - end) * (t - 1.0) + up
        } else {
            start + up * (3.0 - t)
        };
        self.robot.leg.inverse_within_limits(&p).map_err(|e| ik_error(leg, RECOCK, e))
    }

    /// Mount-frame feet of fulcrum `leg` at the end and at the start of the push.
    fn push_ends(&self, leg: usize) -> Result<(Vec3, Vec3), GaitError> {
        let end = self.robot.leg.forward(&self.fulcrum(leg, 1.0, RECOCK)?);
        let start = self.robot.leg.forward(&self.fulcrum(leg, -1.0, RECOCK)?);
        Ok((end, start))
    }
}

const RECOCK: &str = "type 2 fulcrum return";

/// Build the type-2 schedule.
pub(crate) fn build(robot: &RobotGeometry, gait: &GaitParams) -> Result<JointSchedule, GaitError> {
    let phi0 = robot.mount_yaw_rad[0];
    for (i, phi) in robot.mount_yaw_rad.iter().enumerate() {
        if wrap_angle(phi - phi0 - i as f64 * FRAC_PI_2).abs() > 1e-6 {
            return Err(GaitError::MountLayout {
                gait: GaitType::Type2,
                reason: "legs must be mounted 90° apart, counter-clockwise from leg 0",
            });
        }
    }
    let rest_height = match gait.type2.compensation {
        Type2Compensation::PaperXi => {
            let x = xi(gait.type2.alpha_max_rad, gait.beta_init_rad)?;
            robot.leg.upper_arm_m * (gait.beta_init_rad + x).sin() + robot.leg.contact_forearm_m()
        }
        Type2Compensation::ExactIk => robot.leg.height(gait.beta_init_rad),
    };
    let st = Step { robot, gait, rest_height };
    let d = step_length_m(robot, gait);
    let mut builder = ScheduleBuilder::new(gait, phi0, d, rest_height);

    let h = gait.type2.swing_height_m;
    let all = [true; 4];
    let fulcrums = [false, true, false, true];
    let swingers = [true, false, true, false];
    let pose = |fb: [JointAngles; 2], lr: [JointAngles; 2]| {
        let mut q = [JointAngles::default(); 4];
        q[FRONT] = fb[0];
        q[BACK] = fb[1];
        q[LEFT] = lr[0];
        q[RIGHT] = lr[1];
        q
    };
    let fb_at = |height: f64, lift: f64, phase| -> Result<[JointAngles; 2], GaitError> {
        Ok([st.lifted(FRONT, height, lift, phase)?, st.lifted(BACK, height, lift, phase)?])
    };
    let lr_at = |s: f64, phase| -> Result<[JointAngles; 2], GaitError> {
        Ok([st.fulcrum(LEFT, s, phase)?, st.fulcrum(RIGHT, s, phase)?])
    };
    let ends = [st.push_ends(LEFT)?, st.push_ends(RIGHT)?];
    let lr_recock = |t: f64| -> Result<[JointAngles; 2], GaitError> {
        Ok([st.recock(LEFT, &ends[0], t)?, st.recock(RIGHT, &ends[1], t)?])
    };

    let rest = pose(fb_at(rest_height, 0.0, "type 2 rest")?, lr_at(-1.0, "type 2 rest")?);
    builder.push(rest, all);
    // The walk frame: x along the walking direction, ground at z = 0.
    let to_walk = |leg: usize, q: &JointAngles, advance: f64| -> Result<Vec3, GaitError> {
        let p = robot.foot_position(leg, q).map_err(GaitError::Geometry)?;
        let w = rotate_z(-phi0, &p);
        Ok(Vector3::new(w.x + advance, w.y, 0.0))
    };
    for (leg, q) in rest.iter().enumerate() {
        builder.foothold(0, leg, to_walk(leg, q, 0.0)?);
    }
    // Every step repeats the same six joint paths: time them once.
    let mut hints: [Option<usize>; 6] = [None; 6];
    for step in 0..gait.steps {
        builder.start_step();
        hints[0] = Some(builder.phase(
            PhaseContact { begin: all, interior: fulcrums, end: fulcrums },
            hints[0],
            &|l| Ok(pose(fb_at(rest_height, l * h, "type 2 lift")?, lr_at(-1.0, "type 2 lift")?)),
        )?);
        hints[1] = Some(builder.phase(
            PhaseContact { begin: fulcrums, interior: fulcrums, end: fulcrums },
            hints[1],
            &|l| {
                let s = -1.0 + 2.0 * l;
                Ok(pose(fb_at(st.carried_height(s)?, h, "type 2 push")?, lr_at(s, "type 2 push")?))
            },
        )?);
        hints[2] = Some(builder.phase(
            PhaseContact { begin: fulcrums, interior: fulcrums, end: all },
            hints[2],
            &|l| {
                Ok(pose(
                    fb_at(rest_height, (1.0 - l) * h, "type 2 put down")?,
                    lr_at(1.0, "type 2 put down")?,
                ))
            },
        )?);
        let advance = (step + 1) as f64 * d;
        for leg in [FRONT, BACK] {
            builder.foothold(step + 1, leg, to_walk(leg, &rest[leg], advance)?);
        }
        let fb_rest = fb_at(rest_height, 0.0, "type 2 fulcrum return")?;
        hints[3] = Some(builder.phase(
            PhaseContact { begin: all, interior: swingers, end: swingers },
            hints[3],
            &|l| Ok(pose(fb_rest, lr_recock(l)?)),
        )?);
        hints[4] = Some(builder.phase(
            PhaseContact { begin: swingers, interior: swingers, end: swingers },
            hints[4],
            &|l| Ok(pose(fb_rest, lr_recock(1.0 + l)?)),
        )?);
        hints[5] = Some(builder.phase(
            PhaseContact { begin: swingers, interior: swingers, end: all },
            hints[5],
            &|l| Ok(pose(fb_rest, lr_recock(2.0 + l)?)),
        )?);
        for leg in [LEFT, RIGHT] {
            builder.foothold(step + 1, leg, to_walk(leg, &rest[leg], advance)?);
        }
        builder.dwell(gait.type2.dwell_s);
    }
    Ok(builder.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gait::generate_schedule;
    use crate::servo::JointServos;

    #[test]
    fn paper_step_length_at_the_defaults() {
        let robot = RobotGeometry::default();
        let gait = GaitParams::paper_type2();
        // ρ(30°) = 0.093 + 0.154·cos(45° + 13.826°).
        let rho = 0.093 + 0.154 * (58.826f64).to_radians().cos();
        assert!((step_length_m(&robot, &gait) - rho).abs() < 1e-4);
        let mut exact = gait;
        exact.type2.compensation = Type2Compensation::ExactIk;
        let rho0 = 0.093 + 0.154 * 45f64.to_radians().cos();
        assert!((step_length_m(&robot, &exact) - rho0).abs() < 1e-12);
    }

    #[test]
    fn exact_compensation_keeps_fulcrum_feet_fixed_in_the_body_frame_line() {
        let robot = RobotGeometry::default();
        let mut gait = GaitParams::paper_type2();
        gait.type2.compensation = Type2Compensation::ExactIk;
        gait.steps = 1;
        let sched = generate_schedule(&robot, &JointServos::default(), &gait).unwrap();
        // During the push the two fulcrum feet keep their distance and height.
        let pushes: Vec<usize> =
            (0..sched.len()).filter(|&k| sched.stance[k] == [false, true, false, true]).collect();
        assert!(!pushes.is_empty());
        let dist = |k: usize| {
            let l = robot.foot_position(LEFT, &sched.joints[k][LEFT]).unwrap();
            let r = robot.foot_position(RIGHT, &sched.joints[k][RIGHT]).unwrap();
            ((l - r).norm(), l.z, r.z)
        };
        let (d0, _, _) = dist(pushes[0]);
        for &k in &pushes {
            let (d, zl, zr) = dist(k);
            assert!(
                (d - d0).abs() < 1e-9 && (zl + sched.rest_height_m).abs() < 1e-9 && (zr - zl).abs() < 1e-9
            );
        }
    }

    #[test]
    fn paper_xi_changes_the_fulcrum_span() {
        // Under eq. 8 the reach is shortest at the ends of the sweep, where the shoulders are turned
        // most: the body-frame span of the fulcrum feet grows towards mid-push, while holding them
        // fixed needs it constant. The walker sees this as foot slip.
        let robot = RobotGeometry::default();
        let mut gait = GaitParams::paper_type2();
        gait.steps = 1;
        let sched = generate_schedule(&robot, &JointServos::default(), &gait).unwrap();
        let span = |k: usize| {
            let l = robot.foot_position(LEFT, &sched.joints[k][LEFT]).unwrap();
            let r = robot.foot_position(RIGHT, &sched.joints[k][RIGHT]).unwrap();
            (l - r).norm()
        };
        let pushes: Vec<usize> =
            (0..sched.len()).filter(|&k| sched.stance[k] == [false, true, false, true]).collect();
        let mid = pushes[pushes.len() / 2];
        assert!(span(mid) > span(pushes[0]) + 0.05, "mid {} vs start {}", span(mid), span(pushes[0]));
    }

    #[test]
    fn joint_limit_violations_are_reported() {
        let mut robot = RobotGeometry::default();
        robot.leg.limits.alpha.max = 10f64.to_radians();
        robot.leg.limits.alpha.min = -10f64.to_radians();
        match generate_schedule(&robot, &JointServos::default(), &GaitParams::paper_type2()) {
            Err(GaitError::JointLimit { joint: crate::leg::Joint::Alpha, .. }) => {}
            other => panic!("expected a joint-limit error, got {other:?}"),
        }
    }

    #[test]
    fn odd_mount_layout_is_rejected() {
        let mut robot = RobotGeometry::default();
        robot.mount_yaw_rad[1] += 0.2;
        assert!(matches!(
            generate_schedule(&robot, &JointServos::default(), &GaitParams::paper_type2()),
            Err(GaitError::MountLayout { .. })
        ));
    }
}
