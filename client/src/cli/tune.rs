//! `swarmgear tune formation|gait|mission`: build the optimizer's request from the scenario (its
//! `[tune]` bounds, weights and budget), run it with a progress bar and Ctrl-C cancellation, then
//! simulate the best parameters to write the result, the schedules and the plots.

use std::collections::BTreeMap;
use std::time::Instant;

use serde::Serialize;
use swarmgear_model::command_filter::CommandFilter;
use swarmgear_model::gait::{GaitParams, GaitType};
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, SwarmConfig};
use swarmgear_optimizer::formation::{
    Bounds, Budget, ControllerFamily, FilterFactory, FormationRequest, FormationResult, Interval,
    TunedParams, Weights, tune_formation,
};
use swarmgear_optimizer::gait_tuning::{
    Bound, GaitTuningRequest, GaitTuningResult, GaitTuningStatus, TuningControl, TuningProgress, tune_gait,
};
use swarmgear_optimizer::mission::{
    FormationChoice, FormationStage, MissionError, MissionRequest, MissionResult, tune_mission,
};
use swarmgear_optimizer::placement::SafetyFilter;
use swarmgear_optimizer::run_control::{CancelToken, Progress, RunControl, RunStatus};

use swarmgear_store::{NewStudy, Outcome, StudyError, StudyKind};

use super::simulate::run_walk;
use super::studies::Recorder;
use super::{CliError, Reporter, RunArgs, load, meta};
use crate::output::{self, RunResult};
use crate::scenario::{Scenario, TuneSpec};

/// A filter that could not be built: fails every step with the reason (never runs unfiltered).
struct BrokenFilter(String);

impl CommandFilter for BrokenFilter {
    fn filter(
        &mut self,
        ctx: &swarmgear_model::command_filter::FilterContext<'_>,
        _setpoints: &mut [swarmgear_model::Vec3],
    ) -> Result<(), swarmgear_model::command_filter::FilterError> {
        Err(swarmgear_model::command_filter::FilterError::Solver { t: ctx.t, reason: self.0.clone() })
    }
}

/// What to tune.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Target {
    /// The formation controller (impedance ω_n, K_v at ζ = 1; or APF gains).
    Formation,
    /// The walking leader's gait.
    Gait,
    /// Gait, then formation on the walked trajectory.
    Mission,
}

/// Whether and where an in-process formation tuning is recorded as a study.
#[derive(Debug, Clone, Default)]
pub(super) struct Record {
    /// `--store URL`; `None` for the default store.
    pub store: Option<String>,
    /// False with `--no-record`.
    pub enabled: bool,
}

pub(super) fn run(target: Target, args: &RunArgs, rep: Reporter, record: &Record) -> Result<(), CliError> {
    let sc = load(args)?;
    let cancel = CancelToken::new();
    watch_ctrl_c(cancel.clone());
    match target {
        Target::Formation => {
            let recorder =
                if record.enabled { begin_formation_study(&sc, record.store.as_deref())? } else { None };
            formation(&sc, args, rep, &cancel, recorder)
        }
        Target::Gait => gait(&sc, args, rep, &cancel),
        Target::Mission => mission(&sc, args, rep, &cancel),
    }
}

/// Set the token on Ctrl-C (a detached thread with a one-thread tokio runtime for the signal).
fn watch_ctrl_c(token: CancelToken) {
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
        if rt.block_on(tokio::signal::ctrl_c()).is_ok() {
            token.cancel();
        }
    });
}

pub(super) fn formation_request(
    sc: &Scenario,
    config: &SwarmConfig,
    tune: &TuneSpec,
) -> Result<FormationRequest, CliError> {
    let controller = match &config.controller {
        Controller::Impedance { params, topology } => {
            ControllerFamily::Impedance { topology: topology.clone(), mass: params.m }
        }
        Controller::Apf(a) => ControllerFamily::Apf { k_rep: a.k_rep, d0: a.d0 },
    };
    let mut bounds = Bounds::default();
    for (name, [lo, hi]) in tune.bounds.iter().flatten() {
        let slot = match name.as_str() {
            "omega_n" => &mut bounds.omega_n,
            "kv" => &mut bounds.kv,
            "k_att" => &mut bounds.k_att,
            "apf_v_max" => &mut bounds.apf_v_max,
            other => {
                return Err(sc
                    .invalid(
                        &format!("tune.bounds.{other}"),
                        "unknown formation bound; expected omega_n, kv, k_att or apf_v_max",
                    )
                    .into());
            }
        };
        *slot = Interval::new(*lo, *hi);
    }
    let mut weights = Weights::default();
    for (name, w) in tune.weights.iter().flatten() {
        let slot = match name.as_str() {
            "rms" => &mut weights.rms,
            "max" => &mut weights.max,
            "accel" => &mut weights.accel,
            "speed" => &mut weights.speed,
            "separation" => &mut weights.separation,
            "overshoot" => &mut weights.overshoot,
            other => {
                return Err(sc
                    .invalid(
                        &format!("tune.weights.{other}"),
                        "unknown formation weight; expected rms, max, accel, speed, separation or overshoot",
                    )
                    .into());
            }
        };
        *slot = *w;
    }
    let d = Budget::default();
    let budget = Budget {
        max_evaluations: tune.evaluations.unwrap_or(d.max_evaluations),
        starts: tune.starts.unwrap_or(d.starts),
        reference_evaluations: tune.reference_evaluations.unwrap_or(d.reference_evaluations),
    };
    let request = FormationRequest {
        leader: config.leader.clone(),
        offsets: config.offsets.clone(),
        frame: config.frame,
        controller,
        drone: config.drone,
        dt: config.dt,
        bounds,
        weights,
        budget,
        seed: sc.seed,
        ..FormationRequest::default()
    };
    request.validate().map_err(|e| CliError::from(sc.invalid("tune", e.to_string())))?;
    Ok(request)
}

/// The formation result's best parameters as the simulator's controller.
pub(super) fn best_controller(result: &FormationResult, config: &SwarmConfig) -> Controller {
    match (&result.best.params, &config.controller) {
        (TunedParams::Impedance(r), Controller::Impedance { topology, .. }) => Controller::Impedance {
            params: ImpedanceParams { m: r.m, d: r.d, k: r.k, kv: r.kv },
            topology: topology.clone(),
        },
        (TunedParams::Apf(a), _) => Controller::Apf(*a),
        (_, c) => c.clone(),
    }
}

/// Records the scenario's formation tuning as a running study (its request as the wire's
/// `CreateStudyRequest`, what `--server` would send); `None` when the store failed (warned).
fn begin_formation_study(sc: &Scenario, store: Option<&str>) -> Result<Option<Recorder>, CliError> {
    use prost::Message as _;
    let call = super::remote::formation::formation_call(sc)?;
    let budget = (call.request.budget.max_evaluations + call.request.budget.reference_evaluations) as u64;
    // A scenario the wire cannot carry is still tuned and recorded, without a re-runnable request.
    let request = match super::remote::formation::formation_wire(&call) {
        Ok(wire) => {
            let spec = swarmgear_proto::v1::create_study_request::Spec::Formation(wire);
            swarmgear_proto::v1::CreateStudyRequest { spec: Some(spec), ..Default::default() }.encode_to_vec()
        }
        Err(_) => Vec::new(),
    };
    let study = NewStudy {
        id: uuid::Uuid::now_v7().simple().to_string(),
        request_id: String::new(),
        display_name: sc.name.clone(),
        kind: StudyKind::Formation,
        labels: BTreeMap::new(),
        seed: sc.seed,
        request,
    };
    Ok(Recorder::begin(store, study, "formation", budget))
}

/// The study outcome of a finished formation tuning: the wire's `TuneFormationResponse` packed
/// as an `Any` (the server's record of the same call), its schedule left out when it fails
/// verification (the in-process tuning still succeeded).
fn formation_outcome(
    sc: &Scenario,
    request: &FormationRequest,
    result: &FormationResult,
    run: &swarmgear_model::swarm::SwarmRun,
    elapsed: f64,
) -> Outcome {
    use prost::Message as _;
    if result.status == RunStatus::Cancelled {
        return Outcome::Cancelled("cancelled (Ctrl-C)".into());
    }
    let ids: Vec<u8> = (0..run.setpoints.len()).map(|i| u8::try_from(i + 2).unwrap_or(u8::MAX)).collect();
    let meta = swarmgear_optimizer::schedule::ScheduleMeta { seed: sc.seed, ..Default::default() };
    let schedule =
        swarmgear_optimizer::schedule::build::drone_schedule_from_run(run, &ids, meta, &sc.drone_limits).ok();
    let empty = swarmgear_optimizer::schedule::DroneSchedule {
        period_s: request.dt,
        tracks: Vec::new(),
        meta: swarmgear_optimizer::schedule::ScheduleMeta::default(),
    };
    let mut response = swarmgear_proto::convert::formation_response(
        request,
        result,
        schedule.as_ref().unwrap_or(&empty),
        None,
        std::time::Duration::from_secs_f64(elapsed),
    );
    if schedule.is_none() {
        response.schedule = None;
    }
    let any = prost_types::Any {
        type_url: "type.googleapis.com/swarmgear.v1.TuneFormationResponse".into(),
        value: response.encode_to_vec(),
    };
    Outcome::Succeeded(any.encode_to_vec())
}

fn formation(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    cancel: &CancelToken,
    recorder: Option<Recorder>,
) -> Result<(), CliError> {
    let mut recorder = recorder;
    let mut name = None;
    let done = formation_recorded(sc, args, rep, cancel, &mut recorder, &mut name);
    if let Some(r) = recorder {
        // The tuning failed before it had an outcome: the study failed with the error (as a
        // google.rpc.Code: INVALID_ARGUMENT for bad input, INTERNAL otherwise).
        let (code, message) = match &done {
            Err(e) if e.exit_code() == super::exit::BAD_INPUT => (3, e.to_string()),
            Err(e) => (13, e.to_string()),
            Ok(()) => (13, "the run ended without an outcome".to_owned()),
        };
        name = r.finish(&Outcome::Failed(StudyError { code, message }));
    }
    if let Some(name) = name.filter(|_| !rep.quiet) {
        eprintln!("study: {name}");
    }
    done
}

/// [`formation`], taking the recorder out of `recorder` once the tuning's outcome is recorded.
fn formation_recorded(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    cancel: &CancelToken,
    recorder: &mut Option<Recorder>,
    name: &mut Option<String>,
) -> Result<(), CliError> {
    let config = sc.require_swarm()?;
    let request = formation_request(sc, config, &sc.tune)?;
    let total = (request.budget.max_evaluations + request.budget.reference_evaluations) as u64;
    let bar = rep.progress(total, "formation");
    let sink = |p: &Progress| {
        bar.set_position(p.evaluations as u64);
    };
    let safety = sc.safety.clone();
    let factory = safety.map(|s| {
        Box::new(move || -> Box<dyn CommandFilter> {
            // The settings were validated when the scenario loaded; should building still fail,
            // every evaluation fails with the reason instead of running unfiltered.
            match SafetyFilter::new(s.clone()) {
                Ok(f) => Box::new(f),
                Err(e) => Box::new(BrokenFilter(e.to_string())),
            }
        }) as Box<FilterFactory>
    });
    let start = Instant::now();
    let journal = recorder.as_ref().map(|r| r.journal() as &dyn swarmgear_optimizer::run_control::Journal);
    let result = tune_formation(
        &request,
        factory.as_deref(),
        RunControl { cancel: Some(cancel), progress: Some(&sink), journal },
    )
    .map_err(|e| CliError::input("formation tuning", e))?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    let tuned = SwarmConfig { controller: best_controller(&result, config), ..config.clone() };
    let mut tuned_sc = sc.clone();
    tuned_sc.swarm = Some(tuned);
    let run = super::simulate::run_swarm(&tuned_sc)?;
    if let Some(r) = recorder.take() {
        *name = r.finish(&formation_outcome(sc, &request, &result, &run, elapsed));
    }

    let params = report_formation(rep, &result, elapsed);
    let status = result.status;
    finish(sc, args, rep, "tune formation", elapsed, params, &result, Some(&run), None)?;
    if status == RunStatus::Cancelled { Err(CliError::Cancelled) } else { Ok(()) }
}

/// Print a formation result's summary and return its parameters as the result's
/// `parameters` map (shared by the in-process and the remote `tune formation`).
pub(super) fn report_formation(
    rep: Reporter,
    result: &FormationResult,
    elapsed: f64,
) -> BTreeMap<String, f64> {
    let mut params = BTreeMap::new();
    match &result.best.params {
        TunedParams::Impedance(r) => {
            for (k, v) in
                [("m", r.m), ("d", r.d), ("k", r.k), ("kv", r.kv), ("omega_n", r.omega_n), ("zeta", r.zeta)]
            {
                params.insert(format!("impedance.{k}"), v);
            }
            rep.say(format!(
                "best impedance: M {:.3}  D {:.3}  K {:.3}  K_v {:.3}  (ω_n {:.3} rad/s, ζ {:.4})",
                r.m, r.d, r.k, r.kv, r.omega_n, r.zeta
            ));
        }
        TunedParams::Apf(a) => {
            params.insert("apf.k_att".into(), a.k_att);
            params.insert("apf.v_max".into(), a.v_max);
            rep.say(format!("best APF: k_att {:.3} 1/s  v_max {:.3} m/s", a.k_att, a.v_max));
        }
    }
    let m = &result.best.metrics;
    rep.say(format!(
        "  objective {:.4}: anchor RMS {:.3} m, max {:.3} m, max setpoint accel {:.2} m/s², min separation {:.3} m",
        result.best.terms.total, m.overall_rms, m.anchor.max_norm, m.max_setpoint_accel, m.min_separation
    ));
    if let Some(r) = &result.reference {
        rep.say(format!(
            "  paper's M, D, K (best K_v): objective {:.4}, anchor RMS {:.3} m",
            r.best.terms.total, r.best.metrics.overall_rms
        ));
    }
    rep.say(format!(
        "  {} evaluations ({} failed) in {:.2} s, status {:?}, {} active bound(s)",
        result.evaluations,
        result.failed_evaluations,
        elapsed,
        result.status,
        result.active_bounds.len()
    ));
    params
}

pub(super) fn gait_request(sc: &Scenario, tune: &TuneSpec) -> Result<GaitTuningRequest, CliError> {
    let mut r = GaitTuningRequest { seed: sc.seed, ..GaitTuningRequest::default() };
    if let Some(w) = &sc.walk {
        r.walker = w.walker;
        match w.gait.gait {
            GaitType::Type1 => r.base_type1 = GaitParams { steps: r.base_type1.steps, ..w.gait },
            GaitType::Type2 => r.base_type2 = GaitParams { steps: r.base_type2.steps, ..w.gait },
        }
        r.distance_m = w.distance_m.unwrap_or(r.distance_m);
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

/// The gait tuner's control: the shared cancel token and the progress bar.
struct GaitControl<'a> {
    cancel: &'a CancelToken,
    bar: &'a indicatif::ProgressBar,
}

impl TuningControl for GaitControl<'_> {
    fn is_cancelled(&self) -> bool {
        self.cancel.is_cancelled()
    }

    fn on_progress(&self, p: &TuningProgress) {
        self.bar.set_position(p.evaluations as u64);
    }
}

pub(super) fn print_gait(rep: Reporter, r: &GaitTuningResult) {
    match &r.best {
        Some(b) => {
            let p = &b.params;
            rep.say(format!(
                "best gait: type {}  β_init {:.1}°  servo {:.1} °/s  period {:.3} s  ({} steps)",
                if p.gait == GaitType::Type1 { 1 } else { 2 },
                p.beta_init_rad.to_degrees(),
                p.servo_speed_rad_s.to_degrees(),
                p.command_period_s,
                p.steps
            ));
            rep.say(format!(
                "  objective {:.4}: crosstrack mean {:.4} m max {:.4} m, yaw std {:.2}°, {:.1} s/m",
                b.cost,
                b.metrics.mean_crosstrack_m,
                b.metrics.max_crosstrack_m,
                b.metrics.yaw_std_rad.to_degrees(),
                b.metrics.time_per_metre_s
            ));
        }
        None => rep.say("no feasible gait found"),
    }
    rep.say(format!(
        "  paper's best (type 2, 45°, 45 °/s, 0.025 s): objective {:.4}, crosstrack mean {:.4} m; {} evaluations, status {:?}",
        r.paper_best.cost, r.paper_best.metrics.mean_crosstrack_m, r.evaluations, r.status
    ));
}

fn gait(sc: &Scenario, args: &RunArgs, rep: Reporter, cancel: &CancelToken) -> Result<(), CliError> {
    let request = gait_request(sc, &sc.tune)?;
    let bar = rep.progress((request.budget.max_evaluations * request.gaits.len() + 1) as u64, "gait");
    let control = GaitControl { cancel, bar: &bar };
    let start = Instant::now();
    let result = tune_gait(&request, &control).map_err(|e| CliError::input("gait tuning", e))?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    gait_outputs(sc, args, rep, &request, &result, elapsed, None)
}

/// Print a gait tuning's result, walk the best gait and write the outputs (in-process or, with
/// `engine`, a remote run's result converted back).
pub(super) fn gait_outputs(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    request: &GaitTuningRequest,
    result: &GaitTuningResult,
    elapsed: f64,
    engine: Option<&str>,
) -> Result<(), CliError> {
    print_gait(rep, result);
    let Some(best) = &result.best else {
        if result.status == GaitTuningStatus::Cancelled {
            return Err(CliError::Cancelled);
        }
        return Err(CliError::Infeasible(format!("no feasible gait in {} evaluations", result.evaluations)));
    };
    let setup = crate::scenario::WalkSetup::kinematic(request.walker, best.params, Some(request.distance_m));
    let walk = run_walk(&setup)?;
    let params = gait_parameters(&best.params);
    let mut tuned_sc = sc.clone();
    tuned_sc.walk = Some(setup);
    let status = result.status;
    finish_on(engine, &tuned_sc, args, rep, "tune gait", elapsed, params, result, None, Some(&walk))?;
    if status == GaitTuningStatus::Cancelled { Err(CliError::Cancelled) } else { Ok(()) }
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
    cancel: &'a CancelToken,
}

impl FormationStage for TunerStage<'_> {
    fn choose(
        &self,
        scenario: &SwarmConfig,
        _control: &dyn TuningControl,
    ) -> Result<FormationChoice, MissionError> {
        let request = formation_request(self.sc, scenario, &self.sc.tune)
            .map_err(|e| MissionError::Formation(e.to_string()))?;
        let result =
            tune_formation(&request, None, RunControl { cancel: Some(self.cancel), ..RunControl::default() })
                .map_err(|e| MissionError::Formation(e.to_string()))?;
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
pub(super) fn mission_request(sc: &Scenario) -> Result<MissionRequest, CliError> {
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

fn mission(sc: &Scenario, args: &RunArgs, rep: Reporter, cancel: &CancelToken) -> Result<(), CliError> {
    let request = mission_request(sc)?;
    let bar =
        rep.progress((request.gait.budget.max_evaluations * request.gait.gaits.len() + 1) as u64, "mission");
    let control = GaitControl { cancel, bar: &bar };
    let start = Instant::now();
    let result: MissionResult =
        tune_mission(&request, &TunerStage { sc, cancel }, &control).map_err(|e| match e {
            MissionError::NoFeasibleGait { .. } => CliError::Infeasible(e.to_string()),
            other => CliError::input("mission tuning", other),
        })?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    mission_outputs(sc, args, rep, &request, &result, elapsed, None)
}

/// Print a mission's result, rerun the tuned walk and swarm and write the outputs (in-process
/// or, with `engine`, a remote run's result converted back).
pub(super) fn mission_outputs(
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
    let run = super::simulate::run_swarm(&tuned_sc)?;
    let mut params = gait_parameters(&result.tuned.gait);
    for (k, v) in [("m", f.m), ("d", f.d), ("k", f.k), ("kv", f.kv)] {
        params.insert(format!("impedance.{k}"), v);
    }
    let cancelled = result.gait.status == GaitTuningStatus::Cancelled;
    finish_on(
        engine,
        &tuned_sc,
        args,
        rep,
        "tune mission",
        elapsed,
        params,
        result,
        Some(&run),
        Some(&walk),
    )?;
    if cancelled { Err(CliError::Cancelled) } else { Ok(()) }
}

/// Write the result, schedules and plots of a run (tuning or simulation), and the JSON to stdout.
#[allow(clippy::too_many_arguments)]
pub(super) fn finish<T: Serialize>(
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    command: &str,
    elapsed: f64,
    parameters: BTreeMap<String, f64>,
    result: &T,
    run: Option<&swarmgear_model::swarm::SwarmRun>,
    walk: Option<&swarmgear_model::walker::WalkResult>,
) -> Result<(), CliError> {
    finish_on(None, sc, args, rep, command, elapsed, parameters, result, run, walk)
}

/// [`finish`], with the engine recorded in the metadata when the run was remote.
#[allow(clippy::too_many_arguments)]
pub(super) fn finish_on<T: Serialize>(
    engine: Option<&str>,
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    command: &str,
    elapsed: f64,
    parameters: BTreeMap<String, f64>,
    result: &T,
    run: Option<&swarmgear_model::swarm::SwarmRun>,
    walk: Option<&swarmgear_model::walker::WalkResult>,
) -> Result<(), CliError> {
    let mut m = meta(command, sc, elapsed);
    if let Some(e) = engine {
        m.engine = e.to_owned();
    }
    finish_meta(m, sc, args, rep, parameters, result, run, walk)
}

/// [`finish`] with the run metadata given (the remote mode names its engine).
#[allow(clippy::too_many_arguments)]
pub(super) fn finish_meta<T: Serialize>(
    meta: crate::output::RunMeta,
    sc: &Scenario,
    args: &RunArgs,
    rep: Reporter,
    parameters: BTreeMap<String, f64>,
    result: &T,
    run: Option<&swarmgear_model::swarm::SwarmRun>,
    walk: Option<&swarmgear_model::walker::WalkResult>,
) -> Result<(), CliError> {
    let mut files = Vec::new();
    if let Some(dir) = &args.out {
        output::ensure_dir(dir)?;
        files.extend(super::simulate::write_schedules(dir, sc, &parameters, run, walk)?);
    }
    if let Some(plot) = &args.plot {
        files.extend(super::simulate::draw(plot, sc, run, walk)?);
    }
    let full = RunResult { meta, parameters, result, files };
    if let Some(dir) = &args.out {
        output::write_json(&dir.join("result.json"), &full)?;
        rep.say(format!("wrote {}", dir.join("result.json").display()));
    }
    rep.emit(&serde_json::to_value(&full).map_err(|e| CliError::Model {
        context: "result".into(),
        message: e.to_string(),
        bad_input: false,
    })?)
}
