//! The symmetric star run: one drone simulated for the whole fleet (see
//! [`Simulator::symmetric`]), as straight scalar code per step.
//!
//! Follower i's measured position is the common state q plus o_i, its anchor p_leader + o_i and its
//! setpoint p_leader + Δx + o_i, so every per-follower metric is the common one; only the
//! separations involve the offsets: o_i − o_j between followers (constant, folded once) and
//! q + o_i against the leader. Both
//! [`Simulator::run`] and [`Simulator::run_metrics`] come here, so traces and metrics agree exactly.
//!
//! ## References
//! - SPEC §3 (star: L_g = I, one shared displacement), §4 (drones), §6 (metrics).

use super::accum::{Axes, OneAcc, StepView};
use super::displacement::Displacement;
use super::metrics::ErrorAcc;
use super::run::{NoRecord, Recorder, soa};
use super::{Control, Simulator, SwarmError, SwarmMetrics};
use crate::Vec3;
use crate::cancel::CancelToken;

impl Simulator {
    /// [`Simulator::execute_symmetric`] without a recorder.
    #[inline(always)]
    pub(super) fn symmetric_no_record(&mut self) -> Result<SwarmMetrics, SwarmError> {
        self.execute_symmetric(&mut NoRecord)
    }

    /// The run of a symmetric star (the caller checked [`Simulator::symmetric`]).
    #[inline(always)]
    pub(super) fn execute_symmetric<R: Recorder>(&mut self, rec: &mut R) -> Result<SwarmMetrics, SwarmError> {
        let n = self.n;
        let steps = self.steps();
        let dt = self.config.dt;
        let opts = self.config.metrics;
        let inv_dt = 1.0 / dt;
        self.reset_state(true)?;
        let Self {
            times, leader_pos, leader_vel, leader_speed, control, single, paths, buf: b, cancel, ..
        } = self;
        let Control::Impedance(c) = control else {
            return Err(SwarmError::NotImpedance);
        };
        if R::RECORDS {
            for a in b.expanded.iter_mut().flatten() {
                a.resize(n, 0.0);
            }
        }
        let mut one = OneAcc::new();
        let mut path_acc = ErrorAcc::default();
        let mut drone = single.take(0);
        if opts.separation {
            b.separation.fold2(offset_pairs_min2(&b.offsets, n));
        }
        let mut last_dir: Option<Vec3> = None;
        for k in 0..steps {
            let t = times[k];
            if CancelToken::stop_at(cancel.as_ref(), k) {
                single.put_one(&drone);
                return Err(SwarmError::Cancelled { t });
            }
            let leader = leader_pos[k];
            let (q, v) = drone.state();
            let a = [leader.x, leader.y, leader.z];
            let d = match &c.displacement {
                Displacement::Star { state, .. } => [state[0][0], state[1][0], state[2][0]],
                _ => return Err(SwarmError::NotImpedance),
            };
            let s = [a[0] + d[0], a[1] + d[1], a[2] + d[2]];
            let lane = |c: [f64; 3]| c.map(|x| [x]);
            let (sp, poison) = one.update(k, inv_dt, [&lane(q), &lane(v), &lane(s)], a);
            let (sp, poison) = (sp[0], poison[0]);
            let lspeed = leader_speed[k];
            if lspeed > opts.rest_speed {
                last_dir = Some(leader_vel[k] / lspeed);
            }
            if lspeed <= opts.rest_speed
                && let Some(dir) = last_dir
            {
                one.overshoot(dir, &lane(q), a);
            }
            let x = Vec3::new(q[0], q[1], q[2]);
            if opts.path_error {
                let near = paths[0].nearest(&mut b.acc.cursor[0], t, opts.path_window, x);
                path_acc.add(x - near);
            }
            if opts.per_drone_delay {
                b.speed_series[k] = sp;
            }
            b.mean_speed_series[k] = sp;
            if poison != 0.0 && !s.iter().all(|c| c.is_finite()) {
                return Err(SwarmError::NonFiniteSetpoint { t, follower: 0 });
            }
            if opts.separation {
                // Followers keep their offsets between each other (folded once, before the loop);
                // only their distances to the leader change.
                let [ox, oy, oz] = &b.offsets;
                let rel = [q[0] - a[0], q[1] - a[1], q[2] - a[2]];
                let mut near2 = f64::INFINITY;
                for ((x, y), z) in ox[..n].iter().zip(&oy[..n]).zip(&oz[..n]) {
                    let (dx, dy, dz) = (rel[0] + x, rel[1] + y, rel[2] + z);
                    let d2 = dx * dx + dy * dy + dz * dz;
                    near2 = if d2 < near2 { d2 } else { near2 };
                }
                b.separation.fold2(near2);
            }
            if R::RECORDS {
                // Follower i is the simulated drone shifted by its offset.
                let [ex, ev, ea, es] = &mut b.expanded;
                for ax in 0..3 {
                    let o = &b.offsets[ax][..n];
                    for i in 0..n {
                        ex[ax][i] = q[ax] + o[i];
                        ev[ax][i] = v[ax];
                        ea[ax][i] = a[ax] + o[i];
                        es[ax][i] = s[ax] + o[i];
                    }
                }
                let full = StepView { x: soa(ex, n), v: soa(ev, n), a: soa(ea, n), s: soa(es, n) };
                rec.record(leader, &full);
            }
            drone.step(s);
            c.displacement.advance_star(leader_vel[k]);
        }
        single.put_one(&drone);
        b.acc.store_lane(&one, 0, 0);
        if opts.path_error {
            b.acc.path.store(0, &path_acc);
        }
        Ok(self.finish_metrics(true))
    }
}

/// The smallest squared distance between two of the first `n` offsets (∞ for fewer than two):
/// the followers' separations among themselves in a symmetric star run, constant over the run.
pub(super) fn offset_pairs_min2(off: &Axes, n: usize) -> f64 {
    let mut min2 = f64::INFINITY;
    for i in 0..n {
        for j in i + 1..n {
            let d = [off[0][i] - off[0][j], off[1][i] - off[1][j], off[2][i] - off[2][j]];
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            min2 = if d2 < min2 { d2 } else { min2 };
        }
    }
    min2
}
