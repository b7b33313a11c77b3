//! The running minimum pairwise separation of the swarm's agents (SPEC §6 "minimum separation").
//!
//! Exact, with two levels of work:
//! - a Verlet neighbour list makes most steps O(n + pairs listed), the pairs grouped into runs of
//!   one index offset so that they are checked by contiguous, vectorised loops. When the list is
//!   built, every pair closer than r = b + s is listed, where b is the running minimum after that
//!   step and s the skin (half the formation's spacing: the larger of the minimum before the step
//!   and the first step's). A pair left out was at least r apart; if since then no agent has moved
//!   more than s/2 relative to the reference agent (the leader, the last point), the pair is still
//!   at least b apart (distances do not change under a common translation, and each end moved at
//!   most s/2), so it cannot lower the running minimum, which only decreases. Only the listed pairs are
//!   checked until an agent has moved s/2; then the list is rebuilt. A formation that translates
//!   keeps its list for many steps; lag differences, noise or reshaping only make rebuilds more
//!   frequent, never the result different.
//! - a rebuild lists the pairs closer than r with a cell list ([`cells`]: any shape in O(n))
//!   where its cells fit in memory, else with a sweep and prune along x (a spread-out formation
//!   such as a large circle). `order` persists between sweeps and is re-sorted by std's stable
//!   sort, which merges the runs the previous order leaves: O(n) for an order that holds, O(n log n)
//!   at worst (an insertion sort was O(n + swaps), and the swaps were most of the sweep for a
//!   circle of 10 000, whose agents on its left and right sides share nearly one x and reorder as
//!   the ring deforms); the sweep runs on the sorted coordinates copied into contiguous arrays.
//!   Both compare squared distances (min and √ commute, so the result is the same as comparing
//!   norms) and give the same minimum bit for bit.
//! - up to 6 agents, and on a CPU with AVX-512F up to 16 ([`small`], in registers), all pairs
//!   instead: below that the list's validity pass and runs cost more than the pairs.
//!
//! ## References
//! - Verlet, "Computer experiments on classical fluids", Phys. Rev. 159 (1967) (neighbour lists);
//!   Baraff, "Dynamic simulation of non-penetrating rigid bodies" (1992) (sweep and prune); Allen & Tildesley,
//!   "Computer Simulation of Liquids" (1987), §5.3 (cell lists).

mod cells;
#[cfg(target_arch = "x86_64")]
mod small;

use crate::Vec3;
use crate::simd::simd_dispatch;
use cells::Cells;

simd_dispatch! {
    /// [`Separation::list_step_kernel`], the widest vector copy the CPU runs (see [`crate::simd`]).
    fn list_step(s: &mut Separation) -> bool => Separation::list_step_kernel
}

/// Up to this many agents (followers and the leader) all pairs are cheaper than the list
/// (measured on the grid-ring scale scenario, 2401 steps, release: 5 followers 0.399 ms per run
/// with all pairs vs 0.410 ms with the list; 8 followers 0.550 vs 0.488 ms).
const ALL_PAIRS_MAX: usize = 6;

/// Skin of the neighbour list as a fraction of the formation's spacing: the larger of the
/// running minimum at the build and the minimum of the first step. Not of the running minimum
/// alone: when two agents come close (a crumpling formation) a skin that shrank with them would
/// rebuild the list nearly every step, while the pairs within the spacing's skin stay few.
const SKIN_FRACTION: f64 = 0.5;

/// Pairs (i, i + offset) for i in start..start + len.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PairRun {
    start: usize,
    offset: usize,
    len: usize,
}

#[derive(Debug, Clone, Default)]
pub(crate) struct Separation {
    /// This step's agent positions per axis (followers, then the reference agent).
    pos: [Vec<f64>; 3],
    order: Vec<usize>,
    /// Coordinates in x order (scratch of the sweep).
    sorted: [Vec<f64>; 3],
    /// Listed pairs (agent indices), scratch of the build.
    pairs: Vec<(u32, u32)>,
    /// The listed pairs as runs: pairs (i, i + offset) for i in start..start + len. Agents that
    /// are neighbours in the formation tend to be neighbours in index too (a ring: one run of
    /// offset 1), so a run is checked as two contiguous slices, a loop that vectorises.
    runs: Vec<PairRun>,
    /// Scratch of [`runs_of`].
    runs_scratch: RunsScratch,
    /// Agents' positions relative to the reference agent (the leader) when the list was built.
    built_rel: [Vec<f64>; 3],
    /// (s/2)² of the list in force; `None` when there is no valid list.
    half_skin2: Option<f64>,
    /// The minimum of the run's first step, the formation's own spacing (∞ before it).
    first_min: f64,
    /// The rebuild's cell list (used where it fits in memory; see [`cells`]).
    cells: Cells,
    /// Running minimum of the squared distance.
    best2: f64,
    pub best: f64,
}

impl Separation {
    pub(crate) fn new(agents: usize) -> Self {
        let axes = || -> [Vec<f64>; 3] { std::array::from_fn(|_| vec![0.0; agents]) };
        Self {
            pos: axes(),
            runs: Vec::new(),
            runs_scratch: RunsScratch::default(),
            order: (0..agents).collect(),
            sorted: axes(),
            pairs: Vec::new(),
            built_rel: axes(),
            half_skin2: None,
            first_min: f64::INFINITY,
            cells: Cells::default(),
            best2: f64::INFINITY,
            best: f64::INFINITY,
        }
    }

    pub(crate) fn reset(&mut self) {
        for (i, o) in self.order.iter_mut().enumerate() {
            *o = i;
        }
        self.pairs.clear();
        self.runs.clear();
        self.half_skin2 = None;
        self.first_min = f64::INFINITY;
        self.best2 = f64::INFINITY;
        self.best = f64::INFINITY;
    }

    /// Fold one squared distance into the running minimum: a pair's (for callers that know which
    /// pairs can be closest, such as the symmetric star) or a step's minimum over all pairs.
    #[inline]
    pub(crate) fn fold2(&mut self, d2: f64) {
        if d2 < self.best2 {
            self.best2 = d2;
            self.best = d2.sqrt();
        }
    }

    /// Update the running minimum with the followers at `x` (per axis) and the leader, the
    /// reference agent of the neighbour list (any agent would do; the leader moves the least
    /// relative to the formation). The agent count is the one given to [`Separation::new`].
    pub(crate) fn update_soa(&mut self, x: [&[f64]; 3], leader: Vec3) {
        let m = self.order.len();
        if m == 0 {
            return;
        }
        // Small formations on AVX-512F: all pairs straight from `x`, without the list or its copy
        // of the positions (a list left from a lower tier's steps is checked against its build
        // positions when next used, so the paths can alternate).
        #[cfg(target_arch = "x86_64")]
        if let Some(local) = small::min_d2(x, m - 1, leader) {
            return self.fold2(local);
        }
        for ax in 0..3 {
            let n = (m - 1).min(x[ax].len());
            self.pos[ax][..n].copy_from_slice(&x[ax][..n]);
            self.pos[ax][m - 1] = leader[ax];
        }
        self.fold_positions();
    }

    /// [`Separation::update_soa`] from points (the last is the reference agent).
    #[cfg(test)]
    pub(crate) fn update(&mut self, pts: &[Vec3]) {
        let m = self.order.len().min(pts.len());
        for (i, p) in pts[..m].iter().enumerate() {
            for ax in 0..3 {
                self.pos[ax][i] = p[ax];
            }
        }
        self.fold_positions();
    }

    fn fold_positions(&mut self) {
        let m = self.order.len();
        if m <= ALL_PAIRS_MAX {
            let p = |i: usize| Vec3::new(self.pos[0][i], self.pos[1][i], self.pos[2][i]);
            let mut local = f64::INFINITY;
            for i in 0..m {
                for j in i + 1..m {
                    local = local.min((p(i) - p(j)).norm_squared());
                }
            }
            return self.fold2(local);
        }
        if self.best2 == 0.0 {
            return; // nothing can be closer
        }
        if !list_step(self) {
            self.rebuild();
        }
        self.best = self.best2.sqrt();
    }

    /// Fold the listed pairs if the list is still valid (false otherwise).
    #[inline(always)]
    fn list_step_kernel(&mut self) -> bool {
        if !self.list_still_valid() {
            return false;
        }
        let [px, py, pz] = &self.pos;
        let mut best2 = self.best2;
        for r in &self.runs {
            let (a, b) = (r.start..r.start + r.len, r.start + r.offset..r.start + r.offset + r.len);
            let (Some(ax), Some(bx)) = (px.get(a.clone()), px.get(b.clone())) else { return false };
            let (Some(ay), Some(by)) = (py.get(a.clone()), py.get(b.clone())) else { return false };
            let (Some(az), Some(bz)) = (pz.get(a), pz.get(b)) else { return false };
            let (a, b) = ([ax, ay, az], [bx, by, bz]);
            // Count the pairs that beat the running minimum (an integer sum vectorises, a
            // floating-point min does not); only then find the new minimum.
            let mut closer = 0u32;
            for i in 0..r.len {
                closer += u32::from(run_d2(a, b, i) < best2);
            }
            if closer > 0 {
                for i in 0..r.len {
                    let q = run_d2(a, b, i);
                    best2 = if q < best2 { q } else { best2 };
                }
            }
        }
        self.best2 = best2;
        true
    }

    /// True while a list exists and no agent has moved more than half the skin relative to the
    /// reference agent (the leader, the last point) since it was built.
    #[inline(always)]
    fn list_still_valid(&self) -> bool {
        let Some(h2) = self.half_skin2 else { return false };
        let m = self.order.len();
        let [px, py, pz] = self.pos.each_ref().map(|a| &a[..m]);
        let [bx, by, bz] = self.built_rel.each_ref().map(|a| &a[..m]);
        let (rx, ry, rz) = (px[m - 1], py[m - 1], pz[m - 1]);
        // A count rather than a maximum: an integer sum vectorises, a floating-point max does not.
        let mut moved_too_far = 0u32;
        for i in 0..m {
            let (dx, dy, dz) = (px[i] - rx - bx[i], py[i] - ry - by[i], pz[i] - rz - bz[i]);
            moved_too_far += u32::from(dx * dx + dy * dy + dz * dz >= h2);
        }
        moved_too_far == 0
    }

    /// Fold this step's minimum by a pass that also lists every pair closer than
    /// r = b + s, b the running minimum before this step and s the skin (a fraction of the larger
    /// of b and the first step's minimum), and start a new list. The pass is the cell list where
    /// its cells fit (any shape in O(n)), else the sweep. On the first step b is not known: the
    /// cell list takes the closest pair of consecutive agents as b (an upper bound of the minimum,
    /// so the list still holds the closest pair), the sweep finds b first.
    fn rebuild(&mut self) {
        let m = self.order.len();
        let b2 = if self.best2.is_finite() { self.best2 } else { self.consecutive_min2() };
        if b2 == 0.0 {
            self.best2 = 0.0;
            return; // two agents coincide: nothing can be closer
        }
        let reach = |b: f64, first: f64| b + SKIN_FRACTION * b.max(if first.is_finite() { first } else { b });
        let mut r = reach(b2.sqrt(), self.first_min);
        let mut pairs = std::mem::take(&mut self.pairs);
        pairs.clear();
        let [px, py, pz] = &self.pos;
        if let Some(q) = self.cells.pairs_within([px, py, pz], m, r, &mut pairs) {
            self.best2 = self.best2.min(q);
        } else {
            if !self.best2.is_finite() {
                self.sweep(None);
                r = reach(self.best2.sqrt(), self.first_min);
            }
            self.sweep(Some((r * r, &mut pairs)));
        }
        if !self.first_min.is_finite() {
            self.first_min = self.best2.sqrt();
        }
        self.runs = runs_of(&mut pairs, m, &mut self.runs_scratch);
        self.pairs = pairs;
        // The list holds every pair closer than r; none of the others can come below the running
        // minimum before one of its ends has moved (r − minimum)/2.
        let skin = r - self.best2.sqrt();
        self.half_skin2 = (r.is_finite() && skin > 0.0).then_some(0.25 * skin * skin);
        for ax in 0..3 {
            let reference = self.pos[ax][m - 1];
            for (b, p) in self.built_rel[ax][..m].iter_mut().zip(&self.pos[ax][..m]) {
                *b = p - reference;
            }
        }
    }

    /// The smallest squared distance between agents i and i + 1 (an upper bound of the minimum).
    fn consecutive_min2(&self) -> f64 {
        let [px, py, pz] = &self.pos;
        let m = self.order.len();
        let mut best2 = f64::INFINITY;
        for i in 1..m {
            let (dx, dy, dz) = (px[i] - px[i - 1], py[i] - py[i - 1], pz[i] - pz[i - 1]);
            let q = dx * dx + dy * dy + dz * dz;
            best2 = if q < best2 { q } else { best2 };
        }
        best2
    }

    /// Sweep and prune: fold this step's minimum into `best2`; with `collect = (r², list)`, also
    /// list every pair closer than r (the sweep then runs to r instead of the running minimum).
    fn sweep(&mut self, mut collect: Option<(f64, &mut Vec<(u32, u32)>)>) {
        let [px, py, pz] = &self.pos;
        let order = &mut self.order;
        let m = order.len();
        order.sort_by(|&a, &b| px[a].total_cmp(&px[b]));
        let [xs, ys, zs] = &mut self.sorted;
        let (xs, ys, zs) = (&mut xs[..m], &mut ys[..m], &mut zs[..m]);
        for (j, &o) in order[..m].iter().enumerate() {
            (xs[j], ys[j], zs[j]) = (px[o], py[o], pz[o]);
        }
        let d2 = |a: usize, b: usize| {
            let (dx, dy, dz) = (xs[b] - xs[a], ys[b] - ys[a], zs[b] - zs[a]);
            dx * dx + dy * dy + dz * dz
        };
        // A plain select (one SIMD min) rather than f64::min: positions are finite here.
        let min = |a: f64, b: f64| if b < a { b } else { a };
        let mut best2 = self.best2;
        // Neighbours in x order bound the minimum from above, which keeps the sweep short.
        for a in 1..m {
            best2 = min(best2, d2(a - 1, a));
        }
        for a in 0..m {
            for b in a + 1..m {
                let dx = xs[b] - xs[a];
                let reach2 = match &collect {
                    Some((r2, _)) => *r2,
                    None => best2,
                };
                // Sorted by x: dx ≥ 0 and grows with b, so no later pair can be nearer.
                if dx * dx >= reach2 {
                    break;
                }
                let q = d2(a, b);
                best2 = min(best2, q);
                if let Some((r2, list)) = &mut collect
                    && q < *r2
                {
                    list.push((order[a] as u32, order[b] as u32));
                }
            }
        }
        self.best2 = best2;
    }
}

/// |a_i − b_i|² of two per-axis slices of one length.
#[inline(always)]
fn run_d2(a: [&[f64]; 3], b: [&[f64]; 3], i: usize) -> f64 {
    let (dx, dy, dz) = (a[0][i] - b[0][i], a[1][i] - b[1][i], a[2][i] - b[2][i]);
    dx * dx + dy * dy + dz * dz
}

/// Scratch of [`runs_of`]: the counting sorts' counts and their intermediate order.
#[derive(Debug, Clone, Default)]
struct RunsScratch {
    count: Vec<u32>,
    by_start: Vec<(u32, u32)>,
}

/// The pairs of agents below `m` as runs of (i, i + offset) with consecutive i: each pair as
/// (lower, higher), then ordered by offset and i. Two stable counting sorts (by i, then by
/// offset), O(pairs + m): a comparison sort of the sweep's pairs (about two per agent, in x
/// order) cost a third as much as the sweep that found them.
fn runs_of(pairs: &mut [(u32, u32)], m: usize, scratch: &mut RunsScratch) -> Vec<PairRun> {
    for p in pairs.iter_mut() {
        *p = (p.0.min(p.1), p.0.max(p.1));
    }
    let RunsScratch { count, by_start } = scratch;
    by_start.clear();
    by_start.resize(pairs.len(), (0, 0));
    counting_sort(pairs, by_start, count, m, |&(a, _)| a as usize);
    counting_sort(by_start, pairs, count, m, |&(a, b)| (b - a) as usize);
    let mut runs: Vec<PairRun> = Vec::new();
    for &(a, b) in pairs.iter() {
        let (start, offset) = (a as usize, (b - a) as usize);
        match runs.last_mut() {
            Some(r) if r.offset == offset && r.start + r.len == start => r.len += 1,
            _ => runs.push(PairRun { start, offset, len: 1 }),
        }
    }
    runs
}

/// `src` into `dst` ordered by `key` (below `keys`), stably.
fn counting_sort(
    src: &[(u32, u32)],
    dst: &mut [(u32, u32)],
    count: &mut Vec<u32>,
    keys: usize,
    key: impl Fn(&(u32, u32)) -> usize,
) {
    count.clear();
    count.resize(keys + 1, 0);
    for p in src {
        count[key(p) + 1] += 1;
    }
    for k in 0..keys {
        count[k + 1] += count[k];
    }
    for p in src {
        let k = key(p);
        dst[count[k] as usize] = *p;
        count[k] += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(pts: &[Vec3]) -> f64 {
        let mut best = f64::INFINITY;
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                best = best.min((pts[i] - pts[j]).norm());
            }
        }
        best
    }

    #[test]
    fn separation_matches_brute_force() {
        let pts: Vec<Vec3> = (0..40)
            .map(|i| {
                let f = i as f64;
                Vec3::new((f * 1.7).sin() * 3.0, (f * 0.9).cos() * 2.0, (f * 0.3).sin())
            })
            .collect();
        let mut s = Separation::new(pts.len());
        s.update(&pts);
        assert_eq!(s.best, brute(&pts));
    }

    #[test]
    fn separation_over_moving_steps_matches_brute_force() {
        // Agents that overtake each other in x between steps exercise the persistent sort, and
        // large moves force list rebuilds.
        let mut s = Separation::new(30);
        let mut running = f64::INFINITY;
        for step in 0..25 {
            let t = step as f64 * 0.37;
            let pts: Vec<Vec3> = (0..30)
                .map(|i| {
                    let f = i as f64;
                    Vec3::new(
                        (f * 1.3 + t * (1.0 + f * 0.1)).sin() * 4.0,
                        (f * 0.7 - t).cos() * 3.0,
                        f * 0.01,
                    )
                })
                .collect();
            s.update(&pts);
            running = running.min(brute(&pts));
            assert_eq!(s.best, running, "step {step}");
        }
    }

    #[test]
    fn small_and_large_formations_through_the_step_match_brute_force() {
        // Through `update_soa`, as the simulator calls it: up to 16 agents the all-pairs register
        // kernel on a CPU with AVX-512F, from 17 the neighbour list. Followers that breathe and
        // pass one another, and a leader that comes closest to a follower on some steps.
        for m in [2, 3, 7, 9, 11, 16, 17, 24] {
            let mut s = Separation::new(m);
            let mut running = f64::INFINITY;
            let mut leader_closest = false;
            for step in 0..40 {
                let t = step as f64 * 0.21;
                let mut pts: Vec<Vec3> = (0..m - 1)
                    .map(|i| {
                        let f = i as f64;
                        let r = 2.0 + 0.3 * (t + f).sin();
                        Vec3::new(r * (f + 0.2 * t).cos(), r * (f * 1.1).sin(), 0.1 * (f * t).cos())
                    })
                    .collect();
                let leader = Vec3::new(1.9 * (0.5 * t).cos(), 0.3 * t.sin(), 0.0);
                let axis = |ax: usize| pts.iter().map(|p| p[ax]).collect::<Vec<_>>();
                let (x, y, z) = (axis(0), axis(1), axis(2));
                s.update_soa([&x, &y, &z], leader);
                let followers = brute(&pts);
                pts.push(leader);
                let all = brute(&pts);
                leader_closest |= all < followers;
                running = running.min(all);
                assert_eq!(s.best, running, "{m} agents, step {step}");
            }
            assert!(m < 4 || leader_closest, "{m} agents: the leader never made the closest pair");
        }
    }

    #[test]
    fn neighbour_list_is_exact_for_a_translating_reshaping_ring() {
        // A ring that translates fast (the list survives that) while two neighbours slowly close
        // in and the rest breathe (the list must be rebuilt on time): the running minimum equals
        // brute force at every step, and the list was actually used.
        let n = 60;
        let mut s = Separation::new(n + 1);
        let mut running = f64::INFINITY;
        let mut listed_steps = 0;
        for step in 0..400 {
            let t = step as f64 * 0.025;
            let shift = Vec3::new(3.0 * t, -t, 0.2 * t);
            let mut pts: Vec<Vec3> = (0..n)
                .map(|i| {
                    let a = i as f64 / n as f64 * std::f64::consts::TAU;
                    let r = 5.0 + 0.2 * (0.7 * t + i as f64).sin();
                    shift + Vec3::new(r * a.cos(), r * a.sin(), 0.0)
                })
                .collect();
            // Follower 1 drifts towards follower 0; follower 30 dives towards the leader from the
            // far side of the ring (a pair that is not listed at first and becomes the closest).
            pts[1] = pts[1] + (pts[0] - pts[1]) * (0.8 * t / 10.0);
            pts[30] = shift + (pts[30] - shift).normalize() * (5.0 - 0.5 * t);
            pts.push(shift); // the leader at the centre
            let valid_before = {
                let mut probe = s.clone();
                for (i, p) in pts.iter().enumerate() {
                    for ax in 0..3 {
                        probe.pos[ax][i] = p[ax];
                    }
                }
                probe.list_still_valid()
            };
            s.update(&pts);
            listed_steps += usize::from(valid_before);
            running = running.min(brute(&pts));
            assert_eq!(s.best, running, "step {step}");
        }
        assert!(listed_steps > 200, "the list served only {listed_steps} of 400 steps");
        assert!(running < 0.05, "the diving follower should set the minimum: {running}");
    }

    /// Steps `s` through `frames` of points, asserting the running minimum equals brute force at
    /// every step; returns how many rebuilds took the cell list.
    fn follow(s: &mut Separation, frames: impl Iterator<Item = Vec<Vec3>>) -> usize {
        let mut running = f64::INFINITY;
        for (step, pts) in frames.enumerate() {
            s.update(&pts);
            running = running.min(brute(&pts));
            assert_eq!(s.best, running, "step {step}");
        }
        s.cells.passes
    }

    #[test]
    fn a_line_abreast_and_a_crumpling_grid_are_exact_through_the_cell_list() {
        // 300 agents abreast at one x (the sweep along x would check all pairs), translating and
        // slowly bunching towards the middle, the leader ahead.
        let n = 300;
        let line = (0..200).map(|step| {
            let t = step as f64 * 0.025;
            let shift = Vec3::new(2.0 * t, 0.3 * t, 0.0);
            let mut pts: Vec<Vec3> = (0..n)
                .map(|i| {
                    let y = (i as f64 - 150.0) * 0.5 * (1.0 - 0.1 * t) + 0.01 * (i as f64 * t).sin();
                    shift + Vec3::new(-1.0, y, 0.0)
                })
                .collect();
            pts.push(shift);
            pts
        });
        let mut s = Separation::new(n + 1);
        assert!(follow(&mut s, line) > 0, "the cell list never ran");
        // A 20 × 20 grid whose rows close in on each other at different rates (the minimum
        // falls far below the spacing, the case where a skin tied to it rebuilt every step).
        let grid = (0..200).map(|step| {
            let t = step as f64 * 0.025;
            let mut pts: Vec<Vec3> = (0..400)
                .map(|i| {
                    let (row, col) = ((i / 20) as f64, (i % 20) as f64);
                    let squeeze = 1.0 - 0.18 * t * (1.0 + (row * 0.7).sin());
                    Vec3::new(-1.0 - row * 0.5 * squeeze, (col - 9.5) * 0.5, 0.02 * (t + col).sin())
                })
                .collect();
            pts.push(Vec3::zeros());
            pts
        });
        let mut s = Separation::new(401);
        assert!(follow(&mut s, grid) > 0, "the cell list never ran");
        assert!(s.best < 0.1, "the rows should have closed in: {}", s.best);
    }

    #[test]
    fn pairs_coalesce_into_runs_of_one_offset() {
        let mut pairs = vec![(3, 2), (0, 1), (1, 2), (5, 2), (9, 0), (4, 7), (8, 5)];
        let runs = runs_of(&mut pairs, 10, &mut RunsScratch::default());
        let expand: Vec<(usize, usize)> =
            runs.iter().flat_map(|r| (r.start..r.start + r.len).map(move |i| (i, i + r.offset))).collect();
        assert_eq!(expand, vec![(0, 1), (1, 2), (2, 3), (2, 5), (4, 7), (5, 8), (0, 9)]);
        assert_eq!(runs.len(), 4, "{runs:?}");
    }

    #[test]
    fn coincident_agents_give_zero_and_stay_there() {
        let mut pts: Vec<Vec3> = (0..20).map(|i| Vec3::new(i as f64, 0.0, 0.0)).collect();
        pts[7] = pts[3];
        let mut s = Separation::new(pts.len());
        s.update(&pts);
        assert_eq!(s.best, 0.0);
        s.update(&pts.iter().map(|p| p * 2.0).collect::<Vec<_>>());
        assert_eq!(s.best, 0.0);
    }
}
