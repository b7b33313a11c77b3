//! `swarmgear simulate`: run the scenario's swarm (with the QP safety filter when `[safety]` asks
//! for it) and/or its walk, print the metrics, write the result, the schedules and the plots.

use std::collections::BTreeMap;
use std::time::Instant;

use serde::Serialize;
use swarmgear_model::command_filter::{CommandFilter, FilterError, PassThrough};
use swarmgear_model::gait::GaitType;
use swarmgear_model::swarm::{Controller, SwarmError, SwarmMetrics, SwarmRun, simulate};
use swarmgear_model::walker::{WalkMetrics, WalkResult};
use swarmgear_optimizer::placement::SafetyFilter;

use super::run_output::finish;
use super::{CliError, Reporter, RunArgs, load, meta};
use crate::scenario::{Scenario, WalkSetup};

/// The `result` part of `simulate`'s JSON.
#[derive(Debug, Clone, Serialize)]
pub struct SimulateResult {
    /// Swarm metrics, if the scenario has a swarm.
    pub swarm: Option<SwarmMetrics>,
    /// Walk metrics, if it has a gait.
    pub walk: Option<WalkMetrics>,
    /// Whether the QP safety filter ran in the loop.
    pub safety_filter: bool,
}

pub(super) fn run(args: &RunArgs, rep: Reporter) -> Result<(), CliError> {
    let sc = load(args)?;
    let start = Instant::now();
    let walk = sc.walk.as_ref().map(run_walk).transpose()?;
    let swarm = sc.swarm.as_ref().map(|_| run_swarm(&sc)).transpose()?;
    if walk.is_none() && swarm.is_none() {
        return Err(sc
            .invalid("leader", "nothing to simulate: give [leader] + [formation] and/or [gait]")
            .into());
    }
    let elapsed = start.elapsed().as_secs_f64();
    let parameters = parameters(&sc);
    let result = SimulateResult {
        swarm: swarm.as_ref().map(|r| r.metrics.clone()),
        walk: walk.as_ref().map(|w| w.metrics),
        safety_filter: sc.safety.is_some(),
    };
    summary(&sc, &result, rep, elapsed);
    finish(meta("simulate", &sc, elapsed), &sc, args, rep, parameters, &result, swarm.as_ref(), walk.as_ref())
}

/// Run the scenario's swarm with its filter; filter infeasibility is exit 3.
pub(crate) fn run_swarm(sc: &Scenario) -> Result<SwarmRun, CliError> {
    let config = sc.require_swarm()?;
    let mut pass = PassThrough;
    let mut qp;
    let filter: &mut dyn CommandFilter = match &sc.safety {
        Some(settings) => {
            qp = SafetyFilter::new(settings.clone()).map_err(|e| CliError::input("safety filter", e))?;
            &mut qp
        }
        None => &mut pass,
    };
    simulate(config, filter).map_err(swarm_error)
}

pub(crate) fn swarm_error(e: SwarmError) -> CliError {
    match e {
        SwarmError::Filter(FilterError::Infeasible { .. }) => CliError::Infeasible(e.to_string()),
        SwarmError::Filter(_) => {
            CliError::Model { context: "safety filter".into(), message: e.to_string(), bad_input: false }
        }
        other => CliError::input("swarm simulation", other),
    }
}

pub(crate) fn run_walk(w: &WalkSetup) -> Result<WalkResult, CliError> {
    w.simulate().map_err(|e| CliError::input("walk simulation", e))
}

pub(super) fn parameters(sc: &Scenario) -> BTreeMap<String, f64> {
    let mut p = BTreeMap::new();
    if let Some(s) = &sc.swarm {
        match &s.controller {
            Controller::Impedance { params, .. } => {
                p.insert("impedance.m".into(), params.m);
                p.insert("impedance.d".into(), params.d);
                p.insert("impedance.k".into(), params.k);
                p.insert("impedance.kv".into(), params.kv);
            }
            Controller::Apf(a) => {
                p.insert("apf.k_att".into(), a.k_att);
                p.insert("apf.k_rep".into(), a.k_rep);
                p.insert("apf.d0".into(), a.d0);
                p.insert("apf.v_max".into(), a.v_max);
            }
        }
        p.insert("drone.omega".into(), s.drone.omega);
        p.insert("drone.zeta".into(), s.drone.zeta);
        p.insert("drone.latency".into(), s.drone.latency);
        p.insert("dt".into(), s.dt);
    }
    if let Some(w) = &sc.walk {
        let g = &w.gait;
        p.insert("gait.type".into(), if g.gait == GaitType::Type1 { 1.0 } else { 2.0 });
        p.insert("gait.beta_init_deg".into(), g.beta_init_rad.to_degrees());
        p.insert("gait.servo_speed_deg_s".into(), g.servo_speed_rad_s.to_degrees());
        p.insert("gait.command_period".into(), g.command_period_s);
        p.insert("gait.steps".into(), g.steps as f64);
    }
    p
}

pub(super) fn summary(sc: &Scenario, r: &SimulateResult, rep: Reporter, elapsed: f64) {
    rep.say(format!("scenario {} (seed {}), simulated in {:.2} s", sc.name, sc.seed, elapsed));
    if let Some(s) = &r.swarm {
        let filt = if r.safety_filter { ", QP safety filter in the loop" } else { "" };
        rep.say(format!("swarm: {} followers, {} steps{filt}", s.per_drone.len(), s.steps));
        rep.say(format!(
            "  path error  mean x {:.3} m  y {:.3} m   max x {:.3} m  y {:.3} m",
            s.path.mean_abs.x, s.path.mean_abs.y, s.path.max_abs.x, s.path.max_abs.y
        ));
        rep.say(format!("  anchor RMS {:.3} m, max {:.3} m", s.overall_rms, s.anchor.max_norm));
        rep.say(format!(
            "  speed max {:.2} m/s mean {:.2} m/s (leader {:.2} / {:.2})",
            s.max_speed, s.mean_speed, s.leader_max_speed, s.leader_mean_speed
        ));
        if let Some(d) = s.response_delay {
            rep.say(format!("  response delay {d:.2} s"));
        }
        if s.min_separation.is_finite() {
            rep.say(format!("  min separation {:.3} m", s.min_separation));
        }
    }
    if let Some(w) = &r.walk {
        rep.say(format!("walk: {:.3} m in {:.1} s, {} samples", w.distance_m, w.duration_s, w.samples));
        rep.say(format!(
            "  crosstrack mean {:.3} m max {:.3} m; yaw std {:.2}°; step {:.3} m; end deviation {:.3} m",
            w.mean_crosstrack_m,
            w.max_crosstrack_m,
            w.yaw_std_rad.to_degrees(),
            w.mean_step_length_m,
            w.end_deviation_m
        ));
        rep.say(format!(
            "  max torque {:.0}% of stall (within margin: {})",
            100.0 * w.max_torque_ratio,
            w.torque_within_margin
        ));
    }
}
