//! Gait parameters on the wire: the wire's gait shape (stroke in metres or as a fraction, the
//! spiral's compression or swing height) as the model's `GaitParams` for a robot, and back (split out
//! of `robot.rs`, which keeps the walk scenario, the robot and the servos).

use swarmgear_model::gait::{GaitParams, GaitType, Type1Params, Type2Compensation, Type2Params};
use swarmgear_model::leg::RobotGeometry;

use super::{non_negative_opt, positive_opt};
use crate::convert::{ConvertError, finite, path};
use crate::v1;

/// x_f = s·x0(β_init): where the type-1 stance starts, m (the stroke's and swing's scale).
fn stance_start(robot: &RobotGeometry, beta_init_rad: f64, s: f64) -> f64 {
    s * robot.leg.stance_extent(beta_init_rad)
}

/// Wire gait parameters as the model's, for `robot`. Absent steps cover `distance_m`. The other
/// gait type's shape is not carried and takes the model's defaults.
pub fn gait_params(
    field: &str,
    g: &v1::GaitParams,
    robot: &RobotGeometry,
    distance_m: f64,
) -> Result<GaitParams, ConvertError> {
    let d = GaitParams::paper_type2();
    let gait = match v1::GaitType::try_from(g.r#type) {
        Ok(v1::GaitType::Trot) => GaitType::Type1,
        Ok(v1::GaitType::ShoulderStep) => GaitType::Type2,
        _ => {
            return Err(ConvertError::invalid(
                path(field, "type"),
                format!("must be TROT or SHOULDER_STEP, got {}", g.r#type),
            ));
        }
    };
    let beta = finite(&path(field, "beta_init_rad"), g.beta_init_rad)?;
    if g.cycle_period_s.is_some() {
        return Err(ConvertError::unsupported(
            path(field, "cycle_period_s"),
            "the servo speed fixes the cycle period",
        ));
    }
    let mut type1 = Type1Params::default();
    let mut type2 = Type2Params::default();
    match gait {
        GaitType::Type1 => {
            if g.alpha_max_rad.is_some() {
                return Err(ConvertError::invalid(
                    path(field, "alpha_max_rad"),
                    "is not used by GAIT_TYPE_TROT",
                ));
            }
            type1.stance_start_fraction = positive_opt(
                &path(field, "stance_start_fraction"),
                g.stance_start_fraction,
                type1.stance_start_fraction,
            )?;
            let x_f = stance_start(robot, beta, type1.stance_start_fraction);
            if x_f <= 0.0 {
                return Err(ConvertError::invalid(
                    path(field, "beta_init_rad"),
                    "the leg has no stance extent at this angle",
                ));
            }
            type1.stroke_fraction = match (g.stroke_fraction, g.stroke_m) {
                (Some(m), stroke) => {
                    let m = positive_opt(&path(field, "stroke_fraction"), Some(m), 1.0)?;
                    if let Some(s) = stroke
                        && (s - m * x_f).abs() > 1e-9
                    {
                        return Err(ConvertError::invalid(
                            path(field, "stroke_m"),
                            format!("{s} m disagrees with stroke_fraction {m} (= {} m)", m * x_f),
                        ));
                    }
                    m
                }
                (None, Some(s)) => positive_opt(&path(field, "stroke_m"), Some(s), 1.0)? / x_f,
                (None, None) => return Err(ConvertError::missing(path(field, "stroke_m"))),
            };
            type1.spiral_compression = match (g.spiral_compression, g.swing_height_m) {
                (Some(c), _) => positive_opt(&path(field, "spiral_compression"), Some(c), 1.0)?,
                (None, Some(h)) => 2.0 * positive_opt(&path(field, "swing_height_m"), Some(h), 1.0)? / x_f,
                (None, None) => type1.spiral_compression,
            };
        }
        GaitType::Type2 => {
            if g.stroke_m.is_some() || g.stroke_fraction.is_some() {
                return Err(ConvertError::invalid(
                    path(field, "stroke_m"),
                    "is not used by GAIT_TYPE_SHOULDER_STEP",
                ));
            }
            type2.alpha_max_rad = match g.alpha_max_rad {
                Some(a) => positive_opt(&path(field, "alpha_max_rad"), Some(a), 1.0)?,
                None => return Err(ConvertError::missing(path(field, "alpha_max_rad"))),
            };
            type2.swing_height_m =
                positive_opt(&path(field, "swing_height_m"), g.swing_height_m, type2.swing_height_m)?;
            type2.compensation = match v1::Type2Compensation::try_from(g.compensation) {
                Ok(v1::Type2Compensation::Unspecified | v1::Type2Compensation::PaperXi) => {
                    Type2Compensation::PaperXi
                }
                Ok(v1::Type2Compensation::ExactIk) => Type2Compensation::ExactIk,
                Err(_) => {
                    return Err(ConvertError::invalid(path(field, "compensation"), "unknown enum value"));
                }
            };
            type2.dwell_s = non_negative_opt(&path(field, "dwell_s"), g.dwell_s, type2.dwell_s)?;
        }
    }
    let p = GaitParams {
        gait,
        beta_init_rad: beta,
        servo_speed_rad_s: positive_opt(
            &path(field, "servo_speed_rad_s"),
            g.servo_speed_rad_s,
            d.servo_speed_rad_s,
        )?,
        command_period_s: positive_opt(
            &path(field, "command_period_s"),
            g.command_period_s,
            d.command_period_s,
        )?,
        steps: g.steps.map_or(1, |s| s as usize),
        type1,
        type2,
    };
    if g.steps.is_some() {
        Ok(p)
    } else {
        p.covering(robot, distance_m).map_err(|e| ConvertError::invalid(field, e))
    }
}

/// Model gait parameters on the wire (the fields of its type, explicit; type 1 carries both
/// the exact stroke fraction and the stroke in metres for `robot`).
pub fn gait_params_to_proto(p: &GaitParams, robot: &RobotGeometry) -> v1::GaitParams {
    let mut g = v1::GaitParams {
        beta_init_rad: p.beta_init_rad,
        servo_speed_rad_s: Some(p.servo_speed_rad_s),
        command_period_s: Some(p.command_period_s),
        steps: Some(u32::try_from(p.steps).unwrap_or(u32::MAX)),
        ..v1::GaitParams::default()
    };
    match p.gait {
        GaitType::Type1 => {
            g.r#type = v1::GaitType::Trot as i32;
            let x_f = stance_start(robot, p.beta_init_rad, p.type1.stance_start_fraction);
            g.stance_start_fraction = Some(p.type1.stance_start_fraction);
            g.stroke_fraction = Some(p.type1.stroke_fraction);
            g.stroke_m = Some(p.type1.stroke_fraction * x_f);
            g.spiral_compression = Some(p.type1.spiral_compression);
        }
        GaitType::Type2 => {
            g.r#type = v1::GaitType::ShoulderStep as i32;
            g.alpha_max_rad = Some(p.type2.alpha_max_rad);
            g.swing_height_m = Some(p.type2.swing_height_m);
            g.compensation = match p.type2.compensation {
                Type2Compensation::PaperXi => v1::Type2Compensation::PaperXi,
                Type2Compensation::ExactIk => v1::Type2Compensation::ExactIk,
            } as i32;
            g.dwell_s = Some(p.type2.dwell_s);
        }
    }
    g
}
