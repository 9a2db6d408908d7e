//! The real rig (or its fakes) as an [`Env`], the teleoperation leader as an [`ActionSource`], and the
//! deadline-scheduled runner shared by `record` and `deploy`.
//!
//! Every tick (10 Hz by default) the runner waits for its absolute deadline (`t0 + k·period`, so a late
//! tick does not shift the ones after it), the rig samples the newest frame of every camera, the newest
//! reading of every FingerEye module and the follower's joints, each with its CLOCK_MONOTONIC stamp; the
//! source chooses the action, the rig sends it to the follower hand and arm and, while an episode is
//! open, the step is appended through the dataset recorder. A step whose streams are older than
//! `max_skew_s` at the tick, or whose camera has no new frame, or whose source failed, is rejected
//! (counted, with its reason) instead of being recorded with stale or invented data; the dataset then
//! shows the gap in its timestamps.
//!
//! Faults end in documented behaviour: a camera that unplugs is rejoined by its stream and its steps are
//! rejected meanwhile; a hand, arm or repeated action-source failure commits what the open episode holds
//! (attribute `ended_by`), stops the arm and ends the loop with that error in [`LoopSummary::ended_by`].

use std::sync::mpsc::{Receiver, TryRecvError};
use std::time::{Duration, Instant};

use fingereye_control::{DeviceError, Hand, JointLayout};
use fingereye_data::keys::specs;
use fingereye_data::{
    CameraModel, CameraRole, CameraSpec, Dataset, DatasetSpec, EpisodeMeta, Frame,
};
use fingereye_hw::clock::monotonic_ns;
use fingereye_hw::record::{
    CameraFeed, FeedKind, FollowerArm, LoopConfig, OpenEpisode, RecordError, TeleopActions,
};
use fingereye_hw::resize::AreaResizer;
use fingereye_hw::sensing_service::SensingService;
use fingereye_hw::teleop::{ARM_JOINTS, LEAP_JOINTS};
use fingereye_sim::Evaluation;
use image::RgbImage;
use serde::Serialize;

use crate::env::{Env, Privileged};
use crate::observation::{CameraFrame, ModuleFrame, Needs, Observation, Reject};
use crate::record::FrameBuilder;
use crate::source::{ActionSource, EpisodeStart};
use crate::{EpisodeError, Result};

/// The dataset layout of a rig recording: every recorded camera with its capture stamp and sequence
/// number, joints with their read stamp, each module's ΔL, validity, wrench and frame stamp, the action
/// (named and ordered by `joints`, the devices' [`rig_joint_layout`]: arm first when there is one).
pub fn rig_dataset_spec(
    task: &str,
    cfg: &LoopConfig,
    feeds: &[CameraFeed],
    modules: &[String],
    joints: &JointLayout,
) -> Result<DatasetSpec, RecordError> {
    let (w, h) = cfg.image_size;
    let mut cameras = Vec::new();
    let mut arrays = Vec::new();
    let mut add_camera = |name: String,
                          role: CameraRole,
                          module: Option<String>,
                          captured: (u32, u32),
                          k: &CameraModel|
     -> Result<(), RecordError> {
        // The lens must describe the images the stream delivers, or the recorded calibration is wrong.
        if (k.width, k.height) != captured {
            return Err(RecordError::Camera {
                camera: name,
                message: format!(
                    "its camera model is for {}×{} images but the stream delivers {}×{}",
                    k.width, k.height, captured.0, captured.1
                ),
            });
        }
        cameras.push(CameraSpec {
            name: name.clone(),
            role,
            module,
            // Area resampling to the recorded size keeps the lens on the same part of the sensor.
            camera: k.scaled(w, h),
        });
        arrays.push(specs::rgb(&name, h, w));
        arrays.push(specs::capture_ns(&name));
        arrays.push(specs::seq(&name));
        Ok(())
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
                )?;
                add_camera(
                    format!("{module}_root"),
                    CameraRole::FingertipRoot,
                    Some(module.clone()),
                    *eye_size,
                    &f.intrinsics[1],
                )?;
            }
            FeedKind::Mono { name, role, size } => {
                let k = f.intrinsics.first().ok_or_else(|| RecordError::Camera {
                    camera: name.clone(),
                    message: "no intrinsics".into(),
                })?;
                add_camera(name.clone(), *role, None, *size, k)?;
            }
        }
    }
    let joint_names = joints.names();
    let joint_refs: Vec<&str> = joint_names.iter().map(String::as_str).collect();
    arrays.push(specs::joint_pos(&joint_refs));
    arrays.push(specs::joint_read_ns());
    for m in modules {
        arrays.push(specs::delta_l(m));
        arrays.push(specs::delta_l_valid(m));
        arrays.push(specs::wrench(m));
        arrays.push(specs::sense_capture_ns(m));
    }
    arrays.push(specs::action(&joint_refs, "rad"));
    let spec = DatasetSpec {
        format_version: fingereye_data::FORMAT_VERSION,
        task: task.to_string(),
        robot: joints.robot(),
        record_rate_hz: cfg.rate_hz,
        control_rate_hz: cfg.rate_hz,
        software_version: format!("fingereye {}", env!("CARGO_PKG_VERSION")),
        cameras,
        arrays,
    };
    spec.validate().map_err(fingereye_data::DataError::Spec)?;
    Ok(spec)
}

/// The rig's joint (and action) vector as its devices declare it: the arm's joints when there is an
/// arm (`xarm_j1..7`), then the hand's (`leap_0..15`).
pub fn rig_joint_layout(hand: &dyn Hand, arm: Option<&dyn FollowerArm>) -> JointLayout {
    JointLayout::new(
        arm.map(|a| a.joint_group())
            .into_iter()
            .chain([hand.joint_group()]),
    )
}

/// The rig's devices and streams.
pub struct RigDevices<'a> {
    /// Cameras, in the order their images are recorded.
    pub feeds: Vec<CameraFeed>,
    /// The FingerEye sensing service (its modules are recorded in its order).
    pub sensing: Option<&'a SensingService>,
    /// The follower hand.
    pub hand: &'a mut dyn Hand,
    /// The follower arm, if it is driven.
    pub arm: Option<&'a mut dyn FollowerArm>,
}

/// Per-feed buffers, made once.
struct FeedBuffers {
    tip: RgbImage,
    root: RgbImage,
    resizer: AreaResizer,
    last_seq: Option<u64>,
}

/// A device failure, as the loop reports it (`follower hand: …`).
fn device(what: &str, source: DeviceError) -> EpisodeError {
    EpisodeError::Device {
        what: what.to_owned(),
        source,
    }
}

/// The rig as one environment.
pub struct RigEnv<'a> {
    cfg: LoopConfig,
    devices: RigDevices<'a>,
    buffers: Vec<FeedBuffers>,
    obs: Observation,
    hand_q: Vec<f64>,
    arm_q: Option<[f64; ARM_JOINTS]>,
    applied: Vec<f32>,
    /// The hand's part of the last action, rad (kept to send it without allocating).
    hand_cmd: Vec<f64>,
    joints: JointLayout,
    spec: DatasetSpec,
    tick_ns: u64,
    skew_ns: u64,
    made_safe: bool,
}

impl<'a> RigEnv<'a> {
    /// The rig of `devices` recording `task` with the loop settings `cfg`.
    pub fn new(task: &str, cfg: LoopConfig, devices: RigDevices<'a>) -> Result<Self> {
        cfg.validate()?;
        let (w, h) = cfg.image_size;
        let mut buffers = Vec::new();
        let mut cameras = Vec::new();
        for f in &devices.feeds {
            let (size, names) = match &f.kind {
                FeedKind::Stereo {
                    module, eye_size, ..
                } => (
                    *eye_size,
                    vec![
                        (
                            format!("{module}_tip"),
                            CameraRole::FingertipTip,
                            Some(module.clone()),
                        ),
                        (
                            format!("{module}_root"),
                            CameraRole::FingertipRoot,
                            Some(module.clone()),
                        ),
                    ],
                ),
                FeedKind::Mono { name, role, size } => (*size, vec![(name.clone(), *role, None)]),
            };
            let resizer = AreaResizer::new(size, (w, h)).ok_or_else(|| RecordError::Camera {
                camera: names[0].0.clone(),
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
            for (name, role, module) in names {
                cameras.push(CameraFrame {
                    name,
                    role,
                    module,
                    image: RgbImage::new(w, h),
                    capture_ns: 0,
                    seq: 0,
                    fresh: false,
                });
            }
        }
        let module_names: Vec<String> = devices
            .sensing
            .map(|s| s.module_names().to_vec())
            .unwrap_or_default();
        let joints = rig_joint_layout(&*devices.hand, devices.arm.as_deref());
        let spec = rig_dataset_spec(task, &cfg, &devices.feeds, &module_names, &joints)?;
        let hand_q = vec![0.0; devices.hand.joint_count()];
        let obs = Observation {
            cameras,
            modules: module_names
                .iter()
                .map(|m| ModuleFrame {
                    module: m.clone(),
                    delta_l: None,
                    delta_l_true: None,
                    wrench: None,
                    capture_ns: 0,
                    fresh: false,
                })
                .collect(),
            joint_pos: Vec::with_capacity(joints.len()),
            ..Observation::default()
        };
        Ok(Self {
            cfg,
            devices,
            buffers,
            obs,
            hand_q,
            arm_q: None,
            applied: Vec::with_capacity(joints.len()),
            hand_cmd: Vec::with_capacity(joints.len()),
            joints,
            spec,
            tick_ns: 0,
            skew_ns: 0,
            made_safe: false,
        })
    }

    /// The loop settings.
    pub fn config(&self) -> &LoopConfig {
        &self.cfg
    }

    /// The modules recorded, in order.
    pub fn module_names(&self) -> Vec<String> {
        self.obs.modules.iter().map(|m| m.module.clone()).collect()
    }

    /// The age of the oldest stream at the last observation, ns (`u64::MAX` when no stream had data).
    pub fn skew_ns(&self) -> u64 {
        self.skew_ns
    }

    /// Sets the tick time the next observation is stamped with.
    pub fn set_tick(&mut self, tick_ns: u64) {
        self.tick_ns = tick_ns;
    }

    /// Stops the arm and puts the hand in its safe state ([`Hand::go_safe`]); done once, by the loop's
    /// end or else by this environment's drop (an error return, a panic), so no exit path leaves the
    /// rig moving. Failures are logged: on an exit path there is nothing else left to do with them.
    pub fn make_safe(&mut self) {
        if self.made_safe {
            return;
        }
        self.made_safe = true;
        if let Some(arm) = self.devices.arm.as_deref_mut() {
            if let Err(e) = arm.stop() {
                tracing::error!("stopping the follower arm: {e}");
            }
        }
        if let Err(e) = self.devices.hand.go_safe() {
            tracing::error!("putting the follower hand in its safe state: {e}");
        }
        tracing::info!("rig left safe: arm stopped, hand in its safe state");
    }

    /// Samples every camera; returns the oldest capture stamp and whether every camera was fresh.
    fn sample_cameras(&mut self) -> Result<(u64, bool)> {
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
                            .map_err(|e| RecordError::Split {
                                camera: module.clone(),
                                source: Box::new(e),
                            })?;
                        let ok_tip = b
                            .resizer
                            .resize_into(&b.tip, &mut self.obs.cameras[slot].image);
                        let ok_root = b
                            .resizer
                            .resize_into(&b.root, &mut self.obs.cameras[slot + 1].image);
                        if !(ok_tip && ok_root) {
                            return Err(RecordError::Camera {
                                camera: module.clone(),
                                message: format!(
                                    "eyes of {}×{} do not match the configured eye size",
                                    b.tip.width(),
                                    b.tip.height()
                                ),
                            }
                            .into());
                        }
                    }
                    FeedKind::Mono { name, .. } => {
                        if !b
                            .resizer
                            .resize_into(&fr.image, &mut self.obs.cameras[slot].image)
                        {
                            return Err(RecordError::Camera {
                                camera: name.clone(),
                                message: format!(
                                    "frame of {}×{} does not match the configured size",
                                    fr.image.width(),
                                    fr.image.height()
                                ),
                            }
                            .into());
                        }
                    }
                }
                let stamp = i64::try_from(fr.timestamp_ns).unwrap_or(i64::MAX);
                let seq = i64::try_from(fr.seq).unwrap_or(i64::MAX);
                for c in &mut self.obs.cameras[slot..slot + n_eyes] {
                    c.capture_ns = stamp;
                    c.seq = seq;
                    c.fresh = true;
                }
            } else {
                for c in &mut self.obs.cameras[slot..slot + n_eyes] {
                    c.fresh = false;
                }
            }
            slot += n_eyes;
        }
        Ok((oldest, all_fresh))
    }
}

impl Env for RigEnv<'_> {
    fn num_envs(&self) -> usize {
        1
    }

    fn dataset_spec(&self) -> DatasetSpec {
        self.spec.clone()
    }

    fn action_names(&self) -> Vec<String> {
        self.joints.names()
    }

    fn episode_steps(&self) -> usize {
        usize::MAX
    }

    fn reset(&mut self, _env: usize, _seed: u64) -> Result<()> {
        self.obs.step = 0;
        Ok(())
    }

    fn observe(&mut self, _needs: &[Needs]) -> Result<()> {
        // Every stream is sampled every tick: the freshness and skew checks need them all.
        let (oldest_camera, cameras_fresh) = self.sample_cameras()?;
        let mut oldest = oldest_camera;
        if let Some(s) = self.devices.sensing {
            for (i, m) in self.obs.modules.iter_mut().enumerate() {
                let r = s.reading(i);
                m.delta_l = r.and_then(|r| r.delta_l);
                m.wrench = r.and_then(|r| r.wrench);
                m.capture_ns = r.map_or(0, |r| i64::try_from(r.capture_ns).unwrap_or(i64::MAX));
                m.fresh = r.is_some();
                if let Some(r) = r {
                    oldest = oldest.min(r.capture_ns);
                }
            }
        }
        let read_ns = monotonic_ns();
        self.devices
            .hand
            .read_positions(&mut self.hand_q)
            .map_err(|e| device("follower hand", e))?;
        self.arm_q = match self.devices.arm.as_deref_mut() {
            Some(arm) => Some(arm.read_joints().map_err(|e| device("follower arm", e))?),
            None => None,
        };
        let o = &mut self.obs;
        o.stamp_ns = i64::try_from(self.tick_ns).unwrap_or(i64::MAX);
        o.joint_read_ns = i64::try_from(read_ns).unwrap_or(i64::MAX);
        o.joint_pos.clear();
        if let Some(a) = &self.arm_q {
            o.joint_pos.extend_from_slice(a);
        }
        o.joint_pos.extend_from_slice(&self.hand_q);
        self.skew_ns = if oldest == u64::MAX {
            u64::MAX
        } else {
            self.tick_ns.saturating_sub(oldest)
        };
        let max_skew = (self.cfg.max_skew_s * 1e9) as u64;
        o.reject = if !cameras_fresh {
            Some(Reject::StaleCamera)
        } else if self.skew_ns > max_skew {
            Some(Reject::Skew)
        } else {
            None
        };
        Ok(())
    }

    fn observation(&self, _env: usize) -> &Observation {
        &self.obs
    }

    fn apply(&mut self, _env: usize, action: &[f32]) -> Result<()> {
        // The layout is arm then hand (rig_joint_layout); an action may leave the arm out, and then
        // the arm holds.
        let mut parts = self.joints.split(action).map_err(EpisodeError::Action)?;
        let (arm_part, hand_part) = match (parts.next(), parts.next(), parts.next()) {
            (Some(arm), Some(Some(hand)), None) => (arm, hand),
            (Some(Some(hand)), None, None) => (None, hand),
            _ => {
                return Err(EpisodeError::Config(
                    "the rig's joint layout is not [arm,] hand".into(),
                ))
            }
        };
        let arm_target = arm_part.map(|a| {
            let mut target = [0.0; ARM_JOINTS];
            for (t, &x) in target.iter_mut().zip(a) {
                *t = f64::from(x);
            }
            target
        });
        self.hand_cmd.clear();
        self.hand_cmd
            .extend(hand_part.iter().map(|&x| f64::from(x)));
        let hand = &self.hand_cmd;
        if action.iter().any(|a| !a.is_finite()) {
            return Err(EpisodeError::Config(
                "an action with a value that is not finite was not sent".into(),
            ));
        }
        self.devices
            .hand
            .command_positions(hand)
            .map_err(|e| device("follower hand", e))?;
        if let (Some(arm), Some(target)) = (self.devices.arm.as_deref_mut(), arm_target.as_ref()) {
            arm.servo_joints(target)
                .map_err(|e| device("follower arm", e))?;
        }
        // What was sent, in the recorded layout: an arm that was not commanded holds where it was.
        self.applied.clear();
        if let Some(q) = self.arm_q {
            let a = arm_target.unwrap_or(q);
            self.applied.extend(a.iter().map(|&x| x as f32));
        }
        self.applied.extend(hand.iter().map(|&x| x as f32));
        Ok(())
    }

    fn applied_action(&self, _env: usize) -> &[f32] {
        &self.applied
    }

    fn advance(&mut self, _active: &[bool]) -> Result<()> {
        self.obs.step += 1;
        Ok(())
    }

    fn verdict(&self, _env: usize) -> Option<Evaluation> {
        None
    }

    fn privileged(&self, _env: usize) -> Option<Privileged<'_>> {
        None
    }
}

/// The teleoperation leader as an action source: hand only (16 values), or arm and hand (23).
pub struct LeaderSource(pub TeleopActions);

impl ActionSource for LeaderSource {
    fn name(&self) -> String {
        "teleop leader".into()
    }

    fn begin(&mut self, _envs: &dyn Env, _env: usize, _start: EpisodeStart) -> Result<()> {
        Ok(())
    }

    fn needs(&self, _env: usize) -> Needs {
        Needs::NONE
    }

    fn act(&mut self, _envs: &dyn Env, ids: &[usize], actions: &mut [Vec<f32>]) -> Result<()> {
        let a = self.0.act().map_err(|e| device("teleop leader", e))?;
        for out in actions.iter_mut().take(ids.len()) {
            out.clear();
            if let Some(arm) = a.arm {
                out.extend(arm.iter().map(|&x| x as f32));
            }
            out.extend(a.hand.iter().map(|&x| x as f32));
        }
        Ok(())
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
    /// Deadlines missed by more than a whole period (ticks skipped to keep the phase), over the run.
    pub overruns: u64,
    /// Overruns during each episode, in order (saved and discarded ones).
    pub episode_overruns: Vec<u64>,
    /// Ticks whose work (observe, act, apply, record) took longer than the period.
    pub long_ticks: u64,
    /// Work time of a tick.
    pub work: Quantiles,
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

/// Absolute-deadline tick scheduling.
struct Ticker {
    t0: u64,
    k: u64,
    period: u64,
    spin: u64,
    last_late: i64,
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

    /// Waits for the next deadline; returns the tick time and the deadlines skipped. A tick later than a
    /// whole period skips the deadlines it missed (counted as overruns) so the phase is kept.
    fn wait(&mut self) -> (u64, u64) {
        let deadline = self.t0 + self.k * self.period;
        sleep_until(deadline, self.spin);
        let tick = monotonic_ns();
        let late = tick.saturating_sub(deadline);
        self.last_late = i64::try_from(late).unwrap_or(i64::MAX);
        let mut skipped = 0;
        if late > self.period {
            skipped = late / self.period;
            self.k += skipped;
        }
        self.k += 1;
        (tick, skipped)
    }
}

impl Drop for RigEnv<'_> {
    fn drop(&mut self) {
        self.make_safe();
    }
}

enum EpisodeEnd {
    Save,
    Discard,
}

/// The state of one run of [`run_realtime`].
struct Realtime<'s> {
    ticker: Ticker,
    summary: LoopSummary,
    jitter: Vec<i64>,
    skew: Vec<i64>,
    work: Vec<i64>,
    failures: u32,
    action: Vec<Vec<f32>>,
    frame: Frame,
    source: &'s mut dyn ActionSource,
}

/// What one tick produced.
enum Tick {
    /// A step to record (or reject, with its reason).
    Step(Option<RejectReason>),
    /// A device failure that ends the loop.
    Fault(String),
}

impl Realtime<'_> {
    /// One tick: waits for its deadline, observes, asks for and sends the action.
    fn tick(&mut self, env: &mut RigEnv<'_>) -> Result<Tick> {
        let (tick, skipped) = self.ticker.wait();
        self.summary.overruns += skipped;
        if let Some(o) = self
            .summary
            .episode_overruns
            .last_mut()
            .filter(|_| skipped > 0)
        {
            *o += skipped;
        }
        let start = Instant::now();
        self.summary.ticks += 1;
        if let Some(cause) = fingereye_hw::safety::stop_cause() {
            return Ok(Tick::Fault(cause.to_string()));
        }
        env.set_tick(tick);
        let needs = [self.source.needs(0)];
        match env.observe(&needs) {
            Ok(()) => {}
            Err(EpisodeError::Device { what, source }) => {
                return Ok(Tick::Fault(format!("{what}: {source}")))
            }
            Err(e) => return Err(e),
        }
        self.skew
            .push(i64::try_from(env.skew_ns()).unwrap_or(i64::MAX));
        self.jitter.push(self.ticker.last_late);
        // A panicking policy ends the loop as a fault would: the open episode is kept and the rig
        // left safe, instead of unwinding past the recorder.
        let acted = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.source.act(env, &[0], &mut self.action[..1])
        })) {
            Err(payload) => {
                fingereye_hw::safety::clear_panic();
                return Ok(Tick::Fault(format!(
                    "the action source panicked: {}",
                    panic_message(payload.as_ref())
                )));
            }
            Ok(Ok(())) => {
                self.failures = 0;
                true
            }
            Ok(Err(e)) => {
                self.failures += 1;
                tracing::warn!("no action this tick: {e}");
                if self.failures > env.config().max_action_failures {
                    return Ok(Tick::Fault(format!(
                        "action source failed {} ticks in a row: {e}",
                        self.failures
                    )));
                }
                false
            }
        };
        if acted {
            match env.apply(0, &self.action[0]) {
                Ok(()) => {}
                Err(EpisodeError::Device { what, source }) => {
                    return Ok(Tick::Fault(format!("{what}: {source}")))
                }
                Err(e) => return Err(e),
            }
        }
        let reject = if !acted {
            Some(RejectReason::NoAction)
        } else {
            match env.observation(0).reject {
                Some(Reject::StaleCamera) => Some(RejectReason::StaleCamera),
                Some(Reject::Skew) => Some(RejectReason::Skew),
                None => None,
            }
        };
        env.advance(&[true])?;
        let dt = start.elapsed().as_nanos();
        self.work.push(i64::try_from(dt).unwrap_or(i64::MAX));
        if dt > u128::from(self.ticker.period) {
            self.summary.long_ticks += 1;
        }
        Ok(Tick::Step(reject))
    }
}

/// The text of a panic's payload (a `&str` or a `String`; anything else is unnamed).
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// Runs the rig until [`LoopCommand::Stop`], `max_ticks`, or a fault, with `source` choosing the
/// actions; records into `dataset` (when given) between Start and Save/Discard.
pub fn run_realtime(
    env: &mut RigEnv<'_>,
    source: &mut dyn ActionSource,
    mut dataset: Option<&mut Dataset>,
    commands: &Receiver<LoopCommand>,
    max_ticks: Option<u64>,
) -> Result<LoopSummary> {
    let builder = FrameBuilder::new(&env.dataset_spec())?;
    let period = (1e9 / env.config().rate_hz).round() as u64;
    let spin = (env.config().spin_s * 1e9) as u64;
    let mut rt = Realtime {
        ticker: Ticker::new(period, spin),
        summary: LoopSummary::default(),
        jitter: Vec::with_capacity(1 << 16),
        skew: Vec::with_capacity(1 << 16),
        work: Vec::with_capacity(1 << 16),
        failures: 0,
        action: vec![Vec::with_capacity(ARM_JOINTS + LEAP_JOINTS)],
        frame: Frame::new(0),
        source,
    };
    let mut ended_by: Option<String> = None;
    let mut episode_index = 0usize;
    let out_of_ticks = |s: &LoopSummary| max_ticks.is_some_and(|m| s.ticks >= m);
    env.reset(0, 0)?;
    rt.source
        .begin(env, 0, EpisodeStart { index: 0, seed: 0 })?;
    'idle: while !out_of_ticks(&rt.summary) {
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
                let mut rejected: Vec<(i64, RejectReason)> = Vec::new();
                env.reset(0, 0)?;
                rt.source.begin(
                    env,
                    0,
                    EpisodeStart {
                        index: episode_index,
                        seed: 0,
                    },
                )?;
                episode_index += 1;
                rt.summary.episode_overruns.push(0);
                tracing::info!("episode started");
                let mut stop_after = false;
                let end = loop {
                    if out_of_ticks(&rt.summary) {
                        stop_after = true;
                        break EpisodeEnd::Save;
                    }
                    let mut cmd = None;
                    loop {
                        match commands.try_recv() {
                            Ok(LoopCommand::Start) => {}
                            // Whatever follows the command that ends this episode stays queued for
                            // the next one.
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
                    match rt.tick(env)? {
                        Tick::Step(None) => {
                            builder.fill(
                                env.observation(0),
                                env.applied_action(0),
                                &mut rt.frame,
                            )?;
                            ep.append(&rt.frame)?;
                            rt.summary.recorded += 1;
                        }
                        Tick::Step(Some(r)) => {
                            match r {
                                RejectReason::StaleCamera => rt.summary.rejected_stale_camera += 1,
                                RejectReason::Skew => rt.summary.rejected_skew += 1,
                                RejectReason::NoAction => rt.summary.rejected_no_action += 1,
                            }
                            rejected.push((env.observation(0).stamp_ns, r));
                        }
                        Tick::Fault(e) => {
                            ended_by = Some(e);
                            stop_after = true;
                            break match env.config().on_fault {
                                OpenEpisode::Commit => EpisodeEnd::Save,
                                OpenEpisode::Discard => EpisodeEnd::Discard,
                            };
                        }
                    }
                };
                match end {
                    EpisodeEnd::Discard => {
                        ep.discard()?;
                        rt.summary.discarded += 1;
                    }
                    // Nothing recorded is lost: whatever ended the episode, what it holds is
                    // committed (an empty one is dropped).
                    EpisodeEnd::Save if ep.is_empty() => {
                        ep.discard()?;
                    }
                    EpisodeEnd::Save => {
                        ep.set_attr(
                            "rejected_steps",
                            serde_json::json!(rejected
                                .iter()
                                .map(|(t, r)| serde_json::json!({ "tick_ns": t, "reason": r }))
                                .collect::<Vec<_>>()),
                        );
                        ep.set_attr("source", serde_json::json!(rt.source.name()));
                        if let Some(e) = &ended_by {
                            ep.set_attr("ended_by", serde_json::json!(e));
                        }
                        rt.summary.episodes.push(ep.commit()?);
                    }
                }
                if stop_after {
                    break 'idle;
                }
                continue;
            }
        }
        if let Tick::Fault(e) = rt.tick(env)? {
            ended_by = Some(e);
            break;
        }
    }
    env.make_safe();
    let mut summary = rt.summary;
    summary.jitter = Quantiles::of(&rt.jitter);
    summary.skew = Quantiles::of(&rt.skew);
    summary.work = Quantiles::of(&rt.work);
    summary.ended_by = ended_by;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fingereye_data::keys;

    /// A hand that only declares itself.
    struct Leap16;
    impl Hand for Leap16 {
        fn joint_count(&self) -> usize {
            LEAP_JOINTS
        }
        fn joint_group(&self) -> fingereye_control::JointGroup {
            fingereye_control::JointGroup::leap_hand()
        }
        fn command_positions(&mut self, _: &[f64]) -> Result<(), DeviceError> {
            Ok(())
        }
        fn read_positions(&mut self, _: &mut [f64]) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    /// An arm that only declares itself.
    struct Arm7;
    impl FollowerArm for Arm7 {
        fn read_joints(&mut self) -> Result<[f64; ARM_JOINTS], DeviceError> {
            Ok([0.0; ARM_JOINTS])
        }
        fn servo_joints(&mut self, _: &[f64; ARM_JOINTS]) -> Result<(), DeviceError> {
            Ok(())
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    #[test]
    fn joint_names_are_arm_then_hand() {
        let with_arm = rig_joint_layout(&Leap16, Some(&Arm7));
        let n = with_arm.names();
        assert_eq!(n.len(), ARM_JOINTS + LEAP_JOINTS);
        assert_eq!(n[0], "xarm_j1");
        assert_eq!(n[ARM_JOINTS], "leap_0");
        assert_eq!(with_arm.robot(), "xarm7+leap_hand");
        let hand_only = rig_joint_layout(&Leap16, None);
        assert_eq!(hand_only.names().len(), LEAP_JOINTS);
        assert_eq!(hand_only.robot(), "leap_hand");
        assert_eq!(keys::JOINT_POS, "obs/joint_pos");
    }

    #[test]
    fn quantiles_of_known_series() {
        let q = Quantiles::of(&[5, 1, 4, 2, 3].map(|v| v * 1_000_000));
        assert_eq!(q.n, 5);
        assert!((q.median_s - 0.003).abs() < 1e-12);
        assert!((q.max_s - 0.005).abs() < 1e-12);
        assert_eq!(Quantiles::of(&[]), Quantiles::default());
    }
}
