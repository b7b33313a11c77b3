//! The drone loop: waiting for every drone's heartbeat at start-up, then setpoints, heartbeats
//! and the link watch on their own absolute-deadline timers, and at the end (or on a stop) the
//! drones' hold and land, the land retried until each drone acknowledges it or the bound of
//! attempts is reached.
//!
//! It runs on its own thread: a hanging servo bus cannot delay a setpoint.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use swarmgear_optimizer::schedule::DroneSchedule;

use super::summary::LandReport;
use super::{Clock, LoopEnd, Shared, drone_setpoint_at};
use crate::hardware::telemetry::{Record, Telemetry};
use crate::hardware::timing::{FixedRate, JitterRecorder, sleep_until};
use crate::hardware::{DroneLink, ExecuteOptions, Fault, LandAck, NedSetpoint, enu_to_ned};

/// The drone side of one run.
pub(super) struct DroneLoop<'a> {
    schedule: &'a DroneSchedule,
    link: &'a mut dyn DroneLink,
    options: &'a ExecuteOptions,
    /// Last commanded ENU position per drone.
    commanded: Vec<[f64; 3]>,
    pub(super) jitter: JitterRecorder,
    pub(super) setpoints: u64,
    /// Setpoint deadlines skipped because the loop was more than a period late.
    pub(super) ticks_missed: u64,
    pub(super) heartbeats: u64,
    pub(super) max_error_m: f64,
    /// Σ |setpoint − measured|², m², and the number of terms, for the RMS deviation.
    pub(super) sq_error: (f64, u64),
    pub(super) land: Vec<LandReport>,
    pub(super) telemetry_error: Option<String>,
}

impl<'a> DroneLoop<'a> {
    pub(super) fn new(
        schedule: &'a DroneSchedule,
        link: &'a mut dyn DroneLink,
        options: &'a ExecuteOptions,
    ) -> Self {
        Self {
            commanded: schedule.tracks.iter().map(|t| t.position[0]).collect(),
            schedule,
            link,
            options,
            jitter: JitterRecorder::with_capacity(1 << 14),
            setpoints: 0,
            ticks_missed: 0,
            heartbeats: 0,
            max_error_m: 0.0,
            sq_error: (0.0, 0),
            land: Vec::new(),
            telemetry_error: None,
        }
    }

    /// Send heartbeats until every drone has sent one, or give up after `link_wait_s`.
    pub(super) fn wait_for_links(&mut self, abort: &AtomicBool) -> Result<(), Fault> {
        let start = Instant::now();
        let mut beat = FixedRate::new(start, Duration::from_secs_f64(1.0 / self.options.heartbeat_rate_hz));
        loop {
            if abort.load(Ordering::Relaxed) {
                return Err(Fault::UserAbort);
            }
            let now = Instant::now();
            if beat.poll(now).is_some() {
                self.link.send_heartbeat()?;
                self.heartbeats += 1;
            }
            self.link.poll()?;
            let missing =
                self.schedule.tracks.iter().find(|t| self.link.last_heartbeat(t.system_id).is_none());
            let Some(missing) = missing else { return Ok(()) };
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

    /// Run to the end (or a stop), then hold and land; returns the stop's failures.
    pub(super) fn run(
        &mut self,
        clock: &Clock,
        end_at: Instant,
        shared: &Shared<'_>,
        telemetry: &Mutex<&mut Telemetry>,
    ) -> Vec<Fault> {
        if let Err(cause) = self.command_loop(clock, end_at, shared, telemetry) {
            shared.report(cause);
        }
        // Completed or stopped, the drones hold where they are and land.
        self.hold_and_land(clock)
    }

    fn command_loop(
        &mut self,
        clock: &Clock,
        end_at: Instant,
        shared: &Shared<'_>,
        telemetry: &Mutex<&mut Telemetry>,
    ) -> Result<LoopEnd, Fault> {
        let o = self.options;
        let period = Duration::from_secs_f64(1.0 / o.setpoint_rate_hz);
        let mut setpoint = FixedRate::new(clock.t_start, period);
        let mut beat = FixedRate::new(clock.t_start, Duration::from_secs_f64(1.0 / o.heartbeat_rate_hz));
        let link_timeout = Duration::from_secs_f64(o.link_timeout_s);
        loop {
            if let Some(end) = shared.check()? {
                return Ok(end);
            }
            let now = Instant::now();
            self.link.poll()?;
            for t in &self.schedule.tracks {
                let silent = self
                    .link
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
            // The last tick is the first one at or after the schedule's end.
            if setpoint.deadline() > end_at + period {
                return Ok(LoopEnd::Completed);
            }
            if let Some((k, late)) = setpoint.poll(now) {
                self.jitter.record(late);
                self.ticks_missed += setpoint.index() - k - 1;
                // Stamped with the tick's deadline: the setpoint's own time on the period grid.
                self.send_setpoints(clock, clock.sched_time(now - late), now - late, telemetry)?;
            }
            if beat.poll(now).is_some() {
                self.link.send_heartbeat()?;
                self.heartbeats += 1;
            }
            // Wake for the earliest deadline, but at least every 10 ms to watch the links.
            let next =
                setpoint.deadline().min(beat.deadline()).min(Instant::now() + Duration::from_millis(10));
            sleep_until(next);
        }
    }

    fn send_setpoints(
        &mut self,
        clock: &Clock,
        t: f64,
        deadline: Instant,
        telemetry: &Mutex<&mut Telemetry>,
    ) -> Result<(), Fault> {
        let stamp = clock.stamp_ms(deadline);
        for (i, track) in self.schedule.tracks.iter().enumerate() {
            let (p, v) = drone_setpoint_at(track, t);
            let sp = NedSetpoint { position: enu_to_ned(p), velocity: enu_to_ned(v) };
            self.link.send_setpoint(track.system_id, stamp, &sp)?;
            self.setpoints += 1;
            self.commanded[i] = p;
            let meas = self.link.measurement(track.system_id).map(|m| m.position_enu);
            if let Some(m) = meas {
                let d = ((m[0] - p[0]).powi(2) + (m[1] - p[1]).powi(2) + (m[2] - p[2]).powi(2)).sqrt();
                self.max_error_m = self.max_error_m.max(d);
                self.sq_error.0 += d * d;
                self.sq_error.1 += 1;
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
            let written = telemetry.lock().unwrap_or_else(std::sync::PoisonError::into_inner).write(&row);
            if let Err(e) = written {
                self.telemetry_error.get_or_insert(e.to_string());
            }
        }
        Ok(())
    }

    /// Per drone a hold setpoint (here, zero velocity) and the land command; then the land is
    /// re-sent every `land_retry_s` to each drone that has not acknowledged it, up to
    /// `land_attempts` in all. Nothing else is sent.
    fn hold_and_land(&mut self, clock: &Clock) -> Vec<Fault> {
        let mut errors = Vec::new();
        let stamp = clock.stamp_ms(Instant::now());
        let n = self.schedule.tracks.len();
        let mut attempts = vec![0u32; n];
        for (i, track) in self.schedule.tracks.iter().enumerate() {
            let here = self.link.measurement(track.system_id).map_or(self.commanded[i], |m| m.position_enu);
            let hold = NedSetpoint { position: enu_to_ned(here), velocity: [0.0; 3] };
            errors.extend(self.link.send_setpoint(track.system_id, stamp, &hold).err());
            errors.extend(self.link.send_land(track.system_id).err());
            attempts[i] = 1;
        }
        let retry = Duration::from_secs_f64(self.options.land_retry_s);
        let mut next = Instant::now() + retry;
        loop {
            if let Err(e) = self.link.poll() {
                errors.push(e);
                break;
            }
            let unacked: Vec<usize> =
                (0..n).filter(|&i| self.link.land_ack(self.schedule.tracks[i].system_id).is_none()).collect();
            if unacked.is_empty() {
                break;
            }
            if Instant::now() >= next {
                let mut sent = false;
                for i in unacked {
                    if attempts[i] >= self.options.land_attempts {
                        continue;
                    }
                    errors.extend(self.link.send_land(self.schedule.tracks[i].system_id).err());
                    attempts[i] += 1;
                    sent = true;
                }
                // After the last attempt's wait, stop waiting.
                if !sent {
                    break;
                }
                next += retry;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        for (i, track) in self.schedule.tracks.iter().enumerate() {
            let ack = self.link.land_ack(track.system_id);
            match &ack {
                None => errors
                    .push(Fault::LandNotAcknowledged { system_id: track.system_id, attempts: attempts[i] }),
                Some(LandAck::Refused { result }) => {
                    errors.push(Fault::LandRefused { system_id: track.system_id, result: result.clone() })
                }
                Some(LandAck::Accepted) => {}
            }
            self.land.push(LandReport { system_id: track.system_id, attempts: attempts[i], ack });
        }
        errors
    }
}
