//! The stepping core shared by walks and stands: the Dynamixel profile generator of each joint,
//! the physics sub-steps of one command period, and what is read back after them (joint angles,
//! drive torques, foot contacts and forces, body pose).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use swarmgear_model::gait::JointSchedule;
use swarmgear_model::leg::{JointAngles, RobotGeometry};
use swarmgear_model::servo::{JointServos, ServoSpec};
use swarmgear_model::walker::WalkerConfig;

use crate::PhysicsError;
use crate::params::PhysicsParams;
use crate::world::{RobotWorld, build};

/// What the sensors read after one command period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Body-frame origin in the world, m.
    pub position: [f64; 3],
    /// Yaw, roll, pitch, rad.
    pub yaw_roll_pitch: [f64; 3],
    /// The body's up axis in the world.
    pub up: [f64; 3],
    /// Realised joint angles.
    pub joints: [JointAngles; 4],
    /// Drive torques at the last sub-step, N·m, `[leg][joint]`.
    pub torques_nm: [[f64; 3]; 4],
    /// Largest |drive torque| / stall over the period's sub-steps, `[leg][joint]`.
    pub peak_torque_ratio: [[f64; 3]; 4],
    /// Feet touching the floor at the last sub-step.
    pub contact: [bool; 4],
    /// The floor's force on each foot over the last sub-step (world frame: friction in x and y,
    /// the normal force in z), N.
    pub contact_force_n: [[f64; 3]; 4],
    /// Foot pad centres in the world, m.
    pub feet: [[f64; 3]; 4],
    /// Whether the belly touches the floor.
    pub belly_contact: bool,
}

/// What the servos add to each commanded goal before their position loops chase it: the tick
/// grid, and the kinematic walker's tracking noise (`TrackingSettings::noise_std_rad`,
/// `noise_correlation_s`) as a seeded Gauss–Markov error per joint, updated once per command —
/// the encoder and transmission error the dynamics do not produce. Without it a walk is exactly
/// mirror-symmetric whenever its gait is, and such a gait scores zero crosstrack, which no real
/// robot does. Backlash (the gear play) is not modelled here.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GoalErrors {
    pub(crate) quantise: bool,
    pub(crate) noise_std_rad: f64,
    pub(crate) noise_correlation_s: f64,
    pub(crate) seed: u64,
}

impl GoalErrors {
    /// Goals exactly as commanded.
    pub(crate) fn none() -> Self {
        Self { quantise: false, noise_std_rad: 0.0, noise_correlation_s: 0.0, seed: 0 }
    }

    /// The walker's tracking settings and seed.
    pub(crate) fn of(cfg: &WalkerConfig) -> Self {
        Self {
            quantise: cfg.tracking.quantise,
            noise_std_rad: cfg.tracking.noise_std_rad,
            noise_correlation_s: cfg.tracking.noise_correlation_s,
            seed: cfg.seed,
        }
    }
}

/// The per-joint goal noise in use.
struct GoalNoise {
    rng: ChaCha8Rng,
    /// AR(1) coefficient over one command period.
    decay: f64,
    std_rad: f64,
    state: [[f64; 3]; 4],
}

/// A robot on its floor with its servo setpoints.
pub(crate) struct Sim {
    rw: RobotWorld,
    /// Profile setpoint of each joint (what the position loop chases), rad.
    setpoint: [[f64; 3]; 4],
    profile_speed_rad_s: f64,
    quantise: Option<[ServoSpec; 3]>,
    noise: Option<GoalNoise>,
    dt: f64,
    substeps: usize,
    steps: usize,
}

impl Sim {
    /// Build the robot on `q0` with its feet on the floor and the period split into sub-steps.
    // The inputs are the kinematic walker's, passed through as they are; no bundle would help.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        robot: &RobotGeometry,
        servos: &JointServos,
        params: &PhysicsParams,
        q0: &[JointAngles; 4],
        yaw0: f64,
        command_period_s: f64,
        profile_speed_rad_s: f64,
        errors: GoalErrors,
    ) -> Result<Self, PhysicsError> {
        params.validate()?;
        if !command_period_s.is_finite() || command_period_s <= 0.0 {
            return Err(PhysicsError::Config { field: "command_period_s", value: command_period_s });
        }
        if !profile_speed_rad_s.is_finite() || profile_speed_rad_s <= 0.0 {
            return Err(PhysicsError::Config { field: "profile speed", value: profile_speed_rad_s });
        }
        // The body frame stands as high as the lowest foot sits below it, plus the pad radius.
        let lowest = (0..4)
            .map(|leg| robot.foot_position(leg, &q0[leg]).map(|p| p.z))
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        let z0 = -lowest + params.foot_radius_m;
        let rw = build(robot, servos, params, q0, z0, yaw0)?;
        let substeps = (command_period_s / params.max_dt_s - 1e-9).ceil().max(1.0) as usize;
        let dt = command_period_s / substeps as f64;
        let setpoint = q0.map(|q| q.to_array());
        let noise = (errors.noise_std_rad > 0.0).then(|| GoalNoise {
            rng: ChaCha8Rng::seed_from_u64(errors.seed),
            decay: if errors.noise_correlation_s > 0.0 {
                (-command_period_s / errors.noise_correlation_s).exp()
            } else {
                0.0
            },
            std_rad: errors.noise_std_rad,
            state: [[0.0; 3]; 4],
        });
        Ok(Self {
            rw,
            setpoint,
            profile_speed_rad_s,
            quantise: errors.quantise.then_some([servos.alpha, servos.beta, servos.gamma]),
            noise,
            dt,
            substeps,
            steps: 0,
        })
    }

    /// Physics steps taken so far.
    pub(crate) fn steps(&self) -> usize {
        self.steps
    }

    /// Physics time step, s.
    pub(crate) fn dt(&self) -> f64 {
        self.dt
    }

    /// Run one command period with goal positions `goals`; the profile generator moves each
    /// setpoint towards its goal at the profile velocity, as the servo's firmware does.
    // (leg, joint) index goals, setpoints, drives and the world's joints alike.
    #[allow(clippy::needless_range_loop)]
    pub(crate) fn period(&mut self, goals: &[JointAngles; 4]) -> Result<Reading, PhysicsError> {
        let mut goal = goals.map(|q| q.to_array());
        if let Some(specs) = &self.quantise {
            for g in &mut goal {
                for j in 0..3 {
                    g[j] = specs[j].quantise(g[j])?;
                }
            }
        }
        if let Some(n) = &mut self.noise {
            let innovation = n.std_rad * (1.0 - n.decay * n.decay).sqrt();
            for (g, e) in goal.iter_mut().zip(&mut n.state) {
                for j in 0..3 {
                    let w: f64 = StandardNormal.sample(&mut n.rng);
                    e[j] = n.decay * e[j] + innovation * w;
                    g[j] += e[j];
                }
            }
        }
        let max_move = self.profile_speed_rad_s * self.dt;
        let mut peak = [[0.0f64; 3]; 4];
        let mut torques = [[0.0; 3]; 4];
        for _ in 0..self.substeps {
            for leg in 0..4 {
                for j in 0..3 {
                    let sp = &mut self.setpoint[leg][j];
                    *sp += (goal[leg][j] - *sp).clamp(-max_move, max_move);
                    self.rw.command(leg, j, *sp);
                }
            }
            self.rw.step(self.dt)?;
            self.steps += 1;
            for leg in 0..4 {
                for j in 0..3 {
                    let tau = self.rw.drive_torque(leg, j);
                    torques[leg][j] = tau;
                    peak[leg][j] = peak[leg][j].max(tau.abs() / self.rw.drives[j].max_torque_nm);
                }
            }
        }
        Ok(self.read(torques, peak))
    }

    fn read(&self, torques_nm: [[f64; 3]; 4], peak_torque_ratio: [[f64; 3]; 4]) -> Reading {
        let (position, yaw_roll_pitch, up) = self.rw.body_pose();
        let mut joints = [JointAngles::default(); 4];
        let mut contact = [false; 4];
        let mut contact_force_n = [[0.0; 3]; 4];
        let mut feet = [[0.0; 3]; 4];
        for leg in 0..4 {
            let a = [0, 1, 2].map(|j| self.rw.joint_state(leg, j).0);
            joints[leg] = JointAngles::from_array(a);
            (contact[leg], contact_force_n[leg]) = self.rw.foot_contact(leg);
            feet[leg] = self.rw.foot_position(leg);
        }
        Reading {
            position,
            yaw_roll_pitch,
            up,
            joints,
            torques_nm,
            peak_torque_ratio,
            contact,
            contact_force_n,
            feet,
            belly_contact: self.rw.belly_contact(),
        }
    }
}

/// The first command of a schedule (the standing pose the walk starts from).
pub(crate) fn first_command(schedule: &JointSchedule) -> Result<[JointAngles; 4], PhysicsError> {
    schedule.joints.first().copied().ok_or(PhysicsError::Config { field: "schedule length", value: 0.0 })
}
