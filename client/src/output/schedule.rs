//! Simulated runs → executable schedules: the followers' filtered setpoints become a
//! [`DroneSchedule`], a walk's joint commands a 12-servo [`ServoSchedule`]; both are verified before
//! they are returned, so nothing the CLI writes would be refused by the hardware client.

use swarmgear_model::leg::Joint;
use swarmgear_model::swarm::SwarmRun;
use swarmgear_model::walker::{WalkResult, WalkerConfig};
use swarmgear_optimizer::schedule::{
    DroneLimits, DroneSchedule, DroneTrack, ScheduleMeta, ServoLimits, ServoSchedule, ServoTrack, Violation,
};

/// Why a schedule could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ScheduleError {
    /// The schedule breaks a limit (the first violation).
    #[error("the schedule breaks a limit: {0}")]
    Violation(#[from] Violation),
    /// A joint goal is outside its servo's register range.
    #[error("servo {id} ({joint}): {message}")]
    Servo {
        /// Bus id.
        id: u8,
        /// Joint name.
        joint: String,
        /// The servo model's message.
        message: String,
    },
    /// More followers than MAVLink system ids.
    #[error("{followers} followers do not fit in MAVLink system ids 2..=255")]
    TooManyFollowers {
        /// Follower count.
        followers: usize,
    },
}

/// The followers' setpoints of a run, with velocity feed-forward by central differences, verified
/// against `limits`. Follower i (0-based) is track `follower = i + 1`, MAVLink system id `i + 2`
/// (id 1 is the leader).
pub fn drone_schedule(run: &SwarmRun, meta: ScheduleMeta, limits: &DroneLimits) -> Result<DroneSchedule, ScheduleError> {
    let n = run.setpoints.len();
    if n > 254 {
        return Err(ScheduleError::TooManyFollowers { followers: n });
    }
    let period_s = if run.times.len() > 1 { run.times[1] - run.times[0] } else { 0.0 };
    let tracks = run
        .setpoints
        .iter()
        .enumerate()
        .map(|(i, sp)| {
            let m = sp.len();
            let velocity = (0..m)
                .map(|k| {
                    let (a, b) = (k.saturating_sub(1), (k + 1).min(m - 1));
                    let dt = run.times[b] - run.times[a];
                    if dt > 0.0 {
                        let v = (sp[b] - sp[a]) / dt;
                        [v.x, v.y, v.z]
                    } else {
                        [0.0; 3]
                    }
                })
                .collect();
            DroneTrack {
                follower: i + 1,
                system_id: (i + 2) as u8,
                times: run.times.clone(),
                position: sp.iter().map(|p| [p.x, p.y, p.z]).collect(),
                velocity,
            }
        })
        .collect();
    let schedule = DroneSchedule { period_s, tracks, meta };
    schedule.verify(limits)?;
    Ok(schedule)
}

/// The walk's commanded joint goals for all 12 servos (id = 3·leg + joint + 1, joint names
/// `leg<i>.<joint>`), with the walker's predicted static torque per command, verified against the
/// walker's torque margin and the servos' no-load speeds.
pub fn servo_schedule(walk: &WalkResult, cfg: &WalkerConfig, meta: ScheduleMeta) -> Result<ServoSchedule, ScheduleError> {
    let s = &walk.schedule;
    let mut tracks = Vec::with_capacity(12);
    for leg in 0..4 {
        for joint in Joint::ALL {
            let spec = cfg.servos.get(joint);
            let limits = cfg.robot.leg.limits.get(joint);
            let id = (3 * leg + joint.index() + 1) as u8;
            let name = format!("leg{leg}.{}", joint.name());
            let goal_rad: Vec<f64> = s.joints.iter().map(|q| q[leg].get(joint)).collect();
            let goal_ticks = goal_rad
                .iter()
                .map(|&a| spec.rad_to_ticks(a))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| ScheduleError::Servo { id, joint: name.clone(), message: e.to_string() })?;
            // Sample k + 1 of the walk holds what command k produced.
            let last = walk.torques_nm.len().saturating_sub(1);
            let predicted_torque_nm =
                (0..goal_rad.len()).map(|k| walk.torques_nm.get((k + 1).min(last)).map_or(0.0, |t| t[leg][joint.index()])).collect();
            tracks.push(ServoTrack {
                id,
                joint: name,
                model: spec.model.name().to_owned(),
                times: s.times.clone(),
                goal_rad,
                goal_ticks,
                profile_velocity_rad_s: s.servo_speed_rad_s,
                min_rad: limits.min.max(spec.min_rad()),
                max_rad: limits.max.min(spec.max_rad()),
                max_speed_rad_s: spec.no_load_speed_rad_s,
                predicted_torque_nm,
                stall_torque_nm: spec.stall_torque_nm,
            });
        }
    }
    let schedule = ServoSchedule { command_period_s: s.command_period_s, tracks, meta };
    schedule.verify(&ServoLimits { torque_margin: cfg.torque_margin, speed_margin: 1.0 })?;
    Ok(schedule)
}
