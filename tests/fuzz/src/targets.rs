//! The decoders and their seeds.

use std::path::{Path, PathBuf};

use openarm_can::codec::{self, Feedback, RegisterReply};
use openarm_can::{CanFrame, FrameFormat, MotorStatus, MotorType, RegisterValue, Rid};
use openarm_episode::{EpisodeStart, EpisodeWriter, RobotInfo, WriterOptions};
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::samples::{Visit, visit_all};
use openarm_msgs::{Message, encode};

use crate::Target;

fn target(name: &str, seeds: Vec<Vec<u8>>, run: impl Fn(&[u8]) -> Result<(), String> + 'static) -> Target {
    Target {
        name: name.to_owned(),
        seeds,
        hot_prefix_bytes: 0,
        run: Box::new(run),
    }
}

fn text(bytes: &[u8]) -> Result<&str, String> {
    // What a loader does with a file: read it as UTF-8 first.
    std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8: {e}"))
}

/// Every CDR message type: its sample, decoded as its type.
struct Cdr(Vec<Target>);

impl Visit for Cdr {
    fn visit<M: Message + serde::Serialize>(&mut self, msg: &M) {
        let short = M::TYPE_NAME.rsplit('/').next().unwrap_or(M::TYPE_NAME);
        self.0.push(target(&format!("cdr/{short}"), vec![encode(msg)], |b| {
            openarm_msgs::decode::<M>(b).map(|_| ()).map_err(|e| e.to_string())
        }));
    }
}

fn damiao() -> Vec<Target> {
    let limits = MotorType::DM4340.default_limits();
    let feedback = codec::encode_feedback(
        &Feedback {
            id_nibble: 3,
            status: MotorStatus::Enabled,
            position_rad: 0.7,
            velocity_rad_s: -1.2,
            torque_nm: 3.5,
            temperature_mos_c: 41,
            temperature_rotor_c: 38,
        },
        &limits,
    )
    .to_vec();
    let reply = codec::encode_register_reply(&RegisterReply {
        esc_id: 3,
        is_write_echo: false,
        rid: Rid::PMAX,
        value: RegisterValue::F32(12.5),
    })
    .to_vec();
    // A frame as a bus hands it over: 4 bytes of identifier (little
    // endian), a format byte (0 classic, 1 FD, 2 FD with BRS), the data.
    let frame_bytes = |frame: &CanFrame| {
        let mut b = frame.id().to_le_bytes().to_vec();
        b.push(match frame.format() {
            FrameFormat::Classic => 0,
            FrameFormat::Fd { brs: false } => 1,
            FrameFormat::Fd { brs: true } => 2,
        });
        b.extend_from_slice(frame.data());
        b
    };
    let commands: Vec<Vec<u8>> = [
        codec::Command::Enable,
        codec::Command::Mit(codec::MitCommand {
            position_rad: 0.4,
            velocity_rad_s: 0.1,
            kp: 120.0,
            kd: 2.0,
            torque_ff_nm: 0.5,
        }),
        codec::Command::ReadRegister(Rid::VMAX),
    ]
    .iter()
    .map(|c| frame_bytes(&codec::encode(c, 3, &limits, FrameFormat::Fd { brs: true })))
    .collect();
    vec![
        target("damiao/feedback", vec![feedback], move |b| {
            codec::decode_feedback(b, &limits)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }),
        target("damiao/register_reply", vec![reply], |b| {
            codec::decode_register_reply(b).map(|_| ()).map_err(|e| e.to_string())
        }),
        target("damiao/frame+command", commands, move |b| {
            let (id, rest) = b.split_at_checked(4).ok_or("shorter than an identifier")?;
            let id = u32::from_le_bytes(id.try_into().map_err(|_| "identifier")?);
            let (format, data) = rest.split_first().ok_or("no format byte")?;
            let format = match format {
                0 => FrameFormat::Classic,
                1 => FrameFormat::Fd { brs: false },
                2 => FrameFormat::Fd { brs: true },
                other => return Err(format!("unknown format byte {other}")),
            };
            let frame = CanFrame::new(id, data, format).map_err(|e| e.to_string())?;
            codec::decode_command(&frame, 3, &limits)
                .map(|_| ())
                .ok_or_else(|| format!("frame {:#x} is not a command to motor 3", frame.id()))
        }),
    ]
}

/// Collects a sample episode's messages: every sample under a key of its
/// type, of the robot named by the step (one message per stream: the
/// samples' sequence numbers do not advance).
struct EpisodeMessages(Vec<(String, Vec<u8>)>, u64);

impl Visit for EpisodeMessages {
    fn visit<M: Message + serde::Serialize>(&mut self, msg: &M) {
        let Ok(keys) = RobotKeys::new(&format!("fuzz{}", self.1)) else {
            return;
        };
        let key = match M::TYPE_NAME.rsplit('/').next() {
            Some("ArmState") => keys.arm_state("left_follower"),
            Some("JointCommand") => keys.command("right_follower"),
            Some("CanFrames") => keys.can_frames("left_follower"),
            Some("ModeState") => keys.mode_state(),
            Some("Health") => keys.health(),
            Some("PolicyTelemetry") => keys.policy_telemetry(),
            Some("CompressedImage") => keys.camera_image("wrist"),
            Some("ControllerSnapshot") => keys.controller_snapshot(),
            _ => return,
        };
        self.0.push((key, encode(msg)));
    }
}

/// A small recorded episode (`steps` steps of eight message types, a chunk
/// every 20 ms of log time) written by the collector's own writer.
pub fn sample_episode(dir: &Path, steps: u64) -> Result<Vec<u8>, String> {
    let start = EpisodeStart {
        dataset: "fuzz".into(),
        episode_index: 0,
        task: "fuzz".into(),
        operator: "fuzz".into(),
        robot: "fuzz".into(),
        start_time_unix_ns: 1_765_000_000_000_000_000,
        recorder_version: "fuzz".into(),
    };
    let robot = RobotInfo {
        robot: "fuzz".into(),
        node_version: "fuzz".into(),
        schema_version: openarm_msgs::SCHEMA_VERSION,
        rate_hz: 1000.0,
        publish_divisor: 1,
        model: "v10".into(),
        config_toml: String::new(),
        arms: Vec::new(),
    };
    let options = WriterOptions {
        fsync: false,
        chunk_duration: std::time::Duration::from_millis(20),
        ..WriterOptions::default()
    };
    let done = dir.join("sample.mcap");
    let mut writer = EpisodeWriter::create(&dir.join("sample.mcap.part"), &done, &start, &robot, options)
        .map_err(|e| e.to_string())?;
    for step in 0..steps {
        let t = start.start_time_unix_ns + step * 1_000_000;
        let mut messages = EpisodeMessages(Vec::new(), step);
        visit_all(&mut messages);
        for (key, data) in &messages.0 {
            writer.write(key, t, data).map_err(|e| e.to_string())?;
        }
        writer.tick(t).map_err(|e| e.to_string())?;
    }
    // The same bytes in every run (a crash found is found again): the end
    // at the last step's log time, without the wall-clock exposure.
    let mut end = writer.end_now(openarm_episode::Label::Success, "fuzz");
    end.end_time_unix_ns = start.start_time_unix_ns + steps * 1_000_000;
    end.duration_s = steps as f64 * 1e-3;
    end.exposure = None;
    writer.finish(&end).map_err(|e| e.to_string())?;
    std::fs::read(&done).map_err(|e| e.to_string())
}

fn episodes(scratch: &Path) -> Result<Vec<Target>, String> {
    let sample = sample_episode(scratch, 40)?;
    // For recover, which writes, syncs and validates a file per input, a
    // shorter one (still several chunks), whole and cut where a kill -9
    // would leave it.
    let short_dir = scratch.join("short");
    std::fs::create_dir_all(&short_dir).map_err(|e| format!("scratch: {e}"))?;
    let short = sample_episode(&short_dir, 12)?;
    let cut = short[..short.len() * 2 / 3].to_vec();
    let label = PathBuf::from("fuzzed.mcap");
    let read_label = label.clone();
    let validate_label = label.clone();
    let recover_dir = scratch.to_owned();
    let summary_file = scratch.join("quick-summary.mcap");
    Ok(vec![
        target("mcap/open+read", vec![sample.clone()], move |b| {
            let episode = openarm_episode::Episode::from_bytes(&read_label, b.to_vec()).map_err(|e| e.to_string())?;
            episode.start().map_err(|e| e.to_string())?;
            episode.robot().map_err(|e| e.to_string())?;
            episode.end().map_err(|e| e.to_string())?;
            episode.topics();
            for m in episode.messages() {
                m.map_err(|e| e.to_string())?;
            }
            Ok(())
        }),
        target("mcap/validate", vec![sample.clone()], move |b| {
            let report = openarm_episode::validate_bytes(&validate_label, b).map_err(|e| e.to_string())?;
            if report.problems.iter().any(|p| p.trim().is_empty()) {
                return Err(String::new());
            }
            if report.is_valid() {
                Ok(())
            } else {
                Err(report.problems.join("; "))
            }
        }),
        target("mcap/quick_summary", vec![sample.clone()], move |b| {
            // What `collector ls` reads of each episode: the summary and
            // two metadata records, through the file.
            std::fs::write(&summary_file, b).map_err(|e| format!("scratch: {e}"))?;
            openarm_episode::reader::quick_summary(&summary_file)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }),
        target("mcap/recover", vec![cut, short], move |b| {
            let input = recover_dir.join("recover-in.mcap.part");
            let output = recover_dir.join("recover-out.mcap");
            std::fs::write(&input, b).map_err(|e| format!("scratch: {e}"))?;
            std::fs::remove_file(&output).ok();
            let report = openarm_episode::recover(&input, &output).map_err(|e| e.to_string())?;
            // What recover promises: a complete file that opens, with every
            // complete chunk. (Its messages are the input's: a mutated
            // schema name or payload stays one, and validate says so.)
            let recovered = openarm_episode::reader::validate(&output).map_err(|e| e.to_string())?;
            assert!(
                recovered.complete && openarm_episode::Episode::open(&output).is_ok(),
                "recover wrote a file that is not complete or does not open: {:?}",
                recovered.problems
            );
            if report.stopped_because.is_empty() {
                Ok(())
            } else {
                Err(report.stopped_because)
            }
        }),
    ])
}

fn configs() -> Vec<Target> {
    let train = "head = \"full\"\nseed = 0\nsteps = 4000\nwarmup_steps = 400\ncheckpoint_every = 4000\nvalidation_every_nth_episode = 0\n";
    vec![
        target(
            "toml/robot_config",
            vec![robot_node::config::DEFAULT_CONFIG.as_bytes().to_vec()],
            |b| {
                robot_node::config::RobotConfig::from_toml(text(b)?)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            },
        ),
        target("toml/train_config", vec![train.as_bytes().to_vec()], |b| {
            policy::TrainConfig::from_toml(text(b)?)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }),
        target(
            "toml/camera_rig",
            vec![include_bytes!("../../../crates/openarm_camera/rigs/sim.toml").to_vec()],
            |b| {
                openarm_camera::rig::Rig::from_toml_str(text(b)?)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            },
        ),
    ]
}

/// The checkpoint the repository ships (`apps/policy/sim/reach`).
fn checkpoints() -> Vec<Target> {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../apps/policy/sim/reach"));
    let (Ok(meta), Ok(weights)) = (
        std::fs::read(dir.join("checkpoint.json")),
        std::fs::read(dir.join("model.safetensors")),
    ) else {
        return Vec::new();
    };
    // safetensors: an 8-byte header length, then the JSON header.
    let header = weights
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .map_or(0, |b| u64::from_le_bytes(b) as usize + 8);
    let label = dir.to_owned();
    let meta_text = String::from_utf8_lossy(&meta).into_owned();
    let fixed_weights = weights.clone();
    let label2 = label.clone();
    let mut st = target("checkpoint/safetensors", vec![weights], move |b| {
        let ckpt = policy::checkpoint::from_bytes(&label2, &meta_text, b).map_err(|e| e.to_string())?;
        policy::PolicyRunner::from_checkpoint(ckpt)
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
    st.hot_prefix_bytes = header;
    vec![
        target("checkpoint/json", vec![meta], move |b| {
            let ckpt = policy::checkpoint::from_bytes(&label, text(b)?, &fixed_weights).map_err(|e| e.to_string())?;
            policy::PolicyRunner::from_checkpoint(ckpt)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }),
        st,
    ]
}

/// Every target. `scratch`: a folder for the sample episode and the
/// recover target's files (a tmpfs keeps them off the disk).
pub fn targets(scratch: &Path) -> Result<Vec<Target>, String> {
    let mut cdr = Cdr(Vec::new());
    visit_all(&mut cdr);
    let mut all = cdr.0;
    all.extend(damiao());
    all.extend(episodes(scratch)?);
    all.extend(configs());
    all.extend(checkpoints());
    Ok(all)
}
