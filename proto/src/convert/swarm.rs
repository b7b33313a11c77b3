//! The swarm side: topologies through the model's preset and `Topology::custom` constructors,
//! formation offsets, the drone model, impedance and APF gains, the safety filter, and a whole
//! `SwarmSimulation` as a model `SwarmConfig`.

use std::f64::consts::FRAC_PI_2;

use swarmgear_model::Vec3;
use swarmgear_model::apf::ApfParams;
use swarmgear_model::drone::{DroneError, DroneParams};
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{
    Controller, CoupledScheme, MAX_CONTROL_PERIOD_S, MIN_CONTROL_PERIOD_S, MetricsOptions, OffsetFrame,
    SwarmConfig,
};
use swarmgear_model::topology::{Topology, TopologyError};
use swarmgear_optimizer::placement::{FilterStrategy, HalfSpace, SafetyFilterSettings};

use super::trajectory::{positive, positive_or, trajectory};
use super::{ConvertError, finite, path, vec3};
use crate::v1;

/// The default control period, s (SPEC §6).
pub const DEFAULT_CONTROL_PERIOD_S: f64 = 0.025;

/// A swarm simulation ready to run: the model's configuration and, when the request asks for it,
/// the settings of the QP safety filter put in the loop.
#[derive(Debug, Clone, PartialEq)]
pub struct SwarmScenario {
    /// The model's configuration.
    pub config: SwarmConfig,
    /// The safety filter's settings; `None` = no filter.
    pub safety_filter: Option<SafetyFilterSettings>,
}

/// The topology at `field`.
pub fn topology(field: &str, t: Option<&v1::Topology>) -> Result<Topology, ConvertError> {
    let t = t.ok_or_else(|| ConvertError::missing(field))?;
    match t.kind.as_ref().ok_or_else(|| ConvertError::missing(path(field, "kind")))? {
        v1::topology::Kind::Preset(p) => {
            let f = path(field, "preset");
            let n = p.followers as usize;
            let built = match v1::TopologyPreset::try_from(p.preset) {
                Ok(v1::TopologyPreset::Star) => Topology::star(n),
                Ok(v1::TopologyPreset::Ring) => Topology::ring(n),
                Ok(v1::TopologyPreset::Tree) => Topology::tree(n),
                _ => {
                    return Err(ConvertError::invalid(
                        path(&f, "preset"),
                        format!("unknown preset {}", p.preset),
                    ));
                }
            };
            built.map_err(|e| ConvertError::invalid(path(&f, "followers"), e))
        }
        v1::topology::Kind::Edges(e) => {
            let f = path(field, "edges");
            let edges: Vec<(usize, usize)> = e.edges.iter().map(|x| (x.a as usize, x.b as usize)).collect();
            Topology::custom(e.followers as usize, &edges).map_err(|err| {
                let at = match &err {
                    TopologyError::NoFollowers => path(&f, "followers"),
                    TopologyError::IndexOutOfRange { edge, .. }
                    | TopologyError::SelfLink { edge, .. }
                    | TopologyError::DuplicateEdge { edge, .. } => format!("{f}.edges[{edge}]"),
                    TopologyError::Disconnected { .. } | TopologyError::NoSpectrum { .. } => {
                        path(&f, "edges")
                    }
                };
                ConvertError::invalid(at, err)
            })
        }
    }
}

/// The follower offsets and their frame for `followers` followers (absent = the regular polygon
/// with its defaults: circumradius 0.6 m, phase π/2, height 0, the paper-square triangle for 3).
pub fn offsets(
    field: &str,
    f: Option<&v1::Formation>,
    followers: usize,
) -> Result<(Vec<Vec3>, OffsetFrame), ConvertError> {
    let frame = match f.map(|f| v1::OffsetFrame::try_from(f.frame)) {
        None | Some(Ok(v1::OffsetFrame::Unspecified | v1::OffsetFrame::World)) => OffsetFrame::World,
        Some(Ok(v1::OffsetFrame::LeaderHeading)) => OffsetFrame::LeaderHeading,
        Some(Err(_)) => {
            return Err(ConvertError::invalid(path(field, "frame"), "unknown frame"));
        }
    };
    let polygon = |p: &v1::RegularPolygon| -> Result<Vec<Vec3>, ConvertError> {
        let f = path(field, "polygon");
        let r = positive_or(&path(&f, "circumradius_m"), p.circumradius_m, 0.6)?;
        let phase = finite(&path(&f, "phase_rad"), p.phase_rad.unwrap_or(FRAC_PI_2))?;
        let h = finite(&path(&f, "height_m"), p.height_m.unwrap_or(0.0))?;
        Ok((0..followers)
            .map(|i| {
                let a = phase + std::f64::consts::TAU * i as f64 / followers as f64;
                Vec3::new(r * a.cos(), r * a.sin(), h)
            })
            .collect())
    };
    let offsets = match f.and_then(|f| f.kind.as_ref()) {
        None => polygon(&v1::RegularPolygon::default())?,
        Some(v1::formation::Kind::Polygon(p)) => polygon(p)?,
        Some(v1::formation::Kind::Offsets(list)) => {
            let f = path(field, "offsets.offsets");
            if list.offsets.len() != followers {
                return Err(ConvertError::invalid(
                    f,
                    format!("needs one offset per follower ({followers}), got {}", list.offsets.len()),
                ));
            }
            list.offsets
                .iter()
                .enumerate()
                .map(|(i, o)| vec3(&format!("{f}[{i}]"), Some(o)))
                .collect::<Result<_, _>>()?
        }
    };
    Ok((offsets, frame))
}

/// The follower model; absent fields keep the model crate's calibration ([`DroneParams::default`]).
pub fn drone_params(field: &str, d: Option<&v1::DroneModel>) -> Result<DroneParams, ConvertError> {
    let base = DroneParams::default();
    let Some(d) = d else { return Ok(base) };
    let non_negative = |name: &str, v: Option<f64>, default: f64| {
        let v = v.unwrap_or(default);
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(ConvertError::invalid(path(field, name), format!("must be >= 0, got {v}")))
        }
    };
    let params = DroneParams {
        omega: positive_or(&path(field, "omega_d_rad_s"), d.omega_d_rad_s, base.omega)?,
        zeta: positive_or(&path(field, "zeta_d"), d.zeta_d, base.zeta)?,
        latency: non_negative("latency_s", d.latency_s, base.latency)?,
        v_max: positive_or(&path(field, "v_max_m_s"), d.v_max_m_s, base.v_max)?,
        a_max: positive_or(&path(field, "a_max_m_s2"), d.a_max_m_s2, base.a_max)?,
        noise_std: non_negative("noise_std_m", d.noise_std_m, base.noise_std)?,
        substeps: base.substeps,
        velocity_feedforward: feedforward_gain(field, d.velocity_feedforward)?,
    };
    params.validate().map_err(|e| {
        // Name the wire field the model's rule is about (e.g. the latency bound).
        let at = match &e {
            DroneError::NonFinite { name, .. } | DroneError::OutOfRange { name, .. } => match *name {
                "omega" => path(field, "omega_d_rad_s"),
                "zeta" => path(field, "zeta_d"),
                "latency" => path(field, "latency_s"),
                "v_max" => path(field, "v_max_m_s"),
                "a_max" => path(field, "a_max_m_s2"),
                "noise_std" => path(field, "noise_std_m"),
                "velocity_feedforward" => path(field, "velocity_feedforward"),
                _ => field.to_owned(),
            },
            _ => field.to_owned(),
        };
        ConvertError::invalid(at, e)
    })?;
    Ok(params)
}

/// The follower's velocity feed-forward gain: absent is 0 (SPEC §4's model), else in [0, 2].
fn feedforward_gain(field: &str, k: Option<f64>) -> Result<f64, ConvertError> {
    let k = k.unwrap_or(0.0);
    if k.is_finite() && (0.0..=2.0).contains(&k) {
        Ok(k)
    } else {
        Err(ConvertError::invalid(path(field, "velocity_feedforward"), format!("must be in [0, 2], got {k}")))
    }
}

/// Impedance gains from the wire (M, D, K, K_v; the reported ω_n and ζ are ignored).
pub fn impedance_from_proto(field: &str, p: &v1::ImpedanceParams) -> Result<ImpedanceParams, ConvertError> {
    let params = ImpedanceParams {
        m: positive(&path(field, "mass_kg"), p.mass_kg)?,
        d: finite(&path(field, "damping_n_s_m"), p.damping_n_s_m)?,
        k: positive(&path(field, "stiffness_n_m"), p.stiffness_n_m)?,
        kv: finite(&path(field, "velocity_gain_n_s_m"), p.velocity_gain_n_s_m)?,
    };
    if params.d < 0.0 {
        return Err(ConvertError::invalid(
            path(field, "damping_n_s_m"),
            format!("must be >= 0, got {}", params.d),
        ));
    }
    params.validate().map_err(|e| ConvertError::invalid(field, e))?;
    Ok(params)
}

/// Impedance gains on the wire, with the derived ω_n and ζ filled.
pub fn impedance_to_proto(p: &ImpedanceParams) -> v1::ImpedanceParams {
    v1::ImpedanceParams {
        mass_kg: p.m,
        damping_n_s_m: p.d,
        stiffness_n_m: p.k,
        velocity_gain_n_s_m: p.kv,
        omega_n_rad_s: p.omega_n(),
        zeta: p.zeta(),
    }
}

/// APF gains from the wire.
pub fn apf_from_proto(field: &str, p: &v1::ApfParams) -> Result<ApfParams, ConvertError> {
    let params = ApfParams {
        k_att: positive(&path(field, "attraction_gain_1_s"), p.attraction_gain_1_s)?,
        k_rep: finite(&path(field, "repulsion_gain_m2_s"), p.repulsion_gain_m2_s)?,
        d0: positive(&path(field, "repulsion_range_m"), p.repulsion_range_m)?,
        v_max: positive(&path(field, "v_max_m_s"), p.v_max_m_s)?,
    };
    params.validate().map_err(|e| ConvertError::invalid(field, e))?;
    Ok(params)
}

/// APF gains on the wire.
pub fn apf_to_proto(p: &ApfParams) -> v1::ApfParams {
    v1::ApfParams {
        attraction_gain_1_s: p.k_att,
        repulsion_gain_m2_s: p.k_rep,
        repulsion_range_m: p.d0,
        v_max_m_s: p.v_max,
    }
}

/// The wire's safety-filter strategy (an unknown number is invalid).
pub fn filter_strategy(field: &str, value: i32) -> Result<FilterStrategy, ConvertError> {
    match v1::SafetyFilterStrategy::try_from(value) {
        Ok(v1::SafetyFilterStrategy::Unspecified | v1::SafetyFilterStrategy::Decomposed) => {
            Ok(FilterStrategy::Decomposed)
        }
        Ok(v1::SafetyFilterStrategy::Decentralized) => Ok(FilterStrategy::Decentralized),
        Err(_) => Err(ConvertError::invalid(field, format!("unknown safety-filter strategy {value}"))),
    }
}

/// A safety-filter strategy on the wire; the all-in-one reference QP (n² rows) is not served.
pub fn filter_strategy_to_proto(field: &str, s: FilterStrategy) -> Result<i32, ConvertError> {
    match s {
        FilterStrategy::Decomposed => Ok(v1::SafetyFilterStrategy::Decomposed as i32),
        FilterStrategy::Decentralized => Ok(v1::SafetyFilterStrategy::Decentralized as i32),
        FilterStrategy::AllInOne => {
            Err(ConvertError::unsupported(field, "the all-in-one reference QP (n² rows) is not served"))
        }
    }
}

/// The safety filter's settings: the request's separation and speed bound, activation range
/// (default 3·d_min) and barrier rate (default 0.5); the model's defaults for the rest.
pub fn safety_filter_settings(
    field: &str,
    s: &v1::SafetyFilterSettings,
) -> Result<SafetyFilterSettings, ConvertError> {
    let d_min = positive(&path(field, "min_separation_m"), s.min_separation_m)?;
    let mut settings = SafetyFilterSettings {
        d_min,
        v_max: positive(&path(field, "max_speed_m_s"), s.max_speed_m_s)?,
        pair_range: positive_or(&path(field, "activation_range_m"), s.activation_range_m, 3.0 * d_min)?,
        barrier_rate: positive_or(
            &path(field, "barrier_rate"),
            s.barrier_rate,
            SafetyFilterSettings::default().barrier_rate,
        )?,
        strategy: filter_strategy(&path(field, "strategy"), s.strategy)?,
        ..SafetyFilterSettings::default()
    };
    if let Some(b) = &s.geofence {
        let f = path(field, "geofence");
        let lo = vec3(&path(&f, "min"), b.min.as_ref())?;
        let hi = vec3(&path(&f, "max"), b.max.as_ref())?;
        for axis in 0..3 {
            if lo[axis] > hi[axis] {
                return Err(ConvertError::invalid(path(&f, "max"), "every component must be >= min's"));
            }
            let mut n = [0.0; 3];
            n[axis] = 1.0;
            settings.geofence.push(HalfSpace::new(n, hi[axis]));
            n[axis] = -1.0;
            settings.geofence.push(HalfSpace::new(n, -lo[axis]));
        }
    }
    settings.validate().map_err(|e| ConvertError::invalid(field, e))?;
    Ok(settings)
}

/// The parts of a `SwarmSetup` every call shares: topology, offsets, frame, drones, period and
/// the safety filter.
pub(crate) struct Setup {
    pub topology: Topology,
    pub offsets: Vec<Vec3>,
    pub frame: OffsetFrame,
    pub drone: DroneParams,
    pub fidelity: swarmgear_model::swarm::Fidelity,
    pub dt: f64,
    pub safety_filter: Option<SafetyFilterSettings>,
}

pub(crate) fn setup(field: &str, s: Option<&v1::SwarmSetup>) -> Result<Setup, ConvertError> {
    let s = s.ok_or_else(|| ConvertError::missing(field))?;
    let topology = topology(&path(field, "topology"), s.topology.as_ref())?;
    let (offsets, frame) = offsets(&path(field, "formation"), s.formation.as_ref(), topology.followers())?;
    let drone = drone_params(&path(field, "drone"), s.drone.as_ref())?;
    let dt = s.control_period_s.unwrap_or(DEFAULT_CONTROL_PERIOD_S);
    if !(dt.is_finite() && (MIN_CONTROL_PERIOD_S..=MAX_CONTROL_PERIOD_S).contains(&dt)) {
        return Err(ConvertError::invalid(
            path(field, "control_period_s"),
            format!("must be in [{MIN_CONTROL_PERIOD_S}, {MAX_CONTROL_PERIOD_S}] s, got {dt}"),
        ));
    }
    let safety_filter = s
        .safety_filter
        .as_ref()
        .map(|f| safety_filter_settings(&path(field, "safety_filter"), f))
        .transpose()?;
    let fidelity = super::fidelity::fidelity_from_proto(
        &path(field, "fidelity"),
        s.fidelity.as_ref(),
        topology.followers(),
    )?;
    Ok(Setup { topology, offsets, frame, drone, fidelity, dt, safety_filter })
}

/// A `SwarmSimulation` (at `field`, e.g. `swarm`) as a runnable scenario with the given seed.
pub fn swarm_simulation(
    field: &str,
    s: &v1::SwarmSimulation,
    seed: u64,
) -> Result<SwarmScenario, ConvertError> {
    let leader = trajectory(&path(field, "leader"), s.leader.as_ref())?;
    let setup = setup(&path(field, "swarm"), s.swarm.as_ref())?;
    let controller = match s.controller.as_ref() {
        Some(v1::swarm_simulation::Controller::Impedance(p)) => Controller::Impedance {
            params: impedance_from_proto(&path(field, "impedance"), p)?,
            topology: setup.topology,
        },
        Some(v1::swarm_simulation::Controller::Apf(p)) => {
            Controller::Apf(apf_from_proto(&path(field, "apf"), p)?)
        }
        None => return Err(ConvertError::missing(path(field, "controller"))),
    };
    let config = SwarmConfig {
        leader,
        offsets: setup.offsets,
        frame: setup.frame,
        controller,
        drone: setup.drone,
        fidelity: setup.fidelity,
        dt: setup.dt,
        seed,
        scheme: CoupledScheme::Auto,
        metrics: MetricsOptions { per_drone_delay: true, ..MetricsOptions::default() },
    };
    config.validate().map_err(|e| ConvertError::invalid(field, e))?;
    Ok(SwarmScenario { config, safety_filter: setup.safety_filter })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edges(followers: u32, links: &[(u32, u32)]) -> v1::Topology {
        v1::Topology {
            kind: Some(v1::topology::Kind::Edges(v1::EdgeList {
                followers,
                edges: links.iter().map(|&(a, b)| v1::Edge { a, b }).collect(),
            })),
        }
    }

    #[test]
    fn disconnected_and_bad_edges_name_the_field() {
        let e = topology("swarm.topology", Some(&edges(3, &[(0, 1), (1, 2)]))).expect_err("f3 unlinked");
        assert_eq!(e.field(), "swarm.topology.edges.edges");
        let e = topology("t", Some(&edges(2, &[(0, 1), (1, 1)]))).expect_err("self loop");
        assert_eq!(e.field(), "t.edges.edges[1]");
        assert!(topology("t", Some(&edges(2, &[(0, 1), (1, 2)]))).is_ok());
    }

    #[test]
    fn default_formation_is_the_paper_triangle() {
        let (o, frame) = offsets("f", None, 3).expect("valid");
        assert_eq!(frame, OffsetFrame::World);
        for (a, b) in o.iter().zip(swarmgear_model::swarm::paper_square_offsets()) {
            assert!((a - b).norm() < 1e-12, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn impedance_round_trips() {
        let p = ImpedanceParams { m: 1.9, d: 12.6, k: 20.88, kv: -12.0 };
        let wire = impedance_to_proto(&p);
        assert!((wire.omega_n_rad_s - (20.88f64 / 1.9).sqrt()).abs() < 1e-12);
        assert_eq!(impedance_from_proto("p", &wire).expect("valid"), p);
        let bad = v1::ImpedanceParams { mass_kg: f64::NAN, ..wire };
        assert_eq!(impedance_from_proto("p", &bad).expect_err("NaN").field(), "p.mass_kg");
    }
    #[test]
    fn drone_model_round_trips_with_the_feedforward_gain() {
        let p = DroneParams { velocity_feedforward: 0.8, latency: 0.04, ..DroneParams::default() };
        let wire = crate::convert::drone_model_to_proto(&p).expect("wire");
        assert_eq!(wire.velocity_feedforward, Some(0.8));
        assert_eq!(drone_params("swarm.drone", Some(&wire)).expect("valid"), p);
        // Absent: SPEC §4's model.
        let old = v1::DroneModel { velocity_feedforward: None, ..wire };
        assert_eq!(drone_params("d", Some(&old)).expect("valid").velocity_feedforward, 0.0);
        for bad in [-0.1, 2.5, f64::NAN] {
            let w = v1::DroneModel { velocity_feedforward: Some(bad), ..wire };
            assert_eq!(
                drone_params("d", Some(&w)).expect_err("out of range").field(),
                "d.velocity_feedforward"
            );
        }
    }
}
