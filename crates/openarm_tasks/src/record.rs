//! Demonstrations and rollouts as episodes, written through the
//! collector's writer ([`openarm_episode::EpisodeWriter`]) into a
//! [`openarm_episode::Dataset`].

use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use openarm_episode::{Dataset, EpisodeEnd, EpisodeStart, EpisodeWriter, Label, RobotInfo, WriterOptions};
use openarm_kinematics::JointVector;
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmInfo, Header, JointCommand, Time, encode};
use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde::{Deserialize, Serialize};

use crate::{ARM_NAMES, ArmCommand, Expert, Scene, TaskError, TaskInstance};

/// The robot name of the simulated episodes.
pub const SIM_ROBOT: &str = "sim";

/// Fixed clock origin of simulated episodes (2026-01-01T00:00:00Z), so the
/// same seed writes the same files.
pub const SIM_EPOCH_NS: u64 = 1_767_225_600_000_000_000;

/// What the simulated "node" ran: two v1.0 followers at the suite's rate.
pub fn sim_robot_info() -> RobotInfo {
    let model = openarm_kinematics::RobotModel::v10();
    let arm = |name: &str, side: openarm_kinematics::Side| {
        let m = model.arm(side);
        ArmInfo {
            name: name.to_owned(),
            role: ArmInfo::ROLE_FOLLOWER.into(),
            side: side.as_str().into(),
            interface: "sim".into(),
            fd: true,
            motor_names: (1..=7).map(|i| format!("j{i}")).chain(["gripper".to_owned()]).collect(),
            motor_types: [
                "DM8009", "DM8009", "DM4340", "DM4340", "DM4310", "DM4310", "DM4310", "DM4310",
            ]
            .map(str::to_owned)
            .to_vec(),
            position_limit_rad: m
                .joints
                .iter()
                .map(|j| j.limits.upper_rad.abs().max(j.limits.lower_rad.abs()))
                .collect(),
            velocity_limit_rad_s: vec![crate::MAX_JOINT_SPEED_RAD_S; 8],
            torque_limit_nm: vec![0.0; 8],
            // No node: no gains, no safety layer.
            ..ArmInfo::default()
        }
    };
    RobotInfo {
        robot: SIM_ROBOT.into(),
        node_version: concat!("openarm_tasks ", env!("CARGO_PKG_VERSION")).into(),
        schema_version: openarm_msgs::SCHEMA_VERSION,
        rate_hz: crate::RATE_HZ,
        publish_divisor: 1,
        model: "v10".into(),
        config_toml: "# kinematic task suite (openarm_tasks), no node configuration\n".into(),
        arms: vec![
            arm(ARM_NAMES[0], openarm_kinematics::Side::Left),
            arm(ARM_NAMES[1], openarm_kinematics::Side::Right),
        ],
    }
}

/// Writes one episode of a scene, a step at a time.
#[derive(Debug)]
pub struct SceneRecorder {
    writer: EpisodeWriter,
    keys: RobotKeys,
    start_ns: u64,
}

impl SceneRecorder {
    /// A new episode in `dataset` for `task`.
    pub fn create(dataset: &Dataset, instruction: &str, operator: &str) -> Result<Self, TaskError> {
        let robot = sim_robot_info();
        dataset.check_or_adopt(SIM_ROBOT, &robot.compat())?;
        let index = dataset.next_index();
        let start_ns = SIM_EPOCH_NS + index * 1_000_000_000_000;
        let start = EpisodeStart {
            dataset: dataset.name().to_owned(),
            episode_index: index,
            task: instruction.to_owned(),
            operator: operator.to_owned(),
            robot: SIM_ROBOT.into(),
            start_time_unix_ns: start_ns,
            recorder_version: concat!("openarm_tasks ", env!("CARGO_PKG_VERSION")).into(),
        };
        let options = WriterOptions {
            fsync: false,
            ..WriterOptions::default()
        };
        let writer = EpisodeWriter::create(
            &dataset.part_path(index),
            &dataset.episode_path(index),
            &start,
            &robot,
            options,
        )?;
        let keys = RobotKeys::new(SIM_ROBOT)?;
        Ok(Self { writer, keys, start_ns })
    }

    /// The stamp of step `step`.
    pub fn stamp_ns(&self, step: u64) -> u64 {
        self.start_ns + (step as f64 * crate::DT_S * 1e9).round() as u64
    }

    /// Write the scene's current state (both follower states, the scene).
    pub fn write(&mut self, scene: &Scene) -> Result<(), TaskError> {
        let stamp = self.stamp_ns(scene.steps());
        for (arm, state) in scene.arm_states(stamp).iter().enumerate() {
            self.writer
                .write(&self.keys.arm_state(ARM_NAMES[arm]), stamp, &encode(state))?;
        }
        self.writer
            .write(&self.keys.scene_state(), stamp, &encode(&scene.scene_state(stamp)))?;
        Ok(())
    }

    /// Write the action of the step about to be taken: per arm the joint
    /// target its command becomes and the gripper target (a
    /// [`JointCommand`] on the arm's `action` key, stamped like the state
    /// it was chosen from).
    pub fn write_action(&mut self, scene: &Scene, joint_targets: &[(JointVector, f64); 2]) -> Result<(), TaskError> {
        let stamp = self.stamp_ns(scene.steps());
        for (arm, (q, gripper)) in joint_targets.iter().enumerate() {
            let command = JointCommand {
                header: Header {
                    stamp: Time::from_nanos(stamp),
                    frame_id: ARM_NAMES[arm].to_owned(),
                },
                seq: scene.steps(),
                name: (1..=7).map(|i| format!("j{i}")).chain(["gripper".to_owned()]).collect(),
                position: q.iter().copied().chain([*gripper]).collect(),
                ..JointCommand::default()
            };
            self.writer
                .write(&self.keys.action(ARM_NAMES[arm]), stamp, &encode(&command))?;
        }
        Ok(())
    }

    /// Finish with `label`.
    pub fn finish(self, label: Label, steps: u64) -> Result<PathBuf, TaskError> {
        let end_ns = self.stamp_ns(steps);
        let mut end: EpisodeEnd = self.writer.end_now(label, "stopped");
        end.end_time_unix_ns = end_ns;
        end.duration_s = (end_ns - self.start_ns) as f64 * 1e-9;
        // Log times here are simulated, not receive times: the writer's
        // crash exposure (ages against the wall clock) means nothing, and a
        // recording must be the same bytes every run.
        end.exposure = None;
        Ok(self.writer.finish(&end)?)
    }
}

/// Noise injected into what a demonstration executes, while the clean
/// command is what it records as the action (DART, Laskey et al. 2017):
/// the demonstrations then visit states off the expert's path and show the
/// way back, the recovery data that behaviour cloning otherwise lacks.
///
/// The noise comes in bursts: at each step, with `burst_probability`, a
/// push of `burst_speed_m_s` in a random direction (and a turn of
/// `burst_turn_rad_s` about a random axis) is added to the executed tool
/// target for 2 to `max_burst_steps` steps; the expert, which replans from
/// the pose reached, brings the arm back. Independent per-step noise would
/// be corrected at once and leave the states where they were.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoNoise {
    /// Chance per step and arm that a burst starts.
    pub burst_probability: f64,
    /// Longest burst, steps.
    pub max_burst_steps: u32,
    /// Speed of the push, m/s.
    pub burst_speed_m_s: f64,
    /// Turn rate of the push, rad/s.
    pub burst_turn_rad_s: f64,
}

impl DemoNoise {
    /// No noise: the expert's own path.
    pub fn none() -> Self {
        Self {
            burst_probability: 0.0,
            max_burst_steps: 0,
            burst_speed_m_s: 0.0,
            burst_turn_rad_s: 0.0,
        }
    }

    /// The training demonstrations' default: about one burst every 25
    /// steps per arm, up to 5 steps of 5 cm/s (pushes of up to 2.5 cm).
    pub fn training() -> Self {
        Self {
            burst_probability: 0.04,
            max_burst_steps: 5,
            burst_speed_m_s: 0.05,
            burst_turn_rad_s: 0.15,
        }
    }

    /// Whether anything is injected.
    pub fn is_none(&self) -> bool {
        self.burst_probability <= 0.0 || self.max_burst_steps == 0
    }
}

impl Default for DemoNoise {
    fn default() -> Self {
        Self::training()
    }
}

#[derive(Clone, Copy, Debug)]
struct Burst {
    steps_left: u32,
    per_step: Isometry3<f64>,
}

fn unit_vector(rng: &mut SmallRng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 1e-3 && n <= 1.0 {
            return v / n;
        }
    }
}

/// Run the expert on `instance` and record it: every step's state and the
/// expert's clean command (the action stream), then the final state. With
/// `noise`, what is executed is the command plus the noise, seeded by
/// `seed`. Returns the file, whether it succeeded, and its steps.
pub fn record_demo(
    dataset: &Dataset,
    instance: &TaskInstance,
    noise: &DemoNoise,
    seed: u64,
) -> Result<(PathBuf, bool, u64), TaskError> {
    let mut scene = Scene::new(instance);
    let mut expert = Expert::new(&scene);
    let mut recorder = SceneRecorder::create(dataset, instance.kind.instruction(), "scripted_expert")?;
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut bursts: [Option<Burst>; 2] = [None; 2];
    let dt = crate::DT_S;
    let mut success = false;
    while scene.steps() < instance.kind.max_steps() {
        recorder.write(&scene)?;
        let Some(commands) = expert.act(&scene) else { break };
        let clean: [(JointVector, f64); 2] =
            std::array::from_fn(|arm| (scene.joint_target(arm, &commands[arm]), commands[arm].gripper_rad));
        recorder.write_action(&scene, &clean)?;
        if noise.is_none() {
            scene.apply_joints(&[clean[0].0, clean[1].0], [clean[0].1, clean[1].1]);
        } else {
            let mut executed = commands;
            for (arm, burst) in bursts.iter_mut().enumerate() {
                if burst.is_none() && rng.random_bool(noise.burst_probability.clamp(0.0, 1.0)) {
                    let shift = unit_vector(&mut rng) * noise.burst_speed_m_s * dt;
                    let turn = unit_vector(&mut rng) * noise.burst_turn_rad_s * dt;
                    *burst = Some(Burst {
                        steps_left: rng.random_range(2..=noise.max_burst_steps.max(2)),
                        per_step: Isometry3::from_parts(
                            Translation3::from(shift),
                            UnitQuaternion::from_scaled_axis(turn),
                        ),
                    });
                }
                if let Some(b) = burst {
                    executed[arm] = push(&commands[arm], &b.per_step);
                    b.steps_left -= 1;
                    if b.steps_left == 0 {
                        *burst = None;
                    }
                }
            }
            scene.apply(&executed);
        }
        if scene.success() && expert.finished() {
            success = true;
            break;
        }
    }
    success |= scene.success();
    recorder.write(&scene)?;
    let label = if success { Label::Success } else { Label::Failure };
    let steps = scene.steps();
    Ok((recorder.finish(label, steps)?, success, steps))
}

/// The command moved by one step of a push (translation in the base frame,
/// rotation about the target's own position): the executed target. The
/// expert replans from the pose reached, so the pushes of a burst add up.
fn push(command: &ArmCommand, per_step: &Isometry3<f64>) -> ArmCommand {
    let target = command.base_from_tool_target;
    ArmCommand {
        base_from_tool_target: Isometry3::from_parts(
            Translation3::from(target.translation.vector + per_step.translation.vector),
            per_step.rotation * target.rotation,
        ),
        gripper_rad: command.gripper_rad,
    }
}
