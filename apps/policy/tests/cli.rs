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
