//! The batch run against one candidate at a time, bit for bit, on every metric option, with lanes
//! that fail and batches of every width; and the fallback for simulators that are no symmetric
//! star.

use super::*;
use crate::drone::DroneParams;
use crate::swarm::{CoupledScheme, MetricsOptions, SwarmConfig, scale};
use crate::topology::Topology;

fn star(metrics: MetricsOptions, drone: DroneParams) -> Simulator {
    let cfg = SwarmConfig {
        metrics,
        drone,
        ..SwarmConfig::paper_square(Controller::Impedance {
            params: ImpedanceParams::default(),
            topology: Topology::star(3).unwrap(),
        })
    };
    Simulator::new(&cfg).unwrap()
}

/// `count` candidates spread over ω_n 0.5–8 rad/s and K_v −30…30, ζ 1 and a few not.
fn candidates(count: usize) -> Vec<ImpedanceParams> {
    (0..count)
        .map(|i| {
            let f = i as f64 / count.max(2) as f64;
            let omega: f64 = 0.5 * 16f64.powf(f);
            let k = 1.9 * omega * omega;
            let zeta = if i % 5 == 4 { 0.7 } else { 1.0 };
            ImpedanceParams {
                m: 1.9,
                d: 2.0 * zeta * (1.9 * k).sqrt(),
                k,
                kv: -30.0 + 60.0 * ((i * 7) % count) as f64 / count as f64,
            }
        })
        .collect()
}

fn one_at_a_time(sim: &mut Simulator, params: &[ImpedanceParams]) -> Vec<Result<SwarmMetrics, SwarmError>> {
    params.iter().map(|p| sim.set_impedance(p).and_then(|()| sim.run_metrics(&mut PassThrough))).collect()
}

#[test]
fn a_batch_equals_one_candidate_at_a_time_bit_for_bit() {
    let options = [
        MetricsOptions::default().objective_only(),
        MetricsOptions::default(),
        MetricsOptions { per_drone_delay: true, ..MetricsOptions::default() },
    ];
    let drones = [DroneParams::default(), hard_drone()];
    for metrics in options {
        for drone in drones {
            for width in [1, 3, 8, 13, 64] {
                let params = candidates(width);
                let mut sim = star(metrics, drone);
                let batch = sim.batch_with(&params, LaneUse::Always).unwrap();
                let single = one_at_a_time(&mut star(metrics, drone), &params);
                assert_eq!(batch, single, "{metrics:?} {drone:?} width {width}");
            }
        }
    }
}

#[test]
fn bad_lanes_fail_alone_and_the_simulator_keeps_its_parameters() {
    let mut params = candidates(6);
    params[2].k = -1.0;
    params[4].m = 0.0;
    let mut sim = star(MetricsOptions::default().objective_only(), DroneParams::default());
    let before = sim.config().clone();
    let batch = sim.run_metrics_batch(&params).unwrap();
    assert!(matches!(batch[2], Err(SwarmError::Impedance(_))), "{:?}", batch[2]);
    assert!(matches!(batch[4], Err(SwarmError::Impedance(_))), "{:?}", batch[4]);
    assert_eq!(
        batch,
        one_at_a_time(&mut star(MetricsOptions::default().objective_only(), DroneParams::default()), &params)
    );
    assert_eq!(sim.config(), &before);
    assert!(batch.iter().enumerate().all(|(i, r)| r.is_ok() == (i != 2 && i != 4)));
}

#[test]
fn other_simulators_run_the_candidates_one_at_a_time() {
    // A ring and a noisy star take the one-at-a-time path, with the same results.
    let ring = SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: Topology::ring(3).unwrap(),
    });
    let mut noisy = SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: Topology::star(3).unwrap(),
    });
    noisy.drone.noise_std = 0.01;
    let params = candidates(4);
    for cfg in [ring, noisy] {
        let mut sim = Simulator::new(&cfg).unwrap();
        let batch = sim.run_metrics_batch(&params).unwrap();
        assert_eq!(batch, one_at_a_time(&mut Simulator::new(&cfg).unwrap(), &params));
        assert_eq!(sim.config(), &cfg, "its own parameters back");
    }
    let apf = SwarmConfig::paper_square(Controller::Apf(crate::apf::ApfParams::default()));
    assert!(matches!(
        Simulator::new(&apf).unwrap().run_metrics_batch(&params),
        Err(SwarmError::NotImpedance)
    ));
}

#[test]
fn a_cancelled_batch_stops() {
    let mut sim = star(MetricsOptions::default(), DroneParams::default());
    let token = CancelToken::new();
    token.cancel();
    sim.set_cancel(Some(token));
    assert!(matches!(sim.run_metrics_batch(&candidates(4)), Err(SwarmError::Cancelled { .. })));
}

#[test]
fn every_vector_tier_gives_the_portable_bits() {
    use crate::simd::{Tier, with_tier_limit};
    let drone = DroneParams {
        latency: 0.037,
        velocity_feedforward: 0.8,
        a_max: 1.5,
        v_max: 0.6,
        ..DroneParams::default()
    };
    let params = candidates(11);
    let run = |limit| {
        with_tier_limit(limit, || {
            let mut sim = star(MetricsOptions::default(), drone);
            format!("{:?}", sim.run_metrics_batch(&params).unwrap())
        })
    };
    let portable = run(Tier::Portable);
    for limit in [Tier::Avx2, Tier::Avx512] {
        assert!(portable == run(limit), "the {limit:?} and portable batch kernels differ");
    }
}

/// Small coupled formations, which run in lanes across candidates (`coupled`): the scale curve's
/// circle ring and grid tree, on the modal and the sparse scheme, in the world and the heading
/// frame, with the objective's metrics.
fn coupled(links: scale::Links, n: usize, scheme: CoupledScheme, drone: DroneParams) -> SwarmConfig {
    let shape = if links == scale::Links::Ring { scale::Shape::Circle } else { scale::Shape::Grid };
    let mut cfg = scale::formation(shape, links, n).unwrap();
    cfg.metrics = MetricsOptions::default().objective_only();
    cfg.scheme = scheme;
    cfg.drone = drone;
    cfg
}

/// The drone of the bit-for-bit tests whose limits bind, with a fractional latency and feed-forward.
fn hard_drone() -> DroneParams {
    DroneParams {
        latency: 0.037,
        velocity_feedforward: 0.8,
        a_max: 1.5,
        v_max: 0.6,
        substeps: 2,
        ..DroneParams::default()
    }
}

#[test]
fn a_coupled_batch_equals_one_candidate_at_a_time_bit_for_bit() {
    let mut configs = Vec::new();
    for links in [scale::Links::Ring, scale::Links::Tree] {
        for scheme in [CoupledScheme::Modal, CoupledScheme::Sparse] {
            configs.push(coupled(links, 10, scheme, DroneParams::default()));
        }
    }
    let mut heading = coupled(scale::Links::Ring, 5, CoupledScheme::Sparse, hard_drone());
    heading.frame = crate::swarm::OffsetFrame::LeaderHeading;
    configs.push(heading);
    configs.push(coupled(scale::Links::Tree, 16, CoupledScheme::Modal, hard_drone()));
    configs.push(coupled(scale::Links::Ring, 48, CoupledScheme::Modal, DroneParams::default()));
    configs.push(coupled(scale::Links::Ring, 2, CoupledScheme::Sparse, DroneParams::default()));
    // Noise, common to the candidates: measurement noise, a disturbance, a noisy leader estimate
    // (each alone and all together), on both schemes and on a star that is not symmetric.
    let gm = |sigma: f64, tau: f64| {
        Some(crate::drone::GaussMarkovParams {
            sigma_m: [sigma, 0.8 * sigma, 0.5 * sigma],
            correlation_time_s: [tau; 3],
        })
    };
    for scheme in [CoupledScheme::Modal, CoupledScheme::Sparse] {
        let mut measured = coupled(scale::Links::Ring, 6, scheme, hard_drone());
        measured.drone.noise_std = 0.01;
        let mut displaced = coupled(scale::Links::Tree, 7, scheme, DroneParams::default());
        displaced.fidelity.disturbance = gm(0.03, 0.5);
        let mut leader = coupled(scale::Links::Ring, 5, scheme, DroneParams::default());
        leader.fidelity.leader_noise = gm(0.005, 0.1);
        let mut all = coupled(scale::Links::Ring, 8, scheme, hard_drone());
        all.drone.noise_std = 0.02;
        all.fidelity.disturbance = gm(0.02, 0.3);
        all.fidelity.leader_noise = gm(0.01, 0.2);
        configs.extend([measured, displaced, leader, all]);
    }
    let mut noisy_star = star(MetricsOptions::default().objective_only(), hard_drone()).config().clone();
    noisy_star.drone.noise_std = 0.01;
    noisy_star.fidelity.leader_noise = gm(0.005, 0.1);
    let mut turning_star =
        star(MetricsOptions::default().objective_only(), DroneParams::default()).config().clone();
    turning_star.frame = crate::swarm::OffsetFrame::LeaderHeading;
    configs.extend([noisy_star, turning_star]);
    for cfg in configs {
        for width in [2, 8, 13] {
            let params = candidates(width);
            let mut sim = Simulator::new(&cfg).unwrap();
            assert!(sim.coupled_lanes(), "{:?} {:?}", cfg.scheme, cfg.frame);
            let batch = sim.batch_with(&params, LaneUse::Always).unwrap();
            let single = one_at_a_time(&mut Simulator::new(&cfg).unwrap(), &params);
            assert_eq!(
                format!("{batch:?}"),
                format!("{single:?}"),
                "{:?} {:?} width {width}",
                cfg.scheme,
                cfg.frame
            );
            assert!(batch.iter().all(Result::is_ok));
            assert_eq!(sim.config(), &cfg, "its own parameters back");
        }
    }
}

#[test]
fn coupled_lanes_that_fail_fail_alone() {
    let cfg = coupled(scale::Links::Ring, 6, CoupledScheme::Sparse, DroneParams::default());
    let mut params = candidates(9);
    params[1].m = -1.0;
    // A link gain the RK4 overflows on: its setpoints stop being finite mid-run.
    params[3].kv = 1e306;
    params[3].k = 1e300;
    let batch = Simulator::new(&cfg).unwrap().batch_with(&params, LaneUse::Always).unwrap();
    assert!(matches!(batch[1], Err(SwarmError::Impedance(_))), "{:?}", batch[1]);
    assert!(matches!(batch[3], Err(SwarmError::NonFiniteSetpoint { .. })), "{:?}", batch[3]);
    assert_eq!(batch, one_at_a_time(&mut Simulator::new(&cfg).unwrap(), &params));
    assert!(batch.iter().enumerate().all(|(i, r)| r.is_ok() == (i != 1 && i != 3)));
}

#[test]
fn every_vector_tier_gives_the_portable_bits_for_a_coupled_batch() {
    use crate::simd::{Tier, with_tier_limit};
    let params = candidates(9);
    for scheme in [CoupledScheme::Modal, CoupledScheme::Sparse] {
        let cfg = coupled(scale::Links::Tree, 7, scheme, hard_drone());
        let run = |limit| {
            with_tier_limit(limit, || {
                format!("{:?}", Simulator::new(&cfg).unwrap().batch_with(&params, LaneUse::Always).unwrap())
            })
        };
        let portable = run(Tier::Portable);
        for limit in [Tier::Avx2, Tier::Avx512] {
            assert!(portable == run(limit), "the {limit:?} and portable coupled batches differ ({scheme:?})");
        }
    }
}

#[test]
fn larger_cascaded_or_path_metric_coupled_formations_run_one_at_a_time() {
    let params = candidates(3);
    let big = coupled(scale::Links::Ring, 17, CoupledScheme::Sparse, DroneParams::default());
    let big_modal = coupled(scale::Links::Ring, 49, CoupledScheme::Modal, DroneParams::default());
    let mut paths = coupled(scale::Links::Ring, 4, CoupledScheme::Sparse, DroneParams::default());
    paths.metrics = MetricsOptions::default();
    let mut cascaded = coupled(scale::Links::Ring, 4, CoupledScheme::Sparse, DroneParams::default());
    cascaded.fidelity.followers = crate::swarm::FollowerModel::Cascade {
        models: vec![crate::drone::CascadeParams::default()],
        assignment: Vec::new(),
    };
    for cfg in [big, big_modal, paths, cascaded] {
        let mut sim = Simulator::new(&cfg).unwrap();
        assert!(!sim.coupled_lanes());
        assert_eq!(
            sim.run_metrics_batch(&params).unwrap(),
            one_at_a_time(&mut Simulator::new(&cfg).unwrap(), &params)
        );
    }
    let mut sim =
        Simulator::new(&coupled(scale::Links::Ring, 4, CoupledScheme::Modal, DroneParams::default()))
            .unwrap();
    let token = CancelToken::new();
    token.cancel();
    sim.set_cancel(Some(token));
    assert!(matches!(sim.run_metrics_batch(&params), Err(SwarmError::Cancelled { .. })));
}

#[test]
fn chunks_of_candidates_fly_in_lanes_only_where_they_pay() {
    use crate::simd::{Tier, with_tier_limit};
    // A chunk costs about 4.6 single runs for a sparse ring of ten, 1.0 for a modal ring of two,
    // 3.0 for a modal ring of ten (4.8 in the portable copy), 1.25 for a star, symmetric or not:
    // k candidates go in lanes when the chunk costs less than k runs (a ninth star candidate
    // alone).
    let sparse_ten = coupled(scale::Links::Ring, 10, CoupledScheme::Sparse, DroneParams::default());
    let modal_two = coupled(scale::Links::Ring, 2, CoupledScheme::Modal, DroneParams::default());
    let modal_ten = coupled(scale::Links::Ring, 10, CoupledScheme::Modal, DroneParams::default());
    let symmetric_star =
        star(MetricsOptions::default().objective_only(), DroneParams::default()).config().clone();
    let mut noisy_star = symmetric_star.clone();
    noisy_star.drone.noise_std = 0.01;
    let cases = [
        (&symmetric_star, 1, 0),
        (&symmetric_star, 2, 1),
        (&symmetric_star, 9, 1),
        (&sparse_ten, 2, 0),
        (&sparse_ten, 4, 0),
        (&sparse_ten, 5, 1),
        (&sparse_ten, 8, 1),
        // Eight in lanes, the last two alone.
        (&sparse_ten, 10, 1),
        (&sparse_ten, 13, 2),
        (&modal_two, 2, 1),
        (&modal_ten, 3, 0),
        (&modal_ten, 4, 1),
        (&noisy_star, 2, 1),
    ];
    for (cfg, width, chunks) in cases {
        let params = candidates(width);
        let (batch, flown) =
            pays::chunks_flown(|| Simulator::new(cfg).unwrap().run_metrics_batch(&params).unwrap());
        assert_eq!(flown, chunks, "{} followers {:?}, {width} candidates", cfg.offsets.len(), cfg.scheme);
        assert_eq!(batch, one_at_a_time(&mut Simulator::new(cfg).unwrap(), &params));
    }
    let params = candidates(4);
    let (_, flown) = with_tier_limit(Tier::Portable, || {
        pays::chunks_flown(|| Simulator::new(&modal_ten).unwrap().run_metrics_batch(&params).unwrap())
    });
    assert_eq!(flown, 0, "four candidates of a modal ring of ten pay only in the wider copies");
}
