//! The support-margin geometry of foothold placement: the linear sufficient condition's normals
//! about the centre of mass and the achieved margin in the stance feet's hull (split out of
//! `footholds.rs`; the module docs there derive the condition).

/// Stance legs in angular order about `c` and the normal after each (between it and the next), or
/// `None` with fewer than three distinct stance directions.
pub(super) fn support_normals(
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
pub(super) fn hull_margin(points: &[[f64; 2]], c: [f64; 2]) -> f64 {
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
