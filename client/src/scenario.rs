//! Scenario files: the hand-edited TOML that describes a tuning or simulation job (leader
//! trajectory, formation, controller, drones, robot, gait, bounds, weights, budget, seed), parsed
//! strictly (unknown keys are errors) and converted to validated model types. Every error names the
//! file, the key and its line.
//!
//! A scenario has sections; which ones a subcommand needs depends on the job: `[leader]` +
//! `[formation]` for swarm work, `[gait]` for walks, both for missions. See `examples/*.toml`.

mod convert;
pub mod leader;
pub mod locate;
mod spec;

use std::path::{Path, PathBuf};

pub use spec::{
    ControllerSpec, DroneSpec, FormationSpec, GaitSpec, LeaderSpec, PlaceSpec, ProfileSpec, RobotSpec,
    SafetySpec, ScenarioFile, SimulationSpec, TuneSpec, WalkerSpec,
};

use swarmgear_model::gait::GaitParams;
use swarmgear_model::swarm::SwarmConfig;
use swarmgear_model::walker::WalkerConfig;
use swarmgear_optimizer::gait_tuning::WalkerFidelity;
use swarmgear_optimizer::placement::{SafetyFilterSettings, SlotSettings};
use swarmgear_optimizer::schedule::DroneLimits;
use swarmgear_physics::PhysicsParams;

use locate::Locator;

/// Why a scenario could not be loaded. Every variant is bad input (exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file (or a CSV it names) cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key or a wrong type (toml's message names the key, line and column).
    #[error("{path}: {message}")]
    Parse {
        /// The scenario file.
        path: PathBuf,
        /// toml's report, with the offending line quoted.
        message: String,
    },
    /// A value is out of range, inconsistent or not usable for the job.
    #[error("{path}, line {line}, key `{key}`: {message}")]
    Invalid {
        /// The scenario file.
        path: PathBuf,
        /// Dotted key path.
        key: String,
        /// 1-based line of the key (or of its section when the key is absent; 0 if neither exists).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A trajectory CSV is malformed (bad header, bad number, NaN, non-monotonic time).
    #[error("{path}, line {line}: {message}")]
    Csv {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line in the CSV.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// The gait part of a scenario: the robot and the walk.
#[derive(Debug, Clone, PartialEq)]
pub struct WalkSetup {
    /// Robot, servos, tracking model, sway.
    pub walker: WalkerConfig,
    /// The gait parameters (steps already set to cover `distance_m` when one is given).
    pub gait: GaitParams,
    /// Distance to walk, m, if the scenario gives one.
    pub distance_m: Option<f64>,
    /// Which walker simulates it (`[walker] fidelity`).
    pub fidelity: WalkerFidelity,
    /// Parameters of the physics walker (used when `fidelity` is physics).
    pub physics: PhysicsParams,
}

/// Why a walk could not be simulated, by either walker.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WalkSimError {
    /// The kinematic walker refused or failed.
    #[error(transparent)]
    Kinematic(#[from] swarmgear_model::walker::WalkError),
    /// The physics walker refused or failed (a fall included).
    #[error(transparent)]
    Physics(#[from] swarmgear_physics::PhysicsError),
}

impl WalkSetup {
    /// A kinematic walk setup (the fidelity every tuner and default scenario uses).
    pub fn kinematic(walker: WalkerConfig, gait: GaitParams, distance_m: Option<f64>) -> Self {
        Self {
            walker,
            gait,
            distance_m,
            fidelity: WalkerFidelity::Kinematic,
            physics: PhysicsParams::default(),
        }
    }

    /// Simulate the walk with the chosen walker; a physics walk comes back in the kinematic result
    /// type with its measured contacts as the stance.
    pub fn simulate(&self) -> Result<swarmgear_model::walker::WalkResult, WalkSimError> {
        match self.fidelity {
            WalkerFidelity::Kinematic => {
                Ok(swarmgear_model::walker::simulate_walk(&self.walker, &self.gait)?)
            }
            WalkerFidelity::Physics => {
                Ok(swarmgear_physics::simulate_walk(&self.walker, &self.physics, &self.gait)?
                    .to_walk_result())
            }
        }
    }
}

/// The drones a robust formation tuning samples (`[drone] ensemble`), with what a
/// leave-one-drone-out comparison needs.
#[derive(Debug, Clone, PartialEq)]
pub struct EnsembleSetup {
    /// Members, fleets per evaluation and the risk measure.
    pub ensemble: swarmgear_optimizer::formation::Ensemble,
    /// The drone of each member.
    pub drones: Vec<String>,
    /// The log of each member (`flight/drone`).
    pub logs: Vec<String>,
    /// Per drone, the pooled fit of the other drones (may be empty).
    pub without_drone: Vec<(String, swarmgear_model::drone::CascadeParams)>,
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Name (the file stem unless `name` is set).
    pub name: String,
    /// Free-form description.
    pub description: String,
    /// The scenario file.
    pub path: PathBuf,
    /// The master seed.
    pub seed: u64,
    /// The swarm run, when the scenario has `[leader]` and `[formation]`.
    pub swarm: Option<SwarmConfig>,
    /// The ensemble of `[drone] ensemble` for robust formation tuning, if given.
    pub ensemble: Option<EnsembleSetup>,
    /// The safety filter, when `[safety]` is present and enabled.
    pub safety: Option<SafetyFilterSettings>,
    /// The walking leader, when `[gait]` is present.
    pub walk: Option<WalkSetup>,
    /// Slot placement settings (`[place]`, defaults otherwise).
    pub place: SlotSettings,
    /// Limits the drone schedule must keep (from `[safety]`, defaults otherwise).
    pub drone_limits: DroneLimits,
    /// The tuning budget, bounds and weights as written (`[tune]`); the tuners validate them.
    pub tune: TuneSpec,
    /// The raw file, for tuners and for reports.
    pub file: ScenarioFile,
    locator: Locator,
}

impl Scenario {
    /// Read, parse and validate a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ScenarioError::Io { path: path.to_owned(), source })?;
        Self::parse(&text, path)
    }

    /// Parse and validate scenario text; `path` names it in errors and anchors relative CSV paths.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: path.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        let locator = Locator::new(text);
        if let Some(bad) = locator.first_non_finite() {
            return Err(ScenarioError::Invalid {
                path: path.to_owned(),
                key: bad.key,
                line: bad.line,
                message: format!("`{}` is not a finite number", bad.literal),
            });
        }
        convert::build(file, path, locator)
    }

    /// An `Invalid` error at `key`, with its line looked up in the source.
    pub fn invalid(&self, key: &str, message: impl Into<String>) -> ScenarioError {
        invalid_at(&self.locator, &self.path, key, message)
    }

    /// The swarm configuration or an error naming the missing sections.
    pub fn require_swarm(&self) -> Result<&SwarmConfig, ScenarioError> {
        self.swarm
            .as_ref()
            .ok_or_else(|| self.invalid("leader", "this command needs [leader] and [formation] sections"))
    }

    /// The walk set-up or an error naming the missing section.
    pub fn require_walk(&self) -> Result<&WalkSetup, ScenarioError> {
        self.walk.as_ref().ok_or_else(|| self.invalid("gait", "this command needs a [gait] section"))
    }
}

pub(crate) fn invalid_at(
    locator: &Locator,
    path: &Path,
    key: &str,
    message: impl Into<String>,
) -> ScenarioError {
    ScenarioError::Invalid {
        path: path.to_owned(),
        key: key.to_owned(),
        line: locator.line_of(key).unwrap_or(0),
        message: message.into(),
    }
}

#[cfg(test)]
mod tests;
