//! The swarm simulator: a leader trajectory, formation offsets, a formation controller (impedance
//! links over a topology, or APF), the per-step [`CommandFilter`] hook and the follower drones,
//! producing every agent's trace and the metrics the optimizers score.
//!
//! Each control step k (time t_k, the leader's k-th sample):
//! 1. anchors a_i = p_leader + R(ψ) o_i (R = I in the world frame);
//! 2. nominal setpoints: impedance a_i + Δx_i, or APF (see [`crate::apf`]);
//! 3. the command filter rewrites them (it sees measured positions, velocities and last setpoints);
//! 4. metrics and traces take the step's measured positions, velocities, anchors and setpoints;
//! 5. the drones fly the setpoints for one period and the displacements advance under the leader
//!    velocity v_leader(t_k), held over the period (zero-order hold, as the exact discretisation
//!    assumes).
//!
//! Followers start at rest on their anchors with zero displacement. The leader velocity is the
//! trajectory's finite-difference velocity at each sample. Position noise (if any) is added to the
//! measured positions that the controllers, the filter, the traces and the metrics see; the drones'
//! internal state stays noise-free. In the heading frame, ψ is the trajectory's yaw if it has one,
//! else the direction of the leader's horizontal velocity (held while it is slower than 1 mm/s, and
//! taken from its first motion before that).
//!
//! [`Simulator`] does all set-up once (resampling, discretisations, eigendecomposition, path
//! simplification, buffers); [`Simulator::run_metrics`] then allocates nothing per step, which is
//! the path for optimisation loops. [`simulate`] builds one and records full traces.
//!
//! Speed: the step works on per-axis arrays (the drones' own layout), with the setpoints written
//! straight into the drones' latency buffer and the metrics accumulated in one blocked pass
//! (`accum`); the `Vec3` copies a [`FilterContext`] needs are built only for a filter that does not
//! declare [`CommandFilter::passes_through`]. A star with a pass-through filter, noise-free drones
//! and world-frame offsets simulates one drone for all (`star`): every follower is the same
//! state shifted by its offset, exactly in real arithmetic and to rounding in floating point.
//!
//! ## References
//! - SPEC §3, §4, §6; paper §III-E and §IV-A; Tsykunov et al., "SwarmTouch", 2019.

mod accum;
mod batch;
mod config;
mod displacement;
mod fidelity;
mod metrics;
mod run;
pub mod scale;
mod separation;
mod star;

pub use batch::LANES;
pub use config::{
    Controller, MAX_CONTROL_PERIOD_S, MIN_CONTROL_PERIOD_S, OffsetFrame, SwarmConfig, paper_square_offsets,
};
pub use displacement::{CoupledScheme, MODAL_LIMIT};
pub use fidelity::{Fidelity, FollowerModel};
pub use metrics::{DroneMetrics, ErrorStats, MetricsOptions, SwarmMetrics};

use crate::Vec3;
use crate::apf::{ApfController, ApfError};
use crate::cancel::CancelToken;
use crate::command_filter::{CommandFilter, FilterError};
use crate::drone::{DroneError, DroneFleet, DroneParams};
use crate::impedance::{ImpedanceError, ImpedanceParams};
use crate::topology::{Topology, TopologyError};
use crate::trajectory::{Trajectory, TrajectoryError};
use accum::{Axes, FollowerAccs};
use displacement::{Displacement, Spectral};
use fidelity::{Followers, LeaderNoise};
use metrics::Polyline;
use separation::Separation;

/// A run with full traces. Per-follower traces are indexed `[follower][step]`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwarmRun {
    /// Step times, s.
    pub times: Vec<f64>,
    /// The leader's position at each step, m.
    pub leader: Vec<Vec3>,
    /// Each follower's anchor, m.
    pub anchors: Vec<Vec<Vec3>>,
    /// Each follower's filtered setpoint, m.
    pub setpoints: Vec<Vec<Vec3>>,
    /// Each follower's measured position, m.
    pub positions: Vec<Vec<Vec3>>,
    /// Each follower's velocity, m/s.
    pub velocities: Vec<Vec<Vec3>>,
    /// The run's metrics.
    pub metrics: SwarmMetrics,
}

impl SwarmRun {
    /// The least a recorded run ([`Simulator::run`]) allocates per follower and step: the four
    /// traces above and the per-drone speed series of the response delays. What a caller checks
    /// against the memory it has before asking for a huge formation (the rest of the simulator is
    /// about 1 kB per follower, whatever the duration).
    pub const BYTES_PER_FOLLOWER_STEP: usize = 4 * std::mem::size_of::<Vec3>() + std::mem::size_of::<f64>();
}

/// Why a swarm run could not be set up or completed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SwarmError {
    /// A scalar setting is out of range.
    #[error("{field} = {} is invalid ({requirement})", crate::shown::shown(.value))]
    InvalidSetting { field: &'static str, value: f64, requirement: &'static str },
    /// No followers.
    #[error("a swarm needs at least one follower")]
    NoFollowers,
    /// Offsets and topology disagree on the number of followers.
    #[error("{offsets} offsets for a topology of {followers} followers")]
    OffsetCount { offsets: usize, followers: usize },
    /// An offset is not finite.
    #[error("offset {index} is not finite")]
    NonFiniteOffset { index: usize },
    /// The filter returned a NaN or infinite setpoint.
    #[error("the command filter returned a non-finite setpoint for follower {follower} at t = {t:.3} s")]
    NonFiniteSetpoint { t: f64, follower: usize },
    /// Impedance parameters were set on an APF simulator.
    #[error("the simulator's controller is not impedance")]
    NotImpedance,
    /// Bad leader trajectory.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// Bad impedance parameters.
    #[error(transparent)]
    Impedance(#[from] ImpedanceError),
    /// Bad topology.
    #[error(transparent)]
    Topology(#[from] TopologyError),
    /// Bad drone parameters.
    #[error(transparent)]
    Drone(#[from] DroneError),
    /// Bad APF parameters.
    #[error(transparent)]
    Apf(#[from] ApfError),
    /// The command filter failed (infeasible or solver trouble).
    #[error(transparent)]
    Filter(#[from] FilterError),
    /// The run's cancel token was cancelled; the run stopped at `t`.
    #[error("the run was cancelled at t = {t:.3} s")]
    Cancelled { t: f64 },
}

/// A prepared swarm simulation that can be run many times (optimisation loops).
#[derive(Debug, Clone)]
pub struct Simulator {
    config: SwarmConfig,
    n: usize,
    times: Vec<f64>,
    leader_pos: Vec<Vec3>,
    leader_vel: Vec<Vec3>,
    leader_speed: Vec<f64>,
    /// The leader's (maximum, mean) speed, m/s: every run's metrics report them, and they depend on
    /// the leader alone (a sequential sum over the steps, so computed once, not per run).
    leader_speed_stats: (f64, f64),
    /// (cos ψ, sin ψ) per step, heading frame only.
    heading: Vec<(f64, f64)>,
    control: Control,
    drones: Followers,
    /// The leader's measurement error (with [`Fidelity::leader_noise`] only).
    leader_noise: Option<LeaderNoise>,
    /// One drone standing for the whole fleet in a symmetric star run (see [`Simulator::symmetric`]).
    single: DroneFleet,
    /// World frame: one path (the leader's); heading frame: one per follower (its anchor's).
    paths: Vec<Polyline>,
    buf: Buffers,
    /// Checked every few hundred steps; a cancelled run ends with [`SwarmError::Cancelled`].
    cancel: Option<CancelToken>,
}

#[derive(Debug, Clone)]
enum Control {
    Impedance(Box<ImpedanceControl>),
    Apf(ApfController),
}

#[derive(Debug, Clone)]
struct ImpedanceControl {
    displacement: Displacement,
    /// Cached eigendecomposition (modal scheme only).
    spectral: Option<Spectral>,
    topology: Topology,
}

/// Per-step buffers and metric accumulators, allocated once. The step works on per-axis arrays;
/// the array-of-`Vec3` buffers are filled only for a command filter or the APF controller.
#[derive(Debug, Clone, Default)]
struct Buffers {
    /// Offsets per axis.
    offsets: Axes,
    /// Every follower's measured position, velocity, anchor and setpoint rebuilt from the one
    /// simulated drone of a symmetric star run (for recording; sized on first use).
    expanded: [Axes; 4],
    /// This step's anchors per axis.
    anchors_soa: Axes,
    /// This step's measured positions per axis (with noise only; else the true positions are used).
    measured_soa: Axes,
    /// This step's setpoints re-anchored on the true leader (with leader measurement noise only).
    nominal: Axes,
    anchors: Vec<Vec3>,
    setpoints: Vec<Vec3>,
    prev_setpoints: Vec<Vec3>,
    measured: Vec<Vec3>,
    velocities: Vec<Vec3>,
    separation: Separation,
    acc: FollowerAccs,
    mean_speed_series: Vec<f64>,
    /// Per-drone speed series, follower-major (only with per-drone delays).
    speed_series: Vec<f64>,
    scratch: Vec<f64>,
    /// This step's planned-path errors per axis, and the squared distances of their search
    /// (only with path errors).
    path_err: Axes,
    path_best: Vec<f64>,
}

/// Simulate with full traces.
pub fn simulate(config: &SwarmConfig, filter: &mut dyn CommandFilter) -> Result<SwarmRun, SwarmError> {
    Simulator::new(config)?.run(filter)
}

/// Simulate and return only the metrics.
pub fn simulate_metrics(
    config: &SwarmConfig,
    filter: &mut dyn CommandFilter,
) -> Result<SwarmMetrics, SwarmError> {
    Simulator::new(config)?.run_metrics(filter)
}

impl Simulator {
    /// Validate the configuration and do all set-up.
    pub fn new(config: &SwarmConfig) -> Result<Self, SwarmError> {
        config.validate()?;
        let dt = config.dt;
        let leader = if config.leader.is_uniform(dt, 1e-6) {
            config.leader.clone()
        } else {
            config.leader.resample(dt)?
        };
        let n = config.offsets.len();
        let steps = leader.len();
        let times = leader.times().to_vec();
        let leader_pos = leader.positions().to_vec();
        let leader_vel = leader.sample_velocities();
        let leader_speed: Vec<f64> = leader_vel.iter().map(|v| v.norm()).collect();
        let leader_speed_stats = (
            leader_speed.iter().copied().fold(0.0, f64::max),
            leader_speed.iter().sum::<f64>() / steps as f64,
        );
        let heading = match config.frame {
            OffsetFrame::World => Vec::new(),
            OffsetFrame::LeaderHeading => headings(&leader, &leader_vel),
        };
        let control = match &config.controller {
            Controller::Impedance { params, topology } => {
                let (displacement, spectral) = build_displacement(params, topology, config.scheme, dt, None)?;
                Control::Impedance(Box::new(ImpedanceControl {
                    displacement,
                    spectral,
                    topology: topology.clone(),
                }))
            }
            Controller::Apf(p) => Control::Apf(ApfController::new(p, &config.drone)?),
        };
        let mut sim = Self {
            config: config.clone(),
            n,
            times,
            leader_pos,
            leader_vel,
            leader_speed,
            leader_speed_stats,
            heading,
            control,
            drones: Followers::new(&config.fidelity, &config.drone, dt, n)?,
            leader_noise: match &config.fidelity.leader_noise {
                Some(p) => Some(LeaderNoise::new(p, dt, config.seed)?),
                None => None,
            },
            single: DroneFleet::new(&config.drone, dt, &[Vec3::zeros()])?,
            paths: Vec::new(),
            buf: Buffers::default(),
            cancel: None,
        };
        if config.metrics.path_error {
            sim.paths = match config.frame {
                OffsetFrame::World => vec![Polyline::simplify(&sim.times, &sim.leader_pos, 1e-6)],
                OffsetFrame::LeaderHeading => (0..n)
                    .map(|i| {
                        let pts: Vec<Vec3> = (0..steps).map(|k| sim.anchor(i, k)).collect();
                        Polyline::simplify(&sim.times, &pts, 1e-6)
                    })
                    .collect(),
            };
        }
        let z = vec![Vec3::zeros(); n];
        let soa = || -> Axes { std::array::from_fn(|_| vec![0.0; n]) };
        sim.buf = Buffers {
            offsets: std::array::from_fn(|ax| config.offsets.iter().map(|o| o[ax]).collect()),
            expanded: Default::default(),
            anchors_soa: soa(),
            measured_soa: if config.drone.noise_std > 0.0 { soa() } else { Axes::default() },
            nominal: if config.fidelity.leader_noise.is_some() { soa() } else { Axes::default() },
            anchors: z.clone(),
            setpoints: z.clone(),
            prev_setpoints: z.clone(),
            measured: z.clone(),
            velocities: z,
            separation: Separation::new(n + 1),
            acc: FollowerAccs::new(n, config.metrics.path_error),
            mean_speed_series: vec![0.0; steps],
            speed_series: if config.metrics.per_drone_delay { vec![0.0; n * steps] } else { Vec::new() },
            scratch: Vec::with_capacity(2 * steps),
            path_err: if config.metrics.path_error { soa() } else { Axes::default() },
            path_best: if config.metrics.path_error { vec![0.0; n] } else { Vec::new() },
        };
        Ok(sim)
    }

    /// The configuration this simulator was built from (with any parameters set since).
    pub fn config(&self) -> &SwarmConfig {
        &self.config
    }

    /// Number of followers.
    pub fn followers(&self) -> usize {
        self.n
    }

    /// Number of steps per run.
    pub fn steps(&self) -> usize {
        self.times.len()
    }

    /// Replace the impedance parameters (keeps the topology's eigendecomposition).
    pub fn set_impedance(&mut self, params: &ImpedanceParams) -> Result<(), SwarmError> {
        let dt = self.config.dt;
        let scheme = self.config.scheme;
        match &mut self.control {
            Control::Impedance(c) => {
                let (d, s) = build_displacement(params, &c.topology, scheme, dt, c.spectral.take())?;
                c.displacement = d;
                c.spectral = s;
                if let Controller::Impedance { params: p, .. } = &mut self.config.controller {
                    *p = *params;
                }
                Ok(())
            }
            Control::Apf(_) => Err(SwarmError::NotImpedance),
        }
    }

    /// Checks `token` inside the step loop from now on: once it is cancelled, a run stops within
    /// [`crate::cancel::CHECK_EVERY_STEPS`] steps with [`SwarmError::Cancelled`].
    pub fn set_cancel(&mut self, token: Option<CancelToken>) {
        self.cancel = token;
    }

    /// The token the step loop checks, if any.
    pub fn cancel_token(&self) -> Option<&CancelToken> {
        self.cancel.as_ref()
    }

    /// Replace the drone model.
    pub fn set_drone(&mut self, params: &DroneParams) -> Result<(), SwarmError> {
        self.drones = Followers::new(&self.config.fidelity, params, self.config.dt, self.n)?;
        self.single = DroneFleet::new(params, self.config.dt, &[Vec3::zeros()])?;
        if let Control::Apf(c) = &mut self.control {
            *c = ApfController::new(c.params(), params)?;
        }
        self.config.drone = *params;
        Ok(())
    }
    #[inline]
    fn anchor(&self, i: usize, k: usize) -> Vec3 {
        let o = self.config.offsets[i];
        let p = self.leader_pos[k];
        if self.heading.is_empty() {
            p + o
        } else {
            let (c, s) = self.heading[k];
            p + Vec3::new(c * o.x - s * o.y, s * o.x + c * o.y, o.z)
        }
    }
}

impl SwarmRun {
    /// Follower i's measured positions as a trajectory.
    pub fn follower_trajectory(&self, i: usize) -> Result<Trajectory, SwarmError> {
        let positions = self.positions.get(i).cloned().unwrap_or_default();
        Ok(Trajectory::from_parts(self.times.clone(), positions, None)?)
    }
}

fn build_displacement(
    params: &ImpedanceParams,
    topology: &Topology,
    scheme: CoupledScheme,
    dt: f64,
    cached: Option<Spectral>,
) -> Result<(Displacement, Option<Spectral>), SwarmError> {
    if Displacement::is_star(topology) {
        return Ok((Displacement::star(params, dt)?, None));
    }
    let modal = match scheme {
        CoupledScheme::Auto => topology.followers() <= MODAL_LIMIT,
        CoupledScheme::Modal => true,
        CoupledScheme::Sparse => false,
    };
    if modal {
        let spectral = match cached {
            Some(s) => s,
            None => {
                let (lambdas, u) = topology.eigen()?;
                Spectral { lambdas, u, b: topology.leader_links() }
            }
        };
        Ok((Displacement::modal(params, &spectral, dt)?, Some(spectral)))
    } else {
        Ok((Displacement::sparse(params, topology, dt)?, None))
    }
}

/// (cos ψ, sin ψ) per sample: the trajectory's yaw, else the horizontal velocity direction.
fn headings(leader: &Trajectory, vel: &[Vec3]) -> Vec<(f64, f64)> {
    if let Some(y) = leader.yaws() {
        return y.iter().map(|a| (a.cos(), a.sin())).collect();
    }
    let moving = |v: &Vec3| v.x.hypot(v.y) > 1e-3;
    let first = vel.iter().find(|v| moving(v)).map_or(0.0, |v| v.y.atan2(v.x));
    let mut psi = first;
    vel.iter()
        .map(|v| {
            if moving(v) {
                psi = v.y.atan2(v.x);
            }
            (psi.cos(), psi.sin())
        })
        .collect()
}

#[cfg(test)]
mod tests;
