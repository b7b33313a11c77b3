//! A walk's results on the wire: servo ids, one walk's and the trial-averaged metrics, and the walk
//! trace with the feet in the world frame (split out of `robot.rs`).

use swarmgear_model::leg::{Joint, RobotGeometry};
use swarmgear_model::walker::{ServoId, WalkMetrics, WalkResult};

use crate::convert::{ConvertError, path};
use crate::v1;

/// A joint by its wire name.
pub fn joint(field: &str, name: &str) -> Result<Joint, ConvertError> {
    Joint::ALL
        .into_iter()
        .find(|j| j.name() == name)
        .ok_or_else(|| ConvertError::invalid(field, format!("unknown joint {name:?}")))
}

/// A servo id (leg, joint) from its wire parts.
pub fn servo_id(field: &str, leg: u32, joint_name: &str) -> Result<ServoId, ConvertError> {
    if leg > 3 {
        return Err(ConvertError::invalid(field, format!("leg must be 0..=3, got {leg}")));
    }
    Ok(ServoId { leg: leg as usize, joint: joint(field, joint_name)? })
}

/// One simulated walk's metrics on the wire; `foot_slip_m` is the walk's per-sample slip.
pub fn walk_metrics_to_proto(m: &WalkMetrics, foot_slip_m: &[f64]) -> v1::WalkMetrics {
    let slip_rms = (!foot_slip_m.is_empty())
        .then(|| (foot_slip_m.iter().map(|s| s * s).sum::<f64>() / foot_slip_m.len() as f64).sqrt());
    v1::WalkMetrics {
        mean_crosstrack_m: m.mean_crosstrack_m,
        max_crosstrack_m: m.max_crosstrack_m,
        end_deviation_m: m.end_deviation_m,
        yaw_std_rad: m.yaw_std_rad,
        step_length_m: m.mean_step_length_m,
        time_per_metre_s: m.time_per_metre_s,
        max_torque_ratio: m.max_torque_ratio,
        foot_slip_rms_m: slip_rms,
        // The model reports the body's error as crosstrack, not as a separate field.
        #[allow(deprecated)]
        body_rms_error_m: None,
        distance_m: m.distance_m,
        duration_s: Some(m.duration_s),
        worst_crosstrack_m: m.max_crosstrack_m,
        max_foot_slip_m: m.max_foot_slip_m,
        max_torque_leg: Some(m.max_torque_servo.leg as u32),
        max_torque_joint: m.max_torque_servo.joint.name().to_owned(),
        trials: 1,
    }
}

/// Trial-averaged tuning metrics on the wire.
pub fn trial_metrics_to_proto(m: &swarmgear_optimizer::gait_tuning::TrialMetrics) -> v1::WalkMetrics {
    v1::WalkMetrics {
        mean_crosstrack_m: m.mean_crosstrack_m,
        max_crosstrack_m: m.max_crosstrack_m,
        end_deviation_m: m.end_deviation_m,
        yaw_std_rad: m.yaw_std_rad,
        step_length_m: m.mean_step_length_m,
        time_per_metre_s: m.time_per_metre_s,
        max_torque_ratio: m.max_torque_ratio,
        foot_slip_rms_m: None,
        #[allow(deprecated)]
        body_rms_error_m: None,
        distance_m: m.distance_m,
        duration_s: None,
        worst_crosstrack_m: m.worst_crosstrack_m,
        max_foot_slip_m: m.max_foot_slip_m,
        max_torque_leg: m.max_torque_servo.map(|s| s.leg as u32),
        max_torque_joint: m.max_torque_servo.map(|s| s.joint.name().to_owned()).unwrap_or_default(),
        trials: u32::try_from(m.trials).unwrap_or(u32::MAX),
    }
}

/// Trial-averaged tuning metrics from the wire (for clients).
pub fn trial_metrics_from_proto(
    field: &str,
    m: &v1::WalkMetrics,
) -> Result<swarmgear_optimizer::gait_tuning::TrialMetrics, ConvertError> {
    let max_torque_servo = match m.max_torque_leg {
        Some(leg) => Some(servo_id(&path(field, "max_torque_joint"), leg, &m.max_torque_joint)?),
        None => None,
    };
    Ok(swarmgear_optimizer::gait_tuning::TrialMetrics {
        mean_crosstrack_m: m.mean_crosstrack_m,
        max_crosstrack_m: m.max_crosstrack_m,
        worst_crosstrack_m: m.worst_crosstrack_m,
        yaw_std_rad: m.yaw_std_rad,
        time_per_metre_s: m.time_per_metre_s,
        mean_step_length_m: m.step_length_m,
        end_deviation_m: m.end_deviation_m,
        distance_m: m.distance_m,
        max_foot_slip_m: m.max_foot_slip_m,
        max_torque_ratio: m.max_torque_ratio,
        max_torque_servo,
        trials: m.trials as usize,
    })
}

/// A walk's time series on the wire: body pose and the feet in the world frame (body rotation
/// from its roll, pitch and yaw, applied in that order about fixed axes).
pub fn walk_trace(w: &WalkResult, robot: &RobotGeometry) -> v1::WalkTrace {
    let n = w.body.len().min(w.joints.len());
    let mut feet: Vec<v1::FootTrace> =
        (0..4).map(|leg| v1::FootTrace { leg, position: Vec::with_capacity(n) }).collect();
    for (b, q) in w.body.iter().zip(&w.joints) {
        for (leg, trace) in feet.iter_mut().enumerate() {
            let p = robot
                .foot_position(leg, &q[leg])
                .map_or(swarmgear_model::Vec3::new(f64::NAN, f64::NAN, f64::NAN), |f| {
                    b.position + rotate(b.roll, b.pitch, b.yaw, &f)
                });
            trace.position.push(crate::convert::vec3_to_proto(&p));
        }
    }
    v1::WalkTrace {
        times_s: w.body.iter().take(n).map(|b| b.t).collect(),
        body: w.body.iter().take(n).map(|b| crate::convert::vec3_to_proto(&b.position)).collect(),
        yaw_rad: w.body.iter().take(n).map(|b| b.yaw).collect(),
        feet,
    }
}

/// R_z(yaw)·R_y(pitch)·R_x(roll)·v.
fn rotate(roll: f64, pitch: f64, yaw: f64, v: &swarmgear_model::Vec3) -> swarmgear_model::Vec3 {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    let x1 = swarmgear_model::Vec3::new(v.x, cr * v.y - sr * v.z, sr * v.y + cr * v.z);
    let x2 = swarmgear_model::Vec3::new(cp * x1.x + sp * x1.z, x1.y, -sp * x1.x + cp * x1.z);
    swarmgear_model::Vec3::new(cy * x2.x - sy * x2.y, sy * x2.x + cy * x2.y, x2.z)
}
