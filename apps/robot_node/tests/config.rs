//! The configuration file: the shipped default parses, mistakes are named.

use robot_node::config::{DEFAULT_CONFIG, RobotConfig, Role};

fn with(replace: &str, by: &str) -> String {
    let text = robot_node::config::DEFAULT_CONFIG;
    assert!(text.contains(replace), "{replace}");
    text.replacen(replace, by, 1)
}

fn err(text: &str) -> String {
    match RobotConfig::from_toml(text) {
        Ok(_) => panic!("accepted a broken configuration"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_default_describes_four_arms() {
    let c = RobotConfig::default_config();
    assert_eq!(c.bus.len(), 4);
    assert_eq!(c.bus.iter().filter(|b| b.role == Role::Leader).count(), 2);
    assert_eq!(c.rate_hz, 1000.0);
    assert_eq!(c.bus[0].motor_map().unwrap()[3].send_id, 4);
}

#[test]
fn mistakes_are_named() {
    assert!(err(&with("rate_hz = 1000.0", "rate_hz = 1000.0\nrate = 5")).contains("unknown field `rate`"));
    assert!(err(&with("rate_hz = 1000.0", "rate_hz = 5.0")).contains("rate_hz = 5: must be within 10..2000"));
    assert!(err(&with("robot = \"openarm\"", "robot = \"lab/1\"")).contains("not a valid Zenoh key chunk"));
    // The frame tree can go no faster than the states it is built from.
    let fast_tf = with("publish_divisor = 1", "publish_divisor = 100");
    RobotConfig::from_toml(&fast_tf).expect("10 Hz of states carry a 10 Hz tree");
    let too_fast =
        with("tf_rate_hz = 10.0", "tf_rate_hz = 20.0").replacen("publish_divisor = 1", "publish_divisor = 100", 1);
    assert!(err(&too_fast).contains("tf_rate_hz = 20: must be in [0, rate_hz / publish_divisor = 10]"));
    assert!(err(&with("tf_rate_hz = 10.0", "tf_rate_hz = -1.0")).contains("tf_rate_hz = -1"));
    let off = RobotConfig::from_toml(&with("tf_rate_hz = 10.0", "tf_rate_hz = 0.0")).expect("0 turns it off");
    assert_eq!(off.tf_rate_hz, 0.0);
    // A file from before the key: 10 Hz.
    let before = RobotConfig::from_toml(&with("tf_rate_hz = 10.0\n", "")).expect("the key is optional");
    assert_eq!(before.tf_rate_hz, 10.0);
    assert!(err(&with("model = \"v10\"", "model = \"v3\"")).contains("expected \"v10\" or \"v20\""));
    assert!(
        err(&with(
            "name = \"left_leader\"\ninterface",
            "name = \"right_leader\"\ninterface"
        ))
        .contains("used twice")
    );
    assert!(
        err(&with(
            "role = \"leader\"\nside = \"left\"",
            "role = \"leader\"\nside = \"right\""
        ))
        .contains("two buses are the Right Leader arm")
    );
    assert!(err(&with("kp = [240.0,", "kp = [640.0,")).contains("kp must be 0..500"));
    assert!(err(&with("role = \"leader\"", "role = \"boss\"")).contains("unknown variant `boss`"));
    let bad_map = with(
        "side = \"right\"\n# Optional",
        "side = \"right\"\nmotors = [{ type = \"DM9999\", send_id = 1, recv_id = 17 }]\n# Optional",
    );
    assert!(err(&bad_map).contains("motors must list 8 motors"), "{}", err(&bad_map));
}

#[test]
fn safety_times_and_steps_must_be_finite_and_positive() {
    // Each of these becomes a Duration or a per-cycle bound in the loop:
    // infinity, NaN, zero or a negative value is a configuration error with
    // the key's name, not a panic when the node starts.
    for (key, good) in [
        ("command_timeout_ms", "50.0"),
        ("stale_motor_ms", "20.0"),
        ("remote_stale_ms", "100.0"),
    ] {
        for bad in ["inf", "nan", "0.0", "-5.0", "1e9"] {
            let e = err(&with(&format!("{key} = {good}"), &format!("{key} = {bad}")));
            assert!(e.contains(&format!("safety: {key} = ")), "{key} = {bad}: {e}");
            assert!(e.contains("(0, 60000]"), "{key} = {bad}: {e}");
        }
    }
    for (key, good) in [
        ("max_step_rad", "0.2"),
        ("ramp_speed_rad_s", "0.5"),
        ("align_tolerance_rad", "0.02"),
    ] {
        for bad in ["inf", "nan", "0.0", "-1.0"] {
            let e = err(&with(&format!("{key} = {good}"), &format!("{key} = {bad}")));
            assert!(e.contains(&format!("safety: {key} = ")), "{key} = {bad}: {e}");
        }
    }
}

#[test]
fn safety_caps_and_limits_are_checked_and_have_defaults() {
    // Every new cap is in the shipped file, so a config written before it
    // existed (the keys removed) still parses, to the same values.
    let shipped = RobotConfig::from_toml(DEFAULT_CONFIG).unwrap();
    let mut old = String::new();
    for line in DEFAULT_CONFIG.lines() {
        if !["leader_torque_limit_nm =", "kp_max =", "kd_max ="]
            .iter()
            .any(|k| line.starts_with(k))
        {
            old.push_str(line);
            old.push('\n');
        }
    }
    assert_eq!(RobotConfig::from_toml(&old).unwrap().safety, shipped.safety);
    let leader = "leader_torque_limit_nm = [20.0, 20.0, 10.0, 10.0, 3.0, 3.0, 3.0, 3.0]";
    for bad in ["nan", "inf", "0.0", "-1.0"] {
        let e = err(&with(
            leader,
            &format!("leader_torque_limit_nm = [20.0, 20.0, {bad}, 10.0, 3.0, 3.0, 3.0, 3.0]"),
        ));
        assert!(e.contains("safety: leader_torque_limit_nm[2]"), "{bad}: {e}");
    }
    let e = err(&with(
        "torque_limit_nm = [30.0, 30.0, 20.0, 20.0, 5.0, 5.0, 5.0, 5.0]",
        "torque_limit_nm = [30.0, 30.0, 20.0, 20.0, 5.0, 5.0, 5.0, nan]",
    ));
    assert!(e.contains("safety: torque_limit_nm[7]"), "{e}");
    // A gain above its cap is refused with both named.
    let e = err(&with(
        "kp_max = [300.0, 300.0, 300.0, 300.0, 50.0, 50.0, 50.0, 50.0]",
        "kp_max = [300.0, 200.0, 300.0, 300.0, 50.0, 50.0, 50.0, 50.0]",
    ));
    assert!(e.contains("gains.kp[1] = 240 is above safety.kp_max[1] = 200"), "{e}");
    let e = err(&with(
        "kd_max = [5.0, 5.0, 5.0, 5.0, 1.0, 1.0, 1.0, 1.0]",
        "kd_max = [5.0, 5.0, 5.0, 9.0, 1.0, 1.0, 1.0, 1.0]",
    ));
    assert!(e.contains("kd_max[3] = 9"), "{e}");
    let e = err(&with(
        "gripper_limits_rad = [-1.0472, 0.0]",
        "gripper_limits_rad = [0.0, -1.0]",
    ));
    assert!(e.contains("gripper_limits_rad"), "{e}");
}
