//! The robot as a rapier3d multibody: a free-floating body box with four chains shoulder → upper
//! arm → forearm on revolute joints (reduced coordinates, so the joints cannot drift apart), a
//! spherical rubber pad at each forearm tip, and a fixed floor. Conversion between model's f64
//! nalgebra types and rapier's f32 glam types happens here and nowhere else.
//!
//! # Frames
//!
//! Every link's local frame is the body frame of `swarmgear_model::leg` at the zero joint pose,
//! moved to the link's proximal joint: so the revolute axes are written once in body coordinates
//! (α about z; β and γ about the mount frame's −y, which raises the link for a positive angle, as
//! in `leg`), and a joint coordinate in rapier *is* the model's joint angle.

use rapier3d::prelude::*;
use swarmgear_model::leg::{JointAngles, RobotGeometry};
use swarmgear_model::servo::JointServos;

use crate::PhysicsError;
use crate::params::{JointDrive, PhysicsParams};

/// Collision group of the floor.
const FLOOR: Group = Group::GROUP_1;
/// Collision group of the feet and the belly (they touch the floor, never each other).
const ROBOT: Group = Group::GROUP_2;

/// The rapier world and the handles the walker needs.
pub(crate) struct RobotWorld {
    pub(crate) world: PhysicsWorld,
    pub(crate) body: RigidBodyHandle,
    pub(crate) belly: ColliderHandle,
    pub(crate) floor: ColliderHandle,
    /// Per leg: the joint handles of α, β, γ (each is the handle of the child link's body).
    pub(crate) joints: [[MultibodyJointHandle; 3]; 4],
    /// Per leg: the forearm body and its foot collider.
    pub(crate) forearms: [RigidBodyHandle; 4],
    pub(crate) feet: [ColliderHandle; 4],
    /// Drive of α, β, γ (all legs alike).
    pub(crate) drives: [JointDrive; 3],
    /// Foot centre in the forearm's local frame, per leg.
    pub(crate) foot_local: [Vector; 4],
}

fn v(x: f64, y: f64, z: f64) -> Vector {
    Vector::new(x as f32, y as f32, z as f32)
}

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
    let mut world = PhysicsWorld::new();
    world.gravity = v(0.0, 0.0, -robot.gravity_m_s2);
    let ip = &mut world.integration_parameters;
    ip.num_solver_iterations = params.solver_iterations;

    // The floor: a thick fixed slab whose top face is z = 0.
    let floor = world.insert_collider(
        ColliderBuilder::cuboid(50.0, 50.0, 0.5)
            .translation(v(0.0, 0.0, -0.5))
            .friction(params.friction as f32)
            .restitution(params.restitution as f32)
            .friction_combine_rule(CoefficientCombineRule::Min)
            .restitution_combine_rule(CoefficientCombineRule::Min)
            .collision_groups(InteractionGroups::new(FLOOR, ROBOT, InteractionTestMode::And)),
        None,
    );

    let [hx, hy, hz] = params.body_half_extents_m;
    let root = world.insert_body(
        RigidBodyBuilder::dynamic()
            .pose(Pose::from_parts(v(0.0, 0.0, z0), Rotation::from_rotation_z(yaw0 as f32)))
            .can_sleep(false),
    );
    let belly = world.insert_collider(
        ColliderBuilder::cuboid(hx as f32, hy as f32, hz as f32)
            .mass(robot.body_mass_kg as f32)
            .friction(params.friction as f32)
            .collision_groups(InteractionGroups::new(ROBOT, FLOOR, InteractionTestMode::And)),
        Some(root),
    );

    let drives = [
        JointDrive::of(&servos.alpha, params),
        JointDrive::of(&servos.beta, params),
        JointDrive::of(&servos.gamma, params),
    ];
    let massless = InteractionGroups::none();
    let link_radius = 0.015_f32;
    let tip = leg.contact_forearm_m();
    let mut joints = Vec::with_capacity(4);
    let mut forearms = [root; 4];
    let mut feet = Vec::with_capacity(4);
    let mut foot_local = [Vector::ZERO; 4];
    for (i, &phi) in robot.mount_yaw_rad.iter().enumerate() {
        let (s, c) = phi.sin_cos();
        let out = |d: f64| v(d * c, d * s, 0.0);
        let pitch_axis = v(s, -c, 0.0);
        let mount = v(robot.mount_radius_m * c, robot.mount_radius_m * s, 0.0);
        // Links with their mass on the segment from the proximal joint outward (capsule inertia,
        // centre at mid-length as `leg`'s static model assumes); these capsules collide with nothing.
        let mut link = |length: f64, mass: f64| {
            let b = world.insert_body(RigidBodyBuilder::dynamic().can_sleep(false));
            world.insert_collider(
                ColliderBuilder::capsule_from_endpoints(Vector::ZERO, out(length), link_radius)
                    .mass(mass.max(1e-3) as f32)
                    .collision_groups(massless),
                Some(b),
            );
            b
        };
        let shoulder = link(leg.shoulder_m, leg.shoulder_mass_kg);
        let upper = link(leg.upper_arm_m, leg.upper_arm_mass_kg);
        let fore = link(leg.forearm_m, leg.forearm_mass_kg);
        foot_local[i] = out(tip);
        feet.push(
            world.insert_collider(
                ColliderBuilder::ball(params.foot_radius_m as f32)
                    .translation(out(tip))
                    .mass(1e-3)
                    .friction(params.friction as f32)
                    .restitution(params.restitution as f32)
                    .friction_combine_rule(CoefficientCombineRule::Min)
                    .restitution_combine_rule(CoefficientCombineRule::Min)
                    .collision_groups(InteractionGroups::new(ROBOT, FLOOR, InteractionTestMode::And)),
                Some(fore),
            ),
        );
        let revolute = |axis: Vector, anchor1: Vector, drive: &JointDrive| {
            RevoluteJointBuilder::new(axis)
                .local_anchor1(anchor1)
                .local_anchor2(Vector::ZERO)
                .contacts_enabled(false)
                .motor_model(MotorModel::ForceBased)
                .motor_position(0.0, drive.stiffness_nm_rad as f32, drive.damping_nm_s_rad as f32)
                .motor_max_force(drive.max_torque_nm as f32)
        };
        let mut insert = |a, b, j| {
            world
                .insert_multibody_joint(a, b, j)
                .ok_or(PhysicsError::Config { field: "multibody topology", value: i as f64 })
        };
        let ja = insert(root, shoulder, revolute(Vector::Z, mount, &drives[0]))?;
        let jb = insert(shoulder, upper, revolute(pitch_axis, out(leg.shoulder_m), &drives[1]))?;
        let jg = insert(upper, fore, revolute(pitch_axis, out(leg.upper_arm_m), &drives[2]))?;
        joints.push([ja, jb, jg]);
        forearms[i] = fore;
    }
    let joints: [[MultibodyJointHandle; 3]; 4] =
        joints.try_into().map_err(|_| PhysicsError::Config { field: "legs", value: 0.0 })?;
    let feet: [ColliderHandle; 4] =
        feet.try_into().map_err(|_| PhysicsError::Config { field: "legs", value: 0.0 })?;

    let mut rw = RobotWorld { world, body: root, belly, floor, joints, forearms, feet, drives, foot_local };
    rw.set_initial_pose(q0)?;
    Ok(rw)
}

impl RobotWorld {
    /// Put every joint at `q` (and zero speed), set the armature, and move the links there.
    // (leg, joint) index the poses, handles and drives alike.
    #[allow(clippy::needless_range_loop)]
    fn set_initial_pose(&mut self, q: &[JointAngles; 4]) -> Result<(), PhysicsError> {
        for leg in 0..4 {
            let a = q[leg].to_array();
            for j in 0..3 {
                let (mb, link) = self
                    .world
                    .multibody_joints
                    .get_mut(self.joints[leg][j])
                    .ok_or(PhysicsError::Config { field: "joint handle", value: leg as f64 })?;
                let Some(l) = mb.link_mut(link) else {
                    return Err(PhysicsError::Config { field: "joint link", value: link as f64 });
                };
                l.joint.apply_displacement(&[a[j] as f32]);
                l.joint.data.set_motor_position(JointAxis::AngX, a[j] as f32, 0.0, 0.0);
                let dof = l.assembly_id();
                mb.armature_mut()[dof] = self.drives[j].armature_kg_m2 as f32;
                mb.damping_mut()[dof] = 0.0;
            }
        }
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(self.joints[0][0])
            .ok_or(PhysicsError::Config { field: "joint handle", value: 0.0 })?;
        mb.forward_kinematics(&self.world.bodies, true);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        Ok(())
    }

    /// Command joint `j` of `leg` to `goal_rad` (the servo's profile setpoint).
    pub(crate) fn command(&mut self, leg: usize, j: usize, goal_rad: f64) {
        let d = self.drives[j];
        if let Some((mb, link)) = self.world.multibody_joints.get_mut(self.joints[leg][j])
            && let Some(l) = mb.link_mut(link)
        {
            l.joint.data.set_motor(
                JointAxis::AngX,
                goal_rad as f32,
                0.0,
                d.stiffness_nm_rad as f32,
                d.damping_nm_s_rad as f32,
            );
        }
    }

    /// Angle and speed of joint `j` of `leg`, rad and rad/s.
    pub(crate) fn joint_state(&self, leg: usize, j: usize) -> (f64, f64) {
        match self.world.multibody_joints.get(self.joints[leg][j]) {
            Some((mb, link)) => match mb.link(link) {
                Some(l) => {
                    let q = l.joint.coords()[3] as f64;
                    let w = mb.joint_velocity(l).get(0).copied().unwrap_or(0.0) as f64;
                    (q, w)
                }
                None => (f64::NAN, f64::NAN),
            },
            None => (f64::NAN, f64::NAN),
        }
    }

    /// Body pose: position (m), (yaw, roll, pitch) (rad), and the body's up axis in the world.
    pub(crate) fn body_pose(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let rb = &self.world.bodies[self.body];
        let t = rb.translation();
        let r = *rb.rotation();
        let (w, x, y, z) = (r.w as f64, r.x as f64, r.y as f64, r.z as f64);
        // Z-Y-X (yaw, pitch, roll) Euler angles of the unit quaternion.
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        // The body's up axis in the world (third column of the rotation matrix).
        let up = [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)];
        ([t.x as f64, t.y as f64, t.z as f64], [yaw, roll, pitch], up)
    }

    /// World position of foot `leg`'s pad centre, m.
    pub(crate) fn foot_position(&self, leg: usize) -> [f64; 3] {
        let p = self.world.bodies[self.forearms[leg]].position().transform_point(self.foot_local[leg]);
        [p.x as f64, p.y as f64, p.z as f64]
    }

    /// Whether foot `leg` touches the floor, and the normal contact force on it (world frame, N)
    /// over the last step of length `dt` (`ContactPair::total_impulse` sums normal impulses only).
    pub(crate) fn foot_contact(&self, leg: usize, dt: f64) -> (bool, [f64; 3]) {
        self.pair_contact(self.feet[leg], dt)
    }

    /// Whether the belly touches the floor.
    pub(crate) fn belly_contact(&self) -> bool {
        self.pair_contact(self.belly, 1.0).0
    }

    fn pair_contact(&self, collider: ColliderHandle, dt: f64) -> (bool, [f64; 3]) {
        match self.world.narrow_phase.contact_pair(collider, self.floor) {
            Some(pair) if pair.has_any_active_contact() => {
                // The manifold normal points from collider 1 to collider 2 and the impulse pushes
                // them apart: the force on collider 2 is +impulse/dt, on collider 1 −impulse/dt.
                let mut f = pair.total_impulse() / dt as f32;
                if pair.collider1 == collider {
                    f = -f;
                }
                (true, [f.x as f64, f.y as f64, f.z as f64])
            }
            _ => (false, [0.0; 3]),
        }
    }
}
