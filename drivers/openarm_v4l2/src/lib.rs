//! Camera capture on Linux through V4L2 (the `v4l` crate), for
//! `openarm-camera`. No Zenoh, no threads of its own: [`Capture::next`]
//! blocks (with a deadline) for the next frame.
//!
//! * **Negotiation** ([`Capture::open`]): the device by path
//!   (`/dev/video0`) or by the stable name udev gives it under
//!   `/dev/v4l/by-id/`; the pixel format (MJPEG preferred, else YUYV, or the
//!   one asked for), the size and the frame rate are requested and what the
//!   driver granted is read back and reported ([`Negotiated`]); a format
//!   the device does not offer is refused with the list it does.
//! * **Frames**: MJPEG is passed through as the camera sent it (no
//!   re-encode); YUYV is encoded to JPEG (`jpeg-encoder`, from YCbCr, no
//!   RGB step).
//! * **Time**: each frame carries the kernel's capture timestamp
//!   (`CLOCK_MONOTONIC` for every modern driver, flagged in the buffer) and
//!   that instant on the UNIX clock, through an offset measured between the
//!   two clocks ([`ClockOffset`], re-measured every second so a slewing
//!   NTP clock is followed) and reported with its uncertainty.
//! * **Drops**: from the driver's sequence numbers: a frame whose sequence
//!   is `n` past the last one means `n − 1` frames the driver produced and
//!   this process never saw.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rustix::time::{ClockId, clock_gettime};
use v4l::buffer::{Flags, Type};
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::prelude::MmapStream;
use v4l::video::Capture as _;
use v4l::{Device, FourCC};

/// Why capture failed.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The device cannot be opened or asked.
    #[error("{}: {what}: {source}", path.display())]
    Device {
        /// The device.
        path: PathBuf,
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// The device cannot do what was asked.
    #[error("{}: {reason}", path.display())]
    Unsupported {
        /// The device.
        path: PathBuf,
        /// What it cannot do, and what it can.
        reason: String,
    },
    /// No frame came in time.
    #[error("{}: no frame within {timeout_ms} ms (is the camera streaming? unplugged?)", path.display())]
    Timeout {
        /// The device.
        path: PathBuf,
        /// The deadline.
        timeout_ms: u64,
    },
    /// A frame could not be turned into a JPEG.
    #[error("{}: frame {sequence}: {reason}", path.display())]
    Frame {
        /// The device.
        path: PathBuf,
        /// The driver's sequence number.
        sequence: u32,
        /// What is wrong with it.
        reason: String,
    },
}

/// The pixel formats this crate captures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    /// Motion JPEG: each buffer is a JPEG, passed through.
    Mjpeg,
    /// YUYV 4:2:2, encoded to JPEG here.
    Yuyv,
}

impl PixelFormat {
    /// The V4L2 four-character code.
    pub fn fourcc(self) -> FourCC {
        match self {
            PixelFormat::Mjpeg => FourCC::new(b"MJPG"),
            PixelFormat::Yuyv => FourCC::new(b"YUYV"),
        }
    }

    fn of(fourcc: FourCC) -> Option<Self> {
        match &fourcc.repr {
            b"MJPG" | b"JPEG" => Some(PixelFormat::Mjpeg),
            b"YUYV" => Some(PixelFormat::Yuyv),
            _ => None,
        }
    }
}

/// What to ask the device for.
#[derive(Clone, Debug, PartialEq)]
pub struct CaptureConfig {
    /// `/dev/videoN`, or a name under `/dev/v4l/by-id/`.
    pub device: String,
    /// px
    pub width: u32,
    /// px
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
    /// `None`: MJPEG where the device offers it, else YUYV.
    pub format: Option<PixelFormat>,
    /// Driver buffers (more absorb a late reader, at the cost of latency).
    pub buffers: u32,
    /// JPEG quality for raw formats, 1..=100.
    pub jpeg_quality: u8,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            device: "/dev/video0".into(),
            width: 640,
            height: 480,
            fps: 30,
            format: None,
            buffers: 4,
            jpeg_quality: 85,
        }
    }
}

/// What the driver granted.
#[derive(Clone, Debug, PartialEq)]
pub struct Negotiated {
    /// The device node opened.
    pub path: PathBuf,
    /// Driver name (`uvcvideo`, `vivid`).
    pub driver: String,
    /// The device's name.
    pub card: String,
    /// Where it sits (`usb-0000:00:14.0-1`).
    pub bus: String,
    /// Pixel format.
    pub format: PixelFormat,
    /// px
    pub width: u32,
    /// px
    pub height: u32,
    /// Frame interval, s (numerator / denominator as the driver gave it).
    pub frame_interval_s: f64,
}

/// The offset between the kernel's monotonic clock and the UNIX clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ClockOffset {
    /// UNIX ns − monotonic ns.
    pub unix_minus_monotonic_ns: i128,
    /// Half the width of the tightest monotonic window around the UNIX read, ns.
    pub uncertainty_ns: u64,
}

fn nanos(t: rustix::time::Timespec) -> i128 {
    i128::from(t.tv_sec) * 1_000_000_000 + i128::from(t.tv_nsec)
}

impl ClockOffset {
    /// Measure: the UNIX clock read between two monotonic reads, the
    /// tightest of 8 tries.
    pub fn measure() -> Self {
        let mut best: Option<ClockOffset> = None;
        for _ in 0..8 {
            let before = nanos(clock_gettime(ClockId::Monotonic));
            let unix = nanos(clock_gettime(ClockId::Realtime));
            let after = nanos(clock_gettime(ClockId::Monotonic));
            let window = (after - before).max(0) as u64;
            let candidate = ClockOffset {
                unix_minus_monotonic_ns: unix - (before + after) / 2,
                uncertainty_ns: window / 2,
            };
            if best.is_none_or(|b| candidate.uncertainty_ns < b.uncertainty_ns) {
                best = Some(candidate);
            }
        }
        best.unwrap_or(ClockOffset {
            unix_minus_monotonic_ns: 0,
            uncertainty_ns: u64::MAX,
        })
    }

    /// A monotonic instant on the UNIX clock (ns; 0 before the epoch).
    pub fn to_unix_ns(&self, monotonic_ns: u64) -> u64 {
        u64::try_from(i128::from(monotonic_ns) + self.unix_minus_monotonic_ns).unwrap_or(0)
    }
}

/// The kernel's monotonic clock now, ns.
pub fn monotonic_now_ns() -> u64 {
    u64::try_from(nanos(clock_gettime(ClockId::Monotonic))).unwrap_or(0)
}

/// Counts frames the driver produced that this process never saw, from
/// the buffers' sequence numbers (which wrap at 2³²).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SequenceTracker {
    last: Option<u32>,
    /// Frames missed so far.
    pub dropped: u64,
    /// Frames seen.
    pub frames: u64,
}

impl SequenceTracker {
    /// Note `sequence`; returns the frames missed just before it.
    pub fn observe(&mut self, sequence: u32) -> u64 {
        let missed = match self.last {
            Some(last) => u64::from(sequence.wrapping_sub(last).wrapping_sub(1)),
            None => 0,
        };
        // A sequence that goes back (a driver restarted its count on
        // STREAMON) is not billions of drops.
        let missed = if missed > u64::from(u32::MAX / 2) { 0 } else { missed };
        self.last = Some(sequence);
        self.dropped += missed;
        self.frames += 1;
        missed
    }
}

/// One captured frame.
#[derive(Clone, Debug, PartialEq)]
pub struct CapturedFrame {
    /// The image as JPEG.
    pub jpeg: Vec<u8>,
    /// Whether `jpeg` is the camera's own bytes (MJPEG passthrough).
    pub passthrough: bool,
    /// The kernel's capture timestamp, monotonic ns.
    pub capture_monotonic_ns: u64,
    /// The same instant on the UNIX clock, ns.
    pub capture_unix_ns: u64,
    /// Whether the driver stamped it on the monotonic clock (else the
    /// stamp is the receive instant here).
    pub kernel_stamp: bool,
    /// The driver's sequence number.
    pub sequence: u32,
    /// Frames the driver produced just before this one that were not seen.
    pub dropped_before: u64,
    /// Time spent encoding (0 for passthrough), s.
    pub encode_s: f64,
}

/// YUYV 4:2:2 (Y0 U Y1 V per two pixels) → interleaved YCbCr 4:4:4, each
/// pixel pair sharing its chroma.
pub fn yuyv_to_ycbcr(yuyv: &[u8], width: usize, height: usize, stride: usize) -> Option<Vec<u8>> {
    if !width.is_multiple_of(2) || stride < width * 2 || yuyv.len() < stride * height.saturating_sub(1) + width * 2 {
        return None;
    }
    let mut out = Vec::with_capacity(width * height * 3);
    for row in 0..height {
        let line = &yuyv[row * stride..row * stride + width * 2];
        for quad in line.chunks_exact(4) {
            let (y0, u, y1, v) = (quad[0], quad[1], quad[2], quad[3]);
            out.extend_from_slice(&[y0, u, v, y1, u, v]);
        }
    }
    Some(out)
}

/// A streaming capture device.
pub struct Capture {
    device: Device,
    negotiated: Negotiated,
    stride: usize,
    quality: u8,
    stream: MmapStream<'static>,
    /// A frame has come since the stream started: one buffer is ours (the
    /// last frame's), and the rest are with the driver.
    streaming: bool,
    offset: ClockOffset,
    offset_at: Instant,
    sequence: SequenceTracker,
}

/// `POLLIN` (Linux's value): a filled buffer waits to be dequeued.
const POLLIN: i16 = 0x001;

/// The least wait for the stream's first frame, in the call that starts it.
pub const FIRST_FRAME_WAIT: Duration = Duration::from_secs(5);

impl std::fmt::Debug for Capture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Capture")
            .field("negotiated", &self.negotiated)
            .field("offset", &self.offset)
            .field("sequence", &self.sequence)
            .finish_non_exhaustive()
    }
}

/// `/dev/videoN` as given, or a name under `/dev/v4l/by-id/` (the stable
/// name of a USB camera, whatever order the cameras were plugged in).
pub fn resolve_device(name: &str) -> PathBuf {
    let path = Path::new(name);
    if path.is_absolute() || name.starts_with("./") {
        return path.to_owned();
    }
    Path::new("/dev/v4l/by-id").join(name)
}

/// A video capture node found under /dev.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceListing {
    /// `/dev/videoN`.
    pub path: PathBuf,
    /// Driver name (`uvcvideo`, `vivid`).
    pub driver: String,
    /// The device's name.
    pub card: String,
    /// Where it sits.
    pub bus: String,
    /// Its formats (four-character codes).
    pub formats: Vec<String>,
}

/// Every `/dev/video*` node that captures video (a UVC camera also has a
/// metadata node, which is left out), in path order.
pub fn list_capture_devices() -> Vec<DeviceListing> {
    let mut nodes: Vec<PathBuf> = std::fs::read_dir("/dev")
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("video"))
                })
                .collect()
        })
        .unwrap_or_default();
    nodes.sort();
    nodes
        .into_iter()
        .filter_map(|path| {
            let device = Device::with_path(&path).ok()?;
            let caps = device.query_caps().ok()?;
            if !caps.capabilities.contains(v4l::capability::Flags::VIDEO_CAPTURE) {
                return None;
            }
            let formats = device
                .enum_formats()
                .map(|f| f.into_iter().map(|d| fourcc_name(d.fourcc)).collect())
                .unwrap_or_default();
            Some(DeviceListing {
                path,
                driver: caps.driver,
                card: caps.card,
                bus: caps.bus,
                formats,
            })
        })
        .collect()
}

fn fourcc_name(f: FourCC) -> String {
    f.str().map(str::to_owned).unwrap_or_else(|_| format!("{:?}", f.repr))
}

impl Capture {
    /// Open, negotiate and start streaming.
    pub fn open(config: &CaptureConfig) -> Result<Self, CaptureError> {
        let path = resolve_device(&config.device);
        let dev_err = |what: &str| {
            let path = path.clone();
            let what = what.to_owned();
            move |source| CaptureError::Device { path, what, source }
        };
        let unsupported = |reason: String| CaptureError::Unsupported {
            path: path.clone(),
            reason,
        };
        if config.fps == 0 || config.width == 0 || config.height == 0 || config.buffers == 0 {
            return Err(unsupported(format!(
                "{}×{} at {} fps with {} buffers: every figure must be positive",
                config.width, config.height, config.fps, config.buffers
            )));
        }
        let device = Device::with_path(&path).map_err(dev_err("cannot open"))?;
        let caps = device.query_caps().map_err(dev_err("cannot query its capabilities"))?;
        if !caps.capabilities.contains(v4l::capability::Flags::VIDEO_CAPTURE) {
            return Err(unsupported(format!(
                "{} ({}) is not a video capture device (a metadata or output node of the same camera?)",
                caps.card, caps.driver
            )));
        }
        let offered: Vec<FourCC> = device
            .enum_formats()
            .map_err(dev_err("cannot list its formats"))?
            .into_iter()
            .map(|d| d.fourcc)
            .collect();
        let usable: Vec<PixelFormat> = offered.iter().filter_map(|&f| PixelFormat::of(f)).collect();
        let format = match config.format {
            Some(f) if usable.contains(&f) => f,
            Some(f) => {
                return Err(unsupported(format!(
                    "no {} format; it offers {}",
                    fourcc_name(f.fourcc()),
                    offered.iter().map(|&f| fourcc_name(f)).collect::<Vec<_>>().join(", ")
                )));
            }
            None if usable.contains(&PixelFormat::Mjpeg) => PixelFormat::Mjpeg,
            None if usable.contains(&PixelFormat::Yuyv) => PixelFormat::Yuyv,
            None => {
                return Err(unsupported(format!(
                    "none of its formats ({}) is MJPEG or YUYV, which this capture reads",
                    offered.iter().map(|&f| fourcc_name(f)).collect::<Vec<_>>().join(", ")
                )));
            }
        };
        let wanted = v4l::Format::new(config.width, config.height, format.fourcc());
        let got = device.set_format(&wanted).map_err(dev_err("cannot set the format"))?;
        if PixelFormat::of(got.fourcc) != Some(format) || got.width != config.width || got.height != config.height {
            return Err(unsupported(format!(
                "asked {} {}×{}, the driver gave {} {}×{}: ask for a size it offers (v4l2-ctl --list-formats-ext)",
                fourcc_name(format.fourcc()),
                config.width,
                config.height,
                fourcc_name(got.fourcc),
                got.width,
                got.height
            )));
        }
        let params = device
            .set_params(&v4l::video::capture::Parameters::with_fps(config.fps))
            .map_err(dev_err("cannot set the frame rate"))?;
        let frame_interval_s = f64::from(params.interval.numerator) / f64::from(params.interval.denominator.max(1));
        let negotiated = Negotiated {
            path: path.clone(),
            driver: caps.driver.clone(),
            card: caps.card.clone(),
            bus: caps.bus.clone(),
            format,
            width: got.width,
            height: got.height,
            frame_interval_s,
        };
        let stride = if got.stride > 0 {
            got.stride as usize
        } else {
            got.width as usize * 2
        };
        // The stream holds the device's handle (its file descriptor) itself.
        let stream = MmapStream::with_buffers(&device, Type::VideoCapture, config.buffers)
            .map_err(dev_err("cannot map its buffers"))?;
        Ok(Self {
            device,
            negotiated,
            stride,
            quality: config.jpeg_quality.clamp(1, 100),
            stream,
            streaming: false,
            offset: ClockOffset::measure(),
            offset_at: Instant::now(),
            sequence: SequenceTracker::default(),
        })
    }

    /// What the driver granted.
    pub fn negotiated(&self) -> &Negotiated {
        &self.negotiated
    }

    /// The device, for its controls (`v4l::Device::set_control`).
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The clock offset in use.
    pub fn clock_offset(&self) -> ClockOffset {
        self.offset
    }

    /// Frames seen and missed so far.
    pub fn sequence(&self) -> SequenceTracker {
        self.sequence
    }

    /// The next frame, waiting at most `timeout` (the call that starts the
    /// stream waits at least [`FIRST_FRAME_WAIT`] for its first frame). A
    /// timeout leaves the capture as it was: the next call goes on.
    pub fn next(&mut self, timeout: Duration) -> Result<CapturedFrame, CaptureError> {
        if self.offset_at.elapsed() >= Duration::from_secs(1) {
            self.offset = ClockOffset::measure();
            self.offset_at = Instant::now();
        }
        let path = self.negotiated.path.clone();
        // The stream starts in the first call, and a camera's first frame
        // after STREAMON can take far longer than a frame interval (USB
        // cameras: hundreds of ms).
        let timeout = if self.streaming {
            timeout.max(Duration::from_millis(1))
        } else {
            timeout.max(FIRST_FRAME_WAIT)
        };
        let timed_out = |path: PathBuf| CaptureError::Timeout {
            path,
            timeout_ms: timeout.as_millis() as u64,
        };
        // `v4l`'s `next` gives the last frame's buffer back, then waits for
        // the next one; after a wait that timed out it would give that
        // buffer back a second time (the kernel refuses: EINVAL, and the
        // camera stopped for good). So once streaming, the wait is done
        // here, and `next` is called only when a frame is ready.
        if self.streaming {
            let ms = i32::try_from(timeout.as_millis()).unwrap_or(i32::MAX);
            match self.stream.handle().poll(POLLIN, ms) {
                Ok(0) => return Err(timed_out(path)),
                Ok(_) => {}
                Err(source) => {
                    return Err(CaptureError::Device {
                        path,
                        what: "cannot wait for a frame".into(),
                        source,
                    });
                }
            }
        }
        self.stream.set_timeout(timeout);
        let (data, meta) = match CaptureStream::next(&mut self.stream) {
            Ok(x) => x,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut || e.kind() == std::io::ErrorKind::WouldBlock => {
                // No first frame yet (or a ready frame gone again): stop
                // the stream (STREAMOFF gives every buffer back) so that the
                // next call starts it afresh with all of them queued once.
                self.stream.stop().map_err(|source| CaptureError::Device {
                    path: path.clone(),
                    what: "cannot stop the stream after a wait that timed out".into(),
                    source,
                })?;
                self.streaming = false;
                return Err(timed_out(path));
            }
            Err(source) => {
                return Err(CaptureError::Device {
                    path,
                    what: "cannot dequeue a frame".into(),
                    source,
                });
            }
        };
        self.streaming = true;
        let received_ns = monotonic_now_ns();
        let used = (meta.bytesused as usize).min(data.len());
        let data = &data[..used];
        let sequence = meta.sequence;
        let kernel_stamp = meta.flags.contains(Flags::TIMESTAMP_MONOTONIC);
        let stamp_ns = u64::try_from(meta.timestamp.sec)
            .unwrap_or(0)
            .saturating_mul(1_000_000_000)
            .saturating_add(u64::try_from(meta.timestamp.usec).unwrap_or(0).saturating_mul(1000));
        let capture_monotonic_ns = if kernel_stamp && stamp_ns > 0 {
            stamp_ns
        } else {
            received_ns
        };
        let bad = |reason: String| CaptureError::Frame {
            path: path.clone(),
            sequence,
            reason,
        };
        if meta.flags.contains(Flags::ERROR) {
            // The driver says the data is corrupt: count it with the drops.
            self.sequence.observe(sequence);
            self.sequence.dropped += 1;
            self.sequence.frames -= 1;
            return Err(bad(
                "the driver marked the buffer corrupt (ERROR flag); it is counted as dropped".into(),
            ));
        }
        let started = Instant::now();
        let (jpeg, passthrough) = match self.negotiated.format {
            PixelFormat::Mjpeg => {
                if !data.starts_with(&[0xFF, 0xD8]) {
                    return Err(bad(format!(
                        "an MJPEG buffer of {used} bytes without a JPEG start marker"
                    )));
                }
                (data.to_vec(), true)
            }
            PixelFormat::Yuyv => {
                let (w, h) = (self.negotiated.width as usize, self.negotiated.height as usize);
                let ycbcr = yuyv_to_ycbcr(data, w, h, self.stride).ok_or_else(|| {
                    bad(format!(
                        "a YUYV buffer of {used} bytes for {w}×{h} (stride {})",
                        self.stride
                    ))
                })?;
                let mut out = Vec::with_capacity(w * h / 4);
                let (w16, h16) = (
                    u16::try_from(w).map_err(|_| bad(format!("{w} px wide")))?,
                    u16::try_from(h).map_err(|_| bad(format!("{h} px high")))?,
                );
                jpeg_encoder::Encoder::new(&mut out, self.quality)
                    .encode(&ycbcr, w16, h16, jpeg_encoder::ColorType::Ycbcr)
                    .map_err(|e| bad(format!("JPEG encoding failed: {e}")))?;
                (out, false)
            }
        };
        let encode_s = if passthrough {
            0.0
        } else {
            started.elapsed().as_secs_f64()
        };
        let dropped_before = self.sequence.observe(sequence);
        Ok(CapturedFrame {
            jpeg,
            passthrough,
            capture_monotonic_ns,
            capture_unix_ns: self.offset.to_unix_ns(capture_monotonic_ns),
            kernel_stamp,
            sequence,
            dropped_before,
            encode_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_gaps_are_drops_and_wrap() {
        let mut t = SequenceTracker::default();
        assert_eq!(t.observe(10), 0);
        assert_eq!(t.observe(11), 0);
        assert_eq!(t.observe(14), 2);
        assert_eq!((t.frames, t.dropped), (3, 2));
        let mut w = SequenceTracker::default();
        w.observe(u32::MAX - 1);
        assert_eq!(w.observe(1), 2, "MAX, 0 missed across the wrap");
        // A restart of the count is not four billion drops.
        assert_eq!(w.observe(0), 0);
    }

    #[test]
    fn yuyv_pairs_share_their_chroma() {
        // Two pixels of a 2×1 image, with a stride of 6 (2 bytes padding).
        let yuyv = [10, 100, 20, 200, 0xAA, 0xAA];
        let out = yuyv_to_ycbcr(&yuyv, 2, 1, 6).expect("fits");
        assert_eq!(out, vec![10, 100, 200, 20, 100, 200]);
        assert!(yuyv_to_ycbcr(&yuyv[..3], 2, 1, 4).is_none(), "short buffer");
        assert!(yuyv_to_ycbcr(&yuyv, 3, 1, 6).is_none(), "odd width");
    }

    #[test]
    fn the_clock_offset_is_tight_and_maps_now_to_now() {
        let offset = ClockOffset::measure();
        assert!(offset.uncertainty_ns < 1_000_000, "{offset:?}");
        let unix_now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let mapped = offset.to_unix_ns(monotonic_now_ns());
        assert!(mapped.abs_diff(unix_now) < 50_000_000, "{mapped} vs {unix_now}");
    }

    #[test]
    fn devices_resolve_by_path_or_by_id() {
        assert_eq!(resolve_device("/dev/video2"), PathBuf::from("/dev/video2"));
        assert_eq!(
            resolve_device("usb-Logitech_C920-video-index0"),
            PathBuf::from("/dev/v4l/by-id/usb-Logitech_C920-video-index0")
        );
    }

    #[test]
    fn a_missing_device_is_named() {
        let config = CaptureConfig {
            device: "/dev/video-does-not-exist".into(),
            ..CaptureConfig::default()
        };
        let e = Capture::open(&config).expect_err("no device");
        assert!(e.to_string().contains("/dev/video-does-not-exist"), "{e}");
    }
}
