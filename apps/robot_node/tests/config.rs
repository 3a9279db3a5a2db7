//! The configuration file: the shipped default parses, mistakes are named.

use robot_node::config::{RobotConfig, Role};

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
