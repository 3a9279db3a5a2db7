//! A stand-in for a lab's tracker: one task-suite instance's scene, kept
//! true to the follower joints a robot node publishes (the object follows
//! a closed gripper, as in the suite), published as `SceneState` on the
//! robot's scene key. With it, `policy run` on a checkpoint whose layout
//! has a scene can drive the simulated robot through a task, and the
//! tracker says when the task is done.
//!
//! The scene is stamped with the newest follower state it reflects (the
//! wall clock before any has arrived): a consumer can tell which joint
//! state a scene belongs to.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use openarm_kinematics::JointVector;
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{ArmState, SceneState};
use openarm_tasks::{ARM_NAMES, FailureMode, Scene, TaskInstance};
use openarm_transport::{Session, Subscription};

use crate::PolicyError;

/// What the tracker sees, after its latest update.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrackerStatus {
    /// Updates from follower states so far.
    pub updates: u64,
    /// Stamp of the follower state of the latest update, ns since the epoch.
    pub stamp_ns: u64,
    /// Whether the task is done now.
    pub success: bool,
    /// The first update at which it was done: the suite's rollouts end
    /// there (success is checked after every step), and an operator takes
    /// over there.
    pub done_at_update: Option<u64>,
    /// How far from done, m (`Scene::task_error_m`).
    pub task_error_m: f64,
    /// Why it is not done (`None` once it is).
    pub failure: Option<FailureMode>,
    /// The arm holding the object (0 left, 1 right).
    pub held_by: Option<usize>,
}

type Latest = Arc<Mutex<[Option<ArmState>; 2]>>;

/// The running tracker; stops when dropped.
pub struct LiveTracker {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    status: Arc<Mutex<TrackerStatus>>,
    _subscriptions: Vec<Subscription>,
}

impl std::fmt::Debug for LiveTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveTracker")
            .field("status", &self.status())
            .finish_non_exhaustive()
    }
}

/// The joints and gripper of a follower state (`None` if it is not a
/// 7-joint arm with a gripper, or not finite).
fn joints_of(state: &ArmState) -> Option<(JointVector, f64)> {
    if state.position.len() != 8 || state.position.iter().any(|p| !p.is_finite()) {
        return None;
    }
    Some((JointVector::from_fn(|j, _| state.position[j]), state.position[7]))
}

impl LiveTracker {
    /// Subscribe to the followers' states (`ARM_NAMES`) under `keys` and
    /// publish `instance`'s scene at `rate_hz`, updated from the newest
    /// states once both arms have a newer one than the last update used.
    pub fn start(
        session: &Session,
        keys: &RobotKeys,
        instance: &TaskInstance,
        rate_hz: f64,
    ) -> Result<Self, PolicyError> {
        if !(rate_hz > 0.0 && rate_hz.is_finite()) {
            return Err(PolicyError::OutOfRange {
                what: "the tracker's rate, Hz",
                value: rate_hz,
                range: "a positive number (100 is usual)",
            });
        }
        let latest: Latest = Arc::default();
        let mut subscriptions = Vec::new();
        for (arm, name) in ARM_NAMES.iter().enumerate() {
            let latest = Arc::clone(&latest);
            subscriptions.push(session.subscribe::<ArmState, _>(&keys.arm_state(name), move |_, m| {
                if let (Ok(m), Ok(mut slots)) = (m, latest.lock()) {
                    slots[arm] = Some(m);
                }
            })?);
        }
        let publisher = session.publisher::<SceneState>(&keys.scene_state(), false)?;
        let status = Arc::new(Mutex::new(TrackerStatus::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let mut scene = Scene::new(instance);
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let thread = {
            let (stop, status) = (Arc::clone(&stop), Arc::clone(&status));
            std::thread::Builder::new()
                .name("scene-tracker".into())
                .spawn(move || {
                    let mut used = [0u64; 2];
                    let mut stamp_ns = 0;
                    while !stop.load(Ordering::SeqCst) {
                        let states = latest.lock().map(|s| s.clone()).unwrap_or_default();
                        if let [Some(left), Some(right)] = &states {
                            let stamps = [left.header.stamp.as_nanos(), right.header.stamp.as_nanos()];
                            // Both arms newer than the last update: a scene
                            // never mixes a new state of one arm with an old
                            // one of the other.
                            if stamps[0] != used[0]
                                && stamps[1] != used[1]
                                && let (Some((ql, gl)), Some((qr, gr))) = (joints_of(left), joints_of(right))
                            {
                                used = stamps;
                                stamp_ns = stamps[0].max(stamps[1]);
                                scene.track_joints(&[ql, qr], [gl, gr]);
                                if let Ok(mut s) = status.lock() {
                                    let success = scene.success();
                                    *s = TrackerStatus {
                                        updates: s.updates + 1,
                                        stamp_ns,
                                        success,
                                        done_at_update: s.done_at_update.or(success.then_some(s.updates + 1)),
                                        task_error_m: scene.task_error_m(),
                                        failure: scene.failure_mode(),
                                        held_by: scene.held_by(),
                                    };
                                }
                            }
                        }
                        let stamp = if stamp_ns == 0 {
                            openarm_episode::unix_now_ns()
                        } else {
                            stamp_ns
                        };
                        publisher.put(&scene.scene_state(stamp)).ok();
                        std::thread::sleep(period);
                    }
                })
                .map_err(|source| PolicyError::Thread {
                    what: "tracker",
                    source,
                })?
        };
        Ok(Self {
            stop,
            thread: Some(thread),
            status,
            _subscriptions: subscriptions,
        })
    }

    /// The latest status.
    pub fn status(&self) -> TrackerStatus {
        self.status.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

impl Drop for LiveTracker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.join().ok();
        }
    }
}
