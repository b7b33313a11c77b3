//! Many candidates at once (issue 19): the symmetric-star run ([`Simulator::symmetric`]) of a
//! batch of impedance parameter sets, one candidate per lane. Candidates go in chunks of
//! [`LANES`]; a chunk is the symmetric run's scalar code made `[f64; LANES]`-wide — the drone
//! ([`DroneLanes`]), the accumulators, the star displacement, the separation — all in one loop per
//! step whose per-lane bodies the compiler vectorises into one register per quantity (compiled for
//! SSE2, AVX2 and AVX-512F, `crate::simd`), structure of arrays across candidates.
//!
//! Same bits as one candidate at a time ([`Simulator::set_impedance`] + [`Simulator::run_metrics`]):
//! each lane does the one-drone run's arithmetic in its order, no loop reduces across lanes, and
//! each lane's accumulators are finished by the symmetric run's own code. A test compares every
//! metric bit for bit. Small coupled formations (rings, trees, any topology; up to 16 followers on
//! the sparse scheme, 48 on the modal), noisy stars and noisy formations run in lanes too, by the
//! general step ([`coupled`]); any other simulator runs the candidates one at a time. A robust
//! tuning's fleets at one candidate fly in lanes by `fleets`.

// Every loop over `0..W` indexes several parallel lane arrays: the per-lane arithmetic reads as
// the one-drone code it must match bit for bit, which zipped iterators would hide.
#![allow(clippy::needless_range_loop)]

use super::accum::LaneAcc;
use super::displacement::Displacement;
use super::metrics::{ErrorAcc, MetricsOptions, PathCursor, Polyline};
use super::star::offset_pairs_min2;
use super::{Controller, Simulator, SwarmError, SwarmMetrics};
use crate::Vec3;
use crate::cancel::CancelToken;
use crate::command_filter::PassThrough;
use crate::drone::{DroneLanes, GaussMarkov};
use crate::impedance::{Discretization, ImpedanceParams};
use crate::simd::simd_dispatch;
use crate::swarm::fidelity::LeaderNoise;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Candidates per chunk: one AVX-512 register of `f64`.
pub const LANES: usize = 8;
const W: usize = LANES;

/// One value per lane: the batch kernels' structure of arrays across candidates or fleets.
type Lanes = [f64; W];

/// What a batch's chunks read of the simulator, star or coupled: the leader, the offsets, the
/// metric options, the cancel token and the period.
struct Run<'a> {
    times: &'a [f64],
    leader_pos: &'a [Vec3],
    leader_vel: &'a [Vec3],
    leader_speed: &'a [f64],
    offsets: [&'a [f64]; 3],
    opts: MetricsOptions,
    cancel: Option<&'a CancelToken>,
    inv_dt: f64,
}

/// A run's noise generators as its single run starts them (after `reset_state`): the
/// measurement noise's (stream 0 of its seed) with its standard deviation, when the drones have
/// any; the disturbance's process with its generator; the leader's measurement error. The coupled
/// batch draws one for all its lanes, the fleet batch one per lane.
#[derive(Debug, Clone)]
struct RunNoise {
    measure: Option<(ChaCha8Rng, f64)>,
    disturbance: Option<(GaussMarkov, ChaCha8Rng)>,
    leader: Option<LeaderNoise>,
}

impl Simulator {
    /// This simulator's [`RunNoise`] (call it after `reset_state`).
    fn run_noise(&self) -> RunNoise {
        let std = self.config.drone.noise_std;
        RunNoise {
            measure: (std > 0.0).then(|| (ChaCha8Rng::seed_from_u64(self.config.seed), std)),
            disturbance: self.drones.disturbance().map(|(p, r)| (p.clone(), r.clone())),
            leader: self.leader_noise.clone(),
        }
    }

    /// The simulator's [`Run`] inputs.
    fn batch_run(&self) -> Run<'_> {
        let (off, n) = (&self.buf.offsets, self.n);
        Run {
            times: &self.times,
            leader_pos: &self.leader_pos,
            leader_vel: &self.leader_vel,
            leader_speed: &self.leader_speed,
            offsets: [&off[0][..n], &off[1][..n], &off[2][..n]],
            opts: self.config.metrics,
            cancel: self.cancel.as_ref(),
            inv_dt: 1.0 / self.config.dt,
        }
    }
}

/// What every star chunk reads: the run and the planned path.
struct Inputs<'a> {
    run: Run<'a>,
    paths: &'a [Polyline],
    /// Keep each lane's speed series (response delays).
    series: bool,
}

/// One chunk's lanes: their displacement and its discretisation, their drone, their running
/// metrics and where each failed.
struct Chunk {
    ad: [[f64; W]; 4],
    bd: [[f64; W]; 2],
    kv: [f64; W],
    dx: [[f64; W]; 3],
    dv: [[f64; W]; 3],
    drones: DroneLanes<W>,
    acc: LaneAcc<W>,
    best2: [f64; W],
    path: [ErrorAcc; W],
    cursors: [PathCursor; W],
    /// Lane l's speed at step k at `l * steps + k` (with `Inputs::series`).
    series: Vec<f64>,
    failed: [Option<f64>; W],
}

simd_dispatch! {
    /// A chunk's whole run, the widest vector copy the CPU runs (see [`crate::simd`]).
    fn run_chunk(inputs: &Inputs<'_>, chunk: &mut Chunk) -> Result<(), SwarmError> => run_chunk_kernel
}

/// The body of [`run_chunk`]: [`Simulator::execute_symmetric`]'s step, `W` lanes wide.
#[inline(always)]
fn run_chunk_kernel(inp: &Inputs<'_>, ch: &mut Chunk) -> Result<(), SwarmError> {
    let steps = inp.run.times.len();
    let opts = inp.run.opts;
    let inv_dt = inp.run.inv_dt;
    let [ox, oy, oz] = inp.run.offsets;
    let m = ox.len().min(oy.len()).min(oz.len());
    let mut last_dir: Option<Vec3> = None;
    for k in 0..steps {
        let t = inp.run.times[k];
        if CancelToken::stop_at(inp.run.cancel, k) {
            return Err(SwarmError::Cancelled { t });
        }
        let leader = inp.run.leader_pos[k];
        let a = [leader.x, leader.y, leader.z];
        let (q, v) = (ch.drones.p, ch.drones.v);
        let mut s = [[0.0; W]; 3];
        for ax in 0..3 {
            for l in 0..W {
                s[ax][l] = a[ax] + ch.dx[ax][l];
            }
        }
        let (sp, poison) = ch.acc.update(k, inv_dt, [&q, &v, &s], a);
        let lspeed = inp.run.leader_speed[k];
        if lspeed > opts.rest_speed {
            last_dir = Some(inp.run.leader_vel[k] / lspeed);
        }
        if lspeed <= opts.rest_speed
            && let Some(d) = last_dir
        {
            ch.acc.overshoot(d, &q, a);
        }
        if opts.path_error {
            for l in 0..W {
                let x = Vec3::new(q[0][l], q[1][l], q[2][l]);
                let near = inp.paths[0].nearest(&mut ch.cursors[l], t, opts.path_window, x);
                ch.path[l].add(x - near);
            }
        }
        if inp.series {
            for (l, sp) in sp.iter().enumerate() {
                ch.series[l * steps + k] = *sp;
            }
        }
        if poison.iter().any(|p| *p != 0.0) {
            for l in 0..W {
                if ch.failed[l].is_none() && ![s[0][l], s[1][l], s[2][l]].iter().all(|c| c.is_finite()) {
                    ch.failed[l] = Some(t);
                }
            }
        }
        if opts.separation {
            // The symmetric run's nearest follower to the leader per lane: a minimum, so the
            // offsets may go outermost (the order of a minimum of non-NaN squares is immaterial).
            let rel: [[f64; W]; 3] = std::array::from_fn(|ax| std::array::from_fn(|l| q[ax][l] - a[ax]));
            let mut near2 = [f64::INFINITY; W];
            for i in 0..m {
                for l in 0..W {
                    let (dx, dy, dz) = (rel[0][l] + ox[i], rel[1][l] + oy[i], rel[2][l] + oz[i]);
                    let d2 = dx * dx + dy * dy + dz * dz;
                    near2[l] = if d2 < near2[l] { d2 } else { near2[l] };
                }
            }
            for l in 0..W {
                ch.best2[l] = if near2[l] < ch.best2[l] { near2[l] } else { ch.best2[l] };
            }
        }
        ch.drones.step(&s);
        // `star_step`.
        let lv = inp.run.leader_vel[k];
        let [a00, a01, a10, a11] = &ch.ad;
        let [b0, b1] = &ch.bd;
        for (ax, lvx) in [lv.x, lv.y, lv.z].into_iter().enumerate() {
            for l in 0..W {
                let f = ch.kv[l] * lvx;
                let (x0, v0) = (ch.dx[ax][l], ch.dv[ax][l]);
                ch.dx[ax][l] = a00[l] * x0 + a01[l] * v0 + b0[l] * f;
                ch.dv[ax][l] = a10[l] * x0 + a11[l] * v0 + b1[l] * f;
            }
        }
    }
    Ok(())
}

impl Simulator {
    /// The metrics of every candidate in `params` (each run as [`Simulator::set_impedance`] then
    /// [`Simulator::run_metrics`] with a pass-through filter would, bit for bit), a candidate's
    /// own failure (invalid parameters, a non-finite setpoint) in its slot. A symmetric star runs
    /// them at once in lanes, and so does a small coupled formation (or a star that is not the
    /// symmetric one) with SPEC drones, noisy or not, and the objective's metrics
    /// (`batch/coupled.rs`): each chunk of candidates that pays (`batch/pays.rs`; a lone candidate
    /// never does), the others one at a time; any other simulator one at a time. The
    /// simulator is left with its own parameters. Err for the whole batch: not an impedance
    /// simulator, or cancelled.
    pub fn run_metrics_batch(
        &mut self,
        params: &[ImpedanceParams],
    ) -> Result<Vec<Result<SwarmMetrics, SwarmError>>, SwarmError> {
        self.batch_with(params, LaneUse::WhenPaying)
    }

    /// [`Simulator::run_metrics_batch`], a chunk flying in lanes as `lane_use` says.
    fn batch_with(
        &mut self,
        params: &[ImpedanceParams],
        lane_use: LaneUse,
    ) -> Result<Vec<Result<SwarmMetrics, SwarmError>>, SwarmError> {
        let Controller::Impedance { params: own, .. } = self.config.controller.clone() else {
            return Err(SwarmError::NotImpedance);
        };
        if !self.symmetric(true) {
            let runs = if self.coupled_lanes() {
                self.coupled_batch(params, lane_use)
            } else {
                params.iter().map(|p| self.one_candidate(p)).collect()
            };
            self.set_impedance(&own)?;
            return runs;
        }
        // Each candidate's discretisation, built and checked as `set_impedance` does.
        let dt = self.config.dt;
        let mut lanes: Vec<(ImpedanceParams, Discretization)> = Vec::new();
        let mut out: Vec<Option<Result<SwarmMetrics, SwarmError>>> = Vec::with_capacity(params.len());
        for p in params {
            match Displacement::star(p, dt) {
                Ok(Displacement::Star { dis, .. }) => {
                    lanes.push((*p, dis));
                    out.push(None);
                }
                Ok(_) => return Err(SwarmError::NotImpedance),
                Err(e) => out.push(Some(Err(e.into()))),
            }
        }
        let results = self.star_lanes(&lanes, lane_use);
        // A chunk that did not pay ran its candidates through `set_impedance`.
        self.set_impedance(&own)?;
        let mut results = results?.into_iter();
        Ok(out
            .into_iter()
            .map(|o| o.unwrap_or_else(|| results.next().unwrap_or(Err(SwarmError::NotImpedance))))
            .collect())
    }

    /// One candidate as [`Simulator::set_impedance`] then [`Simulator::run_metrics`] with a
    /// pass-through filter (which leaves the simulator with its parameters): Err for the batch
    /// only when cancelled, the candidate's own failure inside.
    fn one_candidate(&mut self, p: &ImpedanceParams) -> Result<Result<SwarmMetrics, SwarmError>, SwarmError> {
        match self.set_impedance(p).and_then(|()| self.run_metrics(&mut PassThrough)) {
            Err(e @ SwarmError::Cancelled { .. }) => Err(e),
            run => Ok(run),
        }
    }

    /// The lanes' runs (the caller checked [`Simulator::symmetric`]), chunk by chunk, a chunk that
    /// does not pay ([`LaneUse`]) one candidate at a time.
    fn star_lanes(
        &mut self,
        lanes: &[(ImpedanceParams, Discretization)],
        lane_use: LaneUse,
    ) -> Result<Vec<Result<SwarmMetrics, SwarmError>>, SwarmError> {
        let mut out = Vec::with_capacity(lanes.len());
        for chunk in lanes.chunks(W) {
            if lane_use.fly(self, ChunkKind::Candidates, chunk.len()) {
                out.extend(self.star_chunk(chunk)?);
            } else {
                for (p, _) in chunk {
                    out.push(self.one_candidate(p)?);
                }
            }
        }
        Ok(out)
    }

    /// Up to `W` candidates at once (the spare lanes fly the first candidate again).
    fn star_chunk(
        &mut self,
        lanes: &[(ImpedanceParams, Discretization)],
    ) -> Result<Vec<Result<SwarmMetrics, SwarmError>>, SwarmError> {
        let Some(first) = lanes.first() else { return Ok(Vec::new()) };
        let n = self.n;
        let steps = self.steps();
        let opts = self.config.metrics;
        self.reset_state(true)?;
        let lane = |l: usize| lanes.get(l).unwrap_or(first);
        let per = |f: &dyn Fn(&Discretization) -> f64| -> [f64; W] { std::array::from_fn(|l| f(&lane(l).1)) };
        let series = opts.per_drone_delay || opts.response_delay;
        // Followers keep their offsets between each other: one minimum for every lane.
        let best2 = if opts.separation { offset_pairs_min2(&self.buf.offsets, n) } else { f64::INFINITY };
        let mut ch = Chunk {
            ad: [
                per(&|d| d.ad[(0, 0)]),
                per(&|d| d.ad[(0, 1)]),
                per(&|d| d.ad[(1, 0)]),
                per(&|d| d.ad[(1, 1)]),
            ],
            bd: [per(&|d| d.bd[0]), per(&|d| d.bd[1])],
            kv: std::array::from_fn(|l| lane(l).0.kv),
            dx: [[0.0; W]; 3],
            dv: [[0.0; W]; 3],
            drones: DroneLanes::new(&self.single.take(0)),
            acc: LaneAcc::new(),
            best2: [best2; W],
            path: [ErrorAcc::default(); W],
            cursors: [PathCursor::default(); W],
            series: vec![0.0; if series { W * steps } else { 0 }],
            failed: [None; W],
        };
        let inputs = Inputs { run: self.batch_run(), paths: &self.paths, series };
        pays::note_flown();
        run_chunk(&inputs, &mut ch)?;
        // Each lane finished by the symmetric run's own code.
        let mut out = Vec::with_capacity(lanes.len());
        for l in 0..lanes.len() {
            if let Some(t) = ch.failed[l] {
                out.push(Err(SwarmError::NonFiniteSetpoint { t, follower: 0 }));
                continue;
            }
            // Every accumulator `finish_metrics` reads is overwritten here (the run's reset at
            // the start of the chunk cleared the rest).
            let buf = &mut self.buf;
            buf.acc.store_lane(&ch.acc, l, 0);
            if opts.path_error {
                buf.acc.path.store(0, &ch.path[l]);
            }
            if series {
                let s = &ch.series[l * steps..(l + 1) * steps];
                buf.mean_speed_series[..steps].copy_from_slice(s);
                if opts.per_drone_delay {
                    buf.speed_series[..steps].copy_from_slice(s);
                }
            }
            buf.separation.best = ch.best2[l].sqrt();
            out.push(Ok(self.finish_metrics(true)));
        }
        Ok(out)
    }
}

/// `best2` lowered, lane by lane, to the smallest squared distance between two followers (at
/// `pos` of each of `agents`) or a follower and the leader: ((dx² + dy²) + dz²), as the single
/// run's separation computes it.
#[inline(always)]
fn min_pair_distance2<T>(
    agents: &[T],
    pos: impl Fn(&T) -> &[[f64; W]; 3],
    leader: Vec3,
    mut best2: [f64; W],
) -> [f64; W] {
    let lead = [[leader.x; W], [leader.y; W], [leader.z; W]];
    for (i, a) in agents.iter().enumerate() {
        for q in agents[i + 1..].iter().map(&pos).chain([&lead]) {
            let p = pos(a);
            for l in 0..W {
                let (dx, dy, dz) = (p[0][l] - q[0][l], p[1][l] - q[1][l], p[2][l] - q[2][l]);
                let d2 = dx * dx + dy * dy + dz * dz;
                best2[l] = if d2 < best2[l] { d2 } else { best2[l] };
            }
        }
    }
    best2
}

mod coupled;
mod fleets;
mod lane_displacement;
mod pays;

use pays::{ChunkKind, LaneUse};

#[cfg(test)]
#[path = "batch_tests.rs"]
mod tests;
