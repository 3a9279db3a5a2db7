//! # openarm_report
//!
//! The one-line error report every binary of the stack prints: the error,
//! then each cause once. Library errors often quote their source in their
//! own message already; a cause whose text is already in the line is not
//! repeated.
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

#[cfg(test)]
mod tests {
    use super::*;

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
