//! `PlanPlacement` on the wire and in the domain: the request's three problem kinds (one step of the
//! QP safety filter, formation slots, footholds) as the inputs of `swarmgear_optimizer::placement`,
//! and a solved or infeasible placement as the response, both ways.
//!
//! The single safety-filter step uses the same settings as the filter in the swarm simulator
//! ([`safety_filter_settings`]: the model's tracking margin is added to `min_separation_m`), with the
//! leader-clearance set off because the problem carries no leader. Footholds are planar: the ground
//! is the plane of the nominal footholds (they must share one height), the body position's height
//! above it is the height of the upper-arm joints (the model's body frame sits at that height), and
//! the reach region of a leg follows from the robot's geometry and the model's shoulder-yaw limits.
//! Constraint sets are named on the wire by [`constraint_set_name`].

use swarmgear_model::Vec3;
use swarmgear_model::leg::RobotGeometry;
use swarmgear_model::swarm::{MAX_CONTROL_PERIOD_S, MIN_CONTROL_PERIOD_S};
use swarmgear_optimizer::placement::{
    ActiveConstraint, ConstraintSet, FootholdSettings, HalfSpace, LegGeometry, PlacementOutcome,
    SafetyFilterSettings, SlotPlacement, SlotSettings, Solved,
};

use super::swarm::safety_filter_settings;
use super::trajectory::{positive, positive_or};
use super::{ConvertError, finite, path, vec3, vec3_to_proto};
use crate::v1;
use crate::v1::{plan_placement_request as wire_problem, plan_placement_response as wire_solution};

/// Default sides of a leg's reach polygon (the proto's default).
pub const DEFAULT_REACH_POLYGON_SIDES: u32 = 8;
/// Sides of the reach polygon that are not outer-arc chords: two radial edges and the inner tangent.
const NON_ARC_SIDES: u32 = 3;
/// Largest height difference between nominal footholds on the planar ground, m.
const GROUND_TOLERANCE_M: f64 = 1e-6;
/// The domain bounds altitude on both sides; an absent side of the wire's bounds becomes a bound
/// this far from the leader's altitude, m (10 km: never active, and numerically harmless).
const ALTITUDE_FAR_M: f64 = 1.0e4;
/// Positions closer than this have no separation direction, m (the filter's own threshold).
const COINCIDENT_M: f64 = 1e-9;

/// A `PlanPlacement` request in domain terms.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacementRequest {
    /// The problem to solve.
    pub problem: PlacementProblem,
    /// Report infeasibility inside the response instead of failing the call.
    pub infeasible_as_status: bool,
}

/// One placement problem.
#[derive(Debug, Clone, PartialEq)]
pub enum PlacementProblem {
    /// One step of the per-step safety filter.
    SafetyFilter(SafetyStep),
    /// Formation slots around the leader.
    Slots(SlotProblem),
    /// Footholds for one stance.
    Footholds(FootholdRequest),
}

/// One safety-filter step: followers at `positions` ask for `nominal_velocities` for `period_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyStep {
    /// Current follower positions (also the previous setpoints), m.
    pub positions: Vec<Vec3>,
    /// Nominal velocity commands, m/s, one per position.
    pub nominal_velocities: Vec<Vec3>,
    /// The filter's settings.
    pub settings: SafetyFilterSettings,
    /// Step length, s.
    pub period_s: f64,
}

/// Slot placement: the arguments of `place_slots`.
#[derive(Debug, Clone, PartialEq)]
pub struct SlotProblem {
    /// Leader position, m.
    pub leader: Vec3,
    /// Template offsets from the leader, m.
    pub template: Vec<Vec3>,
    /// Constraints and solver settings.
    pub settings: SlotSettings,
}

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

/// A solved placement in the terms the wire carries.
#[derive(Debug, Clone, PartialEq)]
pub enum PlacementSolution {
    /// Filtered velocity commands and the largest setpoint correction.
    Velocities {
        /// One per follower, m/s.
        velocities: Vec<Vec3>,
        /// Largest change applied to a setpoint step, m.
        max_correction: f64,
    },
    /// The slot placement.
    Slots(SlotPlacement),
    /// Footholds on the ground plane and the support margin achieved.
    Footholds {
        /// One per leg, m (z = the ground height).
        footholds: Vec<Vec3>,
        /// Distance of the centre of mass inside the support polygon, m; `None` when fewer than
        /// three legs stand.
        support_margin: Option<f64>,
    },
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

/// The wire name of a constraint set (as `PlacementStatus.constraint_set` documents them).
pub fn constraint_set_name(set: ConstraintSet) -> &'static str {
    match set {
        ConstraintSet::Separation => "separation",
        ConstraintSet::LeaderSeparation => "leader_separation",
        ConstraintSet::Speed => "speed",
        ConstraintSet::Geofence => "geofence",
        ConstraintSet::Range => "range",
        ConstraintSet::KeepOut => "keep_out",
        ConstraintSet::Altitude => "altitude",
        ConstraintSet::Reach => "reach",
        ConstraintSet::SupportMargin => "support_polygon",
    }
}

/// Every constraint set, in [`ConstraintSet`] order.
const ALL_SETS: [ConstraintSet; 9] = [
    ConstraintSet::Separation,
    ConstraintSet::LeaderSeparation,
    ConstraintSet::Speed,
    ConstraintSet::Geofence,
    ConstraintSet::Range,
    ConstraintSet::KeepOut,
    ConstraintSet::Altitude,
    ConstraintSet::Reach,
    ConstraintSet::SupportMargin,
];

/// The constraint set a wire name (or the domain's `Debug` name) stands for.
pub fn constraint_set_from_name(name: &str) -> Option<ConstraintSet> {
    let name = name.trim();
    ALL_SETS.into_iter().find(|&s| constraint_set_name(s) == name || format!("{s:?}") == name)
}

/// Conflicting sets as the wire joins them (`"range + keep_out"`).
pub fn constraint_sets_label(sets: &[ConstraintSet]) -> String {
    sets.iter().map(|&s| constraint_set_name(s)).collect::<Vec<_>>().join(" + ")
}

/// A `PlanPlacementRequest` as a domain request; every error names the field's path.
pub fn placement_request(r: &v1::PlanPlacementRequest) -> Result<PlacementRequest, ConvertError> {
    let problem = match r.problem.as_ref().ok_or_else(|| ConvertError::missing("problem"))? {
        wire_problem::Problem::SafetyFilter(p) => PlacementProblem::SafetyFilter(safety_step(p)?),
        wire_problem::Problem::Slots(p) => PlacementProblem::Slots(slot_problem(p)?),
        wire_problem::Problem::Footholds(p) => PlacementProblem::Footholds(foothold_request(p)?),
    };
    Ok(PlacementRequest { problem, infeasible_as_status: r.infeasible_as_status })
}

/// A domain request on the wire. Settings the wire cannot carry (a tracking margin or leader
/// clearance other than the conversion's, a geofence that is not an axis-aligned box, no range
/// cone, reach polygons without outer chords, a non-default extension margin or solver settings)
/// are refused with the field they would need, never dropped.
pub fn placement_request_to_proto(r: &PlacementRequest) -> Result<v1::PlanPlacementRequest, ConvertError> {
    let problem = match &r.problem {
        PlacementProblem::SafetyFilter(s) => wire_problem::Problem::SafetyFilter(safety_step_to_proto(s)?),
        PlacementProblem::Slots(s) => wire_problem::Problem::Slots(slot_problem_to_proto(s)?),
        PlacementProblem::Footholds(f) => wire_problem::Problem::Footholds(foothold_request_to_proto(f)?),
    };
    Ok(v1::PlanPlacementRequest { problem: Some(problem), infeasible_as_status: r.infeasible_as_status })
}

/// A solved or infeasible placement as the response. `NotConverged` has no wire status: it is
/// refused (the server answers it with an error status instead).
pub fn placement_response(
    outcome: &PlacementOutcome<PlacementSolution>,
) -> Result<v1::PlanPlacementResponse, ConvertError> {
    match outcome {
        PlacementOutcome::Solved(s) => Ok(solved_to_proto(s)),
        PlacementOutcome::Infeasible { constraint_sets } => Ok(v1::PlanPlacementResponse {
            status: Some(v1::PlacementStatus {
                code: v1::PlacementStatusCode::Infeasible as i32,
                constraint_set: constraint_sets_label(constraint_sets),
                detail: infeasible_detail(constraint_sets),
            }),
            ..Default::default()
        }),
        PlacementOutcome::NotConverged { iterations, reason } => Err(ConvertError::unsupported(
            "status",
            format!("the solver did not converge ({reason} after {iterations} iterations)"),
        )),
    }
}

/// Why the problem is infeasible, in words.
pub fn infeasible_detail(sets: &[ConstraintSet]) -> String {
    match sets {
        [one] => format!("the {} constraints admit no solution", constraint_set_name(*one)),
        _ => format!(
            "the constraint sets {} admit no solution together (each is feasible without the others)",
            constraint_sets_label(sets)
        ),
    }
}

/// A response as a domain outcome (for clients that print and compare results).
pub fn placement_response_from_proto(
    r: &v1::PlanPlacementResponse,
) -> Result<PlacementOutcome<PlacementSolution>, ConvertError> {
    let status = r.status.as_ref().ok_or_else(|| ConvertError::missing("status"))?;
    match v1::PlacementStatusCode::try_from(status.code) {
        Ok(v1::PlacementStatusCode::Infeasible) => {
            let constraint_sets = status
                .constraint_set
                .split('+')
                .map(|name| {
                    constraint_set_from_name(name).ok_or_else(|| {
                        ConvertError::invalid("status.constraint_set", format!("unknown set {name:?}"))
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            Ok(PlacementOutcome::Infeasible { constraint_sets })
        }
        Ok(v1::PlacementStatusCode::Solved) => Ok(PlacementOutcome::Solved(solved_from_proto(r)?)),
        _ => Err(ConvertError::invalid("status.code", format!("not SOLVED or INFEASIBLE: {}", status.code))),
    }
}

fn safety_step(p: &v1::SafetyFilterProblem) -> Result<SafetyStep, ConvertError> {
    let f = "safety_filter";
    let positions = points(&path(f, "positions"), &p.positions)?;
    if positions.is_empty() {
        return Err(ConvertError::invalid(path(f, "positions"), "needs at least one position"));
    }
    for (j, a) in positions.iter().enumerate() {
        if let Some(i) = positions[..j].iter().position(|b| (a - b).norm() < COINCIDENT_M) {
            return Err(ConvertError::invalid(
                format!("{f}.positions[{j}]"),
                format!("coincides with positions[{i}]; the separation direction is undefined"),
            ));
        }
    }
    let nominal_velocities = points(&path(f, "nominal_velocities"), &p.nominal_velocities)?;
    if nominal_velocities.len() != positions.len() {
        return Err(ConvertError::invalid(
            path(f, "nominal_velocities"),
            format!("needs one per position: {}, got {}", positions.len(), nominal_velocities.len()),
        ));
    }
    let sf = path(f, "settings");
    let wire = p.settings.as_ref().ok_or_else(|| ConvertError::missing(&sf))?;
    let mut settings = safety_filter_settings(&sf, wire)?;
    settings.leader_clearance = None;
    settings.validate().map_err(|e| ConvertError::invalid(&sf, e))?;
    let period_s = p.period_s;
    if !(period_s.is_finite() && (MIN_CONTROL_PERIOD_S..=MAX_CONTROL_PERIOD_S).contains(&period_s)) {
        return Err(ConvertError::invalid(
            path(f, "period_s"),
            format!(
                "must be in [{MIN_CONTROL_PERIOD_S}, {MAX_CONTROL_PERIOD_S}] s (a control period), got {period_s}"
            ),
        ));
    }
    Ok(SafetyStep { positions, nominal_velocities, settings, period_s })
}

fn safety_step_to_proto(s: &SafetyStep) -> Result<v1::SafetyFilterProblem, ConvertError> {
    let f = "safety_filter.settings";
    let st = &s.settings;
    let d = SafetyFilterSettings::default();
    if st.tracking_margin != d.tracking_margin || st.leader_clearance.is_some() || st.solver != d.solver {
        return Err(ConvertError::unsupported(
            f,
            "the wire carries neither a tracking margin nor a leader clearance nor solver settings",
        ));
    }
    Ok(v1::SafetyFilterProblem {
        positions: s.positions.iter().map(vec3_to_proto).collect(),
        nominal_velocities: s.nominal_velocities.iter().map(vec3_to_proto).collect(),
        settings: Some(v1::SafetyFilterSettings {
            min_separation_m: st.d_min,
            max_speed_m_s: st.v_max,
            activation_range_m: Some(st.pair_range),
            barrier_rate: Some(st.barrier_rate),
            geofence: geofence_box(&path(f, "geofence"), &st.geofence)?,
        }),
        period_s: s.period_s,
    })
}

/// Half-spaces that are exactly the six faces of an axis box (as the conversion builds them).
fn geofence_box(field: &str, h: &[HalfSpace]) -> Result<Option<v1::Box>, ConvertError> {
    if h.is_empty() {
        return Ok(None);
    }
    let refuse = || ConvertError::unsupported(field, "only an axis-aligned box goes on the wire");
    if h.len() != 6 {
        return Err(refuse());
    }
    let (mut lo, mut hi) = ([0.0; 3], [0.0; 3]);
    for axis in 0..3 {
        let (up, down) = (h[2 * axis], h[2 * axis + 1]);
        let mut n = [0.0; 3];
        n[axis] = 1.0;
        if up.normal != n {
            return Err(refuse());
        }
        n[axis] = -1.0;
        if down.normal != n {
            return Err(refuse());
        }
        hi[axis] = up.offset;
        lo[axis] = -down.offset;
    }
    let v = |a: [f64; 3]| Some(v1::Vec3 { x: a[0], y: a[1], z: a[2] });
    Ok(Some(v1::Box { min: v(lo), max: v(hi) }))
}

fn slot_problem(p: &v1::SlotPlacementProblem) -> Result<SlotProblem, ConvertError> {
    let f = "slots";
    let leader = vec3(&path(f, "leader"), p.leader.as_ref())?;
    let template = points(&path(f, "template_offsets"), &p.template_offsets)?;
    if template.is_empty() {
        return Err(ConvertError::invalid(path(f, "template_offsets"), "needs at least one offset"));
    }
    let d_min = positive(&path(f, "min_separation_m"), p.min_separation_m)?;
    let defaults = SlotSettings::default();
    let neighbourhood = positive_or(&path(f, "neighbourhood_m"), p.neighbourhood_m, defaults.neighbourhood)?;
    if neighbourhood <= d_min {
        return Err(ConvertError::invalid(
            path(f, "neighbourhood_m"),
            format!("{neighbourhood} m must exceed min_separation_m {d_min} m"),
        ));
    }
    let max_range = positive(&path(f, "max_range_m"), p.max_range_m)?;
    let keep_out = p
        .keep_out
        .iter()
        .enumerate()
        .map(|(k, h)| {
            let hf = format!("{f}.keep_out[{k}]");
            let n = vec3(&path(&hf, "normal"), h.normal.as_ref())?;
            if n.norm() < 1e-12 {
                return Err(ConvertError::invalid(path(&hf, "normal"), "must be non-zero"));
            }
            Ok(HalfSpace::new([n.x, n.y, n.z], finite(&path(&hf, "offset"), h.offset)?))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let lo = p.min_altitude_m.map(|v| finite(&path(f, "min_altitude_m"), v)).transpose()?;
    let hi = p.max_altitude_m.map(|v| finite(&path(f, "max_altitude_m"), v)).transpose()?;
    let altitude = match (lo, hi) {
        (None, None) => None,
        (lo, hi) => {
            let lo = lo.unwrap_or(leader.z - ALTITUDE_FAR_M);
            let hi = hi.unwrap_or(leader.z + ALTITUDE_FAR_M);
            if lo > hi {
                return Err(ConvertError::invalid(
                    path(f, "min_altitude_m"),
                    format!("{lo} m is above max_altitude_m {hi} m"),
                ));
            }
            Some([lo, hi])
        }
    };
    let settings =
        SlotSettings { d_min, neighbourhood, max_range: Some(max_range), altitude, keep_out, ..defaults };
    settings.validate().map_err(|e| ConvertError::invalid(f, e))?;
    Ok(SlotProblem { leader, template, settings })
}

fn slot_problem_to_proto(s: &SlotProblem) -> Result<v1::SlotPlacementProblem, ConvertError> {
    let st = &s.settings;
    let max_range_m = st
        .max_range
        .ok_or_else(|| ConvertError::unsupported("slots.max_range_m", "the range cone is required"))?;
    if st.solver != SlotSettings::default().solver {
        return Err(ConvertError::unsupported("slots", "solver settings are not on the wire"));
    }
    // A side the conversion stood in for travels as an absent field again.
    let lo_far = s.leader.z - ALTITUDE_FAR_M;
    let hi_far = s.leader.z + ALTITUDE_FAR_M;
    Ok(v1::SlotPlacementProblem {
        leader: Some(vec3_to_proto(&s.leader)),
        template_offsets: s.template.iter().map(vec3_to_proto).collect(),
        max_range_m,
        min_separation_m: st.d_min,
        keep_out: st
            .keep_out
            .iter()
            .map(|h| v1::HalfSpace {
                normal: Some(v1::Vec3 { x: h.normal[0], y: h.normal[1], z: h.normal[2] }),
                offset: h.offset,
            })
            .collect(),
        min_altitude_m: st.altitude.and_then(|[lo, _]| (lo != lo_far).then_some(lo)),
        max_altitude_m: st.altitude.and_then(|[_, hi]| (hi != hi_far).then_some(hi)),
        neighbourhood_m: Some(st.neighbourhood),
    })
}

fn foothold_request(p: &v1::FootholdProblem) -> Result<FootholdRequest, ConvertError> {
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

fn foothold_request_to_proto(r: &FootholdRequest) -> Result<v1::FootholdProblem, ConvertError> {
    let d = FootholdSettings::default();
    if r.settings.extension_margin != d.extension_margin || r.settings.solver != d.solver {
        return Err(ConvertError::unsupported(
            "footholds",
            "the extension margin and solver settings are not on the wire",
        ));
    }
    Ok(v1::FootholdProblem {
        robot: Some(super::robot::robot_geometry_to_proto(&r.robot)),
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
        super::robot::robot_geometry(field, r, &mut g)?;
    }
    g.validate().map_err(|e| ConvertError::invalid(field, e))?;
    Ok(g)
}

fn solved_to_proto(s: &Solved<PlacementSolution>) -> v1::PlanPlacementResponse {
    let mut r = v1::PlanPlacementResponse {
        status: Some(v1::PlacementStatus {
            code: v1::PlacementStatusCode::Solved as i32,
            constraint_set: String::new(),
            detail: if s.reduced_accuracy { "solved to reduced accuracy".into() } else { String::new() },
        }),
        objective: s.objective,
        active_constraints: s
            .active
            .iter()
            .map(|a| v1::PlacementConstraint {
                constraint_set: constraint_set_name(a.set).into(),
                index: a.index as u32,
                multiplier: a.multiplier,
            })
            .collect(),
        iterations: s.iterations,
        reduced_accuracy: s.reduced_accuracy,
        ..Default::default()
    };
    match &s.solution {
        PlacementSolution::Velocities { velocities, max_correction } => {
            r.solution = Some(wire_solution::Solution::Velocities(v1::Velocities {
                values: velocities.iter().map(vec3_to_proto).collect(),
            }));
            r.max_correction_m = *max_correction;
        }
        PlacementSolution::Slots(p) => {
            r.solution = Some(wire_solution::Solution::Slots(v1::Points {
                values: p.slots.iter().map(vec3_to_proto).collect(),
            }));
            r.separation_pairs =
                p.pairs.iter().map(|&(i, j)| v1::IndexPair { i: i as u32, j: j as u32 }).collect();
            r.min_separation_m = p.min_separation;
            r.max_range_m = p.max_range;
        }
        PlacementSolution::Footholds { footholds, support_margin } => {
            r.solution = Some(wire_solution::Solution::Footholds(v1::Points {
                values: footholds.iter().map(vec3_to_proto).collect(),
            }));
            r.support_margin_m = *support_margin;
        }
    }
    r
}

fn solved_from_proto(r: &v1::PlanPlacementResponse) -> Result<Solved<PlacementSolution>, ConvertError> {
    let pts = |f: &str, v: &[v1::Vec3]| points(&format!("{f}.values"), v);
    let solution = match r.solution.as_ref().ok_or_else(|| ConvertError::missing("solution"))? {
        wire_solution::Solution::Velocities(v) => PlacementSolution::Velocities {
            velocities: pts("velocities", &v.values)?,
            max_correction: r.max_correction_m,
        },
        wire_solution::Solution::Slots(s) => PlacementSolution::Slots(SlotPlacement {
            slots: pts("slots", &s.values)?,
            pairs: r.separation_pairs.iter().map(|p| (p.i as usize, p.j as usize)).collect(),
            min_separation: r.min_separation_m,
            max_range: r.max_range_m,
        }),
        wire_solution::Solution::Footholds(s) => PlacementSolution::Footholds {
            footholds: pts("footholds", &s.values)?,
            support_margin: r.support_margin_m,
        },
    };
    let active = r
        .active_constraints
        .iter()
        .enumerate()
        .map(|(k, a)| {
            let set = constraint_set_from_name(&a.constraint_set).ok_or_else(|| {
                ConvertError::invalid(
                    format!("active_constraints[{k}].constraint_set"),
                    format!("unknown set {:?}", a.constraint_set),
                )
            })?;
            Ok(ActiveConstraint { set, index: a.index as usize, multiplier: a.multiplier })
        })
        .collect::<Result<Vec<_>, ConvertError>>()?;
    Ok(Solved {
        solution,
        objective: r.objective,
        active,
        iterations: r.iterations,
        reduced_accuracy: r.reduced_accuracy,
    })
}

fn points(field: &str, v: &[v1::Vec3]) -> Result<Vec<Vec3>, ConvertError> {
    v.iter().enumerate().map(|(k, p)| vec3(&format!("{field}[{k}]"), Some(p))).collect()
}

#[cfg(test)]
mod tests;
