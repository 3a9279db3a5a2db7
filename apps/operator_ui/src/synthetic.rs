//! Synthetic policy telemetry: a stand-in publisher for the console's
//! policy view until a policy node runs (demos, screenshots, tests).
//! The frames turn slowly, the gates move a softmax peak across the
//! prototypes; every message is a valid [`PolicyTelemetry`] (rotations
//! orthonormal, gates summing to 1).

use openarm_msgs::{ArmTelemetry, Header, PolicyTelemetry};

/// The arms the policy drives.
pub const ARMS: [&str; 2] = ["left_follower", "right_follower"];
/// The task the synthetic telemetry reports (it acts on none).
pub const SYNTHETIC_TASK: &str = "synthetic telemetry";

fn softmax_peak(center: f64, sharpness: f64) -> [f64; 16] {
    let logits: [f64; 16] = std::array::from_fn(|k| {
        let d = (k as f64 - center).rem_euclid(16.0);
        let d = d.min(16.0 - d);
        -sharpness * d * d
    });
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let exp = logits.map(|l| (l - max).exp());
    let sum: f64 = exp.iter().sum();
    exp.map(|e| e / sum)
}

/// Rz(yaw) · Rx(roll), row-major.
fn rotation(yaw: f64, roll: f64) -> [f64; 9] {
    let (sy, cy) = yaw.sin_cos();
    let (sr, cr) = roll.sin_cos();
    [cy, -sy * cr, sy * sr, sy, cy * cr, -cy * sr, 0.0, sr, cr]
}

/// Whether `t` is this module's stand-in telemetry (its task says so): the
/// console then marks everything it draws from it SYNTHETIC, since no
/// policy is driving anything.
pub fn is_synthetic(t: &PolicyTelemetry) -> bool {
    t.task == SYNTHETIC_TASK
}

/// What the console shows above synthetic telemetry.
pub const SYNTHETIC_BANNER: &str = "SYNTHETIC: stand-in telemetry (openarm-console synthetic-telemetry); no policy is running, nothing here drives the arms";

/// The telemetry of step `chunk_index` at `t_secs`.
pub fn telemetry(t_secs: f64, chunk_index: u64) -> PolicyTelemetry {
    let arms = ARMS
        .iter()
        .enumerate()
        .map(|(i, &arm)| {
            let phase = i as f64 * 1.3;
            let yaw = 0.4 * t_secs + phase;
            let roll = 0.5 * (0.7 * t_secs + phase).sin();
            let translation_gates = softmax_peak((0.8 * t_secs + 4.0 * i as f64).rem_euclid(16.0), 0.6);
            let rotation_gates = softmax_peak((16.0 - 0.5 * t_secs + 9.0 * i as f64).rem_euclid(16.0), 0.3);
            ArmTelemetry {
                arm: arm.into(),
                frame_rotation: rotation(yaw, roll),
                translation_gates,
                rotation_gates,
                dominant_axis: ((t_secs / 3.0) as u64 % 3) as u8,
            }
        })
        .collect();
    PolicyTelemetry {
        header: Header::default(),
        chunk_index,
        inference_latency_s: 0.0005 + 0.0002 * (3.0 * t_secs).sin().abs(),
        arms,
        error: String::new(),
        task: SYNTHETIC_TASK.into(),
        tasks: vec![SYNTHETIC_TASK.into()],
        ..PolicyTelemetry::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_telemetry_says_so_and_a_policys_does_not() {
        assert!(is_synthetic(&telemetry(0.0, 1)));
        let real = PolicyTelemetry {
            task: "reach the two targets".into(),
            ..telemetry(0.0, 1)
        };
        assert!(!is_synthetic(&real));
    }

    #[test]
    fn synthetic_telemetry_is_valid() {
        for step in 0..200u64 {
            let t = telemetry(step as f64 * 0.05, step);
            assert_eq!(t.arms.len(), 2);
            for a in &t.arms {
                let r = a.frame_rotation;
                // Rows orthonormal, determinant +1.
                for i in 0..3 {
                    for j in 0..3 {
                        let d: f64 = (0..3).map(|k| r[3 * i + k] * r[3 * j + k]).sum();
                        let want = if i == j { 1.0 } else { 0.0 };
                        assert!((d - want).abs() < 1e-12, "R Rᵀ[{i}][{j}] = {d}");
                    }
                }
                let det = r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6])
                    + r[2] * (r[3] * r[7] - r[4] * r[6]);
                assert!((det - 1.0).abs() < 1e-12);
                for g in [a.translation_gates, a.rotation_gates] {
                    assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                    assert!(g.iter().all(|&x| (0.0..=1.0).contains(&x)));
                }
                assert!(a.dominant_axis < 3);
            }
        }
    }
}
