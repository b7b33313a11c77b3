//! Mission tuning on the wire: a `TuneMissionRequest` as the optimizer's `MissionRequest` with
//! its formation stage (`TunedFormation`) and schedule options, and back; the walking-swarm
//! figures (paper Tables V–VI) as `MissionMetrics` and back.

use swarmgear_model::swarm::OffsetFrame;
use swarmgear_optimizer::formation::{ControllerFamily, FormationRequest};
use swarmgear_optimizer::mission::{
    ErrorFigure, FixedFormation, MissionRequest, SwarmFigures, TunedFormation,
};
use swarmgear_optimizer::schedule::{DroneLimits, ServoLimits};

use super::ConvertError;
use super::formation::{formation_request, search_to_proto, swarm_setup_to_proto, topology_to_proto};
use super::gait::{gait_tuning, gait_tuning_to_proto, servo_limits, servo_limits_to_proto};
use crate::v1;

/// Everything a mission-tuning call needs.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionCall {
    /// The optimizer's mission request (gait stage, followers, seed).
    pub request: MissionRequest,
    /// The formation stage run on the tuned gait's walk.
    pub formation: TunedFormation,
    /// Limits the returned servo schedule is verified against.
    pub servo_limits: ServoLimits,
    /// MAVLink system id per follower of the returned drone schedule.
    pub system_ids: Vec<u8>,
    /// Limits the returned drone schedule is verified against.
    pub drone_limits: DroneLimits,
}

/// A `TuneMissionRequest` as a mission call. The formation part is read by the formation
/// converter (same defaults and checks as `TuneFormation`); what the mission cannot fly is
/// `Unsupported`: a safety filter, a heading-frame formation, a mass gauge other than 1.9 kg.
pub fn mission_request(r: &v1::TuneMissionRequest) -> Result<MissionCall, ConvertError> {
    let gait = gait_tuning("walk", r.walk.as_ref(), "gait", r.gait.as_ref(), r.seed)?;
    // The leader is the tuned walk, unknown before the run: a placeholder line stands in so the
    // formation converter can read the rest; it never reaches the optimizer.
    let placeholder = v1::Trajectory {
        kind: Some(v1::trajectory::Kind::Line(v1::Line {
            start: Some(v1::Vec3 { x: 0.0, y: 0.0, z: 0.0 }),
            end: Some(v1::Vec3 { x: 1.0, y: 0.0, z: 0.0 }),
            profile: None,
        })),
        sample_period_s: None,
    };
    let as_formation = v1::TuneFormationRequest {
        leader: Some(placeholder),
        swarm: r.swarm.clone(),
        tuning: r.formation.clone(),
        seed: r.seed,
        schedule: r.drone_schedule.clone(),
    };
    let call = formation_request(&as_formation).map_err(rename)?;
    // The mission's formation stage is one search from seeded starts on the walked leader: a
    // start point, a baseline or a sweep would be read and then ignored, so each is refused.
    let dropped = [
        (call.initial.is_some(), "formation.initial", "the mission's formation stage has no start point"),
        (call.baseline.is_some(), "formation.baseline", "the mission reports no baseline"),
        (call.sweep.is_some(), "formation.sweep", "the mission tunes one topology, not a sweep"),
    ];
    if let Some((_, field, reason)) = dropped.into_iter().find(|(given, ..)| *given) {
        return Err(ConvertError::unsupported(field, reason));
    }
    if call.safety_filter.is_some() {
        return Err(ConvertError::unsupported(
            "swarm.safety_filter",
            "the mission flies without the safety filter",
        ));
    }
    if call.request.frame != OffsetFrame::World {
        return Err(ConvertError::unsupported(
            "swarm.formation.frame",
            "the mission's offsets are world-frame",
        ));
    }
    let ControllerFamily::Impedance { topology, mass } = call.request.controller.clone() else {
        return Err(ConvertError::invalid("formation", "a mission tunes impedance links"));
    };
    let gauge = FixedFormation::default().0.m;
    if mass != gauge {
        return Err(ConvertError::unsupported(
            "formation.mass_kg",
            format!("the mission's formation stage uses the gauge M = {gauge} kg"),
        ));
    }
    let altitude_offset_m = match r.altitude_offset_m {
        None => MissionRequest::default().altitude_offset_m,
        Some(a) if a.is_finite() && a >= 0.0 => a,
        Some(a) => {
            return Err(ConvertError::invalid(
                "altitude_offset_m",
                format!("must be finite and >= 0, got {a}"),
            ));
        }
    };
    let f = &call.request;
    let request = MissionRequest {
        gait,
        offsets: f.offsets.clone(),
        altitude_offset_m,
        topology,
        drone: f.drone,
        dt: f.dt,
        seed: r.seed,
    };
    request.validate().map_err(|e| ConvertError::invalid("swarm", e))?;
    let formation = TunedFormation {
        bounds: f.bounds,
        weights: f.weights,
        limits: f.limits,
        budget: f.budget,
        solver: f.solver,
        seed: r.seed,
    };
    Ok(MissionCall {
        request,
        formation,
        servo_limits: servo_limits("servo_schedule", r.servo_schedule.as_ref())?,
        system_ids: call.system_ids,
        drone_limits: call.schedule_limits,
    })
}

/// The formation converter's paths as the mission request's.
fn rename(e: ConvertError) -> ConvertError {
    let fix = |f: &str| {
        if let Some(rest) = f.strip_prefix("tuning") {
            format!("formation{rest}")
        } else if let Some(rest) = f.strip_prefix("schedule") {
            format!("drone_schedule{rest}")
        } else {
            f.to_owned()
        }
    };
    match e {
        ConvertError::Missing { field } => ConvertError::Missing { field: fix(&field) },
        ConvertError::Invalid { field, reason } => ConvertError::Invalid { field: fix(&field), reason },
        ConvertError::Unsupported { field, reason } => {
            ConvertError::Unsupported { field: fix(&field), reason }
        }
    }
}

/// A mission call on the wire (what a remote client sends), the formation stage's reference
/// search and setpoint-limit fractions included.
pub fn mission_request_to_proto(call: &MissionCall) -> Result<v1::TuneMissionRequest, ConvertError> {
    let r = &call.request;
    let (walk, gait) = gait_tuning_to_proto(&r.gait)?;
    let f = &call.formation;
    if f.seed != r.seed {
        return Err(ConvertError::unsupported("seed", "the formation stage uses the mission's seed"));
    }
    let search = FormationRequest {
        bounds: f.bounds,
        weights: f.weights,
        limits: f.limits,
        budget: f.budget,
        solver: f.solver,
        ..FormationRequest::default()
    };
    let formation = search_to_proto("formation", &search, FixedFormation::default().0.m)?;
    let dl = &call.drone_limits;
    Ok(v1::TuneMissionRequest {
        walk: Some(walk),
        gait: Some(gait),
        swarm: Some(swarm_setup_to_proto(
            topology_to_proto(&r.topology),
            &r.offsets,
            OffsetFrame::World,
            &r.drone,
            &Default::default(),
            r.dt,
            None,
        )?),
        formation: Some(formation),
        seed: r.seed,
        servo_schedule: Some(servo_limits_to_proto(&call.servo_limits)),
        drone_schedule: Some(v1::DroneScheduleOptions {
            system_ids: call.system_ids.iter().map(|&i| u32::from(i)).collect(),
            period_s: None,
            min_separation_m: Some(dl.min_separation_m),
            max_speed_m_s: Some(dl.max_speed_m_s),
            geofence: dl.geofence.map(|g| v1::Box {
                min: Some(v1::Vec3 { x: g.min[0], y: g.min[1], z: g.min[2] }),
                max: Some(v1::Vec3 { x: g.max[0], y: g.max[1], z: g.max[2] }),
            }),
        }),
        altitude_offset_m: Some(r.altitude_offset_m),
    })
}

/// The Table V–VI figures on the wire.
pub fn mission_metrics(f: &SwarmFigures) -> v1::MissionMetrics {
    v1::MissionMetrics {
        leader_rmse_m: f.leader.rmse_m,
        followers_rmse_m: f.followers_overall.rmse_m,
        followers_max_error_m: f.followers_overall.max_m,
        overall_rmse_m: f.overall.rmse_m,
        leader_max_error_m: f.leader.max_m,
        overall_max_error_m: f.overall.max_m,
        followers: f.followers.iter().map(|e| v1::LineError { rmse_m: e.rmse_m, max_m: e.max_m }).collect(),
    }
}

/// The Table V–VI figures from the wire.
pub fn mission_figures_from_proto(m: &v1::MissionMetrics) -> SwarmFigures {
    SwarmFigures {
        leader: ErrorFigure { rmse_m: m.leader_rmse_m, max_m: m.leader_max_error_m },
        followers: m.followers.iter().map(|e| ErrorFigure { rmse_m: e.rmse_m, max_m: e.max_m }).collect(),
        followers_overall: ErrorFigure { rmse_m: m.followers_rmse_m, max_m: m.followers_max_error_m },
        overall: ErrorFigure { rmse_m: m.overall_rmse_m, max_m: m.overall_max_error_m },
    }
}

#[cfg(test)]
mod tests {
    use swarmgear_optimizer::formation::Budget;
    use swarmgear_optimizer::gait_tuning::GaitBudget;

    use super::*;

    fn call() -> MissionCall {
        let mut request = MissionRequest { seed: 4, altitude_offset_m: 0.5, ..MissionRequest::default() };
        request.gait.seed = 4;
        request.gait.budget = GaitBudget { max_evaluations: 12, starts: 1, ..GaitBudget::default() };
        let formation = TunedFormation {
            budget: Budget { max_evaluations: 20, starts: 1, reference_evaluations: 0 },
            seed: 4,
            ..TunedFormation::default()
        };
        MissionCall {
            request,
            formation,
            servo_limits: ServoLimits::default(),
            system_ids: vec![3, 4, 5],
            drone_limits: DroneLimits::default(),
        }
    }

    #[test]
    fn requests_round_trip_exactly() {
        let c = call();
        let wire = mission_request_to_proto(&c).expect("carried");
        let back = mission_request(&wire).expect("converts");
        assert_eq!(back.request.offsets.len(), 3);
        for (a, b) in back.request.offsets.iter().zip(&c.request.offsets) {
            assert_eq!(a, b);
        }
        assert_eq!(back, c);
    }

    #[test]
    fn bad_fields_use_the_mission_paths() {
        let mut wire = mission_request_to_proto(&call()).expect("carried");
        if let Some(b) = wire.formation.as_mut().and_then(|f| f.budget.as_mut()) {
            b.evaluations = Some(2);
        }
        assert_eq!(mission_request(&wire).expect_err("budget").field(), "formation.budget.evaluations");
        let mut wire = mission_request_to_proto(&call()).expect("carried");
        wire.drone_schedule = Some(v1::DroneScheduleOptions { system_ids: vec![1], ..Default::default() });
        assert_eq!(mission_request(&wire).expect_err("ids").field(), "drone_schedule.system_ids");
        let mut wire = mission_request_to_proto(&call()).expect("carried");
        wire.altitude_offset_m = Some(-1.0);
        assert_eq!(mission_request(&wire).expect_err("altitude").field(), "altitude_offset_m");
        let mut wire = mission_request_to_proto(&call()).expect("carried");
        if let Some(f) = wire.formation.as_mut() {
            f.mass_kg = Some(2.0);
        }
        assert!(matches!(mission_request(&wire), Err(ConvertError::Unsupported { .. })));
    }

    #[test]
    fn a_start_point_baseline_or_sweep_is_refused_not_dropped() {
        let paper = v1::ImpedanceParams {
            mass_kg: 1.9,
            damping_n_s_m: 12.6,
            stiffness_n_m: 20.88,
            velocity_gain_n_s_m: -12.0,
            ..Default::default()
        };
        type Edit = fn(&mut v1::FormationTuning, &v1::ImpedanceParams);
        let edits: [(&str, Edit); 3] = [
            ("formation.initial", |f, p| f.initial = Some(*p)),
            ("formation.baseline", |f, p| f.baseline = Some(*p)),
            ("formation.sweep", |f, _| {
                f.sweep = Some(v1::FormationSweep {
                    controllers: vec![v1::ControllerKind::Impedance as i32],
                    ..Default::default()
                })
            }),
        ];
        for (field, edit) in edits {
            let mut wire = mission_request_to_proto(&call()).expect("carried");
            edit(wire.formation.get_or_insert_with(Default::default), &paper);
            let e = mission_request(&wire).expect_err(field);
            assert!(matches!(e, ConvertError::Unsupported { .. }), "{field}: {e:?}");
            assert_eq!(e.field(), field);
        }
    }

    #[test]
    fn figures_round_trip() {
        let f = SwarmFigures {
            leader: ErrorFigure { rmse_m: 0.01, max_m: 0.02 },
            followers: vec![ErrorFigure { rmse_m: 0.03, max_m: 0.05 }; 3],
            followers_overall: ErrorFigure { rmse_m: 0.03, max_m: 0.05 },
            overall: ErrorFigure { rmse_m: 0.025, max_m: 0.05 },
        };
        assert_eq!(mission_figures_from_proto(&mission_metrics(&f)), f);
    }
}
