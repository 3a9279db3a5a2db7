//! The console's Zenoh side, off the UI thread.
//!
//! One thread opens the client session (it waits for the node as long as it
//! takes), declares the subscriptions and then publishes what the UI hands
//! it; a second one asks the node for its `NodeInfo` until it answers (and
//! again now and then, to notice a restarted node). Zenoh callbacks decode,
//! decimate the 1 kHz arm states to [`ARM_STATE_FORWARD_HZ`] and `try_send`
//! into a bounded queue: they never block, and a full queue is counted, not
//! waited for. The UI drains the queue once per frame ([`Link::poll`]).
//!
//! Camera images are decimated to [`CAMERA_PREVIEW_HZ`] per camera in the
//! callback and handed (`try_send`, never waiting) to a decoder thread that
//! decodes the JPEG and scales it to at most [`CAMERA_PREVIEW_WIDTH_PX`]
//! wide: the UI thread only uploads a texture.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, SyncSender, TryRecvError, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use openarm_msgs::keys::{ARMS, RobotKeys};
use openarm_msgs::{
    ArmState, CameraStatus, CollectorState, CompressedImage, EpisodeCommand, Health, ModeRequest, ModeState,
    PolicyTask, PolicyTelemetry,
};
use openarm_transport::{Session, Subscription, TransportError};

use crate::model::{CameraFrame, Console, Incoming, Outgoing};

/// Arm states handed to the UI per arm and second (the node publishes at up
/// to 1 kHz; the plots keep 50 Hz).
pub const ARM_STATE_FORWARD_HZ: f64 = 100.0;
/// Camera previews handed to the UI per camera and second.
pub const CAMERA_PREVIEW_HZ: f64 = 10.0;
/// Previews are scaled down (by whole factors) to at most this width.
pub const CAMERA_PREVIEW_WIDTH_PX: u32 = 400;
/// Incoming messages queued for the UI at most.
const QUEUE: usize = 8192;
/// At most this many messages are applied per frame, so a backlog never freezes a frame.
const PER_POLL: usize = 4096;

/// Something to call when a message arrives (the UI's repaint request).
pub type Wake = Arc<dyn Fn() + Send + Sync>;

/// The running link.
pub struct Link {
    incoming: Receiver<(Incoming, Instant)>,
    outgoing: Sender<Outgoing>,
    dropped: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("dropped", &self.dropped.load(Ordering::Relaxed))
            .finish()
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

#[derive(Clone)]
struct Inbox {
    tx: SyncSender<(Incoming, Instant)>,
    dropped: Arc<AtomicU64>,
    wake: Wake,
}

impl Inbox {
    fn put(&self, incoming: Incoming) {
        match self.tx.try_send((incoming, Instant::now())) {
            Ok(()) => (self.wake)(),
            Err(TrySendError::Full(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => {}
        }
    }
}

/// Why the link could not start (Zenoh's own failures arrive later, as
/// [`Incoming::LinkFailed`]: opening waits for the node).
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The robot name is not a key chunk.
    #[error(transparent)]
    Robot(#[from] openarm_msgs::keys::InvalidRobotName),
    /// The link's thread could not be started.
    #[error("cannot start the console's Zenoh thread: {0}")]
    Thread(#[source] std::io::Error),
}

impl Link {
    /// Start the link for robot `robot` with the Zenoh configuration
    /// `config` (a client of the node). Returns at once.
    pub fn start(config: openarm_transport::zenoh::Config, robot: &str, wake: Wake) -> Result<Self, LinkError> {
        let keys = RobotKeys::new(robot)?;
        let (tx, incoming) = std::sync::mpsc::sync_channel(QUEUE);
        let (outgoing, commands) = std::sync::mpsc::channel();
        let dropped = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let inbox = Inbox {
            tx,
            dropped: Arc::clone(&dropped),
            wake,
        };
        let stop_flag = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("console-zenoh".into())
            .spawn(move || run(config, keys, inbox, commands, stop_flag))
            .map_err(LinkError::Thread)?;
        Ok(Self {
            incoming,
            outgoing,
            dropped,
            stop,
        })
    }

    /// Apply everything that arrived to `console` (bounded per call) and
    /// send its outbox.
    pub fn poll(&self, console: &mut Console) {
        for _ in 0..PER_POLL {
            match self.incoming.try_recv() {
                Ok((incoming, at)) => console.apply(incoming, at),
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => break,
            }
        }
        console.inputs_dropped = self.dropped.load(Ordering::Relaxed);
        for message in console.take_outbox() {
            // The thread only ends with the link.
            self.outgoing.send(message).ok();
        }
    }
}

fn run(
    config: openarm_transport::zenoh::Config,
    keys: RobotKeys,
    inbox: Inbox,
    commands: Receiver<Outgoing>,
    stop: Arc<AtomicBool>,
) {
    let session = match Session::open(config) {
        Ok(s) => s,
        Err(e) => {
            inbox.put(Incoming::LinkFailed(openarm_report::report(&e)));
            return;
        }
    };
    let declared = declare(&session, &keys, &inbox);
    let (_subscriptions, mode_pub, episode_pub, task_pub) = match declared {
        Ok(d) => d,
        Err(e) => {
            inbox.put(Incoming::LinkFailed(openarm_report::report(&e)));
            return;
        }
    };
    inbox.put(Incoming::Connected);
    {
        let session = session.clone();
        let key = keys.node_info();
        let inbox = inbox.clone();
        let stop = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("console-node-info".into())
            .spawn(move || ask_node_info(&session, &key, &inbox, &stop))
            .ok();
    }
    while !stop.load(Ordering::SeqCst) {
        match commands.recv_timeout(Duration::from_millis(200)) {
            Ok(Outgoing::Mode(m)) => {
                if let Err(e) = mode_pub.put(&m) {
                    inbox.put(Incoming::SendFailed(openarm_report::report(&e)));
                }
            }
            Ok(Outgoing::Episode(c)) => {
                if let Err(e) = episode_pub.put(&c) {
                    inbox.put(Incoming::SendFailed(openarm_report::report(&e)));
                }
            }
            Ok(Outgoing::Task(t)) => {
                if let Err(e) = task_pub.put(&t) {
                    inbox.put(Incoming::SendFailed(openarm_report::report(&e)));
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
}

type Declared = (
    Vec<Subscription>,
    openarm_transport::Publisher<ModeRequest>,
    openarm_transport::Publisher<EpisodeCommand>,
    openarm_transport::Publisher<PolicyTask>,
);

fn declare(session: &Session, keys: &RobotKeys, inbox: &Inbox) -> Result<Declared, TransportError> {
    fn forward<M>(
        inbox: &Inbox,
        wrap: fn(M) -> Incoming,
    ) -> impl Fn(&str, Result<M, openarm_msgs::DecodeError>) + use<M>
    where
        M: Send + 'static,
    {
        let inbox = inbox.clone();
        move |key, m| match m {
            Ok(m) => inbox.put(wrap(m)),
            Err(e) => inbox.put(Incoming::Undecodable {
                key: key.to_owned(),
                error: e.to_string(),
            }),
        }
    }
    let mut subs = Vec::new();
    // Arm states: decimated per arm before they reach the queue.
    let last: Arc<Mutex<Vec<Option<Instant>>>> = Arc::new(Mutex::new(vec![None; ARMS.len()]));
    let period = Duration::from_secs_f64(1.0 / ARM_STATE_FORWARD_HZ);
    let arm_inbox = inbox.clone();
    subs.push(
        session.subscribe::<ArmState, _>(&keys.all_arm_states(), move |key, m| match m {
            Ok(state) => {
                let Some(k) = ARMS.iter().position(|a| *a == state.header.frame_id) else {
                    return;
                };
                let now = Instant::now();
                let due = {
                    let Ok(mut last) = last.lock() else { return };
                    let due = last[k].is_none_or(|t| now.saturating_duration_since(t) >= period);
                    if due {
                        last[k] = Some(now);
                    }
                    due
                };
                if due {
                    arm_inbox.put(Incoming::ArmState(Box::new(state)));
                }
            }
            Err(e) => arm_inbox.put(Incoming::Undecodable {
                key: key.to_owned(),
                error: e.to_string(),
            }),
        })?,
    );
    subs.push(
        session.subscribe::<ModeState, _>(&keys.mode_state(), forward(inbox, |m| Incoming::ModeState(Box::new(m))))?,
    );
    subs.push(session.subscribe::<CameraStatus, _>(
        &keys.camera_status("*"),
        forward(inbox, |m| Incoming::CameraStatus(Box::new(m))),
    )?);
    subs.push(camera_previews(session, keys, inbox)?);
    subs.push(session.subscribe::<Health, _>(&keys.health(), forward(inbox, |m| Incoming::Health(Box::new(m))))?);
    subs.push(session.subscribe::<CollectorState, _>(
        &keys.collector_state(),
        forward(inbox, |m| Incoming::Collector(Box::new(m))),
    )?);
    subs.push(session.subscribe::<PolicyTelemetry, _>(
        &keys.policy_telemetry(),
        forward(inbox, |m| Incoming::Telemetry(Box::new(m))),
    )?);
    let mode_pub = session.publisher::<ModeRequest>(&keys.mode_request(), true)?;
    let episode_pub = session.publisher::<EpisodeCommand>(&keys.collector_control(), true)?;
    let task_pub = session.publisher::<PolicyTask>(&keys.policy_task(), true)?;
    Ok((subs, mode_pub, episode_pub, task_pub))
}

/// Ask for `NodeInfo` every second until the node answers, then every 10 s.
fn ask_node_info(session: &Session, key: &str, inbox: &Inbox, stop: &AtomicBool) {
    let mut next = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        if Instant::now() >= next {
            let known = match session.get::<openarm_msgs::NodeInfo>(key, Duration::from_secs(1)) {
                Ok(info) => {
                    inbox.put(Incoming::NodeInfo(Box::new(info)));
                    true
                }
                Err(_) => false,
            };
            next = Instant::now() + Duration::from_secs(if known { 10 } else { 1 });
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The latest undecoded image of each camera, waiting for the decoder.
type Pending = Arc<(
    Mutex<std::collections::BTreeMap<String, (Vec<u8>, u64)>>,
    std::sync::Condvar,
)>;

/// The cameras' images: decimated here, decoded on a thread of their own.
/// Each camera has one slot that a newer image overwrites, and the decoder
/// takes the cameras in turn: a busy decoder shows older previews less
/// often, never one camera's at the expense of another's.
fn camera_previews(session: &Session, keys: &RobotKeys, inbox: &Inbox) -> Result<Subscription, TransportError> {
    let pending: Pending = Arc::default();
    {
        let inbox = inbox.clone();
        let pending = Arc::clone(&pending);
        std::thread::Builder::new()
            .name("console-jpeg".into())
            .spawn(move || {
                let mut last_served = String::new();
                loop {
                    let next = {
                        let Ok(mut slots) = pending.0.lock() else { return };
                        while slots.is_empty() {
                            slots = match pending.1.wait(slots) {
                                Ok(s) => s,
                                Err(_) => return,
                            };
                        }
                        // The first camera after the one served last (round robin).
                        let name = slots
                            .range::<String, _>((std::ops::Bound::Excluded(&last_served), std::ops::Bound::Unbounded))
                            .next()
                            .or_else(|| slots.iter().next())
                            .map(|(k, _)| k.clone());
                        name.and_then(|n| slots.remove(&n).map(|v| (n, v)))
                    };
                    let Some((camera, (bytes, received_unix_ns))) = next else {
                        continue;
                    };
                    last_served = camera.clone();
                    // A decoder bug on a hostile image must not end the previews.
                    let name = camera.clone();
                    let decoded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        decode_preview(camera, &bytes, received_unix_ns)
                    }));
                    inbox.put(decoded.unwrap_or_else(|_| Incoming::CameraUndecodable {
                        camera: name,
                        error: "the JPEG decoder failed on this image".into(),
                    }));
                }
            })
            .ok();
    }
    let last: Mutex<std::collections::BTreeMap<String, Instant>> = Mutex::default();
    let period = Duration::from_secs_f64(1.0 / CAMERA_PREVIEW_HZ);
    session.subscribe_raw(&keys.all_camera_images(), move |key, bytes| {
        let Some(camera) = openarm_msgs::keys::camera_of(key).map(str::to_owned) else {
            return;
        };
        let now = Instant::now();
        let due = {
            let Ok(mut last) = last.lock() else { return };
            let due = last
                .get(&camera)
                .is_none_or(|t| now.saturating_duration_since(*t) >= period);
            if due {
                last.insert(camera.clone(), now);
            }
            due
        };
        if due {
            let received_unix_ns = openarm_msgs::unix_now_ns();
            if let Ok(mut slots) = pending.0.lock() {
                slots.insert(camera, (bytes.to_vec(), received_unix_ns));
                pending.1.notify_one();
            }
        }
    })
}

/// Decode a `CompressedImage` payload's JPEG, received at
/// `received_unix_ns`, and scale it for display.
pub fn decode_preview(camera: String, bytes: &[u8], received_unix_ns: u64) -> Incoming {
    let fail = |camera: String, error: String| Incoming::CameraUndecodable { camera, error };
    let image = match openarm_msgs::decode::<CompressedImage>(bytes) {
        Ok(m) => m,
        Err(e) => return fail(camera, e.to_string()),
    };
    if image.format != "jpeg" {
        return fail(
            camera,
            format!("format `{}`: the console shows JPEG only", image.format),
        );
    }
    let mut decoder = jpeg_decoder::Decoder::new(image.data.as_slice());
    if let Err(e) = decoder.read_info() {
        return fail(camera, e.to_string());
    }
    let Some(info) = decoder.info() else {
        return fail(camera, "no image header".into());
    };
    let (source_w, source_h) = (u32::from(info.width), u32::from(info.height));
    // Decode at a reduced size straight away (the DCT scaled by 1/2, 1/4 or
    // 1/8): a quarter of the work for a 640-px image.
    let factor = source_w.div_ceil(CAMERA_PREVIEW_WIDTH_PX).max(1);
    if factor > 1
        && let Err(e) = decoder.scale((source_w / factor) as u16, (source_h / factor) as u16)
    {
        return fail(camera, e.to_string());
    }
    let pixels = match decoder.decode() {
        Ok(p) => p,
        Err(e) => return fail(camera, e.to_string()),
    };
    let Some(info) = decoder.info() else {
        return fail(camera, "no image header".into());
    };
    let (w, h) = (u32::from(info.width), u32::from(info.height));
    let rgb: Vec<u8> = match info.pixel_format {
        jpeg_decoder::PixelFormat::RGB24 => pixels,
        jpeg_decoder::PixelFormat::L8 => pixels.iter().flat_map(|&l| [l, l, l]).collect(),
        other => return fail(camera, format!("pixel format {other:?} is not shown")),
    };
    if rgb.len() != (w * h * 3) as usize {
        return fail(camera, format!("{} bytes for {w}×{h} RGB", rgb.len()));
    }
    // Whole-factor box filter down to the preview width, where the DCT's
    // 1/8 did not get there (images over 3200 px wide). Skipped otherwise:
    // this crate is built unoptimised in the tests, where a per-pixel copy
    // of a 320-px preview took 27 ms, five times the decode itself.
    let factor = w.div_ceil(CAMERA_PREVIEW_WIDTH_PX).max(1);
    let (pw, ph, out) = if factor == 1 {
        (w, h, rgb)
    } else {
        box_filter(&rgb, w, h, factor)
    };
    Incoming::CameraFrame(Box::new(CameraFrame {
        camera,
        width_px: pw,
        height_px: ph,
        rgb: out,
        source_width_px: source_w,
        source_height_px: source_h,
        stamp: image.header.stamp,
        received_unix_ns,
    }))
}

/// `rgb` (`w`×`h`, RGB) averaged over `factor`×`factor` blocks: the
/// preview's width, height and pixels.
fn box_filter(rgb: &[u8], w: u32, h: u32, factor: u32) -> (u32, u32, Vec<u8>) {
    let (pw, ph) = (w / factor, h / factor);
    let mut out = Vec::with_capacity((pw * ph * 3) as usize);
    for y in 0..ph {
        for x in 0..pw {
            let mut sum = [0u32; 3];
            for dy in 0..factor {
                let row = ((y * factor + dy) * w + x * factor) as usize * 3;
                for dx in 0..factor as usize {
                    for c in 0..3 {
                        sum[c] += u32::from(rgb[row + dx * 3 + c]);
                    }
                }
            }
            let n = factor * factor;
            out.extend(sum.map(|v| (v / n) as u8));
        }
    }
    (pw, ph, out)
}
