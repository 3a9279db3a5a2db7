//! Capture from the kernel's `vivid` test driver: a real V4L2 stack
//! (videodev, videobuf2, the driver's own frame thread and timestamps).
//! Needs `vivid` loaded (`scripts/vivid-tests.sh` boots a QEMU guest with
//! it, as the SocketCAN tests run); built only with `--features vivid-tests`.

use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use openarm_v4l2::{Capture, CaptureConfig, CaptureError, PixelFormat};
use v4l::control::{Control, Value};

/// The vivid capture node.
fn vivid() -> PathBuf {
    openarm_v4l2::list_capture_devices()
        .into_iter()
        .find(|d| d.driver == "vivid")
        .map(|d| d.path)
        .expect("no vivid capture device: load vivid (scripts/vivid-tests.sh runs these tests in a guest that has it)")
}

fn config(width: u32, height: u32, fps: u32) -> CaptureConfig {
    CaptureConfig {
        device: vivid().display().to_string(),
        width,
        height,
        fps,
        format: Some(PixelFormat::Yuyv),
        buffers: 8,
        jpeg_quality: 80,
    }
}

fn unix_now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Capture `n` frames, each stamped near its arrival on the UNIX clock.
/// vivid stamps a frame with the nominal end of its frame period
/// (timestamp source "end of frame", computed from the frame count), and
/// hands the buffer over when that period starts: so a stamp may lie up
/// to one frame interval after the buffer arrived. A real camera's
/// end-of-frame stamp precedes the arrival.
fn capture(capture: &mut Capture, n: usize) -> Vec<openarm_v4l2::CapturedFrame> {
    let interval_ns = (capture.negotiated().frame_interval_s * 1e9) as u64;
    (0..n)
        .map(|i| {
            let frame = capture
                .next(Duration::from_secs(10))
                .unwrap_or_else(|e| panic!("frame {i}: {e}"));
            let now = unix_now_ns();
            let stamp = frame.capture_unix_ns;
            assert!(
                stamp <= now + interval_ns + 10_000_000 && now.saturating_sub(stamp) < 5_000_000_000,
                "frame {i}: captured at {stamp} on the UNIX clock, received at {now}"
            );
            frame
        })
        .collect()
}

#[test]
fn negotiates_and_captures_with_the_kernel_stamps() {
    let mut cap = Capture::open(&config(640, 360, 30)).expect("open vivid");
    let n = cap.negotiated().clone();
    assert_eq!(
        (n.driver.as_str(), n.format, n.width, n.height),
        ("vivid", PixelFormat::Yuyv, 640, 360)
    );
    assert!((n.frame_interval_s - 1.0 / 30.0).abs() < 1e-6, "{n:?}");
    let frames = capture(&mut cap, 30);
    for (i, f) in frames.iter().enumerate() {
        assert!(f.kernel_stamp, "frame {i}: vivid stamps on CLOCK_MONOTONIC");
        assert!(!f.passthrough, "YUYV is encoded here");
        let mut decoder = jpeg_decoder::Decoder::new(&f.jpeg[..]);
        let pixels = decoder
            .decode()
            .unwrap_or_else(|e| panic!("frame {i}: not a JPEG: {e}"));
        let info = decoder.info().expect("info");
        assert_eq!((info.width, info.height), (640, 360));
        assert_eq!(pixels.len(), 640 * 360 * 3);
    }
    // Sequence numbers and stamps rise together: per sequence step the
    // driver's frame interval (its thread paces by the requested rate).
    for w in frames.windows(2) {
        assert!(w[1].sequence > w[0].sequence);
        assert!(w[1].capture_monotonic_ns > w[0].capture_monotonic_ns);
    }
    let (first, last) = (&frames[0], &frames[frames.len() - 1]);
    let steps = u64::from(last.sequence - first.sequence);
    let per_step_s = (last.capture_monotonic_ns - first.capture_monotonic_ns) as f64 * 1e-9 / steps as f64;
    assert!(
        (per_step_s - 1.0 / 30.0).abs() < 0.25 / 30.0,
        "{per_step_s} s per frame at 30 fps"
    );
    // Everything the driver produced is seen or counted as dropped.
    let seq = cap.sequence();
    assert_eq!(seq.frames + seq.dropped, steps + 1, "{seq:?}");
}

#[test]
fn the_frame_rate_is_negotiated() {
    let mut cap = Capture::open(&config(320, 180, 10)).expect("open vivid");
    assert!(
        (cap.negotiated().frame_interval_s - 0.1).abs() < 1e-6,
        "{:?}",
        cap.negotiated()
    );
    let frames = capture(&mut cap, 8);
    let (first, last) = (&frames[0], &frames[frames.len() - 1]);
    let per_step_s = (last.capture_monotonic_ns - first.capture_monotonic_ns) as f64 * 1e-9
        / f64::from(last.sequence - first.sequence);
    assert!((per_step_s - 0.1).abs() < 0.025, "{per_step_s} s per frame at 10 fps");
}

#[test]
fn dropped_buffers_are_counted_from_the_sequence_numbers() {
    let mut cap = Capture::open(&config(320, 180, 30)).expect("open vivid");
    // vivid's own control: it skips this share of the buffers it fills,
    // and its sequence count goes on.
    let id = cap
        .device()
        .query_controls()
        .expect("controls")
        .into_iter()
        .find(|c| c.name == "Percentage of Dropped Buffers")
        .expect("vivid's dropped-buffers control")
        .id;
    cap.device()
        .set_control(Control {
            id,
            value: Value::Integer(50),
        })
        .expect("set the control");
    let frames = capture(&mut cap, 40);
    let seq = cap.sequence();
    let steps = u64::from(frames[frames.len() - 1].sequence - frames[0].sequence);
    assert_eq!(seq.frames + seq.dropped, steps + 1, "{seq:?}");
    let gaps: u64 = frames.iter().skip(1).map(|f| f.dropped_before).sum();
    assert_eq!(gaps, seq.dropped);
    // 50 % of about 80 produced: far more than zero, far fewer than all.
    assert!(seq.dropped >= 10 && seq.dropped <= 120, "{seq:?}");
}

#[test]
fn a_size_the_driver_changes_is_refused_with_what_it_gave() {
    let err = Capture::open(&config(641, 479, 30)).expect_err("an odd size");
    match &err {
        CaptureError::Unsupported { reason, .. } => assert!(reason.contains("641×479"), "{reason}"),
        other => panic!("{other}"),
    }
}

#[test]
fn frames_go_on_after_waits_that_time_out() {
    // 10 fps: a frame every 100 ms, and waits of 5 ms between them time
    // out (the first call, which starts the stream, waits for its first
    // frame at least FIRST_FRAME_WAIT). Every wait after a timeout must go
    // on to the next frame (`v4l`'s own wait gave a buffer back twice after
    // a timeout, and the kernel refused: EINVAL, the camera stopped).
    let mut cap = Capture::open(&config(320, 180, 10)).expect("open vivid");
    let (mut frames, mut timeouts) = (Vec::new(), 0u32);
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while frames.len() < 5 || timeouts < 3 {
        assert!(
            std::time::Instant::now() < deadline,
            "{} frames, {timeouts} timeouts in 60 s",
            frames.len()
        );
        match cap.next(Duration::from_millis(5)) {
            Ok(frame) => frames.push(frame.sequence),
            Err(CaptureError::Timeout { .. }) => timeouts += 1,
            Err(e) => panic!("after {} frames and {timeouts} timeouts: {e}", frames.len()),
        }
    }
    assert!(frames.windows(2).all(|w| w[1] > w[0]), "{frames:?}");
}
