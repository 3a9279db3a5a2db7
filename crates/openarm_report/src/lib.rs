//! # openarm_report
//!
//! What the stack's command-line tools share at their edge.
//!
//! [`report`]: the one-line error report every binary prints: the error,
//! then each cause once. Library errors often quote their source in their
//! own message already; a cause whose text is already in the line is not
//! repeated.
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
