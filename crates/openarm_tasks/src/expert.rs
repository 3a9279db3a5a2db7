//! Scripted experts: a sequence of stages, each a target per arm that the
//! tools approach at bounded speed.

use nalgebra::{Isometry3, Translation3, Vector3};

use crate::scene::{ArmCommand, Scene, yaw_of};
use crate::task::TaskKind;
use crate::{GRIPPER_CLOSED_RAD, GRIPPER_OPEN_RAD, SOCKET_DEPTH_M, TABLE_OBJECT_Z_M};

/// Insertion: the tool lines up this far in front of the socket's mouth.
const INSERT_STANDOFF_M: f64 = 0.04;
/// Insertion: and comes down to that point from this far above it.
const INSERT_ABOVE_M: f64 = 0.06;

/// Tool speed of the expert.
const SPEED_M_S: f64 = 0.10;
/// Tool turn rate of the expert.
const TURN_RAD_S: f64 = 0.5;

#[derive(Clone, Copy, Debug)]
enum Where {
    /// Stay at the last commanded target.
    Hold,
    /// A fixed world pose (position; orientation from the yaw).
    At { position: Vector3<f64>, yaw_rad: f64 },
    /// Relative to the object's pose when the stage starts (its yaw; `dz`
    /// above it).
    Object { dz: f64, yaw_rad: Option<f64> },
}

#[derive(Clone, Copy, Debug)]
struct Stage {
    targets: [(Where, f64); 2],
    dwell: u32,
}

/// The expert of one instance.
#[derive(Clone, Debug)]
pub struct Expert {
    stages: Vec<Stage>,
    current: usize,
    dwell: u32,
    /// The previous stage's goals (what `Hold` holds).
    last: [Option<(Isometry3<f64>, f64)>; 2],
    /// This stage's goals, fixed when it starts.
    latched: Option<[(Isometry3<f64>, f64); 2]>,
}

impl Expert {
    /// The plan for the scene's instance.
    pub fn new(scene: &Scene) -> Self {
        let inst = scene.instance();
        let (open, closed) = (GRIPPER_OPEN_RAD, GRIPPER_CLOSED_RAD);
        let goal = inst.place_goal_world.translation.vector;
        let goal_yaw = yaw_of(&inst.place_goal_world.rotation);
        let up = |v: Vector3<f64>, dz: f64| Where::At {
            position: Vector3::new(v.x, v.y, TABLE_OBJECT_Z_M + dz),
            yaw_rad: goal_yaw,
        };
        let hold = (Where::Hold, open);
        let stage = |left: (Where, f64), right: (Where, f64), dwell| Stage {
            targets: [left, right],
            dwell,
        };
        let pick = |h: (Where, f64)| {
            vec![
                stage(
                    h,
                    (
                        Where::Object {
                            dz: 0.08,
                            yaw_rad: None,
                        },
                        open,
                    ),
                    0,
                ),
                stage(h, (Where::Object { dz: 0.0, yaw_rad: None }, open), 0),
                stage(h, (Where::Object { dz: 0.0, yaw_rad: None }, closed), 1),
                stage(
                    h,
                    (
                        Where::Object {
                            dz: 0.10,
                            yaw_rad: None,
                        },
                        closed,
                    ),
                    0,
                ),
            ]
        };
        let stages = match inst.kind {
            TaskKind::Reach => {
                let at = |arm: usize| {
                    let t = scene.reach_target_world(arm);
                    Where::At {
                        position: t.translation.vector,
                        yaw_rad: yaw_of(&inst.targets_world[arm].rotation),
                    }
                };
                vec![stage((at(0), open), (at(1), open), 1)]
            }
            TaskKind::PickPlace => {
                let mut s = pick(hold);
                s.extend([
                    stage(hold, (up(goal, 0.10), closed), 0),
                    stage(hold, (up(goal, 0.0), closed), 0),
                    stage(hold, (up(goal, 0.0), open), 1),
                    stage(hold, (up(goal, 0.08), open), 0),
                ]);
                s
            }
            TaskKind::Insert => {
                // Up, over to above the line-up point, down to it, then straight along
                // the socket's axis to the bottom of the bore; the gripper
                // holds the peg closed throughout, the left arm stays.
                let socket = inst.place_goal_world;
                let axis = socket.rotation * Vector3::x();
                let bottom = socket.translation.vector;
                let line_up = bottom - axis * (SOCKET_DEPTH_M + INSERT_STANDOFF_M);
                let at = |position: Vector3<f64>| Where::At { position, yaw_rad: 0.0 };
                // First straight up to that height, clear of the socket's body.
                let tool = scene.world_from_tool(1).translation.vector;
                let above = bottom.z + INSERT_ABOVE_M;
                vec![
                    stage(hold, (at(Vector3::new(tool.x, tool.y, tool.z.max(above))), closed), 0),
                    stage(hold, (at(line_up + Vector3::z() * INSERT_ABOVE_M), closed), 0),
                    stage(hold, (at(line_up), closed), 0),
                    stage(hold, (at(bottom), closed), 1),
                ]
            }
            TaskKind::Handover => {
                // The hands meet in front of the robot, on its midline: a
                // point fixed to the base, not to the world (a shifted or
                // turned base would otherwise ask one arm across the
                // midline, beyond its joint limits).
                let base = inst.world_from_base;
                let base_yaw = yaw_of(&base.rotation);
                let meet_at = |dy: f64| Where::At {
                    position: (base * nalgebra::Point3::new(0.34, dy, TABLE_OBJECT_Z_M + 0.10)).coords,
                    yaw_rad: base_yaw,
                };
                let mut s = pick(hold);
                s.extend([
                    stage((meet_at(0.12), open), (meet_at(0.0), closed), 0),
                    stage(
                        (
                            Where::Object {
                                dz: 0.0,
                                yaw_rad: Some(base_yaw),
                            },
                            open,
                        ),
                        (Where::Hold, closed),
                        0,
                    ),
                    stage(
                        (
                            Where::Object {
                                dz: 0.0,
                                yaw_rad: Some(base_yaw),
                            },
                            closed,
                        ),
                        (Where::Hold, closed),
                        1,
                    ),
                    stage((Where::Hold, closed), (Where::Hold, open), 1),
                    stage((up(goal, 0.10), closed), (meet_at(-0.12), open), 0),
                    stage((up(goal, 0.0), closed), (Where::Hold, open), 0),
                    stage((up(goal, 0.0), open), (Where::Hold, open), 1),
                    stage((up(goal, 0.08), open), (Where::Hold, open), 0),
                ]);
                s
            }
        };
        Self {
            stages,
            current: 0,
            dwell: 0,
            last: [None; 2],
            latched: None,
        }
    }

    /// The stage being worked on (0-based; the stage count once finished).
    pub fn stage_index(&self) -> usize {
        self.current
    }

    /// Whether every stage is done.
    pub fn finished(&self) -> bool {
        self.current >= self.stages.len()
    }

    fn goal(&self, scene: &Scene, arm: usize, place: Where, gripper: f64) -> (Isometry3<f64>, f64) {
        let pose = |position: Vector3<f64>, yaw_rad: f64| {
            Isometry3::from_parts(Translation3::from(position), scene.tool_rotation_world(arm, yaw_rad))
        };
        match place {
            Where::Hold => (
                self.last[arm].map_or_else(|| scene.world_from_tool(arm), |(p, _)| p),
                gripper,
            ),
            Where::At { position, yaw_rad } => (pose(position, yaw_rad), gripper),
            Where::Object { dz, yaw_rad } => {
                let o = scene.object_world();
                let yaw = yaw_rad.unwrap_or_else(|| yaw_of(&o.rotation));
                (pose(o.translation.vector + Vector3::new(0.0, 0.0, dz), yaw), gripper)
            }
        }
    }

    /// The commands of this step; `None` once the plan is done.
    pub fn act(&mut self, scene: &Scene) -> Option<[ArmCommand; 2]> {
        let stage = *self.stages.get(self.current)?;
        let goals = match self.latched {
            Some(g) => g,
            None => {
                let g: [(Isometry3<f64>, f64); 2] = std::array::from_fn(|arm| {
                    let (place, gripper) = stage.targets[arm];
                    self.goal(scene, arm, place, gripper)
                });
                self.latched = Some(g);
                g
            }
        };
        let mut reached = true;
        let base_from_world = scene.instance().world_from_base.inverse();
        let commands: [ArmCommand; 2] = std::array::from_fn(|arm| {
            let (goal, gripper) = goals[arm];
            let tool = scene.world_from_tool(arm);
            let dp = goal.translation.vector - tool.translation.vector;
            let angle = tool.rotation.angle_to(&goal.rotation);
            reached &= dp.norm() < 0.004 && angle < 0.03 && (scene.gripper_rad(arm) - gripper).abs() < 0.02;
            // Translation and rotation finish together: the step is the
            // same fraction of both remaining motions.
            let steps_left = (dp.norm() / (SPEED_M_S * crate::DT_S))
                .max(angle / (TURN_RAD_S * crate::DT_S))
                .ceil()
                .max(1.0);
            let p = tool.translation.vector + dp / steps_left;
            let r = tool.rotation.slerp(&goal.rotation, 1.0 / steps_left);
            ArmCommand {
                base_from_tool_target: base_from_world * Isometry3::from_parts(Translation3::from(p), r),
                gripper_rad: gripper,
            }
        });
        if reached {
            self.dwell += 1;
            if self.dwell > stage.dwell {
                self.current += 1;
                self.dwell = 0;
                self.last = goals.map(Some);
                self.latched = None;
            }
        }
        Some(commands)
    }
}
