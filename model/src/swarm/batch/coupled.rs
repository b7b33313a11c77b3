//! Many candidates at once for small coupled formations (rings, chains, trees, any topology of up
//! to [`SPARSE_MAX_FOLLOWERS`] followers on the sparse scheme, [`MODAL_MAX_FOLLOWERS`] on the modal
//! one): the general step of [`Simulator::run_metrics`] with one
//! candidate per lane, so that every per-follower quantity is a `[f64; W]` across candidates.
//!
//! A single run of ten followers is bound by fixed costs per step (its arrays are one or two
//! registers with lanes to spare, and each small kernel waits on the one before); here follower
//! i's state, setpoint and metrics for eight candidates are one register, a neighbour is another
//! follower's register (no permutes), and the step's passes are long enough to overlap.
//!
//! Same bits as one candidate at a time: each lane does the single run's arithmetic in its order
//! — the anchors and setpoints, the accumulators ([`LaneAcc`], the fleet's passes per lane), the
//! drones ([`DroneLanes`], the fleet's sub-step per lane), the modal step (the same sum, from −0
//! as `Iterator::sum` starts) or the sparse RK4 (each row's neighbours in the order of every
//! single-run kernel; both in [`LaneDisplacement`]), the separation over all pairs (squares as the
//! neighbour list computes them; a minimum does not depend on its order). Axes the leader has not
//! moved along are skipped, as the single run skips them. Every candidate's coefficients come
//! from its own [`Simulator::set_impedance`]-built displacement, so they are the single run's to
//! the bit. A test compares every metric, every failure and every vector tier.
//!
//! Noise is common to the candidates: a run's measurement noise, disturbance and leader error are
//! drawn from its seed whatever its parameters (common random numbers), so every lane's draws are
//! the same numbers, drawn once per step for the chunk in the single run's order and added to every
//! lane (the measured positions, the displaced positions, the measured leader and its velocity,
//! which then drive every lane's links alike). A star that is not the symmetric one (noise, the
//! heading frame) runs here too.
//!
//! Applies with SPEC drones and the objective's metric set (no path errors or response delays,
//! which need per-candidate series); other simulators run the candidates one at a time.

use super::lane_displacement::LaneDisplacement;
use super::pays::{ChunkKind, LaneUse};
use super::{Lanes, Run, RunNoise, W, min_pair_distance2};
use crate::Vec3;
use crate::cancel::CancelToken;
use crate::drone::DroneLanes;
use crate::impedance::ImpedanceParams;
use crate::simd::simd_dispatch;
use crate::swarm::accum::LaneAcc;
use crate::swarm::displacement::Displacement;
use crate::swarm::fidelity::LeaderNoise;
use crate::swarm::{Control, Simulator, SwarmError, SwarmMetrics, build_displacement};

/// Largest formation on the sparse scheme run in lanes: beyond, a single run's arrays fill the
/// vectors themselves (measured, ring, candidates per second in lanes against one at a time: 16
/// followers 1.10×, 24 1.03×, 32 0.90×, 48 0.74×).
pub(super) const SPARSE_MAX_FOLLOWERS: usize = 16;

/// Largest formation on the modal scheme run in lanes: the automatic scheme's modal range, over
/// which the lanes stay about twice as fast (16 followers 2.0×, 24 1.9×, 32 2.1×, 48 2.1×), the
/// dense U·z being a full vector per follower and mode.
pub(super) const MODAL_MAX_FOLLOWERS: usize = crate::swarm::MODAL_LIMIT;

/// One chunk's lanes.
struct Chunk {
    displacement: LaneDisplacement,
    /// The run's noise, common to every lane (see the module documentation).
    noise: RunNoise,
    drones: Vec<DroneLanes<W>>,
    acc: Vec<LaneAcc<W>>,
    best2: Lanes,
    /// The time and follower of a lane's first non-finite setpoint.
    failed: [Option<(f64, usize)>; W],
}

/// What every chunk reads: the run and the heading (heading frame).
struct Inputs<'a> {
    run: Run<'a>,
    heading: &'a [(f64, f64)],
}

impl Simulator {
    /// Whether [`Simulator::run_metrics_batch`] may run this simulator's candidates in lanes here.
    pub(super) fn coupled_lanes(&self) -> bool {
        let opts = self.config.metrics;
        let fits = match &self.control {
            Control::Impedance(c) => match c.displacement {
                Displacement::Modal { .. } => self.n <= MODAL_MAX_FOLLOWERS,
                Displacement::Sparse(_) => self.n <= SPARSE_MAX_FOLLOWERS,
                // Not the symmetric star (`run_metrics_batch` takes that first): each lane its state.
                Displacement::Star { .. } => self.n <= MODAL_MAX_FOLLOWERS,
            },
            Control::Apf(_) => false,
        };
        fits && matches!(self.config.fidelity.followers, crate::swarm::FollowerModel::Spec)
            && !(opts.path_error || opts.response_delay || opts.per_drone_delay)
    }

    /// The candidates' runs in chunks of [`W`] (the caller checked [`Simulator::coupled_lanes`]),
    /// a chunk that does not pay ([`LaneUse`]) one candidate at a time; a candidate whose
    /// parameters are invalid gets its error.
    pub(super) fn coupled_batch(
        &mut self,
        params: &[ImpedanceParams],
        lane_use: LaneUse,
    ) -> Result<Vec<Result<SwarmMetrics, SwarmError>>, SwarmError> {
        let Control::Impedance(c) = &mut self.control else { return Err(SwarmError::NotImpedance) };
        let (dt, scheme) = (self.config.dt, self.config.scheme);
        let mut built = Vec::with_capacity(params.len());
        for p in params {
            let d = build_displacement(p, &c.topology, scheme, dt, c.spectral.clone());
            built.push(d.map(|(d, _)| (*p, d)));
        }
        let good: Vec<&(ImpedanceParams, Displacement)> =
            built.iter().filter_map(|d| d.as_ref().ok()).collect();
        let mut runs = Vec::with_capacity(good.len());
        for chunk in good.chunks(W) {
            if !lane_use.fly(self, ChunkKind::Candidates, chunk.len()) {
                for (p, _) in chunk {
                    runs.push(self.one_candidate(p)?);
                }
                continue;
            }
            let displacements: Vec<&Displacement> = chunk.iter().map(|(_, d)| d).collect();
            match self.coupled_chunk(&displacements)? {
                Some(chunk_runs) => runs.extend(chunk_runs),
                // Not reached (one topology gives every candidate the same kind of displacement,
                // and SPEC fidelity a SPEC fleet), but should it happen, each candidate runs alone.
                None => {
                    for (p, _) in chunk {
                        runs.push(self.one_candidate(p)?);
                    }
                }
            }
        }
        let mut runs = runs.into_iter();
        Ok(built
            .into_iter()
            .map(|d| d.and_then(|_| runs.next().unwrap_or(Err(SwarmError::NotImpedance))))
            .collect())
    }

    /// Up to [`W`] candidates' displacements at once (spare lanes fly the first again); `None`
    /// when their kinds differ or the followers are not a SPEC fleet.
    #[allow(clippy::type_complexity)]
    fn coupled_chunk(
        &mut self,
        lanes: &[&Displacement],
    ) -> Result<Option<Vec<Result<SwarmMetrics, SwarmError>>>, SwarmError> {
        if lanes.is_empty() {
            return Ok(Some(Vec::new()));
        }
        let n = self.n;
        let Some(displacement) = LaneDisplacement::new(n, lanes) else { return Ok(None) };
        self.reset_state(false)?;
        let Some(fleet) = self.drones.spec_fleet() else { return Ok(None) };
        let noise = self.run_noise();
        let mut ch = Chunk {
            displacement,
            noise,
            drones: (0..n).map(|i| DroneLanes::new(&fleet.take(i))).collect(),
            acc: vec![LaneAcc::new(); n],
            best2: [f64::INFINITY; W],
            failed: [None; W],
        };
        let inputs = Inputs { run: self.batch_run(), heading: &self.heading };
        super::pays::note_flown();
        run_coupled(&inputs, &mut ch)?;
        // Each lane finished by the single run's own code.
        let mut out = Vec::with_capacity(lanes.len());
        for l in 0..lanes.len() {
            if let Some((t, follower)) = ch.failed[l] {
                out.push(Err(SwarmError::NonFiniteSetpoint { t, follower }));
                continue;
            }
            // Every accumulator `finish_metrics` reads is overwritten here (the reset at the start
            // of the chunk cleared the rest).
            for (i, acc) in ch.acc.iter().enumerate() {
                self.buf.acc.store_lane(acc, l, i);
            }
            self.buf.separation.best = ch.best2[l].sqrt();
            out.push(Ok(self.finish_metrics(false)));
        }
        Ok(Some(out))
    }
}

simd_dispatch! {
    /// A chunk's whole run without noise, the widest vector copy the CPU runs (see [`crate::simd`]).
    fn run_coupled_quiet(inputs: &Inputs<'_>, chunk: &mut Chunk) -> Result<(), SwarmError> => run_coupled_kernel::<false>
}

simd_dispatch! {
    /// A chunk's whole run with noise, the widest vector copy the CPU runs.
    fn run_coupled_noisy(inputs: &Inputs<'_>, chunk: &mut Chunk) -> Result<(), SwarmError> => run_coupled_kernel::<true>
}

/// A chunk's whole run: the noise-free copy has none of the noise's tests in its step (with them,
/// a ring of 10 took 6.8 % longer, best of 6).
fn run_coupled(inputs: &Inputs<'_>, chunk: &mut Chunk) -> Result<(), SwarmError> {
    let n = &chunk.noise;
    if n.measure.is_some() || n.disturbance.is_some() || n.leader.is_some() {
        run_coupled_noisy(inputs, chunk)
    } else {
        run_coupled_quiet(inputs, chunk)
    }
}

/// The body of [`run_coupled`]: [`Simulator::run_metrics`]' step, `W` lanes wide.
#[inline(always)]
fn run_coupled_kernel<const NOISY: bool>(inp: &Inputs<'_>, ch: &mut Chunk) -> Result<(), SwarmError> {
    let [ox, oy, oz] = inp.run.offsets;
    let n = ch.acc.len().min(ch.drones.len()).min(ox.len()).min(oy.len()).min(oz.len());
    let mut last_dir: Option<Vec3> = None;
    let mut active = [false; 3];
    let opts = inp.run.opts;
    let mut anchors = vec![[0.0; 3]; n];
    let mut setpoints = vec![[[0.0; W]; 3]; n];
    // With noise: the positions as measured (displaced, then measured), and with a noisy leader
    // the setpoints re-anchored on the true leader, which the metrics take (as the single run).
    let noisy = NOISY && (ch.noise.measure.is_some() || ch.noise.disturbance.is_some());
    let mut measured = vec![[[0.0; W]; 3]; if noisy { n } else { 0 }];
    let mut nominal = vec![[[0.0; W]; 3]; if ch.noise.leader.is_some() { n } else { 0 }];
    for (k, &t) in inp.run.times.iter().enumerate() {
        if CancelToken::stop_at(inp.run.cancel, k) {
            return Err(SwarmError::Cancelled { t });
        }
        let leader = inp.run.leader_pos[k];
        // `run::anchors_into`'s arithmetic, follower by follower: calling that pass here (a
        // dispatched call per step, then a gather of each follower's three axes) cost the batch
        // 7–11 % (criterion `batch_ring10`, measured).
        for (i, a) in anchors.iter_mut().enumerate() {
            *a = match inp.heading.get(k) {
                None => [leader.x + ox[i], leader.y + oy[i], leader.z + oz[i]],
                Some(&(c, sn)) => [
                    leader.x + (c * ox[i] - sn * oy[i]),
                    leader.y + (sn * ox[i] + c * oy[i]),
                    leader.z + oz[i],
                ],
            };
        }
        if noisy {
            let RunNoise { measure, disturbance, .. } = &mut ch.noise;
            for (i, m) in measured.iter_mut().enumerate() {
                *m = ch.drones[i].p;
                if let Some((process, _)) = disturbance {
                    let d = process.value(i);
                    for ax in 0..3 {
                        for l in 0..W {
                            m[ax][l] += d[ax];
                        }
                    }
                }
                // One draw per follower and axis, x, y, z, added to every lane.
                if let Some((rng, std)) = measure {
                    for row in m.iter_mut() {
                        let z: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut *rng);
                        let e = *std * z;
                        for x in row.iter_mut() {
                            *x += e;
                        }
                    }
                }
            }
        }
        let error = if NOISY { ch.noise.leader.as_ref().map(LeaderNoise::error) } else { None };
        for (i, s) in setpoints.iter_mut().enumerate() {
            for ax in 0..3 {
                let d = ch.displacement.get(ax, i);
                for l in 0..W {
                    s[ax][l] = anchors[i][ax] + d[l];
                }
                if let Some(e) = error {
                    for l in 0..W {
                        s[ax][l] += e[ax];
                        nominal[i][ax][l] = s[ax][l] - e[ax];
                    }
                }
            }
        }
        let st = if error.is_some() { &nominal } else { &setpoints };
        let lspeed = inp.run.leader_speed[k];
        if lspeed > opts.rest_speed {
            last_dir = Some(inp.run.leader_vel[k] / lspeed);
        }
        let mut poisoned = false;
        for i in 0..n {
            let (p, v) = (if noisy { &measured[i] } else { &ch.drones[i].p }, &ch.drones[i].v);
            let a = anchors[i];
            let (_, poison) = ch.acc[i].update(k, inp.run.inv_dt, [p, v, &st[i]], a);
            poisoned |= poison.iter().any(|p| *p != 0.0);
            if lspeed <= opts.rest_speed
                && let Some(d) = last_dir
            {
                ch.acc[i].overshoot(d, p, a);
            }
        }
        if poisoned {
            for l in 0..W {
                if ch.failed[l].is_none()
                    && let Some(i) =
                        st.iter().position(|s| ![s[0][l], s[1][l], s[2][l]].iter().all(|c| c.is_finite()))
                {
                    ch.failed[l] = Some((t, i));
                }
            }
        }
        if opts.separation {
            ch.best2 = if noisy {
                min_pair_distance2(&measured, |m| m, leader, ch.best2)
            } else {
                min_pair_distance2(&ch.drones, |d| &d.p, leader, ch.best2)
            };
        }
        for (drone, s) in ch.drones.iter_mut().zip(&setpoints) {
            drone.step(s);
        }
        if NOISY && let Some((process, rng)) = &mut ch.noise.disturbance {
            process.step(rng);
        }
        // The single run's links take the measured leader's velocity: the true one plus the
        // finite-difference error (zero without leader noise).
        let lv = match &ch.noise.leader {
            Some(l) if NOISY => inp.run.leader_vel[k] + l.velocity_error(),
            _ => inp.run.leader_vel[k],
        };
        for (ax, a) in active.iter_mut().enumerate() {
            *a |= lv[ax] != 0.0;
        }
        ch.displacement.advance(&[[lv.x; W], [lv.y; W], [lv.z; W]], active);
        if NOISY && let Some(l) = &mut ch.noise.leader {
            l.advance();
        }
    }
    Ok(())
}
