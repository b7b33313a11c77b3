//! The leader's trajectory from a scenario: a generator with parameters, inline samples, or a CSV of
//! `t,x,y,z[,yaw]` rows (a motion-capture export), checked row by row so errors name the CSV line.

use std::path::Path;

use swarmgear_model::Vec3;
use swarmgear_model::trajectory::{self, LawnmowerSettings, ProfileSettings, Sample, Trajectory};

use super::ScenarioError;
use super::spec::{LeaderSpec, ProfileSpec};

/// Where a trajectory error points: a key in the scenario (with a message) or a CSV line.
#[derive(Debug)]
pub enum LeaderIssue {
    /// A scenario key is wrong.
    Key {
        /// Key path below `leader`.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A fully formed error (CSV or IO).
    Error(ScenarioError),
}

/// The names the `generator` key accepts.
pub const GENERATORS: [&str; 7] =
    ["paper_square", "line", "waypoints", "lawnmower", "samples", "csv", "walk"];

/// Build the leader trajectory (every generator but `walk`, which the caller handles).
pub fn build(spec: &LeaderSpec, base_dir: &Path) -> Result<Trajectory, LeaderIssue> {
    reject_unused(spec)?;
    let key =
        |key: &str, e: &dyn std::fmt::Display| LeaderIssue::Key { key: key.into(), message: e.to_string() };
    let profile = profile(spec.profile.as_ref()).map_err(|e| key("profile", &e))?;
    let need = |name: &str| LeaderIssue::Key {
        key: name.into(),
        message: format!("generator `{}` needs `{name}`", spec.generator),
    };
    match spec.generator.as_str() {
        "paper_square" => Ok(trajectory::paper_square()),
        "line" => {
            let start = spec.start.ok_or_else(|| need("start"))?;
            let end = spec.end.ok_or_else(|| need("end"))?;
            trajectory::straight_line(v(start), v(end), &profile).map_err(|e| key("end", &e))
        }
        "waypoints" => {
            let points: Vec<Vec3> =
                spec.points.as_ref().ok_or_else(|| need("points"))?.iter().map(|p| v(*p)).collect();
            trajectory::waypoints(&points, &profile).map_err(|e| key("points", &e))
        }
        "lawnmower" => {
            let d = LawnmowerSettings::default();
            let area = LawnmowerSettings {
                origin: spec.origin.map_or(d.origin, v),
                length: spec.length.unwrap_or(d.length),
                width: spec.width.unwrap_or(d.width),
                lane_spacing: spec.lane_spacing.unwrap_or(d.lane_spacing),
            };
            trajectory::lawnmower(&area, &profile).map_err(|e| key("lane_spacing", &e))
        }
        "samples" => {
            let rows = spec.samples.as_ref().ok_or_else(|| need("samples"))?;
            let samples = rows
                .iter()
                .enumerate()
                .map(|(i, r)| row_to_sample(r).map_err(|m| key(&format!("samples[{i}]"), &m)))
                .collect::<Result<Vec<_>, _>>()?;
            Trajectory::new(&samples).map_err(|e| key("samples", &e))
        }
        "csv" => {
            let rel = spec.path.as_ref().ok_or_else(|| need("path"))?;
            load_csv(&base_dir.join(rel)).map_err(LeaderIssue::Error)
        }
        "walk" => {
            Err(LeaderIssue::Key { key: "generator".into(), message: "`walk` is built from [gait]".into() })
        }
        other => Err(LeaderIssue::Key {
            key: "generator".into(),
            message: format!("unknown generator `{other}`; expected one of {}", GENERATORS.join(", ")),
        }),
    }
}

/// Read a `t,x,y,z[,yaw]` CSV; a first row that does not parse as numbers is a header.
pub fn load_csv(path: &Path) -> Result<Trajectory, ScenarioError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ScenarioError::Io { path: path.to_owned(), source })?;
    let csv_err = |line: usize, message: String| ScenarioError::Csv { path: path.to_owned(), line, message };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let mut samples: Vec<Sample> = Vec::new();
    let mut width = None;
    for (i, record) in reader.records().enumerate() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(i + 1, |p| p.line() as usize);
            csv_err(line, e.to_string())
        })?;
        let line = record.position().map_or(i + 1, |p| p.line() as usize);
        let values: Result<Vec<f64>, _> = record.iter().map(str::parse::<f64>).collect();
        let values = match values {
            Ok(v) => v,
            Err(_) if samples.is_empty() && width.is_none() => {
                // The header row: its width fixes the column count.
                width = Some(record.len());
                continue;
            }
            Err(e) => return Err(csv_err(line, format!("not a number: {e}"))),
        };
        if let Some(w) = width
            && w != values.len()
        {
            return Err(csv_err(line, format!("{} columns, the header has {w}", values.len())));
        }
        width = Some(values.len());
        let sample = row_to_sample(&values).map_err(|m| csv_err(line, m))?;
        if let Some(prev) = samples.last()
            && sample.t <= prev.t
        {
            return Err(csv_err(
                line,
                format!("time {} does not follow {} (times must increase)", sample.t, prev.t),
            ));
        }
        samples.push(sample);
    }
    Trajectory::new(&samples).map_err(|e| csv_err(0, e.to_string()))
}

/// The profile settings with defaults filled in, validated.
pub fn profile(spec: Option<&ProfileSpec>) -> Result<ProfileSettings, trajectory::TrajectoryError> {
    let d = ProfileSettings::default();
    let p = spec.map_or(d, |s| ProfileSettings {
        v_max: s.v_max.unwrap_or(d.v_max),
        a_max: s.a_max.unwrap_or(d.a_max),
        dwell: s.dwell.unwrap_or(d.dwell),
        period: s.period.unwrap_or(d.period),
    });
    p.validate()?;
    Ok(p)
}

fn row_to_sample(r: &[f64]) -> Result<Sample, String> {
    if !(r.len() == 4 || r.len() == 5) {
        return Err(format!("expected t,x,y,z[,yaw] (4 or 5 values), got {}", r.len()));
    }
    if let Some(j) = r.iter().position(|x| !x.is_finite()) {
        let col = ["t", "x", "y", "z", "yaw"][j];
        return Err(format!("{col} = {} is not finite", r[j]));
    }
    Ok(Sample { t: r[0], position: Vec3::new(r[1], r[2], r[3]), yaw: r.get(4).copied() })
}

fn v(p: [f64; 3]) -> Vec3 {
    Vec3::new(p[0], p[1], p[2])
}

/// Keys given that the chosen generator does not read are errors: a typo'd generator name or a
/// copy-pasted block would otherwise be ignored silently.
fn reject_unused(spec: &LeaderSpec) -> Result<(), LeaderIssue> {
    let given = [
        ("start", spec.start.is_some()),
        ("end", spec.end.is_some()),
        ("points", spec.points.is_some()),
        ("origin", spec.origin.is_some()),
        ("length", spec.length.is_some()),
        ("width", spec.width.is_some()),
        ("lane_spacing", spec.lane_spacing.is_some()),
        ("samples", spec.samples.is_some()),
        ("path", spec.path.is_some()),
        ("altitude", spec.altitude.is_some()),
        ("profile", spec.profile.is_some()),
    ];
    let allowed: &[&str] = match spec.generator.as_str() {
        "paper_square" => &[],
        "line" => &["start", "end", "profile"],
        "waypoints" => &["points", "profile"],
        "lawnmower" => &["origin", "length", "width", "lane_spacing", "profile"],
        "samples" => &["samples"],
        "csv" => &["path"],
        "walk" => &["altitude"],
        _ => return Ok(()),
    };
    match given.iter().find(|(name, set)| *set && !allowed.contains(name)) {
        Some((name, _)) => Err(LeaderIssue::Key {
            key: (*name).into(),
            message: format!("`{name}` is not used by generator `{}`", spec.generator),
        }),
        None => Ok(()),
    }
}
