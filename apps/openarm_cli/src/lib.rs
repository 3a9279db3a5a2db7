//! The command-line tools of the OpenArm stack. The binaries in `src/bin`
//! are thin: parse, run, print, exit code.

pub mod can_cli;
pub mod kin_cli;

/// An error and its causes for the terminal, each cause once.
pub fn report(e: &anyhow::Error) -> String {
    openarm_report::report(e.as_ref())
}
