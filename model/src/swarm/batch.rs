//! Many candidates at once (issue 19): the symmetric-star run ([`Simulator::symmetric`]) of a
//! batch of impedance parameter sets, one candidate per lane. The drones of all candidates are
//! one [`DroneFleet`] (a drone per lane, all starting on the leader, stepped by the fleet's
//! vectorised sub-step), their metrics one [`FollowerAccs`] (a follower per lane, the vectorised
//! passes of the general path), and every candidate's star displacement its own exact ZOH state in
//! per-lane arrays — structure of arrays across candidates, so each step is a few loops over the
//! lanes that the compiler vectorises (compiled for SSE2, AVX2 and AVX-512F, `crate::simd`).
//!
//! Same bits as one candidate at a time ([`Simulator::set_impedance`] + [`Simulator::run_metrics`]):
//! each lane does the one-drone run's arithmetic in its order (the fleet's sub-step and the passes
//! are the same formulas as the one drone's, and no loop reduces across lanes), and each lane's
//! accumulators are finished by the symmetric run's own code. A test compares every metric bit
//! for bit. A simulator that is not a symmetric star runs the candidates one at a time.

use super::accum::{Axes, FollowerAccs, StepView};
use super::displacement::Displacement;
use super::metrics::{ErrorAcc, PathCursor};
use super::{Controller, Simulator, SwarmError, SwarmMetrics};
use crate::Vec3;
use crate::cancel::CancelToken;
use crate::command_filter::PassThrough;
use crate::drone::DroneFleet;
use crate::impedance::ImpedanceParams;
use crate::simd::simd_dispatch;

/// Every lane's star displacement: (Δx, Δẋ) per axis, and its discretisation.
struct StarLanes {
    ad: [Vec<f64>; 4],
    bd: [Vec<f64>; 2],
    kv: Vec<f64>,
    x: Axes,
    v: Axes,
}

simd_dispatch! {
    /// One period of every lane's star displacement under the leader velocity `lv`.
    fn advance_lanes(d: &mut StarLanes, lv: [f64; 3]) => StarLanes::advance_kernel
}

impl StarLanes {
    #[inline(always)]
    fn advance_kernel(&mut self, lv: [f64; 3]) {
        let n = self.kv.len();
        let [a00, a01, a10, a11] = &self.ad;
        let [b0, b1] = &self.bd;
        let (a00, a01, a10, a11, b0, b1, kv) =
            (&a00[..n], &a01[..n], &a10[..n], &a11[..n], &b0[..n], &b1[..n], &self.kv[..n]);
        for (ax, &l) in lv.iter().enumerate() {
            let (x, v) = (&mut self.x[ax][..n], &mut self.v[ax][..n]);
            for c in 0..n {
                // `star_step`'s arithmetic, in its order.
                let f = kv[c] * l;
                let (x0, v0) = (x[c], v[c]);
                x[c] = a00[c] * x0 + a01[c] * v0 + b0[c] * f;
                v[c] = a10[c] * x0 + a11[c] * v0 + b1[c] * f;
            }
        }
    }
}

simd_dispatch! {
    /// Setpoints s = a + Δx of every lane, written into the fleet's slot.
    fn setpoints_lanes(a: [f64; 3], d: [&[f64]; 3], s: [&mut [f64]; 3]) => setpoints_kernel
}

#[inline(always)]
fn setpoints_kernel(a: [f64; 3], d: [&[f64]; 3], s: [&mut [f64]; 3]) {
    for (ax, (s, d)) in s.into_iter().zip(d).enumerate() {
        let n = s.len().min(d.len());
        let (s, d) = (&mut s[..n], &d[..n]);
        for c in 0..n {
            s[c] = a[ax] + d[c];
        }
    }
}

simd_dispatch! {
    /// Every lane's nearest squared distance to the leader among the followers (offsets `o`) into
    /// its running minimum.
    fn separation_lanes(q: [&[f64]; 3], a: [f64; 3], o: [&[f64]; 3], best2: &mut [f64]) => separation_kernel
}

#[inline(always)]
fn separation_kernel(q: [&[f64]; 3], a: [f64; 3], o: [&[f64]; 3], best2: &mut [f64]) {
    let n = best2.len();
    let (qx, qy, qz) = (&q[0][..n], &q[1][..n], &q[2][..n]);
    let m = o[0].len().min(o[1].len()).min(o[2].len());
    let (ox, oy, oz) = (&o[0][..m], &o[1][..m], &o[2][..m]);
    for c in 0..n {
        // The symmetric run's loop: relative position, nearest follower, then the fold.
        let rel = [qx[c] - a[0], qy[c] - a[1], qz[c] - a[2]];
        let mut near2 = f64::INFINITY;
        for i in 0..m {
            let (dx, dy, dz) = (rel[0] + ox[i], rel[1] + oy[i], rel[2] + oz[i]);
            let d2 = dx * dx + dy * dy + dz * dz;
            near2 = if d2 < near2 { d2 } else { near2 };
        }
        best2[c] = if near2 < best2[c] { near2 } else { best2[c] };
    }
}

impl Simulator {
    /// The metrics of every candidate in `params` (each run as [`Simulator::set_impedance`] then
    /// [`Simulator::run_metrics`] with a pass-through filter would, bit for bit), a candidate's
    /// own failure (invalid parameters, a non-finite setpoint) in its slot. A symmetric star runs
    /// them all at once in lanes; any other simulator one at a time (and is left with its own
    /// parameters). Err for the whole batch: not an impedance simulator, or cancelled.
    pub fn run_metrics_batch(
        &mut self,
        params: &[ImpedanceParams],
    ) -> Result<Vec<Result<SwarmMetrics, SwarmError>>, SwarmError> {
        let Controller::Impedance { params: own, .. } = self.config.controller.clone() else {
            return Err(SwarmError::NotImpedance);
        };
        if !self.symmetric(true) {
            let mut out = Vec::with_capacity(params.len());
            for p in params {
                let run = self.set_impedance(p).and_then(|()| self.run_metrics(&mut PassThrough));
                if let Err(SwarmError::Cancelled { .. }) = run {
                    self.set_impedance(&own)?;
                    return Err(run.err().unwrap_or(SwarmError::NotImpedance));
                }
                out.push(run);
            }
            self.set_impedance(&own)?;
            return Ok(out);
        }
        // Each candidate's discretisation, built and checked as `set_impedance` does.
        let dt = self.config.dt;
        let mut lanes: Vec<(ImpedanceParams, crate::impedance::Discretization)> = Vec::new();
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
        let results = self.star_lanes(&lanes)?;
        let mut results = results.into_iter();
        Ok(out
            .into_iter()
            .map(|o| o.unwrap_or_else(|| results.next().unwrap_or(Err(SwarmError::NotImpedance))))
            .collect())
    }

    /// The lanes' runs (the caller checked [`Simulator::symmetric`]).
    fn star_lanes(
        &mut self,
        lanes: &[(ImpedanceParams, crate::impedance::Discretization)],
    ) -> Result<Vec<Result<SwarmMetrics, SwarmError>>, SwarmError> {
        let b = lanes.len();
        if b == 0 {
            return Ok(Vec::new());
        }
        let n = self.n;
        let steps = self.steps();
        let dt = self.config.dt;
        let opts = self.config.metrics;
        let inv_dt = 1.0 / dt;
        let mut drones = DroneFleet::new(self.single.params(), dt, &vec![self.leader_pos[0]; b])?;
        let mut acc = FollowerAccs::new(b, false);
        let lane =
            |f: fn(&crate::impedance::Discretization) -> f64| lanes.iter().map(|(_, d)| f(d)).collect();
        let mut star = StarLanes {
            ad: [
                lane(|d| d.ad[(0, 0)]),
                lane(|d| d.ad[(0, 1)]),
                lane(|d| d.ad[(1, 0)]),
                lane(|d| d.ad[(1, 1)]),
            ],
            bd: [lane(|d| d.bd[0]), lane(|d| d.bd[1])],
            kv: lanes.iter().map(|(p, _)| p.kv).collect(),
            x: std::array::from_fn(|_| vec![0.0; b]),
            v: std::array::from_fn(|_| vec![0.0; b]),
        };
        let leader_axes = |p: Vec3| -> Axes { std::array::from_fn(|ax| vec![p[ax]; b]) };
        let mut anchors = leader_axes(Vec3::zeros());
        let mut best2 = vec![f64::INFINITY; b];
        if opts.separation {
            // Followers keep their offsets between each other: one minimum for every lane.
            let off = &self.buf.offsets;
            let mut pairs = f64::INFINITY;
            for i in 0..n {
                for j in i + 1..n {
                    let d = [off[0][i] - off[0][j], off[1][i] - off[1][j], off[2][i] - off[2][j]];
                    let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    pairs = if d2 < pairs { d2 } else { pairs };
                }
            }
            best2.fill(pairs);
        }
        let mut path = vec![ErrorAcc::default(); if opts.path_error { b } else { 0 }];
        let mut cursors = vec![PathCursor::default(); path.len()];
        let series = opts.per_drone_delay || opts.response_delay;
        let mut speed_series = vec![0.0; if series { b * steps } else { 0 }];
        let mut failed: Vec<Option<f64>> = vec![None; b];
        let mut last_dir: Option<Vec3> = None;
        for k in 0..steps {
            let t = self.times[k];
            if CancelToken::stop_at(self.cancel.as_ref(), k) {
                return Err(SwarmError::Cancelled { t });
            }
            let leader = self.leader_pos[k];
            for (a, l) in anchors.iter_mut().zip([leader.x, leader.y, leader.z]) {
                a.fill(l);
            }
            let (pos, vel, slot) = drones.state_and_slot();
            let [sx, sy, sz] = slot;
            setpoints_lanes(
                [leader.x, leader.y, leader.z],
                [&star.x[0], &star.x[1], &star.x[2]],
                [&mut *sx, &mut *sy, &mut *sz],
            );
            let a = [&anchors[0][..], &anchors[1][..], &anchors[2][..]];
            let st = StepView { x: pos, v: vel, a, s: [&*sx, &*sy, &*sz] };
            let (_, poison) = acc.update(k, inv_dt, &st);
            let lspeed = self.leader_speed[k];
            if lspeed > opts.rest_speed {
                last_dir = Some(self.leader_vel[k] / lspeed);
            }
            if lspeed <= opts.rest_speed
                && let Some(d) = last_dir
            {
                acc.overshoot(d, &st);
            }
            for (c, (e, cursor)) in path.iter_mut().zip(&mut cursors).enumerate() {
                let x = Vec3::new(pos[0][c], pos[1][c], pos[2][c]);
                let near = self.paths[0].nearest(cursor, t, opts.path_window, x);
                e.add(x - near);
            }
            if series {
                for (c, sp) in acc.speeds[..b].iter().enumerate() {
                    speed_series[c * steps + k] = *sp;
                }
            }
            if poison != 0.0 {
                for (c, f) in failed.iter_mut().enumerate() {
                    if f.is_none() && ![st.s[0][c], st.s[1][c], st.s[2][c]].iter().all(|v| v.is_finite()) {
                        *f = Some(t);
                    }
                }
            }
            if opts.separation {
                let off = [&self.buf.offsets[0][..n], &self.buf.offsets[1][..n], &self.buf.offsets[2][..n]];
                separation_lanes(pos, [leader.x, leader.y, leader.z], off, &mut best2);
            }
            drones.advance_period();
            advance_lanes(&mut star, self.leader_vel[k].into());
        }
        // Each lane finished by the symmetric run's own code.
        let mut out = Vec::with_capacity(b);
        for c in 0..b {
            if let Some(t) = failed[c] {
                out.push(Err(SwarmError::NonFiniteSetpoint { t, follower: 0 }));
                continue;
            }
            self.reset_state(true)?;
            let buf = &mut self.buf;
            buf.acc.store_lane(&acc, c);
            if opts.path_error {
                buf.acc.path.store(0, &path[c]);
            }
            if series {
                let s = &speed_series[c * steps..(c + 1) * steps];
                buf.mean_speed_series[..steps].copy_from_slice(s);
                if opts.per_drone_delay {
                    buf.speed_series[..steps].copy_from_slice(s);
                }
            }
            buf.separation.best = best2[c].sqrt();
            out.push(Ok(self.finish_metrics(true)));
        }
        Ok(out)
    }
}

#[cfg(test)]
#[path = "batch_tests.rs"]
mod tests;
