//! Demonstrations and rollouts as episodes, written through the
//! collector's writer ([`openarm_episode::EpisodeWriter`]) into a
//! [`openarm_episode::Dataset`].

use std::path::PathBuf;

use openarm_episode::{Dataset, EpisodeEnd, EpisodeStart, EpisodeWriter, Label, RobotInfo, WriterOptions};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmInfo, encode};

use crate::{ARM_NAMES, Expert, Scene, TaskError, TaskInstance};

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

/// Run the expert on `instance` and record it (every step's state, then
/// the final one). Returns the file, whether it succeeded, and its steps.
pub fn record_demo(dataset: &Dataset, instance: &TaskInstance) -> Result<(PathBuf, bool, u64), TaskError> {
    let mut scene = Scene::new(instance);
    let mut expert = Expert::new(&scene);
    let mut recorder = SceneRecorder::create(dataset, instance.kind.instruction(), "scripted_expert")?;
    let mut success = false;
    while scene.steps() < instance.kind.max_steps() {
        recorder.write(&scene)?;
        let Some(commands) = expert.act(&scene) else { break };
        scene.apply(&commands);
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
