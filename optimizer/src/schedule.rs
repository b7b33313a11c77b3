//! Executable schedules: per-servo goal positions for the walking leader and per-follower setpoints
//! for the drones, with the metadata that produced them and a `verify` that every consumer (server,
//! CLI, hardware client) runs before anything moves.

pub mod build;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Where a schedule came from, so a run can be traced back to its request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ScheduleMeta {
    /// Named parameters that produced the schedule (SI units, angles in rad unless the name says `_deg`).
    pub parameters: BTreeMap<String, f64>,
    /// Metrics the simulator predicted for this schedule (SI units).
    pub predicted_metrics: BTreeMap<String, f64>,
    /// The seed of the simulation/optimisation run.
    pub seed: u64,
    /// `CARGO_PKG_VERSION` of the optimizer that produced it.
    pub software_version: String,
}

/// One servo's part of a [`ServoSchedule`]; every vector has one entry per command time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServoTrack {
    /// Dynamixel bus id.
    pub id: u8,
    /// Human-readable joint name, e.g. `"leg0.shoulder"`.
    pub joint: String,
    /// Servo model name, e.g. `"MX-106"`.
    pub model: String,
    /// Command times, s from the schedule start, strictly increasing.
    pub times: Vec<f64>,
    /// Goal positions, rad (joint frame, 0 = the model's zero pose).
    pub goal_rad: Vec<f64>,
    /// The same goals as the servo's raw position register value (ticks).
    pub goal_ticks: Vec<i32>,
    /// Profile velocity to program, rad/s.
    pub profile_velocity_rad_s: f64,
    /// Joint limits, rad.
    pub min_rad: f64,
    pub max_rad: f64,
    /// The servo's no-load speed, rad/s.
    pub max_speed_rad_s: f64,
    /// Static joint torque the walker predicts at each command time, N·m.
    pub predicted_torque_nm: Vec<f64>,
    /// The servo's stall torque, N·m.
    pub stall_torque_nm: f64,
}

/// The leader's joint command schedule: all 12 servos at one command period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServoSchedule {
    /// Command period, s.
    pub command_period_s: f64,
    pub tracks: Vec<ServoTrack>,
    pub meta: ScheduleMeta,
}

/// One follower's part of a [`DroneSchedule`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroneTrack {
    /// Follower index (1-based, as in the topology; the leader is 0).
    pub follower: usize,
    /// MAVLink system id to address.
    pub system_id: u8,
    /// Setpoint times, s from the schedule start, strictly increasing.
    pub times: Vec<f64>,
    /// Position setpoints in the world (ENU) frame, m.
    pub position: Vec<[f64; 3]>,
    /// Velocity feed-forward in the world (ENU) frame, m/s.
    pub velocity: Vec<[f64; 3]>,
}

/// The followers' setpoint schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroneSchedule {
    /// Setpoint period, s.
    pub period_s: f64,
    pub tracks: Vec<DroneTrack>,
    pub meta: ScheduleMeta,
}

/// Limits a servo schedule must keep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ServoLimits {
    /// Fraction of the stall torque a joint may use (default 0.8).
    pub torque_margin: f64,
    /// Fraction of the no-load speed a goal may move at (default 1.0).
    pub speed_margin: f64,
}

impl Default for ServoLimits {
    fn default() -> Self {
        Self { torque_margin: 0.8, speed_margin: 1.0 }
    }
}

/// An axis-aligned box in the world frame, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Geofence {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// Limits a drone schedule must keep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DroneLimits {
    /// Minimum distance between any two followers' setpoints, m (default 0.2).
    pub min_separation_m: f64,
    /// Maximum setpoint speed, m/s (default 1.0).
    pub max_speed_m_s: f64,
    /// Optional geofence every setpoint must stay inside.
    pub geofence: Option<Geofence>,
}

impl Default for DroneLimits {
    fn default() -> Self {
        Self { min_separation_m: 0.2, max_speed_m_s: 1.0, geofence: None }
    }
}

/// The first limit a schedule breaks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Violation {
    #[error("{what}: malformed schedule: {reason}")]
    Malformed { what: String, reason: String },
    #[error(
        "servo {id} ({joint}) at t = {t:.3} s: goal {goal_rad:.4} rad outside [{min_rad:.4}, {max_rad:.4}]"
    )]
    JointLimit { id: u8, joint: String, t: f64, goal_rad: f64, min_rad: f64, max_rad: f64 },
    #[error(
        "servo {id} ({joint}) at t = {t:.3} s: speed {speed_rad_s:.3} rad/s above {limit_rad_s:.3} rad/s"
    )]
    ServoSpeed { id: u8, joint: String, t: f64, speed_rad_s: f64, limit_rad_s: f64 },
    #[error("servo {id} ({joint}) at t = {t:.3} s: torque {torque_nm:.3} N·m above {limit_nm:.3} N·m")]
    Torque { id: u8, joint: String, t: f64, torque_nm: f64, limit_nm: f64 },
    #[error("followers {a} and {b} at t = {t:.3} s: separation {distance_m:.3} m below {limit_m:.3} m")]
    Separation { a: usize, b: usize, t: f64, distance_m: f64, limit_m: f64 },
    #[error("follower {follower} at t = {t:.3} s: speed {speed_m_s:.3} m/s above {limit_m_s:.3} m/s")]
    DroneSpeed { follower: usize, t: f64, speed_m_s: f64, limit_m_s: f64 },
    #[error(
        "follower {follower} at t = {t:.3} s: the setpoint jumps {} m in {dt_s:.3} s ({} m/s), above {limit_m_s:.3} m/s \
         (twice the speed limit)",
        swarmgear_model::shown::shown3(.step_m),
        swarmgear_model::shown::shown3(.speed_m_s)
    )]
    DroneStep { follower: usize, t: f64, step_m: f64, dt_s: f64, speed_m_s: f64, limit_m_s: f64 },
    #[error("follower {follower} at t = {t:.3} s: setpoint {position:?} outside the geofence")]
    Geofence { follower: usize, t: f64, position: [f64; 3] },
}

fn check_times(what: &str, times: &[f64], len_of_others: &[usize]) -> Result<(), Violation> {
    let malformed = |reason: String| Violation::Malformed { what: what.to_owned(), reason };
    if times.is_empty() {
        return Err(malformed("no command times".into()));
    }
    if let Some(n) = len_of_others.iter().find(|&&n| n != times.len()) {
        return Err(malformed(format!("{} times but a series of {n} values", times.len())));
    }
    for (k, w) in times.windows(2).enumerate() {
        if !(w[0].is_finite() && w[1].is_finite() && w[1] > w[0]) {
            return Err(malformed(format!(
                "time {} is not after time {} ({} then {})",
                k + 1,
                k,
                w[0],
                w[1]
            )));
        }
    }
    if !times[0].is_finite() {
        return Err(malformed("time 0 is not finite".into()));
    }
    Ok(())
}

/// A track is on its schedule's clock: from t = 0 (the builders shift a run's or a walk's times;
/// `execute` holds the first command for its pre-roll before t = 0) one `period` apart, to 0.1 %
/// (a leader log on UNIX timestamps keeps its spacing to about 4·10⁻⁶). Without this a
/// hand-edited file starting at t = 10⁹ s, or stretched to 10⁸ s between commands, verified and
/// would have held the drones or the servos at the first command for decades.
fn check_clock(what: &str, times: &[f64], period: f64) -> Result<(), Violation> {
    let malformed = |reason: String| Violation::Malformed { what: what.to_owned(), reason };
    if times[0] != 0.0 {
        return Err(malformed(format!(
            "the first command is at t = {} s; a schedule starts at 0",
            swarmgear_model::shown::shown(&times[0])
        )));
    }
    for (k, w) in times.windows(2).enumerate() {
        let step = w[1] - w[0];
        if (step - period).abs() > 1e-3 * period {
            return Err(malformed(format!(
                "step {k} lasts {} s, not the schedule's period {} s",
                swarmgear_model::shown::shown(&step),
                swarmgear_model::shown::shown(&period)
            )));
        }
    }
    Ok(())
}

impl ServoSchedule {
    /// Check joint limits, servo speed and torque; the first violation found is returned.
    pub fn verify(&self, limits: &ServoLimits) -> Result<(), Violation> {
        if !(self.command_period_s.is_finite() && self.command_period_s > 0.0) {
            return Err(Violation::Malformed {
                what: "servo schedule".into(),
                reason: format!("command period {} s is not positive", self.command_period_s),
            });
        }
        if self.tracks.is_empty() {
            return Err(Violation::Malformed {
                what: "servo schedule".into(),
                reason: "no servo tracks".into(),
            });
        }
        for track in &self.tracks {
            let what = format!("servo {} ({})", track.id, track.joint);
            check_times(
                &what,
                &track.times,
                &[track.goal_rad.len(), track.goal_ticks.len(), track.predicted_torque_nm.len()],
            )?;
            check_clock(&what, &track.times, self.command_period_s)?;
            let speed_limit = track.max_speed_rad_s * limits.speed_margin;
            if !(track.profile_velocity_rad_s.is_finite() && track.profile_velocity_rad_s > 0.0)
                || track.profile_velocity_rad_s > speed_limit
            {
                return Err(Violation::ServoSpeed {
                    id: track.id,
                    joint: track.joint.clone(),
                    t: track.times[0],
                    speed_rad_s: track.profile_velocity_rad_s,
                    limit_rad_s: speed_limit,
                });
            }
            let torque_limit = track.stall_torque_nm * limits.torque_margin;
            for k in 0..track.times.len() {
                let (t, goal) = (track.times[k], track.goal_rad[k]);
                if !goal.is_finite() || goal < track.min_rad || goal > track.max_rad {
                    return Err(Violation::JointLimit {
                        id: track.id,
                        joint: track.joint.clone(),
                        t,
                        goal_rad: goal,
                        min_rad: track.min_rad,
                        max_rad: track.max_rad,
                    });
                }
                if k > 0 {
                    let speed = (goal - track.goal_rad[k - 1]).abs() / (t - track.times[k - 1]);
                    // A relative tolerance absorbs tick-rounding of rate-limited goals.
                    if speed > speed_limit * (1.0 + 1e-9) + 1e-12 {
                        return Err(Violation::ServoSpeed {
                            id: track.id,
                            joint: track.joint.clone(),
                            t,
                            speed_rad_s: speed,
                            limit_rad_s: speed_limit,
                        });
                    }
                }
                let torque = track.predicted_torque_nm[k];
                if !torque.is_finite() || torque.abs() > torque_limit {
                    return Err(Violation::Torque {
                        id: track.id,
                        joint: track.joint.clone(),
                        t,
                        torque_nm: torque,
                        limit_nm: torque_limit,
                    });
                }
            }
        }
        Ok(())
    }
}

/// How far above the speed limit a step between consecutive drone setpoints may go before it is a
/// jump, not jitter (see [`DroneSchedule::verify`]).
pub const STEP_SPEED_FACTOR: f64 = 2.0;

impl DroneSchedule {
    /// Check setpoint speed (the velocities and the steps between positions), geofence and
    /// pairwise separation; the first violation is returned.
    ///
    /// Separation is checked at the sample instants of the first track; all tracks must share
    /// the same times (the optimizer emits them on one clock).
    pub fn verify(&self, limits: &DroneLimits) -> Result<(), Violation> {
        let malformed = |reason: String| Violation::Malformed { what: "drone schedule".into(), reason };
        if !(self.period_s.is_finite() && self.period_s > 0.0) {
            return Err(malformed(format!("period {} s is not positive", self.period_s)));
        }
        if self.tracks.is_empty() {
            return Err(malformed("no follower tracks".into()));
        }
        for track in &self.tracks {
            let what = format!("follower {}", track.follower);
            check_times(&what, &track.times, &[track.position.len(), track.velocity.len()])?;
            check_clock(&what, &track.times, self.period_s)?;
            if track.times != self.tracks[0].times {
                return Err(malformed(format!(
                    "follower {} is not on the clock of follower {}",
                    track.follower, self.tracks[0].follower
                )));
            }
            for k in 0..track.times.len() {
                let (t, p) = (track.times[k], track.position[k]);
                if p.iter().chain(track.velocity[k].iter()).any(|c| !c.is_finite()) {
                    return Err(malformed(format!(
                        "follower {} has a non-finite setpoint at t = {t:.3} s",
                        track.follower
                    )));
                }
                // The positions must not jump either: the velocity is only a feed-forward, and a
                // jump between two setpoints is what the autopilot's position loop would chase at
                // its own top speed (a corrupted or hand-edited file: 1e308 m became `inf` in the
                // f32 MAVLink field). Steps a little above the limit are the leader estimate's
                // jitter, which the velocities (checked against the limit itself) do not carry:
                // robust-square's tuned schedule steps at up to 1.11 m/s with a 1 m/s limit.
                if k > 0 {
                    let (q, dt_s) = (track.position[k - 1], t - track.times[k - 1]);
                    let step_m = (p[0] - q[0]).hypot(p[1] - q[1]).hypot(p[2] - q[2]);
                    let speed_m_s = step_m / dt_s;
                    if speed_m_s > STEP_SPEED_FACTOR * limits.max_speed_m_s {
                        return Err(Violation::DroneStep {
                            follower: track.follower,
                            t,
                            step_m,
                            dt_s,
                            speed_m_s,
                            limit_m_s: STEP_SPEED_FACTOR * limits.max_speed_m_s,
                        });
                    }
                }
                let v = track.velocity[k];
                let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                if speed > limits.max_speed_m_s {
                    return Err(Violation::DroneSpeed {
                        follower: track.follower,
                        t,
                        speed_m_s: speed,
                        limit_m_s: limits.max_speed_m_s,
                    });
                }
                if let Some(fence) = &limits.geofence
                    && (0..3).any(|i| p[i] < fence.min[i] || p[i] > fence.max[i])
                {
                    return Err(Violation::Geofence { follower: track.follower, t, position: p });
                }
            }
        }
        let times = &self.tracks[0].times;
        for (k, &t) in times.iter().enumerate() {
            for (i, a) in self.tracks.iter().enumerate() {
                for b in &self.tracks[i + 1..] {
                    let (pa, pb) = (a.position[k], b.position[k]);
                    let d =
                        ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt();
                    if d < limits.min_separation_m {
                        return Err(Violation::Separation {
                            a: a.follower,
                            b: b.follower,
                            t,
                            distance_m: d,
                            limit_m: limits.min_separation_m,
                        });
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo_track(goals: &[f64]) -> ServoTrack {
        let n = goals.len();
        ServoTrack {
            id: 1,
            joint: "leg0.shoulder".into(),
            model: "MX-28".into(),
            times: (0..n).map(|k| k as f64 * 0.025).collect(),
            goal_rad: goals.to_vec(),
            goal_ticks: goals
                .iter()
                .map(|g| 2048 + (g * 4096.0 / std::f64::consts::TAU).round() as i32)
                .collect(),
            profile_velocity_rad_s: 0.785,
            min_rad: -1.0,
            max_rad: 1.0,
            max_speed_rad_s: 5.76,
            predicted_torque_nm: vec![0.5; n],
            stall_torque_nm: 2.5,
        }
    }

    fn servo_schedule(track: ServoTrack) -> ServoSchedule {
        ServoSchedule { command_period_s: 0.025, tracks: vec![track], meta: ScheduleMeta::default() }
    }

    #[test]
    fn a_servo_schedule_within_limits_passes() {
        let s = servo_schedule(servo_track(&[0.0, 0.01, 0.02, 0.03]));
        assert_eq!(s.verify(&ServoLimits::default()), Ok(()));
        // Off its clock it is malformed: a late start, or commands not one period apart.
        let mut late = s.clone();
        late.tracks[0].times.iter_mut().for_each(|t| *t += 3600.0);
        let err = late.verify(&ServoLimits::default()).unwrap_err();
        assert!(err.to_string().contains("the first command is at t = 3600 s"), "{err}");
        let slow = ServoSchedule { command_period_s: 0.02, ..s };
        let err = slow.verify(&ServoLimits::default()).unwrap_err();
        assert!(err.to_string().contains("not the schedule's period 0.02 s"), "{err}");
    }

    #[test]
    fn each_servo_limit_is_named() {
        let limits = ServoLimits::default();
        let s = servo_schedule(servo_track(&[0.0, 0.5, 1.2]));
        assert!(matches!(s.verify(&limits), Err(Violation::ServoSpeed { .. })));
        let s = servo_schedule(servo_track(&[0.0, 0.1, 0.2, 1.05]));
        assert!(matches!(
            s.verify(&limits),
            Err(Violation::ServoSpeed { .. }) | Err(Violation::JointLimit { .. })
        ));
        let mut track = servo_track(&[0.9, 0.95, 1.0, 1.001]);
        track.max_speed_rad_s = 100.0;
        assert!(
            matches!(servo_schedule(track).verify(&limits), Err(Violation::JointLimit { t, .. }) if (t - 0.075).abs() < 1e-12)
        );
        let mut track = servo_track(&[0.0, 0.01]);
        track.predicted_torque_nm[1] = 2.1; // 0.8 × 2.5 = 2.0
        assert!(matches!(servo_schedule(track).verify(&limits), Err(Violation::Torque { .. })));
        let mut track = servo_track(&[0.0, 0.01]);
        track.times[1] = 0.0;
        assert!(matches!(servo_schedule(track).verify(&limits), Err(Violation::Malformed { .. })));
        let mut track = servo_track(&[0.0, 0.01]);
        track.goal_rad[1] = f64::NAN;
        assert!(matches!(servo_schedule(track).verify(&limits), Err(Violation::JointLimit { .. })));
    }

    fn drone_schedule(offset_b: [f64; 3], speed: f64) -> DroneSchedule {
        let times = vec![0.0, 0.1, 0.2];
        let track = |follower: usize, base: [f64; 3]| DroneTrack {
            follower,
            system_id: follower as u8,
            times: times.clone(),
            position: times.iter().map(|t| [base[0] + speed * t, base[1], base[2]]).collect(),
            velocity: vec![[speed, 0.0, 0.0]; 3],
        };
        DroneSchedule {
            period_s: 0.1,
            tracks: vec![track(1, [0.0, 0.0, 1.0]), track(2, offset_b)],
            meta: ScheduleMeta::default(),
        }
    }

    #[test]
    fn drone_limits_are_checked() {
        let limits = DroneLimits::default();
        assert_eq!(drone_schedule([0.0, 0.5, 1.0], 0.5).verify(&limits), Ok(()));
        assert!(matches!(
            drone_schedule([0.0, 0.1, 1.0], 0.5).verify(&limits),
            Err(Violation::Separation { a: 1, b: 2, .. })
        ));
        assert!(matches!(
            drone_schedule([0.0, 0.5, 1.0], 1.5).verify(&limits),
            Err(Violation::DroneSpeed { .. })
        ));
        // A jump between two setpoints whose velocities are fine: refused past twice the limit
        // (0.1 s steps, limit 1 m/s), jitter below it passes.
        let stepped = |dx: f64| {
            let mut s = drone_schedule([0.0, 0.5, 1.0], 0.5);
            s.tracks[0].position[1][0] += dx;
            s
        };
        assert_eq!(stepped(0.13).verify(&limits), Ok(()), "a 1.8 m/s step is jitter");
        assert!(matches!(
            stepped(0.17).verify(&limits),
            Err(Violation::DroneStep { follower: 1, limit_m_s: 2.0, .. })
        ));
        let jump = stepped(1e308).verify(&limits).unwrap_err();
        // Off the schedule's clock: a late start, or a step that is not the period.
        let mut late = drone_schedule([0.0, 0.5, 1.0], 0.5);
        for t in &mut late.tracks {
            t.times.iter_mut().for_each(|x| *x += 1e9);
        }
        let err = late.verify(&limits).unwrap_err();
        assert!(err.to_string().contains("the first command is at t = 1e9 s"), "{err}");
        let mut stretched = drone_schedule([0.0, 0.5, 1.0], 0.5);
        stretched.period_s = 0.025;
        let err = stretched.verify(&limits).unwrap_err();
        assert!(err.to_string().contains("step 0 lasts 0.1 s, not the schedule's period 0.025 s"), "{err}");
        assert!(jump.to_string().contains("jumps 1e308 m in 0.100 s"), "{jump}");
        let fenced =
            DroneLimits { geofence: Some(Geofence { min: [-1.0; 3], max: [1.0, 1.0, 0.9] }), ..limits };
        assert!(matches!(
            drone_schedule([0.0, 0.5, 1.0], 0.5).verify(&fenced),
            Err(Violation::Geofence { .. })
        ));
    }
}
