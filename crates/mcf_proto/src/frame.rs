//! The continuous 6D rotation representation (Zhou et al., CVPR 2019) and
//! the geodesic cosine used by L_smooth.
//!
//! **Convention: columns.** The 6 numbers are two 3-vectors `a1 = x[0..3]`,
//! `a2 = x[3..6]`; Gram–Schmidt gives
//! `b1 = a1/‖a1‖`, `b2 = (a2 − (b1·a2) b1)/‖·‖`, `b3 = b1 × b2`, and
//! `R = [b1 b2 b3]` **as columns**. So R's first column is `a1` normalised,
//! its second is `a2`'s part orthogonal to it, and the columns are the
//! motion-centric frame's x, y, z axes in world coordinates.

use candle_core::{D, Tensor};

use crate::ModelError;

/// Guards the normalisations against a zero vector (the gradient stays
/// finite; the network never has to produce exactly zero).
const NORM_EPS: f64 = 1e-12;

fn normalise(v: &Tensor) -> Result<Tensor, ModelError> {
    let norm = (v.sqr()?.sum_keepdim(D::Minus1)? + NORM_EPS)?.sqrt()?;
    Ok(v.broadcast_div(&norm)?)
}

fn dot(a: &Tensor, b: &Tensor) -> Result<Tensor, ModelError> {
    Ok((a * b)?.sum_keepdim(D::Minus1)?)
}

fn component(v: &Tensor, i: usize) -> Result<Tensor, ModelError> {
    Ok(v.narrow(D::Minus1, i, 1)?)
}

fn cross(a: &Tensor, b: &Tensor) -> Result<Tensor, ModelError> {
    let (a0, a1, a2) = (component(a, 0)?, component(a, 1)?, component(a, 2)?);
    let (b0, b1, b2) = (component(b, 0)?, component(b, 1)?, component(b, 2)?);
    let c0 = ((&a1 * &b2)? - (&a2 * &b1)?)?;
    let c1 = ((&a2 * &b0)? - (&a0 * &b2)?)?;
    let c2 = ((&a0 * &b1)? - (&a1 * &b0)?)?;
    Ok(Tensor::cat(&[c0, c1, c2], D::Minus1)?)
}

/// `(..., 6)` → `(..., 3, 3)` rotation matrices, columns convention
/// (`R[..., i, j]` is component i of axis j).
pub fn rotation_from_6d(x: &Tensor) -> Result<Tensor, ModelError> {
    if x.dims().last() != Some(&6) {
        return Err(ModelError::Input(format!(
            "6D rotations need a last dimension of 6, got {:?}",
            x.dims()
        )));
    }
    let a1 = x.narrow(D::Minus1, 0, 3)?;
    let a2 = x.narrow(D::Minus1, 3, 3)?;
    let b1 = normalise(&a1)?;
    let b2 = normalise(&(&a2 - b1.broadcast_mul(&dot(&b1, &a2)?)?)?)?;
    let b3 = cross(&b1, &b2)?;
    Ok(Tensor::stack(&[b1, b2, b3], D::Minus1)?)
}

/// `cos θ = (tr(R_a R_bᵀ) − 1) / 2` for `(..., 3, 3)` rotations, shape `(...)`.
/// `tr(R_a R_bᵀ) = Σ_ij R_a[i,j] R_b[i,j]`.
pub fn geodesic_cos(r_a: &Tensor, r_b: &Tensor) -> Result<Tensor, ModelError> {
    let trace = (r_a * r_b)?.sum(D::Minus1)?.sum(D::Minus1)?;
    Ok(((trace - 1.0)? * 0.5)?)
}
