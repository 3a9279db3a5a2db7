//! `openarm-can`: see `openarm-can --help`.

use std::process::ExitCode;

use openarm_cli::can_cli::{Cli, run};

fn main() -> ExitCode {
    let cli: Cli = openarm_report::parse_args();
    if let Err(code) = cli.common.init_logging("openarm-can") {
        return code;
    }
    match run(&cli) {
        Ok(out) => {
            if !out.is_empty() {
                println!("{out}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => cli.common.output().fail("error: ", e.as_ref(), 1),
    }
}
