//! Raw scenario sections → validated model and optimizer types, each error tied to its key.

use std::path::Path;

use swarmgear_model::Vec3;
use swarmgear_model::apf::ApfParams;
use swarmgear_model::drone::DroneParams;
use swarmgear_model::gait::{GaitParams, GaitType, Type2Compensation};
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::servo::{ServoModel, ServoSpec, TrackingSettings};
use swarmgear_model::swarm::{Controller, CoupledScheme, MetricsOptions, OffsetFrame, SwarmConfig};
use swarmgear_model::topology::Topology;
use swarmgear_model::trajectory::Trajectory;
use swarmgear_model::walker::{SwaySettings, WalkerConfig};
use swarmgear_optimizer::gait_tuning::WalkerFidelity;
use swarmgear_optimizer::placement::{HalfSpace, SafetyFilterSettings, SlotSettings};
use swarmgear_optimizer::schedule::{DroneLimits, Geofence};
use swarmgear_physics::PhysicsParams;

use super::leader::{self, LeaderIssue};
use super::locate::Locator;
use super::spec::*;
use super::{Scenario, ScenarioError, WalkSetup, invalid_at};

struct Ctx<'a> {
    locator: &'a Locator,
    path: &'a Path,
}

impl Ctx<'_> {
    fn err(&self, key: &str, message: impl std::fmt::Display) -> ScenarioError {
        invalid_at(self.locator, self.path, key, message.to_string())
    }
}

pub(super) fn build(file: ScenarioFile, path: &Path, locator: Locator) -> Result<Scenario, ScenarioError> {
    let cx = Ctx { locator: &locator, path };
    let seed = file.seed.unwrap_or(0);
    let walk = match &file.gait {
        Some(g) => Some(walk_setup(&cx, file.robot.as_ref(), g, file.walker.as_ref(), seed)?),
        None => {
            if file.robot.is_some() || file.walker.is_some() {
                let key = if file.robot.is_some() { "robot" } else { "walker" };
                return Err(cx.err(key, "[robot] and [walker] need a [gait] section"));
            }
            None
        }
    };
    let swarm = match (&file.leader, &file.formation) {
        (Some(l), Some(f)) => Some(swarm_config(&cx, &file, l, f, walk.as_ref(), seed)?),
        (Some(_), None) => return Err(cx.err("leader", "a [leader] needs a [formation] section")),
        (None, Some(_)) => return Err(cx.err("formation", "a [formation] needs a [leader] section")),
        (None, None) => None,
    };
    let (safety, drone_limits) = safety(&cx, file.safety.as_ref())?;
    let place = place(&cx, file.place.as_ref())?;
    let name = file
        .name
        .clone()
        .unwrap_or_else(|| path.file_stem().map_or("scenario".into(), |s| s.to_string_lossy().into_owned()));
    Ok(Scenario {
        name,
        description: file.description.clone().unwrap_or_default(),
        path: path.to_owned(),
        seed,
        swarm,
        safety,
        walk,
        place,
        drone_limits,
        tune: file.tune.clone().unwrap_or_default(),
        file,
        locator: locator.clone(),
    })
}

fn swarm_config(
    cx: &Ctx<'_>,
    file: &ScenarioFile,
    l: &LeaderSpec,
    f: &FormationSpec,
    walk: Option<&WalkSetup>,
    seed: u64,
) -> Result<SwarmConfig, ScenarioError> {
    let base = cx.path.parent().unwrap_or(Path::new("."));
    let leader = if l.generator == "walk" {
        let w = walk.ok_or_else(|| cx.err("leader.generator", "generator `walk` needs a [gait] section"))?;
        walk_trajectory(cx, w, l.altitude.unwrap_or(0.0))?
    } else {
        leader::build(l, base).map_err(|issue| match issue {
            LeaderIssue::Key { key, message } => cx.err(&format!("leader.{key}"), message),
            LeaderIssue::Error(e) => e,
        })?
    };
    let offsets = offsets(cx, f)?;
    let n = offsets.len();
    let topology = match f.topology.as_deref().unwrap_or("star") {
        "star" => Topology::star(n),
        "ring" => Topology::ring(n),
        "tree" => Topology::tree(n),
        "custom" => {
            let edges =
                f.edges.as_ref().ok_or_else(|| cx.err("formation.topology", "`custom` needs `edges`"))?;
            let edges: Vec<(usize, usize)> = edges.iter().map(|e| (e[0], e[1])).collect();
            Topology::custom(n, &edges)
        }
        other => {
            return Err(cx.err(
                "formation.topology",
                format!("unknown topology `{other}`; expected star, ring, tree or custom"),
            ));
        }
    }
    .map_err(|e| cx.err("formation.topology", e))?;
    if f.edges.is_some() && f.topology.as_deref() != Some("custom") {
        return Err(cx.err("formation.edges", "`edges` needs topology = \"custom\""));
    }
    let frame = match f.frame.as_deref().unwrap_or("world") {
        "world" => OffsetFrame::World,
        "leader_heading" => OffsetFrame::LeaderHeading,
        other => {
            return Err(cx.err(
                "formation.frame",
                format!("unknown frame `{other}`; expected world or leader_heading"),
            ));
        }
    };
    let controller = controller(cx, file.controller.as_ref(), topology)?;
    let drone = drone(cx, file.drone.as_ref())?;
    let sim = file.simulation.clone().unwrap_or_default();
    let dt = match sim.dt {
        Some(dt) => dt,
        None => leader_period(&leader),
    };
    let metrics = MetricsOptions {
        per_drone_delay: sim.per_drone_delay.unwrap_or(true),
        path_error: sim.path_error.unwrap_or(true),
        ..MetricsOptions::default()
    };
    let config = SwarmConfig {
        leader,
        offsets,
        frame,
        controller,
        drone,
        dt,
        seed,
        scheme: CoupledScheme::Auto,
        metrics,
    };
    config.validate().map_err(|e| cx.err(if sim.dt.is_some() { "simulation.dt" } else { "formation" }, e))?;
    Ok(config)
}

/// The median sample spacing of the leader trajectory (the generators' period).
fn leader_period(t: &Trajectory) -> f64 {
    let times = t.times();
    let mut d: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().unwrap_or(0.025)
}

fn offsets(cx: &Ctx<'_>, f: &FormationSpec) -> Result<Vec<Vec3>, ScenarioError> {
    let template_keys = [
        ("count", f.count.is_some()),
        ("radius", f.radius.is_some()),
        ("start_deg", f.start_deg.is_some()),
        ("spacing", f.spacing.is_some()),
        ("columns", f.columns.is_some()),
        ("altitude", f.altitude.is_some()),
    ];
    if let Some(explicit) = &f.offsets {
        if f.shape.is_some() {
            return Err(cx.err("formation.shape", "give either `offsets` or `shape`, not both"));
        }
        if let Some((k, _)) = template_keys.iter().find(|(_, s)| *s) {
            return Err(cx.err(
                &format!("formation.{k}"),
                format!("`{k}` belongs to a `shape` template, not explicit `offsets`"),
            ));
        }
        if explicit.is_empty() {
            return Err(cx.err("formation.offsets", "at least one follower is needed"));
        }
        return Ok(explicit.iter().map(|o| Vec3::new(o[0], o[1], o[2])).collect());
    }
    let shape =
        f.shape.as_deref().ok_or_else(|| cx.err("formation", "give `offsets` or a `shape` template"))?;
    let count = f.count.ok_or_else(|| cx.err("formation.count", "a `shape` needs `count`"))?;
    if count == 0 {
        return Err(cx.err("formation.count", "count must be at least 1"));
    }
    let z = f.altitude.unwrap_or(0.0);
    let positive = |key: &str, v: Option<f64>| -> Result<f64, ScenarioError> {
        match v {
            Some(x) if x > 0.0 => Ok(x),
            Some(x) => Err(cx.err(&format!("formation.{key}"), format!("{key} = {x} must be > 0"))),
            None => Err(cx.err(&format!("formation.{key}"), format!("shape `{shape}` needs `{key}`"))),
        }
    };
    let only = |allowed: &[&str]| -> Result<(), ScenarioError> {
        match template_keys
            .iter()
            .find(|(k, s)| *s && *k != "count" && *k != "altitude" && !allowed.contains(k))
        {
            Some((k, _)) => {
                Err(cx.err(&format!("formation.{k}"), format!("`{k}` is not used by shape `{shape}`")))
            }
            None => Ok(()),
        }
    };
    match shape {
        "circle" => {
            only(&["radius", "start_deg"])?;
            let r = positive("radius", f.radius)?;
            let a0 = f.start_deg.unwrap_or(90.0).to_radians();
            Ok((0..count)
                .map(|i| {
                    let a = a0 + std::f64::consts::TAU * i as f64 / count as f64;
                    Vec3::new(r * a.cos(), r * a.sin(), z)
                })
                .collect())
        }
        "line" => {
            only(&["spacing"])?;
            let s = positive("spacing", f.spacing)?;
            // A line across the x axis, centred on the leader's track, one spacing behind it.
            let half = (count as f64 - 1.0) / 2.0;
            Ok((0..count).map(|i| Vec3::new(-s, (i as f64 - half) * s, z)).collect())
        }
        "grid" => {
            only(&["spacing", "columns"])?;
            let s = positive("spacing", f.spacing)?;
            let cols = f.columns.unwrap_or((count as f64).sqrt().ceil() as usize);
            if cols == 0 {
                return Err(cx.err("formation.columns", "columns must be at least 1"));
            }
            let rows = count.div_ceil(cols);
            let (hx, hy) = ((cols as f64 - 1.0) / 2.0, (rows as f64 - 1.0) / 2.0);
            Ok((0..count)
                .map(|i| Vec3::new((i % cols) as f64 * s - hx * s, (i / cols) as f64 * s - hy * s, z))
                .collect())
        }
        other => {
            Err(cx.err("formation.shape", format!("unknown shape `{other}`; expected circle, line or grid")))
        }
    }
}

fn controller(
    cx: &Ctx<'_>,
    spec: Option<&ControllerSpec>,
    topology: Topology,
) -> Result<Controller, ScenarioError> {
    let s = spec.cloned().unwrap_or_default();
    let imp = [
        ("m", s.m.is_some()),
        ("d", s.d.is_some()),
        ("k", s.k.is_some()),
        ("kv", s.kv.is_some()),
        ("critical", s.critical.is_some()),
    ];
    let apf = [
        ("k_att", s.k_att.is_some()),
        ("k_rep", s.k_rep.is_some()),
        ("d0", s.d0.is_some()),
        ("v_max", s.v_max.is_some()),
    ];
    let kind = s.kind.as_deref().unwrap_or("impedance");
    match kind {
        "impedance" => {
            if let Some(k) = stray(&apf) {
                return Err(
                    cx.err(&format!("controller.{k}"), format!("`{k}` is an APF gain; kind is impedance"))
                );
            }
            let d = ImpedanceParams::default();
            let (m, k, kv) = (s.m.unwrap_or(d.m), s.k.unwrap_or(d.k), s.kv.unwrap_or(d.kv));
            let params = if s.critical.unwrap_or(false) {
                if s.d.is_some() {
                    return Err(cx.err("controller.d", "give `d` or `critical = true`, not both"));
                }
                ImpedanceParams::critically_damped(m, k, kv).map_err(|e| cx.err("controller", e))?
            } else {
                ImpedanceParams { m, d: s.d.unwrap_or(d.d), k, kv }
            };
            params.validate().map_err(|e| cx.err(&impedance_key(&e), e))?;
            Ok(Controller::Impedance { params, topology })
        }
        "apf" => {
            if let Some(k) = stray(&imp) {
                return Err(cx.err(
                    &format!("controller.{k}"),
                    format!("`{k}` is an impedance parameter; kind is apf"),
                ));
            }
            let d = ApfParams::default();
            let p = ApfParams {
                k_att: s.k_att.unwrap_or(d.k_att),
                k_rep: s.k_rep.unwrap_or(d.k_rep),
                d0: s.d0.unwrap_or(d.d0),
                v_max: s.v_max.unwrap_or(d.v_max),
            };
            p.validate().map_err(|e| {
                let swarmgear_model::apf::ApfError::InvalidParameter { name, .. } = &e else {
                    return cx.err("controller", &e);
                };
                cx.err(&format!("controller.{name}"), &e)
            })?;
            Ok(Controller::Apf(p))
        }
        other => {
            Err(cx.err("controller.kind", format!("unknown controller `{other}`; expected impedance or apf")))
        }
    }
}

fn stray(keys: &[(&'static str, bool)]) -> Option<&'static str> {
    keys.iter().find(|(_, set)| *set).map(|(k, _)| *k)
}

fn impedance_key(e: &swarmgear_model::impedance::ImpedanceError) -> String {
    use swarmgear_model::impedance::ImpedanceError as E;
    match e {
        E::NonFinite { name, .. } | E::OutOfRange { name, .. } => format!("controller.{name}"),
        _ => "controller".into(),
    }
}

fn drone(cx: &Ctx<'_>, spec: Option<&DroneSpec>) -> Result<DroneParams, ScenarioError> {
    let d = DroneParams::default();
    let s = spec.cloned().unwrap_or_default();
    let p = DroneParams {
        omega: s.omega.unwrap_or(d.omega),
        zeta: s.zeta.unwrap_or(d.zeta),
        latency: s.latency.unwrap_or(d.latency),
        v_max: s.v_max.unwrap_or(d.v_max),
        a_max: s.a_max.unwrap_or(d.a_max),
        noise_std: s.noise_std.unwrap_or(d.noise_std),
        substeps: s.substeps.unwrap_or(d.substeps),
        velocity_feedforward: s.velocity_feedforward.unwrap_or(d.velocity_feedforward),
    };
    p.validate().map_err(|e| {
        use swarmgear_model::drone::DroneError as E;
        let key = match &e {
            E::NonFinite { name, .. } | E::OutOfRange { name, .. } => format!("drone.{name}"),
            _ => "drone".into(),
        };
        cx.err(&key, &e)
    })?;
    Ok(p)
}

fn safety(
    cx: &Ctx<'_>,
    spec: Option<&SafetySpec>,
) -> Result<(Option<SafetyFilterSettings>, DroneLimits), ScenarioError> {
    let Some(s) = spec else {
        return Ok((None, DroneLimits::default()));
    };
    let d = SafetyFilterSettings::default();
    let geofence = match (s.geofence_min, s.geofence_max) {
        (Some(min), Some(max)) => {
            if (0..3).any(|i| min[i] >= max[i]) {
                return Err(cx.err(
                    "safety.geofence_max",
                    "every coordinate of geofence_max must exceed geofence_min",
                ));
            }
            Some(Geofence { min, max })
        }
        (None, None) => None,
        (Some(_), None) => return Err(cx.err("safety.geofence_min", "geofence_min needs geofence_max")),
        (None, Some(_)) => return Err(cx.err("safety.geofence_max", "geofence_max needs geofence_min")),
    };
    let mut halfspaces = Vec::new();
    if let Some(g) = geofence {
        for i in 0..3 {
            let mut n = [0.0; 3];
            n[i] = 1.0;
            halfspaces.push(HalfSpace::new(n, g.max[i]));
            n[i] = -1.0;
            halfspaces.push(HalfSpace::new(n, -g.min[i]));
        }
    }
    let settings = SafetyFilterSettings {
        d_min: s.d_min.unwrap_or(d.d_min),
        tracking_margin: s.tracking_margin.unwrap_or(d.tracking_margin),
        pair_range: s.pair_range.unwrap_or(d.pair_range),
        barrier_rate: s.barrier_rate.unwrap_or(d.barrier_rate),
        v_max: s.v_max.unwrap_or(d.v_max),
        leader_clearance: if s.leader.unwrap_or(true) {
            Some(s.leader_clearance.unwrap_or(0.3))
        } else {
            None
        },
        geofence: halfspaces,
        solver: d.solver,
    };
    settings.validate().map_err(|e| cx.err(&placement_key("safety", &e), e))?;
    let limits = DroneLimits { min_separation_m: settings.d_min, max_speed_m_s: settings.v_max, geofence };
    Ok((s.filter.unwrap_or(true).then_some(settings), limits))
}

fn placement_key(section: &str, e: &swarmgear_optimizer::placement::PlacementError) -> String {
    use swarmgear_optimizer::placement::PlacementError as E;
    match e {
        E::OutOfRange { what, .. } => format!("{section}.{what}"),
        _ => section.into(),
    }
}

fn place(cx: &Ctx<'_>, spec: Option<&PlaceSpec>) -> Result<SlotSettings, ScenarioError> {
    let d = SlotSettings::default();
    let Some(s) = spec else { return Ok(d) };
    let settings = SlotSettings {
        d_min: s.d_min.unwrap_or(d.d_min),
        neighbourhood: s.neighbourhood.unwrap_or(d.neighbourhood),
        max_range: s.max_range.or(d.max_range),
        altitude: s.altitude.or(d.altitude),
        keep_out: s
            .keep_in
            .as_ref()
            .map(|v| v.iter().map(|h| HalfSpace::new([h[0], h[1], h[2]], h[3])).collect())
            .unwrap_or_default(),
        solver: d.solver,
    };
    settings.validate().map_err(|e| cx.err(&placement_key("place", &e), e))?;
    Ok(settings)
}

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

fn walk_setup(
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
fn walk_trajectory(cx: &Ctx<'_>, w: &WalkSetup, altitude: f64) -> Result<Trajectory, ScenarioError> {
    let run = w.simulate().map_err(|e| cx.err("gait", e))?;
    let times = run.body.iter().map(|b| b.t).collect();
    let positions = run.body.iter().map(|b| b.position + Vec3::new(0.0, 0.0, altitude)).collect();
    let yaws = run.body.iter().map(|b| b.yaw).collect();
    Trajectory::from_parts(times, positions, Some(yaws)).map_err(|e| cx.err("gait", e))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::scenario::{Scenario, ScenarioError};

    const BASE: &str =
        "[leader]\ngenerator = \"paper_square\"\n[formation]\nshape = \"circle\"\ncount = 3\nradius = 0.6\n";

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(text, Path::new("/tmp/test.toml"))
    }

    #[test]
    fn drone_section_takes_the_velocity_feedforward_gain() {
        let s = parse(&format!("{BASE}[drone]\nomega = 3.0\nvelocity_feedforward = 0.8\n")).unwrap();
        assert_eq!(s.swarm.unwrap().drone.velocity_feedforward, 0.8);
        // Absent: SPEC §4's model.
        let s = parse(&format!("{BASE}[drone]\nomega = 3.0\n")).unwrap();
        assert_eq!(s.swarm.unwrap().drone.velocity_feedforward, 0.0);
        match parse(&format!("{BASE}[drone]\nvelocity_feedforward = 2.5\n")) {
            Err(ScenarioError::Invalid { key, line, .. }) => {
                assert_eq!((key.as_str(), line), ("drone.velocity_feedforward", 8))
            }
            other => panic!("expected an Invalid error, got {other:?}"),
        }
    }
}
