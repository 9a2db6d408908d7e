//! The deadline-scheduled observation/action loop shared by recording and deployment.
//!
//! Every tick (10 Hz by default) the loop samples the newest frame of every camera, the newest
//! reading of every FingerEye module and the robot's joint state, each with its CLOCK_MONOTONIC
//! stamp; asks its [`ActionSource`] (the teleoperation leader, or a policy) for an action; sends it to
//! the follower hand and arm; and, while an episode is open, appends the step through the dataset
//! recorder. A step whose streams are older than `max_skew_s` at the tick, or whose camera has no new
//! frame, is rejected (counted, with its reason) instead of being recorded with stale or invented
//! data; the dataset then shows the gap in its timestamps. Ticks follow absolute deadlines
//! (`t0 + k·period`), so a late tick does not shift the ones after it.
//!
//! Faults end in documented behaviour: a camera that unplugs is rejoined by its stream and its steps
//! are rejected meanwhile; a hand, arm or action-source error commits what the open episode holds
//! (attribute `ended_by`) and stops the loop with that error in [`LoopSummary::ended_by`].

use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::Arc;
use std::time::Duration;

use fingereye_control::{DeviceError, Hand};
use fingereye_data::{
    ArraySpec, CameraRole, CameraSpec, Dataset, DatasetSpec, Dtype, EpisodeMeta,
    Frame as DataFrame, Intrinsics, Values,
};
use image::RgbImage;
use serde::{Deserialize, Serialize};

use crate::camera::{CameraStream, StereoSplit};
use crate::resize::AreaResizer;
use crate::service::{ModuleReading, SensingService};
use crate::teleop::{LeaderClient, ARM_JOINTS, LEAP_JOINTS};
use crate::time::monotonic_ns;

/// Loop settings (TOML `[record]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// Tick rate, Hz (the authors record at 10 Hz).
    pub rate_hz: f64,
    /// Largest age of any stream's sample at the tick before the step is rejected, s.
    pub max_skew_s: f64,
    /// Recorded image size (w, h) (the authors' 256 × 192).
    pub image_size: (u32, u32),
    /// Consecutive failed action requests (e.g. teleop timeouts) tolerated before the loop stops.
    pub max_action_failures: u32,
    /// The last part of each wait is a busy wait, for a tight deadline, s.
    pub spin_s: f64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            max_skew_s: 0.1,
            image_size: (256, 192),
            max_action_failures: 10,
            spin_s: 0.001,
        }
    }
}

impl LoopConfig {
    /// Checks the settings, naming the offending field.
    pub fn validate(&self) -> Result<(), RecordError> {
        let bad =
            |field: &'static str, message: String| Err(RecordError::Config { field, message });
        if !(self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return bad(
                "rate_hz",
                format!("{} Hz must be in (0, 1000]", self.rate_hz),
            );
        }
        if !(self.max_skew_s > 0.0) || !self.max_skew_s.is_finite() {
            return bad(
                "max_skew_s",
                format!("{} s must be positive", self.max_skew_s),
            );
        }
        if self.image_size.0 == 0 || self.image_size.1 == 0 {
            return bad("image_size", "must be positive".into());
        }
        if !(self.spin_s >= 0.0) || self.spin_s * self.rate_hz >= 0.5 {
            return bad(
                "spin_s",
                format!("{} s is negative or over half a period", self.spin_s),
            );
        }
        Ok(())
    }

    fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

/// What the loop can fail with.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A setting is unusable.
    #[error("record config: {field}: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// Why.
        message: String,
    },
    /// A camera's frames cannot be recorded as configured.
    #[error("camera {camera:?}: {message}")]
    Camera {
        /// The camera.
        camera: String,
        /// Why.
        message: String,
    },
    /// The dataset refused a write.
    #[error("dataset: {0}")]
    Data(#[from] fingereye_data::DataError),
}

/// One camera stream as the loop records it.
#[derive(Clone)]
pub struct CameraFeed {
    /// The stream.
    pub stream: Arc<CameraStream>,
    /// Side-by-side FingerEye module or a single camera.
    pub kind: FeedKind,
    /// Intrinsics at the capture resolution of each eye (tip, root) or of the camera.
    pub intrinsics: Vec<Intrinsics>,
}

/// How a feed's frames become recorded images.
#[derive(Clone)]
pub enum FeedKind {
    /// A FingerEye module: recorded as `<module>_tip` and `<module>_root`.
    Stereo {
        /// Module name (e.g. `index`).
        module: String,
        /// The split.
        split: StereoSplit,
        /// Eye size (px).
        eye_size: (u32, u32),
    },
    /// Any other camera (the wrist camera), recorded under its name.
    Mono {
        /// Recorded name.
        name: String,
        /// Role in the dataset.
        role: CameraRole,
        /// Frame size (px).
        size: (u32, u32),
    },
}

/// A recorded camera image of the current tick.
#[derive(Clone, Debug)]
pub struct CameraSample {
    /// Recorded camera name.
    pub name: String,
    /// The image at the recorded size.
    pub image: RgbImage,
    /// Its frame's capture stamp, ns (0 before the first frame).
    pub capture_ns: u64,
    /// Its frame's sequence number.
    pub seq: u64,
    /// Whether the frame is newer than the one used at the previous tick.
    pub fresh: bool,
}

/// What an [`ActionSource`] sees at a tick.
pub struct Observation<'a> {
    /// The tick time, CLOCK_MONOTONIC ns.
    pub tick_ns: u64,
    /// Recorded images, in feed order.
    pub cameras: &'a [CameraSample],
    /// The newest reading of every module, in service order.
    pub modules: &'a [Option<ModuleReading>],
    /// The modules' names, same order.
    pub module_names: &'a [String],
    /// Follower hand joints, rad.
    pub hand: &'a [f64],
    /// Follower arm joints, rad, when there is an arm.
    pub arm: Option<&'a [f64; ARM_JOINTS]>,
}

impl Observation<'_> {
    /// The recorded image of camera `name`.
    pub fn camera(&self, name: &str) -> Option<&CameraSample> {
        self.cameras.iter().find(|c| c.name == name)
    }

    /// A vector observation by its dataset key, as the recorder stores it (`obs/joint_pos`,
    /// `obs/<module>/delta_l`, `obs/<module>/delta_l_valid`, `obs/<module>/wrench`); `None` for an
    /// unknown key. Invalid ΔL and wrench are NaN, as recorded.
    pub fn vector(&self, key: &str) -> Option<Vec<f32>> {
        if key == "obs/joint_pos" {
            let mut q: Vec<f32> = Vec::with_capacity(ARM_JOINTS + LEAP_JOINTS);
            if let Some(a) = self.arm {
                q.extend(a.iter().map(|&x| x as f32));
            }
            q.extend(self.hand.iter().map(|&x| x as f32));
            return Some(q);
        }
        let rest = key.strip_prefix("obs/")?;
        let (module, field) = rest.split_once('/')?;
        let i = self.module_names.iter().position(|m| m == module)?;
        let r = self.modules.get(i).copied().flatten();
        let six = |v: Option<[f64; 6]>| {
            v.map_or(vec![f32::NAN; 6], |d| d.iter().map(|&x| x as f32).collect())
        };
        match field {
            "delta_l" => Some(six(r.and_then(|r| r.delta_l))),
            "wrench" => Some(six(r.and_then(|r| r.wrench))),
            "delta_l_valid" => Some(vec![if r.and_then(|r| r.delta_l).is_some() {
                1.0
            } else {
                0.0
            }]),
            _ => None,
        }
    }
}

/// A joint-space action for the follower.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Action {
    /// Hand joint targets, rad.
    pub hand: [f64; LEAP_JOINTS],
    /// Arm joint targets, rad (None: the arm holds).
    pub arm: Option<[f64; ARM_JOINTS]>,
}

/// Where actions come from: the teleoperation leader while recording, a policy when deploying.
pub trait ActionSource {
    /// The action for this tick.
    fn act(&mut self, obs: &Observation<'_>) -> Result<Action, DeviceError>;
    /// Called when an episode starts (a policy resets its action queue).
    fn reset(&mut self) {}
}

/// The teleoperation leader as an action source: hand only, or arm and hand.
pub struct TeleopActions {
    /// The follower's client of the leader.
    pub client: LeaderClient,
    /// Whether the leader's arm drives the follower's arm (`get_all_joint_values`).
    pub with_arm: bool,
}

impl ActionSource for TeleopActions {
    fn act(&mut self, _obs: &Observation<'_>) -> Result<Action, DeviceError> {
        if self.with_arm {
            let a = self.client.all_angles()?;
            Ok(Action {
                hand: a.hand,
                arm: a.arm,
            })
        } else {
            Ok(Action {
                hand: self.client.leap_angles()?,
                arm: None,
            })
        }
    }
}

/// A follower arm under joint servo control.
pub trait FollowerArm {
    /// Measured joints, rad.
    fn read_joints(&mut self) -> Result<[f64; ARM_JOINTS], DeviceError>;
    /// Streams a joint target (the arm's own safety layer checks it).
    fn servo_joints(&mut self, target: &[f64; ARM_JOINTS]) -> Result<(), DeviceError>;
    /// Stops all motion.
    fn stop(&mut self) -> Result<(), DeviceError>;
}

impl FollowerArm for crate::xarm::XArm {
    fn read_joints(&mut self) -> Result<[f64; ARM_JOINTS], DeviceError> {
        Ok(self.joint_positions()?)
    }

    fn servo_joints(&mut self, target: &[f64; ARM_JOINTS]) -> Result<(), DeviceError> {
        Ok(crate::xarm::XArm::servo_joints(self, target)?)
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(self.stop_arm()?)
    }
}

/// Episode control, from keys, a UI or a test.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoopCommand {
    /// Open an episode (ignored while one is open).
    Start,
    /// Commit the open episode.
    Save,
    /// Throw the open episode away.
    Discard,
    /// Commit any open episode and leave the loop (a closed command channel is not a stop: the
    /// loop then runs on to its tick limit or a fault).
    Stop,
}

/// Why a tick was not recorded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RejectReason {
    /// A camera had no new frame since the previous tick (stalled or unplugged).
    StaleCamera,
    /// A stream's sample was older than `max_skew_s`.
    Skew,
    /// The action source failed this tick (e.g. a teleop timeout).
    NoAction,
}

/// Quantiles of a timing series, s.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Quantiles {
    /// Samples.
    pub n: usize,
    /// Median.
    pub median_s: f64,
    /// 99th percentile.
    pub p99_s: f64,
    /// Maximum.
    pub max_s: f64,
}

impl Quantiles {
    fn of(values: &[i64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let mut v = values.to_vec();
        v.sort_unstable();
        let at = |q: f64| {
            let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
            v[rank - 1] as f64 * 1e-9
        };
        Self {
            n: v.len(),
            median_s: at(0.5),
            p99_s: at(0.99),
            max_s: v[v.len() - 1] as f64 * 1e-9,
        }
    }
}

/// What a loop run did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LoopSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Steps appended to episodes.
    pub recorded: u64,
    /// Steps rejected while an episode was open, by reason.
    pub rejected_stale_camera: u64,
    /// See [`RejectReason::Skew`].
    pub rejected_skew: u64,
    /// See [`RejectReason::NoAction`].
    pub rejected_no_action: u64,
    /// Deadlines missed by more than a whole period (ticks skipped to keep the phase).
    pub overruns: u64,
    /// Tick lateness against its deadline.
    pub jitter: Quantiles,
    /// Largest stream age at each tick.
    pub skew: Quantiles,
    /// Episodes committed, in order.
    pub episodes: Vec<EpisodeMeta>,
    /// Episodes discarded on request.
    pub discarded: u64,
    /// The error that ended the loop, if one did.
    pub ended_by: Option<String>,
}

/// The loop's devices and streams.
pub struct LoopDevices<'a> {
    /// Cameras, in the order their images are recorded.
    pub feeds: Vec<CameraFeed>,
    /// The FingerEye sensing service (its modules are recorded in its order).
    pub sensing: Option<&'a SensingService>,
    /// The follower hand.
    pub hand: &'a mut dyn Hand,
    /// The follower arm, if it is driven.
    pub arm: Option<&'a mut dyn FollowerArm>,
}

/// The dataset layout of a rig recording: every recorded camera with its capture stamp and sequence
/// number, joints with their read stamp, each module's ΔL, validity, wrench and frame stamp, the action.
pub fn dataset_spec(
    task: &str,
    cfg: &LoopConfig,
    feeds: &[CameraFeed],
    modules: &[String],
    with_arm: bool,
) -> Result<DatasetSpec, RecordError> {
    let (w, h) = cfg.image_size;
    let mut cameras = Vec::new();
    let mut arrays = Vec::new();
    let add_camera = |name: String,
                      role: CameraRole,
                      module: Option<String>,
                      full: (u32, u32),
                      k: &Intrinsics,
                      cameras: &mut Vec<CameraSpec>,
                      arrays: &mut Vec<ArraySpec>| {
        let sx = f64::from(w) / f64::from(full.0);
        let sy = f64::from(h) / f64::from(full.1);
        cameras.push(CameraSpec {
            name: name.clone(),
            role,
            module,
            width: w,
            height: h,
            // Area resampling maps pixel centres (x + ½)·s − ½.
            intrinsics: Intrinsics {
                fx: k.fx * sx,
                fy: k.fy * sy,
                cx: (k.cx + 0.5) * sx - 0.5,
                cy: (k.cy + 0.5) * sy - 0.5,
                distortion: k.distortion,
            },
        });
        arrays.push(ArraySpec::rgb(
            format!("obs/{name}/rgb"),
            u64::from(h),
            u64::from(w),
        ));
        arrays.push(ArraySpec::vector(
            format!("obs/{name}/capture_ns"),
            Dtype::I64,
            &["capture_ns"],
            "ns",
        ));
        arrays.push(ArraySpec::vector(
            format!("obs/{name}/seq"),
            Dtype::I64,
            &["seq"],
            "1",
        ));
    };
    for f in feeds {
        match &f.kind {
            FeedKind::Stereo {
                module, eye_size, ..
            } => {
                if f.intrinsics.len() != 2 {
                    return Err(RecordError::Camera {
                        camera: module.clone(),
                        message: "a stereo module needs intrinsics for its tip and root eyes"
                            .into(),
                    });
                }
                add_camera(
                    format!("{module}_tip"),
                    CameraRole::FingertipTip,
                    Some(module.clone()),
                    *eye_size,
                    &f.intrinsics[0],
                    &mut cameras,
                    &mut arrays,
                );
                add_camera(
                    format!("{module}_root"),
                    CameraRole::FingertipRoot,
                    Some(module.clone()),
                    *eye_size,
                    &f.intrinsics[1],
                    &mut cameras,
                    &mut arrays,
                );
            }
            FeedKind::Mono { name, role, size } => {
                let k = f.intrinsics.first().ok_or_else(|| RecordError::Camera {
                    camera: name.clone(),
                    message: "no intrinsics".into(),
                })?;
                add_camera(
                    name.clone(),
                    *role,
                    None,
                    *size,
                    k,
                    &mut cameras,
                    &mut arrays,
                );
            }
        }
    }
    let mut joints: Vec<String> = Vec::new();
    if with_arm {
        joints.extend((1..=ARM_JOINTS).map(|j| format!("xarm_j{j}")));
    }
    joints.extend((0..LEAP_JOINTS).map(|j| format!("leap_{j}")));
    let joint_refs: Vec<&str> = joints.iter().map(String::as_str).collect();
    arrays.push(ArraySpec::vector(
        "obs/joint_pos",
        Dtype::F32,
        &joint_refs,
        "rad",
    ));
    arrays.push(ArraySpec::vector(
        "obs/joint_read_ns",
        Dtype::I64,
        &["read_ns"],
        "ns",
    ));
    let dl = ["dx", "dy", "dz", "dthx", "dthy", "dthz"];
    let wr = ["fx", "fy", "fz", "tx", "ty", "tz"];
    for m in modules {
        arrays.push(ArraySpec::vector(
            format!("obs/{m}/delta_l"),
            Dtype::F32,
            &dl,
            "m|rad",
        ));
        arrays.push(ArraySpec::vector(
            format!("obs/{m}/delta_l_valid"),
            Dtype::U8,
            &["valid"],
            "1",
        ));
        arrays.push(ArraySpec::vector(
            format!("obs/{m}/wrench"),
            Dtype::F32,
            &wr,
            "N|N·m",
        ));
        arrays.push(ArraySpec::vector(
            format!("obs/{m}/sense_capture_ns"),
            Dtype::I64,
            &["capture_ns"],
            "ns",
        ));
    }
    arrays.push(ArraySpec::vector("action", Dtype::F32, &joint_refs, "rad"));
    let spec = DatasetSpec {
        format_version: fingereye_data::FORMAT_VERSION,
        task: task.to_string(),
        robot: if with_arm {
            "xarm7+leap_hand".into()
        } else {
            "leap_hand".into()
        },
        record_rate_hz: cfg.rate_hz,
        control_rate_hz: cfg.rate_hz,
        software_version: format!("fingereye {}", env!("CARGO_PKG_VERSION")),
        cameras,
        arrays,
    };
    spec.validate().map_err(|e| RecordError::Config {
        field: "dataset",
        message: e.to_string(),
    })?;
    Ok(spec)
}

/// Per-feed buffers, made once.
struct FeedBuffers {
    tip: RgbImage,
    root: RgbImage,
    resizer: AreaResizer,
    last_seq: Option<u64>,
}

/// The loop itself.
pub struct ControlLoop<'a> {
    cfg: LoopConfig,
    devices: LoopDevices<'a>,
    buffers: Vec<FeedBuffers>,
    samples: Vec<CameraSample>,
    modules: Vec<Option<ModuleReading>>,
    module_names: Vec<String>,
    hand_q: Vec<f64>,
    jitter: Vec<i64>,
    skew: Vec<i64>,
    action_failures: u32,
    frame: DataFrame,
    keys: FrameKeys,
}

/// The dataset keys of a step, made once: per camera (rgb, capture_ns, seq), per module (delta_l,
/// delta_l_valid, wrench, sense_capture_ns).
struct FrameKeys {
    cameras: Vec<[String; 3]>,
    modules: Vec<[String; 4]>,
}

fn put_u8(f: &mut DataFrame, key: &str, src: &[u8]) {
    match f.values.get_mut(key) {
        Some(Values::U8(v)) => {
            v.clear();
            v.extend_from_slice(src);
        }
        _ => {
            f.values.insert(key.to_string(), Values::U8(src.to_vec()));
        }
    }
}

fn put_i64(f: &mut DataFrame, key: &str, x: i64) {
    match f.values.get_mut(key) {
        Some(Values::I64(v)) => {
            v.clear();
            v.push(x);
        }
        _ => {
            f.values.insert(key.to_string(), Values::I64(vec![x]));
        }
    }
}

fn put_f32(f: &mut DataFrame, key: &str, src: impl Iterator<Item = f32>) {
    match f.values.get_mut(key) {
        Some(Values::F32(v)) => {
            v.clear();
            v.extend(src);
        }
        _ => {
            f.values.insert(key.to_string(), Values::F32(src.collect()));
        }
    }
}

fn sleep_until(deadline_ns: u64, spin_ns: u64) {
    loop {
        let now = monotonic_ns();
        if now >= deadline_ns {
            return;
        }
        let left = deadline_ns - now;
        if left > spin_ns {
            std::thread::sleep(Duration::from_nanos(left - spin_ns));
        } else {
            std::hint::spin_loop();
        }
    }
}

impl<'a> ControlLoop<'a> {
    /// Prepares the buffers of every feed.
    pub fn new(cfg: LoopConfig, devices: LoopDevices<'a>) -> Result<Self, RecordError> {
        cfg.validate()?;
        let (w, h) = cfg.image_size;
        let mut buffers = Vec::new();
        let mut samples = Vec::new();
        for f in &devices.feeds {
            let (size, names) = match &f.kind {
                FeedKind::Stereo {
                    module, eye_size, ..
                } => (
                    *eye_size,
                    vec![format!("{module}_tip"), format!("{module}_root")],
                ),
                FeedKind::Mono { name, size, .. } => (*size, vec![name.clone()]),
            };
            let resizer = AreaResizer::new(size, (w, h)).ok_or_else(|| RecordError::Camera {
                camera: names[0].clone(),
                message: format!(
                    "frames of {}×{} cannot be downscaled to {w}×{h}",
                    size.0, size.1
                ),
            })?;
            buffers.push(FeedBuffers {
                tip: RgbImage::new(size.0, size.1),
                root: RgbImage::new(size.0, size.1),
                resizer,
                last_seq: None,
            });
            for n in names {
                samples.push(CameraSample {
                    name: n,
                    image: RgbImage::new(w, h),
                    capture_ns: 0,
                    seq: 0,
                    fresh: false,
                });
            }
        }
        let module_names = devices
            .sensing
            .map(|s| s.module_names().to_vec())
            .unwrap_or_default();
        let hand_q = vec![0.0; devices.hand.joint_count()];
        let keys = FrameKeys {
            cameras: samples
                .iter()
                .map(|c| {
                    let n = &c.name;
                    [
                        format!("obs/{n}/rgb"),
                        format!("obs/{n}/capture_ns"),
                        format!("obs/{n}/seq"),
                    ]
                })
                .collect(),
            modules: module_names
                .iter()
                .map(|m| {
                    [
                        format!("obs/{m}/delta_l"),
                        format!("obs/{m}/delta_l_valid"),
                        format!("obs/{m}/wrench"),
                        format!("obs/{m}/sense_capture_ns"),
                    ]
                })
                .collect(),
        };
        Ok(Self {
            modules: vec![None; module_names.len()],
            module_names,
            cfg,
            devices,
            buffers,
            samples,
            hand_q,
            jitter: Vec::with_capacity(1 << 16),
            skew: Vec::with_capacity(1 << 16),
            action_failures: 0,
            frame: DataFrame::new(0),
            keys,
        })
    }

    /// The modules recorded, in order.
    pub fn module_names(&self) -> &[String] {
        &self.module_names
    }

    /// Samples every camera; returns the oldest capture stamp and whether every camera was fresh.
    fn sample_cameras(&mut self) -> Result<(u64, bool), RecordError> {
        let mut oldest = u64::MAX;
        let mut all_fresh = true;
        let mut slot = 0;
        for (f, b) in self.devices.feeds.iter().zip(&mut self.buffers) {
            let frame = f.stream.latest();
            let fresh = match (&frame, b.last_seq) {
                (Some(fr), Some(prev)) => fr.seq > prev,
                (Some(_), None) => true,
                (None, _) => false,
            };
            all_fresh &= fresh;
            let n_eyes = match f.kind {
                FeedKind::Stereo { .. } => 2,
                FeedKind::Mono { .. } => 1,
            };
            if let Some(fr) = frame.as_ref().filter(|_| fresh) {
                b.last_seq = Some(fr.seq);
                oldest = oldest.min(fr.timestamp_ns);
                match &f.kind {
                    FeedKind::Stereo { split, module, .. } => {
                        split
                            .split_into(&fr.image, &mut b.tip, &mut b.root)
                            .map_err(|e| RecordError::Camera {
                                camera: module.clone(),
                                message: e.to_string(),
                            })?;
                        let ok_tip = b.resizer.resize_into(&b.tip, &mut self.samples[slot].image);
                        let ok_root = b
                            .resizer
                            .resize_into(&b.root, &mut self.samples[slot + 1].image);
                        if !(ok_tip && ok_root) {
                            return Err(RecordError::Camera {
                                camera: module.clone(),
                                message: format!(
                                    "eyes of {}×{} do not match the configured eye size",
                                    b.tip.width(),
                                    b.tip.height()
                                ),
                            });
                        }
                    }
                    FeedKind::Mono { name, .. } => {
                        if !b
                            .resizer
                            .resize_into(&fr.image, &mut self.samples[slot].image)
                        {
                            return Err(RecordError::Camera {
                                camera: name.clone(),
                                message: format!(
                                    "frame of {}×{} does not match the configured size",
                                    fr.image.width(),
                                    fr.image.height()
                                ),
                            });
                        }
                    }
                }
                for s in &mut self.samples[slot..slot + n_eyes] {
                    s.capture_ns = fr.timestamp_ns;
                    s.seq = fr.seq;
                    s.fresh = true;
                }
            } else {
                for s in &mut self.samples[slot..slot + n_eyes] {
                    s.fresh = false;
                }
            }
            slot += n_eyes;
        }
        Ok((oldest, all_fresh))
    }

    /// Writes this tick's step into the reused dataset frame (buffers and keys are reused, so the
    /// hot path does not allocate once the first step has sized them).
    fn fill_frame(
        &mut self,
        tick_ns: u64,
        read_ns: u64,
        arm_q: Option<&[f64; 7]>,
        action: &Action,
    ) {
        let f = &mut self.frame;
        f.timestamp_ns = i64::try_from(tick_ns).unwrap_or(i64::MAX);
        let ns = |x: u64| i64::try_from(x).unwrap_or(i64::MAX);
        for (s, k) in self.samples.iter().zip(&self.keys.cameras) {
            put_u8(f, &k[0], s.image.as_raw());
            put_i64(f, &k[1], ns(s.capture_ns));
            put_i64(f, &k[2], ns(s.seq));
        }
        let arm = arm_q.into_iter().flatten().copied();
        let hand = self.hand_q.iter().copied();
        put_f32(f, "obs/joint_pos", arm.chain(hand).map(|x| x as f32));
        put_i64(f, "obs/joint_read_ns", ns(read_ns));
        for (r, k) in self.modules.iter().zip(&self.keys.modules) {
            let dl = r.and_then(|r| r.delta_l);
            let wrench = r.and_then(|r| r.wrench);
            put_f32(
                f,
                &k[0],
                (0..6).map(|i| dl.map_or(f32::NAN, |d| d[i] as f32)),
            );
            put_u8(f, &k[1], &[u8::from(dl.is_some())]);
            put_f32(
                f,
                &k[2],
                (0..6).map(|i| wrench.map_or(f32::NAN, |w| w[i] as f32)),
            );
            put_i64(f, &k[3], r.map_or(0, |r| ns(r.capture_ns)));
        }
        let arm_target = arm_q.map(|q| action.arm.unwrap_or(*q));
        let a = arm_target.into_iter().flatten().chain(action.hand);
        put_f32(f, "action", a.map(|x| x as f32));
    }

    /// One tick: waits for its deadline, samples everything, asks for and sends the action. `Err`
    /// carries the device failure that must end the loop.
    fn step(
        &mut self,
        ticker: &mut Ticker,
        summary: &mut LoopSummary,
        actions: &mut dyn ActionSource,
    ) -> Result<Result<Step, String>, RecordError> {
        let tick = ticker.wait(summary);
        summary.ticks += 1;
        let (oldest_camera, cameras_fresh) = self.sample_cameras()?;
        let mut oldest = oldest_camera;
        if let Some(s) = self.devices.sensing {
            for (i, m) in self.modules.iter_mut().enumerate() {
                *m = s.reading(i);
                if let Some(r) = m {
                    oldest = oldest.min(r.capture_ns);
                }
            }
        }
        let read_ns = monotonic_ns();
        if let Err(e) = self.devices.hand.read_positions(&mut self.hand_q) {
            return Ok(Err(format!("follower hand: {e}")));
        }
        let arm_q = match self.devices.arm.as_deref_mut() {
            Some(arm) => match arm.read_joints() {
                Ok(q) => Some(q),
                Err(e) => return Ok(Err(format!("follower arm: {e}"))),
            },
            None => None,
        };
        let skew = if oldest == u64::MAX {
            u64::MAX
        } else {
            tick.saturating_sub(oldest)
        };
        self.skew.push(i64::try_from(skew).unwrap_or(i64::MAX));
        self.jitter.push(ticker.last_late);

        let obs = Observation {
            tick_ns: tick,
            cameras: &self.samples,
            modules: &self.modules,
            module_names: &self.module_names,
            hand: &self.hand_q,
            arm: arm_q.as_ref(),
        };
        let action = match actions.act(&obs) {
            Ok(a) => {
                self.action_failures = 0;
                Some(a)
            }
            Err(e) => {
                self.action_failures += 1;
                tracing::warn!("no action this tick: {e}");
                if self.action_failures > self.cfg.max_action_failures {
                    return Ok(Err(format!(
                        "action source failed {} ticks in a row: {e}",
                        self.action_failures
                    )));
                }
                None
            }
        };
        if let Some(a) = &action {
            if let Err(e) = self.devices.hand.command_positions(&a.hand) {
                return Ok(Err(format!("follower hand: {e}")));
            }
            if let (Some(arm), Some(target)) = (self.devices.arm.as_deref_mut(), a.arm.as_ref()) {
                if let Err(e) = arm.servo_joints(target) {
                    return Ok(Err(format!("follower arm: {e}")));
                }
            }
        }
        let max_skew = (self.cfg.max_skew_s * 1e9) as u64;
        let reject = if action.is_none() {
            Some(RejectReason::NoAction)
        } else if !cameras_fresh {
            Some(RejectReason::StaleCamera)
        } else if skew > max_skew {
            Some(RejectReason::Skew)
        } else {
            None
        };
        Ok(Ok(Step {
            tick,
            read_ns,
            arm_q,
            action,
            reject,
        }))
    }

    /// Runs until [`LoopCommand::Stop`], `max_ticks`, or a device error; records into `dataset`
    /// (when given) between Start and Save/Discard.
    pub fn run(
        &mut self,
        mut dataset: Option<&mut Dataset>,
        actions: &mut dyn ActionSource,
        commands: &Receiver<LoopCommand>,
        max_ticks: Option<u64>,
    ) -> Result<LoopSummary, RecordError> {
        let mut ticker = Ticker::new(self.cfg.period_ns(), (self.cfg.spin_s * 1e9) as u64);
        let mut summary = LoopSummary::default();
        let mut ended_by: Option<String> = None;
        let out_of_ticks = |s: &LoopSummary| max_ticks.is_some_and(|m| s.ticks >= m);
        'idle: while !out_of_ticks(&summary) {
            let mut start = false;
            loop {
                match commands.try_recv() {
                    // Commands after a Start stay queued for the episode it opens.
                    Ok(LoopCommand::Start) => {
                        start = true;
                        break;
                    }
                    Ok(LoopCommand::Save | LoopCommand::Discard) => {}
                    Ok(LoopCommand::Stop) => break 'idle,
                    // No more commands (the sender is gone): run on to `max_ticks` or a fault.
                    Err(TryRecvError::Empty | TryRecvError::Disconnected) => break,
                }
            }
            if start {
                if let Some(ds) = dataset.as_deref_mut() {
                    let mut ep = ds.begin_episode()?;
                    let mut rejected: Vec<(u64, RejectReason)> = Vec::new();
                    actions.reset();
                    tracing::info!("episode started");
                    let mut stop_after = false;
                    let end = loop {
                        if out_of_ticks(&summary) {
                            stop_after = true;
                            break EpisodeEnd::Save;
                        }
                        let mut cmd = None;
                        loop {
                            match commands.try_recv() {
                                Ok(LoopCommand::Start) => {}
                                // Whatever follows the command that ends this episode stays
                                // queued for the next one.
                                Ok(c @ (LoopCommand::Save | LoopCommand::Discard)) => {
                                    cmd = Some(c);
                                    break;
                                }
                                Ok(LoopCommand::Stop) => {
                                    stop_after = true;
                                    cmd = Some(LoopCommand::Save);
                                    break;
                                }
                                Err(TryRecvError::Empty | TryRecvError::Disconnected) => break,
                            }
                        }
                        match cmd {
                            Some(LoopCommand::Discard) => break EpisodeEnd::Discard,
                            Some(_) => break EpisodeEnd::Save,
                            None => {}
                        }
                        match self.step(&mut ticker, &mut summary, actions)? {
                            Ok(st) => match (st.reject, st.action) {
                                (None, Some(a)) => {
                                    self.fill_frame(st.tick, st.read_ns, st.arm_q.as_ref(), &a);
                                    ep.append(&self.frame)?;
                                    summary.recorded += 1;
                                }
                                (Some(r), _) => {
                                    match r {
                                        RejectReason::StaleCamera => {
                                            summary.rejected_stale_camera += 1
                                        }
                                        RejectReason::Skew => summary.rejected_skew += 1,
                                        RejectReason::NoAction => summary.rejected_no_action += 1,
                                    }
                                    rejected.push((st.tick, r));
                                }
                                (None, None) => {}
                            },
                            Err(e) => {
                                ended_by = Some(e);
                                stop_after = true;
                                break EpisodeEnd::Save;
                            }
                        }
                    };
                    match end {
                        EpisodeEnd::Discard => {
                            ep.discard()?;
                            summary.discarded += 1;
                        }
                        // Nothing recorded is lost: whatever ended the episode, what it holds is
                        // committed (an empty one is dropped).
                        EpisodeEnd::Save if ep.is_empty() => {
                            ep.discard()?;
                        }
                        EpisodeEnd::Save => {
                            summary
                                .episodes
                                .push(finish(ep, &rejected, ended_by.as_deref())?);
                        }
                    }
                    if stop_after {
                        break 'idle;
                    }
                    continue;
                }
            }
            if let Err(e) = self.step(&mut ticker, &mut summary, actions)? {
                ended_by = Some(e);
                break;
            }
        }
        if ended_by.is_some() {
            if let Some(arm) = self.devices.arm.as_deref_mut() {
                if let Err(e) = arm.stop() {
                    tracing::error!("stopping the arm after the failure: {e}");
                }
            }
        }
        summary.jitter = Quantiles::of(&self.jitter);
        summary.skew = Quantiles::of(&self.skew);
        summary.ended_by = ended_by;
        Ok(summary)
    }
}

enum EpisodeEnd {
    Save,
    Discard,
}

/// What one tick produced.
struct Step {
    tick: u64,
    read_ns: u64,
    arm_q: Option<[f64; ARM_JOINTS]>,
    action: Option<Action>,
    reject: Option<RejectReason>,
}

/// Absolute-deadline tick scheduling.
struct Ticker {
    t0: u64,
    k: u64,
    period: u64,
    spin: u64,
    last_late: i64,
}

impl Ticker {
    fn new(period: u64, spin: u64) -> Self {
        Self {
            t0: monotonic_ns() + period,
            k: 0,
            period,
            spin,
            last_late: 0,
        }
    }

    /// Waits for the next deadline; returns the tick time. A tick later than a whole period skips
    /// the deadlines it missed (counted as overruns) so the phase is kept.
    fn wait(&mut self, summary: &mut LoopSummary) -> u64 {
        let deadline = self.t0 + self.k * self.period;
        sleep_until(deadline, self.spin);
        let tick = monotonic_ns();
        let late = tick.saturating_sub(deadline);
        self.last_late = i64::try_from(late).unwrap_or(i64::MAX);
        if late > self.period {
            let skipped = late / self.period;
            summary.overruns += skipped;
            self.k += skipped;
        }
        self.k += 1;
        tick
    }
}

fn finish(
    mut ep: fingereye_data::EpisodeWriter<'_>,
    rejected: &[(u64, RejectReason)],
    ended_by: Option<&str>,
) -> Result<EpisodeMeta, RecordError> {
    ep.set_attr(
        "rejected_steps",
        serde_json::json!(rejected
            .iter()
            .map(|(t, r)| serde_json::json!({ "tick_ns": t, "reason": r }))
            .collect::<Vec<_>>()),
    );
    if let Some(e) = ended_by {
        ep.set_attr("ended_by", serde_json::json!(e));
    }
    Ok(ep.commit()?)
}
