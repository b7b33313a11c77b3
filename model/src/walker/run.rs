//! The per-sample simulation loop behind [`simulate_walk`](super::simulate_walk) and the metrics-only
//! entry points, with the recorders that keep or drop the samples (split out of `walker.rs`).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::fit::{LevelPose, fit};
use super::metrics::{Stats, finish, mean_stance_z};
use super::sway::{self, SwayFailure, SwayState};
use super::{BodyPose, ServoId, WalkError, WalkMetrics, WalkerConfig};
use crate::Vec3;
use crate::gait::{GaitParams, JointSchedule};
use crate::leg::{Joint, JointAngles, LegState};
use crate::servo::ServoTracker;

pub(super) trait Recorder {
    fn record(
        &mut self,
        pose: BodyPose,
        q: &[JointAngles; 4],
        tau: &[[f64; 3]; 4],
        stance: [bool; 4],
        slip: f64,
    );
}

pub(super) struct NoRecording;

impl Recorder for NoRecording {
    fn record(&mut self, _: BodyPose, _: &[JointAngles; 4], _: &[[f64; 3]; 4], _: [bool; 4], _: f64) {}
}

pub(super) struct Recording {
    pub(super) body: Vec<BodyPose>,
    pub(super) joints: Vec<[JointAngles; 4]>,
    pub(super) torques_nm: Vec<[[f64; 3]; 4]>,
    pub(super) stance: Vec<[bool; 4]>,
    pub(super) foot_slip_m: Vec<f64>,
}

impl Recorder for Recording {
    fn record(
        &mut self,
        pose: BodyPose,
        q: &[JointAngles; 4],
        tau: &[[f64; 3]; 4],
        stance: [bool; 4],
        slip: f64,
    ) {
        self.body.push(pose);
        self.joints.push(*q);
        self.torques_nm.push(*tau);
        self.stance.push(stance);
        self.foot_slip_m.push(slip);
    }
}

pub(super) fn run<R: Recorder>(
    cfg: &WalkerConfig,
    gait: &GaitParams,
    schedule: &JointSchedule,
    rec: &mut R,
) -> Result<WalkMetrics, WalkError> {
    let robot = &cfg.robot;
    let dt = schedule.command_period_s;
    let g = robot.gravity_m_s2;
    let mass = robot.total_mass_kg();
    let Some(first) = schedule.joints.first() else {
        return Err(WalkError::Config { field: "schedule length", value: 0.0 });
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut trackers: [[ServoTracker; 3]; 4] = {
        let mk = |leg: usize, joint: Joint| {
            ServoTracker::new(
                *cfg.servos.get(joint),
                cfg.tracking,
                first[leg].get(joint),
                schedule.servo_speed_rad_s,
            )
        };
        [
            [mk(0, Joint::Alpha)?, mk(0, Joint::Beta)?, mk(0, Joint::Gamma)?],
            [mk(1, Joint::Alpha)?, mk(1, Joint::Beta)?, mk(1, Joint::Gamma)?],
            [mk(2, Joint::Alpha)?, mk(2, Joint::Beta)?, mk(2, Joint::Gamma)?],
            [mk(3, Joint::Alpha)?, mk(3, Joint::Beta)?, mk(3, Joint::Gamma)?],
        ]
    };
    let stall =
        [cfg.servos.alpha.stall_torque_nm, cfg.servos.beta.stall_torque_nm, cfg.servos.gamma.stall_torque_nm];
    let phis = robot.mount_yaw_rad;
    let mount_trig = phis.map(f64::sin_cos);
    let mounts = mount_trig.map(|(s, c)| Vec3::new(robot.mount_radius_m * c, robot.mount_radius_m * s, 0.0));
    let leg_mass = robot.leg.mass_kg();
    let yaw0 = -schedule.walk_direction_rad;
    let walk_dir = [schedule.walk_direction_rad.cos(), schedule.walk_direction_rad.sin()];
    let mut pose = LevelPose { x: 0.0, y: 0.0, z: schedule.rest_height_m, yaw: yaw0 };
    let mut anchors = [Vec3::zeros(); 4];
    let mut anchored = [false; 4];
    let mut sway_state = SwayState::default();
    let mut stats = Stats::default();
    let n_samples = schedule.len() + 1;
    let mut boundary = schedule.step_starts.iter().map(|&k| k + 1).peekable();
    let mut q = [JointAngles::default(); 4];

    for k in 0..n_samples {
        let t = k as f64 * dt;
        // Joint angles and contacts of this sample.
        let cmd = k.saturating_sub(1);
        for leg in 0..4 {
            let mut a = [0.0; 3];
            for (j, slot) in a.iter_mut().enumerate() {
                *slot = if k == 0 {
                    trackers[leg][j].position_rad()
                } else {
                    let goal = schedule.joints[cmd][leg].to_array()[j];
                    trackers[leg][j].step(goal, dt, &mut rng)?
                };
            }
            q[leg] = JointAngles::from_array(a);
        }
        let stance = schedule.stance[cmd];
        if !stance.iter().any(|&s| s) {
            return Err(WalkError::LostSupport { t_s: t });
        }
        // One evaluation of each leg's trigonometry serves kinematics, CoM and static torques (the
        // weight shared among the stance feet; a vertical force is the same in the mount frame).
        let n_stance = stance.iter().filter(|&&s| s).count() as f64;
        let load = Vec3::new(0.0, 0.0, mass * g / n_stance);
        let mut feet = [Vec3::zeros(); 4];
        let mut com = Vec3::zeros();
        let mut tau = [[0.0; 3]; 4];
        for leg in 0..4 {
            let st: LegState = robot.leg.state(&q[leg]);
            let (s, c) = mount_trig[leg];
            feet[leg] = mounts[leg]
                + Vec3::new(c * st.foot.x - s * st.foot.y, s * st.foot.x + c * st.foot.y, st.foot.z);
            com += leg_mass
                * (mounts[leg]
                    + Vec3::new(c * st.com.x - s * st.com.y, s * st.com.x + c * st.com.y, st.com.z));
            let f = if stance[leg] { load } else { Vec3::zeros() };
            let jt_f = st.jacobian.transpose() * f;
            tau[leg] = [
                g * st.gravity_torque_per_g[0] - jt_f.x,
                g * st.gravity_torque_per_g[1] - jt_f.y,
                g * st.gravity_torque_per_g[2] - jt_f.z,
            ];
            for j in 0..3 {
                let ratio = tau[leg][j].abs() / stall[j];
                if ratio > stats.torque_ratio || stats.torque_servo.is_none() {
                    stats.torque_ratio = ratio;
                    stats.torque_servo = Some(ServoId { leg, joint: Joint::ALL[j] });
                }
                stats.torque_nm = stats.torque_nm.max(tau[leg][j].abs());
            }
        }
        com /= mass;

        // Level pose from the feet that stayed on the ground.
        let mut use_ = [false; 4];
        for leg in 0..4 {
            use_[leg] = stance[leg] && anchored[leg];
        }
        let slip = if k == 0 {
            pose.z = -mean_stance_z(&feet, &stance);
            0.0
        } else {
            let (p, r) = fit(&feet, &anchors, &use_, &pose);
            pose = p;
            r
        };
        for leg in 0..4 {
            if stance[leg] && !anchored[leg] {
                let w = pose.apply(&feet[leg]);
                anchors[leg] = Vec3::new(w.x, w.y, 0.0);
                anchored[leg] = true;
            } else if !stance[leg] {
                anchored[leg] = false;
            }
        }

        // Sway about the support.
        let mut shift = [0.0; 2];
        if cfg.sway.enabled {
            let target = sway::target(&cfg.sway, &feet, &stance, &com, mass, g)
                .map_err(|SwayFailure::Falls(e)| WalkError::TipsOver { t_s: t, com_offset_m: e })?;
            if k > 0 {
                sway::advance(&cfg.sway, &mut sway_state, &target, g, dt);
            }
            shift = [sway_state.tilt[0] * target.com_height, sway_state.tilt[1] * target.com_height];
        }
        let (s, c) = pose.yaw.sin_cos();
        let position =
            Vec3::new(pose.x + c * shift[0] - s * shift[1], pose.y + s * shift[0] + c * shift[1], pose.z);
        let lean = sway_state.tilt[0].hypot(sway_state.tilt[1]);
        let body =
            BodyPose { t, position, yaw: pose.yaw, roll: -sway_state.tilt[1], pitch: sway_state.tilt[0] };

        // Metrics.
        stats.n += 1;
        let ct = position.y.abs();
        stats.sum_ct += ct;
        stats.max_ct = stats.max_ct.max(ct);
        let dyaw = crate::leg::wrap_angle(pose.yaw - yaw0);
        let delta = dyaw - stats.yaw_mean;
        stats.yaw_mean += delta / stats.n as f64;
        stats.yaw_m2 += delta * (dyaw - stats.yaw_mean);
        stats.yaw_max = stats.yaw_max.max(dyaw.abs());
        stats.slip = stats.slip.max(slip);
        stats.sway_sq += lean * lean;
        stats.sway_max = stats.sway_max.max(lean);
        let lon = sway_state.tilt[0] * walk_dir[0] + sway_state.tilt[1] * walk_dir[1];
        let lat = -sway_state.tilt[0] * walk_dir[1] + sway_state.tilt[1] * walk_dir[0];
        stats.sway_lat_sq += lat * lat;
        stats.sway_lon_sq += lon * lon;
        while boundary.peek().is_some_and(|&b| b.min(n_samples - 1) == k) {
            boundary.next();
            // Steps are measured on the level pose: the sway is a transient lean, not progress.
            let level = Vec3::new(pose.x, pose.y, pose.z);
            if let Some(prev) = stats.last_boundary {
                let d = (level.x - prev.x).hypot(level.y - prev.y);
                stats.steps_n += 1;
                stats.step_sum += d;
                stats.step_sq += d * d;
            }
            stats.last_boundary = Some(level);
        }
        rec.record(body, &q, &tau, stance, slip);
        if k + 1 == n_samples {
            // The end point is the level pose: the robot has stopped, its lean is a transient.
            return Ok(finish(cfg, gait, schedule, &stats, Vec3::new(pose.x, pose.y, pose.z), t));
        }
    }
    Err(WalkError::Config { field: "schedule length", value: 0.0 })
}
