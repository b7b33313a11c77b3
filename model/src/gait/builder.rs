//! The schedule builder both gaits share: appends joint-space phases to a [`JointSchedule`], timing
//! each so that no joint outruns the servo speed, and maps IK failures to gait errors (split out
//! of `gait.rs`, which keeps the parameters and the schedule type).

use super::{Foothold, GaitError, GaitParams, JointSchedule};
use crate::Vec3;
use crate::leg::{JointAngles, LegError};

/// At most 10⁶ commands per phase and 10⁷ in a schedule (about 70 h at 0.025 s).
const MAX_PHASE_COMMANDS: usize = 1_000_000;
const MAX_COMMANDS: usize = 10_000_000;
/// Map an IK failure of leg `leg` during `phase` to a gait error.
pub(crate) fn ik_error(leg: usize, phase: &'static str, e: LegError) -> GaitError {
    match e {
        LegError::Unreachable { distance_m, .. } => GaitError::Unreachable { leg, phase, distance_m },
        LegError::JointLimit { joint, value, min, max } => {
            GaitError::JointLimit { leg, phase, joint, value, min, max }
        }
        other => GaitError::Geometry(other),
    }
}

/// Which feet are on the ground at the start, inside and at the end of a phase.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PhaseContact {
    pub begin: [bool; 4],
    pub interior: [bool; 4],
    pub end: [bool; 4],
}

/// Appends phases to a schedule, timing each so that no joint exceeds the servo speed.
#[derive(Debug)]
pub(crate) struct ScheduleBuilder {
    step_limit_rad: f64,
    schedule: JointSchedule,
}

impl ScheduleBuilder {
    pub fn new(
        gait: &GaitParams,
        walk_direction_rad: f64,
        nominal_step_length_m: f64,
        rest_height_m: f64,
    ) -> Self {
        Self {
            step_limit_rad: gait.servo_speed_rad_s * gait.command_period_s,
            schedule: JointSchedule {
                gait: gait.gait,
                command_period_s: gait.command_period_s,
                servo_speed_rad_s: gait.servo_speed_rad_s,
                times: Vec::new(),
                joints: Vec::new(),
                stance: Vec::new(),
                step_starts: Vec::new(),
                footholds: Vec::new(),
                walk_direction_rad,
                nominal_step_length_m,
                rest_height_m,
            },
        }
    }

    /// Mark the current last command as the start of a step.
    pub fn start_step(&mut self) {
        self.schedule.step_starts.push(self.schedule.joints.len().saturating_sub(1));
    }

    pub fn foothold(&mut self, step: usize, leg: usize, position: Vec3) {
        self.schedule.footholds.push(Foothold { step, leg, position });
    }

    /// Emit the very first command.
    pub fn push(&mut self, q: [JointAngles; 4], stance: [bool; 4]) {
        self.schedule.joints.push(q);
        self.schedule.stance.push(stance);
    }

    /// Append a phase: `path(λ)` gives all four legs' joint goals for λ ∈ [0, 1]. The λ = 0 point
    /// is the current last command (emitted by [`Self::push`] or the previous phase). `hint` is
    /// the command count of an identical earlier phase (skips the probing; still verified).
    /// Returns the number of commands used.
    pub fn phase(
        &mut self,
        contact: PhaseContact,
        hint: Option<usize>,
        path: &dyn Fn(f64) -> Result<[JointAngles; 4], GaitError>,
    ) -> Result<usize, GaitError> {
        const PROBES: usize = 48;
        let base = self.schedule.joints.len();
        let Some(&origin) = self.schedule.joints.last() else {
            return Err(GaitError::OutOfRange {
                field: "schedule length",
                value: 0.0,
                min: 1.0,
                max: f64::INFINITY,
            });
        };
        let mut n = match hint {
            Some(n) => n.max(1),
            None => {
                let mut prev = path(0.0)?;
                let mut max_rate: f64 = 0.0;
                for i in 1..=PROBES {
                    let q = path(i as f64 / PROBES as f64)?;
                    max_rate = max_rate.max(max_delta(&prev, &q) * PROBES as f64);
                    prev = q;
                }
                ((max_rate / self.step_limit_rad) * 1.0001).ceil().max(1.0) as usize
            }
        };
        for _attempt in 0..16 {
            // Guard against schedules too long to hold (a tiny speed with a tiny period).
            if n > MAX_PHASE_COMMANDS || base + n > MAX_COMMANDS {
                return Err(GaitError::OutOfRange {
                    field: "commands in the schedule",
                    value: (base + n) as f64,
                    min: 1.0,
                    max: MAX_COMMANDS as f64,
                });
            }
            self.schedule.joints.truncate(base);
            self.schedule.stance.truncate(base);
            let mut last = origin;
            let mut worst: f64 = 0.0;
            for i in 1..=n {
                let q = path(i as f64 / n as f64)?;
                worst = worst.max(max_delta(&last, &q));
                last = q;
                self.schedule.joints.push(q);
                self.schedule.stance.push(if i == n { contact.end } else { contact.interior });
            }
            if worst <= self.step_limit_rad * (1.0 + 1e-9) {
                // The shared boundary command: feet on the ground for either phase.
                let s = &mut self.schedule.stance[base - 1];
                for (flag, begin) in s.iter_mut().zip(contact.begin) {
                    *flag |= begin;
                }
                return Ok(n);
            }
            n = ((n as f64) * worst / self.step_limit_rad * 1.01).ceil() as usize + 1;
        }
        Err(GaitError::OutOfRange {
            field: "servo_speed_rad_s",
            value: self.step_limit_rad / self.schedule.command_period_s,
            min: 0.0,
            max: f64::INFINITY,
        })
    }

    /// Hold the current posture for `duration_s` (rounded up to whole periods).
    pub fn dwell(&mut self, duration_s: f64) {
        let n = ((duration_s / self.schedule.command_period_s - 1e-9).ceil().max(0.0) as usize)
            .min(MAX_PHASE_COMMANDS);
        if let (Some(&q), Some(&s)) = (self.schedule.joints.last(), self.schedule.stance.last()) {
            for _ in 0..n {
                self.schedule.joints.push(q);
                self.schedule.stance.push(s);
            }
        }
    }

    pub fn finish(mut self) -> JointSchedule {
        self.start_step();
        let period = self.schedule.command_period_s;
        self.schedule.times = (0..self.schedule.joints.len()).map(|k| k as f64 * period).collect();
        self.schedule
    }
}

pub(super) fn max_delta(a: &[JointAngles; 4], b: &[JointAngles; 4]) -> f64 {
    let mut m: f64 = 0.0;
    for leg in 0..4 {
        m = m
            .max((a[leg].alpha - b[leg].alpha).abs())
            .max((a[leg].beta - b[leg].beta).abs())
            .max((a[leg].gamma - b[leg].gamma).abs());
    }
    m
}
