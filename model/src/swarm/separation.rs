//! The running minimum pairwise separation of the swarm's agents (SPEC §6 "minimum separation").
//!
//! Exact, with two levels of work:
//! - a sweep and prune along x finds the minimum of one step from scratch. `order` persists between
//!   steps, so the insertion sort costs O(n + swaps) for a formation that moves coherently; the
//!   sweep runs on the sorted coordinates copied into contiguous arrays and compares squared
//!   distances (min and √ commute, so the result is the same as comparing norms).
//! - a Verlet neighbour list makes most steps O(n + pairs listed), the pairs grouped into runs of
//!   one index offset so that they are checked by contiguous, vectorised loops. When the list is built, every
//!   pair closer than r = b + s is listed, where b is the running minimum after that step and s
//!   the skin (r is 1.5 × the minimum before the step). A pair left out was at least r apart; if since then no agent has moved more than s/2 relative to
//!   the reference agent (the leader, the last point), the pair is still at least b apart (distances
//!   do not change under a common translation, and each end moved at most s/2), so it cannot lower
//!   the running minimum, which only decreases. Only the listed pairs are checked until an agent
//!   has moved s/2; then the list is rebuilt by a sweep. A formation that translates with its
//!   leader keeps its list for many steps; noise or reshaping only makes rebuilds more frequent,
//!   never the result different.
//!
//! ## References
//! - Verlet, "Computer experiments on classical fluids", Phys. Rev. 159 (1967) (neighbour lists);
//!   Baraff, "Dynamic simulation of non-penetrating rigid bodies" (1992) (sweep and prune).

use crate::Vec3;
use crate::simd::simd_dispatch;

simd_dispatch! {
    /// [`Separation::list_step_kernel`], the widest vector copy the CPU runs (see [`crate::simd`]).
    fn list_step(s: &mut Separation) -> bool => Separation::list_step_kernel
}

/// Below this many agents all pairs are cheaper than the sort and the list.
const ALL_PAIRS_MAX: usize = 12;

/// Skin of the neighbour list as a fraction of the running minimum at the build.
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
    /// Agents' positions relative to the reference agent when the list was built, per axis.
    built_rel: [Vec<f64>; 3],
    /// (s/2)² of the list in force; `None` when there is no valid list.
    half_skin2: Option<f64>,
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
            order: (0..agents).collect(),
            sorted: axes(),
            pairs: Vec::new(),
            built_rel: axes(),
            half_skin2: None,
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
        self.best2 = f64::INFINITY;
        self.best = f64::INFINITY;
    }

    /// Fold one squared pair distance into the running minimum (for callers that know which
    /// pairs can be closest, such as the symmetric star).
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
            self.best2 = self.best2.min(local);
            self.best = self.best2.sqrt();
            return;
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
    /// reference agent since it was built.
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

    /// Fold this step's minimum by a sweep that also lists every pair closer than
    /// r = (1 + skin fraction)·b, b the running minimum before this step (on the first step a plain
    /// sweep finds b first). The skin is r minus the minimum after this step.
    fn rebuild(&mut self) {
        if !self.best2.is_finite() {
            self.sweep(None);
        }
        let r = (1.0 + SKIN_FRACTION) * self.best2.sqrt();
        let mut pairs = std::mem::take(&mut self.pairs);
        pairs.clear();
        self.sweep(Some((r * r, &mut pairs)));
        self.runs = runs_of(&mut pairs);
        self.pairs = pairs;
        let skin = r - self.best2.sqrt();
        self.half_skin2 = (r.is_finite() && skin > 0.0).then_some(0.25 * skin * skin);
        let m = self.order.len();
        for ax in 0..3 {
            let reference = self.pos[ax][m - 1];
            for (b, p) in self.built_rel[ax][..m].iter_mut().zip(&self.pos[ax][..m]) {
                *b = p - reference;
            }
        }
    }

    /// Sweep and prune: fold this step's minimum into `best2`; with `collect = (r², list)`, also
    /// list every pair closer than r (the sweep then runs to r instead of the running minimum).
    fn sweep(&mut self, mut collect: Option<(f64, &mut Vec<(u32, u32)>)>) {
        let [px, py, pz] = &self.pos;
        let order = &mut self.order;
        let m = order.len();
        for i in 1..m {
            let mut j = i;
            while j > 0 && px[order[j - 1]] > px[order[j]] {
                order.swap(j - 1, j);
                j -= 1;
            }
        }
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

/// The pairs as runs of (i, i + offset) with consecutive i (sorts `pairs` by offset, then i).
fn runs_of(pairs: &mut [(u32, u32)]) -> Vec<PairRun> {
    for p in pairs.iter_mut() {
        *p = (p.0.min(p.1), p.0.max(p.1));
    }
    pairs.sort_unstable_by_key(|&(a, b)| (b - a, a));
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

    #[test]
    fn pairs_coalesce_into_runs_of_one_offset() {
        let mut pairs = vec![(3, 2), (0, 1), (1, 2), (5, 2), (9, 0), (4, 7), (8, 5)];
        let runs = runs_of(&mut pairs);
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
