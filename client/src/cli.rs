//! The `swarmgear` command line: arguments (clap), the subcommands, and the mapping of every
//! failure to an exit code (0 ok, 2 bad input, 3 infeasible, 4 cancelled, 1 internal error).
//! A schedule that `execute` refuses (a limit broken, a bad option) is bad input (2); a safe stop
//! on a run-time fault is 1, on Ctrl-C 4.

mod bench;
mod calibrate;
mod channel;
mod dashboard;
mod execute;
mod place;
mod remote;
mod reproduce;
mod request;
mod run_output;
mod simulate;
mod studies;
mod tune;

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::output::OutputError;
use crate::plot::PlotError;
use crate::scenario::ScenarioError;

/// Exit codes, documented in `--help` and the README.
pub mod exit {
    /// Success.
    pub const OK: u8 = 0;
    /// Internal error (a bug, or an output that could not be written).
    pub const INTERNAL: u8 = 1;
    /// Bad input: usage, scenario file, validation.
    pub const BAD_INPUT: u8 = 2;
    /// The problem is infeasible (placement, safety filter, schedule limits).
    pub const INFEASIBLE: u8 = 3;
    /// Cancelled (Ctrl-C, server cancellation).
    pub const CANCELLED: u8 = 4;
}

const EXIT_HELP: &str = "Exit codes: 0 ok, 1 internal error, 2 bad input (usage, scenario, validation), \
3 infeasible, 4 cancelled.";

/// Tune, simulate and execute a SwarmGear swarm: a walking leader drone and follower drones in
/// impedance formation.
#[derive(Debug, Parser)]
#[command(name = "swarmgear", version, about, after_help = EXIT_HELP)]
pub struct Cli {
    /// Options every subcommand takes.
    #[command(flatten)]
    pub global: GlobalArgs,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Options shared by the subcommands.
#[derive(Debug, Clone, Args)]
pub struct GlobalArgs {
    /// Print nothing but errors.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// Print the machine-readable result as JSON on stdout (no progress, no summary).
    #[arg(long, global = true)]
    pub json: bool,
    /// Run against a swarmgear-server at this URL instead of in-process; several URLs,
    /// comma-separated, balance the calls over replicas sharing one store.
    #[arg(long, global = true, env = "SWARMGEAR_SERVER", value_name = "URL")]
    pub server: Option<String>,
    /// Bearer token for `--server`.
    #[arg(long, global = true, env = "SWARMGEAR_TOKEN", value_name = "TOKEN", requires = "server")]
    pub token: Option<String>,
    /// The study store in-process `tune formation` records into and `studies` reads:
    /// `sqlite://PATH` or `postgres://USER@HOST:PORT/DB`. Default: the SQLite file `studies.db` in
    /// `$SWARMGEAR_HOME`, else `$XDG_DATA_HOME/swarmgear`, else `~/.local/share/swarmgear`. Not
    /// with `--server` (the server keeps its own store).
    #[arg(long, global = true, value_name = "URL", conflicts_with = "server")]
    pub store: Option<String>,
    /// `tune formation` in-process: do not record the run as a study. (In-process `tune gait` and
    /// `tune mission` are never recorded; `--server` runs are recorded by the server.)
    #[arg(long, global = true, conflicts_with = "server")]
    pub no_record: bool,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Tune a scenario: `formation`, `gait` or `mission` (gait, then formation on the walk).
    ///
    /// An in-process `tune formation` is recorded as a study (its request, every evaluation and
    /// its outcome) in the study store (`--store URL`, default the local SQLite file; `--no-record`
    /// opts out) and prints `study: studies/ID` on stderr; a store that fails only costs the
    /// record (a warning, the tuning goes on). In-process `tune gait|mission` are not recorded.
    Tune {
        /// What to tune.
        #[arg(value_enum)]
        target: tune::Target,
        /// Scenario and outputs.
        #[command(flatten)]
        args: RunArgs,
    },
    /// Simulate a scenario (swarm and/or walk) and report its metrics.
    Simulate(RunArgs),
    /// Place formation slots around the leader (QP with separation, range, altitude, keep-in).
    Place(RunArgs),
    /// Run the paper's experiments in simulation and print Tables II–VI beside the paper's values.
    Reproduce(ReproduceArgs),
    /// Measure the headline speed figures on this machine.
    Bench(BenchArgs),
    /// Execute schedules on servos and drones (or rehearse with --simulate, or --dry-run).
    Execute(execute::ExecuteArgs),
    /// Identify the drone or servo model from logs and write a model file.
    #[command(subcommand)]
    Calibrate(calibrate::CalibrateTarget),
    /// Write the encoded wire request (protobuf) `--server` would send for a scenario.
    Request(request::RequestArgs),
    /// Recorded tuning studies: list, show, compare, export, rm (local store or `--server`).
    #[command(subcommand)]
    Studies(studies::StudiesCommand),
    /// Serve the dashboard page over the local study store (or `--store URL`), read-only.
    Dashboard(dashboard::DashboardArgs),
}

/// A scenario run with outputs.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// The scenario file (TOML).
    pub scenario: PathBuf,
    /// Write the JSON result and the schedules (CSV and JSON) into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Draw the run into this image (.png or .svg).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// `reproduce` options.
#[derive(Debug, Clone, Args)]
pub struct ReproduceArgs {
    /// Write the report (markdown and JSON) and the plots into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Trials per table row (the paper ran 3 for Tables II–III and 4 for Table IV).
    #[arg(long, default_value_t = 3)]
    pub trials: u32,
    /// Walker of the leader's walks (Table IV and the walking-swarm tables): `kinematic` or
    /// `physics` (rigid bodies, foot friction; noise-free, so every trial is the same walk).
    #[arg(long, value_enum, default_value_t = FidelityArg::Kinematic)]
    pub fidelity: FidelityArg,
}

/// `--fidelity` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FidelityArg {
    /// `swarmgear_model::walker`.
    Kinematic,
    /// `swarmgear_physics`.
    Physics,
}

/// `bench` options.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Repetitions of each measurement (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeat: u32,
    /// Largest follower count of the safety-filter, slot-placement and swarm curves (points above
    /// it are left out; the 1000-follower swap alone takes seconds even in a release build).
    #[arg(long, default_value_t = 10_000)]
    pub curve_max_followers: usize,
    /// Draw the curves into this image (.png or .svg).
    #[arg(long)]
    pub plot: Option<std::path::PathBuf>,
}

/// A failure, classified by exit code.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// The scenario file is unusable.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The command line is inconsistent.
    #[error("{0}")]
    Usage(String),
    /// A problem has no solution.
    #[error("infeasible: {0}")]
    Infeasible(String),
    /// The run was cancelled.
    #[error("cancelled")]
    Cancelled,
    /// Writing outputs failed.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// Drawing a plot failed.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A model or optimizer error on input that passed the scenario checks.
    #[error("{context}: {message}")]
    Model {
        /// What was running.
        context: String,
        /// The error.
        message: String,
        /// Whether the input (rather than the software) is at fault.
        bad_input: bool,
    },
}

impl CliError {
    /// The process exit code for this failure.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Scenario(_) | Self::Usage(_) => exit::BAD_INPUT,
            Self::Plot(PlotError::Format { .. }) => exit::BAD_INPUT,
            Self::Infeasible(_) => exit::INFEASIBLE,
            Self::Cancelled => exit::CANCELLED,
            Self::Model { bad_input: true, .. } => exit::BAD_INPUT,
            Self::Output(_) | Self::Plot(_) | Self::Model { .. } => exit::INTERNAL,
        }
    }

    /// A model error for bad input.
    pub fn input(context: impl Into<String>, e: impl std::fmt::Display) -> Self {
        Self::Model { context: context.into(), message: e.to_string(), bad_input: true }
    }
}

/// How a command reports: human summary on stdout, JSON, or nothing.
#[derive(Debug, Clone, Copy)]
pub struct Reporter {
    /// `--quiet`.
    pub quiet: bool,
    /// `--json`.
    pub json: bool,
}

impl Reporter {
    /// Print a human line unless quiet or JSON.
    pub fn say(&self, text: impl AsRef<str>) {
        if !self.quiet && !self.json {
            println!("{}", text.as_ref());
        }
    }

    /// Print the JSON value if `--json`.
    pub fn emit(&self, value: &serde_json::Value) -> Result<(), CliError> {
        if self.json {
            let text = serde_json::to_string(value).map_err(|e| CliError::Model {
                context: "JSON output".into(),
                message: e.to_string(),
                bad_input: false,
            })?;
            println!("{text}");
        }
        Ok(())
    }

    /// A progress bar on stderr, hidden when quiet, JSON, or stderr is not a terminal.
    pub fn progress(&self, len: u64, what: &str) -> indicatif::ProgressBar {
        if self.quiet || self.json || !std::io::stderr().is_terminal() {
            return indicatif::ProgressBar::hidden();
        }
        let bar = indicatif::ProgressBar::new(len);
        let style = indicatif::ProgressStyle::with_template("{msg:>12} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_message(what.to_owned());
        bar
    }
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> Result<(), CliError> {
    let rep = Reporter { quiet: cli.global.quiet, json: cli.global.json };
    if let Command::Request(a) = &cli.command {
        return request::run(a, rep);
    }
    if let Command::Studies(c) = &cli.command {
        return studies::run(c, &cli.global, rep);
    }
    if let Command::Dashboard(a) = &cli.command {
        if cli.global.server.is_some() {
            return Err(CliError::Usage(
                "dashboard serves a local store; a server's dashboard is at its own address".into(),
            ));
        }
        return dashboard::run(a, &cli.global, rep);
    }
    if let Some(url) = &cli.global.server {
        return remote::run(url, cli.global.token.as_deref(), &cli.command, rep);
    }
    let record = tune::Record { store: cli.global.store.clone(), enabled: !cli.global.no_record };
    match cli.command {
        Command::Tune { target, args } => tune::run(target, &args, rep, &record),
        Command::Simulate(a) => simulate::run(&a, rep),
        Command::Place(a) => place::run(&a, rep),
        Command::Reproduce(a) => reproduce::run(&a, rep),
        Command::Bench(a) => bench::run(&a, rep),
        Command::Execute(a) => execute::run(&a, rep),
        Command::Calibrate(t) => calibrate::run(&t, rep),
        Command::Request(a) => request::run(&a, rep),
        Command::Studies(c) => studies::run(&c, &cli.global, rep),
        Command::Dashboard(a) => dashboard::run(&a, &cli.global, rep),
    }
}

/// Load the scenario of `args`, with the `--seed` override applied.
pub(crate) fn load(args: &RunArgs) -> Result<crate::scenario::Scenario, CliError> {
    let mut s = crate::scenario::Scenario::load(&args.scenario)?;
    if let Some(seed) = args.seed {
        s.seed = seed;
        if let Some(sw) = s.swarm.as_mut() {
            sw.seed = seed;
        }
        if let Some(w) = s.walk.as_mut() {
            w.walker.seed = seed;
        }
    }
    Ok(s)
}

pub(crate) fn meta(command: &str, s: &crate::scenario::Scenario, elapsed_s: f64) -> crate::output::RunMeta {
    crate::output::RunMeta {
        command: command.into(),
        scenario: s.name.clone(),
        scenario_path: s.path.display().to_string(),
        seed: s.seed,
        software_version: env!("CARGO_PKG_VERSION").into(),
        engine: "in-process".into(),
        elapsed_s,
    }
}
