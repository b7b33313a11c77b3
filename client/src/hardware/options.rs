//! Settings of one hardware run: transports, rates, safety thresholds, abort behaviour,
//! dry-run and telemetry. Plain data with documented units and defaults, checked by `validate`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use swarmgear_model::drone::DroneParams;
use swarmgear_model::servo::TrackingSettings;
use swarmgear_optimizer::schedule::{DroneLimits, ServoLimits};

use super::HardwareError;
use super::protocol2 as p2;

/// Where commands go.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Backend {
    /// Real devices.
    Hardware {
        /// Serial device of the Dynamixel bus (e.g. `/dev/ttyUSB0`); needed with a servo schedule.
        serial_port: Option<PathBuf>,
        /// Bus baud rate, bit/s (default 1 000 000).
        baud_rate: u32,
        /// Local UDP address the MAVLink socket binds (default `0.0.0.0:14550`).
        mavlink_bind: SocketAddr,
        /// Where MAVLink messages are sent (default `127.0.0.1:14580`, a PX4 SITL/router port).
        mavlink_remote: SocketAddr,
    },
    /// The model crate's servo tracker and follower drone, for rehearsal (see [`super::sim`]).
    Simulation,
}

/// What the servos do on a safe stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum ServoAbortAction {
    /// Goal = last measured position, torque stays on (default: a standing robot keeps standing).
    #[default]
    Hold,
    /// Torque off on every servo.
    TorqueOff,
}

/// Telemetry file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum TelemetryFormat {
    /// One JSON object per line (default).
    #[default]
    JsonLines,
    Csv,
}

/// Options of [`super::execute`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecuteOptions {
    /// Transport (default: hardware with the defaults listed on [`Backend::Hardware`]).
    pub backend: Backend,
    /// Limits passed to `ServoSchedule::verify` (default `ServoLimits::default()`).
    pub servo_limits: ServoLimits,
    /// Limits passed to `DroneSchedule::verify` (default `DroneLimits::default()`).
    pub drone_limits: DroneLimits,
    /// How long a servo may take to answer, ms (default 50).
    pub servo_timeout_ms: u64,
    /// Rate of the Sync Read of position, load, voltage and temperature, Hz (default 10; at most
    /// the command rate).
    pub servo_read_rate_hz: f64,
    /// Temperature at which a servo triggers the safe stop, °C (default 70).
    pub max_temperature_c: f64,
    /// What the servos do on a safe stop (default [`ServoAbortAction::Hold`]).
    pub abort_action: ServoAbortAction,
    /// MAVLink system id of this client (default 255, a ground station).
    pub gcs_system_id: u8,
    /// MAVLink component id of this client (default 190, MAV_COMP_ID_MISSIONPLANNER).
    pub gcs_component_id: u8,
    /// SET_POSITION_TARGET_LOCAL_NED rate, Hz (default 30; at least 20).
    pub setpoint_rate_hz: f64,
    /// Our HEARTBEAT rate, Hz (default 1).
    pub heartbeat_rate_hz: f64,
    /// Time setpoints are streamed (holding the first one) before the schedule starts, s
    /// (default 1.5; at least 1, as offboard control requires).
    pub prestream_s: f64,
    /// A drone whose last heartbeat is older than this triggers the safe stop, s (default 3).
    pub link_timeout_s: f64,
    /// How long to wait at start-up for the first heartbeat of every drone, s (default 5).
    pub link_wait_s: f64,
    /// Dynamixel Bus Watchdog window, ms, armed at start-up so the servos stop by themselves if
    /// the client dies (rounded up to the register's 20 ms unit; 0 disables; default 100; at
    /// most 2540, and at least the command period plus `servo_timeout_ms`).
    pub servo_watchdog_ms: u64,
    /// Land commands sent to a drone until it acknowledges (COMMAND_ACK), in all (default 5;
    /// 1..=50).
    pub land_attempts: u32,
    /// Wait for a land acknowledgement before re-sending, s (default 0.25; 0.01..=5).
    pub land_retry_s: f64,
    /// The follower model of a simulated rehearsal (default `DroneParams::default()`, the pooled
    /// SwarmTouch fit; the CLI reads a calibrated drone model file into it).
    pub sim_drone: DroneParams,
    /// The servo tracking model of a simulated rehearsal (default `TrackingSettings::default()`).
    pub sim_servo_tracking: TrackingSettings,
    /// Print what would be sent instead of opening any port (default false).
    pub dry_run: bool,
    /// Telemetry file, commanded vs measured (default none).
    pub telemetry: Option<PathBuf>,
    /// Telemetry format (default JSON lines).
    pub telemetry_format: TelemetryFormat,
}

impl Default for ExecuteOptions {
    fn default() -> Self {
        Self {
            backend: Backend::Hardware {
                serial_port: None,
                baud_rate: 1_000_000,
                mavlink_bind: SocketAddr::from(([0, 0, 0, 0], 14550)),
                mavlink_remote: SocketAddr::from(([127, 0, 0, 1], 14580)),
            },
            servo_limits: ServoLimits::default(),
            drone_limits: DroneLimits::default(),
            servo_timeout_ms: 50,
            servo_read_rate_hz: 10.0,
            max_temperature_c: 70.0,
            abort_action: ServoAbortAction::Hold,
            gcs_system_id: 255,
            gcs_component_id: 190,
            setpoint_rate_hz: 30.0,
            heartbeat_rate_hz: 1.0,
            prestream_s: 1.5,
            link_timeout_s: 3.0,
            link_wait_s: 5.0,
            servo_watchdog_ms: 100,
            land_attempts: 5,
            land_retry_s: 0.25,
            sim_drone: DroneParams::default(),
            sim_servo_tracking: TrackingSettings::default(),
            dry_run: false,
            telemetry: None,
            telemetry_format: TelemetryFormat::JsonLines,
        }
    }
}

impl ExecuteOptions {
    /// Check every field; the first bad one is named.
    pub fn validate(&self) -> Result<(), HardwareError> {
        let bad = |field: &'static str, reason: String| Err(HardwareError::InvalidOption { field, reason });
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if let Backend::Hardware { baud_rate: 0, .. } = &self.backend {
            return bad("baud_rate", "must be positive".into());
        }
        if self.servo_timeout_ms == 0 || self.servo_timeout_ms > 10_000 {
            return bad("servo_timeout_ms", format!("{} ms is outside 1..=10000", self.servo_timeout_ms));
        }
        if !positive(self.servo_read_rate_hz) {
            return bad("servo_read_rate_hz", format!("{} Hz is not positive", self.servo_read_rate_hz));
        }
        if !(self.max_temperature_c.is_finite() && (20.0..=100.0).contains(&self.max_temperature_c)) {
            return bad("max_temperature_c", format!("{} °C is outside 20..=100", self.max_temperature_c));
        }
        if !(self.setpoint_rate_hz.is_finite()
            && self.setpoint_rate_hz >= 20.0
            && self.setpoint_rate_hz <= 1000.0)
        {
            return bad(
                "setpoint_rate_hz",
                format!("{} Hz is outside 20..=1000 (offboard needs ≥ 20 Hz)", self.setpoint_rate_hz),
            );
        }
        if !(positive(self.heartbeat_rate_hz) && self.heartbeat_rate_hz <= 100.0) {
            return bad("heartbeat_rate_hz", format!("{} Hz is outside (0, 100]", self.heartbeat_rate_hz));
        }
        if !(self.prestream_s.is_finite() && self.prestream_s >= 1.0) {
            return bad(
                "prestream_s",
                format!("{} s is below the 1 s offboard requirement", self.prestream_s),
            );
        }
        if !positive(self.link_timeout_s) {
            return bad("link_timeout_s", format!("{} s is not positive", self.link_timeout_s));
        }
        if !positive(self.link_wait_s) {
            return bad("link_wait_s", format!("{} s is not positive", self.link_wait_s));
        }
        if self.servo_watchdog_ms > 127 * p2::WATCHDOG_UNIT_MS {
            return bad(
                "servo_watchdog_ms",
                format!("{} ms is above the register's 127 × 20 ms", self.servo_watchdog_ms),
            );
        }
        if let Err(e) = self.sim_drone.validate() {
            return bad("sim_drone", e.to_string());
        }
        if let Err(e) = self.sim_servo_tracking.validate() {
            return bad("sim_servo_tracking", e.to_string());
        }
        if !(1..=50).contains(&self.land_attempts) {
            return bad("land_attempts", format!("{} is outside 1..=50", self.land_attempts));
        }
        if !(self.land_retry_s.is_finite() && (0.01..=5.0).contains(&self.land_retry_s)) {
            return bad("land_retry_s", format!("{} s is outside 0.01..=5", self.land_retry_s));
        }
        Ok(())
    }

    /// The Bus Watchdog register value: the window in 20 ms units, rounded up (0: off).
    pub fn watchdog_units(&self) -> u8 {
        u8::try_from(self.servo_watchdog_ms.div_ceil(p2::WATCHDOG_UNIT_MS)).unwrap_or(127).min(127)
    }

    /// The window the servos are armed with, ms (a multiple of 20).
    pub fn watchdog_window_ms(&self) -> u64 {
        u64::from(self.watchdog_units()) * p2::WATCHDOG_UNIT_MS
    }

    /// The per-reply servo timeout.
    pub fn servo_timeout(&self) -> Duration {
        Duration::from_millis(self.servo_timeout_ms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_fields_are_named() {
        assert!(ExecuteOptions::default().validate().is_ok());
        let o = ExecuteOptions { setpoint_rate_hz: 10.0, ..Default::default() };
        assert!(matches!(o.validate(), Err(HardwareError::InvalidOption { field: "setpoint_rate_hz", .. })));
        let o = ExecuteOptions { prestream_s: 0.5, ..Default::default() };
        assert!(matches!(o.validate(), Err(HardwareError::InvalidOption { field: "prestream_s", .. })));
        let o = ExecuteOptions { max_temperature_c: f64::NAN, ..Default::default() };
        assert!(matches!(o.validate(), Err(HardwareError::InvalidOption { field: "max_temperature_c", .. })));
    }
}
