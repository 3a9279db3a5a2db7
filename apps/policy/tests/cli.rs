//! The `policy` binary: help, clear errors on bad input.
#![allow(clippy::unwrap_used, reason = "tests")]

use std::process::Command;

fn policy(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_policy")).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn help_lists_the_commands() {
    let (ok, out, _) = policy(&["--help"]);
    assert!(ok);
    for word in ["train", "analyze", "demos", "eval", "bench"] {
        assert!(out.contains(word), "{word} missing from --help:\n{out}");
    }
    let (ok, out, _) = policy(&["train", "--help"]);
    assert!(ok && out.contains("--resume") && out.contains("--print-config"));
}

#[test]
fn the_default_configuration_prints_and_reads_back() {
    let (ok, out, _) = policy(&["train", "--print-config"]);
    assert!(ok, "{out}");
    assert!(out.contains("head = \"full\"") && out.contains("[adamw]"));
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.toml");
    std::fs::write(&good, &out).unwrap();
    // A wrong key is named, with the way to see the right ones.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, out.replace("batch_size", "batchsize")).unwrap();
    let (ok, _, err) = policy(&["train", "--config", bad.to_str().unwrap(), dir.path().to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("batchsize") && err.contains("--print-config"), "{err}");
}

#[test]
fn missing_inputs_are_explained() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, _, err) = policy(&["analyze", dir.path().to_str().unwrap(), dir.path().to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("no checkpoint.json"), "{err}");
    let (ok, _, err) = policy(&["train", "--steps", "1", dir.path().join("nothing").to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("no such file or dataset folder"), "{err}");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let (ok, _, err) = policy(&["train", "--steps", "1", empty.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("no finished episodes"), "{err}");
}

/// `--json`: one object per result, a failure as `{"error", "exit_code"}`
/// on stdout.
#[test]
fn results_and_errors_as_json() {
    let json = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_policy"))
            .arg("--json")
            .args(args)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
        (out.status.code(), v)
    };
    let (code, v) = json(&["train", "--print-config"]);
    assert_eq!(code, Some(0));
    let (_, text, _) = policy(&["train", "--print-config"]);
    assert_eq!(v["config_toml"], text.as_str(), "the same configuration as text");
    let dir = tempfile::tempdir().unwrap();
    let (code, v) = json(&[
        "demos",
        "--datasets",
        dir.path().to_str().unwrap(),
        "--name",
        "j",
        "--per-task",
        "1",
        "--tasks",
        "reach",
    ]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["demonstrations"], 1);
    assert!(dir.path().join("j").join("episode_000000.mcap").exists());
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/sim/reach");
    let (code, v) = json(&["eval", shipped, "--rollouts", "1", "--perturbations", "nominal"]);
    assert_eq!(code, Some(0), "{v}");
    let rows = v["perturbations"].as_array().unwrap();
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["perturbation"], "nominal");
    assert_eq!(rows[0]["rollouts"], 1);
    assert_eq!(v["tasks"][0]["task"], "reach");
    let (code, v) = json(&["eval", dir.path().to_str().unwrap()]);
    assert_eq!(code, Some(1));
    assert_eq!(v["exit_code"], 1);
    assert!(v["error"].as_str().unwrap().contains("no checkpoint.json"), "{v}");
}
