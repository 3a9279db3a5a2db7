//! The one log subscriber of a binary.
//!
//! Libraries of the stack emit [`tracing`] events with fields (`arm`,
//! `motor`, `can_id`, `episode`, …) and never print. Each binary calls
//! [`init`] once, first thing, with the `--log-format` it was given:
//!
//! - [`LogFormat::Text`] (the default): one line per event on stderr,
//!   `program: message`, `warning:` / `error:` after the program's name for
//!   those levels, and the event's target in brackets when it comes from
//!   outside the stack (zenoh, …). The line is the event's message alone
//!   (what a person needs is in it), so the lines scripts and tests read
//!   (`openarm-node: mode teleop: request 3 accepted`) do not change when
//!   an event gains a field.
//! - [`LogFormat::Json`]: one JSON object per event on stderr, with
//!   `timestamp`, `level`, `target` and the event's fields flattened
//!   (`message`, `mode`, `episode`, …), for a log shipper.
//!
//! `RUST_LOG` filters as usual (`RUST_LOG=debug`,
//! `RUST_LOG=info,openarm_can=debug`); without it, the stack logs at
//! `info`, its dependencies at `warn` and zenoh at `error`. A `RUST_LOG` that does not parse
//! is refused with the reason instead of being ignored.

use std::fmt;
use std::str::FromStr;

use tracing::{Event, Level, Subscriber};
use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields, MakeWriter};
use tracing_subscriber::registry::LookupSpan;

/// The crates of the stack (target prefixes): their events show without a
/// target, and log at info by default.
const OWN_TARGETS: &[&str] = &[
    "openarm",
    "robot_node",
    "collector",
    "policy",
    "operator_ui",
    "camera",
    "mcf_proto",
    "session_tests",
];

/// Without `RUST_LOG`: the stack at info, its dependencies at warn, zenoh
/// at error (its warnings repeat what the stack reports, e.g. a connect
/// timeout).
pub fn default_filter() -> String {
    let own: Vec<String> = OWN_TARGETS.iter().map(|t| format!("{t}=info")).collect();
    format!("warn,zenoh=error,{}", own.join(","))
}

/// How a binary writes its log (its `--log-format`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LogFormat {
    /// `program: message`, a line per event (the fields go to the JSON log).
    #[default]
    Text,
    /// A JSON object per line.
    Json,
}

impl FromStr for LogFormat {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "text" => Ok(Self::Text),
            "json" => Ok(Self::Json),
            other => Err(format!("`{other}` is not a log format: give text or json")),
        }
    }
}

impl fmt::Display for LogFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Text => "text",
            Self::Json => "json",
        })
    }
}

/// Why the subscriber could not be set up.
#[derive(Debug)]
pub struct LogInitError(String);

impl fmt::Display for LogInitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for LogInitError {}

/// The filter: `RUST_LOG` when set, else [`default_filter`].
fn filter() -> Result<EnvFilter, LogInitError> {
    match std::env::var("RUST_LOG") {
        Ok(spec) if !spec.trim().is_empty() => EnvFilter::builder().parse(&spec).map_err(|e| {
            LogInitError(format!(
                "RUST_LOG=`{spec}` does not parse ({e}): give directives such as info or warn,openarm_can=debug"
            ))
        }),
        _ => Ok(EnvFilter::new(default_filter())),
    }
}

/// Set up the process's subscriber, writing to stderr. Call once, first
/// thing in `main`; a second call fails.
pub fn init(program: &'static str, format: LogFormat) -> Result<(), LogInitError> {
    tracing::subscriber::set_global_default(subscriber(program, format, filter()?, std::io::stderr))
        .map_err(|e| LogInitError(format!("cannot set up the log: {e}")))
}

/// The subscriber [`init`] installs, writing to `writer`.
fn subscriber<W>(
    program: &'static str,
    format: LogFormat,
    filter: EnvFilter,
    writer: W,
) -> Box<dyn Subscriber + Send + Sync>
where
    W: for<'a> MakeWriter<'a> + Send + Sync + 'static,
{
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(writer);
    match format {
        LogFormat::Text => Box::new(builder.with_ansi(false).event_format(TextLine { program }).finish()),
        LogFormat::Json => Box::new(
            builder
                .json()
                .flatten_event(true)
                .with_current_span(false)
                .with_span_list(false)
                .finish(),
        ),
    }
}

/// `program: [warning: |error: ]message [target]`.
#[derive(Debug)]
struct TextLine {
    program: &'static str,
}

/// The `message` field of an event (the text line shows it alone; the
/// other fields are for the JSON log).
struct Message(String);

impl tracing::field::Visit for Message {
    fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        }
    }

    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn fmt::Debug) {
        if field.name() == "message" {
            use fmt::Write;
            write!(self.0, "{value:?}").ok();
        }
    }
}

impl<S, N> FormatEvent<S, N> for TextLine
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(&self, _ctx: &FmtContext<'_, S, N>, mut writer: Writer<'_>, event: &Event<'_>) -> fmt::Result {
        write!(writer, "{}: ", self.program)?;
        match *event.metadata().level() {
            Level::ERROR => write!(writer, "error: ")?,
            Level::WARN => write!(writer, "warning: ")?,
            Level::DEBUG => write!(writer, "debug: ")?,
            Level::TRACE => write!(writer, "trace: ")?,
            Level::INFO => {}
        }
        let mut message = Message(String::new());
        event.record(&mut message);
        writer.write_str(&message.0)?;
        let target = event.metadata().target();
        if !OWN_TARGETS.iter().any(|own| target.starts_with(own)) {
            write!(writer, " [{target}]")?;
        }
        writeln!(writer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_parse_and_name_themselves() {
        for f in [LogFormat::Text, LogFormat::Json] {
            assert_eq!(f.to_string().parse::<LogFormat>(), Ok(f));
        }
        assert_eq!(" JSON ".parse::<LogFormat>(), Ok(LogFormat::Json));
        let e = "yaml".parse::<LogFormat>().expect_err("yaml");
        assert!(e.contains("`yaml`") && e.contains("text or json"), "{e}");
    }

    #[test]
    fn the_default_filter_parses() {
        assert!(EnvFilter::builder().parse(default_filter()).is_ok());
    }

    /// A writer the test reads back.
    #[derive(Clone, Default)]
    struct Buffer(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

    impl std::io::Write for Buffer {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().expect("buffer").extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl<'a> MakeWriter<'a> for Buffer {
        type Writer = Self;
        fn make_writer(&'a self) -> Self {
            self.clone()
        }
    }

    fn logged(format: LogFormat) -> Vec<String> {
        let buffer = Buffer::default();
        let sub = subscriber("openarm-node", format, EnvFilter::new(default_filter()), buffer.clone());
        tracing::subscriber::with_default(sub, || {
            tracing::info!(target: "robot_node::runtime", "mode teleop: request 3 accepted");
            tracing::warn!(target: "collector::recorder", episode = 4, "the disk is full");
            tracing::info!(target: "mcap::write", "a dependency's info is filtered out");
            tracing::warn!(target: "mcap::write", "a chunk is large");
            tracing::warn!(target: "zenoh_transport", "zenoh's warnings are filtered out");
            tracing::error!(target: "zenoh_transport", "link lost");
            tracing::debug!(target: "robot_node::runtime", "debug is off by default");
        });
        let text = String::from_utf8(buffer.0.lock().expect("buffer").clone()).expect("utf-8");
        text.lines().map(str::to_owned).collect()
    }

    #[test]
    fn text_lines_are_the_message_after_the_program() {
        assert_eq!(
            logged(LogFormat::Text),
            [
                "openarm-node: mode teleop: request 3 accepted",
                "openarm-node: warning: the disk is full",
                "openarm-node: warning: a chunk is large [mcap::write]",
                "openarm-node: error: link lost [zenoh_transport]",
            ]
        );
    }

    #[test]
    fn json_lines_carry_level_target_and_fields() {
        let lines = logged(LogFormat::Json);
        assert_eq!(lines.len(), 4, "{lines:?}");
        let v: Vec<serde_json::Value> = lines.iter().map(|l| serde_json::from_str(l).expect(l)).collect();
        assert_eq!(v[0]["message"], "mode teleop: request 3 accepted");
        assert_eq!(v[0]["level"], "INFO");
        assert_eq!(v[0]["target"], "robot_node::runtime");
        assert_eq!(v[1]["episode"], 4);
        assert_eq!(v[1]["level"], "WARN");
        assert_eq!(v[2]["target"], "mcap::write");
        assert_eq!(
            (&v[3]["target"], &v[3]["level"]),
            (&"zenoh_transport".into(), &"ERROR".into())
        );
        assert!(v.iter().all(|e| e["timestamp"].is_string()));
    }
}
