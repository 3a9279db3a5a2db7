//! `openarm-can`: see `openarm-can --help`.

use std::process::ExitCode;

use clap::Parser;
use openarm_cli::can_cli::{Cli, run};

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(out) => {
            if !out.is_empty() {
                println!("{out}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {}", openarm_cli::report(&e));
            ExitCode::FAILURE
        }
    }
}
