//! The K_v sensitivity of Table II (star): the paper gives no K_v and the reproduction's one guess
//! (SwarmTouch's −12) decides the table, so the star row is shown at K_v −12, 0 and the K_v the
//! tuner finds best for the paper's M, D, K — each with SPEC §4's followers (the model defaults,
//! 1 cm white noise) and with the SwarmTouch Crazyflies' calibrated cascaded model and its fitted
//! Gauss–Markov residual (`examples/models/swarmtouch-cascade.json`, built into the binary).

use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, Fidelity, FollowerModel, SwarmConfig, simulate};
use swarmgear_model::topology::Topology;
use swarmgear_optimizer::calibration::gauss_markov;
use swarmgear_optimizer::formation::{FormationRequest, TunedParams, tune_formation};
use swarmgear_optimizer::run_control::RunControl;

use super::{ModelSet, PAPER_TABLE_II_STAR, Row, Table};
use crate::calibrate::cascade::swarmtouch_model;
use crate::cli::CliError;
use crate::cli::simulate::swarm_error;

/// The realistic world: every follower the pooled cascaded fit, its residual as a disturbance.
pub(super) fn swarmtouch_fidelity() -> Result<Fidelity, CliError> {
    let file = swarmtouch_model().map_err(|e| CliError::Model {
        context: "reproduce".into(),
        message: format!("{e:#}"),
        bad_input: false,
    })?;
    Ok(Fidelity {
        followers: FollowerModel::Cascade { models: vec![file.cascade], assignment: Vec::new() },
        disturbance: Some(gauss_markov(&file.disturbance)),
        leader_noise: None,
    })
}

/// The table; `trials` seeds per row.
pub(super) fn kv_sensitivity(model: &ModelSet, trials: u32) -> Result<Table, CliError> {
    let star = Topology::star(3).map_err(|e| CliError::input("star", e))?;
    let worlds = [
        ("SPEC §4 followers (1 cm white noise)", model.drone, Fidelity::default()),
        // The cascaded followers carry their own residual; no white noise on top.
        (
            "SwarmTouch cascade + fitted disturbance",
            swarmgear_model::drone::DroneParams { noise_std: 0.0, ..model.drone },
            swarmtouch_fidelity()?,
        ),
    ];
    let mut rows = Vec::new();
    for (world, drone, fidelity) in worlds {
        // The tuner's best K_v for the paper's M, D, K on this world (its reference search).
        let request = FormationRequest { drone, fidelity: fidelity.clone(), ..FormationRequest::default() };
        let tuned = tune_formation(&request, None, RunControl::default())
            .map_err(|e| CliError::input("K_v sensitivity", e))?;
        let best_kv = match tuned.reference.as_ref().map(|r| r.best.params) {
            Some(TunedParams::Impedance(r)) => r.kv,
            _ => return Err(CliError::input("K_v sensitivity", "the paper set's K_v search did not run")),
        };
        for (label, kv) in [
            ("K_v −12".to_owned(), -12.0),
            ("K_v 0".to_owned(), 0.0),
            (format!("K_v {best_kv:+.2} (tuned)"), best_kv),
        ] {
            let mut acc = [0.0; 4];
            for trial in 1..=trials {
                let cfg = SwarmConfig {
                    drone,
                    fidelity: fidelity.clone(),
                    seed: u64::from(trial),
                    ..SwarmConfig::paper_square(Controller::Impedance {
                        params: ImpedanceParams::paper(kv),
                        topology: star.clone(),
                    })
                };
                let m = simulate(&cfg, &mut PassThrough).map_err(swarm_error)?.metrics;
                let v = [m.anchor.mean_abs.x, m.anchor.mean_abs.y, m.anchor.max_abs.x, m.anchor.max_abs.y];
                for (a, x) in acc.iter_mut().zip(v) {
                    *a += x / f64::from(trials);
                }
            }
            rows.push(Row {
                label: format!("{world}, {label}"),
                paper: PAPER_TABLE_II_STAR.map(Some).to_vec(),
                simulated: acc.to_vec(),
            });
        }
    }
    Ok(Table {
        title: "Table II (star) against the anchor: sensitivity to K_v and to the follower model".into(),
        columns: vec!["mean x, m".into(), "mean y, m".into(), "max x, m".into(), "max y, m".into()],
        rows,
    })
}
