//! `openarm-kin`: see `openarm-kin --help`.

use std::process::ExitCode;

use clap::Parser;
use openarm_cli::kin_cli::{Cli, run};

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok((out, ok)) => {
            println!("{out}");
            // An IK target that was not reached exits with 3, so scripts notice.
            if ok { ExitCode::SUCCESS } else { ExitCode::from(3) }
        }
        Err(e) => {
            eprintln!("error: {}", openarm_cli::report(&e));
            ExitCode::FAILURE
        }
    }
}
