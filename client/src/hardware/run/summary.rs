//! The report of one run: how it ended, what was sent, timing jitter and tracking errors.

use std::collections::BTreeMap;
use std::fmt;

use serde::Serialize;

use crate::hardware::timing::JitterStats;
use crate::hardware::{Fault, LandAck};

/// How one drone's land command went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LandReport {
    pub system_id: u8,
    /// Land commands sent (1 when the first one was acknowledged).
    pub attempts: u32,
    /// The drone's COMMAND_ACK, or `None` when none came after the last attempt.
    pub ack: Option<LandAck>,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum RunOutcome {
    /// The whole schedule was sent; the servos hold the last goal, the drones were told to land.
    Completed,
    /// `--dry-run`: nothing was opened or sent.
    DryRun,
    /// A fault or the operator stopped the run; the safe stop was sent and then nothing else.
    SafeStopped {
        /// What triggered the stop.
        cause: Fault,
        /// When, s from the schedule start (negative during the pre-stream).
        at_s: f64,
        /// Parts of the safe stop that could not be sent.
        stop_errors: Vec<Fault>,
    },
}

/// What a run did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    pub outcome: RunOutcome,
    /// From the first command to the end, s.
    pub duration_s: f64,
    pub servo_commands: u64,
    pub servo_reads: u64,
    pub setpoints_sent: u64,
    pub heartbeats_sent: u64,
    /// Goal-write deadlines skipped (the loop was more than a command period late: no burst of
    /// catch-up commands is sent).
    pub servo_ticks_missed: u64,
    /// Setpoint deadlines skipped, likewise.
    pub setpoint_ticks_missed: u64,
    /// Lateness of the Goal Position Sync Writes against their absolute deadlines.
    pub servo_jitter: JitterStats,
    /// Lateness of the setpoints against their absolute deadlines.
    pub setpoint_jitter: JitterStats,
    /// Largest |goal − present| seen in a Sync Read, rad.
    pub max_servo_error_rad: f64,
    /// Largest |setpoint − measured| position distance, m.
    pub max_drone_error_m: f64,
    /// RMS of |goal − present| over every servo reading, rad.
    pub rms_servo_error_rad: f64,
    /// RMS of |setpoint − measured| over every setpoint with a measurement, m.
    pub rms_drone_error_m: f64,
    /// The schedules' `meta.predicted_metrics` (what the tuner's simulation predicted), to read
    /// beside the measured deviations.
    pub predicted_metrics: BTreeMap<String, f64>,
    /// The land command of each drone, in schedule order (empty without drones).
    pub land: Vec<LandReport>,
    /// The Bus Watchdog window the servos were armed with, ms (0: not armed, or no servos).
    pub servo_watchdog_ms: u64,
    pub telemetry_rows: u64,
    /// A telemetry write that failed during the run (the run itself was not stopped for it).
    pub telemetry_error: Option<String>,
}

impl RunSummary {
    /// The summary of a dry run.
    pub fn dry_run() -> Self {
        Self::empty(RunOutcome::DryRun)
    }

    pub(crate) fn empty(outcome: RunOutcome) -> Self {
        Self {
            outcome,
            duration_s: 0.0,
            servo_commands: 0,
            servo_reads: 0,
            setpoints_sent: 0,
            heartbeats_sent: 0,
            servo_ticks_missed: 0,
            setpoint_ticks_missed: 0,
            servo_jitter: JitterStats::default(),
            setpoint_jitter: JitterStats::default(),
            max_servo_error_rad: 0.0,
            max_drone_error_m: 0.0,
            rms_servo_error_rad: 0.0,
            rms_drone_error_m: 0.0,
            predicted_metrics: BTreeMap::new(),
            land: Vec::new(),
            servo_watchdog_ms: 0,
            telemetry_rows: 0,
            telemetry_error: None,
        }
    }
}

impl fmt::Display for RunSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.outcome {
            RunOutcome::Completed => writeln!(f, "run completed")?,
            RunOutcome::DryRun => return writeln!(f, "dry run: nothing was sent"),
            RunOutcome::SafeStopped { cause, at_s, stop_errors } => {
                writeln!(f, "SAFE STOP at t = {at_s:.3} s: {cause}")?;
                for e in stop_errors {
                    writeln!(f, "  safe stop incomplete: {e}")?;
                }
            }
        }
        writeln!(
            f,
            "duration {:.3} s; {} goal writes, {} state reads, {} setpoints, {} heartbeats",
            self.duration_s, self.servo_commands, self.servo_reads, self.setpoints_sent, self.heartbeats_sent
        )?;
        let loops = [
            ("servo command", &self.servo_jitter, self.servo_ticks_missed),
            ("setpoint", &self.setpoint_jitter, self.setpoint_ticks_missed),
        ];
        for (name, j, missed) in loops {
            if j.samples > 0 {
                writeln!(
                    f,
                    "{name} jitter over {} ticks ({missed} missed): p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
                    j.samples,
                    j.p50_s * 1e3,
                    j.p99_s * 1e3,
                    j.max_s * 1e3
                )?;
            }
        }
        let mut parts = Vec::new();
        if self.servo_reads > 0 {
            parts.push(format!(
                "servos RMS {:.4} rad (max {:.4})",
                self.rms_servo_error_rad, self.max_servo_error_rad
            ));
        }
        if self.setpoints_sent > 0 {
            parts.push(format!(
                "drones RMS {:.3} m (max {:.3})",
                self.rms_drone_error_m, self.max_drone_error_m
            ));
        }
        if !parts.is_empty() {
            writeln!(f, "deviation from the schedule: {}", parts.join(", "))?;
        }
        if !self.predicted_metrics.is_empty() {
            let listed: Vec<String> =
                self.predicted_metrics.iter().map(|(k, v)| format!("{k} {v:.4}")).collect();
            writeln!(f, "schedule predicted: {}", listed.join(", "))?;
        }
        for l in &self.land {
            let tries = if l.attempts == 1 { "attempt" } else { "attempts" };
            match &l.ack {
                Some(LandAck::Accepted) => {
                    writeln!(f, "land: drone {} acknowledged after {} {tries}", l.system_id, l.attempts)?
                }
                Some(LandAck::Refused { result }) => writeln!(
                    f,
                    "land: drone {} REFUSED ({result}) after {} {tries}",
                    l.system_id, l.attempts
                )?,
                None => {
                    writeln!(f, "land: drone {} NOT acknowledged after {} {tries}", l.system_id, l.attempts)?
                }
            }
        }
        if self.servo_watchdog_ms > 0 {
            writeln!(f, "servo bus watchdog: {} ms", self.servo_watchdog_ms)?;
        }
        write!(f, "telemetry rows: {}", self.telemetry_rows)?;
        if let Some(e) = &self.telemetry_error {
            write!(f, " (telemetry failed: {e})")?;
        }
        Ok(())
    }
}
