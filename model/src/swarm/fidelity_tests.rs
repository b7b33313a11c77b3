//! Tests of the swarm's fidelity: cascaded followers fly exactly what a stand-alone cascaded fleet
//! flies on the same setpoints, the disturbance and the leader noise have their processes'
//! statistics and their own streams, and bad fidelity settings are refused.

use super::*;
use crate::command_filter::PassThrough;
use crate::drone::CascadeAxis;
use crate::impedance::ImpedanceParams;
use crate::swarm::{Controller, Simulator, SwarmConfig, simulate};
use crate::topology::Topology;

fn cascade(kp: f64, latency: f64) -> CascadeParams {
    let a =
        CascadeAxis { kp, kv: 2.1, ki: 0.2, lag_s: 0.05, feedforward: 1.0, latency, v_max: 3.0, a_max: 7.0 };
    CascadeParams { axes: [a; 3], noise_std: 0.0 }
}

fn star(n: usize, kv: f64) -> SwarmConfig {
    let mut cfg = SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams { kv, ..ImpedanceParams::default() },
        topology: Topology::star(n).unwrap(),
    });
    cfg.offsets = (0..n).map(|i| Vec3::new(0.7 * i as f64, 0.0, 0.0)).collect();
    cfg
}

#[test]
fn cascaded_followers_fly_what_a_cascade_fleet_flies_on_the_same_setpoints() {
    // Three models, assigned out of order, with latencies that are and are not whole periods.
    let models = vec![cascade(0.2, 0.0), cascade(1.5, 0.06), cascade(0.6, 0.025)];
    let assignment = vec![2, 0, 1, 1];
    let mut cfg = star(4, -12.0);
    cfg.fidelity.followers =
        FollowerModel::Cascade { models: models.clone(), assignment: assignment.clone() };
    let run = simulate(&cfg, &mut PassThrough).unwrap();
    let initial: Vec<Vec3> = (0..4).map(|i| run.positions[i][0]).collect();
    let mut fleet = CascadeFleet::mixed(&models, &assignment, cfg.dt, &initial).unwrap();
    for k in 0..run.times.len() {
        for i in 0..4 {
            assert_eq!(fleet.position(i), run.positions[i][k], "follower {i} step {k}");
            assert_eq!(fleet.velocity(i), run.velocities[i][k], "follower {i} step {k}");
        }
        let sp: Vec<Vec3> = (0..4).map(|i| run.setpoints[i][k]).collect();
        fleet.step(&sp).unwrap();
    }
    // And the models differ: the quick loop tracks the square closer than the slow one (the links' K_v = −12 trail dominates both).
    let (slow, quick) = (&run.metrics.per_drone[1], &run.metrics.per_drone[2]);
    assert!(quick.anchor.rms_norm < 0.9 * slow.anchor.rms_norm, "{quick:?} vs {slow:?}");
    // An empty assignment cycles through the models.
    cfg.fidelity.followers = FollowerModel::Cascade { models: models.clone(), assignment: Vec::new() };
    let cycled = simulate(&cfg, &mut PassThrough).unwrap();
    let mut explicit = cfg.clone();
    explicit.fidelity.followers = FollowerModel::Cascade { models, assignment: vec![0, 1, 2, 0] };
    assert_eq!(cycled, simulate(&explicit, &mut PassThrough).unwrap());
}

#[test]
fn the_disturbance_is_added_to_the_positions_with_its_statistics() {
    // A star's setpoints do not depend on the followers, so with and without the disturbance the
    // drones fly the same setpoints and the positions differ by the process alone.
    let n = 200;
    let p = GaussMarkovParams { sigma_m: [0.012, 0.008, 0.004], correlation_time_s: [0.5, 2.0, 0.2] };
    let mut cfg = star(n, -12.0);
    cfg.fidelity.followers =
        FollowerModel::Cascade { models: vec![cascade(0.4, 0.05)], assignment: Vec::new() };
    let clean = simulate(&cfg, &mut PassThrough).unwrap();
    cfg.fidelity.disturbance = Some(p);
    cfg.seed = 7;
    let noisy = simulate(&cfg, &mut PassThrough).unwrap();
    assert_eq!(clean.setpoints, noisy.setpoints);
    assert_eq!(clean.velocities, noisy.velocities);
    let steps = clean.times.len();
    for ax in 0..3 {
        let d = |i: usize, k: usize| noisy.positions[i][k][ax] - clean.positions[i][k][ax];
        let (mut var, mut lag) = (0.0, 0.0);
        for i in 0..n {
            for k in 0..steps {
                var += d(i, k) * d(i, k);
                if k > 0 {
                    lag += d(i, k) * d(i, k - 1);
                }
            }
        }
        let sigma = (var / (n * steps) as f64).sqrt();
        let rho = lag / var * (n * steps) as f64 / (n * (steps - 1)) as f64;
        let want = (-cfg.dt / p.correlation_time_s[ax]).exp();
        // 200 independent followers of ~21 s, each a few correlation times long.
        assert!((sigma / p.sigma_m[ax] - 1.0).abs() < 0.05, "axis {ax}: σ {sigma}");
        assert!((rho - want).abs() < 0.01, "axis {ax}: ρ {rho} vs {want}");
    }
    // Seeded: the same seed repeats the run, another one does not.
    assert_eq!(noisy, simulate(&cfg, &mut PassThrough).unwrap());
    cfg.seed = 8;
    assert_ne!(noisy.positions, simulate(&cfg, &mut PassThrough).unwrap().positions);
}

#[test]
fn the_leader_noise_moves_the_setpoints_and_through_kv_the_links() {
    let p = GaussMarkovParams { sigma_m: [0.005; 3], correlation_time_s: [0.1; 3] };
    let with_noise = |kv: f64| {
        let mut cfg = star(3, kv);
        let clean = simulate(&cfg, &mut PassThrough).unwrap();
        cfg.fidelity.leader_noise = Some(p);
        (clean, simulate(&cfg, &mut PassThrough).unwrap())
    };
    // K_v = 0: the links never move, every setpoint is its anchor plus the one leader error.
    let (clean, noisy) = with_noise(0.0);
    assert_eq!(clean.anchors, noisy.anchors, "the metrics keep the true anchors");
    let e: Vec<Vec3> =
        (0..clean.times.len()).map(|k| noisy.setpoints[0][k] - clean.setpoints[0][k]).collect();
    for i in 1..3 {
        for (k, ek) in e.iter().enumerate() {
            assert!((noisy.setpoints[i][k] - clean.setpoints[i][k] - ek).norm() < 1e-12);
        }
    }
    let sigma = (e.iter().map(|v| v.norm_squared()).sum::<f64>() / (3 * e.len()) as f64).sqrt();
    assert!((sigma / 0.005 - 1.0).abs() < 0.25, "σ {sigma}");
    // The setpoint metrics are re-anchored on the true leader: with K_v = 0 they are the clean run's.
    assert_eq!(noisy.metrics.max_setpoint_accel, clean.metrics.max_setpoint_accel);
    assert!(noisy.metrics.overall_rms != clean.metrics.overall_rms);
    // K_v ≠ 0: the noisy velocity estimate drives the links, more so the larger |K_v|.
    let link_noise = |kv: f64| {
        let (clean, noisy) = with_noise(kv);
        let (c, n) = (&clean.metrics, &noisy.metrics);
        n.max_setpoint_accel - c.max_setpoint_accel
    };
    let (small, large) = (link_noise(3.0), link_noise(30.0));
    assert!(small > 0.0 && large > 3.0 * small, "K_v 3: +{small} m/s², K_v 30: +{large} m/s²");
}

#[test]
fn each_process_draws_from_its_own_stream() {
    // The leader noise does not change the followers' disturbance draws: with K_v = 0 and cascaded
    // followers, the position difference made by the disturbance is the same with the leader noise.
    let d = GaussMarkovParams { sigma_m: [0.01; 3], correlation_time_s: [1.0; 3] };
    let l = GaussMarkovParams { sigma_m: [0.004; 3], correlation_time_s: [0.2; 3] };
    let mut cfg = star(2, 0.0);
    cfg.fidelity.followers =
        FollowerModel::Cascade { models: vec![cascade(0.5, 0.0)], assignment: Vec::new() };
    let run = |dist: bool, leader: bool| {
        let mut c = cfg.clone();
        c.fidelity.disturbance = dist.then_some(d);
        c.fidelity.leader_noise = leader.then_some(l);
        simulate(&c, &mut PassThrough).unwrap()
    };
    let (a, b) = (run(false, true), run(true, true));
    let (c, e) = (run(false, false), run(true, false));
    for k in 0..a.times.len() {
        let with = b.positions[1][k] - a.positions[1][k];
        let without = e.positions[1][k] - c.positions[1][k];
        assert!((with - without).norm() < 1e-12, "step {k}");
    }
}

#[test]
fn bad_fidelity_settings_are_refused() {
    let mut cfg = star(3, -12.0);
    cfg.fidelity.followers = FollowerModel::Cascade { models: Vec::new(), assignment: Vec::new() };
    assert!(matches!(cfg.validate(), Err(SwarmError::Drone(DroneError::SizeMismatch { .. }))));
    cfg.fidelity.followers =
        FollowerModel::Cascade { models: vec![cascade(0.2, 0.0)], assignment: vec![0, 0] };
    assert!(matches!(cfg.validate(), Err(SwarmError::Drone(DroneError::SizeMismatch { got: 2, .. }))));
    cfg.fidelity.followers =
        FollowerModel::Cascade { models: vec![cascade(0.2, 0.0)], assignment: vec![0, 1, 0] };
    assert!(matches!(
        cfg.validate(),
        Err(SwarmError::InvalidSetting { field: "fidelity.followers.assignment", .. })
    ));
    cfg.fidelity.followers =
        FollowerModel::Cascade { models: vec![cascade(0.2, 0.0); 4], assignment: Vec::new() };
    assert!(matches!(
        cfg.validate(),
        Err(SwarmError::InvalidSetting { field: "fidelity.followers.models", .. })
    ));
    cfg.fidelity.followers =
        FollowerModel::Cascade { models: vec![cascade(-1.0, 0.0)], assignment: Vec::new() };
    assert!(matches!(cfg.validate(), Err(SwarmError::Drone(_))));
    cfg.fidelity = Fidelity {
        leader_noise: Some(GaussMarkovParams { sigma_m: [0.01; 3], correlation_time_s: [0.0, 1.0, 1.0] }),
        ..Fidelity::default()
    };
    assert!(matches!(cfg.validate(), Err(SwarmError::Drone(DroneError::OutOfRange { .. }))));
    cfg.fidelity = Fidelity {
        disturbance: Some(GaussMarkovParams { sigma_m: [f64::NAN; 3], correlation_time_s: [1.0; 3] }),
        ..Fidelity::default()
    };
    assert!(matches!(cfg.validate(), Err(SwarmError::Drone(DroneError::NonFinite { .. }))));
    assert!(Simulator::new(&cfg).is_err());
}
