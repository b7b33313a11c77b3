//! Benchmarks of formation tuning on paper-square: one topology at a 200-evaluation budget
//! (target ≤ 50 ms on 2 cores), the same with the QP safety filter in the loop, and the
//! topology-and-controller sweep (target ≤ 0.5 s), a robust tuning over 8 sampled fleets, and 16
//! Nelder–Mead starts in lock-step (their points in lanes) against the same starts with each
//! evaluation alone (a pass-through filter in the loop, which the lanes do not take).

use criterion::{Criterion, criterion_group, criterion_main};
use swarmgear_model::command_filter::CommandFilter;
use swarmgear_optimizer::formation::{Budget, FormationRequest, SolverChoice, tune_formation};
use swarmgear_optimizer::placement::{SafetyFilter, SafetyFilterSettings};
use swarmgear_optimizer::run_control::RunControl;
use swarmgear_optimizer::sweep::{SweepRequest, sweep};

/// Exactly 200 search evaluations: a tolerance Nelder–Mead cannot meet before the budget.
fn full_budget() -> FormationRequest {
    FormationRequest {
        budget: Budget { max_evaluations: 200, starts: 2, reference_evaluations: 0 },
        solver: SolverChoice::NelderMead { sd_tolerance: 1e-300 },
        ..Default::default()
    }
}

/// [`full_budget`] over an ensemble of twelve cascaded drones spread like the SwarmTouch fits.
fn robust_request() -> FormationRequest {
    use swarmgear_model::drone::{CascadeAxis, CascadeParams};
    use swarmgear_optimizer::formation::{Ensemble, Risk};
    let members = (0..12)
        .map(|i| {
            let f = i as f64 / 11.0;
            let a = CascadeAxis {
                kp: 0.05 + 0.25 * f,
                kv: 1.7 + 1.1 * (1.0 - f),
                ki: 0.3 * (1.0 - f),
                lag_s: 0.01,
                feedforward: 1.0 + 0.04 * f,
                latency: 0.16 * f,
                v_max: 3.25,
                a_max: 7.0,
            };
            CascadeParams { axes: [a; 3], noise_std: 0.0 }
        })
        .collect();
    FormationRequest { ensemble: Some(Ensemble { members, samples: 8, risk: Risk::Mean }), ..full_budget() }
}

fn tuning(c: &mut Criterion) {
    let mut g = c.benchmark_group("formation");
    g.sample_size(20);
    let request = full_budget();
    g.bench_function("paper_square_star_200_evaluations", |b| {
        b.iter(|| tune_formation(&request, None, RunControl::default()))
    });
    let default = FormationRequest::default();
    g.bench_function("paper_square_star_default_request", |b| {
        b.iter(|| tune_formation(&default, None, RunControl::default()))
    });
    let factory = || -> Box<dyn CommandFilter> {
        Box::new(SafetyFilter::new(SafetyFilterSettings::default()).expect("default settings are valid"))
    };
    g.sample_size(10);
    g.bench_function("paper_square_star_200_evaluations_safety_filter", |b| {
        b.iter(|| tune_formation(&request, Some(&factory), RunControl::default()))
    });
    // Robust tuning (issue 13): 8 fleets per evaluation drawn from 12 cascaded drones.
    let robust = robust_request();
    g.bench_function("paper_square_robust_8_fleets_200_evaluations", |b| {
        b.iter(|| tune_formation(&robust, None, RunControl::default()))
    });
    // Issue 19: multi-start Nelder–Mead, 16 starts × 25 evaluations, the same result both ways.
    let starts = FormationRequest {
        budget: Budget { max_evaluations: 400, starts: 16, reference_evaluations: 0 },
        ..full_budget()
    };
    let alone = || -> Box<dyn CommandFilter> { Box::new(swarmgear_model::command_filter::PassThrough) };
    g.bench_function("paper_square_16_starts_400_evaluations_lock_step", |b| {
        b.iter(|| tune_formation(&starts, None, RunControl::default()))
    });
    g.bench_function("paper_square_16_starts_400_evaluations_each_alone", |b| {
        b.iter(|| tune_formation(&starts, Some(&alone), RunControl::default()))
    });
    let mut base = FormationRequest::default();
    base.budget.reference_evaluations = 0;
    let sweep_request = SweepRequest::standard(base).expect("paper-square has three followers");
    g.bench_function("paper_square_sweep_star_ring_tree_apf", |b| {
        b.iter(|| sweep(&sweep_request, None, RunControl::default()))
    });
    g.finish();
}

criterion_group!(benches, tuning);
criterion_main!(benches);
