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
mod displacement;
mod metrics;
mod separation;
mod star;

pub use displacement::{CoupledScheme, MODAL_LIMIT};
pub use metrics::{DroneMetrics, ErrorStats, MetricsOptions, SwarmMetrics};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::Vec3;
use crate::apf::{ApfController, ApfError, ApfParams};
use crate::cancel::CancelToken;
use crate::command_filter::{CommandFilter, FilterContext, FilterError};
use crate::drone::{DroneError, DroneFleet, DroneParams};
use crate::impedance::{ImpedanceError, ImpedanceParams};
use crate::simd::simd_dispatch;
use crate::topology::{Topology, TopologyError};
use crate::trajectory::{Trajectory, TrajectoryError, paper_square};
use accum::{Axes, FollowerAccs, StepView};
use displacement::{Displacement, Spectral};
use metrics::{ErrorAcc, Polyline};
use separation::Separation;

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
    /// (cos ψ, sin ψ) per step, heading frame only.
    heading: Vec<(f64, f64)>,
    control: Control,
    drones: DroneFleet,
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

/// Receives each step's data; the metrics path uses a no-op.
trait Recorder {
    /// Whether `record` needs every follower's data.
    const RECORDS: bool;
    fn record(&mut self, leader: Vec3, st: &StepView<'_>);
}

struct NoRecord;

impl Recorder for NoRecord {
    const RECORDS: bool = false;
    #[inline(always)]
    fn record(&mut self, _leader: Vec3, _st: &StepView<'_>) {}
}

struct FullRecord {
    leader: Vec<Vec3>,
    anchors: Vec<Vec<Vec3>>,
    setpoints: Vec<Vec<Vec3>>,
    positions: Vec<Vec<Vec3>>,
    velocities: Vec<Vec<Vec3>>,
}

impl Recorder for FullRecord {
    const RECORDS: bool = true;
    fn record(&mut self, leader: Vec3, st: &StepView<'_>) {
        self.leader.push(leader);
        let at = |a: &[&[f64]; 3], i: usize| Vec3::new(a[0][i], a[1][i], a[2][i]);
        for i in 0..self.anchors.len() {
            self.anchors[i].push(at(&st.a, i));
            self.setpoints[i].push(at(&st.s, i));
            self.positions[i].push(at(&st.x, i));
            self.velocities[i].push(at(&st.v, i));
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
        self.drones = DroneFleet::new(params, self.config.dt, &vec![Vec3::zeros(); self.n])?;
        self.single = DroneFleet::new(params, self.config.dt, &[Vec3::zeros()])?;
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
        let through = filter.passes_through();
        if self.symmetric(through) {
            if !R::RECORDS {
                return symmetric_metrics(self);
            }
            return self.execute_symmetric(rec);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        self.reset_state(false)?;
        let inv_dt = 1.0 / dt;
        let mut last_dir: Option<Vec3> = None;
        let world = self.heading.is_empty();
        let Self {
            times,
            leader_pos,
            leader_vel,
            leader_speed,
            heading,
            control,
            drones,
            paths,
            buf: b,
            cancel,
            ..
        } = self;
        let aos = |dst: &mut [Vec3], src: [&[f64]; 3]| {
            for (i, d) in dst.iter_mut().enumerate() {
                *d = Vec3::new(src[0][i], src[1][i], src[2][i]);
            }
        };
        for k in 0..steps {
            let t = times[k];
            if CancelToken::stop_at(cancel.as_ref(), k) {
                return Err(SwarmError::Cancelled { t });
            }
            let leader = leader_pos[k];
            // Anchors.
            {
                let [ox, oy, oz] = soa(&b.offsets, n);
                let [ax, ay, az] = b.anchors_soa.each_mut().map(|a| &mut a[..n]);
                if world {
                    for i in 0..n {
                        ax[i] = leader.x + ox[i];
                        ay[i] = leader.y + oy[i];
                        az[i] = leader.z + oz[i];
                    }
                } else {
                    let (c, sn) = heading[k];
                    for i in 0..n {
                        ax[i] = leader.x + (c * ox[i] - sn * oy[i]);
                        ay[i] = leader.y + (sn * ox[i] + c * oy[i]);
                        az[i] = leader.z + oz[i];
                    }
                }
            }
            if noise {
                let [mx, my, mz] = &mut b.measured_soa;
                drones.measure_soa_into(&mut rng, [&mut mx[..], &mut my[..], &mut mz[..]]);
            }
            let (pos, vel, slot) = drones.state_and_slot();
            let meas = if noise { soa(&b.measured_soa, n) } else { pos };
            let anchors = soa(&b.anchors_soa, n);
            // Nominal setpoints, written straight into the drones' latency buffer.
            let [sx, sy, sz] = slot;
            match &*control {
                Control::Impedance(c) => c.displacement.add_to_soa(anchors, [&mut *sx, &mut *sy, &mut *sz]),
                Control::Apf(c) => {
                    aos(&mut b.anchors, anchors);
                    aos(&mut b.measured, meas);
                    c.setpoints(&b.anchors, &b.measured, leader, &mut b.setpoints)?;
                    for (i, p) in b.setpoints.iter().enumerate() {
                        (sx[i], sy[i], sz[i]) = (p.x, p.y, p.z);
                    }
                }
            }
            if !through {
                aos(&mut b.measured, meas);
                aos(&mut b.velocities, vel);
                if k == 0 {
                    b.prev_setpoints.copy_from_slice(&b.measured);
                } else {
                    aos(&mut b.prev_setpoints, soa(&b.acc.prev_sp, n));
                }
                aos(&mut b.setpoints, [&*sx, &*sy, &*sz]);
                let ctx = FilterContext {
                    t,
                    dt,
                    leader_position: leader,
                    positions: &b.measured,
                    velocities: &b.velocities,
                    previous_setpoints: &b.prev_setpoints,
                };
                filter.filter(&ctx, &mut b.setpoints)?;
                for (i, p) in b.setpoints.iter().enumerate() {
                    (sx[i], sy[i], sz[i]) = (p.x, p.y, p.z);
                }
            }
            let st = StepView { x: meas, v: vel, a: anchors, s: [&*sx, &*sy, &*sz] };
            // Metrics of this step.
            let lspeed = leader_speed[k];
            if lspeed > opts.rest_speed {
                last_dir = Some(leader_vel[k] / lspeed);
            }
            // 0·c is 0 for a finite c and NaN otherwise: accumulated branch-free, then a search
            // only on failure. (A huge finite sum can also overflow: the search then finds nothing
            // and the step goes on.)
            let (speed_total, poison) = b.acc.update(k, inv_dt, &st);
            if lspeed <= opts.rest_speed
                && let Some(d) = last_dir
            {
                b.acc.overshoot(d, &st);
            }
            if opts.path_error {
                let [ex, ey, ez] = &mut b.path_err;
                let e = [&mut ex[..n], &mut ey[..n], &mut ez[..n]];
                if world {
                    // One path and one time for all: the errors of every follower in one pass.
                    let off = soa(&b.offsets, n);
                    let w = (t, opts.path_window);
                    paths[0].errors_soa(&mut b.acc.cursor[0], w, meas, off, e, &mut b.path_best[..n]);
                } else {
                    let [e0, e1, e2] = e;
                    for i in 0..n {
                        let x = Vec3::new(meas[0][i], meas[1][i], meas[2][i]);
                        let q = paths[i].nearest(&mut b.acc.cursor[i], t, opts.path_window, x);
                        (e0[i], e1[i], e2[i]) = (x.x - q.x, x.y - q.y, x.z - q.z);
                    }
                }
                b.acc.path.add_soa(soa(&b.path_err, n));
            }
            if opts.per_drone_delay {
                for (i, ((x, y), z)) in vel[0].iter().zip(vel[1]).zip(vel[2]).enumerate() {
                    b.speed_series[i * steps + k] = Vec3::new(*x, *y, *z).norm_squared().sqrt();
                }
            }
            b.mean_speed_series[k] = speed_total / n as f64;
            if poison != 0.0
                && let Some(follower) =
                    (0..n).position(|i| ![st.s[0][i], st.s[1][i], st.s[2][i]].iter().all(|c| c.is_finite()))
            {
                return Err(SwarmError::NonFiniteSetpoint { t, follower });
            }
            if opts.separation {
                b.separation.update_soa(meas, leader);
            }
            rec.record(leader, &st);
            // Advance.
            drones.advance_period();
            if let Control::Impedance(c) = control {
                c.displacement.advance(leader_vel[k]);
            }
        }
        Ok(self.finish_metrics(false))
    }

    /// Whether this run may simulate one drone for all: a star of impedance links gives every
    /// follower the same displacement, so with identical noise-free drones that start at rest on
    /// their anchors, a pass-through filter and world-frame offsets, follower i's state is exactly
    /// a common state shifted by its offset o_i (the drone dynamics and limits are invariant under
    /// translation). One drone then stands for the fleet; only the separations use the offsets.
    /// Rounding differs from simulating each drone (about 1 ulp of the offset per step).
    fn symmetric(&self, through: bool) -> bool {
        through
            && self.heading.is_empty()
            && self.config.drone.noise_std == 0.0
            && matches!(&self.control, Control::Impedance(c) if matches!(c.displacement, Displacement::Star { .. }))
    }

    fn reset_state(&mut self, sym: bool) -> Result<(), SwarmError> {
        let n = self.n;
        if sym {
            self.single.reset(&[self.leader_pos[0]])?;
        } else {
            for i in 0..n {
                self.buf.anchors[i] = self.anchor(i, 0);
            }
            self.drones.reset(&self.buf.anchors)?;
        }
        if let Control::Impedance(c) = &mut self.control {
            c.displacement.reset();
        }
        let b = &mut self.buf;
        b.separation.reset();
        b.acc.reset();
        Ok(())
    }

    fn finish_metrics(&mut self, sym: bool) -> SwarmMetrics {
        let n = self.n;
        let steps = self.steps();
        let dt = self.config.dt;
        let opts = self.config.metrics;
        let max_lag = (opts.max_delay / dt).round() as usize;
        let b = &mut self.buf;
        let mut anchor = ErrorAcc::default();
        let mut path = ErrorAcc::default();
        let mut per_drone = Vec::with_capacity(n);
        let acc = &b.acc;
        let path_on = opts.path_error;
        for f in 0..n {
            // The accumulator standing for follower f.
            let i = if sym { 0 } else { f };
            let a_anchor = acc.anchor.get(i, steps);
            let a_path = if path_on { acc.path.get(i, steps) } else { ErrorAcc::default() };
            anchor.merge(&a_anchor);
            path.merge(&a_path);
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
                anchor: a_anchor.finish(),
                path: a_path.finish(),
                max_speed: acc.speed_max[i],
                mean_speed: acc.speed_sum[i] / steps as f64,
                response_delay: delay,
                overshoot: acc.overshoot[i],
                max_setpoint_speed: acc.sp_speed_max2[i].sqrt(),
                max_setpoint_accel: acc.sp_accel_max2[i].sqrt(),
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

simd_dispatch! {
    /// The symmetric-star run without recording, the widest vector copy the CPU runs (see [`crate::simd`]).
    fn symmetric_metrics(sim: &mut Simulator) -> Result<SwarmMetrics, SwarmError> => Simulator::symmetric_no_record
}

/// Per-axis slices of length n.
#[inline]
fn soa(a: &Axes, n: usize) -> [&[f64]; 3] {
    [&a[0][..n], &a[1][..n], &a[2][..n]]
}

#[cfg(test)]
mod tests;
