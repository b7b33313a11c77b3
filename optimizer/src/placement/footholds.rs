//! Foothold placement for the walking leader (SPEC §5): footholds inside each leg's reachable region,
//! as close as possible to the gait's nominal footholds, with the centre of mass inside the support
//! polygon by a margin whenever at least three legs stand.
//!
//! # Reach region
//!
//! A leg's shoulder yaw axis sits at `mount` (body frame) and the leg points along
//! `mount_yaw + α`, `α ∈ [α_min, α_max]`. With the upper-arm joint `body_height` above the ground,
//! the foot on the ground is at horizontal distance `ρ` from that joint with
//! `|l_FA − l_UA| + e ≤ sqrt(ρ² + h²) ≤ l_UA + l_FA − e` (`e` the extension margin, which keeps
//! the knee off the singular straight leg), so from the yaw axis `r = l_SH + ρ ∈ [r_in, r_out]`.
//! The β and γ joint limits are not modelled. The region is an annular sector, which is not convex
//! (its inner arc is concave); its convex inner approximation is the polygon bounded by the two
//! radial edges, `K` chords of the outer arc (chords lie inside the circle) and the tangent to the
//! inner circle at the mid angle (every point beyond it is at least `r_in` from the axis). This needs
//! `α_max − α_min < π` and `r_in / cos(Δα/2) < r_out`.
//!
//! # Support margin
//!
//! Keeping the centre of mass `c` in the hull of the stance feet is bilinear in the footholds. It
//! is replaced by a linear sufficient condition: sort the stance feet by angle about `c`, take unit
//! directions `o_k` between consecutive feet (the outward normals of the nominal support polygon's
//! edges when that polygon is convex around `c`, else the angle bisectors between consecutive
//! feet), and require each foot to satisfy `o_kᵀ(f − c) ≥ m` for the normals on both sides of it.
//! Every unit direction `d` is a non-negative combination `μ₁o_k + μ₂o_{k+1}` with `μ₁ + μ₂ ≥ 1`
//! (consecutive normals are less than π apart), and the foot shared by both rows gives
//! `dᵀ(f − c) ≥ m`; so the support function of the hull is at least `m` in every direction: the
//! disc of radius `m` about `c` lies in the support polygon. With fewer than three stance legs the
//! polygon has no interior and the constraint is skipped (reported in [`SupportCheck`]).
//!
//! Active-constraint indices: reach by `leg · (K + 3) + edge`; support margin by `2·leg` (normal
//! before the foot in angular order) and `2·leg + 1` (after).
//!
//! ## References
//! - Kajita et al., *Introduction to Humanoid Robotics*, Springer 2014, §3 (support polygon).
//! - Deits, Tedrake, "Footstep planning on uneven terrain with mixed-integer convex optimization",
//!   Humanoids 2014 (convex inner approximations of reachable regions).
//! - Boyd, Vandenberghe, *Convex Optimization*, CUP 2004, §3.1.3 (support functions).

mod support;

use serde::{Deserialize, Serialize};

use super::qp::{Cone, Qp};
use super::{ConstraintSet, PlacementError, PlacementOutcome, Solved, SolverSettings, check_positive};
use support::{hull_margin, support_normals};

/// One leg's kinematic parameters (plain data; SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LegGeometry {
    /// Shoulder yaw axis in the body frame (x forward, y left), m.
    pub mount: [f64; 2],
    /// Direction the leg points at α = 0, rad from the body x axis.
    pub mount_yaw: f64,
    /// Shoulder link l_SH, m.
    pub l_sh: f64,
    /// Upper arm l_UA, m.
    pub l_ua: f64,
    /// Forearm l_FA, m.
    pub l_fa: f64,
    /// Shoulder yaw range `[α_min, α_max]` relative to `mount_yaw`, rad.
    pub alpha_range: [f64; 2],
}

/// Settings of foothold placement: plain data, validated by [`FootholdSettings::validate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FootholdSettings {
    /// Required distance of the centre of mass from the support polygon's edges, m. Default 0.02.
    pub com_margin: f64,
    /// Chords approximating the outer reach arc (`K`). Default 4.
    pub arc_segments: usize,
    /// Margin kept from full extension and full fold of the leg, m. Default 0.01.
    pub extension_margin: f64,
    /// Interior-point settings. Default [`SolverSettings::default`].
    pub solver: SolverSettings,
}

/// A convex polygon in the ground plane, world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReachPolygon {
    /// Vertices in counter-clockwise order, m.
    pub vertices: Vec<[f64; 2]>,
    /// Edges as half-planes `a·x ≤ c` with unit `a`, in the vertices' order.
    pub halfplanes: Vec<([f64; 2], f64)>,
}

/// The foothold problem for one instant: body pose, nominal footholds, stance set.
#[derive(Debug, Clone, Copy)]
pub struct FootholdProblem<'a> {
    /// The legs, in the order of `nominal` and `stance`.
    pub legs: &'a [LegGeometry],
    /// Body position in the ground plane, m (world frame).
    pub body_xy: [f64; 2],
    /// Body yaw, rad.
    pub body_yaw: f64,
    /// Height of the upper-arm joints above the ground, m (SPEC eq. 1: `H = sin β_init·l_UA + l_FA`).
    pub body_height: f64,
    /// The gait's nominal foothold of each leg, world ground plane, m.
    pub nominal: &'a [[f64; 2]],
    /// Which legs stand (support the body) in the phase being planned.
    pub stance: &'a [bool],
    /// Centre of mass projected on the ground, m (world frame).
    pub com: [f64; 2],
}

/// Whether the support-margin constraint was imposed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SupportCheck {
    /// Imposed; `achieved_margin` is the centre of mass's true distance inside the hull of the stance
    /// footholds, m (≥ `com_margin` by construction).
    Enforced {
        /// Distance from the centre of mass to the nearest hull edge (negative outside), m.
        achieved_margin: f64,
    },
    /// Skipped: fewer than three stance legs, the support polygon has no interior.
    Skipped {
        /// Number of stance legs.
        stance_legs: usize,
    },
}

/// Solved foothold placement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FootholdPlacement {
    /// Chosen foothold per leg, world ground plane, m.
    pub footholds: Vec<[f64; 2]>,
    /// Each leg's reach polygon, world frame.
    pub reach: Vec<ReachPolygon>,
    /// What happened to the support-margin constraint.
    pub support: SupportCheck,
}

impl LegGeometry {
    /// A leg of the paper's leader (Table 1: l_SH 0.093, l_UA 0.154, l_FA 0.206 m) at `mount_yaw`
    /// and `mount_radius` from the body centre, with α ∈ [−45°, 45°]. The mount radius is not given in
    /// the paper; the caller chooses it.
    pub fn paper(mount_yaw: f64, mount_radius: f64) -> Self {
        let q = std::f64::consts::FRAC_PI_4;
        Self {
            mount: [mount_radius * mount_yaw.cos(), mount_radius * mount_yaw.sin()],
            mount_yaw,
            l_sh: 0.093,
            l_ua: 0.154,
            l_fa: 0.206,
            alpha_range: [-q, q],
        }
    }

    /// Radial reach `[r_in, r_out]` from the yaw axis at `body_height`, m.
    pub fn radial_reach(
        &self,
        leg: usize,
        body_height: f64,
        margin: f64,
    ) -> Result<[f64; 2], PlacementError> {
        for (what, v) in
            [("l_sh", self.l_sh), ("l_ua", self.l_ua), ("l_fa", self.l_fa), ("body_height", body_height)]
        {
            check_positive(what, v)?;
        }
        let outer = self.l_ua + self.l_fa - margin;
        if body_height >= outer {
            return Err(PlacementError::GroundOutOfReach { leg, body_height, reach: outer });
        }
        let inner = (self.l_fa - self.l_ua).abs() + margin;
        let rho_min = (inner * inner - body_height * body_height).max(0.0).sqrt();
        let rho_max = (outer * outer - body_height * body_height).sqrt();
        Ok([self.l_sh + rho_min, self.l_sh + rho_max])
    }

    /// The convex inner approximation of the reach region, in the world frame for a body at
    /// `body_xy` with yaw `body_yaw` (module docs).
    pub fn reach_polygon(
        &self,
        leg: usize,
        body_xy: [f64; 2],
        body_yaw: f64,
        body_height: f64,
        settings: &FootholdSettings,
    ) -> Result<ReachPolygon, PlacementError> {
        let finite = self.mount.iter().chain(&self.alpha_range).chain(&body_xy).all(|v| v.is_finite())
            && self.mount_yaw.is_finite()
            && body_yaw.is_finite();
        if !finite {
            return Err(PlacementError::NonFinite { what: format!("leg {leg} geometry or body pose") });
        }
        let [a0, a1] = self.alpha_range;
        let span = a1 - a0;
        if !(span > 0.0 && span < std::f64::consts::PI) {
            return Err(PlacementError::OutOfRange {
                what: "alpha_range span",
                value: span,
                expected: "in (0, π) rad",
            });
        }
        let [r_in, r_out] = self.radial_reach(leg, body_height, settings.extension_margin)?;
        let r_edge = r_in / (span / 2.0).cos();
        if r_edge >= r_out {
            return Err(PlacementError::OutOfRange {
                what: "inner reach on the sector edge",
                value: r_edge,
                expected: "< outer reach (α span too wide for the annulus)",
            });
        }
        let (cy, sy) = (body_yaw.cos(), body_yaw.sin());
        let axis = [
            body_xy[0] + cy * self.mount[0] - sy * self.mount[1],
            body_xy[1] + sy * self.mount[0] + cy * self.mount[1],
        ];
        let base = body_yaw + self.mount_yaw;
        let at =
            |angle: f64, r: f64| [axis[0] + r * (base + angle).cos(), axis[1] + r * (base + angle).sin()];
        let k = settings.arc_segments;
        let mut vertices = Vec::with_capacity(k + 3);
        vertices.push(at(a0, r_edge));
        vertices.extend((0..=k).map(|i| at(a0 + span * i as f64 / k as f64, r_out)));
        vertices.push(at(a1, r_edge));
        Ok(ReachPolygon::from_ccw(vertices))
    }
}

impl Default for FootholdSettings {
    fn default() -> Self {
        Self { com_margin: 0.02, arc_segments: 4, extension_margin: 0.01, solver: SolverSettings::default() }
    }
}

impl FootholdSettings {
    /// Check every field is in range.
    pub fn validate(&self) -> Result<(), PlacementError> {
        if !(self.com_margin.is_finite() && self.com_margin >= 0.0) {
            return Err(PlacementError::OutOfRange {
                what: "com_margin",
                value: self.com_margin,
                expected: "≥ 0",
            });
        }
        if !(1..=64).contains(&self.arc_segments) {
            return Err(PlacementError::OutOfRange {
                what: "arc_segments",
                value: self.arc_segments as f64,
                expected: "in 1..=64",
            });
        }
        if !(self.extension_margin.is_finite() && self.extension_margin >= 0.0) {
            return Err(PlacementError::OutOfRange {
                what: "extension_margin",
                value: self.extension_margin,
                expected: "≥ 0",
            });
        }
        self.solver.validate()
    }
}

impl ReachPolygon {
    /// Whether `p` satisfies every edge within `tol`, m.
    pub fn contains(&self, p: [f64; 2], tol: f64) -> bool {
        self.halfplanes.iter().all(|(a, c)| a[0] * p[0] + a[1] * p[1] <= c + tol)
    }

    fn from_ccw(vertices: Vec<[f64; 2]>) -> Self {
        let halfplanes = (0..vertices.len())
            .map(|i| {
                let (p, q) = (vertices[i], vertices[(i + 1) % vertices.len()]);
                let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
                let len = dx.hypot(dy);
                let a = [dy / len, -dx / len];
                (a, a[0] * p[0] + a[1] * p[1])
            })
            .collect();
        Self { vertices, halfplanes }
    }
}

/// Choose footholds (module docs). Variables are the footholds relative to their nominal, so the
/// objective `Σ‖f − f_nom‖²` (m²) is well conditioned anywhere in the world.
pub fn place_footholds(
    problem: &FootholdProblem<'_>,
    settings: &FootholdSettings,
) -> Result<PlacementOutcome<FootholdPlacement>, PlacementError> {
    settings.validate()?;
    let n = problem.legs.len();
    if n == 0 {
        return Err(PlacementError::Empty { what: "legs" });
    }
    for (what, got) in [("nominal footholds", problem.nominal.len()), ("stance flags", problem.stance.len())]
    {
        if got != n {
            return Err(PlacementError::SizeMismatch { what, got, expected: n });
        }
    }
    let finite = problem.nominal.iter().flatten().chain(&problem.com).all(|v| v.is_finite());
    if !finite {
        return Err(PlacementError::NonFinite { what: "nominal footholds or centre of mass".into() });
    }
    let reach = problem
        .legs
        .iter()
        .enumerate()
        .map(|(i, leg)| {
            leg.reach_polygon(i, problem.body_xy, problem.body_yaw, problem.body_height, settings)
        })
        .collect::<Result<Vec<_>, _>>()?;

    let mut qp = Qp::new(2 * n);
    for v in 0..2 * n {
        qp.add_p(v, v, 2.0);
    }
    qp.begin(ConstraintSet::Reach, Cone::Nonneg);
    for (i, poly) in reach.iter().enumerate() {
        let f = problem.nominal[i];
        for (a, c) in &poly.halfplanes {
            qp.row(&[(2 * i, a[0]), (2 * i + 1, a[1])], c - a[0] * f[0] - a[1] * f[1]);
        }
    }
    let stance: Vec<usize> = (0..n).filter(|&i| problem.stance[i]).collect();
    let normals = support_normals(&stance, problem.nominal, problem.com);
    if let Some((order, normals)) = &normals {
        qp.begin(ConstraintSet::SupportMargin, Cone::Nonneg);
        let c = problem.com;
        let k = order.len();
        // Rows in leg order so that the index is 2·leg + side.
        let mut rows: Vec<(usize, usize, [f64; 2])> = Vec::with_capacity(2 * k);
        for (pos, &leg) in order.iter().enumerate() {
            rows.push((leg, 0, normals[(pos + k - 1) % k]));
            rows.push((leg, 1, normals[pos]));
        }
        rows.sort_by_key(|r| (r.0, r.1));
        for leg in 0..n {
            for side in 0..2 {
                match rows.iter().find(|r| r.0 == leg && r.1 == side) {
                    Some(&(_, _, o)) => {
                        let f = problem.nominal[leg];
                        let rhs = -settings.com_margin + o[0] * (f[0] - c[0]) + o[1] * (f[1] - c[1]);
                        qp.row(&[(2 * leg, -o[0]), (2 * leg + 1, -o[1])], rhs);
                    }
                    // Swing legs keep their index slot with a row that always holds.
                    None => {
                        qp.row(&[], 1.0);
                    }
                }
            }
        }
    }
    Ok(match qp.solve(&settings.solver)? {
        PlacementOutcome::Solved(s) => {
            let footholds: Vec<[f64; 2]> = problem
                .nominal
                .iter()
                .enumerate()
                .map(|(i, f)| [f[0] + s.solution[2 * i], f[1] + s.solution[2 * i + 1]])
                .collect();
            let support = if normals.is_some() {
                let feet: Vec<[f64; 2]> = stance.iter().map(|&i| footholds[i]).collect();
                SupportCheck::Enforced { achieved_margin: hull_margin(&feet, problem.com) }
            } else {
                SupportCheck::Skipped { stance_legs: stance.len() }
            };
            PlacementOutcome::Solved(Solved {
                solution: FootholdPlacement { footholds, reach, support },
                objective: s.objective.max(0.0),
                active: s.active,
                iterations: s.iterations,
                reduced_accuracy: s.reduced_accuracy,
            })
        }
        PlacementOutcome::Infeasible { constraint_sets } => PlacementOutcome::Infeasible { constraint_sets },
        PlacementOutcome::NotConverged { iterations, reason } => {
            PlacementOutcome::NotConverged { iterations, reason }
        }
    })
}

#[cfg(test)]
mod tests;
