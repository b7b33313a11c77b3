//! Validation of the leader-robot side of a request: leg geometry, servos, gaits and walks.

use std::collections::HashSet;
use std::f64::consts::FRAC_PI_2;

use swarmgear_proto::v1::{GaitParams, GaitType, LegGeometry, Robot, ServoSpec, WalkScenario};

use super::{Report, path};

/// Servo models whose data the model crate knows (SPEC §1); others must give their data.
const KNOWN_SERVOS: [&str; 4] = ["MX-106", "MX-64", "MX-28", "AX-12"];
/// Highest Dynamixel bus id a servo may have (253 is reserved, 254 is broadcast).
const MAX_SERVO_ID: u32 = 252;

/// Checks the robot: legs, servos, bus ids, body mass (absent = all defaults).
pub fn robot(field: &str, r: Option<&Robot>, report: &mut Report) {
    let Some(r) = r else { return };
    if let Some(legs) = &r.legs {
        leg_geometry(&path(field, "legs"), legs, report);
    }
    if let Some(s) = &r.servos {
        for (name, spec) in [("shoulder", &s.shoulder), ("upper_arm", &s.upper_arm), ("forearm", &s.forearm)]
        {
            if let Some(spec) = spec {
                servo_spec(&path(&path(field, "servos"), name), spec, report);
            }
        }
    }
    let ids = path(field, "servo_ids");
    if !r.servo_ids.is_empty() {
        if r.servo_ids.len() != 12 {
            report
                .invalid(ids.clone(), format!("needs 12 ids (4 legs × 3 joints), got {}", r.servo_ids.len()));
        }
        let mut seen = HashSet::new();
        for (k, &id) in r.servo_ids.iter().enumerate() {
            if id > MAX_SERVO_ID {
                report.invalid(format!("{ids}[{k}]"), format!("bus id {id} is above {MAX_SERVO_ID}"));
            } else if !seen.insert(id) {
                report.invalid(format!("{ids}[{k}]"), format!("bus id {id} is used twice"));
            }
        }
    }
    report.opt(&path(field, "body_mass_kg"), r.body_mass_kg, Report::positive);
}

/// Checks a gait's parameters for its type.
pub fn gait_params(field: &str, g: &GaitParams, report: &mut Report) {
    report.known_enum::<GaitType>(path(field, "type"), g.r#type, false);
    report.strictly_within(path(field, "beta_init_rad"), g.beta_init_rad, 0.0, FRAC_PI_2);
    match GaitType::try_from(g.r#type) {
        Ok(GaitType::Trot) => {
            match g.stroke_m {
                Some(s) => {
                    report.positive(path(field, "stroke_m"), s);
                }
                None => report.invalid(path(field, "stroke_m"), "is required for GAIT_TYPE_TROT"),
            }
            if g.alpha_max_rad.is_some() {
                report.invalid(path(field, "alpha_max_rad"), "is not used by GAIT_TYPE_TROT; leave it unset");
            }
        }
        Ok(GaitType::ShoulderStep) => {
            match g.alpha_max_rad {
                Some(a) => {
                    report.strictly_within(path(field, "alpha_max_rad"), a, 0.0, FRAC_PI_2);
                }
                None => {
                    report.invalid(path(field, "alpha_max_rad"), "is required for GAIT_TYPE_SHOULDER_STEP")
                }
            }
            if g.stroke_m.is_some() {
                report.invalid(
                    path(field, "stroke_m"),
                    "is not used by GAIT_TYPE_SHOULDER_STEP; leave it unset",
                );
            }
        }
        _ => {}
    }
    report.opt(&path(field, "swing_height_m"), g.swing_height_m, Report::positive);
    report.opt(&path(field, "servo_speed_rad_s"), g.servo_speed_rad_s, Report::positive);
    report.opt(&path(field, "command_period_s"), g.command_period_s, Report::positive);
    report.opt(&path(field, "cycle_period_s"), g.cycle_period_s, Report::positive);
    if g.steps == Some(0) {
        report.invalid(path(field, "steps"), "must be at least 1");
    }
}

/// Checks a walk scenario (absent = a 1 m walk of the default robot).
pub fn walk_scenario(field: &str, w: Option<&WalkScenario>, report: &mut Report) {
    let Some(w) = w else { return };
    robot(&path(field, "robot"), w.robot.as_ref(), report);
    report.opt(&path(field, "distance_m"), w.distance_m, Report::positive);
    report.opt(&path(field, "heading_rad"), w.heading_rad, Report::finite);
    if w.trials == Some(0) {
        report.invalid(path(field, "trials"), "must be at least 1");
    }
    if let Some(m) = w.torque_margin
        && !(m.is_finite() && m > 0.0 && m <= 1.0)
    {
        report.invalid(path(field, "torque_margin"), format!("must be in (0, 1], got {m}"));
    }
}

fn leg_geometry(field: &str, l: &LegGeometry, report: &mut Report) {
    report.opt(&path(field, "shoulder_m"), l.shoulder_m, Report::positive);
    report.opt(&path(field, "upper_arm_m"), l.upper_arm_m, Report::positive);
    report.opt(&path(field, "forearm_m"), l.forearm_m, Report::positive);
    report.opt(&path(field, "wrist_m"), l.wrist_m, Report::non_negative);
    report.opt(&path(field, "mount_radius_m"), l.mount_radius_m, Report::positive);
    report.opt(&path(field, "leg_mass_kg"), l.leg_mass_kg, Report::positive);
    let yaw = path(field, "mount_yaw_rad");
    if !l.mount_yaw_rad.is_empty() && l.mount_yaw_rad.len() != 4 {
        report.invalid(
            yaw.clone(),
            format!("needs 4 values (one per leg) or none, got {}", l.mount_yaw_rad.len()),
        );
    }
    for (k, &v) in l.mount_yaw_rad.iter().enumerate() {
        report.finite(format!("{yaw}[{k}]"), v);
    }
}

fn servo_spec(field: &str, s: &ServoSpec, report: &mut Report) {
    let known = KNOWN_SERVOS.contains(&s.model.as_str());
    if !known {
        let missing: Vec<&str> = [
            ("stall_torque_nm", s.stall_torque_nm.is_none()),
            ("no_load_speed_rad_s", s.no_load_speed_rad_s.is_none()),
            ("position_ticks", s.position_ticks.is_none()),
            ("position_range_rad", s.position_range_rad.is_none()),
        ]
        .into_iter()
        .filter_map(|(name, absent)| absent.then_some(name))
        .collect();
        if !missing.is_empty() {
            report.invalid(
                path(field, "model"),
                format!(
                    "{:?} is not one of {KNOWN_SERVOS:?}, so {} must be given",
                    s.model,
                    missing.join(", ")
                ),
            );
        }
    }
    report.opt(&path(field, "stall_torque_nm"), s.stall_torque_nm, Report::positive);
    report.opt(&path(field, "no_load_speed_rad_s"), s.no_load_speed_rad_s, Report::positive);
    if let Some(t) = s.position_ticks
        && t < 2
    {
        report.invalid(path(field, "position_ticks"), format!("must be at least 2, got {t}"));
    }
    report.opt(&path(field, "position_range_rad"), s.position_range_rad, Report::positive);
    report.opt(&path(field, "deadband_rad"), s.deadband_rad, Report::non_negative);
    report.opt(&path(field, "backlash_rad"), s.backlash_rad, Report::non_negative);
    report.opt(&path(field, "tracking_noise_rad"), s.tracking_noise_rad, Report::non_negative);
}

#[cfg(test)]
mod tests {
    use swarmgear_proto::v1::ServoSet;

    use super::*;

    fn fields(report: Report) -> Vec<String> {
        match report.finish() {
            Ok(()) => Vec::new(),
            Err(super::super::Rejection::Invalid { violations }) => {
                violations.into_iter().map(|v| v.field).collect()
            }
            Err(other) => panic!("unexpected {other}"),
        }
    }

    fn paper_best() -> GaitParams {
        GaitParams {
            r#type: GaitType::ShoulderStep as i32,
            beta_init_rad: 45f64.to_radians(),
            alpha_max_rad: Some(20f64.to_radians()),
            servo_speed_rad_s: Some(45f64.to_radians()),
            command_period_s: Some(0.025),
            ..GaitParams::default()
        }
    }

    #[test]
    fn the_papers_best_gait_is_valid() {
        let mut report = Report::new();
        gait_params("gait", &paper_best(), &mut report);
        assert_eq!(fields(report), Vec::<String>::new());
    }

    #[test]
    fn gait_fields_must_fit_the_type() {
        let mut report = Report::new();
        let g = GaitParams { stroke_m: Some(0.19), beta_init_rad: 2.0, ..paper_best() };
        gait_params("gait", &g, &mut report);
        assert_eq!(fields(report), ["gait.beta_init_rad", "gait.stroke_m"]);
        let mut report = Report::new();
        let g = GaitParams { r#type: GaitType::Trot as i32, steps: Some(0), ..paper_best() };
        gait_params("gait", &g, &mut report);
        assert_eq!(fields(report), ["gait.stroke_m", "gait.alpha_max_rad", "gait.steps"]);
    }

    #[test]
    fn servo_ids_must_be_twelve_distinct_bus_ids() {
        let mut ids: Vec<u32> = (1..=12).collect();
        ids[5] = 3;
        ids[7] = 253;
        let mut report = Report::new();
        robot("robot", Some(&Robot { servo_ids: ids, ..Robot::default() }), &mut report);
        assert_eq!(fields(report), ["robot.servo_ids[5]", "robot.servo_ids[7]"]);
    }

    #[test]
    fn unknown_servo_models_need_their_data() {
        let custom = ServoSpec { model: "XM-430".into(), stall_torque_nm: Some(4.1), ..ServoSpec::default() };
        let r = Robot {
            servos: Some(ServoSet { shoulder: Some(custom), ..ServoSet::default() }),
            ..Robot::default()
        };
        let mut report = Report::new();
        robot("robot", Some(&r), &mut report);
        let Err(super::super::Rejection::Invalid { violations }) = report.finish() else { panic!("invalid") };
        assert_eq!(violations[0].field, "robot.servos.shoulder.model");
        assert!(violations[0].description.contains("no_load_speed_rad_s"), "{}", violations[0].description);
    }
}
