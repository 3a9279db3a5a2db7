//! A broken description is refused with a message that names the problem.

use openarm_kinematics::{ModelVersion, RobotModel};

fn v10_text() -> String {
    RobotModel::builtin_description(ModelVersion::V10).to_owned()
}

#[test]
fn unknown_key_is_named() {
    let text = v10_text().replacen(
        "tool_frame = \"hand_tcp\"",
        "tool_frame = \"hand_tcp\"\ntool_frme = \"x\"",
        1,
    );
    let err = RobotModel::from_toml_str(&text).unwrap_err().to_string();
    assert!(err.contains("tool_frme"), "{err}");
}

#[test]
fn missing_joint_is_refused() {
    // Drop the right arm's joint7 block.
    let text = v10_text();
    let start = text.find("name = \"joint7\"").unwrap();
    let block_start = text[..start].rfind("[[arms.joints]]").unwrap();
    let block_end = block_start + text[block_start..].find("[[arms.frames]]").unwrap();
    let broken = format!("{}{}", &text[..block_start], &text[block_end..]);
    let err = RobotModel::from_toml_str(&broken).unwrap_err().to_string();
    assert!(err.contains("right arm has 6 joints, expected 7"), "{err}");
}

#[test]
fn unknown_tool_frame_is_refused() {
    let text = v10_text().replacen("tool_frame = \"hand_tcp\"", "tool_frame = \"gripper_tip\"", 1);
    let err = RobotModel::from_toml_str(&text).unwrap_err().to_string();
    assert!(err.contains("no frame `gripper_tip`"), "{err}");
}

#[test]
fn unknown_model_version_is_refused() {
    let text = v10_text().replacen("model = \"v10\"", "model = \"v3\"", 1);
    let err = RobotModel::from_toml_str(&text).unwrap_err().to_string();
    assert!(err.contains("unknown model version `v3`"), "{err}");
}

#[test]
fn garbage_is_a_parse_error_not_a_panic() {
    assert!(RobotModel::from_toml_str("model = ").is_err());
    assert!(RobotModel::from_toml_str("").is_err());
}
