//! One sample of every message type, every field set: what the
//! independent decoder check (`examples/dump_samples.rs`, read by Python's
//! `mcap-ros2-support`) prints, and the seeds of the decoders' fuzz harness
//! (`tests/fuzz`).

use crate::*;

/// What is done with each sample.
pub trait Visit {
    /// One sample.
    fn visit<M: Message + serde::Serialize>(&mut self, msg: &M);
}

fn header(frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: 1_765_000_000,
            nanosec: 123_456_789,
        },
        frame_id: frame.into(),
    }
}

/// Hand `visitor` one sample of every message type, with every field set
/// (sequences non-empty), in a fixed order.
pub fn visit_all(visitor: &mut impl Visit) {
    let names: Vec<String> = (1..=7).map(|i| format!("j{i}")).chain(["gripper".to_owned()]).collect();
    let q: Vec<f64> = (0..8).map(|i| 0.1 * f64::from(i) - 0.3).collect();
    let link = MotorLink {
        name: "j3".into(),
        commands_sent: 1000,
        replies: 998,
        late_replies: 1,
        missed: 2,
        miss_rate: 0.002,
        stale: false,
    };
    let bus = BusHealth {
        arm: "left_follower".into(),
        interface: "can3".into(),
        cycles: 1000,
        overruns: 3,
        period_p50_us: 1000.2,
        period_p99_us: 1040.5,
        period_max_us: 2100.0,
        bus_state: 2,
        frames_sent: 8000,
        frames_received: 7998,
        error_frames: 1,
        unmatched_frames: 0,
        motors: vec![
            link.clone(),
            MotorLink {
                name: "j4".into(),
                stale: true,
                ..link.clone()
            },
        ],
        faults: vec!["j4 (0x04): over-current (0xA)".into()],
    };
    let mut gates = [0.0; 16];
    gates[5] = 0.75;
    gates[6] = 0.25;
    let tele = ArmTelemetry {
        arm: "right_follower".into(),
        frame_rotation: [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        translation_gates: gates,
        rotation_gates: [1.0 / 16.0; 16],
        dominant_axis: 1,
    };
    let _visited = [
        visitor.visit(&Time {
            sec: -1,
            nanosec: 999_999_999,
        }),
        visitor.visit(&header("base")),
        visitor.visit(&JointState {
            header: header("left_follower"),
            name: names.clone(),
            position: q.clone(),
            velocity: q.clone(),
            effort: vec![],
        }),
        visitor.visit(&ArmState {
            header: header("left_follower"),
            seq: 12345,
            name: names.clone(),
            position: q.clone(),
            velocity: q.iter().map(|v| -v).collect(),
            effort: q.iter().map(|v| v * 10.0).collect(),
            temperature_mos_c: vec![30, 31, 32, 33, 34, 35, 36, 255],
            temperature_rotor_c: vec![0; 8],
            status: vec![1, 1, 1, 0xA, 1, 1, 0, 0xD],
            received_at: vec![Time { sec: 5, nanosec: 6 }; 8],
        }),
        visitor.visit(&JointCommand {
            header: header("right_follower"),
            seq: u64::MAX,
            name: names,
            position: q.clone(),
            velocity: vec![0.0; 8],
            kp: vec![240.0; 8],
            kd: vec![3.0; 8],
            effort: q,
        }),
        visitor.visit(&ModeRequest {
            header: header(""),
            request_id: 99,
            mode: ModeRequest::AUTONOMOUS,
            requester: "console".into(),
        }),
        visitor.visit(&ModeState {
            header: header(""),
            mode: 1,
            target_mode: 2,
            transition_progress: 0.625,
            last_request_id: 99,
            last_request_accepted: false,
            last_request_reason: "autonomous needs a live command stream".into(),
            cycle: 4242,
        }),
        visitor.visit(&SceneState {
            header: header("world"),
            seq: 3,
            task: "hand the cube over".into(),
            name: vec!["cube".into(), "place_goal".into()],
            position_m: vec![0.4, -0.1, 0.02, 0.35, 0.2, 0.02],
            orientation_xyzw: vec![0.0, 0.0, 0.38268343236508984, 0.9238795325112867, 0.0, 0.0, 0.0, 1.0],
            held_by: vec!["right_follower".into(), String::new()],
        }),
        visitor.visit(&EpisodeCommand {
            header: header("pedal"),
            request_id: 17,
            command: EpisodeCommand::START,
            task: "pick the red cube".into(),
            operator: "ana".into(),
            requester: "console".into(),
        }),
        visitor.visit(&CollectorState {
            header: header(""),
            dataset: "cubes".into(),
            phase: CollectorState::RECORDING,
            episode_index: 12,
            task: "pick the red cube".into(),
            label: "success".into(),
            episode_duration_s: 12.25,
            reset_remaining_s: 0.0,
            episodes_in_dataset: 12,
            last_request_id: 17,
            last_request_accepted: false,
            last_request_reason: "already recording".into(),
            streams: vec![StreamStats {
                topic: "openarm/lab1/arm/left_leader/state".into(),
                messages: 12250,
                gaps: 1,
                missing: 3,
                rate_hz: 999.75,
                largest_interval_s: 0.004,
            }],
            unsaved_s: 0.375,
            max_unsaved_s: 1.0625,
            unsynced_s: 0.5,
            max_unsynced_s: 2.25,
            loss_bound_s: 1.25,
        }),
        visitor.visit(&NodeInfo {
            header: header(""),
            robot: "lab1".into(),
            software_version: "0.1.0".into(),
            schema_version: SCHEMA_VERSION,
            rate_hz: 1000.0,
            publish_divisor: 1,
            model: "v10".into(),
            config_toml: "robot = \"lab1\"\n".into(),
            arms: vec![ArmInfo {
                name: "left_leader".into(),
                role: "leader".into(),
                side: "left".into(),
                interface: "can0".into(),
                fd: true,
                motor_names: vec!["j1".into(), "j2".into()],
                motor_types: vec!["DM8009".into(), "DM8009".into()],
                position_limit_rad: vec![12.5, 12.5],
                velocity_limit_rad_s: vec![45.0, 45.0],
                torque_limit_nm: vec![54.0, 54.0],
                kp: vec![240.0, 240.0],
                kd: vec![3.0, 3.0],
                joint_lower_rad: vec![-3.49, -0.17],
                joint_upper_rad: vec![1.4, 3.32],
                command_torque_limit_nm: vec![20.0, 20.0],
            }],
        }),
        visitor.visit(&link),
        visitor.visit(&bus.clone()),
        visitor.visit(&Health {
            header: header(""),
            snapshots_dropped: 3,
            buses: vec![
                bus.clone(),
                BusHealth {
                    arm: "x".into(),
                    motors: vec![],
                    ..bus
                },
            ],
        }),
        visitor.visit(&CanFrame {
            stamp: Time { sec: 1, nanosec: 2 },
            direction: CanFrame::RX,
            id: 0x14,
            flags: 6,
            data: vec![0x14, 0x85, 0x1E, 0x80, 0x07, 0xFF, 0x28, 0x23],
        }),
        visitor.visit(&CanFrames {
            header: header("left_follower"),
            bus: "can3".into(),
            seq: 7,
            frames: vec![
                CanFrame {
                    stamp: Time { sec: 1, nanosec: 2 },
                    direction: CanFrame::TX,
                    id: 0x7FF,
                    flags: 6,
                    data: vec![4, 0, 0xCC, 0, 0, 0, 0, 0],
                },
                CanFrame {
                    stamp: Time { sec: 1, nanosec: 3 },
                    direction: CanFrame::RX,
                    id: 0x20000040,
                    flags: 9,
                    data: vec![0; 8],
                },
            ],
        }),
        visitor.visit(&tele.clone()),
        visitor.visit(&PolicyTelemetry {
            header: header(""),
            chunk_index: 3,
            inference_latency_s: 0.0042,
            arms: vec![
                tele.clone(),
                ArmTelemetry {
                    arm: "left_follower".into(),
                    ..tele
                },
            ],
            error: "IK did not converge".into(),
            task: "pick the red cube".into(),
            tasks: vec!["pick the red cube".into(), "hand the cube over".into()],
            last_request_id: 9,
            last_request_reason: "task `fold` is not one the checkpoint knows".into(),
        }),
        visitor.visit(&PolicyTask {
            header: header("console"),
            request_id: 9,
            task: "hand the cube over".into(),
            requester: "console".into(),
        }),
        visitor.visit(&CompressedImage {
            header: header("scene_optical"),
            format: "jpeg".into(),
            data: vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x10, 0xFF, 0xD9],
        }),
        visitor.visit(&CameraInfo {
            header: header("left_wrist_optical"),
            height: 480,
            width: 640,
            distortion_model: "plumb_bob".into(),
            d: vec![0.01, -0.02, 0.0, 0.0, 0.001],
            k: [500.0, 0.0, 319.5, 0.0, 501.0, 239.5, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [500.0, 0.0, 319.5, 0.0, 0.0, 501.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 1,
            roi: RegionOfInterest {
                x_offset: 2,
                y_offset: 3,
                height: 100,
                width: 200,
                do_rectify: true,
            },
        }),
        visitor.visit(&CameraStatus {
            header: header("scene"),
            seq: 12,
            camera: "scene".into(),
            source: "/dev/video0".into(),
            width: 640,
            height: 480,
            rate_hz: 30.0,
            frames_captured: 360,
            frames_dropped: 2,
            frames_published: 358,
            last_frame_seq: 361,
            clock_offset_ns: -1_234_567,
            encode_secs: 0.0042,
        }),
        visitor.visit(&ControllerSnapshot {
            header: header(""),
            format_version: ControllerSnapshot::FORMAT_VERSION,
            cycle: 123_456,
            cycle_started_at_ns: 98_765_432_100,
            time_origin_unix_ns: 1_765_000_000_000_000_000,
            time_origin_loop_ns: 12_345,
            mode: ModeState::TELEOP,
            target_mode: ModeState::TELEOP,
            ramp_start_error_rad: 0.25,
            transition_progress: 1.0,
            stop_latched: true,
            latched_stop_reason: "left_follower j4: jump".into(),
            last_request_id: 42,
            last_request_accepted: true,
            last_request_reason: String::new(),
            state_version: 7,
            arms: vec![ControllerArm {
                name: "left_follower".into(),
                hold_rad: [0.1, -0.2, 0.3, 1.2, 0.0, -0.5, 0.25, 0.01],
                has_command: true,
                command_position_rad: [0.5; 8],
                command_velocity_rad_s: [-0.5; 8],
                command_kp: [70.0; 8],
                command_kd: [2.5; 8],
                command_torque_nm: [0.125; 8],
                command_received_at_ns: 98_000_000_000,
                has_target: true,
                target_rad: [0.2; 8],
                sent_rad: [0.1875; 8],
                clear_pending: true,
                feedback_position_rad: [0.05; 8],
                feedback_velocity_rad_s: [-0.0625; 8],
                feedback_valid: true,
                fault: ControllerArm::FAULT_MOTOR,
                fault_motor: 3,
                fault_status: 0x8,
                unmatched_frames: 2,
                motors: vec![
                    ControllerMotor {
                        p_max_rad: 12.5,
                        v_max_rad_s: 8.0,
                        t_max_nm: 28.0,
                        has_state: true,
                        position_rad: 0.75,
                        velocity_rad_s: -1.25,
                        torque_nm: 3.5,
                        temperature_mos_c: 40,
                        temperature_rotor_c: 45,
                        status: 1,
                        received_at_ns: 98_700_000_000,
                        commands_sent: 1000,
                        replies: 998,
                        late_replies: 1,
                        missed: 1,
                        malformed: 0,
                        id_mismatches: 0,
                        has_last_reply: true,
                        last_reply_at_ns: 98_700_000_000,
                        awaiting: false,
                    },
                    ControllerMotor::default(),
                ],
            }],
        }),
        visitor.visit(&FrameTransforms {
            transforms: vec![
                FrameTransform {
                    timestamp: Time {
                        sec: 1_765_000_000,
                        nanosec: 5,
                    },
                    parent_frame_id: "base".into(),
                    child_frame_id: "left_follower/link3".into(),
                    translation: Vector3 {
                        x: 0.1,
                        y: -0.2,
                        z: 0.3,
                    },
                    rotation: Quaternion {
                        x: 0.0,
                        y: 0.0,
                        z: 0.6,
                        w: 0.8,
                    },
                },
                FrameTransform::default(),
            ],
        }),
    ];
}
