//! One time step of the tree: servo drives and floor contacts as velocity-level constraints solved
//! together by projected Gauss–Seidel (PGS), then semi-implicit Euler.
//!
//! * **Servo drive** of joint d (one row, Jacobian e_d): the position loop τ = K(s − q⁺) − D q̇⁺ with
//!   q⁺ = q + h q̇⁺ — implicit in the new velocity, so stiff gains are stable at any step — written
//!   as the soft constraint q̇⁺ + γλ = b with b = K e / (D + hK), γ = 1 / (h(D + hK)), and the
//!   impulse λ = hτ bounded by the stall torque: |λ| ≤ h τ_stall. Unsaturated this is exactly the
//!   implicit PD; saturated the servo gives its stall torque and no more.
//! * **Contact** (three rows: normal, two tangents): u_n ≥ b_n with λ_n ≥ 0 (complementary); b_n is
//!   −φ/h for a gap φ > 0 (the step may close the gap, not cross it), a bounded push-out
//!   β (−φ − slop)/h for a penetration, and −e u_n⁻ after an impact faster than the restitution
//!   threshold. Friction: the tangential velocity is driven to zero with the tangential impulse in
//!   the Coulomb disc |λ_t| ≤ μ λ_n (isotropic, not a pyramid).
//! * **PGS** in velocity form: each row reads the current velocity ν_free + Δν (O(18)), moves its
//!   impulse, and adds H⁻¹Jᵀ times the change to Δν, so the Delassus matrix is never formed. Sweeps
//!   stop when no impulse changes by more than a tolerance or at the iteration limit; impulses are
//!   warm-started from the previous step (drives always, contacts that persist).
//!
//! References: D. Stewart and J. Trinkle, "An implicit time-stepping scheme for rigid body dynamics
//! with inelastic collisions and Coulomb friction" (1996); E. Catto, "Iterative dynamics with
//! temporal coherence" (GDC 2005) for PGS with warm starting; the ODE manual (ERP/CFM) for the
//! soft-constraint form of a spring-damper.

use nalgebra::Vector3;

use crate::tree::{NV, VecN};

/// What the solver needs to know about the floor contact.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ContactSettings {
    pub(crate) friction: f64,
    pub(crate) restitution: f64,
    /// Approach speeds below this do not bounce (a resting contact's velocity errors are of the
    /// order g·h), m/s.
    pub(crate) restitution_threshold_m_s: f64,
    /// Penetration left uncorrected, m.
    pub(crate) slop_m: f64,
    /// Fraction of the penetration beyond the slop removed per step.
    pub(crate) push_out_fraction: f64,
    /// Largest push-out speed, m/s.
    pub(crate) max_push_out_m_s: f64,
}

impl Default for ContactSettings {
    fn default() -> Self {
        Self {
            friction: 0.6,
            restitution: 0.2,
            restitution_threshold_m_s: 0.05,
            slop_m: 1e-4,
            push_out_fraction: 0.2,
            max_push_out_m_s: 0.1,
        }
    }
}

/// A servo drive row.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Drive {
    /// The generalised coordinate it drives.
    pub(crate) dof: usize,
    /// Position error goal − q, rad.
    pub(crate) error: f64,
    pub(crate) stiffness: f64,
    pub(crate) damping: f64,
    pub(crate) max_torque: f64,
}

/// A point contact with the floor (normal +z).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Contact {
    /// Which point it is (the caller's numbering).
    pub(crate) owner: usize,
    /// Gap to the floor, m (negative: penetration).
    pub(crate) gap: f64,
    /// The contact point's linear Jacobian rows (x, y, z).
    pub(crate) jacobian: [VecN; 3],
    /// Impulse (x, y, z), N·s: the warm start on entry, the solution on return.
    pub(crate) impulse: Vector3<f64>,
}

/// Rows of one contact in the solver: Jacobian, H⁻¹Jᵀ, effective-mass inverse.
#[derive(Debug, Clone, Copy)]
struct ContactRows {
    j: [VecN; 3],
    y: [VecN; 3],
    inv_w: [f64; 3],
    target: f64,
    impulse: Vector3<f64>,
}

/// Buffers kept between steps, so a step allocates nothing.
#[derive(Debug, Default)]
pub(crate) struct Workspace {
    rows: Vec<ContactRows>,
}

/// The drives, one per joint.
pub(crate) const DRIVES: usize = 12;

/// Solve one step of length `h` from velocity `nu` with the free-motion velocity `nu_free`
/// (ν + h H⁻¹(−c)) and `h_inv` = H⁻¹; returns the new velocity. `drive_impulse` and each
/// contact's `impulse` hold the warm start on entry and the solution on return.
// The step's inputs are the dynamics', the constraints' and the solver's settings.
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve(
    h: f64,
    nu: &VecN,
    nu_free: &VecN,
    h_inv: &nalgebra::SMatrix<f64, NV, NV>,
    drives: &[Drive; DRIVES],
    drive_impulse: &mut [f64; DRIVES],
    contacts: &mut [Contact],
    settings: &ContactSettings,
    max_sweeps: usize,
    tolerance: f64,
    ws: &mut Workspace,
) -> VecN {
    let mut dv = VecN::zeros();
    // Drives: Jacobian e_d, so H⁻¹Jᵀ is column d of H⁻¹ and Jν is ν[d].
    let drive_rows: [(f64, f64, f64); DRIVES] = std::array::from_fn(|k| {
        let d = &drives[k];
        let denom = d.damping + h * d.stiffness;
        let target = d.stiffness * d.error / denom;
        let gamma = 1.0 / (h * denom);
        let bound = h * d.max_torque;
        let lambda = drive_impulse[k].clamp(-bound, bound);
        dv += h_inv.column(d.dof) * lambda;
        drive_impulse[k] = lambda;
        (target, gamma, bound)
    });
    ws.rows.clear();
    ws.rows.extend(contacts.iter().map(|c| {
        let y = c.jacobian.map(|j| h_inv * j);
        let inv_w = [0, 1, 2].map(|i| 1.0 / c.jacobian[i].dot(&y[i]).max(1e-12));
        let approach = c.jacobian[2].dot(nu);
        let mut target = if c.gap > 0.0 {
            -c.gap / h
        } else {
            (settings.push_out_fraction * (-c.gap - settings.slop_m).max(0.0) / h)
                .min(settings.max_push_out_m_s)
        };
        if approach < -settings.restitution_threshold_m_s {
            target = target.max(-settings.restitution * approach);
        }
        let mut impulse = c.impulse;
        impulse.z = impulse.z.max(0.0);
        clamp_disc(&mut impulse, settings.friction);
        for (i, yi) in y.iter().enumerate() {
            dv += yi * impulse[i];
        }
        ContactRows { j: c.jacobian, y, inv_w, target, impulse }
    }));

    let mut sweeps = 0;
    while sweeps < max_sweeps {
        sweeps += 1;
        let mut largest: f64 = 0.0;
        for ((d, (target, gamma, bound)), lambda) in
            drives.iter().zip(&drive_rows).zip(drive_impulse.iter_mut())
        {
            let u = nu_free[d.dof] + dv[d.dof];
            let w = h_inv[(d.dof, d.dof)];
            let new = (*lambda - (u - target + gamma * *lambda) / (w + gamma)).clamp(-bound, *bound);
            let change = new - *lambda;
            if change != 0.0 {
                dv += h_inv.column(d.dof) * change;
                *lambda = new;
                largest = largest.max(change.abs());
            }
        }
        for r in &mut ws.rows {
            let before = r.impulse;
            // Normal first, then friction within the disc of the new normal impulse.
            let un = r.j[2].dot(&(nu_free + dv));
            let n = (r.impulse.z + (r.target - un) * r.inv_w[2]).max(0.0);
            dv += r.y[2] * (n - r.impulse.z);
            r.impulse.z = n;
            let mut t = r.impulse;
            for i in 0..2 {
                let ut = r.j[i].dot(&(nu_free + dv));
                t[i] -= ut * r.inv_w[i];
            }
            clamp_disc(&mut t, settings.friction);
            for i in 0..2 {
                dv += r.y[i] * (t[i] - r.impulse[i]);
            }
            r.impulse = t;
            largest = largest.max((r.impulse - before).amax());
        }
        if largest <= tolerance {
            break;
        }
    }
    for (c, r) in contacts.iter_mut().zip(&ws.rows) {
        c.impulse = r.impulse;
    }
    nu_free + dv
}

/// Project the tangential part (x, y) of `impulse` onto the disc of radius μ·z.
fn clamp_disc(impulse: &mut Vector3<f64>, friction: f64) {
    let limit = friction * impulse.z;
    let t = (impulse.x * impulse.x + impulse.y * impulse.y).sqrt();
    if t > limit {
        let s = if t > 0.0 { limit / t } else { 0.0 };
        impulse.x *= s;
        impulse.y *= s;
    }
}
