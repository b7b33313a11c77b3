//! `swarmgear reproduce`: the paper's experiments in simulation with one fixed set of model
//! parameters, printed as the paper's Tables II–VI beside the simulated values (markdown), with
//! their plots. Nothing is fitted per row: where the simulation disagrees, the table shows it.
//!
//! The fixed parameters ([`ModelSet::fixed`]): follower drones at the model defaults
//! (`DroneParams::default()`, SPEC §4; the report's first line prints them) with 1 cm position
//! noise; impedance links at the paper's M 1.9, D 12.6, K 20.88 and the SwarmTouch K_v = −12; APF
//! at the model defaults; the walker at its defaults (0.2° servo noise, 0.3° backlash, tick
//! quantisation, sway). Trial t uses seed t. The paper gives no K_v: one table shows the star row
//! of Table II at K_v −12, 0 and the tuned value, with SPEC §4's followers and with the SwarmTouch
//! Crazyflies' calibrated cascaded model and fitted disturbance (`kv`).
//!
//! ## References
//! - Paper §IV, Tables II–VI; SPEC §2 and §6 (reference values and the paper-square scenario).

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;
use swarmgear_model::Vec3;
use swarmgear_model::apf::ApfParams;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::drone::DroneParams;
use swarmgear_model::gait::GaitParams;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, SwarmConfig, SwarmRun, paper_square_offsets, simulate};
use swarmgear_model::topology::Topology;
use swarmgear_model::trajectory::Trajectory;
use swarmgear_model::walker::{WalkResult, WalkerConfig, simulate_walk};

mod kv;

use super::simulate::swarm_error;
use super::{CliError, Reporter, ReproduceArgs};
use crate::output;

/// The one parameter set every experiment uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ModelSet {
    /// Follower drones.
    pub drone: DroneParams,
    /// Impedance links.
    pub impedance: ImpedanceParams,
    /// APF baseline.
    pub apf: ApfParams,
    /// Walking leader.
    pub walker: WalkerConfig,
    /// Height of the followers above the walking leader's body, m.
    pub walk_altitude_m: f64,
}

impl ModelSet {
    /// The documented fixed set (module docs).
    pub fn fixed() -> Self {
        Self {
            drone: DroneParams { noise_std: 0.01, ..DroneParams::default() },
            impedance: ImpedanceParams::paper(-12.0),
            apf: ApfParams::default(),
            walker: WalkerConfig::default(),
            walk_altitude_m: 1.0,
        }
    }
}

/// One row of a paper table: the paper's numbers and the simulated ones, same columns.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// Row label.
    pub label: String,
    /// The paper's values (None where the paper gives none).
    pub paper: Vec<Option<f64>>,
    /// Simulated values (mean over trials).
    pub simulated: Vec<f64>,
}

/// One table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Table {
    /// "Table II" etc. and its caption.
    pub title: String,
    /// Column names.
    pub columns: Vec<String>,
    /// Rows.
    pub rows: Vec<Row>,
}

/// Paper Table II, impedance star: mean x, mean y, max x, max y positional error, m.
const PAPER_TABLE_II_STAR: [f64; 4] = [0.10, 0.11, 0.27, 0.29];

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The parameters used.
    pub model: ModelSet,
    /// Trials per row.
    pub trials: u32,
    /// Tables II–VI.
    pub tables: Vec<Table>,
}

pub(super) fn run(args: &ReproduceArgs, rep: Reporter) -> Result<(), CliError> {
    if args.trials == 0 {
        return Err(CliError::Usage("--trials must be at least 1".into()));
    }
    let model = ModelSet::fixed();
    let bar = rep.progress(u64::from(args.trials) * 4 + u64::from(args.trials) * 2 + 2, "reproduce");
    let mut plots: Vec<(String, Plot)> = Vec::new();

    // Tables II and III: paper-square, four controllers.
    let controllers = [
        ("Impedance, ring", Some(Topology::ring(3)), [0.13, 0.14, 0.35, 0.36], [0.69, 0.24]),
        ("Impedance, tree", Some(Topology::tree(3)), [0.14, 0.16, 0.35, 0.37], [0.70, 0.24]),
        ("Impedance, star", Some(Topology::star(3)), PAPER_TABLE_II_STAR, [0.69, 0.22]),
        ("Potential field", None, [0.22, 0.22, 0.49, 0.45], [0.47, 0.20]),
    ];
    let mut t2 = Vec::new();
    let mut t2b = Vec::new();
    let mut t3 = Vec::new();
    let mut leader_speed = [0.0, 0.0];
    let mut delays = Vec::new();
    for (label, topo, p2, p3) in controllers {
        let controller = match topo {
            Some(t) => Controller::Impedance {
                params: model.impedance,
                topology: t.map_err(|e| CliError::input(label, e))?,
            },
            None => Controller::Apf(model.apf),
        };
        let mut acc = [0.0; 6];
        let mut anchor = [0.0; 4];
        let mut delay = 0.0;
        for trial in 1..=args.trials {
            let cfg = SwarmConfig {
                drone: model.drone,
                seed: u64::from(trial),
                ..SwarmConfig::paper_square(controller.clone())
            };
            let run = simulate(&cfg, &mut PassThrough).map_err(swarm_error)?;
            let m = &run.metrics;
            let v = [
                m.path.mean_abs.x,
                m.path.mean_abs.y,
                m.path.max_abs.x,
                m.path.max_abs.y,
                m.max_speed,
                m.mean_speed,
            ];
            for (a, x) in acc.iter_mut().zip(v) {
                *a += x / f64::from(args.trials);
            }
            let a = [m.anchor.mean_abs.x, m.anchor.mean_abs.y, m.anchor.max_abs.x, m.anchor.max_abs.y];
            for (o, x) in anchor.iter_mut().zip(a) {
                *o += x / f64::from(args.trials);
            }
            delay += m.response_delay.unwrap_or(f64::NAN) / f64::from(args.trials);
            leader_speed = [m.leader_max_speed, m.leader_mean_speed];
            if trial == 1 {
                plots.push((format!("square-{}", slug(label)), Plot::Swarm(Box::new(run))));
            }
            bar.inc(1);
        }
        delays.push((label, delay));
        t2.push(Row { label: label.into(), paper: p2.map(Some).to_vec(), simulated: acc[..4].to_vec() });
        t2b.push(Row { label: label.into(), paper: p2.map(Some).to_vec(), simulated: anchor.to_vec() });
        t3.push(Row { label: label.into(), paper: p3.map(Some).to_vec(), simulated: acc[4..].to_vec() });
    }
    t3.push(Row {
        label: "Ground truth (leader)".into(),
        paper: vec![Some(0.65), Some(0.18)],
        simulated: leader_speed.to_vec(),
    });
    let delay_rows = delays
        .iter()
        .map(|(l, d)| Row {
            label: (*l).into(),
            paper: vec![if l.starts_with("Imp") { Some(1.3) } else { None }],
            simulated: vec![*d],
        })
        .collect();

    // Table IV: type-2 walks of 1 m at β_init 30° and 45°.
    let mut t4 = Vec::new();
    let paper4 = [
        ("Trial 1", [0.057, 0.026, 0.223, 0.055]),
        ("Trial 2", [0.019, 0.018, 0.082, 0.040]),
        ("Trial 3", [0.014, 0.021, 0.043, 0.044]),
        ("Trial 4", [0.019, 0.018, 0.067, 0.054]),
    ];
    let mut overall = [0.0; 4];
    let walk_trials = args.trials.max(1);
    for trial in 1..=walk_trials {
        let mut v = [0.0; 4];
        for (j, beta) in [30.0f64, 45.0].into_iter().enumerate() {
            let w = walk(&model, 2, beta, u64::from(trial), args.fidelity)?;
            v[j] = w.metrics.mean_crosstrack_m;
            v[j + 2] = w.metrics.max_crosstrack_m;
            if trial == 1 {
                plots.push((format!("walk-type2-beta{beta:.0}"), Plot::Walk(Box::new(w))));
            }
        }
        bar.inc(1);
        for (o, x) in overall.iter_mut().zip(v) {
            *o += x / f64::from(walk_trials);
        }
        let paper = paper4.get(trial as usize - 1).map_or(vec![None; 4], |p| p.1.map(Some).to_vec());
        t4.push(Row { label: format!("Trial {trial}"), paper, simulated: v.to_vec() });
    }
    t4.push(Row {
        label: "Overall".into(),
        paper: [0.027, 0.021, 0.104, 0.048].map(Some).to_vec(),
        simulated: overall.to_vec(),
    });

    // Tables V and VI: walking leader (type 1, type 2) + star formation over 1 m.
    let paper56 = [
        (
            1u8,
            [[0.033, 0.090], [0.029, 0.066], [0.049, 0.112], [0.059, 0.129], [0.046, 0.129], [0.039, 0.129]],
        ),
        (
            2u8,
            [[0.022, 0.053], [0.026, 0.072], [0.049, 0.104], [0.055, 0.131], [0.043, 0.131], [0.033, 0.131]],
        ),
    ];
    let mut t56 = Vec::new();
    for (gait, paper) in paper56 {
        let mut acc = [[0.0; 2]; 6];
        for trial in 1..=args.trials {
            let w = walk(&model, gait, 45.0, u64::from(trial), args.fidelity)?;
            let run = walk_swarm(&model, &w, u64::from(trial))?;
            let v = walk_swarm_rows(&w, &run);
            for (a, x) in acc.iter_mut().zip(v) {
                a[0] += x[0] / f64::from(args.trials);
                a[1] += x[1] / f64::from(args.trials);
            }
            if trial == 1 {
                plots.push((format!("swarm-gait{gait}"), Plot::Swarm(Box::new(run))));
            }
            bar.inc(1);
        }
        let labels = [
            "Leader drone",
            "Follower drone 1",
            "Follower drone 2",
            "Follower drone 3",
            "Followers overall",
            "Overall",
        ];
        let rows = labels
            .iter()
            .zip(paper.iter().zip(acc))
            .map(|(l, (p, s))| Row { label: (*l).into(), paper: p.map(Some).to_vec(), simulated: s.to_vec() })
            .collect();
        t56.push(Table {
            title: format!(
                "Table {} — positional error of the swarm, gait type {gait}, star formation",
                if gait == 1 { "V" } else { "VI" }
            ),
            columns: vec!["RMSE, m".into(), "Max error, m".into()],
            rows,
        });
    }
    bar.finish_and_clear();

    let mut tables = vec![
        Table {
            title: "Table II — positional error (against the planned path), paper-square".into(),
            columns: vec!["mean x, m".into(), "mean y, m".into(), "max x, m".into(), "max y, m".into()],
            rows: t2,
        },
        Table {
            title:
                "Table II, read as the error against the anchor (timing included: the trailing lag counts)"
                    .into(),
            columns: vec!["mean x, m".into(), "mean y, m".into(), "max x, m".into(), "max y, m".into()],
            rows: t2b,
        },
        Table {
            title: "Table III — follower speed, paper-square".into(),
            columns: vec!["max v, m/s".into(), "mean v, m/s".into()],
            rows: t3,
        },
        Table {
            title: "Response delay of the mean follower speed (paper: 1.3 s for impedance)".into(),
            columns: vec!["delay, s".into()],
            rows: delay_rows,
        },
        Table {
            title: format!("Table IV — crosstrack error of 1 m type-2 walks ({:?} walker)", args.fidelity),
            columns: vec![
                "mean β=30°, m".into(),
                "mean β=45°, m".into(),
                "max β=30°, m".into(),
                "max β=45°, m".into(),
            ],
            rows: t4,
        },
    ];
    tables.push(kv::kv_sensitivity(&model, args.trials)?);
    tables.extend(t56);
    let report = Report { model, trials: args.trials, tables };
    let md = markdown(&report);
    rep.say(&md);
    if let Some(dir) = &args.out {
        output::ensure_dir(dir)?;
        std::fs::write(dir.join("report.md"), &md)
            .map_err(|source| output::OutputError::Io { path: dir.join("report.md"), source })?;
        output::write_json(&dir.join("report.json"), &report)?;
        for (name, plot) in &plots {
            write_plot(dir, name, plot, &model)?;
        }
        rep.say(format!("wrote {} (report.md, report.json, {} plots)", dir.display(), plots.len()));
    }
    rep.emit(&serde_json::to_value(&report).map_err(|e| CliError::Model {
        context: "report".into(),
        message: e.to_string(),
        bad_input: false,
    })?)
}

enum Plot {
    Swarm(Box<SwarmRun>),
    Walk(Box<WalkResult>),
}

fn write_plot(dir: &Path, name: &str, plot: &Plot, model: &ModelSet) -> Result<(), CliError> {
    let path = dir.join(format!("{name}.png"));
    match plot {
        Plot::Swarm(r) => crate::plot::swarm(&path, r, name)?,
        Plot::Walk(w) => crate::plot::walk(&path, w, &model.walker, name)?,
    }
    Ok(())
}

fn slug(label: &str) -> String {
    label.split(',').next_back().unwrap_or(label).trim().replace(' ', "-").to_ascii_lowercase()
}

/// A 1 m walk of the given gait type at β_init, on the kinematic or the physics walker.
fn walk(
    model: &ModelSet,
    gait: u8,
    beta_deg: f64,
    seed: u64,
    fidelity: super::FidelityArg,
) -> Result<WalkResult, CliError> {
    let base = if gait == 1 { GaitParams::paper_type1() } else { GaitParams::paper_type2() };
    let cfg = model.walker.with_seed(seed);
    let params = GaitParams { beta_init_rad: beta_deg.to_radians(), ..base }
        .covering(&cfg.robot, 1.0)
        .map_err(|e| CliError::input("1 m walk", e))?;
    let what = || format!("1 m walk, gait type {gait}, β_init {beta_deg}°");
    match fidelity {
        super::FidelityArg::Kinematic => simulate_walk(&cfg, &params).map_err(|e| CliError::input(what(), e)),
        super::FidelityArg::Physics => {
            swarmgear_physics::simulate_walk(&cfg, &swarmgear_physics::PhysicsParams::default(), &params)
                .map(|w| w.to_walk_result())
                .map_err(|e| CliError::input(format!("{} (physics)", what()), e))
        }
    }
}

/// Star formation on the paper's triangle, flying `walk_altitude_m` above the walking body.
fn walk_swarm(model: &ModelSet, w: &WalkResult, seed: u64) -> Result<SwarmRun, CliError> {
    let times = w.body.iter().map(|b| b.t).collect();
    let positions = w.body.iter().map(|b| b.position).collect();
    let leader =
        Trajectory::from_parts(times, positions, None).map_err(|e| CliError::input("walk trajectory", e))?;
    let offsets =
        paper_square_offsets().into_iter().map(|o| o + Vec3::new(0.0, 0.0, model.walk_altitude_m)).collect();
    let cfg = SwarmConfig {
        leader,
        offsets,
        drone: model.drone,
        seed,
        ..SwarmConfig::paper_square(Controller::Impedance {
            params: model.impedance,
            topology: Topology::star(3).map_err(|e| CliError::input("star", e))?,
        })
    };
    simulate(&cfg, &mut PassThrough).map_err(swarm_error)
}

/// [RMSE, max] for the leader (crosstrack), each follower and the pools (path error).
fn walk_swarm_rows(w: &WalkResult, run: &SwarmRun) -> [[f64; 2]; 6] {
    let ys: Vec<f64> = w.body.iter().map(|b| b.position.y).collect();
    let leader_ms = ys.iter().map(|y| y * y).sum::<f64>() / ys.len() as f64;
    let leader_max = ys.iter().fold(0.0f64, |m, y| m.max(y.abs()));
    let m = &run.metrics;
    let mut rows = [[0.0; 2]; 6];
    rows[0] = [leader_ms.sqrt(), leader_max];
    for (i, d) in m.per_drone.iter().take(3).enumerate() {
        rows[i + 1] = [d.path.rms_norm, d.path.max_norm];
    }
    rows[4] = [m.path.rms_norm, m.path.max_norm];
    let nf = m.per_drone.len() as f64;
    let overall_ms = (leader_ms + nf * m.path.rms_norm.powi(2)) / (nf + 1.0);
    rows[5] = [overall_ms.sqrt(), leader_max.max(m.path.max_norm)];
    rows
}

fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# SwarmGear paper reproduction (simulation, {} trial(s) per row)\n", r.trials);
    let _ = writeln!(
        s,
        "Fixed model: drones ω_d {:.2} rad/s, ζ_d {:.2}, τ {:.3} s, noise {:.3} m; impedance M {} D {} K {} K_v {}; \
         walker defaults (servo noise, backlash, sway). No per-row fitting. Each cell: paper / simulated (Δ = simulated − paper).\n",
        r.model.drone.omega,
        r.model.drone.zeta,
        r.model.drone.latency,
        r.model.drone.noise_std,
        r.model.impedance.m,
        r.model.impedance.d,
        r.model.impedance.k,
        r.model.impedance.kv
    );
    for t in &r.tables {
        let _ = writeln!(s, "## {}\n", t.title);
        let _ = writeln!(s, "| | {} |", t.columns.join(" | "));
        let _ = writeln!(s, "|---|{}", "---|".repeat(t.columns.len()));
        for row in &t.rows {
            let cells: Vec<String> = row
                .simulated
                .iter()
                .enumerate()
                .map(|(j, sim)| match row.paper.get(j).copied().flatten() {
                    Some(p) => format!("{p:.3} / {sim:.3} (Δ {:+.3})", sim - p),
                    None => format!("— / {sim:.3}"),
                })
                .collect();
            let _ = writeln!(s, "| {} | {} |", row.label, cells.join(" | "));
        }
        let _ = writeln!(s);
    }
    s
}
