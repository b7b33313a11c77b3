//! Steady-flight segmentation: the part of a drone log between take-off and landing where the
//! tracking model applies.
//!
//! A measured-position sample is *steady* when the drone is in the air (z ≥ `min_altitude_m`), the
//! setpoint in force is too (so descent commands for landing are excluded), and the drone is within
//! `altitude_tolerance_m` of the setpoint's altitude (which excludes the climb after take-off and the
//! drop at landing, where the vertical loop is saturated or the drone is on the ground). The segment
//! is the longest run of consecutive steady samples inside the time span both streams cover, broken
//! wherever the position stream has a gap longer than `max_gap_s` (a motion-capture dropout), then
//! trimmed by `trim_s` at both ends so that transients at its edges do not count.
//!
//! ## References
//! - SwarmTouch data set README (`data/swarmtouch/`): flights at 1.45 m, take-off and landing logged.

use super::{CalibrationError, DroneLog, check_setting};

/// How the steady segment is found (plain data; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SegmentSettings {
    /// Lowest altitude counted as flying, m. Default 0.3.
    pub min_altitude_m: f64,
    /// Largest |z − z_setpoint| counted as steady, m. Default 0.15.
    pub altitude_tolerance_m: f64,
    /// Largest gap between position samples inside a segment, s. Default 0.5.
    pub max_gap_s: f64,
    /// Time cut from each end of the segment, s. Default 0.5.
    pub trim_s: f64,
    /// Shortest usable segment after trimming, s. Default 5.
    pub min_duration_s: f64,
}

/// The steady part of one log.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Segment {
    /// Start, s (log clock).
    pub t_start: f64,
    /// End, s.
    pub t_end: f64,
    /// Time of the log (position stream) outside the segment, s.
    pub excluded_s: f64,
}

impl Default for SegmentSettings {
    fn default() -> Self {
        Self {
            min_altitude_m: 0.3,
            altitude_tolerance_m: 0.15,
            max_gap_s: 0.5,
            trim_s: 0.5,
            min_duration_s: 5.0,
        }
    }
}

impl SegmentSettings {
    /// Check every field is finite and in range.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        check_setting("min_altitude_m", self.min_altitude_m, true, "finite")?;
        check_setting(
            "altitude_tolerance_m",
            self.altitude_tolerance_m,
            self.altitude_tolerance_m > 0.0,
            "> 0",
        )?;
        check_setting("max_gap_s", self.max_gap_s, self.max_gap_s > 0.0, "> 0")?;
        check_setting("trim_s", self.trim_s, self.trim_s >= 0.0, ">= 0")?;
        check_setting("min_duration_s", self.min_duration_s, self.min_duration_s > 0.0, "> 0")?;
        Ok(())
    }
}

impl Segment {
    /// Duration, s.
    pub fn duration(&self) -> f64 {
        self.t_end - self.t_start
    }
}

/// The steady segment of `log` (validated first).
pub fn segment_steady(log: &DroneLog, settings: &SegmentSettings) -> Result<Segment, CalibrationError> {
    settings.validate()?;
    log.validate()?;
    let (sp, pos) = (&log.setpoints, &log.positions);
    let lo = sp.t[0].max(pos.t[0]);
    let hi = sp.t[sp.t.len() - 1].min(pos.t[pos.t.len() - 1]);
    let steady = |i: usize| {
        let t = pos.t[i];
        let z = pos.p[i][2];
        let z_sp = sp.p[sp.index_at(t)][2];
        t >= lo
            && t <= hi
            && z >= settings.min_altitude_m
            && z_sp >= settings.min_altitude_m
            && (z - z_sp).abs() <= settings.altitude_tolerance_m
    };
    // Longest run of steady samples without a dropout.
    let (mut best, mut run_start) = (None::<(usize, usize)>, None::<usize>);
    for i in 0..pos.t.len() {
        let ok = steady(i);
        let gap = i > 0 && pos.t[i] - pos.t[i - 1] > settings.max_gap_s;
        if let Some(s) = run_start
            && (!ok || gap)
        {
            let end = i - 1;
            if best.is_none_or(|(a, b)| pos.t[end] - pos.t[s] > pos.t[b] - pos.t[a]) {
                best = Some((s, end));
            }
            run_start = None;
        }
        if ok && run_start.is_none() {
            run_start = Some(i);
        }
    }
    if let Some(s) = run_start {
        let end = pos.t.len() - 1;
        if best.is_none_or(|(a, b)| pos.t[end] - pos.t[s] > pos.t[b] - pos.t[a]) {
            best = Some((s, end));
        }
    }
    let (t_start, t_end) = match best {
        Some((a, b)) => (pos.t[a] + settings.trim_s, pos.t[b] - settings.trim_s),
        None => (0.0, 0.0),
    };
    let found_s = (t_end - t_start).max(0.0);
    if found_s < settings.min_duration_s {
        return Err(CalibrationError::NoSteadySegment {
            what: log.name(),
            found_s,
            need_s: settings.min_duration_s,
        });
    }
    let span = pos.t[pos.t.len() - 1] - pos.t[0];
    Ok(Segment { t_start, t_end, excluded_s: span - (t_end - t_start) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::Track;

    /// 30 s at 100 Hz: on the ground until 3 s, climbing to 1 m until 5 s, steady until 25 s, landing.
    fn log_with_takeoff_and_landing() -> DroneLog {
        let n = 3000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let z = |t: f64| {
            if t < 3.0 {
                0.0
            } else if t < 5.0 {
                (t - 3.0) / 2.0
            } else if t < 25.0 {
                1.0
            } else {
                (1.0 - (t - 25.0) / 2.0).max(0.0)
            }
        };
        let positions = Track { t: t.clone(), p: t.iter().map(|&s| [0.1 * s, 0.0, z(s)]).collect() };
        let ts: Vec<f64> = (0..n / 4).map(|i| i as f64 * 0.04).collect();
        let zs = |t: f64| if (2.5..25.0).contains(&t) { 1.0 } else { 0.0 };
        let setpoints = Track { t: ts.clone(), p: ts.iter().map(|&s| [0.1 * s, 0.0, zs(s)]).collect() };
        DroneLog { flight: "f".into(), drone: "d".into(), setpoints, positions }
    }

    #[test]
    fn take_off_and_landing_are_cut() {
        let s = segment_steady(&log_with_takeoff_and_landing(), &SegmentSettings::default()).unwrap();
        // Steady from z ≥ 0.85 at 4.7 s until the landing command at 25 s, minus 0.5 s each end.
        assert!((s.t_start - 5.2).abs() < 0.02, "{s:?}");
        assert!((s.t_end - 24.49).abs() < 0.02, "{s:?}");
        assert!((s.excluded_s - (29.99 - s.duration())).abs() < 1e-9);
    }

    #[test]
    fn a_dropout_splits_the_segment() {
        let mut log = log_with_takeoff_and_landing();
        // Remove 8–9 s of motion capture: the longer piece after it wins.
        let keep: Vec<usize> = (0..log.positions.t.len()).filter(|&i| !(800..900).contains(&i)).collect();
        log.positions.t = keep.iter().map(|&i| log.positions.t[i]).collect();
        log.positions.p = keep.iter().map(|&i| log.positions.p[i]).collect();
        let s = segment_steady(&log, &SegmentSettings::default()).unwrap();
        assert!((s.t_start - 9.5).abs() < 0.02, "{s:?}");
    }

    #[test]
    fn too_short_or_bad_input_is_an_error() {
        let log = log_with_takeoff_and_landing();
        let long = SegmentSettings { min_duration_s: 40.0, ..SegmentSettings::default() };
        assert!(matches!(segment_steady(&log, &long), Err(CalibrationError::NoSteadySegment { .. })));
        let bad = SegmentSettings { trim_s: f64::NAN, ..SegmentSettings::default() };
        assert!(matches!(
            segment_steady(&log, &bad),
            Err(CalibrationError::InvalidSetting { field: "trim_s", .. })
        ));
        let mut ground = log.clone();
        ground.positions.p.iter_mut().for_each(|p| p[2] = 0.0);
        assert!(matches!(
            segment_steady(&ground, &SegmentSettings::default()),
            Err(CalibrationError::NoSteadySegment { found_s, .. }) if found_s == 0.0
        ));
    }
}
