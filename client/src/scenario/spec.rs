//! The scenario file's raw shape: what a person writes, key for key. Every table rejects unknown
//! keys; every optional field falls back to the model's documented default. Angles are in degrees
//! where the key ends in `_deg`, everything else SI.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The whole file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Scenario name (default: the file stem).
    pub name: Option<String>,
    /// Free-form description.
    pub description: Option<String>,
    /// Master seed of every random stream. Default 0.
    pub seed: Option<u64>,
    /// The leader's trajectory.
    pub leader: Option<LeaderSpec>,
    /// Followers: topology, offsets, frame.
    pub formation: Option<FormationSpec>,
    /// Formation controller. Default impedance with the paper's M, D, K and K_v = −12.
    pub controller: Option<ControllerSpec>,
    /// Follower drone model.
    pub drone: Option<DroneSpec>,
    /// QP safety filter and drone-schedule limits.
    pub safety: Option<SafetySpec>,
    /// Simulation settings.
    pub simulation: Option<SimulationSpec>,
    /// Leader robot geometry and servos.
    pub robot: Option<RobotSpec>,
    /// Gait of the walking leader.
    pub gait: Option<GaitSpec>,
    /// Walker simulation (servo imperfections, sway).
    pub walker: Option<WalkerSpec>,
    /// Formation-slot placement.
    pub place: Option<PlaceSpec>,
    /// Tuning budget, bounds and weights.
    pub tune: Option<TuneSpec>,
}

/// `[leader]`: a generator and its parameters.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeaderSpec {
    /// `paper_square`, `line`, `waypoints`, `lawnmower`, `samples`, `csv` or `walk` (the body path of
    /// the walking leader of `[gait]`).
    pub generator: String,
    /// line: start point, m.
    pub start: Option<[f64; 3]>,
    /// line: end point, m.
    pub end: Option<[f64; 3]>,
    /// waypoints: the points, m.
    pub points: Option<Vec<[f64; 3]>>,
    /// lawnmower: first corner, m. Default (0, 0, 1).
    pub origin: Option<[f64; 3]>,
    /// lawnmower: lane length along x, m. Default 4.
    pub length: Option<f64>,
    /// lawnmower: extent along y, m. Default 2.
    pub width: Option<f64>,
    /// lawnmower: lane spacing, m. Default 0.5.
    pub lane_spacing: Option<f64>,
    /// samples: inline `[t, x, y, z]` or `[t, x, y, z, yaw]` rows.
    pub samples: Option<Vec<Vec<f64>>>,
    /// csv: file of `t,x,y,z[,yaw]` rows (header optional), relative to the scenario file.
    pub path: Option<String>,
    /// walk: height added to the walking body's path, m. Default 0.
    pub altitude: Option<f64>,
    /// Speed profile of line / waypoints / lawnmower.
    pub profile: Option<ProfileSpec>,
    /// Standard deviation of the error in the leader's measured position per axis, m (motion
    /// capture, an on-board estimate, a walking leader's sway); the setpoints and links use the
    /// measured leader, the metrics the true one. Default 0 (perfectly measured).
    pub measurement_noise_std: Option<f64>,
    /// Correlation time of that error, s (> 0). Default 0.1.
    pub measurement_noise_correlation_s: Option<f64>,
}

/// `[leader.profile]`: the trapezoidal speed profile.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileSpec {
    /// Cruise speed, m/s. Default 0.65.
    pub v_max: Option<f64>,
    /// Acceleration, m/s². Default 0.8.
    pub a_max: Option<f64>,
    /// Rest at each waypoint, s. Default 3.
    pub dwell: Option<f64>,
    /// Sampling period, s. Default 0.025.
    pub period: Option<f64>,
}

/// `[formation]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FormationSpec {
    /// `star`, `ring`, `tree` or `custom`. Default star.
    pub topology: Option<String>,
    /// custom: links `[a, b]` between agents (leader = 0, followers 1..=n).
    pub edges: Option<Vec<[usize; 2]>>,
    /// Explicit offsets from the leader, m (one per follower).
    pub offsets: Option<Vec<[f64; 3]>>,
    /// Template instead of explicit offsets: `circle`, `line` or `grid`.
    pub shape: Option<String>,
    /// Template: number of followers.
    pub count: Option<usize>,
    /// circle: radius, m.
    pub radius: Option<f64>,
    /// circle: angle of the first follower, degrees from +x. Default 90.
    pub start_deg: Option<f64>,
    /// line / grid: spacing, m.
    pub spacing: Option<f64>,
    /// grid: columns (along x). Default ceil(sqrt(count)).
    pub columns: Option<usize>,
    /// Template: height of every offset above the leader, m. Default 0.
    pub altitude: Option<f64>,
    /// `world` or `leader_heading`. Default world.
    pub frame: Option<String>,
}

/// `[controller]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// `impedance` or `apf`. Default impedance.
    pub kind: Option<String>,
    /// impedance: virtual mass M, kg. Default 1.9.
    pub m: Option<f64>,
    /// impedance: damping D, N·s/m. Default 12.6 (or 2·sqrt(M K) with `critical = true`).
    pub d: Option<f64>,
    /// impedance: stiffness K, N/m. Default 20.88.
    pub k: Option<f64>,
    /// impedance: force per leader speed K_v, N·s/m. Default −12.
    pub kv: Option<f64>,
    /// impedance: set D for ζ = 1. Default false.
    pub critical: Option<bool>,
    /// apf: attraction gain, 1/s. Default 1.
    pub k_att: Option<f64>,
    /// apf: repulsion gain, m³/s. Default 0.02.
    pub k_rep: Option<f64>,
    /// apf: repulsion range, m. Default 0.5.
    pub d0: Option<f64>,
    /// apf: velocity saturation, m/s. Default 0.5.
    pub v_max: Option<f64>,
}

/// `[drone]`: the follower model of SPEC §4.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DroneSpec {
    /// ω_d, rad/s. Default 3.8.
    pub omega: Option<f64>,
    /// ζ_d. Default 0.6.
    pub zeta: Option<f64>,
    /// Setpoint latency, s. Default 0.05.
    pub latency: Option<f64>,
    /// Speed limit, m/s. Default 1.
    pub v_max: Option<f64>,
    /// Acceleration limit, m/s². Default 4.
    pub a_max: Option<f64>,
    /// Position noise per axis, m. Default 0.
    pub noise_std: Option<f64>,
    /// Integration sub-steps. Default 1.
    pub substeps: Option<usize>,
    /// Setpoint-velocity feed-forward gain k, dimensionless, in [0, 2] (outside SPEC §4). Default 0:
    /// SPEC §4's model.
    pub velocity_feedforward: Option<f64>,
    /// A cascaded follower model file (`calibrate drones --family cascade --model-out`), relative
    /// to the scenario: every follower flies its pooled fit instead of SPEC §4's loop (the SPEC
    /// keys above then only set `noise_std` and the tuner's v_max/a_max limits). Default none.
    pub model: Option<String>,
    /// A cascaded model file with per-log fits (`--members`): formation tuning optimises a risk
    /// measure over fleets sampled from them (`[tune] risk`); a plain simulation flies follower i
    /// on member i (mod count). Default none.
    pub ensemble: Option<String>,
    /// Add the model file's fitted residual (a Gauss–Markov disturbance per axis, its correlation
    /// time included) to every follower's position. Needs `model` or `ensemble`. Default false.
    pub realistic_noise: Option<bool>,
}

/// `[safety]`: the per-step QP safety filter and the schedule limits.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetySpec {
    /// Run the QP filter in the loop. Default true when the section is present.
    pub filter: Option<bool>,
    /// Minimum separation, m. Default 0.3.
    pub d_min: Option<f64>,
    /// Extra margin for tracking error, m. Default 0.1.
    pub tracking_margin: Option<f64>,
    /// Pair range, m. Default 2.
    pub pair_range: Option<f64>,
    /// Barrier rate, 1/s. Default 1.
    pub barrier_rate: Option<f64>,
    /// Setpoint speed limit, m/s. Default 1.
    pub v_max: Option<f64>,
    /// Clearance kept from the leader, m. Default 0.3 (`leader = false` drops the leader set).
    pub leader_clearance: Option<f64>,
    /// Keep clear of the leader. Default true.
    pub leader: Option<bool>,
    /// Geofence box corner, m.
    pub geofence_min: Option<[f64; 3]>,
    /// Geofence box corner, m.
    pub geofence_max: Option<[f64; 3]>,
    /// How each step is solved: `decomposed` (the centralised optimum, per cluster of conflicting
    /// followers) or `decentralized` (each follower its own problem, every pair's margin split in
    /// halves: the same guarantee, far cheaper on large swarms). Default decomposed.
    pub strategy: Option<String>,
}

/// `[simulation]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSpec {
    /// Control period, s. Default: the leader's sampling period (0.025 for the generators).
    pub dt: Option<f64>,
    /// Per-follower response delays (costs memory on big swarms). Default true.
    pub per_drone_delay: Option<bool>,
    /// Planned-path errors. Default true.
    pub path_error: Option<bool>,
}

/// `[robot]`: the leader's geometry (paper Table 1) and servos.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// l_SH, m. Default 0.093.
    pub shoulder: Option<f64>,
    /// l_UA, m. Default 0.154.
    pub upper_arm: Option<f64>,
    /// l_FA, m. Default 0.206.
    pub forearm: Option<f64>,
    /// Foot offset along the forearm, m. Default 0.
    pub foot_offset: Option<f64>,
    /// Shoulder-axis distance from the body centre, m. Default 0.12.
    pub mount_radius: Option<f64>,
    /// Mount yaws of legs 0–3, degrees. Default 45, 135, 225, 315.
    pub mount_yaw_deg: Option<[f64; 4]>,
    /// Body mass without legs, kg. Default 2.5.
    pub body_mass: Option<f64>,
    /// Shoulder-yaw servo: `MX-106`, `MX-64`, `MX-28`, `AX-12`. Default MX-28.
    pub servo_alpha: Option<String>,
    /// Upper-arm servo. Default MX-106.
    pub servo_beta: Option<String>,
    /// Forearm servo. Default MX-64.
    pub servo_gamma: Option<String>,
}

/// `[gait]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitSpec {
    /// 1 (trot) or 2 (shoulder-rotation step). Default 2.
    #[serde(rename = "type")]
    pub gait_type: Option<u8>,
    /// β_init, degrees. Default 45.
    pub beta_init_deg: Option<f64>,
    /// Servo speed, degrees/s. Default 45.
    pub servo_speed_deg_s: Option<f64>,
    /// Command period, s. Default 0.025.
    pub command_period: Option<f64>,
    /// Number of steps (exclusive with `distance`). Default 6 (type 2) / 8 (type 1).
    pub steps: Option<usize>,
    /// Walk at least this far, m (sets the steps).
    pub distance: Option<f64>,
    /// type 1: s. Default 0.9.
    pub stance_start_fraction: Option<f64>,
    /// type 1: m. Default 0.8.
    pub stroke_fraction: Option<f64>,
    /// type 1: c. Default 0.7.
    pub spiral_compression: Option<f64>,
    /// type 2: α_max, degrees. Default 30.
    pub alpha_max_deg: Option<f64>,
    /// type 2: swing height, m. Default 0.03.
    pub swing_height: Option<f64>,
    /// type 2: `paper_xi` or `exact_ik`. Default paper_xi.
    pub compensation: Option<String>,
    /// type 2: rest after each step, s. Default 0.
    pub dwell: Option<f64>,
}

/// `[walker]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WalkerSpec {
    /// `true` for an ideal robot (no noise, backlash, quantisation, sway). Default false.
    pub ideal: Option<bool>,
    /// Allowed fraction of stall torque. Default 0.8.
    pub torque_margin: Option<f64>,
    /// Servo tracking noise, degrees. Default 0.2.
    pub noise_std_deg: Option<f64>,
    /// Gear backlash, degrees. Default 0.3.
    pub backlash_deg: Option<f64>,
    /// Simulate platform sway. Default true.
    pub sway: Option<bool>,
    /// Which walker simulates the walk: `kinematic` (least-squares stance, fast) or `physics`
    /// (rigid bodies with foot friction and Dynamixel position loops). Default kinematic.
    pub fidelity: Option<String>,
    /// Physics walker only: foot–floor Coulomb friction. Default 0.6 (rubber on a lab floor).
    pub friction: Option<f64>,
}

/// `[place]`: formation-slot placement (SPEC §5).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaceSpec {
    /// Minimum slot separation, m. Default 0.4.
    pub d_min: Option<f64>,
    /// Neighbourhood for separation rows, m. Default 2.
    pub neighbourhood: Option<f64>,
    /// Maximum range from the leader, m. Default 5.
    pub max_range: Option<f64>,
    /// Altitude bounds `[z_min, z_max]`, m.
    pub altitude: Option<[f64; 2]>,
    /// Keep-out half-spaces `normal · p ≤ offset`: `[nx, ny, nz, offset]`.
    pub keep_in: Option<Vec<[f64; 4]>>,
    /// Leader position for the placement, m. Default the leader's start.
    pub leader: Option<[f64; 3]>,
}

/// `[tune]`: what the tuners get. Bound and weight names are the tuner's parameter and term names.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneSpec {
    /// Objective evaluations (simulations) allowed. Default: the tuner's.
    pub evaluations: Option<usize>,
    /// Independent starts. Default: the tuner's.
    pub starts: Option<usize>,
    /// Formation: evaluations of the paper's-set comparison (0 disables it). Default 40.
    pub reference_evaluations: Option<usize>,
    /// Parameter bounds `name = [min, max]`.
    pub bounds: Option<BTreeMap<String, [f64; 2]>>,
    /// Objective weights `name = w`.
    pub weights: Option<BTreeMap<String, f64>>,
    /// Gait types to tune (`[1, 2]`). Default both.
    pub gaits: Option<Vec<u8>>,
    /// Formation over `[drone] ensemble`: `mean`, `worst` or `cvar`. Default `mean`.
    pub risk: Option<String>,
    /// CVaR level α in [0, 1) (the mean of the worst ⌈(1 − α)·samples⌉ fleets). Default 0.75.
    pub risk_alpha: Option<f64>,
    /// Fleets sampled from the ensemble per evaluation. Default 8.
    pub ensemble_samples: Option<usize>,
    /// Gait: re-rank the kinematic search's best K distinct candidates with the physics walker
    /// (0..=64; needs the kinematic `[walker] fidelity`). Default 0.
    pub physics_rerank: Option<usize>,
}
