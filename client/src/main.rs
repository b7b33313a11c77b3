//! The `swarmgear` binary: parse the command line, run it, print the whole error chain and exit
//! with the code that classifies the failure (see `swarmgear --help`).

use std::process::ExitCode;

use clap::Parser;
use swarmgear_client::cli::{self, Cli, exit};

fn main() -> ExitCode {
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
