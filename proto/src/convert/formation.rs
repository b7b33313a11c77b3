//! Formation tuning: a `TuneFormationRequest` as the optimizer's `FormationRequest` (with the
//! start point, baseline, sweep, safety filter and drone-schedule options beside it) and back
//! ([`to_proto`]), and a `FormationResult` (or a sweep's best candidate) with its verified drone
//! schedule as a `TuneFormationResponse` and back ([`response`]).

mod response;
#[cfg(test)]
mod tests;
mod to_proto;

pub use response::{
    BaselineReport, CandidateReport, FormationReply, drone_schedule_from_proto, drone_schedule_to_proto,
    formation_progress, formation_reply_from_proto, formation_response, impedance_report_from_proto,
    sweep_response,
};
pub(crate) use to_proto::{drone_model_fields, search_to_proto};
pub use to_proto::{
    drone_model_to_proto, formation_call_to_proto, formation_request_to_proto, safety_filter_to_proto,
    swarm_setup_to_proto, topology_to_proto, trajectory_to_proto,
};

use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::topology::{Topology, TopologyKind};
use swarmgear_optimizer::formation::{
    Bounds, Budget, ControllerFamily, FormationRequest, Interval, Limits, SolverChoice, Weights,
};
use swarmgear_optimizer::placement::SafetyFilterSettings;
use swarmgear_optimizer::schedule::{DroneLimits, Geofence};
use swarmgear_optimizer::sweep::{SweepCandidate, SweepRequest};

use super::swarm::{impedance_from_proto, setup, topology};
use super::trajectory::{positive, positive_or, trajectory};
use super::{ConvertError, finite, path, vec3};
use crate::v1;

/// Particles per swarm of `SOLVER_PARTICLE_SWARM` (the wire has no field for it).
pub const WIRE_PARTICLES: usize = 10;

/// Everything a formation-tuning call needs beyond the optimizer's request.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationCall {
    /// The optimizer's request (for a sweep: the base every candidate shares).
    pub request: FormationRequest,
    /// Start point of the first start, (ω_n rad/s, K_v N·s/m); `None` = seeded draws only.
    pub initial: Option<[f64; 2]>,
    /// Parameters simulated beside the result for comparison; `None` = none.
    pub baseline: Option<ImpedanceParams>,
    /// A sweep over topologies and controllers instead of one tuning; `None` = one tuning.
    pub sweep: Option<SweepRequest>,
    /// The QP safety filter in the loop of every evaluation; `None` = none.
    pub safety_filter: Option<SafetyFilterSettings>,
    /// MAVLink system id per follower of the returned schedule.
    pub system_ids: Vec<u8>,
    /// Limits the returned schedule is verified against.
    pub schedule_limits: DroneLimits,
}

/// A `TuneFormationRequest` as a formation-tuning call. The defaults of absent fields are the
/// optimizer's (`Bounds`, `Weights`, `Limits`, `Budget` defaults), as the proto comments state.
pub fn formation_request(r: &v1::TuneFormationRequest) -> Result<FormationCall, ConvertError> {
    let leader = trajectory("leader", r.leader.as_ref())?;
    let s = setup("swarm", r.swarm.as_ref())?;
    let followers = s.topology.followers();
    let default_tuning = v1::FormationTuning::default();
    let t = r.tuning.as_ref().unwrap_or(&default_tuning);
    let mass = positive_or("tuning.mass_kg", t.mass_kg, 1.9)?;
    let topology = s.topology.clone();
    let dl = Limits::default();
    let mut request = FormationRequest {
        leader,
        offsets: s.offsets,
        frame: s.frame,
        controller: ControllerFamily::Impedance { topology: s.topology, mass },
        drone: s.drone,
        fidelity: s.fidelity,
        ensemble: t
            .ensemble
            .as_ref()
            .map(|e| super::fidelity::ensemble_from_proto("tuning.ensemble", e))
            .transpose()?,
        dt: s.dt,
        bounds: bounds("tuning.bounds", t.bounds.as_ref())?,
        weights: weights("tuning.weights", t.weights.as_ref())?,
        limits: Limits {
            d_min: positive_or("tuning.min_separation_m", t.min_separation_m, dl.d_min)?,
            accel_fraction: limit_fraction(
                "tuning.accel_limit_fraction",
                t.accel_limit_fraction,
                dl.accel_fraction,
            )?,
            speed_fraction: limit_fraction(
                "tuning.speed_limit_fraction",
                t.speed_limit_fraction,
                dl.speed_fraction,
            )?,
        },
        budget: budget("tuning.budget", t.budget.as_ref())?,
        solver: solver("tuning.budget.solver", t.budget.as_ref())?,
        seed: r.seed,
    };
    if let Some(n) = t.reference_evaluations {
        request.budget.reference_evaluations = n as usize;
    }
    request.validate().map_err(|e| ConvertError::invalid("tuning", e))?;
    request.fidelity.validate(followers).map_err(|e| ConvertError::invalid("swarm.fidelity", e))?;
    let sweep =
        t.sweep.as_ref().map(|sw| sweep("tuning.sweep", sw, &request, &topology, mass)).transpose()?;
    if sweep.is_some() && request.ensemble.is_some() {
        return Err(ConvertError::invalid(
            "tuning.ensemble",
            "a robust tuning applies to one tuning, not to a sweep's candidates",
        ));
    }
    let initial = match (&t.initial, &sweep) {
        (Some(_), Some(_)) => {
            return Err(ConvertError::invalid(
                "tuning.initial",
                "a start point applies to one tuning, not to a sweep's candidates",
            ));
        }
        (Some(p), None) => Some(initial("tuning.initial", p, &request.bounds)?),
        (None, _) => None,
    };
    let baseline = t.baseline.as_ref().map(|p| impedance_from_proto("tuning.baseline", p)).transpose()?;
    let (system_ids, schedule_limits) = drone_limits("schedule", r.schedule.as_ref(), followers, s.dt)?;
    Ok(FormationCall {
        request,
        initial,
        baseline,
        sweep,
        safety_filter: s.safety_filter,
        system_ids,
        schedule_limits,
    })
}

/// The label of a sweep's impedance candidate: the preset's name, else `edges<index>`.
pub fn candidate_name(topology: &Topology, index: usize) -> String {
    match topology.kind() {
        TopologyKind::Star => "star".to_owned(),
        TopologyKind::Ring => "ring".to_owned(),
        TopologyKind::Tree => "tree".to_owned(),
        TopologyKind::Custom => format!("edges{index}"),
    }
}

/// The first start's point (ω_n = sqrt(K/M), K_v), which must lie within the bounds.
fn initial(field: &str, p: &v1::ImpedanceParams, b: &Bounds) -> Result<[f64; 2], ConvertError> {
    let m = positive(&path(field, "mass_kg"), p.mass_kg)?;
    let k = positive(&path(field, "stiffness_n_m"), p.stiffness_n_m)?;
    let kv = finite(&path(field, "velocity_gain_n_s_m"), p.velocity_gain_n_s_m)?;
    let omega_n = (k / m).sqrt();
    if !(b.omega_n.lo <= omega_n && omega_n <= b.omega_n.hi) {
        return Err(ConvertError::invalid(
            path(field, "stiffness_n_m"),
            format!(
                "ω_n = sqrt(K/M) = {omega_n} rad/s is outside the bounds [{}, {}]",
                b.omega_n.lo, b.omega_n.hi
            ),
        ));
    }
    if !(b.kv.lo <= kv && kv <= b.kv.hi) {
        return Err(ConvertError::invalid(
            path(field, "velocity_gain_n_s_m"),
            format!("{kv} is outside the bounds [{}, {}]", b.kv.lo, b.kv.hi),
        ));
    }
    Ok([omega_n, kv])
}

/// The sweep's candidates: every topology (default the request's) for IMPEDANCE, one for APF.
fn sweep(
    field: &str,
    sw: &v1::FormationSweep,
    base: &FormationRequest,
    request_topology: &Topology,
    mass: f64,
) -> Result<SweepRequest, ConvertError> {
    let topologies: Vec<(Topology, usize)> = if sw.topologies.is_empty() {
        vec![(request_topology.clone(), 0)]
    } else {
        sw.topologies
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let f = format!("{field}.topologies[{i}]");
                let topo = topology(&f, Some(t))?;
                if topo.followers() != request_topology.followers() {
                    return Err(ConvertError::invalid(
                        f,
                        format!(
                            "has {} followers; the swarm has {}",
                            topo.followers(),
                            request_topology.followers()
                        ),
                    ));
                }
                Ok((topo, i))
            })
            .collect::<Result<_, _>>()?
    };
    let apf = swarmgear_model::apf::ApfParams::default();
    let k_rep = sw.apf_repulsion_gain_m3_s.unwrap_or(apf.k_rep);
    if !(k_rep.is_finite() && k_rep >= 0.0) {
        return Err(ConvertError::invalid(
            path(field, "apf_repulsion_gain_m3_s"),
            format!("must be >= 0, got {k_rep}"),
        ));
    }
    let d0 = positive_or(&path(field, "apf_repulsion_range_m"), sw.apf_repulsion_range_m, apf.d0)?;
    let controllers = if sw.controllers.is_empty() {
        vec![v1::ControllerKind::Impedance as i32]
    } else {
        sw.controllers.clone()
    };
    let mut candidates = Vec::new();
    for (i, &c) in controllers.iter().enumerate() {
        let f = format!("{field}.controllers[{i}]");
        if controllers[..i].contains(&c) {
            return Err(ConvertError::invalid(f, "is listed twice"));
        }
        match v1::ControllerKind::try_from(c) {
            Ok(v1::ControllerKind::Impedance) => {
                candidates.extend(topologies.iter().map(|(t, k)| SweepCandidate {
                    name: candidate_name(t, *k),
                    controller: ControllerFamily::Impedance { topology: t.clone(), mass },
                }));
            }
            Ok(v1::ControllerKind::Apf) => candidates.push(SweepCandidate {
                name: "apf".to_owned(),
                controller: ControllerFamily::Apf { k_rep, d0 },
            }),
            _ => return Err(ConvertError::invalid(f, format!("must be IMPEDANCE or APF, got {c}"))),
        }
    }
    let sweep = SweepRequest { base: base.clone(), candidates };
    for c in &sweep.candidates {
        FormationRequest { controller: c.controller.clone(), ..base.clone() }
            .validate()
            .map_err(|e| ConvertError::invalid(field, format!("candidate {}: {e}", c.name)))?;
    }
    Ok(sweep)
}

/// The schedule options: system ids (default 1..=n) and the limits the schedule must keep.
/// The setpoint period must be the control period (resampling is not supported).
pub fn drone_limits(
    field: &str,
    o: Option<&v1::DroneScheduleOptions>,
    followers: usize,
    control_period_s: f64,
) -> Result<(Vec<u8>, DroneLimits), ConvertError> {
    let default = v1::DroneScheduleOptions::default();
    let o = o.unwrap_or(&default);
    let ids: Vec<u8> = if o.system_ids.is_empty() {
        (1..=followers)
            .map(|i| {
                u8::try_from(i)
                    .map_err(|_| ConvertError::invalid(path(field, "system_ids"), "more than 255 followers"))
            })
            .collect::<Result<_, _>>()?
    } else {
        if o.system_ids.len() != followers {
            return Err(ConvertError::invalid(
                path(field, "system_ids"),
                format!("needs one id per follower ({followers}), got {}", o.system_ids.len()),
            ));
        }
        o.system_ids
            .iter()
            .enumerate()
            .map(|(i, &id)| match u8::try_from(id) {
                Ok(v) if v >= 1 => Ok(v),
                _ => Err(ConvertError::invalid(
                    format!("{field}.system_ids[{i}]"),
                    format!("must be in 1..=255, got {id}"),
                )),
            })
            .collect::<Result<_, _>>()?
    };
    if let Some(p) = o.period_s {
        let p = positive(&path(field, "period_s"), p)?;
        if (p - control_period_s).abs() > 1e-9 * control_period_s {
            return Err(ConvertError::unsupported(
                path(field, "period_s"),
                format!("the setpoint period must equal the control period {control_period_s} s, got {p}"),
            ));
        }
    }
    let d = DroneLimits::default();
    let geofence = match &o.geofence {
        Some(b) => {
            let f = path(field, "geofence");
            let lo = vec3(&path(&f, "min"), b.min.as_ref())?;
            let hi = vec3(&path(&f, "max"), b.max.as_ref())?;
            if (0..3).any(|i| lo[i] > hi[i]) {
                return Err(ConvertError::invalid(path(&f, "max"), "every component must be >= min's"));
            }
            Some(Geofence { min: [lo.x, lo.y, lo.z], max: [hi.x, hi.y, hi.z] })
        }
        None => None,
    };
    let limits = DroneLimits {
        min_separation_m: positive_or(
            &path(field, "min_separation_m"),
            o.min_separation_m,
            d.min_separation_m,
        )?,
        max_speed_m_s: positive_or(&path(field, "max_speed_m_s"), o.max_speed_m_s, d.max_speed_m_s)?,
        geofence,
    };
    Ok((ids, limits))
}

fn interval(field: &str, r: Option<&v1::Range>, default: Interval) -> Result<Interval, ConvertError> {
    let Some(r) = r else { return Ok(default) };
    let lo = finite(&path(field, "min"), r.min)?;
    let hi = finite(&path(field, "max"), r.max)?;
    if lo >= hi {
        return Err(ConvertError::invalid(field, format!("min {lo} must be < max {hi}")));
    }
    Ok(Interval::new(lo, hi))
}

fn bounds(field: &str, b: Option<&v1::FormationBounds>) -> Result<Bounds, ConvertError> {
    let d = Bounds::default();
    let Some(b) = b else { return Ok(d) };
    let positive_interval = |name: &str, r: Option<&v1::Range>, default: Interval| {
        let i = interval(&path(field, name), r, default)?;
        if i.lo <= 0.0 {
            return Err(ConvertError::invalid(
                format!("{field}.{name}.min"),
                format!("must be > 0, got {}", i.lo),
            ));
        }
        Ok(i)
    };
    Ok(Bounds {
        omega_n: positive_interval("omega_n_rad_s", b.omega_n_rad_s.as_ref(), d.omega_n)?,
        kv: interval(&path(field, "velocity_gain_n_s_m"), b.velocity_gain_n_s_m.as_ref(), d.kv)?,
        k_att: positive_interval("attraction_gain_1_s", b.attraction_gain_1_s.as_ref(), d.k_att)?,
        apf_v_max: positive_interval("apf_v_max_m_s", b.apf_v_max_m_s.as_ref(), d.apf_v_max)?,
    })
}

fn weights(field: &str, w: Option<&v1::FormationWeights>) -> Result<Weights, ConvertError> {
    let d = Weights::default();
    let Some(w) = w else { return Ok(d) };
    let get = |name: &str, v: Option<f64>, default: f64| {
        let v = v.unwrap_or(default);
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(ConvertError::invalid(path(field, name), format!("must be >= 0, got {v}")))
        }
    };
    let weights = Weights {
        rms: get("rms_error", w.rms_error, d.rms)?,
        max: get("max_error", w.max_error, d.max)?,
        speed: get("speed_excess", w.speed_excess, d.speed)?,
        accel: get("accel_excess", w.accel_excess, d.accel)?,
        separation: get("separation", w.separation, d.separation)?,
        overshoot: get("overshoot", w.overshoot, d.overshoot)?,
    };
    let all = [weights.rms, weights.max, weights.speed, weights.accel, weights.separation, weights.overshoot];
    if all.iter().all(|&v| v == 0.0) {
        return Err(ConvertError::invalid(field, "at least one weight must be > 0"));
    }
    Ok(weights)
}

/// A fraction of a drone limit the tuned setpoints may use: in [0.01, 2] (below 1 % every
/// setpoint is an excess and the objective is not finite; above twice the limit it bounds nothing).
fn limit_fraction(field: &str, v: Option<f64>, default: f64) -> Result<f64, ConvertError> {
    let v = v.unwrap_or(default);
    if v.is_finite() && (0.01..=2.0).contains(&v) {
        Ok(v)
    } else {
        Err(ConvertError::invalid(field, format!("must be in [0.01, 2], got {v}")))
    }
}

fn budget(field: &str, b: Option<&v1::Budget>) -> Result<Budget, ConvertError> {
    let d = Budget::default();
    let Some(b) = b else { return Ok(d) };
    let evaluations = b.evaluations.map_or(d.max_evaluations, |v| v as usize);
    let starts = b.starts.map_or(d.starts, |v| v as usize);
    if starts == 0 {
        return Err(ConvertError::invalid(path(field, "starts"), "must be >= 1"));
    }
    if evaluations < 4 * starts {
        return Err(ConvertError::invalid(
            path(field, "evaluations"),
            format!("needs at least 4 per start ({} for {starts} starts), got {evaluations}", 4 * starts),
        ));
    }
    Ok(Budget { max_evaluations: evaluations, starts, reference_evaluations: d.reference_evaluations })
}

fn solver(field: &str, b: Option<&v1::Budget>) -> Result<SolverChoice, ConvertError> {
    match b.map(|b| v1::Solver::try_from(b.solver)) {
        None | Some(Ok(v1::Solver::Unspecified | v1::Solver::NelderMead)) => Ok(SolverChoice::default()),
        Some(Ok(v1::Solver::ParticleSwarm)) => Ok(SolverChoice::ParticleSwarm { particles: WIRE_PARTICLES }),
        Some(Err(_)) => Err(ConvertError::invalid(field, "unknown solver")),
    }
}
