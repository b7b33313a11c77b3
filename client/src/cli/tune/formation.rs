//! `tune formation` in process: the optimizer's formation request from the scenario's `[tune]`,
//! the tuning with a progress bar (recorded as a study when asked), and its report.

use std::collections::BTreeMap;
use std::time::Instant;

use swarmgear_model::command_filter::CommandFilter;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, SwarmConfig};
use swarmgear_optimizer::formation::{
    Bounds, Budget, ControllerFamily, FilterFactory, FormationRequest, FormationResult, Interval,
    TunedParams, Weights, tune_formation,
};
use swarmgear_optimizer::placement::SafetyFilter;
use swarmgear_optimizer::run_control::{CancelToken, Progress, RunControl, RunStatus};

use swarmgear_store::{NewStudy, Outcome, StudyError, StudyKind};

use crate::cli::run_output::finish;
use crate::cli::studies::Recorder;
use crate::cli::{CliError, Reporter, RunArgs, meta};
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

pub(crate) fn formation_request(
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
        fidelity: config.fidelity.clone(),
        ensemble: sc.ensemble.as_ref().map(|e| e.ensemble.clone()),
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
pub(crate) fn best_controller(result: &FormationResult, config: &SwarmConfig) -> Controller {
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
pub(super) fn begin_formation_study(
    sc: &Scenario,
    store: Option<&str>,
) -> Result<Option<Recorder>, CliError> {
    use prost::Message as _;
    let call = crate::cli::remote::formation::formation_call(sc)?;
    let budget = (call.request.budget.max_evaluations + call.request.budget.reference_evaluations) as u64;
    // A scenario the wire cannot carry is still tuned and recorded, without a re-runnable request.
    let request = match crate::cli::remote::formation::formation_wire(&call) {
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

pub(super) fn formation(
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
            Err(e) if e.exit_code() == crate::cli::exit::BAD_INPUT => (3, e.to_string()),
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
    let run = crate::cli::simulate::run_swarm(&tuned_sc)?;
    if let Some(r) = recorder.take() {
        *name = r.finish(&formation_outcome(sc, &request, &result, &run, elapsed));
    }

    let params = report_formation(rep, &request, &result, elapsed);
    let status = result.status;
    finish(meta("tune formation", sc, elapsed), sc, args, rep, params, &result, Some(&run), None)?;
    if status == RunStatus::Cancelled { Err(CliError::Cancelled) } else { Ok(()) }
}

/// Print a formation result's summary and return its parameters as the result's
/// `parameters` map (shared by the in-process and the remote `tune formation`).
pub(crate) fn report_formation(
    rep: Reporter,
    request: &FormationRequest,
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
    if !result.best.fleets.is_empty() {
        let f = &result.best.fleets;
        let (lo, hi) =
            f.iter().fold((f64::INFINITY, 0.0f64), |(l, h), s| (l.min(s.objective), h.max(s.objective)));
        rep.say(format!(
            "  over {} sampled fleets: objective {:.4} … {:.4}, anchor RMS {:.3} … {:.3} m",
            f.len(),
            lo,
            hi,
            f.iter().map(|s| s.rms_m).fold(f64::INFINITY, f64::min),
            f.iter().map(|s| s.rms_m).fold(0.0, f64::max)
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
    for b in &result.active_bounds {
        rep.say(format!("  on the {:?} bound of {:?} ({}):", b.side, b.variable, b.bound));
        let missing = b.missing_effects(request);
        if missing.is_empty() {
            rep.say("    every modelled effect is on: the bound itself limits the optimum");
        }
        for m in missing {
            rep.say(format!("    missing: {m}"));
        }
    }
    params
}
