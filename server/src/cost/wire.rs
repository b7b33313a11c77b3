//! The first pass of the cost model, on the wire message before conversion: the sizes that
//! conversion itself would allocate — samples of a generated leader trajectory, followers of a
//! topology (its offsets, links and Laplacian) — predicted with the model's own formulas and no
//! allocation. A field this pass cannot read (NaN, negative, absent) counts as its default or as
//! nothing: conversion, the one home of validity, rejects it next.

use swarmgear_model::trajectory::ProfileSettings;
use swarmgear_proto::v1;
use swarmgear_proto::v1::trajectory::Kind;

use super::Estimate;

/// Predicted samples of the leader trajectory as converted (explicit: as sent; generated: the
/// generator's duration over its sampling period, plus one).
pub fn leader_samples(t: Option<&v1::Trajectory>) -> f64 {
    let Some(t) = t else { return 0.0 };
    let defaults = ProfileSettings::default();
    let period = t.sample_period_s.filter(|p| p.is_finite() && *p > 0.0).unwrap_or(defaults.period);
    let duration = match &t.kind {
        None => return 0.0,
        Some(Kind::Samples(s)) => return s.samples.len() as f64,
        Some(Kind::PaperSquare(sq)) => {
            let p = profile(sq.profile.as_ref());
            let side = sq.side_m.filter(|s| s.is_finite() && *s > 0.0).unwrap_or(1.0);
            4.0 * (p.move_duration(side) + p.dwell)
        }
        Some(Kind::Line(l)) => {
            let p = profile(l.profile.as_ref());
            match (&l.start, &l.end) {
                (Some(a), Some(b)) => p.move_duration(distance(a, b)) + p.dwell,
                _ => 0.0,
            }
        }
        Some(Kind::Waypoints(w)) => {
            let p = profile(w.profile.as_ref());
            w.points.windows(2).map(|pair| p.move_duration(distance(&pair[0], &pair[1])) + p.dwell).sum()
        }
        Some(Kind::Lawnmower(l)) => {
            let p = profile(l.profile.as_ref());
            let lanes = f64::from(l.lanes);
            let length = positive_or_zero(l.lane_length_m);
            let spacing = positive_or_zero(l.lane_spacing_m);
            lanes * (p.move_duration(length) + p.dwell)
                + (lanes - 1.0).max(0.0) * (p.move_duration(spacing) + p.dwell)
        }
    };
    if duration.is_finite() { duration / period + 1.0 } else { f64::INFINITY }
}

/// Followers of a topology as sent (0 when absent).
pub fn followers(t: Option<&v1::Topology>) -> f64 {
    match t.and_then(|t| t.kind.as_ref()) {
        Some(v1::topology::Kind::Preset(p)) => f64::from(p.followers),
        Some(v1::topology::Kind::Edges(e)) => f64::from(e.followers),
        None => 0.0,
    }
}

/// The conversion-time sizes of a swarm set-up and its leader, named by their paths under
/// `leader_at` and `setup_at`.
pub fn swarm(
    leader: Option<&v1::Trajectory>,
    leader_at: &str,
    setup: Option<&v1::SwarmSetup>,
    setup_at: &str,
) -> Estimate {
    Estimate {
        leader_samples: leader_samples(leader),
        samples_field: Some(leader_at.to_owned()),
        followers: followers(setup.and_then(|s| s.topology.as_ref())),
        followers_field: Some(format!("{setup_at}.topology")),
        ..Estimate::default()
    }
}

/// The conversion-time sizes of a formation tuning: its swarm and every sweep topology.
pub fn formation(r: &v1::TuneFormationRequest) -> Estimate {
    let mut e = swarm(r.leader.as_ref(), "leader", r.swarm.as_ref(), "swarm");
    if let Some(sweep) = r.tuning.as_ref().and_then(|t| t.sweep.as_ref()) {
        for (k, t) in sweep.topologies.iter().enumerate() {
            if followers(Some(t)) > e.followers {
                e.followers = followers(Some(t));
                e.followers_field = Some(format!("tuning.sweep.topologies[{k}]"));
            }
        }
    }
    e
}

/// The conversion-time sizes of a mission (its leader is walked, not sent).
pub fn mission(r: &v1::TuneMissionRequest) -> Estimate {
    swarm(None, "leader", r.swarm.as_ref(), "swarm")
}

/// The conversion-time sizes of a simulation.
pub fn simulate(r: &v1::SimulateRequest) -> Estimate {
    match &r.scenario {
        Some(v1::simulate_request::Scenario::Swarm(s)) => {
            swarm(s.leader.as_ref(), "swarm.leader", s.swarm.as_ref(), "swarm.swarm")
        }
        _ => Estimate::default(),
    }
}

fn profile(p: Option<&v1::SpeedProfile>) -> ProfileSettings {
    let d = ProfileSettings::default();
    let Some(p) = p else { return d };
    let pick = |v: Option<f64>, default: f64| v.filter(|v| v.is_finite() && *v > 0.0).unwrap_or(default);
    ProfileSettings {
        v_max: pick(p.v_max_m_s, d.v_max),
        a_max: pick(p.a_max_m_s2, d.a_max),
        dwell: p.dwell_s.filter(|v| v.is_finite() && *v >= 0.0).unwrap_or(d.dwell),
        period: d.period,
    }
}

/// Distance between two sent points: 0 when a coordinate is not finite (conversion refuses the
/// point), infinite when finite coordinates are too far apart to subtract.
fn distance(a: &v1::Vec3, b: &v1::Vec3) -> f64 {
    if ![a.x, a.y, a.z, b.x, b.y, b.z].iter().all(|c| c.is_finite()) {
        return 0.0;
    }
    ((b.x - a.x).powi(2) + (b.y - a.y).powi(2) + (b.z - a.z).powi(2)).sqrt()
}

fn positive_or_zero(v: f64) -> f64 {
    if v.is_finite() && v > 0.0 { v } else { 0.0 }
}
