//! Forward kinematics and the geometric Jacobian.

use nalgebra::{Isometry3, SMatrix, UnitQuaternion, Vector3};

use crate::{ArmModel, JOINT_COUNT, JointVector, KinematicsError};

/// Geometric Jacobian of one arm, 6 × 7, in base-frame coordinates.
///
/// Rows 0–2 map joint rates to the linear velocity of the frame's origin
/// (m/s), rows 3–5 to its angular velocity (rad/s).
pub type Jacobian = SMatrix<f64, 6, JOINT_COUNT>;

/// Poses of every link of one arm for one joint vector, in the robot base frame.
#[derive(Clone, Debug)]
pub struct LinkPoses {
    /// `base_from_link[i]`: link i (0 = the fixed `link0`, i = child of joint i).
    pub base_from_link: [Isometry3<f64>; JOINT_COUNT + 1],
}

impl ArmModel {
    /// Pose of every link for joint vector `q_rad`.
    pub fn link_poses(&self, q_rad: &JointVector) -> LinkPoses {
        let mut base_from_link = [self.base_from_link0; JOINT_COUNT + 1];
        for (i, joint) in self.joints.iter().enumerate() {
            let rotation = UnitQuaternion::from_axis_angle(&joint.axis, q_rad[i]);
            base_from_link[i + 1] =
                base_from_link[i] * joint.parent_from_joint * Isometry3::from_parts(Default::default(), rotation);
        }
        LinkPoses { base_from_link }
    }

    /// A named frame in the base frame (`hand_tcp`, `link4`, …).
    pub fn base_from_frame(&self, q_rad: &JointVector, frame: &str) -> Result<Isometry3<f64>, KinematicsError> {
        let index = self.frame_index(frame)?;
        Ok(self.base_from_frame_index(&self.link_poses(q_rad), index))
    }

    pub(crate) fn base_from_frame_index(&self, poses: &LinkPoses, index: usize) -> Isometry3<f64> {
        let frame = &self.frames[index];
        poses.base_from_link[frame.link_index] * frame.link_from_frame
    }

    /// The tool frame (`hand_tcp` on v10, `ee_control_point` on v20) in the base frame.
    pub fn base_from_tcp(&self, q_rad: &JointVector) -> Isometry3<f64> {
        self.base_from_frame_index(&self.link_poses(q_rad), self.tool_frame)
    }

    /// The wrist centre (`link7`) in the base frame.
    pub fn base_from_wrist(&self, q_rad: &JointVector) -> Isometry3<f64> {
        self.base_from_frame_index(&self.link_poses(q_rad), self.wrist_frame)
    }

    /// Geometric Jacobian at the tool frame's origin.
    pub fn jacobian(&self, q_rad: &JointVector) -> Jacobian {
        let poses = self.link_poses(q_rad);
        let tool = self.base_from_frame_index(&poses, self.tool_frame);
        self.jacobian_from_poses(&poses, &tool.translation.vector, JOINT_COUNT)
    }

    /// Geometric Jacobian at a named frame's origin. Columns of joints after
    /// the frame's link are zero.
    pub fn jacobian_at(&self, q_rad: &JointVector, frame: &str) -> Result<Jacobian, KinematicsError> {
        let index = self.frame_index(frame)?;
        let poses = self.link_poses(q_rad);
        let point = self.base_from_frame_index(&poses, index).translation.vector;
        Ok(self.jacobian_from_poses(&poses, &point, self.frames[index].link_index))
    }

    /// Columns for joints `0..moving` at `point_in_base`.
    pub(crate) fn jacobian_from_poses(
        &self,
        poses: &LinkPoses,
        point_in_base: &Vector3<f64>,
        moving: usize,
    ) -> Jacobian {
        let mut jacobian = Jacobian::zeros();
        for (i, joint) in self.joints.iter().enumerate().take(moving) {
            // The child link frame sits on the joint axis (URDF convention).
            let link = &poses.base_from_link[i + 1];
            let axis_in_base = link.rotation * joint.axis.into_inner();
            let linear = axis_in_base.cross(&(point_in_base - link.translation.vector));
            jacobian.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
            jacobian.fixed_view_mut::<3, 1>(3, i).copy_from(&axis_in_base);
        }
        jacobian
    }
}
