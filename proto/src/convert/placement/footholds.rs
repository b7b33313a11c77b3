//! Footholds of `PlanPlacement`: one stance of the robot on planar ground, its legs' reach regions
//! and the support settings, both ways (split out of `placement.rs`, one file per problem kind).

use swarmgear_model::Vec3;
use swarmgear_model::leg::RobotGeometry;
use swarmgear_optimizer::placement::{FootholdSettings, LegGeometry};

use super::{DEFAULT_REACH_POLYGON_SIDES, points};
use crate::convert::{ConvertError, finite, path, vec3, vec3_to_proto};
use crate::v1;

/// Sides of the reach polygon that are not outer-arc chords: two radial edges and the inner tangent.
const NON_ARC_SIDES: u32 = 3;
/// Largest height difference between nominal footholds on the planar ground, m.
const GROUND_TOLERANCE_M: f64 = 1e-6;
/// Foothold placement for one stance, before it is cast as a `FootholdProblem`.
#[derive(Debug, Clone, PartialEq)]
pub struct FootholdRequest {
    /// The robot (legs, mounts; masses are not used).
    pub robot: RobotGeometry,
    /// Body position, m: x, y in the world, z the height of the upper-arm joints in the world.
    pub body: Vec3,
    /// Body yaw, rad.
    pub body_yaw: f64,
    /// Nominal footholds, m, one per leg, all at the ground height.
    pub nominal: Vec<Vec3>,
    /// Stance flag per leg.
    pub stance: Vec<bool>,
    /// Centre of mass on the ground, m.
    pub com: [f64; 2],
    /// Margin, polygon and solver settings.
    pub settings: FootholdSettings,
}

impl FootholdRequest {
    /// Each leg's kinematics for the reach regions (model geometry, model shoulder-yaw limits).
    pub fn legs(&self) -> Vec<LegGeometry> {
        let r = &self.robot;
        let alpha = r.leg.limits.alpha;
        r.mount_yaw_rad
            .iter()
            .map(|&phi| LegGeometry {
                mount: [r.mount_radius_m * phi.cos(), r.mount_radius_m * phi.sin()],
                mount_yaw: phi,
                l_sh: r.leg.shoulder_m,
                l_ua: r.leg.upper_arm_m,
                l_fa: r.leg.forearm_m,
                alpha_range: [alpha.min, alpha.max],
            })
            .collect()
    }

    /// Height of the ground plane (the nominal footholds'), m.
    pub fn ground_z(&self) -> f64 {
        self.nominal.first().map_or(0.0, |p| p.z)
    }

    /// Height of the upper-arm joints above the ground, m.
    pub fn body_height(&self) -> f64 {
        self.body.z - self.ground_z()
    }

    /// The nominal footholds in the ground plane, m.
    pub fn nominal_xy(&self) -> Vec<[f64; 2]> {
        self.nominal.iter().map(|p| [p.x, p.y]).collect()
    }
}

pub(super) fn foothold_request(p: &v1::FootholdProblem) -> Result<FootholdRequest, ConvertError> {
    let f = "footholds";
    let robot = robot_geometry(&path(f, "robot"), p.robot.as_ref())?;
    let body = vec3(&path(f, "body"), p.body.as_ref())?;
    let body_yaw = finite(&path(f, "body_yaw_rad"), p.body_yaw_rad)?;
    let nominal = points(&path(f, "nominal"), &p.nominal)?;
    if nominal.len() != 4 {
        return Err(ConvertError::invalid(
            path(f, "nominal"),
            format!("needs 4 footholds (one per leg), got {}", nominal.len()),
        ));
    }
    let ground = nominal[0].z;
    if let Some(k) = nominal.iter().position(|p| (p.z - ground).abs() > GROUND_TOLERANCE_M) {
        return Err(ConvertError::invalid(
            format!("{f}.nominal[{k}].z"),
            format!(
                "{} m differs from nominal[0].z = {ground} m: the ground is planar (flat), all nominal \
                 footholds must be at one height",
                nominal[k].z
            ),
        ));
    }
    if body.z <= ground {
        return Err(ConvertError::invalid(
            path(f, "body"),
            format!("z = {} m must be above the ground at {ground} m", body.z),
        ));
    }
    if p.stance.len() != 4 {
        return Err(ConvertError::invalid(
            path(f, "stance"),
            format!("needs 4 flags (one per leg), got {}", p.stance.len()),
        ));
    }
    if p.stance.iter().filter(|&&s| s).count() < 2 {
        return Err(ConvertError::invalid(path(f, "stance"), "needs at least 2 legs in stance"));
    }
    let defaults = FootholdSettings::default();
    let com_margin = p.com_margin_m.unwrap_or(defaults.com_margin);
    if !(com_margin.is_finite() && com_margin >= 0.0) {
        return Err(ConvertError::invalid(
            path(f, "com_margin_m"),
            format!("must be >= 0, got {com_margin}"),
        ));
    }
    let sides = p.reach_polygon_sides.unwrap_or(DEFAULT_REACH_POLYGON_SIDES);
    if sides <= NON_ARC_SIDES {
        return Err(ConvertError::invalid(
            path(f, "reach_polygon_sides"),
            format!(
                "{sides} is too few: the polygon has 2 radial edges, the inner tangent and at least \
                 one chord of the outer arc (>= 4)"
            ),
        ));
    }
    let settings =
        FootholdSettings { com_margin, arc_segments: (sides - NON_ARC_SIDES) as usize, ..defaults };
    settings.validate().map_err(|e| ConvertError::invalid(path(f, "reach_polygon_sides"), e))?;
    let com = match &p.com {
        Some(c) => {
            let c = vec3(&path(f, "com"), Some(c))?;
            [c.x, c.y]
        }
        None => [body.x, body.y],
    };
    Ok(FootholdRequest { robot, body, body_yaw, nominal, stance: p.stance.clone(), com, settings })
}

pub(super) fn foothold_request_to_proto(r: &FootholdRequest) -> Result<v1::FootholdProblem, ConvertError> {
    let d = FootholdSettings::default();
    if r.settings.extension_margin != d.extension_margin || r.settings.solver != d.solver {
        return Err(ConvertError::unsupported(
            "footholds",
            "the extension margin and solver settings are not on the wire",
        ));
    }
    Ok(v1::FootholdProblem {
        robot: Some(crate::convert::robot::robot_geometry_to_proto(&r.robot)),
        body: Some(vec3_to_proto(&r.body)),
        body_yaw_rad: r.body_yaw,
        nominal: r.nominal.iter().map(vec3_to_proto).collect(),
        stance: r.stance.clone(),
        com_margin_m: Some(r.settings.com_margin),
        reach_polygon_sides: Some(r.settings.arc_segments as u32 + NON_ARC_SIDES),
        com: Some(v1::Vec3 { x: r.com[0], y: r.com[1], z: 0.0 }),
    })
}

/// The robot's geometry: the model's defaults with the request's legs, mounts and masses (the
/// servos do not shape the reach regions and are not read here).
fn robot_geometry(field: &str, r: Option<&v1::Robot>) -> Result<RobotGeometry, ConvertError> {
    let mut g = RobotGeometry::default();
    if let Some(r) = r {
        crate::convert::robot::robot_geometry(field, r, &mut g)?;
    }
    g.validate().map_err(|e| ConvertError::invalid(field, e))?;
    Ok(g)
}
