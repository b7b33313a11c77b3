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
//! ## References
//! - SPEC §3, §4, §6; paper §III-E and §IV-A; Tsykunov et al., "SwarmTouch", 2019.

mod displacement;
mod metrics;

pub use displacement::{CoupledScheme, MODAL_LIMIT};
pub use metrics::{DroneMetrics, ErrorStats, MetricsOptions, SwarmMetrics};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::Vec3;
use crate::apf::{ApfController, ApfError, ApfParams};
use crate::command_filter::{CommandFilter, FilterContext, FilterError};
use crate::drone::{DroneError, DroneFleet, DroneParams};
use crate::impedance::{ImpedanceError, ImpedanceParams};
use crate::topology::{Topology, TopologyError};
use crate::trajectory::{Trajectory, TrajectoryError, paper_square};
use displacement::{Displacement, Spectral};
use metrics::{ErrorAcc, PathCursor, Polyline, Separation};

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
    /// Follower drone model.
    pub drone: DroneParams,
    /// Control period, s (> 0). Default 0.025.
    pub dt: f64,
    /// Seed of the position noise.
    pub seed: u64,
    /// Integrator for coupled topologies. Default auto.
    pub scheme: CoupledScheme,
    /// Which costlier metrics to compute.
    pub metrics: MetricsOptions,
}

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

/// Why a swarm run could not be set up or completed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SwarmError {
    /// A scalar setting is out of range.
    #[error("{field} = {value} is invalid ({requirement})")]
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
    /// (cos ψ, sin ψ) per step, heading frame only.
    heading: Vec<(f64, f64)>,
    control: Control,
    drones: DroneFleet,
    /// World frame: one path (the leader's); heading frame: one per follower (its anchor's).
    paths: Vec<Polyline>,
    buf: Buffers,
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

/// Per-step buffers and metric accumulators, allocated once.
#[derive(Debug, Clone, Default)]
struct Buffers {
    anchors: Vec<Vec3>,
    setpoints: Vec<Vec3>,
    prev_setpoints: Vec<Vec3>,
    measured: Vec<Vec3>,
    velocities: Vec<Vec3>,
    agents: Vec<Vec3>,
    separation: Separation,
    /// One record per follower: a single array keeps the metrics pass to one bounds check and one
    /// cache stream.
    acc: Vec<FollowerAcc>,
    mean_speed_series: Vec<f64>,
    /// Per-drone speed series, follower-major (only with per-drone delays).
    speed_series: Vec<f64>,
    scratch: Vec<f64>,
}

/// One follower's running metrics.
#[derive(Debug, Clone, Copy, Default)]
struct FollowerAcc {
    anchor: ErrorAcc,
    path: ErrorAcc,
    cursor: PathCursor,
    /// Previous setpoint velocity (finite difference), m/s.
    prev_sp_vel: Vec3,
    speed_sum: f64,
    speed_max: f64,
    overshoot: f64,
    /// Squared maxima; square roots once in `finish_metrics`.
    sp_speed_max2: f64,
    sp_accel_max2: f64,
}

/// Receives each step's data; the metrics path uses a no-op.
trait Recorder {
    fn record(&mut self, leader: Vec3, b: &Buffers);
}

struct NoRecord;

impl Recorder for NoRecord {
    #[inline(always)]
    fn record(&mut self, _leader: Vec3, _b: &Buffers) {}
}

struct FullRecord {
    leader: Vec<Vec3>,
    anchors: Vec<Vec<Vec3>>,
    setpoints: Vec<Vec<Vec3>>,
    positions: Vec<Vec<Vec3>>,
    velocities: Vec<Vec<Vec3>>,
}

impl Recorder for FullRecord {
    fn record(&mut self, leader: Vec3, b: &Buffers) {
        self.leader.push(leader);
        for i in 0..b.anchors.len() {
            self.anchors[i].push(b.anchors[i]);
            self.setpoints[i].push(b.setpoints[i]);
            self.positions[i].push(b.measured[i]);
            self.velocities[i].push(b.velocities[i]);
        }
    }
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
            dt: 0.025,
            seed: 0,
            scheme: CoupledScheme::Auto,
            metrics: MetricsOptions::default(),
        }
    }

    /// Check every part of the configuration.
    pub fn validate(&self) -> Result<(), SwarmError> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(SwarmError::InvalidSetting {
                field: "dt",
                value: self.dt,
                requirement: "finite and > 0",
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
            heading,
            control,
            drones: DroneFleet::new(&config.drone, dt, &vec![Vec3::zeros(); n])?,
            paths: Vec::new(),
            buf: Buffers::default(),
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
        sim.buf = Buffers {
            anchors: z.clone(),
            setpoints: z.clone(),
            prev_setpoints: z.clone(),
            measured: z.clone(),
            velocities: z,
            agents: vec![Vec3::zeros(); n + 1],
            separation: Separation::new(n + 1),
            acc: vec![FollowerAcc::default(); n],
            mean_speed_series: vec![0.0; steps],
            speed_series: if config.metrics.per_drone_delay { vec![0.0; n * steps] } else { Vec::new() },
            scratch: Vec::with_capacity(2 * steps),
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

    /// Replace the drone model.
    pub fn set_drone(&mut self, params: &DroneParams) -> Result<(), SwarmError> {
        self.drones = DroneFleet::new(params, self.config.dt, &vec![Vec3::zeros(); self.n])?;
        if let Control::Apf(c) = &mut self.control {
            *c = ApfController::new(c.params(), params)?;
        }
        self.config.drone = *params;
        Ok(())
    }

    /// Run and return the metrics only (no per-step allocation).
    pub fn run_metrics(&mut self, filter: &mut dyn CommandFilter) -> Result<SwarmMetrics, SwarmError> {
        self.execute(filter, &mut NoRecord)
    }

    /// Run and record full traces.
    pub fn run(&mut self, filter: &mut dyn CommandFilter) -> Result<SwarmRun, SwarmError> {
        let (n, steps) = (self.n, self.steps());
        let per = || vec![Vec::with_capacity(steps); n];
        let mut rec = FullRecord {
            leader: Vec::with_capacity(steps),
            anchors: per(),
            setpoints: per(),
            positions: per(),
            velocities: per(),
        };
        let metrics = self.execute(filter, &mut rec)?;
        Ok(SwarmRun {
            times: self.times.clone(),
            leader: rec.leader,
            anchors: rec.anchors,
            setpoints: rec.setpoints,
            positions: rec.positions,
            velocities: rec.velocities,
            metrics,
        })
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

    fn execute<R: Recorder>(
        &mut self,
        filter: &mut dyn CommandFilter,
        rec: &mut R,
    ) -> Result<SwarmMetrics, SwarmError> {
        let n = self.n;
        let steps = self.steps();
        let dt = self.config.dt;
        let opts = self.config.metrics;
        let noise = self.config.drone.noise_std > 0.0;
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        self.reset_state()?;
        let inv_dt = 1.0 / dt;
        let mut last_dir: Option<Vec3> = None;
        let world = self.heading.is_empty();
        for k in 0..steps {
            let t = self.times[k];
            let leader = self.leader_pos[k];
            // Anchors and the measured state, in one pass over the fleet's per-axis arrays.
            {
                let b = &mut self.buf;
                let (anchors, measured, velocities) =
                    (&mut b.anchors[..n], &mut b.measured[..n], &mut b.velocities[..n]);
                let [px, py, pz] = self.drones.positions_soa();
                let [vx, vy, vz] = self.drones.velocities_soa();
                let (px, py, pz, vx, vy, vz) = (&px[..n], &py[..n], &pz[..n], &vx[..n], &vy[..n], &vz[..n]);
                let offsets = &self.config.offsets[..n];
                for i in 0..n {
                    measured[i] = Vec3::new(px[i], py[i], pz[i]);
                    velocities[i] = Vec3::new(vx[i], vy[i], vz[i]);
                }
                if world {
                    for i in 0..n {
                        anchors[i] = leader + offsets[i];
                    }
                } else {
                    let (c, sn) = self.heading[k];
                    for i in 0..n {
                        let o = offsets[i];
                        anchors[i] = leader + Vec3::new(c * o.x - sn * o.y, sn * o.x + c * o.y, o.z);
                    }
                }
                if noise {
                    self.drones.measure_into(&mut rng, measured);
                }
                if k == 0 {
                    b.prev_setpoints.copy_from_slice(&b.measured);
                }
            }
            // Nominal setpoints.
            match &self.control {
                Control::Impedance(c) => {
                    let b = &mut self.buf;
                    c.displacement.add_to(&b.anchors, &mut b.setpoints);
                }
                Control::Apf(c) => {
                    let b = &mut self.buf;
                    c.setpoints(&b.anchors, &b.measured, leader, &mut b.setpoints)?;
                }
            }
            {
                let b = &mut self.buf;
                let ctx = FilterContext {
                    t,
                    dt,
                    leader_position: leader,
                    positions: &b.measured,
                    velocities: &b.velocities,
                    previous_setpoints: &b.prev_setpoints,
                };
                filter.filter(&ctx, &mut b.setpoints)?;
            }
            // Metrics of this step, fused with the hand-over of the setpoints to the drones.
            let lspeed = self.leader_speed[k];
            if lspeed > opts.rest_speed {
                last_dir = Some(self.leader_vel[k] / lspeed);
            }
            let rest_dir = if lspeed <= opts.rest_speed { last_dir } else { None };
            let mut speed_total = 0.0;
            // 0·c is 0 for a finite c and NaN otherwise: accumulated branch-free, then a search
            // only on failure. (A huge finite sum can also overflow: the search then finds nothing
            // and the step goes on.)
            let mut poison = 0.0;
            {
                let b = &mut self.buf;
                let (anchors, measured, velocities) = (&b.anchors[..n], &b.measured[..n], &b.velocities[..n]);
                let (setpoints, prev_setpoints) = (&b.setpoints[..n], &mut b.prev_setpoints[..n]);
                let acc = &mut b.acc[..n];
                let offsets = &self.config.offsets[..n];
                let [hx, hy, hz] = self.drones.next_slot_mut();
                let (hx, hy, hz) = (&mut hx[..n], &mut hy[..n], &mut hz[..n]);
                for i in 0..n {
                    let s = setpoints[i];
                    poison += (s.x + s.y + s.z) * 0.0;
                    let a = &mut acc[i];
                    let x = measured[i];
                    let e = x - anchors[i];
                    a.anchor.add(e);
                    if opts.path_error {
                        let (path, query) =
                            if world { (&self.paths[0], x - offsets[i]) } else { (&self.paths[i], x) };
                        let q = path.nearest(&mut a.cursor, t, opts.path_window, query);
                        a.path.add(query - q);
                    }
                    let sp = velocities[i].norm_squared().sqrt();
                    a.speed_sum += sp;
                    a.speed_max = a.speed_max.max(sp);
                    speed_total += sp;
                    if let Some(d) = rest_dir {
                        a.overshoot = a.overshoot.max(e.dot(&d));
                    }
                    if k >= 1 {
                        let v = (s - prev_setpoints[i]) * inv_dt;
                        a.sp_speed_max2 = a.sp_speed_max2.max(v.norm_squared());
                        if k >= 2 {
                            let acc2 = (v - a.prev_sp_vel) * inv_dt;
                            a.sp_accel_max2 = a.sp_accel_max2.max(acc2.norm_squared());
                        }
                        a.prev_sp_vel = v;
                    }
                    prev_setpoints[i] = s;
                    hx[i] = s.x;
                    hy[i] = s.y;
                    hz[i] = s.z;
                }
                if opts.per_drone_delay {
                    for (i, v) in velocities.iter().enumerate() {
                        b.speed_series[i * steps + k] = v.norm_squared().sqrt();
                    }
                }
                b.mean_speed_series[k] = speed_total / n as f64;
            }
            if poison != 0.0
                && let Some(follower) =
                    self.buf.setpoints.iter().position(|s| !s.iter().all(|c| c.is_finite()))
            {
                return Err(SwarmError::NonFiniteSetpoint { t, follower });
            }
            if opts.separation {
                let b = &mut self.buf;
                b.agents[..n].copy_from_slice(&b.measured);
                b.agents[n] = leader;
                b.separation.update(&b.agents);
            }
            rec.record(leader, &self.buf);
            // Advance.
            self.drones.advance_period();
            if let Control::Impedance(c) = &mut self.control {
                c.displacement.advance(self.leader_vel[k]);
            }
        }
        Ok(self.finish_metrics())
    }

    fn reset_state(&mut self) -> Result<(), SwarmError> {
        let n = self.n;
        for i in 0..n {
            self.buf.anchors[i] = self.anchor(i, 0);
        }
        self.drones.reset(&self.buf.anchors)?;
        if let Control::Impedance(c) = &mut self.control {
            c.displacement.reset();
        }
        let b = &mut self.buf;
        b.separation.reset();
        b.acc.fill(FollowerAcc::default());
        Ok(())
    }

    fn finish_metrics(&mut self) -> SwarmMetrics {
        let n = self.n;
        let steps = self.steps();
        let dt = self.config.dt;
        let opts = self.config.metrics;
        let max_lag = (opts.max_delay / dt).round() as usize;
        let b = &mut self.buf;
        let mut anchor = ErrorAcc::default();
        let mut path = ErrorAcc::default();
        let mut per_drone = Vec::with_capacity(n);
        for i in 0..n {
            let a = b.acc[i];
            anchor.merge(&a.anchor);
            path.merge(&a.path);
            let delay = if opts.per_drone_delay {
                metrics::response_delay(
                    &self.leader_speed,
                    &b.speed_series[i * steps..(i + 1) * steps],
                    dt,
                    max_lag,
                    &mut b.scratch,
                )
            } else {
                None
            };
            per_drone.push(DroneMetrics {
                anchor: a.anchor.finish(),
                path: a.path.finish(),
                max_speed: a.speed_max,
                mean_speed: a.speed_sum / steps as f64,
                response_delay: delay,
                overshoot: a.overshoot,
                max_setpoint_speed: a.sp_speed_max2.sqrt(),
                max_setpoint_accel: a.sp_accel_max2.sqrt(),
            });
        }
        let fold = |f: fn(&DroneMetrics) -> f64| per_drone.iter().map(f).fold(0.0, f64::max);
        let anchor_stats = anchor.finish();
        let response_delay = if opts.response_delay {
            metrics::response_delay(&self.leader_speed, &b.mean_speed_series, dt, max_lag, &mut b.scratch)
        } else {
            None
        };
        SwarmMetrics {
            anchor: anchor_stats,
            path: path.finish(),
            overall_rms: anchor_stats.rms_norm,
            max_speed: fold(|d| d.max_speed),
            mean_speed: per_drone.iter().map(|d| d.mean_speed).sum::<f64>() / n as f64,
            leader_max_speed: self.leader_speed.iter().copied().fold(0.0, f64::max),
            leader_mean_speed: self.leader_speed.iter().sum::<f64>() / steps as f64,
            response_delay,
            min_separation: if opts.separation { b.separation.best } else { f64::INFINITY },
            overshoot: fold(|d| d.overshoot),
            max_setpoint_speed: fold(|d| d.max_setpoint_speed),
            max_setpoint_accel: fold(|d| d.max_setpoint_accel),
            steps,
            per_drone,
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
        let spectral = cached.unwrap_or_else(|| {
            let (lambdas, u) = topology.eigen();
            Spectral { lambdas, u, b: topology.leader_links() }
        });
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
