//! Telemetry of a run: commanded versus measured for every servo and drone, as JSON lines or
//! CSV, so runs can be compared with the simulation and used to calibrate it.
//!
//! Each row has the same columns: servo rows carry goal/present in rad in `cmd_x`/`meas_x`
//! (plus raw ticks, load, voltage, temperature); drone rows carry ENU positions in m.

use std::fmt::Write as _;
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
    out: Option<Sink>,
    path: String,
    rows: u64,
    /// Scratch for one CSV field, reused so a row allocates nothing.
    field: String,
}

#[derive(Debug)]
enum Sink {
    JsonLines(BufWriter<File>),
    // Boxed: the csv writer carries its own buffer state (~360 bytes).
    Csv(Box<csv::Writer<File>>),
}

const CSV_HEADER: [&str; 14] = [
    "t_s",
    "kind",
    "id",
    "cmd_x",
    "cmd_y",
    "cmd_z",
    "meas_x",
    "meas_y",
    "meas_z",
    "goal_ticks",
    "present_ticks",
    "load_raw",
    "voltage_v",
    "temperature_c",
];

impl Telemetry {
    /// Create `path` (or a no-op sink for `None`).
    pub fn create(path: Option<&Path>, format: TelemetryFormat) -> Result<Self, HardwareError> {
        let Some(path) = path else { return Ok(Self::disabled()) };
        let shown = path.display().to_string();
        let err = |message: String| HardwareError::Telemetry { path: shown.clone(), message };
        let file = File::create(path).map_err(|e| err(e.to_string()))?;
        let out = match format {
            TelemetryFormat::JsonLines => Sink::JsonLines(BufWriter::new(file)),
            TelemetryFormat::Csv => {
                let mut w = csv::Writer::from_writer(file);
                w.write_record(CSV_HEADER).map_err(|e| err(e.to_string()))?;
                Sink::Csv(Box::new(w))
            }
        };
        Ok(Self { out: Some(out), path: shown, rows: 0, field: String::with_capacity(32) })
    }

    /// A sink that writes nothing.
    pub fn disabled() -> Self {
        Self { out: None, path: String::new(), rows: 0, field: String::new() }
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Write one row; a failing disk is reported once the run is over, not mid-motion.
    pub fn write(&mut self, r: &Record) -> std::io::Result<()> {
        let Some(out) = self.out.as_mut() else { return Ok(()) };
        self.rows += 1;
        match out {
            Sink::JsonLines(out) => {
                serde_json::to_writer(&mut *out, r)?;
                out.write_all(b"\n")
            }
            Sink::Csv(w) => {
                let field = &mut self.field;
                let mut put = |v: Option<&dyn std::fmt::Display>| -> csv::Result<()> {
                    field.clear();
                    if let Some(v) = v {
                        // Writing into a String cannot fail.
                        let _ = write!(field, "{v}");
                    }
                    w.write_field(field.as_bytes())
                };
                let t = format_args!("{:.6}", r.t_s);
                let meas = r.meas.map(|m| m.map(Some)).unwrap_or([None; 3]);
                let row = (|| -> csv::Result<()> {
                    put(Some(&t))?;
                    put(Some(&r.kind))?;
                    put(Some(&r.id))?;
                    for c in &r.cmd {
                        put(Some(c))?;
                    }
                    for m in &meas {
                        put(m.as_ref().map(|m| m as &dyn std::fmt::Display))?;
                    }
                    put(r.goal_ticks.as_ref().map(|v| v as &dyn std::fmt::Display))?;
                    put(r.present_ticks.as_ref().map(|v| v as &dyn std::fmt::Display))?;
                    put(r.load_raw.as_ref().map(|v| v as &dyn std::fmt::Display))?;
                    put(r.voltage_v.as_ref().map(|v| v as &dyn std::fmt::Display))?;
                    put(r.temperature_c.as_ref().map(|v| v as &dyn std::fmt::Display))?;
                    Ok(())
                })();
                row.map_err(std::io::Error::other)?;
                // An empty record ends the row the fields above began.
                w.write_record(None::<&[u8]>).map_err(std::io::Error::other)
            }
        }
    }

    /// Flush the file.
    pub fn finish(&mut self) -> Result<(), HardwareError> {
        let r = match self.out.as_mut() {
            Some(Sink::JsonLines(out)) => out.flush(),
            Some(Sink::Csv(w)) => w.flush(),
            None => Ok(()),
        };
        r.map_err(|e| HardwareError::Telemetry { path: self.path.clone(), message: e.to_string() })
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
                assert_eq!(lines[0], CSV_HEADER.join(","));
                assert_eq!(lines[1], "0.500000,servo,3,0.25,0,0,0.2,0,0,2211,2178,-12,12,35");
                assert_eq!(lines[2], "0.500000,drone,3,0.25,0,0,,,,,,,,");
                // Read back with the csv reader: the header names the 14 columns of every row.
                let mut rd = csv::Reader::from_path(&path).unwrap();
                assert_eq!(rd.headers().unwrap().len(), 14);
                assert!(rd.records().all(|r| r.unwrap().len() == 14));
            } else {
                let v: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
                assert_eq!(v["present_ticks"], 2178);
                assert_eq!(lines.len(), 2);
            }
        }
    }
}
