//! What the simulated world adds to SPEC §4 (issue 13), and the followers that fly it.
//!
//! [`Fidelity`]'s default adds nothing: SPEC §4's follower drones with white measurement noise and
//! a perfectly measured leader, bit for bit the SPEC path. Each part can be switched on alone:
//! - [`FollowerModel::Cascade`]: every follower flies a calibrated cascaded position/velocity loop
//!   ([`crate::drone::cascade`]), one model for all or one per follower (an ensemble of drones);
//! - `disturbance`: a Gauss–Markov process added to every follower's position — the part of real
//!   flight a calibration leaves unexplained, with its correlation time (the calibration's residual
//!   is the measured position minus the model's open-loop prediction, so it is added to the
//!   output, and the controllers, filters and metrics all see the displaced position);
//! - `leader_noise`: a Gauss–Markov error in the leader's *measured* position (motion capture or
//!   on-board estimate, a walking leader's sway). The anchors and the setpoints use the measured
//!   leader; the leader velocity that drives the links is the finite difference of measured
//!   positions, so stiff, high-gain links pass the noise on. The metrics compare with the true
//!   leader.
//!
//! Each process draws from its own seeded stream (derived from the run's seed), so switching one on
//! does not change another's draws, and the same seed gives the same noise whatever the parameters
//! (common random numbers for tuning).

use super::SwarmError;
use super::accum::Axes;
use crate::Vec3;
use crate::drone::{
    CascadeFleet, CascadeParams, DroneError, DroneFleet, DroneParams, GaussMarkov, GaussMarkovParams,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Stream of the follower disturbance in the run's ChaCha8 generator.
const DISTURBANCE_STREAM: u64 = 1;
/// Stream of the leader-measurement noise.
const LEADER_NOISE_STREAM: u64 = 2;

/// The follower dynamics.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub enum FollowerModel {
    /// SPEC §4's second-order loop with the configuration's `drone` parameters.
    #[default]
    Spec,
    /// The cascaded model: follower i flies `models[assignment[i]]`, or `models[i % models.len()]`
    /// when `assignment` is empty.
    Cascade {
        /// The distinct models (at least one).
        models: Vec<CascadeParams>,
        /// Model index per follower, or empty.
        assignment: Vec<usize>,
    },
}

/// What the simulated world adds to SPEC §4 (see the module documentation).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Fidelity {
    /// Follower dynamics. Default SPEC §4.
    #[serde(default)]
    pub followers: FollowerModel,
    /// Position disturbance of every follower (realistic noise), if any.
    #[serde(default)]
    pub disturbance: Option<GaussMarkovParams>,
    /// Error of the leader's measured position, if any.
    #[serde(default)]
    pub leader_noise: Option<GaussMarkovParams>,
}

impl Fidelity {
    /// Whether this is SPEC §4's world exactly.
    pub fn is_spec(&self) -> bool {
        *self == Self::default()
    }

    /// Check every part for `followers` followers.
    pub fn validate(&self, followers: usize) -> Result<(), SwarmError> {
        if let FollowerModel::Cascade { models, assignment } = &self.followers {
            if models.is_empty() {
                return Err(SwarmError::Drone(DroneError::SizeMismatch {
                    what: "cascaded models",
                    got: 0,
                    drones: followers,
                }));
            }
            // More models than followers would fly some of them nowhere, and each costs a
            // discretisation: refused, which also bounds a request's set-up work.
            if models.len() > followers.max(1) {
                return Err(SwarmError::InvalidSetting {
                    field: "fidelity.followers.models",
                    value: models.len() as f64,
                    requirement: "at most one cascaded model per follower",
                });
            }
            for m in models {
                m.validate()?;
            }
            if !assignment.is_empty() && assignment.len() != followers {
                return Err(SwarmError::Drone(DroneError::SizeMismatch {
                    what: "cascaded model assignments",
                    got: assignment.len(),
                    drones: followers,
                }));
            }
            if let Some(&bad) = assignment.iter().find(|&&a| a >= models.len()) {
                return Err(SwarmError::InvalidSetting {
                    field: "fidelity.followers.assignment",
                    value: bad as f64,
                    requirement: "an index below the number of cascaded models",
                });
            }
        }
        for p in self.disturbance.iter().chain(&self.leader_noise) {
            p.validate()?;
        }
        Ok(())
    }
}

/// The followers of a general (not symmetric-star) run: SPEC §4's fleet or the cascaded one, with
/// the disturbance on top. Positions and velocities are per-axis arrays; the coming period's
/// setpoints are written into `slot` (the SPEC fleet's own latency buffer when nothing is added).
#[derive(Debug, Clone)]
pub(super) struct Followers {
    dynamics: Dynamics,
    disturbance: Option<Disturbed>,
}

#[derive(Debug, Clone)]
enum Dynamics {
    Spec(DroneFleet),
    Cascade { fleet: CascadeFleet, pos: Axes, vel: Axes, slot: Axes },
}

/// The disturbance process and the displaced positions it makes.
#[derive(Debug, Clone)]
struct Disturbed {
    params: GaussMarkovParams,
    process: GaussMarkov,
    rng: ChaCha8Rng,
    shown: Axes,
}

/// A seeded generator on one of the run's streams.
pub(super) fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl Followers {
    /// `n` followers of `fidelity` (validated) with SPEC parameters `drone`, stepped every `dt`.
    pub(super) fn new(
        fidelity: &Fidelity,
        drone: &DroneParams,
        dt: f64,
        n: usize,
    ) -> Result<Self, SwarmError> {
        let zeros = vec![Vec3::zeros(); n];
        let soa = || -> Axes { std::array::from_fn(|_| vec![0.0; n]) };
        let dynamics = match &fidelity.followers {
            FollowerModel::Spec => Dynamics::Spec(DroneFleet::new(drone, dt, &zeros)?),
            FollowerModel::Cascade { models, assignment } => {
                let of: Vec<usize> = if assignment.is_empty() {
                    (0..n).map(|i| i % models.len()).collect()
                } else {
                    assignment.clone()
                };
                Dynamics::Cascade {
                    fleet: CascadeFleet::mixed(models, &of, dt, &zeros)?,
                    pos: soa(),
                    vel: soa(),
                    slot: soa(),
                }
            }
        };
        let disturbance = match &fidelity.disturbance {
            Some(p) => {
                let mut rng = stream(0, DISTURBANCE_STREAM);
                Some(Disturbed {
                    params: *p,
                    process: GaussMarkov::new(p, dt, n, &mut rng)?,
                    rng,
                    shown: soa(),
                })
            }
            None => None,
        };
        Ok(Self { dynamics, disturbance })
    }

    /// Every follower at rest at `initial`, the disturbance restarted from `seed`.
    pub(super) fn reset(&mut self, initial: &[Vec3], seed: u64, dt: f64) -> Result<(), SwarmError> {
        match &mut self.dynamics {
            Dynamics::Spec(f) => f.reset(initial)?,
            Dynamics::Cascade { fleet, pos, vel, .. } => {
                fleet.reset(initial)?;
                fleet.state_soa_into(pos.each_mut().map(|a| &mut a[..]), vel.each_mut().map(|a| &mut a[..]));
            }
        }
        if let Some(d) = &mut self.disturbance {
            d.rng = stream(seed, DISTURBANCE_STREAM);
            d.process = GaussMarkov::new(&d.params, dt, initial.len(), &mut d.rng)?;
        }
        self.show();
        Ok(())
    }

    /// Shown positions = dynamics + disturbance.
    fn show(&mut self) {
        let Some(d) = &mut self.disturbance else { return };
        let pos = match &self.dynamics {
            Dynamics::Spec(f) => f.positions_soa(),
            Dynamics::Cascade { pos, .. } => pos,
        };
        for (i, v) in d.process.values().iter().enumerate() {
            for ax in 0..3 {
                d.shown[ax][i] = pos[ax][i] + v[ax];
            }
        }
    }

    /// Positions as shown (dynamics + disturbance), per axis.
    fn positions(&self) -> [&[f64]; 3] {
        if let Some(d) = &self.disturbance {
            return [&d.shown[0][..], &d.shown[1][..], &d.shown[2][..]];
        }
        let pos = match &self.dynamics {
            Dynamics::Spec(f) => f.positions_soa(),
            Dynamics::Cascade { pos, .. } => pos,
        };
        [&pos[0][..], &pos[1][..], &pos[2][..]]
    }

    /// Measured positions: the shown positions plus seeded white noise of `noise_std` per axis,
    /// drawn follower by follower, x, y, z (SPEC §4's draws, in the same order).
    pub(super) fn measure_soa_into<R: rand::Rng + ?Sized>(
        &self,
        rng: &mut R,
        noise_std: f64,
        out: [&mut [f64]; 3],
    ) {
        if let (Dynamics::Spec(f), None) = (&self.dynamics, &self.disturbance) {
            f.measure_soa_into(rng, out);
            return;
        }
        let pos = self.positions();
        let [ox, oy, oz] = out;
        ox.copy_from_slice(pos[0]);
        oy.copy_from_slice(pos[1]);
        oz.copy_from_slice(pos[2]);
        if noise_std > 0.0 {
            for i in 0..ox.len() {
                for o in [&mut ox[i], &mut oy[i], &mut oz[i]] {
                    let z: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut *rng);
                    *o += noise_std * z;
                }
            }
        }
    }

    /// The SPEC fleet (`None` for cascaded drones).
    pub(super) fn spec_fleet(&self) -> Option<&DroneFleet> {
        match &self.dynamics {
            Dynamics::Spec(fleet) => Some(fleet),
            Dynamics::Cascade { .. } => None,
        }
    }

    /// The cascaded fleet (`None` for SPEC drones).
    pub(super) fn cascade_fleet(&self) -> Option<&CascadeFleet> {
        match &self.dynamics {
            Dynamics::Cascade { fleet, .. } => Some(fleet),
            Dynamics::Spec(_) => None,
        }
    }

    /// The disturbance's process and generator, if any (to be continued elsewhere, as the
    /// batches do).
    pub(super) fn disturbance(&self) -> Option<(&GaussMarkov, &ChaCha8Rng)> {
        self.disturbance.as_ref().map(|d| (&d.process, &d.rng))
    }

    /// Positions (displaced), velocities and the coming period's setpoint slot.
    pub(super) fn state_and_slot(&mut self) -> crate::drone::StateAndSlot<'_> {
        let (pos, vel, slot) = match &mut self.dynamics {
            Dynamics::Spec(f) => f.state_and_slot(),
            Dynamics::Cascade { pos, vel, slot, .. } => {
                let [sx, sy, sz] = slot;
                (
                    [&pos[0][..], &pos[1][..], &pos[2][..]],
                    [&vel[0][..], &vel[1][..], &vel[2][..]],
                    [&mut sx[..], &mut sy[..], &mut sz[..]],
                )
            }
        };
        match &self.disturbance {
            Some(d) => ([&d.shown[0][..], &d.shown[1][..], &d.shown[2][..]], vel, slot),
            None => (pos, vel, slot),
        }
    }

    /// Advance one period with the setpoints written into the slot.
    pub(super) fn advance_period(&mut self) -> Result<(), SwarmError> {
        match &mut self.dynamics {
            Dynamics::Spec(f) => f.advance_period(),
            Dynamics::Cascade { fleet, pos, vel, slot } => {
                fleet.step_soa([&slot[0], &slot[1], &slot[2]])?;
                fleet.state_soa_into(pos.each_mut().map(|a| &mut a[..]), vel.each_mut().map(|a| &mut a[..]));
            }
        }
        if let Some(d) = &mut self.disturbance {
            d.process.step(&mut d.rng);
        }
        self.show();
        Ok(())
    }
}

/// The leader as the followers measure it: the true position plus the Gauss–Markov error, and
/// the finite-difference velocity of the measured positions.
#[derive(Debug, Clone)]
pub(super) struct LeaderNoise {
    params: GaussMarkovParams,
    process: GaussMarkov,
    rng: ChaCha8Rng,
    dt: f64,
    previous: [f64; 3],
}

impl LeaderNoise {
    pub(super) fn new(params: &GaussMarkovParams, dt: f64, seed: u64) -> Result<Self, SwarmError> {
        let mut rng = stream(seed, LEADER_NOISE_STREAM);
        let process = GaussMarkov::new(params, dt, 1, &mut rng)?;
        let previous = process.value(0);
        Ok(Self { params: *params, process, rng, dt, previous })
    }

    /// Restart from `seed`.
    pub(super) fn reset(&mut self, seed: u64) -> Result<(), SwarmError> {
        *self = Self::new(&self.params, self.dt, seed)?;
        Ok(())
    }

    /// This step's measurement error of the position, m.
    pub(super) fn error(&self) -> Vec3 {
        let e = self.process.value(0);
        Vec3::new(e[0], e[1], e[2])
    }

    /// This step's error of the finite-difference velocity, m/s (zero at the first step).
    pub(super) fn velocity_error(&self) -> Vec3 {
        let (e, p) = (self.process.value(0), self.previous);
        Vec3::new(e[0] - p[0], e[1] - p[1], e[2] - p[2]) / self.dt
    }

    /// Advance to the next step.
    pub(super) fn advance(&mut self) {
        self.previous = self.process.value(0);
        self.process.step(&mut self.rng);
    }
}

#[cfg(test)]
#[path = "fidelity_tests.rs"]
mod tests;
