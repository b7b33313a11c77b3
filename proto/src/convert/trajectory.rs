//! Leader trajectories: explicit samples through `Trajectory::new`, and the named generators
//! (paper-square, line, waypoints, lawnmower) through the model's trapezoidal-profile generator.

use swarmgear_model::Vec3;
use swarmgear_model::trajectory::{
    MAX_LAWNMOWER_LANES, MIN_PERIOD_S, ProfileSettings, Sample, Trajectory, TrajectoryError, waypoints,
};

use super::{ConvertError, finite, path, vec3};
use crate::v1;
use crate::v1::trajectory::Kind;

/// The leader trajectory at `field` (e.g. `leader`), built and validated by the model.
///
/// Generators are sampled every `sample_period_s` (default 0.025 s); explicit samples keep
/// their own times and yaws.
pub fn trajectory(field: &str, t: Option<&v1::Trajectory>) -> Result<Trajectory, ConvertError> {
    let t = t.ok_or_else(|| ConvertError::missing(field))?;
    let kind = t.kind.as_ref().ok_or_else(|| ConvertError::missing(path(field, "kind")))?;
    let period = match t.sample_period_s {
        Some(p) if !(p.is_finite() && p >= MIN_PERIOD_S) => {
            return Err(ConvertError::invalid(
                path(field, "sample_period_s"),
                format!("must be >= {MIN_PERIOD_S} s, got {p}"),
            ));
        }
        Some(p) => p,
        None => ProfileSettings::default().period,
    };
    match kind {
        Kind::Samples(s) => sampled(&path(field, "samples"), s),
        // The SPEC's own square, the most common request of all, is generated once per process.
        Kind::PaperSquare(sq) if *sq == v1::PaperSquare::default() && t.sample_period_s.is_none() => {
            static SPEC_SQUARE: std::sync::OnceLock<Trajectory> = std::sync::OnceLock::new();
            Ok(SPEC_SQUARE.get_or_init(swarmgear_model::trajectory::paper_square).clone())
        }
        Kind::PaperSquare(sq) => {
            let f = path(field, "paper_square");
            let side = positive_or(&path(&f, "side_m"), sq.side_m, 1.0)?;
            let altitude = finite(&path(&f, "altitude_m"), sq.altitude_m.unwrap_or(1.0))?;
            let (x0, y0) = match &sq.origin {
                Some(o) => {
                    let o = vec3(&path(&f, "origin"), Some(o))?;
                    (o.x, o.y)
                }
                None => (0.0, 0.0),
            };
            let c = |dx: f64, dy: f64| Vec3::new(x0 + dx, y0 + dy, altitude);
            let corners = [c(0.0, 0.0), c(side, 0.0), c(side, side), c(0.0, side), c(0.0, 0.0)];
            let profile = profile(&path(&f, "profile"), sq.profile.as_ref(), period)?;
            generated(&f, &corners, &profile)
        }
        Kind::Line(l) => {
            let f = path(field, "line");
            let start = vec3(&path(&f, "start"), l.start.as_ref())?;
            let end = vec3(&path(&f, "end"), l.end.as_ref())?;
            if (end - start).norm() == 0.0 {
                return Err(ConvertError::invalid(path(&f, "end"), "must differ from start"));
            }
            let profile = profile(&path(&f, "profile"), l.profile.as_ref(), period)?;
            generated(&f, &[start, end], &profile)
        }
        Kind::Waypoints(w) => {
            let f = path(field, "waypoints");
            if w.points.len() < 2 {
                return Err(ConvertError::invalid(
                    path(&f, "points"),
                    format!("needs at least 2 waypoints, got {}", w.points.len()),
                ));
            }
            let points = w
                .points
                .iter()
                .enumerate()
                .map(|(i, p)| vec3(&format!("{f}.points[{i}]"), Some(p)))
                .collect::<Result<Vec<_>, _>>()?;
            for (i, pair) in points.windows(2).enumerate() {
                if (pair[1] - pair[0]).norm() == 0.0 {
                    return Err(ConvertError::invalid(
                        format!("{f}.points[{}]", i + 1),
                        "repeats the previous waypoint",
                    ));
                }
            }
            let profile = profile(&path(&f, "profile"), w.profile.as_ref(), period)?;
            generated(&f, &points, &profile)
        }
        Kind::Lawnmower(l) => {
            let f = path(field, "lawnmower");
            let origin = vec3(&path(&f, "origin"), l.origin.as_ref())?;
            let length = positive(&path(&f, "lane_length_m"), l.lane_length_m)?;
            let spacing = positive(&path(&f, "lane_spacing_m"), l.lane_spacing_m)?;
            if !(1..=MAX_LAWNMOWER_LANES).contains(&l.lanes) {
                return Err(ConvertError::invalid(
                    path(&f, "lanes"),
                    format!("must be in 1..={MAX_LAWNMOWER_LANES}, got {}", l.lanes),
                ));
            }
            let heading = finite(&path(&f, "heading_rad"), l.heading_rad.unwrap_or(0.0))?;
            let along = Vec3::new(heading.cos(), heading.sin(), 0.0);
            let left = Vec3::new(-heading.sin(), heading.cos(), 0.0);
            let mut points = Vec::with_capacity(2 * l.lanes as usize);
            for lane in 0..l.lanes {
                let base = origin + left * (f64::from(lane) * spacing);
                let (a, b) =
                    if lane % 2 == 0 { (base, base + along * length) } else { (base + along * length, base) };
                points.push(a);
                points.push(b);
            }
            let profile = profile(&path(&f, "profile"), l.profile.as_ref(), period)?;
            generated(&f, &points, &profile)
        }
    }
}

fn sampled(field: &str, s: &v1::SampledTrajectory) -> Result<Trajectory, ConvertError> {
    let samples: Vec<Sample> = s
        .samples
        .iter()
        .map(|p| Sample { t: p.t, position: Vec3::new(p.x, p.y, p.z), yaw: Some(p.yaw) })
        .collect();
    let list = path(field, "samples");
    Trajectory::new(&samples).map_err(|e| {
        let at = |i: usize, name: &str| format!("{list}[{i}].{name}");
        match e {
            TrajectoryError::TooFewSamples { len } => {
                ConvertError::invalid(list.clone(), format!("needs at least 2 samples, got {len}"))
            }
            TrajectoryError::NonFiniteTime { index, .. } | TrajectoryError::NonMonotonic { index, .. } => {
                ConvertError::invalid(at(index, "t"), e)
            }
            TrajectoryError::NonFinitePosition { index } => {
                let p = &s.samples[index.min(s.samples.len().saturating_sub(1))];
                let name = if !p.x.is_finite() {
                    "x"
                } else if !p.y.is_finite() {
                    "y"
                } else {
                    "z"
                };
                ConvertError::invalid(at(index, name), e)
            }
            TrajectoryError::NonFiniteYaw { index, .. } | TrajectoryError::MixedYaw { index } => {
                ConvertError::invalid(at(index, "yaw"), e)
            }
            other => ConvertError::invalid(list.clone(), other),
        }
    })
}

fn generated(field: &str, points: &[Vec3], profile: &ProfileSettings) -> Result<Trajectory, ConvertError> {
    waypoints(points, profile).map_err(|e| ConvertError::invalid(field, e))
}

fn profile(field: &str, p: Option<&v1::SpeedProfile>, period: f64) -> Result<ProfileSettings, ConvertError> {
    let d = ProfileSettings::default();
    let Some(p) = p else { return Ok(ProfileSettings { period, ..d }) };
    let dwell = p.dwell_s.unwrap_or(d.dwell);
    if !(dwell.is_finite() && dwell >= 0.0) {
        return Err(ConvertError::invalid(path(field, "dwell_s"), format!("must be >= 0, got {dwell}")));
    }
    Ok(ProfileSettings {
        v_max: positive_or(&path(field, "v_max_m_s"), p.v_max_m_s, d.v_max)?,
        a_max: positive_or(&path(field, "a_max_m_s2"), p.a_max_m_s2, d.a_max)?,
        dwell,
        period,
    })
}

pub(crate) fn positive(field: &str, v: f64) -> Result<f64, ConvertError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(ConvertError::invalid(field, format!("must be > 0, got {v}")))
    }
}

pub(crate) fn positive_or(field: &str, v: Option<f64>, default: f64) -> Result<f64, ConvertError> {
    positive(field, v.unwrap_or(default))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> v1::Trajectory {
        v1::Trajectory { kind: Some(Kind::PaperSquare(v1::PaperSquare::default())), sample_period_s: None }
    }

    #[test]
    fn the_default_paper_square_is_the_models() {
        let t = trajectory("leader", Some(&square())).expect("valid");
        assert_eq!(t, swarmgear_model::trajectory::paper_square());
        assert_eq!(t.len(), 857);
        // The same square spelled out goes through the generator, not the cache: same samples.
        let explicit = v1::Trajectory {
            kind: Some(Kind::PaperSquare(v1::PaperSquare {
                side_m: Some(1.0),
                altitude_m: Some(1.0),
                ..v1::PaperSquare::default()
            })),
            sample_period_s: Some(0.025),
        };
        assert_eq!(trajectory("leader", Some(&explicit)).expect("valid"), t);
    }

    #[test]
    fn bad_samples_name_the_sample_field() {
        let s = |t: f64, x: f64| v1::TrajectorySample { t, x, y: 0.0, z: 1.0, yaw: 0.0 };
        let traj = |samples| v1::Trajectory {
            kind: Some(Kind::Samples(v1::SampledTrajectory { samples })),
            sample_period_s: None,
        };
        let err = |samples| trajectory("leader", Some(&traj(samples))).expect_err("invalid");
        assert_eq!(err(vec![s(0.0, 0.0), s(-1.0, 0.0)]).field(), "leader.samples.samples[1].t");
        assert_eq!(err(vec![s(0.0, 0.0), s(1.0, f64::NAN)]).field(), "leader.samples.samples[1].x");
        assert_eq!(err(vec![s(f64::NAN, 0.0), s(1.0, 0.0)]).field(), "leader.samples.samples[0].t");
        assert_eq!(err(vec![]).field(), "leader.samples.samples");
        assert!(trajectory("leader", None).is_err());
    }

    #[test]
    fn lawnmower_and_line_generate() {
        let o = v1::Vec3 { x: 0.0, y: 0.0, z: 1.0 };
        let lm = v1::Trajectory {
            kind: Some(Kind::Lawnmower(v1::Lawnmower {
                origin: Some(o),
                lane_length_m: 2.0,
                lane_spacing_m: 0.5,
                lanes: 3,
                heading_rad: None,
                profile: None,
            })),
            sample_period_s: Some(0.05),
        };
        let t = trajectory("leader", Some(&lm)).expect("valid");
        let last = t.positions()[t.len() - 1];
        assert!((last - Vec3::new(2.0, 1.0, 1.0)).norm() < 1e-9, "{last:?}");
        let line = v1::Trajectory {
            kind: Some(Kind::Line(v1::Line { start: Some(o), end: Some(o), profile: None })),
            sample_period_s: None,
        };
        assert_eq!(trajectory("leader", Some(&line)).expect_err("degenerate").field(), "leader.line.end");
    }
}
