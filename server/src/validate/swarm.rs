//! Validation of the swarm side of a request: leader trajectories, topologies, formations,
//! drone models, controller gains and the safety filter.

use std::collections::HashSet;

use swarmgear_proto::v1::{
    self, ApfParams, DroneModel, Formation, ImpedanceParams, SafetyFilterSettings, SpeedProfile, SwarmSetup,
    Topology, TopologyPreset, Trajectory, formation, topology, trajectory as traj,
};

use super::{Report, path};
use crate::limits::Limits;

/// Defaults of a generator's speed profile (SPEC §6 paper-square), used to bound its length.
const DEFAULT_V_MAX: f64 = 0.65;
const DEFAULT_A_MAX: f64 = 0.8;
const DEFAULT_DWELL: f64 = 3.0;
/// Default sampling period of generated trajectories, s.
const DEFAULT_PERIOD: f64 = 0.025;
/// Bad samples reported one by one before the rest are summarised.
const MAX_SAMPLE_REPORTS: usize = 10;

/// Checks a leader trajectory; explicit or generated, it must stay within the sample limit.
pub fn trajectory(field: &str, t: Option<&Trajectory>, limits: &Limits, report: &mut Report) {
    let Some(t) = t else { return report.missing(field.to_owned()) };
    let period = t.sample_period_s.unwrap_or(DEFAULT_PERIOD);
    report.opt(&path(field, "sample_period_s"), t.sample_period_s, Report::positive);
    let duration = match &t.kind {
        None => {
            report.invalid(
                field.to_owned(),
                "needs one of samples, paper_square, line, waypoints or lawnmower",
            );
            None
        }
        Some(traj::Kind::Samples(s)) => {
            sampled(&path(field, "samples"), s, limits, report);
            None
        }
        Some(traj::Kind::PaperSquare(sq)) => {
            let f = path(field, "paper_square");
            let side = sq.side_m.unwrap_or(1.0);
            report.opt(&path(&f, "side_m"), sq.side_m, Report::positive);
            report.opt(&path(&f, "altitude_m"), sq.altitude_m, Report::finite);
            if let Some(o) = &sq.origin {
                report.vec3(&path(&f, "origin"), o);
            }
            speed_profile(&path(&f, "profile"), sq.profile.as_ref(), report)
                .map(|p| 4.0 * (p.segment_time(side) + p.dwell))
        }
        Some(traj::Kind::Line(line)) => {
            let f = path(field, "line");
            let a = report.req_vec3(&path(&f, "start"), line.start.as_ref());
            let b = report.req_vec3(&path(&f, "end"), line.end.as_ref());
            let profile = speed_profile(&path(&f, "profile"), line.profile.as_ref(), report);
            match (line.start.as_ref(), line.end.as_ref()) {
                (Some(s), Some(e)) if a && b => {
                    let d = distance(s, e);
                    if d <= 0.0 {
                        report.invalid(path(&f, "end"), "must differ from start");
                    }
                    profile.map(|p| p.segment_time(d) + p.dwell)
                }
                _ => None,
            }
        }
        Some(traj::Kind::Waypoints(w)) => {
            let f = path(field, "waypoints");
            let profile = speed_profile(&path(&f, "profile"), w.profile.as_ref(), report);
            if w.points.len() < 2 {
                report.invalid(
                    path(&f, "points"),
                    format!("needs at least 2 waypoints, got {}", w.points.len()),
                );
            }
            let mut total = 0.0;
            for (k, p) in w.points.iter().enumerate() {
                report.vec3(&format!("{f}.points[{k}]"), p);
                if k > 0 {
                    let d = distance(&w.points[k - 1], p);
                    if d == 0.0 {
                        report.invalid(format!("{f}.points[{k}]"), format!("repeats waypoint {}", k - 1));
                    }
                    total += profile.map_or(0.0, |pr| pr.segment_time(d) + pr.dwell);
                }
            }
            profile.map(|_| total)
        }
        Some(traj::Kind::Lawnmower(l)) => {
            let f = path(field, "lawnmower");
            report.req_vec3(&path(&f, "origin"), l.origin.as_ref());
            let len_ok = report.positive(path(&f, "lane_length_m"), l.lane_length_m);
            let gap_ok = report.positive(path(&f, "lane_spacing_m"), l.lane_spacing_m);
            if l.lanes == 0 {
                report.invalid(path(&f, "lanes"), "must be at least 1");
            }
            report.opt(&path(&f, "heading_rad"), l.heading_rad, Report::finite);
            let profile = speed_profile(&path(&f, "profile"), l.profile.as_ref(), report);
            match profile {
                Some(p) if len_ok && gap_ok && l.lanes > 0 => {
                    let lanes = f64::from(l.lanes);
                    Some(
                        lanes * (p.segment_time(l.lane_length_m) + p.dwell)
                            + (lanes - 1.0) * (p.segment_time(l.lane_spacing_m) + p.dwell),
                    )
                }
                _ => None,
            }
        }
    };
    if let Some(duration) = duration
        && period.is_finite()
        && period > 0.0
    {
        let samples = duration / period + 1.0;
        if samples > limits.max_trajectory_samples as f64 {
            report.over_limit(
                "max_trajectory_samples",
                field,
                format!(
                    "the generator lasts {duration:.1} s, {samples:.0} samples at {period} s; the limit is {}",
                    limits.max_trajectory_samples
                ),
            );
        }
    }
}

/// Checks a topology and returns its follower count when it is usable.
pub fn topology(field: &str, t: Option<&Topology>, limits: &Limits, report: &mut Report) -> Option<usize> {
    let Some(t) = t else {
        report.missing(field.to_owned());
        return None;
    };
    match &t.kind {
        None => {
            report.invalid(field.to_owned(), "needs one of preset or edges");
            None
        }
        Some(topology::Kind::Preset(p)) => {
            let f = path(field, "preset");
            report.known_enum::<TopologyPreset>(path(&f, "preset"), p.preset, false);
            let n = p.followers as usize;
            let min = match TopologyPreset::try_from(p.preset) {
                Ok(TopologyPreset::Ring | TopologyPreset::Tree) => 2,
                _ => 1,
            };
            if n < min {
                report.invalid(
                    path(&f, "followers"),
                    format!("this preset needs at least {min} followers, got {n}"),
                );
                return None;
            }
            follower_limit(&f, n, limits, report).then_some(n)
        }
        Some(topology::Kind::Edges(e)) => {
            let f = path(field, "edges");
            let n = e.followers as usize;
            if n == 0 {
                report.invalid(path(&f, "followers"), "must be at least 1");
                return None;
            }
            if !follower_limit(&f, n, limits, report) {
                return None;
            }
            let before = report.invalid.len();
            let mut seen = HashSet::with_capacity(e.edges.len());
            for (k, edge) in e.edges.iter().enumerate() {
                let ef = format!("{f}.edges[{k}]");
                let (a, b) = (edge.a as usize, edge.b as usize);
                if a > n || b > n {
                    report.invalid(ef, format!("links agents {a} and {b}; agents are 0 (leader) to {n}"));
                } else if a == b {
                    report.invalid(ef, format!("links agent {a} to itself"));
                } else if !seen.insert((a.min(b), a.max(b))) {
                    report.invalid(ef, format!("repeats the link {a}–{b}"));
                }
            }
            if report.invalid.len() > before {
                return None;
            }
            let orphans = unreachable_followers(n, seen.iter().copied());
            if !orphans.is_empty() {
                report.invalid(
                    path(&f, "edges"),
                    format!("the graph is disconnected: followers {orphans:?} have no path to the leader (agent 0)"),
                );
                return None;
            }
            Some(n)
        }
    }
}

/// Checks the swarm set-up and returns its follower count when usable.
pub fn swarm_setup(
    field: &str,
    s: Option<&SwarmSetup>,
    limits: &Limits,
    report: &mut Report,
) -> Option<usize> {
    let Some(s) = s else {
        report.missing(field.to_owned());
        return None;
    };
    let n = topology(&path(field, "topology"), s.topology.as_ref(), limits, report);
    formation_offsets(&path(field, "formation"), s.formation.as_ref(), n, report);
    if let Some(d) = &s.drone {
        drone_model(&path(field, "drone"), d, report);
    }
    report.opt(&path(field, "control_period_s"), s.control_period_s, Report::positive);
    if let Some(sf) = &s.safety_filter {
        safety_filter(&path(field, "safety_filter"), sf, report);
    }
    n
}

/// Checks a formation against the follower count (absent = the default polygon).
pub(crate) fn formation_offsets(
    field: &str,
    f: Option<&Formation>,
    followers: Option<usize>,
    report: &mut Report,
) {
    let Some(f) = f else { return };
    report.known_enum::<v1::OffsetFrame>(path(field, "frame"), f.frame, true);
    match &f.kind {
        None => {}
        Some(formation::Kind::Offsets(list)) => {
            let of = path(field, "offsets.offsets");
            if let Some(n) = followers
                && list.offsets.len() != n
            {
                report.invalid(
                    of.clone(),
                    format!("needs one offset per follower: {n}, got {}", list.offsets.len()),
                );
            }
            for (k, o) in list.offsets.iter().enumerate() {
                report.vec3(&format!("{of}[{k}]"), o);
            }
        }
        Some(formation::Kind::Polygon(p)) => {
            let pf = path(field, "polygon");
            report.opt(&path(&pf, "circumradius_m"), p.circumradius_m, Report::positive);
            report.opt(&path(&pf, "phase_rad"), p.phase_rad, Report::finite);
            report.opt(&path(&pf, "height_m"), p.height_m, Report::finite);
        }
    }
}

/// Checks a drone model's present fields.
pub(crate) fn drone_model(field: &str, d: &DroneModel, report: &mut Report) {
    report.opt(&path(field, "omega_d_rad_s"), d.omega_d_rad_s, Report::positive);
    report.opt(&path(field, "zeta_d"), d.zeta_d, Report::positive);
    report.opt(&path(field, "latency_s"), d.latency_s, Report::non_negative);
    report.opt(&path(field, "v_max_m_s"), d.v_max_m_s, Report::positive);
    report.opt(&path(field, "a_max_m_s2"), d.a_max_m_s2, Report::positive);
    report.opt(&path(field, "noise_std_m"), d.noise_std_m, Report::non_negative);
    if let Some(k) = d.velocity_feedforward {
        report.within(path(field, "velocity_feedforward"), k, 0.0, 2.0);
    }
}

/// Checks impedance gains given as input (ω_n and ζ are outputs and ignored).
pub(crate) fn impedance(field: &str, p: &ImpedanceParams, report: &mut Report) {
    report.positive(path(field, "mass_kg"), p.mass_kg);
    report.non_negative(path(field, "damping_n_s_m"), p.damping_n_s_m);
    report.positive(path(field, "stiffness_n_m"), p.stiffness_n_m);
    report.finite(path(field, "velocity_gain_n_s_m"), p.velocity_gain_n_s_m);
}

/// Checks potential-field gains.
pub(crate) fn apf(field: &str, p: &ApfParams, report: &mut Report) {
    report.positive(path(field, "attraction_gain_1_s"), p.attraction_gain_1_s);
    report.non_negative(path(field, "repulsion_gain_m2_s"), p.repulsion_gain_m2_s);
    report.positive(path(field, "repulsion_range_m"), p.repulsion_range_m);
    report.positive(path(field, "v_max_m_s"), p.v_max_m_s);
}

/// Checks the safety filter's settings.
pub(crate) fn safety_filter(field: &str, s: &SafetyFilterSettings, report: &mut Report) {
    let sep_ok = report.positive(path(field, "min_separation_m"), s.min_separation_m);
    report.positive(path(field, "max_speed_m_s"), s.max_speed_m_s);
    if let Some(r) = s.activation_range_m
        && report.positive(path(field, "activation_range_m"), r)
        && sep_ok
        && r <= s.min_separation_m
    {
        report.invalid(
            path(field, "activation_range_m"),
            format!("{r} m must exceed min_separation_m {} m", s.min_separation_m),
        );
    }
    if let Some(l) = s.barrier_rate
        && !(l.is_finite() && l > 0.0)
    {
        report.invalid(path(field, "barrier_rate"), format!("must be a finite rate > 0 1/s, got {l}"));
    }
    if let Some(b) = &s.geofence {
        geofence(&path(field, "geofence"), b, report);
    }
}

/// Checks a box: both corners present, finite, min <= max per axis.
pub(crate) fn geofence(field: &str, b: &v1::Box, report: &mut Report) {
    let lo = report.req_vec3(&path(field, "min"), b.min.as_ref());
    let hi = report.req_vec3(&path(field, "max"), b.max.as_ref());
    if let (Some(min), Some(max)) = (&b.min, &b.max)
        && lo
        && hi
        && (min.x > max.x || min.y > max.y || min.z > max.z)
    {
        report.invalid(field.to_owned(), "min corner is above max corner on some axis");
    }
}

/// A speed profile with defaults filled.
#[derive(Debug, Clone, Copy)]
struct Profile {
    v_max: f64,
    a_max: f64,
    dwell: f64,
}

impl Profile {
    /// Time to cover `d` metres from rest to rest with a trapezoidal (or triangular) profile.
    fn segment_time(self, d: f64) -> f64 {
        if d >= self.v_max * self.v_max / self.a_max {
            d / self.v_max + self.v_max / self.a_max
        } else {
            2.0 * (d / self.a_max).sqrt()
        }
    }
}

fn speed_profile(field: &str, p: Option<&SpeedProfile>, report: &mut Report) -> Option<Profile> {
    let Some(p) = p else {
        return Some(Profile { v_max: DEFAULT_V_MAX, a_max: DEFAULT_A_MAX, dwell: DEFAULT_DWELL });
    };
    let profile = Profile {
        v_max: p.v_max_m_s.unwrap_or(DEFAULT_V_MAX),
        a_max: p.a_max_m_s2.unwrap_or(DEFAULT_A_MAX),
        dwell: p.dwell_s.unwrap_or(DEFAULT_DWELL),
    };
    let ok = [
        report.positive(path(field, "v_max_m_s"), profile.v_max),
        report.positive(path(field, "a_max_m_s2"), profile.a_max),
        report.non_negative(path(field, "dwell_s"), profile.dwell),
    ];
    ok.iter().all(|&b| b).then_some(profile)
}

fn sampled(field: &str, s: &v1::SampledTrajectory, limits: &Limits, report: &mut Report) {
    let n = s.samples.len();
    if n < 2 {
        report.invalid(path(field, "samples"), format!("needs at least 2 samples, got {n}"));
        return;
    }
    if n > limits.max_trajectory_samples {
        report.over_limit(
            "max_trajectory_samples",
            field,
            format!("{n} samples; the limit is {}", limits.max_trajectory_samples),
        );
        return;
    }
    let mut bad = 0usize;
    for (k, sample) in s.samples.iter().enumerate() {
        let values = [sample.t, sample.x, sample.y, sample.z, sample.yaw];
        let non_finite = values.iter().any(|v| !v.is_finite());
        // A NaN time is reported as non-finite on its own sample, so `<=` suffices here.
        let not_after = k > 0 && sample.t <= s.samples[k - 1].t;
        if non_finite || not_after {
            bad += 1;
            if bad <= MAX_SAMPLE_REPORTS {
                let sf = format!("{field}.samples[{k}]");
                if non_finite {
                    report.invalid(
                        sf,
                        format!(
                            "must be finite, got t {} x {} y {} z {} yaw {}",
                            sample.t, sample.x, sample.y, sample.z, sample.yaw
                        ),
                    );
                } else {
                    report.invalid(
                        format!("{sf}.t"),
                        format!(
                            "times must strictly increase: {} is not after {}",
                            sample.t,
                            s.samples[k - 1].t
                        ),
                    );
                }
            }
        }
    }
    if bad > MAX_SAMPLE_REPORTS {
        report.invalid(path(field, "samples"), format!("{} more bad samples", bad - MAX_SAMPLE_REPORTS));
    }
}

fn follower_limit(field: &str, n: usize, limits: &Limits, report: &mut Report) -> bool {
    let ok = n <= limits.max_followers;
    if !ok {
        report.over_limit(
            "max_followers",
            field,
            format!("{n} followers; the limit is {}", limits.max_followers),
        );
    }
    ok
}

/// Followers (1..=n) with no path to the leader (0) over the given links.
fn unreachable_followers(n: usize, edges: impl Iterator<Item = (usize, usize)>) -> Vec<usize> {
    let mut adjacency = vec![Vec::new(); n + 1];
    for (a, b) in edges {
        adjacency[a].push(b);
        adjacency[b].push(a);
    }
    let mut reached = vec![false; n + 1];
    let mut stack = vec![0];
    reached[0] = true;
    while let Some(v) = stack.pop() {
        for &w in &adjacency[v] {
            if !reached[w] {
                reached[w] = true;
                stack.push(w);
            }
        }
    }
    (1..=n).filter(|&i| !reached[i]).collect()
}

fn distance(a: &v1::Vec3, b: &v1::Vec3) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2) + (a.z - b.z).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use swarmgear_proto::v1::{
        Edge, EdgeList, PaperSquare, PresetTopology, SampledTrajectory, TrajectorySample,
    };

    use super::*;
    use crate::validate::Rejection;

    fn fields(report: Report) -> Vec<String> {
        match report.finish() {
            Ok(()) => Vec::new(),
            Err(Rejection::Invalid { violations }) => violations.into_iter().map(|v| v.field).collect(),
            Err(Rejection::OverLimit { violations }) => violations.into_iter().map(|v| v.subject).collect(),
        }
    }

    fn samples(times: &[f64]) -> Trajectory {
        Trajectory {
            kind: Some(traj::Kind::Samples(SampledTrajectory {
                samples: times
                    .iter()
                    .map(|&t| TrajectorySample { t, x: t, y: 0.0, z: 1.0, yaw: 0.0 })
                    .collect(),
            })),
            sample_period_s: None,
        }
    }

    fn edges(followers: u32, links: &[(u32, u32)]) -> Topology {
        Topology {
            kind: Some(topology::Kind::Edges(EdgeList {
                followers,
                edges: links.iter().map(|&(a, b)| Edge { a, b }).collect(),
            })),
        }
    }

    #[test]
    fn drone_feedforward_gain_is_range_checked() {
        for (k, ok) in [
            (None, true),
            (Some(0.0), true),
            (Some(2.0), true),
            (Some(-0.1), false),
            (Some(2.5), false),
            (Some(f64::NAN), false),
        ] {
            let mut report = Report::new();
            drone_model(
                "swarm.drone",
                &DroneModel { velocity_feedforward: k, ..Default::default() },
                &mut report,
            );
            let want: Vec<String> = if ok { vec![] } else { vec!["swarm.drone.velocity_feedforward".into()] };
            assert_eq!(fields(report), want, "{k:?}");
        }
    }

    #[test]
    fn good_samples_pass() {
        let mut report = Report::new();
        trajectory("leader", Some(&samples(&[0.0, 0.1, 0.2])), &Limits::default(), &mut report);
        assert_eq!(fields(report), Vec::<String>::new());
    }

    #[test]
    fn non_monotonic_nan_and_short_trajectories_name_the_sample() {
        let limits = Limits::default();
        let mut report = Report::new();
        trajectory("leader", Some(&samples(&[0.0, 0.2, 0.2, f64::NAN])), &limits, &mut report);
        assert_eq!(fields(report), ["leader.samples.samples[2].t", "leader.samples.samples[3]"]);
        let mut report = Report::new();
        trajectory("leader", Some(&samples(&[0.0])), &limits, &mut report);
        assert_eq!(fields(report), ["leader.samples.samples"]);
        let mut report = Report::new();
        trajectory("leader", None, &limits, &mut report);
        assert_eq!(fields(report), ["leader"]);
    }

    #[test]
    fn too_many_samples_is_over_the_limit() {
        let limits = Limits { max_trajectory_samples: 3, ..Limits::default() };
        let mut report = Report::new();
        trajectory("leader", Some(&samples(&[0.0, 1.0, 2.0, 3.0])), &limits, &mut report);
        assert_eq!(fields(report), ["max_trajectory_samples: leader.samples"]);
    }

    #[test]
    fn a_huge_generated_square_is_over_the_limit() {
        let square = |side| Trajectory {
            kind: Some(traj::Kind::PaperSquare(PaperSquare { side_m: Some(side), ..PaperSquare::default() })),
            sample_period_s: None,
        };
        let limits = Limits::default();
        let mut report = Report::new();
        trajectory("leader", Some(&square(1.0)), &limits, &mut report);
        assert!(report.is_clean());
        let mut report = Report::new();
        trajectory("leader", Some(&square(1e6)), &limits, &mut report);
        assert_eq!(fields(report), ["max_trajectory_samples: leader"]);
    }

    #[test]
    fn paper_square_duration_matches_the_spec() {
        // Side 1 m, v 0.65, a 0.8: 1/0.65 + 0.65/0.8 = 2.351 s per side, plus 3 s dwell.
        let p = Profile { v_max: 0.65, a_max: 0.8, dwell: 3.0 };
        let per_side = p.segment_time(1.0) + p.dwell;
        assert!((per_side - 5.3510).abs() < 1e-3, "{per_side}");
        // 4 m in 21.4 s is the SPEC's mean speed of about 0.19 m/s.
        assert!((4.0 / (4.0 * per_side) - 0.187).abs() < 0.005);
        // Short segments are triangular.
        assert!((p.segment_time(0.2) - 2.0 * (0.2f64 / 0.8).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn presets_need_enough_followers() {
        let limits = Limits::default();
        let preset = |preset: TopologyPreset, followers| Topology {
            kind: Some(topology::Kind::Preset(PresetTopology { preset: preset as i32, followers })),
        };
        let mut report = Report::new();
        assert_eq!(topology("t", Some(&preset(TopologyPreset::Star, 3)), &limits, &mut report), Some(3));
        assert_eq!(topology("t", Some(&preset(TopologyPreset::Ring, 1)), &limits, &mut report), None);
        assert_eq!(
            topology("t", Some(&preset(TopologyPreset::Unspecified, 2)), &limits, &mut report),
            Some(2)
        );
        assert_eq!(fields(report), ["t.preset.followers", "t.preset.preset"]);
        let mut report = Report::new();
        assert_eq!(topology("t", Some(&preset(TopologyPreset::Star, 101)), &limits, &mut report), None);
        assert_eq!(fields(report), ["max_followers: t.preset"]);
    }

    #[test]
    fn disconnected_graphs_are_rejected_with_the_orphans() {
        let limits = Limits::default();
        let mut report = Report::new();
        // f3 and f4 only link to each other.
        assert_eq!(topology("t", Some(&edges(4, &[(0, 1), (1, 2), (3, 4)])), &limits, &mut report), None);
        let Err(Rejection::Invalid { violations }) = report.finish() else { panic!("expected invalid") };
        assert_eq!(violations[0].field, "t.edges.edges");
        assert!(violations[0].description.contains("[3, 4]"), "{}", violations[0].description);
    }

    #[test]
    fn bad_edges_are_named() {
        let limits = Limits::default();
        let mut report = Report::new();
        assert_eq!(
            topology("t", Some(&edges(2, &[(0, 1), (1, 1), (1, 0), (2, 5)])), &limits, &mut report),
            None
        );
        assert_eq!(fields(report), ["t.edges.edges[1]", "t.edges.edges[2]", "t.edges.edges[3]"]);
        let mut report = Report::new();
        assert_eq!(
            topology("t", Some(&edges(3, &[(0, 1), (1, 2), (2, 3), (3, 0)])), &limits, &mut report),
            Some(3)
        );
        assert!(report.is_clean());
    }

    #[test]
    fn offsets_must_match_the_followers() {
        let f = Formation {
            kind: Some(formation::Kind::Offsets(v1::OffsetList {
                offsets: vec![v1::Vec3 { x: 1.0, y: 0.0, z: 0.0 }, v1::Vec3 { x: f64::NAN, y: 0.0, z: 0.0 }],
            })),
            frame: 0,
        };
        let mut report = Report::new();
        formation_offsets("f", Some(&f), Some(3), &mut report);
        assert_eq!(fields(report), ["f.offsets.offsets", "f.offsets.offsets[1]"]);
    }

    #[test]
    fn safety_filter_range_must_exceed_separation() {
        let s = SafetyFilterSettings {
            min_separation_m: 0.5,
            max_speed_m_s: 1.0,
            activation_range_m: Some(0.4),
            barrier_rate: Some(-1.5),
            geofence: None,
        };
        let mut report = Report::new();
        safety_filter("s", &s, &mut report);
        assert_eq!(fields(report), ["s.activation_range_m", "s.barrier_rate"]);
    }

    proptest! {
        /// A graph is accepted exactly when a breadth-first search from the leader reaches everyone.
        #[test]
        fn connectivity_agrees_with_a_spanning_chain(n in 1usize..8, cut in 0usize..8) {
            // A chain 0–1–…–n is connected; removing one link k–(k+1) strands the followers after it.
            let links: Vec<(usize, usize)> = (0..n).filter(|&k| k != cut).map(|k| (k, k + 1)).collect();
            let orphans = unreachable_followers(n, links.into_iter());
            let expected: Vec<usize> = if cut < n { (cut + 1..=n).collect() } else { Vec::new() };
            prop_assert_eq!(orphans, expected);
        }

        /// No input, however odd, makes trajectory validation panic.
        #[test]
        fn trajectory_validation_never_panics(times in proptest::collection::vec(proptest::num::f64::ANY, 0..20)) {
            let mut report = Report::new();
            trajectory("leader", Some(&samples(&times)), &Limits::default(), &mut report);
            let _ = report.finish();
        }
    }
}
