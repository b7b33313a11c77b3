//! Constrained placement solved as convex QPs / SOCPs with clarabel (SPEC §5): the per-step safety
//! filter that rewrites follower setpoints, formation slot placement and foothold placement.
//!
//! Every problem is assembled in `qp`, the one module that talks to clarabel and checks the
//! problem's dimensions. A solve ends in a [`PlacementOutcome`]: solved (with the solution, the
//! objective and the inequality constraints that are active), infeasible (naming the constraint sets
//! that together admit no solution), or not converged. Bad input is a [`PlacementError`], never a
//! panic.

pub mod footholds;
mod qp;
pub mod safety_filter;
pub mod scenarios;
pub mod slots;

pub use footholds::{
    FootholdPlacement, FootholdProblem, FootholdSettings, LegGeometry, ReachPolygon, SupportCheck,
    place_footholds,
};
pub use safety_filter::{FilterStrategy, SafetyFilter, SafetyFilterSettings, StepReport};
pub use slots::{SlotPlacement, SlotSettings, SlotStrategy, place_slots, place_slots_with};

use serde::{Deserialize, Serialize};

/// A named group of constraint rows; infeasibility and active constraints are reported by set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum ConstraintSet {
    /// Linearised pairwise follower–follower separation.
    Separation,
    /// Linearised separation of each follower from the leader.
    LeaderSeparation,
    /// Per-follower speed bound (second-order cone).
    Speed,
    /// Geofence half-spaces every follower must stay inside.
    Geofence,
    /// Maximum range of each slot from the leader (second-order cone).
    Range,
    /// Keep-out half-spaces for slots.
    KeepOut,
    /// Lower and upper altitude bounds for slots.
    Altitude,
    /// Each foothold inside its leg's polygonal reach region.
    Reach,
    /// Centre of mass inside the support polygon with a margin.
    SupportMargin,
}

/// One inequality constraint that holds with equality at the solution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActiveConstraint {
    /// The set the constraint belongs to.
    pub set: ConstraintSet,
    /// Index of the row (or of the cone, for cone sets) within its set; each problem documents what
    /// the index refers to.
    pub index: usize,
    /// The constraint's Lagrange multiplier (≥ 0): the objective's sensitivity to relaxing it.
    pub multiplier: f64,
}

/// A solved placement problem.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Solved<S> {
    /// The problem-specific solution.
    pub solution: S,
    /// The objective at the solution, in the problem's documented units.
    pub objective: f64,
    /// The inequality constraints that are active at the solution.
    pub active: Vec<ActiveConstraint>,
    /// Interior-point iterations used.
    pub iterations: u32,
    /// `true` when clarabel reached only its reduced accuracy tolerances (`AlmostSolved`).
    pub reduced_accuracy: bool,
}

/// How a placement solve ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum PlacementOutcome<S> {
    /// A solution was found.
    Solved(Solved<S>),
    /// No point satisfies the constraints. `constraint_sets` is an irreducible subset of the sets:
    /// the sets together admit no solution, and dropping any one of them makes the rest feasible.
    Infeasible {
        /// The conflicting constraint sets, in [`ConstraintSet`] order.
        constraint_sets: Vec<ConstraintSet>,
    },
    /// The solver stopped without a solution or an infeasibility certificate.
    NotConverged {
        /// Interior-point iterations used.
        iterations: u32,
        /// The solver's termination status.
        reason: String,
    },
}

impl<S> PlacementOutcome<S> {
    /// The solved result, if any.
    pub fn solved(&self) -> Option<&Solved<S>> {
        match self {
            Self::Solved(s) => Some(s),
            _ => None,
        }
    }
}

/// Bad input to a placement problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlacementError {
    /// A number in the input is NaN or infinite.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Which input.
        what: String,
    },
    /// A setting or input value is outside its valid range.
    #[error("{what} = {} is out of range: {expected}", swarmgear_model::shown::shown(.value))]
    OutOfRange {
        /// Which value.
        what: &'static str,
        /// The value given.
        value: f64,
        /// The valid range.
        expected: &'static str,
    },
    /// Two inputs that must have the same length do not.
    #[error("{what}: got {got} entries, expected {expected}")]
    SizeMismatch {
        /// Which input.
        what: &'static str,
        /// Length given.
        got: usize,
        /// Length required.
        expected: usize,
    },
    /// The problem has nothing to place.
    #[error("empty input: {what}")]
    Empty {
        /// Which input.
        what: &'static str,
    },
    /// Two points coincide, so the separation direction between them is undefined.
    #[error("{what} {i} and {j} coincide; the separation direction is undefined")]
    Coincident {
        /// Which points (template slots, previous setpoints).
        what: &'static str,
        /// First follower.
        i: usize,
        /// Second follower.
        j: usize,
    },
    /// The template packs so many slots within `neighbourhood` of each other that the separation
    /// rows alone would take minutes and gigabytes (the sweep stops counting at the limit).
    #[error(
        "more than {limit} template pairs are closer than neighbourhood = {neighbourhood} m (one \
         separation row each; the largest placement this solves in reasonable time): shrink \
         `neighbourhood` towards d_min or spread the template"
    )]
    TooManyPairs {
        /// [`slots::separation_row_limit`] of the template's size.
        limit: usize,
        /// The neighbourhood radius asked for, m.
        neighbourhood: f64,
    },
    /// A half-space normal has zero length.
    #[error("{what} {index} has a zero normal")]
    ZeroNormal {
        /// Which list of half-spaces.
        what: &'static str,
        /// Index in the list.
        index: usize,
    },
    /// A leg cannot reach the ground at the requested body height.
    #[error("leg {leg}: ground out of reach at body height {body_height} m (reach {reach} m)")]
    GroundOutOfReach {
        /// Leg index.
        leg: usize,
        /// Body height asked for, m.
        body_height: f64,
        /// Full extension l_UA + l_FA minus the margin, m.
        reach: f64,
    },
    /// Clarabel rejected the assembled problem (a bug in the assembly, reported rather than hidden).
    #[error("solver setup failed: {reason}")]
    Solver {
        /// Clarabel's message.
        reason: String,
    },
}

/// A half-space `normal · p ≤ offset` in the world frame (normal need not be unit; it is normalised).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HalfSpace {
    /// Outward normal (points out of the allowed region), dimensionless.
    pub normal: [f64; 3],
    /// Offset, m (after normalising the normal).
    pub offset: f64,
}

impl HalfSpace {
    /// The half-space `normal · p ≤ offset`.
    pub fn new(normal: [f64; 3], offset: f64) -> Self {
        Self { normal, offset }
    }

    /// The unit normal and matching offset; error on a zero or non-finite normal.
    pub(crate) fn normalised(
        &self,
        what: &'static str,
        index: usize,
    ) -> Result<([f64; 3], f64), PlacementError> {
        if !self.normal.iter().all(|v| v.is_finite()) || !self.offset.is_finite() {
            return Err(PlacementError::NonFinite { what: format!("{what} {index}") });
        }
        let norm = self.normal.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-12 {
            return Err(PlacementError::ZeroNormal { what, index });
        }
        Ok((self.normal.map(|v| v / norm), self.offset / norm))
    }
}

/// Interior-point settings shared by every placement problem.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolverSettings {
    /// Maximum interior-point iterations. Default 100.
    pub max_iter: u32,
    /// Absolute and relative duality-gap tolerance. Default 1e-8.
    pub tol_gap: f64,
    /// Primal/dual feasibility tolerance. Default 1e-8.
    pub tol_feas: f64,
    /// A constraint whose slack is at most this is reported active, in the row's units. Default 1e-6.
    pub active_tol: f64,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self { max_iter: 100, tol_gap: 1e-8, tol_feas: 1e-8, active_tol: 1e-6 }
    }
}

impl SolverSettings {
    /// Check every field is in range.
    pub fn validate(&self) -> Result<(), PlacementError> {
        if self.max_iter == 0 {
            return Err(PlacementError::OutOfRange { what: "max_iter", value: 0.0, expected: "≥ 1" });
        }
        for (what, value) in
            [("tol_gap", self.tol_gap), ("tol_feas", self.tol_feas), ("active_tol", self.active_tol)]
        {
            if !(value.is_finite() && value > 0.0 && value < 1.0) {
                return Err(PlacementError::OutOfRange { what, value, expected: "in (0, 1)" });
            }
        }
        Ok(())
    }
}

pub(crate) fn check_positive(what: &'static str, value: f64) -> Result<(), PlacementError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PlacementError::OutOfRange { what, value, expected: "finite and > 0" })
    }
}
