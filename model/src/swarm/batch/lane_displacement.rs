//! Every lane's links: the displacement of [`crate::swarm::displacement`] (star, modal or sparse)
//! with one candidate's or one fleet's coefficients and input per lane, `W` lanes wide — the
//! coupled batch's (candidates, one common leader velocity) and the fleet batch's with leader
//! noise (one fleet per lane, each its own measured leader velocity).
//!
//! Same bits as each lane's own displacement: each lane does the single run's arithmetic in its
//! order (the modal sum from −0 as `Iterator::sum` starts; the sparse rows' neighbours in
//! `Sparse::rows`' order; axes without input skipped as the single run skips them).

// Every loop over `0..W` indexes several parallel lane arrays: the per-lane arithmetic reads as
// the single run's code it must match bit for bit, which zipped iterators would hide.
#![allow(clippy::needless_range_loop)]

use super::{Lanes, W};
use crate::swarm::displacement::{Displacement, SparseParts};

/// Every lane's displacement.
pub(super) enum LaneDisplacement {
    /// A star's one shared state per lane (the fleet batch with leader noise, each lane's input
    /// its own).
    Star(Box<StarLanes>),
    /// The modal scheme: per mode the exact 2×2 step; Δx = U z.
    Modal(Box<ModalLanes>),
    /// The sparse RK4 of [`crate::swarm::displacement`].
    Sparse(Box<SparseLanes>),
}

pub(super) struct StarLanes {
    /// a_d's entries (00, 01, 10, 11) and b_d's (0, 1).
    ad: [Lanes; 4],
    bd: [Lanes; 2],
    kv: Lanes,
    x: [Lanes; 3],
    v: [Lanes; 3],
}

pub(super) struct ModalLanes {
    /// Per mode: a_d's entries (00, 01, 10, 11) and b_d's (0, 1).
    ad: Vec<[Lanes; 4]>,
    bd: Vec<[Lanes; 2]>,
    gains: Vec<Lanes>,
    kv: Lanes,
    /// Eigenvectors, row-major (the topology's, the same for every candidate).
    u: Vec<f64>,
    z: [Vec<Lanes>; 3],
    zv: [Vec<Lanes>; 3],
    out: [Vec<Lanes>; 3],
}

pub(super) struct SparseLanes {
    d: Lanes,
    k: Lanes,
    kv: Lanes,
    h: f64,
    diag: Vec<f64>,
    b: Vec<f64>,
    rows: Vec<Vec<usize>>,
    x: [Vec<Lanes>; 3],
    v: [Vec<Lanes>; 3],
    // RK4 scratch: the stage velocity, its w and the next stage's, a, and the weighted sums.
    vs: Vec<Lanes>,
    w: Vec<Lanes>,
    w_next: Vec<Lanes>,
    a: Vec<Lanes>,
    sum_x: Vec<Lanes>,
    sum_v: Vec<Lanes>,
}

impl LaneDisplacement {
    /// Lane l's coefficients from `lanes[l]` (the first again past its end), all of one kind
    /// (`None` for a mix). The stencil and, for the modal scheme, the eigenvectors are the
    /// topology's, the same for every candidate: they are taken from the first.
    pub(super) fn new(n: usize, lanes: &[&Displacement]) -> Option<Self> {
        let lane = |l: usize| lanes.get(l).or(lanes.first()).copied();
        let zeros = || -> [Vec<Lanes>; 3] { std::array::from_fn(|_| vec![[0.0; W]; n]) };
        match lane(0)? {
            Displacement::Modal { u, .. } => {
                let mut modal = Vec::with_capacity(W);
                for l in 0..W {
                    match lane(l)? {
                        Displacement::Modal { dis, gains, kv, .. } if dis.len() == n => {
                            modal.push((dis, gains, *kv))
                        }
                        _ => return None,
                    }
                }
                let per = |f: &dyn Fn(usize) -> f64| -> Lanes { std::array::from_fn(f) };
                Some(Self::Modal(Box::new(ModalLanes {
                    ad: (0..n)
                        .map(|m| {
                            [(0, 0), (0, 1), (1, 0), (1, 1)].map(|(r, c)| per(&|l| modal[l].0[m].ad[(r, c)]))
                        })
                        .collect(),
                    bd: (0..n).map(|m| [0, 1].map(|r| per(&|l| modal[l].0[m].bd[r]))).collect(),
                    gains: (0..n).map(|m| per(&|l| modal[l].1[m])).collect(),
                    kv: per(&|l| modal[l].2),
                    u: u.clone(),
                    z: zeros(),
                    zv: zeros(),
                    out: zeros(),
                })))
            }
            Displacement::Sparse(s0) => {
                let base = s0.lane_parts();
                let mut parts: Vec<SparseParts<'_>> = Vec::with_capacity(W);
                for l in 0..W {
                    match lane(l)? {
                        Displacement::Sparse(s) => parts.push(s.lane_parts()),
                        _ => return None,
                    }
                }
                let per =
                    |f: &dyn Fn(&SparseParts<'_>) -> f64| -> Lanes { std::array::from_fn(|l| f(&parts[l])) };
                let row = || vec![[0.0; W]; n];
                Some(Self::Sparse(Box::new(SparseLanes {
                    d: per(&|p| p.d_m),
                    k: per(&|p| p.k_m),
                    kv: per(&|p| p.kv_m),
                    h: base.h,
                    diag: base.diag.to_vec(),
                    b: base.b.to_vec(),
                    rows: s0.rows(),
                    x: zeros(),
                    v: zeros(),
                    vs: row(),
                    w: row(),
                    w_next: row(),
                    a: row(),
                    sum_x: row(),
                    sum_v: row(),
                })))
            }
            Displacement::Star { .. } => {
                let mut dis = Vec::with_capacity(W);
                for l in 0..W {
                    match lane(l)? {
                        Displacement::Star { dis: d, kv, .. } => dis.push((d, *kv)),
                        _ => return None,
                    }
                }
                let per = |f: &dyn Fn(usize) -> f64| -> Lanes { std::array::from_fn(f) };
                Some(Self::Star(Box::new(StarLanes {
                    ad: [(0, 0), (0, 1), (1, 0), (1, 1)].map(|(r, c)| per(&|l| dis[l].0.ad[(r, c)])),
                    bd: [0, 1].map(|r| per(&|l| dis[l].0.bd[r])),
                    kv: per(&|l| dis[l].1),
                    x: [[0.0; W]; 3],
                    v: [[0.0; W]; 3],
                })))
            }
        }
    }

    /// Follower i's displacement on axis `ax`, every lane.
    #[inline(always)]
    pub(super) fn get(&self, ax: usize, i: usize) -> &Lanes {
        match self {
            Self::Star(s) => &s.x[ax],
            Self::Modal(m) => &m.out[ax][i],
            Self::Sparse(s) => &s.x[ax][i],
        }
    }

    /// One control period under each lane's leader velocity `lv` (per axis) on the axes that
    /// have seen input (a star has no such skip, as its single run has none).
    #[inline(always)]
    pub(super) fn advance(&mut self, lv: &[Lanes; 3], active: [bool; 3]) {
        match self {
            Self::Star(star) => {
                let StarLanes { ad: [a00, a01, a10, a11], bd: [b0, b1], kv, x, v } = &mut **star;
                for ax in 0..3 {
                    let (x0, v0) = (x[ax], v[ax]);
                    for l in 0..W {
                        let f = kv[l] * lv[ax][l];
                        x[ax][l] = a00[l] * x0[l] + a01[l] * v0[l] + b0[l] * f;
                        v[ax][l] = a10[l] * x0[l] + a11[l] * v0[l] + b1[l] * f;
                    }
                }
            }
            Self::Modal(modal) => {
                let ModalLanes { ad, bd, gains, kv, u, z, zv, out } = &mut **modal;
                let n = ad.len();
                for ax in (0..3).filter(|&ax| active[ax]) {
                    let (z, zv, out) = (&mut z[ax], &mut zv[ax], &mut out[ax]);
                    for m in 0..n {
                        let ([a00, a01, a10, a11], [b0, b1], g) = (&ad[m], &bd[m], &gains[m]);
                        // Whole lanes read, then written: the compiler may then vectorise across them.
                        let (x, v) = (z[m], zv[m]);
                        let (mut xn, mut vn) = ([0.0; W], [0.0; W]);
                        for l in 0..W {
                            let fk = kv[l] * lv[ax][l] * g[l];
                            xn[l] = a00[l] * x[l] + a01[l] * v[l] + b0[l] * fk;
                            vn[l] = a10[l] * x[l] + a11[l] * v[l] + b1[l] * fk;
                        }
                        (z[m], zv[m]) = (xn, vn);
                    }
                    for (i, o) in out.iter_mut().enumerate() {
                        let row = &u[i * n..i * n + n];
                        // `Iterator::sum`'s order and start.
                        let mut acc = [-0.0; W];
                        for (um, zm) in row.iter().zip(z.iter()) {
                            for l in 0..W {
                                acc[l] += um * zm[l];
                            }
                        }
                        *o = acc;
                    }
                }
            }
            Self::Sparse(s) => {
                for ax in (0..3).filter(|&ax| active[ax]) {
                    s.rk4_axis(ax, &lv[ax]);
                }
            }
        }
    }
}

impl SparseLanes {
    /// [`crate::swarm::displacement`]'s RK4 of one axis, per lane: w = d·v + k·x; per stage
    /// a = c·b − (((diag·w − w_{j₀}) − w_{j₁}) − …), the weighted sums, the next stage's v and w.
    #[inline(always)]
    fn rk4_axis(&mut self, ax: usize, leader_speed: &Lanes) {
        let n = self.diag.len();
        let mut c = [0.0; W];
        for l in 0..W {
            c[l] = self.kv[l] * leader_speed[l];
        }
        for i in 0..n {
            let (x, v) = (self.x[ax][i], self.v[ax][i]);
            let mut w = [0.0; W];
            for l in 0..W {
                w[l] = self.d[l] * v[l] + self.k[l] * x[l];
            }
            self.w[i] = w;
        }
        self.stage::<0>(ax, &c);
        self.stage::<1>(ax, &c);
        self.stage::<2>(ax, &c);
        self.stage::<3>(ax, &c);
    }

    /// Stage `J` of [`SparseLanes::rk4_axis`] over every row: a from this stage's w, then the
    /// sums and the next stage's v and w (the last stage completes the step), as `stage_body`.
    #[inline(always)]
    fn stage<const J: usize>(&mut self, ax: usize, c: &Lanes) {
        let n = self.diag.len();
        for i in 0..n {
            let w = &self.w;
            let mut lw = [0.0; W];
            for l in 0..W {
                lw[l] = self.diag[i] * w[i][l];
            }
            for &j in &self.rows[i] {
                let wj = w[j];
                for l in 0..W {
                    lw[l] -= wj[l];
                }
            }
            let mut a = [0.0; W];
            for l in 0..W {
                a[l] = c[l] * self.b[i] - lw[l];
            }
            self.a[i] = a;
        }
        let (h, d, k) = (self.h, self.d, self.k);
        let fh = if J == 2 { h } else { 0.5 * h };
        let h6 = h / 6.0;
        for i in 0..n {
            let (x0, v0, a) = (self.x[ax][i], self.v[ax][i], self.a[i]);
            let vj = if J == 0 { v0 } else { self.vs[i] };
            let (mut sx, mut sv) = (self.sum_x[i], self.sum_v[i]);
            let (mut vn, mut wn, mut xe, mut ve) = ([0.0; W], [0.0; W], [0.0; W], [0.0; W]);
            for l in 0..W {
                (sx[l], sv[l]) = match J {
                    0 => (vj[l], a[l]),
                    3 => (sx[l] + vj[l], sv[l] + a[l]),
                    _ => (sx[l] + 2.0 * vj[l], sv[l] + 2.0 * a[l]),
                };
                if J < 3 {
                    let xn = x0[l] + fh * vj[l];
                    vn[l] = v0[l] + fh * a[l];
                    wn[l] = d[l] * vn[l] + k[l] * xn;
                } else {
                    xe[l] = x0[l] + h6 * sx[l];
                    ve[l] = v0[l] + h6 * sv[l];
                }
            }
            (self.sum_x[i], self.sum_v[i]) = (sx, sv);
            if J < 3 {
                (self.vs[i], self.w_next[i]) = (vn, wn);
            } else {
                (self.x[ax][i], self.v[ax][i]) = (xe, ve);
            }
        }
        std::mem::swap(&mut self.w, &mut self.w_next);
    }
}
