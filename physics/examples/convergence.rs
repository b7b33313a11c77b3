//! Step-size convergence of the physics walk: the paper's 1 m type-2 walk (β_init 45°) at several
//! (largest step, solver sub-steps) settings against a fine reference; prints metrics and wall time.

use std::time::Instant;

use swarmgear_model::gait::GaitParams;
use swarmgear_model::walker::WalkerConfig;
use swarmgear_physics::{PhysicsParams, simulate_walk_metrics};

fn main() {
    let cfg = WalkerConfig::ideal();
    let args: Vec<f64> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let settings: Vec<(f64, usize)> = if args.is_empty() {
        vec![(0.002, 4), (0.002, 2), (0.001, 2), (0.001, 1), (0.0005, 1), (0.001, 4), (0.0005, 4)]
    } else {
        args.chunks(2).map(|c| (c[0], c[1] as usize)).collect()
    };
    let beta: f64 = std::env::var("BETA").ok().and_then(|b| b.parse().ok()).unwrap_or(45.0);
    let mut gait = GaitParams::paper_type2();
    gait.beta_init_rad = beta.to_radians();
    let gait = gait.covering(&cfg.robot, 1.0).expect("gait");
    for (max_dt_s, solver_iterations) in settings {
        let params = PhysicsParams { max_dt_s, solver_iterations, ..PhysicsParams::default() };
        let t0 = Instant::now();
        let m = simulate_walk_metrics(&cfg, &params, &gait);
        let wall = t0.elapsed().as_secs_f64();
        match m {
            Ok(m) => println!(
                "dt {:.5} x{}: mean {:.4} max {:.4} yaw_std {:.4} step {:.4} dist {:.4} slip {:.3} tilt {:.3} torque {:.3} | {:.2} s, {:.1} us/step",
                m.contacts.dt_s,
                solver_iterations,
                m.walk.mean_crosstrack_m,
                m.walk.max_crosstrack_m,
                m.walk.yaw_std_rad,
                m.walk.mean_step_length_m,
                m.walk.distance_m,
                m.contacts.total_slip_m,
                m.contacts.max_tilt_rad,
                m.walk.max_torque_ratio,
                wall,
                wall * 1e6 / m.contacts.physics_steps as f64
            ),
            Err(e) => println!("dt {max_dt_s} x{solver_iterations}: {e} ({wall:.2} s)"),
        }
    }
}
