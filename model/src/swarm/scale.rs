//! Scenario fixtures for the simulator's scale curve, shared by the tests, the criterion bench and
//! `swarmgear bench`: `n` followers 0.5 m apart in a circle, a line or a grid, linked as a ring or
//! a tree, flying 60 s (2401 control steps) of a 12 m square with the paper's profile and 1 s
//! dwells, on the sparse scheme, with the formation optimizer's metric set.

use crate::Vec3;
use crate::impedance::ImpedanceParams;
use crate::topology::Topology;
use crate::trajectory::{ProfileSettings, Trajectory, waypoints};

use super::{Controller, CoupledScheme, SwarmConfig, SwarmError};

/// Distance between neighbouring followers of every shape, m.
pub const SPACING_M: f64 = 0.5;

/// Control steps of the scale scenarios' flight (60 s at 25 ms).
pub const STEPS: usize = 2401;

/// The formation's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// Followers on a circle around the leader (its circumference n × spacing).
    Circle,
    /// Followers abreast along y, 1 m behind the leader.
    Line,
    /// Followers in rows of ⌈√n⌉ along y, the rows stacked behind the leader from 1 m back.
    Grid,
}

impl Shape {
    /// Every shape, in the curve's order.
    pub const ALL: [Shape; 3] = [Shape::Circle, Shape::Line, Shape::Grid];

    /// The shape's name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Shape::Circle => "circle",
            Shape::Line => "line",
            Shape::Grid => "grid",
        }
    }

    /// The `n` followers' offsets from the leader, m (world frame).
    pub fn offsets(self, n: usize) -> Vec<Vec3> {
        match self {
            Shape::Circle => {
                let r = n as f64 * SPACING_M / std::f64::consts::TAU;
                (0..n)
                    .map(|i| {
                        let a = i as f64 / n as f64 * std::f64::consts::TAU;
                        Vec3::new(r * a.cos(), r * a.sin(), 0.0)
                    })
                    .collect()
            }
            Shape::Line => {
                let mid = (n as f64 - 1.0) / 2.0;
                (0..n).map(|i| Vec3::new(-1.0, (i as f64 - mid) * SPACING_M, 0.0)).collect()
            }
            Shape::Grid => {
                let columns = (n as f64).sqrt().ceil().max(1.0) as usize;
                let mid = (columns as f64 - 1.0) / 2.0;
                (0..n)
                    .map(|i| {
                        let (row, column) = (i / columns, i % columns);
                        Vec3::new(-1.0 - row as f64 * SPACING_M, (column as f64 - mid) * SPACING_M, 0.0)
                    })
                    .collect()
            }
        }
    }
}

/// How the scale scenario's followers are linked (a star has its own symmetric kernel whose cost
/// does not depend on the links, so it is not a scale case).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Links {
    /// [`Topology::ring`].
    Ring,
    /// [`Topology::tree`].
    Tree,
}

impl Links {
    /// Both, in the curve's order.
    pub const ALL: [Links; 2] = [Links::Ring, Links::Tree];

    /// The topology's name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Links::Ring => "ring",
            Links::Tree => "tree",
        }
    }
}

/// The scale scenario: `n` followers in `shape`, linked by `links`, with the optimizer's metric set.
pub fn formation(shape: Shape, links: Links, n: usize) -> Result<SwarmConfig, SwarmError> {
    let topology = match links {
        Links::Ring => Topology::ring(n)?,
        Links::Tree => Topology::tree(n)?,
    };
    let corners = [
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(12.0, 0.0, 1.0),
        Vec3::new(12.0, 12.0, 1.0),
        Vec3::new(0.0, 12.0, 1.0),
        Vec3::new(0.0, 0.0, 1.0),
    ];
    let profile = ProfileSettings { dwell: 1.0, ..ProfileSettings::default() };
    let path = waypoints(&corners, &profile)?;
    let steps = STEPS.min(path.len());
    let leader =
        Trajectory::from_parts(path.times()[..steps].to_vec(), path.positions()[..steps].to_vec(), None)?;
    let mut cfg =
        SwarmConfig::paper_square(Controller::Impedance { params: ImpedanceParams::default(), topology });
    cfg.leader = leader;
    cfg.offsets = shape.offsets(n);
    cfg.scheme = CoupledScheme::Sparse;
    cfg.metrics = cfg.metrics.objective_only();
    Ok(cfg)
}

/// `count` critically damped links at the paper's M = 1.9 spread over the formation tuner's default
/// box (ω_n 0.5–8 rad/s on a log scale, K_v −30…30): the candidate batches of the `batch` bench
/// and `swarmgear bench`'s candidate curve.
pub fn impedance_candidates(count: usize) -> Result<Vec<ImpedanceParams>, SwarmError> {
    (0..count)
        .map(|i| {
            let f = i as f64 / count.max(1) as f64;
            let omega = 0.5 * 16f64.powf(f);
            Ok(ImpedanceParams::critically_damped(1.9, 1.9 * omega * omega, -30.0 + 60.0 * f)?)
        })
        .collect()
}
