//! AdamW (decoupled weight decay, Loshchilov & Hutter) over flat f32
//! buffers, and the learning-rate schedule of the paper's appendix B
//! (linear warmup, then cosine decay).
//!
//! Written here rather than taken from `candle_nn::AdamW` for two reasons:
//! its moments are private, so a run could not resume exactly from a
//! checkpoint; and it builds each update from a dozen allocating tensor
//! ops per variable (13 ms for 600 k parameters, measured), where one loop
//! over the buffer does the same work: here a candle in-place op on the
//! variable's own storage, with no copy and no allocation per step.

use std::cell::RefCell;
use std::collections::HashMap;

use candle_core::{CpuStorage, Layout, Tensor, Var, backprop::GradStore};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// AdamW hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamWConfig {
    /// β1.
    pub beta1: f64,
    /// β2.
    pub beta2: f64,
    /// ε.
    pub eps: f64,
    /// Decoupled weight decay (multiplied by the learning rate).
    pub weight_decay: f64,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 1e-4,
        }
    }
}

/// Linear warmup to `base_lr` over `warmup_steps`, then cosine decay to
/// `base_lr · final_lr_ratio` at `total_steps`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LrSchedule {
    /// Peak learning rate.
    pub base_lr: f64,
    /// Warmup steps.
    pub warmup_steps: u64,
    /// Steps of the whole run.
    pub total_steps: u64,
    /// Where the cosine ends, as a fraction of `base_lr`.
    pub final_lr_ratio: f64,
}

impl LrSchedule {
    /// The learning rate of step `step` (0-based).
    pub fn lr(&self, step: u64) -> f64 {
        if step < self.warmup_steps {
            return self.base_lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = self.total_steps.saturating_sub(self.warmup_steps).max(1);
        let progress = ((step - self.warmup_steps) as f64 / span as f64).min(1.0);
        let floor = self.base_lr * self.final_lr_ratio;
        floor + (self.base_lr - floor) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
    }
}

#[derive(Debug)]
struct Slot {
    name: String,
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// One variable's update, run by candle on the variable's storage in place
/// (its moments borrowed for the call).
struct Update<'a> {
    moments: RefCell<(&'a mut Vec<f32>, &'a mut Vec<f32>)>,
    b1: f32,
    b2: f32,
    step_size: f32,
    inv_sqrt_bias2: f32,
    decay: f32,
    eps: f32,
}

impl candle_core::InplaceOp2 for Update<'_> {
    fn name(&self) -> &'static str {
        "adamw-update"
    }

    fn cpu_fwd(
        &self,
        param: &mut CpuStorage,
        param_layout: &Layout,
        grad: &CpuStorage,
        grad_layout: &Layout,
    ) -> candle_core::Result<()> {
        let (CpuStorage::F32(p), CpuStorage::F32(g)) = (param, grad) else {
            candle_core::bail!("AdamW updates f32 variables with f32 gradients");
        };
        let (Some((p0, p1)), Some((g0, g1))) = (param_layout.contiguous_offsets(), grad_layout.contiguous_offsets())
        else {
            candle_core::bail!("AdamW needs a contiguous variable and gradient");
        };
        let (p, g) = (&mut p[p0..p1], &g[g0..g1]);
        let mut moments = self.moments.borrow_mut();
        let (ms, vs) = &mut *moments;
        if p.len() != g.len() || p.len() != ms.len() || p.len() != vs.len() {
            candle_core::bail!(
                "AdamW: a variable of {} values, its gradient {}, its moments {}",
                p.len(),
                g.len(),
                ms.len()
            );
        }
        let (b1, b2) = (self.b1, self.b2);
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(ms.iter_mut()).zip(vs.iter_mut()) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p = *p * self.decay - self.step_size * *m / (v.sqrt() * self.inv_sqrt_bias2 + self.eps);
        }
        Ok(())
    }
}

/// The optimiser: one slot per variable, in name order.
#[derive(Debug)]
pub struct AdamW {
    config: AdamWConfig,
    slots: Vec<Slot>,
    step: u64,
}

impl AdamW {
    /// For every variable of `varmap`, moments at zero.
    pub fn new(varmap: &VarMap, config: AdamWConfig) -> Result<Self, ModelError> {
        let data = varmap
            .data()
            .lock()
            .map_err(|_| ModelError::Config("variable map lock poisoned".into()))?;
        let mut slots: Vec<Slot> = data
            .iter()
            .map(|(name, var)| {
                let n = var.elem_count();
                Slot {
                    name: name.clone(),
                    var: var.clone(),
                    m: vec![0.0; n],
                    v: vec![0.0; n],
                }
            })
            .collect();
        slots.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(Self { config, slots, step: 0 })
    }

    /// Updates applied so far.
    pub fn steps_done(&self) -> u64 {
        self.step
    }

    /// One update with learning rate `lr`. Variables without a gradient
    /// (not reached by the loss) are left alone.
    pub fn step(&mut self, grads: &GradStore, lr: f64) -> Result<(), ModelError> {
        self.step += 1;
        let c = self.config;
        let t = self.step as i32;
        let bias1 = 1.0 - c.beta1.powi(t);
        let bias2 = 1.0 - c.beta2.powi(t);
        let (b1, b2) = (c.beta1 as f32, c.beta2 as f32);
        let step_size = (lr / bias1) as f32;
        let inv_sqrt_bias2 = (1.0 / bias2.sqrt()) as f32;
        let decay = (1.0 - lr * c.weight_decay) as f32;
        let eps = c.eps as f32;
        for slot in &mut self.slots {
            let Some(grad) = grads.get(slot.var.as_tensor()) else {
                continue;
            };
            let update = Update {
                moments: RefCell::new((&mut slot.m, &mut slot.v)),
                b1,
                b2,
                step_size,
                inv_sqrt_bias2,
                decay,
                eps,
            };
            // In place on the variable's own buffer: no copy of the
            // weights out and back, no allocation per step.
            slot.var.as_tensor().inplace_op2(&grad.contiguous()?, &update)?;
        }
        Ok(())
    }

    /// The moments as named tensors (`adamw.m.<var>`, `adamw.v.<var>`),
    /// for a checkpoint.
    pub fn state_tensors(&self) -> Result<HashMap<String, Tensor>, ModelError> {
        let mut out = HashMap::new();
        for slot in &self.slots {
            let shape = slot.var.shape().clone();
            let dev = slot.var.device();
            out.insert(
                format!("adamw.m.{}", slot.name),
                Tensor::from_vec(slot.m.clone(), shape.clone(), dev)?,
            );
            out.insert(
                format!("adamw.v.{}", slot.name),
                Tensor::from_vec(slot.v.clone(), shape, dev)?,
            );
        }
        Ok(out)
    }

    /// Restore moments saved by [`AdamW::state_tensors`] after `steps` updates.
    /// Every variable must have both moments with its own shape.
    pub fn load_state(&mut self, tensors: &HashMap<String, Tensor>, steps: u64) -> Result<(), ModelError> {
        for slot in &mut self.slots {
            for (which, buf) in [("m", &mut slot.m), ("v", &mut slot.v)] {
                let key = format!("adamw.{which}.{}", slot.name);
                let t = tensors
                    .get(&key)
                    .ok_or_else(|| ModelError::Input(format!("optimiser state has no `{key}`")))?;
                if t.shape() != slot.var.shape() {
                    return Err(ModelError::Input(format!(
                        "optimiser state `{key}` has shape {:?}, the variable has {:?}",
                        t.dims(),
                        slot.var.dims()
                    )));
                }
                *buf = t.flatten_all()?.to_vec1::<f32>()?;
            }
        }
        self.step = steps;
        Ok(())
    }
}
