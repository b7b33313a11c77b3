//! What `--out DIR` writes: the JSON result (parameters, metrics, candidates, run metadata) and the
//! executable schedules (built and verified by the optimizer's `schedule::build`) as JSON and CSV.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;
use swarmgear_optimizer::schedule::{DroneSchedule, ServoSchedule};

/// Why an output could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Creating or writing a file failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Serialising failed (a value JSON cannot hold, such as NaN in a map key).
    #[error("cannot serialise {what}: {message}")]
    Serialize {
        /// What was being written.
        what: String,
        /// serde's message.
        message: String,
    },
}

/// Run metadata stored with every result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunMeta {
    /// The subcommand (`simulate`, `tune formation`, …).
    pub command: String,
    /// Scenario name.
    pub scenario: String,
    /// Scenario file, as given.
    pub scenario_path: String,
    /// Master seed.
    pub seed: u64,
    /// `swarmgear` version.
    pub software_version: String,
    /// Where it ran: `in-process` or the server URL.
    pub engine: String,
    /// Wall-clock time of the run, s.
    pub elapsed_s: f64,
}

impl RunMeta {
    /// `self` with `engine` recorded when the run was remote (`None` keeps in-process).
    pub fn on(mut self, engine: Option<&str>) -> Self {
        if let Some(e) = engine {
            e.clone_into(&mut self.engine);
        }
        self
    }
}

/// The JSON result of a command.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult<T: Serialize> {
    /// How the run was made.
    pub meta: RunMeta,
    /// Parameters used or found (SI units; `_deg` where named).
    pub parameters: BTreeMap<String, f64>,
    /// The command's metrics and details.
    pub result: T,
    /// Files written beside the result (relative names).
    pub files: Vec<String>,
}

/// Create `dir` (and parents).
pub fn ensure_dir(dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError::Io { path: dir.to_owned(), source })
}

/// Write any serialisable value as pretty JSON.
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<(), OutputError> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| OutputError::Serialize { what: path.display().to_string(), message: e.to_string() })?;
    std::fs::write(path, text + "\n").map_err(|source| OutputError::Io { path: path.to_owned(), source })
}

/// Write the drone schedule as `drones.json` and `drones.csv` (`follower,system_id,t,x,y,z,vx,vy,vz`).
pub fn write_drone_schedule(dir: &Path, s: &DroneSchedule) -> Result<Vec<String>, OutputError> {
    write_json(&dir.join("drones.json"), s)?;
    let path = dir.join("drones.csv");
    let mut w = csv_writer(&path)?;
    let io = |e: csv::Error| OutputError::Io { path: path.clone(), source: std::io::Error::other(e) };
    w.write_record(["follower", "system_id", "t", "x", "y", "z", "vx", "vy", "vz"]).map_err(io)?;
    for tr in &s.tracks {
        for ((t, p), v) in tr.times.iter().zip(&tr.position).zip(&tr.velocity) {
            let row = [tr.follower as f64, f64::from(tr.system_id), *t, p[0], p[1], p[2], v[0], v[1], v[2]];
            w.write_record(row.iter().map(|x| format_num(*x))).map_err(io)?;
        }
    }
    w.flush().map_err(|source| OutputError::Io { path: path.clone(), source })?;
    Ok(vec!["drones.json".into(), "drones.csv".into()])
}

/// Write the servo schedule as `servos.json` and `servos.csv` (`t` then one goal column per servo,
/// rad, headed `<joint>#<id>`).
pub fn write_servo_schedule(dir: &Path, s: &ServoSchedule) -> Result<Vec<String>, OutputError> {
    write_json(&dir.join("servos.json"), s)?;
    let path = dir.join("servos.csv");
    let mut w = csv_writer(&path)?;
    let io = |e: csv::Error| OutputError::Io { path: path.clone(), source: std::io::Error::other(e) };
    let mut header = vec!["t".to_owned()];
    header.extend(s.tracks.iter().map(|t| format!("{}#{}", t.joint, t.id)));
    w.write_record(&header).map_err(io)?;
    let rows = s.tracks.first().map_or(0, |t| t.times.len());
    for k in 0..rows {
        let mut row = vec![format_num(s.tracks[0].times[k])];
        row.extend(s.tracks.iter().map(|t| format_num(t.goal_rad.get(k).copied().unwrap_or(f64::NAN))));
        w.write_record(&row).map_err(io)?;
    }
    w.flush().map_err(|source| OutputError::Io { path: path.clone(), source })?;
    Ok(vec!["servos.json".into(), "servos.csv".into()])
}

fn csv_writer(path: &Path) -> Result<csv::Writer<std::fs::File>, OutputError> {
    let f =
        std::fs::File::create(path).map_err(|source| OutputError::Io { path: path.to_owned(), source })?;
    Ok(csv::Writer::from_writer(f))
}

fn format_num(x: f64) -> String {
    if x.fract() == 0.0 && x.abs() < 1e15 { format!("{x:.0}") } else { format!("{x:.6}") }
}
