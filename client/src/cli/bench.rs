//! `swarmgear bench`: headline speed figures on this machine as one JSON object (or a short table):
//! swarm simulation steps per second (paper-square and a 100-follower ring), QP safety-filter time
//! per step, walker run time (kinematic and rigid-body), formation tuning time on paper-square, and the cascaded follower
//! model's leave-one-flight-out calibration time, and the placement curves: the safety filter's
//! µs per step at 3, 12, 100 and 1000 followers (a grid flying a 4 m line, a grid of neighbour
//! swaps; as a ratio to the all-in-one QP measured in the same run where that is affordable) and
//! slot placement at 10, 100 and 1000 followers; the swarm simulator's time per follower-step at
//! 10 to 10 000 followers (`bench/swarm_curve.rs`). Each figure is the median of `--repeat` runs
//! (the tuning and calibration figures are one run each, the curves the best of `--repeat`);
//! `--plot FILE` draws the curves (`bench/plot.rs`).

mod batch_curve;
mod multistart_curve;
mod plot;
mod swarm_curve;

use std::time::Instant;

use serde::Serialize;
use swarmgear_model::Vec3;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::gait::GaitParams;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{Controller, Simulator, SwarmConfig};
use swarmgear_model::topology::Topology;
use swarmgear_model::walker::{WalkerConfig, simulate_walk_metrics};
use swarmgear_optimizer::formation::{FormationRequest, tune_formation};
use swarmgear_optimizer::placement::scenarios::{FilterScenario, slot_grid};
use swarmgear_optimizer::placement::{
    FilterStrategy, SafetyFilter, SafetyFilterSettings, SlotStrategy, place_slots_with,
};
use swarmgear_optimizer::run_control::RunControl;

use super::simulate::swarm_error;
use super::{BenchArgs, CliError, Reporter};

/// The figures `bench --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Swarm steps per second, paper-square (3 followers, star, metrics only).
    pub paper_square_steps_per_s: f64,
    /// Follower-steps per second on a 100-follower ring (steps × followers / s).
    pub ring100_follower_steps_per_s: f64,
    /// Steps per second on the 100-follower ring.
    pub ring100_steps_per_s: f64,
    /// Mean QP safety-filter time per control step on paper-square, µs.
    pub safety_filter_us_per_step: f64,
    /// One 1 m type-2 walk (metrics only), ms.
    pub walker_1m_type2_ms: f64,
    /// The same walk on the rigid-body walker (1 s settling + the walk), s (issue 14's target: ≤ 1).
    pub physics_walk_1m_type2_s: f64,
    /// Its physics steps.
    pub physics_walk_steps: usize,
    /// Its time per physics step, µs.
    pub physics_us_per_step: f64,
    /// Formation tuning on paper-square (200 evaluations, 2 starts in parallel, no reference
    /// search), s; one run, not a median.
    pub formation_tuning_200_evals_s: f64,
    /// Evaluations that tuning run actually spent (it may converge before 200).
    pub formation_tuning_evaluations: usize,
    /// Robust formation tuning on paper-square over the SwarmTouch ensemble (8 sampled fleets
    /// per evaluation of the 12 per-flight fits, fitted disturbance; 200 evaluations, 2 starts,
    /// no reference search), s; one run.
    pub robust_tuning_8_fleets_s: f64,
    /// Evaluations that robust tuning spent (each flies 8 fleets).
    pub robust_tuning_evaluations: usize,
    /// The robust tuning's time per evaluation over the single-model tuning's (same run).
    pub robust_tuning_ratio_per_evaluation: f64,
    /// Leave-one-flight-out cross-validation of the cascaded follower model (pooled multi-start
    /// fit + one warm-started fold per flight, folds in parallel) over three 60 s synthetic
    /// flights, s; one run.
    pub cascade_cross_validation_s: f64,
    /// The same per minute of steady flight scored, s/min (the target: ≤ 1).
    pub cascade_cross_validation_s_per_min: f64,
    /// The safety filter by scenario and follower count (issue 19).
    pub safety_filter_curve: Vec<FilterPoint>,
    /// Slot placement by follower count (issue 19).
    pub slot_placement_curve: Vec<SlotPoint>,
    /// The swarm simulator by formation, links and follower count (issue 19).
    pub swarm_curve: Vec<swarm_curve::SwarmPoint>,
    /// Paper-square candidates per second one at a time and in lanes (issue 19).
    pub candidate_batch_curve: Vec<batch_curve::BatchPoint>,
    /// The same for a ring of ten followers on the optimizer's scheme (issue 19).
    pub coupled_batch_curve: Vec<batch_curve::BatchPoint>,
    /// The paper square's candidates with noise the lanes share (issue 19).
    pub noisy_batch_curve: Vec<batch_curve::BatchPoint>,
    /// A robust tuning's fleets at one candidate, each alone and in lanes (issue 19).
    pub fleet_batch_curve: Vec<batch_curve::FleetPoint>,
    /// Whole multi-start Nelder–Mead tunings, each evaluation alone and the starts in lock-step
    /// in lanes (issue 19).
    pub multistart_curve: Vec<multistart_curve::MultistartPoint>,
    /// Repetitions behind each median.
    pub repeat: u32,
    /// Threads rayon may use.
    pub threads: usize,
}

/// One point of the safety filter's curve: a whole flight, filter time only.
#[derive(Debug, Clone, Serialize)]
pub struct FilterPoint {
    /// `formation_line` (a grid at 1 m pitch flying 4 m in 394 steps: nothing to correct) or
    /// `swap` (a grid at 1.2 m pitch whose neighbours swap places in 160 steps).
    pub scenario: &'static str,
    /// Followers.
    pub followers: usize,
    /// Decomposed filter (the default), µs per control step.
    pub us_per_step: f64,
    /// Decentralised filter (each follower its own problem), µs per control step.
    pub decentralized_us_per_step: f64,
    /// `decentralized_us_per_step / us_per_step`.
    pub decentralized_ratio_to_decomposed: f64,
    /// The all-in-one QP on the same flight, µs per step; absent where it is not affordable.
    pub all_in_one_us_per_step: Option<f64>,
    /// `us_per_step / all_in_one_us_per_step`.
    pub ratio_to_all_in_one: Option<f64>,
}

/// One point of the slot-placement curve.
#[derive(Debug, Clone, Serialize)]
pub struct SlotPoint {
    /// Followers.
    pub followers: usize,
    /// Time of one `place_slots`, s.
    pub seconds: f64,
    /// Interior-point iterations.
    pub iterations: u32,
    /// The same placement as one QP over every row, s.
    pub full_qp_seconds: f64,
    /// `seconds / full_qp_seconds`.
    pub ratio_to_full_qp: f64,
}

/// The safety filter's curve: best of `repeat` flights per point.
fn filter_curve(repeat: u32, max_followers: usize) -> Result<Vec<FilterPoint>, CliError> {
    let settings = SafetyFilterSettings { leader_clearance: None, ..SafetyFilterSettings::default() };
    let mut curve = Vec::new();
    for (scenario, make, steps) in [
        ("formation_line", FilterScenario::formation_line as fn(usize) -> FilterScenario, 394),
        ("swap", FilterScenario::swap, 160),
    ] {
        for followers in [3usize, 12, 100, 1000].into_iter().filter(|&n| n <= max_followers) {
            let flight = make(followers);
            let per_step = |strategy| -> Result<f64, CliError> {
                let mut best = f64::INFINITY;
                for _ in 0..repeat {
                    let mut f = SafetyFilter::with_strategy(settings.clone(), strategy)
                        .map_err(|e| CliError::input("safety filter", e))?;
                    let run = flight.fly(&mut f, 0.025, steps).map_err(|e| CliError::Model {
                        context: format!("safety filter bench, {scenario} of {followers}"),
                        message: e.to_string(),
                        bad_input: false,
                    })?;
                    best = best.min(run.filter_time.as_secs_f64() * 1e6 / steps as f64);
                }
                Ok(best)
            };
            let us_per_step = per_step(FilterStrategy::Decomposed)?;
            let decentralized = per_step(FilterStrategy::Decentralized)?;
            // The all-in-one QP has n(n−1)/2 rows: 17 s per swap flight at 100 followers (release),
            // minutes at 1000; it is measured where a flight stays under a second.
            let affordable = followers <= if scenario == "swap" { 12 } else { 100 };
            let all_in_one = if affordable { Some(per_step(FilterStrategy::AllInOne)?) } else { None };
            curve.push(FilterPoint {
                scenario,
                followers,
                us_per_step,
                decentralized_us_per_step: decentralized,
                decentralized_ratio_to_decomposed: decentralized / us_per_step,
                all_in_one_us_per_step: all_in_one,
                ratio_to_all_in_one: all_in_one.map(|a| us_per_step / a),
            });
        }
    }
    Ok(curve)
}

/// Slot placement on the jittered grid at 10, 100 and 1000 followers, working set and the full
/// QP: best of `repeat` each.
fn slot_curve(repeat: u32, max_followers: usize) -> Result<Vec<SlotPoint>, CliError> {
    let leader = Vec3::new(0.0, 0.0, 1.5);
    [10usize, 100, 1000]
        .into_iter()
        .filter(|&n| n <= max_followers)
        .map(|followers| -> Result<SlotPoint, CliError> {
            let (template, settings) = slot_grid(followers);
            let best_of = |strategy| -> Result<(f64, u32), CliError> {
                let (mut seconds, mut iterations) = (f64::INFINITY, 0);
                for _ in 0..repeat {
                    let t = Instant::now();
                    let out = place_slots_with(leader, &template, &settings, strategy)
                        .map_err(|e| CliError::input("slots", e))?;
                    seconds = seconds.min(t.elapsed().as_secs_f64());
                    iterations = out.solved().map_or(0, |s| s.iterations);
                }
                Ok((seconds, iterations))
            };
            let (seconds, iterations) = best_of(SlotStrategy::WorkingSet)?;
            let (full_qp_seconds, _) = best_of(SlotStrategy::Full)?;
            Ok(SlotPoint {
                followers,
                seconds,
                iterations,
                full_qp_seconds,
                ratio_to_full_qp: seconds / full_qp_seconds,
            })
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time<F: FnMut() -> Result<(), CliError>>(repeat: u32, mut f: F) -> Result<f64, CliError> {
    let mut v = Vec::with_capacity(repeat as usize);
    for _ in 0..repeat {
        let t = Instant::now();
        f()?;
        v.push(t.elapsed().as_secs_f64());
    }
    Ok(median(v))
}

/// Time a cascaded-model cross-validation on three synthetic 60 s flights: (seconds, minutes of
/// steady flight scored).
fn cascade_cross_validation() -> Result<(f64, f64), CliError> {
    use swarmgear_model::drone::{CascadeAxis, CascadeParams};
    use swarmgear_optimizer::calibration::synthetic::{SyntheticDrone, synthetic_cascade_log};
    use swarmgear_optimizer::calibration::{CascadeFitSettings, cross_validate_cascade};
    let bad =
        |e: swarmgear_optimizer::calibration::CalibrationError| CliError::input("cascade calibration", e);
    let truth = CascadeParams {
        axes: [CascadeAxis { v_max: 50.0, a_max: 500.0, ..CascadeAxis::default() }; 3],
        noise_std: 0.0,
    };
    let shape = SyntheticDrone { setpoint_period_s: 0.025, ..SyntheticDrone::default() };
    let logs = (0..3)
        .map(|s| synthetic_cascade_log(&truth, &shape, &format!("f{s}"), "d", 7 + s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(bad)?;
    let t = Instant::now();
    let cv = cross_validate_cascade(&logs, &CascadeFitSettings::default(), None).map_err(bad)?;
    Ok((t.elapsed().as_secs_f64(), cv.pooled.duration_s / 60.0))
}

/// Paper-square flown by fleets of the SwarmTouch ensemble: every follower one of the twelve
/// per-flight cascaded fits, the fitted disturbance, 8 fleets per evaluation, the leader measured
/// with `leader_noise`.
fn swarmtouch_request(
    leader_noise: Option<swarmgear_model::drone::GaussMarkovParams>,
) -> Result<FormationRequest, CliError> {
    use swarmgear_model::swarm::{Fidelity, FollowerModel};
    use swarmgear_optimizer::formation::{Ensemble, Risk};
    let file = crate::calibrate::cascade::swarmtouch_model().map_err(|e| CliError::Model {
        context: "bench".into(),
        message: format!("{e:#}"),
        bad_input: false,
    })?;
    let mut request = FormationRequest {
        fidelity: Fidelity {
            followers: FollowerModel::Cascade { models: vec![file.cascade], assignment: Vec::new() },
            disturbance: Some(swarmgear_optimizer::calibration::gauss_markov(&file.disturbance)),
            leader_noise,
        },
        ensemble: Some(Ensemble {
            members: file.members.iter().map(|m| m.cascade).collect(),
            samples: 8,
            risk: Risk::Mean,
        }),
        ..FormationRequest::default()
    };
    request.budget.reference_evaluations = 0;
    Ok(request)
}

/// The robust tuning of [`BenchReport::robust_tuning_8_fleets_s`]: its time and evaluations.
fn robust_tuning() -> Result<(f64, usize), CliError> {
    let request = swarmtouch_request(None)?;
    let t = Instant::now();
    let tuned = tune_formation(&request, None, RunControl::default())
        .map_err(|e| CliError::input("robust tuning", e))?;
    Ok((t.elapsed().as_secs_f64(), tuned.evaluations))
}

pub(super) fn run(args: &BenchArgs, rep: Reporter) -> Result<(), CliError> {
    if args.repeat == 0 {
        return Err(CliError::Usage("--repeat must be at least 1".into()));
    }
    // A plot name without .png/.svg fails now, not after the minutes the curves take.
    if let Some(path) = &args.plot {
        crate::plot::Format::of(path)?;
    }
    let bar = rep.progress(8, "bench");
    let star = |n| Topology::star(n).map_err(|e| CliError::input("topology", e));
    let square = SwarmConfig::paper_square(Controller::Impedance {
        params: ImpedanceParams::default(),
        topology: star(3)?,
    });
    let mut sim = Simulator::new(&square).map_err(swarm_error)?;
    let steps = sim.steps() as f64;
    let t_square = time(args.repeat, || sim.run_metrics(&mut PassThrough).map(|_| ()).map_err(swarm_error))?;
    bar.inc(1);

    let n = 100;
    let offsets: Vec<Vec3> = (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            Vec3::new(5.0 * a.cos(), 5.0 * a.sin(), 0.0)
        })
        .collect();
    let ring_topology = Topology::ring(n).map_err(|e| CliError::input("topology", e))?;
    let ring = SwarmConfig {
        offsets,
        ..SwarmConfig::paper_square(Controller::Impedance {
            params: ImpedanceParams::default(),
            topology: ring_topology,
        })
    };
    let mut ring_sim = Simulator::new(&ring).map_err(swarm_error)?;
    let ring_steps = ring_sim.steps() as f64;
    let t_ring =
        time(args.repeat, || ring_sim.run_metrics(&mut PassThrough).map(|_| ()).map_err(swarm_error))?;
    bar.inc(1);

    let t_filter = time(args.repeat, || {
        let mut f = SafetyFilter::new(SafetyFilterSettings::default())
            .map_err(|e| CliError::input("safety filter", e))?;
        sim.run_metrics(&mut f).map(|_| ()).map_err(swarm_error)
    })?;
    bar.inc(1);

    let walker = WalkerConfig::default();
    let gait =
        GaitParams::paper_type2().covering(&walker.robot, 1.0).map_err(|e| CliError::input("gait", e))?;
    let t_walk = time(args.repeat, || {
        simulate_walk_metrics(&walker, &gait).map(|_| ()).map_err(|e| CliError::input("walk", e))
    })?;
    let physics = swarmgear_physics::PhysicsParams::default();
    let physics_walk = || {
        swarmgear_physics::simulate_walk_metrics(&walker, &physics, &gait)
            .map_err(|e| CliError::input("physics walk", e))
    };
    let physics_steps = physics_walk()?.contacts.physics_steps;
    let t_physics = time(args.repeat, || physics_walk().map(|_| ()))?;
    bar.inc(1);

    let mut request = FormationRequest::default();
    request.budget.reference_evaluations = 0;
    let t = Instant::now();
    let tuned = tune_formation(&request, None, RunControl::default())
        .map_err(|e| CliError::input("formation tuning", e))?;
    let t_tune = t.elapsed().as_secs_f64();

    let (t_robust, robust_evaluations) = robust_tuning()?;
    let (t_cascade, cascade_minutes) = cascade_cross_validation()?;
    bar.inc(1);
    let safety_filter_curve = filter_curve(args.repeat, args.curve_max_followers)?;
    bar.inc(1);
    let slot_placement_curve = slot_curve(args.repeat, args.curve_max_followers)?;
    bar.inc(1);
    let swarm_curve = swarm_curve::swarm_curve(args.repeat, args.curve_max_followers)?;
    let candidate_batch_curve = batch_curve::batch_curve(args.repeat)?;
    let coupled_batch_curve = batch_curve::coupled_batch_curve(args.repeat)?;
    let noisy_batch_curve = batch_curve::noisy_batch_curve(args.repeat)?;
    let fleet_batch_curve = batch_curve::fleet_batch_curve(args.repeat)?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let multistart_curve = multistart_curve::multistart_curve(args.repeat, threads)?;
    bar.finish_and_clear();

    let report = BenchReport {
        paper_square_steps_per_s: steps / t_square,
        ring100_follower_steps_per_s: ring_steps * n as f64 / t_ring,
        ring100_steps_per_s: ring_steps / t_ring,
        // The filter run includes the simulation itself; subtract it to leave the QP's share.
        safety_filter_us_per_step: ((t_filter - t_square).max(0.0) / steps) * 1e6,
        walker_1m_type2_ms: t_walk * 1e3,
        physics_walk_1m_type2_s: t_physics,
        physics_walk_steps: physics_steps,
        physics_us_per_step: t_physics * 1e6 / physics_steps.max(1) as f64,
        formation_tuning_200_evals_s: t_tune,
        formation_tuning_evaluations: tuned.evaluations,
        robust_tuning_8_fleets_s: t_robust,
        robust_tuning_evaluations: robust_evaluations,
        robust_tuning_ratio_per_evaluation: (t_robust / robust_evaluations.max(1) as f64)
            / (t_tune / tuned.evaluations.max(1) as f64),
        cascade_cross_validation_s: t_cascade,
        cascade_cross_validation_s_per_min: t_cascade / cascade_minutes,
        safety_filter_curve,
        slot_placement_curve,
        swarm_curve,
        candidate_batch_curve,
        coupled_batch_curve,
        noisy_batch_curve,
        fleet_batch_curve,
        multistart_curve,
        repeat: args.repeat,
        threads,
    };
    rep.say(format!("paper-square        {:>12.0} steps/s", report.paper_square_steps_per_s));
    rep.say(format!(
        "ring of 100         {:>12.0} steps/s ({:.0} follower-steps/s)",
        report.ring100_steps_per_s, report.ring100_follower_steps_per_s
    ));
    rep.say(format!("QP safety filter    {:>12.1} µs/step", report.safety_filter_us_per_step));
    rep.say(format!("walker, 1 m type 2  {:>12.2} ms", report.walker_1m_type2_ms));
    rep.say(format!(
        "physics walk, 1 m   {:>12.2} s ({} steps, {:.1} µs per step)",
        report.physics_walk_1m_type2_s, report.physics_walk_steps, report.physics_us_per_step
    ));
    rep.say(format!(
        "formation tuning    {:>12.2} ms ({} evaluations)",
        report.formation_tuning_200_evals_s * 1e3,
        report.formation_tuning_evaluations
    ));
    rep.say(format!(
        "robust tuning       {:>12.2} ms ({} evaluations × 8 fleets; {:.1}× the single model per evaluation)",
        report.robust_tuning_8_fleets_s * 1e3,
        report.robust_tuning_evaluations,
        report.robust_tuning_ratio_per_evaluation
    ));
    rep.say(format!(
        "cascade calibration {:>12.2} s ({:.2} s per minute of flight, leave-one-flight-out)",
        report.cascade_cross_validation_s, report.cascade_cross_validation_s_per_min
    ));
    rep.say("safety filter, µs per step   followers  decomposed  all-in-one  ratio  decentralised  ratio");
    for p in &report.safety_filter_curve {
        let old = p.all_in_one_us_per_step.map_or("-".to_owned(), |a| format!("{a:.1}"));
        let ratio = p.ratio_to_all_in_one.map_or("-".to_owned(), |r| format!("{r:.3}"));
        rep.say(format!(
            "  {:<26} {:>9} {:>11.1} {:>11} {:>6} {:>14.1} {:>6.3}",
            p.scenario,
            p.followers,
            p.us_per_step,
            old,
            ratio,
            p.decentralized_us_per_step,
            p.decentralized_ratio_to_decomposed
        ));
    }
    rep.say("slot placement               followers        s  iterations   full QP s  ratio");
    for p in &report.slot_placement_curve {
        rep.say(format!(
            "  {:<26} {:>9} {:>8.4} {:>11} {:>11.4} {:>6.3}",
            "", p.followers, p.seconds, p.iterations, p.full_qp_seconds, p.ratio_to_full_qp
        ));
    }
    let coupled = format!("ring of {}", batch_curve::COUPLED_FOLLOWERS);
    rep.say("candidates at once        batch  one at a time/s      lanes/s  ratio");
    for (name, curve) in [
        ("paper square", &report.candidate_batch_curve),
        (&coupled[..], &report.coupled_batch_curve),
        ("paper square, noisy", &report.noisy_batch_curve),
    ] {
        for p in curve {
            rep.say(format!(
                "  {:<22} {:>6} {:>16.0} {:>12.0} {:>6.2}",
                name, p.candidates, p.one_at_a_time_per_s, p.lanes_per_s, p.ratio
            ));
        }
    }
    rep.say("fleets at one candidate            fleets  one at a time/s      lanes/s  ratio");
    for p in &report.fleet_batch_curve {
        rep.say(format!(
            "  {:<30} {:>8} {:>16.0} {:>12.0} {:>6.2}",
            p.scenario, p.fleets, p.one_at_a_time_per_s, p.lanes_per_s, p.ratio
        ));
    }
    rep.say("multi-start tuning     threads  starts  evaluations  one at a time/s  lanes/s  ratio");
    for p in &report.multistart_curve {
        rep.say(format!(
            "  {:<20} {:>7} {:>7} {:>12} {:>16.0} {:>8.0} {:>6.2}",
            p.scenario, p.threads, p.starts, p.evaluations, p.one_at_a_time_per_s, p.lanes_per_s, p.ratio
        ));
    }
    rep.say("swarm simulator              followers  ns/follower-step  M/s  vs no separation  vs largest");
    for p in &report.swarm_curve {
        rep.say(format!(
            "  {:<26} {:>9} {:>17.2} {:>4.0} {:>17.3} {:>11.3}",
            format!("{} {}", p.shape, p.links),
            p.followers,
            p.ns_per_follower_step,
            p.follower_steps_per_s / 1e6,
            p.ratio_to_without_separation,
            p.ratio_to_largest
        ));
    }
    if let Some(path) = &args.plot {
        plot::curves(path, &report)?;
        rep.say(format!("curves drawn into {}", path.display()));
    }
    rep.emit(&serde_json::to_value(&report).map_err(|e| CliError::Model {
        context: "bench".into(),
        message: e.to_string(),
        bad_input: false,
    })?)
}
