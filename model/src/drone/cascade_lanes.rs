//! One follower of `W` cascaded fleets at once, one fleet per lane: the drone each fleet flies in
//! that place (its own model — gains, lag, latency, limits — and its own state), stepped by
//! [`CascadeFleet::step`]'s arithmetic lane by lane, so a robust tuning's sampled fleets fly in
//! SIMD lanes (`crate::swarm`'s fleet batch).
//!
//! Same bits as the fleet: the held inputs are its interpolations of the delayed setpoints, the
//! linear step is `Φ·s + Γ·(u, w)` in nalgebra's order (Φ's columns accumulated left to right,
//! then Γ's, then the two added), the limited step is [`super::AxisStep::step`]'s. Each lane computes
//! both steps and keeps the one its own limits select, so the lanes never branch apart.

// Every loop over `0..W` indexes several parallel lane arrays: the per-lane arithmetic reads as
// the fleet's code it must match bit for bit, which zipped iterators would hide.
#![allow(clippy::needless_range_loop)]

use super::{CascadeFleet, DroneError};

type Lanes<const W: usize> = [f64; W];

/// One axis of the lanes' drones: each lane's discretised model and state.
#[derive(Debug, Clone)]
struct AxisLanes<const W: usize> {
    /// Φ, row-major.
    phi: [Lanes<W>; 16],
    /// Γ, row-major (columns u, w).
    gamma: [Lanes<W>; 8],
    kp: Lanes<W>,
    kv: Lanes<W>,
    ki: Lanes<W>,
    kff: Lanes<W>,
    v_max: Lanes<W>,
    a_max: Lanes<W>,
    decay: Lanes<W>,
    mean_decay: Lanes<W>,
    /// Whole periods and fraction of each lane's delay on this axis.
    whole: [usize; W],
    frac: Lanes<W>,
    x: Lanes<W>,
    v: Lanes<W>,
    a: Lanes<W>,
    i: Lanes<W>,
}

/// Drone `i` of `W` cascaded fleets (see the module documentation).
#[derive(Debug, Clone)]
pub(crate) struct CascadeLanes<const W: usize> {
    axes: [AxisLanes<W>; 3],
    /// The common period, s.
    h: f64,
    /// Ring buffer of setpoints per axis and lane: slot `head` holds each lane's setpoint of
    /// its delay ago (see [`CascadeLanes::step`]).
    history: Vec<[Lanes<W>; 3]>,
    head: usize,
}

impl<const W: usize> CascadeLanes<W> {
    /// Drone `i` of each fleet of `fleets` (up to `W`; spare lanes fly the first again), every
    /// fleet just reset (at rest, its latency buffer holding its initial positions).
    pub(crate) fn new(fleets: &[&CascadeFleet], i: usize) -> Result<Self, DroneError> {
        let first = fleets.first().ok_or(DroneError::SizeMismatch { what: "fleets", got: 0, drones: W })?;
        if let Some(f) = fleets.iter().find(|f| f.len() <= i || f.dt != first.dt) {
            return Err(DroneError::SizeMismatch { what: "fleet drones", got: f.len(), drones: i + 1 });
        }
        let fleet = |l: usize| *fleets.get(l).unwrap_or(first);
        let model = |l: usize| &fleet(l).models[fleet(l).model_of[i]];
        let per = |f: &dyn Fn(usize) -> f64| -> Lanes<W> { std::array::from_fn(f) };
        let axes = std::array::from_fn(|ax| {
            let step = |l: usize| &model(l).steps[ax];
            AxisLanes {
                phi: std::array::from_fn(|e| per(&|l| step(l).phi[(e / 4, e % 4)])),
                gamma: std::array::from_fn(|e| per(&|l| step(l).gamma[(e / 2, e % 2)])),
                kp: per(&|l| step(l).axis.kp),
                kv: per(&|l| step(l).axis.kv),
                ki: per(&|l| step(l).axis.ki),
                kff: per(&|l| step(l).axis.feedforward),
                v_max: per(&|l| step(l).axis.v_max),
                a_max: per(&|l| step(l).axis.a_max),
                decay: per(&|l| step(l).decay),
                mean_decay: per(&|l| step(l).mean_decay),
                whole: std::array::from_fn(|l| model(l).delay[ax].0),
                frac: per(&|l| model(l).delay[ax].1),
                x: per(&|l| fleet(l).state[i][ax].x),
                v: per(&|l| fleet(l).state[i][ax].v),
                a: per(&|l| fleet(l).state[i][ax].a),
                i: per(&|l| fleet(l).state[i][ax].i),
            }
        });
        // A reset fleet's buffer holds its initial position in every slot: as many slots as the
        // longest delay of any lane needs (u_k reads slots k − m and k − m − 1, w_k one more).
        let slots = (0..W).flat_map(|l| model(l).delay.map(|d| d.0)).max().unwrap_or(0) + 3;
        let rest: [Lanes<W>; 3] = std::array::from_fn(|ax| per(&|l| fleet(l).position(i)[ax]));
        Ok(Self { axes, h: first.dt, history: vec![rest; slots], head: 0 })
    }

    /// Every lane's position on axis `ax`, m.
    #[inline(always)]
    pub(crate) fn position(&self, ax: usize) -> &Lanes<W> {
        &self.axes[ax].x
    }

    /// Every lane's velocity on axis `ax`, m/s.
    #[inline(always)]
    pub(crate) fn velocity(&self, ax: usize) -> &Lanes<W> {
        &self.axes[ax].v
    }

    /// Receive this period's setpoint `s` (per axis and lane) and advance one period.
    ///
    /// The buffer is written where it will be read rather than read where it was written: lane
    /// l's setpoint goes `whole[l]` slots ahead of the head, so this period's delayed setpoints
    /// of every lane are the head slot and the two before it, whole vectors (reading each lane
    /// from its own slot cost scalar loads and a stalled reload of the inputs). A lane without a
    /// whole period of delay takes this period's setpoint itself (its slot is written after the
    /// read).
    #[inline(always)]
    pub(crate) fn step(&mut self, s: &[Lanes<W>; 3]) {
        let slots = self.history.len();
        let head = self.head;
        // Every offset here is below `slots` (it has room for the longest delay and two more).
        let back = |k: usize| if head >= k { head - k } else { head + slots - k };
        let (h, inv_dt) = (self.h, 1.0 / self.h);
        for (ax, axis) in self.axes.iter_mut().enumerate() {
            let (c0, c1, c2) = (self.history[head][ax], self.history[back(1)][ax], self.history[back(2)][ax]);
            let (mut u, mut w) = ([0.0; W], [0.0; W]);
            for l in 0..W {
                let f = axis.frac[l];
                let c0 = if axis.whole[l] == 0 { s[ax][l] } else { c0[l] };
                u[l] = (1.0 - f) * c0 + f * c1[l];
                let prev = (1.0 - f) * c1[l] + f * c2[l];
                w[l] = (u[l] - prev) * inv_dt;
            }
            for l in 0..W {
                let ahead = head + axis.whole[l];
                self.history[if ahead >= slots { ahead - slots } else { ahead }][ax][l] = s[ax][l];
            }
            axis.step(h, &u, &w);
        }
        self.head = if head + 1 == slots { 0 } else { head + 1 };
    }
}

impl<const W: usize> AxisLanes<W> {
    /// [`super::AxisStep::step`] in every lane with inputs (u, w) held over the step.
    #[inline(always)]
    fn step(&mut self, h: f64, u: &Lanes<W>, w: &Lanes<W>) {
        // Whole lanes read, then written, and one short loop per quantity: so the compiler
        // vectorises each across the lanes (one loop with both steps and the choice stayed scalar,
        // a branch per lane).
        let (x, v, a, i) = (self.x, self.v, self.a, self.i);
        let (mut v_ref, mut a_c) = ([0.0; W], [0.0; W]);
        for l in 0..W {
            v_ref[l] = self.kp[l] * (u[l] - x[l]) + self.kff[l] * w[l];
            a_c[l] = self.kv[l] * (v_ref[l] - v[l]) + self.ki[l] * i[l];
        }
        // The exact transition, as nalgebra's Φ·s + Γ·(u, w) sums.
        let (p, g) = (&self.phi, &self.gamma);
        let mut lin = [[0.0; W]; 4];
        for (r, out) in lin.iter_mut().enumerate() {
            for l in 0..W {
                out[l] = (((x[l] * p[4 * r][l] + v[l] * p[4 * r + 1][l]) + a[l] * p[4 * r + 2][l])
                    + i[l] * p[4 * r + 3][l])
                    + (u[l] * g[2 * r][l] + w[l] * g[2 * r + 1][l]);
            }
        }
        // The limited step: the lag exactly, velocity and position by the trapezoidal rule, the
        // integrator frozen while the acceleration command is limited; each lane keeps the step
        // its own limits select.
        let (mut xn, mut vn, mut an, mut inn) = ([0.0; W], [0.0; W], [0.0; W], [0.0; W]);
        for l in 0..W {
            let (vm, am) = (self.v_max[l], self.a_max[l]);
            let e_v = clamp(v_ref[l], vm) - v[l];
            let raw = self.kv[l] * e_v + self.ki[l] * i[l];
            let ac = clamp(raw, am);
            let lim_i = if raw == ac { i[l] + h * e_v } else { i[l] };
            let mean_a = ac + (a[l] - ac) * self.mean_decay[l];
            let lim_a = ac + (a[l] - ac) * self.decay[l];
            let lim_v = v[l] + h * mean_a;
            let lim_x = x[l] + 0.5 * h * (v[l] + lim_v);
            let linear = (v_ref[l].abs() <= vm) & (a_c[l].abs() <= am);
            xn[l] = if linear { lin[0][l] } else { lim_x };
            vn[l] = if linear { lin[1][l] } else { lim_v };
            an[l] = if linear { lin[2][l] } else { lim_a };
            inn[l] = if linear { lin[3][l] } else { lim_i };
        }
        (self.x, self.v, self.a, self.i) = (xn, vn, an, inn);
    }
}

/// `x.clamp(-limit, limit)` (the same comparisons, so NaN stays NaN) without its check that the
/// bounds are ordered, which kept the lanes' loop from vectorising (a limit is positive).
#[inline(always)]
fn clamp(x: f64, limit: f64) -> f64 {
    let x = if x < -limit { -limit } else { x };
    if x > limit { limit } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;
    use crate::drone::{CascadeAxis, CascadeParams};

    fn model(kp: f64, latency: f64, v_max: f64) -> CascadeParams {
        let a =
            CascadeAxis { kp, kv: 3.0, ki: 0.4, lag_s: 0.07, feedforward: 0.8, latency, v_max, a_max: 3.0 };
        CascadeParams {
            axes: [a, CascadeAxis { latency: latency * 0.5, ..a }, CascadeAxis { kp: 2.0, ..a }],
            noise_std: 0.0,
        }
    }

    /// Three fleets of two drones with different models (latencies of whole and fractional
    /// periods, limits that bind and that do not) fly a setpoint stream with jumps; lane l of
    /// drone i must be fleet l's drone i to the bit at every period.
    #[test]
    fn lanes_fly_each_fleets_drone_bit_for_bit() {
        let dt = 0.02;
        let start = [Vec3::new(0.1, -0.2, 1.0), Vec3::new(-0.5, 0.3, 0.8)];
        let fleets = [
            CascadeFleet::mixed(&[model(1.5, 0.05, 0.4), model(0.6, 0.0, 5.0)], &[0, 1], dt, &start).unwrap(),
            CascadeFleet::mixed(&[model(2.2, 0.013, 1.0)], &[0, 0], dt, &start).unwrap(),
            CascadeFleet::mixed(&[model(0.9, 0.11, 0.2), model(3.0, 0.031, 2.0)], &[1, 0], dt, &start)
                .unwrap(),
        ];
        let mut fleets = fleets.to_vec();
        let refs: Vec<&CascadeFleet> = fleets.iter().collect();
        let mut lanes: Vec<CascadeLanes<4>> = (0..2).map(|i| CascadeLanes::new(&refs, i).unwrap()).collect();
        for k in 0..400 {
            let t = k as f64 * dt;
            let jump = if k % 97 < 40 { 1.5 } else { -0.7 };
            let sp = [
                Vec3::new(jump + 0.3 * t, (3.0 * t).sin(), 1.0 + 0.2 * t.cos()),
                Vec3::new(-jump, 0.5 * t, 0.9),
            ];
            for f in &mut fleets {
                f.step(&sp).unwrap();
            }
            for (i, d) in lanes.iter_mut().enumerate() {
                d.step(&std::array::from_fn(|ax| [sp[i][ax]; 4]));
                for (l, f) in fleets.iter().chain([&fleets[0]]).enumerate() {
                    for ax in 0..3 {
                        let s = f.axis_states(i)[ax];
                        assert_eq!(
                            (d.position(ax)[l].to_bits(), d.velocity(ax)[l].to_bits()),
                            (s.x.to_bits(), s.v.to_bits()),
                            "period {k}, drone {i}, lane {l}, axis {ax}"
                        );
                        assert_eq!(
                            (d.axes[ax].a[l].to_bits(), d.axes[ax].i[l].to_bits()),
                            (s.a.to_bits(), s.i.to_bits())
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn lanes_refuse_fleets_without_the_drone() {
        let start = [Vec3::zeros()];
        let f = CascadeFleet::new(&model(1.0, 0.0, 1.0), 0.02, &start).unwrap();
        assert!(CascadeLanes::<4>::new(&[&f], 1).is_err());
        assert!(CascadeLanes::<4>::new(&[], 0).is_err());
        let g = CascadeFleet::new(&model(1.0, 0.0, 1.0), 0.01, &start).unwrap();
        assert!(CascadeLanes::<4>::new(&[&f, &g], 0).is_err());
    }
}
