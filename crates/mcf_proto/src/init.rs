//! Seeded initialisation. candle's CPU generator cannot be seeded
//! (`Device::set_seed` fails on the CPU), so every variable is overwritten
//! here from one seeded generator, in name order: the same seed and
//! configuration give bit-identical weights.
//!
//! * `*.weight` (out, in): uniform ±1/√in (PyTorch's `Linear` default);
//! * `*.bias`: zero;
//! * `*embeddings`: N(0, 1);
//! * `*dictionary` (K, 3, d): N(0, 1/3), so each B_k starts near an
//!   isometry in expectation.

use candle_core::Tensor;
use candle_nn::VarMap;
use rand::{Rng, SeedableRng, rngs::SmallRng};

use crate::ModelError;

fn normal(rng: &mut SmallRng) -> f32 {
    // Box–Muller.
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

/// Overwrite every variable of `varmap` from `seed`.
pub fn reseed(varmap: &VarMap, seed: u64) -> Result<(), ModelError> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| ModelError::Config("variable map lock poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = SmallRng::seed_from_u64(seed);
    for name in names {
        let Some(var) = data.get(name) else { continue };
        let shape = var.shape().clone();
        let n = shape.elem_count();
        let values: Vec<f32> = if name.ends_with(".bias") {
            vec![0.0; n]
        } else if name.ends_with("embeddings") {
            (0..n).map(|_| normal(&mut rng)).collect()
        } else if name.ends_with("dictionary") {
            let stdev = (1.0_f32 / 3.0).sqrt();
            (0..n).map(|_| normal(&mut rng) * stdev).collect()
        } else {
            let fan_in = shape.dims().last().copied().unwrap_or(1).max(1);
            let bound = 1.0 / (fan_in as f32).sqrt();
            (0..n).map(|_| rng.random_range(-bound..bound)).collect()
        };
        var.set(&Tensor::from_vec(values, shape, var.device())?)?;
    }
    Ok(())
}
