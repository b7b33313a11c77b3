//! The impedance displacement integrators of the swarm simulator: one shared exact state for the
//! star, exact modal stepping for small coupled topologies, and a sparse RK4 for large ones.
//!
//! Star: L_g = I and every follower gets the same input, so all displacements are equal; one
//! exactly discretised 2-state system per axis serves every follower.
//!
//! Modal: z = Uᵀ Δx decouples M z̈ + D Λ ż + K Λ z = K_v v (Uᵀ b); each mode is discretised exactly
//! (zero-order hold on the leader speed), so the scheme is exact; Δx = U z costs O(n²) per step.
//!
//! Sparse: classical RK4 on (Δx, Δẋ) with the Laplacian applied through neighbour lists, O(n) per
//! step, leader speed held over the period as in the exact schemes. The grounded Laplacian's
//! eigenvalues are at most 2·(max degree) + 1, which keeps h·|s| well inside RK4's stability region
//! at the control periods in use; the accuracy against the modal scheme is checked by a test.
//! When rows 1..n−1 of L_g are all the chain stencil (−1, d, −1, no leader link: a ring or a
//! chain) the step is fused: one pass per stage applies the stencil and forms the next stage, with
//! no coefficient arrays (same arithmetic, same order, so the same numbers as the general RK4).
//! Other topologies whose followers have at most [`SLOT_DEGREE_MAX`] follower neighbours (a tree:
//! 3) are fused the same way over neighbour slots: slot s of row i is its s-th listed neighbour,
//! or a zero past the end of w when the row has fewer (subtracting +0 changes nothing), so each
//! stage is one branch-free pass with a fixed number of gathers per row (the neighbour lists'
//! variable-length inner loop kept the general pass scalar). A tree laid out as a binary heap
//! (the preset `Topology::tree`) needs no gathers at all: its neighbours are affine in pairs of
//! rows (`displacement/heap.rs`).
//!
//! ## References
//! - SPEC §3 "Topologies" (Resolved); Butcher, "Numerical Methods for ODEs", RK4.

use nalgebra::DMatrix;

use crate::Vec3;
use crate::impedance::{Discretization, ImpedanceError, ImpedanceParams, NetworkModel};
use crate::simd::simd_dispatch;
use crate::topology::Topology;

mod heap;
mod small;
use small::{SMALL_LANES, SmallStencil};

/// Which integrator a coupled (non-star) topology uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum CoupledScheme {
    /// Modal for up to [`MODAL_LIMIT`] followers, sparse beyond.
    #[default]
    Auto,
    /// Exact modal stepping (O(n²) per step).
    Modal,
    /// Sparse RK4 (O(n) per step).
    Sparse,
}

/// Largest follower count for which [`CoupledScheme::Auto`] picks the exact modal scheme.
pub const MODAL_LIMIT: usize = 48;

#[derive(Debug, Clone)]
pub(crate) enum Displacement {
    Star {
        dis: Discretization,
        kv: f64,
        /// (Δx, Δẋ) per axis.
        state: [[f64; 2]; 3],
    },
    Modal {
        n: usize,
        dis: Vec<Discretization>,
        gains: Vec<f64>,
        /// Eigenvectors, row-major: u[i * n + k].
        u: Vec<f64>,
        kv: f64,
        /// Modal position and velocity per axis.
        z: [Vec<f64>; 3],
        zv: [Vec<f64>; 3],
        /// Δx per axis, refreshed after every step.
        out: [Vec<f64>; 3],
        /// Axes that have seen input since the reset (an idle axis stays exactly zero).
        active: [bool; 3],
    },
    Sparse(Box<Sparse>),
}

#[derive(Debug, Clone)]
pub(crate) struct Sparse {
    n: usize,
    offsets: Vec<usize>,
    index: Vec<usize>,
    /// Diagonal of L_g.
    diag: Vec<f64>,
    /// Leader links b.
    b: Vec<f64>,
    d_m: f64,
    k_m: f64,
    kv_m: f64,
    h: f64,
    x: [Vec<f64>; 3],
    v: [Vec<f64>; 3],
    /// (lower, upper) coefficients of a tridiagonal L_g, when the links allow it.
    band: Option<(Vec<f64>, Vec<f64>)>,
    /// The diagonal of L_g on rows 1..n−1 when those rows are all the same chain stencil
    /// (−1, diag, −1, no leader link), as in a ring or a chain: the fused RK4 applies it without
    /// coefficient arrays.
    uniform: Option<f64>,
    /// The Laplacian as per-lane coefficients and neighbour slots when it has at most
    /// [`SMALL_LANES`] rows and [`small::SMALL_SLOTS`] neighbours per row, for the register kernel
    /// ([`small::step`]); `x` and `v` are then padded to that length with zeros.
    small: Option<Box<SmallStencil>>,
    /// The neighbour lists as slots for the fused RK4 of a topology that is not banded (see the
    /// module notes), when its degree allows.
    slots: Option<Slots>,
    // RK4 scratch.
    vs: Vec<f64>,
    w: Vec<f64>,
    ax: Vec<f64>,
    sum_x: Vec<f64>,
    sum_v: Vec<f64>,
    /// Second stage-w buffer of the fused RK4 (stages alternate between `w` and `w2`).
    w2: Vec<f64>,
    /// Axes that have seen input since the reset (an idle axis stays exactly zero).
    active: [bool; 3],
}

/// Most follower neighbours a follower may have for the slot-fused RK4 (beyond, a row would
/// spend more on empty slots than the lists' loop costs; such topologies keep the general pass).
pub(crate) const SLOT_DEGREE_MAX: usize = 8;

/// Neighbour slots: `index[s * n + i]` is row i's s-th listed neighbour, or n (the zero kept past
/// the end of the fused RK4's w buffers) when the row has fewer than `width`: the largest degree,
/// rounded up to 8 from 5 (one kernel copy per width).
#[derive(Debug, Clone)]
struct Slots {
    width: usize,
    index: Vec<u32>,
    /// The slots are a binary heap's (`Topology::tree`): the passes from [`SLOT_SPLIT_FROM`]
    /// rows take [`heap::laplacian`], without gathers.
    heap: bool,
}

impl Slots {
    /// The slots of the neighbour lists (`offsets`, `index` as [`Topology::follower_adjacency`]),
    /// `None` beyond [`SLOT_DEGREE_MAX`] neighbours or for a formation too large for `u32` indices.
    fn new(offsets: &[usize], index: &[usize]) -> Option<Self> {
        let n = offsets.len().checked_sub(1)?;
        let sentinel = u32::try_from(n).ok()?;
        let degree = (0..n).map(|i| offsets[i + 1] - offsets[i]).max().unwrap_or(0);
        if degree > SLOT_DEGREE_MAX {
            return None;
        }
        let width = if degree <= 4 { degree } else { SLOT_DEGREE_MAX };
        let mut slots = vec![sentinel; width * n];
        for i in 0..n {
            for (s, &j) in index[offsets[i]..offsets[i + 1]].iter().enumerate() {
                slots[s * n + i] = u32::try_from(j).ok()?;
            }
        }
        let heap = width == 3 && heap::is_heap(&slots, n);
        Some(Self { width, index: slots, heap })
    }
}

/// The topology's cached spectral data, so new impedance parameters do not re-decompose L_g.
#[derive(Debug, Clone)]
pub(crate) struct Spectral {
    pub lambdas: Vec<f64>,
    pub u: DMatrix<f64>,
    pub b: Vec<f64>,
}

impl Displacement {
    pub(crate) fn is_star(topology: &Topology) -> bool {
        topology.edges().iter().all(|&(a, _)| a == 0) && topology.edges().len() == topology.followers()
    }

    pub(crate) fn star(params: &ImpedanceParams, dt: f64) -> Result<Self, ImpedanceError> {
        Ok(Self::Star { dis: params.discretize(dt)?, kv: params.kv, state: [[0.0; 2]; 3] })
    }

    pub(crate) fn modal(
        params: &ImpedanceParams,
        spectral: &Spectral,
        dt: f64,
    ) -> Result<Self, ImpedanceError> {
        let n = spectral.lambdas.len();
        let net = NetworkModel::from_eigen(params, &spectral.lambdas, spectral.u.clone(), &spectral.b, dt)?;
        let u = (0..n * n).map(|idx| spectral.u[(idx / n, idx % n)]).collect();
        Ok(Self::Modal {
            n,
            dis: net.discretizations().to_vec(),
            gains: net.modes().iter().map(|m| m.input_gain).collect(),
            u,
            kv: params.kv,
            z: std::array::from_fn(|_| vec![0.0; n]),
            zv: std::array::from_fn(|_| vec![0.0; n]),
            out: std::array::from_fn(|_| vec![0.0; n]),
            active: [false; 3],
        })
    }

    pub(crate) fn sparse(
        params: &ImpedanceParams,
        topology: &Topology,
        dt: f64,
    ) -> Result<Self, ImpedanceError> {
        params.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ImpedanceError::InvalidPeriod { dt });
        }
        let n = topology.followers();
        let (offsets, index) = topology.follower_adjacency();
        let b = topology.leader_links();
        let diag: Vec<f64> = (0..n).map(|i| (offsets[i + 1] - offsets[i]) as f64 + b[i]).collect();
        let z = || vec![0.0; n];
        let banded = topology.edges().iter().all(|&(a, c)| a == 0 || c == a + 1);
        let band = banded.then(|| {
            let (mut lo, mut up) = (z(), z());
            for &(a, _) in topology.edges().iter().filter(|(a, _)| *a != 0) {
                // Followers a and c = a + 1 are 0-based a − 1 and a.
                up[a - 1] = 1.0;
                lo[a] = 1.0;
            }
            (lo, up)
        });
        let uniform = match &band {
            Some((lo, up)) if n >= 3 => {
                let d1: f64 = diag[1];
                let same = (1..n - 1).all(|i| diag[i] == d1 && b[i] == 0.0 && lo[i] == 1.0 && up[i] == 1.0);
                same.then_some(d1)
            }
            _ => None,
        };
        let small = SmallStencil::new(&diag, &b, |i| row_neighbours(band.as_ref(), &offsets, &index, i))
            .map(Box::new);
        let pad = if small.is_some() { SMALL_LANES } else { n };
        let slots = if band.is_none() { Slots::new(&offsets, &index) } else { None };
        // With slots the fused passes' w buffers keep a zero at n: the empty entries point at it
        // (a heap's, zeros up to its last child index).
        let w_len = match &slots {
            Some(s) if s.heap => heap::padded_len(n),
            Some(_) => n + 1,
            None => n,
        };
        let zw = || vec![0.0; w_len];
        Ok(Self::Sparse(Box::new(Sparse {
            uniform,
            small,
            slots,
            w2: zw(),
            n,
            offsets,
            index,
            diag,
            b,
            d_m: params.d / params.m,
            k_m: params.k / params.m,
            kv_m: params.kv / params.m,
            h: dt,
            band,
            x: std::array::from_fn(|_| vec![0.0; pad]),
            v: std::array::from_fn(|_| vec![0.0; pad]),
            vs: z(),
            w: zw(),
            ax: z(),
            sum_x: z(),
            sum_v: z(),
            active: [false; 3],
        })))
    }

    /// Zero every displacement and velocity.
    pub(crate) fn reset(&mut self) {
        match self {
            Self::Star { state, .. } => *state = [[0.0; 2]; 3],
            Self::Modal { z, zv, out, active, .. } => {
                for a in z.iter_mut().chain(zv.iter_mut()).chain(out.iter_mut()) {
                    a.fill(0.0);
                }
                *active = [false; 3];
            }
            Self::Sparse(s) => {
                for a in s.x.iter_mut().chain(s.v.iter_mut()) {
                    a.fill(0.0);
                }
                s.active = [false; 3];
            }
        }
    }

    /// Current displacement of follower i.
    #[cfg(test)]
    pub(crate) fn get(&self, i: usize) -> Vec3 {
        match self {
            Self::Star { state, .. } => Vec3::new(state[0][0], state[1][0], state[2][0]),
            Self::Modal { out, .. } => Vec3::new(out[0][i], out[1][i], out[2][i]),
            Self::Sparse(s) => Vec3::new(s.x[0][i], s.x[1][i], s.x[2][i]),
        }
    }

    /// out_i = anchors_i + Δx_i for every follower, per axis.
    pub(crate) fn add_to_soa(&self, anchors: [&[f64]; 3], out: [&mut [f64]; 3]) {
        add_displacements(self, anchors, out);
    }

    #[inline(always)]
    fn add_to_soa_kernel(&self, anchors: [&[f64]; 3], out: [&mut [f64]; 3]) {
        for (ax, (o, a)) in out.into_iter().zip(anchors).enumerate() {
            let n = o.len().min(a.len());
            let (o, a) = (&mut o[..n], &a[..n]);
            match self {
                Self::Star { state, .. } => {
                    let d = state[ax][0];
                    for i in 0..n {
                        o[i] = a[i] + d;
                    }
                }
                Self::Modal { out: dx, .. } => add_axis(a, &dx[ax][..n], o),
                Self::Sparse(s) => add_axis(a, &s.x[ax][..n], o),
            }
        }
    }

    /// [`Displacement::advance`] inlined into the caller when this is a star (the symmetric-star
    /// loop); other kinds take the general call.
    #[inline(always)]
    pub(crate) fn advance_star(&mut self, leader_velocity: Vec3) {
        match self {
            Self::Star { dis, kv, state } => star_step(dis, *kv, state, leader_velocity),
            _ => self.advance(leader_velocity),
        }
    }

    /// Advance one control period under the leader velocity held over it.
    pub(crate) fn advance(&mut self, leader_velocity: Vec3) {
        match self {
            Self::Star { dis, kv, state } => star_step(dis, *kv, state, leader_velocity),
            Self::Modal { n, dis, gains, u, kv, z, zv, out, active } => {
                let n = *n;
                for ax in 0..3 {
                    active[ax] |= leader_velocity[ax] != 0.0;
                    if !active[ax] {
                        continue;
                    }
                    let f = *kv * leader_velocity[ax];
                    for k in 0..n {
                        let d = &dis[k];
                        let (x, v) = (z[ax][k], zv[ax][k]);
                        let fk = f * gains[k];
                        z[ax][k] = d.ad[(0, 0)] * x + d.ad[(0, 1)] * v + d.bd[0] * fk;
                        zv[ax][k] = d.ad[(1, 0)] * x + d.ad[(1, 1)] * v + d.bd[1] * fk;
                    }
                    for i in 0..n {
                        let row = &u[i * n..i * n + n];
                        out[ax][i] = row.iter().zip(&z[ax]).map(|(a, b)| a * b).sum();
                    }
                }
            }
            Self::Sparse(s) => {
                for ax in 0..3 {
                    s.active[ax] |= leader_velocity[ax] != 0.0;
                }
                if let Some(st) = s.small.as_deref() {
                    let c = [0, 1, 2].map(|ax| s.kv_m * leader_velocity[ax]);
                    if small::step(c, (s.h, s.d_m, s.k_m), st, &mut s.x, &mut s.v) {
                        return;
                    }
                }
                for ax in 0..3 {
                    if s.active[ax] {
                        match (s.uniform, &s.slots) {
                            (Some(dg), _) => s.rk4_axis_uniform(ax, leader_velocity[ax], dg),
                            (None, Some(_)) => rk4_slotted(s, ax, leader_velocity[ax]),
                            (None, None) => rk4_general(s, ax, leader_velocity[ax]),
                        }
                    }
                }
            }
        }
    }
}

simd_dispatch! {
    /// [`Sparse::rk4_axis`], the widest vector copy the CPU runs (see [`crate::simd`]).
    fn rk4_general(s: &mut Sparse, ax: usize, leader_speed: f64) => Sparse::rk4_axis
}

simd_dispatch! {
    /// [`Sparse::rk4_axis_slotted`], the widest vector copy the CPU runs (see [`crate::simd`]).
    fn rk4_slotted(s: &mut Sparse, ax: usize, leader_speed: f64) => Sparse::rk4_axis_slotted
}

/// The exact zero-order-hold step of the star's shared state, per axis.
#[inline(always)]
fn star_step(dis: &Discretization, kv: f64, state: &mut [[f64; 2]; 3], leader_velocity: Vec3) {
    for (ax, s) in state.iter_mut().enumerate() {
        let f = kv * leader_velocity[ax];
        let (x, v) = (s[0], s[1]);
        s[0] = dis.ad[(0, 0)] * x + dis.ad[(0, 1)] * v + dis.bd[0] * f;
        s[1] = dis.ad[(1, 0)] * x + dis.ad[(1, 1)] * v + dis.bd[1] * f;
    }
}

impl Sparse {
    /// One RK4 step of one axis. Each stage is an elementwise pass (stage state and w = d·v + k·x)
    /// and a stencil pass (acc = c·b − L_g w), both free of bounds checks so they vectorise.
    #[inline(always)]
    fn rk4_axis(&mut self, ax: usize, leader_speed: f64) {
        let n = self.n;
        let h = self.h;
        let c = self.kv_m * leader_speed;
        let (d, k) = (self.d_m, self.k_m);
        let Sparse { x, v, vs, w, ax: acc, sum_x, sum_v, diag, b, offsets, index, band, .. } = self;
        let (x0, v0) = (&mut x[ax][..n], &mut v[ax][..n]);
        let (vs, w, acc, sum_x, sum_v) =
            (&mut vs[..n], &mut w[..n], &mut acc[..n], &mut sum_x[..n], &mut sum_v[..n]);
        for i in 0..n {
            w[i] = d * v0[i] + k * x0[i];
        }
        laplacian(c, w, acc, diag, b, band.as_ref(), offsets, index);
        vs.copy_from_slice(v0);
        sum_x.copy_from_slice(v0);
        sum_v.copy_from_slice(acc);
        for (frac, weight) in [(0.5, 2.0), (0.5, 2.0), (1.0, 1.0)] {
            let fh = frac * h;
            for i in 0..n {
                let xn = x0[i] + fh * vs[i];
                let vn = v0[i] + fh * acc[i];
                vs[i] = vn;
                w[i] = d * vn + k * xn;
            }
            laplacian(c, w, acc, diag, b, band.as_ref(), offsets, index);
            for i in 0..n {
                sum_x[i] += weight * vs[i];
                sum_v[i] += weight * acc[i];
            }
        }
        let h6 = h / 6.0;
        for i in 0..n {
            x0[i] += h6 * sum_x[i];
            v0[i] += h6 * sum_v[i];
        }
    }
}

/// Row i's follower neighbours in the order its Laplacian row subtracts them: lower then upper
/// for a band, the lists' order otherwise (every kernel's order, so each gives the same bits).
fn row_neighbours(
    band: Option<&(Vec<f64>, Vec<f64>)>,
    offsets: &[usize],
    index: &[usize],
    i: usize,
) -> Vec<usize> {
    match band {
        Some((lo, up)) => {
            [(lo[i] != 0.0).then(|| i - 1), (up[i] != 0.0).then_some(i + 1)].into_iter().flatten().collect()
        }
        None => index[offsets[i]..offsets[i + 1]].to_vec(),
    }
}

/// What a batch of candidates needs of one candidate's sparse displacement to run its RK4 in a
/// lane ([`Sparse::lane_parts`]; the rows' neighbours, the topology's, from [`Sparse::rows`]).
pub(super) struct SparseParts<'a> {
    /// D/M, K/M and K_v/M.
    pub d_m: f64,
    pub k_m: f64,
    pub kv_m: f64,
    /// The RK4 step (the control period).
    pub h: f64,
    /// L_g's diagonal and the leader links.
    pub diag: &'a [f64],
    pub b: &'a [f64],
}

impl Sparse {
    /// This candidate's coefficients and stencil for a batch run.
    pub(super) fn lane_parts(&self) -> SparseParts<'_> {
        SparseParts { d_m: self.d_m, k_m: self.k_m, kv_m: self.kv_m, h: self.h, diag: &self.diag, b: &self.b }
    }

    /// Each row's neighbours, in the order the row subtracts them ([`row_neighbours`]).
    pub(super) fn rows(&self) -> Vec<Vec<usize>> {
        (0..self.n).map(|i| row_neighbours(self.band.as_ref(), &self.offsets, &self.index, i)).collect()
    }
}

/// The per-element work of stage `J` (0-based) of the fused RK4, given a_J = `a` at row i: add the
/// stage to the weighted sums and form stage J + 1's velocity and w (the last stage instead
/// completes the step). The arithmetic and its order are those of [`Sparse::rk4_axis`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn stage_body<const J: usize>(
    i: usize,
    a: f64,
    (h, d, k): (f64, f64, f64),
    x0: &mut [f64],
    v0: &mut [f64],
    vs: &mut [f64],
    sum_x: &mut [f64],
    sum_v: &mut [f64],
    next_w: &mut [f64],
) {
    let vj = if J == 0 { v0[i] } else { vs[i] };
    if J == 0 {
        sum_x[i] = vj;
        sum_v[i] = a;
    } else {
        let weight = if J == 3 { 1.0 } else { 2.0 };
        sum_x[i] += weight * vj;
        sum_v[i] += weight * a;
    }
    if J < 3 {
        let fh = if J == 2 { h } else { 0.5 * h };
        let xn = x0[i] + fh * vj;
        let vn = v0[i] + fh * a;
        vs[i] = vn;
        next_w[i] = d * vn + k * xn;
    } else {
        let h6 = h / 6.0;
        x0[i] += h6 * sum_x[i];
        v0[i] += h6 * sum_v[i];
    }
}

impl Sparse {
    /// [`Sparse::rk4_axis`] for a uniform chain stencil (`uniform`): the arrays of one axis handed
    /// to [`uniform_axis`], which does the whole step in one call.
    fn rk4_axis_uniform(&mut self, ax: usize, leader_speed: f64, dg: f64) {
        let n = self.n;
        let c = self.kv_m * leader_speed;
        let hdk = (self.h, self.d_m, self.k_m);
        let Sparse { x, v, vs, w, w2, sum_x, sum_v, diag, b, band, .. } = self;
        // `uniform` is set only with a band and for n ≥ 3; the general step covers anything else.
        let Some((lo, up)) = band.as_ref().filter(|_| n >= 3) else {
            return rk4_general(self, ax, leader_speed);
        };
        let l = n - 1;
        let ends = EndRows {
            b0: b[0],
            diag0: diag[0],
            up0: up[0],
            b_last: b[l],
            diag_last: diag[l],
            lo_last: lo[l],
        };
        uniform_axis(
            (c, dg, hdk),
            ends,
            &mut x[ax][..n],
            &mut v[ax][..n],
            &mut vs[..n],
            &mut sum_x[..n],
            &mut sum_v[..n],
            &mut w[..n],
            &mut w2[..n],
        );
    }
}

/// The coefficients of a uniform chain stencil's end rows: row 0's leader link, diagonal and
/// upper neighbour, row n − 1's leader link, diagonal and lower neighbour.
#[derive(Debug, Clone, Copy)]
struct EndRows {
    b0: f64,
    diag0: f64,
    up0: f64,
    b_last: f64,
    diag_last: f64,
    lo_last: f64,
}

simd_dispatch! {
    /// One RK4 step of one axis under a uniform chain stencil (n ≥ 3 rows; `coef` = (c, the rows'
    /// diagonal, (h, d, k))), the widest vector copy the CPU runs: each stage is one pass that
    /// applies the stencil — the end rows with their coefficients, rows 1..n−1 as
    /// −(diag·w_i − w_{i−1} − w_{i+1}) — and forms the next stage, so the step reads and writes
    /// every array four times instead of about a dozen; same arithmetic in the same order per
    /// element as [`Sparse::rk4_axis`]. `w` and `w2` hold the stage w in turn.
    ///
    /// The whole step is one call, each array an argument of its own, so that the compiler knows
    /// the arrays apart (see [`crate::simd`]; inlined into the simulator's step, the stage loop
    /// checked them for overlap at run time before every pass) and pays the set-up once per axis
    /// rather than per stage: a call per stage cost about 70 instructions of slicing, dispatch and
    /// checks, a fixed cost that 10 followers felt.
    #[allow(clippy::too_many_arguments)]
    fn uniform_axis(
        coef: (f64, f64, (f64, f64, f64)),
        ends: EndRows,
        x0: &mut [f64],
        v0: &mut [f64],
        vs: &mut [f64],
        sum_x: &mut [f64],
        sum_v: &mut [f64],
        w: &mut [f64],
        w2: &mut [f64],
    ) {
        let (c, dg, hdk) = coef;
        let n = x0.len();
        // The caller passes n ≥ 3 rows (see `rk4_axis_uniform`).
        let Some(m) = n.checked_sub(2).filter(|&m| m > 0) else { return };
        let l = n - 1;
        let (v0, vs, sum_x, sum_v) = (&mut v0[..n], &mut vs[..n], &mut sum_x[..n], &mut sum_v[..n]);
        let (mut cur, mut next) = (&mut w[..n], &mut w2[..n]);
        for ((w, v), x) in cur.iter_mut().zip(&*v0).zip(&*x0) {
            *w = hdk.1 * v + hdk.2 * x;
        }
        macro_rules! pass {
            ($j:literal) => {{
                let a0 = c * ends.b0 - (ends.diag0 * cur[0] - ends.up0 * cur[1]);
                stage_body::<$j>(0, a0, hdk, x0, v0, vs, sum_x, sum_v, next);
                {
                    let (wl, wc, wr) = (&cur[..m], &cur[1..][..m], &cur[2..][..m]);
                    let (x0, v0, vs) = (&mut x0[1..][..m], &mut v0[1..][..m], &mut vs[1..][..m]);
                    let (sum_x, sum_v) = (&mut sum_x[1..][..m], &mut sum_v[1..][..m]);
                    let next = &mut next[1..][..m];
                    for i in 0..m {
                        let a = -(dg * wc[i] - wl[i] - wr[i]);
                        stage_body::<$j>(i, a, hdk, x0, v0, vs, sum_x, sum_v, next);
                    }
                }
                let al = c * ends.b_last - (ends.diag_last * cur[l] - ends.lo_last * cur[l - 1]);
                stage_body::<$j>(l, al, hdk, x0, v0, vs, sum_x, sum_v, next);
                std::mem::swap(&mut cur, &mut next);
            }};
        }
        pass!(0);
        pass!(1);
        pass!(2);
        pass!(3);
    }
}

impl Sparse {
    /// [`Sparse::rk4_axis`] fused over neighbour slots (`slots`): each stage is one pass that
    /// applies L_g row by row — diag·w_i, minus w_j for each slot in list order, then c·b_i minus
    /// that, the general [`laplacian`]'s arithmetic — and forms the next stage. A copy per slot
    /// count, so the slot loop unrolls and the row loop vectorises.
    #[inline(always)]
    fn rk4_axis_slotted(&mut self, ax: usize, leader_speed: f64) {
        match self.slots.as_ref().map(|s| s.width) {
            Some(1) => self.rk4_axis_slots::<1>(ax, leader_speed),
            Some(2) => self.rk4_axis_slots::<2>(ax, leader_speed),
            Some(3) => self.rk4_axis_slots::<3>(ax, leader_speed),
            Some(4) => self.rk4_axis_slots::<4>(ax, leader_speed),
            Some(SLOT_DEGREE_MAX) => self.rk4_axis_slots::<SLOT_DEGREE_MAX>(ax, leader_speed),
            _ => self.rk4_axis(ax, leader_speed),
        }
    }

    /// [`Sparse::rk4_axis_slotted`] with `D` slots per row (`slots.width`).
    #[inline(always)]
    fn rk4_axis_slots<const D: usize>(&mut self, ax: usize, leader_speed: f64) {
        let n = self.n;
        if !matches!(&self.slots, Some(s) if s.width == D && s.index.len() == D * n) {
            return self.rk4_axis(ax, leader_speed);
        }
        let c = self.kv_m * leader_speed;
        let hdk = (self.h, self.d_m, self.k_m);
        let Sparse { x, v, vs, w, w2, ax: acc, sum_x, sum_v, diag, b, slots, .. } = self;
        let Some(slots) = slots.as_ref() else { return }; // present: checked just above
        let slot: [&[u32]; D] = std::array::from_fn(|s| &slots.index[s * n..][..n]);
        let (heap, w_len) = if slots.heap { (true, heap::padded_len(n)) } else { (false, n + 1) };
        let (x0, v0) = (&mut x[ax][..n], &mut v[ax][..n]);
        let (vs, sum_x, sum_v, acc) = (&mut vs[..n], &mut sum_x[..n], &mut sum_v[..n], &mut acc[..n]);
        let (diag, b) = (&diag[..n], &b[..n]);
        // w with its zero at n (the slots' empty entries), or a heap's zeros.
        let (mut cur, mut next) = (&mut w[..w_len], &mut w2[..w_len]);
        for i in 0..n {
            cur[i] = hdk.1 * v0[i] + hdk.2 * x0[i];
        }
        macro_rules! pass {
            ($j:literal) => {{
                slot_pass::<$j, D>(
                    (c, hdk),
                    cur,
                    (slot, heap),
                    (diag, b),
                    [x0, v0, vs, sum_x, sum_v],
                    acc,
                    next,
                );
                std::mem::swap(&mut cur, &mut next);
            }};
        }
        pass!(0);
        pass!(1);
        pass!(2);
        pass!(3);
    }
}

/// Below this many followers a slot stage is one loop (scalar: one pass beats two when the
/// vector loops barely reach their bodies); from it, two (the gathers vectorise in a loop of their
/// own). Measured on the line-tree scale scenario, optimizer metrics, the two builds alternated:
/// one loop 5–15 % faster at 10–50 followers, two loops 3–8 % faster from 100 (and 10–15 % at
/// 1 000 and 10 000).
const SLOT_SPLIT_FROM: usize = 64;

/// One stage of [`Sparse::rk4_axis_slots`]: row i's a from [`slot_laplacian`]'s arithmetic, then
/// [`stage_body`] into `next`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn slot_pass<const J: usize, const D: usize>(
    (c, hdk): (f64, (f64, f64, f64)),
    w: &[f64],
    (slot, heap): ([&[u32]; D], bool),
    (diag, b): (&[f64], &[f64]),
    [x0, v0, vs, sum_x, sum_v]: [&mut [f64]; 5],
    acc: &mut [f64],
    next: &mut [f64],
) {
    let n = x0.len();
    if n < SLOT_SPLIT_FROM {
        for i in 0..n {
            let a = slot_row(c, w, &slot, diag, b, i, n);
            stage_body::<J>(i, a, hdk, x0, v0, vs, sum_x, sum_v, next);
        }
        return;
    }
    if heap {
        heap::laplacian(c, w, diag, b, &mut acc[..n]);
    } else {
        slot_laplacian(c, w, slot, diag, b, acc);
    }
    let (v0, vs, sum_x, sum_v, next, acc) =
        (&mut v0[..n], &mut vs[..n], &mut sum_x[..n], &mut sum_v[..n], &mut next[..n], &acc[..n]);
    for (i, &a) in acc.iter().enumerate() {
        stage_body::<J>(i, a, hdk, x0, v0, vs, sum_x, sum_v, next);
    }
}

/// Row i of L_g applied by slots: c·b_i − (diag_i·w_i − Σ_s w[slot_s(i)]), the slots in list
/// order (the general [`laplacian`]'s arithmetic); w has its zero at n.
#[inline(always)]
fn slot_row<const D: usize>(
    c: f64,
    w: &[f64],
    slot: &[&[u32]; D],
    diag: &[f64],
    b: &[f64],
    i: usize,
    n: usize,
) -> f64 {
    let mut lw = diag[i] * w[i];
    for s in slot {
        // `min` keeps the index provably in the buffer (it is at most n already).
        lw -= w[(s[i] as usize).min(n)];
    }
    c * b[i] - lw
}

/// [`slot_row`] for every row into `acc`: a loop of its own over slices passed in, so that the
/// compiler knows the arrays apart (the gathers' addresses are unknown: without that it cannot
/// check for overlap at run time and keeps the loop scalar) and gathers into vectors.
#[inline(always)]
fn slot_laplacian<const D: usize>(
    c: f64,
    w: &[f64],
    slot: [&[u32]; D],
    diag: &[f64],
    b: &[f64],
    acc: &mut [f64],
) {
    let n = acc.len();
    let (w, diag, b) = (&w[..n + 1], &diag[..n], &b[..n]);
    let slot = slot.map(|s| &s[..n]);
    for (i, a) in acc.iter_mut().enumerate() {
        *a = slot_row(c, w, &slot, diag, b, i, n);
    }
}

simd_dispatch! {
    /// [`Displacement::add_to_soa`], the widest vector copy the CPU runs (see [`crate::simd`]).
    fn add_displacements(d: &Displacement, anchors: [&[f64]; 3], out: [&mut [f64]; 3]) => Displacement::add_to_soa_kernel
}

#[inline(always)]
fn add_axis(a: &[f64], d: &[f64], out: &mut [f64]) {
    for ((o, a), d) in out.iter_mut().zip(a).zip(d) {
        *o = a + d;
    }
}

/// acc = c·b − L_g w. `band` = (lower, upper) neighbour coefficients when every follower link joins
/// consecutive followers (ring, chain): a tridiagonal stencil; otherwise the neighbour lists.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn laplacian(
    c: f64,
    w: &[f64],
    acc: &mut [f64],
    diag: &[f64],
    b: &[f64],
    band: Option<&(Vec<f64>, Vec<f64>)>,
    offsets: &[usize],
    index: &[usize],
) {
    let n = w.len();
    match band {
        Some((lo, up)) if n >= 3 => {
            acc[0] = c * b[0] - (diag[0] * w[0] - up[0] * w[1]);
            acc[n - 1] = c * b[n - 1] - (diag[n - 1] * w[n - 1] - lo[n - 1] * w[n - 2]);
            let m = n - 2;
            let (wl, wc, wr) = (&w[..m], &w[1..m + 1], &w[2..m + 2]);
            let (dg, bb, lo, up) = (&diag[1..m + 1], &b[1..m + 1], &lo[1..m + 1], &up[1..m + 1]);
            let out = &mut acc[1..m + 1];
            for i in 0..m {
                out[i] = c * bb[i] - (dg[i] * wc[i] - lo[i] * wl[i] - up[i] * wr[i]);
            }
        }
        _ => {
            for i in 0..n {
                let mut lw = diag[i] * w[i];
                for &j in &index[offsets[i]..offsets[i + 1]] {
                    lw -= w[j];
                }
                acc[i] = c * b[i] - lw;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fused_rk4_equals_the_stage_by_stage_rk4() {
        // Same arithmetic in the same order: equal up to the sign of zero, so exactly equal values.
        let p = ImpedanceParams::default();
        // Small and large rings; a chain's end rows differ from a ring's (one leader link).
        let rings = [3, 10, 15, 16, 64, 1000].map(|n| Topology::ring(n).unwrap());
        // A chain: the leader linked to the first follower only.
        let chain = |n: usize| Topology::custom(n, &(0..n).map(|a| (a, a + 1)).collect::<Vec<_>>()).unwrap();
        let chains = [4, 15, 40].map(chain);
        for topo in rings.into_iter().chain(chains) {
            let mut fused = Displacement::sparse(&p, &topo, 0.025).unwrap();
            let mut plain = fused.clone();
            let Displacement::Sparse(s) = &mut plain else { panic!("sparse") };
            assert!(s.uniform.is_some());
            let n = topo.followers();
            // Up to 16 followers the fused step is the register kernel (on a CPU with AVX-512F;
            // the streaming kernel otherwise, which the tier-equality test also covers).
            assert_eq!(s.small.is_some(), n <= SMALL_LANES);
            (s.uniform, s.small) = (None, None);
            for k in 0..400 {
                let t = k as f64 * 0.025;
                fused.advance(Vec3::new(0.5 * t.sin(), 0.3 * (2.0 * t).cos(), 0.0));
                plain.advance(Vec3::new(0.5 * t.sin(), 0.3 * (2.0 * t).cos(), 0.0));
            }
            for i in 0..n {
                assert_eq!(fused.get(i), plain.get(i), "follower {i} of {n}");
            }
            assert!(fused.get(n - 1).norm() > 0.0);
        }
        // A tree has no uniform stencil.
        let tree = Displacement::sparse(&p, &Topology::tree(9).unwrap(), 0.025).unwrap();
        assert!(matches!(&tree, Displacement::Sparse(s) if s.uniform.is_none()));
    }

    /// Every follower linked to the next `reach` followers (wrapping round, through the leader for
    /// the first): degrees up to 2·reach, not banded.
    fn web(n: usize, reach: usize) -> Topology {
        let mut edges = vec![(0, 1)];
        for a in 1..=n {
            for r in 1..=reach {
                let b = (a - 1 + r) % n + 1;
                if a != b {
                    edges.push((a.min(b), a.max(b)));
                }
            }
        }
        edges.sort_unstable();
        edges.dedup();
        Topology::custom(n, &edges).unwrap()
    }

    #[test]
    fn slot_fused_rk4_equals_the_stage_by_stage_rk4_bit_for_bit() {
        // Trees (3 slots) below and above the one-loop size (above it, the heap's Laplacian, for
        // an even and an odd count), a web of degree 4 and webs of degree
        // 6 (run as 8 slots, two of them empty on every row) on both sides: the slots subtract the listed
        // neighbours in list order and +0 for the empty ones, the general Laplacian's arithmetic.
        // Up to 16 followers and 4 neighbours (the tree of 9, the web of 12) the fused step is the
        // register kernel on a CPU with AVX-512F, with the same arithmetic.
        let p = ImpedanceParams::default();
        for (topo, width) in [
            (Topology::tree(9).unwrap(), 3),
            (Topology::tree(100).unwrap(), 3),
            (Topology::tree(101).unwrap(), 3),
            (web(12, 2), 4),
            (web(20, 2), 4),
            (web(40, 3), SLOT_DEGREE_MAX),
            (web(80, 3), SLOT_DEGREE_MAX),
        ] {
            let mut fused = Displacement::sparse(&p, &topo, 0.025).unwrap();
            let mut plain = fused.clone();
            let Displacement::Sparse(s) = &mut plain else { panic!("sparse") };
            assert_eq!(s.slots.as_ref().map(|s| s.width), Some(width));
            // From 64 rows a tree's passes take the heap's Laplacian.
            assert_eq!(
                s.slots.as_ref().map(|s| s.heap),
                Some(topo.kind() == crate::topology::TopologyKind::Tree)
            );
            let n = topo.followers();
            assert_eq!(s.small.is_some(), n <= SMALL_LANES && width <= 4);
            (s.slots, s.small) = (None, None);
            for k in 0..400 {
                let t = k as f64 * 0.025;
                let v = Vec3::new(0.5 * t.sin(), 0.3 * (2.0 * t).cos(), 0.1 * t.cos());
                fused.advance(v);
                plain.advance(v);
            }
            for i in 0..n {
                let (a, b) = (fused.get(i), plain.get(i));
                for ax in 0..3 {
                    assert_eq!(a[ax].to_bits(), b[ax].to_bits(), "follower {i} of {n}, axis {ax}");
                }
            }
            assert!(fused.get(n - 1).norm() > 0.0);
        }
        // A hub of 9 follower neighbours keeps the neighbour lists.
        let hub: Vec<(usize, usize)> = (0..=10).filter(|&b| b != 1).map(|b| (b.min(1), b.max(1))).collect();
        let hub = Displacement::sparse(&p, &Topology::custom(10, &hub).unwrap(), 0.025).unwrap();
        assert!(matches!(&hub, Displacement::Sparse(s) if s.slots.is_none()));
    }
}
