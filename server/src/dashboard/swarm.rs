//! `GET /api/v1/studies/{id}/swarm`: the swarm itself — a finished study's winner simulated again
//! with its trace, through the tuning service's own `Simulate` (same conversion, cost check and
//! admission as any client's call; the simulators are deterministic, so this is the run the
//! tuner scored). Formation and sweep studies give the followers' XY paths against their anchors
//! and the leader, with error and speed over time; gait and mission studies give the walk: body
//! path against the commanded line, and the feet.
//!
//! Series longer than [`MAX_SAMPLES`] are thinned to every k-th sample (the last one kept) for the
//! page; the metrics are always the full run's.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::HeaderMap;
use prost::Message;
use serde_json::{Value, json};
use swarmgear_proto::v1::tuning_service_server::TuningService;
use swarmgear_proto::v1::{self, create_study_request::Spec, simulate_request::Scenario};
use tonic::Request;

use swarmgear_proto::v1::study_service_server::StudyService;

use super::api::{ApiResult, study_name};
use super::json::to_json;
use super::{Access, ApiError, Dashboard, authorize};
use crate::studies::store_status;

/// Most samples per series sent to the page.
const MAX_SAMPLES: usize = 2000;

fn conflict(message: String) -> ApiError {
    ApiError { status: axum::http::StatusCode::CONFLICT, code: "FAILED_PRECONDITION", message }
}

fn stored<M: Message + Default>(bytes: &[u8], what: &str) -> Result<M, ApiError> {
    M::decode(bytes).map_err(|e| ApiError::internal(format!("the stored {what} does not decode: {e}")))
}

pub(super) async fn route(
    State(d): State<Dashboard>,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> ApiResult {
    authorize(&d.auth, &headers, Access::Read)?;
    // The service's check of the name, and a 404 for an unknown study.
    d.studies.get_study(Request::new(v1::GetStudyRequest { name: study_name(&id) })).await?;
    let store = d.studies.store()?;
    let request: v1::CreateStudyRequest =
        stored(&store.study_request(&id).await.map_err(|e| store_status(&e))?, "request")?;
    // The result is recorded as the operation's response: an `Any` of the response message.
    let result: Vec<u8> = match store.study_result(&id).await.map_err(|e| store_status(&e))? {
        Some(bytes) => stored::<prost_types::Any>(&bytes, "result")?.value,
        None => {
            return Err(conflict(
                "the study has no result yet: the swarm view shows a finished study's winner".into(),
            ));
        }
    };
    let (scenario, seed) = match request.spec {
        Some(Spec::Formation(r)) => (formation_scenario(&r, &stored(&result, "result")?)?, r.seed),
        Some(Spec::Gait(r)) => {
            let response: v1::TuneGaitResponse = stored(&result, "result")?;
            (walk_scenario(r.walk, response.params)?, r.seed)
        }
        Some(Spec::Mission(r)) => {
            let response: v1::TuneMissionResponse = stored(&result, "result")?;
            (walk_scenario(r.walk, response.gait.and_then(|g| g.params))?, r.seed)
        }
        Some(Spec::Calibration(_)) => {
            return Err(conflict(
                "a calibration study has no swarm to show (its fits are in the result)".into(),
            ));
        }
        None => return Err(ApiError::internal("the stored request has no spec".into())),
    };
    // The commanded line of a walk, as the request gave it (absent fields: the model's defaults,
    // which the page takes from the metrics' distance and heading 0).
    let commanded = match &scenario {
        Scenario::Walk(w) => {
            w.walk.as_ref().map(|w| json!({ "headingRad": w.heading_rad, "distanceM": w.distance_m }))
        }
        Scenario::Swarm(_) => None,
    };
    let walk = matches!(scenario, Scenario::Walk(_));
    let reply = d
        .tuner
        .simulate(Request::new(v1::SimulateRequest { scenario: Some(scenario), seed, include_trace: true }))
        .await?
        .into_inner();
    match reply.result {
        Some(v1::simulate_response::Result::Swarm(r)) if !walk => swarm_view(&r),
        Some(v1::simulate_response::Result::Walk(r)) if walk => {
            let Json(mut view) = walk_view(&r)?;
            view["commanded"] = commanded.unwrap_or(Value::Null);
            Ok(Json(view))
        }
        _ => Err(ApiError::internal("Simulate answered with another kind of result".into())),
    }
}

/// The winner of a formation study (the tuned link) or of a sweep (its best candidate: topology
/// and gains) on the study's own leader and swarm.
fn formation_scenario(
    r: &v1::TuneFormationRequest,
    response: &v1::TuneFormationResponse,
) -> Result<Scenario, ApiError> {
    let mut swarm = r.swarm.clone();
    let controller = match (&response.params, response.candidates.first()) {
        (_, Some(best)) => {
            if let (Some(setup), Some(topology)) = (swarm.as_mut(), &best.topology) {
                setup.topology = Some(topology.clone());
            }
            match &best.gains {
                Some(v1::candidate::Gains::Impedance(p)) => v1::swarm_simulation::Controller::Impedance(*p),
                Some(v1::candidate::Gains::Apf(p)) => v1::swarm_simulation::Controller::Apf(*p),
                None => return Err(ApiError::internal("the best sweep candidate has no gains".into())),
            }
        }
        (Some(params), None) => v1::swarm_simulation::Controller::Impedance(*params),
        (None, None) => return Err(ApiError::internal("the stored result has no tuned parameters".into())),
    };
    Ok(Scenario::Swarm(v1::SwarmSimulation { leader: r.leader.clone(), swarm, controller: Some(controller) }))
}

fn walk_scenario(walk: Option<v1::WalkScenario>, gait: Option<v1::GaitParams>) -> Result<Scenario, ApiError> {
    let gait = gait.ok_or_else(|| ApiError::internal("the stored result has no tuned gait".into()))?;
    Ok(Scenario::Walk(v1::WalkSimulation { walk, gait: Some(gait) }))
}

/// Every k-th index of `n` samples, k chosen so at most [`MAX_SAMPLES`] remain, the last kept.
fn thinned(n: usize) -> Vec<usize> {
    let stride = n.div_ceil(MAX_SAMPLES).max(1);
    let mut picked: Vec<usize> = (0..n).step_by(stride).collect();
    if n > 0 && picked.last() != Some(&(n - 1)) {
        picked.push(n - 1);
    }
    picked
}

fn xy(points: &[v1::Vec3], picked: &[usize]) -> Value {
    let at = |i: usize| points.get(i).copied().unwrap_or_default();
    json!({
        "x": picked.iter().map(|&i| at(i).x).collect::<Vec<_>>(),
        "y": picked.iter().map(|&i| at(i).y).collect::<Vec<_>>(),
    })
}

fn norm(v: v1::Vec3) -> f64 {
    (v.x * v.x + v.y * v.y + v.z * v.z).sqrt()
}

fn swarm_view(result: &v1::SwarmSimulationResult) -> ApiResult {
    let trace =
        result.trace.as_ref().ok_or_else(|| ApiError::internal("Simulate returned no trace".into()))?;
    let picked = thinned(trace.times_s.len());
    let followers: Vec<Value> = trace
        .followers
        .iter()
        .map(|f| {
            let error = picked.iter().map(|&i| match (f.position.get(i), f.anchor.get(i)) {
                (Some(p), Some(a)) => norm(v1::Vec3 { x: p.x - a.x, y: p.y - a.y, z: p.z - a.z }),
                _ => f64::NAN,
            });
            json!({
                "follower": f.follower,
                "anchor": xy(&f.anchor, &picked),
                "position": xy(&f.position, &picked),
                "error": error.collect::<Vec<_>>(),
                "speed": picked.iter().map(|&i| f.velocity.get(i).map_or(f64::NAN, |v| norm(*v))).collect::<Vec<_>>(),
            })
        })
        .collect();
    Ok(Json(json!({
        "kind": "swarm",
        "metrics": to_json("swarmgear.v1.FormationMetrics", &result.metrics.clone().unwrap_or_default())?,
        "samples": trace.times_s.len(),
        "times": picked.iter().map(|&i| trace.times_s[i]).collect::<Vec<_>>(),
        "leader": xy(&trace.leader, &picked),
        "followers": followers,
    })))
}

fn walk_view(result: &v1::WalkSimulationResult) -> ApiResult {
    let trace =
        result.trace.as_ref().ok_or_else(|| ApiError::internal("Simulate returned no trace".into()))?;
    let picked = thinned(trace.times_s.len());
    let feet: Vec<Value> = trace
        .feet
        .iter()
        .map(|f| {
            let mut v = xy(&f.position, &picked);
            v["z"] = picked
                .iter()
                .map(|&i| f.position.get(i).map_or(f64::NAN, |p| p.z))
                .collect::<Vec<_>>()
                .into();
            v["leg"] = f.leg.into();
            v
        })
        .collect();
    Ok(Json(json!({
        "kind": "walk",
        "metrics": to_json("swarmgear.v1.WalkMetrics", &result.metrics.clone().unwrap_or_default())?,
        "samples": trace.times_s.len(),
        "times": picked.iter().map(|&i| trace.times_s[i]).collect::<Vec<_>>(),
        "body": xy(&trace.body, &picked),
        "yaw": picked.iter().map(|&i| trace.yaw_rad.get(i).copied().unwrap_or(f64::NAN)).collect::<Vec<_>>(),
        "feet": feet,
    })))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_at_most_the_cap_and_the_last_sample() {
        assert_eq!(thinned(0), Vec::<usize>::new());
        assert_eq!(thinned(3), vec![0, 1, 2]);
        let many = thinned(30_001);
        assert!(many.len() <= MAX_SAMPLES + 1, "{}", many.len());
        assert_eq!(many.last(), Some(&30_000));
    }

    #[test]
    fn a_sweep_shows_its_best_candidate_with_its_topology() {
        let request = v1::TuneFormationRequest {
            swarm: Some(v1::SwarmSetup { topology: None, ..Default::default() }),
            ..Default::default()
        };
        let topology = v1::Topology {
            kind: Some(v1::topology::Kind::Preset(v1::PresetTopology { preset: 2, followers: 4 })),
        };
        let apf = v1::ApfParams { attraction_gain_1_s: 2.0, ..Default::default() };
        let response = v1::TuneFormationResponse {
            candidates: vec![v1::Candidate {
                topology: Some(topology.clone()),
                gains: Some(v1::candidate::Gains::Apf(apf)),
                ..Default::default()
            }],
            ..Default::default()
        };
        let Scenario::Swarm(sim) = formation_scenario(&request, &response).expect("a scenario") else {
            panic!("not a swarm scenario")
        };
        assert_eq!(sim.swarm.and_then(|s| s.topology), Some(topology));
        assert_eq!(sim.controller, Some(v1::swarm_simulation::Controller::Apf(apf)));
        let empty = v1::TuneFormationResponse::default();
        assert!(formation_scenario(&request, &empty).is_err());
    }
}
