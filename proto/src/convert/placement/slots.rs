//! Formation slots of `PlanPlacement`: the leader, the template and the slot constraints, both
//! ways (split out of `placement.rs`, one file per problem kind).

use swarmgear_model::Vec3;
use swarmgear_optimizer::placement::{HalfSpace, SlotSettings};

use super::points;
use crate::convert::trajectory::{positive, positive_or};
use crate::convert::{ConvertError, finite, path, vec3, vec3_to_proto};
use crate::v1;

/// The domain bounds altitude on both sides; an absent side of the wire's bounds becomes a bound
/// this far from the leader's altitude, m (10 km: never active, and numerically harmless).
pub(super) const ALTITUDE_FAR_M: f64 = 1.0e4;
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

pub(super) fn slot_problem(p: &v1::SlotPlacementProblem) -> Result<SlotProblem, ConvertError> {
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

pub(super) fn slot_problem_to_proto(s: &SlotProblem) -> Result<v1::SlotPlacementProblem, ConvertError> {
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
