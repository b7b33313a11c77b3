//! The follower model's parameters and their checks, and the errors of invalid drone input: plain
//! data shared by the fleet, the one-drone path and the cascade model (split out of `drone.rs`).

/// Largest setpoint latency, s (see [`DroneParams::MAX_LATENCY_S`]).
const MAX_LATENCY_S: f64 = 2.0;
/// Most integration substeps per control period.
const MAX_SUBSTEPS: usize = 64;

/// The follower model's parameters (plain data).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DroneParams {
    /// Closed-loop natural frequency ω_d, rad/s (> 0). Default 3.22 (pooled SwarmTouch fit).
    pub omega: f64,
    /// Closed-loop damping ratio ζ_d (> 0). Default 0.57 (pooled SwarmTouch fit).
    pub zeta: f64,
    /// Setpoint latency τ, s (≥ 0). Default 0: the pooled SwarmTouch fit sits on the lower bound
    /// (the logged setpoints carry no latency beyond the loop's own lag).
    pub latency: f64,
    /// Speed limit, m/s (> 0, Euclidean norm). Default 1.0 (not constrained by the SwarmTouch
    /// flights, which never need more than 0.62 m/s).
    pub v_max: f64,
    /// Acceleration limit, m/s² (> 0, Euclidean norm). Default 4.0 (not constrained by the
    /// SwarmTouch flights, which never need more than 2.6 m/s²).
    pub a_max: f64,
    /// Standard deviation of the measured-position noise per axis, m (≥ 0). Default 0.
    pub noise_std: f64,
    /// Integration sub-steps per control period (≥ 1). Default 1: the exact transition needs none;
    /// more resolve limit saturation more finely.
    pub substeps: usize,
    /// Setpoint-velocity feed-forward gain k, dimensionless (in [0, 2]). Default 0: SPEC §4's
    /// model exactly. With k > 0 the loop is ẍ = ω_d²(u − x) + 2ζ_d ω_d(k·u̇ − ẋ) (see the module
    /// docs): k = 1 removes the loop's own ramp lag 2ζ_d/ω_d. Absent in old model files (0).
    #[serde(default)]
    pub velocity_feedforward: f64,
}

/// Invalid drone input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DroneError {
    /// A parameter is NaN or infinite.
    #[error("drone parameter {name} is not finite ({value})")]
    NonFinite { name: &'static str, value: f64 },
    /// A parameter is out of its range.
    #[error("drone parameter {name} = {} is out of range ({requirement})", crate::shown::shown(.value))]
    OutOfRange { name: &'static str, value: f64, requirement: &'static str },
    /// The control period must be finite and > 0.
    #[error("control period {dt} s must be finite and > 0")]
    InvalidPeriod { dt: f64 },
    /// A slice has the wrong number of drones.
    #[error("{what} has {got} entries for {drones} drones")]
    SizeMismatch { what: &'static str, got: usize, drones: usize },
    /// An initial position is not finite.
    #[error("initial position of drone {index} is not finite")]
    NonFiniteInitial { index: usize },
}

impl Default for DroneParams {
    fn default() -> Self {
        // Pooled fit of the 12 SwarmTouch drone logs (4 flights × 3 Crazyflies, 462.6 s of steady
        // flight, 26 315 Vicon samples; `swarmgear calibrate drones`): ω 3.2205 rad/s, ζ 0.5696,
        // τ 0 s, RMS 3-D error 0.0387 m (x 0.032, y 0.021, z 0.006; 0.0223 m per axis unexplained)
        // against 0.0630 m for the naive "at the setpoint" (0.0400 m if it is granted its best
        // clock offset, 0.365 s). Noise stays 0 by default so that
        // simulations are deterministic unless asked.
        Self {
            omega: 3.22,
            zeta: 0.57,
            latency: 0.0,
            v_max: 1.0,
            a_max: 4.0,
            noise_std: 0.0,
            substeps: 1,
            velocity_feedforward: 0.0,
        }
    }
}

impl DroneParams {
    /// Check finiteness and ranges.
    /// Largest setpoint latency a follower model may have, s: beyond it the latency buffer (one
    /// slot per control period) stops describing a radio link.
    pub const MAX_LATENCY_S: f64 = MAX_LATENCY_S;

    /// Checks every field's range, physical bounds included (latency ≤ 2 s, 1–64 substeps).
    pub fn validate(&self) -> Result<(), DroneError> {
        let fields = [
            ("omega", self.omega, true),
            ("zeta", self.zeta, true),
            ("latency", self.latency, false),
            ("v_max", self.v_max, true),
            ("a_max", self.a_max, true),
            ("noise_std", self.noise_std, false),
        ];
        check_fields(&fields)?;
        if self.latency > MAX_LATENCY_S {
            return Err(DroneError::OutOfRange {
                name: "latency",
                value: self.latency,
                requirement: "<= 2 s (a radio link that late is a lost link, not a latency)",
            });
        }
        if self.substeps == 0 || self.substeps > MAX_SUBSTEPS {
            return Err(DroneError::OutOfRange {
                name: "substeps",
                value: self.substeps as f64,
                requirement: "in 1..=64",
            });
        }
        let k = self.velocity_feedforward;
        if !k.is_finite() {
            return Err(DroneError::NonFinite { name: "velocity_feedforward", value: k });
        }
        if !(0.0..=2.0).contains(&k) {
            return Err(DroneError::OutOfRange {
                name: "velocity_feedforward",
                value: k,
                requirement: "in [0, 2]",
            });
        }
        Ok(())
    }
}

/// Each `(name, value, strictly positive)` field finite and > 0 (strict) or ≥ 0: the one range
/// check of every follower model's parameters.
pub(crate) fn check_fields(fields: &[(&'static str, f64, bool)]) -> Result<(), DroneError> {
    for &(name, value, strict) in fields {
        if !value.is_finite() {
            return Err(DroneError::NonFinite { name, value });
        }
        if (strict && value <= 0.0) || value < 0.0 {
            let requirement = if strict { "> 0" } else { ">= 0" };
            return Err(DroneError::OutOfRange { name, value, requirement });
        }
    }
    Ok(())
}
