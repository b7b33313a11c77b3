//! Speed of the physics walker: the paper's 1 m type-2 walk (β_init 45°, 41 s simulated; target
//! ≤ 1 s wall on one core), one simulated second of standing (4 foot contacts), and one physics
//! step against the number of contact points handed to the solver (0–12).

use criterion::{Criterion, criterion_group, criterion_main};
use swarmgear_model::gait::GaitParams;
use swarmgear_model::walker::WalkerConfig;
use swarmgear_physics::{ContactCountBench, PhysicsParams, simulate_stand, simulate_walk_metrics};

fn walk(c: &mut Criterion) {
    let cfg = WalkerConfig::ideal();
    let params = PhysicsParams::default();
    let gait = GaitParams::paper_type2().covering(&cfg.robot, 1.0).expect("1 m gait");
    let m = simulate_walk_metrics(&cfg, &params, &gait).expect("walk");
    eprintln!(
        "1 m type-2 walk: {:.1} s simulated, {} physics steps of {:.4} s",
        m.walk.duration_s + params.settle_s,
        m.contacts.physics_steps,
        m.contacts.dt_s
    );
    let mut g = c.benchmark_group("physics_walk");
    g.sample_size(10);
    g.bench_function("type2_1m_beta45", |b| {
        b.iter(|| simulate_walk_metrics(&cfg, &params, &gait).expect("walk"))
    });
    g.finish();
}

fn stand(c: &mut Criterion) {
    let cfg = WalkerConfig::ideal();
    let params = PhysicsParams::default();
    let pose = cfg.robot.leg.standing_pose(45f64.to_radians());
    let mut g = c.benchmark_group("physics_stand");
    g.sample_size(10);
    // 1 s at the 0.025 s command period: 40 periods of 50 sub-steps of 0.5 ms = 2000 steps.
    g.bench_function("four_contacts_1s", |b| {
        b.iter(|| simulate_stand(&cfg.robot, &cfg.servos, &params, pose, 1.0, 0.025).expect("stand"))
    });
    g.finish();
}

fn contact_count(c: &mut Criterion) {
    let cfg = WalkerConfig::ideal();
    let mut g = c.benchmark_group("physics_step_contacts");
    // 4: standing on its pads; 8 and 12 add belly corners above the floor (rows without impulse);
    // 0: the robot falls through the floor (drives only).
    for contacts in [0, 4, 8, 12] {
        let mut bench = ContactCountBench::new(&cfg, contacts).expect("standing robot");
        g.bench_function(format!("{contacts}"), |b| b.iter(|| bench.step().expect("step")));
    }
    g.finish();
}

criterion_group!(benches, walk, stand, contact_count);
criterion_main!(benches);
