//! Raw scenario sections → validated model and optimizer types, each error tied to its key.

mod fidelity;
mod placement;
mod walk;

use std::path::Path;

use swarmgear_model::Vec3;
use swarmgear_model::apf::ApfParams;
use swarmgear_model::drone::DroneParams;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::shown::shown;
use swarmgear_model::swarm::{Controller, CoupledScheme, MetricsOptions, OffsetFrame, SwarmConfig, SwarmRun};
use swarmgear_model::topology::Topology;
use swarmgear_model::trajectory::Trajectory;

use super::leader::{self, LeaderIssue};
use super::locate::Locator;
use super::spec::*;
use super::{Scenario, ScenarioError, WalkSetup, invalid_at};
use placement::{place, safety};
use walk::{walk_setup, walk_trajectory};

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
    let (fidelity, ensemble) = fidelity::fidelity(&cx, &file)?;
    let swarm = match (&file.leader, &file.formation) {
        (Some(l), Some(f)) => Some(swarm_config(&cx, &file, l, f, walk.as_ref(), seed, fidelity)?),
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
        ensemble,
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
    fidelity: swarmgear_model::swarm::Fidelity,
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
    let sim = file.simulation.clone().unwrap_or_default();
    let dt = match sim.dt {
        Some(dt) => dt,
        None => leader_period(&leader),
    };
    // Before the offsets are generated: `count` alone can ask for more than the machine holds.
    let key = if f.offsets.is_some() { "formation.offsets" } else { "formation.count" };
    let followers = f.offsets.as_ref().map(Vec::len).or(f.count).unwrap_or(0);
    fits_in_memory(followers, &leader, dt, crate::memory::available_bytes()).map_err(|e| match e {
        TooBig::Formation(m) => cx.err(key, m),
        TooBig::Duration(m) => cx.err(if sim.dt.is_some() { "simulation.dt" } else { "leader" }, m),
    })?;
    let offsets = offsets(cx, f)?;
    let n = offsets.len();
    // An ensemble file flown as it is: follower i on member i (the models beyond the followers
    // are the robust tuning's, not this run's).
    let mut fidelity = fidelity;
    if let swarmgear_model::swarm::FollowerModel::Cascade { models, assignment } = &mut fidelity.followers
        && assignment.is_empty()
    {
        models.truncate(n.max(1));
    }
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
        fidelity,
        dt,
        seed,
        scheme: CoupledScheme::Auto,
        metrics,
    };
    config.validate().map_err(|e| cx.err(if sim.dt.is_some() { "simulation.dt" } else { "formation" }, e))?;
    Ok(config)
}

/// Why a recorded run would not fit in memory: too many followers for its duration, or a duration
/// (at its period) too long for even one follower.
#[derive(Debug, PartialEq)]
pub(super) enum TooBig {
    Formation(String),
    Duration(String),
}

/// Refuse a formation whose recorded run cannot fit in `available` bytes (`None`: unknown, no
/// check): a run of `followers` over the leader's steps at `dt` needs at least
/// [`SwarmRun::BYTES_PER_FOLLOWER_STEP`] per follower-step. Without this a mistyped `count` (or a
/// leader log with a wild timestamp) is not an error but minutes of swapping and then the
/// kernel's out-of-memory killer.
pub(super) fn fits_in_memory(
    followers: usize,
    leader: &Trajectory,
    dt: f64,
    available: Option<u64>,
) -> Result<(), TooBig> {
    let Some(available) = available else { return Ok(()) };
    if !(dt.is_finite() && dt > 0.0) {
        return Ok(()); // the period's own check names it
    }
    let steps = leader.resampled_len(dt) as f64;
    let per_follower = steps * SwarmRun::BYTES_PER_FOLLOWER_STEP as f64;
    let needed = followers as f64 * per_follower;
    if needed <= available as f64 {
        return Ok(());
    }
    let (per_step, memory) =
        (SwarmRun::BYTES_PER_FOLLOWER_STEP, crate::memory::human_bytes(available as f64));
    if per_follower > available as f64 {
        return Err(TooBig::Duration(format!(
            "the leader's {} s at dt = {} s is {} steps: one follower's recorded run alone needs at \
             least {} ({per_step} B per step), more than the {memory} of memory available",
            shown(&leader.duration()),
            shown(&dt),
            shown(&steps),
            crate::memory::human_bytes(per_follower),
        )));
    }
    Err(TooBig::Formation(format!(
        "{followers} followers × {} steps need at least {} for the recorded run ({per_step} B per \
         follower-step), more than the {memory} of memory available; at most {} followers fit at \
         this duration and period",
        shown(&steps),
        crate::memory::human_bytes(needed),
        (available as f64 / per_follower).floor(),
    )))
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
            Some(x) => Err(cx.err(&format!("formation.{key}"), format!("{key} = {} must be > 0", shown(&x)))),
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
