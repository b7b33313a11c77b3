//! The body pose that best satisfies the stance-foot constraints: a weighted-free 2-D Procrustes
//! (Kabsch) fit of yaw and horizontal position, and the mean height, in closed form.
//!
//! Given the stance feet's body-frame positions b_j and their fixed world positions a_j, minimise
//! Σ‖R(ψ)·b_j + t − a_j‖² over ψ and t. With centred points b′ = b − b̄, a′ = a − ā the optimum is
//! ψ = atan2(Σ b′ × a′, Σ b′ · a′) and t = ā − R(ψ)·b̄; the vertical offset is the mean of
//! a_z − b_z. The residuals are the foot slip.
//!
//! ## References
//!
//! * W. Kabsch, "A solution for the best rotation to relate two sets of vectors",
//!   *Acta Crystallographica* A32 (1976).
//! * P. H. Schönemann, "A generalized solution of the orthogonal Procrustes problem",
//!   *Psychometrika* 31 (1966).

use crate::Vec3;

/// A level body pose: yaw and position of the body-frame origin in the world, m and rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LevelPose {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
}

impl LevelPose {
    /// A body-frame point in the world.
    pub fn apply(&self, b: &Vec3) -> Vec3 {
        let (s, c) = self.yaw.sin_cos();
        Vec3::new(self.x + c * b.x - s * b.y, self.y + s * b.x + c * b.y, self.z + b.z)
    }
}

/// Fit the pose to the feet with `use_[j]` set. With one foot the yaw is kept from `previous`;
/// with none, `previous` is returned. Returns the pose and the largest residual (m).
pub(crate) fn fit(
    body: &[Vec3; 4],
    world: &[Vec3; 4],
    use_: &[bool; 4],
    previous: &LevelPose,
) -> (LevelPose, f64) {
    let mut n = 0.0;
    let (mut bx, mut by, mut ax, mut ay, mut dz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for j in 0..4 {
        if use_[j] {
            n += 1.0;
            bx += body[j].x;
            by += body[j].y;
            ax += world[j].x;
            ay += world[j].y;
            dz += world[j].z - body[j].z;
        }
    }
    if n == 0.0 {
        return (*previous, 0.0);
    }
    let (bx, by, ax, ay, z) = (bx / n, by / n, ax / n, ay / n, dz / n);
    let mut yaw = previous.yaw;
    if n >= 2.0 {
        let (mut cross, mut dot) = (0.0, 0.0);
        for j in 0..4 {
            if use_[j] {
                let (px, py) = (body[j].x - bx, body[j].y - by);
                let (qx, qy) = (world[j].x - ax, world[j].y - ay);
                cross += px * qy - py * qx;
                dot += px * qx + py * qy;
            }
        }
        // Coincident feet leave the yaw unobservable: keep the previous one.
        if cross.hypot(dot) > 1e-12 {
            yaw = cross.atan2(dot);
        }
    }
    let (s, c) = yaw.sin_cos();
    let pose = LevelPose { x: ax - (c * bx - s * by), y: ay - (s * bx + c * by), z, yaw };
    let mut residual: f64 = 0.0;
    for j in 0..4 {
        if use_[j] {
            residual = residual.max((pose.apply(&body[j]) - world[j]).norm());
        }
    }
    (pose, residual)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn body() -> [Vec3; 4] {
        [
            Vector3::new(0.3, 0.25, -0.3),
            Vector3::new(-0.25, 0.3, -0.31),
            Vector3::new(-0.3, -0.2, -0.29),
            Vector3::new(0.2, -0.3, -0.3),
        ]
    }

    #[test]
    fn recovers_an_exact_pose() {
        let truth = LevelPose { x: 1.2, y: -0.4, z: 0.3, yaw: 0.7 };
        let b = body();
        let w = b.map(|p| truth.apply(&p));
        for use_ in [[true; 4], [true, false, true, false], [false, true, false, true]] {
            let (p, r) = fit(&b, &w, &use_, &LevelPose { x: 0.0, y: 0.0, z: 0.0, yaw: 0.0 });
            assert!((p.x - truth.x).abs() < 1e-12 && (p.y - truth.y).abs() < 1e-12);
            assert!((p.z - truth.z).abs() < 1e-12 && (p.yaw - truth.yaw).abs() < 1e-12);
            assert!(r < 1e-12);
        }
    }

    #[test]
    fn residual_is_the_slip_of_an_inconsistent_foot() {
        let truth = LevelPose { x: 0.0, y: 0.0, z: 0.3, yaw: 0.0 };
        let b = body();
        let mut w = b.map(|p| truth.apply(&p));
        // Two feet pushed apart along their line by 2 cm each: 2 cm slip per foot.
        let d = b[0] - b[2];
        let dir = Vector3::new(d.x, d.y, 0.0).normalize();
        w[0] += 0.02 * dir;
        w[2] -= 0.02 * dir;
        let (p, r) = fit(&b, &w, &[true, false, true, false], &truth);
        assert!(p.x.abs() < 1e-12 && p.yaw.abs() < 1e-12);
        assert!((r - 0.02).abs() < 1e-3, "residual {r}");
    }

    #[test]
    fn one_foot_keeps_the_yaw() {
        let prev = LevelPose { x: 0.0, y: 0.0, z: 0.3, yaw: 0.1 };
        let b = body();
        let w = b.map(|p| prev.apply(&p));
        let (p, r) = fit(&b, &w, &[false, false, true, false], &prev);
        assert_eq!(p.yaw, 0.1);
        assert!(r < 1e-12);
    }
}
