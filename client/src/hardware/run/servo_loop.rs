//! The servo loop: start-up of the Dynamixel bus (ping, model, error status, mode, profile,
//! Bus Watchdog, first reading), then Goal Position Sync Writes and state Sync Reads on their
//! own absolute-deadline timers, fault detection, and the servos' part of the safe stop.
//!
//! It runs on its own thread: a servo that is slow to answer delays this loop only.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use swarmgear_optimizer::schedule::ServoSchedule;

use super::{Clock, LoopEnd, Shared, goal_index};
use crate::hardware::protocol2::{self as p2};
use crate::hardware::telemetry::{Record, Telemetry};
use crate::hardware::timing::{FixedRate, JitterRecorder, sleep_until};
use crate::hardware::{ExecuteOptions, Fault, ServoAbortAction, ServoBus, ServoState};

/// The servo side of one run.
pub(super) struct ServoLoop<'a> {
    schedule: &'a ServoSchedule,
    bus: &'a mut dyn ServoBus,
    options: &'a ExecuteOptions,
    ids: Vec<u8>,
    goals: Vec<(u8, i32)>,
    states: Vec<ServoState>,
    /// Last measured position per servo, ticks (the hold target of a safe stop).
    present: Vec<Option<i32>>,
    pub(super) jitter: JitterRecorder,
    pub(super) commands: u64,
    /// Command deadlines skipped because the loop was more than a period late.
    pub(super) ticks_missed: u64,
    pub(super) reads: u64,
    pub(super) max_error_rad: f64,
    /// Σ (goal − present)², rad², and the number of terms, for the RMS deviation.
    pub(super) sq_error: (f64, u64),
    pub(super) telemetry_error: Option<String>,
}

impl<'a> ServoLoop<'a> {
    pub(super) fn new(
        schedule: &'a ServoSchedule,
        bus: &'a mut dyn ServoBus,
        options: &'a ExecuteOptions,
    ) -> Self {
        let ids: Vec<u8> = schedule.tracks.iter().map(|t| t.id).collect();
        let n = ids.len();
        Self {
            schedule,
            bus,
            options,
            // Until the first Sync Write, the first goal is what the servos are about to get.
            goals: schedule.tracks.iter().map(|t| (t.id, t.goal_ticks[0])).collect(),
            states: vec![ServoState::default(); n],
            present: vec![None; n],
            ids,
            jitter: JitterRecorder::with_capacity(1 << 14),
            commands: 0,
            ticks_missed: 0,
            reads: 0,
            max_error_rad: 0.0,
            sq_error: (0.0, 0),
            telemetry_error: None,
        }
    }

    /// Everything before torque on; a failure here leaves torque off and nothing moving.
    pub(super) fn start_up(&mut self) -> Result<(), Fault> {
        let units = self.options.watchdog_units();
        for t in &self.schedule.tracks {
            let found = self.bus.ping(t.id)?;
            // Checked in preflight; a missing model cannot reach this point.
            let expected = p2::model_number(&t.model).unwrap_or(0);
            if found != expected {
                return Err(Fault::WrongModel { id: t.id, model: t.model.clone(), expected, found });
            }
            let status = self.bus.hardware_error_status(t.id)?;
            if status != 0 {
                return Err(Fault::HardwareError { id: t.id, status });
            }
            self.bus.configure(t.id, p2::profile_velocity_raw(t.profile_velocity_rad_s))?;
            // Armed before torque on (it only counts with torque on): if this process dies,
            // the servo stops by itself once no instruction arrived for `units` × 20 ms.
            if units > 0 {
                self.bus.arm_watchdog(t.id, units)?;
            }
        }
        // One reading before torque on: a hot servo is refused, and a safe stop before the
        // first in-loop reading holds where the servos really are.
        self.bus.read_states(&self.ids, &mut self.states)?;
        for (k, st) in self.states.iter().enumerate() {
            self.check_temperature(st)?;
            self.present[k] = Some(st.present_ticks);
        }
        Ok(())
    }

    /// The last start-up step, once the drones (if any) are linked.
    pub(super) fn torque_on(&mut self) -> Result<(), Fault> {
        self.bus.set_torque(&self.ids, true)
    }

    /// Run to the end (or a stop), then send this side's stop; returns the stop's failures.
    pub(super) fn run(
        &mut self,
        clock: &Clock,
        end_at: Instant,
        shared: &Shared<'_>,
        telemetry: &Mutex<&mut Telemetry>,
    ) -> Vec<Fault> {
        match self.command_loop(clock, end_at, shared, telemetry) {
            Ok(LoopEnd::Completed) => {
                // A clean end: the servos hold the last goal with torque on, unwatched.
                if self.options.watchdog_units() > 0 {
                    self.bus.disarm_watchdogs(&self.ids).err().into_iter().collect()
                } else {
                    Vec::new()
                }
            }
            Ok(LoopEnd::Stopped) => self.safe_stop(),
            Err(cause) => {
                let cause = self.explain(cause);
                shared.report(cause);
                self.safe_stop()
            }
        }
    }

    fn command_loop(
        &mut self,
        clock: &Clock,
        end_at: Instant,
        shared: &Shared<'_>,
        telemetry: &Mutex<&mut Telemetry>,
    ) -> Result<LoopEnd, Fault> {
        let period = Duration::from_secs_f64(self.schedule.command_period_s);
        let read_period = (1.0 / self.options.servo_read_rate_hz).max(self.schedule.command_period_s);
        let mut cmd = FixedRate::new(clock.t_start, period);
        let mut read = FixedRate::new(clock.t_start, Duration::from_secs_f64(read_period));
        loop {
            if let Some(end) = shared.check()? {
                return Ok(end);
            }
            // The last tick is the first one at or after the schedule's end.
            if cmd.deadline() > end_at + period {
                return Ok(LoopEnd::Completed);
            }
            let now = Instant::now();
            if let Some((k, late)) = cmd.poll(now) {
                self.jitter.record(late);
                self.ticks_missed += cmd.index() - k - 1;
                self.send_goals(clock.sched_time(now - late))?;
            }
            if read.poll(now).is_some() {
                self.read_servos(clock, telemetry)?;
            }
            // Wake for the earliest deadline, but at least every 10 ms to watch for a stop.
            let next = cmd.deadline().min(read.deadline()).min(Instant::now() + Duration::from_millis(10));
            sleep_until(next);
        }
    }

    fn send_goals(&mut self, t: f64) -> Result<(), Fault> {
        for (k, track) in self.schedule.tracks.iter().enumerate() {
            self.goals[k] = (track.id, track.goal_ticks[goal_index(&track.times, t)]);
        }
        self.bus.write_goals(&self.goals)?;
        self.commands += 1;
        Ok(())
    }

    fn check_temperature(&self, s: &ServoState) -> Result<(), Fault> {
        if s.temperature_c > self.options.max_temperature_c {
            return Err(Fault::Overheat {
                id: s.id,
                temperature_c: s.temperature_c,
                limit_c: self.options.max_temperature_c,
            });
        }
        Ok(())
    }

    fn read_servos(&mut self, clock: &Clock, telemetry: &Mutex<&mut Telemetry>) -> Result<(), Fault> {
        let t = clock.sched_time(Instant::now());
        self.bus.read_states(&self.ids, &mut self.states)?;
        self.reads += 1;
        for k in 0..self.states.len() {
            let s = self.states[k];
            self.present[k] = Some(s.present_ticks);
            if s.alert {
                let status = self.bus.hardware_error_status(s.id)?;
                return Err(if status != 0 {
                    Fault::HardwareError { id: s.id, status }
                } else {
                    Fault::HardwareAlert { id: s.id }
                });
            }
            self.check_temperature(&s)?;
            let goal = self.goals[k].1;
            let (goal_rad, present_rad) = (p2::ticks_to_rad(goal), p2::ticks_to_rad(s.present_ticks));
            self.max_error_rad = self.max_error_rad.max((goal_rad - present_rad).abs());
            self.sq_error.0 += (goal_rad - present_rad).powi(2);
            self.sq_error.1 += 1;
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
            let written = telemetry.lock().unwrap_or_else(std::sync::PoisonError::into_inner).write(&row);
            if let Err(e) = written {
                self.telemetry_error.get_or_insert(e.to_string());
            }
        }
        Ok(())
    }

    /// Replace a bare alert by the Hardware Error Status bits behind it, when they can be read.
    fn explain(&mut self, cause: Fault) -> Fault {
        let Fault::HardwareAlert { id } = &cause else { return cause };
        match self.bus.hardware_error_status(*id) {
            Ok(status) if status != 0 => Fault::HardwareError { id: *id, status },
            _ => cause,
        }
    }

    /// Hold (or torque off) every servo; then this loop sends nothing. The watchdog stays
    /// armed: should the hold not arrive, the servos still stop on their own.
    fn safe_stop(&mut self) -> Vec<Fault> {
        let r = match self.options.abort_action {
            ServoAbortAction::Hold => {
                for (k, g) in self.goals.iter_mut().enumerate() {
                    // Without a reading yet, the last goal sent is the best hold target.
                    if let Some(p) = self.present[k] {
                        g.1 = p.clamp(0, p2::MAX_POSITION_TICK);
                    }
                }
                self.bus.write_goals(&self.goals)
            }
            ServoAbortAction::TorqueOff => self.bus.set_torque(&self.ids, false),
        };
        r.err().into_iter().collect()
    }
}
