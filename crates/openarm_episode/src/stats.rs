//! Per-stream accounting: counts, effective rate, the longest interval and
//! sequence gaps (a stream's own `seq` says what is missing, so a drop
//! anywhere between the robot node and the file shows up here).

use openarm_msgs::{ArmState, CameraStatus, CanFrames, JointCommand, Message, PolicyTelemetry, SceneState};
use serde::{Deserialize, Serialize};

/// The source's sequence number of a message, for the types that carry one
/// (`ArmState.seq`, `CanFrames.seq`, `JointCommand.seq`,
/// `PolicyTelemetry.chunk_index`). `None` for other types or bytes that do
/// not decode.
pub fn sequence_of(type_name: &str, data: &[u8]) -> Option<u64> {
    match type_name {
        ArmState::TYPE_NAME => openarm_msgs::decode::<ArmState>(data).ok().map(|m| m.seq),
        CanFrames::TYPE_NAME => openarm_msgs::decode::<CanFrames>(data).ok().map(|m| m.seq),
        JointCommand::TYPE_NAME => openarm_msgs::decode::<JointCommand>(data).ok().map(|m| m.seq),
        SceneState::TYPE_NAME => openarm_msgs::decode::<SceneState>(data).ok().map(|m| m.seq),
        CameraStatus::TYPE_NAME => openarm_msgs::decode::<CameraStatus>(data).ok().map(|m| m.seq),
        PolicyTelemetry::TYPE_NAME => openarm_msgs::decode::<PolicyTelemetry>(data)
            .ok()
            .map(|m| m.chunk_index),
        _ => None,
    }
}

/// `header.stamp` of a CDR message whose first field is a `std_msgs/Header`
/// (every recorded type), UNIX ns. `None` when the bytes are too short or
/// not little-endian CDR.
pub fn source_stamp_ns(data: &[u8]) -> Option<u64> {
    if data.len() < 12 || data[..4] != openarm_msgs::CDR_LE_HEADER {
        return None;
    }
    let sec = i32::from_le_bytes([data[4], data[5], data[6], data[7]]);
    let nanosec = u32::from_le_bytes([data[8], data[9], data[10], data[11]]);
    let sec = u64::try_from(sec).ok()?;
    Some(sec * 1_000_000_000 + u64::from(nanosec))
}

/// The cadence report of one stream.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StreamSummary {
    /// Zenoh key (MCAP topic).
    pub topic: String,
    /// Message type.
    pub type_name: String,
    /// Messages.
    pub messages: u64,
    /// Effective rate over the stream's span, Hz.
    pub rate_hz: f64,
    /// Longest interval between consecutive messages (log time), s.
    pub largest_interval_s: f64,
    /// Sequence gaps (each one or more messages).
    pub gaps: u64,
    /// Messages missing by sequence number.
    pub missing: u64,
    /// Messages whose sequence went backwards or repeated.
    pub out_of_order: u64,
    /// First sequence number seen.
    pub first_seq: Option<u64>,
    /// Last sequence number seen.
    pub last_seq: Option<u64>,
}

/// Accumulates a [`StreamSummary`] message by message.
#[derive(Clone, Debug)]
pub struct StreamTracker {
    summary: StreamSummary,
    first_ns: Option<u64>,
    last_ns: Option<u64>,
    largest_interval_ns: u64,
}

impl StreamTracker {
    /// A tracker for `topic` of `type_name`.
    pub fn new(topic: &str, type_name: &str) -> Self {
        Self {
            summary: StreamSummary {
                topic: topic.to_owned(),
                type_name: type_name.to_owned(),
                ..StreamSummary::default()
            },
            first_ns: None,
            last_ns: None,
            largest_interval_ns: 0,
        }
    }

    /// One message at `log_time_ns` with its sequence number, if any.
    pub fn observe(&mut self, log_time_ns: u64, seq: Option<u64>) {
        let s = &mut self.summary;
        s.messages += 1;
        if let Some(last) = self.last_ns {
            self.largest_interval_ns = self.largest_interval_ns.max(log_time_ns.saturating_sub(last));
        }
        self.first_ns.get_or_insert(log_time_ns);
        self.last_ns = Some(log_time_ns);
        if let Some(seq) = seq {
            // Checked: a publisher's seq may be anything, u64::MAX included.
            match s.last_seq {
                Some(last) if last.checked_add(1) == Some(seq) => {}
                Some(last) if seq > last => {
                    s.gaps += 1;
                    s.missing = s.missing.saturating_add(seq - last - 1);
                }
                Some(_) => s.out_of_order += 1,
                None => s.first_seq = Some(seq),
            }
            if s.last_seq.is_none_or(|last| seq > last) {
                s.last_seq = Some(seq);
            }
        }
    }

    /// The report so far.
    pub fn summary(&self) -> StreamSummary {
        let mut s = self.summary.clone();
        let span_ns = match (self.first_ns, self.last_ns) {
            (Some(a), Some(b)) => b.saturating_sub(a),
            _ => 0,
        };
        s.rate_hz = if span_ns > 0 && s.messages > 1 {
            (s.messages - 1) as f64 / (span_ns as f64 * 1e-9)
        } else {
            0.0
        };
        s.largest_interval_s = self.largest_interval_ns as f64 * 1e-9;
        s
    }

    /// Messages so far.
    pub fn messages(&self) -> u64 {
        self.summary.messages
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Found by the decoders' fuzz harness (tests/fuzz): a seq of u64::MAX
    /// overflowed `last + 1` and panicked the recorder.
    #[test]
    fn any_sequence_number_is_counted_without_overflow() {
        let mut t = StreamTracker::new("t", "x");
        t.observe(1, Some(u64::MAX));
        t.observe(2, Some(0));
        t.observe(3, Some(u64::MAX));
        t.observe(4, Some(u64::MAX - 1));
        let s = t.summary();
        assert_eq!(s.messages, 4);
        assert_eq!(s.out_of_order, 3);
        assert_eq!(s.last_seq, Some(u64::MAX));
        let mut t = StreamTracker::new("t", "x");
        t.observe(1, Some(0));
        t.observe(2, Some(u64::MAX));
        t.observe(3, Some(1));
        assert_eq!((t.summary().gaps, t.summary().missing), (1, u64::MAX - 1));
    }

    #[test]
    fn gaps_and_rate() {
        let mut t = StreamTracker::new("t", "x");
        // 1 kHz, seq 0..=9 with 4 and 7..=8 missing.
        for (i, seq) in [0u64, 1, 2, 3, 5, 6, 9].into_iter().enumerate() {
            t.observe(1_000_000 * i as u64, Some(seq));
        }
        t.observe(6_000_000, Some(9)); // a repeat
        let s = t.summary();
        assert_eq!(s.messages, 8);
        assert_eq!(s.gaps, 2);
        assert_eq!(s.missing, 3);
        assert_eq!(s.out_of_order, 1);
        assert_eq!((s.first_seq, s.last_seq), (Some(0), Some(9)));
        // 7 intervals over 6 ms.
        assert!((s.rate_hz - 7.0 / 0.006).abs() < 1e-6, "{}", s.rate_hz);
        assert!((s.largest_interval_s - 0.001).abs() < 1e-12);
    }

    #[test]
    fn stamps_and_sequences_from_bytes() {
        let msg = ArmState {
            header: openarm_msgs::Header {
                stamp: openarm_msgs::Time { sec: 7, nanosec: 9 },
                frame_id: "left_leader".into(),
            },
            seq: 42,
            ..ArmState::default()
        };
        let bytes = openarm_msgs::encode(&msg);
        assert_eq!(source_stamp_ns(&bytes), Some(7_000_000_009));
        assert_eq!(sequence_of(ArmState::TYPE_NAME, &bytes), Some(42));
        assert_eq!(sequence_of(CanFrames::TYPE_NAME, &bytes[..10]), None);
        assert_eq!(source_stamp_ns(&bytes[..5]), None);
        assert_eq!(sequence_of(openarm_msgs::Health::TYPE_NAME, &bytes), None);
    }
}
