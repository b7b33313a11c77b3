//! The fleet batch against each fleet alone, bit for bit: stars, rings and trees, both frames,
//! with and without noise and disturbance, chunks of every width; failures and cancels; the
//! simulators it leaves to run alone.

use super::*;
use crate::cancel::CancelToken;
use crate::drone::{CascadeAxis, CascadeParams, GaussMarkovParams};
use crate::impedance::ImpedanceParams;
use crate::swarm::{Controller, CoupledScheme, MetricsOptions, OffsetFrame, scale};
use crate::topology::Topology;

/// A member of the ensemble: gains, latency and limits varied so that some bind.
fn member(j: usize) -> CascadeParams {
    let f = j as f64;
    let a = CascadeAxis {
        kp: 0.8 + 0.35 * f,
        kv: 2.0 + 0.5 * f,
        ki: 0.1 * f,
        lag_s: 0.04 + 0.02 * f,
        feedforward: 0.5 + 0.1 * f,
        latency: [0.0, 0.05, 0.013, 0.11][j % 4],
        v_max: [0.25, 3.0, 0.6, 1.2][j % 4],
        a_max: [1.0, 8.0, 2.5, 4.0][j % 4],
    };
    CascadeParams {
        axes: [a, CascadeAxis { kp: a.kp * 1.1, ..a }, CascadeAxis { latency: 0.0, ..a }],
        noise_std: 0.0,
    }
}

/// `count` fleets of `base`, fleet s flying members drawn by s and seeded s (as a robust
/// tuning's fleets are).
fn fleets(base: &SwarmConfig, count: usize) -> Vec<Simulator> {
    let n = base.offsets.len();
    (0..count)
        .map(|s| {
            let models: Vec<CascadeParams> = (0..n.min(3)).map(|j| member(j + s)).collect();
            let assignment = (0..n).map(|i| (i * 7 + s) % models.len()).collect();
            let mut c = base.clone();
            c.fidelity.followers = FollowerModel::Cascade { models, assignment };
            c.seed = 11 + s as u64;
            Simulator::new(&c).unwrap()
        })
        .collect()
}

fn alone(sims: &mut [Simulator]) -> String {
    let runs: Vec<_> = sims.iter_mut().map(|s| s.run_metrics(&mut PassThrough)).collect();
    format!("{runs:?}")
}

fn paper_square(kv: f64) -> SwarmConfig {
    let mut c = SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams { kv, ..ImpedanceParams::default() },
        topology: Topology::star(3).unwrap(),
    });
    c.metrics = MetricsOptions::default().objective_only();
    c
}

fn formation(links: scale::Links, n: usize, scheme: CoupledScheme) -> SwarmConfig {
    let shape = if links == scale::Links::Ring { scale::Shape::Circle } else { scale::Shape::Grid };
    let mut c = scale::formation(shape, links, n).unwrap();
    c.metrics = MetricsOptions::default().objective_only();
    c.scheme = scheme;
    c
}

#[test]
fn fleets_in_lanes_equal_each_fleet_alone_bit_for_bit() {
    let mut configs = vec![paper_square(0.0), paper_square(12.0)];
    let mut noisy = paper_square(4.0);
    noisy.drone.noise_std = 0.02;
    noisy.fidelity.disturbance =
        Some(GaussMarkovParams { sigma_m: [0.03, 0.02, 0.01], correlation_time_s: [0.8, 1.5, 0.3] });
    configs.push(noisy);
    configs.push(formation(scale::Links::Ring, 10, CoupledScheme::Auto));
    configs.push(formation(scale::Links::Tree, 7, CoupledScheme::Sparse));
    let mut heading = formation(scale::Links::Ring, 5, CoupledScheme::Modal);
    heading.frame = OffsetFrame::LeaderHeading;
    heading.drone.noise_std = 0.01;
    configs.push(heading);
    configs.push(formation(scale::Links::Ring, FLEET_MAX_FOLLOWERS, CoupledScheme::Auto));
    // A noisy leader estimate: each fleet's links run in its own lane (star, modal, sparse).
    let leader =
        Some(GaussMarkovParams { sigma_m: [0.005, 0.004, 0.002], correlation_time_s: [0.1, 0.2, 0.1] });
    let mut square = paper_square(-12.0);
    square.fidelity.leader_noise = leader;
    square.fidelity.disturbance =
        Some(GaussMarkovParams { sigma_m: [0.02; 3], correlation_time_s: [0.4; 3] });
    configs.push(square);
    for scheme in [CoupledScheme::Modal, CoupledScheme::Sparse] {
        let mut ring = formation(scale::Links::Ring, 6, scheme);
        ring.fidelity.leader_noise = leader;
        configs.push(ring);
    }
    for cfg in &configs {
        for count in [2, 8, 11] {
            let mut sims = fleets(cfg, count);
            assert!(sims.iter().all(|s| s.fleet_lanes() && s.same_flight(&sims[0])));
            let batch = Simulator::fleets_batch(&mut sims, LaneUse::Always);
            assert!(batch.iter().all(Result::is_ok), "{batch:?}");
            assert_eq!(
                format!("{batch:?}"),
                alone(&mut fleets(cfg, count)),
                "{:?} {count} fleets",
                cfg.frame
            );
            // And again on the same simulators: each run starts afresh.
            assert_eq!(
                format!("{:?}", Simulator::fleets_batch(&mut sims, LaneUse::Always)),
                format!("{batch:?}")
            );
        }
    }
}

#[test]
fn fleets_that_fail_or_are_cancelled_fail_as_each_alone_would() {
    // A link gain the displacement overflows on: every fleet's setpoints stop being finite at
    // the same step.
    let mut cfg = formation(scale::Links::Ring, 6, CoupledScheme::Sparse);
    cfg.controller = Controller::Impedance {
        params: ImpedanceParams { m: 1.0, d: 1.0, k: 1e300, kv: 1e306 },
        topology: Topology::ring(6).unwrap(),
    };
    let batch = Simulator::fleets_batch(&mut fleets(&cfg, 5), LaneUse::Always);
    assert!(batch.iter().all(|r| matches!(r, Err(SwarmError::NonFiniteSetpoint { .. }))), "{batch:?}");
    assert_eq!(format!("{batch:?}"), alone(&mut fleets(&cfg, 5)));
    // With leader noise each lane's links are its own and fail on their own.
    cfg.fidelity.leader_noise = Some(GaussMarkovParams { sigma_m: [0.01; 3], correlation_time_s: [0.2; 3] });
    let batch = Simulator::fleets_batch(&mut fleets(&cfg, 5), LaneUse::Always);
    assert!(batch.iter().all(|r| matches!(r, Err(SwarmError::NonFiniteSetpoint { .. }))), "{batch:?}");
    assert_eq!(format!("{batch:?}"), alone(&mut fleets(&cfg, 5)));

    let token = CancelToken::new();
    token.cancel();
    let mut sims = fleets(&paper_square(0.0), 3);
    sims.iter_mut().for_each(|s| s.set_cancel(Some(token.clone())));
    let batch = Simulator::run_metrics_fleets(&mut sims);
    assert!(batch.iter().all(|r| matches!(r, Err(SwarmError::Cancelled { .. }))), "{batch:?}");
}

#[test]
fn other_simulators_run_alone_with_the_same_results() {
    let base = paper_square(2.0);
    let mut paths = base.clone();
    paths.metrics = MetricsOptions::default();
    let big = formation(scale::Links::Ring, FLEET_MAX_FOLLOWERS + 1, CoupledScheme::Auto);
    for cfg in [&paths, &big] {
        let sims = fleets(cfg, 3);
        assert!(!sims[0].fleet_lanes());
    }
    let spec = Simulator::new(&base).unwrap();
    assert!(!spec.fleet_lanes(), "SPEC drones are no cascaded fleet");
    // Fleets of different flights: another link, another period.
    let mut other_link = fleets(&paper_square(3.0), 1).remove(0);
    let mut sims = fleets(&base, 3);
    assert!(!sims[0].same_flight(&other_link));
    let mut dt = base.clone();
    dt.dt = 0.02;
    assert!(!sims[0].same_flight(&fleets(&dt, 1)[0]));
    // Fleets that mix a noisy leader estimate with an exact one fly alone.
    let mut mixed_leader = fleets(&base, 3);
    let mut noisy_cfg = mixed_leader[1].config().clone();
    noisy_cfg.fidelity.leader_noise =
        Some(GaussMarkovParams { sigma_m: [0.01; 3], correlation_time_s: [0.2; 3] });
    mixed_leader[1] = Simulator::new(&noisy_cfg).unwrap();
    let mut expected: Vec<Simulator> = mixed_leader.clone();
    assert_eq!(format!("{:?}", Simulator::run_metrics_fleets(&mut mixed_leader)), alone(&mut expected));
    let mut sims3 = fleets(&paths, 3);
    assert_eq!(format!("{:?}", Simulator::run_metrics_fleets(&mut sims3)), alone(&mut fleets(&paths, 3)));
    let mixed_expected =
        format!("{:?}", [sims[0].run_metrics(&mut PassThrough), other_link.run_metrics(&mut PassThrough)]);
    let mut mixed = vec![sims.remove(0), other_link];
    assert_eq!(format!("{:?}", Simulator::run_metrics_fleets(&mut mixed)), mixed_expected);
}

#[test]
fn every_vector_tier_gives_the_portable_bits_for_fleets() {
    use crate::simd::{Tier, with_tier_limit};
    let mut cfg = formation(scale::Links::Tree, 7, CoupledScheme::Modal);
    cfg.drone.noise_std = 0.01;
    let run = |limit| {
        with_tier_limit(limit, || {
            format!("{:?}", Simulator::fleets_batch(&mut fleets(&cfg, 8), LaneUse::Always))
        })
    };
    let portable = run(Tier::Portable);
    for limit in [Tier::Avx2, Tier::Avx512] {
        assert!(portable == run(limit), "the {limit:?} and portable fleet batches differ");
    }
}

#[test]
fn fleet_chunks_fly_in_lanes_only_where_they_pay() {
    use super::super::pays::chunks_flown;
    // A chunk of three-follower fleets costs about 2.1 single runs without noise and 4.0 with a
    // disturbance: k fleets go in lanes when the chunk costs less than k runs.
    let quiet = paper_square(-5.0);
    let mut disturbed = quiet.clone();
    disturbed.fidelity.disturbance =
        Some(GaussMarkovParams { sigma_m: [0.02; 3], correlation_time_s: [0.4; 3] });
    for (cfg, count, chunks) in
        [(&quiet, 2, 0), (&quiet, 3, 1), (&disturbed, 4, 0), (&disturbed, 5, 1), (&disturbed, 12, 1)]
    {
        let (batch, flown) = chunks_flown(|| Simulator::run_metrics_fleets(&mut fleets(cfg, count)));
        assert_eq!(flown, chunks, "{count} fleets, disturbed: {}", cfg.fidelity.disturbance.is_some());
        assert_eq!(format!("{batch:?}"), alone(&mut fleets(cfg, count)));
    }
}
