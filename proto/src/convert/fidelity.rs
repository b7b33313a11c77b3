//! The simulated world's fidelity (cascaded followers, disturbance, leader measurement noise) and
//! the robust tuning's ensemble on the wire, both ways. Every value of a cascaded model is
//! explicit (a model is a fit, it has no defaults); each is checked by the model crate's rules and
//! an error names the field.

use swarmgear_model::drone::{CascadeAxis, CascadeParams, DroneError, GaussMarkovParams};
use swarmgear_model::swarm::{Fidelity, FollowerModel};
use swarmgear_optimizer::formation::{CVAR_ALPHA, ENSEMBLE_SAMPLES, Ensemble, FleetScore, Risk};

use super::{ConvertError, path, vec3, vec3_to_proto};
use crate::v1;

fn axis_to_proto(a: &CascadeAxis) -> v1::CascadeAxis {
    v1::CascadeAxis {
        kp_1_s: a.kp,
        kv_1_s: a.kv,
        ki_1_s2: a.ki,
        lag_s: a.lag_s,
        feedforward: a.feedforward,
        latency_s: a.latency,
        v_max_m_s: a.v_max,
        a_max_m_s2: a.a_max,
    }
}

/// A cascaded model on the wire.
pub fn cascade_to_proto(c: &CascadeParams) -> v1::CascadeModel {
    v1::CascadeModel {
        x: Some(axis_to_proto(&c.axes[0])),
        y: Some(axis_to_proto(&c.axes[1])),
        z: Some(axis_to_proto(&c.axes[2])),
        noise_std_m: c.noise_std,
    }
}

/// A wire cascaded model (at `field`), checked.
pub fn cascade_from_proto(field: &str, m: &v1::CascadeModel) -> Result<CascadeParams, ConvertError> {
    let axis = |name: &str, a: Option<&v1::CascadeAxis>| -> Result<CascadeAxis, ConvertError> {
        let at = path(field, name);
        let a = a.ok_or_else(|| ConvertError::missing(&at))?;
        let axis = CascadeAxis {
            kp: a.kp_1_s,
            kv: a.kv_1_s,
            ki: a.ki_1_s2,
            lag_s: a.lag_s,
            feedforward: a.feedforward,
            latency: a.latency_s,
            v_max: a.v_max_m_s,
            a_max: a.a_max_m_s2,
        };
        axis.validate().map_err(|e| ConvertError::invalid(path(&at, wire_name(&e)), e))?;
        Ok(axis)
    };
    let params = CascadeParams {
        axes: [axis("x", m.x.as_ref())?, axis("y", m.y.as_ref())?, axis("z", m.z.as_ref())?],
        noise_std: m.noise_std_m,
    };
    params.validate().map_err(|e| ConvertError::invalid(path(field, "noise_std_m"), e))?;
    Ok(params)
}

/// The wire name of the axis field a model error is about.
fn wire_name(e: &DroneError) -> &'static str {
    let name = match e {
        DroneError::NonFinite { name, .. } | DroneError::OutOfRange { name, .. } => *name,
        _ => "",
    };
    match name {
        "cascade.kp" => "kp_1_s",
        "cascade.kv" => "kv_1_s",
        "cascade.ki" => "ki_1_s2",
        "cascade.lag_s" => "lag_s",
        "cascade.feedforward" => "feedforward",
        "cascade.latency" => "latency_s",
        "cascade.v_max" => "v_max_m_s",
        "cascade.a_max" => "a_max_m_s2",
        _ => "",
    }
}

/// A Gauss–Markov process on the wire.
pub fn gauss_markov_to_proto(g: &GaussMarkovParams) -> v1::GaussMarkov {
    let v = |a: [f64; 3]| Some(vec3_to_proto(&swarmgear_model::Vec3::new(a[0], a[1], a[2])));
    v1::GaussMarkov { sigma_m: v(g.sigma_m), correlation_time_s: v(g.correlation_time_s) }
}

fn gauss_markov_from_proto(field: &str, g: &v1::GaussMarkov) -> Result<GaussMarkovParams, ConvertError> {
    let sigma = vec3(&path(field, "sigma_m"), g.sigma_m.as_ref())?;
    let tau = vec3(&path(field, "correlation_time_s"), g.correlation_time_s.as_ref())?;
    let p =
        GaussMarkovParams { sigma_m: [sigma.x, sigma.y, sigma.z], correlation_time_s: [tau.x, tau.y, tau.z] };
    p.validate().map_err(|e| {
        let at = match &e {
            DroneError::NonFinite { name, .. } | DroneError::OutOfRange { name, .. }
                if name.ends_with("correlation_time_s") =>
            {
                "correlation_time_s"
            }
            _ => "sigma_m",
        };
        ConvertError::invalid(path(field, at), e)
    })?;
    Ok(p)
}

/// A fidelity on the wire; `None` for SPEC §4's world.
pub fn fidelity_to_proto(f: &Fidelity) -> Option<v1::SwarmFidelity> {
    if f.is_spec() {
        return None;
    }
    let (models, assignment) = match &f.followers {
        FollowerModel::Spec => (Vec::new(), Vec::new()),
        FollowerModel::Cascade { models, assignment } => {
            (models.iter().map(cascade_to_proto).collect(), assignment.iter().map(|&a| a as u32).collect())
        }
    };
    Some(v1::SwarmFidelity {
        cascade_models: models,
        assignment,
        disturbance: f.disturbance.as_ref().map(gauss_markov_to_proto),
        leader_noise: f.leader_noise.as_ref().map(gauss_markov_to_proto),
    })
}

/// A wire fidelity (at `field`) for `followers` followers, checked.
pub fn fidelity_from_proto(
    field: &str,
    f: Option<&v1::SwarmFidelity>,
    followers: usize,
) -> Result<Fidelity, ConvertError> {
    let Some(f) = f else { return Ok(Fidelity::default()) };
    let mut out = Fidelity::default();
    if !f.cascade_models.is_empty() {
        let models = f
            .cascade_models
            .iter()
            .enumerate()
            .map(|(i, m)| cascade_from_proto(&format!("{}[{i}]", path(field, "cascade_models")), m))
            .collect::<Result<Vec<_>, _>>()?;
        let at = path(field, "assignment");
        if !f.assignment.is_empty() && f.assignment.len() != followers {
            return Err(ConvertError::invalid(
                at,
                format!(
                    "{} entries for {followers} followers (give one per follower or none)",
                    f.assignment.len()
                ),
            ));
        }
        if let Some((i, a)) = f.assignment.iter().enumerate().find(|(_, a)| **a as usize >= models.len()) {
            return Err(ConvertError::invalid(
                format!("{at}[{i}]"),
                format!("model {a} of {} cascade_models", models.len()),
            ));
        }
        out.followers =
            FollowerModel::Cascade { models, assignment: f.assignment.iter().map(|&a| a as usize).collect() };
    } else if !f.assignment.is_empty() {
        return Err(ConvertError::invalid(path(field, "assignment"), "needs cascade_models"));
    }
    out.disturbance = f
        .disturbance
        .as_ref()
        .map(|g| gauss_markov_from_proto(&path(field, "disturbance"), g))
        .transpose()?;
    out.leader_noise = f
        .leader_noise
        .as_ref()
        .map(|g| gauss_markov_from_proto(&path(field, "leader_noise"), g))
        .transpose()?;
    Ok(out)
}

/// An ensemble on the wire.
pub fn ensemble_to_proto(e: &Ensemble) -> v1::Ensemble {
    let (risk, alpha) = match e.risk {
        Risk::Mean => (v1::RiskMeasure::Mean, None),
        Risk::Worst => (v1::RiskMeasure::Worst, None),
        Risk::Cvar { alpha } => (v1::RiskMeasure::Cvar, Some(alpha)),
    };
    v1::Ensemble {
        members: e.members.iter().map(cascade_to_proto).collect(),
        samples: Some(e.samples as u32),
        risk: risk as i32,
        cvar_alpha: alpha,
    }
}

/// A wire ensemble (at `field`), checked.
pub fn ensemble_from_proto(field: &str, e: &v1::Ensemble) -> Result<Ensemble, ConvertError> {
    let members = e
        .members
        .iter()
        .enumerate()
        .map(|(i, m)| cascade_from_proto(&format!("{}[{i}]", path(field, "members")), m))
        .collect::<Result<Vec<_>, _>>()?;
    let risk = match v1::RiskMeasure::try_from(e.risk) {
        Ok(v1::RiskMeasure::Unspecified | v1::RiskMeasure::Mean) => Risk::Mean,
        Ok(v1::RiskMeasure::Worst) => Risk::Worst,
        Ok(v1::RiskMeasure::Cvar) => Risk::Cvar { alpha: e.cvar_alpha.unwrap_or(CVAR_ALPHA) },
        Err(_) => {
            return Err(ConvertError::invalid(
                path(field, "risk"),
                format!("unknown risk measure {}", e.risk),
            ));
        }
    };
    if e.cvar_alpha.is_some() && !matches!(risk, Risk::Cvar { .. }) {
        return Err(ConvertError::invalid(path(field, "cvar_alpha"), "only RISK_MEASURE_CVAR takes a level"));
    }
    let ensemble = Ensemble { members, samples: e.samples.map_or(ENSEMBLE_SAMPLES, |s| s as usize), risk };
    ensemble.validate().map_err(|err| {
        use swarmgear_optimizer::error::OptimizerError;
        let at = match &err {
            OptimizerError::InvalidSetting { field: f, .. } => match *f {
                "ensemble.members" => "members",
                "ensemble.samples" => "samples",
                "ensemble.risk.alpha" => "cvar_alpha",
                _ => "",
            },
            _ => "",
        };
        ConvertError::invalid(if at.is_empty() { field.to_owned() } else { path(field, at) }, err)
    })?;
    Ok(ensemble)
}

/// A fleet's score on the wire.
pub fn fleet_score_to_proto(f: &FleetScore) -> v1::FleetScore {
    v1::FleetScore {
        members: f.members.iter().map(|&m| m as u32).collect(),
        objective: f.objective,
        rms_error_m: f.rms_m,
        max_error_m: f.max_m,
    }
}

/// A wire fleet score.
pub fn fleet_score_from_proto(f: &v1::FleetScore) -> FleetScore {
    FleetScore {
        members: f.members.iter().map(|&m| m as usize).collect(),
        objective: f.objective,
        rms_m: f.rms_error_m,
        max_m: f.max_error_m,
    }
}
