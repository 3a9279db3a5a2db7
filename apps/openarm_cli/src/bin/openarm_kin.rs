//! `openarm-kin`: see `openarm-kin --help`.

use std::process::ExitCode;

use openarm_cli::kin_cli::{Cli, run};

fn main() -> ExitCode {
    let cli: Cli = openarm_report::parse_args();
    if let Err(code) = cli.common.init_logging("openarm-kin") {
        return code;
    }
    match run(&cli) {
        Ok((out, ok)) => {
            println!("{out}");
            // An IK target that was not reached exits with 3, so scripts notice.
            if ok { ExitCode::SUCCESS } else { ExitCode::from(3) }
        }
        Err(e) => cli.common.output().fail("error: ", e.as_ref(), 1),
    }
}
