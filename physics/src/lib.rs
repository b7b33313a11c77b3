//! A second fidelity of the walking leader: the body and its four 3-DoF legs as an articulated
//! rigid-body system, with Coulomb friction at the feet and every joint driven the way a Dynamixel
//! in position mode drives it; fed by the same 12-servo joint schedule as
//! `swarmgear_model::walker` and reporting the same `WalkMetrics`, plus contacts and tip-over.
//!
//! # Model
//!
//! * **Bodies** (`tree`): the body box (mass `RobotGeometry::body_mass_kg`) floating free, per leg
//!   three links on revolute joints in reduced coordinates (18 degrees of freedom, so the joints
//!   cannot drift apart): shoulder (yaw α), upper arm and forearm (pitch β, γ), each a solid
//!   cylinder of the `LegGeometry` mass, its centre at mid-length as in `leg`'s static model; a
//!   rubber ball pad at the forearm tip.
//! * **Contact** (`solver`): the pads' lowest points and the belly's corners against a flat
//!   floor; Coulomb friction (an isotropic cone) and restitution of [`PhysicsParams`].
//! * **Servos** ([`params::JointDrive`]): the firmware's profile generator moves each setpoint
//!   towards the commanded goal at the schedule's profile velocity; the position loop applies
//!   τ = clamp(K·e − D·q̇, ±τ_stall), K = τ_stall × the control table's default P gain, D = τ_stall /
//!   no-load speed (the DC motor's torque–speed line), plus the reflected rotor inertia. The loop
//!   is implicit in the new velocity, so it is stable at stiff gains and any step.
//! * **Time stepping**: velocity-level (Stewart–Trinkle) with drives and contacts solved together by
//!   projected Gauss–Seidel to a tolerance, then semi-implicit Euler; f64 throughout.
//! * **Determinism**: fixed time step, one thread, no randomness (servo noise and backlash of the
//!   kinematic tracking model are not used: compliance, lag and slip come from the dynamics).
//!
//! # Why its own engine rather than rapier3d
//!
//! The first version used rapier3d 0.36's multibody. Measured on the 1 m type-2 walk: 98 µs per
//! 1.92 ms step, 61 % of it in the multibody's dense 18×18 mass matrix rebuilt at each of the
//! solver's 4 sub-steps and 15 % in dense LU solves; one sub-step instead of four raised the pads'
//! slide by a third, and the walk was not converged in the step size. This robot is one fixed tree,
//! whose mass matrix is block-arrow (legs couple only through the body): the engine here computes
//! it and its inverse by that structure in f64 and solves the drives and contacts to a tolerance,
//! 7.4 µs per step, so the converged 0.5 ms step costs less than rapier's unconverged 1.92 ms.
//! Collision geometry is a sphere and a box against a plane, which needs no collision library.
//!
//! ## References
//!
//! * ROBOTIS e-manual, MX-28/64/106 (2.0) control tables (Position P Gain 800, PWM limit 885,
//!   Profile Velocity) and AX-12A (compliance slope).
//! * Engineering ToolBox, "Friction and Friction Coefficients" (rubber on dry concrete 0.6–0.85).
//! * R. Featherstone, *Rigid Body Dynamics Algorithms* (2008): reduced coordinates, branch-induced
//!   sparsity of the joint-space inertia matrix.
//! * T. R. Kane and D. A. Levinson, *Dynamics: Theory and Applications* (1985).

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
#[doc(hidden)]
pub use world::ContactCountBench;

use swarmgear_model::gait::GaitError;
use swarmgear_model::leg::LegError;
use swarmgear_model::servo::ServoError;
use swarmgear_model::walker::WalkError;

/// Why a physics walk could not be simulated or did not finish.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhysicsError {
    /// A physics parameter is out of range.
    #[error("invalid physics setting {field} = {}", swarmgear_model::shown::shown(.value))]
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
