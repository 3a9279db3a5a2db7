//! The command-line tools of the OpenArm stack. The binaries in `src/bin`
//! are thin: parse, run, print, exit code.

pub mod can_cli;
pub mod kin_cli;
