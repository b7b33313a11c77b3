//! Running statistics of a walk, updated per sample without allocation, and the final
//! [`WalkMetrics`].

use crate::Vec3;
use crate::gait::{GaitParams, JointSchedule};
use crate::leg::Joint;

use super::{ServoId, WalkMetrics, WalkerConfig};

/// Running statistics of the metrics, updated per sample without allocation.
#[derive(Debug, Default)]
pub(super) struct Stats {
    pub(super) n: usize,
    pub(super) sum_ct: f64,
    pub(super) max_ct: f64,
    pub(super) yaw_mean: f64,
    pub(super) yaw_m2: f64,
    pub(super) yaw_max: f64,
    pub(super) slip: f64,
    pub(super) torque_ratio: f64,
    pub(super) torque_nm: f64,
    pub(super) torque_servo: Option<ServoId>,
    pub(super) sway_sq: f64,
    pub(super) sway_max: f64,
    pub(super) sway_lat_sq: f64,
    pub(super) sway_lon_sq: f64,
    pub(super) steps_n: usize,
    pub(super) step_sum: f64,
    pub(super) step_sq: f64,
    pub(super) last_boundary: Option<Vec3>,
}

pub(super) fn mean_stance_z(feet: &[Vec3; 4], stance: &[bool; 4]) -> f64 {
    let (mut z, mut n) = (0.0, 0.0);
    for leg in 0..4 {
        if stance[leg] {
            z += feet[leg].z;
            n += 1.0;
        }
    }
    if n > 0.0 { z / n } else { 0.0 }
}

pub(super) fn finish(
    cfg: &WalkerConfig,
    gait: &GaitParams,
    schedule: &JointSchedule,
    s: &Stats,
    end: Vec3,
    duration: f64,
) -> WalkMetrics {
    let n = s.n.max(1) as f64;
    let steps = s.steps_n.max(1) as f64;
    let mean_step = s.step_sum / steps;
    let step_var = (s.step_sq / steps - mean_step * mean_step).max(0.0);
    let distance = end.x;
    let planned = schedule.nominal_step_length_m * gait.steps as f64;
    WalkMetrics {
        mean_crosstrack_m: s.sum_ct / n,
        max_crosstrack_m: s.max_ct,
        yaw_std_rad: (s.yaw_m2 / n).max(0.0).sqrt(),
        yaw_max_abs_rad: s.yaw_max,
        mean_step_length_m: mean_step,
        step_length_std_m: step_var.sqrt(),
        nominal_step_length_m: schedule.nominal_step_length_m,
        distance_m: distance,
        duration_s: duration,
        time_per_metre_s: if distance > 1e-9 { duration / distance } else { f64::INFINITY },
        end_deviation_m: end.y.abs(),
        end_error_m: (end.x - planned).hypot(end.y),
        max_foot_slip_m: s.slip,
        max_torque_ratio: s.torque_ratio,
        max_torque_nm: s.torque_nm,
        max_torque_servo: s.torque_servo.unwrap_or(ServoId { leg: 0, joint: Joint::Alpha }),
        torque_within_margin: s.torque_ratio <= cfg.torque_margin,
        sway_rms_rad: (s.sway_sq / n).sqrt(),
        sway_max_rad: s.sway_max,
        sway_lateral_rms_rad: (s.sway_lat_sq / n).sqrt(),
        sway_longitudinal_rms_rad: (s.sway_lon_sq / n).sqrt(),
        samples: s.n,
    }
}
