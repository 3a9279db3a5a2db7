//! The command-line tools of the OpenArm stack. The binaries in `src/bin`
//! are thin: parse, run, print, exit code.

pub mod can_cli;
pub mod kin_cli;

/// An error and its causes for the terminal, each cause once (library
/// errors already quote their source in their own message).
pub fn report(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}
