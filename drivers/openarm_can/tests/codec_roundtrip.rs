//! Property tests: encode → decode round trips within one LSB, for every
//! motor type, across (and beyond) the range.

use openarm_can::codec::{self, Command, Feedback, MitCommand, MotorStatus, MotorType};
use openarm_can::{CanFrame, FrameFormat};
use proptest::prelude::*;

fn motor_type() -> impl Strategy<Value = MotorType> {
    proptest::sample::select(MotorType::ALL.to_vec())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, rng_seed: proptest::test_runner::RngSeed::Fixed(0x0A12), ..ProptestConfig::default() })]

    #[test]
    fn mit_round_trip_within_one_lsb(
        m in motor_type(), q in -1.2f64..1.2, v in -1.2f64..1.2, kp in -0.1f64..1.1, kd in -0.1f64..1.1, t in -1.2f64..1.2,
    ) {
        let l = m.default_limits();
        let cmd = MitCommand {
            position_rad: q * l.p_max_rad,
            velocity_rad_s: v * l.v_max_rad_s,
            kp: kp * codec::KP_MAX,
            kd: kd * codec::KD_MAX,
            torque_ff_nm: t * l.t_max_nm,
        };
        let frame = codec::encode(&Command::Mit(cmd), 3, &l, FrameFormat::Fd { brs: true });
        let back = match codec::decode_command(&frame, 3, &l) {
            Some(Command::Mit(b)) => b,
            other => panic!("decoded {other:?}"),
        };
        let lsb = |span: f64, bits: u32| span / f64::from((1u32 << bits) - 1);
        let check = |got: f64, want: f64, lo: f64, hi: f64, bits: u32| {
            let want = want.clamp(lo, hi);
            // Truncation: the decoded value is at most one LSB below the input, never above.
            let d = want - got;
            d >= -1e-9 && d <= lsb(hi - lo, bits) + 1e-9
        };
        prop_assert!(check(back.position_rad, cmd.position_rad, -l.p_max_rad, l.p_max_rad, 16));
        prop_assert!(check(back.velocity_rad_s, cmd.velocity_rad_s, -l.v_max_rad_s, l.v_max_rad_s, 12));
        prop_assert!(check(back.kp, cmd.kp, 0.0, codec::KP_MAX, 12));
        prop_assert!(check(back.kd, cmd.kd, 0.0, codec::KD_MAX, 12));
        prop_assert!(check(back.torque_ff_nm, cmd.torque_ff_nm, -l.t_max_nm, l.t_max_nm, 12));
    }

    #[test]
    fn feedback_round_trip_within_one_lsb(
        m in motor_type(), q in -1.0f64..1.0, v in -1.0f64..1.0, t in -1.0f64..1.0, code in 0u8..16, id in 0u8..16, tm in 0u8..=255, tr in 0u8..=255,
    ) {
        let l = m.default_limits();
        let fb = Feedback {
            id_nibble: id,
            status: MotorStatus::from_code(code),
            position_rad: q * l.p_max_rad,
            velocity_rad_s: v * l.v_max_rad_s,
            torque_nm: t * l.t_max_nm,
            temperature_mos_c: tm,
            temperature_rotor_c: tr,
        };
        let back = codec::decode_feedback(&codec::encode_feedback(&fb, &l), &l).unwrap();
        prop_assert_eq!((back.id_nibble, back.status, back.temperature_mos_c, back.temperature_rotor_c), (id, fb.status, tm, tr));
        prop_assert!((back.position_rad - fb.position_rad).abs() <= 2.0 * l.p_max_rad / 65535.0 + 1e-9);
        prop_assert!((back.velocity_rad_s - fb.velocity_rad_s).abs() <= 2.0 * l.v_max_rad_s / 4095.0 + 1e-9);
        prop_assert!((back.torque_nm - fb.torque_nm).abs() <= 2.0 * l.t_max_nm / 4095.0 + 1e-9);
    }

    #[test]
    fn decoders_never_panic_on_garbage(data in proptest::collection::vec(any::<u8>(), 0..=8), id in 0u32..0x800) {
        let l = MotorType::DM4310.default_limits();
        codec::decode_feedback(&data, &l).ok();
        codec::decode_register_reply(&data).ok();
        if let Ok(f) = CanFrame::new(id, &data, FrameFormat::Classic) {
            codec::decode_command(&f, 1, &l);
        }
    }
}

/// One rule decides which types a motor's PMAX/VMAX/TMAX registers fit
/// (the driver's start-up check and `openarm-can discover` both use it):
/// the table values as `f32` registers hold them match their own type, and
/// a range off by 1 % matches none.
#[test]
fn register_ranges_match_their_motor_types_at_f32_precision() {
    for m in MotorType::ALL {
        let table = m.default_limits();
        let as_f32 = codec::MotorLimits {
            p_max_rad: f64::from(table.p_max_rad as f32),
            v_max_rad_s: f64::from(table.v_max_rad_s as f32),
            t_max_nm: f64::from(table.t_max_nm as f32),
        };
        assert!(MotorType::matching(&as_f32).contains(&m), "{m}: {as_f32:?}");
        let off = codec::MotorLimits {
            t_max_nm: table.t_max_nm * 1.01,
            ..table
        };
        assert!(!MotorType::matching(&off).contains(&m), "{m}: 1 % off still matches");
    }
}
