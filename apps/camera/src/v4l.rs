//! Cameras captured through V4L2 (`openarm_v4l2`), published as the
//! simulated ones are: one thread per device, each frame stamped with the
//! kernel's capture instant on the UNIX clock, the frames the driver
//! produced and this process never saw counted from its sequence numbers.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use openarm_camera::rig::CameraSpec;
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{CameraInfo, CameraStatus, CompressedImage, Header, Time};
use openarm_transport::{Publisher, Session};
use openarm_v4l2::{Capture, CaptureConfig, CaptureError};

use crate::{CameraAppError, CameraThreads};

/// One device to capture, under a camera name.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceCamera {
    /// The camera's name (a Zenoh key chunk: `scene`, `left_wrist`).
    pub name: String,
    /// The device and what to ask of it.
    pub config: CaptureConfig,
    /// Its calibration and mount, from a rig file (`None`: uncalibrated,
    /// no place in the frame tree).
    pub spec: Option<CameraSpec>,
}

impl DeviceCamera {
    /// `NAME=DEVICE` (`scene=/dev/video0`, `left_wrist=usb-…-video-index0`).
    pub fn parse(arg: &str, template: &CaptureConfig) -> Result<Self, CameraAppError> {
        let (name, device) = arg.split_once('=').ok_or_else(|| {
            CameraAppError::Config(format!(
                "--device {arg}: write NAME=DEVICE, e.g. scene=/dev/video0 or left_wrist=usb-Logitech_C920-video-index0"
            ))
        })?;
        if !openarm_msgs::keys::is_key_chunk(name) {
            return Err(CameraAppError::Config(format!(
                "--device {arg}: the camera name `{name}` must be letters, digits, _ or - (it becomes a Zenoh key)"
            )));
        }
        if device.is_empty() {
            return Err(CameraAppError::Config(format!("--device {arg}: no device after `=`")));
        }
        Ok(Self {
            name: name.to_owned(),
            config: CaptureConfig {
                device: device.to_owned(),
                ..template.clone()
            },
            spec: None,
        })
    }
}

/// The running capture threads; they stop when this is dropped.
pub struct V4lCameras {
    threads: CameraThreads,
    negotiated: Vec<openarm_v4l2::Negotiated>,
}

impl std::fmt::Debug for V4lCameras {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4lCameras")
            .field("negotiated", &self.negotiated)
            .finish_non_exhaustive()
    }
}

fn initial_status(camera: &DeviceCamera, n: &openarm_v4l2::Negotiated) -> CameraStatus {
    CameraStatus {
        header: Header {
            stamp: Time::default(),
            frame_id: camera.name.clone(),
        },
        camera: camera.name.clone(),
        source: n.path.display().to_string(),
        width: n.width,
        height: n.height,
        rate_hz: if n.frame_interval_s > 0.0 {
            1.0 / n.frame_interval_s
        } else {
            0.0
        },
        ..CameraStatus::default()
    }
}

impl V4lCameras {
    /// Open every device (an error names the device and stops here, before
    /// anything is published) and start one capture thread per device.
    pub fn start(session: &Session, keys: &RobotKeys, cameras: &[DeviceCamera]) -> Result<Self, CameraAppError> {
        let mut names: Vec<&str> = cameras.iter().map(|c| c.name.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(CameraAppError::Config(format!("two devices are named `{}`", w[0])));
        }
        let mut opened = Vec::new();
        for camera in cameras {
            let capture = Capture::open(&camera.config)
                .map_err(|e| CameraAppError::Config(format!("camera `{}`: {e}", camera.name)))?;
            if let Some(spec) = &camera.spec {
                let (n, i) = (capture.negotiated(), &spec.intrinsics);
                if (n.width, n.height) != (i.width_px, i.height_px) {
                    return Err(CameraAppError::Config(format!(
                        "camera `{}`: the rig calibrates it at {}×{}, the device gives {}×{}: capture at the rig's size (--size) or calibrate this one",
                        camera.name, i.width_px, i.height_px, n.width, n.height
                    )));
                }
            }
            opened.push((camera.clone(), capture));
        }
        let negotiated: Vec<_> = opened.iter().map(|(_, c)| c.negotiated().clone()).collect();
        let mut threads = CameraThreads::new(
            opened
                .iter()
                .map(|(c, cap)| initial_status(c, cap.negotiated()))
                .collect(),
        );
        let (stop, status, errors) = (threads.stop_flag(), threads.status_slots(), threads.error_sink());
        for (index, (camera, capture)) in opened.into_iter().enumerate() {
            let job = CaptureThread {
                image: session.publisher::<CompressedImage>(&keys.camera_image(&camera.name), true)?,
                info: session.publisher::<CameraInfo>(&keys.camera_info(&camera.name), true)?,
                status_pub: session.publisher::<CameraStatus>(&keys.camera_status(&camera.name), true)?,
                camera,
                capture,
                stop: Arc::clone(&stop),
                status: Arc::clone(&status),
                errors: Arc::clone(&errors),
                index,
            };
            threads.spawn(format!("v4l2-{}", job.camera.name), move || job.run())?;
        }
        Ok(Self { threads, negotiated })
    }

    /// What each driver granted, in the order given.
    pub fn negotiated(&self) -> &[openarm_v4l2::Negotiated] {
        &self.negotiated
    }

    /// Each camera's latest counters.
    pub fn status(&self) -> Vec<CameraStatus> {
        self.threads.status()
    }

    /// Errors that stopped a camera.
    pub fn errors(&self) -> Vec<String> {
        self.threads.errors()
    }

    /// Stop and wait for the threads; the final counters.
    pub fn stop(self) -> Vec<CameraStatus> {
        self.threads.stop()
    }
}

struct CaptureThread {
    camera: DeviceCamera,
    capture: Capture,
    image: Publisher<CompressedImage>,
    info: Publisher<CameraInfo>,
    status_pub: Publisher<CameraStatus>,
    stop: Arc<AtomicBool>,
    status: Arc<Mutex<Vec<CameraStatus>>>,
    errors: Arc<Mutex<Vec<String>>>,
    index: usize,
}

impl CaptureThread {
    fn run(mut self) {
        if let Err(e) = self.frames()
            && let Ok(mut errors) = self.errors.lock()
        {
            errors.push(format!("camera `{}`: {e}", self.camera.name));
        }
    }

    fn frames(&mut self) -> Result<(), CameraAppError> {
        let negotiated = self.capture.negotiated().clone();
        let mut status = initial_status(&self.camera, &negotiated);
        let optical = format!("{}_optical", self.camera.name);
        let info = match &self.camera.spec {
            Some(spec) => spec.camera_info(Time::default()),
            None => CameraInfo {
                header: Header {
                    stamp: Time::default(),
                    frame_id: optical.clone(),
                },
                width: negotiated.width,
                height: negotiated.height,
                // Uncalibrated: an all-zero K says so (REP 104).
                ..CameraInfo::default()
            },
        };
        // A frame is late after three intervals; the wait for one is bounded
        // so that a stop request is seen.
        let wait = Duration::from_secs_f64((negotiated.frame_interval_s * 3.0).clamp(0.2, 2.0));
        let mut next_status = Instant::now();
        let mut silent_since = Instant::now();
        while !self.stop.load(Ordering::SeqCst) {
            match self.capture.next(wait) {
                Ok(frame) => {
                    silent_since = Instant::now();
                    status.frames_captured += 1;
                    status.frames_dropped = self.capture.sequence().dropped;
                    let stamp = Time::from_nanos(frame.capture_unix_ns);
                    self.image.put(&CompressedImage {
                        header: Header {
                            stamp,
                            frame_id: optical.clone(),
                        },
                        format: "jpeg".into(),
                        data: frame.jpeg,
                    })?;
                    status.frames_published += 1;
                    status.last_frame_seq = u64::from(frame.sequence);
                    status.encode_secs = frame.encode_s;
                    if Instant::now() >= next_status {
                        next_status = Instant::now() + Duration::from_secs(1);
                        self.info.put(&CameraInfo {
                            header: Header {
                                stamp,
                                frame_id: info.header.frame_id.clone(),
                            },
                            ..info.clone()
                        })?;
                        status.clock_offset_ns =
                            i64::try_from(self.capture.clock_offset().unix_minus_monotonic_ns).unwrap_or(i64::MAX);
                        status.header.stamp = stamp;
                        status.seq += 1;
                        self.status_pub.put(&status)?;
                    }
                }
                Err(CaptureError::Timeout { .. }) if silent_since.elapsed() < Duration::from_secs(10) => {}
                Err(CaptureError::Frame { .. }) => {
                    // A corrupt buffer: counted by the capture as dropped.
                    status.frames_dropped = self.capture.sequence().dropped;
                }
                Err(e) => return Err(CameraAppError::Config(e.to_string())),
            }
            if let Ok(mut all) = self.status.lock() {
                all[self.index] = status.clone();
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_arguments_are_checked() {
        let template = CaptureConfig::default();
        let d = DeviceCamera::parse("scene=/dev/video2", &template).expect("ok");
        assert_eq!((d.name.as_str(), d.config.device.as_str()), ("scene", "/dev/video2"));
        assert_eq!(d.config.width, template.width);
        for bad in ["/dev/video0", "=/dev/video0", "my cam=/dev/video0", "scene="] {
            assert!(DeviceCamera::parse(bad, &template).is_err(), "{bad}");
        }
    }
}
