//! `swarmgear request formation|gait|mission SCENARIO [--out FILE]`: the encoded wire request
//! (`TuneFormationRequest`, `TuneGaitRequest` or `TuneMissionRequest`, protobuf binary) that
//! `--server` mode would send for the scenario, built by the same code, so other clients (the
//! Python package) read scenario files through the one home of the TOML rules.
//!
//! It always runs locally (a `--server` or `SWARMGEAR_SERVER` is ignored: nothing is sent).

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use swarmgear_proto::convert::{self, ConvertError};

use super::remote::{formation, gait};
use super::tune::Target;
use super::{CliError, Reporter, RunArgs, load};
use crate::output::OutputError;

/// `request` options.
#[derive(Debug, Clone, Args)]
pub struct RequestArgs {
    /// Which request: `formation` (TuneFormationRequest), `gait` or `mission`.
    #[arg(value_enum)]
    pub target: Target,
    /// The scenario file (TOML).
    pub scenario: PathBuf,
    /// Write the encoded request to this file instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// Encode the scenario's wire request and write it to `--out` or stdout.
pub(super) fn run(args: &RequestArgs, rep: Reporter) -> Result<(), CliError> {
    let bytes = encode(args)?;
    match &args.out {
        Some(path) => {
            std::fs::write(path, &bytes).map_err(|e| OutputError::Io { path: path.clone(), source: e })?;
            rep.say(format!("wrote {} bytes to {}", bytes.len(), path.display()));
        }
        None => {
            let mut out = std::io::stdout().lock();
            out.write_all(&bytes).and_then(|()| out.flush()).map_err(|e| CliError::Model {
                context: "writing the request to stdout".into(),
                message: e.to_string(),
                bad_input: false,
            })?;
        }
    }
    Ok(())
}

/// The encoded request for `args`.
fn encode(args: &RequestArgs) -> Result<Vec<u8>, CliError> {
    use prost::Message as _;
    let run = RunArgs { scenario: args.scenario.clone(), out: None, plot: None, seed: args.seed };
    let sc = load(&run)?;
    let bytes = match args.target {
        Target::Formation => {
            let call = formation::formation_call(&sc)?;
            formation::formation_wire(&call).map_err(|e| refused(&e))?.encode_to_vec()
        }
        Target::Gait => {
            let call = gait::gait_call(&sc)?;
            convert::gait_request_to_proto(&call).map_err(|e| refused(&e))?.encode_to_vec()
        }
        Target::Mission => {
            let call = gait::mission_call(&sc)?;
            convert::mission_request_to_proto(&call).map_err(|e| refused(&e))?.encode_to_vec()
        }
        Target::LeaveOneDroneOut => {
            return Err(CliError::Usage(
                "leave-one-drone-out is several tunings, not one request; use `formation`".into(),
            ));
        }
    };
    Ok(bytes)
}

/// A scenario value the wire cannot carry: bad input naming the wire field.
fn refused(e: &ConvertError) -> CliError {
    CliError::Usage(format!(
        "this scenario cannot go over the wire ({}: {}); run it in-process with `swarmgear tune`",
        e.field(),
        e.description()
    ))
}
