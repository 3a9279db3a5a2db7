//! Tasks, their random instances and the perturbations.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use openarm_kinematics::JointVector;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::{HOME_Q_RAD, TABLE_OBJECT_Z_M, TaskError};

/// The training range of an insertion's socket yaw (magnitude, rad: ±45°);
/// the motion-frame suite tests inside it and beyond it (up to ±90°).
pub const SOCKET_YAW_TRAINING_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// The suite.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    /// Both hands to their target poses.
    Reach,
    /// The right hand picks the object and places it on the goal.
    PickPlace,
    /// The right hand picks the object and hands it to the left, which
    /// places it on the goal.
    Handover,
    /// The right tool goes into a socket along the socket's own axis,
    /// which points anywhere in the horizontal plane: the direction of the
    /// final motion varies relative to the world (the motion-frame suite's
    /// task; not in [`TaskKind::ALL`], the ablation suite's three).
    Insert,
}

impl TaskKind {
    /// The ablation suite's tasks.
    pub const ALL: [TaskKind; 3] = [TaskKind::Reach, TaskKind::PickPlace, TaskKind::Handover];
    /// Every task, the motion-frame suite's [`TaskKind::Insert`] last.
    pub const EVERY: [TaskKind; 4] = [
        TaskKind::Reach,
        TaskKind::PickPlace,
        TaskKind::Handover,
        TaskKind::Insert,
    ];

    /// Short name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Reach => "reach",
            Self::PickPlace => "pick_place",
            Self::Handover => "handover",
            Self::Insert => "insert",
        }
    }

    /// The instruction recorded as the episode's task.
    pub fn instruction(self) -> &'static str {
        match self {
            Self::Reach => "reach the two targets",
            Self::PickPlace => "pick up the cube with the right hand and place it on the goal",
            Self::Handover => "hand the cube from the right hand to the left and place it on the goal",
            Self::Insert => "insert the right tool into the socket along its axis",
        }
    }

    /// The task of an instruction.
    pub fn from_instruction(text: &str) -> Option<Self> {
        Self::EVERY.into_iter().find(|k| k.instruction() == text)
    }

    /// Step budget of one attempt (about twice the expert's).
    pub fn max_steps(self) -> u64 {
        match self {
            Self::Reach => 60,
            Self::PickPlace => 140,
            Self::Handover => 220,
            Self::Insert => 100,
        }
    }
}

impl std::str::FromStr for TaskKind {
    type Err = TaskError;
    fn from_str(s: &str) -> Result<Self, TaskError> {
        Self::EVERY
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| TaskError::UnknownTask(s.to_owned()))
    }
}

/// Which geometric perturbation (LIBERO-plus's camera and robot families).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PerturbationKind {
    /// None.
    Nominal,
    /// The robot base shifted horizontally (m, random direction).
    BaseShift,
    /// The robot base turned about the vertical (rad, random sign).
    BaseYaw,
    /// The observation (camera) frame turned about the vertical (rad).
    ObservationYaw,
    /// Gaussian noise on the initial joints (rad, standard deviation).
    JointNoise,
}

impl PerturbationKind {
    /// Every kind.
    pub const ALL: [PerturbationKind; 5] = [
        PerturbationKind::Nominal,
        PerturbationKind::BaseShift,
        PerturbationKind::BaseYaw,
        PerturbationKind::ObservationYaw,
        PerturbationKind::JointNoise,
    ];

    /// Short name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Nominal => "nominal",
            Self::BaseShift => "base_shift",
            Self::BaseYaw => "base_yaw",
            Self::ObservationYaw => "observation_yaw",
            Self::JointNoise => "joint_noise",
        }
    }

    /// The benchmark's test levels (unit as in the variant's doc).
    pub fn levels(self) -> &'static [f64] {
        match self {
            Self::Nominal => &[0.0],
            Self::BaseShift => &[0.02, 0.05, 0.10],
            Self::BaseYaw => &[0.05, 0.15, 0.30],
            Self::ObservationYaw => &[0.05, 0.15, 0.30],
            Self::JointNoise => &[0.02, 0.05, 0.10],
        }
    }

    /// A perturbation of this kind at `level`.
    pub fn at(self, level: f64) -> Perturbation {
        let mut p = Perturbation::default();
        match self {
            Self::Nominal => {}
            Self::BaseShift => p.base_shift_m = level,
            Self::BaseYaw => p.base_yaw_rad = level,
            Self::ObservationYaw => p.obs_yaw_rad = level,
            Self::JointNoise => p.joint_noise_rad = level,
        }
        p
    }
}

impl std::str::FromStr for PerturbationKind {
    type Err = TaskError;
    fn from_str(s: &str) -> Result<Self, TaskError> {
        Self::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| TaskError::UnknownPerturbation(s.to_owned()))
    }
}

/// Magnitudes of every perturbation (0 = none).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    /// Base shift, m (direction drawn uniformly).
    pub base_shift_m: f64,
    /// Base yaw, rad (sign drawn).
    pub base_yaw_rad: f64,
    /// Observation-frame yaw, rad (sign drawn).
    pub obs_yaw_rad: f64,
    /// Initial joint noise, rad.
    pub joint_noise_rad: f64,
}

impl Perturbation {
    /// The randomisation of the training demonstrations: every kind up to
    /// its middle test level (magnitudes drawn uniformly up to it), so the
    /// smallest and middle test levels lie inside the training range and
    /// the largest beyond it. Every kind is observable (the scene holds the
    /// robot base as the tracker sees it), so this is coverage, not label
    /// noise.
    pub fn training() -> Self {
        Self {
            base_shift_m: PerturbationKind::BaseShift.levels()[1],
            base_yaw_rad: PerturbationKind::BaseYaw.levels()[1],
            obs_yaw_rad: PerturbationKind::ObservationYaw.levels()[1],
            joint_noise_rad: PerturbationKind::JointNoise.levels()[1],
        }
    }
}

/// One randomly drawn attempt at a task.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskInstance {
    /// The task.
    pub kind: TaskKind,
    /// The object's start pose, world frame.
    pub object_world: Isometry3<f64>,
    /// Where the object must end, world frame; an insertion's socket: the
    /// bottom of its bore, its x axis the direction of insertion.
    pub place_goal_world: Isometry3<f64>,
    /// Reach targets of the tool frames (left, right), world frame.
    pub targets_world: [Isometry3<f64>; 2],
    /// Initial joints (left, right).
    pub q0_rad: [JointVector; 2],
    /// The robot base in the world.
    pub world_from_base: Isometry3<f64>,
    /// The observation frame's rotation from the world.
    pub obs_from_world: UnitQuaternion<f64>,
}

fn yaw(angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle)
}

fn on_table(x: f64, y: f64, yaw_rad: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, TABLE_OBJECT_Z_M), yaw(yaw_rad))
}

impl TaskInstance {
    /// Draw an instance. `perturbation` magnitudes are exact when
    /// `exact` (test time), upper bounds drawn uniformly otherwise
    /// (training). An insertion's socket turns within
    /// [`SOCKET_YAW_TRAINING_RAD`] (see [`TaskInstance::sample_insert`]).
    pub fn sample(kind: TaskKind, rng: &mut impl Rng, perturbation: &Perturbation, exact: bool) -> Self {
        Self::sample_with(kind, rng, perturbation, exact, (0.0, SOCKET_YAW_TRAINING_RAD))
    }

    /// An insertion whose socket axis is turned from the world's x axis
    /// (away from the robot) by `min_yaw_rad ..= max_yaw_rad` in
    /// magnitude, sign drawn: `(0, 0)` is the axis-aligned control,
    /// `(0, θ)` a training range, `(θ, 2θ)` a split beyond it.
    pub fn sample_insert(
        rng: &mut impl Rng,
        (min_yaw_rad, max_yaw_rad): (f64, f64),
        perturbation: &Perturbation,
        exact: bool,
    ) -> Self {
        Self::sample_with(TaskKind::Insert, rng, perturbation, exact, (min_yaw_rad, max_yaw_rad))
    }

    fn sample_with(
        kind: TaskKind,
        rng: &mut impl Rng,
        perturbation: &Perturbation,
        exact: bool,
        (min_yaw_rad, max_yaw_rad): (f64, f64),
    ) -> Self {
        let mut magnitude = |m: f64| if exact { m } else { rng.random_range(0.0..=1.0) * m };
        let (shift, base_yaw, obs_yaw, noise) = (
            magnitude(perturbation.base_shift_m),
            magnitude(perturbation.base_yaw_rad),
            magnitude(perturbation.obs_yaw_rad),
            magnitude(perturbation.joint_noise_rad),
        );
        let sign = |rng: &mut dyn rand::RngCore| if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let direction = rng.random_range(0.0..std::f64::consts::TAU);
        let world_from_base = Isometry3::from_parts(
            Translation3::new(shift * direction.cos(), shift * direction.sin(), 0.0),
            yaw(base_yaw * sign(rng)),
        );
        let obs_from_world = yaw(obs_yaw * sign(rng));
        let mut uniform = |lo: f64, hi: f64| rng.random_range(lo..hi);
        let object_world = on_table(uniform(0.27, 0.31), uniform(-0.30, -0.18), uniform(-0.5, 0.5));
        let place_goal_world = match kind {
            TaskKind::Handover => on_table(uniform(0.28, 0.37), uniform(0.18, 0.30), uniform(-0.5, 0.5)),
            _ => on_table(uniform(0.34, 0.38), uniform(-0.30, -0.18), uniform(-0.5, 0.5)),
        };
        let mut target = |y: f64| {
            Isometry3::from_parts(
                Translation3::new(uniform(0.26, 0.40), y + uniform(-0.06, 0.06), uniform(0.32, 0.46)),
                yaw(uniform(-0.4, 0.4)),
            )
        };
        // Reach targets hold the yaw only: the tool orientation is the
        // arm's home orientation turned by it (see `Scene::tool_target`).
        let targets_world = [target(0.22), target(-0.22)];
        let mut q0 = [JointVector::from_row_slice(&HOME_Q_RAD); 2];
        for q in &mut q0 {
            for v in q.iter_mut() {
                // Box–Muller for a Gaussian from the uniform generator.
                let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
                let u2: f64 = rng.random();
                *v += noise * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            }
        }
        // The socket: its bottom point and the yaw of its axis. Drawn after
        // every other draw, so the other tasks' instances do not change.
        let place_goal_world = if kind == TaskKind::Insert {
            let (x, y, z) = (
                rng.random_range(0.30..0.38),
                // Beyond the reach of the body from the home tool (y −0.15).
                rng.random_range(-0.34..-0.24),
                rng.random_range(0.34..0.40),
            );
            let magnitude = if max_yaw_rad > min_yaw_rad {
                rng.random_range(min_yaw_rad..=max_yaw_rad)
            } else {
                min_yaw_rad
            };
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            Isometry3::from_parts(Translation3::new(x, y, z), yaw(sign * magnitude))
        } else {
            place_goal_world
        };
        Self {
            kind,
            object_world,
            place_goal_world,
            targets_world,
            q0_rad: q0,
            world_from_base,
            obs_from_world,
        }
    }
}
