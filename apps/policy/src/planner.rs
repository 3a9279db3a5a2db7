//! Chunks of tool deltas to joint waypoints: what `policy run`'s inference
//! thread and the benchmark's rollouts execute. Pure (no I/O, no clock):
//! per arm, each step's delta is applied in the checkpoint's action frame
//! to the pose the step before reached, and solved by IK seeded from the
//! joints the step before solved to (damped for tracking, joint limits as
//! an active set, optionally the demonstrations' mean posture as the
//! null-space rest). A step IK cannot reach (beyond the tolerances, or a
//! joint jump) ends the chunk there.

use openarm_kinematics::{
    DeltaFrame, EeDelta, IkOptions, IkSolution, IkTarget, JointVector, ModelVersion, RobotModel, Side, apply_delta,
};

use crate::PolicyError;
use crate::executor::{ArmJoints, JointChunk};
use crate::features::ARM_STATE_DIMS;
use crate::node::{RestPosture, RunConfig};
use crate::runner::{ActionChunk, PolicyRunner};

/// Turns chunks of tool deltas into joint waypoints.
#[derive(Clone, Debug)]
pub struct ChunkPlanner {
    model: RobotModel,
    arm_names: Vec<String>,
    sides: Vec<Side>,
    options: IkOptions,
    position_tolerance_m: f64,
    orientation_tolerance_rad: f64,
    max_step_rad: f64,
    /// Per arm, the mean joint posture of the training data.
    rest_rad: Vec<JointVector>,
    rest_posture: RestPosture,
    /// The frame of the checkpoint's tool deltas.
    action_frame: DeltaFrame,
}

impl ChunkPlanner {
    /// For the checkpoint's arms on `model`.
    pub fn new(runner: &PolicyRunner, config: &RunConfig) -> Result<Self, PolicyError> {
        let spec = runner.spec();
        let version: ModelVersion = spec
            .model
            .parse()
            .map_err(|e| PolicyError::Checkpoint(format!("kinematic model `{}`: {e}", spec.model)))?;
        let sides = spec
            .sides
            .iter()
            .map(|s| {
                s.parse::<Side>()
                    .map_err(|_| PolicyError::Checkpoint(format!("arm side `{s}`: left or right")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        // The state vector starts, per arm, with its joint positions
        // (`StepObservation::state_vector`): their training means.
        let mean = &runner.meta().stats.state_mean;
        let rest_rad = (0..sides.len())
            .filter_map(|a| {
                let block = mean.get(a * ARM_STATE_DIMS..a * ARM_STATE_DIMS + 7)?;
                Some(JointVector::from_fn(|j, _| f64::from(block[j])))
            })
            .collect();
        Ok(Self {
            rest_rad,
            model: RobotModel::builtin(version),
            arm_names: spec.arms.clone(),
            sides,
            options: IkOptions::tracking(),
            rest_posture: config.rest_posture,
            position_tolerance_m: config.ik_position_tolerance_m,
            orientation_tolerance_rad: config.ik_orientation_tolerance_rad,
            max_step_rad: config.max_waypoint_step_rad,
            action_frame: spec.action_frame.delta_frame(),
        })
    }

    /// Joint waypoints of `chunk` from the observed joints `q_now` (per arm),
    /// observed at `start_secs`, one waypoint per `dt_secs`.
    ///
    /// A step IK cannot reach (beyond the tolerances, or a joint jump)
    /// ends the chunk there: the steps before it are kept (the next chunk
    /// comes long before they run out) and the reason is returned with
    /// them. If the very first step cannot be reached, that is an error.
    pub fn plan(
        &self,
        q_now: &[ArmJoints],
        chunk: &ActionChunk,
        start_secs: f64,
        dt_secs: f64,
    ) -> Result<(JointChunk, Option<String>), PolicyError> {
        let arms = self.sides.len();
        if q_now.len() != arms {
            return Err(PolicyError::ArmCount {
                got: q_now.len(),
                expected: arms,
            });
        }
        let mut waypoints: Vec<Vec<ArmJoints>> = vec![Vec::with_capacity(arms); chunk.len()];
        let mut reachable = chunk.len();
        let mut cut = None;
        for (a, &side) in self.sides.iter().enumerate() {
            let model = self.model.arm(side);
            let mut q = JointVector::from_fn(|j, _| q_now[a][j]);
            let mut pose = model.base_from_tcp(&q);
            // With `TrainingMean` the demonstrated posture is the rest: the
            // redundant joint stays near where the demonstrations had it
            // instead of drifting, chunk after chunk, toward a limit.
            let rest_rad = match self.rest_posture {
                RestPosture::Seed => None,
                RestPosture::TrainingMean => Some(self.rest_rad.get(a).map_or(q, |r| model.clamp_to_limits(r))),
            };
            let options = IkOptions {
                rest_rad,
                ..self.options
            };
            for (h, step) in chunk.iter().enumerate().take(reachable) {
                let d = step[a];
                let delta = EeDelta {
                    translation_m: nalgebra::Vector3::new(d[0], d[1], d[2]),
                    rotation_rad: nalgebra::Vector3::new(d[3], d[4], d[5]),
                };
                pose = apply_delta(&pose, &delta, self.action_frame);
                let solution = model.solve_ik(&IkTarget::Pose(pose), &q, &options);
                if let Some(why) = self.unreachable(a, h, &solution, &q) {
                    if h == 0 {
                        return Err(PolicyError::Plan(why));
                    }
                    reachable = h;
                    cut = Some(why);
                    break;
                }
                q = solution.q_rad;
                // IK reaches the pose up to its tolerance: continue from what it reached.
                pose = model.base_from_tcp(&q);
                let mut joints = [0.0; 8];
                joints[..7].copy_from_slice(q.as_slice());
                joints[7] = d[6];
                waypoints[h].push(joints);
            }
        }
        waypoints.truncate(reachable);
        Ok((
            JointChunk {
                start_secs,
                dt_secs,
                start: q_now.to_vec(),
                waypoints,
            },
            cut,
        ))
    }

    /// Why `solution` (from seed `q`) of step `h` of arm `a` cannot be executed.
    fn unreachable(&self, a: usize, h: usize, solution: &IkSolution, q: &JointVector) -> Option<String> {
        let arm = self.arm_names.get(a).map_or("?", String::as_str);
        if solution.position_error_m > self.position_tolerance_m
            || solution.orientation_error_rad > self.orientation_tolerance_rad
        {
            let (lower, upper) = self.model.arm(self.sides[a]).position_limits_rad();
            let at_limit: Vec<String> = (0..7)
                .filter(|&j| solution.q_rad[j] <= lower[j] + 1e-3 || solution.q_rad[j] >= upper[j] - 1e-3)
                .map(|j| format!("j{}", j + 1))
                .collect();
            return Some(format!(
                "IK did not converge for {arm} at chunk step {h}: {:.1} mm, {:.3} rad off (tolerance {:.1} mm, {:.3} rad){}",
                solution.position_error_m * 1e3,
                solution.orientation_error_rad,
                self.position_tolerance_m * 1e3,
                self.orientation_tolerance_rad,
                if at_limit.is_empty() {
                    String::new()
                } else {
                    format!("; at their limits: {}", at_limit.join(", "))
                }
            ));
        }
        let jump = (solution.q_rad - q).amax();
        (jump > self.max_step_rad).then(|| {
            format!(
                "IK jumped {jump:.2} rad at chunk step {h} of {arm} (limit {:.2} rad)",
                self.max_step_rad
            )
        })
    }
}
