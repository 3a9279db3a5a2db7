//! A camera rig: which cameras, where they are mounted, what they see.
//!
//! A rig is a TOML file (`rigs/sim.toml` is the simulated lab's):
//!
//! ```toml
//! [[camera]]
//! name = "scene"              # the key level: openarm/<robot>/camera/scene/…
//! width_px = 640
//! height_px = 480
//! rate_hz = 30.0
//! horizontal_fov_deg = 70.0
//! mount = "world"             # or "left_follower_tool", "right_follower_tool"
//! position_m = [0.95, 0.0, 0.85]   # in the mount's frame
//! look_at_m = [0.30, 0.0, 0.35]    # in the mount's frame
//! up = [0.0, 0.0, 1.0]             # in the mount's frame: image "up"
//! ```
//!
//! The optical frame follows ROS: z along the view, x to the image's right,
//! y down. A `world` camera is posed in the scene's frame (the frame the
//! scene's poses are in; the robot base frame without a scene); a tool
//! camera rides on that follower's tool frame.

use std::collections::BTreeSet;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::CameraError;

/// The simulated lab's rig: a scene camera and a wrist camera per follower.
pub const SIM_RIG_TOML: &str = include_str!("../rigs/sim.toml");

/// Where a camera is fixed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mount {
    /// Fixed in the scene's frame.
    World,
    /// On the left follower's tool frame.
    LeftFollowerTool,
    /// On the right follower's tool frame.
    RightFollowerTool,
}

impl Mount {
    /// The follower arm index (0 left, 1 right) of a tool mount.
    pub fn arm(self) -> Option<usize> {
        match self {
            Mount::World => None,
            Mount::LeftFollowerTool => Some(0),
            Mount::RightFollowerTool => Some(1),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RigFile {
    camera: Vec<CameraFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    name: String,
    width_px: u32,
    height_px: u32,
    rate_hz: f64,
    horizontal_fov_deg: f64,
    mount: Mount,
    position_m: [f64; 3],
    look_at_m: [f64; 3],
    up: [f64; 3],
    #[serde(default = "default_quality")]
    jpeg_quality: u8,
}

fn default_quality() -> u8 {
    85
}

/// A pinhole camera without distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Image width, px.
    pub width_px: u32,
    /// Image height, px.
    pub height_px: u32,
    /// Focal length in x, px.
    pub fx_px: f64,
    /// Focal length in y, px.
    pub fy_px: f64,
    /// Principal point x, px (pixel centres at integer + 0.5 from the left edge: cx = w/2).
    pub cx_px: f64,
    /// Principal point y, px.
    pub cy_px: f64,
}

impl Intrinsics {
    /// Square pixels, principal point at the centre, `horizontal_fov_rad` across the width.
    pub fn from_fov(width_px: u32, height_px: u32, horizontal_fov_rad: f64) -> Self {
        let fx_px = f64::from(width_px) / 2.0 / (horizontal_fov_rad / 2.0).tan();
        Self {
            width_px,
            height_px,
            fx_px,
            fy_px: fx_px,
            cx_px: f64::from(width_px) / 2.0,
            cy_px: f64::from(height_px) / 2.0,
        }
    }

    /// The image point (u right, v down, px from the top-left corner) of a
    /// point in the optical frame; `None` behind the camera.
    pub fn project(&self, camera_from_point: &Point3<f64>) -> Option<(f64, f64)> {
        (camera_from_point.z > 0.0).then(|| {
            (
                self.fx_px * camera_from_point.x / camera_from_point.z + self.cx_px,
                self.fy_px * camera_from_point.y / camera_from_point.z + self.cy_px,
            )
        })
    }

    /// The intrinsic matrix K (the `k` of `CameraInfo`, row-major).
    pub fn k(&self) -> [f64; 9] {
        [self.fx_px, 0.0, self.cx_px, 0.0, self.fy_px, self.cy_px, 0.0, 0.0, 1.0]
    }
}

/// One camera of a rig.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSpec {
    /// The camera's name, a single Zenoh key chunk.
    pub name: String,
    /// Frames per second.
    pub rate_hz: f64,
    /// The pinhole model.
    pub intrinsics: Intrinsics,
    /// What the camera is fixed to.
    pub mount: Mount,
    /// The optical frame in the mount's frame.
    pub mount_from_camera: Isometry3<f64>,
    /// JPEG quality, 1–100.
    pub jpeg_quality: u8,
}

impl CameraSpec {
    /// The optical frame's name, `<camera>_optical` (`header.frame_id`).
    pub fn optical_frame(&self) -> String {
        format!("{}_optical", self.name)
    }

    /// The `CameraInfo` of this camera, stamped `stamp`.
    pub fn camera_info(&self, stamp: openarm_msgs::Time) -> openarm_msgs::CameraInfo {
        let i = &self.intrinsics;
        openarm_msgs::CameraInfo {
            header: openarm_msgs::Header {
                stamp,
                frame_id: self.optical_frame(),
            },
            height: i.height_px,
            width: i.width_px,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: i.k(),
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                i.fx_px, 0.0, i.cx_px, 0.0, 0.0, i.fy_px, i.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: openarm_msgs::RegionOfInterest::default(),
        }
    }
}

/// The optical frame at `position`, looking at `look_at`, with `up`
/// towards the top of the image (ROS optical axes: z forward, x right, y down).
pub fn look_at(position: &Point3<f64>, look_at: &Point3<f64>, up: &Vector3<f64>) -> Option<Isometry3<f64>> {
    let z = (look_at - position).try_normalize(1e-9)?;
    let x = z.cross(up).try_normalize(1e-9)?;
    let y = z.cross(&x);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Some(Isometry3::from_parts(
        Translation3::from(position.coords),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// The cameras of a rig, names unique.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// In file order.
    pub cameras: Vec<CameraSpec>,
}

impl Rig {
    /// The simulated lab's rig ([`SIM_RIG_TOML`]).
    pub fn sim() -> Self {
        // The shipped rig is checked by the tests; a failure here is a bug.
        #[expect(clippy::expect_used, reason = "the shipped rig is parsed in the tests")]
        Self::from_toml_str(SIM_RIG_TOML).expect("the shipped rig parses")
    }

    /// Parse a rig file's text.
    pub fn from_toml_str(text: &str) -> Result<Self, CameraError> {
        let file: RigFile = toml::from_str(text).map_err(|e| CameraError::Rig(e.message().to_owned()))?;
        if file.camera.is_empty() {
            return Err(CameraError::Rig("the rig has no [[camera]]".into()));
        }
        let mut names = BTreeSet::new();
        let mut cameras = Vec::new();
        for c in file.camera {
            let bad = |what: String| CameraError::Rig(format!("camera `{}`: {what}", c.name));
            if !openarm_msgs::keys::is_key_chunk(&c.name) {
                return Err(bad(
                    "the name must be letters, digits, '_' or '-' (it is a Zenoh key chunk)".into(),
                ));
            }
            if !names.insert(c.name.clone()) {
                return Err(bad("two cameras have this name".into()));
            }
            if !(16..=4096).contains(&c.width_px) || !(16..=4096).contains(&c.height_px) {
                return Err(bad(format!(
                    "{}×{} px is outside 16..4096 in width or height",
                    c.width_px, c.height_px
                )));
            }
            if !(c.rate_hz > 0.0 && c.rate_hz <= 240.0) {
                return Err(bad(format!("rate_hz {} is outside (0, 240]", c.rate_hz)));
            }
            if !(c.horizontal_fov_deg > 1.0 && c.horizontal_fov_deg < 170.0) {
                return Err(bad(format!(
                    "horizontal_fov_deg {} is outside (1, 170)",
                    c.horizontal_fov_deg
                )));
            }
            if !(1..=100).contains(&c.jpeg_quality) {
                return Err(bad(format!("jpeg_quality {} is outside 1..=100", c.jpeg_quality)));
            }
            let finite = c
                .position_m
                .iter()
                .chain(&c.look_at_m)
                .chain(&c.up)
                .all(|v| v.is_finite());
            let pose = finite
                .then(|| {
                    look_at(
                        &Point3::from(c.position_m),
                        &Point3::from(c.look_at_m),
                        &Vector3::from(c.up),
                    )
                })
                .flatten()
                .ok_or_else(|| {
                    bad("position_m, look_at_m and up must be finite, apart, and up not along the view".into())
                })?;
            cameras.push(CameraSpec {
                intrinsics: Intrinsics::from_fov(c.width_px, c.height_px, c.horizontal_fov_deg.to_radians()),
                name: c.name,
                rate_hz: c.rate_hz,
                mount: c.mount,
                mount_from_camera: pose,
                jpeg_quality: c.jpeg_quality,
            });
        }
        Ok(Self { cameras })
    }

    /// Every camera at `rate_hz` (in (0, 240]).
    pub fn with_rate_hz(mut self, rate_hz: f64) -> Result<Self, CameraError> {
        if !(rate_hz > 0.0 && rate_hz <= 240.0) {
            return Err(CameraError::Rig(format!("rate {rate_hz} Hz is outside (0, 240]")));
        }
        for c in &mut self.cameras {
            c.rate_hz = rate_hz;
        }
        Ok(self)
    }

    /// The cameras named in `names` (in that order), or an error naming the unknown one.
    pub fn select(&self, names: &[String]) -> Result<Self, CameraError> {
        let mut cameras = Vec::new();
        for n in names {
            let c = self.cameras.iter().find(|c| &c.name == n).ok_or_else(|| {
                CameraError::Rig(format!(
                    "no camera `{n}` in the rig (it has {})",
                    self.cameras
                        .iter()
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
            cameras.push(c.clone());
        }
        Ok(Self { cameras })
    }
}
