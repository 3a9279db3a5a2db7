//! What a simulated camera sees: the follower arms (links as capsules, by
//! forward kinematics of the robot's model), their grippers, and the
//! entries of a `SceneState`, all in the scene's frame.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use openarm_kinematics::{ArmModel, JOINT_COUNT, JointVector, RobotModel, Side};
use openarm_msgs::{ArmState, SCENE_ROBOT_BASE, SceneState};

use crate::render::{Ground, Primitive, Shape};
use crate::rig::{CameraSpec, Mount};

/// Gripper motor angle when fully open (v1.0: 0 closed … −1.05 rad open;
/// the simulated lab opens to −0.8).
pub const GRIPPER_OPEN_RAD: f64 = -0.8;

/// One follower's joints and gripper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmPose {
    /// j1..j7, rad.
    pub q_rad: JointVector,
    /// Gripper motor angle, rad.
    pub gripper_rad: f64,
}

impl ArmPose {
    /// From a follower's `ArmState` (`None` unless 7 joints and a gripper, all finite).
    pub fn from_state(state: &ArmState) -> Option<Self> {
        if state.position.len() != JOINT_COUNT + 1 || state.position.iter().any(|p| !p.is_finite()) {
            return None;
        }
        Some(Self {
            q_rad: JointVector::from_fn(|j, _| state.position[j]),
            gripper_rad: state.position[JOINT_COUNT],
        })
    }
}

/// The scene's poses: the robot base and the named entries.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneView {
    /// The robot base frame in the scene's frame.
    pub world_from_base: Isometry3<f64>,
    /// The other entries (objects, goals, targets) by name.
    pub entries: Vec<(String, Isometry3<f64>)>,
}

impl Default for SceneView {
    fn default() -> Self {
        Self {
            world_from_base: Isometry3::identity(),
            entries: Vec::new(),
        }
    }
}

impl SceneView {
    /// From a `SceneState` (entries with malformed poses are left out;
    /// without a `robot_base` entry the base is the scene's frame).
    pub fn from_state(state: &SceneState) -> Self {
        let mut view = Self::default();
        for (i, name) in state.name.iter().enumerate() {
            let (Some(p), Some(q)) = (
                state.position_m.get(3 * i..3 * i + 3),
                state.orientation_xyzw.get(4 * i..4 * i + 4),
            ) else {
                continue;
            };
            if p.iter().chain(q).any(|v| !v.is_finite()) {
                continue;
            }
            let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
            let pose = Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rotation);
            if name == SCENE_ROBOT_BASE {
                view.world_from_base = pose;
            } else {
                view.entries.push((name.clone(), pose));
            }
        }
        view
    }
}

/// The simulated world a camera renders: the robot's model and the table.
#[derive(Clone, Debug)]
pub struct SimWorld {
    model: RobotModel,
    /// The table top.
    pub ground: Ground,
}

const ARM_RGB: [[u8; 3]; 2] = [[70, 110, 200], [200, 90, 70]];
const LINK_RADIUS_M: [f64; 8] = [0.05, 0.045, 0.045, 0.04, 0.04, 0.035, 0.035, 0.03];

impl SimWorld {
    /// The world of `model`, a table top at `table_z_m` in the scene's frame.
    pub fn new(model: RobotModel, table_z_m: f64) -> Self {
        Self {
            model,
            ground: Ground {
                z_m: table_z_m,
                tile_m: 0.05,
            },
        }
    }

    /// The robot's model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The model of follower `arm` (0 left, 1 right, as mounts index them).
    pub fn arm_model(&self, arm: usize) -> &ArmModel {
        self.model.arm(if arm == 0 { Side::Left } else { Side::Right })
    }

    /// The follower `arm`'s tool frame in the scene's frame.
    pub fn world_from_tool(&self, arm: usize, pose: &ArmPose, scene: &SceneView) -> Isometry3<f64> {
        scene.world_from_base * self.arm_model(arm).base_from_tcp(&pose.q_rad)
    }

    /// A camera's optical frame in the scene's frame; `None` for a tool
    /// camera whose arm has no pose.
    pub fn world_from_camera(
        &self,
        camera: &CameraSpec,
        arms: &[Option<ArmPose>; 2],
        scene: &SceneView,
    ) -> Option<Isometry3<f64>> {
        match camera.mount {
            Mount::World => Some(camera.mount_from_camera),
            Mount::LeftFollowerTool | Mount::RightFollowerTool => {
                let arm = camera.mount.arm()?;
                let pose = arms[arm].as_ref()?;
                Some(self.world_from_tool(arm, pose, scene) * camera.mount_from_camera)
            }
        }
    }

    /// The primitives of the arms (those with a pose) and the scene.
    pub fn primitives(&self, arms: &[Option<ArmPose>; 2], scene: &SceneView) -> Vec<Primitive> {
        let mut out = Vec::new();
        // The torso between the two shoulders, and its column to the floor.
        let base = |p: Point3<f64>| scene.world_from_base * p;
        let torso = [0.55, 0.55, 0.58];
        out.push(Primitive {
            shape: Shape::Capsule {
                a: base(Point3::new(-0.05, 0.0, 0.70)),
                b: base(Point3::new(-0.05, 0.0, 0.80)),
                radius_m: 0.07,
            },
            rgb: [200, 200, 205],
        });
        out.push(Primitive {
            shape: Shape::Capsule {
                a: base(Point3::new(-0.10, 0.0, 0.0)),
                b: base(Point3::new(-0.10, 0.0, 0.68)),
                radius_m: 0.05,
            },
            rgb: torso.map(|c| (c * 255.0) as u8),
        });
        for (arm, pose) in arms.iter().enumerate() {
            let Some(pose) = pose else { continue };
            let model = self.arm_model(arm);
            let links = model.link_poses(&pose.q_rad);
            let world = |p: &Isometry3<f64>| scene.world_from_base * Point3::from(p.translation.vector);
            let origins: Vec<Point3<f64>> = links.base_from_link.iter().map(world).collect();
            for (i, pair) in origins.windows(2).enumerate() {
                out.push(Primitive {
                    shape: Shape::Capsule {
                        a: pair[0],
                        b: pair[1],
                        radius_m: LINK_RADIUS_M[i],
                    },
                    rgb: ARM_RGB[arm],
                });
            }
            // The hand: from the wrist to the tool point, and two fingers
            // opened with the gripper along the tool's y axis.
            let tool = scene.world_from_base * model.base_from_tcp(&pose.q_rad);
            let wrist = origins[JOINT_COUNT];
            let tool_point = Point3::from(tool.translation.vector);
            let approach = tool.rotation * Vector3::z();
            let palm = tool_point - approach * 0.05;
            out.push(Primitive {
                shape: Shape::Capsule {
                    a: wrist,
                    b: palm,
                    radius_m: 0.028,
                },
                rgb: [60, 60, 66],
            });
            let open = (pose.gripper_rad / GRIPPER_OPEN_RAD).clamp(0.0, 1.0);
            let across = tool.rotation * Vector3::y() * (0.008 + 0.035 * open);
            for s in [-1.0, 1.0] {
                out.push(Primitive {
                    shape: Shape::Capsule {
                        a: palm + across * s,
                        b: tool_point + across * s,
                        radius_m: 0.008,
                    },
                    rgb: [235, 235, 235],
                });
            }
        }
        for (name, pose) in &scene.entries {
            let (rgb, radius_m) = match name.as_str() {
                "object" => ([220, 40, 40], 0.025),
                "place_goal" => ([40, 190, 60], 0.02),
                n if n.ends_with("_target") => ([240, 200, 30], 0.012),
                _ => ([200, 80, 200], 0.015),
            };
            out.push(Primitive {
                shape: Shape::Sphere {
                    center: Point3::from(pose.translation.vector),
                    radius_m,
                },
                rgb,
            });
        }
        out
    }
}
