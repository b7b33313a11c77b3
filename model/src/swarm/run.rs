//! Running a prepared [`Simulator`]: the general per-step loop (anchors, controller, command
//! filter, metrics, drones), the recorders that take or skip the traces, and the folding of the
//! accumulators into [`SwarmMetrics`].
//!
//! Separate from the set-up in `swarm.rs` (which does everything once per configuration) because
//! this is the hot path: it runs thousands of times in optimisation loops and allocates nothing
//! per step. The symmetric-star shortcut it hands off to lives in `star`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::accum::{Axes, StepView};
use super::displacement::Displacement;
use super::metrics::{self, DroneMetrics, ErrorAcc};
use super::{Control, Simulator, SwarmError, SwarmMetrics, SwarmRun};
use crate::Vec3;
use crate::cancel::CancelToken;
use crate::command_filter::{CommandFilter, FilterContext};
use crate::simd::simd_dispatch;

/// Receives each step's data; the metrics path uses a no-op.
pub(super) trait Recorder {
    /// Whether `record` needs every follower's data.
    const RECORDS: bool;
    fn record(&mut self, leader: Vec3, st: &StepView<'_>);
}

pub(super) struct NoRecord;

impl Recorder for NoRecord {
    const RECORDS: bool = false;
    #[inline(always)]
    fn record(&mut self, _leader: Vec3, _st: &StepView<'_>) {}
}

struct FullRecord {
    leader: Vec<Vec3>,
    anchors: Vec<Vec<Vec3>>,
    setpoints: Vec<Vec<Vec3>>,
    positions: Vec<Vec<Vec3>>,
    velocities: Vec<Vec<Vec3>>,
}

impl Recorder for FullRecord {
    const RECORDS: bool = true;
    fn record(&mut self, leader: Vec3, st: &StepView<'_>) {
        self.leader.push(leader);
        let at = |a: &[&[f64]; 3], i: usize| Vec3::new(a[0][i], a[1][i], a[2][i]);
        for i in 0..self.anchors.len() {
            self.anchors[i].push(at(&st.a, i));
            self.setpoints[i].push(at(&st.s, i));
            self.positions[i].push(at(&st.x, i));
            self.velocities[i].push(at(&st.v, i));
        }
    }
}

impl Simulator {
    /// Run and return the metrics only (no per-step allocation).
    pub fn run_metrics(&mut self, filter: &mut dyn CommandFilter) -> Result<SwarmMetrics, SwarmError> {
        self.execute(filter, &mut NoRecord)
    }

    /// Run and record full traces.
    pub fn run(&mut self, filter: &mut dyn CommandFilter) -> Result<SwarmRun, SwarmError> {
        let (n, steps) = (self.n, self.steps());
        let per = || vec![Vec::with_capacity(steps); n];
        let mut rec = FullRecord {
            leader: Vec::with_capacity(steps),
            anchors: per(),
            setpoints: per(),
            positions: per(),
            velocities: per(),
        };
        let metrics = self.execute(filter, &mut rec)?;
        Ok(SwarmRun {
            times: self.times.clone(),
            leader: rec.leader,
            anchors: rec.anchors,
            setpoints: rec.setpoints,
            positions: rec.positions,
            velocities: rec.velocities,
            metrics,
        })
    }

    fn execute<R: Recorder>(
        &mut self,
        filter: &mut dyn CommandFilter,
        rec: &mut R,
    ) -> Result<SwarmMetrics, SwarmError> {
        let n = self.n;
        let steps = self.steps();
        let dt = self.config.dt;
        let opts = self.config.metrics;
        let noise_std = self.config.drone.noise_std;
        let noise = noise_std > 0.0;
        let through = filter.passes_through();
        if self.symmetric(through) {
            if !R::RECORDS {
                return symmetric_metrics(self);
            }
            return self.execute_symmetric(rec);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        self.reset_state(false)?;
        let inv_dt = 1.0 / dt;
        let mut last_dir: Option<Vec3> = None;
        let world = self.heading.is_empty();
        let Self {
            times,
            leader_pos,
            leader_vel,
            leader_speed,
            heading,
            control,
            drones,
            leader_noise,
            paths,
            buf: b,
            cancel,
            ..
        } = self;
        let aos = |dst: &mut [Vec3], src: [&[f64]; 3]| {
            for (i, d) in dst.iter_mut().enumerate() {
                *d = Vec3::new(src[0][i], src[1][i], src[2][i]);
            }
        };
        for k in 0..steps {
            let t = times[k];
            if CancelToken::stop_at(cancel.as_ref(), k) {
                return Err(SwarmError::Cancelled { t });
            }
            let leader = leader_pos[k];
            // The leader as measured: what the setpoints and the links use (the metrics use the
            // true anchors).
            let leader_error = leader_noise.as_ref().map(|l| l.error());
            {
                let [ox, oy, oz] = soa(&b.offsets, n);
                let [ax, ay, az] = b.anchors_soa.each_mut().map(|a| &mut a[..n]);
                let turn = if world { None } else { Some(heading[k]) };
                anchors_into(leader, turn, ox, oy, oz, ax, ay, az);
            }
            if noise {
                let [mx, my, mz] = &mut b.measured_soa;
                drones.measure_soa_into(&mut rng, noise_std, [&mut mx[..], &mut my[..], &mut mz[..]]);
            }
            let (pos, vel, slot) = drones.state_and_slot();
            let meas = if noise { soa(&b.measured_soa, n) } else { pos };
            let anchors = soa(&b.anchors_soa, n);
            // Nominal setpoints, written straight into the drones' latency buffer.
            let [sx, sy, sz] = slot;
            let measured_leader = leader + leader_error.unwrap_or_default();
            match &*control {
                Control::Impedance(c) => {
                    c.displacement.add_to_soa(anchors, [&mut *sx, &mut *sy, &mut *sz]);
                    if let Some(e) = leader_error {
                        for i in 0..n {
                            (sx[i], sy[i], sz[i]) = (sx[i] + e.x, sy[i] + e.y, sz[i] + e.z);
                        }
                    }
                }
                Control::Apf(c) => {
                    aos(&mut b.anchors, anchors);
                    if let Some(e) = leader_error {
                        b.anchors.iter_mut().for_each(|a| *a += e);
                    }
                    aos(&mut b.measured, meas);
                    c.setpoints(&b.anchors, &b.measured, measured_leader, &mut b.setpoints)?;
                    for (i, p) in b.setpoints.iter().enumerate() {
                        (sx[i], sy[i], sz[i]) = (p.x, p.y, p.z);
                    }
                }
            }
            if !through {
                aos(&mut b.measured, meas);
                aos(&mut b.velocities, vel);
                if k == 0 {
                    b.prev_setpoints.copy_from_slice(&b.measured);
                } else {
                    aos(&mut b.prev_setpoints, soa(&b.acc.prev_sp, n));
                }
                aos(&mut b.setpoints, [&*sx, &*sy, &*sz]);
                let ctx = FilterContext {
                    t,
                    dt,
                    leader_position: measured_leader,
                    positions: &b.measured,
                    velocities: &b.velocities,
                    previous_setpoints: &b.prev_setpoints,
                };
                filter.filter(&ctx, &mut b.setpoints)?;
                for (i, p) in b.setpoints.iter().enumerate() {
                    (sx[i], sy[i], sz[i]) = (p.x, p.y, p.z);
                }
            }
            let flown = StepView { x: meas, v: vel, a: anchors, s: [&*sx, &*sy, &*sz] };
            // With a noisy leader estimate the setpoint metrics (speed and acceleration asked of
            // the drones) take the setpoints re-anchored on the true leader: the estimate's own
            // roughness is in every setpoint whatever the link, and would swamp what the link asks
            // for (its noise through K_v stays in); the errors use the flown positions.
            let st = match leader_error {
                Some(e) => {
                    let [nx, ny, nz] = &mut b.nominal;
                    for i in 0..n {
                        (nx[i], ny[i], nz[i]) =
                            (flown.s[0][i] - e.x, flown.s[1][i] - e.y, flown.s[2][i] - e.z);
                    }
                    StepView { s: soa(&b.nominal, n), ..flown }
                }
                None => flown,
            };
            // Metrics of this step.
            let lspeed = leader_speed[k];
            if lspeed > opts.rest_speed {
                last_dir = Some(leader_vel[k] / lspeed);
            }
            // Non-finite setpoints are counted branch-free, then searched for only on failure. (A
            // huge finite sum of components can also overflow: the search then finds nothing and
            // the step goes on.)
            let (speed_total, poisoned) = b.acc.update(k, inv_dt, &st, opts.response_delay);
            if lspeed <= opts.rest_speed
                && let Some(d) = last_dir
            {
                b.acc.overshoot(d, &st);
            }
            if opts.path_error {
                let [ex, ey, ez] = &mut b.path_err;
                let e = [&mut ex[..n], &mut ey[..n], &mut ez[..n]];
                if world {
                    // One path and one time for all: the errors of every follower in one pass.
                    let off = soa(&b.offsets, n);
                    let w = (t, opts.path_window);
                    paths[0].errors_soa(&mut b.acc.cursor[0], w, meas, off, e, &mut b.path_best[..n]);
                } else {
                    let [e0, e1, e2] = e;
                    for i in 0..n {
                        let x = Vec3::new(meas[0][i], meas[1][i], meas[2][i]);
                        let q = paths[i].nearest(&mut b.acc.cursor[i], t, opts.path_window, x);
                        (e0[i], e1[i], e2[i]) = (x.x - q.x, x.y - q.y, x.z - q.z);
                    }
                }
                b.acc.path.add_soa(soa(&b.path_err, n));
            }
            if opts.per_drone_delay {
                for (i, ((x, y), z)) in vel[0].iter().zip(vel[1]).zip(vel[2]).enumerate() {
                    b.speed_series[i * steps + k] = Vec3::new(*x, *y, *z).norm_squared().sqrt();
                }
            }
            if opts.response_delay {
                b.mean_speed_series[k] = speed_total / n as f64;
            }
            if poisoned
                && let Some(follower) =
                    (0..n).position(|i| ![st.s[0][i], st.s[1][i], st.s[2][i]].iter().all(|c| c.is_finite()))
            {
                return Err(SwarmError::NonFiniteSetpoint { t, follower });
            }
            if opts.separation {
                b.separation.update_soa(meas, leader);
            }
            rec.record(leader, &flown);
            // Advance.
            drones.advance_period()?;
            if let Control::Impedance(c) = control {
                let v = leader_vel[k] + leader_noise.as_ref().map(|l| l.velocity_error()).unwrap_or_default();
                c.displacement.advance(v);
            }
            if let Some(l) = leader_noise {
                l.advance();
            }
        }
        Ok(self.finish_metrics(false))
    }

    /// Whether this run may simulate one drone for all: a star of impedance links gives every
    /// follower the same displacement, so with identical noise-free drones that start at rest on
    /// their anchors, a pass-through filter and world-frame offsets, follower i's state is exactly
    /// a common state shifted by its offset o_i (the drone dynamics and limits are invariant under
    /// translation). One drone then stands for the fleet; only the separations use the offsets.
    /// Rounding differs from simulating each drone (about 1 ulp of the offset per step).
    pub(super) fn symmetric(&self, through: bool) -> bool {
        through
            && self.heading.is_empty()
            && self.config.drone.noise_std == 0.0
            && self.config.fidelity.is_spec()
            && matches!(&self.control, Control::Impedance(c) if matches!(c.displacement, Displacement::Star { .. }))
    }

    pub(super) fn reset_state(&mut self, sym: bool) -> Result<(), SwarmError> {
        let n = self.n;
        if sym {
            self.single.reset(&[self.leader_pos[0]])?;
        } else {
            for i in 0..n {
                self.buf.anchors[i] = self.anchor(i, 0);
            }
            self.drones.reset(&self.buf.anchors, self.config.seed, self.config.dt)?;
            if let Some(l) = &mut self.leader_noise {
                l.reset(self.config.seed)?;
            }
        }
        if let Control::Impedance(c) = &mut self.control {
            c.displacement.reset();
        }
        let b = &mut self.buf;
        b.separation.reset();
        b.acc.reset();
        Ok(())
    }

    pub(super) fn finish_metrics(&mut self, sym: bool) -> SwarmMetrics {
        let n = self.n;
        let steps = self.steps();
        let dt = self.config.dt;
        let opts = self.config.metrics;
        let max_lag = (opts.max_delay / dt).round() as usize;
        let b = &mut self.buf;
        let mut anchor = ErrorAcc::default();
        let mut path = ErrorAcc::default();
        let mut per_drone = Vec::with_capacity(n);
        let acc = &b.acc;
        let path_on = opts.path_error;
        for f in 0..n {
            // The accumulator standing for follower f.
            let i = if sym { 0 } else { f };
            let a_anchor = acc.anchor.get(i, steps);
            let a_path = if path_on { acc.path.get(i, steps) } else { ErrorAcc::default() };
            anchor.merge(&a_anchor);
            path.merge(&a_path);
            let delay = if opts.per_drone_delay {
                metrics::response_delay(
                    &self.leader_speed,
                    &b.speed_series[i * steps..(i + 1) * steps],
                    dt,
                    max_lag,
                    &mut b.scratch,
                )
            } else {
                None
            };
            per_drone.push(DroneMetrics {
                anchor: a_anchor.finish(),
                path: a_path.finish(),
                max_speed: acc.speed_max[i],
                mean_speed: acc.speed_sum[i] / steps as f64,
                response_delay: delay,
                overshoot: acc.overshoot[i],
                max_setpoint_speed: acc.sp_speed_max2[i].sqrt(),
                max_setpoint_accel: acc.sp_accel_max2[i].sqrt(),
            });
        }
        let fold = |f: fn(&DroneMetrics) -> f64| per_drone.iter().map(f).fold(0.0, f64::max);
        let anchor_stats = anchor.finish();
        let response_delay = if opts.response_delay {
            metrics::response_delay(&self.leader_speed, &b.mean_speed_series, dt, max_lag, &mut b.scratch)
        } else {
            None
        };
        SwarmMetrics {
            anchor: anchor_stats,
            path: path.finish(),
            overall_rms: anchor_stats.rms_norm,
            max_speed: fold(|d| d.max_speed),
            mean_speed: per_drone.iter().map(|d| d.mean_speed).sum::<f64>() / n as f64,
            leader_max_speed: self.leader_speed_stats.0,
            leader_mean_speed: self.leader_speed_stats.1,
            response_delay,
            min_separation: if opts.separation { b.separation.best } else { f64::INFINITY },
            overshoot: fold(|d| d.overshoot),
            max_setpoint_speed: fold(|d| d.max_setpoint_speed),
            max_setpoint_accel: fold(|d| d.max_setpoint_accel),
            steps,
            per_drone,
        }
    }
}

simd_dispatch! {
    /// The symmetric-star run without recording, the widest vector copy the CPU runs (see [`crate::simd`]).
    fn symmetric_metrics(sim: &mut Simulator) -> Result<SwarmMetrics, SwarmError> => Simulator::symmetric_no_record
}

simd_dispatch! {
    /// The anchors a_i = leader + o_i, the offsets o_i turned first by the heading (cos, sin)
    /// when there is one, in the widest vector copy the CPU runs (see [`crate::simd`]). Each array
    /// is a parameter of its own so that the compiler knows they do not overlap and vectorises
    /// from a few followers on (the loop in the step ran scalar at ten).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn anchors_into(
        leader: Vec3,
        heading: Option<(f64, f64)>,
        ox: &[f64],
        oy: &[f64],
        oz: &[f64],
        ax: &mut [f64],
        ay: &mut [f64],
        az: &mut [f64],
    ) {
        let n = ax.len();
        let (ox, oy, oz, ay, az) = (&ox[..n], &oy[..n], &oz[..n], &mut ay[..n], &mut az[..n]);
        match heading {
            None => {
                for i in 0..n {
                    ax[i] = leader.x + ox[i];
                    ay[i] = leader.y + oy[i];
                    az[i] = leader.z + oz[i];
                }
            }
            Some((c, sn)) => {
                for i in 0..n {
                    ax[i] = leader.x + (c * ox[i] - sn * oy[i]);
                    ay[i] = leader.y + (sn * ox[i] + c * oy[i]);
                    az[i] = leader.z + oz[i];
                }
            }
        }
    }
}

/// Per-axis slices of length n.
#[inline]
pub(super) fn soa(a: &Axes, n: usize) -> [&[f64]; 3] {
    [&a[0][..n], &a[1][..n], &a[2][..n]]
}
