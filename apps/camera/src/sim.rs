//! Simulated cameras: the followers' joint states and the scene, rendered
//! by each camera of a rig at its rate and published as real cameras are.
//!
//! Each camera has its own thread and its own frame clock: frame `n` is due
//! at `start + n / rate`. A frame is sampled (the latest follower states
//! and scene), rendered, encoded and published; its stamp is the sampling
//! instant. A camera that falls behind by whole frames skips them and
//! counts them in `CameraStatus.frames_dropped`, and its frame sequence
//! numbers keep counting frame times, so a consumer sees the gap.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use openarm_camera::SimCamera;
use openarm_camera::rig::{CameraSpec, Rig};
use openarm_camera::view::{ArmPose, SceneView, SimWorld};
use openarm_episode::unix_now_ns;
use openarm_msgs::keys::RobotKeys;
use openarm_msgs::{
    ArmState, CameraInfo, CameraStatus, CompressedImage, FrameTransform, FrameTransforms, Header, Quaternion,
    SceneState, Time, Vector3,
};
use openarm_transport::{Publisher, Session, Subscription};

use crate::{CameraAppError, CameraThreads};

/// The two followers, in the order cameras and `SimWorld` index them.
pub const FOLLOWERS: [&str; 2] = ["left_follower", "right_follower"];

#[derive(Debug, Default)]
struct Latest {
    arms: [Option<ArmPose>; 2],
    scene: SceneView,
}

/// How the simulated cameras run.
#[derive(Clone, Debug)]
pub struct SimOptions {
    /// How long to wait for both followers' first states.
    pub wait: Duration,
    /// Publish the scene's base and the cameras' optical frames as
    /// `FrameTransforms` on `camera/tf` at this rate (`None`: not at all).
    pub tf_rate_hz: Option<f64>,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            wait: Duration::from_secs(30),
            tf_rate_hz: Some(10.0),
        }
    }
}

type Shared = Arc<(Mutex<Latest>, Condvar)>;

/// The running cameras; they stop when this is dropped (or [`SimCameras::stop`]).
pub struct SimCameras {
    threads: CameraThreads,
    tf: Option<FrameTree>,
    _subscriptions: Vec<Subscription>,
}

impl std::fmt::Debug for SimCameras {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimCameras")
            .field("status", &self.status())
            .finish_non_exhaustive()
    }
}

impl SimCameras {
    /// Subscribe to the followers' states and the scene of `keys`, wait
    /// (up to `wait`) until both followers have published a state, and
    /// start one thread per camera of `rig`.
    pub fn start(
        session: &Session,
        keys: &RobotKeys,
        rig: &Rig,
        world: SimWorld,
        options: &SimOptions,
    ) -> Result<Self, CameraAppError> {
        let wait = options.wait;
        let (shared, subscriptions) = follow(session, keys)?;
        // Both followers first: a wrist camera needs its arm, and a scene
        // view without an arm would show a robot that is not there.
        {
            let deadline = Instant::now() + wait;
            let mut latest = shared
                .0
                .lock()
                .map_err(|_| CameraAppError::Robot("state lock poisoned".into()))?;
            while latest.arms.iter().any(Option::is_none) {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    let missing: Vec<&str> = FOLLOWERS
                        .iter()
                        .zip(&latest.arms)
                        .filter(|(_, a)| a.is_none())
                        .map(|(n, _)| *n)
                        .collect();
                    return Err(CameraAppError::Robot(format!(
                        "no joint state of {} on {} within {:.0} s: is openarm-node running for robot `{}`, and is this process connected to it?",
                        missing.join(" and "),
                        keys.arm_state("<arm>"),
                        wait.as_secs_f64(),
                        keys.robot()
                    )));
                }
                latest = shared
                    .1
                    .wait_timeout(latest, left)
                    .map_err(|_| CameraAppError::Robot("state lock poisoned".into()))?
                    .0;
            }
        }
        let mut threads = CameraThreads::new(rig.cameras.iter().map(initial_status).collect());
        let (stop, status, errors) = (threads.stop_flag(), threads.status_slots(), threads.error_sink());
        let world = Arc::new(world);
        for (index, spec) in rig.cameras.iter().enumerate() {
            let publishers = CameraPublishers {
                image: session.publisher::<CompressedImage>(&keys.camera_image(&spec.name), true)?,
                info: session.publisher::<CameraInfo>(&keys.camera_info(&spec.name), true)?,
                status: session.publisher::<CameraStatus>(&keys.camera_status(&spec.name), true)?,
            };
            let job = CameraThread {
                camera: SimCamera::new(spec.clone()),
                world: Arc::clone(&world),
                shared: Arc::clone(&shared),
                publishers,
                stop: Arc::clone(&stop),
                status: Arc::clone(&status),
                errors: Arc::clone(&errors),
                index,
            };
            threads.spawn(format!("camera-{}", spec.name), move || job.run())?;
        }
        let tf = options
            .tf_rate_hz
            .map(|rate_hz| FrameTree::start(session, keys, rig, rate_hz))
            .transpose()?;
        Ok(Self {
            threads,
            tf,
            _subscriptions: subscriptions,
        })
    }

    /// Each camera's latest counters, in rig order.
    pub fn status(&self) -> Vec<CameraStatus> {
        self.threads.status()
    }

    /// Errors that stopped a camera (each camera stops at its first), and
    /// the frame tree's.
    pub fn errors(&self) -> Vec<String> {
        let mut errors = self.threads.errors();
        errors.extend(self.tf.iter().flat_map(FrameTree::errors));
        errors
    }

    /// Stop the cameras and wait for their threads; the final counters.
    pub fn stop(self) -> Vec<CameraStatus> {
        self.threads.stop()
    }
}

/// The cameras' part of the frame tree on `camera/tf` ([`transforms`]) at a
/// fixed rate: `world` → `base` from the scene and each camera's optical
/// frame on its mount. The followers' links and tools come from the robot
/// node (`tf`), so Foxglove joins the two by frame name; for simulated
/// cameras and for V4L2 cameras whose mounts a rig file gives. It stops
/// when dropped.
pub struct FrameTree {
    threads: CameraThreads,
    _subscription: Subscription,
}

impl std::fmt::Debug for FrameTree {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameTree").finish_non_exhaustive()
    }
}

impl FrameTree {
    /// Start publishing `rig`'s cameras on `keys.camera_tf()` at `rate_hz`
    /// (in (0, 1000]), placed in the latest scene of `keys` (the scene's
    /// default before any `SceneState`).
    pub fn start(session: &Session, keys: &RobotKeys, rig: &Rig, rate_hz: f64) -> Result<Self, CameraAppError> {
        if !(rate_hz > 0.0 && rate_hz <= 1000.0) {
            return Err(CameraAppError::Config(format!(
                "the tf rate must be in (0, 1000] Hz, not {rate_hz}"
            )));
        }
        let scene: Arc<Mutex<SceneView>> = Arc::default();
        let subscription = {
            let scene = Arc::clone(&scene);
            session.subscribe::<SceneState, _>(&keys.scene_state(), move |_, m| {
                if let (Ok(m), Ok(mut latest)) = (m, scene.lock()) {
                    *latest = SceneView::from_state(&m);
                }
            })?
        };
        let mut threads = CameraThreads::new(Vec::new());
        let publisher = session.publisher::<FrameTransforms>(&keys.camera_tf(), true)?;
        let (stop, errors, rig) = (threads.stop_flag(), threads.error_sink(), rig.clone());
        threads.spawn("camera-tf".into(), move || {
            let period = Duration::from_secs_f64(1.0 / rate_hz);
            while !stop.load(Ordering::SeqCst) {
                let Ok(view) = scene.lock().map(|s| s.clone()) else {
                    return;
                };
                let stamp = Time::from_nanos(unix_now_ns());
                if let Err(e) = publisher.put(&transforms(&rig, &view, stamp))
                    && let Ok(mut errors) = errors.lock()
                {
                    errors.push(format!("tf: {e}"));
                    return;
                }
                // The tf stream's own clock.
                std::thread::sleep(period);
            }
        })?;
        Ok(Self {
            threads,
            _subscription: subscription,
        })
    }

    /// The error that stopped it, if one did.
    pub fn errors(&self) -> Vec<String> {
        self.threads.errors()
    }
}

/// Subscribe to both followers' states and the scene of `keys`; the latest
/// of each lands in the returned state.
fn follow(session: &Session, keys: &RobotKeys) -> Result<(Shared, Vec<Subscription>), CameraAppError> {
    let shared: Shared = Arc::default();
    let mut subscriptions = Vec::new();
    for (arm, name) in FOLLOWERS.iter().enumerate() {
        let shared = Arc::clone(&shared);
        subscriptions.push(session.subscribe::<ArmState, _>(&keys.arm_state(name), move |_, m| {
            let Ok(m) = m else { return };
            if let Some(pose) = ArmPose::from_state(&m)
                && let Ok(mut latest) = shared.0.lock()
            {
                latest.arms[arm] = Some(pose);
                shared.1.notify_all();
            }
        })?);
    }
    {
        let shared = Arc::clone(&shared);
        subscriptions.push(session.subscribe::<SceneState, _>(&keys.scene_state(), move |_, m| {
            if let (Ok(m), Ok(mut latest)) = (m, shared.0.lock()) {
                latest.scene = SceneView::from_state(&m);
            }
        })?);
    }
    Ok((shared, subscriptions))
}

fn initial_status(spec: &CameraSpec) -> CameraStatus {
    CameraStatus {
        header: Header {
            stamp: Time::default(),
            frame_id: spec.name.clone(),
        },
        camera: spec.name.clone(),
        source: "sim".into(),
        width: spec.intrinsics.width_px,
        height: spec.intrinsics.height_px,
        rate_hz: spec.rate_hz,
        ..CameraStatus::default()
    }
}

struct CameraPublishers {
    image: Publisher<CompressedImage>,
    info: Publisher<CameraInfo>,
    status: Publisher<CameraStatus>,
}

struct CameraThread {
    camera: SimCamera,
    world: Arc<SimWorld>,
    shared: Shared,
    publishers: CameraPublishers,
    stop: Arc<AtomicBool>,
    status: Arc<Mutex<Vec<CameraStatus>>>,
    errors: Arc<Mutex<Vec<String>>>,
    index: usize,
}

impl CameraThread {
    fn run(mut self) {
        if let Err(e) = self.frames()
            && let Ok(mut errors) = self.errors.lock()
        {
            errors.push(format!("camera `{}`: {e}", self.camera.spec().name));
        }
    }

    fn frames(&mut self) -> Result<(), CameraAppError> {
        let spec = self.camera.spec().clone();
        let period = Duration::from_secs_f64(1.0 / spec.rate_hz);
        let mut status = initial_status(&spec);
        let start = Instant::now();
        let mut frame: u64 = 0;
        let mut next_status = start;
        while !self.stop.load(Ordering::SeqCst) {
            let due = start + period.mul_f64(frame as f64);
            let now = Instant::now();
            if now < due {
                // The camera's frame clock: frames are due at fixed times.
                std::thread::sleep(due - now);
                continue;
            }
            // Whole frame times already past: a camera that fell behind
            // skips them, counted as dropped.
            let behind = ((now - due).as_secs_f64() / period.as_secs_f64()).floor() as u64;
            if behind > 0 {
                frame += behind;
                status.frames_dropped += behind;
            }
            let (arms, scene) = {
                let latest = self
                    .shared
                    .0
                    .lock()
                    .map_err(|_| CameraAppError::Robot("state lock poisoned".into()))?;
                (latest.arms, latest.scene.clone())
            };
            let stamp_ns = unix_now_ns();
            let rendered = self.camera.frame(&self.world, &arms, &scene, stamp_ns)?;
            status.frames_captured += 1;
            self.publishers.image.put(&rendered.image)?;
            status.frames_published += 1;
            status.last_frame_seq = frame;
            status.encode_secs = rendered.encode_secs;
            if Instant::now() >= next_status {
                next_status = Instant::now() + Duration::from_secs(1);
                let stamp = Time::from_nanos(stamp_ns);
                self.publishers.info.put(&spec.camera_info(stamp))?;
                status.header.stamp = stamp;
                status.seq += 1;
                self.publishers.status.put(&status)?;
            }
            if let Ok(mut all) = self.status.lock() {
                all[self.index] = status.clone();
            }
            frame += 1;
        }
        Ok(())
    }
}

fn transform(parent: &str, child: &str, pose: &nalgebra::Isometry3<f64>, stamp: Time) -> FrameTransform {
    let t = pose.translation.vector;
    let q = pose.rotation;
    FrameTransform {
        timestamp: stamp,
        parent_frame_id: parent.to_owned(),
        child_frame_id: child.to_owned(),
        translation: Vector3 { x: t.x, y: t.y, z: t.z },
        rotation: Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    }
}

/// The cameras' frames for Foxglove's 3D panel: `world` → `base` (the
/// scene's robot base) and each camera's optical frame on its mount
/// (`world`, or `<follower>/tool`, which the robot node's `tf` places).
pub fn transforms(rig: &Rig, scene: &SceneView, stamp: Time) -> FrameTransforms {
    use openarm_camera::rig::Mount;
    let mut out = vec![transform("world", "base", &scene.world_from_base, stamp)];
    for camera in &rig.cameras {
        let parent = match camera.mount {
            Mount::World => "world".to_owned(),
            Mount::LeftFollowerTool => format!("{}/tool", FOLLOWERS[0]),
            Mount::RightFollowerTool => format!("{}/tool", FOLLOWERS[1]),
        };
        out.push(transform(
            &parent,
            &camera.optical_frame(),
            &camera.mount_from_camera,
            stamp,
        ));
    }
    FrameTransforms { transforms: out }
}
