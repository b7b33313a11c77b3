//! The hook through which a per-step command filter (the optimizer's QP safety filter) rewrites the
//! followers' setpoints inside the swarm simulator, so tuning can run with the filter in the loop.

use crate::Vec3;

/// What a filter sees at one control step. Slices are indexed by follower (0-based, leader excluded).
#[derive(Debug, Clone, Copy)]
pub struct FilterContext<'a> {
    /// Simulation time of this step, s.
    pub t: f64,
    /// Control period, s.
    pub dt: f64,
    /// The leader's position now, m.
    pub leader_position: Vec3,
    /// Each follower's measured position now, m.
    pub positions: &'a [Vec3],
    /// Each follower's measured velocity now, m/s.
    pub velocities: &'a [Vec3],
    /// Each follower's position setpoint of the previous step, m (equal to `positions` at t = 0).
    pub previous_setpoints: &'a [Vec3],
}

/// Why a filter could not produce commands for a step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// The constraints of the step admit no solution; `constraint_set` names which set failed.
    #[error("command filter infeasible at t = {t:.3} s: {constraint_set}")]
    Infeasible { t: f64, constraint_set: String },
    /// The solver gave up for another reason (iteration limit, numerical trouble).
    #[error("command filter failed at t = {t:.3} s: {reason}")]
    Solver { t: f64, reason: String },
}

/// A per-step rewrite of the followers' position setpoints.
///
/// The swarm simulator calls [`CommandFilter::filter`] once per control step, after the controller
/// (impedance or APF) produced its nominal setpoints and before the drones see them. The filter may
/// keep state between steps (it gets `&mut self`); a simulator resets nothing on its behalf.
pub trait CommandFilter {
    /// Replace `setpoints` (nominal on entry, one per follower) by the filtered ones.
    fn filter(&mut self, ctx: &FilterContext<'_>, setpoints: &mut [Vec3]) -> Result<(), FilterError>;

    /// Whether [`CommandFilter::filter`] never changes anything, so the simulator may skip building
    /// its context and calling it (it then keeps its state in per-axis arrays throughout). Default
    /// false; only return true for a filter that is a no-op on every input.
    fn passes_through(&self) -> bool {
        false
    }
}

/// The filter that changes nothing: the simulator's default.
#[derive(Debug, Clone, Copy, Default)]
pub struct PassThrough;

impl CommandFilter for PassThrough {
    fn filter(&mut self, _ctx: &FilterContext<'_>, _setpoints: &mut [Vec3]) -> Result<(), FilterError> {
        Ok(())
    }

    fn passes_through(&self) -> bool {
        true
    }
}
