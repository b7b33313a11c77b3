//! `tune leave-one-drone-out`: per drone of the scenario's `[drone] ensemble`, a robust tuning over
//! the other drones' per-log fits and a single-model tuning on their pooled fit, both scored on the
//! left-out drone (`swarmgear_optimizer::formation::robust`).

use std::collections::BTreeMap;
use std::time::Instant;

use swarmgear_optimizer::formation::TunedParams;
use swarmgear_optimizer::formation::robust::{DroneFold, FoldOutcome, leave_one_drone_out};
use swarmgear_optimizer::run_control::{CancelToken, Progress, RunControl};

use super::formation_request;
use crate::cli::run_output::finish;
use crate::cli::{CliError, Reporter, RunArgs, meta};
use crate::scenario::Scenario;

/// The folds of the scenario's ensemble, in the order drones first appear.
pub(crate) fn folds(sc: &Scenario) -> Result<Vec<DroneFold>, CliError> {
    let e = sc.ensemble.as_ref().ok_or_else(|| {
        CliError::from(sc.invalid("drone.ensemble", "leave-one-drone-out needs `[drone] ensemble`"))
    })?;
    let mut drones: Vec<&str> = Vec::new();
    for d in &e.drones {
        if !drones.contains(&d.as_str()) {
            drones.push(d);
        }
    }
    drones
        .iter()
        .map(|&d| {
            let pick = |keep: bool| -> Vec<_> {
                e.drones
                    .iter()
                    .zip(&e.ensemble.members)
                    .filter(|(m, _)| (m.as_str() == d) == keep)
                    .map(|(_, p)| *p)
                    .collect()
            };
            let single = e.without_drone.iter().find(|(w, _)| w == d).map(|(_, p)| *p).ok_or_else(|| {
                CliError::from(sc.invalid(
                    "drone.ensemble",
                    format!(
                        "the model file has no fit without {d}: write it with `calibrate drones --members`"
                    ),
                ))
            })?;
            Ok(DroneFold { drone: d.to_owned(), train: pick(false), single, unseen: pick(true) })
        })
        .collect()
}

pub(super) fn leave_one_out(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    cancel: &CancelToken,
) -> Result<(), CliError> {
    let config = sc.require_swarm()?;
    let request = formation_request(sc, config, &sc.tune)?;
    let folds = folds(sc)?;
    if request.ensemble.is_none() {
        return Err(sc.invalid("drone.ensemble", "leave-one-drone-out needs `[drone] ensemble`").into());
    }
    let per = (request.budget.max_evaluations + request.budget.reference_evaluations) as u64;
    let bar = rep.progress(per * 2 * folds.len() as u64, "leave-one-drone-out");
    let done = std::sync::atomic::AtomicU64::new(0);
    let sink = |_: &Progress| {
        bar.set_position(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
    };
    let start = Instant::now();
    let outcomes = leave_one_drone_out(
        &request,
        &folds,
        None,
        RunControl { cancel: Some(cancel), progress: Some(&sink), journal: None },
    )
    .map_err(|e| CliError::input("leave-one-drone-out", e))?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    let mut params = BTreeMap::new();
    for o in &outcomes {
        rep.say(fold_line(o));
        params.insert(format!("{}.robust.unseen_objective", o.drone), o.robust.unseen_objective);
        params.insert(format!("{}.single.unseen_objective", o.drone), o.single.unseen_objective);
    }
    let (r, s): (f64, f64) = outcomes
        .iter()
        .fold((0.0, 0.0), |(r, s), o| (r + o.robust.unseen_objective, s + o.single.unseen_objective));
    let n = outcomes.len() as f64;
    rep.say(format!(
        "mean over {} unseen drones: robust {:.4}, single-model {:.4} ({:+.1} %) in {:.1} s",
        outcomes.len(),
        r / n,
        s / n,
        100.0 * (r - s) / s,
        elapsed
    ));
    finish(meta("tune leave-one-drone-out", sc, elapsed), sc, args, rep, params, &outcomes, None, None)
}

fn fold_line(o: &FoldOutcome) -> String {
    let link = |p: &TunedParams| match p {
        TunedParams::Impedance(r) => format!("ω_n {:.2} K_v {:+.2}", r.omega_n, r.kv),
        TunedParams::Apf(a) => format!("k_att {:.2} v_max {:.2}", a.k_att, a.v_max),
    };
    format!(
        "without {:<6} robust ({}): trained {:.4} unseen {:.4} (RMS {:.3} m) | single ({}): trained {:.4} unseen {:.4} (RMS {:.3} m)",
        o.drone,
        link(&o.robust.params),
        o.robust.trained_objective,
        o.robust.unseen_objective,
        o.robust.unseen_mean_rms_m,
        link(&o.single.params),
        o.single.trained_objective,
        o.single.unseen_objective,
        o.single.unseen_mean_rms_m
    )
}
