//! The SwarmGear physics: the walking leader's legs, servos and gaits, the walker simulator, virtual
//! impedance links, formation topologies, follower drones and the swarm simulator.
//!
//! Pure and deterministic: no IO, no async, no protobuf. Every random draw comes from a seeded
//! generator passed in by the caller. Units are SI; the world frame is x forward, y left, z up.

pub mod apf;
pub mod cancel;
pub mod command_filter;
pub mod drone;
pub mod gait;
pub mod impedance;
pub mod leg;
pub mod servo;
pub mod shown;
mod simd;
pub mod swarm;
pub mod topology;
pub mod trajectory;
pub mod walker;

/// A point or vector in the world frame, metres (or m/s, m/s² by context).
pub type Vec3 = nalgebra::Vector3<f64>;
