//! Telemetry of a run: commanded versus measured for every servo and drone, as JSON lines or
//! CSV, so runs can be compared with the simulation and used to calibrate it.
//!
//! Each row has the same columns: servo rows carry goal/present in rad in `cmd_x`/`meas_x`
//! (plus raw ticks, load, voltage, temperature); drone rows carry ENU positions in m.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use serde::Serialize;

use super::{HardwareError, TelemetryFormat};

/// One telemetry row.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Record {
    /// Time from the schedule start, s (negative during the drone pre-stream).
    pub t_s: f64,
    /// `"servo"` or `"drone"`.
    pub kind: &'static str,
    /// Servo bus id or MAVLink system id.
    pub id: u8,
    /// Commanded: servo goal (rad, in `[0]`) or drone setpoint (ENU, m).
    pub cmd: [f64; 3],
    /// Measured: servo present position (rad, in `[0]`) or drone position (ENU, m), if known.
    pub meas: Option<[f64; 3]>,
    pub goal_ticks: Option<i32>,
    pub present_ticks: Option<i32>,
    pub load_raw: Option<i16>,
    pub voltage_v: Option<f64>,
    pub temperature_c: Option<f64>,
}

/// The telemetry sink (a no-op without a file).
#[derive(Debug)]
pub struct Telemetry {
    out: Option<BufWriter<File>>,
    format: TelemetryFormat,
    path: String,
    rows: u64,
}

const CSV_HEADER: &str = "t_s,kind,id,cmd_x,cmd_y,cmd_z,meas_x,meas_y,meas_z,goal_ticks,present_ticks,load_raw,voltage_v,temperature_c";

impl Telemetry {
    /// Create `path` (or a no-op sink for `None`).
    pub fn create(path: Option<&Path>, format: TelemetryFormat) -> Result<Self, HardwareError> {
        let Some(path) = path else {
            return Ok(Self { out: None, format, path: String::new(), rows: 0 });
        };
        let shown = path.display().to_string();
        let err =
            |e: std::io::Error| HardwareError::Telemetry { path: shown.clone(), message: e.to_string() };
        let mut out = BufWriter::new(File::create(path).map_err(err)?);
        if format == TelemetryFormat::Csv {
            writeln!(out, "{CSV_HEADER}").map_err(err)?;
        }
        Ok(Self { out: Some(out), format, path: shown, rows: 0 })
    }

    /// A sink that writes nothing.
    pub fn disabled() -> Self {
        Self { out: None, format: TelemetryFormat::JsonLines, path: String::new(), rows: 0 }
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Write one row; a failing disk is reported once the run is over, not mid-motion.
    pub fn write(&mut self, r: &Record) -> std::io::Result<()> {
        let Some(out) = self.out.as_mut() else { return Ok(()) };
        self.rows += 1;
        match self.format {
            TelemetryFormat::JsonLines => {
                serde_json::to_writer(&mut *out, r)?;
                out.write_all(b"\n")
            }
            TelemetryFormat::Csv => {
                write!(out, "{:.6},{},{},{},{},{}", r.t_s, r.kind, r.id, r.cmd[0], r.cmd[1], r.cmd[2])?;
                match r.meas {
                    Some(m) => write!(out, ",{},{},{}", m[0], m[1], m[2])?,
                    None => write!(out, ",,,")?,
                }
                fn opt<T: std::fmt::Display>(out: &mut impl Write, v: Option<T>) -> std::io::Result<()> {
                    match v {
                        Some(v) => write!(out, ",{v}"),
                        None => write!(out, ","),
                    }
                }
                opt(out, r.goal_ticks)?;
                opt(out, r.present_ticks)?;
                opt(out, r.load_raw)?;
                opt(out, r.voltage_v)?;
                opt(out, r.temperature_c)?;
                out.write_all(b"\n")
            }
        }
    }

    /// Flush the file.
    pub fn finish(&mut self) -> Result<(), HardwareError> {
        if let Some(out) = self.out.as_mut() {
            out.flush()
                .map_err(|e| HardwareError::Telemetry { path: self.path.clone(), message: e.to_string() })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> Record {
        Record {
            t_s: 0.5,
            kind: "servo",
            id: 3,
            cmd: [0.25, 0.0, 0.0],
            meas: Some([0.2, 0.0, 0.0]),
            goal_ticks: Some(2211),
            present_ticks: Some(2178),
            load_raw: Some(-12),
            voltage_v: Some(12.0),
            temperature_c: Some(35.0),
        }
    }

    #[test]
    fn csv_and_json_rows() {
        let dir = tempfile::tempdir().unwrap();
        for (format, name) in [(TelemetryFormat::Csv, "t.csv"), (TelemetryFormat::JsonLines, "t.jsonl")] {
            let path = dir.path().join(name);
            let mut t = Telemetry::create(Some(&path), format).unwrap();
            t.write(&row()).unwrap();
            t.write(&Record {
                kind: "drone",
                meas: None,
                goal_ticks: None,
                present_ticks: None,
                load_raw: None,
                voltage_v: None,
                temperature_c: None,
                ..row()
            })
            .unwrap();
            t.finish().unwrap();
            let text = std::fs::read_to_string(&path).unwrap();
            let lines: Vec<&str> = text.lines().collect();
            if format == TelemetryFormat::Csv {
                assert_eq!(lines[0], CSV_HEADER);
                assert_eq!(lines[1], "0.500000,servo,3,0.25,0,0,0.2,0,0,2211,2178,-12,12,35");
                assert_eq!(lines[2].split(',').count(), CSV_HEADER.split(',').count());
            } else {
                let v: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
                assert_eq!(v["present_ticks"], 2178);
                assert_eq!(lines.len(), 2);
            }
        }
    }
}
