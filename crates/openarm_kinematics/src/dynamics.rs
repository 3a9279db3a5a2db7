//! Rigid-body dynamics of one arm: recursive Newton–Euler inverse dynamics,
//! gravity, joint-space mass matrix and forward dynamics.
//!
//! The arm base is fixed; gravity is `-z` of the robot base frame
//! (docs/hardware.md §5.1). Friction and motor rotor inertia are not part of the
//! rigid-body model (the simulator adds them).

use nalgebra::{Matrix3, SMatrix, Vector3};

use crate::{ArmModel, JOINT_COUNT, JointVector, KinematicsError};

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY_M_S2: f64 = 9.80665;

/// Joint-space mass (inertia) matrix, kg m².
pub type MassMatrix = SMatrix<f64, JOINT_COUNT, JOINT_COUNT>;

impl ArmModel {
    /// Inverse dynamics τ(q, q̇, q̈) by recursive Newton–Euler, including
    /// gravity of magnitude `gravity_m_s2` along −z of the base frame.
    pub fn inverse_dynamics(
        &self,
        q_rad: &JointVector,
        qd_rad_s: &JointVector,
        qdd_rad_s2: &JointVector,
        gravity_m_s2: f64,
    ) -> JointVector {
        let poses = self.link_poses(q_rad);
        // Forward pass, in base-frame coordinates. The base accelerates
        // upwards at g, which is equivalent to gravity acting on every link.
        let mut omega = Vector3::zeros();
        let mut alpha = Vector3::zeros();
        let mut accel_origin = Vector3::new(0.0, 0.0, gravity_m_s2);
        let mut origin_prev = poses.base_from_link[0].translation.vector;

        let mut axes = [Vector3::zeros(); JOINT_COUNT];
        let mut origins = [Vector3::zeros(); JOINT_COUNT];
        let mut force = [Vector3::zeros(); JOINT_COUNT];
        let mut moment = [Vector3::zeros(); JOINT_COUNT];
        let mut com_offsets = [Vector3::zeros(); JOINT_COUNT];

        for (i, joint) in self.joints.iter().enumerate() {
            let link = &poses.base_from_link[i + 1];
            let axis = link.rotation * joint.axis.into_inner();
            let origin = link.translation.vector;
            // The joint origin is fixed in the parent link.
            let r = origin - origin_prev;
            accel_origin += alpha.cross(&r) + omega.cross(&omega.cross(&r));
            let omega_parent = omega;
            omega += axis * qd_rad_s[i];
            alpha += axis * qdd_rad_s2[i] + omega_parent.cross(&(axis * qd_rad_s[i]));

            let body = &joint.body;
            let com_offset = link.rotation * body.com_in_link_m;
            let accel_com = accel_origin + alpha.cross(&com_offset) + omega.cross(&omega.cross(&com_offset));
            let rot = link.rotation.to_rotation_matrix();
            let inertia_in_base: Matrix3<f64> = rot.matrix() * body.inertia_about_com_kg_m2 * rot.matrix().transpose();

            force[i] = accel_com * body.mass_kg;
            moment[i] = inertia_in_base * alpha + omega.cross(&(inertia_in_base * omega));
            axes[i] = axis;
            origins[i] = origin;
            com_offsets[i] = com_offset;
            origin_prev = origin;
        }

        // Backward pass: wrench transmitted through each joint, moments about
        // the joint origin.
        let mut tau = JointVector::zeros();
        let mut f_child = Vector3::zeros();
        let mut n_child = Vector3::zeros();
        let mut origin_child = Vector3::zeros();
        for i in (0..JOINT_COUNT).rev() {
            let f = force[i] + f_child;
            let mut n = moment[i] + com_offsets[i].cross(&force[i]) + n_child;
            if i + 1 < JOINT_COUNT {
                n += (origin_child - origins[i]).cross(&f_child);
            }
            tau[i] = axes[i].dot(&n);
            f_child = f;
            n_child = n;
            origin_child = origins[i];
        }
        tau
    }

    /// Gravity torques g(q): the joint torques that hold the arm still at `q`
    /// under standard gravity.
    pub fn gravity_torques(&self, q_rad: &JointVector) -> JointVector {
        self.inverse_dynamics(
            q_rad,
            &JointVector::zeros(),
            &JointVector::zeros(),
            STANDARD_GRAVITY_M_S2,
        )
    }

    /// Coriolis, centrifugal and gravity torques: c(q, q̇) + g(q).
    pub fn bias_torques(&self, q_rad: &JointVector, qd_rad_s: &JointVector) -> JointVector {
        self.inverse_dynamics(q_rad, qd_rad_s, &JointVector::zeros(), STANDARD_GRAVITY_M_S2)
    }

    /// Joint-space mass matrix M(q), column by column from RNEA with unit
    /// accelerations and no gravity.
    pub fn mass_matrix(&self, q_rad: &JointVector) -> MassMatrix {
        let zero = JointVector::zeros();
        let mut m = MassMatrix::zeros();
        for j in 0..JOINT_COUNT {
            let mut unit = JointVector::zeros();
            unit[j] = 1.0;
            m.set_column(j, &self.inverse_dynamics(q_rad, &zero, &unit, 0.0));
        }
        // Symmetrise away rounding.
        (m + m.transpose()) * 0.5
    }

    /// Forward dynamics q̈ = M⁻¹ (τ − c(q, q̇) − g(q)) under standard
    /// gravity. `extra_inertia_kg_m2` is added to the diagonal of M (motor
    /// rotor inertia reflected through the gearbox, "armature").
    pub fn forward_dynamics(
        &self,
        q_rad: &JointVector,
        qd_rad_s: &JointVector,
        tau_nm: &JointVector,
        extra_inertia_kg_m2: &JointVector,
    ) -> Result<JointVector, KinematicsError> {
        let mut m = self.mass_matrix(q_rad);
        for i in 0..JOINT_COUNT {
            m[(i, i)] += extra_inertia_kg_m2[i];
        }
        let rhs = tau_nm - self.bias_torques(q_rad, qd_rad_s);
        m.cholesky()
            .map(|c| c.solve(&rhs))
            .ok_or(KinematicsError::MassMatrixNotPositiveDefinite)
    }

    /// Potential energy of the moving links under standard gravity, J
    /// (zero at base height). Used to check [`ArmModel::gravity_torques`].
    pub fn potential_energy_j(&self, q_rad: &JointVector) -> f64 {
        let poses = self.link_poses(q_rad);
        self.joints
            .iter()
            .enumerate()
            .map(|(i, joint)| {
                let com = poses.base_from_link[i + 1].transform_point(&joint.body.com_in_link_m.into());
                joint.body.mass_kg * STANDARD_GRAVITY_M_S2 * com.z
            })
            .sum()
    }

    /// Kinetic energy ½ Σ (m v_c² + ωᵀ I ω) from link velocities, J. An
    /// independent check of [`ArmModel::mass_matrix`] (KE = ½ q̇ᵀ M q̇).
    pub fn kinetic_energy_j(&self, q_rad: &JointVector, qd_rad_s: &JointVector) -> f64 {
        let poses = self.link_poses(q_rad);
        let mut energy = 0.0;
        for (i, joint) in self.joints.iter().enumerate() {
            let link = &poses.base_from_link[i + 1];
            let com = link.transform_point(&joint.body.com_in_link_m.into()).coords;
            let jac = self.jacobian_from_poses(&poses, &com, i + 1);
            let twist = jac * qd_rad_s;
            let v = twist.fixed_rows::<3>(0).into_owned();
            let w = twist.fixed_rows::<3>(3).into_owned();
            let rot = link.rotation.to_rotation_matrix();
            let inertia = rot.matrix() * joint.body.inertia_about_com_kg_m2 * rot.matrix().transpose();
            energy += 0.5 * joint.body.mass_kg * v.norm_squared() + 0.5 * w.dot(&(inertia * w));
        }
        energy
    }
}
