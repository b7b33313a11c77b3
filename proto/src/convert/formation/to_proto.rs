//! Domain → wire of a formation-tuning call: the whole `FormationRequest` (with its start point,
//! baseline, sweep, safety filter and schedule options) as the `TuneFormationRequest` that
//! [`formation_request`](super::formation_request) turns back into the same call.
//!
//! The wire states every value explicitly (leader as samples, topology as a preset or edge list,
//! offsets as a list, every bound, weight and limit), so no server default can change the request.
//! What the wire cannot carry is refused as [`ConvertError::Unsupported`] naming the wire field,
//! never approximated: a Nelder–Mead tolerance or particle count other than the wire's, an APF
//! tuning outside a sweep, a heading-frame formation on a leader without yaws, drone sub-steps,
//! safety-filter settings beyond the wire's (tracking margin, leader clearance, solver settings,
//! a geofence that is not an axis-aligned box).

use swarmgear_model::Vec3;
use swarmgear_model::drone::DroneParams;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::OffsetFrame;
use swarmgear_model::topology::{Topology, TopologyKind};
use swarmgear_model::trajectory::Trajectory;
use swarmgear_optimizer::formation::{ControllerFamily, FormationRequest, Interval, SolverChoice};
use swarmgear_optimizer::placement::{HalfSpace, SafetyFilterSettings};
use swarmgear_optimizer::schedule::DroneLimits;
use swarmgear_optimizer::sweep::SweepRequest;

use super::{FormationCall, WIRE_PARTICLES};
use crate::convert::swarm::impedance_to_proto;
use crate::convert::{ConvertError, vec3_to_proto};
use crate::v1;

/// `request` alone as a wire request: no start point, baseline or sweep, no safety filter, and
/// the default schedule options (system ids 1..=n, [`DroneLimits::default`]).
pub fn formation_request_to_proto(
    request: &FormationRequest,
) -> Result<v1::TuneFormationRequest, ConvertError> {
    let n = request.offsets.len();
    let system_ids = (1..=n)
        .map(|i| {
            u8::try_from(i)
                .map_err(|_| ConvertError::unsupported("schedule.system_ids", "more than 255 followers"))
        })
        .collect::<Result<_, _>>()?;
    formation_call_to_proto(&FormationCall {
        request: request.clone(),
        initial: None,
        baseline: None,
        sweep: None,
        safety_filter: None,
        system_ids,
        schedule_limits: DroneLimits::default(),
    })
}

/// A whole formation-tuning call as a wire request.
pub fn formation_call_to_proto(call: &FormationCall) -> Result<v1::TuneFormationRequest, ConvertError> {
    let r = &call.request;
    let ControllerFamily::Impedance { topology, mass } = &r.controller else {
        return Err(ConvertError::unsupported(
            "tuning",
            "the wire tunes APF gains only as a sweep candidate (tuning.sweep.controllers)",
        ));
    };
    if r.frame == OffsetFrame::LeaderHeading && r.leader.yaws().is_none() {
        return Err(ConvertError::unsupported(
            "leader",
            "a leader-heading formation needs leader yaws on the wire (samples always carry one)",
        ));
    }
    let tuning = v1::FormationTuning {
        initial: call.initial.map(|[omega_n, kv]| {
            let k = mass * omega_n * omega_n;
            impedance_to_proto(&ImpedanceParams { m: *mass, d: 2.0 * (mass * k).sqrt(), k, kv })
        }),
        baseline: call.baseline.as_ref().map(impedance_to_proto),
        sweep: call.sweep.as_ref().map(|s| sweep_to_proto(s, r, *mass)).transpose()?,
        ensemble: r.ensemble.as_ref().map(crate::convert::fidelity::ensemble_to_proto),
        ..search_to_proto("tuning", r, *mass)?
    };
    let swarm = swarm_setup_to_proto(
        topology_to_proto(topology),
        &r.offsets,
        r.frame,
        &r.drone,
        &r.fidelity,
        r.dt,
        call.safety_filter.as_ref(),
    )?;
    let l = &call.schedule_limits;
    let schedule = v1::DroneScheduleOptions {
        system_ids: call.system_ids.iter().map(|&id| u32::from(id)).collect(),
        period_s: None,
        min_separation_m: Some(l.min_separation_m),
        max_speed_m_s: Some(l.max_speed_m_s),
        geofence: l.geofence.map(|g| box_to_proto(g.min, g.max)),
    };
    Ok(v1::TuneFormationRequest {
        leader: Some(trajectory_to_proto(&r.leader)),
        swarm: Some(swarm),
        tuning: Some(tuning),
        seed: r.seed,
        schedule: Some(schedule),
    })
}

/// A swarm on the wire: the link graph, explicit offsets in their frame, the drones, the control
/// period and the safety filter (the one builder of `v1::SwarmSetup`).
pub fn swarm_setup_to_proto(
    topology: v1::Topology,
    offsets: &[Vec3],
    frame: OffsetFrame,
    drone: &DroneParams,
    fidelity: &swarmgear_model::swarm::Fidelity,
    dt: f64,
    safety_filter: Option<&SafetyFilterSettings>,
) -> Result<v1::SwarmSetup, ConvertError> {
    let frame = match frame {
        OffsetFrame::World => v1::OffsetFrame::World,
        OffsetFrame::LeaderHeading => v1::OffsetFrame::LeaderHeading,
    };
    Ok(v1::SwarmSetup {
        topology: Some(topology),
        formation: Some(v1::Formation {
            kind: Some(v1::formation::Kind::Offsets(v1::OffsetList {
                offsets: offsets.iter().map(vec3_to_proto).collect(),
            })),
            frame: frame as i32,
        }),
        drone: Some(drone_model_to_proto(drone)?),
        control_period_s: Some(dt),
        safety_filter: safety_filter.map(safety_filter_to_proto).transpose()?,
        fidelity: crate::convert::fidelity::fidelity_to_proto(fidelity),
    })
}

/// A trajectory as explicit samples (its own times; yaw 0 where it has none, which only a
/// heading-frame formation would read).
pub fn trajectory_to_proto(t: &Trajectory) -> v1::Trajectory {
    let yaws = t.yaws();
    let samples = t
        .times()
        .iter()
        .zip(t.positions())
        .enumerate()
        .map(|(i, (&time, p))| v1::TrajectorySample {
            t: time,
            x: p.x,
            y: p.y,
            z: p.z,
            yaw: yaws.and_then(|y| y.get(i).copied()).unwrap_or(0.0),
        })
        .collect();
    v1::Trajectory {
        kind: Some(v1::trajectory::Kind::Samples(v1::SampledTrajectory { samples })),
        sample_period_s: None,
    }
}

/// A preset by name (the server rebuilds the same graph), a custom graph as its edge list.
pub fn topology_to_proto(t: &Topology) -> v1::Topology {
    let followers = t.followers() as u32;
    let preset = |p: v1::TopologyPreset| {
        v1::topology::Kind::Preset(v1::PresetTopology { preset: p as i32, followers })
    };
    let kind = match t.kind() {
        TopologyKind::Star => preset(v1::TopologyPreset::Star),
        TopologyKind::Ring => preset(v1::TopologyPreset::Ring),
        TopologyKind::Tree => preset(v1::TopologyPreset::Tree),
        TopologyKind::Custom => v1::topology::Kind::Edges(v1::EdgeList {
            followers,
            edges: t.edges().iter().map(|&(a, b)| v1::Edge { a: a as u32, b: b as u32 }).collect(),
        }),
    };
    v1::Topology { kind: Some(kind) }
}

/// The search settings of a formation request on the wire (bounds, weights, budget, solver,
/// limits, reference search; gauge `mass`), `prefix` naming the `FormationTuning` in errors. Start
/// point, baseline and sweep are the caller's.
pub(crate) fn search_to_proto(
    prefix: &str,
    r: &FormationRequest,
    mass: f64,
) -> Result<v1::FormationTuning, ConvertError> {
    let field = |name: &str| super::super::path(prefix, name);
    let solver = match r.solver {
        SolverChoice::NelderMead { sd_tolerance } if sd_tolerance == nelder_mead_tolerance() => {
            v1::Solver::NelderMead
        }
        SolverChoice::ParticleSwarm { particles } if particles == WIRE_PARTICLES => v1::Solver::ParticleSwarm,
        other => {
            return Err(ConvertError::unsupported(
                field("budget.solver"),
                format!(
                    "{other:?}: the wire carries Nelder–Mead at its default tolerance or {WIRE_PARTICLES} particles"
                ),
            ));
        }
    };
    let count = |name: &str, v: usize| {
        u32::try_from(v).map_err(|_| {
            ConvertError::unsupported(field(name), format!("{v} does not fit the wire's uint32"))
        })
    };
    let range = |i: &Interval| Some(v1::Range { min: i.lo, max: i.hi });
    let w = &r.weights;
    Ok(v1::FormationTuning {
        bounds: Some(v1::FormationBounds {
            omega_n_rad_s: range(&r.bounds.omega_n),
            velocity_gain_n_s_m: range(&r.bounds.kv),
            attraction_gain_1_s: range(&r.bounds.k_att),
            apf_v_max_m_s: range(&r.bounds.apf_v_max),
        }),
        weights: Some(v1::FormationWeights {
            rms_error: Some(w.rms),
            max_error: Some(w.max),
            speed_excess: Some(w.speed),
            accel_excess: Some(w.accel),
            separation: Some(w.separation),
            overshoot: Some(w.overshoot),
        }),
        budget: Some(v1::Budget {
            evaluations: Some(count("budget.evaluations", r.budget.max_evaluations)?),
            starts: Some(count("budget.starts", r.budget.starts)?),
            solver: solver as i32,
        }),
        mass_kg: Some(mass),
        initial: None,
        baseline: None,
        sweep: None,
        ensemble: None,
        min_separation_m: Some(r.limits.d_min),
        reference_evaluations: Some(count("reference_evaluations", r.budget.reference_evaluations)?),
        accel_limit_fraction: Some(r.limits.accel_fraction),
        speed_limit_fraction: Some(r.limits.speed_fraction),
    })
}

/// The follower model on the wire (every field explicit).
pub fn drone_model_to_proto(d: &DroneParams) -> Result<v1::DroneModel, ConvertError> {
    if d.substeps != DroneParams::default().substeps {
        return Err(ConvertError::unsupported(
            "swarm.drone",
            format!("{} integration sub-steps: the wire has no field for them", d.substeps),
        ));
    }
    Ok(drone_model_fields(d))
}

/// The drone model's wire fields (the sub-step count has none; callers that may carry a
/// non-default one use [`drone_model_to_proto`]).
pub(crate) fn drone_model_fields(d: &DroneParams) -> v1::DroneModel {
    v1::DroneModel {
        omega_d_rad_s: Some(d.omega),
        zeta_d: Some(d.zeta),
        latency_s: Some(d.latency),
        v_max_m_s: Some(d.v_max),
        a_max_m_s2: Some(d.a_max),
        noise_std_m: Some(d.noise_std),
        velocity_feedforward: Some(d.velocity_feedforward),
    }
}

/// The safety filter's settings on the wire, when the wire can carry them exactly.
pub fn safety_filter_to_proto(s: &SafetyFilterSettings) -> Result<v1::SafetyFilterSettings, ConvertError> {
    let f = "swarm.safety_filter";
    let d = SafetyFilterSettings::default();
    let refuse = |what: &str| {
        Err(ConvertError::unsupported(
            f,
            format!("{what} differs from the default and the wire has no field for it"),
        ))
    };
    if s.tracking_margin != d.tracking_margin {
        return refuse("the tracking margin");
    }
    if s.leader_clearance != d.leader_clearance {
        return refuse("the leader clearance");
    }
    if s.solver != d.solver {
        return refuse("the interior-point solver settings");
    }
    let geofence = match s.geofence.as_slice() {
        [] => None,
        planes @ [_, _, _, _, _, _] => Some(geofence_box(planes).ok_or_else(|| {
            ConvertError::unsupported(
                format!("{f}.geofence"),
                "only an axis-aligned box (+x, −x, +y, −y, +z, −z half-spaces) goes on the wire",
            )
        })?),
        _ => {
            return Err(ConvertError::unsupported(
                format!("{f}.geofence"),
                "only an axis-aligned box (six half-spaces) goes on the wire",
            ));
        }
    };
    Ok(v1::SafetyFilterSettings {
        min_separation_m: s.d_min,
        max_speed_m_s: s.v_max,
        activation_range_m: Some(s.pair_range),
        barrier_rate: Some(s.barrier_rate),
        geofence,
        strategy: super::super::swarm::filter_strategy_to_proto(&format!("{f}.strategy"), s.strategy)?,
    })
}

/// The box of six half-spaces in the wire conversion's order (+x, −x, +y, −y, +z, −z).
fn geofence_box(planes: &[HalfSpace]) -> Option<v1::Box> {
    let (mut lo, mut hi) = ([0.0; 3], [0.0; 3]);
    for axis in 0..3 {
        let (up, down) = (&planes[2 * axis], &planes[2 * axis + 1]);
        let mut n = [0.0; 3];
        n[axis] = 1.0;
        if up.normal != n {
            return None;
        }
        n[axis] = -1.0;
        if down.normal != n {
            return None;
        }
        hi[axis] = up.offset;
        lo[axis] = -down.offset;
    }
    Some(box_to_proto(lo, hi))
}

fn box_to_proto(min: [f64; 3], max: [f64; 3]) -> v1::Box {
    let v = |p: [f64; 3]| v1::Vec3 { x: p[0], y: p[1], z: p[2] };
    v1::Box { min: Some(v(min)), max: Some(v(max)) }
}

fn nelder_mead_tolerance() -> f64 {
    match SolverChoice::default() {
        SolverChoice::NelderMead { sd_tolerance } => sd_tolerance,
        SolverChoice::ParticleSwarm { .. } => f64::NAN,
    }
}

/// A sweep on the wire: the impedance candidates' topologies in order and the controllers in
/// order of first appearance. The wire rebuilds the candidates in that grouping (labels derived
/// from the topologies), so a sweep that would come back in another order or with another
/// gauge mass is refused.
fn sweep_to_proto(
    s: &SweepRequest,
    base: &FormationRequest,
    mass: f64,
) -> Result<v1::FormationSweep, ConvertError> {
    let field = "tuning.sweep";
    if &s.base != base {
        return Err(ConvertError::unsupported(field, "the sweep's base must be the call's request"));
    }
    let mut topologies = Vec::new();
    let mut controllers: Vec<i32> = Vec::new();
    let mut apf = None;
    for c in &s.candidates {
        let kind = match &c.controller {
            ControllerFamily::Impedance { topology, mass: m } => {
                if *m != mass {
                    return Err(ConvertError::unsupported(
                        field,
                        format!("candidate {}: gauge mass {m} differs from tuning.mass_kg {mass}", c.name),
                    ));
                }
                topologies.push(topology_to_proto(topology));
                v1::ControllerKind::Impedance
            }
            ControllerFamily::Apf { k_rep, d0 } => {
                if apf.replace((*k_rep, *d0)).is_some() {
                    return Err(ConvertError::unsupported(field, "the wire carries one APF candidate"));
                }
                v1::ControllerKind::Apf
            }
        } as i32;
        if !controllers.contains(&kind) {
            controllers.push(kind);
        }
    }
    let wire = v1::FormationSweep {
        topologies,
        controllers,
        apf_repulsion_gain_m3_s: apf.map(|a| a.0),
        apf_repulsion_range_m: apf.map(|a| a.1),
    };
    // The candidates the server will build must be these, in this order.
    let ControllerFamily::Impedance { topology, .. } = &base.controller else {
        return Err(ConvertError::unsupported(field, "the sweep's base must tune impedance links"));
    };
    let back = super::sweep(field, &wire, base, topology, mass)?;
    let same = back.candidates.len() == s.candidates.len()
        && back.candidates.iter().zip(&s.candidates).all(|(a, b)| a.controller == b.controller);
    if !same {
        return Err(ConvertError::unsupported(
            field,
            "candidates must list the impedance topologies together (APF before or after them)",
        ));
    }
    Ok(wire)
}
