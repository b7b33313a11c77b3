//! The `[safety]` and `[place]` sections → the optimizer's QP safety filter settings, the drone
//! schedule's limits and the slot-placement settings.
//!
//! Separate from the swarm sections (`convert.rs`) because these build optimizer types, checked by
//! the optimizer's own validation (whose errors name fields that are mapped back to keys here).

use swarmgear_optimizer::placement::{FilterStrategy, HalfSpace, SafetyFilterSettings, SlotSettings};
use swarmgear_optimizer::schedule::{DroneLimits, Geofence};

use super::Ctx;
use crate::scenario::ScenarioError;
use crate::scenario::spec::{PlaceSpec, SafetySpec};

pub(super) fn safety(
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
        strategy: match s.strategy.as_deref() {
            None | Some("decomposed") => FilterStrategy::Decomposed,
            Some("decentralized") => FilterStrategy::Decentralized,
            Some(other) => {
                return Err(cx.err(
                    "safety.strategy",
                    format!("unknown strategy `{other}`; expected decomposed or decentralized"),
                ));
            }
        },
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

pub(super) fn place(cx: &Ctx<'_>, spec: Option<&PlaceSpec>) -> Result<SlotSettings, ScenarioError> {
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
