//! Tests of the swarm simulator: impedance steady state, scheme accuracy, hook, determinism, errors,
//! and the paper-square reference scenario (reported, not fitted).

use super::*;
use crate::apf::ApfParams;
use crate::command_filter::{FilterContext, PassThrough};

fn star_cfg() -> SwarmConfig {
    SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: Topology::star(3).unwrap(),
    })
}

fn constant_speed_leader(v: f64, seconds: f64) -> Trajectory {
    let n = (seconds / 0.025) as usize + 1;
    let times: Vec<f64> = (0..n).map(|k| k as f64 * 0.025).collect();
    let pos = times.iter().map(|&t| Vec3::new(v * t, 0.0, 1.0)).collect();
    Trajectory::from_parts(times, pos, None).unwrap()
}

#[test]
fn star_setpoint_settles_at_kv_v_over_k() {
    let mut cfg = star_cfg();
    cfg.leader = constant_speed_leader(0.5, 20.0);
    let run = simulate(&cfg, &mut PassThrough).unwrap();
    let p = ImpedanceParams::default();
    let last = run.times.len() - 1;
    for i in 0..3 {
        let dx = run.setpoints[i][last] - run.anchors[i][last];
        assert!((dx.x - p.kv * 0.5 / p.k).abs() < 1e-9, "{dx}");
        assert!(dx.y.abs() < 1e-12);
    }
    // The drone trails its setpoint by the constant-speed lag of its own loop, 2ζ_d/ω_d·v, plus the
    // latency and half a period of zero-order hold: (2ζ_d/ω_d + τ + T/2)·v.
    let d = DroneParams::default();
    let lag = (run.positions[0][last] - run.setpoints[0][last]).x;
    let want = -(2.0 * d.zeta / d.omega + d.latency + 0.5 * 0.025) * 0.5;
    assert!((lag - want).abs() < 1e-6, "{lag} vs {want}");
}

#[test]
fn sparse_scheme_matches_exact_modal_scheme() {
    // ring(64) runs the fused RK4 of the uniform chain stencil over many blocks (ring(3) and
    // ring(12) take it too); the tree takes the slot-fused RK4 of the neighbour lists.
    for (followers, topo) in [
        (3, Topology::ring(3).unwrap()),
        (12, Topology::ring(12).unwrap()),
        (9, Topology::tree(9).unwrap()),
        (64, Topology::ring(64).unwrap()),
    ] {
        let mut cfg = star_cfg();
        cfg.offsets = (0..followers)
            .map(|i| {
                let a = i as f64 / followers as f64 * std::f64::consts::TAU;
                Vec3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.0)
            })
            .collect();
        cfg.controller = Controller::Impedance { params: ImpedanceParams::default(), topology: topo };
        cfg.scheme = CoupledScheme::Modal;
        let exact = simulate(&cfg, &mut PassThrough).unwrap();
        cfg.scheme = CoupledScheme::Sparse;
        let sparse = simulate(&cfg, &mut PassThrough).unwrap();
        let mut worst = 0.0f64;
        for i in 0..followers {
            for (a, b) in exact.setpoints[i].iter().zip(&sparse.setpoints[i]) {
                worst = worst.max((a - b).norm());
            }
        }
        println!("{followers} followers: sparse RK4 vs exact modal, max setpoint difference {worst:.3e} m");
        // RK4 at 0.025 s on modes up to ω ≈ 8 rad/s: measured 3e−7 … 5e−7 m.
        assert!(worst < 2e-6, "{followers} followers: sparse deviates by {worst} m");
        assert!(worst > 0.0, "the two schemes should be distinct computations");
    }
}

#[test]
fn modal_scheme_on_a_star_equals_the_shared_star_state() {
    let p = ImpedanceParams::default();
    let topo = Topology::star(4).unwrap();
    let (lambdas, u) = topo.eigen().unwrap();
    let spectral = Spectral { lambdas, u, b: topo.leader_links() };
    let mut modal = Displacement::modal(&p, &spectral, 0.025).unwrap();
    let mut star = Displacement::star(&p, 0.025).unwrap();
    for k in 0..300 {
        let v = Vec3::new((k as f64 * 0.05).sin(), 0.3, 0.0);
        modal.advance(v);
        star.advance(v);
        for i in 0..4 {
            assert!((modal.get(i) - star.get(i)).norm() < 1e-12);
        }
    }
}

/// A filter that changes nothing but does not say so: the simulator must take its general path.
struct Opaque;

impl CommandFilter for Opaque {
    fn filter(&mut self, _ctx: &FilterContext<'_>, _s: &mut [Vec3]) -> Result<(), FilterError> {
        Ok(())
    }
}

#[test]
fn symmetric_star_equals_simulating_every_drone() {
    // Paper square, and a limited case (fast leader, tight drone limits) so the limits are active.
    let mut fast = star_cfg();
    fast.leader = constant_speed_leader(2.0, 6.0);
    fast.drone.v_max = 0.8;
    fast.drone.a_max = 1.5;
    fast.drone.latency = 0.0375;
    for cfg in [star_cfg(), fast] {
        let mut sim = Simulator::new(&cfg).unwrap();
        assert!(sim.symmetric(PassThrough.passes_through()));
        assert!(!sim.symmetric(Opaque.passes_through()));
        let one = sim.run(&mut PassThrough).unwrap();
        let all = sim.run(&mut Opaque).unwrap();
        let close = |a: f64, b: f64, what: &str| {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{what}: {a} vs {b}")
        };
        for (a, b) in [
            (&one.positions, &all.positions),
            (&one.setpoints, &all.setpoints),
            (&one.velocities, &all.velocities),
        ] {
            for (ta, tb) in a.iter().zip(b) {
                for (pa, pb) in ta.iter().zip(tb) {
                    close((pa - pb).norm(), 0.0, "trace");
                }
            }
        }
        let (m, w) = (&one.metrics, &all.metrics);
        for (da, db) in m.per_drone.iter().zip(&w.per_drone) {
            close(da.anchor.rms_norm, db.anchor.rms_norm, "rms");
            close(da.anchor.max_norm, db.anchor.max_norm, "max");
            close(da.path.rms_norm, db.path.rms_norm, "path rms");
            close(da.max_speed, db.max_speed, "max speed");
            close(da.mean_speed, db.mean_speed, "mean speed");
            close(da.overshoot, db.overshoot, "overshoot");
            close(da.max_setpoint_speed, db.max_setpoint_speed, "setpoint speed");
            close(da.max_setpoint_accel, db.max_setpoint_accel, "setpoint accel");
        }
        close(m.overall_rms, w.overall_rms, "overall rms");
        close(m.min_separation, w.min_separation, "separation");
        close(m.response_delay.unwrap_or(0.0), w.response_delay.unwrap_or(0.0), "delay");
        assert!(m.max_speed > 0.0);
    }
    // Noise, the heading frame or a coupled topology each break the symmetry.
    let mut noisy = star_cfg();
    noisy.drone.noise_std = 0.01;
    let mut heading = star_cfg();
    heading.frame = OffsetFrame::LeaderHeading;
    let mut ring = star_cfg();
    ring.controller =
        Controller::Impedance { params: ImpedanceParams::default(), topology: Topology::ring(3).unwrap() };
    for cfg in [noisy, heading, ring] {
        assert!(!Simulator::new(&cfg).unwrap().symmetric(true));
    }
}

#[test]
fn metrics_path_equals_full_path() {
    let mut sim = Simulator::new(&star_cfg()).unwrap();
    let m = sim.run_metrics(&mut PassThrough).unwrap();
    let full = sim.run(&mut PassThrough).unwrap();
    assert_eq!(m, full.metrics);
    assert_eq!(full.positions[0].len(), 857);
    assert_eq!(m.steps, 857);
}

#[test]
fn set_impedance_equals_a_fresh_simulator() {
    let new_params = ImpedanceParams::critically_damped(1.0, 15.0, -5.0).unwrap();
    for topo in [Topology::star(3).unwrap(), Topology::ring(3).unwrap()] {
        let mut cfg = star_cfg();
        cfg.controller = Controller::Impedance { params: ImpedanceParams::default(), topology: topo.clone() };
        let mut sim = Simulator::new(&cfg).unwrap();
        sim.set_impedance(&new_params).unwrap();
        let a = sim.run_metrics(&mut PassThrough).unwrap();
        cfg.controller = Controller::Impedance { params: new_params, topology: topo };
        let b = simulate_metrics(&cfg, &mut PassThrough).unwrap();
        assert_eq!(a, b);
    }
}

#[test]
fn noise_is_deterministic_per_seed() {
    let mut cfg = star_cfg();
    cfg.drone.noise_std = 0.02;
    cfg.seed = 11;
    let a = simulate_metrics(&cfg, &mut PassThrough).unwrap();
    let b = simulate_metrics(&cfg, &mut PassThrough).unwrap();
    assert_eq!(a, b);
    cfg.seed = 12;
    let c = simulate_metrics(&cfg, &mut PassThrough).unwrap();
    assert_ne!(a.overall_rms, c.overall_rms);
    let clean = simulate_metrics(&star_cfg(), &mut PassThrough).unwrap();
    assert!(a.overall_rms > clean.overall_rms);
}

struct Lift {
    calls: usize,
    saw_previous: bool,
}

impl CommandFilter for Lift {
    fn filter(&mut self, ctx: &FilterContext<'_>, setpoints: &mut [Vec3]) -> Result<(), FilterError> {
        if self.calls > 0 {
            // The previous setpoints are the lifted ones of the last step.
            self.saw_previous &= ctx.previous_setpoints.iter().all(|p| p.z > 1.05);
        }
        self.calls += 1;
        for s in setpoints.iter_mut() {
            s.z += 0.1;
        }
        Ok(())
    }
}

#[test]
fn command_filter_is_called_every_step_and_reaches_the_drones() {
    let mut f = Lift { calls: 0, saw_previous: true };
    let run = simulate(&star_cfg(), &mut f).unwrap();
    assert_eq!(f.calls, 857);
    assert!(f.saw_previous);
    let last = run.positions[0].len() - 1;
    assert!((run.positions[0][last].z - 1.1).abs() < 1e-3);
}

struct Refuse;

impl CommandFilter for Refuse {
    fn filter(&mut self, ctx: &FilterContext<'_>, _s: &mut [Vec3]) -> Result<(), FilterError> {
        if ctx.t > 1.0 {
            Err(FilterError::Infeasible { t: ctx.t, constraint_set: "separation".into() })
        } else {
            Ok(())
        }
    }
}

struct Poison;

impl CommandFilter for Poison {
    fn filter(&mut self, _ctx: &FilterContext<'_>, s: &mut [Vec3]) -> Result<(), FilterError> {
        s[1].x = f64::NAN;
        Ok(())
    }
}

/// Sends an infinite setpoint to follower 2 from `from` s on (after the first steps, whose
/// setpoint checks take another path).
struct PoisonLater {
    from: f64,
}

impl CommandFilter for PoisonLater {
    fn filter(&mut self, ctx: &FilterContext<'_>, s: &mut [Vec3]) -> Result<(), FilterError> {
        if ctx.t >= self.from {
            s[2].y = f64::NEG_INFINITY;
        }
        Ok(())
    }
}

#[test]
fn a_setpoint_that_turns_infinite_mid_run_stops_it_there() {
    let from = 0.5;
    match simulate_metrics(&star_cfg(), &mut PoisonLater { from }) {
        Err(SwarmError::NonFiniteSetpoint { follower: 2, t }) => {
            assert!((from..from + 0.05).contains(&t), "t {t}")
        }
        other => panic!("expected a non-finite setpoint of follower 2, got {other:?}"),
    }
}

#[test]
fn filter_failures_are_reported() {
    assert!(matches!(
        simulate_metrics(&star_cfg(), &mut Refuse),
        Err(SwarmError::Filter(FilterError::Infeasible { .. }))
    ));
    assert!(matches!(
        simulate_metrics(&star_cfg(), &mut Poison),
        Err(SwarmError::NonFiniteSetpoint { follower: 1, .. })
    ));
}

#[test]
fn bad_configurations_are_rejected() {
    let mut cfg = star_cfg();
    cfg.offsets.pop();
    assert_eq!(Simulator::new(&cfg).err(), Some(SwarmError::OffsetCount { offsets: 2, followers: 3 }));
    let mut cfg = star_cfg();
    cfg.offsets[2].y = f64::NAN;
    assert_eq!(Simulator::new(&cfg).err(), Some(SwarmError::NonFiniteOffset { index: 2 }));
    let mut cfg = star_cfg();
    cfg.dt = -1.0;
    assert!(matches!(Simulator::new(&cfg), Err(SwarmError::InvalidSetting { field: "dt", .. })));
    let mut cfg = star_cfg();
    cfg.offsets.clear();
    assert_eq!(Simulator::new(&cfg).err(), Some(SwarmError::NoFollowers));
    let mut cfg = star_cfg();
    cfg.controller = Controller::Apf(ApfParams { v_max: f64::NAN, ..ApfParams::default() });
    assert!(matches!(Simulator::new(&cfg), Err(SwarmError::Apf(_))));
    let mut sim = Simulator::new(&SwarmConfig::paper_square(Controller::Apf(ApfParams::default()))).unwrap();
    assert_eq!(sim.set_impedance(&ImpedanceParams::default()), Err(SwarmError::NotImpedance));
}

#[test]
fn heading_frame_rotates_offsets_with_the_leader() {
    // The offset (1, 0.5, 0.2) turned by the leader's heading ψ: (cos ψ − 0.5 sin ψ, sin ψ +
    // 0.5 cos ψ, 0.2). Along +y (ψ = 90°) and along the diagonal (ψ = 45°, where a sign or a
    // swapped cosine and sine in the rotation shows).
    let r = std::f64::consts::FRAC_1_SQRT_2;
    for (dir, want) in [
        (Vec3::new(0.0, 1.0, 0.0), Vec3::new(-0.5, 1.0, 0.2)),
        (Vec3::new(r, r, 0.0), Vec3::new(0.5 * r, 1.5 * r, 0.2)),
    ] {
        let mut cfg = star_cfg();
        cfg.frame = OffsetFrame::LeaderHeading;
        let n = 200;
        let times: Vec<f64> = (0..n).map(|k| k as f64 * 0.025).collect();
        let pos = times.iter().map(|&t| Vec3::new(0.0, 0.0, 1.0) + dir * (0.3 * t)).collect();
        cfg.leader = Trajectory::from_parts(times, pos, None).unwrap();
        cfg.offsets = vec![Vec3::new(1.0, 0.5, 0.2); 3];
        let run = simulate(&cfg, &mut PassThrough).unwrap();
        let a = run.anchors[0][100] - run.leader[100];
        assert!((a - want).norm() < 1e-12, "{a} for heading {dir}");
    }
}

#[test]
fn leader_speed_metrics_match_the_ground_truth_row() {
    let m = simulate_metrics(&star_cfg(), &mut PassThrough).unwrap();
    assert!((m.leader_max_speed - 0.65).abs() < 1e-9);
    // 4 m in 21.4 s.
    assert!((m.leader_mean_speed - 4.0 / 21.4).abs() < 2e-3, "{}", m.leader_mean_speed);
}

#[test]
fn min_separation_matches_brute_force_over_the_traces() {
    let run = simulate(&star_cfg(), &mut PassThrough).unwrap();
    let mut brute = f64::INFINITY;
    for k in 0..run.times.len() {
        let mut pts: Vec<Vec3> = run.positions.iter().map(|p| p[k]).collect();
        pts.push(run.leader[k]);
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                brute = brute.min((pts[i] - pts[j]).norm());
            }
        }
    }
    assert_eq!(run.metrics.min_separation, brute);
    // At rest the triangle's followers are 0.6 m from the leader.
    assert!(brute <= 0.6 + 1e-12);
}

/// The paper-square with the paper's impedance set for star, ring, tree and APF, next to
/// Tables II–III. Run with `--nocapture` to see the numbers; the assertions only check structure
/// that follows from the model, never the paper's values.
#[test]
fn paper_square_reference_report() {
    let params = ImpedanceParams::default();
    let cases: Vec<(&str, Controller, [f64; 6])> = vec![
        (
            "ring",
            Controller::Impedance { params, topology: Topology::ring(3).unwrap() },
            [0.13, 0.14, 0.35, 0.36, 0.69, 0.24],
        ),
        (
            "tree",
            Controller::Impedance { params, topology: Topology::tree(3).unwrap() },
            [0.14, 0.16, 0.35, 0.37, 0.70, 0.24],
        ),
        (
            "star",
            Controller::Impedance { params, topology: Topology::star(3).unwrap() },
            [0.10, 0.11, 0.27, 0.29, 0.69, 0.22],
        ),
        ("APF", Controller::Apf(ApfParams::default()), [0.22, 0.22, 0.49, 0.45, 0.47, 0.20]),
    ];
    println!(
        "control | mean x (path / anchor) | mean y | max x | max y | max v | mean v | delay s | paper (mean x, y, max x, y, max v, mean v)"
    );
    let mut mean_error = Vec::new();
    for (name, controller, paper) in cases {
        let mut cfg = SwarmConfig::paper_square(controller);
        cfg.metrics.per_drone_delay = true;
        let m = simulate_metrics(&cfg, &mut PassThrough).unwrap();
        println!(
            "{name:5} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} | {:.3} | {:?} | {paper:?}",
            m.path.mean_abs.x,
            m.anchor.mean_abs.x,
            m.path.mean_abs.y,
            m.anchor.mean_abs.y,
            m.path.max_abs.x,
            m.anchor.max_abs.x,
            m.path.max_abs.y,
            m.anchor.max_abs.y,
            m.max_speed,
            m.mean_speed,
            m.response_delay,
        );
        println!(
            "      overall RMS {:.3} m, min separation {:.3} m, overshoot {:.3} m, max setpoint speed {:.3} m/s, accel {:.3} m/s², per-drone delays {:?}",
            m.overall_rms,
            m.min_separation,
            m.overshoot,
            m.max_setpoint_speed,
            m.max_setpoint_accel,
            m.per_drone.iter().map(|d| d.response_delay).collect::<Vec<_>>(),
        );
        assert!(
            m.path.rms_norm <= m.anchor.rms_norm + 1e-12,
            "{name}: the path error is a nearest-point error"
        );
        // The resolved paper-square leader (SPEC §6): v_max 0.65 m/s, mean ≈ 0.19 m/s.
        assert!((m.leader_max_speed - 0.65).abs() < 0.005, "{name}: leader max {}", m.leader_max_speed);
        assert!((0.18..0.20).contains(&m.leader_mean_speed), "{name}: leader mean {}", m.leader_mean_speed);
        mean_error.push((name, m.anchor.mean_abs.x + m.anchor.mean_abs.y));
    }
    // The paper's ordering of the impedance topologies by mean error (star < ring < tree, Table
    // II) holds in the model, and the star beats the potential field. Not asserted, because the
    // model disagrees: the paper's potential field is the worst of all (0.22 m), the model's lies
    // between the ring and the tree (reported in `swarmgear reproduce`).
    let error = |n: &str| mean_error.iter().find(|(m, _)| *m == n).map(|e| e.1).expect("a row");
    assert!(error("star") < error("ring") && error("ring") < error("tree"), "{mean_error:?}");
    assert!(error("star") < error("APF"), "{mean_error:?}");
}

/// The fused per-step metrics pass against the same metrics recomputed naively from the recorded
/// traces (which come from the same run), for a noisy heading-frame ring of 14 followers (sweep and
/// prune separation) and the world-frame star.
#[test]
fn streamed_metrics_equal_metrics_recomputed_from_traces() {
    let n = 14;
    let mut ring = star_cfg();
    ring.offsets = (0..n)
        .map(|i| {
            let a = i as f64 / n as f64 * std::f64::consts::TAU;
            Vec3::new(1.5 * a.cos(), 1.5 * a.sin(), 0.1 * (i % 3) as f64)
        })
        .collect();
    ring.controller =
        Controller::Impedance { params: ImpedanceParams::default(), topology: Topology::ring(n).unwrap() };
    ring.frame = OffsetFrame::LeaderHeading;
    ring.drone.noise_std = 0.01;
    ring.seed = 7;
    for cfg in [star_cfg(), ring] {
        let run = simulate(&cfg, &mut PassThrough).unwrap();
        let lean = Simulator::new(&cfg).unwrap().run_metrics(&mut PassThrough).unwrap();
        assert_eq!(lean, run.metrics, "metrics path and traced path differ");
        let m = &run.metrics;
        let steps = run.times.len();
        let dt = cfg.dt;
        let close = |a: f64, b: f64, what: &str| {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{what}: {a} vs {b}")
        };
        let mut min_sep = f64::INFINITY;
        for k in 0..steps {
            let mut pts: Vec<Vec3> = (0..cfg.offsets.len()).map(|i| run.positions[i][k]).collect();
            pts.push(run.leader[k]);
            for a in 0..pts.len() {
                for b in a + 1..pts.len() {
                    min_sep = min_sep.min((pts[a] - pts[b]).norm());
                }
            }
        }
        close(m.min_separation, min_sep, "min separation");
        for (i, d) in m.per_drone.iter().enumerate() {
            let errs: Vec<Vec3> = (0..steps).map(|k| run.positions[i][k] - run.anchors[i][k]).collect();
            for ax in 0..3 {
                let mean = errs.iter().map(|e| e[ax].abs()).sum::<f64>() / steps as f64;
                let max = errs.iter().map(|e| e[ax].abs()).fold(0.0, f64::max);
                let rms = (errs.iter().map(|e| e[ax] * e[ax]).sum::<f64>() / steps as f64).sqrt();
                close(d.anchor.mean_abs[ax], mean, "mean abs");
                close(d.anchor.max_abs[ax], max, "max abs");
                close(d.anchor.rms[ax], rms, "rms");
            }
            close(d.anchor.max_norm, errs.iter().map(|e| e.norm()).fold(0.0, f64::max), "max norm");
            let speeds: Vec<f64> = run.velocities[i].iter().map(|v| v.norm()).collect();
            close(d.max_speed, speeds.iter().copied().fold(0.0, f64::max), "max speed");
            close(d.mean_speed, speeds.iter().sum::<f64>() / steps as f64, "mean speed");
            let sp = &run.setpoints[i];
            let vel: Vec<Vec3> = sp.windows(2).map(|w| (w[1] - w[0]) / dt).collect();
            close(d.max_setpoint_speed, vel.iter().map(|v| v.norm()).fold(0.0, f64::max), "setpoint speed");
            let acc = vel.windows(2).map(|w| ((w[1] - w[0]) / dt).norm()).fold(0.0, f64::max);
            close(d.max_setpoint_accel, acc, "setpoint accel");
        }
    }
}

/// The AVX2 and AVX-512 copies of the kernels (ring RK4, slot-fused sparse RK4, drone sub-step,
/// metric passes, path errors, separation list) give the portable copies' results bit for bit: a
/// ring and a tree with limits that bite, noise and latency between periods, and the symmetric
/// star, compared through their full traces and metrics. (On a CPU without AVX2 or AVX-512 the
/// wider runs take the portable copy too.)
#[test]
fn vector_kernels_equal_the_portable_kernels_bit_for_bit() {
    use crate::simd::{Tier, with_tier_limit};
    // 37 and 77: not multiples of the vector widths, so the remainder loops run too; from
    // `SLOT_SPLIT_FROM` followers the tree of 77 takes the heap's Laplacian, and the same tree
    // with its edges listed backwards (its neighbours in another order, so not a heap's) the
    // slot-fused RK4's two-loop pass, whose gathers vectorise. Rings of 5 and 12 and a tree of 10
    // take the AVX-512 register kernel of small formations (one and two registers per array)
    // against the portable streaming kernels.
    let mut configs = vec![star_cfg()];
    let topologies = [5, 12, 37].map(|n| Topology::ring(n).unwrap());
    let trees = [10, 37, 77].map(|n| Topology::tree(n).unwrap());
    let backwards: Vec<(usize, usize)> = trees[2].edges().iter().rev().copied().collect();
    let backwards = Topology::custom(77, &backwards).unwrap();
    for topology in topologies.into_iter().chain(trees).chain([backwards]) {
        let n = topology.followers();
        let mut cfg = star_cfg();
        cfg.offsets = (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                Vec3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.05 * (i % 4) as f64)
            })
            .collect();
        cfg.controller = Controller::Impedance { params: ImpedanceParams::default(), topology };
        cfg.scheme = CoupledScheme::Sparse;
        cfg.drone.a_max = 1.5;
        cfg.drone.v_max = 0.6;
        cfg.drone.latency = 0.037;
        cfg.drone.noise_std = 0.005;
        cfg.seed = 11;
        configs.push(cfg);
    }
    for cfg in &configs {
        let run = |limit| {
            with_tier_limit(limit, || {
                let traced = simulate(cfg, &mut PassThrough).unwrap();
                let metrics = Simulator::new(cfg).unwrap().run_metrics(&mut PassThrough).unwrap();
                format!("{traced:?} {metrics:?}")
            })
        };
        let portable = run(Tier::Portable);
        assert!(portable.len() > 10_000);
        for limit in [Tier::Avx2, Tier::Avx512] {
            assert!(portable == run(limit), "the {limit:?} and portable kernels differ");
        }
    }
}
