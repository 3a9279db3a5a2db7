//! `openarm-node secure init|issue|revoke|list`, and `--secure` refusing
//! what the secure profile cannot use, through the binary.
#![allow(clippy::unwrap_used, reason = "test set-up: a panic is a test failure")]

use std::process::{Command, Output};

fn node(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_openarm-node"))
        .args(args)
        .env_remove("OPENARM_SECURE")
        .output()
        .unwrap()
}

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_lab_is_made_grown_listed_and_revoked_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let lab = dir.path().join("lab");
    let lab_s = lab.to_str().unwrap();
    let out = node(&["--json", "secure", "init", lab_s, "--node-host", "10.1.2.3"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let hosts = json(&out)["node_hosts"].clone();
    assert_eq!(hosts, serde_json::json!(["localhost", "127.0.0.1", "10.1.2.3"]));
    let again = node(&["secure", "init", lab_s]);
    assert_eq!(again.status.code(), Some(1));
    assert!(stderr(&again).contains("already holds a lab CA"), "{}", stderr(&again));

    let out = node(&["--json", "secure", "issue", lab_s, "console", "--role", "operator"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(json(&out)["role"], "operator");
    assert!(lab.join("console/cert.pem").exists() && lab.join("console/key.pem").exists());
    let bad_role = node(&["secure", "issue", lab_s, "x", "--role", "pilot"]);
    assert_eq!(bad_role.status.code(), Some(1));
    assert!(
        stderr(&bad_role).contains("unknown role `pilot`"),
        "{}",
        stderr(&bad_role)
    );

    let out = node(&["--json", "secure", "list", lab_s]);
    let members = json(&out)["member"].clone();
    assert_eq!(members[0]["name"], "console");
    assert_eq!(members[0]["revoked"], false);
    let access = std::fs::read_to_string(lab.join("node/access.toml")).unwrap();
    assert!(access.contains("name = \"console\""), "{access}");

    let out = node(&["secure", "revoke", lab_s, "console"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let access = std::fs::read_to_string(lab.join("node/access.toml")).unwrap();
    assert!(!access.contains("console"), "{access}");
    let out = node(&["--json", "secure", "list", lab_s]);
    assert_eq!(json(&out)["member"][0]["revoked"], true);

    // The node refuses a non-QUIC endpoint and another role's identity in
    // the secure profile, naming the fix, before it opens anything.
    let node_dir = lab.join("node");
    let out = node(&[
        "--sim",
        "--secure",
        node_dir.to_str().unwrap(),
        "--listen",
        "tcp/0.0.0.0:7447",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("not a QUIC endpoint"), "{}", stderr(&out));
    node(&["secure", "issue", lab_s, "viewer", "--role", "viewer"]);
    let out = node(&["--sim", "--secure", lab.join("viewer").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("role viewer"), "{}", stderr(&out));
    let out = node(&["--sim", "--secure", dir.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("identity.toml is missing"), "{}", stderr(&out));
}
