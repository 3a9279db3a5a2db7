//! End-effector deltas: the motion between two tool poses as a translation
//! Δx ∈ R³ (m) and a rotation Δr ∈ R³ (axis × angle, rad), expressed in a
//! chosen frame, and the inverse operation.
//!
//! Definitions, for poses `base_from_a` and `base_from_b`:
//! * world (base) components: `Δx_base = p_b − p_a`, `Δr_base = log(R_b R_aᵀ)`
//!   (the rotation applied on the left, in base coordinates);
//! * in a frame with rotation `base_from_frame`: `Δx = R_fᵀ Δx_base`,
//!   `Δr = R_fᵀ Δr_base`. [`DeltaFrame::Tool`] uses `R_a`, which makes `Δr`
//!   equal to `log(R_aᵀ R_b)`, the body-frame rotation.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A tool motion: translation and axis-angle rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EeDelta {
    /// Translation, m.
    pub translation_m: Vector3<f64>,
    /// Rotation as axis × angle, rad.
    pub rotation_rad: Vector3<f64>,
}

/// The frame whose axes the delta's components are expressed in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DeltaFrame {
    /// The robot base frame.
    Base,
    /// The starting tool frame (`base_from_a`'s rotation).
    Tool,
    /// Any other frame, given by its rotation in the base frame (for example
    /// a policy's motion-centric frame R_t).
    Custom(UnitQuaternion<f64>),
}

impl DeltaFrame {
    fn base_from_frame(&self, base_from_a: &Isometry3<f64>) -> UnitQuaternion<f64> {
        match self {
            DeltaFrame::Base => UnitQuaternion::identity(),
            DeltaFrame::Tool => base_from_a.rotation,
            DeltaFrame::Custom(r) => *r,
        }
    }
}

/// The delta that takes `base_from_a` to `base_from_b`, in `frame`.
pub fn pose_delta(base_from_a: &Isometry3<f64>, base_from_b: &Isometry3<f64>, frame: DeltaFrame) -> EeDelta {
    let r_f = frame.base_from_frame(base_from_a);
    let dx_base = base_from_b.translation.vector - base_from_a.translation.vector;
    let dr_base = (base_from_b.rotation * base_from_a.rotation.inverse()).scaled_axis();
    EeDelta {
        translation_m: r_f.inverse() * dx_base,
        rotation_rad: r_f.inverse() * dr_base,
    }
}

/// Apply a delta given in `frame` to `base_from_a`; the inverse of [`pose_delta`].
pub fn apply_delta(base_from_a: &Isometry3<f64>, delta: &EeDelta, frame: DeltaFrame) -> Isometry3<f64> {
    let r_f = frame.base_from_frame(base_from_a);
    let dx_base = r_f * delta.translation_m;
    let dr_base = r_f * delta.rotation_rad;
    Isometry3::from_parts(
        Translation3::from(base_from_a.translation.vector + dx_base),
        UnitQuaternion::from_scaled_axis(dr_base) * base_from_a.rotation,
    )
}
