//! Executing action chunks smoothly: temporal ensembling (ACT) over the
//! joint-space chunks the policy node makes, and interpolation up to the
//! command rate.
//!
//! Each inference step gives a chunk: the joints observed at `start_secs`
//! and H joint waypoints, one per `dt_secs` after it. At any time `t`, every
//! chunk whose span covers `t` proposes its linearly interpolated joints;
//! the command is their weighted mean with ACT's weights `w_i = exp(-m i)`,
//! `i = 0` the oldest chunk. A new chunk therefore enters with a small
//! weight instead of replacing the last one (no sawtooth at chunk
//! boundaries), and since each chunk starts at the joints observed when it
//! was computed, a command never jumps away from where the arm is.
//!
//! Pure: time is an argument, no threads.

use std::collections::VecDeque;

/// Joints of one arm: J1..J7 and the gripper, rad.
pub type ArmJoints = [f64; 8];

/// One chunk in joint space.
#[derive(Clone, Debug, PartialEq)]
pub struct JointChunk {
    /// When its observation was taken, s (the executor's clock).
    pub start_secs: f64,
    /// Time between waypoints, s (the policy's training step).
    pub dt_secs: f64,
    /// The joints observed at `start_secs`, per arm.
    pub start: Vec<ArmJoints>,
    /// Waypoint `h` is reached at `start_secs + (h + 1) dt_secs`; per arm.
    pub waypoints: Vec<Vec<ArmJoints>>,
}

impl JointChunk {
    /// The last time it covers, s.
    pub fn end_secs(&self) -> f64 {
        self.start_secs + self.waypoints.len() as f64 * self.dt_secs
    }

    /// Its joints of every arm at `t_secs`, interpolated; `None` outside its span.
    pub fn at(&self, t_secs: f64) -> Option<Vec<ArmJoints>> {
        if self.waypoints.is_empty() || t_secs < self.start_secs || t_secs > self.end_secs() {
            return None;
        }
        let s = (t_secs - self.start_secs) / self.dt_secs;
        let k = (s.floor() as usize).min(self.waypoints.len() - 1);
        let frac = s - k as f64;
        let from = if k == 0 { &self.start } else { &self.waypoints[k - 1] };
        let to = &self.waypoints[k];
        Some(
            from.iter()
                .zip(to)
                .map(|(a, b)| std::array::from_fn(|j| a[j] + (b[j] - a[j]) * frac))
                .collect(),
        )
    }
}

/// The chunks in flight.
#[derive(Clone, Debug)]
pub struct ChunkExecutor {
    chunks: VecDeque<JointChunk>,
    decay: f64,
    max_chunks: usize,
}

impl ChunkExecutor {
    /// An executor with ACT's weight decay `m` (0: plain average; larger:
    /// the oldest chunk dominates) keeping at most `max_chunks`.
    pub fn new(decay: f64, max_chunks: usize) -> Self {
        Self {
            chunks: VecDeque::new(),
            decay: decay.max(0.0),
            max_chunks: max_chunks.max(1),
        }
    }

    /// Add the newest chunk.
    pub fn push(&mut self, chunk: JointChunk) {
        self.chunks.push_back(chunk);
        while self.chunks.len() > self.max_chunks {
            self.chunks.pop_front();
        }
    }

    /// Drop everything (a failure: commands stop at once).
    pub fn clear(&mut self) {
        self.chunks.clear();
    }

    /// Chunks in flight.
    pub fn len(&self) -> usize {
        self.chunks.len()
    }

    /// None in flight.
    pub fn is_empty(&self) -> bool {
        self.chunks.is_empty()
    }

    /// The ensembled joints of every arm at `t_secs`, or `None` when no
    /// chunk covers it (inference stopped: the caller stops commanding).
    /// Chunks that ended before `t_secs` are dropped.
    pub fn target(&mut self, t_secs: f64) -> Option<Vec<ArmJoints>> {
        while self.chunks.front().is_some_and(|c| c.end_secs() < t_secs) {
            self.chunks.pop_front();
        }
        let mut sum: Option<Vec<ArmJoints>> = None;
        let mut total = 0.0;
        for (i, chunk) in self.chunks.iter().enumerate() {
            let Some(q) = chunk.at(t_secs) else { continue };
            let w = (-self.decay * i as f64).exp();
            total += w;
            match &mut sum {
                None => sum = Some(q.iter().map(|a| a.map(|x| x * w)).collect()),
                Some(s) => {
                    for (acc, arm) in s.iter_mut().zip(&q) {
                        for j in 0..8 {
                            acc[j] += w * arm[j];
                        }
                    }
                }
            }
        }
        let sum = sum?;
        Some(sum.into_iter().map(|a| a.map(|x| x / total)).collect())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests")]
    use super::*;

    fn chunk(start_secs: f64, q0: f64, step: f64, h: usize) -> JointChunk {
        JointChunk {
            start_secs,
            dt_secs: 0.1,
            start: vec![[q0; 8]],
            waypoints: (1..=h).map(|k| vec![[q0 + step * k as f64; 8]]).collect(),
        }
    }

    #[test]
    fn one_chunk_is_interpolated_and_ends() {
        let mut ex = ChunkExecutor::new(0.01, 8);
        ex.push(chunk(1.0, 0.0, 0.1, 4));
        assert!(ex.target(0.99).is_none(), "before its start");
        assert!((ex.target(1.0).unwrap()[0][0] - 0.0).abs() < 1e-12);
        assert!((ex.target(1.05).unwrap()[0][3] - 0.05).abs() < 1e-12);
        assert!((ex.target(1.25).unwrap()[0][7] - 0.25).abs() < 1e-12);
        assert!((ex.target(1.4).unwrap()[0][0] - 0.4).abs() < 1e-12);
        assert!(ex.target(1.41).is_none(), "past its end");
        assert!(ex.is_empty(), "an ended chunk is dropped");
    }

    #[test]
    fn overlapping_chunks_are_weighted_oldest_first() {
        let m = 0.5;
        let mut ex = ChunkExecutor::new(m, 8);
        ex.push(chunk(0.0, 0.0, 0.1, 8)); // at 0.3: 0.3
        ex.push(chunk(0.2, 1.0, 0.0, 8)); // at 0.3: 1.0
        let w1 = (-m).exp();
        let want = (0.3 + w1 * 1.0) / (1.0 + w1);
        assert!((ex.target(0.3).unwrap()[0][0] - want).abs() < 1e-12);
        // A plain average with decay 0.
        let mut flat = ChunkExecutor::new(0.0, 8);
        flat.push(chunk(0.0, 0.0, 0.1, 8));
        flat.push(chunk(0.2, 1.0, 0.0, 8));
        assert!((flat.target(0.3).unwrap()[0][0] - 0.65).abs() < 1e-12);
    }

    /// The closed loop of the node: a chunk every 33 ms starts at the joints
    /// observed then, which lag the commands by 50 ms; every chunk predicts
    /// the same 1 rad/s motion. The largest command step, at 200 Hz, after
    /// the start-up.
    fn largest_step(mut ex: ChunkExecutor) -> f64 {
        let (lag, slope, command_dt) = (0.05, 1.0, 0.005);
        let mut history: Vec<(f64, f64)> = vec![(0.0, 0.0)];
        let mut next_chunk = 0.0;
        let mut largest: f64 = 0.0;
        let mut t = 0.0;
        while t < 2.0 {
            if t >= next_chunk {
                let observed = history
                    .iter()
                    .rev()
                    .find(|(at, _)| *at <= t - lag)
                    .map_or(0.0, |&(_, q)| q);
                ex.push(chunk(t, observed, slope * 0.1, 8));
                next_chunk += 0.033;
            }
            let q = ex.target(t).unwrap()[0][0];
            let previous = history.last().map_or(0.0, |&(_, q)| q);
            if t > 0.5 {
                largest = largest.max((q - previous).abs());
            }
            history.push((t, q));
            t += command_dt;
        }
        largest
    }

    #[test]
    fn ensembling_removes_the_sawtooth_at_chunk_boundaries() {
        let ensembled = largest_step(ChunkExecutor::new(0.01, 64));
        let replaced = largest_step(ChunkExecutor::new(0.0, 1));
        // Replacing jumps back by about lag × speed at every new chunk.
        assert!(replaced > 0.02, "replaced: {replaced}");
        assert!(
            ensembled < 0.25 * replaced,
            "ensembled {ensembled}, replaced {replaced}"
        );
    }

    #[test]
    fn clear_stops_the_commands_and_old_chunks_are_capped() {
        let mut ex = ChunkExecutor::new(0.01, 3);
        for k in 0..10 {
            ex.push(chunk(k as f64 * 0.01, 0.0, 0.0, 8));
        }
        assert_eq!(ex.len(), 3);
        assert!(ex.target(0.1).is_some());
        ex.clear();
        assert!(ex.target(0.1).is_none());
    }
}
