//! The walking leader on the wire: leg geometry, servos, the walker's imperfections and gait
//! parameters as the model's `WalkerConfig` and `GaitParams` (and back), walk metrics and traces.
//!
//! Domain → wire builders write every field explicitly, so a round trip returns the same domain
//! value; a domain setting the wire cannot carry (non-default sway tuning, gravity, bus ids) is a
//! [`ConvertError::Unsupported`] instead of being silently dropped. Wire → domain fills absent
//! fields with the model's defaults, which the proto comments state.

use swarmgear_model::gait::{GaitParams, GaitType, Type1Params, Type2Compensation, Type2Params};
use swarmgear_model::leg::{AngleRange, Joint, JointLimits, LegGeometry, RobotGeometry};
use swarmgear_model::servo::{JointServos, ServoModel, ServoSpec, TrackingSettings};
use swarmgear_model::walker::{ServoId, SwaySettings, WalkMetrics, WalkResult, WalkerConfig};

use super::{ConvertError, finite, path};
use crate::v1;
use swarmgear_optimizer::gait_tuning::WalkerFidelity;

/// A walk scenario in domain terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WalkSetting {
    /// The robot, servos and imperfections (seed 0: the call's seed is applied by the caller).
    pub walker: WalkerConfig,
    /// Commanded walk length, m.
    pub distance_m: f64,
    /// Seeded trials per evaluation; `None` = the caller's default.
    pub trials: Option<usize>,
    /// Which walker simulates the walks.
    pub fidelity: WalkerFidelity,
}

/// The wire's `WalkerFidelity` (an unknown number is invalid).
pub fn walker_fidelity(field: &str, value: i32) -> Result<WalkerFidelity, ConvertError> {
    match v1::WalkerFidelity::try_from(value) {
        Ok(v1::WalkerFidelity::Unspecified | v1::WalkerFidelity::Kinematic) => Ok(WalkerFidelity::Kinematic),
        Ok(v1::WalkerFidelity::Physics) => Ok(WalkerFidelity::Physics),
        Err(_) => Err(ConvertError::invalid(field.to_owned(), format!("unknown walker fidelity {value}"))),
    }
}

/// A walker fidelity on the wire.
pub fn walker_fidelity_to_proto(f: WalkerFidelity) -> i32 {
    match f {
        WalkerFidelity::Kinematic => v1::WalkerFidelity::Kinematic as i32,
        WalkerFidelity::Physics => v1::WalkerFidelity::Physics as i32,
    }
}

/// A `WalkScenario` (absent = the default robot walking 1 m) as the model's walker setting.
pub fn walk_scenario(field: &str, w: Option<&v1::WalkScenario>) -> Result<WalkSetting, ConvertError> {
    let default = v1::WalkScenario::default();
    let w = w.unwrap_or(&default);
    let mut walker = WalkerConfig::default();
    robot(&path(field, "robot"), w.robot.as_ref(), &mut walker)?;
    if let Some(t) = &w.tracking {
        tracking(&path(field, "tracking"), t, &mut walker.tracking)?;
    }
    if let Some(sway) = w.sway {
        walker.sway.enabled = sway;
    }
    if let Some(m) = w.torque_margin {
        if !(m.is_finite() && m > 0.0 && m <= 1.0) {
            return Err(ConvertError::invalid(
                path(field, "torque_margin"),
                format!("must be in (0, 1], got {m}"),
            ));
        }
        walker.torque_margin = m;
    }
    if let Some(h) = w.heading_rad
        && h != 0.0
    {
        return Err(ConvertError::unsupported(path(field, "heading_rad"), "the walker walks along +x only"));
    }
    let distance_m = match w.distance_m {
        None => 1.0,
        Some(d) if d.is_finite() && d > 0.0 && d <= 100.0 => d,
        Some(d) => {
            return Err(ConvertError::invalid(
                path(field, "distance_m"),
                format!("must be in (0, 100], got {d}"),
            ));
        }
    };
    let trials = match w.trials {
        None => None,
        Some(t @ 1..=64) => Some(t as usize),
        Some(t) => {
            return Err(ConvertError::invalid(path(field, "trials"), format!("must be in 1..=64, got {t}")));
        }
    };
    walker.validate().map_err(|e| ConvertError::invalid(path(field, "robot"), e))?;
    let fidelity = walker_fidelity(&path(field, "fidelity"), w.fidelity)?;
    Ok(WalkSetting { walker, distance_m, trials, fidelity })
}

/// A `WalkSimulation` (at `field`, e.g. `walk`) as the walker and the gait to walk. Simulate
/// walks once, so `trials` must be absent or 1.
pub fn walk_simulation(
    field: &str,
    s: &v1::WalkSimulation,
) -> Result<(WalkerConfig, GaitParams), ConvertError> {
    let w = walk_scenario(&path(field, "walk"), s.walk.as_ref())?;
    if w.fidelity != WalkerFidelity::Kinematic {
        return Err(ConvertError::unsupported(
            path(field, "walk.fidelity"),
            "Simulate runs the kinematic walker; the physics walker is served by gait tuning",
        ));
    }
    if w.trials.is_some_and(|t| t != 1) {
        return Err(ConvertError::unsupported(
            path(field, "walk.trials"),
            "Simulate walks once (trials = 1)",
        ));
    }
    let g = s.gait.as_ref().ok_or_else(|| ConvertError::missing(path(field, "gait")))?;
    let gait = gait_params(&path(field, "gait"), g, &w.walker.robot, w.distance_m)?;
    Ok((w.walker, gait))
}

/// A walk simulation on the wire (domain → wire).
pub fn walk_simulation_to_proto(
    walker: &WalkerConfig,
    gait: &GaitParams,
    distance_m: f64,
) -> Result<v1::WalkSimulation, ConvertError> {
    Ok(v1::WalkSimulation {
        walk: Some(walk_scenario_to_proto(walker, distance_m, None)?),
        gait: Some(gait_params_to_proto(gait, &walker.robot)),
    })
}

/// The walker setting on the wire (every field explicit). Sway details other than on/off, a
/// non-standard gravity and the walker's own seed are not carried (the call's seed is).
pub fn walk_scenario_to_proto(
    walker: &WalkerConfig,
    distance_m: f64,
    trials: Option<usize>,
) -> Result<v1::WalkScenario, ConvertError> {
    let default_sway = SwaySettings { enabled: walker.sway.enabled, ..SwaySettings::default() };
    if walker.sway != default_sway {
        return Err(ConvertError::unsupported(
            "walk.sway",
            "only the default sway model (on or off) is carried",
        ));
    }
    if walker.robot.gravity_m_s2 != RobotGeometry::default().gravity_m_s2 {
        return Err(ConvertError::unsupported("walk.robot", "only standard gravity is carried"));
    }
    let t = &walker.tracking;
    Ok(v1::WalkScenario {
        robot: Some(robot_to_proto(&walker.robot, &walker.servos)),
        distance_m: Some(distance_m),
        heading_rad: None,
        trials: trials.map(|t| t as u32),
        torque_margin: Some(walker.torque_margin),
        tracking: Some(v1::ServoTracking {
            quantise: Some(t.quantise),
            deadband: Some(t.deadband),
            backlash_rad: Some(t.backlash_rad),
            noise_std_rad: Some(t.noise_std_rad),
            noise_correlation_s: Some(t.noise_correlation_s),
        }),
        sway: Some(walker.sway.enabled),
        // The caller sets another walker where it has one (gait tuning); a walk alone is kinematic.
        fidelity: v1::WalkerFidelity::Kinematic as i32,
    })
}

/// The robot geometry and servos on the wire (every field explicit; default bus ids).
pub fn robot_to_proto(r: &RobotGeometry, s: &JointServos) -> v1::Robot {
    v1::Robot {
        servos: Some(v1::ServoSet {
            shoulder: Some(servo_to_proto(&s.alpha)),
            upper_arm: Some(servo_to_proto(&s.beta)),
            forearm: Some(servo_to_proto(&s.gamma)),
        }),
        ..robot_geometry_to_proto(r)
    }
}

/// The robot geometry on the wire, without servos (every geometry field explicit).
pub fn robot_geometry_to_proto(r: &RobotGeometry) -> v1::Robot {
    let l = &r.leg;
    let range = |a: AngleRange| Some(v1::Range { min: a.min, max: a.max });
    v1::Robot {
        legs: Some(v1::LegGeometry {
            shoulder_m: Some(l.shoulder_m),
            upper_arm_m: Some(l.upper_arm_m),
            forearm_m: Some(l.forearm_m),
            wrist_m: Some(l.wrist_m),
            mount_radius_m: Some(r.mount_radius_m),
            mount_yaw_rad: r.mount_yaw_rad.to_vec(),
            leg_mass_kg: None,
            foot_offset_m: Some(l.foot_offset_m),
            shoulder_mass_kg: Some(l.shoulder_mass_kg),
            upper_arm_mass_kg: Some(l.upper_arm_mass_kg),
            forearm_mass_kg: Some(l.forearm_mass_kg),
            joint_limits: Some(v1::JointLimits {
                alpha_rad: range(l.limits.alpha),
                beta_rad: range(l.limits.beta),
                gamma_rad: range(l.limits.gamma),
            }),
        }),
        servos: None,
        servo_ids: Vec::new(),
        body_mass_kg: Some(r.body_mass_kg),
    }
}

/// One servo's data on the wire (every field explicit).
pub fn servo_to_proto(s: &ServoSpec) -> v1::ServoSpec {
    v1::ServoSpec {
        model: s.model.name().to_owned(),
        stall_torque_nm: Some(s.stall_torque_nm),
        no_load_speed_rad_s: Some(s.no_load_speed_rad_s),
        position_ticks: Some(s.ticks_per_range),
        position_range_rad: Some(s.range_rad),
        deadband_rad: None,
        backlash_rad: None,
        tracking_noise_rad: None,
        zero_tick: Some(s.zero_tick),
        min_tick: Some(s.min_tick),
        max_tick: Some(s.max_tick),
        model_number: Some(u32::from(s.model_number)),
        deadband_ticks: Some(s.deadband_ticks),
    }
}

fn positive_opt(field: &str, v: Option<f64>, default: f64) -> Result<f64, ConvertError> {
    match v {
        None => Ok(default),
        Some(v) if v.is_finite() && v > 0.0 => Ok(v),
        Some(v) => Err(ConvertError::invalid(field, format!("must be finite and > 0, got {v}"))),
    }
}

fn non_negative_opt(field: &str, v: Option<f64>, default: f64) -> Result<f64, ConvertError> {
    match v {
        None => Ok(default),
        Some(v) if v.is_finite() && v >= 0.0 => Ok(v),
        Some(v) => Err(ConvertError::invalid(field, format!("must be finite and >= 0, got {v}"))),
    }
}

fn angle_range(field: &str, r: Option<&v1::Range>, default: AngleRange) -> Result<AngleRange, ConvertError> {
    let Some(r) = r else { return Ok(default) };
    let lo = finite(&path(field, "min"), r.min)?;
    let hi = finite(&path(field, "max"), r.max)?;
    if lo >= hi {
        return Err(ConvertError::invalid(field, format!("min {lo} must be < max {hi}")));
    }
    Ok(AngleRange::new(lo, hi))
}

/// The robot's legs, mounts and body mass from the wire into `geo` (absent fields keep `geo`'s
/// values; the servos are read by the caller that needs them).
pub(crate) fn robot_geometry(
    field: &str,
    r: &v1::Robot,
    geo: &mut RobotGeometry,
) -> Result<(), ConvertError> {
    if let Some(l) = &r.legs {
        let lf = |name: &str| path(&path(field, "legs"), name);
        let d = LegGeometry::default();
        let leg = &mut geo.leg;
        leg.shoulder_m = positive_opt(&lf("shoulder_m"), l.shoulder_m, d.shoulder_m)?;
        leg.upper_arm_m = positive_opt(&lf("upper_arm_m"), l.upper_arm_m, d.upper_arm_m)?;
        leg.forearm_m = positive_opt(&lf("forearm_m"), l.forearm_m, d.forearm_m)?;
        leg.wrist_m = non_negative_opt(&lf("wrist_m"), l.wrist_m, d.wrist_m)?;
        leg.foot_offset_m = non_negative_opt(&lf("foot_offset_m"), l.foot_offset_m, d.foot_offset_m)?;
        // A total leg mass scales the default segment masses; explicit segments win.
        let scale = match l.leg_mass_kg {
            None => 1.0,
            Some(m) => positive_opt(&lf("leg_mass_kg"), Some(m), 1.0)? / d.mass_kg(),
        };
        leg.shoulder_mass_kg =
            non_negative_opt(&lf("shoulder_mass_kg"), l.shoulder_mass_kg, scale * d.shoulder_mass_kg)?;
        leg.upper_arm_mass_kg =
            non_negative_opt(&lf("upper_arm_mass_kg"), l.upper_arm_mass_kg, scale * d.upper_arm_mass_kg)?;
        leg.forearm_mass_kg =
            non_negative_opt(&lf("forearm_mass_kg"), l.forearm_mass_kg, scale * d.forearm_mass_kg)?;
        if let Some(j) = &l.joint_limits {
            let jf = |name: &str| path(&lf("joint_limits"), name);
            leg.limits = JointLimits {
                alpha: angle_range(&jf("alpha_rad"), j.alpha_rad.as_ref(), d.limits.alpha)?,
                beta: angle_range(&jf("beta_rad"), j.beta_rad.as_ref(), d.limits.beta)?,
                gamma: angle_range(&jf("gamma_rad"), j.gamma_rad.as_ref(), d.limits.gamma)?,
            };
        }
        geo.mount_radius_m = positive_opt(&lf("mount_radius_m"), l.mount_radius_m, geo.mount_radius_m)?;
        match l.mount_yaw_rad.len() {
            0 => {}
            4 => {
                for (k, &y) in l.mount_yaw_rad.iter().enumerate() {
                    geo.mount_yaw_rad[k] = finite(&format!("{}[{k}]", lf("mount_yaw_rad")), y)?;
                }
            }
            n => {
                return Err(ConvertError::invalid(
                    lf("mount_yaw_rad"),
                    format!("needs 4 values or none, got {n}"),
                ));
            }
        }
    }
    geo.body_mass_kg = positive_opt(&path(field, "body_mass_kg"), r.body_mass_kg, geo.body_mass_kg)?;
    Ok(())
}

fn robot(field: &str, r: Option<&v1::Robot>, walker: &mut WalkerConfig) -> Result<(), ConvertError> {
    let Some(r) = r else { return Ok(()) };
    robot_geometry(field, r, &mut walker.robot)?;
    if !r.servo_ids.is_empty() && r.servo_ids.iter().copied().ne(1..=12u32) {
        return Err(ConvertError::unsupported(
            path(field, "servo_ids"),
            "the schedules address the servos as 1 + 3·leg + joint (ids 1..=12)",
        ));
    }
    if let Some(s) = &r.servos {
        let sf = |name: &str| path(&path(field, "servos"), name);
        let servos = &mut walker.servos;
        for (name, spec, slot) in [
            ("shoulder", &s.shoulder, &mut servos.alpha),
            ("upper_arm", &s.upper_arm, &mut servos.beta),
            ("forearm", &s.forearm, &mut servos.gamma),
        ] {
            if let Some(spec) = spec {
                *slot = servo(&sf(name), spec)?;
            }
        }
    }
    Ok(())
}

fn servo_model(field: &str, name: &str) -> Result<ServoModel, ConvertError> {
    [ServoModel::Mx106, ServoModel::Mx64, ServoModel::Mx28, ServoModel::Ax12]
        .into_iter()
        .find(|m| m.name() == name)
        .ok_or_else(|| {
            ConvertError::unsupported(
                path(field, "model"),
                format!("{name:?}: the model knows MX-106, MX-64, MX-28 and AX-12 only"),
            )
        })
}

fn servo(field: &str, s: &v1::ServoSpec) -> Result<ServoSpec, ConvertError> {
    let model = servo_model(field, &s.model)?;
    for (name, v) in [
        ("deadband_rad", s.deadband_rad),
        ("backlash_rad", s.backlash_rad),
        ("tracking_noise_rad", s.tracking_noise_rad),
    ] {
        if v.is_some() {
            return Err(ConvertError::unsupported(
                path(field, name),
                "the walker models tracking imperfections alike for every joint: use walk.tracking",
            ));
        }
    }
    let d = ServoSpec::of(model);
    let ticks = match s.position_ticks {
        None => d.ticks_per_range,
        Some(t) if t >= 2 => t,
        Some(t) => {
            return Err(ConvertError::invalid(
                path(field, "position_ticks"),
                format!("must be >= 2, got {t}"),
            ));
        }
    };
    let model_number = match s.model_number {
        None => d.model_number,
        Some(n) => u16::try_from(n).map_err(|_| {
            ConvertError::invalid(path(field, "model_number"), format!("must fit 16 bits, got {n}"))
        })?,
    };
    let spec = ServoSpec {
        model,
        stall_torque_nm: positive_opt(&path(field, "stall_torque_nm"), s.stall_torque_nm, d.stall_torque_nm)?,
        no_load_speed_rad_s: positive_opt(
            &path(field, "no_load_speed_rad_s"),
            s.no_load_speed_rad_s,
            d.no_load_speed_rad_s,
        )?,
        ticks_per_range: ticks,
        range_rad: positive_opt(&path(field, "position_range_rad"), s.position_range_rad, d.range_rad)?,
        zero_tick: s.zero_tick.unwrap_or(d.zero_tick),
        min_tick: s.min_tick.unwrap_or(d.min_tick),
        max_tick: s.max_tick.unwrap_or(d.max_tick),
        model_number,
        deadband_ticks: s.deadband_ticks.unwrap_or(d.deadband_ticks),
    };
    if !(spec.min_tick <= spec.zero_tick && spec.zero_tick <= spec.max_tick) {
        return Err(ConvertError::invalid(
            path(field, "zero_tick"),
            format!(
                "needs min_tick {} <= zero_tick {} <= max_tick {}",
                spec.min_tick, spec.zero_tick, spec.max_tick
            ),
        ));
    }
    Ok(spec)
}

fn tracking(field: &str, t: &v1::ServoTracking, out: &mut TrackingSettings) -> Result<(), ConvertError> {
    let d = TrackingSettings::default();
    *out = TrackingSettings {
        quantise: t.quantise.unwrap_or(d.quantise),
        deadband: t.deadband.unwrap_or(d.deadband),
        backlash_rad: non_negative_opt(&path(field, "backlash_rad"), t.backlash_rad, d.backlash_rad)?,
        noise_std_rad: non_negative_opt(&path(field, "noise_std_rad"), t.noise_std_rad, d.noise_std_rad)?,
        noise_correlation_s: non_negative_opt(
            &path(field, "noise_correlation_s"),
            t.noise_correlation_s,
            d.noise_correlation_s,
        )?,
    };
    Ok(())
}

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
            trace.position.push(super::vec3_to_proto(&p));
        }
    }
    v1::WalkTrace {
        times_s: w.body.iter().take(n).map(|b| b.t).collect(),
        body: w.body.iter().take(n).map(|b| super::vec3_to_proto(&b.position)).collect(),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn walker() -> WalkerConfig {
        let mut w = WalkerConfig::default();
        w.robot.leg.foot_offset_m = 0.01;
        w.robot.body_mass_kg = 2.2;
        w.robot.mount_yaw_rad[1] = 2.4;
        w.servos.alpha = ServoSpec::of(ServoModel::Mx64);
        w.tracking.noise_std_rad = 0.001;
        w.sway.enabled = false;
        w.torque_margin = 0.7;
        w
    }

    #[test]
    fn walker_round_trips_exactly() {
        let w = walker();
        let wire = walk_scenario_to_proto(&w, 1.5, Some(3)).expect("carried");
        let back = walk_scenario("walk", Some(&wire)).expect("converts");
        assert_eq!(
            back,
            WalkSetting { walker: w, distance_m: 1.5, trials: Some(3), fidelity: WalkerFidelity::Kinematic }
        );
        let default = walk_scenario("walk", None).expect("defaults");
        assert_eq!(default.walker, WalkerConfig::default());
        assert_eq!((default.distance_m, default.trials), (1.0, None));
    }

    #[test]
    fn gaits_round_trip_exactly() {
        let robot = RobotGeometry::default();
        let mut t2 = GaitParams::paper_type2();
        t2.type2.compensation = Type2Compensation::ExactIk;
        t2.type2.dwell_s = 0.5;
        let mut t1 = GaitParams::paper_type1();
        t1.type1.stroke_fraction = 0.55;
        for p in [t1, t2] {
            let wire = gait_params_to_proto(&p, &robot);
            assert_eq!(gait_params("gait", &wire, &robot, 1.0).expect("converts"), p);
        }
        // Without steps the gait covers the distance.
        let wire = v1::GaitParams { steps: None, ..gait_params_to_proto(&t2, &robot) };
        let p = gait_params("gait", &wire, &robot, 1.0).expect("converts");
        assert_eq!(p, t2.covering(&robot, 1.0).expect("covers"));
    }

    #[test]
    fn bad_fields_are_named() {
        let robot = RobotGeometry::default();
        let mut g = gait_params_to_proto(&GaitParams::paper_type2(), &robot);
        g.alpha_max_rad = None;
        assert_eq!(
            gait_params("walk.gait", &g, &robot, 1.0).expect_err("missing").field(),
            "walk.gait.alpha_max_rad"
        );
        let mut g = gait_params_to_proto(&GaitParams::paper_type1(), &robot);
        g.stroke_m = Some(0.5);
        assert_eq!(gait_params("g", &g, &robot, 1.0).expect_err("disagree").field(), "g.stroke_m");
        g.stroke_m = None;
        g.servo_speed_rad_s = Some(f64::NAN);
        assert_eq!(gait_params("g", &g, &robot, 1.0).expect_err("NaN").field(), "g.servo_speed_rad_s");
        let mut w = walk_scenario_to_proto(&walker(), 1.0, None).expect("carried");
        if let Some(s) = w.robot.as_mut().and_then(|r| r.servos.as_mut()).and_then(|s| s.forearm.as_mut()) {
            s.model = "XM-430".into();
        }
        let e = walk_scenario("walk", Some(&w)).expect_err("unknown servo");
        assert_eq!(e.field(), "walk.robot.servos.forearm.model");
        let w = v1::WalkScenario { torque_margin: Some(1.5), ..v1::WalkScenario::default() };
        assert_eq!(walk_scenario("walk", Some(&w)).expect_err("margin").field(), "walk.torque_margin");
        let mut sway = walker();
        sway.sway.damping_ratio = 0.5;
        assert!(matches!(walk_scenario_to_proto(&sway, 1.0, None), Err(ConvertError::Unsupported { .. })));
    }

    #[test]
    fn trial_metrics_round_trip() {
        let m = swarmgear_optimizer::gait_tuning::TrialMetrics {
            mean_crosstrack_m: 0.01,
            max_crosstrack_m: 0.02,
            worst_crosstrack_m: 0.03,
            yaw_std_rad: 0.004,
            time_per_metre_s: 40.0,
            mean_step_length_m: 0.19,
            end_deviation_m: 0.015,
            distance_m: 1.02,
            max_foot_slip_m: 0.002,
            max_torque_ratio: 0.6,
            max_torque_servo: Some(ServoId { leg: 2, joint: Joint::Beta }),
            trials: 4,
        };
        assert_eq!(trial_metrics_from_proto("m", &trial_metrics_to_proto(&m)).expect("converts"), m);
    }

    proptest::proptest! {
        #[test]
        fn any_carried_walker_and_gait_round_trip(
            beta in 0.2f64..1.3,
            speed in 0.1f64..4.0,
            period in 0.005f64..0.2,
            steps in 1usize..40,
            shape in (0.1f64..1.0, 0.1f64..1.0, 0.05f64..2.0),
            alpha in 0.05f64..1.0,
            dwell in 0.0f64..3.0,
            trot in proptest::bool::ANY,
            legs in (0.05f64..0.3, 0.05f64..0.3, 0.0f64..0.05, 0.0f64..1.0),
            tracking in (proptest::bool::ANY, 0.0f64..0.01, 0.0f64..0.01, 0.0f64..2.0),
            margin in 0.05f64..1.0,
        ) {
            let mut w = WalkerConfig::default();
            (w.robot.leg.upper_arm_m, w.robot.leg.forearm_m, w.robot.leg.foot_offset_m, w.robot.leg.forearm_mass_kg) = legs;
            (w.tracking.quantise, w.tracking.backlash_rad, w.tracking.noise_std_rad, w.tracking.noise_correlation_s) =
                tracking;
            w.torque_margin = margin;
            let wire = walk_scenario_to_proto(&w, 1.0, None).expect("carried");
            let back = walk_scenario("walk", Some(&wire)).expect("converts");
            proptest::prop_assert_eq!(back.walker, w);

            let mut p = if trot { GaitParams::paper_type1() } else { GaitParams::paper_type2() };
            (p.beta_init_rad, p.servo_speed_rad_s, p.command_period_s, p.steps) = (beta, speed, period, steps);
            if trot {
                (p.type1.stance_start_fraction, p.type1.stroke_fraction, p.type1.spiral_compression) = shape;
            } else {
                (p.type2.alpha_max_rad, p.type2.swing_height_m, p.type2.dwell_s) = (alpha, shape.0 * 0.1, dwell);
            }
            let robot = w.robot;
            if robot.leg.stance_extent(beta) > 0.0 {
                let wire = gait_params_to_proto(&p, &robot);
                proptest::prop_assert_eq!(gait_params("gait", &wire, &robot, 1.0).expect("converts"), p);
            }
        }
    }
}
