//! Builders that turn simulated runs into executable schedules: the leader's 12 servo tracks from a
//! walker run, the followers' setpoint tracks from a swarm run. Every builder verifies what it
//! built against the limits it is given and returns an error instead of an unverified schedule.
//!
//! # Servo order
//!
//! Bus ids 1–12, leg-major: id = 1 + 3·leg + j with j = 0 shoulder (α), 1 upper arm (β),
//! 2 forearm (γ); joint names `leg{i}.shoulder`, `leg{i}.upper_arm`, `leg{i}.forearm`. Goals are
//! the gait's commanded angles (not the noisy realised ones); ticks come from the servo model's
//! conversion; the profile velocity is the gait's servo speed; the predicted torque of command k
//! is the walker's static torque at sample k + 1, the sample in which that command is realised.
//!
//! # Drone setpoints
//!
//! Positions are the swarm simulator's filtered setpoints; the velocity feed-forward is their
//! finite difference (central inside, one-sided at the ends), so it is consistent with the
//! positions the drone is sent. Times start at 0.
//!
//! ## References
//!
//! * ROBOTIS e-manual, Protocol 2.0 control table (Goal Position 116, Profile Velocity 112).
//! * MAVLink SET_POSITION_TARGET_LOCAL_NED (position and velocity fields).

use std::collections::BTreeMap;

use swarmgear_model::leg::{Joint, RobotGeometry};
use swarmgear_model::servo::{JointServos, ServoError};
use swarmgear_model::swarm::SwarmRun;
use swarmgear_model::walker::WalkResult;

use super::{DroneLimits, DroneSchedule, DroneTrack, ScheduleMeta, ServoLimits, ServoSchedule, ServoTrack, Violation};

/// Why a schedule could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleBuildError {
    /// A goal does not fit the servo's position register.
    #[error("servo {id} ({joint}): {source}")]
    Servo { id: u8, joint: String, source: ServoError },
    /// The run's series are inconsistent (lengths, empty, non-uniform clock).
    #[error("{what}: {reason}")]
    Inconsistent { what: &'static str, reason: String },
    /// The MAVLink system ids do not match the followers (count, 0, or duplicates).
    #[error("system ids {ids:?} for {followers} followers: {reason}")]
    SystemIds { ids: Vec<u8>, followers: usize, reason: &'static str },
    /// The built schedule breaks a limit; it is not returned.
    #[error("schedule refused: {0}")]
    Unverified(#[from] Violation),
}

/// Bus id of a servo: 1 + 3·leg + joint index (α 0, β 1, γ 2).
pub fn servo_id(leg: usize, joint: Joint) -> u8 {
    // leg < 4 by construction of the callers; saturate rather than wrap otherwise.
    u8::try_from(1 + 3 * leg.min(3) + joint.index()).unwrap_or(u8::MAX)
}

/// Joint name of a servo, e.g. `leg2.upper_arm`.
pub fn joint_name(leg: usize, joint: Joint) -> String {
    format!("leg{leg}.{}", joint.name())
}

/// The leader's servo schedule from a walker run (see the module docs), verified against
/// `limits` before it is returned. `robot` and `servos` must be those the walk was simulated with.
/// `meta` is completed with the gait's parameters and the walk's metrics (entries already present
/// are kept) and the software version.
pub fn servo_schedule_from_walk(
    walk: &WalkResult,
    robot: &RobotGeometry,
    servos: &JointServos,
    meta: ScheduleMeta,
    limits: &ServoLimits,
) -> Result<ServoSchedule, ScheduleBuildError> {
    let sched = &walk.schedule;
    let n = sched.joints.len();
    let inconsistent = |reason: String| ScheduleBuildError::Inconsistent { what: "walk", reason };
    if n == 0 || sched.times.len() != n {
        return Err(inconsistent(format!("{} commands and {} command times", n, sched.times.len())));
    }
    if walk.torques_nm.is_empty() {
        return Err(inconsistent("no torque samples".into()));
    }
    let mut tracks = Vec::with_capacity(12);
    for leg in 0..4 {
        for joint in Joint::ALL {
            let id = servo_id(leg, joint);
            let name = joint_name(leg, joint);
            let spec = servos.get(joint);
            let range = robot.leg.limits.get(joint);
            let goal_rad: Vec<f64> = sched.joints.iter().map(|q| q[leg].get(joint)).collect();
            let mut goal_ticks = Vec::with_capacity(n);
            for &g in &goal_rad {
                let tick = spec.rad_to_ticks(g).map_err(|source| ScheduleBuildError::Servo {
                    id,
                    joint: name.clone(),
                    source,
                })?;
                goal_ticks.push(tick);
            }
            let last = walk.torques_nm.len() - 1;
            let predicted_torque_nm =
                (0..n).map(|k| walk.torques_nm[(k + 1).min(last)][leg][joint.index()]).collect();
            tracks.push(ServoTrack {
                id,
                joint: name,
                model: spec.model.name().to_owned(),
                times: sched.times.clone(),
                goal_rad,
                goal_ticks,
                profile_velocity_rad_s: sched.servo_speed_rad_s,
                min_rad: range.min.max(spec.min_rad()),
                max_rad: range.max.min(spec.max_rad()),
                max_speed_rad_s: spec.no_load_speed_rad_s,
                predicted_torque_nm,
                stall_torque_nm: spec.stall_torque_nm,
            });
        }
    }
    let m = &walk.metrics;
    let mut meta = meta;
    fill(
        &mut meta.parameters,
        &[
            ("gait_type", if sched.gait == swarmgear_model::gait::GaitType::Type1 { 1.0 } else { 2.0 }),
            ("command_period_s", sched.command_period_s),
            ("servo_speed_rad_s", sched.servo_speed_rad_s),
            ("steps", sched.steps() as f64),
            ("rest_height_m", sched.rest_height_m),
            ("nominal_step_length_m", sched.nominal_step_length_m),
        ],
    );
    fill(
        &mut meta.predicted_metrics,
        &[
            ("mean_crosstrack_m", m.mean_crosstrack_m),
            ("max_crosstrack_m", m.max_crosstrack_m),
            ("yaw_std_rad", m.yaw_std_rad),
            ("time_per_metre_s", m.time_per_metre_s),
            ("distance_m", m.distance_m),
            ("max_torque_ratio", m.max_torque_ratio),
            ("max_foot_slip_m", m.max_foot_slip_m),
        ],
    );
    stamp(&mut meta);
    let schedule = ServoSchedule { command_period_s: sched.command_period_s, tracks, meta };
    schedule.verify(limits)?;
    Ok(schedule)
}

/// The followers' setpoint schedule from a swarm run (see the module docs), verified against
/// `limits` before it is returned. `system_ids[i]` addresses follower i + 1 (non-zero, distinct).
/// `meta` is completed with the run's metrics (entries already present are kept).
pub fn drone_schedule_from_run(
    run: &SwarmRun,
    system_ids: &[u8],
    meta: ScheduleMeta,
    limits: &DroneLimits,
) -> Result<DroneSchedule, ScheduleBuildError> {
    let inconsistent = |reason: String| ScheduleBuildError::Inconsistent { what: "swarm run", reason };
    let followers = run.setpoints.len();
    if followers == 0 {
        return Err(inconsistent("no followers".into()));
    }
    let ids_error = |reason| ScheduleBuildError::SystemIds { ids: system_ids.to_vec(), followers, reason };
    if system_ids.len() != followers {
        return Err(ids_error("one id per follower needed"));
    }
    if system_ids.contains(&0) {
        return Err(ids_error("0 is MAVLink's broadcast id"));
    }
    for (i, a) in system_ids.iter().enumerate() {
        if system_ids[i + 1..].contains(a) {
            return Err(ids_error("ids must be distinct"));
        }
    }
    let n = run.times.len();
    if n < 2 {
        return Err(inconsistent(format!("{n} steps; at least 2 needed")));
    }
    let t0 = run.times[0];
    let period = run.times[1] - t0;
    if !(period.is_finite() && period > 0.0) {
        return Err(inconsistent(format!("first period {period} s is not positive")));
    }
    for (k, w) in run.times.windows(2).enumerate() {
        if ((w[1] - w[0]) - period).abs() > 1e-6 * period {
            return Err(inconsistent(format!("step {k} lasts {} s, not {period} s", w[1] - w[0])));
        }
    }
    let times: Vec<f64> = run.times.iter().map(|t| t - t0).collect();
    let mut tracks = Vec::with_capacity(followers);
    for (i, sp) in run.setpoints.iter().enumerate() {
        if sp.len() != n {
            return Err(inconsistent(format!("follower {} has {} setpoints for {n} steps", i + 1, sp.len())));
        }
        let position: Vec<[f64; 3]> = sp.iter().map(|p| [p.x, p.y, p.z]).collect();
        let velocity = (0..n)
            .map(|k| {
                let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
                let v = (sp[b] - sp[a]) / (times[b] - times[a]);
                [v.x, v.y, v.z]
            })
            .collect();
        tracks.push(DroneTrack { follower: i + 1, system_id: system_ids[i], times: times.clone(), position, velocity });
    }
    let m = &run.metrics;
    let mut meta = meta;
    fill(
        &mut meta.predicted_metrics,
        &[
            ("overall_rms_m", m.overall_rms),
            ("anchor_max_norm_m", m.anchor.max_norm),
            ("min_separation_m", m.min_separation),
            ("max_speed_m_s", m.max_speed),
            ("max_setpoint_speed_m_s", m.max_setpoint_speed),
            ("max_setpoint_accel_m_s2", m.max_setpoint_accel),
        ],
    );
    stamp(&mut meta);
    let schedule = DroneSchedule { period_s: period, tracks, meta };
    schedule.verify(limits)?;
    Ok(schedule)
}

fn fill(map: &mut BTreeMap<String, f64>, entries: &[(&str, f64)]) {
    for &(k, v) in entries {
        map.entry(k.to_owned()).or_insert(v);
    }
}

fn stamp(meta: &mut ScheduleMeta) {
    if meta.software_version.is_empty() {
        meta.software_version = env!("CARGO_PKG_VERSION").to_owned();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmgear_model::gait::GaitParams;
    use swarmgear_model::impedance::ImpedanceParams;
    use swarmgear_model::swarm::{Controller, SwarmConfig, simulate};
    use swarmgear_model::command_filter::PassThrough;
    use swarmgear_model::topology::Topology;
    use swarmgear_model::walker::{WalkerConfig, simulate_walk};

    fn walk() -> (WalkerConfig, WalkResult) {
        let cfg = WalkerConfig::default().with_seed(3);
        let gait = GaitParams::paper_type2();
        (cfg, simulate_walk(&cfg, &gait).unwrap())
    }

    #[test]
    fn servo_schedule_has_12_verified_tracks_in_the_documented_order() {
        let (cfg, w) = walk();
        let s = servo_schedule_from_walk(&w, &cfg.robot, &cfg.servos, ScheduleMeta::default(), &ServoLimits::default())
            .unwrap();
        assert_eq!(s.verify(&ServoLimits::default()), Ok(()));
        assert_eq!(s.tracks.len(), 12);
        for (k, t) in s.tracks.iter().enumerate() {
            assert_eq!(usize::from(t.id), k + 1);
            let (leg, joint) = (k / 3, Joint::ALL[k % 3]);
            assert_eq!(t.joint, format!("leg{leg}.{}", ["shoulder", "upper_arm", "forearm"][k % 3]));
            let spec = cfg.servos.get(joint);
            assert_eq!(t.model, spec.model.name());
            assert_eq!(t.times.len(), w.schedule.len());
            assert!((t.profile_velocity_rad_s - 45f64.to_radians()).abs() < 1e-12);
            for (g, tick) in t.goal_rad.iter().zip(&t.goal_ticks) {
                assert_eq!(*tick, spec.rad_to_ticks(*g).unwrap());
                assert!((spec.ticks_to_rad(*tick) - g).abs() <= 0.5 * spec.resolution_rad() + 1e-12);
            }
            assert_eq!(t.goal_rad[5], w.schedule.joints[5][leg].get(joint));
            assert_eq!(t.predicted_torque_nm[5], w.torques_nm[6][leg][joint.index()]);
        }
        assert_eq!(s.meta.parameters["gait_type"], 2.0);
        assert_eq!(s.meta.predicted_metrics["mean_crosstrack_m"], w.metrics.mean_crosstrack_m);
        assert_eq!(s.meta.software_version, env!("CARGO_PKG_VERSION"));
    }

    #[test]
    fn a_walk_that_breaks_a_limit_is_refused() {
        let (cfg, w) = walk();
        // A servo speed beyond the MX-106's 4.71 rad/s, forced past the gait's validation.
        let mut fast = w.clone();
        fast.schedule.servo_speed_rad_s = 6.0;
        let r = servo_schedule_from_walk(&fast, &cfg.robot, &cfg.servos, ScheduleMeta::default(), &ServoLimits::default());
        assert!(matches!(r, Err(ScheduleBuildError::Unverified(Violation::ServoSpeed { .. }))), "{r:?}");
        // Goals that jump faster than the servo can move between two commands.
        let mut jump = w.clone();
        jump.schedule.joints[10][1].beta += 0.5;
        let r = servo_schedule_from_walk(&jump, &cfg.robot, &cfg.servos, ScheduleMeta::default(), &ServoLimits::default());
        assert!(matches!(r, Err(ScheduleBuildError::Unverified(Violation::ServoSpeed { .. }))), "{r:?}");
        // A torque margin the walk's static torques exceed.
        let tight = ServoLimits { torque_margin: 0.05, ..ServoLimits::default() };
        let r = servo_schedule_from_walk(&w, &cfg.robot, &cfg.servos, ScheduleMeta::default(), &tight);
        assert!(matches!(r, Err(ScheduleBuildError::Unverified(Violation::Torque { .. }))), "{r:?}");
        // A goal beyond the joint limits (still inside the servo's register range).
        let mut bent = w.clone();
        for q in &mut bent.schedule.joints {
            q[0].alpha = 1.2; // limit ±60° = ±1.047 rad
        }
        let r = servo_schedule_from_walk(&bent, &cfg.robot, &cfg.servos, ScheduleMeta::default(), &ServoLimits::default());
        assert!(matches!(r, Err(ScheduleBuildError::Unverified(Violation::JointLimit { id: 1, .. }))), "{r:?}");
        // A goal outside the register range is a typed conversion error.
        let mut wild = w;
        wild.schedule.joints[0][3].gamma = 4.0;
        let r = servo_schedule_from_walk(&wild, &cfg.robot, &cfg.servos, ScheduleMeta::default(), &ServoLimits::default());
        assert!(matches!(r, Err(ScheduleBuildError::Servo { id: 12, .. })), "{r:?}");
    }

    fn swarm_run() -> SwarmRun {
        let controller = Controller::Impedance { params: ImpedanceParams::paper(-12.0), topology: Topology::star(3).unwrap() };
        simulate(&SwarmConfig::paper_square(controller), &mut PassThrough).unwrap()
    }

    #[test]
    fn drone_schedule_follows_the_setpoints_and_verifies() {
        let run = swarm_run();
        let s = drone_schedule_from_run(&run, &[11, 12, 13], ScheduleMeta::default(), &DroneLimits::default()).unwrap();
        assert_eq!(s.verify(&DroneLimits::default()), Ok(()));
        assert_eq!(s.tracks.len(), 3);
        assert!((s.period_s - 0.025).abs() < 1e-12);
        for (i, t) in s.tracks.iter().enumerate() {
            assert_eq!((t.follower, t.system_id), (i + 1, 11 + i as u8));
            assert_eq!(t.times[0], 0.0);
            let k = 200;
            let p = run.setpoints[i][k];
            assert_eq!(t.position[k], [p.x, p.y, p.z]);
            let v = (run.setpoints[i][k + 1] - run.setpoints[i][k - 1]) / (2.0 * 0.025);
            assert!((t.velocity[k][0] - v.x).abs() < 1e-9 && (t.velocity[k][1] - v.y).abs() < 1e-9);
        }
        assert_eq!(s.meta.predicted_metrics["overall_rms_m"], run.metrics.overall_rms);
    }

    #[test]
    fn a_run_that_breaks_a_limit_or_bad_ids_are_refused() {
        let run = swarm_run();
        let meta = ScheduleMeta::default;
        let far = DroneLimits { min_separation_m: 5.0, ..DroneLimits::default() };
        assert!(matches!(
            drone_schedule_from_run(&run, &[1, 2, 3], meta(), &far),
            Err(ScheduleBuildError::Unverified(Violation::Separation { .. }))
        ));
        let slow = DroneLimits { max_speed_m_s: 0.05, ..DroneLimits::default() };
        assert!(matches!(
            drone_schedule_from_run(&run, &[1, 2, 3], meta(), &slow),
            Err(ScheduleBuildError::Unverified(Violation::DroneSpeed { .. }))
        ));
        let limits = DroneLimits::default();
        for ids in [&[1u8, 2][..], &[1, 0, 3], &[1, 2, 1]] {
            assert!(matches!(
                drone_schedule_from_run(&run, ids, meta(), &limits),
                Err(ScheduleBuildError::SystemIds { .. })
            ));
        }
        let mut short = run;
        short.setpoints[1].pop();
        assert!(matches!(
            drone_schedule_from_run(&short, &[1, 2, 3], meta(), &limits),
            Err(ScheduleBuildError::Inconsistent { .. })
        ));
    }
}
