//! Inference: one observation → one action chunk in physical units, and
//! the head's telemetry (R_t, gates) for the console.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use mcf_proto::{ArmFrameTelemetry, Observation, Policy};
use openarm_msgs::{ArmState, SceneState};

use crate::PolicyError;
use crate::checkpoint::{self, Checkpoint, CheckpointMeta};
use crate::features::{ARM_ACTION_DIMS, DataSpec, Kinematics, StepObservation};

/// A chunk: per step, per arm, `[dx, dy, dz (m), rx, ry, rz (rad), gripper (rad)]`.
pub type ActionChunk = Vec<Vec<[f64; ARM_ACTION_DIMS]>>;

/// A trained policy ready to act.
#[derive(Debug)]
pub struct PolicyRunner {
    meta: CheckpointMeta,
    policy: Policy,
    kin: Kinematics,
}

impl PolicyRunner {
    /// From a checkpoint folder. A checkpoint whose tensors do not fit its
    /// own configuration is an error naming the tensor.
    pub fn load(dir: &std::path::Path) -> Result<Self, PolicyError> {
        Self::from_checkpoint(checkpoint::load(dir)?)
    }

    /// From a loaded checkpoint.
    pub fn from_checkpoint(ckpt: Checkpoint) -> Result<Self, PolicyError> {
        let vb = VarBuilder::from_tensors(ckpt.weights, DType::F32, &Device::Cpu);
        let policy = Policy::new(&ckpt.meta.model, vb)
            .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", ckpt.dir.display())))?;
        let kin = Kinematics::new(&ckpt.meta.data)?;
        Ok(Self {
            meta: ckpt.meta,
            policy,
            kin,
        })
    }

    /// Its metadata.
    pub fn meta(&self) -> &CheckpointMeta {
        &self.meta
    }

    /// Its data layout.
    pub fn spec(&self) -> &DataSpec {
        &self.meta.data
    }

    /// The network.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// Refuse data of another layout, naming each difference.
    pub fn check_data(&self, data: &DataSpec) -> Result<(), PolicyError> {
        let differences = self.meta.data.incompatibilities(data);
        if differences.is_empty() {
            Ok(())
        } else {
            Err(PolicyError::DataDiffers { differences })
        }
    }

    /// The normalised state tensor of one step.
    pub fn state_tensor(&self, step: &StepObservation) -> Result<Tensor, PolicyError> {
        let mut v = step.state_vector(&self.kin);
        self.meta.stats.normalise_state(&mut v);
        let n = v.len();
        Ok(Tensor::from_vec(v, (1, n), &Device::Cpu)?)
    }

    /// Act on one step of `task`: the chunk and per-arm telemetry.
    pub fn act_on(
        &self,
        step: &StepObservation,
        task: &str,
    ) -> Result<(ActionChunk, Vec<ArmFrameTelemetry>), PolicyError> {
        let task = self.meta.data.task_index(task)?;
        let obs = Observation {
            state: self.state_tensor(step)?,
            task: Tensor::from_vec(vec![task], 1, &Device::Cpu)?,
        };
        let out = self.policy.forward(&obs)?;
        let actions = out.actions.get(0)?.to_vec3::<f32>()?;
        let chunk = actions
            .iter()
            .map(|step| {
                step.iter()
                    .enumerate()
                    .map(|(arm, a)| self.meta.stats.denormalise_action(arm, a))
                    .collect()
            })
            .collect();
        Ok((chunk, out.telemetry(0)?))
    }

    /// Act on the messages a robot node publishes (follower states in the
    /// checkpoint's arm order, the scene if the layout has one).
    pub fn act(
        &self,
        states: &[&ArmState],
        scene: Option<&SceneState>,
        task: &str,
    ) -> Result<(ActionChunk, Vec<ArmFrameTelemetry>), PolicyError> {
        let step = StepObservation::from_messages(&self.meta.data, states, scene)?;
        self.act_on(&step, task)
    }
}
