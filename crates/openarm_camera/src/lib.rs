//! # openarm_camera
//!
//! The cameras of the OpenArm stack, without I/O:
//!
//! * [`rig`]: which cameras, their pinhole models and mounts (a TOML rig;
//!   the simulated lab's is [`rig::SIM_RIG_TOML`]), and their `CameraInfo`.
//! * [`render`]: a deterministic software renderer (a checkered table, capsules
//!   and spheres with a depth buffer) in the cameras' true pinhole geometry.
//! * [`view`]: what the simulated lab's cameras see: the followers by
//!   forward kinematics, their grippers, the scene's objects and goals.
//! * [`encode_jpeg`]: baseline JPEG (the `jpeg-encoder` crate).
//! * [`SimCamera`]: one simulated camera, state in, `CompressedImage` out.
//!
//! The process that publishes them over Zenoh is `apps/camera`
//! (`openarm-camera`); the robot node never waits on a camera.
//!
//! ```
//! use openarm_camera::{SimCamera, rig::Rig, view::{ArmPose, SceneView, SimWorld}};
//! use openarm_kinematics::{JointVector, RobotModel};
//! let world = SimWorld::new(RobotModel::v10(), 0.30);
//! let rig = Rig::sim();
//! let mut camera = SimCamera::new(rig.cameras[0].clone());
//! let home = ArmPose { q_rad: JointVector::from_row_slice(&[0.0, 0.0, 0.0, 1.2, 0.0, 0.0, 0.0]), gripper_rad: 0.0 };
//! let frame = camera.frame(&world, &[Some(home), Some(home)], &SceneView::default(), 1_000_000_000).unwrap();
//! assert_eq!(frame.image.format, "jpeg");
//! assert_eq!(&frame.image.data[..2], &[0xFF, 0xD8]);
//! ```
#![deny(missing_docs)]

pub mod render;
pub mod rig;
pub mod view;

use std::time::Instant;

use openarm_msgs::{CompressedImage, Header, Time};

use crate::render::{Image, Renderer};
use crate::rig::CameraSpec;
use crate::view::{ArmPose, SceneView, SimWorld};

/// What went wrong.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// A rig file that does not parse or does not make sense.
    #[error("camera rig: {0}")]
    Rig(String),
    /// The JPEG encoder refused the image.
    #[error("cannot encode a {width_px}×{height_px} image as JPEG: {reason}")]
    Encode {
        /// px
        width_px: u32,
        /// px
        height_px: u32,
        /// The encoder's words.
        reason: String,
    },
    /// A tool camera whose arm has no state yet.
    #[error("camera `{camera}` rides on a follower whose joint state has not arrived")]
    NoArmPose {
        /// The camera.
        camera: String,
    },
}

/// Encode an RGB image as baseline JPEG at `quality` (1–100).
pub fn encode_jpeg(image: &Image, quality: u8, out: &mut Vec<u8>) -> Result<(), CameraError> {
    let err = |reason: String| CameraError::Encode {
        width_px: image.width_px,
        height_px: image.height_px,
        reason,
    };
    let w = u16::try_from(image.width_px).map_err(|_| err("wider than 65535 px".into()))?;
    let h = u16::try_from(image.height_px).map_err(|_| err("taller than 65535 px".into()))?;
    out.clear();
    jpeg_encoder::Encoder::new(&mut *out, quality.clamp(1, 100))
        .encode(&image.rgb, w, h, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| err(e.to_string()))
}

/// One rendered and encoded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The message, stamped with the sampling instant.
    pub image: CompressedImage,
    /// Time to render, s.
    pub render_secs: f64,
    /// Time to encode, s.
    pub encode_secs: f64,
}

/// One simulated camera: a spec and its renderer.
#[derive(Debug)]
pub struct SimCamera {
    spec: CameraSpec,
    renderer: Renderer,
    frame_id: String,
}

impl SimCamera {
    /// A camera of a rig.
    pub fn new(spec: CameraSpec) -> Self {
        Self {
            renderer: Renderer::new(spec.intrinsics),
            frame_id: spec.optical_frame(),
            spec,
        }
    }

    /// Its spec.
    pub fn spec(&self) -> &CameraSpec {
        &self.spec
    }

    /// Render the view of `arms` and `scene` and encode it, stamped
    /// `stamp_ns` (UNIX ns: the instant the states were sampled).
    pub fn frame(
        &mut self,
        world: &SimWorld,
        arms: &[Option<ArmPose>; 2],
        scene: &SceneView,
        stamp_ns: u64,
    ) -> Result<Frame, CameraError> {
        let quality = self.spec.jpeg_quality;
        let started = Instant::now();
        let image = self.render(world, arms, scene)?;
        let render_secs = started.elapsed().as_secs_f64();
        let started = Instant::now();
        let mut data = Vec::with_capacity(image.rgb.len() / 8);
        encode_jpeg(image, quality, &mut data)?;
        Ok(Frame {
            image: CompressedImage {
                header: Header {
                    stamp: Time::from_nanos(stamp_ns),
                    frame_id: self.frame_id.clone(),
                },
                format: "jpeg".into(),
                data,
            },
            render_secs,
            encode_secs: started.elapsed().as_secs_f64(),
        })
    }

    /// Render only (the raw image).
    pub fn render(
        &mut self,
        world: &SimWorld,
        arms: &[Option<ArmPose>; 2],
        scene: &SceneView,
    ) -> Result<&Image, CameraError> {
        let world_from_camera =
            world
                .world_from_camera(&self.spec, arms, scene)
                .ok_or_else(|| CameraError::NoArmPose {
                    camera: self.spec.name.clone(),
                })?;
        let primitives = world.primitives(arms, scene);
        Ok(self.renderer.render(&world_from_camera, &world.ground, &primitives))
    }
}
