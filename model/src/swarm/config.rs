//! What a swarm run is asked to do: [`SwarmConfig`] (leader, offsets and their frame, controller,
//! drones, period, seed, scheme, metrics) with its validation, and the paper-square scenario.
//!
//! Plain data, separate from the simulator so that callers building or checking a configuration
//! (scenario files, the wire conversion, the optimizers) need not read the step loop.

use super::{CoupledScheme, Fidelity, MetricsOptions, SwarmError};
use crate::Vec3;
use crate::apf::ApfParams;
use crate::drone::DroneParams;
use crate::impedance::ImpedanceParams;
use crate::topology::Topology;
use crate::trajectory::{Trajectory, paper_square};

/// The frame the formation offsets are given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum OffsetFrame {
    /// Offsets fixed in the world frame (the paper's experiment).
    #[default]
    World,
    /// Offsets rotate with the leader's heading ψ about z.
    LeaderHeading,
}

/// The formation controller.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Controller {
    /// Virtual impedance links over a topology (SPEC §3).
    Impedance {
        /// Link parameters (every link the same).
        params: ImpedanceParams,
        /// Which agents are linked; its follower count must match the offsets.
        topology: Topology,
    },
    /// The potential-field baseline.
    Apf(ApfParams),
}

/// Shortest control period a swarm runs at, s (1 kHz).
pub const MIN_CONTROL_PERIOD_S: f64 = 1e-3;
/// Longest control period a swarm runs at, s (1 Hz).
pub const MAX_CONTROL_PERIOD_S: f64 = 1.0;

/// Everything a swarm run needs (plain data; validated by [`SwarmConfig::validate`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwarmConfig {
    /// The leader's trajectory; resampled to `dt` unless already uniform at `dt`.
    pub leader: Trajectory,
    /// Follower offsets from the leader, m (one per follower).
    pub offsets: Vec<Vec3>,
    /// Frame of the offsets. Default world.
    pub frame: OffsetFrame,
    /// Formation controller.
    pub controller: Controller,
    /// Follower drone model (SPEC §4; its `noise_std` is the white measurement noise whatever
    /// the follower dynamics).
    pub drone: DroneParams,
    /// What the simulated world adds to SPEC §4 (cascaded followers, disturbance, leader
    /// measurement noise). Default nothing.
    #[serde(default)]
    pub fidelity: Fidelity,
    /// Control period, s (> 0). Default 0.025.
    pub dt: f64,
    /// Seed of the position noise.
    pub seed: u64,
    /// Integrator for coupled topologies. Default auto.
    pub scheme: CoupledScheme,
    /// Which costlier metrics to compute.
    pub metrics: MetricsOptions,
}

/// The paper-square followers: an equilateral triangle of circumradius 0.6 m around the leader in
/// the horizontal plane (world frame), as in `data/paper-square/offsets.csv`.
pub fn paper_square_offsets() -> Vec<Vec3> {
    let r = 0.6;
    [90.0f64, 210.0, 330.0]
        .iter()
        .map(|deg| {
            let a = deg.to_radians();
            Vec3::new(r * a.cos(), r * a.sin(), 0.0)
        })
        .collect()
}

impl SwarmConfig {
    /// The SPEC §6 paper-square scenario (leader square, triangle offsets, default drones, 0.025 s)
    /// with the given controller.
    pub fn paper_square(controller: Controller) -> Self {
        Self {
            leader: paper_square(),
            offsets: paper_square_offsets(),
            frame: OffsetFrame::World,
            controller,
            drone: DroneParams::default(),
            fidelity: Fidelity::default(),
            dt: 0.025,
            seed: 0,
            scheme: CoupledScheme::Auto,
            metrics: MetricsOptions::default(),
        }
    }

    /// Check every part of the configuration.
    pub fn validate(&self) -> Result<(), SwarmError> {
        if !(self.dt.is_finite() && (MIN_CONTROL_PERIOD_S..=MAX_CONTROL_PERIOD_S).contains(&self.dt)) {
            return Err(SwarmError::InvalidSetting {
                field: "dt",
                value: self.dt,
                requirement: "in [0.001, 1] s (the control loops of real followers run at 1 Hz to 1 kHz)",
            });
        }
        let m = &self.metrics;
        for (field, value) in [("metrics.path_window", m.path_window), ("metrics.max_delay", m.max_delay)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SwarmError::InvalidSetting { field, value, requirement: "finite and > 0" });
            }
        }
        if !(m.rest_speed.is_finite() && m.rest_speed >= 0.0) {
            return Err(SwarmError::InvalidSetting {
                field: "metrics.rest_speed",
                value: m.rest_speed,
                requirement: "finite and >= 0",
            });
        }
        if self.offsets.is_empty() {
            return Err(SwarmError::NoFollowers);
        }
        if let Some(index) = self.offsets.iter().position(|o| !o.iter().all(|c| c.is_finite())) {
            return Err(SwarmError::NonFiniteOffset { index });
        }
        self.drone.validate()?;
        self.fidelity.validate(self.offsets.len())?;
        match &self.controller {
            Controller::Impedance { params, topology } => {
                params.validate()?;
                if topology.followers() != self.offsets.len() {
                    return Err(SwarmError::OffsetCount {
                        offsets: self.offsets.len(),
                        followers: topology.followers(),
                    });
                }
            }
            Controller::Apf(p) => p.validate()?,
        }
        Ok(())
    }
}
