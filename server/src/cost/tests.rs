//! The cost model's counts against what conversion and the simulator really produce.

use swarmgear_proto::convert;
use swarmgear_proto::v1;
use tonic_types::StatusExt;

use super::*;

fn lawnmower(lanes: u32, length: f64, spacing: f64) -> v1::Trajectory {
    v1::Trajectory {
        kind: Some(v1::trajectory::Kind::Lawnmower(v1::Lawnmower {
            origin: Some(v1::Vec3 { x: 0.0, y: 0.0, z: 1.0 }),
            lane_length_m: length,
            lane_spacing_m: spacing,
            lanes,
            heading_rad: None,
            profile: Some(v1::SpeedProfile {
                v_max_m_s: Some(0.9),
                a_max_m_s2: Some(0.6),
                dwell_s: Some(0.5),
            }),
        })),
        sample_period_s: Some(0.02),
    }
}

#[test]
fn generated_sample_counts_equal_the_generators() {
    let square = v1::Trajectory {
        kind: Some(v1::trajectory::Kind::PaperSquare(v1::PaperSquare::default())),
        sample_period_s: None,
    };
    let cases = [square, lawnmower(7, 3.0, 0.4), lawnmower(1, 0.05, 1.0)];
    for t in cases {
        let generated = convert::trajectory("leader", Some(&t)).expect("valid").len() as f64;
        let predicted = wire::leader_samples(Some(&t));
        // The generator stops at the last grid time not after the end: at most one sample less.
        assert!((predicted - generated).abs() <= 1.0, "predicted {predicted}, generated {generated}");
    }
}

#[test]
fn counts_the_wire_cannot_read_are_left_to_conversion() {
    // NaN lane length: conversion refuses it; the wire pass predicts no samples for it.
    assert!(wire::leader_samples(Some(&lawnmower(3, f64::NAN, 0.5))).is_finite());
    // Finite points too far apart to subtract: an infinite flight, refused as such.
    let far = v1::Trajectory {
        kind: Some(v1::trajectory::Kind::Line(v1::Line {
            start: Some(v1::Vec3 { x: -1e308, y: 0.0, z: 1.0 }),
            end: Some(v1::Vec3 { x: 1e308, y: 0.0, z: 1.0 }),
            profile: None,
        })),
        sample_period_s: None,
    };
    assert_eq!(wire::leader_samples(Some(&far)), f64::INFINITY);
}

#[test]
fn a_swarm_run_counts_its_steps_after_resampling() {
    let sim = v1::SwarmSimulation {
        leader: Some(lawnmower(4, 2.0, 0.5)),
        swarm: Some(v1::SwarmSetup {
            topology: Some(v1::Topology {
                kind: Some(v1::topology::Kind::Preset(v1::PresetTopology {
                    preset: v1::TopologyPreset::Ring as i32,
                    followers: 6,
                })),
            }),
            control_period_s: Some(0.05),
            ..Default::default()
        }),
        controller: Some(v1::swarm_simulation::Controller::Impedance(v1::ImpedanceParams {
            mass_kg: 1.9,
            damping_n_s_m: 12.6,
            stiffness_n_m: 20.88,
            ..Default::default()
        })),
    };
    let scenario = convert::swarm_simulation("swarm", &sim, 1).expect("valid");
    let estimate = swarm_simulation(&scenario.config, false, false);
    let simulator = swarmgear_model::swarm::Simulator::new(&scenario.config).expect("builds");
    assert_eq!(estimate.leader_samples, simulator.steps() as f64);
    assert_eq!(estimate.followers, 6.0);
}

#[test]
fn every_limit_passed_is_named_with_its_prediction() {
    let limits = Limits { max_followers: 10, max_message_bytes: 4096, ..Limits::default() };
    let e = Estimate {
        followers: 11.0,
        followers_field: Some("swarm.swarm.topology".into()),
        response_bytes: 1e9,
        ..Estimate::default()
    };
    let status = e.check(&limits, "swarm").expect_err("two limits passed");
    assert_eq!(status.code(), Code::ResourceExhausted);
    let quota = status.get_details_quota_failure().expect("QuotaFailure");
    let subjects: Vec<&str> = quota.violations.iter().map(|v| v.subject.as_str()).collect();
    assert_eq!(subjects, ["max_followers: swarm.swarm.topology", "max_message_bytes: swarm"]);
    assert_eq!(quota.violations[0].description, "predicted 11 followers; the limit is 10");
    assert!(quota.violations[1].description.starts_with("predicted 1000000000 response bytes"));
    // A NaN prediction is refused, never waved through.
    let nan = Estimate { cpu_s: f64::NAN, ..Estimate::default() };
    assert!(nan.check(&Limits::default(), "x").is_err());
    assert!(Estimate::default().check(&Limits::default(), "x").is_ok());
}

#[test]
fn physics_walks_are_counted_at_their_own_cost() {
    use swarmgear_optimizer::gait_tuning::{FidelitySettings, GaitTuningRequest, WalkerFidelity};
    let kinematic = GaitTuningRequest::default();
    let physics = GaitTuningRequest {
        fidelity: FidelitySettings { inner: WalkerFidelity::Physics, ..FidelitySettings::default() },
        ..GaitTuningRequest::default()
    };
    let (k, p) = (estimate::gait(&kinematic), estimate::gait(&physics));
    // A kinematic command costs ~1.2 µs a trial; a physics command is, at the bounds' shortest
    // period of 0.01 s, 20 steps of ~9 µs a trial: ~150× (less: the settling's share and the final
    // kinematic walk count in both).
    let ratio = p.cpu_s / k.cpu_s;
    assert!(ratio > 100.0, "physics inner loop predicted only {ratio:.1}× the kinematic one");
    // Re-ranking adds one physics walk per candidate to the kinematic search.
    let rerank = |top_k| {
        estimate::gait(&GaitTuningRequest {
            fidelity: FidelitySettings { rerank_top_k: top_k, ..FidelitySettings::default() },
            ..GaitTuningRequest::default()
        })
        .cpu_s
    };
    let one = rerank(1) - k.cpu_s;
    assert!(one > 0.1, "one physics walk of the 1 m gaits predicted {one} s");
    assert!(((rerank(8) - k.cpu_s) / one - 8.0).abs() < 1e-9);
    // Ideal servos make every physics trial the same walk: one per candidate.
    let ideal = |fidelity| GaitTuningRequest {
        walker: swarmgear_model::walker::WalkerConfig::ideal(),
        fidelity,
        ..GaitTuningRequest::default()
    };
    let physics_inner = FidelitySettings { inner: WalkerFidelity::Physics, ..FidelitySettings::default() };
    let ideal_physics = estimate::gait(&ideal(physics_inner));
    assert!(ideal_physics.cpu_s < p.cpu_s / 2.0, "{} vs {}", ideal_physics.cpu_s, p.cpu_s);
}
