//! A fully connected layer, `y = x Wᵀ + b`, with candle-nn's variable names
//! and shapes (`weight` `(out, in)`, `bias` `(out)`: checkpoints load either
//! way) and a faster training step.
//!
//! candle-nn adds the bias with `broadcast_add`, whose backward pass sums
//! the output gradient over the batch with candle's general reduction (an
//! integer division per element for a reduction over the first axis),
//! which `perf` showed among a training step's largest costs. Adding it as
//! `1 bᵀ` (a rank-1 matrix
//! product) gives the same forward values, and its backward pass is one
//! matrix product (`1ᵀ ∂y`).

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use crate::ModelError;

/// `y = x Wᵀ + b` over the last axis of a 2-D input `(batch, in)`.
#[derive(Clone, Debug)]
pub struct Linear {
    weight: Tensor,
    bias: Tensor,
}

/// A layer of `in_dim` → `out_dim` under `vb` (`weight`, `bias`), created
/// with candle-nn's initialisation or loaded.
pub fn linear(in_dim: usize, out_dim: usize, vb: VarBuilder) -> Result<Linear, ModelError> {
    let inner = candle_nn::linear(in_dim, out_dim, vb)?;
    Ok(Linear {
        weight: inner.weight().clone(),
        bias: inner
            .bias()
            .cloned()
            .ok_or_else(|| ModelError::Config("a linear layer without a bias".into()))?,
    })
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let y = x.matmul(&self.weight.t()?)?;
        let batch = y.dim(0)?;
        let ones = Tensor::ones((batch, 1), y.dtype(), y.device())?;
        y + ones.matmul(&self.bias.unsqueeze(0)?)?
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};
    use candle_nn::VarMap;

    #[test]
    fn forward_and_gradients_match_candle_nns_layer() {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let ours = linear(5, 3, vb.pp("l")).unwrap();
        crate::init::reseed(&varmap, 7).unwrap();
        // Non-zero biases, so that their gradient is tested.
        let bias = varmap.data().lock().unwrap()["l.bias"].clone();
        bias.set(&Tensor::new(&[0.5f32, -1.0, 2.0], &Device::Cpu).unwrap())
            .unwrap();
        let reference = candle_nn::Linear::new(ours.weight.clone(), Some(ours.bias.clone()));
        let x = Var::new(
            &[[0.1f32, -0.2, 0.3, 0.4, -0.5], [1.0, 2.0, -3.0, 0.5, 0.25]],
            &Device::Cpu,
        )
        .unwrap();
        let a = ours.forward(x.as_tensor()).unwrap();
        let b = reference.forward(x.as_tensor()).unwrap();
        assert_eq!(a.to_vec2::<f32>().unwrap(), b.to_vec2::<f32>().unwrap());
        // A loss that weights each output differently.
        let w = Tensor::new(&[[1.0f32, -2.0, 3.0], [0.5, 4.0, -1.0]], &Device::Cpu).unwrap();
        let ga = (a * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let gb = (b * &w).unwrap().sum_all().unwrap().backward().unwrap();
        for t in [x.as_tensor(), &ours.weight, &ours.bias] {
            let (ga, gb) = (ga.get(t).unwrap(), gb.get(t).unwrap());
            let (ga, gb) = (
                ga.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                gb.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            );
            for (p, q) in ga.iter().zip(&gb) {
                assert!((p - q).abs() <= 1e-6 * q.abs().max(1.0), "{ga:?} vs {gb:?}");
            }
        }
        // The bias gradient is the column sums of the loss weights.
        let gbias = ga.get(&ours.bias).unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(gbias, vec![1.5, 2.0, 2.0]);
    }
}
