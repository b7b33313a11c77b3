//! The formation request's search settings checked before anything runs: bounds, weights, limits,
//! the controller's fixed parts, the budget against the solver's minimum, the ensemble. Every
//! error names the field.

use super::{Bounds, ControllerFamily, FormationRequest, Interval, SolverChoice};
use crate::error::OptimizerError;

/// Check the request's search settings.
pub(super) fn validate_request(r: &FormationRequest) -> Result<(), OptimizerError> {
    validate_bounds(&r.bounds)?;
    if let Some(e) = &r.ensemble {
        e.validate()?;
    }
    let w = &r.weights;
    let weights = [
        ("weights.rms", w.rms),
        ("weights.max", w.max),
        ("weights.accel", w.accel),
        ("weights.speed", w.speed),
        ("weights.separation", w.separation),
        ("weights.overshoot", w.overshoot),
    ];
    for (field, value) in weights {
        if !(value.is_finite() && value >= 0.0) {
            return Err(OptimizerError::InvalidSetting { field, value, requirement: "finite and >= 0" });
        }
    }
    if weights.iter().all(|(_, v)| *v == 0.0) {
        return Err(OptimizerError::InvalidSetting {
            field: "weights",
            value: 0.0,
            requirement: "at least one weight > 0",
        });
    }
    let l = &r.limits;
    for (field, value) in [
        ("limits.accel_fraction", l.accel_fraction),
        ("limits.speed_fraction", l.speed_fraction),
        ("limits.d_min", l.d_min),
    ] {
        positive(field, value)?;
    }
    match r.controller {
        ControllerFamily::Impedance { mass, .. } => positive("controller.mass", mass)?,
        ControllerFamily::Apf { k_rep, d0 } => {
            positive("controller.d0", d0)?;
            if !(k_rep.is_finite() && k_rep >= 0.0) {
                return Err(OptimizerError::InvalidSetting {
                    field: "controller.k_rep",
                    value: k_rep,
                    requirement: "finite and >= 0",
                });
            }
        }
    }
    let b = &r.budget;
    if b.starts == 0 {
        return Err(OptimizerError::EmptyBudget { field: "budget.starts", value: 0, minimum: 1 });
    }
    let per_start = match r.solver {
        SolverChoice::NelderMead { sd_tolerance } => {
            positive("solver.sd_tolerance", sd_tolerance)?;
            // The initial simplex alone takes three evaluations.
            4
        }
        SolverChoice::ParticleSwarm { particles } => {
            if particles < 2 {
                return Err(OptimizerError::EmptyBudget {
                    field: "solver.particles",
                    value: particles,
                    minimum: 2,
                });
            }
            particles
        }
    };
    let minimum = per_start * b.starts;
    if b.max_evaluations < minimum {
        return Err(OptimizerError::EmptyBudget {
            field: "budget.max_evaluations",
            value: b.max_evaluations,
            minimum,
        });
    }
    if b.reference_evaluations > 0 && b.reference_evaluations < 3 {
        return Err(OptimizerError::EmptyBudget {
            field: "budget.reference_evaluations",
            value: b.reference_evaluations,
            minimum: 3,
        });
    }
    Ok(())
}

fn validate_bounds(b: &Bounds) -> Result<(), OptimizerError> {
    let cases = [
        ("omega_n", b.omega_n, true),
        ("kv", b.kv, false),
        ("k_att", b.k_att, true),
        ("apf_v_max", b.apf_v_max, true),
    ];
    for (variable, Interval { lo, hi }, must_be_positive) in cases {
        let requirement = if !(lo.is_finite() && hi.is_finite()) {
            Some("finite")
        } else if lo >= hi {
            Some("lo < hi")
        } else if must_be_positive && lo <= 0.0 {
            Some("lo > 0")
        } else {
            None
        };
        if let Some(requirement) = requirement {
            return Err(OptimizerError::InvalidBounds { variable, lo, hi, requirement });
        }
    }
    Ok(())
}

fn positive(field: &'static str, value: f64) -> Result<(), OptimizerError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(OptimizerError::InvalidSetting { field, value, requirement: "finite and > 0" })
    }
}
