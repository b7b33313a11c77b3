//! `tune gait` and `tune mission` in process: the gait tuner's request from the scenario, its run
//! with a progress bar and Ctrl-C, the mission's formation stage on the walked trajectory, and
//! their outputs.

use std::collections::BTreeMap;
use std::time::Instant;

use swarmgear_model::gait::{GaitParams, GaitType};
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, SwarmConfig};
use swarmgear_optimizer::formation::{TunedParams, tune_formation};
use swarmgear_optimizer::gait_tuning::{
    Bound, GaitEvaluation, GaitTuningRequest, GaitTuningResult, WalkerFidelity, tune_gait,
};
use swarmgear_optimizer::mission::{
    FormationChoice, FormationStage, MissionError, MissionRequest, MissionResult, tune_mission,
};
use swarmgear_optimizer::run_control::{CancelToken, Phase, Progress, RunControl, RunStatus};

use super::formation_request;
use crate::cli::meta;
use crate::cli::run_output::finish;
use crate::cli::simulate::run_walk;
use crate::cli::{CliError, Reporter, RunArgs};
use crate::scenario::{Scenario, TuneSpec};

pub(crate) fn gait_request(sc: &Scenario, tune: &TuneSpec) -> Result<GaitTuningRequest, CliError> {
    let mut r = GaitTuningRequest { seed: sc.seed, ..GaitTuningRequest::default() };
    if let Some(w) = &sc.walk {
        r.walker = w.walker;
        match w.gait.gait {
            GaitType::Type1 => r.base_type1 = GaitParams { steps: r.base_type1.steps, ..w.gait },
            GaitType::Type2 => r.base_type2 = GaitParams { steps: r.base_type2.steps, ..w.gait },
        }
        r.distance_m = w.distance_m.unwrap_or(r.distance_m);
        // The scenario's walker is the search's inner loop.
        r.fidelity.inner = w.fidelity;
        r.fidelity.physics = w.physics;
    }
    if let Some(k) = tune.physics_rerank {
        if r.fidelity.inner == WalkerFidelity::Physics && k > 0 {
            return Err(sc
                .invalid(
                    "tune.physics_rerank",
                    "re-ranks a kinematic search; the scenario's walker is already physics",
                )
                .into());
        }
        r.fidelity.rerank_top_k = k;
    }
    if let Some(g) = &tune.gaits {
        r.gaits =
            g.iter()
                .map(|t| match t {
                    1 => Ok(GaitType::Type1),
                    2 => Ok(GaitType::Type2),
                    other => Err(sc
                        .invalid("tune.gaits", format!("gait type {other} does not exist; expected 1 or 2"))),
                })
                .collect::<Result<_, _>>()?;
    }
    for (name, [lo, hi]) in tune.bounds.iter().flatten() {
        let (slot, scale) = match name.as_str() {
            "beta_init_deg" => (&mut r.bounds.beta_init_rad, f64::to_radians(1.0)),
            "alpha_max_deg" => (&mut r.bounds.alpha_max_rad, f64::to_radians(1.0)),
            "swing_height" => (&mut r.bounds.swing_height_m, 1.0),
            "stroke_fraction" => (&mut r.bounds.stroke_fraction, 1.0),
            "spiral_compression" => (&mut r.bounds.spiral_compression, 1.0),
            "servo_speed_deg_s" => (&mut r.bounds.servo_speed_rad_s, f64::to_radians(1.0)),
            "command_period" => (&mut r.bounds.command_period_s, 1.0),
            other => {
                return Err(sc
                    .invalid(
                        &format!("tune.bounds.{other}"),
                        "unknown gait bound; expected beta_init_deg, alpha_max_deg, swing_height, stroke_fraction, spiral_compression, servo_speed_deg_s or command_period",
                    )
                    .into());
            }
        };
        *slot = Bound::new(lo * scale, hi * scale);
    }
    for (name, w) in tune.weights.iter().flatten() {
        let slot = match name.as_str() {
            "mean_crosstrack" => &mut r.weights.mean_crosstrack_per_m,
            "max_crosstrack" => &mut r.weights.max_crosstrack_per_m,
            "yaw_std" => &mut r.weights.yaw_std_per_rad,
            "time_per_metre" => &mut r.weights.time_per_metre_per_s_m,
            other => {
                return Err(sc
                    .invalid(&format!("tune.weights.{other}"), "unknown gait weight; expected mean_crosstrack, max_crosstrack, yaw_std or time_per_metre")
                    .into());
            }
        };
        *slot = *w;
    }
    r.budget.max_evaluations = tune.evaluations.unwrap_or(r.budget.max_evaluations);
    r.budget.starts = tune.starts.unwrap_or(r.budget.starts);
    r.validate().map_err(|e| CliError::from(sc.invalid("tune", e.to_string())))?;
    Ok(r)
}

/// The gait tuner's control: the shared cancel token, and the bar following the gait stage (a
/// mission's formation stage counts again from 1 and is not drawn).
fn on_bar<'a>(bar: &'a indicatif::ProgressBar) -> impl Fn(&Progress) + Sync + 'a {
    move |p: &Progress| {
        if p.phase != Phase::MissionFormation {
            bar.set_position(p.evaluations as u64);
        }
    }
}

pub(crate) fn print_gait(rep: Reporter, r: &GaitTuningResult) {
    match &r.best {
        Some(b) => {
            rep.say(format!("best gait: {}", describe(b)));
            rep.say(format!("  {}", scores(b)));
        }
        None => rep.say("no feasible gait found"),
    }
    rep.say(format!(
        "  paper's best (type 2, 45°, 45 °/s, 0.025 s): objective {:.4}, crosstrack mean {:.4} m; {} evaluations, status {:?}",
        r.paper_best.cost, r.paper_best.metrics.mean_crosstrack_m, r.evaluations, r.status
    ));
    if let Some(mf) = &r.multi_fidelity {
        let rho =
            mf.spearman_rho.map_or("undefined (fewer than 3 feasible in both)".into(), |v| format!("{v:.3}"));
        rep.say(format!(
            "physics re-rank of the {} best: {} feasible in physics, Spearman ρ (kinematic vs physics objective) {rho}",
            mf.candidates.len(),
            mf.physics_feasible
        ));
        match mf.winner.and_then(|w| mf.candidates.get(w)) {
            Some(c) => {
                rep.say(format!(
                    "  physics winner (kinematic rank {}): {}",
                    c.kinematic_rank,
                    describe(&c.physics)
                ));
                rep.say(format!("    kinematic {}", scores(&c.kinematic)));
                rep.say(format!("    physics   {}", scores(&c.physics)));
            }
            None => rep.say("  no re-ranked candidate is feasible in physics"),
        }
    }
}

fn describe(e: &GaitEvaluation) -> String {
    let p = &e.params;
    format!(
        "type {}  β_init {:.1}°  servo {:.1} °/s  period {:.3} s  ({} steps)",
        if p.gait == GaitType::Type1 { 1 } else { 2 },
        p.beta_init_rad.to_degrees(),
        p.servo_speed_rad_s.to_degrees(),
        p.command_period_s,
        p.steps
    )
}

fn scores(e: &GaitEvaluation) -> String {
    format!(
        "objective {:.4}: crosstrack mean {:.4} m max {:.4} m, yaw std {:.2}°, {:.1} s/m",
        e.cost,
        e.metrics.mean_crosstrack_m,
        e.metrics.max_crosstrack_m,
        e.metrics.yaw_std_rad.to_degrees(),
        e.metrics.time_per_metre_s
    )
}

pub(super) fn gait(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    cancel: &CancelToken,
) -> Result<(), CliError> {
    let request = gait_request(sc, &sc.tune)?;
    let bar = rep.progress((request.budget.max_evaluations * request.gaits.len() + 1) as u64, "gait");
    let on_progress = on_bar(&bar);
    let control = RunControl { cancel: Some(cancel), progress: Some(&on_progress), journal: None };
    let start = Instant::now();
    let result = tune_gait(&request, control).map_err(|e| CliError::input("gait tuning", e))?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    gait_outputs(sc, args, rep, &request, &result, elapsed, None)
}

/// Print a gait tuning's result, walk the best gait and write the outputs (in-process or, with
/// `engine`, a remote run's result converted back).
pub(crate) fn gait_outputs(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    request: &GaitTuningRequest,
    result: &GaitTuningResult,
    elapsed: f64,
    engine: Option<&str>,
) -> Result<(), CliError> {
    print_gait(rep, result);
    // The gait the run recommends, walked by the walker that chose it.
    let Some((chosen, reranked)) = result.recommended() else {
        if result.status == RunStatus::Cancelled {
            return Err(CliError::Cancelled);
        }
        return Err(CliError::Infeasible(format!("no feasible gait in {} evaluations", result.evaluations)));
    };
    let fidelity = if reranked { WalkerFidelity::Physics } else { request.fidelity.inner };
    let mut setup =
        crate::scenario::WalkSetup::kinematic(request.walker, chosen.params, Some(request.distance_m));
    setup.fidelity = fidelity;
    setup.physics = request.fidelity.physics;
    let walk = run_walk(&setup)?;
    let params = gait_parameters(&chosen.params);
    let mut tuned_sc = sc.clone();
    tuned_sc.walk = Some(setup);
    let status = result.status;
    let m = meta("tune gait", &tuned_sc, elapsed).on(engine);
    finish(m, &tuned_sc, args, rep, params, result, None, Some(&walk))?;
    if status == RunStatus::Cancelled { Err(CliError::Cancelled) } else { Ok(()) }
}

fn gait_parameters(p: &GaitParams) -> BTreeMap<String, f64> {
    BTreeMap::from([
        ("gait.type".into(), if p.gait == GaitType::Type1 { 1.0 } else { 2.0 }),
        ("gait.beta_init_deg".into(), p.beta_init_rad.to_degrees()),
        ("gait.servo_speed_deg_s".into(), p.servo_speed_rad_s.to_degrees()),
        ("gait.command_period".into(), p.command_period_s),
        ("gait.steps".into(), p.steps as f64),
    ])
}

/// The mission's formation stage: the formation tuner on the walked trajectory.
struct TunerStage<'a> {
    sc: &'a Scenario,
}

impl FormationStage for TunerStage<'_> {
    fn choose(
        &self,
        scenario: &SwarmConfig,
        control: RunControl<'_>,
    ) -> Result<FormationChoice, MissionError> {
        let request = formation_request(self.sc, scenario, &self.sc.tune)
            .map_err(|e| MissionError::Formation(e.to_string()))?;
        let result =
            tune_formation(&request, None, control).map_err(|e| MissionError::Formation(e.to_string()))?;
        match result.best.params {
            TunedParams::Impedance(r) => Ok(FormationChoice {
                params: ImpedanceParams { m: r.m, d: r.d, k: r.k, kv: r.kv },
                source: "formation tuner".into(),
                evaluations: result.evaluations,
            }),
            TunedParams::Apf(_) => Err(MissionError::Formation(
                "a mission flies impedance links; the scenario asks for APF".into(),
            )),
        }
    }
}

/// The scenario's mission request (its `[gait]`, `[tune]` and followers).
pub(crate) fn mission_request(sc: &Scenario) -> Result<MissionRequest, CliError> {
    let config = sc.require_swarm()?;
    if sc.file.leader.as_ref().map(|l| l.generator.as_str()) != Some("walk") {
        return Err(sc
            .invalid("leader.generator", "a mission needs generator = \"walk\" (the leader walks the [gait])")
            .into());
    }
    let topology = match &config.controller {
        Controller::Impedance { topology, .. } => topology.clone(),
        Controller::Apf(_) => {
            return Err(sc.invalid("controller.kind", "a mission flies impedance links").into());
        }
    };
    let request = MissionRequest {
        gait: gait_request(sc, &sc.tune)?,
        offsets: config.offsets.clone(),
        altitude_offset_m: sc.file.leader.as_ref().and_then(|l| l.altitude).unwrap_or(0.0),
        topology,
        drone: config.drone,
        dt: config.dt,
        seed: sc.seed,
    };
    Ok(request)
}

pub(super) fn mission(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    cancel: &CancelToken,
) -> Result<(), CliError> {
    let request = mission_request(sc)?;
    let bar =
        rep.progress((request.gait.budget.max_evaluations * request.gait.gaits.len() + 1) as u64, "mission");
    let on_progress = on_bar(&bar);
    let control = RunControl { cancel: Some(cancel), progress: Some(&on_progress), journal: None };
    let start = Instant::now();
    let result: MissionResult = tune_mission(&request, &TunerStage { sc }, control).map_err(|e| match e {
        MissionError::NoFeasibleGait { .. } => CliError::Infeasible(e.to_string()),
        other => CliError::input("mission tuning", other),
    })?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    mission_outputs(sc, args, rep, &request, &result, elapsed, None)
}

/// Print a mission's result, rerun the tuned walk and swarm and write the outputs (in-process
/// or, with `engine`, a remote run's result converted back).
pub(crate) fn mission_outputs(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    request: &MissionRequest,
    result: &MissionResult,
    elapsed: f64,
    engine: Option<&str>,
) -> Result<(), CliError> {
    print_gait(rep, &result.gait);
    let f = &result.formation.params;
    rep.say(format!(
        "formation ({}): M {:.3} D {:.3} K {:.3} K_v {:.3}",
        result.formation.source, f.m, f.d, f.k, f.kv
    ));
    let fig = &result.tuned.figures;
    rep.say(format!(
        "  walking swarm: leader RMSE {:.3} m, followers {:.3} m, overall {:.3} m (max {:.3} m); paper's gait overall {:.3} m",
        fig.leader.rmse_m, fig.followers_overall.rmse_m, fig.overall.rmse_m, fig.overall.max_m, result.paper_gait.figures.overall.rmse_m
    ));
    let setup = crate::scenario::WalkSetup::kinematic(
        request.gait.walker,
        result.tuned.gait,
        Some(request.gait.distance_m),
    );
    let walk = run_walk(&setup)?;
    let mut tuned_sc = sc.clone();
    tuned_sc.swarm = Some(result.tuned.scenario.clone());
    tuned_sc.walk = Some(setup);
    let run = crate::cli::simulate::run_swarm(&tuned_sc)?;
    let mut params = gait_parameters(&result.tuned.gait);
    for (k, v) in [("m", f.m), ("d", f.d), ("k", f.k), ("kv", f.kv)] {
        params.insert(format!("impedance.{k}"), v);
    }
    let cancelled = result.gait.status == RunStatus::Cancelled;
    finish(
        meta("tune mission", &tuned_sc, elapsed).on(engine),
        &tuned_sc,
        args,
        rep,
        params,
        result,
        Some(&run),
        Some(&walk),
    )?;
    if cancelled { Err(CliError::Cancelled) } else { Ok(()) }
}
