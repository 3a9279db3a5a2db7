//! Golden bytes, laid out by hand from the CDR rules (XCDR1 LE: each
//! primitive aligned to its size from the start of the payload, strings as
//! u32 length incl. NUL + bytes + NUL, sequences as u32 count + elements,
//! fixed arrays without a count). The padding counts are written out
//! explicitly, computed in the comments, not by the code under test.

use openarm_msgs::*;

/// A hand assembler: every byte and every pad is spelled out by the test.
#[derive(Default)]
struct Bytes(Vec<u8>);

impl Bytes {
    fn new() -> Self {
        Bytes(CDR_LE_HEADER.to_vec())
    }
    fn pad(mut self, n: usize) -> Self {
        self.0.extend(std::iter::repeat_n(0u8, n));
        self
    }
    fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }
    fn u32(mut self, v: u32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn i32(mut self, v: i32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn i64(mut self, v: i64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u64(mut self, v: u64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f64(mut self, v: f64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// u32 length (incl. NUL), bytes, NUL — no alignment, pad before it yourself.
    fn str(self, s: &str) -> Self {
        let mut b = self.u32(s.len() as u32 + 1);
        b.0.extend_from_slice(s.as_bytes());
        b.u8(0)
    }
}

fn check<M: Message + PartialEq + std::fmt::Debug>(msg: &M, want: Bytes) {
    let got = encode(msg);
    assert_eq!(got, want.0, "{}: encoded bytes differ", M::TYPE_NAME);
    let decoded = decode::<M>(&want.0).unwrap_or_else(|e| panic!("{}: {e}", M::TYPE_NAME));
    assert_eq!(&decoded, msg, "{}: decode", M::TYPE_NAME);
}

fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
    Header {
        stamp: Time { sec, nanosec },
        frame_id: frame.into(),
    }
}

#[test]
fn time() {
    // 500 000 000 = 0x1DCD6500.
    let b = Bytes::new().i32(1).u32(500_000_000);
    assert_eq!(&b.0[4..], &[1, 0, 0, 0, 0x00, 0x65, 0xCD, 0x1D]);
    check(
        &Time {
            sec: 1,
            nanosec: 500_000_000,
        },
        b,
    );
}

#[test]
fn header_bytes() {
    check(&header(2, 3, "ab"), Bytes::new().i32(2).u32(3).str("ab"));
}

#[test]
fn mode_request() {
    // stamp 0..8, frame_id "" 8..13, pad 3, request_id 16..24, mode 24,
    // pad 3, requester "ui" 28..35.
    let msg = ModeRequest {
        header: header(1, 0, ""),
        request_id: 7,
        mode: ModeRequest::TELEOP,
        requester: "ui".into(),
    };
    check(
        &msg,
        Bytes::new().i32(1).u32(0).str("").pad(3).u64(7).u8(2).pad(3).str("ui"),
    );
}

#[test]
fn mode_state() {
    // stamp 0..8, "" 8..13, mode 13, target 14, pad 1, progress 16..24,
    // id 24..32, accepted 32, pad 3, reason "no" 36..43.
    let msg = ModeState {
        header: header(0, 0, ""),
        mode: 1,
        target_mode: 2,
        transition_progress: 0.5,
        last_request_id: 9,
        last_request_accepted: true,
        last_request_reason: "no".into(),
        cycle: 77,
    };
    // ... reason ends at 43, pad 5, cycle 48..56.
    check(
        &msg,
        Bytes::new()
            .i32(0)
            .u32(0)
            .str("")
            .u8(1)
            .u8(2)
            .pad(1)
            .f64(0.5)
            .u64(9)
            .u8(1)
            .pad(3)
            .str("no")
            .pad(5)
            .u64(77),
    );
}

#[test]
fn arm_state() {
    // stamp 0..8, "l" 8..14, pad 2, seq 16..24, name: count 24..28, "j1"
    // 28..35, pad 1, position: count 36..40, 1.0 40..48, velocity: count
    // 48..52, pad 4, -1.0 56..64, effort: count 64..68, pad 4, 0.25 72..80,
    // mos: count 80..84, 40 at 84, pad 3, rotor: count 88..92, 35 at 92,
    // pad 3, status: count 96..100, 1 at 100, pad 3, received_at: count
    // 104..108, Time 108..116.
    let msg = ArmState {
        header: header(5, 6, "l"),
        seq: 1,
        name: vec!["j1".into()],
        position: vec![1.0],
        velocity: vec![-1.0],
        effort: vec![0.25],
        temperature_mos_c: vec![40],
        temperature_rotor_c: vec![35],
        status: vec![1],
        received_at: vec![Time { sec: 5, nanosec: 6 }],
    };
    let want = Bytes::new()
        .i32(5)
        .u32(6)
        .str("l")
        .pad(2)
        .u64(1)
        .u32(1)
        .str("j1")
        .pad(1)
        .u32(1)
        .f64(1.0)
        .u32(1)
        .pad(4)
        .f64(-1.0)
        .u32(1)
        .pad(4)
        .f64(0.25)
        .u32(1)
        .u8(40)
        .pad(3)
        .u32(1)
        .u8(35)
        .pad(3)
        .u32(1)
        .u8(1)
        .pad(3)
        .u32(1)
        .i32(5)
        .u32(6);
    assert_eq!(want.0.len(), 4 + 116);
    check(&msg, want);
}

#[test]
fn can_frames() {
    // stamp 0..8, "" 8..13, pad 3, bus "b" 16..22, pad 2, seq 24..32,
    // frames count 32..36, frame: stamp 36..44, direction 44, pad 3, id
    // 48..52, flags 52, pad 3, data count 56..60, 0xCC at 60.
    let msg = CanFrames {
        header: header(0, 0, ""),
        bus: "b".into(),
        seq: 3,
        frames: vec![CanFrame {
            stamp: Time { sec: 1, nanosec: 2 },
            direction: CanFrame::TX,
            id: 0x7FF,
            flags: CanFrame::FLAG_FD | CanFrame::FLAG_BRS,
            data: vec![0xCC],
        }],
    };
    let want = Bytes::new()
        .i32(0)
        .u32(0)
        .str("")
        .pad(3)
        .str("b")
        .pad(2)
        .u64(3)
        .u32(1)
        .i32(1)
        .u32(2)
        .u8(1)
        .pad(3)
        .u32(0x7FF)
        .u8(6)
        .pad(3)
        .u32(1)
        .u8(0xCC);
    check(&msg, want);
}

#[test]
fn arm_telemetry_fixed_arrays_have_no_count() {
    // "r" 0..6, pad 2, 9 f64 8..80, 16 f64 80..208, 16 f64 208..336, axis 336.
    let mut tg = [0.0; 16];
    tg[3] = 1.0;
    let msg = ArmTelemetry {
        arm: "r".into(),
        frame_rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        translation_gates: tg,
        rotation_gates: [0.0; 16],
        dominant_axis: 2,
    };
    let mut want = Bytes::new().str("r").pad(2);
    for v in msg.frame_rotation.iter().chain(tg.iter()).chain([0.0; 16].iter()) {
        want = want.f64(*v);
    }
    let want = want.u8(2);
    assert_eq!(want.0.len(), 4 + 337);
    check(&msg, want);
}

#[test]
fn motor_link() {
    // "j4" 0..7, pad 1, four u64 8..40, miss_rate 40..48, stale 48.
    let msg = MotorLink {
        name: "j4".into(),
        commands_sent: 10,
        replies: 9,
        late_replies: 1,
        missed: 1,
        miss_rate: 0.1,
        stale: false,
    };
    check(
        &msg,
        Bytes::new()
            .str("j4")
            .pad(1)
            .u64(10)
            .u64(9)
            .u64(1)
            .u64(1)
            .f64(0.1)
            .u8(0),
    );
}

#[test]
fn joint_state_standard_type() {
    // stamp 0..8, "" 8..13, pad 3, name count 16..20, position count
    // 20..24, one f64: 24..32 (aligned), velocity count 32..36, effort
    // count 36..40.
    let msg = JointState {
        header: header(0, 0, ""),
        name: vec![],
        position: vec![2.0],
        velocity: vec![],
        effort: vec![],
    };
    check(
        &msg,
        Bytes::new()
            .i32(0)
            .u32(0)
            .str("")
            .pad(3)
            .u32(0)
            .u32(1)
            .f64(2.0)
            .u32(0)
            .u32(0),
    );
}

#[test]
fn joint_command() {
    // stamp 0..8, "r" 8..14, pad 2, seq 16..24, name: count 24..28 (0),
    // position count 28..32 (1), 0.5 at 32..40, velocity count 40..44 (0),
    // kp count 44..48 (1), 240.0 48..56, kd count 56..60 (1), pad 4,
    // 3.0 64..72, effort count 72..76 (0).
    let msg = JointCommand {
        header: header(0, 0, "r"),
        seq: 2,
        name: vec![],
        position: vec![0.5],
        velocity: vec![],
        kp: vec![240.0],
        kd: vec![3.0],
        effort: vec![],
    };
    let want = Bytes::new()
        .i32(0)
        .u32(0)
        .str("r")
        .pad(2)
        .u64(2)
        .u32(0)
        .u32(1)
        .f64(0.5)
        .u32(0)
        .u32(1)
        .f64(240.0)
        .u32(1)
        .pad(4)
        .f64(3.0)
        .u32(0);
    check(&msg, want);
}

#[test]
fn can_frame_alone() {
    // stamp 0..8, direction 8, pad 3, id 12..16, flags 16, pad 3, data count 20..24, 2 bytes.
    let msg = CanFrame {
        stamp: Time { sec: 3, nanosec: 4 },
        direction: CanFrame::RX,
        id: 0x11,
        flags: 0,
        data: vec![0xAB, 0xCD],
    };
    check(
        &msg,
        Bytes::new()
            .i32(3)
            .u32(4)
            .u8(0)
            .pad(3)
            .u32(0x11)
            .u8(0)
            .pad(3)
            .u32(2)
            .u8(0xAB)
            .u8(0xCD),
    );
}

#[test]
fn health_and_bus_health() {
    // Health: stamp 0..8, "" 8..13, pad 3, snapshots_dropped 16..24, buses
    // count 24..28, BusHealth: arm "a" 28..34, pad 2, interface "c" 36..42,
    // pad 6 (u64 aligns to 48): cycles 48..56, overruns 56..64, p50 64..72,
    // p99 72..80, max 80..88, bus_state 88, pad 7, sent 96..104, received
    // 104..112, errors 112..120, unmatched 120..128, motors count 128..132
    // (0), faults count 132..136 (1), "x" 136..142.
    let bus = BusHealth {
        arm: "a".into(),
        interface: "c".into(),
        cycles: 1,
        overruns: 2,
        period_p50_us: 1000.0,
        period_p99_us: 1100.0,
        period_max_us: 1500.0,
        bus_state: 3,
        frames_sent: 4,
        frames_received: 5,
        error_frames: 6,
        unmatched_frames: 7,
        motors: vec![],
        faults: vec!["x".into()],
    };
    let msg = Health {
        header: header(0, 0, ""),
        snapshots_dropped: 9,
        buses: vec![bus],
    };
    let want = Bytes::new()
        .i32(0)
        .u32(0)
        .str("")
        .pad(3)
        .u64(9)
        .u32(1)
        .str("a")
        .pad(2)
        .str("c")
        .pad(6)
        .u64(1)
        .u64(2)
        .f64(1000.0)
        .f64(1100.0)
        .f64(1500.0)
        .u8(3)
        .pad(7)
        .u64(4)
        .u64(5)
        .u64(6)
        .u64(7)
        .u32(0)
        .u32(1)
        .str("x");
    check(&msg, want);
}

#[test]
fn policy_telemetry() {
    // stamp 0..8, "" 8..13, pad 3, chunk 16..24, latency 24..32, arms
    // count 32..36 (0), error "ik" 36..43, pad 1, task "a" 44..50, pad 2,
    // tasks count 52..56, "a" 56..62, "bc" 64..71 (pad 2 between), pad 1,
    // last id 72..80, reason "" 80..85.
    let msg = PolicyTelemetry {
        header: header(0, 0, ""),
        chunk_index: 5,
        inference_latency_s: 0.004,
        arms: vec![],
        error: "ik".into(),
        task: "a".into(),
        tasks: vec!["a".into(), "bc".into()],
        last_request_id: 7,
        last_request_reason: String::new(),
    };
    check(
        &msg,
        Bytes::new()
            .i32(0)
            .u32(0)
            .str("")
            .pad(3)
            .u64(5)
            .f64(0.004)
            .u32(0)
            .str("ik")
            .pad(1)
            .str("a")
            .pad(2)
            .u32(2)
            .str("a")
            .pad(2)
            .str("bc")
            .pad(1)
            .u64(7)
            .str(""),
    );
}

#[test]
fn policy_task() {
    // stamp 0..8, "" 8..13, pad 3, id 16..24, "t" 24..30, pad 2, "c" 32..38.
    let msg = PolicyTask {
        header: header(0, 0, ""),
        request_id: 2,
        task: "t".into(),
        requester: "c".into(),
    };
    check(
        &msg,
        Bytes::new()
            .i32(0)
            .u32(0)
            .str("")
            .pad(3)
            .u64(2)
            .str("t")
            .pad(2)
            .str("c"),
    );
}

#[test]
fn scene_state() {
    // stamp 0..8, "w" 8..14, pad 2, seq 16..24, "t" 24..30, pad 2,
    // name count 32..36, "a" 36..42, pad 2, position count 44..48,
    // 3 × f64 48..72, orientation count 72..76, pad 4, 4 × f64 80..112,
    // held_by count 112..116, "" 116..121.
    let msg = SceneState {
        header: header(1, 2, "w"),
        seq: 9,
        task: "t".into(),
        name: vec!["a".into()],
        position_m: vec![0.5, -0.25, 1.0],
        orientation_xyzw: vec![0.0, 0.0, 0.0, 1.0],
        held_by: vec![String::new()],
    };
    check(
        &msg,
        Bytes::new()
            .i32(1)
            .u32(2)
            .str("w")
            .pad(2)
            .u64(9)
            .str("t")
            .pad(2)
            .u32(1)
            .str("a")
            .pad(2)
            .u32(3)
            .f64(0.5)
            .f64(-0.25)
            .f64(1.0)
            .u32(4)
            .pad(4)
            .f64(0.0)
            .f64(0.0)
            .f64(0.0)
            .f64(1.0)
            .u32(1)
            .str(""),
    );
}

#[test]
fn episode_command() {
    // stamp 0..8, "" 8..13, pad 3, id 16..24, command 24, pad 3,
    // "t" 28..34, pad 2, "o" 36..42, pad 2, "" 44..49.
    let msg = EpisodeCommand {
        header: header(0, 0, ""),
        request_id: 3,
        command: EpisodeCommand::MARK_FAILURE,
        task: "t".into(),
        operator: "o".into(),
        requester: String::new(),
    };
    check(
        &msg,
        Bytes::new()
            .i32(0)
            .u32(0)
            .str("")
            .pad(3)
            .u64(3)
            .u8(4)
            .pad(3)
            .str("t")
            .pad(2)
            .str("o")
            .pad(2)
            .str(""),
    );
}

#[test]
fn collector_state_with_streams() {
    // stamp 0..8, "" 8..13, pad 3, "d" 16..22, phase 22, pad 1, index 24..32,
    // "" 32..37, pad 3, "ok" 40..47, pad 1, duration 48..56, reset 56..64,
    // episodes 64..72, id 72..80, accepted 80, pad 3, "" 84..89, pad 3,
    // count 92..96; StreamStats: "a" 96..102, pad 2, 5 × 8 bytes 104..144;
    // the exposure (schema 7), 5 × 8 bytes 144..184.
    let msg = CollectorState {
        header: header(1, 2, ""),
        dataset: "d".into(),
        phase: CollectorState::RESETTING,
        episode_index: -1,
        task: String::new(),
        label: "ok".into(),
        episode_duration_s: 1.5,
        reset_remaining_s: 2.5,
        episodes_in_dataset: 7,
        last_request_id: 8,
        last_request_accepted: true,
        last_request_reason: String::new(),
        streams: vec![StreamStats {
            topic: "a".into(),
            messages: 10,
            gaps: 1,
            missing: 2,
            rate_hz: 1000.0,
            largest_interval_s: 0.25,
        }],
        unsaved_s: 0.5,
        max_unsaved_s: 1.0,
        unsynced_s: -1.0,
        max_unsynced_s: -1.0,
        loss_bound_s: 1.25,
    };
    check(
        &msg,
        Bytes::new()
            .i32(1)
            .u32(2)
            .str("")
            .pad(3)
            .str("d")
            .u8(2)
            .pad(1)
            .i64(-1)
            .str("")
            .pad(3)
            .str("ok")
            .pad(1)
            .f64(1.5)
            .f64(2.5)
            .u64(7)
            .u64(8)
            .u8(1)
            .pad(3)
            .str("")
            .pad(3)
            .u32(1)
            .str("a")
            .pad(2)
            .u64(10)
            .u64(1)
            .u64(2)
            .f64(1000.0)
            .f64(0.25)
            .f64(0.5)
            .f64(1.0)
            .f64(-1.0)
            .f64(-1.0)
            .f64(1.25),
    );
}

#[test]
fn node_info_with_arm() {
    // stamp 0..8, "" 8..13, pad 3, "r" 16..22, pad 2, "v" 24..30, pad 2,
    // schema 32..36, pad 4, rate 40..48, divisor 48..52, "m" 52..58, pad 2,
    // "" 60..65, pad 3, count 68..72; ArmInfo: "n" 72..78, pad 2, "" 80..85,
    // pad 3, "" 88..93, pad 3, "" 96..101, fd 101, pad 2, names count
    // 104..108, "j1" 108..115, pad 1, types count 116..120, pmax count
    // 120..124, pad 4, 128..136, vmax count 136..140, tmax count 140..144,
    // 144..152.
    let msg = NodeInfo {
        header: header(0, 0, ""),
        robot: "r".into(),
        software_version: "v".into(),
        schema_version: 1,
        rate_hz: 1000.0,
        publish_divisor: 2,
        model: "m".into(),
        config_toml: String::new(),
        arms: vec![ArmInfo {
            name: "n".into(),
            role: String::new(),
            side: String::new(),
            interface: String::new(),
            fd: true,
            motor_names: vec!["j1".into()],
            motor_types: vec![],
            position_limit_rad: vec![12.5],
            velocity_limit_rad_s: vec![],
            torque_limit_nm: vec![54.0],
            kp: vec![240.0],
            kd: vec![],
            joint_lower_rad: vec![],
            joint_upper_rad: vec![],
            command_torque_limit_nm: vec![20.0],
        }],
    };
    check(
        &msg,
        Bytes::new()
            .i32(0)
            .u32(0)
            .str("")
            .pad(3)
            .str("r")
            .pad(2)
            .str("v")
            .pad(2)
            .u32(1)
            .pad(4)
            .f64(1000.0)
            .u32(2)
            .str("m")
            .pad(2)
            .str("")
            .pad(3)
            .u32(1)
            .str("n")
            .pad(2)
            .str("")
            .pad(3)
            .str("")
            .pad(3)
            .str("")
            .u8(1)
            .pad(2)
            .u32(1)
            .str("j1")
            .pad(1)
            .u32(0)
            .u32(1)
            .pad(4)
            .f64(12.5)
            .u32(0)
            .u32(1)
            .f64(54.0)
            // kp count 152..156, pad 4, 160..168; kd, lower, upper counts
            // 168..180; torque count 180..184, 184..192 (aligned already).
            .u32(1)
            .pad(4)
            .f64(240.0)
            .u32(0)
            .u32(0)
            .u32(0)
            .u32(1)
            .f64(20.0),
    );
}

#[test]
fn compressed_image() {
    // stamp 0..8, "c" 8..14, pad 2, "jpeg" 16..25, pad 3,
    // data count 28..32, 3 bytes 32..35 (u8: no alignment, no padding after).
    let msg = CompressedImage {
        header: header(5, 6, "c"),
        format: "jpeg".into(),
        data: vec![0xFF, 0xD8, 0x01],
    };
    check(
        &msg,
        Bytes::new()
            .i32(5)
            .u32(6)
            .str("c")
            .pad(2)
            .str("jpeg")
            .pad(3)
            .u32(3)
            .u8(0xFF)
            .u8(0xD8)
            .u8(0x01),
    );
}

#[test]
fn camera_info() {
    // stamp 0..8, "" 8..13, pad 3, height 16..20, width 20..24,
    // "" 24..29, pad 3, d count 32..36, pad 4, d[0] 40..48,
    // k 9 × f64 48..120, r 120..192, p 12 × f64 192..288 (fixed arrays: no count),
    // binning 288..296, roi: 4 × u32 296..312, do_rectify 312.
    let k = [1.0, 0.0, 2.0, 0.0, 3.0, 4.0, 0.0, 0.0, 1.0];
    let r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let p = [1.0, 0.0, 2.0, 0.5, 0.0, 3.0, 4.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let msg = CameraInfo {
        header: header(0, 0, ""),
        height: 480,
        width: 640,
        distortion_model: String::new(),
        d: vec![0.25],
        k,
        r,
        p,
        binning_x: 1,
        binning_y: 2,
        roi: RegionOfInterest {
            x_offset: 3,
            y_offset: 4,
            height: 5,
            width: 6,
            do_rectify: true,
        },
    };
    let mut b = Bytes::new()
        .i32(0)
        .u32(0)
        .str("")
        .pad(3)
        .u32(480)
        .u32(640)
        .str("")
        .pad(3)
        .u32(1)
        .pad(4)
        .f64(0.25);
    for v in k.iter().chain(&r).chain(&p) {
        b = b.f64(*v);
    }
    let b = b.u32(1).u32(2).u32(3).u32(4).u32(5).u32(6).u8(1);
    check(&msg, b);
}

#[test]
fn frame_transforms() {
    // count 0..4, then one transform: stamp 4..12, "p" 12..18, pad 2,
    // "c" 20..26, pad 6 (f64 at 32), translation 32..56, rotation 56..88.
    let msg = FrameTransforms {
        transforms: vec![FrameTransform {
            timestamp: Time { sec: 3, nanosec: 4 },
            parent_frame_id: "p".into(),
            child_frame_id: "c".into(),
            translation: Vector3 { x: 1.0, y: 2.0, z: 3.0 },
            rotation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            },
        }],
    };
    check(
        &msg,
        Bytes::new()
            .u32(1)
            .i32(3)
            .u32(4)
            .str("p")
            .pad(2)
            .str("c")
            .pad(6)
            .f64(1.0)
            .f64(2.0)
            .f64(3.0)
            .f64(0.0)
            .f64(0.0)
            .f64(0.0)
            .f64(1.0),
    );
}
