//! The robot model: joints, links, named frames and inertials, loaded from a
//! description file (`descriptions/*.toml`).

use std::fmt;
use std::str::FromStr;

use nalgebra::{Isometry3, Matrix3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::KinematicsError;

/// Number of actuated arm joints (the gripper is not part of the chain).
pub const JOINT_COUNT: usize = 7;

/// A joint vector of one arm, radians (or rad/s, rad/s², N m by context).
pub type JointVector = nalgebra::SVector<f64, JOINT_COUNT>;

/// Which arm of the bimanual robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Side {
    /// The robot's left arm (+y in the base frame).
    Left,
    /// The robot's right arm (−y in the base frame).
    Right,
}

impl Side {
    /// Both sides, left first.
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];

    /// Lower-case name, as used in descriptions and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Side {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "left" => Ok(Side::Left),
            "right" => Ok(Side::Right),
            other => Err(format!("unknown arm side `{other}`: expected left or right")),
        }
    }
}

/// Which OpenArm hardware version a model describes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ModelVersion {
    /// OpenArm 1.0 (`v10` URDF, tool frame `hand_tcp`).
    V10,
    /// OpenArm 2.0 (`v2` MJCF, tool frame `ee_control_point` at the wrist centre).
    V20,
}

impl ModelVersion {
    /// Short name (`v10` / `v20`).
    pub fn as_str(self) -> &'static str {
        match self {
            ModelVersion::V10 => "v10",
            ModelVersion::V20 => "v20",
        }
    }
}

impl fmt::Display for ModelVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ModelVersion {
    type Err = KinematicsError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "v1" | "v10" | "v1.0" => Ok(ModelVersion::V10),
            "v2" | "v20" | "v2.0" => Ok(ModelVersion::V20),
            other => Err(KinematicsError::UnknownModel(other.to_owned())),
        }
    }
}

/// Limits of one joint, from the description.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointLimits {
    /// Lowest allowed position.
    pub lower_rad: f64,
    /// Highest allowed position.
    pub upper_rad: f64,
    /// Velocity limit.
    pub velocity_rad_s: f64,
    /// Effort (torque) limit.
    pub effort_nm: f64,
}

impl JointLimits {
    /// `q` clamped into `[lower_rad, upper_rad]`.
    pub fn clamp(&self, q_rad: f64) -> f64 {
        q_rad.clamp(self.lower_rad, self.upper_rad)
    }

    /// Whether `q` lies within the limits (inclusive).
    pub fn contains(&self, q_rad: f64) -> bool {
        (self.lower_rad..=self.upper_rad).contains(&q_rad)
    }
}

/// Mass properties of a rigid body, in the frame of the link it belongs to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    /// Mass.
    pub mass_kg: f64,
    /// Centre of mass in the link frame.
    pub com_in_link_m: Vector3<f64>,
    /// Inertia tensor about the centre of mass, axes of the link frame (kg m²).
    pub inertia_about_com_kg_m2: Matrix3<f64>,
}

impl Inertial {
    /// A massless body.
    pub fn zero() -> Self {
        Self {
            mass_kg: 0.0,
            com_in_link_m: Vector3::zeros(),
            inertia_about_com_kg_m2: Matrix3::zeros(),
        }
    }

    /// The same body expressed in another frame: `link_from_body` maps body
    /// coordinates into the target link frame.
    pub fn transformed(&self, link_from_body: &Isometry3<f64>) -> Self {
        let r = link_from_body.rotation.to_rotation_matrix();
        Self {
            mass_kg: self.mass_kg,
            com_in_link_m: link_from_body.transform_point(&self.com_in_link_m.into()).coords,
            inertia_about_com_kg_m2: r.matrix() * self.inertia_about_com_kg_m2 * r.matrix().transpose(),
        }
    }

    /// Two bodies rigidly joined, both given in the same frame (parallel-axis theorem).
    pub fn combined(&self, other: &Inertial) -> Self {
        let mass_kg = self.mass_kg + other.mass_kg;
        if mass_kg <= 0.0 {
            return Self::zero();
        }
        let com = (self.com_in_link_m * self.mass_kg + other.com_in_link_m * other.mass_kg) / mass_kg;
        let shift = |body: &Inertial| {
            let d = body.com_in_link_m - com;
            body.inertia_about_com_kg_m2 + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * body.mass_kg
        };
        Self {
            mass_kg,
            com_in_link_m: com,
            inertia_about_com_kg_m2: shift(self) + shift(other),
        }
    }
}

/// One revolute joint and the link it moves.
#[derive(Clone, Debug)]
pub struct Joint {
    /// Joint name in the description (`joint1` … `joint7`).
    pub name: String,
    /// The joint frame at q = 0 in the parent link frame (URDF `origin`).
    pub parent_from_joint: Isometry3<f64>,
    /// Rotation axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// Position, velocity and effort limits.
    pub limits: JointLimits,
    /// Inertial of the child link, with every fixed frame below it lumped in.
    pub body: Inertial,
}

/// A named frame rigidly attached to one of the links.
#[derive(Clone, Debug)]
pub struct NamedFrame {
    /// Frame name (`hand_tcp`, `link8`, …).
    pub name: String,
    /// Which link carries the frame: 0 = the fixed `link0`, i = the child of joint i.
    pub link_index: usize,
    /// The frame in that link's frame.
    pub link_from_frame: Isometry3<f64>,
}

/// One arm: mount, seven joints, named frames.
#[derive(Clone, Debug)]
pub struct ArmModel {
    /// Hardware version.
    pub version: ModelVersion,
    /// Which arm.
    pub side: Side,
    /// `link0` (the arm's fixed base link) in the robot base frame.
    pub base_from_link0: Isometry3<f64>,
    /// Joints 1..7 in chain order.
    pub joints: [Joint; JOINT_COUNT],
    /// Named frames: `link0` … `link7` first, then the description's extras.
    pub frames: Vec<NamedFrame>,
    pub(crate) tool_frame: usize,
    pub(crate) wrist_frame: usize,
}

impl ArmModel {
    /// Index into [`ArmModel::frames`] of a frame by name.
    pub fn frame_index(&self, name: &str) -> Result<usize, KinematicsError> {
        self.frames
            .iter()
            .position(|f| f.name == name)
            .ok_or_else(|| KinematicsError::UnknownFrame {
                name: name.to_owned(),
                known: self
                    .frames
                    .iter()
                    .map(|f| f.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// The tool frame (`hand_tcp` on v10, `ee_control_point` on v20).
    pub fn tool_frame(&self) -> &NamedFrame {
        &self.frames[self.tool_frame]
    }

    /// The wrist-centre frame (`link7`, where the J5/J6/J7 axes meet).
    pub fn wrist_frame(&self) -> &NamedFrame {
        &self.frames[self.wrist_frame]
    }

    /// Lower and upper position limits as joint vectors.
    pub fn position_limits_rad(&self) -> (JointVector, JointVector) {
        (
            JointVector::from_fn(|i, _| self.joints[i].limits.lower_rad),
            JointVector::from_fn(|i, _| self.joints[i].limits.upper_rad),
        )
    }

    /// `q` clamped into the position limits.
    pub fn clamp_to_limits(&self, q_rad: &JointVector) -> JointVector {
        JointVector::from_fn(|i, _| self.joints[i].limits.clamp(q_rad[i]))
    }

    /// Whether every joint of `q` is within its position limits.
    pub fn within_limits(&self, q_rad: &JointVector) -> bool {
        (0..JOINT_COUNT).all(|i| self.joints[i].limits.contains(q_rad[i]))
    }
}

/// The whole bimanual robot.
#[derive(Clone, Debug)]
pub struct RobotModel {
    /// Hardware version.
    pub version: ModelVersion,
    /// The description's root frame in the robot base frame (identity on
    /// v10; the MJCF `arm_origin` at z = 0.698 m on v20).
    pub base_from_root: Isometry3<f64>,
    left: ArmModel,
    right: ArmModel,
}

const V10_TOML: &str = include_str!("../descriptions/openarm_v10.toml");
const V20_TOML: &str = include_str!("../descriptions/openarm_v20.toml");

impl RobotModel {
    /// The OpenArm 1.0 model shipped with the crate (`descriptions/openarm_v10.toml`).
    pub fn v10() -> Self {
        Self::from_toml_str(V10_TOML).unwrap_or_else(|e| unreachable!("shipped v10 description is broken: {e}"))
    }

    /// The OpenArm 2.0 model shipped with the crate (`descriptions/openarm_v20.toml`).
    pub fn v20() -> Self {
        Self::from_toml_str(V20_TOML).unwrap_or_else(|e| unreachable!("shipped v20 description is broken: {e}"))
    }

    /// The shipped model of a version.
    pub fn builtin(version: ModelVersion) -> Self {
        match version {
            ModelVersion::V10 => Self::v10(),
            ModelVersion::V20 => Self::v20(),
        }
    }

    /// The text of the shipped description of a version.
    pub fn builtin_description(version: ModelVersion) -> &'static str {
        match version {
            ModelVersion::V10 => V10_TOML,
            ModelVersion::V20 => V20_TOML,
        }
    }

    /// Parse a description (the format of `descriptions/*.toml`).
    pub fn from_toml_str(text: &str) -> Result<Self, KinematicsError> {
        let file: DescriptionFile = toml::from_str(text)?;
        file.into_model()
    }

    /// One arm.
    pub fn arm(&self, side: Side) -> &ArmModel {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
}

// ---------------------------------------------------------------------------
// Description file format (serde), converted into the model above.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DescriptionFile {
    model: String,
    tool_frame: String,
    wrist_frame: String,
    #[serde(default)]
    base_from_root: Option<PoseSpec>,
    arms: Vec<ArmSpec>,
}

#[derive(Deserialize, Clone, Copy)]
#[serde(deny_unknown_fields)]
struct PoseSpec {
    xyz: [f64; 3],
    rpy: [f64; 3],
}

impl PoseSpec {
    fn isometry(&self) -> Isometry3<f64> {
        let [x, y, z] = self.xyz;
        let [roll, pitch, yaw] = self.rpy;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        )
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ArmSpec {
    side: String,
    mount: PoseSpec,
    #[serde(default)]
    base_inertial: Option<InertialSpec>,
    joints: Vec<JointSpec>,
    #[serde(default)]
    frames: Vec<FrameSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointSpec {
    name: String,
    xyz: [f64; 3],
    rpy: [f64; 3],
    axis: [f64; 3],
    limits: JointLimits,
    inertial: InertialSpec,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameSpec {
    name: String,
    parent: String,
    xyz: [f64; 3],
    rpy: [f64; 3],
    #[serde(default)]
    inertial: Option<InertialSpec>,
}

/// Either a full tensor (URDF) or principal axes + diagonal (MJCF).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InertialSpec {
    mass_kg: f64,
    com: [f64; 3],
    /// [ixx, iyy, izz, ixy, ixz, iyz]
    #[serde(default)]
    inertia: Option<[f64; 6]>,
    #[serde(default)]
    principal_quat_wxyz: Option<[f64; 4]>,
    #[serde(default)]
    principal_diag: Option<[f64; 3]>,
}

impl InertialSpec {
    fn inertial(&self, where_: &str) -> Result<Inertial, KinematicsError> {
        let tensor = match (self.inertia, self.principal_quat_wxyz, self.principal_diag) {
            (Some([ixx, iyy, izz, ixy, ixz, iyz]), None, None) => {
                Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz)
            }
            (None, Some([w, x, y, z]), Some([a, b, c])) => {
                let r = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)).to_rotation_matrix();
                r.matrix() * Matrix3::from_diagonal(&Vector3::new(a, b, c)) * r.matrix().transpose()
            }
            _ => {
                return Err(KinematicsError::Description {
                    what: format!(
                        "{where_}: inertial needs either `inertia` or both `principal_quat_wxyz` and `principal_diag`"
                    ),
                });
            }
        };
        if !(self.mass_kg.is_finite() && self.mass_kg >= 0.0) {
            return Err(KinematicsError::Description {
                what: format!("{where_}: mass_kg must be finite and >= 0, got {}", self.mass_kg),
            });
        }
        Ok(Inertial {
            mass_kg: self.mass_kg,
            com_in_link_m: Vector3::from(self.com),
            inertia_about_com_kg_m2: tensor,
        })
    }
}

impl DescriptionFile {
    fn into_model(self) -> Result<RobotModel, KinematicsError> {
        let version: ModelVersion = self.model.parse()?;
        let mut left = None;
        let mut right = None;
        for arm in self.arms {
            let side: Side = arm.side.parse().map_err(|what| KinematicsError::Description { what })?;
            let model = arm.into_model(version, side, &self.tool_frame, &self.wrist_frame)?;
            let slot = match side {
                Side::Left => &mut left,
                Side::Right => &mut right,
            };
            if slot.replace(model).is_some() {
                return Err(KinematicsError::Description {
                    what: format!("the {side} arm is described twice"),
                });
            }
        }
        Ok(RobotModel {
            version,
            base_from_root: self
                .base_from_root
                .map(|p| p.isometry())
                .unwrap_or_else(Isometry3::identity),
            left: left.ok_or(KinematicsError::MissingArm(Side::Left))?,
            right: right.ok_or(KinematicsError::MissingArm(Side::Right))?,
        })
        .map(|mut robot| {
            // Mounts are given in the root frame; the model works in the base frame.
            let base_from_root = robot.base_from_root;
            robot.left.base_from_link0 = base_from_root * robot.left.base_from_link0;
            robot.right.base_from_link0 = base_from_root * robot.right.base_from_link0;
            robot
        })
    }
}

impl ArmSpec {
    fn into_model(
        self,
        version: ModelVersion,
        side: Side,
        tool_frame: &str,
        wrist_frame: &str,
    ) -> Result<ArmModel, KinematicsError> {
        if self.joints.len() != JOINT_COUNT {
            return Err(KinematicsError::Description {
                what: format!("{side} arm has {} joints, expected {JOINT_COUNT}", self.joints.len()),
            });
        }
        let mut joints = Vec::with_capacity(JOINT_COUNT);
        for (i, j) in self.joints.iter().enumerate() {
            let where_ = format!("{side} arm, {}", j.name);
            let axis = Unit::try_new(Vector3::from(j.axis), 1e-9).ok_or_else(|| KinematicsError::Description {
                what: format!("{where_}: axis {:?} has zero length", j.axis),
            })?;
            let ordered = matches!(
                j.limits.lower_rad.partial_cmp(&j.limits.upper_rad),
                Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
            );
            if !ordered {
                return Err(KinematicsError::Description {
                    what: format!(
                        "{where_}: lower limit {} is above upper limit {}",
                        j.limits.lower_rad, j.limits.upper_rad
                    ),
                });
            }
            let expected = format!("joint{}", i + 1);
            if j.name != expected {
                return Err(KinematicsError::Description {
                    what: format!(
                        "{side} arm: joint {} is named `{}`, expected `{expected}`",
                        i + 1,
                        j.name
                    ),
                });
            }
            joints.push(Joint {
                name: j.name.clone(),
                parent_from_joint: PoseSpec { xyz: j.xyz, rpy: j.rpy }.isometry(),
                axis,
                limits: j.limits,
                body: j.inertial.inertial(&where_)?,
            });
        }
        let mut frames: Vec<NamedFrame> = (0..=JOINT_COUNT)
            .map(|i| NamedFrame {
                name: format!("link{i}"),
                link_index: i,
                link_from_frame: Isometry3::identity(),
            })
            .collect();
        for f in &self.frames {
            let where_ = format!("{side} arm, frame {}", f.name);
            if frames.iter().any(|g| g.name == f.name) {
                return Err(KinematicsError::Description {
                    what: format!("{where_}: name used twice"),
                });
            }
            let parent = frames
                .iter()
                .find(|g| g.name == f.parent)
                .ok_or_else(|| KinematicsError::Description {
                    what: format!("{where_}: parent `{}` is not defined above it", f.parent),
                })?;
            let link_index = parent.link_index;
            let link_from_frame = parent.link_from_frame * PoseSpec { xyz: f.xyz, rpy: f.rpy }.isometry();
            if let Some(spec) = &f.inertial {
                let body = spec.inertial(&where_)?.transformed(&link_from_frame);
                if link_index == 0 {
                    return Err(KinematicsError::Description {
                        what: format!("{where_}: inertial frames on link0 do not move; give them as base_inertial"),
                    });
                }
                let j = &mut joints[link_index - 1];
                j.body = j.body.combined(&body);
            }
            frames.push(NamedFrame {
                name: f.name.clone(),
                link_index,
                link_from_frame,
            });
        }
        let find = |name: &str| {
            frames
                .iter()
                .position(|f| f.name == name)
                .ok_or_else(|| KinematicsError::Description {
                    what: format!("{side} arm has no frame `{name}`"),
                })
        };
        let tool = find(tool_frame)?;
        let wrist = find(wrist_frame)?;
        if let Some(spec) = &self.base_inertial {
            spec.inertial(&format!("{side} arm, base_inertial"))?;
        }
        let joints: [Joint; JOINT_COUNT] = joints
            .try_into()
            .unwrap_or_else(|_| unreachable!("length checked above"));
        Ok(ArmModel {
            version,
            side,
            base_from_link0: self.mount.isometry(),
            joints,
            frames,
            tool_frame: tool,
            wrist_frame: wrist,
        })
    }
}
