//! kill -9 the collector process in the middle of episodes, at seeded
//! random times: what it leaves recovers to a valid file missing at most
//! the bound the collector states (1.25 s: the 1 s chunk + close slack),
//! the next collector offers (and with --recover does) the recovery, and
//! earlier episodes stay byte-identical.
#![allow(clippy::unwrap_used, reason = "test: a panic is a test failure")]

mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::*;
use openarm_episode::reader::validate;
use openarm_episode::{Dataset, Episode};
use openarm_msgs::CollectorState;
use openarm_transport::{Session, client_config};
use rand::{Rng, SeedableRng, rngs::SmallRng};

#[test]
fn kill_dash_nine_loses_at_most_the_last_second() {
    let node = start_node("kill");
    let dir = tempfile::tempdir().unwrap();
    let observer = Session::open(client_config(&[&node.endpoint], None).unwrap()).unwrap();
    let (states, _sub) = states(&observer, &node.robot);
    let mut rng = SmallRng::seed_from_u64(2026);
    let mut kept: BTreeMap<u64, Vec<u8>> = BTreeMap::new();
    let runs = 4;
    for run in 0..runs {
        let mut child = Command::new(env!("CARGO_BIN_EXE_collector"))
            .args([
                "record",
                "--robot",
                &node.robot,
                "--node",
                &node.endpoint,
                "--dataset",
                "kills",
            ])
            .arg("--datasets-dir")
            .arg(dir.path())
            .args(["--start", &format!("run {run}"), "--reset-secs", "0"])
            .args(if run > 0 { &["--recover"][..] } else { &[] })
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = child.stderr.take().unwrap();
        let lines =
            std::thread::spawn(move || BufReader::new(stderr).lines().map_while(Result::ok).collect::<Vec<_>>());
        let kill_after = rng.random_range(1.2..3.5);
        let index = run as i64;
        let state = wait_state(&states, "the episode records long enough", |s| {
            s.phase == CollectorState::RECORDING && s.episode_index == index && s.episode_duration_s >= kill_after
        });
        child.kill().unwrap(); // SIGKILL
        let killed_at = openarm_episode::unix_now_ns();
        child.wait().unwrap();
        let stderr = lines.join().unwrap().join("\n");
        if run > 0 {
            assert!(
                stderr.contains("recovered"),
                "run {run}: the previous .part is recovered at start:\n{stderr}"
            );
        }
        let ds = Dataset::at(&dir.path().join("kills")).unwrap();
        let part = ds.part_path(run);
        assert!(part.exists(), "run {run}: the killed episode is a .part");
        // What the next collector will do with --recover, done here to check it.
        let probe = dir.path().join(format!("probe_{run}.mcap"));
        let report = openarm_episode::recover(&part, &probe).unwrap();
        let ep = Episode::open(&probe).unwrap();
        let v = validate(&probe).unwrap();
        assert!(v.is_valid(), "run {run}: {:?}", v.problems);
        let last_log = ep.messages().map(|m| m.unwrap().log_time_ns).max().unwrap();
        let lost_s = killed_at.saturating_sub(last_log) as f64 * 1e-9;
        // The promise with the default 1 s chunks: 1 s + 0.25 s of close slack.
        assert_eq!(state.loss_bound_s, 1.25, "the bound the collector states");
        assert!(
            lost_s < 1.25,
            "run {run}: killed after {kill_after:.2} s, the recovered file ends {lost_s:.3} s before the kill \
             (the collector last said {:.3} s were at risk, {:.3} s at worst) ({report:?})",
            state.unsaved_s,
            state.max_unsaved_s
        );
        // What it reported: now within the bound (0 right after a tick closed
        // the chunk with nothing queued), and at least one chunk reached the OS
        // after spanning its 1 s (the episode ran ≥ 1.2 s); fsync is on.
        assert!(
            (0.0..1.25).contains(&state.unsaved_s) && state.max_unsaved_s >= 1.0 && state.unsynced_s >= 0.0,
            "run {run}: while recording the collector reports what is at risk: {state:?}"
        );
        // Every stream is contiguous up to where the file ends.
        for s in &v.streams {
            assert_eq!(s.gaps, 0, "run {run}: {}", s.topic);
        }
        assert_eq!(ep.start().unwrap().unwrap().task, format!("run {run}"));
        // Earlier (recovered) episodes are untouched by later runs.
        for (i, bytes) in &kept {
            assert_eq!(
                &std::fs::read(ds.episode_path(*i)).unwrap(),
                bytes,
                "episode {i} changed"
            );
        }
        if run > 0 {
            kept.insert(run - 1, std::fs::read(ds.episode_path(run - 1)).unwrap());
        }
    }
    // The last .part: recovered in place, original kept.
    let ds = Dataset::at(&dir.path().join("kills")).unwrap();
    let last = ds.part_path(runs - 1);
    ds.recover_part(&last).unwrap();
    assert!(ds.root().join("recovered").join(last.file_name().unwrap()).exists());
    let listing = ds.episodes();
    assert_eq!(
        listing.iter().map(|l| l.index).collect::<Vec<_>>(),
        (0..runs).collect::<Vec<_>>()
    );
    for l in &listing {
        let s = l.summary.as_ref().unwrap();
        assert!(s.recovered, "episode {}", l.index);
        assert_eq!(s.end.as_ref().unwrap().stop_reason, "recovered");
        assert!(s.messages > 1000);
    }
    node.running.stop();
}
