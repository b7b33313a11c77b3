//! The robot on its floor: the [`Tree`](crate::tree::Tree) built from the model's geometry and the
//! physics parameters, its servo goals, and the step that finds the foot and belly contacts,
//! solves drives and contacts ([`crate::solver`]) and integrates. Everything the walker reads back
//! (joint angles and speeds, drive torques, contacts and forces, body pose, feet) comes from here.

use nalgebra::{Matrix3, Unit, UnitQuaternion, Vector3};
use swarmgear_model::leg::{JointAngles, RobotGeometry};
use swarmgear_model::servo::JointServos;

use crate::PhysicsError;
use crate::params::{JointDrive, PhysicsParams};
use crate::solver::{self, Contact, ContactSettings, DRIVES, Drive, Workspace};
use crate::tree::{Link, State, Tree, VecN, box_inertia, rod_inertia};

/// Radius of the links' solid-cylinder inertia, m (a Dynamixel bracket is about 30 mm across).
const LINK_RADIUS_M: f64 = 0.015;
/// A link lighter than this gets this mass (a massless link has no inertia to integrate), kg.
const MIN_LINK_MASS_KG: f64 = 1e-3;
/// Gap below which a point is handed to the solver as a contact, m: wider than any point moves
/// towards the floor in one step, so no contact is found late.
const CONTACT_MARGIN_M: f64 = 0.005;
/// The solver stops sweeping when no impulse moves by more than this, N·s.
const SOLVER_TOLERANCE_N_S: f64 = 1e-9;

/// The robot, its state and its servo goals.
#[derive(Debug)]
pub(crate) struct RobotWorld {
    tree: Tree,
    state: State,
    /// Drive of α, β, γ (all legs alike).
    pub(crate) drives: [JointDrive; 3],
    /// Goal of each joint's position loop, rad, leg by leg.
    goals: [f64; 12],
    /// Foot pad centre in the forearm's frame, per leg.
    foot_local: [Vector3<f64>; 4],
    foot_radius_m: f64,
    /// The body box's corners in the body frame.
    belly_corners: [Vector3<f64>; 8],
    contact: ContactSettings,
    max_sweeps: usize,
    /// Impulses of the last step: the drives, and the contact points — pads 0–3, belly corners
    /// 4–11 (zero where there was no contact).
    drive_impulse: [f64; DRIVES],
    contact_impulse: [Vector3<f64>; CONTACT_POINTS],
    /// Length of the last step, s.
    last_dt: f64,
    /// The step's candidate contacts and the solver's buffers, kept between steps.
    contacts: Vec<Contact>,
    workspace: Workspace,
}

/// Points that can touch the floor: four pads and the belly's eight corners.
const CONTACT_POINTS: usize = 12;

/// Build the robot standing on `q0` with its body-frame origin at height `z0` and yaw `yaw0`.
pub(crate) fn build(
    robot: &RobotGeometry,
    servos: &JointServos,
    params: &PhysicsParams,
    q0: &[JointAngles; 4],
    z0: f64,
    yaw0: f64,
) -> Result<RobotWorld, PhysicsError> {
    let leg = &robot.leg;
    let drives = [
        JointDrive::of(&servos.alpha, params),
        JointDrive::of(&servos.beta, params),
        JointDrive::of(&servos.gamma, params),
    ];
    let mut legs = Vec::with_capacity(4);
    let mut foot_local = [Vector3::zeros(); 4];
    for (i, &phi) in robot.mount_yaw_rad.iter().enumerate() {
        let (s, c) = phi.sin_cos();
        let out_dir = Vector3::new(c, s, 0.0);
        let out = |d: f64| out_dir * d;
        let pitch = Unit::new_normalize(Vector3::new(s, -c, 0.0));
        // Each link's mass on the segment from its proximal joint outward, centre at mid-length
        // as `leg`'s static model assumes.
        let link = |length: f64, mass: f64, axis: Unit<Vector3<f64>>, origin: Vector3<f64>| {
            let mass_kg = mass.max(MIN_LINK_MASS_KG);
            Link {
                mass_kg,
                com: out(0.5 * length),
                inertia: rod_inertia(mass_kg, LINK_RADIUS_M, length, &out_dir),
                axis,
                origin,
            }
        };
        legs.push([
            link(leg.shoulder_m, leg.shoulder_mass_kg, Vector3::z_axis(), out(robot.mount_radius_m)),
            link(leg.upper_arm_m, leg.upper_arm_mass_kg, pitch, out(leg.shoulder_m)),
            link(leg.forearm_m, leg.forearm_mass_kg, pitch, out(leg.upper_arm_m)),
        ]);
        foot_local[i] = out(leg.contact_forearm_m());
    }
    let legs: [[Link; 3]; 4] =
        legs.try_into().map_err(|_| PhysicsError::Config { field: "legs", value: 0.0 })?;
    let h = params.body_half_extents_m;
    let tree = Tree {
        body_mass_kg: robot.body_mass_kg,
        body_inertia: box_inertia(robot.body_mass_kg, h),
        legs,
        armature: drives.map(|d| d.armature_kg_m2),
        gravity: Vector3::new(0.0, 0.0, -robot.gravity_m_s2),
    };
    let mut joints = [0.0; 12];
    for (l, q) in q0.iter().enumerate() {
        joints[3 * l..3 * l + 3].copy_from_slice(&q.to_array());
    }
    let state = State {
        position: Vector3::new(0.0, 0.0, z0),
        rotation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw0),
        velocity: VecN::zeros(),
        joints,
    };
    let corner = |k: usize| {
        let sign = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
        Vector3::new(sign(1) * h[0], sign(2) * h[1], sign(4) * h[2])
    };
    Ok(RobotWorld {
        tree,
        state,
        drives,
        goals: joints,
        foot_local,
        foot_radius_m: params.foot_radius_m,
        belly_corners: std::array::from_fn(corner),
        contact: ContactSettings {
            friction: params.friction,
            restitution: params.restitution,
            ..ContactSettings::default()
        },
        max_sweeps: params.solver_iterations,
        drive_impulse: [0.0; DRIVES],
        contact_impulse: [Vector3::zeros(); CONTACT_POINTS],
        last_dt: 0.0,
        contacts: Vec::with_capacity(CONTACT_POINTS),
        workspace: Workspace::default(),
    })
}

impl RobotWorld {
    /// Command joint `j` of `leg` to `goal_rad` (the servo's profile setpoint).
    pub(crate) fn command(&mut self, leg: usize, j: usize, goal_rad: f64) {
        self.goals[3 * leg + j] = goal_rad;
    }

    /// Advance by `dt` seconds.
    pub(crate) fn step(&mut self, dt: f64) -> Result<(), PhysicsError> {
        self.step_with(dt, None)
    }

    /// Advance by `dt` seconds; `forced = Some(k)` hands the solver the first k of the twelve
    /// contact points (four pads, eight belly corners) whatever their gaps, to measure how a step's
    /// cost grows with the contact count (a point above the floor gets no impulse).
    fn step_with(&mut self, dt: f64, forced: Option<usize>) -> Result<(), PhysicsError> {
        let frames = self.tree.frames(&self.state);
        let mass = self.tree.mass_matrix(&frames);
        let bias = self.tree.bias_forces(&self.state, &frames);
        let Some(h_inv) = Tree::inverse_mass_matrix(&mass) else {
            return Err(PhysicsError::Config { field: "mass matrix (not positive definite)", value: 0.0 });
        };
        let nu = self.state.velocity;
        let nu_free = nu - h_inv * bias * dt;

        let drives: [Drive; DRIVES] = std::array::from_fn(|d| {
            let drive = &self.drives[d % 3];
            Drive {
                dof: 6 + d,
                error: self.goals[d] - self.state.joints[d],
                stiffness: drive.stiffness_nm_rad,
                damping: drive.damping_nm_s_rad,
                max_torque: drive.max_torque_nm,
            }
        });
        // Candidate contacts: the four pads' lowest points, then the belly's corners, each
        // warm-started from its last impulse.
        self.contacts.clear();
        for leg in 0..4 {
            let centre = frames.point(leg, 2, &self.foot_local[leg]);
            let gap = centre.z - self.foot_radius_m;
            if forced.map_or(gap < CONTACT_MARGIN_M, |k| leg < k) {
                let point = centre - Vector3::z() * self.foot_radius_m;
                let jacobian = frames.point_jacobian(Some((leg, 2)), &point);
                self.contacts.push(Contact { owner: leg, gap, jacobian, impulse: self.contact_impulse[leg] });
            }
        }
        for (k, corner) in self.belly_corners.iter().enumerate() {
            let point = frames.body_point(corner);
            if forced.map_or(point.z < CONTACT_MARGIN_M, |n| 4 + k < n) {
                let jacobian = frames.point_jacobian(None, &point);
                let impulse = self.contact_impulse[4 + k];
                self.contacts.push(Contact { owner: 4 + k, gap: point.z, jacobian, impulse });
            }
        }
        let velocity = solver::solve(
            dt,
            &nu,
            &nu_free,
            &h_inv,
            &drives,
            &mut self.drive_impulse,
            &mut self.contacts,
            &self.contact,
            self.max_sweeps,
            SOLVER_TOLERANCE_N_S,
            &mut self.workspace,
        );
        self.contact_impulse = [Vector3::zeros(); CONTACT_POINTS];
        for c in &self.contacts {
            self.contact_impulse[c.owner] = c.impulse;
        }
        // Semi-implicit Euler: positions move with the new velocity.
        let s = &mut self.state;
        s.velocity = velocity;
        s.position += s.body_linear() * dt;
        s.rotation = UnitQuaternion::from_scaled_axis(s.body_angular() * dt) * s.rotation;
        for (q, rate) in s.joints.iter_mut().zip(s.velocity.iter().skip(6)) {
            *q += rate * dt;
        }
        self.last_dt = dt;
        if !s.velocity.iter().all(|v| v.is_finite()) {
            return Err(PhysicsError::Config { field: "state (diverged)", value: f64::NAN });
        }
        Ok(())
    }

    /// Angle and speed of joint `j` of `leg`, rad and rad/s.
    pub(crate) fn joint_state(&self, leg: usize, j: usize) -> (f64, f64) {
        let d = 3 * leg + j;
        (self.state.joints[d], self.state.velocity[6 + d])
    }

    /// The torque joint `j` of `leg`'s drive applied over the last step, N·m.
    pub(crate) fn drive_torque(&self, leg: usize, j: usize) -> f64 {
        if self.last_dt > 0.0 { self.drive_impulse[3 * leg + j] / self.last_dt } else { 0.0 }
    }

    /// Body pose: position (m), (yaw, roll, pitch) (rad), and the body's up axis in the world.
    pub(crate) fn body_pose(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let r = self.state.rotation;
        let (roll, pitch, yaw) = r.euler_angles();
        let up: Matrix3<f64> = r.to_rotation_matrix().into_inner();
        let t = self.state.position;
        ([t.x, t.y, t.z], [yaw, roll, pitch], [up[(0, 2)], up[(1, 2)], up[(2, 2)]])
    }

    /// World position of foot `leg`'s pad centre, m.
    pub(crate) fn foot_position(&self, leg: usize) -> [f64; 3] {
        let p = self.tree.frames(&self.state).point(leg, 2, &self.foot_local[leg]);
        [p.x, p.y, p.z]
    }

    /// Whether foot `leg` carried load over the last step, and the floor's force on it (world
    /// frame: friction in x, y and the normal force in z), N.
    pub(crate) fn foot_contact(&self, leg: usize) -> (bool, [f64; 3]) {
        let f = self.contact_impulse[leg];
        if f.z > 0.0 && self.last_dt > 0.0 {
            let f = f / self.last_dt;
            (true, [f.x, f.y, f.z])
        } else {
            (false, [0.0; 3])
        }
    }

    /// Whether the belly touched the floor over the last step.
    pub(crate) fn belly_contact(&self) -> bool {
        self.contact_impulse[4..].iter().any(|f| f.z > 0.0)
    }
}

/// A robot standing on the paper's pose whose every step hands the solver `contacts` (0–12)
/// contact points: the benchmark of step cost against contact count (`benches/physics_walk.rs`).
#[doc(hidden)]
#[derive(Debug)]
pub struct ContactCountBench {
    world: RobotWorld,
    contacts: usize,
    dt: f64,
}

impl ContactCountBench {
    /// The robot of `cfg` standing on β_init 45°, stepping by the default step.
    pub fn new(cfg: &swarmgear_model::walker::WalkerConfig, contacts: usize) -> Result<Self, PhysicsError> {
        let params = PhysicsParams::default();
        let pose = [cfg.robot.leg.standing_pose(45f64.to_radians()); 4];
        let lowest = cfg.robot.foot_position(0, &pose[0])?.z;
        let world = build(&cfg.robot, &cfg.servos, &params, &pose, -lowest + params.foot_radius_m, 0.0)?;
        Ok(Self { world, contacts: contacts.min(12), dt: params.max_dt_s })
    }

    /// One physics step.
    pub fn step(&mut self) -> Result<(), PhysicsError> {
        self.world.step_with(self.dt, Some(self.contacts))
    }
}

#[cfg(test)]
impl RobotWorld {
    /// The tree and its state, for tests of the dynamics alone.
    pub(crate) fn into_parts(self) -> (Tree, State) {
        (self.tree, self.state)
    }
}
