//! The execution: start-up checks, then two loops, each on its own thread with its own
//! absolute-deadline timers: the servo loop ([`servo_loop`]: Goal Position Sync Writes, state
//! Sync Reads) and the drone loop ([`drone_loop`]: setpoints, heartbeats, link watch). A servo
//! that is slow to answer delays only the servo loop, a slow link only the drone loop. The
//! first fault either loop meets (or the operator's abort) is reported to both through a
//! shared stop flag; each loop then sends its own part of the safe stop and nothing else.
//!
//! Timeline: start-up (ping + model check, configure, arm the Bus Watchdog, wait for every
//! drone's heartbeat, torque on) at `t_start`; the schedule's t = 0 is `t_start + prestream_s`
//! when drones take part (the servos move to their first goal during the pre-stream, the
//! drones hold their first setpoint).

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use swarmgear_optimizer::schedule::{DroneSchedule, DroneTrack, ServoSchedule};

mod drone_loop;
mod servo_loop;
mod summary;
pub use summary::{LandReport, RunOutcome, RunSummary};

use super::telemetry::Telemetry;
use super::{DroneLink, ExecuteOptions, Fault, HardwareError, ServoBus, preflight};
use drone_loop::DroneLoop;
use servo_loop::ServoLoop;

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
    let mut servo = match (servos, bus) {
        (Some(s), Some(b)) => Some(ServoLoop::new(s, b, options)),
        (Some(_), None) => {
            return Err(HardwareError::InvalidOption {
                field: "servo bus",
                reason: "a servo schedule needs a servo bus".into(),
            });
        }
        (None, _) => None,
    };
    let mut drone = match (drones, link) {
        (Some(d), Some(l)) => Some(DroneLoop::new(d, l, options)),
        (Some(_), None) => {
            return Err(HardwareError::InvalidOption {
                field: "drone link",
                reason: "a drone schedule needs a drone link".into(),
            });
        }
        (None, _) => None,
    };
    // Start-up is sequential: nothing moves before every part is ready.
    let started = (|| {
        if let Some(s) = servo.as_mut() {
            s.start_up()?;
        }
        if let Some(d) = drone.as_mut() {
            d.wait_for_links(abort)?;
        }
        if let Some(s) = servo.as_mut() {
            s.torque_on()?;
        }
        Ok(())
    })();
    started.map_err(HardwareError::Startup)?;

    let t_start = Instant::now();
    let prestream = if drone.is_some() { options.prestream_s } else { 0.0 };
    let clock = Clock { t_start, t_zero: t_start + Duration::from_secs_f64(prestream) };
    let servo_end = servos.map(|s| s.tracks.iter().map(|t| t.times[t.times.len() - 1]).fold(0.0, f64::max));
    let drone_end = drones.map(|d| d.tracks[0].times[d.tracks[0].times.len() - 1]);
    let end = servo_end.into_iter().chain(drone_end).fold(0.0, f64::max);
    // Both loops run to the later end: the servos keep being commanded (and watched) while
    // the drones finish, and the other way round.
    let end_at = clock.t_zero + Duration::from_secs_f64(end);
    let shared = Shared { abort, stop: AtomicBool::new(false), first: Mutex::new(None) };
    let cell = Mutex::new(&mut *telemetry);
    let (servo_errors, drone_errors) = std::thread::scope(|scope| {
        let (shared, cell, clock) = (&shared, &cell, &clock);
        let s = servo.as_mut().map(|l| {
            scope.spawn(move || {
                let _guard = StopOnPanic(shared);
                l.run(clock, end_at, shared, cell)
            })
        });
        let d = drone.as_mut().map(|l| {
            scope.spawn(move || {
                let _guard = StopOnPanic(shared);
                l.run(clock, end_at, shared, cell)
            })
        });
        // A panicking loop is a dying client: let it die (the watchdog is what covers it).
        let join = |h: std::thread::ScopedJoinHandle<'_, Vec<Fault>>| {
            h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))
        };
        (s.map(join).unwrap_or_default(), d.map(join).unwrap_or_default())
    });
    let stop_errors: Vec<Fault> = servo_errors.into_iter().chain(drone_errors).collect();
    let first = shared.first.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
    let outcome = match first {
        Some((at, cause)) => RunOutcome::SafeStopped { cause, at_s: clock.sched_time(at), stop_errors },
        None if stop_errors.is_empty() => RunOutcome::Completed,
        None => RunOutcome::SafeStopped {
            cause: stop_errors[0].clone(),
            at_s: clock.sched_time(Instant::now()),
            stop_errors,
        },
    };
    let mut summary = RunSummary::empty(outcome);
    summary.duration_s = t_start.elapsed().as_secs_f64();
    summary.servo_watchdog_ms = if servo.is_some() { options.watchdog_window_ms() } else { 0 };
    if let Some(s) = servo {
        summary.servo_commands = s.commands;
        summary.servo_ticks_missed = s.ticks_missed;
        summary.servo_reads = s.reads;
        summary.servo_jitter = s.jitter.stats();
        summary.max_servo_error_rad = s.max_error_rad;
        summary.rms_servo_error_rad = rms(s.sq_error);
        summary.telemetry_error = s.telemetry_error;
    }
    if let Some(d) = drone {
        summary.setpoints_sent = d.setpoints;
        summary.setpoint_ticks_missed = d.ticks_missed;
        summary.heartbeats_sent = d.heartbeats;
        summary.setpoint_jitter = d.jitter.stats();
        summary.max_drone_error_m = d.max_error_m;
        summary.rms_drone_error_m = rms(d.sq_error);
        summary.land = d.land;
        if summary.telemetry_error.is_none() {
            summary.telemetry_error = d.telemetry_error;
        }
    }
    // What the tuner's simulation predicted, beside what this run measured.
    for meta in servos.map(|s| &s.meta).into_iter().chain(drones.map(|d| &d.meta)) {
        summary.predicted_metrics.extend(meta.predicted_metrics.iter().map(|(k, v)| (k.clone(), *v)));
    }
    summary.telemetry_rows = telemetry.rows();
    if let Err(e) = telemetry.finish() {
        summary.telemetry_error.get_or_insert(e.to_string());
    }
    Ok(summary)
}

fn rms((sum, n): (f64, u64)) -> f64 {
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

/// The run's time base.
#[derive(Debug, Clone, Copy)]
struct Clock {
    /// The end of start-up: the first command.
    t_start: Instant,
    /// The schedule's t = 0.
    t_zero: Instant,
}

impl Clock {
    /// Schedule time of `at`, s (negative during the pre-stream).
    fn sched_time(&self, at: Instant) -> f64 {
        if at >= self.t_zero { (at - self.t_zero).as_secs_f64() } else { -(self.t_zero - at).as_secs_f64() }
    }

    /// The `time_boot_ms` of a setpoint sent at `at`.
    fn stamp_ms(&self, at: Instant) -> u32 {
        u32::try_from(at.saturating_duration_since(self.t_start).as_millis()).unwrap_or(u32::MAX)
    }
}

/// How a loop ended without a fault of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LoopEnd {
    /// Its schedule is over.
    Completed,
    /// The other loop reported a fault: stop now.
    Stopped,
}

/// Raises the stop flag if its loop unwinds: a bug in one loop stops the other (which then
/// sends its own safe stop) instead of leaving it running unattended.
struct StopOnPanic<'a, 'b>(&'a Shared<'b>);

impl Drop for StopOnPanic<'_, '_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.stop.store(true, Ordering::SeqCst);
        }
    }
}

/// What the two loops share: the operator's abort, the stop flag, the first fault.
struct Shared<'a> {
    abort: &'a AtomicBool,
    stop: AtomicBool,
    first: Mutex<Option<(Instant, Fault)>>,
}

impl Shared<'_> {
    /// Record `fault` (only the first one is the cause) and tell the other loop to stop.
    fn report(&self, fault: Fault) {
        let mut first = self.first.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        first.get_or_insert((Instant::now(), fault));
        self.stop.store(true, Ordering::SeqCst);
    }

    /// `Err(UserAbort)` on the operator's abort, `Ok(Some(Stopped))` when the other loop has
    /// stopped, `Ok(None)` to carry on.
    fn check(&self) -> Result<Option<LoopEnd>, Fault> {
        if self.abort.load(Ordering::Relaxed) {
            return Err(Fault::UserAbort);
        }
        Ok(self.stop.load(Ordering::SeqCst).then_some(LoopEnd::Stopped))
    }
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
