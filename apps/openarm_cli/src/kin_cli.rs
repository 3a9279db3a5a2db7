//! `openarm-kin`: forward and inverse kinematics and gravity torques of an
//! OpenArm, for checking calibration and for scripts.

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use openarm_kinematics::external::nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use openarm_kinematics::{ArmModel, IkOptions, IkTarget, JOINT_COUNT, JointVector, ModelVersion, RobotModel, Side};
use serde::Serialize;

/// Kinematics of the OpenArm from the maker's description (v1.0 URDF, v2.0
/// MJCF). Poses are in the robot base frame (openarm_body_link0, z up),
/// metres and radians. The tool frame is hand_tcp on v1, ee_control_point
/// (wrist centre) on v2.
#[derive(Debug, Parser)]
#[command(name = "openarm-kin", version)]
pub struct Cli {
    /// --json (results and errors as JSON) and --log-format.
    #[command(flatten)]
    pub common: openarm_report::CommonArgs,
    #[command(subcommand)]
    pub command: KinCommand,
}

/// Which arm.
#[derive(Debug, Args)]
pub struct ArmArgs {
    /// Model version: v1 (v10) or v2 (v20).
    #[arg(long, default_value = "v1")]
    pub model: String,
    /// left or right.
    #[arg(long)]
    pub arm: String,
}

impl ArmArgs {
    fn arm(&self) -> Result<ArmModel> {
        let version: ModelVersion = self.model.parse()?;
        let side: Side = self.arm.parse().map_err(anyhow::Error::msg)?;
        Ok(RobotModel::builtin(version).arm(side).clone())
    }
}

/// What to compute.
#[derive(Debug, Subcommand)]
pub enum KinCommand {
    /// Pose of the tool frame (or any named frame) for a joint vector.
    Fk {
        #[command(flatten)]
        arm: ArmArgs,
        /// Seven joint angles, rad, comma-separated: 0.3,0.4,-0.2,1,0.5,-0.3,0.6
        #[arg(long, allow_hyphen_values = true)]
        q: String,
        /// Frame name (default: the tool frame); `all` for every frame.
        #[arg(long)]
        frame: Option<String>,
    },
    /// Joint angles that put the tool frame at a pose (or a position).
    Ik {
        #[command(flatten)]
        arm: ArmArgs,
        /// Target position x,y,z in m.
        #[arg(long, allow_hyphen_values = true)]
        xyz: String,
        /// Target orientation as roll,pitch,yaw (rad, URDF convention).
        #[arg(long, allow_hyphen_values = true, conflicts_with = "quat")]
        rpy: Option<String>,
        /// Target orientation as a quaternion w,x,y,z.
        #[arg(long, allow_hyphen_values = true)]
        quat: Option<String>,
        /// Start from these joints (default: all zero, clamped into the limits).
        #[arg(long, allow_hyphen_values = true)]
        seed: Option<String>,
    },
    /// Gravity torques g(q) that hold the arm still at q, N m.
    Gravity {
        #[command(flatten)]
        arm: ArmArgs,
        /// Seven joint angles, rad.
        #[arg(long, allow_hyphen_values = true)]
        q: String,
    },
    /// List the named frames of an arm.
    Frames {
        #[command(flatten)]
        arm: ArmArgs,
    },
}

/// Parse `n` comma-separated numbers.
pub fn parse_numbers(s: &str, n: usize, what: &str) -> Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .with_context(|| format!("{what}: `{x}` is not a number"))
        })
        .collect::<Result<_>>()?;
    if v.len() != n {
        bail!("{what} needs {n} comma-separated numbers, got {}", v.len());
    }
    if v.iter().any(|x| !x.is_finite()) {
        bail!("{what}: numbers must be finite");
    }
    Ok(v)
}

fn joints(s: &str) -> Result<JointVector> {
    Ok(JointVector::from_row_slice(&parse_numbers(
        s,
        JOINT_COUNT,
        "joint vector",
    )?))
}

#[derive(Serialize)]
struct PoseOut {
    frame: String,
    xyz_m: [f64; 3],
    quat_wxyz: [f64; 4],
    rpy_rad: [f64; 3],
    rotation: [[f64; 3]; 3],
}

fn pose_out(frame: &str, p: &Isometry3<f64>) -> PoseOut {
    let q = p.rotation;
    let (r, pi, y) = q.euler_angles();
    let m = q.to_rotation_matrix();
    PoseOut {
        frame: frame.to_owned(),
        xyz_m: [p.translation.x, p.translation.y, p.translation.z],
        quat_wxyz: [q.w, q.i, q.j, q.k],
        rpy_rad: [r, pi, y],
        rotation: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])),
    }
}

fn pose_text(p: &PoseOut) -> String {
    format!(
        "{}: xyz [{:.6}, {:.6}, {:.6}] m  quat wxyz [{:.6}, {:.6}, {:.6}, {:.6}]  rpy [{:.6}, {:.6}, {:.6}] rad",
        p.frame,
        p.xyz_m[0],
        p.xyz_m[1],
        p.xyz_m[2],
        p.quat_wxyz[0],
        p.quat_wxyz[1],
        p.quat_wxyz[2],
        p.quat_wxyz[3],
        p.rpy_rad[0],
        p.rpy_rad[1],
        p.rpy_rad[2]
    )
}

#[derive(Serialize)]
struct IkOut {
    converged: bool,
    q_rad: Vec<f64>,
    position_error_m: f64,
    orientation_error_rad: f64,
    iterations: usize,
    attempts: usize,
}

/// Run a parsed command line; returns what to print and whether it succeeded.
pub fn run(cli: &Cli) -> Result<(String, bool)> {
    let json = cli.common.json;
    match &cli.command {
        KinCommand::Fk { arm, q, frame } => {
            let model = arm.arm()?;
            let q = joints(q)?;
            if !model.within_limits(&q) {
                tracing::warn!(
                    "q is outside the joint limits of the {} {} arm",
                    model.version,
                    model.side
                );
            }
            let names: Vec<String> = match frame.as_deref() {
                Some("all") => model.frames.iter().map(|f| f.name.clone()).collect(),
                Some(name) => vec![name.to_owned()],
                None => vec![model.tool_frame().name.clone()],
            };
            let mut poses = Vec::new();
            for n in &names {
                poses.push(pose_out(n, &model.base_from_frame(&q, n)?));
            }
            let text = if json {
                if poses.len() == 1 {
                    serde_json::to_string_pretty(&poses[0])?
                } else {
                    serde_json::to_string_pretty(&poses)?
                }
            } else {
                poses.iter().map(pose_text).collect::<Vec<_>>().join("\n")
            };
            Ok((text, true))
        }
        KinCommand::Ik {
            arm,
            xyz,
            rpy,
            quat,
            seed,
        } => {
            let model = arm.arm()?;
            let p = parse_numbers(xyz, 3, "--xyz")?;
            let position = Vector3::new(p[0], p[1], p[2]);
            let rotation = match (rpy, quat) {
                (Some(r), _) => {
                    let r = parse_numbers(r, 3, "--rpy")?;
                    Some(UnitQuaternion::from_euler_angles(r[0], r[1], r[2]))
                }
                (None, Some(q)) => {
                    let q = parse_numbers(q, 4, "--quat")?;
                    let quat = Quaternion::new(q[0], q[1], q[2], q[3]);
                    if quat.norm() < 1e-9 {
                        bail!("--quat must not be zero");
                    }
                    Some(UnitQuaternion::new_normalize(quat))
                }
                (None, None) => None,
            };
            let target = match rotation {
                Some(r) => IkTarget::Pose(Isometry3::from_parts(Translation3::from(position), r)),
                None => IkTarget::Position(position),
            };
            let seed = match seed {
                Some(s) => joints(s)?,
                None => JointVector::zeros(),
            };
            let sol = model.solve_ik(&target, &seed, &IkOptions::default());
            let out = IkOut {
                converged: sol.converged,
                q_rad: sol.q_rad.iter().copied().collect(),
                position_error_m: sol.position_error_m,
                orientation_error_rad: sol.orientation_error_rad,
                iterations: sol.iterations,
                attempts: sol.attempts,
            };
            let text = if json {
                serde_json::to_string_pretty(&out)?
            } else {
                format!(
                    "{}: q [{}] rad\n  position error {:.3e} m, orientation error {:.3e} rad, {} iterations, {} attempts",
                    if out.converged {
                        "converged"
                    } else {
                        "NOT converged (best found)"
                    },
                    out.q_rad
                        .iter()
                        .map(|x| format!("{x:.6}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    out.position_error_m,
                    out.orientation_error_rad,
                    out.iterations,
                    out.attempts
                )
            };
            Ok((text, out.converged))
        }
        KinCommand::Gravity { arm, q } => {
            let model = arm.arm()?;
            let g = model.gravity_torques(&joints(q)?);
            let v: Vec<f64> = g.iter().copied().collect();
            let text = if json {
                serde_json::to_string_pretty(&serde_json::json!({ "gravity_torques_nm": v }))?
            } else {
                format!(
                    "gravity torques [N m]: [{}]",
                    v.iter().map(|x| format!("{x:.6}")).collect::<Vec<_>>().join(", ")
                )
            };
            Ok((text, true))
        }
        KinCommand::Frames { arm } => {
            let model = arm.arm()?;
            let names: Vec<&str> = model.frames.iter().map(|f| f.name.as_str()).collect();
            let text = if json {
                serde_json::to_string(&names)?
            } else {
                names.join("\n")
            };
            Ok((text, true))
        }
    }
}
