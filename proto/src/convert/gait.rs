//! Gait tuning on the wire: a `TuneGaitRequest` as the optimizer's `GaitTuningRequest` (and the
//! servo-schedule limits beside it) and back; the results side is in [`response`].

mod response;

pub use response::{
    gait_objective, gait_progress, gait_response, gait_result_from_proto, servo_schedule_from_proto,
    servo_schedule_to_proto,
};

use swarmgear_model::gait::GaitType;
use swarmgear_optimizer::gait_tuning::{Bound, GaitBounds, GaitTuningError, GaitTuningRequest};
use swarmgear_optimizer::schedule::ServoLimits;

use super::robot::{gait_params, gait_params_to_proto, walk_scenario, walk_scenario_to_proto};
use super::{ConvertError, finite, path};
use crate::v1;

/// Everything a gait-tuning call needs.
#[derive(Debug, Clone, PartialEq)]
pub struct GaitCall {
    /// The optimizer's request.
    pub request: GaitTuningRequest,
    /// Limits the returned servo schedule is verified against.
    pub schedule_limits: ServoLimits,
}

/// Trials per evaluation when the walk does not say (the optimizer's default).
const DEFAULT_TRIALS: usize = 4;

/// A `TuneGaitRequest` as a gait-tuning call.
pub fn gait_request(r: &v1::TuneGaitRequest) -> Result<GaitCall, ConvertError> {
    let request = gait_tuning("walk", r.walk.as_ref(), "tuning", r.tuning.as_ref(), r.seed)?;
    let schedule_limits = servo_limits("schedule", r.schedule.as_ref())?;
    Ok(GaitCall { request, schedule_limits })
}

/// A gait-tuning call on the wire (domain → wire; what a remote client sends).
pub fn gait_request_to_proto(call: &GaitCall) -> Result<v1::TuneGaitRequest, ConvertError> {
    let (walk, tuning) = gait_tuning_to_proto(&call.request)?;
    Ok(v1::TuneGaitRequest {
        walk: Some(walk),
        tuning: Some(tuning),
        seed: call.request.seed,
        schedule: Some(servo_limits_to_proto(&call.schedule_limits)),
    })
}

/// The walk and gait-tuning parts of a request as the optimizer's request; field paths start
/// with `walk_field` and `tuning_field`.
pub fn gait_tuning(
    walk_field: &str,
    walk: Option<&v1::WalkScenario>,
    tuning_field: &str,
    tuning: Option<&v1::GaitTuning>,
    seed: u64,
) -> Result<GaitTuningRequest, ConvertError> {
    let w = walk_scenario(walk_field, walk)?;
    let default_tuning = v1::GaitTuning::default();
    let t = tuning.unwrap_or(&default_tuning);
    let tf = |name: &str| path(tuning_field, name);
    let d = GaitTuningRequest::default();
    let mut gaits = Vec::new();
    for (k, &g) in t.gait_types.iter().enumerate() {
        let gait = match v1::GaitType::try_from(g) {
            Ok(v1::GaitType::Trot) => GaitType::Type1,
            Ok(v1::GaitType::ShoulderStep) => GaitType::Type2,
            _ => {
                return Err(ConvertError::invalid(
                    format!("{}[{k}]", tf("gait_types")),
                    "must be TROT or SHOULDER_STEP",
                ));
            }
        };
        if gaits.contains(&gait) {
            return Err(ConvertError::invalid(format!("{}[{k}]", tf("gait_types")), "is listed twice"));
        }
        gaits.push(gait);
    }
    if gaits.is_empty() {
        gaits = d.gaits.clone();
    }
    if t.initial.is_some() {
        return Err(ConvertError::unsupported(tf("initial"), "the optimizer draws its own start points"));
    }
    if t.baseline.is_some() {
        return Err(ConvertError::unsupported(
            tf("baseline"),
            "the baseline is the paper's best on the shoulder-step base",
        ));
    }
    let base = |name: &str, g: Option<&v1::GaitParams>, want: GaitType, default| match g {
        None => Ok(default),
        Some(g) => {
            let p = gait_params(&tf(name), g, &w.walker.robot, w.distance_m)?;
            if p.gait == want {
                Ok(p)
            } else {
                Err(ConvertError::invalid(path(&tf(name), "type"), format!("must be {want:?}")))
            }
        }
    };
    let request = GaitTuningRequest {
        walker: w.walker,
        gaits,
        base_type1: base("base_trot", t.base_trot.as_ref(), GaitType::Type1, d.base_type1)?,
        base_type2: base("base_shoulder_step", t.base_shoulder_step.as_ref(), GaitType::Type2, d.base_type2)?,
        distance_m: w.distance_m,
        trials: w.trials.unwrap_or(DEFAULT_TRIALS),
        bounds: bounds(&tf("bounds"), t.bounds.as_ref())?,
        weights: weights(&tf("weights"), t.weights.as_ref())?,
        budget: budget(tuning_field, t)?,
        seed,
        fidelity: swarmgear_optimizer::gait_tuning::FidelitySettings {
            inner: w.fidelity,
            rerank_top_k: rerank_top_k(tuning_field, t, w.fidelity)?,
            physics: w.physics,
        },
    };
    request.validate().map_err(|e| tuning_error(walk_field, tuning_field, &e))?;
    Ok(request)
}

/// The walk and gait-tuning parts on the wire (every field explicit).
pub fn gait_tuning_to_proto(
    r: &GaitTuningRequest,
) -> Result<(v1::WalkScenario, v1::GaitTuning), ConvertError> {
    let mut walk = walk_scenario_to_proto(&r.walker, r.distance_m, Some(r.trials))?;
    walk.fidelity = super::robot::walker_fidelity_to_proto(r.fidelity.inner);
    walk.physics_friction = super::robot::physics_friction_to_proto("walk.physics", &r.fidelity.physics)?;
    let robot = &r.walker.robot;
    let range = |b: Bound| Some(v1::Range { min: b.min, max: b.max });
    let b = &r.bounds;
    let w = &r.weights;
    let tuning = v1::GaitTuning {
        gait_types: r
            .gaits
            .iter()
            .map(|g| match g {
                GaitType::Type1 => v1::GaitType::Trot as i32,
                GaitType::Type2 => v1::GaitType::ShoulderStep as i32,
            })
            .collect(),
        bounds: Some(v1::GaitBounds {
            beta_init_rad: range(b.beta_init_rad),
            stroke_m: None,
            alpha_max_rad: range(b.alpha_max_rad),
            swing_height_m: range(b.swing_height_m),
            servo_speed_rad_s: range(b.servo_speed_rad_s),
            command_period_s: range(b.command_period_s),
            stroke_fraction: range(b.stroke_fraction),
            spiral_compression: range(b.spiral_compression),
        }),
        weights: Some(v1::GaitWeights {
            mean_crosstrack: Some(w.mean_crosstrack_per_m),
            max_crosstrack: Some(w.max_crosstrack_per_m),
            yaw_deviation: Some(w.yaw_std_per_rad),
            time_per_metre: Some(w.time_per_metre_per_s_m),
            torque_excess: None,
        }),
        budget: Some(v1::Budget {
            evaluations: Some(u32::try_from(r.budget.max_evaluations).unwrap_or(u32::MAX)),
            starts: Some(u32::try_from(r.budget.starts).unwrap_or(u32::MAX)),
            solver: v1::Solver::NelderMead as i32,
        }),
        initial: None,
        baseline: None,
        base_trot: Some(gait_params_to_proto(&r.base_type1, robot)),
        base_shoulder_step: Some(gait_params_to_proto(&r.base_type2, robot)),
        sd_tolerance: Some(r.budget.sd_tolerance),
        initial_step: Some(r.budget.initial_step),
        physics_rerank_top_k: Some(u32::try_from(r.fidelity.rerank_top_k).unwrap_or(u32::MAX)),
    };
    Ok((walk, tuning))
}

/// `physics_rerank_top_k`: at most 64, and only over a kinematic search.
fn rerank_top_k(
    tuning_field: &str,
    t: &v1::GaitTuning,
    inner: swarmgear_optimizer::gait_tuning::WalkerFidelity,
) -> Result<usize, ConvertError> {
    let field = path(tuning_field, "physics_rerank_top_k");
    match t.physics_rerank_top_k.unwrap_or(0) {
        0 => Ok(0),
        k if k > 64 => Err(ConvertError::invalid(field, format!("must be in 0..=64, got {k}"))),
        _ if inner == swarmgear_optimizer::gait_tuning::WalkerFidelity::Physics => {
            Err(ConvertError::invalid(
                field,
                "re-ranks a kinematic search; the walk's fidelity is already PHYSICS",
            ))
        }
        k => Ok(k as usize),
    }
}

/// The servo-schedule options (absent = the defaults 0.8 and 1.0).
pub fn servo_limits(field: &str, o: Option<&v1::ServoScheduleOptions>) -> Result<ServoLimits, ConvertError> {
    let d = ServoLimits::default();
    let Some(o) = o else { return Ok(d) };
    let fraction = |name: &str, v: Option<f64>, default: f64| match v {
        None => Ok(default),
        Some(v) if v.is_finite() && v > 0.0 && v <= 1.0 => Ok(v),
        Some(v) => Err(ConvertError::invalid(path(field, name), format!("must be in (0, 1], got {v}"))),
    };
    Ok(ServoLimits {
        torque_margin: fraction("torque_margin", o.torque_margin, d.torque_margin)?,
        speed_margin: fraction("speed_margin", o.speed_margin, d.speed_margin)?,
    })
}

/// Servo-schedule limits on the wire.
pub fn servo_limits_to_proto(l: &ServoLimits) -> v1::ServoScheduleOptions {
    v1::ServoScheduleOptions { torque_margin: Some(l.torque_margin), speed_margin: Some(l.speed_margin) }
}

fn bounds(field: &str, b: Option<&v1::GaitBounds>) -> Result<GaitBounds, ConvertError> {
    let mut out = GaitBounds::default();
    let Some(b) = b else { return Ok(out) };
    if b.stroke_m.is_some() {
        return Err(ConvertError::unsupported(
            path(field, "stroke_m"),
            "the tuner bounds the stroke as stroke_fraction",
        ));
    }
    for (name, r, slot) in [
        ("beta_init_rad", &b.beta_init_rad, &mut out.beta_init_rad),
        ("alpha_max_rad", &b.alpha_max_rad, &mut out.alpha_max_rad),
        ("swing_height_m", &b.swing_height_m, &mut out.swing_height_m),
        ("servo_speed_rad_s", &b.servo_speed_rad_s, &mut out.servo_speed_rad_s),
        ("command_period_s", &b.command_period_s, &mut out.command_period_s),
        ("stroke_fraction", &b.stroke_fraction, &mut out.stroke_fraction),
        ("spiral_compression", &b.spiral_compression, &mut out.spiral_compression),
    ] {
        if let Some(r) = r {
            let f = path(field, name);
            let lo = finite(&path(&f, "min"), r.min)?;
            let hi = finite(&path(&f, "max"), r.max)?;
            if lo >= hi {
                return Err(ConvertError::invalid(f, format!("min {lo} must be < max {hi}")));
            }
            *slot = Bound::new(lo, hi);
        }
    }
    Ok(out)
}

fn weights(
    field: &str,
    w: Option<&v1::GaitWeights>,
) -> Result<swarmgear_optimizer::gait_tuning::GaitWeights, ConvertError> {
    let mut out = swarmgear_optimizer::gait_tuning::GaitWeights::default();
    let Some(w) = w else { return Ok(out) };
    if w.torque_excess.is_some() {
        return Err(ConvertError::unsupported(
            path(field, "torque_excess"),
            "torque is a hard constraint of the tuner, not a penalty",
        ));
    }
    for (name, v, slot) in [
        ("mean_crosstrack", w.mean_crosstrack, &mut out.mean_crosstrack_per_m),
        ("max_crosstrack", w.max_crosstrack, &mut out.max_crosstrack_per_m),
        ("yaw_deviation", w.yaw_deviation, &mut out.yaw_std_per_rad),
        ("time_per_metre", w.time_per_metre, &mut out.time_per_metre_per_s_m),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConvertError::invalid(
                    path(field, name),
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
            *slot = v;
        }
    }
    Ok(out)
}

fn budget(
    field: &str,
    t: &v1::GaitTuning,
) -> Result<swarmgear_optimizer::gait_tuning::GaitBudget, ConvertError> {
    let mut out = swarmgear_optimizer::gait_tuning::GaitBudget::default();
    if let Some(b) = &t.budget {
        let bf = path(field, "budget");
        match v1::Solver::try_from(b.solver) {
            Ok(v1::Solver::Unspecified | v1::Solver::NelderMead) => {}
            Ok(v1::Solver::ParticleSwarm) => {
                return Err(ConvertError::unsupported(
                    path(&bf, "solver"),
                    "the gait tuner runs Nelder–Mead only",
                ));
            }
            Err(_) => return Err(ConvertError::invalid(path(&bf, "solver"), "unknown solver")),
        }
        out.max_evaluations = b.evaluations.map_or(out.max_evaluations, |v| v as usize);
        out.starts = b.starts.map_or(out.starts, |v| v as usize);
    }
    for (name, v, slot) in [
        ("sd_tolerance", t.sd_tolerance, &mut out.sd_tolerance),
        ("initial_step", t.initial_step, &mut out.initial_step),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConvertError::invalid(
                    path(field, name),
                    format!("must be finite and > 0, got {v}"),
                ));
            }
            *slot = v;
        }
    }
    Ok(out)
}

/// The optimizer's validation error on the request's field.
fn tuning_error(walk: &str, tuning: &str, e: &GaitTuningError) -> ConvertError {
    let field = match e {
        GaitTuningError::InvalidBound { name, .. } => path(&path(tuning, "bounds"), name),
        GaitTuningError::InvalidSetting { field, .. } => match *field {
            "budget.max_evaluations" => path(tuning, "budget.evaluations"),
            "budget.starts" => path(tuning, "budget.starts"),
            "budget.sd_tolerance" => path(tuning, "sd_tolerance"),
            "budget.initial_step" => path(tuning, "initial_step"),
            "trials" => path(walk, "trials"),
            "distance_m" => path(walk, "distance_m"),
            _ => path(tuning, "weights"),
        },
        GaitTuningError::NoGaits => path(tuning, "gait_types"),
        GaitTuningError::BaseGait { gait: GaitType::Type1, .. } => path(tuning, "base_trot"),
        GaitTuningError::BaseGait { gait: GaitType::Type2, .. } => path(tuning, "base_shoulder_step"),
        GaitTuningError::Walker(_) => path(walk, "robot"),
    };
    ConvertError::invalid(field, e)
}

#[cfg(test)]
mod tests {
    use swarmgear_optimizer::gait_tuning::GaitBudget;

    use super::*;

    fn request() -> GaitTuningRequest {
        let mut r = GaitTuningRequest {
            gaits: vec![GaitType::Type2],
            trials: 2,
            distance_m: 0.8,
            seed: 11,
            budget: GaitBudget { max_evaluations: 12, starts: 1, sd_tolerance: 1e-4, initial_step: 0.5 },
            ..GaitTuningRequest::default()
        };
        r.bounds.beta_init_rad = Bound::new(0.6, 0.9);
        r.weights.time_per_metre_per_s_m = 0.05;
        r.base_type2.type2.dwell_s = 0.2;
        r
    }

    #[test]
    fn requests_round_trip_exactly() {
        let call = GaitCall {
            request: request(),
            schedule_limits: ServoLimits { torque_margin: 0.7, speed_margin: 0.9 },
        };
        let wire = gait_request_to_proto(&call).expect("carried");
        assert_eq!(gait_request(&wire).expect("converts"), call);
        let defaults = gait_request(&v1::TuneGaitRequest::default()).expect("defaults");
        assert_eq!(defaults.request, GaitTuningRequest::default());
        assert_eq!(defaults.schedule_limits, ServoLimits::default());
        // The multi-fidelity settings: a re-ranking over a kinematic search on a slippery floor,
        // and the physics walker as the inner loop.
        let mut multi = call.clone();
        multi.request.fidelity.rerank_top_k = 5;
        multi.request.fidelity.physics =
            swarmgear_physics::PhysicsParams { friction: 0.3, ..Default::default() };
        assert_eq!(gait_request(&gait_request_to_proto(&multi).expect("carried")).expect("converts"), multi);
        let mut inner = call.clone();
        inner.request.fidelity.inner = swarmgear_optimizer::gait_tuning::WalkerFidelity::Physics;
        assert_eq!(gait_request(&gait_request_to_proto(&inner).expect("carried")).expect("converts"), inner);
        // Physics parameters the wire does not carry are refused, not dropped.
        let mut coarse = call.clone();
        coarse.request.fidelity.physics.max_dt_s = 0.002;
        assert_eq!(gait_request_to_proto(&coarse).expect_err("not carried").field(), "walk.physics");
    }

    #[test]
    fn bad_tuning_fields_are_named() {
        let call = GaitCall { request: request(), schedule_limits: ServoLimits::default() };
        let wire = gait_request_to_proto(&call).expect("carried");
        let with = |f: &dyn Fn(&mut v1::TuneGaitRequest)| {
            let mut w = wire.clone();
            f(&mut w);
            gait_request(&w).expect_err("bad").field().to_owned()
        };
        let t = |w: &mut v1::TuneGaitRequest| w.tuning.get_or_insert_with(Default::default).clone();
        assert_eq!(
            with(&|w| {
                let mut g = t(w);
                g.bounds.get_or_insert_with(Default::default).beta_init_rad =
                    Some(v1::Range { min: 0.9, max: 0.5 });
                w.tuning = Some(g);
            }),
            "tuning.bounds.beta_init_rad"
        );
        assert_eq!(
            with(&|w| {
                let mut g = t(w);
                g.bounds.get_or_insert_with(Default::default).beta_init_rad =
                    Some(v1::Range { min: 0.01, max: 0.5 });
                w.tuning = Some(g);
            }),
            "tuning.bounds.beta_init_rad"
        );
        assert_eq!(
            with(&|w| {
                let mut g = t(w);
                g.budget = Some(v1::Budget { evaluations: Some(3), starts: Some(1), solver: 0 });
                w.tuning = Some(g);
            }),
            "tuning.budget.evaluations"
        );
        assert_eq!(
            with(&|w| {
                let mut g = t(w);
                g.gait_types = vec![2, 2];
                w.tuning = Some(g);
            }),
            "tuning.gait_types[1]"
        );
        assert_eq!(
            with(&|w| w.schedule =
                Some(v1::ServoScheduleOptions { torque_margin: Some(0.0), speed_margin: None })),
            "schedule.torque_margin"
        );
        assert_eq!(with(&|w| w.walk.as_mut().into_iter().for_each(|k| k.trials = Some(0))), "walk.trials");
        assert_eq!(
            with(&|w| w.walk.as_mut().into_iter().for_each(|k| k.physics_friction = Some(-0.1))),
            "walk.physics_friction"
        );
        assert_eq!(
            with(&|w| {
                let mut g = t(w);
                g.physics_rerank_top_k = Some(65);
                w.tuning = Some(g);
            }),
            "tuning.physics_rerank_top_k"
        );
        assert_eq!(
            with(&|w| {
                let mut g = t(w);
                g.physics_rerank_top_k = Some(3);
                w.tuning = Some(g);
                w.walk.as_mut().into_iter().for_each(|k| k.fidelity = v1::WalkerFidelity::Physics as i32);
            }),
            "tuning.physics_rerank_top_k"
        );
    }
}
