//! The exact projection of a point of R³ onto a polyhedron intersected with a ball:
//! `min ½‖x − a‖²  s.t.  gₖᵀx ≥ hₖ (k = 1…m),  ‖x‖ ≤ r` — one follower's problem in the
//! decentralised safety filter, small enough that a dedicated method beats any general solver by
//! orders of magnitude.
//!
//! * **Polyhedron** (`project_polyhedron`): Goldfarb and Idnani's dual active-set method with the
//!   identity Hessian. It starts at the unconstrained optimum `x = a` and adds the most violated
//!   row; each step moves along the new row's normal projected onto the null space of the active
//!   normals (at most three in R³) while the active multipliers change by the Gram solve
//!   `(NNᵀ)⁻¹Ng`, dropping an active row whose multiplier reaches zero. Every iterate is the
//!   optimum over its active rows, so the method ends at the optimum in finitely many steps, or
//!   proves the rows infeasible (a violated row whose normal lies in the span of active rows with
//!   nothing to drop).
//! * **Ball**: with the ball's multiplier μ, the optimum is the polyhedron projection of
//!   `t·a`, `t = 1/(1 + μ)` ∈ (0, 1]; ‖P(t·a)‖ does not decrease with t (the dual function is
//!   concave in μ), so if P(a) leaves the ball the largest t with ‖P(t·a)‖ ≤ r is found by a
//!   safeguarded secant (Illinois) search, and the returned point is always inside the ball.
//!
//! ## References
//! - D. Goldfarb, A. Idnani, "A numerically stable dual method for solving strictly convex
//!   quadratic programs", Mathematical Programming 27 (1983).
//! - M. Dowell, P. Jarratt, "A modified regula falsi method for computing the root of an
//!   equation", BIT 11 (1971) (the Illinois method).

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// A row `gᵀx ≥ h`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfSpaceRow {
    pub g: Vector3<f64>,
    pub h: f64,
}

/// The projection and its multipliers (of the objective `½‖x − a‖²`).
#[derive(Debug, Clone, PartialEq)]
pub struct Projection {
    pub x: Vector3<f64>,
    /// Multiplier of every row (zero for rows not active).
    pub row_multipliers: Vec<f64>,
    /// Multiplier μ of the ball written as `½μ(‖x‖² − r²)` (zero when the ball is not active).
    pub ball_multiplier: f64,
    /// Active-set steps over all polyhedron projections.
    pub iterations: u32,
}

/// Why there is no projection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProjectionError {
    /// The rows (or the rows and the ball) have no common point.
    Infeasible,
    /// The method did not finish within its step limit (degenerate rows).
    NotConverged,
}

/// Rows whose violation is at most this count as satisfied (relative to 1 + |h|).
const FEASIBILITY_TOL: f64 = 1e-12;
/// Largest number of active-set steps of one polyhedron projection.
const MAX_STEPS: u32 = 200;

/// Project `a` onto `{x : rows hold, ‖x‖ ≤ radius}`.
pub fn project(a: &Vector3<f64>, rows: &[HalfSpaceRow], radius: f64) -> Result<Projection, ProjectionError> {
    let mut iterations = 0;
    let at = |t: f64, its: &mut u32| -> Result<(Vector3<f64>, ActiveRows), ProjectionError> {
        let (x, m, k) = project_polyhedron(&(a * t), rows)?;
        *its += k;
        Ok((x, m))
    };
    let (x, active) = at(1.0, &mut iterations)?;
    if x.norm() <= radius {
        let row_multipliers = active.multipliers(rows.len(), 1.0);
        return Ok(Projection { x, row_multipliers, ball_multiplier: 0.0, iterations });
    }
    let (x0, m0) = at(0.0, &mut iterations)?;
    let f0 = x0.norm() - radius;
    if f0 > radius * 1e-12 {
        return Err(ProjectionError::Infeasible);
    }
    // Bracket [lo, hi] with φ(lo) ≤ 0 < φ(hi); φ(t) = ‖P(t·a)‖ − r.
    let (mut lo, mut f_lo, mut best) = (0.0, f0, (x0, m0));
    let (mut hi, mut f_hi) = (1.0, x.norm() - radius);
    let mut side = 0i8;
    for _ in 0..100 {
        if hi - lo <= 1e-13 || -f_lo <= radius * 1e-12 {
            break;
        }
        let mut t = lo - f_lo * (hi - lo) / (f_hi - f_lo);
        if !(t > lo && t < hi) {
            t = 0.5 * (lo + hi);
        }
        let (xt, mt) = at(t, &mut iterations)?;
        let ft = xt.norm() - radius;
        if ft <= 0.0 {
            (lo, f_lo, best) = (t, ft, (xt, mt));
            if side == -1 {
                f_hi *= 0.5;
            }
            side = -1;
        } else {
            (hi, f_hi) = (t, ft);
            if side == 1 {
                f_lo *= 0.5;
            }
            side = 1;
        }
    }
    let (x, inner) = best;
    // The inner multipliers are those of ½‖x − t·a‖²; divided by t they are the original's,
    // with μ = (1 − t)/t. At t = 0 (the ball only just reachable) μ is unbounded: report the
    // largest finite value.
    let t = lo.max(f64::MIN_POSITIVE);
    Ok(Projection {
        x,
        row_multipliers: inner.multipliers(rows.len(), t),
        ball_multiplier: (1.0 - t) / t,
        iterations,
    })
}

/// The active rows of a polyhedron projection (at most three in R³, in the order they became
/// active) and their multipliers.
#[derive(Debug, Clone, Copy, Default)]
struct ActiveRows {
    rows: [usize; 3],
    lambda: [f64; 3],
    len: usize,
}

impl ActiveRows {
    fn contains(&self, k: usize) -> bool {
        self.rows[..self.len].contains(&k)
    }

    fn push(&mut self, k: usize, lambda: f64) {
        self.rows[self.len] = k;
        self.lambda[self.len] = lambda;
        self.len += 1;
    }

    /// Drop entry `j`, keeping the others' order.
    fn remove(&mut self, j: usize) {
        self.rows.copy_within(j + 1..self.len, j);
        self.lambda.copy_within(j + 1..self.len, j);
        self.len -= 1;
    }

    /// Every row's multiplier divided by `t` (zero for rows not active).
    fn multipliers(&self, rows: usize, t: f64) -> Vec<f64> {
        let mut out = vec![0.0; rows];
        for (&k, &l) in self.rows[..self.len].iter().zip(&self.lambda[..self.len]) {
            out[k] = l.max(0.0) / t;
        }
        out
    }
}

/// Project `c` onto `{x : rows hold}`: the point, the active rows and the steps taken.
fn project_polyhedron(
    c: &Vector3<f64>,
    rows: &[HalfSpaceRow],
) -> Result<(Vector3<f64>, ActiveRows, u32), ProjectionError> {
    let mut x = *c;
    let mut active = ActiveRows::default();
    let mut steps = 0;
    let slack = |x: &Vector3<f64>, r: &HalfSpaceRow| r.g.dot(x) - r.h;
    loop {
        // The most violated row not yet active.
        let mut worst: Option<(usize, f64)> = None;
        for (k, r) in rows.iter().enumerate() {
            let s = slack(&x, r);
            if s < -FEASIBILITY_TOL * (1.0 + r.h.abs())
                && !active.contains(k)
                && worst.is_none_or(|(_, w)| s < w)
            {
                worst = Some((k, s));
            }
        }
        let Some((p, _)) = worst else { break };
        let np = rows[p].g;
        let mut lambda_p = 0.0;
        loop {
            steps += 1;
            if steps > MAX_STEPS {
                return Err(ProjectionError::NotConverged);
            }
            let (z, r) = directions(rows, &active, &np);
            let s = slack(&x, &rows[p]);
            let zz = z.dot(&np);
            let full = if zz > 1e-14 * np.norm_squared() { -s / zz } else { f64::INFINITY };
            // The first active multiplier the dual step drives to zero.
            let mut block: Option<(usize, f64)> = None;
            for (j, (&l, &rj)) in active.lambda[..active.len].iter().zip(&r).enumerate() {
                if rj > 0.0 {
                    let tj = l / rj;
                    if block.is_none_or(|(_, b)| tj < b) {
                        block = Some((j, tj));
                    }
                }
            }
            let partial = block.map_or(f64::INFINITY, |(_, t)| t);
            let t = full.min(partial);
            if !t.is_finite() {
                return Err(ProjectionError::Infeasible);
            }
            if full.is_finite() {
                x += z * t;
            }
            for (l, rj) in active.lambda[..active.len].iter_mut().zip(&r) {
                *l -= t * rj;
            }
            lambda_p += t;
            if full <= partial {
                active.push(p, lambda_p);
                break;
            }
            let (j, _) = block.expect("a finite partial step has a blocking row");
            active.remove(j);
        }
    }
    Ok((x, active, steps))
}

/// The primal direction (the new normal projected onto the null space of the active normals)
/// and the dual direction `(NNᵀ)⁻¹N·np` for the active rows (its first `active.len` entries).
fn directions(rows: &[HalfSpaceRow], active: &ActiveRows, np: &Vector3<f64>) -> (Vector3<f64>, [f64; 3]) {
    let n: [Vector3<f64>; 3] =
        std::array::from_fn(|j| if j < active.len { rows[active.rows[j]].g } else { Vector3::zeros() });
    let b: [f64; 3] = std::array::from_fn(|j| n[j].dot(np));
    let r: [f64; 3] = match active.len {
        0 => [0.0; 3],
        1 => [b[0] / n[0].norm_squared(), 0.0, 0.0],
        2 => {
            let gram = Matrix2::new(n[0].dot(&n[0]), n[0].dot(&n[1]), n[1].dot(&n[0]), n[1].dot(&n[1]));
            match gram.try_inverse() {
                Some(inv) => {
                    let v = inv * Vector2::new(b[0], b[1]);
                    [v[0], v[1], 0.0]
                }
                None => [0.0; 3],
            }
        }
        _ => {
            let m = Matrix3::from_columns(&[n[0], n[1], n[2]]);
            // Three independent normals span R³: np = Σ rⱼ nⱼ.
            match m.try_inverse() {
                Some(inv) => {
                    let v = inv * np;
                    [v[0], v[1], v[2]]
                }
                None => [0.0; 3],
            }
        }
    };
    if active.len >= 3 {
        return (Vector3::zeros(), r);
    }
    let mut z = *np;
    for (g, rj) in n.iter().zip(&r).take(active.len) {
        z -= g * *rj;
    }
    (z, r)
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// The optimality conditions of `min ½‖x − a‖²  s.t.  Gx ≥ h, ‖x‖ ≤ r` at `p`: feasibility,
    /// non-negative multipliers, complementarity and stationarity `x − a + μx = Σλg`.
    fn kkt_residual(a: &Vector3<f64>, rows: &[HalfSpaceRow], r: f64, p: &Projection) -> f64 {
        let x = p.x;
        let mut worst: f64 = (x.norm() - r).max(0.0);
        let mut grad = x - a + x * p.ball_multiplier;
        for (row, &l) in rows.iter().zip(&p.row_multipliers) {
            let s = row.g.dot(&x) - row.h;
            worst = worst.max(-s).max(-l).max((l * s).abs());
            grad -= row.g * l;
        }
        worst = worst.max((p.ball_multiplier * (x.norm() - r)).abs());
        worst.max(grad.amax())
    }

    #[test]
    fn random_projections_satisfy_the_optimality_conditions() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut ball_active = 0;
        for case in 0..3000 {
            let m = rng.random_range(0..9);
            // Rows that the origin satisfies (the filter's rows do when the last step was safe).
            let rows: Vec<HalfSpaceRow> = (0..m)
                .map(|_| {
                    let g = Vector3::new(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    );
                    HalfSpaceRow { g, h: -rng.random_range(0.0..0.05) }
                })
                .collect();
            let a = Vector3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
            );
            let r = rng.random_range(0.005..0.1);
            let p = project(&a, &rows, r).unwrap_or_else(|e| panic!("case {case}: {e:?}"));
            let res = kkt_residual(&a, &rows, r, &p);
            assert!(res < 1e-9, "case {case}: KKT residual {res} ({p:?})");
            assert!(p.x.norm() <= r * (1.0 + 1e-12));
            ball_active += usize::from(p.ball_multiplier > 0.0);
        }
        assert!(ball_active > 300, "the ball was active in only {ball_active} cases");
    }

    #[test]
    fn contradicting_rows_are_infeasible() {
        let rows = [HalfSpaceRow { g: Vector3::x(), h: 0.1 }, HalfSpaceRow { g: -Vector3::x(), h: 0.0 }];
        assert_eq!(project(&Vector3::zeros(), &rows, 1.0), Err(ProjectionError::Infeasible));
        // Feasible rows out of the ball's reach.
        let far = [HalfSpaceRow { g: Vector3::x(), h: 0.5 }];
        assert_eq!(project(&Vector3::zeros(), &far, 0.1), Err(ProjectionError::Infeasible));
    }
}
