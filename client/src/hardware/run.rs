//! The execution loop: start-up checks, the multi-rate command loop on absolute deadlines,
//! run-time fault detection and the safe stop after which nothing else is sent.
//!
//! Timeline: start-up (ping + model check, configure, wait for every drone's heartbeat, torque
//! on) at `t_start`; the schedule's t = 0 is `t_start + prestream_s` when drones take part (the
//! servos move to their first goal during the pre-stream, the drones hold their first setpoint).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use swarmgear_optimizer::schedule::{DroneSchedule, DroneTrack, ServoSchedule};

mod summary;
pub use summary::{RunOutcome, RunSummary};

use super::protocol2::{self as p2};
use super::telemetry::{Record, Telemetry};
use super::timing::{FixedRate, JitterRecorder, sleep_until};
use super::{
    DroneLink, ExecuteOptions, Fault, HardwareError, NedSetpoint, ServoAbortAction, ServoBus, ServoState,
    enu_to_ned, preflight,
};

/// Index of the goal a zero-order hold sends at schedule time `t`, s: the latest sample whose
/// time has come, or the first one before the schedule starts.
pub fn goal_index(times: &[f64], t: f64) -> usize {
    // The tolerance keeps a tick that lands on a sample time from rounding to the previous one.
    times.partition_point(|&x| x <= t + 1e-9).saturating_sub(1)
}

/// The ENU setpoint `(position, velocity)` of `track` at schedule time `t`, s: linear
/// interpolation between samples; before the start and after the end the first/last position
/// with zero velocity (a hover, as the pre-stream and the end require).
pub fn drone_setpoint_at(track: &DroneTrack, t: f64) -> ([f64; 3], [f64; 3]) {
    let times = &track.times;
    let last = times.len() - 1;
    if t <= times[0] {
        return (track.position[0], [0.0; 3]);
    }
    if t >= times[last] {
        return (track.position[last], [0.0; 3]);
    }
    let c = goal_index(times, t).min(last - 1);
    let a = ((t - times[c]) / (times[c + 1] - times[c])).clamp(0.0, 1.0);
    let lerp = |x: [f64; 3], y: [f64; 3]| {
        [x[0] + a * (y[0] - x[0]), x[1] + a * (y[1] - x[1]), x[2] + a * (y[2] - x[2])]
    };
    (lerp(track.position[c], track.position[c + 1]), lerp(track.velocity[c], track.velocity[c + 1]))
}

/// Run verified schedules on the given transports. `servos` needs `bus`, `drones` needs `link`.
pub fn run<'a>(
    servos: Option<&'a ServoSchedule>,
    drones: Option<&'a DroneSchedule>,
    bus: Option<&'a mut dyn ServoBus>,
    link: Option<&'a mut dyn DroneLink>,
    options: &'a ExecuteOptions,
    abort: &'a AtomicBool,
    telemetry: &mut Telemetry,
) -> Result<RunSummary, HardwareError> {
    preflight(servos, drones, options)?;
    let servo = match (servos, bus) {
        (Some(s), Some(b)) => Some((s, b)),
        (Some(_), None) => {
            return Err(HardwareError::InvalidOption {
                field: "servo bus",
                reason: "a servo schedule needs a servo bus".into(),
            });
        }
        (None, _) => None,
    };
    let drone = match (drones, link) {
        (Some(d), Some(l)) => Some((d, l)),
        (Some(_), None) => {
            return Err(HardwareError::InvalidOption {
                field: "drone link",
                reason: "a drone schedule needs a drone link".into(),
            });
        }
        (None, _) => None,
    };
    let mut exec = Exec::new(servo, drone, options, abort);
    exec.start_up().map_err(HardwareError::Startup)?;
    let result = exec.command_loop(telemetry);
    let outcome = match result {
        Ok(()) => {
            let stop_errors = exec.finish_drones();
            if stop_errors.is_empty() {
                RunOutcome::Completed
            } else {
                RunOutcome::SafeStopped {
                    cause: stop_errors[0].clone(),
                    at_s: exec.sched_time(Instant::now()),
                    stop_errors,
                }
            }
        }
        Err(cause) => {
            let at_s = exec.sched_time(Instant::now());
            let cause = exec.explain(cause);
            let stop_errors = exec.safe_stop();
            RunOutcome::SafeStopped { cause, at_s, stop_errors }
        }
    };
    let mut summary = std::mem::replace(&mut exec.summary, RunSummary::empty(RunOutcome::DryRun));
    summary.outcome = outcome;
    summary.duration_s = exec.t_start.elapsed().as_secs_f64();
    summary.servo_jitter = exec.servo_jitter.stats();
    summary.setpoint_jitter = exec.setpoint_jitter.stats();
    summary.telemetry_rows = telemetry.rows();
    if let Err(e) = telemetry.finish() {
        summary.telemetry_error.get_or_insert(e.to_string());
    }
    Ok(summary)
}

struct Exec<'a> {
    servo: Option<(&'a ServoSchedule, &'a mut dyn ServoBus)>,
    drone: Option<(&'a DroneSchedule, &'a mut dyn DroneLink)>,
    options: &'a ExecuteOptions,
    abort: &'a AtomicBool,
    ids: Vec<u8>,
    goals: Vec<(u8, i32)>,
    states: Vec<ServoState>,
    /// Last measured position per servo, ticks (the hold target of a safe stop).
    present: Vec<Option<i32>>,
    /// Last commanded ENU position per drone.
    commanded: Vec<[f64; 3]>,
    t_start: Instant,
    t_zero: Instant,
    servo_jitter: JitterRecorder,
    setpoint_jitter: JitterRecorder,
    summary: RunSummary,
}

impl<'a> Exec<'a> {
    fn new(
        servo: Option<(&'a ServoSchedule, &'a mut dyn ServoBus)>,
        drone: Option<(&'a DroneSchedule, &'a mut dyn DroneLink)>,
        options: &'a ExecuteOptions,
        abort: &'a AtomicBool,
    ) -> Self {
        let ids: Vec<u8> =
            servo.as_ref().map(|(s, _)| s.tracks.iter().map(|t| t.id).collect()).unwrap_or_default();
        let n = ids.len();
        let commanded =
            drone.as_ref().map(|(d, _)| d.tracks.iter().map(|t| t.position[0]).collect()).unwrap_or_default();
        // Until the first Sync Write, the first goal is what the servos are about to get.
        let goals = servo
            .as_ref()
            .map(|(s, _)| s.tracks.iter().map(|t| (t.id, t.goal_ticks[0])).collect())
            .unwrap_or_default();
        let now = Instant::now();
        Self {
            servo,
            drone,
            options,
            abort,
            goals,
            states: vec![ServoState::default(); n],
            present: vec![None; n],
            ids,
            commanded,
            t_start: now,
            t_zero: now,
            servo_jitter: JitterRecorder::with_capacity(1 << 14),
            setpoint_jitter: JitterRecorder::with_capacity(1 << 14),
            summary: RunSummary::empty(RunOutcome::Completed),
        }
    }

    fn sched_time(&self, at: Instant) -> f64 {
        if at >= self.t_zero { (at - self.t_zero).as_secs_f64() } else { -(self.t_zero - at).as_secs_f64() }
    }

    /// Everything before the first motion; a failure here leaves torque off and nothing moving.
    fn start_up(&mut self) -> Result<(), Fault> {
        if let Some((schedule, bus)) = self.servo.as_mut() {
            for t in &schedule.tracks {
                let found = bus.ping(t.id)?;
                // Checked in preflight; a missing model cannot reach this point.
                let expected = p2::model_number(&t.model).unwrap_or(0);
                if found != expected {
                    return Err(Fault::WrongModel { id: t.id, model: t.model.clone(), expected, found });
                }
                let status = bus.hardware_error_status(t.id)?;
                if status != 0 {
                    return Err(Fault::HardwareError { id: t.id, status });
                }
                bus.configure(t.id, p2::profile_velocity_raw(t.profile_velocity_rad_s))?;
            }
            // One reading before torque on: a hot servo is refused, and a safe stop before the
            // first in-loop reading holds where the servos really are.
            bus.read_states(&self.ids, &mut self.states)?;
            for (k, st) in self.states.iter().enumerate() {
                if st.temperature_c > self.options.max_temperature_c {
                    return Err(Fault::Overheat {
                        id: st.id,
                        temperature_c: st.temperature_c,
                        limit_c: self.options.max_temperature_c,
                    });
                }
                self.present[k] = Some(st.present_ticks);
            }
        }
        if let Some((schedule, link)) = self.drone.as_mut() {
            let start = Instant::now();
            let mut beat =
                FixedRate::new(start, Duration::from_secs_f64(1.0 / self.options.heartbeat_rate_hz));
            loop {
                if self.abort.load(Ordering::Relaxed) {
                    return Err(Fault::UserAbort);
                }
                let now = Instant::now();
                if beat.poll(now).is_some() {
                    link.send_heartbeat()?;
                    self.summary.heartbeats_sent += 1;
                }
                link.poll()?;
                let missing = schedule.tracks.iter().find(|t| link.last_heartbeat(t.system_id).is_none());
                let Some(missing) = missing else { break };
                let waited = (now - start).as_secs_f64();
                if waited > self.options.link_wait_s {
                    return Err(Fault::DroneLinkTimeout {
                        system_id: missing.system_id,
                        silent_s: waited,
                        limit_s: self.options.link_wait_s,
                    });
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        if let Some((_, bus)) = self.servo.as_mut() {
            bus.set_torque(&self.ids, true)?;
        }
        self.t_start = Instant::now();
        let prestream = if self.drone.is_some() { self.options.prestream_s } else { 0.0 };
        self.t_zero = self.t_start + Duration::from_secs_f64(prestream);
        Ok(())
    }

    fn command_loop(&mut self, telemetry: &mut Telemetry) -> Result<(), Fault> {
        let o = self.options;
        let t0 = self.t_start;
        let servo_period = self.servo.as_ref().map(|(s, _)| s.command_period_s);
        let mut cmd = servo_period.map(|p| FixedRate::new(t0, Duration::from_secs_f64(p)));
        let read_period = servo_period.map(|p| (1.0 / o.servo_read_rate_hz).max(p));
        let mut read = read_period.map(|p| FixedRate::new(t0, Duration::from_secs_f64(p)));
        let mut setpoint = self
            .drone
            .as_ref()
            .map(|_| FixedRate::new(t0, Duration::from_secs_f64(1.0 / o.setpoint_rate_hz)));
        let mut beat = self
            .drone
            .as_ref()
            .map(|_| FixedRate::new(t0, Duration::from_secs_f64(1.0 / o.heartbeat_rate_hz)));
        let servo_end = self
            .servo
            .as_ref()
            .map(|(s, _)| s.tracks.iter().map(|t| t.times[t.times.len() - 1]).fold(0.0, f64::max));
        let drone_end = self.drone.as_ref().map(|(d, _)| d.tracks[0].times[d.tracks[0].times.len() - 1]);
        let end = servo_end.into_iter().chain(drone_end).fold(0.0, f64::max);
        let end_at = self.t_zero + Duration::from_secs_f64(end);
        let link_timeout = Duration::from_secs_f64(o.link_timeout_s);
        loop {
            if self.abort.load(Ordering::Relaxed) {
                return Err(Fault::UserAbort);
            }
            let now = Instant::now();
            if let Some((schedule, link)) = self.drone.as_mut() {
                link.poll()?;
                for t in &schedule.tracks {
                    let silent = link
                        .last_heartbeat(t.system_id)
                        .map_or(Duration::MAX, |h| now.saturating_duration_since(h));
                    if silent > link_timeout {
                        return Err(Fault::DroneLinkTimeout {
                            system_id: t.system_id,
                            silent_s: silent.as_secs_f64().min(1e9),
                            limit_s: o.link_timeout_s,
                        });
                    }
                }
            }
            // The last tick is the first one at or after the schedule's end.
            let mut pending = false;
            if let Some(r) = cmd.as_mut() {
                pending |= r.deadline() <= end_at + r_period(servo_period);
                if let Some((_, late)) = r.poll(now).filter(|_| pending) {
                    self.servo_jitter.record(late);
                    self.send_goals(self.sched_time(now - late))?;
                }
            }
            if let Some(r) = read.as_mut()
                && r.poll(now).is_some()
            {
                self.read_servos(telemetry)?;
            }
            if let Some(r) = setpoint.as_mut() {
                let p = 1.0 / o.setpoint_rate_hz;
                let active = r.deadline() <= end_at + Duration::from_secs_f64(p);
                pending |= active;
                if let Some((_, late)) = r.poll(now).filter(|_| active) {
                    self.setpoint_jitter.record(late);
                    self.send_setpoints(self.sched_time(now - late), now, telemetry)?;
                }
            }
            if let Some(r) = beat.as_mut()
                && r.poll(now).is_some()
                && let Some((_, link)) = self.drone.as_mut()
            {
                link.send_heartbeat()?;
                self.summary.heartbeats_sent += 1;
            }
            if !pending {
                return Ok(());
            }
            // Wake for the earliest deadline, but at least every 10 ms to watch links and abort.
            let next = [cmd.as_ref(), read.as_ref(), setpoint.as_ref(), beat.as_ref()]
                .into_iter()
                .flatten()
                .map(FixedRate::deadline)
                .min()
                .unwrap_or(now)
                .min(Instant::now() + Duration::from_millis(10));
            sleep_until(next);
        }
    }

    fn send_goals(&mut self, t: f64) -> Result<(), Fault> {
        let Some((schedule, bus)) = self.servo.as_mut() else { return Ok(()) };
        for (k, track) in schedule.tracks.iter().enumerate() {
            self.goals[k] = (track.id, track.goal_ticks[goal_index(&track.times, t)]);
        }
        bus.write_goals(&self.goals)?;
        self.summary.servo_commands += 1;
        Ok(())
    }

    fn read_servos(&mut self, telemetry: &mut Telemetry) -> Result<(), Fault> {
        let t = self.sched_time(Instant::now());
        let Some((_, bus)) = self.servo.as_mut() else { return Ok(()) };
        bus.read_states(&self.ids, &mut self.states)?;
        self.summary.servo_reads += 1;
        for (k, s) in self.states.iter().enumerate() {
            self.present[k] = Some(s.present_ticks);
            if s.alert {
                let status = bus.hardware_error_status(s.id)?;
                return Err(if status != 0 {
                    Fault::HardwareError { id: s.id, status }
                } else {
                    Fault::HardwareAlert { id: s.id }
                });
            }
            if s.temperature_c > self.options.max_temperature_c {
                return Err(Fault::Overheat {
                    id: s.id,
                    temperature_c: s.temperature_c,
                    limit_c: self.options.max_temperature_c,
                });
            }
            let goal = self.goals[k].1;
            let (goal_rad, present_rad) = (p2::ticks_to_rad(goal), p2::ticks_to_rad(s.present_ticks));
            self.summary.max_servo_error_rad =
                self.summary.max_servo_error_rad.max((goal_rad - present_rad).abs());
            let row = Record {
                t_s: t,
                kind: "servo",
                id: s.id,
                cmd: [goal_rad, 0.0, 0.0],
                meas: Some([present_rad, 0.0, 0.0]),
                goal_ticks: Some(goal),
                present_ticks: Some(s.present_ticks),
                load_raw: Some(s.load_raw),
                voltage_v: Some(s.voltage_v),
                temperature_c: Some(s.temperature_c),
            };
            if let Err(e) = telemetry.write(&row) {
                self.summary.telemetry_error.get_or_insert(e.to_string());
            }
        }
        Ok(())
    }

    fn send_setpoints(&mut self, t: f64, now: Instant, telemetry: &mut Telemetry) -> Result<(), Fault> {
        let stamp = u32::try_from((now - self.t_start).as_millis()).unwrap_or(u32::MAX);
        let Some((schedule, link)) = self.drone.as_mut() else { return Ok(()) };
        for (i, track) in schedule.tracks.iter().enumerate() {
            let (p, v) = drone_setpoint_at(track, t);
            let sp = NedSetpoint { position: enu_to_ned(p), velocity: enu_to_ned(v) };
            link.send_setpoint(track.system_id, stamp, &sp)?;
            self.summary.setpoints_sent += 1;
            self.commanded[i] = p;
            let meas = link.measurement(track.system_id).map(|m| m.position_enu);
            if let Some(m) = meas {
                let d = ((m[0] - p[0]).powi(2) + (m[1] - p[1]).powi(2) + (m[2] - p[2]).powi(2)).sqrt();
                self.summary.max_drone_error_m = self.summary.max_drone_error_m.max(d);
            }
            let row = Record {
                t_s: t,
                kind: "drone",
                id: track.system_id,
                cmd: p,
                meas,
                goal_ticks: None,
                present_ticks: None,
                load_raw: None,
                voltage_v: None,
                temperature_c: None,
            };
            if let Err(e) = telemetry.write(&row) {
                self.summary.telemetry_error.get_or_insert(e.to_string());
            }
        }
        Ok(())
    }

    /// Replace a bare alert by the Hardware Error Status bits behind it, when they can be read.
    fn explain(&mut self, cause: Fault) -> Fault {
        let (Fault::HardwareAlert { id }, Some((_, bus))) = (&cause, self.servo.as_mut()) else {
            return cause;
        };
        match bus.hardware_error_status(*id) {
            Ok(status) if status != 0 => Fault::HardwareError { id: *id, status },
            _ => cause,
        }
    }

    /// Hold (or torque off) every servo, hold and land every drone; then the caller sends nothing.
    fn safe_stop(&mut self) -> Vec<Fault> {
        let mut errors = Vec::new();
        if let Some((_, bus)) = self.servo.as_mut() {
            let r = match self.options.abort_action {
                ServoAbortAction::Hold => {
                    for (k, g) in self.goals.iter_mut().enumerate() {
                        // Without a reading yet, the last goal sent is the best hold target.
                        if let Some(p) = self.present[k] {
                            g.1 = p.clamp(0, p2::MAX_POSITION_TICK);
                        }
                    }
                    bus.write_goals(&self.goals)
                }
                ServoAbortAction::TorqueOff => bus.set_torque(&self.ids, false),
            };
            errors.extend(r.err());
        }
        errors.extend(self.stop_drones());
        errors
    }

    /// After a completed schedule the drones hold their last setpoint and land.
    fn finish_drones(&mut self) -> Vec<Fault> {
        self.stop_drones()
    }

    fn stop_drones(&mut self) -> Vec<Fault> {
        let mut errors = Vec::new();
        let stamp = u32::try_from(self.t_start.elapsed().as_millis()).unwrap_or(u32::MAX);
        if let Some((schedule, link)) = self.drone.as_mut() {
            for (i, track) in schedule.tracks.iter().enumerate() {
                let here = link.measurement(track.system_id).map_or(self.commanded[i], |m| m.position_enu);
                let hold = NedSetpoint { position: enu_to_ned(here), velocity: [0.0; 3] };
                errors.extend(link.send_setpoint(track.system_id, stamp, &hold).err());
                errors.extend(link.send_land(track.system_id).err());
            }
        }
        errors
    }
}

fn r_period(p: Option<f64>) -> Duration {
    Duration::from_secs_f64(p.unwrap_or(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_order_hold_and_interpolation() {
        let times = [0.0, 0.1, 0.2];
        assert_eq!(goal_index(&times, -1.0), 0);
        assert_eq!(goal_index(&times, 0.0999999999999), 1);
        assert_eq!(goal_index(&times, 0.15), 1);
        assert_eq!(goal_index(&times, 5.0), 2);
        let track = DroneTrack {
            follower: 1,
            system_id: 2,
            times: times.to_vec(),
            position: vec![[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.3, 0.0, 1.0]],
            velocity: vec![[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
        };
        assert_eq!(drone_setpoint_at(&track, -0.5), ([0.0, 0.0, 1.0], [0.0; 3]));
        let (p, v) = drone_setpoint_at(&track, 0.15);
        assert!((p[0] - 0.2).abs() < 1e-12 && (v[0] - 1.5).abs() < 1e-12);
        assert_eq!(drone_setpoint_at(&track, 0.2), ([0.3, 0.0, 1.0], [0.0; 3]));
    }
}
