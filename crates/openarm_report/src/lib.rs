//! # openarm_report
//!
//! What the stack's command-line tools share at their edge.
//!
//! [`report`]: the one-line error report every binary prints: the error,
//! then each cause once. Library errors often quote their source in their
//! own message already; a cause whose text is already in the line is not
//! repeated.
//!
//! [`Output`]: `--json` or text results, and `{"error": …, "exit_code": N}`
//! for a failure under `--json`.
//!
//! [`logging`]: the one log subscriber of a binary (`--log-format`,
//! `RUST_LOG`).
//!
//! [`secs_arg`]: the check of every `--…-secs` argument, so that `nan`,
//! `inf` or `1e30` is refused with the argument's name instead of panicking
//! where it becomes a `Duration`.
//!
//! ```
//! let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
//! assert_eq!(openarm_report::report(&io), "no such file");
//! ```

use std::error::Error;
use std::process::ExitCode;

pub mod logging;

/// The options every binary of the stack takes: `--json` and
/// `--log-format`. Flatten it into the binary's clap arguments.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct CommonArgs {
    /// Print each result as one JSON object on stdout (a stream: one per
    /// line); a failure too, as {"error": "...", "exit_code": N}.
    #[arg(long, global = true)]
    pub json: bool,
    /// How the log on stderr is written: text (a line per event) or json
    /// (an object per line). Filter it with RUST_LOG (e.g. debug, or
    /// warn,openarm_can=debug).
    #[arg(long, global = true, value_name = "FORMAT", default_value_t = logging::LogFormat::Text)]
    pub log_format: logging::LogFormat,
}

impl CommonArgs {
    /// How results are printed.
    pub fn output(&self) -> Output {
        Output::from_flag(self.json)
    }

    /// Set up the log (see [`logging::init`]): first thing in `main`.
    /// On failure, reports it the way results go and returns the exit code
    /// (2, a usage error).
    pub fn init_logging(&self, program: &'static str) -> Result<(), ExitCode> {
        logging::init(program, self.log_format).map_err(|e| self.output().fail(&format!("{program}: error: "), &e, 2))
    }
}

/// How a binary prints its results: text for a person, or `--json`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Output {
    /// Lines for a person.
    #[default]
    Text,
    /// One JSON object per result on stdout (JSON lines for a stream).
    Json,
}

impl Output {
    /// `--json` given or not.
    pub fn from_flag(json: bool) -> Self {
        if json { Self::Json } else { Self::Text }
    }

    /// Whether results are JSON.
    pub fn is_json(self) -> bool {
        self == Self::Json
    }

    /// Print one result: `value` as one line of JSON, or `text` (nothing
    /// when empty).
    pub fn result(self, value: &serde_json::Value, text: impl FnOnce() -> String) {
        match self {
            Self::Json => println!("{value}"),
            Self::Text => {
                let text = text();
                if !text.is_empty() {
                    println!("{text}");
                }
            }
        }
    }

    /// End the process on an error: `{"error": "…", "exit_code": N}` on
    /// stdout with `--json` (where a script reads the results), else
    /// `{prefix}{report}` on stderr. Returns the exit code.
    pub fn fail(self, prefix: &str, e: &(dyn Error + 'static), exit_code: u8) -> ExitCode {
        match self {
            Self::Json => println!("{}", error_json(e, exit_code)),
            Self::Text => eprintln!("{prefix}{}", report(e)),
        }
        ExitCode::from(exit_code)
    }
}

/// Parse the command line of a binary: as `P::parse()`, except that a
/// usage error on a command line that asks for `--json` is printed as
/// `{"error": "...", "exit_code": 2}` on stdout (where a script reads the
/// results) instead of clap's text on stderr. `--help` and `--version`
/// print as usual.
pub fn parse_args<P: clap::Parser>() -> P {
    match P::try_parse() {
        Ok(args) => args,
        Err(e) if e.use_stderr() && std::env::args_os().any(|a| a == "--json") => {
            let text = e.to_string();
            // clap's text: "error: <what>\n\n<usage>"; the first line is the error.
            let first = text.lines().next().unwrap_or_default();
            let message = first.strip_prefix("error: ").unwrap_or(first);
            println!(
                "{}",
                serde_json::json!({ "error": message, "exit_code": e.exit_code() })
            );
            std::process::exit(e.exit_code());
        }
        Err(e) => e.exit(),
    }
}

/// `{"error": report(e), "exit_code": exit_code}`.
pub fn error_json(e: &(dyn Error + 'static), exit_code: u8) -> serde_json::Value {
    serde_json::json!({ "error": report(e), "exit_code": exit_code })
}

/// `error: cause: cause ...`, each text once.
pub fn report(e: &(dyn Error + 'static)) -> String {
    let mut out = String::new();
    let mut next: Option<&(dyn Error + 'static)> = Some(e);
    while let Some(cause) = next {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
        next = cause.source();
    }
    out
}

/// The longest duration an argument may give: 10 years, far beyond any
/// session and far inside what `Duration` holds.
pub const MAX_ARG_SECS: f64 = 10.0 * 365.25 * 86_400.0;

/// A duration argument in seconds: a finite number in `0..=MAX_ARG_SECS`.
/// For clap: `#[arg(long, value_parser = openarm_report::secs_arg)]`.
///
/// ```
/// assert_eq!(openarm_report::secs_arg("2.5"), Ok(2.5));
/// assert!(openarm_report::secs_arg("nan").is_err());
/// ```
pub fn secs_arg(text: &str) -> Result<f64, String> {
    let secs: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a number of seconds (e.g. 2.5)"))?;
    if secs.is_finite() && (0.0..=MAX_ARG_SECS).contains(&secs) {
        Ok(secs)
    } else {
        Err(format!(
            "`{text}`: give a finite number of seconds, 0 to {MAX_ARG_SECS} (10 years)"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_arguments_are_finite_and_fit_a_duration() {
        assert_eq!(secs_arg("0"), Ok(0.0));
        assert_eq!(secs_arg(" 1.5 "), Ok(1.5));
        assert_eq!(secs_arg("3e2"), Ok(300.0));
        for bad in ["nan", "NaN", "inf", "-inf", "-0.5", "1e30", "", "five", "2s"] {
            let e = secs_arg(bad).expect_err(bad);
            assert!(e.contains(&format!("`{bad}`")), "{bad}: {e}");
        }
        // The largest accepted value still converts to a Duration.
        let max = secs_arg(&MAX_ARG_SECS.to_string());
        assert_eq!(max, Ok(MAX_ARG_SECS));
        assert!(std::time::Duration::try_from_secs_f64(MAX_ARG_SECS).is_ok());
    }

    #[derive(Debug)]
    struct Outer(std::io::Error, &'static str);
    impl std::fmt::Display for Outer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(self.1)
        }
    }
    impl Error for Outer {
        fn source(&self) -> Option<&(dyn Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn json_errors_name_the_error_and_the_exit_code() {
        let e = Outer(std::io::Error::other("disk full"), "cannot write x");
        let v = error_json(&e, 3);
        assert_eq!(v["error"], "cannot write x: disk full");
        assert_eq!(v["exit_code"], 3);
        assert_eq!(Output::from_flag(true), Output::Json);
        assert!(!Output::from_flag(false).is_json());
    }

    #[test]
    fn each_cause_once() {
        let inner = || std::io::Error::other("disk full");
        assert_eq!(report(&Outer(inner(), "cannot write x")), "cannot write x: disk full");
        // A message that already quotes its source is not repeated.
        assert_eq!(
            report(&Outer(inner(), "cannot write x: disk full")),
            "cannot write x: disk full"
        );
    }
}
