//! Prints a stand and the paper's 1 m type-2 walks in both fidelities (a quick look, not a test).

use std::time::Instant;

use swarmgear_model::gait::GaitParams;
use swarmgear_model::walker::{WalkerConfig, simulate_walk_metrics};
use swarmgear_physics::{PhysicsParams, simulate_stand, simulate_walk};

fn main() {
    let cfg = WalkerConfig::ideal();
    let params = PhysicsParams::default();
    let pose = cfg.robot.leg.standing_pose(45f64.to_radians());
    let stand = simulate_stand(&cfg.robot, &cfg.servos, &params, pose, 11.0, 0.025).expect("stand");
    let a = stand[39];
    let b = stand.last().copied().expect("samples");
    println!("stand 1 s: {:?}  yaw {:.5}", a.position, a.yaw);
    println!("stand 11 s: {:?} yaw {:.5}", b.position, b.yaw);
    println!("forces: {:?}", b.contact_force_n);
    println!("torques: {:?}", b.torques_nm);
    println!("joints: {:?}", b.joints);
    for beta in [30.0f64, 45.0] {
        let mut gait = GaitParams::paper_type2();
        gait.beta_init_rad = beta.to_radians();
        let gait = gait.covering(&cfg.robot, 1.0).expect("gait");
        let kin = simulate_walk_metrics(&cfg, &gait).expect("kin");
        let t0 = Instant::now();
        let phys = simulate_walk(&cfg, &params, &gait);
        let wall = t0.elapsed();
        println!("beta {beta}: kinematic {kin:?}");
        match phys {
            Ok(p) => println!("physics ({wall:?}): {:?}\n{:?}", p.metrics.walk, p.metrics.contacts),
            Err(e) => println!("physics error ({wall:?}): {e}"),
        }
    }
}
