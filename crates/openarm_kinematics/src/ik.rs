//! Inverse kinematics: damped least squares (Levenberg–Marquardt with
//! error-dependent damping) with joint limits as an active set, an
//! orientation weight, an optional rest posture in the null space, bounded
//! iterations and seeded restarts.

use nalgebra::{Isometry3, SMatrix, SVector, Vector3};
use rand::{Rng, SeedableRng, rngs::SmallRng};

use crate::{ArmModel, JOINT_COUNT, JointVector};

/// What the tool frame should reach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum IkTarget {
    /// Full 6-DoF pose of the tool frame in the base frame.
    Pose(Isometry3<f64>),
    /// Position of the tool frame's origin in the base frame; orientation free.
    Position(Vector3<f64>),
}

/// Solver settings. `Default` gives 0.01 mm / 0.01 mrad tolerances,
/// 100 iterations per attempt and up to 8 restarts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkOptions {
    /// Maximum iterations of one attempt.
    pub max_iterations: usize,
    /// Restarts from random in-limit configurations after a failed first
    /// attempt from the seed (0 = only the seed).
    pub max_restarts: usize,
    /// Converged when the position error is below this.
    pub position_tolerance_m: f64,
    /// Converged when the orientation error is below this (pose targets).
    pub orientation_tolerance_rad: f64,
    /// Constant part of the damping (keeps the step bounded near singularities).
    pub min_damping: f64,
    /// Largest joint step per iteration (norm), rad.
    pub max_step_rad: f64,
    /// Seed of the restart generator: same inputs, same answer.
    pub restart_seed: u64,
    /// Weight of the orientation error against the position error, m/rad
    /// (1: a radian counts as a metre). Below 1, where both cannot be met
    /// the solver gives up orientation before position (reaching tasks).
    pub orientation_weight_m: f64,
    /// A posture to stay near: while the error is over 10× the tolerances,
    /// each iteration also moves [`Self::rest_gain`] of the way to it
    /// within the null space of the joints left free (the arm has one joint
    /// more than a pose needs), so that a sequence of solves does not drift
    /// the redundant joint toward its limits. `None`: minimum joint motion.
    pub rest_rad: Option<JointVector>,
    /// Fraction of the null-space distance to [`Self::rest_rad`] removed per
    /// iteration (0..1).
    pub rest_gain: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            max_restarts: 8,
            position_tolerance_m: 1e-5,
            orientation_tolerance_rad: 1e-5,
            min_damping: 1e-6,
            max_step_rad: 0.5,
            restart_seed: 0x0A12_5EED,
            orientation_weight_m: 1.0,
            rest_rad: None,
            rest_gain: 0.5,
        }
    }
}

impl IkOptions {
    /// Tracking: following a tool target that moves a little each step,
    /// from the current joints. Seeded only (a restart could land on
    /// another branch: a jump); damping that bounds the step along
    /// near-singular directions (the wrist at J6 ≈ 0), which undamped
    /// Gauss-Newton amplifies into joint jumps; small iterations so the
    /// solution stays near the seed; where a pose cannot be met exactly,
    /// orientation gives way before position (0.1 rad counts as 1 cm).
    /// The policy node plans its chunks with it and the task suite moves
    /// its arms with it, so demonstrations and rollouts visit the same
    /// joint configurations for the same tool motions.
    pub fn tracking() -> Self {
        Self {
            max_iterations: 200,
            max_restarts: 0,
            position_tolerance_m: 1e-4,
            orientation_tolerance_rad: 1e-3,
            min_damping: 1e-3,
            max_step_rad: 0.1,
            orientation_weight_m: 0.1,
            ..Self::default()
        }
    }
}

/// The answer of the solver: always the best configuration found, with how
/// far off it is. Check `converged` before commanding it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSolution {
    /// Best joint vector found (always within the joint limits).
    pub q_rad: JointVector,
    /// Whether both errors are below their tolerances.
    pub converged: bool,
    /// Distance between the tool origin and the target position.
    pub position_error_m: f64,
    /// Angle between the tool orientation and the target (0 for position targets).
    pub orientation_error_rad: f64,
    /// Iterations used, all attempts together.
    pub iterations: usize,
    /// Attempts made (1 = the seed alone).
    pub attempts: usize,
}

impl ArmModel {
    /// Solve for the tool frame reaching `target`, starting from `seed_rad`
    /// (normally the current joints; clamped into the limits first).
    pub fn solve_ik(&self, target: &IkTarget, seed_rad: &JointVector, options: &IkOptions) -> IkSolution {
        let mut rng = SmallRng::seed_from_u64(options.restart_seed);
        let (lower, upper) = self.position_limits_rad();
        let mut best: Option<IkSolution> = None;
        let mut iterations = 0;
        let mut attempts = 0;
        for attempt in 0..=options.max_restarts {
            attempts = attempt + 1;
            let start = if attempt == 0 {
                self.clamp_to_limits(seed_rad)
            } else {
                JointVector::from_fn(|i, _| rng.random_range(lower[i]..=upper[i]))
            };
            let (q, used) = self.ik_attempt(target, start, options);
            iterations += used;
            let (position_error_m, orientation_error_rad) = self.ik_errors(target, &q);
            let converged = position_error_m <= options.position_tolerance_m
                && orientation_error_rad <= options.orientation_tolerance_rad;
            let candidate = IkSolution {
                q_rad: q,
                converged,
                position_error_m,
                orientation_error_rad,
                iterations,
                attempts,
            };
            let better = match &best {
                None => true,
                Some(b) => {
                    position_error_m + orientation_error_rad * 0.1 < b.position_error_m + b.orientation_error_rad * 0.1
                }
            };
            if better {
                best = Some(candidate);
            }
            if converged {
                break;
            }
        }
        let mut best = best.unwrap_or_else(|| unreachable!("at least one attempt runs"));
        best.iterations = iterations;
        best.attempts = attempts;
        best
    }

    /// Position and orientation error of `q` against the target.
    pub fn ik_errors(&self, target: &IkTarget, q_rad: &JointVector) -> (f64, f64) {
        let tool = self.base_from_tcp(q_rad);
        match target {
            IkTarget::Pose(goal) => {
                let dp = goal.translation.vector - tool.translation.vector;
                let dr = (goal.rotation * tool.rotation.inverse()).angle();
                (dp.norm(), dr)
            }
            IkTarget::Position(p) => ((p - tool.translation.vector).norm(), 0.0),
        }
    }

    fn ik_attempt(&self, target: &IkTarget, mut q: JointVector, options: &IkOptions) -> (JointVector, usize) {
        let (lower, upper) = self.position_limits_rad();
        for iteration in 0..options.max_iterations {
            let poses = self.link_poses(&q);
            let tool = self.base_from_frame_index(&poses, self.tool_frame);
            let jacobian = self.jacobian_from_poses(&poses, &tool.translation.vector, JOINT_COUNT);
            let step = match target {
                IkTarget::Pose(goal) => {
                    let dp = goal.translation.vector - tool.translation.vector;
                    let dr = (goal.rotation * tool.rotation.inverse()).scaled_axis();
                    if dp.norm() <= options.position_tolerance_m && dr.norm() <= options.orientation_tolerance_rad {
                        return (q, iteration);
                    }
                    // Orientation rows weighted: metres per radian.
                    let w = options.orientation_weight_m;
                    let mut error = SVector::<f64, 6>::zeros();
                    error.fixed_rows_mut::<3>(0).copy_from(&dp);
                    error.fixed_rows_mut::<3>(3).copy_from(&(dr * w));
                    let mut jacobian = jacobian;
                    for r in 3..6 {
                        for c in 0..JOINT_COUNT {
                            jacobian[(r, c)] *= w;
                        }
                    }
                    // While still far (10× the tolerance) each iteration also
                    // pulls toward the rest, along the null space of the
                    // joints left free; near the solution it converges without.
                    let far = dp.norm() > 10.0 * options.position_tolerance_m
                        || dr.norm() > 10.0 * options.orientation_tolerance_rad;
                    limited_step(&jacobian, &error, options.min_damping, &q, &lower, &upper).map(|(step, j)| {
                        match options.rest_rad.filter(|_| far) {
                            Some(rest) => step + null_space_pull(&j, &((rest - q) * options.rest_gain)),
                            None => step,
                        }
                    })
                }
                IkTarget::Position(p) => {
                    let dp = p - tool.translation.vector;
                    if dp.norm() <= options.position_tolerance_m {
                        return (q, iteration);
                    }
                    let j3: SMatrix<f64, 3, JOINT_COUNT> = jacobian.fixed_rows::<3>(0).into_owned();
                    let far = dp.norm() > 10.0 * options.position_tolerance_m;
                    limited_step(&j3, &dp, options.min_damping, &q, &lower, &upper).map(|(step, j)| {
                        match options.rest_rad.filter(|_| far) {
                            Some(rest) => step + null_space_pull(&j, &((rest - q) * options.rest_gain)),
                            None => step,
                        }
                    })
                }
            };
            let Some(mut step) = step else {
                return (q, iteration);
            };
            let norm = step.norm();
            if norm > options.max_step_rad {
                step *= options.max_step_rad / norm;
            }
            q = self.clamp_to_limits(&(q + step));
        }
        (q, options.max_iterations)
    }
}

/// How close to a limit a joint counts as on it, rad.
const AT_LIMIT_RAD: f64 = 1e-9;

/// A [`dls_step`] that respects the joint limits by an active set: a joint
/// on a limit whose step would push it further is frozen (its Jacobian
/// column removed) and the step solved again, so the other joints make up
/// for it instead of the clamp silently eating part of the motion (for a
/// redundant arm the target often stays reachable with one joint pinned).
/// Returns the step and the Jacobian with the frozen columns removed.
fn limited_step<const R: usize>(
    jacobian: &SMatrix<f64, R, JOINT_COUNT>,
    error: &SVector<f64, R>,
    min_damping: f64,
    q: &JointVector,
    lower: &JointVector,
    upper: &JointVector,
) -> Option<(JointVector, SMatrix<f64, R, JOINT_COUNT>)> {
    let mut j = *jacobian;
    let mut step = dls_step(&j, error, min_damping)?;
    // Each pass freezes at least one more joint, so at most JOINT_COUNT.
    let mut frozen = [false; JOINT_COUNT];
    for _ in 0..JOINT_COUNT {
        let mut more = false;
        for i in 0..JOINT_COUNT {
            let pushes_out = (q[i] <= lower[i] + AT_LIMIT_RAD && step[i] < 0.0)
                || (q[i] >= upper[i] - AT_LIMIT_RAD && step[i] > 0.0);
            if !frozen[i] && pushes_out {
                frozen[i] = true;
                j.column_mut(i).fill(0.0);
                more = true;
            }
        }
        if !more {
            break;
        }
        step = dls_step(&j, error, min_damping)?;
    }
    Some((step, j))
}

/// `toward` projected into the null space of `jacobian` (the joint motion
/// that leaves the tool where it is, to first order): its components along
/// the eigenvectors of JᵀJ with non-zero eigenvalues (the row space) are
/// removed. At most [`MAX_PULL_RAD`] long, so the pull never dominates an
/// iteration.
fn null_space_pull<const R: usize>(jacobian: &SMatrix<f64, R, JOINT_COUNT>, toward: &JointVector) -> JointVector {
    // JᵀJ is 7 × 7 and symmetric; its eigenvalues are the σ² of J.
    let eigen = nalgebra::SymmetricEigen::new(jacobian.transpose() * jacobian);
    let largest = eigen.eigenvalues.max().max(1e-24);
    let mut pull = *toward;
    for (k, &sigma2) in eigen.eigenvalues.iter().enumerate() {
        if sigma2 > 1e-12 * largest {
            let v = eigen.eigenvectors.column(k);
            pull -= v * v.dot(toward);
        }
    }
    let norm = pull.norm();
    if norm > MAX_PULL_RAD {
        pull *= MAX_PULL_RAD / norm;
    }
    pull
}

/// Longest null-space pull per iteration, rad.
const MAX_PULL_RAD: f64 = 0.05;

/// λ of the Levenberg–Marquardt step for `error`.
fn damping<const R: usize>(error: &SVector<f64, R>, min_damping: f64) -> f64 {
    0.5 * error.norm_squared() + min_damping
}

/// Levenberg–Marquardt step (JᵀJ + λI) Δq = Jᵀe with λ = ½‖e‖² + λ_min
/// (Sugihara 2011): large damping far away, Gauss–Newton close in.
fn dls_step<const R: usize>(
    jacobian: &SMatrix<f64, R, JOINT_COUNT>,
    error: &SVector<f64, R>,
    min_damping: f64,
) -> Option<JointVector> {
    let lambda = damping(error, min_damping);
    let mut a = jacobian.transpose() * jacobian;
    for i in 0..JOINT_COUNT {
        a[(i, i)] += lambda;
    }
    a.cholesky().map(|c| c.solve(&(jacobian.transpose() * error)))
}
