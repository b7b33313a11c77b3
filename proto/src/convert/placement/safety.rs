//! The single safety-filter step of `PlanPlacement`: followers' positions and nominal velocities
//! with the filter's settings, both ways (split out of `placement.rs`, one file per problem kind).

use swarmgear_model::Vec3;
use swarmgear_model::swarm::{MAX_CONTROL_PERIOD_S, MIN_CONTROL_PERIOD_S};
use swarmgear_optimizer::placement::{HalfSpace, SafetyFilterSettings};

use super::points;
use crate::convert::swarm::safety_filter_settings;
use crate::convert::{ConvertError, path, vec3_to_proto};
use crate::v1;

/// Positions closer than this have no separation direction, m (the filter's own threshold).
const COINCIDENT_M: f64 = 1e-9;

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

pub(super) fn safety_step(p: &v1::SafetyFilterProblem) -> Result<SafetyStep, ConvertError> {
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

pub(super) fn safety_step_to_proto(s: &SafetyStep) -> Result<v1::SafetyFilterProblem, ConvertError> {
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
            strategy: super::super::swarm::filter_strategy_to_proto(&path(f, "strategy"), st.strategy)?,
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
