//! Platform sway of the walking leader: the body as an inverted pendulum about its support line,
//! driven by the offset of the centre of mass that the moving legs create, and stopped by the
//! lifted feet that touch the ground when it tips.
//!
//! # Model
//!
//! The support is the convex hull of the stance feet. If the centre of mass (CoM) projects inside a
//! support polygon of three or four feet, the body is held level (target tilt 0). Otherwise the body
//! tips about the support line (two feet), or the polygon edge nearest to the CoM, towards the CoM:
//!
//! * a rigid robot on two feet can turn freely about the line through them (its joints do not
//!   resist a rotation about an axis through both contacts); only the footrest pads do. A pad of
//!   half-width w holds the body level while the CoM is within w of the line; beyond that the
//!   body tips, resisted by an optional torsional stiffness k about the line (pad compliance) and
//!   destabilised by gravity, m·g·h (h the CoM height): θ_free = m·g·(e − w) / (k − m·g·h), e the
//!   CoM's horizontal distance from the line, unbounded if k ≤ m·g·h (the default k = 0);
//! * the tilt stops where the first lifted foot on the tipping side touches the ground:
//!   θ_contact = min_j z_j / r_j (z_j its height, r_j its distance from the line).
//!
//! The target tilt is min(θ_free, θ_contact) towards the CoM side; the tilt vector (the horizontal
//! direction and amount by which the top of the body leans) follows it as a damped second-order
//! system with natural frequency sqrt(g/h) (a pendulum of the CoM's height), and cannot pass the
//! contact limit (an inelastic stop). A tilt beyond `max_tilt_rad` with no foot to catch it is a
//! fall and is reported as an error.
//!
//! This is why the trot sways more: two diagonal feet never enclose the CoM, and its swing feet rise
//! high on the spiral, so the body leans onto the lowest one; the type-2 step is supported by three
//! or four feet except during the push, when its lifted legs hover only the swing height above the
//! ground.
//!
//! ## References
//!
//! * S. Kajita et al., *Introduction to Humanoid Robotics* (2014), §3.1–3.2: support polygon and the
//!   inverted-pendulum model.
//! * R. B. McGhee, A. A. Frank, "On the stability properties of quadruped creeping gaits",
//!   *Mathematical Biosciences* 3 (1968): static stability margin of quadruped gaits.

use serde::{Deserialize, Serialize};

use crate::Vec3;

/// Settings of the sway model (plain data; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SwaySettings {
    /// Whether to simulate sway at all. Default true.
    pub enabled: bool,
    /// Half-width w of a footrest's contact pad across the support line, m: the CoM may be this
    /// far from the line before the body tips. Default 0.01 (not in the paper, whose 44 mm wrist
    /// carries a rounded footrest; a guess of its flat part).
    pub footrest_half_width_m: f64,
    /// Torsional stiffness k about a two-foot support line once the body tips (pad compliance),
    /// N·m/rad. Default 0: point contact beyond the pad, so a tipping body leans until a lifted
    /// foot touches the ground. Values above m·g·h (≈ 16 N·m/rad for the default robot) make the
    /// lean compliance-limited instead.
    pub line_stiffness_nm_per_rad: f64,
    /// Damping ratio of the sway oscillation. Default 0.3.
    pub damping_ratio: f64,
    /// A lean beyond this with no foot to catch it counts as a fall, rad. Default 0.35 (20°).
    pub max_tilt_rad: f64,
    /// Integration substeps per command period. Default 4.
    pub substeps: u32,
}

/// The sway state: lean vector (body frame, horizontal; the direction the top of the body moves,
/// small-angle rad) and its rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct SwayState {
    pub tilt: [f64; 2],
    pub rate: [f64; 2],
}

/// What the support looks like at one command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SwayTarget {
    /// Target lean vector, rad.
    pub tilt: [f64; 2],
    /// Unit tipping direction and the contact limit along it (rad), when the body tips.
    pub stop: Option<([f64; 2], f64)>,
    /// CoM height above the ground, m.
    pub com_height: f64,
}

/// Why the sway model could not continue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum SwayFailure {
    /// The body leans past the limit with nothing to stop it: (CoM offset from the support, m).
    Falls(f64),
}

impl Default for SwaySettings {
    fn default() -> Self {
        Self {
            enabled: true,
            footrest_half_width_m: 0.01,
            line_stiffness_nm_per_rad: 0.0,
            damping_ratio: 0.3,
            max_tilt_rad: 0.35,
            substeps: 4,
        }
    }
}

impl SwaySettings {
    /// Check the fields: stiffness ≥ 0, damping ratio ≥ 0, 0 < max tilt < 90°, 1–1000 substeps.
    pub fn validate(&self) -> Result<(), (&'static str, f64)> {
        let k = self.line_stiffness_nm_per_rad;
        if !k.is_finite() || k < 0.0 {
            return Err(("sway.line_stiffness_nm_per_rad", k));
        }
        let w = self.footrest_half_width_m;
        if !w.is_finite() || !(0.0..=0.2).contains(&w) {
            return Err(("sway.footrest_half_width_m", w));
        }
        if !self.damping_ratio.is_finite() || self.damping_ratio < 0.0 {
            return Err(("sway.damping_ratio", self.damping_ratio));
        }
        if !self.max_tilt_rad.is_finite()
            || self.max_tilt_rad <= 0.0
            || self.max_tilt_rad >= std::f64::consts::FRAC_PI_2
        {
            return Err(("sway.max_tilt_rad", self.max_tilt_rad));
        }
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(("sway.substeps", f64::from(self.substeps)));
        }
        Ok(())
    }
}

/// The quasi-static target lean for feet `feet` (body frame), `stance` flags, CoM `com`, total mass
/// `mass` (kg) and gravity `g`.
pub(crate) fn target(
    settings: &SwaySettings,
    feet: &[Vec3; 4],
    stance: &[bool; 4],
    com: &Vec3,
    mass: f64,
    g: f64,
) -> Result<SwayTarget, SwayFailure> {
    let mut ground = 0.0;
    let mut n = 0usize;
    let mut pts = [[0.0f64; 2]; 4];
    for leg in 0..4 {
        if stance[leg] {
            ground += feet[leg].z;
            pts[n] = [feet[leg].x, feet[leg].y];
            n += 1;
        }
    }
    if n == 0 {
        return Err(SwayFailure::Falls(0.0));
    }
    ground /= n as f64;
    let com_height = (com.z - ground).max(1e-3);
    let c = [com.x, com.y];
    let level = SwayTarget { tilt: [0.0; 2], stop: None, com_height };
    // The support line (or edge) the body would tip about, as a point and a unit direction.
    let (p, u) = match n {
        1 => {
            let d = [c[0] - pts[0][0], c[1] - pts[0][1]];
            let len = d[0].hypot(d[1]);
            if len < 1e-9 {
                return Ok(level);
            }
            (pts[0], [-d[1] / len, d[0] / len])
        }
        2 => {
            let d = [pts[1][0] - pts[0][0], pts[1][1] - pts[0][1]];
            let len = d[0].hypot(d[1]);
            if len < 1e-9 {
                return Err(SwayFailure::Falls(0.0));
            }
            (pts[0], [d[0] / len, d[1] / len])
        }
        _ => match nearest_violated_edge(&pts[..n], c) {
            None => return Ok(level),
            Some(edge) => edge,
        },
    };
    // Unit normal towards the CoM and the CoM's distance from the line.
    let mut normal = [-u[1], u[0]];
    let mut e = (c[0] - p[0]) * normal[0] + (c[1] - p[1]) * normal[1];
    if e < 0.0 {
        normal = [-normal[0], -normal[1]];
        e = -e;
    }
    let beyond = e - settings.footrest_half_width_m;
    if beyond <= 1e-9 {
        return Ok(level);
    }
    let k_net = settings.line_stiffness_nm_per_rad - mass * g * com_height;
    let free = if k_net > 0.0 { mass * g * beyond / k_net } else { f64::INFINITY };
    let mut contact = f64::INFINITY;
    for leg in 0..4 {
        if stance[leg] {
            continue;
        }
        let r = (feet[leg].x - p[0]) * normal[0] + (feet[leg].y - p[1]) * normal[1];
        if r > 1e-3 {
            contact = contact.min((feet[leg].z - ground).max(0.0) / r);
        }
    }
    let lean = free.min(contact);
    if lean > settings.max_tilt_rad {
        return Err(SwayFailure::Falls(e));
    }
    let stop = contact.is_finite().then_some((normal, contact));
    Ok(SwayTarget { tilt: [lean * normal[0], lean * normal[1]], stop, com_height })
}

/// Advance the lean by `dt` towards `target`.
pub(crate) fn advance(settings: &SwaySettings, state: &mut SwayState, target: &SwayTarget, g: f64, dt: f64) {
    let omega = (g / target.com_height).sqrt();
    let zeta = settings.damping_ratio;
    let h = dt / f64::from(settings.substeps);
    for _ in 0..settings.substeps {
        for i in 0..2 {
            let acc = omega * omega * (target.tilt[i] - state.tilt[i]) - 2.0 * zeta * omega * state.rate[i];
            state.rate[i] += acc * h;
            state.tilt[i] += state.rate[i] * h;
        }
        if let Some((n, limit)) = target.stop {
            let along = state.tilt[0] * n[0] + state.tilt[1] * n[1];
            if along > limit {
                // The lifted foot has touched the ground: an inelastic stop along n.
                let excess = along - limit;
                state.tilt[0] -= excess * n[0];
                state.tilt[1] -= excess * n[1];
                let v = state.rate[0] * n[0] + state.rate[1] * n[1];
                if v > 0.0 {
                    state.rate[0] -= v * n[0];
                    state.rate[1] -= v * n[1];
                }
            }
        }
    }
}

/// If `c` lies outside the convex hull of `pts` (3 or 4 points), the hull edge it is farthest
/// outside of, as (point, unit direction); `None` if inside.
fn nearest_violated_edge(pts: &[[f64; 2]], c: [f64; 2]) -> Option<([f64; 2], [f64; 2])> {
    let hull = convex_hull(pts);
    let m = hull.len;
    if m < 3 {
        // Collinear feet: a line support through the two extreme points.
        let (a, b) = (hull.pts[0], hull.pts[m.saturating_sub(1)]);
        let d = [b[0] - a[0], b[1] - a[1]];
        let len = d[0].hypot(d[1]).max(1e-12);
        return Some((a, [d[0] / len, d[1] / len]));
    }
    let mut worst: Option<(f64, [f64; 2], [f64; 2])> = None;
    for i in 0..m {
        let a = hull.pts[i];
        let b = hull.pts[(i + 1) % m];
        let d = [b[0] - a[0], b[1] - a[1]];
        let len = d[0].hypot(d[1]);
        if len < 1e-12 {
            continue;
        }
        let u = [d[0] / len, d[1] / len];
        // Counter-clockwise hull: outside is to the right of the edge.
        let out = -(u[0] * (c[1] - a[1]) - u[1] * (c[0] - a[0]));
        if out > 0.0 && worst.is_none_or(|(w, _, _)| out > w) {
            worst = Some((out, a, u));
        }
    }
    worst.map(|(_, a, u)| (a, u))
}

#[derive(Debug, Clone, Copy)]
struct Hull {
    pts: [[f64; 2]; 4],
    len: usize,
}

/// Counter-clockwise convex hull of up to four points (monotone chain).
fn convex_hull(input: &[[f64; 2]]) -> Hull {
    let mut p = [[0.0; 2]; 4];
    let n = input.len().min(4);
    p[..n].copy_from_slice(&input[..n]);
    p[..n].sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross =
        |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut h = [[0.0; 2]; 8];
    let mut k = 0usize;
    for &pt in &p[..n] {
        while k >= 2 && cross(h[k - 2], h[k - 1], pt) <= 0.0 {
            k -= 1;
        }
        h[k] = pt;
        k += 1;
    }
    let lower = k + 1;
    for &pt in p[..n].iter().rev().skip(1) {
        while k >= lower && cross(h[k - 2], h[k - 1], pt) <= 0.0 {
            k -= 1;
        }
        h[k] = pt;
        k += 1;
    }
    let len = if n <= 1 { n } else { k - 1 };
    let mut out = Hull { pts: [[0.0; 2]; 4], len: len.min(4) };
    out.pts[..out.len].copy_from_slice(&h[..out.len]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn feet() -> [Vec3; 4] {
        [
            Vector3::new(0.2, 0.2, -0.3),
            Vector3::new(-0.2, 0.2, -0.3),
            Vector3::new(-0.2, -0.2, -0.3),
            Vector3::new(0.2, -0.2, -0.3),
        ]
    }

    #[test]
    fn inside_the_polygon_the_body_stays_level() {
        let t =
            target(&SwaySettings::default(), &feet(), &[true; 4], &Vector3::new(0.05, 0.0, 0.0), 5.0, 9.81)
                .unwrap();
        assert_eq!(t.tilt, [0.0, 0.0]);
        // Three feet, CoM inside the triangle.
        let t = target(
            &SwaySettings::default(),
            &feet(),
            &[true, true, false, true],
            &Vector3::new(0.05, 0.0, 0.0),
            5.0,
            9.81,
        )
        .unwrap();
        assert_eq!(t.tilt, [0.0, 0.0]);
    }

    #[test]
    fn on_a_diagonal_the_body_leans_towards_the_com_until_a_foot_touches() {
        let mut f = feet();
        f[1].z = -0.3 + 0.01; // leg 1 lifted 1 cm
        f[3].z = -0.3 + 0.05;
        let s = SwaySettings::default();
        // CoM on leg 1's side of the 0–2 diagonal, 2.8 cm from it (beyond the 1 cm pad).
        let com = Vector3::new(-0.02, 0.02, 0.0);
        let t = target(&s, &f, &[true, false, true, false], &com, 5.0, 9.81).unwrap();
        let lean = t.tilt[0].hypot(t.tilt[1]);
        let r1 = 0.2 * 2f64.sqrt();
        assert!((lean - 0.01 / r1).abs() < 1e-9, "contact-limited by leg 1: {lean}");
        assert!(t.tilt[0] < 0.0 && t.tilt[1] > 0.0);
        // With the CoM on the diagonal, or within the pad's half-width of it, there is no lean.
        let t = target(&s, &f, &[true, false, true, false], &Vector3::zeros(), 5.0, 9.81).unwrap();
        assert_eq!(t.tilt, [0.0, 0.0]);
        let t = target(&s, &f, &[true, false, true, false], &Vector3::new(-0.005, 0.005, 0.0), 5.0, 9.81)
            .unwrap();
        assert_eq!(t.tilt, [0.0, 0.0]);
    }

    #[test]
    fn stiffness_limits_the_lean_when_feet_are_high() {
        let mut f = feet();
        f[1].z = 0.0;
        f[3].z = 0.0;
        let s = SwaySettings { line_stiffness_nm_per_rad: 40.0, ..SwaySettings::default() };
        let com = Vector3::new(-0.02, 0.02, 0.0);
        let t = target(&s, &f, &[true, false, true, false], &com, 5.0, 9.81).unwrap();
        let e = 0.02 * 2f64.sqrt() - s.footrest_half_width_m;
        let expected = 5.0 * 9.81 * e / (s.line_stiffness_nm_per_rad - 5.0 * 9.81 * 0.3);
        assert!((t.tilt[0].hypot(t.tilt[1]) - expected).abs() < 1e-9);
    }

    #[test]
    fn no_foot_to_catch_a_large_lean_is_a_fall() {
        let f = feet();
        let s = SwaySettings::default();
        let r = target(&s, &f, &[true, false, true, false], &Vector3::new(0.0, 0.05, 0.0), 5.0, 9.81);
        // Legs 1 and 3 are at ground height: contact stops the lean at 0 instead of a fall.
        assert_eq!(r.unwrap().tilt, [0.0, 0.0]);
        let mut high = f;
        high[1].z = 1.0;
        high[3].z = 1.0;
        assert!(
            target(&s, &high, &[true, false, true, false], &Vector3::new(0.0, 0.05, 0.0), 5.0, 9.81).is_err()
        );
    }

    #[test]
    fn dynamics_settle_on_the_target_and_respect_the_stop() {
        let s = SwaySettings::default();
        let t = SwayTarget { tilt: [0.02, 0.0], stop: Some(([1.0, 0.0], 0.021)), com_height: 0.3 };
        let mut st = SwayState::default();
        let mut max: f64 = 0.0;
        for _ in 0..400 {
            advance(&s, &mut st, &t, 9.81, 0.025);
            max = max.max(st.tilt[0]);
        }
        assert!((st.tilt[0] - 0.02).abs() < 1e-6);
        assert!(max <= 0.021 + 1e-12, "overshoot stopped by the contact: {max}");
    }

    #[test]
    fn hull_of_a_square_and_a_point_outside() {
        let pts = [[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]];
        assert!(nearest_violated_edge(&pts, [0.0, 0.0]).is_none());
        let (a, u) = nearest_violated_edge(&pts, [1.5, 0.2]).unwrap();
        assert!((a[0] - 1.0).abs() < 1e-12 && u[0].abs() < 1e-12);
    }
}
