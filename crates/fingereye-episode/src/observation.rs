//! What one environment shows at one control step, in the dataset's vocabulary: camera images with
//! their stamps, each FingerEye module's reading, joint and wrist state, tactile maps. An
//! environment owns one [`Observation`] per environment slot and rewrites it in place every step, so
//! the loop does not allocate per frame once the buffers have their sizes.

use fingereye_data::keys::Key;
use fingereye_data::{ArraySpec, CameraRole, Frame, Values};
use fingereye_sense::Deformation;
use image::RgbImage;

use crate::{EpisodeError, Result};

/// What the next observation must hold. Parts not needed keep their last values (marked stale), so
/// a source that replays a queued action chunk costs no rendering, sensing or inference.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Needs {
    /// The policy cameras (FingerEye tip and root, wrist) rendered or captured this step.
    pub cameras: bool,
    /// Each module's plate reading from the sensing pipeline this step.
    pub sensing: bool,
    /// The W+T tactile maps this step (twin only).
    pub tactile: bool,
    /// The third-person camera (twin only; videos).
    pub third: bool,
}

impl Needs {
    /// Nothing but the robot state.
    pub const NONE: Needs = Needs {
        cameras: false,
        sensing: false,
        tactile: false,
        third: false,
    };

    /// Either's needs.
    pub fn union(self, o: Needs) -> Needs {
        Needs {
            cameras: self.cameras || o.cameras,
            sensing: self.sensing || o.sensing,
            tactile: self.tactile || o.tactile,
            third: self.third || o.third,
        }
    }

    /// Whether any camera has to be rendered or captured.
    pub fn any_image(self) -> bool {
        self.cameras || self.sensing || self.third
    }
}

/// One camera's newest image.
#[derive(Clone, Debug)]
pub struct CameraFrame {
    /// Recorded name (`index_tip`, `wrist`, …).
    pub name: String,
    /// Mounting role.
    pub role: CameraRole,
    /// The FingerEye module of a fingertip camera.
    pub module: Option<String>,
    /// The image at the recorded size.
    pub image: RgbImage,
    /// Capture stamp, ns (the twin: simulated time).
    pub capture_ns: i64,
    /// Sequence number of the frame (the twin: the control step rendered).
    pub seq: i64,
    /// Whether the image is of this step (false: kept from an earlier one).
    pub fresh: bool,
}

/// One FingerEye module's newest reading.
#[derive(Clone, Debug, PartialEq)]
pub struct ModuleFrame {
    /// Module name.
    pub module: String,
    /// Sensed ΔL when the pipeline's pose passed its gate.
    pub delta_l: Option<Deformation>,
    /// The twin's true ΔL against the tare (twin only).
    pub delta_l_true: Option<Deformation>,
    /// Wrench from the plate's calibrated model (rig), when ΔL exists.
    pub wrench: Option<[f64; 6]>,
    /// Capture stamp of the frame the reading came from, ns.
    pub capture_ns: i64,
    /// Whether the reading is of this step.
    pub fresh: bool,
}

/// One fingertip's W+T tactile map.
#[derive(Clone, Debug, PartialEq)]
pub struct TactileFrame {
    /// Module name.
    pub module: String,
    /// Grid rows.
    pub rows: usize,
    /// Grid columns.
    pub cols: usize,
    /// Cell values, row-major (m).
    pub cells: Vec<f32>,
}

/// Why a rig step cannot be recorded (its observation is incomplete or stale).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reject {
    /// A camera had no new frame since the previous step.
    StaleCamera,
    /// A stream's sample was older than the allowed skew.
    Skew,
}

/// The newest observation of one environment.
#[derive(Clone, Debug, Default)]
pub struct Observation {
    /// Control step in the episode (0 before the first action).
    pub step: usize,
    /// Stamp of the step, ns (the twin: simulated time since reset + 1; the rig: the tick).
    pub stamp_ns: i64,
    /// Cameras, in recording order.
    pub cameras: Vec<CameraFrame>,
    /// FingerEye modules, in recording order.
    pub modules: Vec<ModuleFrame>,
    /// Measured joints as recorded (`obs/joint_pos`), rad.
    pub joint_pos: Vec<f64>,
    /// When the joints were read, ns (rig).
    pub joint_read_ns: i64,
    /// The wrist offset from its reference position (`obs/wrist_pos`, twin), m.
    pub wrist_pos: Option<[f64; 3]>,
    /// Tactile maps (twin, when asked for).
    pub tactile: Vec<TactileFrame>,
    /// Why the step cannot be recorded, on a rig.
    pub reject: Option<Reject>,
}

fn six(v: Option<[f64; 6]>, out: &mut Vec<f32>) {
    out.clear();
    match v {
        Some(d) => out.extend(d.iter().map(|&x| x as f32)),
        None => out.extend([f32::NAN; 6]),
    }
}

impl Observation {
    /// The camera called `name`.
    pub fn camera(&self, name: &str) -> Option<&CameraFrame> {
        self.cameras.iter().find(|c| c.name == name)
    }

    /// The module called `name`.
    pub fn module(&self, name: &str) -> Option<&ModuleFrame> {
        self.modules.iter().find(|m| m.module == name)
    }

    /// Writes the vector observation `key` into `out` as the recorder stores it (f32; invalid ΔL and
    /// wrench as NaN); false when this observation has no such vector.
    pub fn vector_into(&self, key: &Key, out: &mut Vec<f32>) -> bool {
        out.clear();
        match key {
            Key::JointPos => out.extend(self.joint_pos.iter().map(|&x| x as f32)),
            Key::WristPos => match self.wrist_pos {
                Some(w) => out.extend(w.iter().map(|&x| x as f32)),
                None => return false,
            },
            Key::DeltaL(m) => match self.module(m) {
                Some(r) => six(r.delta_l.map(|d| d.as_array()), out),
                None => return false,
            },
            Key::DeltaLTrue(m) => match self.module(m).and_then(|r| r.delta_l_true) {
                Some(d) => six(Some(d.as_array()), out),
                None => return false,
            },
            Key::DeltaLValid(m) => match self.module(m) {
                Some(r) => out.push(if r.delta_l.is_some() { 1.0 } else { 0.0 }),
                None => return false,
            },
            Key::Wrench(m) => match self.module(m) {
                Some(r) => six(r.wrench, out),
                None => return false,
            },
            Key::Tactile(m) => match self.tactile.iter().find(|t| &t.module == m) {
                Some(t) => out.extend_from_slice(&t.cells),
                None => return false,
            },
            _ => return false,
        }
        true
    }

    /// The vector observation at dataset key `key` (see [`Observation::vector_into`]).
    pub fn vector(&self, key: &str) -> Option<Vec<f32>> {
        let k = Key::parse(key)?;
        let mut v = Vec::new();
        self.vector_into(&k, &mut v).then_some(v)
    }

    /// Writes this observation's value of the recorded array `array` into `frame` (reusing the
    /// frame's buffer for that key).
    pub fn record_into(&self, array: &ArraySpec, frame: &mut Frame) -> Result<()> {
        let missing = || {
            EpisodeError::Config(format!(
                "the observation has no value for the recorded array {}",
                array.key
            ))
        };
        let key = Key::parse(&array.key).ok_or_else(missing)?;
        // Looked up before inserting, so a frame reused across steps does not clone its keys.
        if !frame.values.contains_key(&array.key) {
            frame
                .values
                .insert(array.key.clone(), Values::empty(array.dtype));
        }
        let slot = frame.values.get_mut(&array.key).ok_or_else(missing)?;
        match (&key, slot) {
            (Key::Rgb(c), Values::U8(v)) => {
                let cam = self.camera(c).ok_or_else(missing)?;
                v.clear();
                v.extend_from_slice(cam.image.as_raw());
            }
            (Key::CaptureNs(c), Values::I64(v)) => {
                let cam = self.camera(c).ok_or_else(missing)?;
                v.clear();
                v.push(cam.capture_ns);
            }
            (Key::Seq(c), Values::I64(v)) => {
                let cam = self.camera(c).ok_or_else(missing)?;
                v.clear();
                v.push(cam.seq);
            }
            (Key::JointReadNs, Values::I64(v)) => {
                v.clear();
                v.push(self.joint_read_ns);
            }
            (Key::SenseCaptureNs(m), Values::I64(v)) => {
                let r = self.module(m).ok_or_else(missing)?;
                v.clear();
                v.push(r.capture_ns);
            }
            (Key::DeltaLValid(m), Values::U8(v)) => {
                let r = self.module(m).ok_or_else(missing)?;
                v.clear();
                v.push(u8::from(r.delta_l.is_some()));
            }
            (k, Values::F32(v)) => {
                if !self.vector_into(k, v) {
                    return Err(missing());
                }
            }
            _ => {
                return Err(EpisodeError::Config(format!(
                    "the recorded array {} has dtype {} that its key does not take",
                    array.key,
                    array.dtype.name()
                )))
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fingereye_data::keys;

    fn obs() -> Observation {
        Observation {
            step: 3,
            stamp_ns: 300_000_001,
            cameras: vec![CameraFrame {
                name: "wrist".into(),
                role: CameraRole::Wrist,
                module: None,
                image: RgbImage::from_pixel(2, 1, image::Rgb([1, 2, 3])),
                capture_ns: 7,
                seq: 3,
                fresh: true,
            }],
            modules: vec![ModuleFrame {
                module: "index".into(),
                delta_l: None,
                delta_l_true: Some(Deformation::from_array([1e-4, 0.0, -2e-4, 0.0, 0.0, 1e-3])),
                wrench: None,
                capture_ns: 5,
                fresh: true,
            }],
            joint_pos: vec![0.5, -0.25],
            joint_read_ns: 9,
            wrist_pos: Some([0.0, 0.01, 0.0]),
            tactile: Vec::new(),
            reject: None,
        }
    }

    #[test]
    fn vectors_come_out_as_the_recorder_stores_them() {
        let o = obs();
        assert_eq!(o.vector(keys::JOINT_POS), Some(vec![0.5, -0.25]));
        assert_eq!(o.vector(keys::WRIST_POS), Some(vec![0.0, 0.01, 0.0]));
        let dl = o.vector(&keys::delta_l("index")).unwrap();
        assert!(
            dl.iter().all(|v| v.is_nan()),
            "an invalid ΔL is NaN: {dl:?}"
        );
        assert_eq!(o.vector(&keys::delta_l_valid("index")), Some(vec![0.0]));
        assert_eq!(o.vector(&keys::delta_l_true("index")).unwrap()[2], -2e-4f32);
        assert_eq!(o.vector(&keys::delta_l("thumb")), None);
        assert_eq!(o.vector("obs/proprio"), None);
    }

    #[test]
    fn record_into_fills_every_kind_of_array() {
        let o = obs();
        let mut f = Frame::new(0);
        for a in [
            keys::specs::rgb("wrist", 1, 2),
            keys::specs::capture_ns("wrist"),
            keys::specs::seq("wrist"),
            keys::specs::joint_pos(&["a", "b"]),
            keys::specs::delta_l_valid("index"),
            keys::specs::delta_l_true("index"),
        ] {
            o.record_into(&a, &mut f).unwrap();
        }
        assert_eq!(
            f.values["obs/wrist/rgb"],
            Values::U8(vec![1, 2, 3, 1, 2, 3])
        );
        assert_eq!(f.values["obs/wrist/seq"], Values::I64(vec![3]));
        assert_eq!(f.values["obs/index/delta_l_valid"], Values::U8(vec![0]));
        let e = o
            .record_into(&keys::specs::delta_l("thumb"), &mut f)
            .unwrap_err();
        assert!(e.to_string().contains("obs/thumb/delta_l"), "{e}");
    }
}
