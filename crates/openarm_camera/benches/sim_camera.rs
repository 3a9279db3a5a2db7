//! Render and JPEG-encode times of the simulated rig's cameras, the
//! followers moving through a sweep of postures (a new view every frame):
//!
//!     cargo bench -p openarm_camera --bench sim_camera [-- FRAMES]
//!
//! Prints p50 / p99 per camera and stage, the JPEG size, and the CPU share
//! one camera at its rate needs on this machine.

use std::time::Instant;

use openarm_camera::rig::Rig;
use openarm_camera::view::{ArmPose, SceneView, SimWorld};
use openarm_camera::{SimCamera, encode_jpeg};
use openarm_kinematics::{JointVector, RobotModel};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let frames: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(300);
    let world = SimWorld::new(RobotModel::v10(), 0.30);
    let scene = SceneView::default();
    println!(
        "openarm_camera sim_camera bench: {frames} frames per camera, {} threads available",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!(
        "{:<12} {:>9} {:>16} {:>16} {:>10} {:>12}",
        "camera", "size", "render p50/p99", "encode p50/p99", "JPEG kB", "CPU at rate"
    );
    for spec in Rig::sim().cameras {
        let mut camera = SimCamera::new(spec.clone());
        let (mut render, mut encode, mut bytes) = (Vec::new(), Vec::new(), 0usize);
        let mut jpeg = Vec::new();
        for i in 0..frames {
            let s = (i as f64 * 0.05).sin();
            let pose = ArmPose {
                q_rad: JointVector::from_row_slice(&[0.3 * s, 0.2 * s, 0.1, 1.2 + 0.3 * s, 0.0, 0.2 * s, 0.5 * s]),
                gripper_rad: -0.4 + 0.4 * s,
            };
            let t = Instant::now();
            let image = match camera.render(&world, &[Some(pose), Some(pose)], &scene) {
                Ok(image) => image,
                Err(e) => {
                    eprintln!("render failed: {e}");
                    return;
                }
            };
            render.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            if let Err(e) = encode_jpeg(image, spec.jpeg_quality, &mut jpeg) {
                eprintln!("encode failed: {e}");
                return;
            }
            encode.push(t.elapsed().as_secs_f64());
            bytes += jpeg.len();
        }
        render.sort_by(f64::total_cmp);
        encode.sort_by(f64::total_cmp);
        let mean = (render.iter().sum::<f64>() + encode.iter().sum::<f64>()) / frames as f64;
        println!(
            "{:<12} {:>9} {:>7.2}/{:<6.2}ms {:>7.2}/{:<6.2}ms {:>10.1} {:>11.0} %",
            spec.name,
            format!("{}×{}", spec.intrinsics.width_px, spec.intrinsics.height_px),
            percentile(&render, 0.5) * 1e3,
            percentile(&render, 0.99) * 1e3,
            percentile(&encode, 0.5) * 1e3,
            percentile(&encode, 0.99) * 1e3,
            bytes as f64 / frames as f64 / 1e3,
            mean * spec.rate_hz * 100.0
        );
    }
}
