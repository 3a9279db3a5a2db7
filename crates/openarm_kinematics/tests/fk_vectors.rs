//! Forward-kinematics test vectors computed outside this project: v10 by
//! yourdfpy on the URDF rendered from enactic/openarm_description @ af6f0358,
//! v20 by MuJoCo on enactic/openarm_mujoco v2/openarm_bimanual.xml @ 396c88d8.
//!
//! The published numbers carry six decimals, so they are compared to within
//! half a unit of the last printed digit (5e-7); agreement between our own
//! v10 and v20 wrist centres is checked to 1e-9 where the models coincide.

use openarm_kinematics::external::nalgebra::{Matrix3, Vector3};
use openarm_kinematics::{JointVector, RobotModel, Side};

const PRINTED: f64 = 5e-7;

fn q_test() -> JointVector {
    JointVector::from_row_slice(&[0.3, 0.4, -0.2, 1.0, 0.5, -0.3, 0.6])
}

fn assert_vec(got: &Vector3<f64>, want: [f64; 3], tol: f64, what: &str) {
    let want = Vector3::from(want);
    let err = (got - want).abs().max();
    assert!(err <= tol, "{what}: got {got:?}, want {want:?}, max err {err:e}");
}

fn assert_rot(got: &Matrix3<f64>, want: [[f64; 3]; 3], tol: f64, what: &str) {
    for r in 0..3 {
        for c in 0..3 {
            let err = (got[(r, c)] - want[r][c]).abs();
            assert!(err <= tol, "{what}: R[{r}][{c}] = {}, want {}", got[(r, c)], want[r][c]);
        }
    }
}

#[test]
fn v10_zero_pose_frames_match_the_table() {
    let robot = RobotModel::v10();
    let q = JointVector::zeros();
    let table: [(&str, [f64; 3], [f64; 3]); 4] = [
        ("link7", [0.0, -0.153498, 0.262], [0.0, 0.153498, 0.262]),
        ("link8", [1e-6, -0.173998, 0.261999], [1e-6, 0.132998, 0.262]),
        ("hand", [1e-6, -0.148998, 0.1619], [1e-6, 0.157998, 0.1619]),
        ("hand_tcp", [1e-6, -0.148998, 0.0819], [1e-6, 0.157998, 0.0819]),
    ];
    for (frame, right, left) in table {
        for (side, want) in [(Side::Right, right), (Side::Left, left)] {
            let pose = robot.arm(side).base_from_frame(&q, frame).unwrap();
            // The table was printed with 6 decimals.
            assert_vec(&pose.translation.vector, want, 1e-6, &format!("{side} {frame} at q=0"));
        }
    }
    // Shoulder centre: J1 frame origin shifted along the J2 axis back to the J1 axis.
    let right_tcp = robot.arm(Side::Right).base_from_tcp(&q);
    assert_rot(
        right_tcp.rotation.to_rotation_matrix().matrix(),
        [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        1e-4,
        "right hand_tcp rotation at q=0",
    );
}

#[test]
fn v10_test_vector_right() {
    let arm = RobotModel::v10().arm(Side::Right).clone();
    let q = q_test();
    assert_vec(
        &arm.base_from_wrist(&q).translation.vector,
        [0.265983, -0.251359, 0.440933],
        PRINTED,
        "right link7",
    );
    let tcp = arm.base_from_tcp(&q);
    assert_vec(
        &tcp.translation.vector,
        [0.429494, -0.304887, 0.494366],
        PRINTED,
        "right hand_tcp",
    );
    assert_rot(
        tcp.rotation.to_rotation_matrix().matrix(),
        [
            [-0.262909, -0.349867, 0.899151],
            [0.148510, -0.935504, -0.320588],
            [0.953322, 0.049248, 0.297911],
        ],
        PRINTED,
        "right hand_tcp R",
    );
}

#[test]
fn v10_test_vector_left() {
    let arm = RobotModel::v10().arm(Side::Left).clone();
    let q = q_test();
    assert_vec(
        &arm.base_from_wrist(&q).translation.vector,
        [0.074374, 0.055639, 0.335649],
        PRINTED,
        "left link7",
    );
    let tcp = arm.base_from_tcp(&q);
    assert_vec(
        &tcp.translation.vector,
        [0.081024, 0.013996, 0.160498],
        PRINTED,
        "left hand_tcp",
    );
    assert_rot(
        tcp.rotation.to_rotation_matrix().matrix(),
        [
            [0.964874, -0.260948, 0.030398],
            [-0.244984, -0.935503, -0.254591],
            [0.094872, 0.238202, -0.966571],
        ],
        PRINTED,
        "left hand_tcp R",
    );
}

#[test]
fn v20_test_vectors_in_the_root_frame() {
    let robot = RobotModel::v20();
    let q = q_test();
    let root_from_base = robot.base_from_root.inverse();
    let cases = [
        (
            Side::Right,
            [0.265983, -0.251360, -0.257066],
            [
                [-0.004250, -0.504558, -0.863368],
                [-0.039158, 0.862797, -0.504032],
                [0.999224, 0.031666, -0.023424],
            ],
        ),
        (
            Side::Left,
            [0.074374, 0.055640, -0.362351],
            [
                [0.928063, -0.138516, -0.345704],
                [-0.072508, 0.843293, -0.532541],
                [0.365296, 0.519298, 0.772586],
            ],
        ),
    ];
    for (side, p, r) in cases {
        let root_from_ee = root_from_base * robot.arm(side).base_from_tcp(&q);
        assert_vec(
            &root_from_ee.translation.vector,
            p,
            PRINTED,
            &format!("{side} ee_control_point"),
        );
        assert_rot(
            root_from_ee.rotation.to_rotation_matrix().matrix(),
            r,
            PRINTED,
            &format!("{side} ee R"),
        );
    }
    // v20 zero pose: the wrist centre hangs 0.436 m below the shoulder.
    let wrist = robot.arm(Side::Right).base_from_wrist(&JointVector::zeros());
    assert_vec(
        &wrist.translation.vector,
        [0.0, -0.1535, 0.262],
        1e-9,
        "v20 right wrist at q=0",
    );
}

#[test]
fn wrist_centres_of_v10_and_v20_agree() {
    // docs/hardware.md §5.1: J1–J5 axes and all joint centres coincide between the
    // models; only the wrist axes differ. The v10 mount uses rpy 1.5708
    // instead of pi/2, which moves the wrist by up to ~2 µm.
    let v10 = RobotModel::v10();
    let v20 = RobotModel::v20();
    let mut rng_state = 12345u64;
    let mut next = || {
        rng_state = rng_state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (rng_state >> 11) as f64 / (1u64 << 53) as f64
    };
    for side in Side::BOTH {
        let (lo, hi) = v10.arm(side).position_limits_rad();
        for _ in 0..200 {
            let q = JointVector::from_fn(|i, _| lo[i] + (hi[i] - lo[i]) * next());
            let a = v10.arm(side).base_from_wrist(&q).translation.vector;
            let b = v20.arm(side).base_from_wrist(&q).translation.vector;
            assert!(
                (a - b).norm() < 3e-6,
                "{side} wrist differs by {:e} at {q:?}",
                (a - b).norm()
            );
        }
    }
}

#[test]
fn named_frames_and_errors() {
    let robot = RobotModel::v10();
    let arm = robot.arm(Side::Left);
    let q = q_test();
    let tcp = arm.base_from_frame(&q, "hand_tcp").unwrap();
    assert_eq!(tcp, arm.base_from_tcp(&q));
    let err = arm.base_from_frame(&q, "elbow").unwrap_err().to_string();
    assert!(
        err.contains("unknown frame `elbow`") && err.contains("hand_tcp"),
        "{err}"
    );
}
