//! Fused CPU kernels for the training step, where candle's composite
//! backward pass allocates several tensors for one operation.
//!
//! [`relu`]. Candle 0.11 computes ReLU's gradient as
//! `grad · (x ≥ 0).to_dtype()`, with `zeros_like`, a comparison, a
//! conversion and a product (four batch-sized tensors per layer and step).
//! Here the forward pass and the gradient are one loop each, with the same
//! values (the gradient passes where `x ≥ 0`, as candle's does).
//!
//! [`action_loss`]. L_act (L1 + SmoothL1 + L1 over slices of the last axis)
//! takes about fifteen candle ops forward and as many backward, each
//! allocating a tensor of the batch's actions; here one loop forward and
//! one for the gradient.
//!
//! CPU only: a tensor on another device gets a clear error naming the op.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor};

fn contiguous<'a>(storage: &'a CpuStorage, layout: &Layout, op: &str) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(values) = storage else {
        candle_core::bail!("{op}: f32 tensors only");
    };
    let Some((start, end)) = layout.contiguous_offsets() else {
        candle_core::bail!("{op}: a contiguous tensor only");
    };
    Ok(&values[start..end])
}

/// What a kernel's `cpu_fwd` returns.
type OpResult = candle_core::Result<(CpuStorage, Shape)>;

/// Two contiguous f32 operands of the same length.
fn pair<'a>(
    (a, a_layout): (&'a CpuStorage, &Layout),
    (b, b_layout): (&'a CpuStorage, &Layout),
    op: &str,
) -> candle_core::Result<(&'a [f32], &'a [f32])> {
    let (a, b) = (contiguous(a, a_layout, op)?, contiguous(b, b_layout, op)?);
    if a.len() != b.len() {
        candle_core::bail!("{op}: operands of {} and {} values", a.len(), b.len());
    }
    Ok((a, b))
}

/// `max(x, 0)`, with a one-loop gradient.
pub fn relu(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(Relu)
}

struct Relu;

impl CustomOp1 for Relu {
    fn name(&self) -> &'static str {
        "fused-relu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> OpResult {
        let x = contiguous(storage, layout, self.name())?;
        let y: Vec<f32> = x.iter().map(|&v| v.max(0.0)).collect();
        Ok((CpuStorage::F32(y), layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(arg.apply_op2_no_bwd(&grad_res.contiguous()?, &ReluGrad)?))
    }
}

/// `∂x = ∂y · [x ≥ 0]` for the pair `(x, ∂y)`.
struct ReluGrad;

impl CustomOp2 for ReluGrad {
    fn name(&self) -> &'static str {
        "fused-relu-grad"
    }

    fn cpu_fwd(&self, a: &CpuStorage, a_layout: &Layout, b: &CpuStorage, b_layout: &Layout) -> OpResult {
        let (x, grad) = pair((a, a_layout), (b, b_layout), self.name())?;
        let out: Vec<f32> = x
            .iter()
            .zip(grad)
            .map(|(&x, &g)| if x >= 0.0 { g } else { 0.0 })
            .collect();
        Ok((CpuStorage::F32(out), a_layout.shape().clone()))
    }
}

/// L_act of `loss::action_loss` in one pass: per element of the last axis
/// `|e|` for the translation (0..3) and the rest (6..), SmoothL1(β) of
/// `|e|` for the rotation (3..6), summed per (sample, step, arm) and
/// averaged over them; its gradient with respect to `pred` in one pass
/// (`target` is data: no gradient).
pub fn action_loss(pred: &Tensor, target: &Tensor, beta: f64) -> candle_core::Result<Tensor> {
    let dims = pred.dims().last().copied().unwrap_or(0);
    pred.contiguous()?.apply_op2(
        &target.contiguous()?,
        ActionLoss {
            dims,
            beta: beta as f32,
            grad_scale: None,
        },
    )
}

/// The loss (`grad_scale: None`, a scalar) or its gradient with respect to
/// the prediction, scaled by the loss's own gradient (`Some`).
#[derive(Clone, Copy)]
struct ActionLoss {
    dims: usize,
    beta: f32,
    grad_scale: Option<f32>,
}

impl ActionLoss {
    /// The loss of one error `e` at position `i` of the last axis, and its
    /// derivative (candle's conventions at the kinks: `d|e|/de = 1` at 0).
    fn term(self, i: usize, e: f32) -> (f32, f32) {
        let a = e.abs();
        let sign = if e >= 0.0 { 1.0 } else { -1.0 };
        if (3..6).contains(&i) {
            let m = a.min(self.beta);
            (0.5 * m * m / self.beta + (a - m), sign * m / self.beta)
        } else {
            (a, sign)
        }
    }
}

impl CustomOp2 for ActionLoss {
    fn name(&self) -> &'static str {
        match self.grad_scale {
            None => "fused-action-loss",
            Some(_) => "fused-action-loss-grad",
        }
    }

    fn cpu_fwd(&self, a: &CpuStorage, a_layout: &Layout, b: &CpuStorage, b_layout: &Layout) -> OpResult {
        let (pred, target) = pair((a, a_layout), (b, b_layout), self.name())?;
        if self.dims == 0 || pred.len() % self.dims != 0 {
            candle_core::bail!("{}: {} values are not rows of {}", self.name(), pred.len(), self.dims);
        }
        let groups = (pred.len() / self.dims).max(1);
        let rows = pred.chunks_exact(self.dims).zip(target.chunks_exact(self.dims));
        let Some(scale) = self.grad_scale else {
            let mut total = 0.0f64;
            for (row_p, row_t) in rows {
                let row: f32 = (0..self.dims).map(|i| self.term(i, row_p[i] - row_t[i]).0).sum();
                total += f64::from(row);
            }
            return Ok((CpuStorage::F32(vec![(total / groups as f64) as f32]), Shape::from(())));
        };
        let per_group = scale / groups as f32;
        let mut out = Vec::with_capacity(pred.len());
        for (row_p, row_t) in rows {
            out.extend((0..self.dims).map(|i| self.term(i, row_p[i] - row_t[i]).1 * per_group));
        }
        Ok((CpuStorage::F32(out), a_layout.shape().clone()))
    }

    fn bwd(
        &self,
        pred: &Tensor,
        target: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = ActionLoss {
            grad_scale: Some(grad_res.to_scalar::<f32>()?),
            ..*self
        };
        Ok((Some(pred.apply_op2_no_bwd(target, &grad)?), None))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn relu_and_its_gradient_are_candles() {
        let values = [[-1.5f32, 0.0, 2.0], [3.0, -0.25, -0.0]];
        let x = Var::new(&values, &Device::Cpu).unwrap();
        let weights = Tensor::new(&[[1.0f32, 2.0, 3.0], [4.0, 5.0, 6.0]], &Device::Cpu).unwrap();
        let ours = relu(x.as_tensor()).unwrap();
        let theirs = x.as_tensor().relu().unwrap();
        assert_eq!(ours.to_vec2::<f32>().unwrap(), theirs.to_vec2::<f32>().unwrap());
        let g_ours = (ours * &weights).unwrap().sum_all().unwrap().backward().unwrap();
        let g_theirs = (theirs * &weights).unwrap().sum_all().unwrap().backward().unwrap();
        let a = g_ours.get(x.as_tensor()).unwrap().to_vec2::<f32>().unwrap();
        let b = g_theirs.get(x.as_tensor()).unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(a, b);
        // The gradient passes at 0 and -0 (x ≥ 0), not below.
        assert_eq!(a, vec![vec![0.0, 2.0, 3.0], vec![4.0, 0.0, 6.0]]);
    }

    #[test]
    fn the_fused_action_loss_and_its_gradient_are_the_composite_ones() {
        use rand::{Rng, SeedableRng, rngs::SmallRng};
        let mut rng = SmallRng::seed_from_u64(3);
        let shape = (4, 3, 2, 7);
        let n = 4 * 3 * 2 * 7;
        // Errors on both sides of β = 1 and of 0.
        let p: Vec<f32> = (0..n).map(|_| rng.random_range(-2.5..2.5)).collect();
        let t: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let pred = Var::from_tensor(&Tensor::from_vec(p, shape, &Device::Cpu).unwrap()).unwrap();
        let target = Tensor::from_vec(t, shape, &Device::Cpu).unwrap();
        let fused = action_loss(pred.as_tensor(), &target, 1.0).unwrap();
        let composite = crate::loss::composite_action_loss(pred.as_tensor(), &target, 1.0).unwrap();
        let (a, b) = (fused.to_scalar::<f32>().unwrap(), composite.to_scalar::<f32>().unwrap());
        assert!((a - b).abs() < 1e-5 * b.abs(), "{a} vs {b}");
        let grad = |loss: &Tensor| -> Vec<f32> {
            let grads = loss.backward().unwrap();
            grads
                .get(pred.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap()
        };
        let (ga, gb) = (grad(&fused), grad(&composite));
        for (x, y) in ga.iter().zip(&gb) {
            assert!((x - y).abs() <= 1e-6, "{x} vs {y}");
        }
        assert!(ga.iter().any(|g| g.abs() > 0.0));
    }

    #[test]
    fn a_tensor_of_another_dtype_is_a_named_error() {
        let x = Tensor::new(&[1.0f64, -1.0], &Device::Cpu).unwrap();
        let err = relu(&x).unwrap_err().to_string();
        assert!(err.contains("fused-relu: f32 tensors only"), "{err}");
    }
}
