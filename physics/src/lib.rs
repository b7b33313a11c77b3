//! A second fidelity of the walking leader: the body and its four 3-DoF legs as an articulated
//! rigid-body system in rapier3d, with Coulomb friction at the feet and every joint driven the way a
//! Dynamixel in position mode drives it; fed by the same 12-servo joint schedule as
//! `swarmgear_model::walker` and reporting the same `WalkMetrics`, plus contacts and tip-over.
//!
//! # Model
//!
//! * **Bodies** ([`world`]): the body box (mass `RobotGeometry::body_mass_kg`), per leg three links
//!   on revolute joints in reduced coordinates (rapier multibody, free-floating root): shoulder
//!   (yaw α), upper arm and forearm (pitch β, γ), each a capsule of the `LegGeometry` mass, its
//!   centre at mid-length as in `leg`'s static model; a rubber ball pad at the forearm tip.
//! * **Contact**: pads and belly against a fixed floor; Coulomb friction and restitution of
//!   [`PhysicsParams`] (rapier's soft-contact solver).
//! * **Servos** ([`params::JointDrive`]): the firmware's profile generator moves each setpoint
//!   towards the commanded goal at the schedule's profile velocity; the position loop applies
//!   τ = clamp(K·e − D·q̇, ±τ_stall), K = τ_stall × the control table's default P gain, D = τ_stall /
//!   no-load speed (the DC motor's torque–speed line), plus the reflected rotor inertia. This is
//!   rapier's force-based implicit joint motor, so it is stable at stiff gains.
//! * **Determinism**: fixed time step, rapier single-threaded (no `parallel` feature) with
//!   `enhanced-determinism`; no randomness (servo noise and backlash of the kinematic tracking model
//!   are not used: compliance, lag and slip come from the dynamics).
//!
//! # Why a crate beside `model`
//!
//! rapier3d brings parry3d, its own nalgebra 0.35 and glam (f32): about 5 min of extra build here.
//! Keeping it out of `model` keeps model's build and its no-IO invariants untouched; the boundary
//! converts f64 nalgebra 0.34 values to f32 glam values in [`world`] only.
//!
//! ## References
//!
//! * ROBOTIS e-manual, MX-28/64/106 (2.0) control tables (Position P Gain 800, PWM limit 885,
//!   Profile Velocity) and AX-12A (compliance slope).
//! * Engineering ToolBox, "Friction and Friction Coefficients" (rubber on dry concrete 0.6–0.85).
//! * R. Featherstone, *Rigid Body Dynamics Algorithms* (reduced-coordinate multibodies).

pub mod params;
mod sim;
mod solver;
pub mod stand;
mod tree;
pub mod walk;
mod world;

pub use params::{JointDrive, PhysicsParams};
pub use sim::Reading;
pub use stand::{StandSample, simulate_stand};
pub use walk::{
    ContactSummary, PhysicsWalkMetrics, PhysicsWalkResult, simulate_schedule_metrics, simulate_walk,
    simulate_walk_metrics,
};

use swarmgear_model::gait::GaitError;
use swarmgear_model::leg::LegError;
use swarmgear_model::servo::ServoError;
use swarmgear_model::walker::WalkError;

/// Why a physics walk could not be simulated or did not finish.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhysicsError {
    /// A physics parameter is out of range.
    #[error("invalid physics setting {field} = {value}")]
    Config { field: &'static str, value: f64 },
    /// The walker configuration is invalid.
    #[error(transparent)]
    Walk(#[from] WalkError),
    /// The gait is invalid.
    #[error(transparent)]
    Gait(#[from] GaitError),
    /// The geometry is invalid.
    #[error(transparent)]
    Leg(#[from] LegError),
    /// A goal cannot be sent to a servo.
    #[error(transparent)]
    Servo(#[from] ServoError),
    /// The robot fell: tilted past the limit, sat on its belly, or sank under its weight.
    #[error("the robot tips over at t = {t_s:.3} s (tilt {tilt_rad:.3} rad, body height {height_m:.3} m)")]
    TipsOver { t_s: f64, tilt_rad: f64, height_m: f64 },
}
