//! [`OneDrone`] in `W` lanes: the same drone flown for `W` candidates at once (a batch of
//! symmetric-star runs), state as `[f64; W]` per axis so the sub-step is one loop over the lanes
//! that the compiler vectorises. Each lane does [`OneDrone::step`]'s arithmetic in its order.

// Every loop over `0..W` indexes several parallel lane arrays: the per-lane arithmetic reads as
// the one-drone code it must match bit for bit, which zipped iterators would hide.
#![allow(clippy::needless_range_loop)]

use super::OneDrone;
use super::one::{Limits, feedforward};

/// Lanes of one drone model.
#[derive(Debug, Clone)]
pub(crate) struct DroneLanes<const W: usize> {
    pub(crate) p: [[f64; W]; 3],
    pub(crate) v: [[f64; W]; 3],
    /// Ring buffer of setpoints, one slot per period, per axis and lane.
    history: Vec<[[f64; W]; 3]>,
    head: usize,
    delay_steps: usize,
    delay_frac: f64,
    lim: Limits,
    substeps: usize,
    ff: f64,
}

impl<const W: usize> DroneLanes<W> {
    /// Every lane in `one`'s state.
    pub(crate) fn new(one: &OneDrone) -> Self {
        let lanes = |a: [f64; 3]| a.map(|x| [x; W]);
        Self {
            p: lanes(one.p),
            v: lanes(one.v),
            history: one.history.iter().map(|h| lanes(*h)).collect(),
            head: one.head,
            delay_steps: one.delay_steps,
            delay_frac: one.delay_frac,
            lim: one.lim,
            substeps: one.substeps,
            ff: one.ff,
        }
    }

    /// One control period of every lane towards its setpoint `s` (see [`OneDrone::step`]).
    #[inline(always)]
    pub(crate) fn step(&mut self, s: &[[f64; W]; 3]) {
        let slots = self.history.len();
        if slots == 0 {
            return;
        }
        let wrap = |x: usize| if x >= slots { x - slots } else { x };
        let head = self.head;
        self.history[head] = *s;
        let s0 = wrap(head + slots - self.delay_steps);
        let s1 = wrap(s0 + slots - 1);
        self.head = wrap(head + 1);
        let f = self.delay_frac;
        let c0 = self.history[s0];
        let mut c = c0;
        if f != 0.0 {
            let c1 = self.history[s1];
            for ax in 0..3 {
                for l in 0..W {
                    c[ax][l] = (1.0 - f) * c0[ax][l] + f * c1[ax][l];
                }
            }
        }
        if self.ff != 0.0 {
            let c1 = self.history[s1];
            let mut prev = c1;
            if f != 0.0 {
                let c2 = self.history[wrap(s1 + slots - 1)];
                for ax in 0..3 {
                    for l in 0..W {
                        prev[ax][l] = (1.0 - f) * c1[ax][l] + f * c2[ax][l];
                    }
                }
            }
            for ax in 0..3 {
                for l in 0..W {
                    c[ax][l] = feedforward(c[ax][l], prev[ax][l], self.ff);
                }
            }
        }
        let lim = self.lim;
        for _ in 0..self.substeps {
            // Whole lanes read, then written, so that the compiler vectorises across them
            // wherever the lanes live (in place, it had to keep each lane's reads after the
            // previous lane's writes, and ran scalar for drones held in a `Vec`).
            let (p, v) = (self.p, self.v);
            let (mut pn, mut vn) = ([[0.0; W]; 3], [[0.0; W]; 3]);
            for l in 0..W {
                let (np, nv) = lim.track(
                    [p[0][l], p[1][l], p[2][l]],
                    [v[0][l], v[1][l], v[2][l]],
                    [c[0][l], c[1][l], c[2][l]],
                );
                (pn[0][l], pn[1][l], pn[2][l]) = (np[0], np[1], np[2]);
                (vn[0][l], vn[1][l], vn[2][l]) = (nv[0], nv[1], nv[2]);
            }
            (self.p, self.v) = (pn, vn);
        }
    }
}
