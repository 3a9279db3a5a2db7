//! Worked examples produced by the maker's C++ encoder/decoder (Enactic's
//! `openarm_can`, `main` @ 98666042) and its Python bindings (`openarm-can`
//! 1.4.1 on PyPI), reproduced byte for byte.

use openarm_can::codec::{
    self, Command, MitCommand, MotorLimits, MotorStatus, MotorType, RegisterValue, Rid, decode_feedback,
    decode_register_reply,
};
use openarm_can::{CanFrame, FrameFormat};

const FD: FrameFormat = FrameFormat::Fd { brs: true };

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("test vector is hex"))
        .collect()
}

fn frame(cmd: Command, motor: MotorType, id: u16) -> CanFrame {
    codec::encode(&cmd, id, &motor.default_limits(), FD)
}

fn mit(q: f64, dq: f64, kp: f64, kd: f64, tau: f64) -> Command {
    Command::Mit(MitCommand {
        position_rad: q,
        velocity_rad_s: dq,
        kp,
        kd,
        torque_ff_nm: tau,
    })
}

fn assert_frame(f: &CanFrame, id: u32, bytes: &str) {
    assert_eq!(f.id(), id, "{f}");
    assert_eq!(f.data(), hex(bytes).as_slice(), "frame {f}, want {id:03X}#{bytes}");
}

#[test]
fn mit_examples() {
    // Example 1, worked by hand in docs/hardware.md §2.8: q 34078 = 0x851E, dq 0x7FF, kp 0x051, kd 0x333, t 0x7FF.
    assert_frame(
        &frame(mit(0.5, 0.0, 10.0, 1.0, 0.0), MotorType::DM4340, 0x04),
        0x004,
        "85 1E 7F F0 51 33 37 FF",
    );
    assert_frame(
        &frame(mit(0.5, 1.0, 10.0, 1.0, 0.0), MotorType::DM4340, 0x04),
        0x004,
        "85 1E 8C C0 51 33 37 FF",
    );
    // The same with the pre-PR-#146 table (VMAX 8) gives the old bytes.
    let old = MotorLimits {
        p_max_rad: 12.5,
        v_max_rad_s: 8.0,
        t_max_nm: 28.0,
    };
    let f = codec::encode(&mit(0.5, 1.0, 10.0, 1.0, 0.0), 0x04, &old, FD);
    assert_frame(&f, 0x004, "85 1E 8F F0 51 33 37 FF");
    assert_frame(
        &frame(mit(-1.0, 0.5, 240.0, 3.0, 2.5), MotorType::DM8009, 0x01),
        0x001,
        "75 C2 81 67 AD 99 98 5E",
    );
    assert_frame(
        &frame(mit(0.25, -1.0, 24.0, 0.2, -0.3), MotorType::DM4310, 0x07),
        0x007,
        "82 8E 7B B0 C4 0A 37 C2",
    );
    assert_frame(
        &frame(mit(0.0, 0.0, 0.0, 0.0, 0.0), MotorType::DM4340, 0x04),
        0x004,
        "7F FF 7F F0 00 00 07 FF",
    );
    assert_frame(
        &frame(mit(20.0, 100.0, 600.0, 9.0, 50.0), MotorType::DM4310, 0x07),
        0x007,
        "FF FF FF FF FF FF FF FF",
    );
}

#[test]
fn special_and_config_frames() {
    let m = MotorType::DM4340;
    assert_frame(&frame(Command::Enable, m, 4), 0x004, "FF FF FF FF FF FF FF FC");
    assert_frame(&frame(Command::Disable, m, 4), 0x004, "FF FF FF FF FF FF FF FD");
    assert_frame(&frame(Command::SetZero, m, 4), 0x004, "FF FF FF FF FF FF FF FE");
    assert_frame(&frame(Command::ClearError, m, 4), 0x004, "FF FF FF FF FF FF FF FB");
    assert_frame(&frame(Command::Refresh, m, 4), 0x7FF, "04 00 CC 00 00 00 00 00");
    assert_frame(
        &frame(Command::ReadRegister(Rid::MST_ID), m, 4),
        0x7FF,
        "04 00 33 07 00 00 00 00",
    );
    assert_frame(
        &frame(Command::ReadRegister(Rid::VMAX), m, 4),
        0x7FF,
        "04 00 33 16 00 00 00 00",
    );
    assert_frame(
        &frame(Command::WriteRegister(Rid::CTRL_MODE, RegisterValue::U32(1)), m, 4),
        0x7FF,
        "04 00 55 0A 01 00 00 00",
    );
    assert_frame(
        &frame(
            Command::WriteRegister(Rid::CTRL_MODE, RegisterValue::U32(4)),
            MotorType::DM4310,
            8,
        ),
        0x7FF,
        "08 00 55 0A 04 00 00 00",
    );
    assert_frame(&frame(Command::SaveToFlash, m, 4), 0x7FF, "04 00 AA 00 00 00 00 00");
}

#[test]
fn other_modes() {
    let pv = |q, v| Command::PosVel {
        position_rad: q,
        velocity_rad_s: v,
    };
    assert_frame(
        &frame(pv(1.0, 2.0), MotorType::DM4310, 0x07),
        0x107,
        "00 00 80 3F 00 00 00 40",
    );
    assert_frame(
        &frame(pv(-0.25, 1.5), MotorType::DM8009, 0x02),
        0x102,
        "00 00 80 BE 00 00 C0 3F",
    );
    let f = frame(Command::Vel { velocity_rad_s: 1.5 }, MotorType::DM4340, 0x04);
    assert_frame(&f, 0x204, "00 00 C0 3F");
    assert_eq!(f.data().len(), 4, "VEL has a 4-byte payload");
    let pf = Command::PosForce {
        position_rad: -0.5,
        velocity_rad_s: 5.0,
        current_pu: 0.5,
    };
    assert_frame(&frame(pf, MotorType::DM4310, 0x08), 0x308, "00 00 00 BF F4 01 88 13");
}

fn assert_close(got: f64, want: f64, what: &str) {
    assert!((got - want).abs() < 5e-10, "{what}: got {got}, want {want}");
}

#[test]
fn decoder_outputs() {
    let fb = decode_feedback(&hex("14 85 1E 80 07 FF 28 23"), &MotorType::DM4340.default_limits()).unwrap();
    assert_eq!((fb.id_nibble, fb.status), (4, MotorStatus::Enabled));
    assert_close(fb.position_rad, 0.499923705, "q");
    assert_close(fb.velocity_rad_s, 0.002442002, "dq");
    assert_close(fb.torque_nm, -0.006837607, "tau");
    assert_eq!((fb.temperature_mos_c, fb.temperature_rotor_c), (40, 35));

    let fb = decode_feedback(&hex("A1 7A E1 80 08 00 2D 31"), &MotorType::DM8009.default_limits()).unwrap();
    assert_eq!((fb.id_nibble, fb.status), (1, MotorStatus::OverCurrent));
    assert!(fb.status.is_fault());
    assert_close(fb.position_rad, -0.499923705, "q");
    assert_close(fb.velocity_rad_s, 0.010989011, "dq");
    assert_close(fb.torque_nm, 0.013186813, "tau");
    assert_eq!((fb.temperature_mos_c, fb.temperature_rotor_c), (45, 49));

    let fb = decode_feedback(&hex("07 FF FF FF F0 00 19 1A"), &MotorType::DM4310.default_limits()).unwrap();
    assert_eq!((fb.id_nibble, fb.status), (7, MotorStatus::Disabled));
    assert_close(fb.position_rad, 12.5, "q");
    assert_close(fb.velocity_rad_s, 30.0, "dq");
    assert_close(fb.torque_nm, -10.0, "tau");

    let r = decode_register_reply(&hex("04 00 33 07 14 00 00 00")).unwrap();
    assert_eq!((r.esc_id, r.rid, r.value), (4, Rid::MST_ID, RegisterValue::U32(20)));
    let r = decode_register_reply(&hex("04 00 33 15 00 00 48 41")).unwrap();
    assert_eq!((r.rid, r.value), (Rid::PMAX, RegisterValue::F32(12.5)));

    // A frame a user captured (enactic/openarm_can#20), decoded as DM4310.
    let fb = decode_feedback(&hex("11 83 27 7F F7 FF 00 00"), &MotorType::DM4310.default_limits()).unwrap();
    assert_eq!((fb.id_nibble, fb.status), (1, MotorStatus::Enabled));
    assert!((fb.position_rad - 0.30804).abs() < 5e-6);
    assert!((fb.velocity_rad_s - -0.00733).abs() < 5e-6);
    assert!((fb.torque_nm - -0.00244).abs() < 5e-6);
}

#[test]
fn bad_payloads_are_errors() {
    let l = MotorType::DM4310.default_limits();
    let err = decode_feedback(&hex("11 83 27 7F F7"), &l).unwrap_err();
    assert_eq!(err.to_string(), "payload has 5 bytes, a state feedback frame needs 8");
    assert!(decode_register_reply(&hex("04 00 99 07 14 00 00 00")).is_err());
    assert!(decode_register_reply(&[]).is_err());
}

#[test]
fn status_table() {
    let table = [
        (0x0, "disabled", false),
        (0x1, "enabled", false),
        (0x8, "over-voltage", true),
        (0x9, "under-voltage", true),
        (0xA, "over-current", true),
        (0xB, "MOSFET over-temperature", true),
        (0xC, "coil over-temperature", true),
        (0xD, "communication lost", true),
        (0xE, "overload", true),
    ];
    for (code, name, fault) in table {
        let s = MotorStatus::from_code(code);
        assert_eq!((s.code(), s.describe(), s.is_fault()), (code, name, fault));
    }
    assert_eq!(MotorStatus::from_code(0x3), MotorStatus::Unknown(3));
}

#[test]
fn dm4340_uses_vmax_10_and_register_types() {
    assert_eq!(MotorType::DM4340.default_limits().v_max_rad_s, 10.0);
    for rid in [7, 8, 9, 10, 13, 14, 15, 16, 35, 36] {
        assert!(Rid(rid).is_u32(), "RID {rid}");
    }
    for rid in [0, 1, 6, 11, 12, 17, 21, 22, 23, 34, 50, 80, 81] {
        assert!(!Rid(rid).is_u32(), "RID {rid}");
    }
}

/// The wire contract's status codes (`openarm_msgs::motor_status`, what
/// clients read in `ArmState.status`) agree with the driver's decoding of
/// every nibble, and the node's "no feedback" code is no motor code.
#[test]
fn the_contract_status_codes_agree_with_the_driver() {
    use openarm_can::MotorStatus;
    use openarm_msgs::motor_status as wire;
    for code in 0u8..=0x0F {
        let status = MotorStatus::from_code(code);
        assert_eq!(status.code(), code);
        assert_eq!(wire::is_fault(code), status.is_fault(), "code {code:#x}");
        assert_eq!(wire::describe(code), status.describe(), "code {code:#x}");
    }
    for (wire_code, status) in [
        (wire::DISABLED, MotorStatus::Disabled),
        (wire::ENABLED, MotorStatus::Enabled),
        (wire::OVER_VOLTAGE, MotorStatus::OverVoltage),
        (wire::UNDER_VOLTAGE, MotorStatus::UnderVoltage),
        (wire::OVER_CURRENT, MotorStatus::OverCurrent),
        (wire::MOS_OVER_TEMPERATURE, MotorStatus::MosOverTemperature),
        (wire::COIL_OVER_TEMPERATURE, MotorStatus::CoilOverTemperature),
        (wire::COMMUNICATION_LOST, MotorStatus::CommunicationLost),
        (wire::OVERLOAD, MotorStatus::Overload),
    ] {
        assert_eq!(status.code(), wire_code, "{status:?}");
    }
    // The contract's named fault range is exactly the driver's named faults.
    for code in 0u8..=0x0F {
        let named_fault = (wire::FIRST_FAULT..=wire::LAST_FAULT).contains(&code);
        let driver_named_fault = !matches!(MotorStatus::from_code(code), MotorStatus::Unknown(_)) && code >= 8;
        assert_eq!(named_fault, driver_named_fault, "code {code:#x}");
    }
    // 0xFF is the node's own: no feedback yet, not a fault.
    assert!(!wire::is_fault(wire::NO_FEEDBACK));
    assert_eq!(wire::describe(wire::NO_FEEDBACK), "no feedback yet");
}
