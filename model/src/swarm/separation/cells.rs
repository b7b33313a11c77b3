//! A cell list for the neighbour list's rebuild: the agents binned into cubes of side (just over)
//! r, so that every pair closer than r lies in one cell or two adjacent ones, and listing them costs
//! O(n + cells + pairs checked) whatever the formation's shape. The sweep and prune along x
//! degrades to all pairs when many agents share an x (a line abreast, the rows of a grid); the
//! cell list does not, but needs its cells in memory, so it is used only while the agents' bounding
//! box holds at most [`MAX_CELLS_PER_AGENT`] cells per agent (a ring of 10 000 on a circle of
//! 800 m radius would need millions; the sweep suits it).
//!
//! The pairs found are exactly those the sweep would list, and their squared distances are
//! computed from the same coordinates by the same formula (a difference's square does not depend
//! on its sign), so the running minimum is the same bit for bit.

/// Largest number of cells per agent the dense cell array may take.
pub(super) const MAX_CELLS_PER_AGENT: usize = 4;

/// The cells of the previous rebuild, kept for their buffers.
#[derive(Debug, Clone, Default)]
pub(super) struct Cells {
    /// First agent of each cell in `agents` (a prefix sum over the cells, one entry more).
    start: Vec<u32>,
    /// The agents, ordered by cell.
    agents: Vec<u32>,
    /// Each agent's cell.
    cell_of: Vec<u32>,
    /// Scratch of the counting sort: the next free place of each cell.
    fill: Vec<u32>,
    /// Successful passes (the tests check that the cell list, not the sweep, ran).
    #[cfg(test)]
    pub(super) passes: usize,
}

/// The 13 neighbours (dx, dy, dz) that come after a cell in (z, y, x) order: with the cell itself,
/// they visit each adjacent pair of cells once.
const FORWARD: [(i64, i64, i64); 13] = [
    (1, 0, 0),
    (-1, 1, 0),
    (0, 1, 0),
    (1, 1, 0),
    (-1, -1, 1),
    (0, -1, 1),
    (1, -1, 1),
    (-1, 0, 1),
    (0, 0, 1),
    (1, 0, 1),
    (-1, 1, 1),
    (0, 1, 1),
    (1, 1, 1),
];

impl Cells {
    /// Lists into `pairs` every pair of the first `m` agents closer than `r` (squared distance
    /// below r²), and returns the smallest squared distance of the pairs checked (∞ if none).
    /// `None`, with nothing listed, when the bounding box would need more than
    /// [`MAX_CELLS_PER_AGENT`] cells per agent or r is not positive and finite.
    pub(super) fn pairs_within(
        &mut self,
        pos: [&[f64]; 3],
        m: usize,
        r: f64,
        pairs: &mut Vec<(u32, u32)>,
    ) -> Option<f64> {
        if !(r.is_finite() && r > 0.0) || m == 0 {
            return None;
        }
        let [px, py, pz] = pos.map(|a| &a[..m]);
        // Cells a hair wider than r, so that rounding in the division cannot put two agents
        // closer than r two cells apart.
        let h = r * (1.0 + 1e-9);
        let (lo, dims) = bounding_cells([px, py, pz], h, m)?;
        let (nx, ny, nz) = dims;
        let cells = nx * ny * nz;
        let cell = |i: usize| {
            let index = |x: f64, lo: f64, n: usize| (((x - lo) / h) as usize).min(n - 1);
            let (ix, iy, iz) = (index(px[i], lo[0], nx), index(py[i], lo[1], ny), index(pz[i], lo[2], nz));
            ix + nx * (iy + ny * iz)
        };
        // Counting sort of the agents by cell.
        self.start.clear();
        self.start.resize(cells + 1, 0);
        self.cell_of.clear();
        for i in 0..m {
            let c = cell(i);
            self.cell_of.push(c as u32);
            self.start[c + 1] += 1;
        }
        for c in 0..cells {
            self.start[c + 1] += self.start[c];
        }
        self.agents.clear();
        self.agents.resize(m, 0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.start[..cells]);
        for (i, &c) in self.cell_of.iter().enumerate() {
            self.agents[self.fill[c as usize] as usize] = i as u32;
            self.fill[c as usize] += 1;
        }

        let r2 = r * r;
        let d2 = |a: usize, b: usize| {
            let (dx, dy, dz) = (px[b] - px[a], py[b] - py[a], pz[b] - pz[a]);
            dx * dx + dy * dy + dz * dz
        };
        let members = |c: usize| &self.agents[self.start[c] as usize..self.start[c + 1] as usize];
        let mut best2 = f64::INFINITY;
        let mut check = |a: u32, b: u32, pairs: &mut Vec<(u32, u32)>| {
            let q = d2(a as usize, b as usize);
            best2 = if q < best2 { q } else { best2 };
            if q < r2 {
                pairs.push((a, b));
            }
        };
        for iz in 0..nz {
            for iy in 0..ny {
                for ix in 0..nx {
                    let c = ix + nx * (iy + ny * iz);
                    let own = members(c);
                    if own.is_empty() {
                        continue;
                    }
                    for (k, &a) in own.iter().enumerate() {
                        for &b in &own[k + 1..] {
                            check(a, b, pairs);
                        }
                    }
                    for &(dx, dy, dz) in &FORWARD {
                        let (jx, jy, jz) = (ix as i64 + dx, iy as i64 + dy, iz as i64 + dz);
                        if jx < 0 || jy < 0 || jx >= nx as i64 || jy >= ny as i64 || jz >= nz as i64 {
                            continue;
                        }
                        let other = members(jx as usize + nx * (jy as usize + ny * jz as usize));
                        for &a in own {
                            for &b in other {
                                check(a, b, pairs);
                            }
                        }
                    }
                }
            }
        }
        #[cfg(test)]
        {
            self.passes += 1;
        }
        Some(best2)
    }
}

/// The bounding box's low corner and its size in cells of side h per axis, or `None` when that is
/// more than [`MAX_CELLS_PER_AGENT`] cells per agent (or a coordinate is not finite).
fn bounding_cells(pos: [&[f64]; 3], h: f64, m: usize) -> Option<([f64; 3], (usize, usize, usize))> {
    let budget = (MAX_CELLS_PER_AGENT * m).max(64) as f64;
    let mut lo = [0.0; 3];
    let mut n = [1.0f64; 3];
    for ax in 0..3 {
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        for &x in pos[ax] {
            min = if x < min { x } else { min };
            max = if x > max { x } else { max };
        }
        if !(min.is_finite() && max.is_finite()) {
            return None;
        }
        lo[ax] = min;
        n[ax] = ((max - min) / h).floor() + 1.0;
    }
    (n[0] * n[1] * n[2] <= budget).then(|| (lo, (n[0] as usize, n[1] as usize, n[2] as usize)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axes(pts: &[[f64; 3]]) -> [Vec<f64>; 3] {
        std::array::from_fn(|ax| pts.iter().map(|p| p[ax]).collect())
    }

    #[test]
    fn pairs_within_lists_exactly_the_pairs_closer_than_r() {
        // A jittered 3-D lattice (pairs near r in every direction, cells of every occupancy).
        let pts: Vec<[f64; 3]> = (0..400)
            .map(|i| {
                let f = i as f64;
                let (x, y, z) = ((i % 8) as f64, ((i / 8) % 10) as f64, (i / 80) as f64);
                [
                    0.5 * x + 0.2 * (f * 1.7).sin(),
                    0.5 * y + 0.2 * (f * 0.9).cos(),
                    0.4 * z + 0.1 * (f * 0.3).sin(),
                ]
            })
            .collect();
        let pos = axes(&pts);
        let d2 = |a: usize, b: usize| (0..3).map(|ax| (pts[b][ax] - pts[a][ax]).powi(2)).sum::<f64>();
        for r in [0.3, 0.55, 0.9] {
            let mut cells = Cells::default();
            let mut pairs = Vec::new();
            let best2 =
                cells.pairs_within([&pos[0], &pos[1], &pos[2]], pts.len(), r, &mut pairs).expect("fits");
            let mut got: Vec<(u32, u32)> = pairs.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
            got.sort_unstable();
            let mut want = Vec::new();
            let mut min2 = f64::INFINITY;
            for a in 0..pts.len() {
                for b in a + 1..pts.len() {
                    let q = d2(a, b);
                    min2 = min2.min(q);
                    if q < r * r {
                        want.push((a as u32, b as u32));
                    }
                }
            }
            assert_eq!(got, want, "r = {r}");
            assert!(!want.is_empty());
            assert_eq!(best2, min2, "the closest pair is among those checked (r = {r})");
        }
    }

    #[test]
    fn a_spread_that_needs_too_many_cells_is_left_to_the_sweep() {
        // 100 agents on a 1 km circle: 16 million cells of 0.5 m.
        let pts: Vec<[f64; 3]> = (0..100)
            .map(|i| {
                let a = i as f64 / 100.0 * std::f64::consts::TAU;
                [1000.0 * a.cos(), 1000.0 * a.sin(), 0.0]
            })
            .collect();
        let pos = axes(&pts);
        let mut pairs = Vec::new();
        let mut cells = Cells::default();
        assert_eq!(cells.pairs_within([&pos[0], &pos[1], &pos[2]], 100, 0.5, &mut pairs), None);
        assert!(pairs.is_empty());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(cells.pairs_within([&pos[0], &pos[1], &pos[2]], 100, bad, &mut pairs), None);
        }
    }
}
