//! When a chunk of lanes pays: a chunk costs about the same whether it flies two lanes or eight
//! (its registers are as wide either way), so k candidates (or fleets) go in lanes only when one
//! chunk costs less than k single runs. What a chunk costs, in single runs of the same simulator,
//! is measured (below); the lanes give the same bits as single runs, so this choice changes
//! speed only, never a result.
//!
//! Measured on the reference machine (AVX-512, Zen 4; 2401-step flights of the scale scenarios,
//! the optimizer's metric set, a chunk of eight against one single run, the two interleaved, best
//! of 9, two sittings):
//!
//! | followers | 2 | 3 | 5 | 10 | 16 | 24 | 48 |
//! |---|---|---|---|---|---|---|---|
//! | ring, modal | 0.94–1.11 | 1.18–1.34 | 1.57–1.62 | 2.87–3.13 | 3.36–3.53 | 3.29–3.42 | 3.13–3.16 |
//! | ring, sparse | 1.41–1.84 | 1.83–2.23 | 2.46–2.73 | 4.61–4.97 | 5.39–5.40 | | |
//! | tree, sparse | | 1.79–2.08 | 2.39–2.51 | 4.31–4.36 | 5.04–5.14 | | |
//!
//! (tree, modal, 10: 2.99–3.27.) Noise common to the candidates makes a chunk relatively cheaper
//! (ring of 10 with measurement noise or a disturbance and a noisy leader: modal 2.3–2.6, sparse
//! 3.2–3.9), so the noise-free figures are used for every coupled chunk: at worst a chunk of three
//! or four noisy candidates runs alone when lanes would have been a little faster. A star that is
//! not the symmetric one costs 1.15–1.26 single runs per chunk, the symmetric star's one-drone
//! kernel 0.9–1.3: both pay from two lanes. Fleets (a robust tuning's, each lane its own models
//! and noise): 2.1 (3 followers) and 3.7 (10) without noise, 4.0 and 6.6 with a disturbance and a
//! noisy leader estimate. The SSE2 copy's chunks cost 1.0–2.5× as many single runs as AVX-512's
//! (AVX2's about the same as AVX-512's), hence the factor for the portable tier.

use super::super::displacement::Displacement;
use super::super::{Control, Simulator};
use crate::simd::{Tier, tier};

/// A coupled chunk's cost in single runs (modal, sparse), by followers.
const MODAL: [(f64, f64); 6] = [(2.0, 1.0), (3.0, 1.25), (5.0, 1.6), (10.0, 3.0), (16.0, 3.45), (48.0, 3.15)];
const SPARSE: [(f64, f64); 5] = [(2.0, 1.6), (3.0, 2.0), (5.0, 2.6), (10.0, 4.6), (16.0, 5.3)];
/// A fleet chunk's, by followers, without noise and with it.
const FLEETS_QUIET: [(f64, f64); 2] = [(3.0, 2.1), (10.0, 3.7)];
const FLEETS_NOISY: [(f64, f64); 2] = [(3.0, 4.0), (10.0, 6.6)];
/// A star: the symmetric one-drone kernel (0.9–1.3) or a star run as a coupled formation (noise,
/// the heading frame; 1.15–1.26). Both pay from two lanes.
const STAR: f64 = 1.25;
/// How many more single runs a chunk costs in the portable (SSE2) copy.
const PORTABLE_FACTOR: f64 = 1.6;

/// What kind of chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum ChunkKind {
    /// Candidates of one simulator ([`Simulator::run_metrics_batch`]: the symmetric star's
    /// kernel or the coupled one).
    Candidates,
    /// Fleets of one flight ([`Simulator::run_metrics_fleets`]).
    Fleets,
}

/// Which chunks fly in lanes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum LaneUse {
    /// Those that pay ([`Simulator::lanes_pay`]); the others' candidates or fleets run alone.
    WhenPaying,
    /// Every chunk (the tests' choice, so that they exercise the lanes at every width).
    #[cfg(test)]
    Always,
}

impl LaneUse {
    /// Whether a chunk of `lanes` of `sim` flies in lanes.
    pub(super) fn fly(self, sim: &Simulator, kind: ChunkKind, lanes: usize) -> bool {
        match self {
            LaneUse::WhenPaying => sim.lanes_pay(kind, lanes),
            #[cfg(test)]
            LaneUse::Always => true,
        }
    }
}

impl Simulator {
    /// Whether a chunk of `lanes` lanes of this simulator costs less than `lanes` single runs.
    pub(super) fn lanes_pay(&self, kind: ChunkKind, lanes: usize) -> bool {
        lanes >= 2 && lanes as f64 > self.chunk_cost_in_runs(kind)
    }

    /// About how many of this simulator's single runs one chunk costs (see the module's table).
    fn chunk_cost_in_runs(&self, kind: ChunkKind) -> f64 {
        let n = self.n as f64;
        let runs = match (kind, &self.control) {
            (ChunkKind::Fleets, _) => {
                let fidelity = &self.config.fidelity;
                let noisy = self.config.drone.noise_std > 0.0
                    || fidelity.disturbance.is_some()
                    || fidelity.leader_noise.is_some();
                interpolate(if noisy { &FLEETS_NOISY } else { &FLEETS_QUIET }, n)
            }
            (ChunkKind::Candidates, Control::Impedance(c)) => match c.displacement {
                Displacement::Star { .. } => STAR,
                Displacement::Modal { .. } => interpolate(&MODAL, n),
                Displacement::Sparse(_) => interpolate(&SPARSE, n),
            },
            // Not run in lanes at all.
            (ChunkKind::Candidates, Control::Apf(_)) => f64::INFINITY,
        };
        if tier() == Tier::Portable { runs * PORTABLE_FACTOR } else { runs }
    }
}

#[cfg(test)]
thread_local! {
    /// Chunks flown in lanes on this thread: what the tests count of a batch.
    static FLOWN: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Note one chunk flown in lanes (counted in tests only).
#[inline]
pub(super) fn note_flown() {
    #[cfg(test)]
    FLOWN.with(|c| c.set(c.get() + 1));
}

/// `f`'s result and the chunks it flew in lanes on this thread.
#[cfg(test)]
pub(super) fn chunks_flown<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = FLOWN.with(std::cell::Cell::get);
    let out = f();
    (out, FLOWN.with(std::cell::Cell::get) - before)
}

/// `table` (points by increasing x) at `x`: linear between its points, its end values beyond.
fn interpolate(table: &[(f64, f64)], x: f64) -> f64 {
    let (Some(&(x0, y0)), Some(&(x1, y1))) = (table.first(), table.last()) else { return f64::INFINITY };
    if x <= x0 {
        return y0;
    }
    if x >= x1 {
        return y1;
    }
    table
        .windows(2)
        .find(|w| x <= w[1].0)
        .map_or(y1, |w| w[0].1 + (w[1].1 - w[0].1) * (x - w[0].0) / (w[1].0 - w[0].0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tables_are_read_between_and_beyond_their_points() {
        assert_eq!(interpolate(&SPARSE, 1.0), 1.6);
        assert_eq!(interpolate(&SPARSE, 10.0), 4.6);
        assert!((interpolate(&SPARSE, 7.5) - 3.6).abs() < 1e-12);
        assert_eq!(interpolate(&SPARSE, 40.0), 5.3);
        assert_eq!(interpolate(&[], 3.0), f64::INFINITY);
    }
}
