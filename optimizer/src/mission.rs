//! Mission tuning, the paper's walking-swarm experiments (Tables V–VI, SPEC §6): tune the gait
//! first, walk the tuned gait, turn the walker's body path into the leader trajectory, then choose
//! the formation parameters on that trajectory and fly the star formation behind it.
//!
//! # Leader trajectory
//!
//! The leader's reference point is the walker's body centre (x, y, z, yaw per sample) raised by
//! `altitude_offset_m` (default 0.7 m, which puts it near 1.0 m above the ground, the paper-square
//! altitude, for a standing height of about 0.31 m at β_init 45°): the followers' offsets are then
//! the paper-square triangle in the horizontal plane. The offset is a constant, so it changes no
//! error figure; it only sets where the followers fly.
//!
//! # Formation stage
//!
//! The formation parameters come from a [`FormationStage`] given the mission scenario (leader
//! trajectory, offsets, topology, drones). [`FixedFormation`] flies given parameters (default the
//! paper's M 1.9, D 12.6, K 20.88, K_v −12); the formation tuner (`optimizer::formation`, written
//! on another branch) plugs in through the same trait.
//!
//! # Figures (as Tables V–VI)
//!
//! The leader's error is its distance from the commanded straight line (the walk's x axis at the
//! start height): √(y² + (z − z₀)²). A follower's error is its distance from its own expected
//! straight line, the leader's line shifted by its offset. RMSE and max per agent, pooled over the
//! followers, and pooled over all four agents ("overall"). The formation error against the moving
//! anchors (the swarm simulator's own metric) is reported next to them.
//!
//! ## References
//!
//! * SwarmGear paper §IV-C, Tables V and VI; SPEC §6.

mod tuned_formation;

pub use tuned_formation::TunedFormation;

use serde::{Deserialize, Serialize};
use swarmgear_model::Vec3;
use swarmgear_model::command_filter::PassThrough;
use swarmgear_model::drone::DroneParams;
use swarmgear_model::gait::GaitParams;
use swarmgear_model::impedance::ImpedanceParams;
use swarmgear_model::swarm::{
    Controller, CoupledScheme, MetricsOptions, OffsetFrame, SwarmConfig, SwarmError, SwarmMetrics, SwarmRun,
    paper_square_offsets, simulate,
};
use swarmgear_model::topology::Topology;
use swarmgear_model::trajectory::{Trajectory, TrajectoryError};
use swarmgear_model::walker::{WalkError, WalkMetrics, WalkResult, simulate_walk};

use crate::gait_tuning::{GaitTuningError, GaitTuningRequest, GaitTuningResult, tune_gait};
use crate::run_control::{Phase, Progress, ProgressSink, RunControl};

/// A mission request (plain data; [`MissionRequest::validate`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissionRequest {
    /// The gait-tuning stage.
    pub gait: GaitTuningRequest,
    /// Follower offsets from the leader, world frame, m. Default the paper-square triangle
    /// (circumradius 0.6 m).
    pub offsets: Vec<Vec3>,
    /// Height of the leader's reference point above the walker's body centre, m (finite, ≥ 0).
    /// Default 0.7.
    pub altitude_offset_m: f64,
    /// Formation topology. Default star (the paper's choice for Tables V–VI).
    pub topology: Topology,
    /// Follower drone model.
    pub drone: DroneParams,
    /// Swarm control period, s. Default 0.025.
    pub dt: f64,
    /// Seed of the walk that produces the leader trajectory and of the swarm's noise.
    pub seed: u64,
}

/// What the formation stage returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationChoice {
    /// The link parameters to fly.
    pub params: ImpedanceParams,
    /// Where they came from, e.g. `"fixed"` or `"formation tuner (Nelder–Mead)"`.
    pub source: String,
    /// Objective evaluations the stage spent (0 for fixed parameters).
    pub evaluations: usize,
}

/// The second stage of a mission: choose formation parameters on the mission scenario.
pub trait FormationStage: Sync {
    /// Choose the parameters for `scenario` (its controller holds the stage's starting point).
    /// `control` is the mission's, its progress reported as [`Phase::MissionFormation`].
    fn choose(
        &self,
        scenario: &SwarmConfig,
        control: RunControl<'_>,
    ) -> Result<FormationChoice, MissionError>;
}

/// Fly fixed parameters (no tuning).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FixedFormation(pub ImpedanceParams);

/// RMSE and max error of one agent or a pool, m.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ErrorFigure {
    pub rmse_m: f64,
    pub max_m: f64,
}

/// The rows of Tables V–VI.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SwarmFigures {
    /// Leader against the commanded line.
    pub leader: ErrorFigure,
    /// Each follower against its expected line.
    pub followers: Vec<ErrorFigure>,
    /// All followers pooled.
    pub followers_overall: ErrorFigure,
    /// Leader and followers pooled.
    pub overall: ErrorFigure,
}

/// A walking-swarm run: the walk, the leader trajectory it gives, the swarm flown behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WalkingSwarm {
    /// The gait walked.
    pub gait: GaitParams,
    /// The walk's metrics.
    pub walk: WalkMetrics,
    /// The scenario flown (leader trajectory, offsets, controller with the flown parameters).
    pub scenario: SwarmConfig,
    /// The swarm simulator's metrics (formation error against the anchors among them).
    pub swarm: SwarmMetrics,
    /// The Table V–VI figures.
    pub figures: SwarmFigures,
}

/// The outcome of [`tune_mission`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissionResult {
    /// The gait stage.
    pub gait: GaitTuningResult,
    /// The formation stage's choice on the tuned gait's trajectory.
    pub formation: FormationChoice,
    /// The tuned gait's walking swarm with the chosen formation.
    pub tuned: WalkingSwarm,
    /// The paper's best gait's walking swarm with the same formation parameters, for comparison.
    pub paper_gait: WalkingSwarm,
}

/// Why a mission failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MissionError {
    /// A scalar setting is out of range.
    #[error("{field} = {} is invalid ({requirement})", swarmgear_model::shown::shown(.value))]
    InvalidSetting { field: &'static str, value: f64, requirement: &'static str },
    /// The gait stage rejected its request.
    #[error(transparent)]
    Gait(#[from] GaitTuningError),
    /// No feasible gait was found (or the run was cancelled before one).
    #[error("the gait stage found no feasible gait ({evaluations} evaluations)")]
    NoFeasibleGait { evaluations: usize },
    /// The chosen gait could not be walked.
    #[error(transparent)]
    Walk(#[from] WalkError),
    /// The chosen gait could not be walked by the physics walker (a fall included).
    #[error(transparent)]
    Physics(#[from] swarmgear_physics::PhysicsError),
    /// The walk does not make a trajectory.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// The swarm could not be simulated.
    #[error(transparent)]
    Swarm(#[from] SwarmError),
    /// The formation stage failed.
    #[error("formation stage: {0}")]
    Formation(String),
}

/// Paper Table V (gait type 1, star): leader, followers 1–3, followers overall, overall.
pub const PAPER_TABLE_V: [(f64, f64); 6] =
    [(0.033, 0.090), (0.029, 0.066), (0.049, 0.112), (0.059, 0.129), (0.046, 0.129), (0.039, 0.129)];
/// Paper Table VI (gait type 2, β_init 45°, star): same rows as [`PAPER_TABLE_V`].
pub const PAPER_TABLE_VI: [(f64, f64); 6] =
    [(0.022, 0.053), (0.026, 0.072), (0.049, 0.104), (0.055, 0.131), (0.043, 0.131), (0.033, 0.131)];

impl Default for MissionRequest {
    fn default() -> Self {
        Self {
            gait: GaitTuningRequest::default(),
            offsets: paper_square_offsets(),
            altitude_offset_m: 0.7,
            // A constant, not input: three followers always make a valid star.
            topology: Topology::star(3).expect("a star of three followers is valid"),
            drone: DroneParams::default(),
            dt: 0.025,
            seed: 0,
        }
    }
}

impl MissionRequest {
    /// Check the gait stage, the altitude offset, the period, the offsets and the drone model.
    pub fn validate(&self) -> Result<(), MissionError> {
        self.gait.validate()?;
        if !(self.altitude_offset_m.is_finite() && self.altitude_offset_m >= 0.0) {
            return Err(MissionError::InvalidSetting {
                field: "altitude_offset_m",
                value: self.altitude_offset_m,
                requirement: "finite and >= 0",
            });
        }
        // The swarm configuration checks the rest (offsets, topology, drones, dt).
        let probe = Trajectory::from_parts(vec![0.0, 1.0], vec![Vec3::zeros(), Vec3::x()], None)?;
        self.scenario(probe, ImpedanceParams::default()).validate()?;
        Ok(())
    }

    /// The swarm scenario behind a leader trajectory with the given link parameters.
    pub fn scenario(&self, leader: Trajectory, params: ImpedanceParams) -> SwarmConfig {
        SwarmConfig {
            leader,
            offsets: self.offsets.clone(),
            frame: OffsetFrame::World,
            controller: Controller::Impedance { params, topology: self.topology.clone() },
            drone: self.drone,
            fidelity: Default::default(),
            dt: self.dt,
            seed: self.seed,
            scheme: CoupledScheme::Auto,
            metrics: MetricsOptions::default(),
        }
    }
}

impl FormationStage for FixedFormation {
    fn choose(
        &self,
        _scenario: &SwarmConfig,
        _control: RunControl<'_>,
    ) -> Result<FormationChoice, MissionError> {
        self.0.validate().map_err(|e| MissionError::Formation(e.to_string()))?;
        Ok(FormationChoice { params: self.0, source: "fixed".into(), evaluations: 0 })
    }
}

impl Default for FixedFormation {
    /// The paper's set with the SwarmTouch K_v of −12.
    fn default() -> Self {
        Self(ImpedanceParams::paper(-12.0))
    }
}

/// The leader trajectory of a walk: the body centre per sample (with its yaw) raised by
/// `altitude_offset_m`.
pub fn leader_trajectory(walk: &WalkResult, altitude_offset_m: f64) -> Result<Trajectory, MissionError> {
    if !(altitude_offset_m.is_finite() && altitude_offset_m >= 0.0) {
        return Err(MissionError::InvalidSetting {
            field: "altitude_offset_m",
            value: altitude_offset_m,
            requirement: "finite and >= 0",
        });
    }
    let lift = Vec3::new(0.0, 0.0, altitude_offset_m);
    let times = walk.body.iter().map(|b| b.t).collect();
    let positions = walk.body.iter().map(|b| b.position + lift).collect();
    let yaws = walk.body.iter().map(|b| b.yaw).collect();
    Ok(Trajectory::from_parts(times, positions, Some(yaws))?)
}

/// Table V–VI figures of a swarm run behind a leader that was commanded along the world x axis
/// from `start` (see the module docs).
pub fn swarm_figures(run: &SwarmRun, offsets: &[Vec3], start: Vec3) -> SwarmFigures {
    let line_error = |p: &Vec3, o: &Vec3| (p.y - start.y - o.y).hypot(p.z - start.z - o.z);
    let acc = |points: &[Vec3], o: &Vec3| {
        let (mut sq, mut max) = (0.0, 0.0f64);
        for p in points {
            let e = line_error(p, o);
            sq += e * e;
            max = max.max(e);
        }
        (sq, points.len(), max)
    };
    let leader = acc(&run.leader, &Vec3::zeros());
    let followers: Vec<_> = run.positions.iter().zip(offsets).map(|(points, o)| acc(points, o)).collect();
    let figure =
        |(sq, n, max): (f64, usize, f64)| ErrorFigure { rmse_m: (sq / n.max(1) as f64).sqrt(), max_m: max };
    let pool = |parts: &[(f64, usize, f64)]| {
        parts.iter().fold((0.0, 0, 0.0f64), |(s, n, m), &(s2, n2, m2)| (s + s2, n + n2, m.max(m2)))
    };
    let mut all = followers.clone();
    let followers_pool = pool(&followers);
    all.push(leader);
    SwarmFigures {
        leader: figure(leader),
        followers: followers.iter().copied().map(figure).collect(),
        followers_overall: figure(followers_pool),
        overall: figure(pool(&all)),
    }
}

/// Walk `gait` with the mission's walker and seed: the leader trajectory it gives. The walker is
/// the physics walker when the gait stage used it (as its inner loop or to re-rank), so the
/// formation flies behind the walk that chose the gait.
pub fn mission_leader(
    request: &MissionRequest,
    gait: &GaitParams,
) -> Result<(WalkMetrics, Trajectory), MissionError> {
    let fidelity = &request.gait.fidelity;
    let walk = if fidelity.uses_physics() {
        swarmgear_physics::simulate_walk(
            &request.gait.walker.with_seed(request.seed),
            &fidelity.physics,
            gait,
        )?
        .to_walk_result()
    } else {
        simulate_walk(&request.gait.walker.with_seed(request.seed), gait)?
    };
    let leader = leader_trajectory(&walk, request.altitude_offset_m)?;
    Ok((walk.metrics, leader))
}

/// Walk `gait` with the mission's walker and seed, and fly the formation `params` behind it.
pub fn walking_swarm(
    request: &MissionRequest,
    gait: &GaitParams,
    params: ImpedanceParams,
) -> Result<WalkingSwarm, MissionError> {
    let (walk, leader) = mission_leader(request, gait)?;
    fly(request, gait, walk, leader, params)
}

fn fly(
    request: &MissionRequest,
    gait: &GaitParams,
    walk: WalkMetrics,
    leader: Trajectory,
    params: ImpedanceParams,
) -> Result<WalkingSwarm, MissionError> {
    let start = leader.positions()[0];
    let scenario = request.scenario(leader, params);
    let run = simulate(&scenario, &mut PassThrough)?;
    let figures = swarm_figures(&run, &request.offsets, start);
    Ok(WalkingSwarm { gait: *gait, walk, scenario, swarm: run.metrics, figures })
}

/// Tune the gait, then choose the formation on the tuned gait's trajectory (see the module docs).
pub fn tune_mission(
    request: &MissionRequest,
    formation: &dyn FormationStage,
    control: RunControl<'_>,
) -> Result<MissionResult, MissionError> {
    request.validate()?;
    let gait = tune_gait(&request.gait, control)?;
    // A physics re-ranking's winner, else the best, is the gait the mission walks.
    let Some((chosen, _)) = gait.recommended() else {
        return Err(MissionError::NoFeasibleGait { evaluations: gait.evaluations });
    };
    let tuned_params = chosen.params;
    let (walk, leader) = mission_leader(request, &tuned_params)?;
    let scenario = request.scenario(leader.clone(), FixedFormation::default().0);
    // The formation stage's progress is the mission's, tagged as its second stage (no journal:
    // a mission records no trials).
    let stage_sink = |p: &Progress| {
        if let Some(sink) = control.progress {
            sink.report(&Progress { phase: Phase::MissionFormation, ..*p });
        }
    };
    let stage_control = RunControl {
        cancel: control.cancel,
        progress: control.progress.map(|_| &stage_sink as &dyn ProgressSink),
        journal: None,
    };
    let choice = formation.choose(&scenario, stage_control)?;
    let tuned = fly(request, &tuned_params, walk, leader, choice.params)?;
    let paper_gait = walking_swarm(request, &gait.paper_best.params, choice.params)?;
    Ok(MissionResult { gait, formation: choice, tuned, paper_gait })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gait_tuning::GaitBudget;
    use swarmgear_model::gait::GaitType;
    use swarmgear_model::walker::WalkerConfig;

    fn small() -> MissionRequest {
        let gait = GaitTuningRequest {
            trials: 2,
            distance_m: 1.0,
            budget: GaitBudget { max_evaluations: 24, starts: 2, ..GaitBudget::default() },
            seed: 5,
            ..GaitTuningRequest::default()
        };
        MissionRequest { gait, seed: 5, ..MissionRequest::default() }
    }

    #[test]
    fn the_leader_is_the_body_path_raised_by_the_offset() {
        let cfg = WalkerConfig::default().with_seed(1);
        let walk = simulate_walk(&cfg, &GaitParams::paper_type2()).unwrap();
        let leader = leader_trajectory(&walk, 0.7).unwrap();
        assert_eq!(leader.len(), walk.body.len());
        for (k, b) in walk.body.iter().enumerate().step_by(37) {
            let p = leader.positions()[k];
            assert_eq!(leader.times()[k], b.t);
            assert!((p - (b.position + Vec3::new(0.0, 0.0, 0.7))).norm() < 1e-15);
            assert_eq!(leader.yaws().map(|y| y[k]), Some(b.yaw));
        }
        assert!(matches!(leader_trajectory(&walk, -0.1), Err(MissionError::InvalidSetting { .. })));
        assert!(matches!(leader_trajectory(&walk, f64::NAN), Err(MissionError::InvalidSetting { .. })));
    }

    #[test]
    fn figures_of_a_perfect_formation_are_zero_and_of_an_offset_one_are_the_offset() {
        let offsets = paper_square_offsets();
        let start = Vec3::new(0.0, 0.0, 1.0);
        let times = vec![0.0, 0.1, 0.2];
        let leader: Vec<Vec3> = times.iter().map(|t| Vec3::new(*t, 0.0, 1.0)).collect();
        let positions: Vec<Vec<Vec3>> =
            offsets.iter().map(|o| leader.iter().map(|p| p + o).collect()).collect();
        let mut run = SwarmRun {
            times,
            leader: leader.clone(),
            anchors: positions.clone(),
            setpoints: positions.clone(),
            positions: positions.clone(),
            velocities: positions,
            metrics: SwarmMetrics::default(),
        };
        let f = swarm_figures(&run, &offsets, start);
        assert_eq!(f.overall, ErrorFigure::default());
        // Follower 2 flies 3 cm to the side and 4 cm up: 5 cm off its line, on every sample.
        for p in &mut run.positions[1] {
            *p += Vec3::new(0.0, 0.03, 0.04);
        }
        let f = swarm_figures(&run, &offsets, start);
        assert!((f.followers[1].rmse_m - 0.05).abs() < 1e-12 && (f.followers[1].max_m - 0.05).abs() < 1e-12);
        assert!((f.followers_overall.rmse_m - (0.05f64.powi(2) / 3.0).sqrt()).abs() < 1e-12);
        assert!((f.overall.rmse_m - (0.05f64.powi(2) / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(f.leader, ErrorFigure::default());
    }

    #[test]
    fn walking_swarm_tables_v_and_vi_on_the_simulator() {
        let req = small();
        let robot = req.gait.walker.robot;
        let mut rows = Vec::new();
        for (gait, paper) in [
            (GaitParams::paper_type1().covering(&robot, 1.0).unwrap(), PAPER_TABLE_V),
            (GaitParams::paper_type2().covering(&robot, 1.0).unwrap(), PAPER_TABLE_VI),
        ] {
            let w = walking_swarm(&req, &gait, FixedFormation::default().0).unwrap();
            let f = &w.figures;
            assert_eq!(f.followers.len(), 3);
            for e in f.followers.iter().chain([&f.leader, &f.followers_overall, &f.overall]) {
                assert!(e.rmse_m.is_finite() && e.rmse_m >= 0.0 && e.rmse_m <= e.max_m + 1e-15);
            }
            assert!(f.overall.max_m >= f.leader.max_m && f.overall.max_m >= f.followers_overall.max_m);
            assert!(w.walk.distance_m > 0.9, "walked {} m", w.walk.distance_m);
            let sim =
                [f.leader, f.followers[0], f.followers[1], f.followers[2], f.followers_overall, f.overall];
            for (name, (s, p)) in ["leader", "follower 1", "follower 2", "follower 3", "followers", "overall"]
                .iter()
                .zip(sim.iter().zip(paper))
            {
                rows.push(format!(
                    "{:?} {name:>10}: RMSE {:.4} (paper {:.3})  max {:.4} (paper {:.3})",
                    gait.gait, s.rmse_m, p.0, s.max_m, p.1
                ));
            }
            rows.push(format!("{:?} anchor formation RMS {:.4} m", gait.gait, w.swarm.overall_rms));
        }
        eprintln!("{}", rows.join("\n"));
    }

    #[test]
    fn a_mission_tunes_the_gait_then_flies_the_formation_on_its_trajectory() {
        let req = small();
        let r = tune_mission(&req, &FixedFormation::default(), RunControl::default()).unwrap();
        let best = r.gait.best.as_ref().unwrap();
        assert_eq!(r.tuned.gait, best.params);
        assert_eq!(r.paper_gait.gait.gait, GaitType::Type2);
        assert_eq!(r.formation.source, "fixed");
        assert_eq!(r.formation.params, ImpedanceParams::paper(-12.0));
        // The leader trajectory is the tuned gait's walk at the mission seed.
        let (_, leader) = mission_leader(&req, &best.params).unwrap();
        assert_eq!(r.tuned.scenario.leader, leader);
        assert!(r.tuned.figures.overall.rmse_m.is_finite());
        eprintln!(
            "tuned {:?}: leader {:?} followers {:?} overall {:?}; paper gait overall {:?}",
            best.params.gait,
            r.tuned.figures.leader,
            r.tuned.figures.followers_overall,
            r.tuned.figures.overall,
            r.paper_gait.figures.overall
        );
    }

    struct Failing;

    impl FormationStage for Failing {
        fn choose(&self, _: &SwarmConfig, _: RunControl<'_>) -> Result<FormationChoice, MissionError> {
            Err(MissionError::Formation("no budget".into()))
        }
    }

    #[test]
    fn mission_errors_are_typed() {
        let mut req = small();
        req.gait.budget.max_evaluations = 12;
        req.gait.gaits = vec![GaitType::Type2];
        assert!(matches!(
            tune_mission(&req, &Failing, RunControl::default()),
            Err(MissionError::Formation(_))
        ));
        let bad = MissionRequest { altitude_offset_m: -1.0, ..req.clone() };
        assert!(matches!(
            bad.validate(),
            Err(MissionError::InvalidSetting { field: "altitude_offset_m", .. })
        ));
        let bad = MissionRequest { dt: 0.0, ..req.clone() };
        assert!(matches!(bad.validate(), Err(MissionError::Swarm(_))));
        let bad = MissionRequest { offsets: vec![], ..req.clone() };
        assert!(matches!(bad.validate(), Err(MissionError::Swarm(_))));
        let mut none = req;
        none.gait.walker.torque_margin = 0.01;
        assert!(matches!(
            tune_mission(&none, &FixedFormation::default(), RunControl::default()),
            Err(MissionError::NoFeasibleGait { .. })
        ));
        let bad_params = FixedFormation(ImpedanceParams { k: -1.0, ..ImpedanceParams::default() });
        assert!(matches!(
            bad_params
                .choose(&small().scenario(leader_line(), ImpedanceParams::default()), RunControl::default()),
            Err(MissionError::Formation(_))
        ));
    }

    fn leader_line() -> Trajectory {
        Trajectory::from_parts(vec![0.0, 1.0], vec![Vec3::zeros(), Vec3::x()], None).unwrap()
    }
}
