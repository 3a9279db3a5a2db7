//! `openarm-console`: the operator console. See `openarm-console --help`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use operator_ui::{Console, ConsoleUi, Keymap, Link, Tab, keymap::DEFAULT_KEYMAP};

/// The OpenArm operator console: live arms, the node's mode and e-stop,
/// recording controls, health, and the policy's frame axes and gates.
///
/// It is a Zenoh client of the robot node (default tcp/127.0.0.1:7447) and
/// talks to the node, the collector and the policy only through it; it
/// starts before the node and waits for it. The mode shown is always the
/// one the node reports; a request shows "sent" until the node answers.
///
/// Keys (also from a foot pedal; --print-keymap shows them, --keymap FILE
/// changes them): Escape e-stop (also while typing), F1..F4 idle, hold,
/// teleop, autonomous, F12 reset e-stop, F5 start, F6 stop, F7 success,
/// F8 failure, F9 discard, F10 reset done, PageDown start/stop.
///
/// The layout, theme, task text and 3D view persist between runs
/// (~/.local/share/openarm-console/).
#[derive(Debug, Parser)]
#[command(name = "openarm-console", version)]
struct Args {
    /// The robot name (Zenoh key prefix), as the node was started with.
    #[arg(long, default_value = "openarm")]
    robot: String,
    /// The robot node's Zenoh endpoint.
    #[arg(long, default_value = openarm_transport::DEFAULT_NODE_ENDPOINT)]
    node: String,
    /// A Zenoh JSON5 configuration instead of --node (multi-machine setups).
    #[arg(long, conflicts_with = "node")]
    zenoh_config: Option<PathBuf>,
    /// The secure lab profile: this machine's identity directory (made by
    /// `openarm-node secure issue LAB NAME --role operator`). Connects over
    /// mutual TLS over QUIC; the node's endpoint must then be quic/… (the default
    /// becomes quic/127.0.0.1:7447).
    #[arg(long, env = "OPENARM_SECURE", value_name = "DIR", conflicts_with = "zenoh_config")]
    secure: Option<PathBuf>,
    /// Key bindings (TOML; --print-keymap prints the defaults to start from).
    #[arg(long)]
    keymap: Option<PathBuf>,
    /// Print the default keymap and exit.
    #[arg(long)]
    print_keymap: bool,
    /// Start on this tab: arms, cameras, policy or health.
    #[arg(long, value_parser = parse_tab)]
    tab: Option<Tab>,
    /// Theme for this run: dark or light.
    #[arg(long, value_parser = ["dark", "light"])]
    theme: Option<String>,
    /// Window size, WIDTHxHEIGHT in points.
    #[arg(long, default_value = "1280x800", value_parser = parse_size)]
    size: (f32, f32),
    /// Ignore (and do not overwrite) the saved settings.
    #[arg(long)]
    fresh: bool,
    /// Save a PNG of the window after --screenshot-after-secs, print what
    /// the console saw in that frame, and exit (documentation, CI). With
    /// --json: node/collector/policy alive, arms and cameras live (a
    /// message younger than 1 s), each camera's preview count and age, the
    /// inputs dropped and the longest gap between two frames.
    #[arg(long)]
    screenshot: Option<PathBuf>,
    /// Seconds after start for --screenshot.
    #[arg(long, value_parser = openarm_report::secs_arg, default_value_t = 8.0, requires = "screenshot")]
    screenshot_after_secs: f64,
    #[command(flatten)]
    common: openarm_report::CommonArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Publish synthetic policy telemetry (turning frames, moving gates) so
    /// the policy view can be seen without a policy node.
    SyntheticTelemetry {
        /// Messages per second.
        #[arg(long, default_value_t = 30.0)]
        rate_hz: f64,
        /// Stop after this long (default: until killed).
        #[arg(long, value_parser = openarm_report::secs_arg)]
        duration_secs: Option<f64>,
    },
}

fn parse_tab(s: &str) -> Result<Tab, String> {
    match s {
        "arms" => Ok(Tab::Arms),
        "cameras" => Ok(Tab::Cameras),
        "policy" => Ok(Tab::Policy),
        "health" => Ok(Tab::Health),
        other => Err(format!("unknown tab `{other}`: arms, cameras, policy or health")),
    }
}

fn parse_size(s: &str) -> Result<(f32, f32), String> {
    let bad = || format!("`{s}` is not WIDTHxHEIGHT (e.g. 1280x800)");
    let (w, h) = s.split_once('x').ok_or_else(bad)?;
    let w: f32 = w.trim().parse().map_err(|_| bad())?;
    let h: f32 = h.trim().parse().map_err(|_| bad())?;
    if !(200.0..=10000.0).contains(&w) || !(200.0..=10000.0).contains(&h) {
        return Err(format!("{s}: each side must be 200..10000"));
    }
    Ok((w, h))
}

fn zenoh_config(args: &Args) -> Result<openarm_transport::zenoh::Config> {
    Ok(match &args.zenoh_config {
        Some(path) => openarm_transport::config_from_file(path)?,
        None => openarm_transport::secure::connect_config(&args.node, args.secure.as_deref(), None)?,
    })
}

enum Shot {
    Waiting(Instant),
    /// Asked for; what the captured frame showed, and the slot the image lands in.
    Requested(Seen, Arc<Mutex<Option<Arc<egui::ColorImage>>>>),
    Done,
}

/// What the console showed in the frame a screenshot captures, taken as
/// that frame is drawn: the image arrives a frame later, and writing the
/// PNG takes a while (long enough, on a loaded machine, to make every
/// input look stale had they been judged after it).
struct Seen {
    json: serde_json::Map<String, serde_json::Value>,
    line: String,
}

struct App {
    ui: ConsoleUi,
    persist: bool,
    shot: Option<(PathBuf, Shot)>,
    failed: Arc<Mutex<Option<String>>>,
    /// --json: the screenshot's result as one JSON object.
    json: bool,
    /// When the previous frame began, and the longest gap between two
    /// frames so far (s): a stalled UI thread makes every input look stale.
    frame_at: Option<Instant>,
    longest_frame_gap_secs: f64,
}

/// Seconds rounded to the millisecond, for the JSON result.
fn ms_rounded(secs: f64) -> f64 {
    (secs * 1e3).round() / 1e3
}

impl App {
    /// What the frame just drawn shows.
    fn seen(&self, now: Instant) -> Seen {
        let c = &self.ui.console;
        let live = c
            .arms
            .iter()
            .filter(|a| a.latest.as_ref().is_some_and(|s| s.is_fresh(now)))
            .count();
        let cameras_live = c
            .cameras
            .values()
            .filter(|f| f.frame.as_ref().is_some_and(|s| s.is_fresh(now)))
            .count();
        let cameras = c.cameras.len();
        // Each camera's preview age and count: what a shot with a camera
        // not live says about why.
        let camera_previews: serde_json::Map<String, serde_json::Value> = c
            .cameras
            .iter()
            .map(|(name, f)| {
                let age = f.frame.as_ref().map(|s| ms_rounded(s.age_secs(now)));
                (
                    name.clone(),
                    serde_json::json!({"previews": f.previews, "age_secs": age}),
                )
            })
            .collect();
        let mode = c
            .mode
            .as_ref()
            .map_or("unknown", |m| openarm_msgs::ModeState::mode_name(m.msg.mode));
        let policy = match &c.telemetry {
            Some(t) if operator_ui::synthetic::is_synthetic(&t.msg) => "synthetic",
            Some(_) => "policy",
            None => "none",
        };
        let json = serde_json::Map::from_iter([
            ("node_alive".to_owned(), c.node_alive(now).into()),
            ("collector_alive".to_owned(), c.collector_alive(now).into()),
            ("policy_alive".to_owned(), c.policy_alive(now).into()),
            ("telemetry".to_owned(), policy.into()),
            ("arms_live".to_owned(), live.into()),
            ("arms".to_owned(), c.arms.len().into()),
            ("cameras_live".to_owned(), cameras_live.into()),
            ("cameras".to_owned(), cameras.into()),
            ("camera_previews".to_owned(), camera_previews.into()),
            ("inputs_dropped".to_owned(), c.inputs_dropped.into()),
            (
                "longest_frame_gap_secs".to_owned(),
                ms_rounded(self.longest_frame_gap_secs).into(),
            ),
            ("mode".to_owned(), mode.into()),
        ]);
        let line = format!(
            "node {}, collector {}, policy {}{}, arms live {live}/{}, cameras live {cameras_live}/{cameras}, mode {mode}",
            alive(c.node_alive(now)),
            alive(c.collector_alive(now)),
            alive(c.policy_alive(now)),
            match policy {
                "synthetic" => " (SYNTHETIC)",
                "policy" => " (a policy)",
                _ => "",
            },
            c.arms.len(),
        );
        Seen { json, line }
    }

    fn screenshot(&mut self, ctx: &egui::Context) {
        let seen = match &self.shot {
            Some((_, Shot::Waiting(at))) if Instant::now() >= *at => Some(self.seen(Instant::now())),
            _ => None,
        };
        let Some((path, shot)) = &mut self.shot else { return };
        match shot {
            Shot::Waiting(_) => 'request: {
                let Some(seen) = seen else { break 'request };
                let slot: Arc<Mutex<Option<Arc<egui::ColorImage>>>> = Arc::default();
                let sink = Arc::clone(&slot);
                let repaint = ctx.clone();
                ctx.request_screenshot(move |image| {
                    if let Ok(mut s) = sink.lock() {
                        *s = Some(image);
                    }
                    repaint.request_repaint();
                });
                *shot = Shot::Requested(seen, slot);
            }
            Shot::Requested(seen, slot) => {
                let image = slot.lock().ok().and_then(|mut s| s.take());
                if let Some(image) = image {
                    match operator_ui::screenshot::write_png(&image, path) {
                        Ok(()) if self.json => {
                            let mut json = std::mem::take(&mut seen.json);
                            json.insert("screenshot".into(), serde_json::json!(path));
                            json.insert("width_px".into(), image.size[0].into());
                            json.insert("height_px".into(), image.size[1].into());
                            println!("{}", serde_json::Value::Object(json));
                        }
                        Ok(()) => println!(
                            "screenshot {} ({}x{} px): {}",
                            path.display(),
                            image.size[0],
                            image.size[1],
                            seen.line
                        ),
                        Err(e) => {
                            if let Ok(mut f) = self.failed.lock() {
                                *f = Some(openarm_report::report(&e));
                            }
                        }
                    }
                    *shot = Shot::Done;
                    ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                }
            }
            Shot::Done => {}
        }
        ctx.request_repaint_after(Duration::from_millis(100));
    }
}

fn alive(b: bool) -> &'static str {
    if b { "alive" } else { "silent" }
}

impl eframe::App for App {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let now = Instant::now();
        if let Some(before) = self.frame_at.replace(now) {
            self.longest_frame_gap_secs = self.longest_frame_gap_secs.max((now - before).as_secs_f64());
        }
        self.ui.frame(ui);
        let ctx = ui.ctx().clone();
        self.screenshot(&ctx);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        if self.persist {
            operator_ui::save_settings(storage, &self.ui.settings);
        }
    }
}

fn run(args: Args) -> Result<ExitCode> {
    if args.print_keymap {
        print!("{DEFAULT_KEYMAP}");
        return Ok(ExitCode::SUCCESS);
    }
    openarm_msgs::keys::RobotKeys::new(&args.robot).context("--robot")?;
    if let Some(Command::SyntheticTelemetry { rate_hz, duration_secs }) = &args.command {
        return synthetic(&args, *rate_hz, *duration_secs);
    }
    let keymap = match &args.keymap {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
            Keymap::from_toml(&text).with_context(|| format!("{} is not a valid keymap", path.display()))?
        }
        None => Keymap::default(),
    };
    let config = zenoh_config(&args)?;
    let endpoint = match &args.zenoh_config {
        Some(p) => p.display().to_string(),
        None => args.node.clone(),
    };
    let failed: Arc<Mutex<Option<String>>> = Arc::default();
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title(format!("OpenArm console: {}", args.robot))
            .with_inner_size([args.size.0, args.size.1])
            .with_min_inner_size([800.0, 600.0]),
        persist_window: !args.fresh && args.screenshot.is_none(),
        ..Default::default()
    };
    let persist = !args.fresh && args.screenshot.is_none();
    let app_failed = Arc::clone(&failed);
    let result = eframe::run_native(
        operator_ui::APP_ID,
        options,
        Box::new(move |cc| {
            let mut settings = if persist {
                operator_ui::load_settings(cc.storage)
            } else {
                operator_ui::Settings::default()
            };
            if let Some(tab) = args.tab {
                settings.tab = tab;
            }
            if let Some(theme) = &args.theme {
                settings.dark = theme == "dark";
            }
            let ctx = cc.egui_ctx.clone();
            // Wake the UI when messages arrive, at most ~50 times a second.
            let wake: operator_ui::link::Wake = Arc::new(move || ctx.request_repaint_after(Duration::from_millis(20)));
            let link = Link::start(config, &args.robot, wake)?;
            let console = Console::new(&args.robot, &endpoint, Instant::now());
            let shot = args.screenshot.clone().map(|p| {
                (
                    p,
                    Shot::Waiting(Instant::now() + Duration::from_secs_f64(args.screenshot_after_secs.max(0.0))),
                )
            });
            Ok(Box::new(App {
                ui: ConsoleUi::new(console, Some(link), settings, keymap),
                persist,
                shot,
                failed: app_failed,
                json: args.common.json,
                frame_at: None,
                longest_frame_gap_secs: 0.0,
            }))
        }),
    );
    if let Err(e) = result {
        bail!(
            "cannot open the console window: {e} (it needs an X11 display with OpenGL: set DISPLAY, or run under Xvfb as scripts/console-screenshot.sh does)"
        );
    }
    if let Some(e) = failed.lock().ok().and_then(|mut f| f.take()) {
        bail!("{e}");
    }
    Ok(ExitCode::SUCCESS)
}

fn synthetic(args: &Args, rate_hz: f64, duration_secs: Option<f64>) -> Result<ExitCode> {
    if !(rate_hz.is_finite() && (0.1..=1000.0).contains(&rate_hz)) {
        bail!("--rate-hz {rate_hz}: give 0.1..1000");
    }
    let keys = openarm_msgs::keys::RobotKeys::new(&args.robot)?;
    let config = zenoh_config(args)?;
    // Opening waits for the node (it may start after this); say so.
    match &args.zenoh_config {
        Some(path) => tracing::info!(
            "synthetic telemetry: connecting with the Zenoh configuration {}",
            path.display()
        ),
        None => tracing::info!(
            "synthetic telemetry: connecting to the robot node at {} (waiting for it to start)",
            args.node
        ),
    }
    let session = openarm_transport::Session::open(config)?;
    let publisher = session.publisher::<openarm_msgs::PolicyTelemetry>(&keys.policy_telemetry(), false)?;
    tracing::info!(
        "publishing synthetic policy telemetry on {} at {rate_hz} Hz",
        publisher.key()
    );
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let start = Instant::now();
    let mut next = start;
    for chunk in 0u64.. {
        let t = start.elapsed().as_secs_f64();
        if duration_secs.is_some_and(|d| t >= d) {
            break;
        }
        let mut msg = operator_ui::synthetic::telemetry(t, chunk);
        msg.header = operator_ui::model::now_header();
        publisher.put(&msg)?;
        next += period;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    let args: Args = openarm_report::parse_args();
    if let Err(code) = args.common.init_logging("openarm-console") {
        return code;
    }
    let output = args.common.output();
    match run(args) {
        Ok(code) => code,
        Err(e) => output.fail("openarm-console: ", e.as_ref(), 1),
    }
}
