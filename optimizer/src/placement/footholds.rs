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

use serde::{Deserialize, Serialize};

use super::qp::{Cone, Qp};
use super::{ConstraintSet, PlacementError, PlacementOutcome, Solved, SolverSettings, check_positive};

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

/// Stance legs in angular order about `c` and the normal after each (between it and the next), or
/// `None` with fewer than three distinct stance directions.
fn support_normals(
    stance: &[usize],
    nominal: &[[f64; 2]],
    c: [f64; 2],
) -> Option<(Vec<usize>, Vec<[f64; 2]>)> {
    let angle = |i: usize| (nominal[i][1] - c[1]).atan2(nominal[i][0] - c[0]);
    let mut order: Vec<usize> = stance.to_vec();
    order.sort_by(|&a, &b| angle(a).total_cmp(&angle(b)));
    let k = order.len();
    if k < 3 || (0..k).any(|p| (angle(order[(p + 1) % k]) - angle(order[p])).abs() < 1e-9) {
        return None;
    }
    let unit = |x: f64, y: f64| {
        let l = x.hypot(y);
        [x / l, y / l]
    };
    let edge_normals: Vec<[f64; 2]> = (0..k)
        .map(|p| {
            let (a, b) = (nominal[order[p]], nominal[order[(p + 1) % k]]);
            unit(b[1] - a[1], a[0] - b[0])
        })
        .collect();
    // Valid when the polygon is convex and wraps c: each normal points away from c past its edge
    // and consecutive normals turn counter-clockwise by less than π.
    let convex = (0..k).all(|p| {
        let (o, q) = (edge_normals[p], edge_normals[(p + 1) % k]);
        let a = nominal[order[p]];
        o[0] * q[1] - o[1] * q[0] > 1e-12 && o[0] * (a[0] - c[0]) + o[1] * (a[1] - c[1]) > 0.0
    });
    let normals = if convex {
        edge_normals
    } else {
        (0..k)
            .map(|p| {
                let (t0, mut t1) = (angle(order[p]), angle(order[(p + 1) % k]));
                if t1 <= t0 {
                    t1 += 2.0 * std::f64::consts::PI;
                }
                let mid = 0.5 * (t0 + t1);
                [mid.cos(), mid.sin()]
            })
            .collect()
    };
    Some((order, normals))
}

/// Signed distance from `c` to the boundary of the convex hull of `points` (positive inside).
fn hull_margin(points: &[[f64; 2]], c: [f64; 2]) -> f64 {
    let mut pts = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross =
        |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    let m = hull.len();
    if m < 3 {
        return f64::NEG_INFINITY;
    }
    (0..m)
        .map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % m]);
            cross(a, b, c) / (b[0] - a[0]).hypot(b[1] - a[1])
        })
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_4;

    fn paper_legs() -> Vec<LegGeometry> {
        (0..4).map(|i| LegGeometry::paper(FRAC_PI_4 * (2 * i + 1) as f64, 0.1)).collect()
    }

    /// SPEC eq. 1 at β_init = 45°.
    const H45: f64 = 0.314_894;

    fn nominal(legs: &[LegGeometry], r: f64) -> Vec<[f64; 2]> {
        legs.iter()
            .map(|l| [l.mount[0] + r * l.mount_yaw.cos(), l.mount[1] + r * l.mount_yaw.sin()])
            .collect()
    }

    fn solved(out: PlacementOutcome<FootholdPlacement>) -> Solved<FootholdPlacement> {
        match out {
            PlacementOutcome::Solved(s) => s,
            other => panic!("not solved: {other:?}"),
        }
    }

    #[test]
    fn radial_reach_matches_spec_stance_extent() {
        // SPEC: β_init = 45° → x0 = 0.1745 m, the horizontal reach from the upper-arm joint.
        let [r_in, r_out] = LegGeometry::paper(0.0, 0.1).radial_reach(0, H45, 0.0).unwrap();
        assert!((r_out - (0.093 + 0.1745)).abs() < 2e-4, "{r_out}");
        assert!((r_in - 0.093).abs() < 1e-12);
        assert!(matches!(
            LegGeometry::paper(0.0, 0.1).radial_reach(2, 0.4, 0.0),
            Err(PlacementError::GroundOutOfReach { leg: 2, .. })
        ));
    }

    #[test]
    fn four_stance_legs_at_nominal_stay_put() {
        let legs = paper_legs();
        let nom = nominal(&legs, 0.2);
        let p = FootholdProblem {
            legs: &legs,
            body_xy: [0.0, 0.0],
            body_yaw: 0.0,
            body_height: H45,
            nominal: &nom,
            stance: &[true; 4],
            com: [0.0, 0.0],
        };
        let s = solved(place_footholds(&p, &FootholdSettings::default()).unwrap());
        assert!(s.objective < 1e-10);
        let SupportCheck::Enforced { achieved_margin } = s.solution.support else { panic!() };
        assert!((achieved_margin - 0.3 * FRAC_PI_4.cos()).abs() < 1e-6);
    }

    #[test]
    fn foothold_out_of_reach_is_pulled_onto_the_polygon() {
        let legs = paper_legs();
        let mut nom = nominal(&legs, 0.2);
        nom[0] = [nom[0][0] + 0.3, nom[0][1] + 0.3];
        let p = FootholdProblem {
            legs: &legs,
            body_xy: [0.5, -0.2],
            body_yaw: 0.3,
            body_height: H45,
            nominal: &nom,
            stance: &[true, false, true, false],
            com: [0.5, -0.2],
        };
        // Nominal footholds were built for a body at the origin; shifted and turned, all must move.
        let s = solved(place_footholds(&p, &FootholdSettings::default()).unwrap());
        for (f, poly) in s.solution.footholds.iter().zip(&s.solution.reach) {
            assert!(poly.contains(*f, 1e-7));
        }
        assert!(s.active.iter().any(|c| c.set == ConstraintSet::Reach && c.index < 7));
        assert_eq!(s.solution.support, SupportCheck::Skipped { stance_legs: 2 });
    }

    #[test]
    fn three_leg_stance_moves_feet_to_keep_the_com_margin() {
        // Stance legs at 45°, 135°, 225°: the COM at the centre lies on the 45°–225° diagonal, so the
        // nominal margin is 0; asking for 3 cm must move feet and leave a true margin of ≥ 3 cm.
        let legs = paper_legs();
        let nom = nominal(&legs, 0.2);
        let stance = [true, true, true, false];
        let mut p = FootholdProblem {
            legs: &legs,
            body_xy: [0.0, 0.0],
            body_yaw: 0.0,
            body_height: H45,
            nominal: &nom,
            stance: &stance,
            com: [0.0, 0.0],
        };
        let feet =
            |f: &[[f64; 2]]| stance.iter().zip(f).filter(|(s, _)| **s).map(|(_, f)| *f).collect::<Vec<_>>();
        assert!(hull_margin(&feet(&nom), p.com).abs() < 1e-12);
        let settings = FootholdSettings { com_margin: 0.03, ..Default::default() };
        let s = solved(place_footholds(&p, &settings).unwrap());
        let SupportCheck::Enforced { achieved_margin } = s.solution.support else { panic!() };
        assert!(achieved_margin >= 0.03 - 1e-7, "{achieved_margin}");
        assert!((hull_margin(&feet(&s.solution.footholds), p.com) - achieved_margin).abs() < 1e-12);
        assert!(s.objective > 1e-6);
        assert!(s.active.iter().any(|c| c.set == ConstraintSet::SupportMargin));
        // An impossible margin is infeasible together with the reach polygons.
        let out = place_footholds(&p, &FootholdSettings { com_margin: 1.0, ..Default::default() }).unwrap();
        assert_eq!(
            out,
            PlacementOutcome::Infeasible {
                constraint_sets: vec![ConstraintSet::Reach, ConstraintSet::SupportMargin]
            }
        );
        p.com = [f64::NAN, 0.0];
        assert!(matches!(place_footholds(&p, &settings), Err(PlacementError::NonFinite { .. })));
        p.com = [0.0, 0.0];
        p.stance = &[true];
        assert!(matches!(place_footholds(&p, &settings), Err(PlacementError::SizeMismatch { .. })));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// The polygon is an inner approximation: every vertex (hence every point) lies in the
        /// annular sector, and it is convex.
        #[test]
        fn reach_polygon_lies_inside_the_annular_sector(
            yaw in -3.0f64..3.0, body_yaw in -3.0f64..3.0, half in 0.1f64..1.2, h in 0.2f64..0.34,
            k in 1usize..8,
        ) {
            let mut leg = LegGeometry::paper(yaw, 0.1);
            leg.alpha_range = [-half, half * 0.8];
            let settings = FootholdSettings { arc_segments: k, ..Default::default() };
            let Ok(poly) = leg.reach_polygon(0, [0.3, -0.1], body_yaw, h, &settings) else {
                return Ok(());
            };
            let [r_in, r_out] = leg.radial_reach(0, h, settings.extension_margin).unwrap();
            let (cb, sb) = (body_yaw.cos(), body_yaw.sin());
            let axis = [0.3 + cb * leg.mount[0] - sb * leg.mount[1], -0.1 + sb * leg.mount[0] + cb * leg.mount[1]];
            for v in &poly.vertices {
                let (dx, dy) = (v[0] - axis[0], v[1] - axis[1]);
                let r = dx.hypot(dy);
                prop_assert!(r >= r_in - 1e-9 && r <= r_out + 1e-9);
                let mut a = dy.atan2(dx) - body_yaw - yaw;
                a = (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
                prop_assert!(a >= -half - 1e-9 && a <= half * 0.8 + 1e-9);
            }
            for v in &poly.vertices {
                prop_assert!(poly.contains(*v, 1e-9));
            }
            // Points strictly inside the polygon are in the sector too (sample the centroid and
            // midpoints towards it).
            let n = poly.vertices.len() as f64;
            let cen = poly.vertices.iter().fold([0.0, 0.0], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
            prop_assert!(poly.contains(cen, 0.0));
            let r = (cen[0] - axis[0]).hypot(cen[1] - axis[1]);
            prop_assert!(r >= r_in && r <= r_out);
        }
    }
}
