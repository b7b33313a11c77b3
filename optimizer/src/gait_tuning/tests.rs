//! Tests of the gait tuner.

use super::*;

#[test]
fn probe() {
    let req = GaitTuningRequest::default();
    let t = std::time::Instant::now();
    let e = evaluate_gait(&req, &req.paper_best_params()).unwrap();
    eprintln!("{:?} {:?}", t.elapsed(), e);
    let mut p1 = req.base_type1;
    p1.beta_init_rad = 45f64.to_radians();
    let e = evaluate_gait(&req, &p1).unwrap();
    eprintln!("{:?} {:?}", t.elapsed(), e);
    let t = std::time::Instant::now();
    let r = tune_gait(&req, &NoControl).unwrap();
    eprintln!("{:?}", t.elapsed());
    for g in &r.per_gait { eprintln!("{:?}\n", g); }
}
