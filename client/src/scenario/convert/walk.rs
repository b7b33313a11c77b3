//! The `[robot]`, `[walker]` and `[gait]` sections → the walker configuration, the gait and the
//! fidelity of the walking leader ([`WalkSetup`]), and the walked path as a leader trajectory.
//!
//! Separate from the swarm sections (`convert.rs`) because the walk is a scenario of its own: it
//! builds without a swarm, and a swarm only takes its trajectory.

use swarmgear_model::Vec3;
use swarmgear_model::gait::{GaitParams, GaitType, Type2Compensation};
use swarmgear_model::servo::{ServoModel, ServoSpec, TrackingSettings};
use swarmgear_model::trajectory::Trajectory;
use swarmgear_model::walker::{SwaySettings, WalkerConfig};
use swarmgear_optimizer::gait_tuning::WalkerFidelity;
use swarmgear_physics::PhysicsParams;

use super::Ctx;
use crate::scenario::spec::{GaitSpec, RobotSpec, WalkerSpec};
use crate::scenario::{ScenarioError, WalkSetup};

fn servo(
    cx: &Ctx<'_>,
    key: &str,
    name: Option<&str>,
    default: ServoSpec,
) -> Result<ServoSpec, ScenarioError> {
    let Some(name) = name else { return Ok(default) };
    let model = match name.to_ascii_uppercase().replace('_', "-").as_str() {
        "MX-106" => ServoModel::Mx106,
        "MX-64" => ServoModel::Mx64,
        "MX-28" => ServoModel::Mx28,
        "AX-12" | "AX-12A" => ServoModel::Ax12,
        _ => {
            return Err(
                cx.err(key, format!("unknown servo `{name}`; expected MX-106, MX-64, MX-28 or AX-12"))
            );
        }
    };
    Ok(ServoSpec::of(model))
}

pub(super) fn walk_setup(
    cx: &Ctx<'_>,
    robot: Option<&RobotSpec>,
    g: &GaitSpec,
    w: Option<&WalkerSpec>,
    seed: u64,
) -> Result<WalkSetup, ScenarioError> {
    let mut cfg = if w.and_then(|w| w.ideal).unwrap_or(false) {
        WalkerConfig::ideal()
    } else {
        WalkerConfig::default()
    };
    cfg.seed = seed;
    if let Some(r) = robot {
        let leg = &mut cfg.robot.leg;
        leg.shoulder_m = r.shoulder.unwrap_or(leg.shoulder_m);
        leg.upper_arm_m = r.upper_arm.unwrap_or(leg.upper_arm_m);
        leg.forearm_m = r.forearm.unwrap_or(leg.forearm_m);
        leg.foot_offset_m = r.foot_offset.unwrap_or(leg.foot_offset_m);
        cfg.robot.mount_radius_m = r.mount_radius.unwrap_or(cfg.robot.mount_radius_m);
        cfg.robot.body_mass_kg = r.body_mass.unwrap_or(cfg.robot.body_mass_kg);
        if let Some(y) = r.mount_yaw_deg {
            cfg.robot.mount_yaw_rad = y.map(f64::to_radians);
        }
        cfg.servos.alpha = servo(cx, "robot.servo_alpha", r.servo_alpha.as_deref(), cfg.servos.alpha)?;
        cfg.servos.beta = servo(cx, "robot.servo_beta", r.servo_beta.as_deref(), cfg.servos.beta)?;
        cfg.servos.gamma = servo(cx, "robot.servo_gamma", r.servo_gamma.as_deref(), cfg.servos.gamma)?;
        cfg.robot.validate().map_err(|e| cx.err("robot", e))?;
    }
    if let Some(w) = w {
        cfg.torque_margin = w.torque_margin.unwrap_or(cfg.torque_margin);
        let t: &mut TrackingSettings = &mut cfg.tracking;
        t.noise_std_rad = w.noise_std_deg.map_or(t.noise_std_rad, f64::to_radians);
        t.backlash_rad = w.backlash_deg.map_or(t.backlash_rad, f64::to_radians);
        if let Some(sway) = w.sway {
            cfg.sway = SwaySettings { enabled: sway, ..cfg.sway };
        }
        cfg.validate().map_err(|e| cx.err("walker", e))?;
    }
    let fidelity = match w.and_then(|w| w.fidelity.as_deref()) {
        None | Some("kinematic") => WalkerFidelity::Kinematic,
        Some("physics") => WalkerFidelity::Physics,
        Some(other) => {
            return Err(cx.err(
                "walker.fidelity",
                format!("unknown fidelity `{other}`; expected kinematic or physics"),
            ));
        }
    };
    let mut physics = PhysicsParams::default();
    if let Some(mu) = w.and_then(|w| w.friction) {
        if fidelity != WalkerFidelity::Physics {
            return Err(cx.err("walker.friction", "`friction` needs fidelity = \"physics\""));
        }
        physics.friction = mu;
        physics.validate().map_err(|e| cx.err("walker.friction", e))?;
    }
    let gait_type = match g.gait_type.unwrap_or(2) {
        1 => GaitType::Type1,
        2 => GaitType::Type2,
        other => {
            return Err(cx.err("gait.type", format!("gait type {other} does not exist; expected 1 or 2")));
        }
    };
    let mut p = match gait_type {
        GaitType::Type1 => GaitParams::paper_type1(),
        GaitType::Type2 => GaitParams::paper_type2(),
    };
    let type1_keys = [
        ("stance_start_fraction", g.stance_start_fraction),
        ("stroke_fraction", g.stroke_fraction),
        ("spiral_compression", g.spiral_compression),
    ];
    let type2_keys =
        [("alpha_max_deg", g.alpha_max_deg), ("swing_height", g.swing_height), ("dwell", g.dwell)];
    let (foreign, other) = match gait_type {
        GaitType::Type1 => (&type2_keys, 2),
        GaitType::Type2 => (&type1_keys, 1),
    };
    if let Some((k, _)) = foreign.iter().find(|(_, v)| v.is_some()) {
        return Err(cx.err(&format!("gait.{k}"), format!("`{k}` belongs to gait type {other}")));
    }
    if gait_type == GaitType::Type1 && g.compensation.is_some() {
        return Err(cx.err("gait.compensation", "`compensation` belongs to gait type 2"));
    }
    p.beta_init_rad = g.beta_init_deg.map_or(p.beta_init_rad, f64::to_radians);
    p.servo_speed_rad_s = g.servo_speed_deg_s.map_or(p.servo_speed_rad_s, f64::to_radians);
    p.command_period_s = g.command_period.unwrap_or(p.command_period_s);
    p.steps = g.steps.unwrap_or(p.steps);
    p.type1.stance_start_fraction = g.stance_start_fraction.unwrap_or(p.type1.stance_start_fraction);
    p.type1.stroke_fraction = g.stroke_fraction.unwrap_or(p.type1.stroke_fraction);
    p.type1.spiral_compression = g.spiral_compression.unwrap_or(p.type1.spiral_compression);
    p.type2.alpha_max_rad = g.alpha_max_deg.map_or(p.type2.alpha_max_rad, f64::to_radians);
    p.type2.swing_height_m = g.swing_height.unwrap_or(p.type2.swing_height_m);
    p.type2.dwell_s = g.dwell.unwrap_or(p.type2.dwell_s);
    p.type2.compensation = match g.compensation.as_deref() {
        None | Some("paper_xi") => Type2Compensation::PaperXi,
        Some("exact_ik") => Type2Compensation::ExactIk,
        Some(other) => {
            return Err(cx.err(
                "gait.compensation",
                format!("unknown compensation `{other}`; expected paper_xi or exact_ik"),
            ));
        }
    };
    p.validate_ranges(&cfg.servos).map_err(|e| cx.err(&gait_key(&e), e))?;
    if let Some(dist) = g.distance {
        if g.steps.is_some() {
            return Err(cx.err("gait.distance", "give `steps` or `distance`, not both"));
        }
        if dist <= 0.0 {
            return Err(cx.err("gait.distance", format!("distance = {dist} must be > 0")));
        }
        p = p.covering(&cfg.robot, dist).map_err(|e| cx.err("gait.distance", e))?;
    }
    p.validate(&cfg.robot, &cfg.servos).map_err(|e| cx.err(&gait_key(&e), e))?;
    Ok(WalkSetup { walker: cfg, gait: p, distance_m: g.distance, fidelity, physics })
}

fn gait_key(e: &swarmgear_model::gait::GaitError) -> String {
    use swarmgear_model::gait::GaitError as E;
    let key = match e {
        E::NonFinite { field, .. } | E::OutOfRange { field, .. } => match *field {
            "beta_init_rad" => "beta_init_deg",
            "servo_speed_rad_s" => "servo_speed_deg_s",
            "command_period_s" => "command_period",
            "alpha_max_rad" | "type2.alpha_max_rad" => "alpha_max_deg",
            "swing_height_m" | "type2.swing_height_m" => "swing_height",
            "type2.dwell_s" => "dwell",
            f => f.rsplit('.').next().unwrap_or(f),
        },
        E::ServoTooFast { .. } => "servo_speed_deg_s",
        _ => return "gait".into(),
    };
    format!("gait.{key}")
}

/// The walking body's path as a leader trajectory (with the body yaw), lifted by `altitude`.
pub(super) fn walk_trajectory(
    cx: &Ctx<'_>,
    w: &WalkSetup,
    altitude: f64,
) -> Result<Trajectory, ScenarioError> {
    let run = w.simulate().map_err(|e| cx.err("gait", e))?;
    let times = run.body.iter().map(|b| b.t).collect();
    let positions = run.body.iter().map(|b| b.position + Vec3::new(0.0, 0.0, altitude)).collect();
    let yaws = run.body.iter().map(|b| b.yaw).collect();
    Trajectory::from_parts(times, positions, Some(yaws)).map_err(|e| cx.err("gait", e))
}
