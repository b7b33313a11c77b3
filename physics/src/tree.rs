//! The robot as a kinematic tree in reduced coordinates: a free-floating body and four chains
//! shoulder → upper arm → forearm on revolute joints (18 degrees of freedom). Forward kinematics,
//! point Jacobians, the joint-space mass matrix and the velocity-product and gravity forces, all in
//! world coordinates and f64.
//!
//! Generalised velocity ν = [v, ω, q̇₀ … q̇₁₁]: v the world velocity of the body-frame origin, ω
//! the body's world angular velocity, q̇ the joint rates, leg by leg (α, β, γ). The equations of
//! motion come from Kane's method, H(q) ν̇ + c(q, ν) = Jᵀ λ: H = Σ Jᵢᵀ Mᵢ Jᵢ over the links' centre
//! of mass Jacobians and c = Σ Jᵢᵀ (mᵢ (a⁰ᵢ − g), Iᵢ α⁰ᵢ + ωᵢ × Iᵢ ωᵢ) with a⁰, α⁰ the accelerations
//! the links have when ν̇ = 0. The tree's structure keeps H cheap: a link's Jacobian has only the
//! body's six columns and its own leg's three.
//!
//! Frames: every link's local frame is the body frame at the zero joint pose moved to the link's
//! proximal joint, so a joint axis is one constant vector in its parent's frame and a joint
//! coordinate *is* the model's joint angle (`swarmgear_model::leg`'s conventions: α about z, β and
//! γ about the mount frame's −y, raising the link for a positive angle).

use std::ops::AddAssign;

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Unit, UnitQuaternion, Vector3};

/// Degrees of freedom: the body's six and twelve joints.
pub(crate) const NV: usize = 18;
/// Generalised vectors and the mass matrix.
pub(crate) type VecN = SVector<f64, NV>;
pub(crate) type MatN = SMatrix<f64, NV, NV>;

/// A rigid link of a leg, described in its own frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Link {
    pub(crate) mass_kg: f64,
    /// Centre of mass in the link frame, m.
    pub(crate) com: Vector3<f64>,
    /// Inertia about the centre of mass in the link frame, kg·m².
    pub(crate) inertia: Matrix3<f64>,
    /// Joint axis (unit) in the parent's frame, the same in the link's frame.
    pub(crate) axis: Unit<Vector3<f64>>,
    /// Joint origin in the parent's frame, m.
    pub(crate) origin: Vector3<f64>,
}

/// The static description: the body and per leg three links.
#[derive(Debug, Clone)]
pub(crate) struct Tree {
    pub(crate) body_mass_kg: f64,
    /// Body inertia about its centre (the body-frame origin) in the body frame.
    pub(crate) body_inertia: Matrix3<f64>,
    pub(crate) legs: [[Link; 3]; 4],
    /// Reflected rotor inertia of joint α, β, γ (added to H's diagonal), kg·m².
    pub(crate) armature: [f64; 3],
    /// Gravity, m/s² (world).
    pub(crate) gravity: Vector3<f64>,
}

/// Where the tree is and how it moves.
#[derive(Debug, Clone, Copy)]
pub(crate) struct State {
    pub(crate) position: Vector3<f64>,
    pub(crate) rotation: UnitQuaternion<f64>,
    /// ν as defined in the module's documentation.
    pub(crate) velocity: VecN,
    /// Joint angles, leg by leg, rad.
    pub(crate) joints: [f64; 12],
}

impl State {
    pub(crate) fn body_linear(&self) -> Vector3<f64> {
        self.velocity.fixed_rows::<3>(0).into_owned()
    }

    pub(crate) fn body_angular(&self) -> Vector3<f64> {
        self.velocity.fixed_rows::<3>(3).into_owned()
    }
}

/// One link's world quantities for the current state.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LinkFrame {
    pub(crate) rotation: Matrix3<f64>,
    /// Joint origin (the link frame's origin), m.
    pub(crate) origin: Vector3<f64>,
    /// Joint axis, unit.
    pub(crate) axis: Vector3<f64>,
    pub(crate) com: Vector3<f64>,
    pub(crate) angular_velocity: Vector3<f64>,
}

/// The world frames of every link for one state.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frames {
    pub(crate) body_rotation: Matrix3<f64>,
    pub(crate) body_position: Vector3<f64>,
    pub(crate) links: [[LinkFrame; 3]; 4],
}

impl Frames {
    /// A world point `local` fixed in link `k` of `leg`.
    pub(crate) fn point(&self, leg: usize, k: usize, local: &Vector3<f64>) -> Vector3<f64> {
        let l = &self.links[leg][k];
        l.origin + l.rotation * local
    }

    /// A world point `local` fixed in the body.
    pub(crate) fn body_point(&self, local: &Vector3<f64>) -> Vector3<f64> {
        self.body_position + self.body_rotation * local
    }

    /// Linear Jacobian of the world point `x` moving with link `k` of `leg` (`None`: with the
    /// body): its velocity is the returned rows times ν.
    pub(crate) fn point_jacobian(&self, link: Option<(usize, usize)>, x: &Vector3<f64>) -> [VecN; 3] {
        let mut rows = [VecN::zeros(); 3];
        let d = x - self.body_position;
        // v + ω × d: the ω columns are −[d]×.
        for (i, row) in rows.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        let cross = -d.cross_matrix();
        for i in 0..3 {
            for j in 0..3 {
                rows[i][3 + j] = cross[(i, j)];
            }
        }
        if let Some((leg, k)) = link {
            for j in 0..=k {
                let f = &self.links[leg][j];
                let col = f.axis.cross(&(x - f.origin));
                for i in 0..3 {
                    rows[i][6 + 3 * leg + j] = col[i];
                }
            }
        }
        rows
    }
}

impl Tree {
    /// World frames and link angular velocities of `s`.
    pub(crate) fn frames(&self, s: &State) -> Frames {
        let body_rotation = s.rotation.to_rotation_matrix().into_inner();
        let omega = s.body_angular();
        let mut links = [[LinkFrame::default(); 3]; 4];
        for (leg, chain) in self.legs.iter().enumerate() {
            let (mut rot, mut origin, mut w) = (body_rotation, s.position, omega);
            for (k, link) in chain.iter().enumerate() {
                let axis = rot * link.axis.into_inner();
                origin += rot * link.origin;
                let q = s.joints[3 * leg + k];
                rot *= Rotation3::from_axis_angle(&link.axis, q).into_inner();
                w += axis * s.velocity[6 + 3 * leg + k];
                links[leg][k] = LinkFrame {
                    rotation: rot,
                    origin,
                    axis,
                    com: origin + rot * link.com,
                    angular_velocity: w,
                };
            }
        }
        Frames { body_rotation, body_position: s.position, links }
    }

    /// The joint-space mass matrix H (armature included) at `f`.
    pub(crate) fn mass_matrix(&self, f: &Frames) -> MatN {
        let mut h = MatN::zeros();
        let ib = f.body_rotation * self.body_inertia * f.body_rotation.transpose();
        for i in 0..3 {
            h[(i, i)] += self.body_mass_kg;
        }
        h.fixed_view_mut::<3, 3>(3, 3).add_assign(&ib);
        for (leg, chain) in self.legs.iter().enumerate() {
            for (k, link) in chain.iter().enumerate() {
                let lf = &f.links[leg][k];
                // Columns: the body's six, then this leg's α, β, γ (those past k are zero).
                let mut jv = SMatrix::<f64, 3, 9>::zeros();
                let mut jw = SMatrix::<f64, 3, 9>::zeros();
                let d = lf.com - f.body_position;
                jv.fixed_view_mut::<3, 3>(0, 0).fill_with_identity();
                jv.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-d.cross_matrix()));
                jw.fixed_view_mut::<3, 3>(0, 3).fill_with_identity();
                for j in 0..=k {
                    let pj = &f.links[leg][j];
                    jv.set_column(6 + j, &pj.axis.cross(&(lf.com - pj.origin)));
                    jw.set_column(6 + j, &pj.axis);
                }
                let iw = lf.rotation * link.inertia * lf.rotation.transpose();
                let block = jv.transpose() * jv * link.mass_kg + jw.transpose() * (iw * jw);
                let index = |c: usize| if c < 6 { c } else { 6 + 3 * leg + (c - 6) };
                for a in 0..9 {
                    for b in 0..9 {
                        h[(index(a), index(b))] += block[(a, b)];
                    }
                }
            }
            for j in 0..3 {
                h[(6 + 3 * leg + j, 6 + 3 * leg + j)] += self.armature[j];
            }
        }
        h
    }

    /// H⁻¹ by the tree's structure: the legs couple only through the body, so H is block-arrow
    /// (a 6×6 body block, four 3×3 leg blocks, body–leg blocks and nothing between legs) and its
    /// inverse follows from the 3×3 leg inverses and the 6×6 Schur complement of the body —
    /// Featherstone's branch-induced sparsity, about a tenth of a dense 18×18 inversion. `None`
    /// if H is not positive definite.
    // (l, m) index the leg blocks of H⁻¹ and the per-leg factors alike.
    #[allow(clippy::needless_range_loop)]
    pub(crate) fn inverse_mass_matrix(h: &MatN) -> Option<MatN> {
        let mut inv = MatN::zeros();
        let mut schur: SMatrix<f64, 6, 6> = h.fixed_view::<6, 6>(0, 0).into_owned();
        let mut legs_inv = [Matrix3::zeros(); 4];
        let mut g = [SMatrix::<f64, 6, 3>::zeros(); 4];
        for leg in 0..4 {
            let o = 6 + 3 * leg;
            let a = h.fixed_view::<3, 3>(o, o).into_owned().cholesky()?.inverse();
            let b = h.fixed_view::<6, 3>(0, o).into_owned();
            g[leg] = b * a;
            schur -= g[leg] * b.transpose();
            legs_inv[leg] = a;
        }
        let s_inv = schur.cholesky()?.inverse();
        inv.fixed_view_mut::<6, 6>(0, 0).copy_from(&s_inv);
        let sg = g.map(|gl| s_inv * gl);
        for l in 0..4 {
            let o = 6 + 3 * l;
            inv.fixed_view_mut::<6, 3>(0, o).copy_from(&(-sg[l]));
            inv.fixed_view_mut::<3, 6>(o, 0).copy_from(&(-sg[l].transpose()));
            for m in l..4 {
                let om = 6 + 3 * m;
                let mut block = g[l].transpose() * sg[m];
                if l == m {
                    block += legs_inv[l];
                }
                inv.fixed_view_mut::<3, 3>(o, om).copy_from(&block);
                if l != m {
                    inv.fixed_view_mut::<3, 3>(om, o).copy_from(&block.transpose());
                }
            }
        }
        Some(inv)
    }

    /// c(q, ν): the generalised velocity-product (Coriolis, centrifugal, gyroscopic) and gravity
    /// forces, so that H ν̇ + c = Jᵀλ.
    pub(crate) fn bias_forces(&self, s: &State, f: &Frames) -> VecN {
        let mut c = VecN::zeros();
        let w = s.body_angular();
        let ib = f.body_rotation * self.body_inertia * f.body_rotation.transpose();
        // The body: its centre is the frame origin, whose acceleration is v̇ (zero here).
        let fb = -self.gravity * self.body_mass_kg;
        let tb = w.cross(&(ib * w));
        c.fixed_rows_mut::<3>(0).add_assign(&fb);
        c.fixed_rows_mut::<3>(3).add_assign(&tb);
        for (leg, chain) in self.legs.iter().enumerate() {
            // Velocity-product accelerations of the parent: angular, and of its reference point.
            let (mut w_parent, mut alpha_parent) = (w, Vector3::zeros());
            let (mut ref_point, mut ref_acc) = (f.body_position, Vector3::zeros());
            for (k, link) in chain.iter().enumerate() {
                let lf = &f.links[leg][k];
                let rate = s.velocity[6 + 3 * leg + k];
                let r = lf.origin - ref_point;
                let origin_acc = ref_acc + alpha_parent.cross(&r) + w_parent.cross(&w_parent.cross(&r));
                let wi = lf.angular_velocity;
                let alpha = alpha_parent + w_parent.cross(&(lf.axis * rate));
                let rc = lf.com - lf.origin;
                let com_acc = origin_acc + alpha.cross(&rc) + wi.cross(&wi.cross(&rc));
                let iw = lf.rotation * link.inertia * lf.rotation.transpose();
                let force = (com_acc - self.gravity) * link.mass_kg;
                let torque = iw * alpha + wi.cross(&(iw * wi));
                self.add_wrench(&mut c, f, leg, k, &lf.com, &force, &torque);
                (w_parent, alpha_parent, ref_point, ref_acc) = (wi, alpha, lf.origin, origin_acc);
            }
        }
        c
    }

    /// c += Jᵀ (force at `x`, torque) for a wrench on link `k` of `leg`.
    // The wrench's parts are named for clarity at every call.
    #[allow(clippy::too_many_arguments)]
    fn add_wrench(
        &self,
        c: &mut VecN,
        f: &Frames,
        leg: usize,
        k: usize,
        x: &Vector3<f64>,
        force: &Vector3<f64>,
        torque: &Vector3<f64>,
    ) {
        let moment = (x - f.body_position).cross(force) + torque;
        for i in 0..3 {
            c[i] += force[i];
            c[3 + i] += moment[i];
        }
        for j in 0..=k {
            let pj = &f.links[leg][j];
            c[6 + 3 * leg + j] += pj.axis.dot(&((x - pj.origin).cross(force) + torque));
        }
    }

    /// Kinetic plus potential energy of `s` (armature included), J.
    #[cfg(test)]
    pub(crate) fn energy(&self, s: &State) -> f64 {
        let f = self.frames(s);
        let h = self.mass_matrix(&f);
        let kinetic = 0.5 * s.velocity.dot(&(h * s.velocity));
        let mut potential = -self.body_mass_kg * self.gravity.dot(&s.position);
        for (leg, chain) in self.legs.iter().enumerate() {
            for (k, link) in chain.iter().enumerate() {
                potential -= link.mass_kg * self.gravity.dot(&f.links[leg][k].com);
            }
        }
        kinetic + potential
    }
}

/// Inertia of a solid cylinder of `mass_kg`, `radius_m` and `length_m` about its centre, with its
/// axis along the unit vector `u`.
pub(crate) fn rod_inertia(mass_kg: f64, radius_m: f64, length_m: f64, u: &Vector3<f64>) -> Matrix3<f64> {
    let axial = 0.5 * mass_kg * radius_m * radius_m;
    let across = mass_kg * (3.0 * radius_m * radius_m + length_m * length_m) / 12.0;
    let uu = u * u.transpose();
    (Matrix3::identity() - uu) * across + uu * axial
}

/// Inertia of a solid box of `mass_kg` and half extents `h` about its centre.
pub(crate) fn box_inertia(mass_kg: f64, h: [f64; 3]) -> Matrix3<f64> {
    let [x, y, z] = h.map(|e| e * e);
    Matrix3::from_diagonal(&Vector3::new(y + z, x + z, x + y)) * (mass_kg / 3.0)
}

#[cfg(test)]
mod tests {
    use swarmgear_model::leg::{JointAngles, RobotGeometry};
    use swarmgear_model::servo::JointServos;

    use super::*;
    use crate::PhysicsParams;
    use crate::world::build;

    /// The robot mid-air in a twisted pose with every joint and the body moving.
    fn tumbling(gravity: bool) -> (Tree, State) {
        let robot = RobotGeometry::default();
        let q = [
            JointAngles { alpha: 0.3, beta: -0.6, gamma: -0.9 },
            JointAngles { alpha: -0.2, beta: 0.4, gamma: -1.2 },
            JointAngles { alpha: 0.1, beta: -0.2, gamma: 0.5 },
            JointAngles { alpha: -0.4, beta: 0.7, gamma: -0.3 },
        ];
        let world = build(&robot, &JointServos::default(), &PhysicsParams::default(), &q, 1.0, 0.2).unwrap();
        let (mut tree, mut state) = world.into_parts();
        if !gravity {
            tree.gravity = Vector3::zeros();
        }
        state.rotation = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.7);
        for (i, v) in state.velocity.iter_mut().enumerate() {
            *v = 0.7 * ((i as f64) * 1.3).sin() + 0.2;
        }
        (tree, state)
    }

    /// Free motion (no contact, no drive) by semi-implicit Euler with a small step.
    fn fly(tree: &Tree, s: &mut State, dt: f64, steps: usize) {
        for _ in 0..steps {
            let f = tree.frames(s);
            let h = tree.mass_matrix(&f);
            let c = tree.bias_forces(s, &f);
            let acc = h.cholesky().unwrap().solve(&(-c));
            s.velocity += acc * dt;
            s.position += s.body_linear() * dt;
            s.rotation = UnitQuaternion::from_scaled_axis(s.body_angular() * dt) * s.rotation;
            for (q, rate) in s.joints.iter_mut().zip(s.velocity.iter().skip(6)) {
                *q += rate * dt;
            }
        }
    }

    /// Linear momentum and angular momentum about the world origin (armature excluded: the
    /// rotors' spin is internal).
    fn momentum(tree: &Tree, s: &State) -> (Vector3<f64>, Vector3<f64>) {
        let f = tree.frames(s);
        let v = s.body_linear();
        let w = s.body_angular();
        let ib = f.body_rotation * tree.body_inertia * f.body_rotation.transpose();
        let mut p = v * tree.body_mass_kg;
        let mut l = s.position.cross(&p) + ib * w;
        for (leg, chain) in tree.legs.iter().enumerate() {
            for (k, link) in chain.iter().enumerate() {
                let lf = &f.links[leg][k];
                let rows = f.point_jacobian(Some((leg, k)), &lf.com);
                let vc = Vector3::new(
                    rows[0].dot(&s.velocity),
                    rows[1].dot(&s.velocity),
                    rows[2].dot(&s.velocity),
                );
                let iw = lf.rotation * link.inertia * lf.rotation.transpose();
                p += vc * link.mass_kg;
                l += lf.com.cross(&(vc * link.mass_kg)) + iw * lf.angular_velocity;
            }
        }
        (p, l)
    }

    #[test]
    fn free_motion_conserves_energy() {
        let (tree, mut s) = tumbling(true);
        let e0 = tree.energy(&s);
        fly(&tree, &mut s, 1e-5, 20_000);
        let e1 = tree.energy(&s);
        eprintln!("energy {e0} -> {e1}");
        // Semi-implicit Euler's own drift here is ~5e-4 J of 50 J; a Coriolis term that works on
        // the system changes the energy by its own order.
        assert!((e1 - e0).abs() < 2e-3, "{e0} -> {e1}");
    }

    #[test]
    fn free_motion_in_zero_gravity_conserves_momentum() {
        let mut tree = tumbling(false).0;
        // Without armature the generalised momentum of the rotors does not enter.
        tree.armature = [0.0; 3];
        let (_, mut s) = tumbling(false);
        let (p0, l0) = momentum(&tree, &s);
        fly(&tree, &mut s, 1e-5, 20_000);
        let (p1, l1) = momentum(&tree, &s);
        eprintln!("momentum {} {}", (p1 - p0).norm() / p0.norm(), (l1 - l0).norm() / l0.norm());
        // The integration's own error is ~1e-7 of either; a missing velocity-product or
        // gyroscopic term (which do no work, so the energy cannot see them) is ~1e-4.
        assert!((p1 - p0).norm() < 1e-6 * p0.norm(), "{p0} -> {p1}");
        assert!((l1 - l0).norm() < 1e-6 * l0.norm(), "{l0} -> {l1}");
    }

    #[test]
    fn the_structured_inverse_is_the_inverse() {
        let (tree, s) = tumbling(true);
        let h = tree.mass_matrix(&tree.frames(&s));
        // Legs never couple directly: the structure the inverse relies on.
        for l in 0..4 {
            for m in (0..4).filter(|&m| m != l) {
                assert_eq!(h.fixed_view::<3, 3>(6 + 3 * l, 6 + 3 * m).amax(), 0.0);
            }
        }
        let inv = Tree::inverse_mass_matrix(&h).unwrap();
        let err = (inv * h - MatN::identity()).amax();
        assert!(err < 1e-9, "{err}");
    }
}
