//! The `swarmgear` binary: parse the command line, run it, print the whole error chain and exit
//! with the code that classifies the failure (see `swarmgear --help`).

use std::process::ExitCode;

use clap::Parser;
use swarmgear_client::cli::{self, Cli, exit};
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    // Warnings of the code the CLI runs in process (a --server replica that does not answer, a
    // study store retrying) reach stderr; RUST_LOG chooses more or less, as for the server.
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn"));
    tracing_subscriber::fmt().with_writer(std::io::stderr).with_env_filter(filter).init();
    let parsed = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { exit::BAD_INPUT } else { exit::OK };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match cli::run(parsed) {
        Ok(()) => ExitCode::from(exit::OK),
        Err(e) => {
            let code = e.exit_code();
            let err = anyhow::Error::new(e);
            eprintln!("error: {err:#}");
            ExitCode::from(code)
        }
    }
}
