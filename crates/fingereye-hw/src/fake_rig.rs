//! A whole rig of fakes, for tests and for running `record`/`sense --live`/`teleop` without hardware:
//! a passive leader LEAP Hand served over ZeroMQ, a follower LEAP Hand on the emulated Dynamixel bus,
//! optionally an xArm on the loopback fake controller, FingerEye modules as fake stereo cameras
//! replaying rendered tag-plate frames (MJPEG) at 25 fps, a fake wrist camera, and the live sensing
//! service over the modules.
//!
//! The tip eye of each module sees the built-in tag array through the simulated tip lens, pressed in a
//! slow cycle so ΔL moves; the root eye and the wrist camera see a textured scene.

use std::f64::consts::PI;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use fingereye_data::CameraRole;
use fingereye_sense::{CameraModel, PlateSensor, SensorConfig};
use fingereye_tags::render::{render_plate, RenderOptions};
use fingereye_tags::{BoardLayout, TagFamily};
use image::{GrayImage, RgbImage};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::camera::fake::FakeCamera;
use crate::camera::{encode_jpeg, CameraStream, Eye, StereoConfig, StereoSplit, StreamConfig};
use crate::dxl::fake::{addr, FakeBus};
use crate::dxl::leap::{LeapConfig, LeapHand};
use crate::record::{CameraFeed, FeedKind, TeleopActions};
use crate::sensing_service::{ModuleSetup, ModuleStats, SensingService};
use crate::teleop::{
    LeaderClient, LeaderDevices, LeaderServer, LeaderStats, TeleopConfig, TeleopError,
};
use crate::xarm::fake::FakeXArm;
use crate::xarm::report::NORMAL_LEN;
use crate::xarm::XArm;

/// What the fake rig has.
#[derive(Clone, Debug)]
pub struct FakeRigOptions {
    /// FingerEye modules: name and stereo layout (the authors' index: root left, both eyes rotated).
    pub modules: Vec<(String, StereoConfig)>,
    /// Camera frame rate, Hz.
    pub fps: f64,
    /// Distinct frames in each replay (the replay loops).
    pub frames: usize,
    /// Whether there is an xArm (leader and follower share the one fake controller's joints).
    pub with_arm: bool,
    /// Tare frames of the sensing service.
    pub tare_frames: usize,
}

impl Default for FakeRigOptions {
    fn default() -> Self {
        Self {
            modules: vec![
                (
                    "index".into(),
                    StereoConfig {
                        left: Eye::Root,
                        rotate_180: vec![Eye::Root, Eye::Tip],
                    },
                ),
                (
                    "thumb".into(),
                    StereoConfig {
                        left: Eye::Tip,
                        rotate_180: Vec::new(),
                    },
                ),
            ],
            fps: 25.0,
            frames: 12,
            with_arm: false,
            tare_frames: 5,
        }
    }
}

/// What starting the fake rig can fail with.
#[derive(Debug, thiserror::Error)]
pub enum FakeRigError {
    /// A part would not start.
    #[error("fake rig: {what}: {source}")]
    Start {
        /// Which part.
        what: &'static str,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

fn start_err<E: Into<Box<dyn std::error::Error + Send + Sync>>>(
    what: &'static str,
) -> impl FnOnce(E) -> FakeRigError {
    move |e| FakeRigError::Start {
        what,
        source: e.into(),
    }
}

/// The running fake rig.
pub struct FakeRig {
    /// The ZeroMQ context of the leader and its clients.
    pub ctx: zmq::Context,
    /// The leader hand's emulated bus (set its joints to "move" the leader).
    pub leader_bus: FakeBus,
    /// The follower hand's emulated bus.
    pub follower_bus: FakeBus,
    /// Fault-injection handles of the cameras: modules in order, then the wrist.
    pub cameras: Vec<FakeCamera>,
    /// The camera streams, same order.
    pub streams: Vec<Arc<CameraStream>>,
    /// The fake xArm controller, when the rig has an arm.
    pub arm_fake: Option<FakeXArm>,
    /// The teleop config a follower uses to reach the leader.
    pub teleop: TeleopConfig,
    modules: Vec<(String, StereoSplit)>,
    tip_camera: CameraModel,
    leader_stop: Arc<AtomicBool>,
    leader_thread: Option<JoinHandle<Result<LeaderStats, TeleopError>>>,
    sensing: Option<SensingService>,
}

/// The textured scene the root eyes and the wrist camera see.
fn scene_image(w: u32, h: u32, phase: f64) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let (xf, yf) = (f64::from(x), f64::from(y));
        let v = 0.5 + 0.25 * ((xf / 23.0 + phase).sin() + (yf / 17.0).cos());
        let c = (v.clamp(0.0, 1.0) * 255.0) as u8;
        image::Rgb([c, c / 2 + 40, 255 - c])
    })
}

fn gray_to_rgb(g: &GrayImage) -> RgbImage {
    RgbImage::from_fn(g.width(), g.height(), |x, y| {
        let v = g.get_pixel(x, y).0[0];
        image::Rgb([v, v, v])
    })
}

fn rotate_if(img: RgbImage, rotate: bool) -> RgbImage {
    if rotate {
        image::imageops::rotate180(&img)
    } else {
        img
    }
}

/// Lays out tip and root eyes side by side as the module's device would deliver them.
fn compose_stereo(cfg: &StereoConfig, tip: RgbImage, root: RgbImage) -> RgbImage {
    let tip = rotate_if(tip, cfg.rotate_180.contains(&Eye::Tip));
    let root = rotate_if(root, cfg.rotate_180.contains(&Eye::Root));
    let (w, h) = tip.dimensions();
    let (left, right) = match cfg.left {
        Eye::Tip => (tip, root),
        Eye::Root => (root, tip),
    };
    let mut out = RgbImage::new(2 * w, h);
    image::imageops::replace(&mut out, &left, 0, 0);
    image::imageops::replace(&mut out, &right, i64::from(w), 0);
    out
}

/// The nearest plate distance at which every tag stays 8 px inside the image under the press cycle.
fn plate_distance(camera: &CameraModel, layout: &BoardLayout) -> f64 {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let mut d = 0.006;
    while d < 0.05 {
        let pose = Isometry3::translation(0.0, 0.0, d);
        let ok = fingereye_tags::render::project_corners(camera, &pose, layout)
            .iter()
            .all(|(_, c, inside)| {
                *inside
                    && c.iter()
                        .all(|p| p.x >= 8.0 && p.y >= 8.0 && p.x <= w - 9.0 && p.y <= h - 9.0)
            });
        if ok {
            return d + 0.001;
        }
        d += 0.0005;
    }
    d
}

impl FakeRig {
    /// Renders the replays and starts every fake, the leader and the sensing service.
    pub fn start(opts: &FakeRigOptions) -> Result<Self, FakeRigError> {
        let camera = CameraModel::simulated_tip();
        let layout = BoardLayout::fingereye_default();
        let family = TagFamily::tag25h9();
        let d = plate_distance(&camera, &layout);
        let (w, h) = (camera.width, camera.height);
        let n = opts.frames.max(1);
        // One press cycle over the replay: up to 0.4 mm in, with a little shear and tilt.
        let mut tips = Vec::with_capacity(n);
        for k in 0..n {
            let s = (PI * k as f64 / n as f64).sin().powi(2);
            let pose = Isometry3::from_parts(
                Translation3::new(20e-6 * s, -10e-6 * s, d - 0.4e-3 * s),
                UnitQuaternion::from_scaled_axis(Vector3::new(2e-3 * s, -1e-3 * s, 0.0)),
            );
            let opts = RenderOptions {
                supersample: 2,
                seed: k as u64,
                ..RenderOptions::default()
            };
            let img = render_plate(&camera, &pose, &layout, &family, &opts)
                .map_err(start_err("rendering the tag plate"))?;
            tips.push(gray_to_rgb(&img));
        }
        let period = Duration::from_secs_f64(1.0 / opts.fps);
        let mut cameras = Vec::new();
        let mut streams = Vec::new();
        let mut modules = Vec::new();
        for (name, stereo) in &opts.modules {
            let jpegs: Result<Vec<Vec<u8>>, _> = tips
                .iter()
                .enumerate()
                .map(|(k, tip)| {
                    let root = scene_image(w, h, k as f64 * 0.1);
                    encode_jpeg(&compose_stereo(stereo, tip.clone(), root), 90)
                })
                .collect();
            let jpegs = jpegs.map_err(start_err("encoding JPEG"))?;
            let fake =
                FakeCamera::from_jpegs(name, jpegs, opts.fps).map_err(start_err("fake camera"))?;
            cameras.push(fake.clone());
            streams.push(Arc::new(CameraStream::spawn(
                name,
                Box::new(fake),
                StreamConfig {
                    retry_interval: period * 5,
                    ..StreamConfig::default()
                },
            )));
            modules.push((name.clone(), StereoSplit::new(stereo)));
        }
        let wrist: Result<Vec<Vec<u8>>, _> = (0..n)
            .map(|k| encode_jpeg(&scene_image(w, h, k as f64 * 0.3), 85))
            .collect();
        let wrist = wrist.map_err(start_err("encoding JPEG"))?;
        let fake =
            FakeCamera::from_jpegs("wrist", wrist, opts.fps).map_err(start_err("fake camera"))?;
        cameras.push(fake.clone());
        streams.push(Arc::new(CameraStream::spawn(
            "wrist",
            Box::new(fake),
            StreamConfig {
                retry_interval: period * 5,
                ..StreamConfig::default()
            },
        )));

        let mut setups = Vec::new();
        for ((name, split), stream) in modules.iter().zip(&streams) {
            let sensor = PlateSensor::new(
                camera.clone(),
                layout.clone(),
                family.clone(),
                SensorConfig::default(),
            )
            .map_err(start_err("sensing pipeline"))?;
            setups.push(ModuleSetup {
                name: name.clone(),
                camera: stream.clone(),
                split: *split,
                eye_size: (w, h),
                sensor,
                wrench: Some(fingereye_sense::wrench::WrenchModel::reference()),
                tare_frames: opts.tare_frames,
            });
        }
        let sensing = SensingService::spawn(setups);

        // The leader: a passive hand (torque off) served on a free loopback port.
        let leader_bus = FakeBus::leap();
        let leap_cfg = LeapConfig {
            timeout_ms: 5,
            ..LeapConfig::default()
        };
        let mut leader_hand = LeapHand::new(leader_bus.clone(), leap_cfg.clone())
            .map_err(start_err("leader hand"))?;
        leader_hand
            .set_torque(false)
            .map_err(start_err("leader hand"))?;
        let arm_fake = if opts.with_arm {
            Some(
                FakeXArm::start(NORMAL_LEN, Duration::from_millis(5))
                    .map_err(start_err("fake xArm"))?,
            )
        } else {
            None
        };
        let leader_arm: Option<Box<dyn crate::teleop::JointSource>> = match &arm_fake {
            Some(f) => Some(Box::new(
                XArm::connect(f.config()).map_err(start_err("leader xArm"))?,
            )),
            None => None,
        };
        let ctx = zmq::Context::new();
        let mut server = LeaderServer::bind(
            &ctx,
            TeleopConfig {
                endpoint: "tcp://127.0.0.1:*".into(),
                timeout_ms: 200,
                ..TeleopConfig::default()
            },
            LeaderDevices {
                hand: Box::new(leader_hand),
                arm: leader_arm,
                on_init: None,
            },
        )
        .map_err(start_err("leader"))?;
        let teleop = TeleopConfig {
            endpoint: server.endpoint().to_string(),
            timeout_ms: 500,
            ..TeleopConfig::default()
        };
        let leader_stop = Arc::new(AtomicBool::new(false));
        let flag = leader_stop.clone();
        let leader_thread = std::thread::Builder::new()
            .name("fake-leader".into())
            .spawn(move || server.run(&flag))
            .map_err(start_err("leader thread"))?;

        Ok(Self {
            ctx,
            leader_bus,
            follower_bus: FakeBus::leap(),
            cameras,
            streams,
            arm_fake,
            teleop,
            modules,
            tip_camera: camera,
            leader_stop,
            leader_thread: Some(leader_thread),
            sensing: Some(sensing),
        })
    }

    /// The sensing service over the modules.
    pub fn sensing(&self) -> Option<&SensingService> {
        self.sensing.as_ref()
    }

    /// A follower hand on the follower bus, initialised.
    pub fn follower_hand(&self) -> Result<LeapHand<FakeBus>, FakeRigError> {
        let mut hand = LeapHand::new(
            self.follower_bus.clone(),
            LeapConfig {
                timeout_ms: 5,
                retries: 1,
                ..LeapConfig::default()
            },
        )
        .map_err(start_err("follower hand"))?;
        hand.initialize().map_err(start_err("follower hand"))?;
        Ok(hand)
    }

    /// A follower xArm client of the fake controller, in joint servo mode.
    pub fn follower_arm(&self) -> Result<Option<XArm>, FakeRigError> {
        match &self.arm_fake {
            Some(f) => {
                let mut arm = XArm::connect(f.config()).map_err(start_err("follower xArm"))?;
                arm.prepare(crate::xarm::client::Mode::Servo)
                    .map_err(start_err("follower xArm"))?;
                Ok(Some(arm))
            }
            None => Ok(None),
        }
    }

    /// The follower's teleop action source (arm and hand when the rig has an arm).
    pub fn teleop_actions(&self) -> Result<TeleopActions, FakeRigError> {
        Ok(TeleopActions {
            client: LeaderClient::connect(&self.ctx, self.teleop.clone())
                .map_err(start_err("teleop client"))?,
            with_arm: self.arm_fake.is_some(),
        })
    }

    /// The camera feeds as the loop records them.
    pub fn feeds(&self) -> Vec<CameraFeed> {
        let (w, h) = (self.tip_camera.width, self.tip_camera.height);
        let k = self.tip_camera.clone();
        let mut feeds: Vec<CameraFeed> = self
            .modules
            .iter()
            .zip(&self.streams)
            .map(|((name, split), stream)| CameraFeed {
                stream: stream.clone(),
                kind: FeedKind::Stereo {
                    module: name.clone(),
                    split: *split,
                    eye_size: (w, h),
                },
                intrinsics: vec![k.clone(), k.clone()],
            })
            .collect();
        if let Some(wrist) = self.streams.last() {
            feeds.push(CameraFeed {
                stream: wrist.clone(),
                kind: FeedKind::Mono {
                    name: "wrist".into(),
                    role: CameraRole::Wrist,
                    size: (w, h),
                },
                intrinsics: vec![k],
            });
        }
        feeds
    }

    /// Sets the leader hand's joints (what the operator's hand does), rad.
    pub fn move_leader(&self, q: &[f64; 16]) {
        let cfg = LeapConfig::default();
        let mut st = self.leader_bus.state();
        for (id, &qi) in q.iter().enumerate() {
            st.set_present_ticks(id as u8, cfg.to_ticks(qi));
        }
    }

    /// What the follower devices were told last: the safety checks read it after a run.
    pub fn follower_state(&self) -> FollowerState {
        let (arm_stops, arm_last_request) = match &self.arm_fake {
            Some(a) => {
                let st = a.state();
                (Some(st.stops), st.log.last().map(|(r, _)| *r))
            }
            None => (None, None),
        };
        let st = self.follower_bus.state();
        let word =
            |t: &[u8; 256], a: usize| i32::from_le_bytes([t[a], t[a + 1], t[a + 2], t[a + 3]]);
        FollowerState {
            arm_stops,
            arm_last_request,
            hand_torque_on: st
                .servos
                .iter()
                .filter(|sv| sv.table[addr::TORQUE_ENABLE] != 0)
                .count(),
            hand_servos: st.servos.len(),
            hand_goal_error_ticks: st
                .servos
                .iter()
                .map(|sv| {
                    (word(&sv.table, addr::GOAL_POSITION) - word(&sv.table, addr::PRESENT_POSITION))
                        .unsigned_abs()
                })
                .max()
                .unwrap_or(0),
        }
    }

    /// Stops the leader and the sensing service; returns their statistics.
    pub fn shutdown(mut self) -> (Option<LeaderStats>, Vec<ModuleStats>) {
        self.leader_stop.store(true, Ordering::Relaxed);
        let leader = self
            .leader_thread
            .take()
            .and_then(|t| t.join().ok())
            .and_then(Result::ok);
        let sensing = self
            .sensing
            .take()
            .map(SensingService::stop)
            .unwrap_or_default();
        (leader, sensing)
    }
}

/// The follower devices of a fake rig as a run left them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FollowerState {
    /// Stop commands (SET_STATE 4) the fake xArm received; `None` without an arm.
    pub arm_stops: Option<usize>,
    /// The register of the last request the fake xArm received.
    pub arm_last_request: Option<u8>,
    /// Follower servos with torque on.
    pub hand_torque_on: usize,
    /// Follower servos.
    pub hand_servos: usize,
    /// Largest |goal − present| over the servos, ticks (0: holding where it is).
    pub hand_goal_error_ticks: u32,
}

impl std::fmt::Display for FollowerState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.arm_stops, self.arm_last_request) {
            (Some(n), Some(r)) => write!(
                f,
                "arm: {n} stop(s), last request {}; ",
                if r == crate::xarm::protocol::reg::SET_STATE {
                    "SET_STATE (stop)".to_owned()
                } else {
                    format!("register {r}")
                }
            )?,
            (Some(n), None) => write!(f, "arm: {n} stop(s), no request; ")?,
            _ => f.write_str("no arm; ")?,
        }
        write!(
            f,
            "hand: torque on {} of {}, largest goal − present {} ticks",
            self.hand_torque_on, self.hand_servos, self.hand_goal_error_ticks
        )
    }
}

impl Drop for FakeRig {
    fn drop(&mut self) {
        self.leader_stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.leader_thread.take() {
            let _ = t.join();
        }
    }
}
