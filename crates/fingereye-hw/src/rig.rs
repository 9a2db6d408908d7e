//! The rig configuration (`RIG.toml`) and the running rig built from it: real devices, or the
//! built-in fakes when the file says `[fake]`.
//!
//! ```toml
//! [[cameras]]              # one per UVC device (camera::CameraConfig)
//! name = "I"
//! usb_port = "3-8"
//! stereo = { left = "root", rotate_180 = ["root", "tip"] }
//!
//! [[modules]]              # one per FingerEye module
//! name = "index"
//! camera = "I"
//! intrinsics = { width = 640, height = 480, fx = 190.0, fy = 190.0, cx = 319.5, cy = 239.5, distortion = [-0.15, 0.03, 0.0, 0.0, 0.0] }
//! wrench = "calibration_wrench.toml"   # optional
//!
//! [wrist]
//! camera = "wrist"
//! intrinsics = { ... }
//!
//! [leap]    # follower hand (dxl::leap::LeapConfig)
//! [xarm]    # follower arm, optional (xarm::XArmConfig)
//! [leader]  # leader station: leap = {...}, xarm = {...} (optional)
//! [teleop]  # ZeroMQ link (teleop::TeleopConfig)
//! [record]  # loop (record::LoopConfig)
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;

use fingereye_data::CameraRole;
use fingereye_sense::wrench::WrenchModel;
use fingereye_sense::{CameraModel, PlateSensor, SensorConfig};
use fingereye_tags::{BoardLayout, TagFamily};
use serde::{Deserialize, Serialize};

use crate::camera::uvc::UvcOpener;
use crate::camera::{CameraConfig, CameraStream, StereoSplit, StreamConfig};
use crate::dxl::leap::LeapConfig;
use crate::fake_rig::{FakeRig, FakeRigOptions};
use crate::record::{CameraFeed, FeedKind, LoopConfig};
use crate::sensing_service::{ModuleSetup, SensingService};
use crate::teleop::TeleopConfig;
use crate::xarm::XArmConfig;

/// Run against the built-in fakes instead of hardware (`[fake]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FakeSpec {
    /// FingerEye modules (2: index and thumb; 3 adds middle).
    pub modules: usize,
    /// Whether the fake rig has an xArm.
    pub with_arm: bool,
    /// Camera rate, Hz.
    pub fps: f64,
}

impl Default for FakeSpec {
    fn default() -> Self {
        Self {
            modules: 2,
            with_arm: true,
            fps: 25.0,
        }
    }
}

/// One FingerEye module (`[[modules]]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModuleConfig {
    /// Module name (`index`, `thumb`, …); recorded cameras are `<name>_tip` and `<name>_root`.
    pub name: String,
    /// The `[[cameras]]` entry of its stereo device.
    pub camera: String,
    /// The tip eye's calibrated camera model at full resolution.
    pub intrinsics: CameraModel,
    /// The root eye's model (default: the tip eye's).
    #[serde(default)]
    pub root_intrinsics: Option<CameraModel>,
    /// Board layout TOML (default: the built-in FingerEye layout).
    #[serde(default)]
    pub layout: Option<PathBuf>,
    /// Tag family (default: tag25h9).
    #[serde(default = "default_family")]
    pub family: String,
    /// Wrench calibration TOML of this module (`fingereye calibrate fit`), if it has one.
    #[serde(default)]
    pub wrench: Option<PathBuf>,
    /// Valid frames averaged into the tare at start.
    #[serde(default = "default_tare_frames")]
    pub tare_frames: usize,
}

fn default_family() -> String {
    "tag25h9".into()
}

fn default_tare_frames() -> usize {
    10
}

/// The wrist camera (`[wrist]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WristConfig {
    /// The `[[cameras]]` entry of the wrist camera.
    pub camera: String,
    /// Its camera model at capture resolution.
    pub intrinsics: CameraModel,
}

/// The leader station (`[leader]`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LeaderConfig {
    /// The passive leader hand.
    pub leap: LeapConfig,
    /// The leader arm in manual mode, for kinesthetic teleoperation of the arm.
    pub xarm: Option<XArmConfig>,
}

/// Everything about a rig.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigConfig {
    /// Run against the fakes.
    pub fake: Option<FakeSpec>,
    /// UVC devices.
    pub cameras: Vec<CameraConfig>,
    /// FingerEye modules.
    pub modules: Vec<ModuleConfig>,
    /// The wrist camera.
    pub wrist: Option<WristConfig>,
    /// The follower hand.
    pub leap: LeapConfig,
    /// The follower arm.
    pub xarm: Option<XArmConfig>,
    /// The leader station.
    pub leader: LeaderConfig,
    /// The teleoperation link.
    pub teleop: TeleopConfig,
    /// The record/deploy loop.
    pub record: LoopConfig,
    /// The sensing pipeline's settings, for every module.
    pub sensing: SensorConfig,
}

/// A rig configuration problem or a device that would not start.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The file is unusable; `field` names where.
    #[error("rig config {path:?}: {field}: {source}")]
    Config {
        /// The file.
        path: PathBuf,
        /// Where in it.
        field: String,
        /// What is wrong (a message, or the error of the part that refused the value).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A device or service did not start.
    #[error("rig: {what}: {source}")]
    Start {
        /// Which part.
        what: String,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// A field of a rig file and what is wrong with it.
#[derive(Debug)]
pub struct FieldProblem {
    /// Where in the file (`modules[0].intrinsics`, ...).
    pub field: String,
    /// What is wrong: a message, or the error of the part that refused the value.
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

fn problem(
    field: impl Into<String>,
    source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
) -> FieldProblem {
    FieldProblem {
        field: field.into(),
        source: source.into(),
    }
}

impl RigConfig {
    /// Reads and validates a rig file; relative paths in it are taken from its folder.
    pub fn load(path: &Path) -> Result<Self, RigError> {
        let text = std::fs::read_to_string(path).map_err(|e| RigError::Config {
            path: path.to_path_buf(),
            field: "(file)".into(),
            source: Box::new(e),
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates a rig file's text; `path` names it in errors and its folder resolves the
    /// relative paths in it.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, RigError> {
        let err =
            |field: &str, source: Box<dyn std::error::Error + Send + Sync>| RigError::Config {
                path: path.to_path_buf(),
                field: field.into(),
                source,
            };
        let mut cfg: RigConfig = toml::from_str(text).map_err(|e| err("(toml)", Box::new(e)))?;
        let base = path.parent().unwrap_or(Path::new("."));
        for m in &mut cfg.modules {
            for p in [&mut m.layout, &mut m.wrench].into_iter().flatten() {
                if p.is_relative() {
                    *p = base.join(&*p);
                }
            }
        }
        cfg.validate()
            .map_err(|FieldProblem { field, source }| err(&field, source))?;
        Ok(cfg)
    }

    /// Checks the whole file, returning the field and the problem.
    pub fn validate(&self) -> Result<(), FieldProblem> {
        // An empty or cut-off file would otherwise parse to defaults and drive /dev/ttyUSB0 as a real
        // rig with no cameras: a rig file must say what it is.
        if self.fake.is_none() && self.cameras.is_empty() && self.modules.is_empty() {
            return Err(problem(
                "(devices)",
                "no [fake] table and no [[cameras]] or [[modules]]: nothing to record (empty or cut-off file?)",
            ));
        }
        self.record.validate().map_err(|e| problem("record", e))?;
        self.teleop.validate().map_err(|e| problem("teleop", e))?;
        if let Some(f) = &self.fake {
            if !(1..=4).contains(&f.modules) {
                return Err(problem("fake.modules", format!("{} (1 to 4)", f.modules)));
            }
            if !(f.fps > 0.0 && f.fps <= 120.0) {
                return Err(problem("fake.fps", format!("{} Hz", f.fps)));
            }
            return Ok(());
        }
        self.leap.validate().map_err(|e| problem("leap", e))?;
        if let Some(x) = &self.xarm {
            x.validate().map_err(|e| problem("xarm", e))?;
        }
        for (i, c) in self.cameras.iter().enumerate() {
            c.validate()
                .map_err(|e| problem(format!("cameras[{i}]"), e))?;
            if self.cameras[..i].iter().any(|o| o.name == c.name) {
                return Err(problem(
                    format!("cameras[{i}].name"),
                    format!("{:?} appears twice", c.name),
                ));
            }
        }
        let camera = |name: &str| self.cameras.iter().find(|c| c.name == name);
        for (i, m) in self.modules.iter().enumerate() {
            let f = format!("modules[{i}]");
            let Some(c) = camera(&m.camera) else {
                return Err(problem(
                    format!("{f}.camera"),
                    format!("no [[cameras]] entry named {:?}", m.camera),
                ));
            };
            if c.stereo.is_none() {
                return Err(problem(
                    format!("{f}.camera"),
                    format!("camera {:?} has no stereo split", c.name),
                ));
            }
            m.intrinsics
                .validate()
                .map_err(|e| problem(format!("{f}.intrinsics"), e))?;
            if (m.intrinsics.width * 2, m.intrinsics.height) != (c.width, c.height) {
                return Err(problem(
                    format!("{f}.intrinsics"),
                    format!(
                        "a {}×{} eye does not match half of the {}×{} stereo frame",
                        m.intrinsics.width, m.intrinsics.height, c.width, c.height
                    ),
                ));
            }
            if let Some(root) = &m.root_intrinsics {
                root.validate()
                    .map_err(|e| problem(format!("{f}.root_intrinsics"), e))?;
                if (root.width, root.height) != (m.intrinsics.width, m.intrinsics.height) {
                    return Err(problem(
                        format!("{f}.root_intrinsics"),
                        format!(
                            "a {}×{} root eye differs from the {}×{} tip eye of the same stereo frame",
                            root.width, root.height, m.intrinsics.width, m.intrinsics.height
                        ),
                    ));
                }
            }
            if m.tare_frames == 0 {
                return Err(problem(format!("{f}.tare_frames"), "must be at least 1"));
            }
        }
        if let Some(w) = &self.wrist {
            let Some(c) = camera(&w.camera) else {
                return Err(problem(
                    "wrist.camera",
                    format!("no [[cameras]] entry named {:?}", w.camera),
                ));
            };
            if (w.intrinsics.width, w.intrinsics.height) != (c.width, c.height) {
                return Err(problem(
                    "wrist.intrinsics",
                    "size differs from the camera's frames",
                ));
            }
        }
        Ok(())
    }
}

/// Streams, feeds and sensing of a running rig (real or fake).
pub struct RigStreams {
    /// The fake rig, when running against fakes (it also owns the fake leader and devices).
    pub fake: Option<FakeRig>,
    /// Camera feeds as recorded.
    pub feeds: Vec<CameraFeed>,
    /// The sensing service (for a fake rig, the fake's own is used: see [`RigStreams::sensing`]).
    sensing: Option<SensingService>,
}

impl RigStreams {
    /// Starts the cameras and the sensing service of `cfg`.
    pub fn start(cfg: &RigConfig) -> Result<Self, RigError> {
        fn start_err<E: Into<Box<dyn std::error::Error + Send + Sync>>>(
            what: &str,
        ) -> impl FnOnce(E) -> RigError + '_ {
            move |e| RigError::Start {
                what: what.into(),
                source: e.into(),
            }
        }
        if let Some(f) = &cfg.fake {
            let mut opts = FakeRigOptions {
                with_arm: f.with_arm,
                fps: f.fps,
                ..FakeRigOptions::default()
            };
            if f.modules >= 3 {
                opts.modules
                    .push(("middle".into(), opts.modules[1].1.clone()));
            }
            if f.modules >= 4 {
                opts.modules
                    .push(("ring".into(), opts.modules[1].1.clone()));
            }
            opts.modules.truncate(f.modules);
            let rig = FakeRig::start(&opts).map_err(start_err("fake rig"))?;
            return Ok(Self {
                feeds: rig.feeds(),
                fake: Some(rig),
                sensing: None,
            });
        }
        let mut streams = std::collections::BTreeMap::new();
        for c in &cfg.cameras {
            let opener = UvcOpener::new(c.clone()).map_err(start_err(&c.name))?;
            streams.insert(
                c.name.clone(),
                Arc::new(CameraStream::spawn(
                    &c.name,
                    Box::new(opener),
                    StreamConfig::from_camera(c),
                )),
            );
        }
        let mut feeds = Vec::new();
        let mut setups = Vec::new();
        for m in &cfg.modules {
            let (Some(stream), Some(cam)) = (
                streams.get(&m.camera),
                cfg.cameras.iter().find(|c| c.name == m.camera),
            ) else {
                return Err(start_err(&m.name)(format!("no camera {:?}", m.camera)));
            };
            let Some(split) = StereoSplit::from_camera(cam) else {
                return Err(start_err(&m.name)("camera has no stereo split"));
            };
            let layout = match &m.layout {
                Some(p) => BoardLayout::load(p).map_err(start_err(&m.name))?,
                None => BoardLayout::fingereye_default(),
            };
            let family = TagFamily::by_name(&m.family).map_err(start_err(&m.name))?;
            let sensor =
                PlateSensor::new(m.intrinsics.clone(), layout, family, cfg.sensing.clone())
                    .map_err(start_err(&m.name))?;
            let wrench = match &m.wrench {
                Some(p) => Some(WrenchModel::load(p).map_err(start_err(&m.name))?),
                None => None,
            };
            let eye = (m.intrinsics.width, m.intrinsics.height);
            setups.push(ModuleSetup {
                name: m.name.clone(),
                camera: stream.clone(),
                split,
                eye_size: eye,
                sensor,
                wrench,
                tare_frames: m.tare_frames,
            });
            let root = m.root_intrinsics.as_ref().unwrap_or(&m.intrinsics);
            feeds.push(CameraFeed {
                stream: stream.clone(),
                kind: FeedKind::Stereo {
                    module: m.name.clone(),
                    split,
                    eye_size: eye,
                },
                intrinsics: vec![m.intrinsics.clone(), root.clone()],
            });
        }
        if let Some(w) = &cfg.wrist {
            if let Some(stream) = streams.get(&w.camera) {
                feeds.push(CameraFeed {
                    stream: stream.clone(),
                    kind: FeedKind::Mono {
                        name: "wrist".into(),
                        role: CameraRole::Wrist,
                        size: (w.intrinsics.width, w.intrinsics.height),
                    },
                    intrinsics: vec![w.intrinsics.clone()],
                });
            }
        }
        Ok(Self {
            fake: None,
            feeds,
            sensing: Some(SensingService::spawn(setups)),
        })
    }

    /// The sensing service.
    pub fn sensing(&self) -> Option<&SensingService> {
        match &self.fake {
            Some(f) => f.sensing(),
            None => self.sensing.as_ref(),
        }
    }

    /// Module names in order.
    pub fn module_names(&self) -> Vec<String> {
        self.sensing()
            .map(|s| s.module_names().to_vec())
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_load_and_validate() {
        let dir = Path::new(
            &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
        )
        .join("presets");
        for name in ["rig.toml", "rig-fake.toml"] {
            let cfg = RigConfig::load(&dir.join(name));
            assert!(cfg.is_ok(), "{name}: {:?}", cfg.err());
        }
    }

    #[test]
    fn errors_name_the_field() {
        let mut cfg = RigConfig::load(
            &Path::new(
                &std::env::var("CARGO_MANIFEST_DIR")
                    .expect("cargo sets CARGO_MANIFEST_DIR for tests"),
            )
            .join("presets/rig.toml"),
        )
        .expect("preset");
        cfg.modules[0].camera = "nope".into();
        let FieldProblem { field, source: msg } = cfg.validate().expect_err("invalid");
        assert_eq!(field, "modules[0].camera");
        assert!(msg.to_string().contains("nope"));
        cfg.modules[0].camera = cfg.cameras[0].name.clone();
        cfg.modules[0].intrinsics.width = 1280;
        let FieldProblem { field, .. } = cfg.validate().expect_err("invalid");
        assert!(field.starts_with("modules[0].intrinsics"), "{field}");
    }
}
