//! Dynamixel servo data (MX-106, MX-64, MX-28, AX-12), radian ↔ tick conversion, the per-joint servo
//! assignment, and a servo tracking model: rate limit, tick quantisation, deadband, backlash and
//! seeded, time-correlated tracking noise, stepped at the command period.
//!
//! # Tracking model
//!
//! Each command period T the servo receives a goal g (rad). The goal is rounded to the servo's
//! tick grid (the register holds integers). If the motor is more than the deadband away from the
//! quantised goal it moves towards it by at most `rate_limit · T` (the profile velocity); the joint
//! output follows the motor through a play of width `backlash` (the classic play/backlash operator:
//! the output only moves once the motor has crossed the gap). The realised joint angle is the output
//! plus a first-order Gauss–Markov noise n with stationary standard deviation σ and correlation time
//! τ: n ← a·n + σ·sqrt(1 − a²)·w, a = exp(−T/τ), w ~ N(0, 1). The noise stands for what the
//! position loop does not hold (load-dependent compliance, encoder and gear errors); it is
//! correlated because those errors drift slowly compared to the command period.
//!
//! ## References
//!
//! * ROBOTIS e-manual: MX-106(2.0), MX-64(2.0), MX-28(2.0) and AX-12A control tables and
//!   specifications (stall torque and no-load speed at 12 V, position range, model numbers).
//! * M. A. Krasnosel'skii, A. V. Pokrovskii, *Systems with Hysteresis* (1989): the play operator.
//! * A. Gelb (ed.), *Applied Optimal Estimation* (1974), §3.8: first-order Gauss–Markov processes.

use std::f64::consts::PI;

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::leg::Joint;

/// The servo models the leader uses or could use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ServoModel {
    /// Dynamixel MX-106 with Protocol 2.0 firmware.
    Mx106,
    /// Dynamixel MX-64 with Protocol 2.0 firmware.
    Mx64,
    /// Dynamixel MX-28 with Protocol 2.0 firmware.
    Mx28,
    /// Dynamixel AX-12A (Protocol 1.0).
    Ax12,
}

/// Data sheet of one servo model (12 V).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ServoSpec {
    /// Which model.
    pub model: ServoModel,
    /// Stall torque, N·m.
    pub stall_torque_nm: f64,
    /// No-load speed, rad/s.
    pub no_load_speed_rad_s: f64,
    /// Ticks per `range_rad` (4096 per revolution for MX, 1024 per 300° for AX-12).
    pub ticks_per_range: u32,
    /// The angle spanned by `ticks_per_range` ticks, rad.
    pub range_rad: f64,
    /// Tick that corresponds to the joint's 0 rad (2048 for MX, 512 for AX-12).
    pub zero_tick: i32,
    /// Lowest valid goal position register value.
    pub min_tick: i32,
    /// Highest valid goal position register value.
    pub max_tick: i32,
    /// Model number answered to a ping (MX-106(2.0) 321, MX-64(2.0) 311, MX-28(2.0) 30, AX-12A 12).
    pub model_number: u16,
    /// Deadband of the position loop in ticks: within it the servo does not move. MX (PID position
    /// control) 0; AX-12 1 (its default compliance margin).
    pub deadband_ticks: u32,
}

/// Which servo drives each joint of a leg (all four legs alike).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointServos {
    /// Shoulder yaw α. Default MX-28.
    pub alpha: ServoSpec,
    /// Upper-arm pitch β (largest static load). Default MX-106.
    pub beta: ServoSpec,
    /// Forearm pitch γ. Default MX-64.
    pub gamma: ServoSpec,
}

/// Imperfections of the servo tracking model (plain data; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingSettings {
    /// Quantise goals to the servo's tick grid. Default true.
    pub quantise: bool,
    /// Apply the servo's deadband (`ServoSpec::deadband_ticks`). Default true.
    pub deadband: bool,
    /// Width of the gear play between motor and joint output, rad. Default 0.0052 (0.3°, the order
    /// ROBOTIS gives for MX gear trains).
    pub backlash_rad: f64,
    /// Stationary standard deviation of the tracking noise, rad. Default 0.0035 (0.2°, about two MX
    /// ticks). 0 disables the noise.
    pub noise_std_rad: f64,
    /// Correlation time of the tracking noise, s. Default 0.5. 0 gives white noise.
    pub noise_correlation_s: f64,
}

/// The state of one servo under the tracking model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoTracker {
    spec: ServoSpec,
    settings: TrackingSettings,
    rate_limit_rad_s: f64,
    motor_rad: f64,
    output_rad: f64,
    noise_rad: f64,
    /// (dt, exp(−dt/τ)) of the last step: the period rarely changes, the exponential is costly.
    noise_decay: (f64, f64),
}

/// Why a servo conversion or tracking step failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServoError {
    /// An input was NaN or infinite.
    #[error("{what} is not finite: {value}")]
    NonFinite { what: &'static str, value: f64 },
    /// An angle maps outside the servo's position register range.
    #[error("{angle_rad:.4} rad is tick {tick}, outside the {model:?} range {min_tick}–{max_tick}")]
    OutOfRange { model: ServoModel, angle_rad: f64, tick: i64, min_tick: i32, max_tick: i32 },
    /// A requested speed exceeds the servo's no-load speed.
    #[error("speed {requested_rad_s:.4} rad/s exceeds the {model:?} no-load speed {max_rad_s:.4} rad/s")]
    TooFast { model: ServoModel, requested_rad_s: f64, max_rad_s: f64 },
    /// A setting is out of range.
    #[error("invalid servo setting {field} = {} ({reason})", crate::shown::shown(.value))]
    InvalidSetting { field: &'static str, value: f64, reason: &'static str },
}

const RPM: f64 = 2.0 * PI / 60.0;

impl ServoModel {
    /// Display name, as on the data sheet: `"MX-106"`, `"MX-64"`, `"MX-28"`, `"AX-12"`.
    pub fn name(self) -> &'static str {
        match self {
            ServoModel::Mx106 => "MX-106",
            ServoModel::Mx64 => "MX-64",
            ServoModel::Mx28 => "MX-28",
            ServoModel::Ax12 => "AX-12",
        }
    }

    /// The data sheet of this model.
    pub fn spec(self) -> ServoSpec {
        ServoSpec::of(self)
    }
}

impl ServoSpec {
    /// The data sheet of `model` (SPEC §1 and the ROBOTIS e-manual).
    pub fn of(model: ServoModel) -> Self {
        let mx = |model, stall_torque_nm, rpm: f64, model_number| ServoSpec {
            model,
            stall_torque_nm,
            no_load_speed_rad_s: rpm * RPM,
            ticks_per_range: 4096,
            range_rad: 2.0 * PI,
            zero_tick: 2048,
            min_tick: 0,
            max_tick: 4095,
            model_number,
            deadband_ticks: 0,
        };
        match model {
            ServoModel::Mx106 => mx(model, 8.4, 45.0, 321),
            ServoModel::Mx64 => mx(model, 6.0, 63.0, 311),
            ServoModel::Mx28 => mx(model, 2.5, 55.0, 30),
            ServoModel::Ax12 => ServoSpec {
                model,
                stall_torque_nm: 1.5,
                no_load_speed_rad_s: 59.0 * RPM,
                ticks_per_range: 1024,
                range_rad: 300f64.to_radians(),
                zero_tick: 512,
                min_tick: 0,
                max_tick: 1023,
                model_number: 12,
                deadband_ticks: 1,
            },
        }
    }

    /// MX-106(2.0).
    pub fn mx106() -> Self {
        Self::of(ServoModel::Mx106)
    }

    /// MX-64(2.0).
    pub fn mx64() -> Self {
        Self::of(ServoModel::Mx64)
    }

    /// MX-28(2.0).
    pub fn mx28() -> Self {
        Self::of(ServoModel::Mx28)
    }

    /// AX-12A.
    pub fn ax12() -> Self {
        Self::of(ServoModel::Ax12)
    }

    /// One tick, rad (0.088° for MX, 0.293° for AX-12).
    pub fn resolution_rad(&self) -> f64 {
        self.range_rad / f64::from(self.ticks_per_range)
    }

    /// Lowest commandable joint angle, rad.
    pub fn min_rad(&self) -> f64 {
        self.ticks_to_rad(self.min_tick)
    }

    /// Highest commandable joint angle, rad.
    pub fn max_rad(&self) -> f64 {
        self.ticks_to_rad(self.max_tick)
    }

    /// The goal position register value for a joint angle (nearest tick).
    pub fn rad_to_ticks(&self, angle_rad: f64) -> Result<i32, ServoError> {
        if !angle_rad.is_finite() {
            return Err(ServoError::NonFinite { what: "servo angle", value: angle_rad });
        }
        let tick = (angle_rad / self.resolution_rad()).round() + f64::from(self.zero_tick);
        // Saturating cast: anything this far out is out of range anyway.
        let tick = tick.clamp(i64::MIN as f64, i64::MAX as f64) as i64;
        if tick < i64::from(self.min_tick) || tick > i64::from(self.max_tick) {
            return Err(ServoError::OutOfRange {
                model: self.model,
                angle_rad,
                tick,
                min_tick: self.min_tick,
                max_tick: self.max_tick,
            });
        }
        // In range of an i32 register by the check above.
        Ok(i32::try_from(tick).unwrap_or(self.max_tick))
    }

    /// The joint angle of a position register value, rad.
    pub fn ticks_to_rad(&self, tick: i32) -> f64 {
        f64::from(tick - self.zero_tick) * self.resolution_rad()
    }

    /// The angle the servo actually targets for a goal: rounded to the tick grid.
    pub fn quantise(&self, angle_rad: f64) -> Result<f64, ServoError> {
        Ok(self.ticks_to_rad(self.rad_to_ticks(angle_rad)?))
    }

    /// `Ok` if `speed_rad_s` is finite, > 0 and at most the no-load speed.
    pub fn check_speed(&self, speed_rad_s: f64) -> Result<(), ServoError> {
        if !speed_rad_s.is_finite() {
            return Err(ServoError::NonFinite { what: "servo speed", value: speed_rad_s });
        }
        if speed_rad_s <= 0.0 {
            return Err(ServoError::InvalidSetting {
                field: "servo speed",
                value: speed_rad_s,
                reason: "must be > 0",
            });
        }
        if speed_rad_s > self.no_load_speed_rad_s {
            return Err(ServoError::TooFast {
                model: self.model,
                requested_rad_s: speed_rad_s,
                max_rad_s: self.no_load_speed_rad_s,
            });
        }
        Ok(())
    }
}

impl Default for JointServos {
    fn default() -> Self {
        Self { alpha: ServoSpec::mx28(), beta: ServoSpec::mx106(), gamma: ServoSpec::mx64() }
    }
}

impl JointServos {
    /// The servo of one joint.
    pub fn get(&self, joint: Joint) -> &ServoSpec {
        match joint {
            Joint::Alpha => &self.alpha,
            Joint::Beta => &self.beta,
            Joint::Gamma => &self.gamma,
        }
    }

    /// The slowest no-load speed of the three, rad/s: the fastest speed every joint can follow.
    pub fn min_no_load_speed_rad_s(&self) -> f64 {
        self.alpha.no_load_speed_rad_s.min(self.beta.no_load_speed_rad_s).min(self.gamma.no_load_speed_rad_s)
    }
}

impl Default for TrackingSettings {
    fn default() -> Self {
        Self {
            quantise: true,
            deadband: true,
            backlash_rad: 0.3f64.to_radians(),
            noise_std_rad: 0.2f64.to_radians(),
            noise_correlation_s: 0.5,
        }
    }
}

impl TrackingSettings {
    /// An ideal servo: no quantisation, deadband, backlash or noise (rate limit only).
    pub fn ideal() -> Self {
        Self {
            quantise: false,
            deadband: false,
            backlash_rad: 0.0,
            noise_std_rad: 0.0,
            noise_correlation_s: 0.0,
        }
    }

    /// Check every field is finite and ≥ 0.
    pub fn validate(&self) -> Result<(), ServoError> {
        for (field, value) in [
            ("backlash_rad", self.backlash_rad),
            ("noise_std_rad", self.noise_std_rad),
            ("noise_correlation_s", self.noise_correlation_s),
        ] {
            if !value.is_finite() || value < 0.0 {
                return Err(ServoError::InvalidSetting { field, value, reason: "must be finite and ≥ 0" });
            }
        }
        Ok(())
    }
}

impl ServoTracker {
    /// A servo at rest at `initial_rad` (motor and output aligned, no noise yet), moving at most at
    /// `rate_limit_rad_s` (the profile velocity; at most the no-load speed).
    pub fn new(
        spec: ServoSpec,
        settings: TrackingSettings,
        initial_rad: f64,
        rate_limit_rad_s: f64,
    ) -> Result<Self, ServoError> {
        settings.validate()?;
        spec.check_speed(rate_limit_rad_s)?;
        let start = if settings.quantise { spec.quantise(initial_rad)? } else { initial_rad };
        if !start.is_finite() {
            return Err(ServoError::NonFinite { what: "initial servo angle", value: initial_rad });
        }
        Ok(Self {
            spec,
            settings,
            rate_limit_rad_s,
            motor_rad: start,
            output_rad: start,
            noise_rad: 0.0,
            noise_decay: (f64::NAN, 0.0),
        })
    }

    /// Apply goal `goal_rad` for one command period `dt` (s) and return the realised joint angle at
    /// the end of the period, rad.
    pub fn step<R: Rng + ?Sized>(&mut self, goal_rad: f64, dt: f64, rng: &mut R) -> Result<f64, ServoError> {
        if !dt.is_finite() || dt <= 0.0 {
            return Err(ServoError::InvalidSetting {
                field: "dt",
                value: dt,
                reason: "must be finite and > 0",
            });
        }
        let target = if self.settings.quantise {
            self.spec.quantise(goal_rad)?
        } else if goal_rad.is_finite() {
            goal_rad
        } else {
            return Err(ServoError::NonFinite { what: "servo goal", value: goal_rad });
        };
        let error = target - self.motor_rad;
        let deadband = if self.settings.deadband {
            f64::from(self.spec.deadband_ticks) * self.spec.resolution_rad()
        } else {
            0.0
        };
        if error.abs() > deadband {
            let max_move = self.rate_limit_rad_s * dt;
            self.motor_rad += error.clamp(-max_move, max_move);
        }
        let half_gap = 0.5 * self.settings.backlash_rad;
        self.output_rad = self.output_rad.clamp(self.motor_rad - half_gap, self.motor_rad + half_gap);
        if self.settings.noise_std_rad > 0.0 {
            if self.noise_decay.0 != dt {
                let a = if self.settings.noise_correlation_s > 0.0 {
                    (-dt / self.settings.noise_correlation_s).exp()
                } else {
                    0.0
                };
                self.noise_decay = (dt, a);
            }
            let a = self.noise_decay.1;
            let w: f64 = rng.sample(StandardNormal);
            self.noise_rad = a * self.noise_rad + self.settings.noise_std_rad * (1.0 - a * a).sqrt() * w;
        }
        Ok(self.output_rad + self.noise_rad)
    }

    /// Realised joint angle now (output plus noise), rad.
    pub fn position_rad(&self) -> f64 {
        self.output_rad + self.noise_rad
    }

    /// Motor-side angle (before the gear play), rad.
    pub fn motor_rad(&self) -> f64 {
        self.motor_rad
    }

    /// The servo's data sheet.
    pub fn spec(&self) -> &ServoSpec {
        &self.spec
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn data_sheet_values() {
        let s = ServoSpec::mx106();
        assert_eq!((s.stall_torque_nm, s.model_number), (8.4, 321));
        assert!((s.no_load_speed_rad_s - 4.712_388_98).abs() < 1e-6);
        assert_eq!(ServoSpec::mx64().model_number, 311);
        assert_eq!(ServoSpec::mx28().model_number, 30);
        assert_eq!(ServoSpec::ax12().model_number, 12);
        assert!((ServoSpec::mx28().resolution_rad().to_degrees() - 0.087_890_625).abs() < 1e-12);
        assert!((ServoSpec::ax12().resolution_rad().to_degrees() - 300.0 / 1024.0).abs() < 1e-12);
        let d = JointServos::default();
        assert_eq!(
            (d.alpha.model, d.beta.model, d.gamma.model),
            (ServoModel::Mx28, ServoModel::Mx106, ServoModel::Mx64)
        );
    }

    #[test]
    fn rad_tick_conversion() {
        let mx = ServoSpec::mx106();
        assert_eq!(mx.rad_to_ticks(0.0).unwrap(), 2048);
        assert_eq!(mx.rad_to_ticks(PI / 2.0).unwrap(), 3072);
        assert_eq!(mx.rad_to_ticks(-PI / 2.0).unwrap(), 1024);
        assert!((mx.ticks_to_rad(3072) - PI / 2.0).abs() < 1e-12);
        let ax = ServoSpec::ax12();
        assert_eq!(ax.rad_to_ticks(0.0).unwrap(), 512);
        assert_eq!(ax.rad_to_ticks(ax.max_rad()).unwrap(), 1023);
        assert!((ax.max_rad().to_degrees() - 511.0 * 300.0 / 1024.0).abs() < 1e-9);
        assert!(matches!(
            ax.rad_to_ticks(150f64.to_radians()),
            Err(ServoError::OutOfRange { tick: 1024, .. })
        ));
        assert!(matches!(mx.rad_to_ticks(4.0), Err(ServoError::OutOfRange { tick, .. }) if tick > 4095));
        assert!(matches!(mx.rad_to_ticks(f64::NAN), Err(ServoError::NonFinite { .. })));
        // Round trip within half a tick.
        for x in [-2.5, -0.3, 0.001, 1.7] {
            let q = mx.quantise(x).unwrap();
            assert!((q - x).abs() <= 0.5 * mx.resolution_rad() + 1e-15);
        }
    }

    #[test]
    fn speed_check() {
        let mx = ServoSpec::mx106();
        assert!(mx.check_speed(45f64.to_radians()).is_ok());
        assert!(matches!(mx.check_speed(5.0), Err(ServoError::TooFast { .. })));
        assert!(matches!(mx.check_speed(0.0), Err(ServoError::InvalidSetting { .. })));
        assert!(matches!(mx.check_speed(f64::NAN), Err(ServoError::NonFinite { .. })));
    }

    #[test]
    fn rate_limit_bounds_each_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let speed = 45f64.to_radians();
        let mut s = ServoTracker::new(ServoSpec::mx106(), TrackingSettings::ideal(), 0.0, speed).unwrap();
        let dt = 0.025;
        let mut prev = 0.0;
        for _ in 0..10 {
            let q = s.step(1.0, dt, &mut rng).unwrap();
            assert!((q - prev - speed * dt).abs() < 1e-12, "moves exactly at the rate limit");
            prev = q;
        }
        // A small goal is reached within one period.
        let q = s.step(prev + 0.001, dt, &mut rng).unwrap();
        assert!((q - (prev + 0.001)).abs() < 1e-12);
    }

    #[test]
    fn quantisation_and_deadband() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let settings = TrackingSettings { quantise: true, deadband: true, ..TrackingSettings::ideal() };
        let mx = ServoSpec::mx64();
        let mut s = ServoTracker::new(mx, settings, 0.0, 5.0).unwrap();
        let q = s.step(0.0101, 1.0, &mut rng).unwrap();
        let ticks = q / mx.resolution_rad();
        assert!((ticks - ticks.round()).abs() < 1e-9, "realised angle lies on the tick grid");
        assert!((q - 0.0101).abs() <= 0.5 * mx.resolution_rad());
        // AX-12: a one-tick goal change is inside the deadband and does not move the servo.
        let ax = ServoSpec::ax12();
        let mut s = ServoTracker::new(ax, settings, 0.0, 5.0).unwrap();
        assert_eq!(s.step(ax.resolution_rad(), 1.0, &mut rng).unwrap(), 0.0);
        assert!(
            (s.step(2.0 * ax.resolution_rad(), 1.0, &mut rng).unwrap() - 2.0 * ax.resolution_rad()).abs()
                < 1e-12
        );
    }

    #[test]
    fn backlash_delays_reversals() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let gap = 0.01;
        let settings = TrackingSettings { backlash_rad: gap, ..TrackingSettings::ideal() };
        let mut s = ServoTracker::new(ServoSpec::mx106(), settings, 0.0, 4.0).unwrap();
        // Moving up: the output trails the motor by half the gap.
        let q = s.step(0.1, 1.0, &mut rng).unwrap();
        assert!((q - (0.1 - gap / 2.0)).abs() < 1e-12);
        // Reversing by less than the gap leaves the output where it was.
        let q2 = s.step(0.1 - 0.8 * gap, 1.0, &mut rng).unwrap();
        assert!((q2 - q).abs() < 1e-12);
        let q3 = s.step(0.0, 1.0, &mut rng).unwrap();
        assert!((q3 - gap / 2.0).abs() < 1e-12);
    }

    #[test]
    fn noise_is_seeded_and_has_the_requested_spread() {
        let settings =
            TrackingSettings { noise_std_rad: 0.01, noise_correlation_s: 0.1, ..TrackingSettings::ideal() };
        let run = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut s = ServoTracker::new(ServoSpec::mx106(), settings, 0.0, 1.0).unwrap();
            (0..20_000).map(|_| s.step(0.0, 0.025, &mut rng).unwrap()).collect::<Vec<_>>()
        };
        let a = run(7);
        assert_eq!(a, run(7));
        assert_ne!(a, run(8));
        let var = a.iter().map(|x| x * x).sum::<f64>() / a.len() as f64;
        assert!((var.sqrt() - 0.01).abs() < 0.0015, "std {}", var.sqrt());
        // Correlated: consecutive samples are close to a = exp(−0.25) ≈ 0.78 correlated.
        let lag1 = a.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / (a.len() - 1) as f64 / var;
        assert!((lag1 - (-0.25f64).exp()).abs() < 0.05, "lag-1 correlation {lag1}");
    }

    #[test]
    fn bad_settings_are_rejected() {
        let bad = TrackingSettings { backlash_rad: -0.1, ..TrackingSettings::default() };
        assert!(matches!(bad.validate(), Err(ServoError::InvalidSetting { field: "backlash_rad", .. })));
        assert!(ServoTracker::new(ServoSpec::mx28(), TrackingSettings::default(), 0.0, 10.0).is_err());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut s = ServoTracker::new(ServoSpec::mx28(), TrackingSettings::default(), 0.0, 1.0).unwrap();
        assert!(s.step(f64::NAN, 0.025, &mut rng).is_err());
        assert!(s.step(0.0, 0.0, &mut rng).is_err());
    }
}
