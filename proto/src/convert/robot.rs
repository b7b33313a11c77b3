//! The walking leader on the wire: leg geometry, servos, the walker's imperfections and gait
//! parameters as the model's `WalkerConfig` and `GaitParams` (and back), walk metrics and traces.
//!
//! Domain → wire builders write every field explicitly, so a round trip returns the same domain
//! value; a domain setting the wire cannot carry (non-default sway tuning, gravity, bus ids) is a
//! [`ConvertError::Unsupported`] instead of being silently dropped. Wire → domain fills absent
//! fields with the model's defaults, which the proto comments state.

mod gait_params;
mod report;

use swarmgear_model::gait::GaitParams;
use swarmgear_model::leg::{AngleRange, JointLimits, LegGeometry, RobotGeometry};
use swarmgear_model::servo::{JointServos, ServoModel, ServoSpec, TrackingSettings};
use swarmgear_model::walker::{SwaySettings, WalkerConfig};

use super::{ConvertError, finite, path};
use crate::v1;
pub use gait_params::{gait_params, gait_params_to_proto};
pub use report::{
    servo_id, trial_metrics_from_proto, trial_metrics_to_proto, walk_metrics_to_proto, walk_trace,
};
use swarmgear_optimizer::gait_tuning::WalkerFidelity;
use swarmgear_physics::PhysicsParams;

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
    /// The physics walker's parameters (the wire carries the foot friction; the rest default).
    pub physics: PhysicsParams,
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
    let mut physics = PhysicsParams::default();
    if let Some(mu) = w.physics_friction {
        if !(mu.is_finite() && (0.0..=5.0).contains(&mu)) {
            return Err(ConvertError::invalid(
                path(field, "physics_friction"),
                format!("must be in [0, 5], got {mu}"),
            ));
        }
        physics.friction = mu;
    }
    Ok(WalkSetting { walker, distance_m, trials, fidelity, physics })
}

/// A `WalkSimulation` (at `field`, e.g. `walk`) as the walker setting and the gait to walk.
/// Simulate walks once, so `trials` must be absent or 1.
pub fn walk_simulation(
    field: &str,
    s: &v1::WalkSimulation,
) -> Result<(WalkSetting, GaitParams), ConvertError> {
    let w = walk_scenario(&path(field, "walk"), s.walk.as_ref())?;
    if w.trials.is_some_and(|t| t != 1) {
        return Err(ConvertError::unsupported(
            path(field, "walk.trials"),
            "Simulate walks once (trials = 1)",
        ));
    }
    let g = s.gait.as_ref().ok_or_else(|| ConvertError::missing(path(field, "gait")))?;
    let gait = gait_params(&path(field, "gait"), g, &w.walker.robot, w.distance_m)?;
    Ok((w, gait))
}

/// A walk simulation on the wire (domain → wire), on the kinematic walker.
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

/// A walk simulation on the wire on the physics walker with `physics` (of which only the foot
/// friction is carried; another non-default parameter is refused).
pub fn physics_walk_simulation_to_proto(
    walker: &WalkerConfig,
    physics: &PhysicsParams,
    gait: &GaitParams,
    distance_m: f64,
) -> Result<v1::WalkSimulation, ConvertError> {
    let mut sim = walk_simulation_to_proto(walker, gait, distance_m)?;
    if let Some(w) = sim.walk.as_mut() {
        w.fidelity = walker_fidelity_to_proto(WalkerFidelity::Physics);
        w.physics_friction = physics_friction_to_proto("walk.physics", physics)?;
    }
    Ok(sim)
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
        physics_friction: None,
    })
}

/// The physics walker's parameters on the wire: the foot friction (absent when it is the
/// default); any other non-default parameter is not carried.
pub fn physics_friction_to_proto(field: &str, p: &PhysicsParams) -> Result<Option<f64>, ConvertError> {
    let default = PhysicsParams::default();
    if *p != (PhysicsParams { friction: p.friction, ..default }) {
        return Err(ConvertError::unsupported(
            field,
            "of the physics walker's parameters only the foot friction is carried",
        ));
    }
    Ok((p.friction != default.friction).then_some(p.friction))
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

#[cfg(test)]
mod tests;
