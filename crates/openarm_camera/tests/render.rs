//! The simulated cameras: rig parsing, pinhole geometry against hand-worked
//! projections, depth order, determinism, the JPEG read back by an
//! independent decoder, and wrist cameras that move with their arm.
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a test failure")]

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use openarm_camera::render::{Ground, Primitive, Renderer, Shape};
use openarm_camera::rig::{Intrinsics, Mount, Rig, look_at};
use openarm_camera::view::{ArmPose, SceneView, SimWorld};
use openarm_camera::{CameraError, SimCamera, encode_jpeg};
use openarm_kinematics::{JointVector, RobotModel};
use openarm_msgs::{Header, SceneState, Time};

const RED: [u8; 3] = [250, 0, 0];
const GREEN: [u8; 3] = [0, 250, 0];

fn home() -> ArmPose {
    ArmPose {
        q_rad: JointVector::from_row_slice(&[0.0, 0.0, 0.0, 1.2, 0.0, 0.0, 0.0]),
        gripper_rad: -0.4,
    }
}

/// Far below any camera here: the background is sky everywhere.
fn no_ground() -> Ground {
    Ground {
        z_m: -100.0,
        tile_m: 1.0,
    }
}

/// A camera at the origin looking along +x, image up = +z (so image right = −y).
fn camera_along_x() -> Isometry3<f64> {
    look_at(&Point3::origin(), &Point3::new(1.0, 0.0, 0.0), &Vector3::z()).unwrap()
}

fn sphere(x: f64, y: f64, z: f64, radius_m: f64, rgb: [u8; 3]) -> Primitive {
    Primitive {
        shape: Shape::Sphere {
            center: Point3::new(x, y, z),
            radius_m,
        },
        rgb,
    }
}

fn dominant(px: [u8; 3]) -> usize {
    (0..3).max_by_key(|&c| px[c]).unwrap()
}

#[test]
fn the_shipped_rig_has_a_scene_camera_and_a_wrist_camera_per_follower() {
    let rig = Rig::sim();
    let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["scene", "left_wrist", "right_wrist"]);
    assert_eq!(rig.cameras[0].mount, Mount::World);
    assert_eq!(rig.cameras[1].mount, Mount::LeftFollowerTool);
    assert_eq!(rig.cameras[2].mount, Mount::RightFollowerTool);
    for c in &rig.cameras {
        assert_eq!((c.intrinsics.width_px, c.intrinsics.height_px), (640, 480));
        assert_eq!(c.rate_hz, 30.0);
    }
}

#[test]
fn a_bad_rig_is_refused_with_the_reason() {
    let one = |extra: &str| {
        format!(
            "[[camera]]\nname = \"a\"\nwidth_px = 64\nheight_px = 48\nrate_hz = 30.0\nhorizontal_fov_deg = 60.0\n\
             mount = \"world\"\nposition_m = [1.0, 0.0, 1.0]\nlook_at_m = [0.0, 0.0, 0.0]\nup = [0.0, 0.0, 1.0]\n{extra}"
        )
    };
    assert!(Rig::from_toml_str(&one("")).is_ok());
    let err = |text: &str| match Rig::from_toml_str(text) {
        Err(CameraError::Rig(m)) => m,
        other => panic!("not refused: {other:?}"),
    };
    assert!(
        err(&one("fov = 3")).contains("unknown field `fov`"),
        "{}",
        err(&one("fov = 3"))
    );
    assert!(err(&one("jpeg_quality = 0")).contains("jpeg_quality 0"));
    let twice = format!("{}\n{}", one(""), one(""));
    assert!(err(&twice).contains("two cameras have this name"));
    let along_up = one("").replace("look_at_m = [0.0, 0.0, 0.0]", "look_at_m = [1.0, 0.0, 0.0]");
    assert!(err(&along_up).contains("up not along the view"));
    let slash = one("").replace("name = \"a\"", "name = \"a/b\"");
    assert!(err(&slash).contains("Zenoh key chunk"));
    let unknown_mount = one("").replace("mount = \"world\"", "mount = \"ceiling\"");
    assert!(err(&unknown_mount).contains("unknown variant `ceiling`"));
    assert!(err("").contains("camera"));
    let rig = Rig::sim();
    match rig.select(&["scene".into(), "head".into()]) {
        Err(CameraError::Rig(m)) => assert!(m.contains("no camera `head`") && m.contains("left_wrist"), "{m}"),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        rig.select(&["right_wrist".into()]).unwrap().cameras[0].name,
        "right_wrist"
    );
}

#[test]
fn the_field_of_view_spans_the_image_width() {
    // 90° across 200 px: a point 1 m ahead and 1 m to the side is at 45°,
    // exactly on the image's edge: u = fx · 1 + cx = 100 + 100.
    let k = Intrinsics::from_fov(200, 100, std::f64::consts::FRAC_PI_2);
    assert!((k.fx_px - 100.0).abs() < 1e-9);
    let (u, v) = k.project(&Point3::new(1.0, 0.5, 1.0)).unwrap();
    assert!((u - 200.0).abs() < 1e-9 && (v - 100.0).abs() < 1e-9, "{u} {v}");
    assert!(k.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    let info = Rig::sim().cameras[0].camera_info(Time::default());
    assert_eq!(info.k[0], info.p[0]);
    assert_eq!((info.width, info.height), (640, 480));
    assert_eq!(info.header.frame_id, "scene_optical");
}

#[test]
fn a_sphere_appears_where_the_pinhole_model_puts_it() {
    let k = Intrinsics::from_fov(320, 240, 60f64.to_radians());
    let mut r = Renderer::new(k);
    // Ahead on the optical axis: the image centre.
    let img = r
        .render(&camera_along_x(), &no_ground(), &[sphere(2.0, 0.0, 0.0, 0.1, RED)])
        .clone();
    assert_eq!(dominant(img.pixel(160, 120)), 0);
    // The world point (2, −0.3, 0.2): in the optical frame x = 0.3 (right),
    // y = −0.2 (up), z = 2, so u = fx·0.15 + 160, v = −fx·0.1 + 120.
    let fx = 160.0 / (30f64.to_radians()).tan();
    let (u, v) = (fx * 0.15 + 160.0, -fx * 0.1 + 120.0);
    let img = r
        .render(&camera_along_x(), &no_ground(), &[sphere(2.0, -0.3, 0.2, 0.05, GREEN)])
        .clone();
    // Lit head-on at its centre: 0.25 ambient + 0.6 facing the camera.
    let g = img.pixel(u as u32, v as u32)[1];
    assert!((200..=225).contains(&g), "{g}");
    // Its radius on the image is fx·0.05/2 ≈ 11.5 px: 20 px away is sky.
    assert_ne!(dominant(img.pixel(u as u32 + 20, v as u32)), 1);
    assert_ne!(dominant(img.pixel(160, 120)), 1);
}

#[test]
fn the_nearer_shape_hides_the_farther_whatever_the_draw_order() {
    let k = Intrinsics::from_fov(160, 120, 60f64.to_radians());
    let mut r = Renderer::new(k);
    let near = sphere(1.0, 0.0, 0.0, 0.1, RED);
    let far = sphere(2.0, 0.0, 0.0, 0.3, GREEN);
    let a = r.render(&camera_along_x(), &no_ground(), &[near, far]).clone();
    let b = r.render(&camera_along_x(), &no_ground(), &[far, near]).clone();
    assert_eq!(a, b);
    assert_eq!(dominant(a.pixel(80, 60)), 0, "the near red sphere in front");
    // Beside the small near sphere, the big far one shows.
    assert_eq!(dominant(a.pixel(80 + 20, 60)), 1);
    // A capsule across the view, behind the near sphere.
    let bar = Primitive {
        shape: Shape::Capsule {
            a: Point3::new(1.5, 1.0, 0.0),
            b: Point3::new(1.5, -1.0, 0.0),
            radius_m: 0.02,
        },
        rgb: [0, 0, 250],
    };
    let c = r.render(&camera_along_x(), &no_ground(), &[bar, near]).clone();
    assert_eq!(dominant(c.pixel(80, 60)), 0);
    assert_eq!(dominant(c.pixel(10, 60)), 2, "the bar beside the sphere");
}

#[test]
fn the_ground_is_below_the_horizon_and_the_sky_above() {
    let k = Intrinsics::from_fov(160, 120, 60f64.to_radians());
    let mut r = Renderer::new(k);
    // 1 m above a ground at z = 0, looking level: the horizon is the middle row.
    let cam = look_at(&Point3::new(0.0, 0.0, 1.0), &Point3::new(1.0, 0.0, 1.0), &Vector3::z()).unwrap();
    let img = r.render(&cam, &Ground { z_m: 0.0, tile_m: 0.1 }, &[]).clone();
    let blue = |px: [u8; 3]| i32::from(px[2]) - i32::from(px[0]);
    for (row, is_sky) in [(10, true), (58, true), (62, false), (110, false)] {
        let px = img.pixel(80, row);
        assert_eq!(blue(px) > 40, is_sky, "row {row}: {px:?}");
        assert!(is_sky || blue(px) < 10, "row {row}: the ground is grey or wood, {px:?}");
    }
}

#[test]
fn frames_are_deterministic_and_decode_with_an_independent_jpeg_decoder() {
    let world = SimWorld::new(RobotModel::v10(), 0.30);
    let spec = Rig::sim().cameras[0].clone();
    let arms = [Some(home()), Some(home())];
    let mut a = SimCamera::new(spec.clone());
    let mut b = SimCamera::new(spec);
    let fa = a.frame(&world, &arms, &SceneView::default(), 42).unwrap();
    let fb = b.frame(&world, &arms, &SceneView::default(), 42).unwrap();
    assert_eq!(fa.image, fb.image, "same inputs, same bytes");
    assert_eq!(fa.image.header.stamp, Time::from_nanos(42));
    assert_eq!(fa.image.header.frame_id, "scene_optical");
    let raw = a.render(&world, &arms, &SceneView::default()).unwrap().clone();
    let mut decoder = jpeg_decoder::Decoder::new(fa.image.data.as_slice());
    let pixels = decoder.decode().unwrap();
    let info = decoder.info().unwrap();
    assert_eq!((info.width, info.height), (640, 480));
    assert_eq!(info.pixel_format, jpeg_decoder::PixelFormat::RGB24);
    let err: f64 = pixels
        .iter()
        .zip(&raw.rgb)
        .map(|(&p, &q)| (f64::from(p) - f64::from(q)).abs())
        .sum::<f64>()
        / raw.rgb.len() as f64;
    assert!(err < 4.0, "mean abs error {err} per channel at quality 85");
    // A JPEG of another quality is another file, of the same image.
    let mut low = Vec::new();
    encode_jpeg(&raw, 20, &mut low).unwrap();
    assert!(low.len() < fa.image.data.len());
}

#[test]
fn a_wrist_camera_rides_on_its_arm() {
    let world = SimWorld::new(RobotModel::v10(), 0.30);
    let rig = Rig::sim();
    let left = rig.cameras.iter().find(|c| c.name == "left_wrist").unwrap().clone();
    let scene = SceneView::default();
    let pose = home();
    let cam = world.world_from_camera(&left, &[Some(pose), None], &scene).unwrap();
    let tool = world.world_from_tool(0, &pose, &scene);
    assert!((cam.translation.vector - (tool * left.mount_from_camera).translation.vector).norm() < 1e-12);
    // No pose of its arm, no frame.
    let mut camera = SimCamera::new(left.clone());
    assert!(matches!(
        camera.frame(&world, &[None, Some(pose)], &scene, 0),
        Err(CameraError::NoArmPose { .. })
    ));
    // An object 6 cm beyond the tool point along the approach sits where
    // the camera looks: near the image centre.
    let ahead = tool * Point3::new(0.0, 0.0, 0.06);
    let scene = SceneView {
        world_from_base: Isometry3::identity(),
        entries: vec![(
            "object".into(),
            Isometry3::from_parts(Translation3::from(ahead.coords), UnitQuaternion::identity()),
        )],
    };
    let img = camera
        .render(&world, &[Some(pose), Some(pose)], &scene)
        .unwrap()
        .clone();
    let (u, v) = left.intrinsics.project(&(cam.inverse() * ahead)).unwrap();
    assert!((u - 320.0).abs() < 80.0 && (v - 240.0).abs() < 120.0, "{u} {v}");
    assert_eq!(dominant(img.pixel(u as u32, v as u32)), 0, "the red object");
    // Turning the wrist turns the view.
    let mut turned = pose;
    turned.q_rad[6] += 0.5;
    let img2 = camera
        .render(&world, &[Some(turned), Some(pose)], &scene)
        .unwrap()
        .clone();
    assert_ne!(img, img2);
    // The scene camera sees the same object whatever the left wrist does to its own view.
    let moved = SceneView {
        world_from_base: Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.01), UnitQuaternion::identity()),
        ..scene.clone()
    };
    let c1 = world.world_from_camera(&left, &[Some(pose), None], &scene).unwrap();
    let c2 = world.world_from_camera(&left, &[Some(pose), None], &moved).unwrap();
    assert!(
        (c2.translation.vector.z - c1.translation.vector.z - 0.01).abs() < 1e-12,
        "moves with the base"
    );
}

#[test]
fn a_scene_state_gives_the_base_and_the_entries() {
    let state = SceneState {
        header: Header::default(),
        seq: 1,
        task: String::new(),
        name: vec!["object".into(), "robot_base".into(), "broken".into()],
        position_m: vec![0.3, 0.1, 0.32, 0.0, 0.0, 0.05, f64::NAN, 0.0, 0.0],
        orientation_xyzw: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        held_by: vec![String::new(); 3],
    };
    let view = SceneView::from_state(&state);
    assert_eq!(view.world_from_base.translation.vector.z, 0.05);
    assert_eq!(view.entries.len(), 1, "the non-finite entry is left out");
    assert_eq!(view.entries[0].0, "object");
}
