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
//! (`openarm-camera --sim`).

pub mod sim;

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
