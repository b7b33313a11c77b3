//! Candidate pairs for the safety filter: every pair of points closer than a radius, from a
//! uniform grid of cubic cells one radius wide (a cell list), so a step costs O(n log n + pairs)
//! instead of the n²/2 distances of checking every pair. Buffers are kept between calls.
//!
//! The points are sorted by cell (lexicographic in the cell's integer coordinates); for a fixed
//! (x, y) cell offset the three z-neighbours of a cell are one contiguous run of that order, so
//! each occupied cell finds its 26 neighbours with nine binary searches. Whatever the spread of the
//! points, only occupied cells cost anything.
//!
//! ## References
//! - Allen, Tildesley, *Computer Simulation of Liquids*, 2nd ed., OUP 2017, §5.3 (cell lists).

use swarmgear_model::Vec3;

/// A pair `i < j` and the distance between the two points, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Near {
    pub i: usize,
    pub j: usize,
    pub dist: f64,
}

/// The cell list's buffers.
#[derive(Debug, Default)]
pub(super) struct CellList {
    keys: Vec<([i64; 3], usize)>,
    cells: Vec<([i64; 3], usize, usize)>,
}

impl CellList {
    /// Every pair closer than `radius` (> 0) into `out`, sorted by `(i, j)`. Points must be finite.
    pub fn pairs_within(&mut self, points: &[Vec3], radius: f64, out: &mut Vec<Near>) {
        out.clear();
        let Some(first) = points.first() else { return };
        let lo = points.iter().fold(*first, |m, p| m.inf(p));
        self.keys.clear();
        self.keys.extend(points.iter().enumerate().map(|(i, p)| {
            // `as` saturates: a spread beyond 9e18 radii only merges far cells, never splits near ones.
            let c = (p - lo) / radius;
            ([c.x.floor() as i64, c.y.floor() as i64, c.z.floor() as i64], i)
        }));
        self.keys.sort_unstable();
        self.cells.clear();
        for (k, &(key, _)) in self.keys.iter().enumerate() {
            match self.cells.last_mut() {
                Some(last) if last.0 == key => last.2 = k + 1,
                _ => self.cells.push((key, k, k + 1)),
            }
        }
        let r2 = radius * radius;
        for &(key, a0, a1) in &self.cells {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    let from = [key[0] + dx, key[1] + dy, key[2] - 1];
                    let to = [key[0] + dx, key[1] + dy, key[2] + 1];
                    let start = self.cells.partition_point(|c| c.0 < from);
                    for &(_, b0, b1) in self.cells[start..].iter().take_while(|c| c.0 <= to) {
                        for &(_, p) in &self.keys[a0..a1] {
                            for &(_, q) in &self.keys[b0..b1] {
                                if p < q {
                                    let d2 = (points[p] - points[q]).norm_squared();
                                    if d2 < r2 {
                                        out.push(Near { i: p, j: q, dist: d2.sqrt() });
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        out.sort_unstable_by_key(|n| (n.i, n.j));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(points: &[Vec3], radius: f64) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                if (points[i] - points[j]).norm() < radius {
                    out.push((i, j));
                }
            }
        }
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn cell_list_finds_exactly_the_brute_force_pairs(
            pts in prop::collection::vec((-4.0f64..4.0, -4.0f64..4.0, -1.0f64..1.0), 0..80),
            radius in 0.2f64..3.0,
        ) {
            let points: Vec<Vec3> = pts.iter().map(|&(x, y, z)| Vec3::new(x, y, z)).collect();
            let mut cells = CellList::default();
            let mut out = Vec::new();
            cells.pairs_within(&points, radius, &mut out);
            let got: Vec<(usize, usize)> = out.iter().map(|n| (n.i, n.j)).collect();
            prop_assert_eq!(got, brute(&points, radius));
        }
    }

    #[test]
    fn points_on_cell_borders_and_far_apart_are_handled() {
        // Exactly one radius apart is not "closer than"; a point 1e12 m away costs nothing.
        let points = [Vec3::zeros(), Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.999, 0.0, 0.0), Vec3::x() * 1e12];
        let mut out = Vec::new();
        CellList::default().pairs_within(&points, 1.0, &mut out);
        let got: Vec<(usize, usize)> = out.iter().map(|n| (n.i, n.j)).collect();
        assert_eq!(got, vec![(0, 2), (1, 2)]);
    }
}
