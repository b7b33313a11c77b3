//! Many fleets at once for one candidate: the sampled fleets of a robust tuning (each follower a
//! member of an ensemble of calibrated cascaded drones, each fleet with its own noise seed) fly
//! the same leader, offsets and links, so they run together, one fleet per lane — item 1's
//! "ensemble members of the robust tuning" in SIMD lanes.
//!
//! What the fleets share is computed once per step: the anchors and, without leader noise, the
//! links' displacement and the setpoints, which then depend on the leader alone (the first
//! fleet's displacement, advanced once). With leader noise each fleet measures its own leader,
//! whose velocity error drives its links: the displacement runs per lane
//! ([`LaneDisplacement`], the coupled batch's), the setpoints carry each lane's error. What
//! differs always runs per lane: the drones ([`CascadeLanes`], each lane its fleet's models),
//! the disturbance, the measurement and leader noise (each lane its fleet's generators, drawn in
//! the single run's order), the accumulators ([`LaneAcc`]) and the separation over all pairs.
//!
//! Same bits as each fleet alone ([`Simulator::run_metrics`] with a pass-through filter): each
//! lane does its fleet's arithmetic in its order, and each fleet's accumulators are finished by
//! its own simulator. A test compares every metric and every failure.
//!
//! Applies to impedance fleets of cascaded followers, with the objective's
//! metric set (no path errors or response delays), up to [`FLEET_MAX_FOLLOWERS`] followers (the
//! separation checks all pairs per lane), flying the same flight ([`Simulator::same_flight`]);
//! any other set of simulators runs one at a time.

use super::lane_displacement::LaneDisplacement;
use super::pays::{ChunkKind, LaneUse};
use super::{Lanes, Run, RunNoise, W, min_pair_distance2};
use crate::Vec3;
use crate::cancel::CancelToken;
use crate::command_filter::PassThrough;
use crate::drone::{CascadeFleet, CascadeLanes};
use crate::swarm::displacement::Displacement;
use crate::swarm::fidelity::LeaderNoise;
use crate::swarm::run::anchors_into;
use crate::swarm::{Control, FollowerModel, SwarmConfig};
use crate::swarm::{Simulator, SwarmError, SwarmMetrics, accum::LaneAcc};

/// Largest formation whose fleets run in lanes: the lanes' separation checks every pair.
pub(super) const FLEET_MAX_FOLLOWERS: usize = crate::swarm::MODAL_LIMIT;

/// The chunk's links.
enum Links {
    /// Without leader noise: the first fleet's displacement, every lane's.
    Shared(Box<Displacement>),
    /// With leader noise: each lane's displacement, its measured leader and the axes its links
    /// have seen input on.
    PerLane { displacement: LaneDisplacement, leaders: Vec<LeaderNoise>, active: [[bool; W]; 3] },
}

/// One chunk's fleets.
struct Chunk {
    links: Links,
    drones: Vec<CascadeLanes<W>>,
    /// Each lane's noise (its leader's in `links`).
    noise: Vec<RunNoise>,
    acc: Vec<LaneAcc<W>>,
    best2: Lanes,
    /// The time and follower of each lane's first non-finite setpoint.
    failed: [Option<(f64, usize)>; W],
    /// Lanes whose links started on different axes (each skips an axis until it has input, as
    /// its single run does; with leader noise a lane could in principle start an axis alone):
    /// the chunk's fleets then run one at a time.
    diverged: bool,
}

/// What the chunk reads: the run and the heading (heading frame).
struct Inputs<'a> {
    run: Run<'a>,
    heading: &'a [(f64, f64)],
}

impl Simulator {
    /// Every simulator's metrics with its own parameters and a pass-through filter, in order, as
    /// [`Simulator::run_metrics`] gives them, bit for bit. Fleets of one flight (a robust
    /// tuning's sampled fleets at one candidate) run [`super::LANES`] at a time in lanes (see
    /// `batch/fleets.rs`), each chunk that pays (`batch/pays.rs`; the others one fleet at a time);
    /// any other simulators one at a time.
    pub fn run_metrics_fleets(sims: &mut [Simulator]) -> Vec<Result<SwarmMetrics, SwarmError>> {
        Self::fleets_batch(sims, LaneUse::WhenPaying)
    }

    /// [`Simulator::run_metrics_fleets`], a chunk that does not pay ([`LaneUse`]) one fleet at a
    /// time.
    pub(super) fn fleets_batch(
        sims: &mut [Simulator],
        lane_use: LaneUse,
    ) -> Vec<Result<SwarmMetrics, SwarmError>> {
        if !Self::fleets_in_lanes(sims) {
            return sims.iter_mut().map(|s| s.run_metrics(&mut PassThrough)).collect();
        }
        let mut out = Vec::with_capacity(sims.len());
        for chunk in sims.chunks_mut(W) {
            // Fleets of one flight: the first one's cost stands for the chunk's.
            if lane_use.fly(&chunk[0], ChunkKind::Fleets, chunk.len()) {
                out.extend(fleet_chunk(chunk));
            } else {
                out.extend(chunk.iter_mut().map(|s| s.run_metrics(&mut PassThrough)));
            }
        }
        out
    }

    /// Whether [`Simulator::run_metrics_fleets`] flies `sims` in lanes: several fleets of one
    /// flight, each one that a lane can fly.
    pub fn fleets_in_lanes(sims: &[Simulator]) -> bool {
        sims.len() > 1 && sims.iter().all(|s| s.fleet_lanes() && s.same_flight(&sims[0]))
    }

    /// Whether this simulator's run may fly in a fleet's lane.
    fn fleet_lanes(&self) -> bool {
        let opts = self.config.metrics;
        matches!(self.control, Control::Impedance(_))
            && matches!(self.config.fidelity.followers, FollowerModel::Cascade { .. })
            && self.n <= FLEET_MAX_FOLLOWERS
            && !(opts.path_error || opts.response_delay || opts.per_drone_delay)
    }

    /// Whether `other` flies what this simulator flies but for its followers' models, their
    /// disturbance and the seed: the same leader, offsets, links, period and metrics.
    fn same_flight(&self, other: &Simulator) -> bool {
        // Every field named, so that a new one has to be placed on one side or the other.
        let SwarmConfig {
            leader,
            offsets,
            frame,
            controller,
            drone,
            fidelity: _,
            dt,
            seed: _,
            scheme,
            metrics,
        } = &self.config;
        let o = &other.config;
        *leader == o.leader
            && *offsets == o.offsets
            && *frame == o.frame
            && *controller == o.controller
            && *drone == o.drone
            && *dt == o.dt
            && *scheme == o.scheme
            && *metrics == o.metrics
    }
}

/// Up to [`W`] fleets of one flight at once (spare lanes fly the first again).
fn fleet_chunk(sims: &mut [Simulator]) -> Vec<Result<SwarmMetrics, SwarmError>> {
    let mut reset = sims.iter_mut().map(|s| s.reset_state(false));
    if let Some(e) = reset.find_map(Result::err) {
        return sims.iter().map(|_| Err(e.clone())).collect();
    }
    let Some(mut ch) = new_chunk(sims) else {
        // Fleets that mix a noisy leader estimate with an exact one (or links of different
        // kinds, which one flight rules out): each fleet runs alone.
        return sims.iter_mut().map(|s| s.run_metrics(&mut PassThrough)).collect();
    };
    let first = &sims[0];
    let inputs = Inputs { run: first.batch_run(), heading: &first.heading };
    super::pays::note_flown();
    let run = run_fleets(&inputs, &mut ch);
    if run.is_ok() && ch.diverged {
        return sims.iter_mut().map(|s| s.run_metrics(&mut PassThrough)).collect();
    }
    sims.iter_mut()
        .enumerate()
        .map(|(l, sim)| {
            if let Err(e) = &run {
                return Err(e.clone());
            }
            if let Some((t, follower)) = ch.failed[l] {
                return Err(SwarmError::NonFiniteSetpoint { t, follower });
            }
            // Every accumulator `finish_metrics` reads is overwritten here (the reset cleared
            // the rest).
            for (i, acc) in ch.acc.iter().enumerate() {
                sim.buf.acc.store_lane(acc, l, i);
            }
            sim.buf.separation.best = ch.best2[l].sqrt();
            Ok(sim.finish_metrics(false))
        })
        .collect()
}

/// The lanes of `sims` (each just reset): `None` unless every one flies cascaded followers and
/// all or none measure the leader with noise.
fn new_chunk(sims: &[Simulator]) -> Option<Chunk> {
    let fleets: Vec<&CascadeFleet> = sims.iter().map(|s| s.drones.cascade_fleet()).collect::<Option<_>>()?;
    let n = sims[0].n;
    let drones = (0..n).map(|i| CascadeLanes::new(&fleets, i)).collect::<Result<Vec<_>, _>>().ok()?;
    let mut noise: Vec<RunNoise> = sims.iter().map(Simulator::run_noise).collect();
    noise.resize(W, noise[0].clone());
    let mut displacements = Vec::with_capacity(sims.len());
    for s in sims {
        let Control::Impedance(c) = &s.control else { return None };
        displacements.push(&c.displacement);
    }
    let links = match noise.iter_mut().map(|n| n.leader.take()).collect::<Option<Vec<_>>>() {
        Some(leaders) => Links::PerLane {
            displacement: LaneDisplacement::new(n, &displacements)?,
            leaders,
            active: [[false; W]; 3],
        },
        None if sims.iter().all(|s| s.leader_noise.is_none()) => {
            Links::Shared(Box::new(displacements[0].clone()))
        }
        None => return None,
    };
    Some(Chunk {
        links,
        drones,
        noise,
        acc: vec![LaneAcc::new(); n],
        best2: [f64::INFINITY; W],
        failed: [None; W],
        diverged: false,
    })
}

crate::simd::simd_dispatch! {
    /// A chunk's whole run, the widest vector copy the CPU runs (see [`crate::simd`]).
    fn run_fleets(inputs: &Inputs<'_>, chunk: &mut Chunk) -> Result<(), SwarmError> => run_fleets_kernel
}

/// The body of [`run_fleets`]: [`Simulator::run_metrics`]' step with the common part once and
/// the rest `W` lanes wide.
#[inline(always)]
fn run_fleets_kernel(inp: &Inputs<'_>, ch: &mut Chunk) -> Result<(), SwarmError> {
    let [ox, oy, oz] = inp.run.offsets;
    let n = ch.acc.len().min(ch.drones.len()).min(ox.len()).min(oy.len()).min(oz.len());
    let opts = inp.run.opts;
    let mut last_dir: Option<Vec3> = None;
    let [mut ax, mut ay, mut az] = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let [mut sx, mut sy, mut sz] = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut meas = vec![[[0.0; W]; 3]; n];
    let (mut flown, mut nominal) = (vec![[[0.0; W]; 3]; n], vec![[[0.0; W]; 3]; n]);
    for (k, &t) in inp.run.times.iter().enumerate() {
        if CancelToken::stop_at(inp.run.cancel, k) {
            return Err(SwarmError::Cancelled { t });
        }
        let leader = inp.run.leader_pos[k];
        anchors_into(leader, inp.heading.get(k).copied(), ox, oy, oz, &mut ax, &mut ay, &mut az);
        // The positions shown (dynamics + disturbance), then measured (+ white noise, drawn
        // follower by follower, x, y, z), lane by lane.
        for (i, m) in meas.iter_mut().enumerate() {
            for (a, row) in m.iter_mut().enumerate() {
                *row = *ch.drones[i].position(a);
            }
        }
        for (l, noise) in ch.noise.iter_mut().enumerate() {
            if let Some((process, _)) = &noise.disturbance {
                for (m, d) in meas.iter_mut().zip(process.values()) {
                    for a in 0..3 {
                        m[a][l] += d[a];
                    }
                }
            }
            if let Some((rng, std)) = &mut noise.measure {
                for m in meas.iter_mut() {
                    for row in m.iter_mut() {
                        let z: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut *rng);
                        row[l] += *std * z;
                    }
                }
            }
        }
        // This step's setpoints (flown) and, with leader noise, the setpoints re-anchored on the
        // true leader that the metrics take (as the single run does).
        let error: Option<[Lanes; 3]> = match &ch.links {
            Links::Shared(d) => {
                d.add_to_soa([&ax, &ay, &az], [&mut sx, &mut sy, &mut sz]);
                for (i, f) in flown.iter_mut().enumerate() {
                    *f = [[sx[i]; W], [sy[i]; W], [sz[i]; W]];
                }
                None
            }
            Links::PerLane { displacement, leaders, .. } => {
                let e: [Lanes; 3] = std::array::from_fn(|a| std::array::from_fn(|l| leaders[l].error()[a]));
                for (i, (f, m)) in flown.iter_mut().zip(nominal.iter_mut()).enumerate() {
                    let anchor = [ax[i], ay[i], az[i]];
                    for a in 0..3 {
                        let d = displacement.get(a, i);
                        for l in 0..W {
                            f[a][l] = (anchor[a] + d[l]) + e[a][l];
                            m[a][l] = f[a][l] - e[a][l];
                        }
                    }
                }
                Some(e)
            }
        };
        let st = if error.is_some() { &nominal } else { &flown };
        let lspeed = inp.run.leader_speed[k];
        if lspeed > opts.rest_speed {
            last_dir = Some(inp.run.leader_vel[k] / lspeed);
        }
        for i in 0..n {
            let a = [ax[i], ay[i], az[i]];
            let d = &ch.drones[i];
            let v = [*d.velocity(0), *d.velocity(1), *d.velocity(2)];
            ch.acc[i].update(k, inp.run.inv_dt, [&meas[i], &v, &st[i]], a);
            if lspeed <= opts.rest_speed
                && let Some(dir) = last_dir
            {
                ch.acc[i].overshoot(dir, &meas[i], a);
            }
        }
        let finite = |s: &[Lanes; 3], l: usize| s.iter().all(|c| c[l].is_finite());
        for l in 0..W {
            if ch.failed[l].is_none()
                && let Some(i) = st.iter().position(|s| !finite(s, l))
            {
                ch.failed[l] = Some((t, i));
            }
        }
        if ch.failed.iter().all(Option::is_some) {
            return Ok(());
        }
        if opts.separation {
            ch.best2 = min_pair_distance2(&meas, |m| m, leader, ch.best2);
        }
        for (d, s) in ch.drones.iter_mut().zip(&flown) {
            d.step(s);
        }
        for noise in &mut ch.noise {
            if let Some((process, rng)) = &mut noise.disturbance {
                process.step(rng);
            }
        }
        let lv = inp.run.leader_vel[k];
        match &mut ch.links {
            // The single run adds the leader-velocity error, zero without leader noise; the sum
            // is kept (it turns −0 into +0).
            Links::Shared(d) => d.advance(lv + Vec3::zeros()),
            Links::PerLane { displacement, leaders, active } => {
                let v: [Lanes; 3] =
                    std::array::from_fn(|a| std::array::from_fn(|l| (lv + leaders[l].velocity_error())[a]));
                let mut common = [false; 3];
                for a in 0..3 {
                    for l in 0..W {
                        active[a][l] |= v[a][l] != 0.0;
                    }
                    common[a] = active[a][0];
                    ch.diverged |= active[a].iter().any(|&x| x != common[a]);
                }
                if ch.diverged {
                    return Ok(());
                }
                displacement.advance(&v, common);
                leaders.iter_mut().for_each(LeaderNoise::advance);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
#[path = "fleets_tests.rs"]
mod tests;
