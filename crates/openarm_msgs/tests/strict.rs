//! Decoding is strict and never panics.

use openarm_msgs::*;

fn sample() -> ArmState {
    ArmState {
        header: Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "left_follower".into(),
        },
        seq: 42,
        name: (1..=8).map(|i| format!("j{i}")).collect(),
        position: vec![0.5; 8],
        velocity: vec![0.0; 8],
        effort: vec![1.0; 8],
        temperature_mos_c: vec![30; 8],
        temperature_rotor_c: vec![31; 8],
        status: vec![1; 8],
        received_at: vec![Time { sec: 1, nanosec: 2 }; 8],
    }
}

#[test]
fn trailing_bytes_are_refused_unless_announced_as_padding() {
    let mut bytes = encode(&sample());
    bytes.push(0);
    let err = decode::<ArmState>(&bytes).unwrap_err().to_string();
    assert!(err.contains("1 trailing bytes"), "{err}");
    // ROS 2 middlewares pad to 4 and say so in the options byte.
    bytes[3] = 1;
    assert_eq!(decode::<ArmState>(&bytes).unwrap(), sample());
    // Announced padding must be zeros.
    let last = bytes.len() - 1;
    bytes[last] = 7;
    assert!(decode::<ArmState>(&bytes).is_err());
}

#[test]
fn truncated_and_foreign_bytes_are_errors() {
    let bytes = encode(&sample());
    for cut in [0, 2, 4, 10, bytes.len() - 1] {
        assert!(decode::<ArmState>(&bytes[..cut]).is_err(), "cut at {cut}");
    }
    let mut big_endian = bytes.clone();
    big_endian[1] = 0x00;
    let err = decode::<ArmState>(&big_endian).unwrap_err().to_string();
    assert!(err.contains("not CDR little-endian"), "{err}");
    // A ModeState is not an ArmState.
    let other = encode(&ModeState::default());
    assert!(decode::<ArmState>(&other).is_err());
}

#[test]
fn garbage_never_panics() {
    let mut state = 0x1234_5678_9abc_def0u64;
    for len in 0..300 {
        for _ in 0..20 {
            let mut bytes: Vec<u8> = (0..len)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    state as u8
                })
                .collect();
            if bytes.len() >= 4 {
                bytes[..4].copy_from_slice(&CDR_LE_HEADER);
            }
            decode::<ArmState>(&bytes).ok();
            decode::<Health>(&bytes).ok();
            decode::<CanFrames>(&bytes).ok();
            decode::<PolicyTelemetry>(&bytes).ok();
            decode::<ModeRequest>(&bytes).ok();
        }
    }
}

#[test]
fn a_huge_sequence_count_is_an_error_not_an_allocation() {
    // frame_id length 0xFFFFFFFF.
    let mut bytes = CDR_LE_HEADER.to_vec();
    bytes.extend_from_slice(&[0, 0, 0, 0, 0, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF]);
    assert!(decode::<Header>(&bytes).is_err());
}

#[test]
fn schemas_name_every_dependency() {
    fn deps<M: Message>() -> Vec<String> {
        M::SCHEMA
            .lines()
            .filter_map(|l| l.strip_prefix("MSG: "))
            .map(str::to_owned)
            .collect()
    }
    assert_eq!(deps::<ArmState>(), ["std_msgs/Header", "builtin_interfaces/Time"]);
    assert_eq!(
        deps::<Health>(),
        [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "openarm_msgs/BusHealth",
            "openarm_msgs/MotorLink"
        ]
    );
    assert_eq!(
        deps::<CanFrames>(),
        ["std_msgs/Header", "builtin_interfaces/Time", "openarm_msgs/CanFrame"]
    );
    assert!(ArmState::SCHEMA.starts_with("# State of one arm"));
    for line in ArmState::SCHEMA.lines().filter(|l| l.starts_with("====")) {
        assert_eq!(line.len(), 80);
    }
}

#[test]
fn keys() {
    let k = keys::RobotKeys::new("lab1").unwrap();
    assert_eq!(k.arm_state("left_follower"), "openarm/lab1/arm/left_follower/state");
    assert_eq!(k.mode_request(), "openarm/lab1/mode/request");
    assert_eq!(k.all(), "openarm/lab1/**");
    for bad in ["", "a/b", "x*", "has space", "a$"] {
        let err = keys::RobotKeys::new(bad).unwrap_err().to_string();
        assert!(err.contains("not a valid Zenoh key chunk"), "{err}");
    }
}

#[test]
fn every_key_of_the_contract_has_its_type() {
    let k = keys::RobotKeys::new("lab1").unwrap();
    let cases = [
        (k.arm_state("left_leader"), ArmState::TYPE_NAME),
        (k.joint_state("left_leader"), JointState::TYPE_NAME),
        (k.command("right_follower"), JointCommand::TYPE_NAME),
        (k.action("right_follower"), JointCommand::TYPE_NAME),
        (k.can_frames("left_follower"), CanFrames::TYPE_NAME),
        (k.mode_request(), ModeRequest::TYPE_NAME),
        (k.mode_state(), ModeState::TYPE_NAME),
        (k.health(), Health::TYPE_NAME),
        (k.policy_telemetry(), PolicyTelemetry::TYPE_NAME),
        (k.node_info(), NodeInfo::TYPE_NAME),
        (k.collector_control(), EpisodeCommand::TYPE_NAME),
        (k.collector_state(), CollectorState::TYPE_NAME),
        (k.scene_state(), SceneState::TYPE_NAME),
        (k.policy_task(), PolicyTask::TYPE_NAME),
        (k.camera_image("scene"), CompressedImage::TYPE_NAME),
        (k.camera_info("left_wrist"), CameraInfo::TYPE_NAME),
        (k.camera_status("right_wrist"), CameraStatus::TYPE_NAME),
        (k.tf(), FrameTransforms::TYPE_NAME),
        (k.camera_tf(), FrameTransforms::TYPE_NAME),
    ];
    for (key, want) in cases {
        let (name, schema) = keys::topic_type(&key).unwrap_or_else(|| panic!("{key}: no type"));
        assert_eq!(name, want, "{key}");
        assert!(!schema.is_empty());
        // Every recorded type is one a reader can check by its name.
        assert!(
            matches!(check_decodes(name, &[0, 1, 0, 0]), Some(Err(_))),
            "{name}: check_decodes does not know it"
        );
    }
    assert!(check_decodes("other/msg/Thing", &[0, 1, 0, 0]).is_none());
    assert_eq!(keys::camera_of(&k.camera_image("left_wrist")), Some("left_wrist"));
    assert_eq!(keys::camera_of(&k.camera_status("scene")), Some("scene"));
    assert_eq!(keys::camera_of(&k.arm_state("left_leader")), None);
    assert_eq!(keys::camera_of("other/lab1/camera/scene/image"), None);
    let image = encode(&CompressedImage::default());
    assert!(matches!(
        check_decodes(CompressedImage::TYPE_NAME, &image),
        Some(Ok(()))
    ));
    for outside in [
        "openarm/lab1/arm/x/unknown",
        "other/lab1/health",
        "openarm/lab1",
        "openarm/lab1/schema/x",
        "openarm/lab1/camera/scene/unknown",
    ] {
        assert_eq!(keys::topic_type(outside), None, "{outside}");
    }
}
