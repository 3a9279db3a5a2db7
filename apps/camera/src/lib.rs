//! # camera
//!
//! The camera process of the OpenArm stack (`openarm-camera`). It is its own
//! process so that the robot node, the only owner of the CAN buses, never
//! waits on a camera. Each camera is published under
//! `openarm/<robot>/camera/<camera>/`:
//!
//! * `image`: `sensor_msgs/CompressedImage` (JPEG), one per frame, stamped
//!   with the capture instant on the UNIX clock;
//! * `info`: `sensor_msgs/CameraInfo`, once a second;
//! * `status`: `openarm_msgs/CameraStatus` (frames captured, dropped,
//!   published, the last frame's sequence number), once a second.
//!
//! [`sim::SimCameras`] renders the simulated lab from the followers'
//! `ArmState`s and the `SceneState` the node's network carries
//! (`openarm-camera --sim`); [`v4l::V4lCameras`] captures V4L2 devices
//! (`openarm-camera --device NAME=DEVICE`).

pub mod sim;
pub mod v4l;

/// What went wrong.
#[derive(Debug, thiserror::Error)]
pub enum CameraAppError {
    /// Zenoh.
    #[error(transparent)]
    Transport(#[from] openarm_transport::TransportError),
    /// The rig or the renderer.
    #[error(transparent)]
    Camera(#[from] openarm_camera::CameraError),
    /// What the robot node answered does not fit.
    #[error("robot node: {0}")]
    Robot(String),
    /// Bad arguments.
    #[error("{0}")]
    Config(String),
}

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use openarm_msgs::CameraStatus;

/// The threads of a camera source, each camera's latest counters and the
/// errors that stopped cameras; the threads stop when this is dropped.
#[derive(Debug)]
pub struct CameraThreads {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    status: Arc<Mutex<Vec<CameraStatus>>>,
    errors: Arc<Mutex<Vec<String>>>,
}

impl CameraThreads {
    /// No thread yet; `initial`: each camera's counters before its first frame.
    pub fn new(initial: Vec<CameraStatus>) -> Self {
        Self {
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::new(),
            status: Arc::new(Mutex::new(initial)),
            errors: Arc::new(Mutex::new(Vec::new())),
        }
    }

    /// Set when the threads must stop.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// Where a thread keeps its camera's counters.
    pub fn status_slots(&self) -> Arc<Mutex<Vec<CameraStatus>>> {
        Arc::clone(&self.status)
    }

    /// Where a thread reports the error that stopped it.
    pub fn error_sink(&self) -> Arc<Mutex<Vec<String>>> {
        Arc::clone(&self.errors)
    }

    /// Start `job` on a thread named `name`.
    pub fn spawn(&mut self, name: String, job: impl FnOnce() + Send + 'static) -> Result<(), CameraAppError> {
        let handle = std::thread::Builder::new()
            .name(name)
            .spawn(job)
            .map_err(|e| CameraAppError::Config(format!("cannot start a camera thread: {e}")))?;
        self.threads.push(handle);
        Ok(())
    }

    /// Each camera's latest counters.
    pub fn status(&self) -> Vec<CameraStatus> {
        self.status.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Errors that stopped a camera (each camera stops at its first).
    pub fn errors(&self) -> Vec<String> {
        self.errors.lock().map(|e| e.clone()).unwrap_or_default()
    }

    /// Stop the threads and wait for them; the final counters.
    pub fn stop(mut self) -> Vec<CameraStatus> {
        self.shutdown();
        self.status()
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            t.join().ok();
        }
    }
}

impl Drop for CameraThreads {
    fn drop(&mut self) {
        self.shutdown();
    }
}
