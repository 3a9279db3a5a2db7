//! Writes one JPEG (and a PNG) per camera of the simulated rig, with both followers at
//! their home posture (or at `--q` for both) and a cube on the table:
//!
//!     cargo run -p openarm_camera --example sim_views -- OUT_DIR [q1,..,q7] [gripper_rad]

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use openarm_camera::rig::Rig;
use openarm_camera::view::{ArmPose, SceneView, SimWorld};
use openarm_camera::{SimCamera, encode_jpeg};
use openarm_kinematics::{JointVector, RobotModel};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().ok_or("usage: sim_views OUT_DIR [q1,..,q7] [gripper_rad]")?);
    let q: Vec<f64> = match args.next() {
        Some(s) => s.split(',').map(str::parse).collect::<Result<_, _>>()?,
        None => vec![0.0, 0.0, 0.0, 1.2, 0.0, 0.0, 0.0],
    };
    let gripper_rad: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(-0.4);
    let pose = ArmPose {
        q_rad: JointVector::from_row_slice(&q),
        gripper_rad,
    };
    let scene = SceneView {
        world_from_base: Isometry3::identity(),
        entries: vec![
            (
                "object".into(),
                Isometry3::from_parts(Translation3::new(0.36, -0.15, 0.32), UnitQuaternion::identity()),
            ),
            (
                "place_goal".into(),
                Isometry3::from_parts(Translation3::new(0.36, 0.15, 0.30), UnitQuaternion::identity()),
            ),
        ],
    };
    let world = SimWorld::new(RobotModel::v10(), 0.30);
    std::fs::create_dir_all(&out)?;
    for spec in Rig::sim().cameras {
        let mut camera = SimCamera::new(spec);
        let name = camera.spec().name.clone();
        let image = camera.render(&world, &[Some(pose), Some(pose)], &scene)?;
        let mut jpeg = Vec::new();
        encode_jpeg(image, 90, &mut jpeg)?;
        let path = out.join(format!("{name}.jpg"));
        std::fs::write(&path, &jpeg)?;
        println!("{}", path.display());
        let png_path = path.with_extension("png");
        let mut encoder = png::Encoder::new(std::fs::File::create(&png_path)?, image.width_px, image.height_px);
        encoder.set_color(png::ColorType::Rgb);
        encoder.write_header()?.write_image_data(&image.rgb)?;
    }
    Ok(())
}
