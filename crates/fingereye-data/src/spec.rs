//! Dataset description: arrays, cameras, rates, and their validation.

use fingereye_camera::CameraModel;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// Key of the per-frame timestamp array every dataset has (`data/timestamp_ns`, i64, monotonic ns).
pub const TIMESTAMP_KEY: &str = "timestamp_ns";
/// Version of this on-disk layout, stored in the spec.
pub const FORMAT_VERSION: u32 = 1;

/// Element type of an array (booleans such as validity flags are stored as `U8` 0/1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Dtype {
    /// Unsigned 8-bit (images, flags).
    U8,
    /// Unsigned 16-bit (depth images).
    U16,
    /// Signed 64-bit.
    I64,
    /// 32-bit float.
    F32,
    /// 64-bit float.
    F64,
}

impl Dtype {
    /// Lowercase name as stored (`u8`, `f32`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Dtype::U8 => "u8",
            Dtype::U16 => "u16",
            Dtype::I64 => "i64",
            Dtype::F32 => "f32",
            Dtype::F64 => "f64",
        }
    }
}

/// One per-frame array stored as `data/<key>` with shape `[frames, shape...]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArraySpec {
    /// Path below `data/`, e.g. `obs/tip_index/rgb`, `obs/proprio`, `action`.
    pub key: String,
    /// Element type.
    pub dtype: Dtype,
    /// Per-frame shape (e.g. `[192, 256, 3]` for RGB, `[23]` for a joint vector).
    pub shape: Vec<u64>,
    /// Element names for vector layouts (empty, or one per element of `shape`).
    #[serde(default)]
    pub names: Vec<String>,
    /// Unit of the values (`rad`, `m`, `"1"` for dimensionless, `""` for images).
    #[serde(default)]
    pub unit: String,
    /// Frames per chunk along the frame axis.
    pub chunk_frames: u64,
}

impl ArraySpec {
    /// An RGB image array `[h, w, 3]` u8, one frame per chunk.
    pub fn rgb(key: impl Into<String>, height: u64, width: u64) -> Self {
        Self {
            key: key.into(),
            dtype: Dtype::U8,
            shape: vec![height, width, 3],
            names: Vec::new(),
            unit: String::new(),
            chunk_frames: 1,
        }
    }

    /// A named vector array `[names.len()]`, 1024 frames per chunk.
    pub fn vector(key: impl Into<String>, dtype: Dtype, names: &[&str], unit: &str) -> Self {
        Self {
            key: key.into(),
            dtype,
            shape: vec![names.len() as u64],
            names: names.iter().map(|s| (*s).to_string()).collect(),
            unit: unit.to_string(),
            chunk_frames: 1024,
        }
    }

    /// Number of elements in one frame.
    pub fn frame_len(&self) -> u64 {
        self.shape.iter().product()
    }
}

/// Where a camera sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraRole {
    /// FingerEye camera at the fingertip, looking through the plate.
    FingertipTip,
    /// FingerEye camera at the finger root.
    FingertipRoot,
    /// Wrist camera.
    Wrist,
    /// Any other camera (scene, external).
    Other,
}

/// A camera whose images are recorded (`obs/<name>/rgb` by convention).
///
/// Stored in the spec as `name`, `role`, `module`, `width`, `height` and `intrinsics = {fx, fy, cx, cy,
/// distortion}` (the layout of format version 1, unchanged), held in memory as one [`CameraModel`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "StoredCamera", into = "StoredCamera")]
pub struct CameraSpec {
    /// Unique camera name (the `<name>` in `obs/<name>/rgb`).
    pub name: String,
    /// Mounting role.
    pub role: CameraRole,
    /// FingerEye module (finger) it belongs to, if any.
    pub module: Option<String>,
    /// The lens at the recorded resolution (its `width` × `height` is the recorded image size).
    pub camera: CameraModel,
}

/// [`CameraSpec`] as the spec stores it.
#[derive(Serialize, Deserialize)]
struct StoredCamera {
    name: String,
    role: CameraRole,
    #[serde(default)]
    module: Option<String>,
    width: u32,
    height: u32,
    intrinsics: StoredIntrinsics,
}

/// The pinhole + plumb-bob part of [`StoredCamera`] (OpenCV conventions, pixels).
#[derive(Serialize, Deserialize)]
struct StoredIntrinsics {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    distortion: [f64; 5],
}

impl From<StoredCamera> for CameraSpec {
    fn from(c: StoredCamera) -> Self {
        let k = c.intrinsics;
        Self {
            name: c.name,
            role: c.role,
            module: c.module,
            camera: CameraModel {
                width: c.width,
                height: c.height,
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
                distortion: k.distortion,
            },
        }
    }
}

impl From<CameraSpec> for StoredCamera {
    fn from(c: CameraSpec) -> Self {
        let k = c.camera;
        Self {
            name: c.name,
            role: c.role,
            module: c.module,
            width: k.width,
            height: k.height,
            intrinsics: StoredIntrinsics {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
                distortion: k.distortion,
            },
        }
    }
}

/// Everything that describes a dataset; stored in the root group attributes under `fingereye`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetSpec {
    /// Layout version ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// Task name (e.g. `coin_standing`).
    pub task: String,
    /// Robot description (e.g. `xarm7+leap_hand`).
    pub robot: String,
    /// Nominal recording rate (Hz); frame gaps are judged against 1 / rate.
    pub record_rate_hz: f64,
    /// Control loop rate (Hz).
    pub control_rate_hz: f64,
    /// Software that wrote the dataset (e.g. `fingereye 0.1.0`).
    pub software_version: String,
    /// Cameras.
    pub cameras: Vec<CameraSpec>,
    /// Per-frame arrays (without `timestamp_ns`, which is always added).
    pub arrays: Vec<ArraySpec>,
}

/// A spec that cannot be used, with the offending key or camera.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    /// Unsupported format version.
    #[error("format_version {0} is not supported (this build writes {FORMAT_VERSION})")]
    FormatVersion(u32),
    /// A rate is not a positive finite number.
    #[error("{name} = {value} Hz must be positive and finite")]
    Rate {
        /// Which rate.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A key is not a valid path below `data/`.
    #[error("array key {key:?} is invalid: {reason}")]
    BadKey {
        /// The key.
        key: String,
        /// Why.
        reason: &'static str,
    },
    /// Two arrays share a key, or one key is a group of another.
    #[error("array key {key:?} collides with {other:?}")]
    KeyCollision {
        /// The key.
        key: String,
        /// The key it collides with.
        other: String,
    },
    /// A per-frame dimension or `chunk_frames` is zero.
    #[error("array {key:?}: {what} must be positive")]
    ZeroSize {
        /// The key.
        key: String,
        /// Which size.
        what: &'static str,
    },
    /// `names` has the wrong length.
    #[error("array {key:?}: {names} names for {elements} elements per frame")]
    NamesLength {
        /// The key.
        key: String,
        /// Number of names.
        names: usize,
        /// Elements per frame.
        elements: u64,
    },
    /// Two cameras share a name.
    #[error("camera {0:?} is listed twice")]
    DuplicateCamera(String),
    /// A camera has a zero size or non-finite / non-positive intrinsics.
    #[error("camera {name:?}: {reason}")]
    BadCamera {
        /// Camera name.
        name: String,
        /// Why.
        reason: String,
    },
    /// `obs/<camera>/rgb` exists but does not have the camera's resolution.
    #[error("array {key:?} has per-frame shape {got:?} but camera {camera:?} needs {expected:?}")]
    CameraShape {
        /// The key.
        key: String,
        /// The camera.
        camera: String,
        /// `[height, width, 3]`.
        expected: Vec<u64>,
        /// The array's shape.
        got: Vec<u64>,
    },
}

fn check_key(key: &str) -> Result<(), SpecError> {
    let bad = |reason| SpecError::BadKey {
        key: key.to_string(),
        reason,
    };
    if key.is_empty() {
        return Err(bad("empty"));
    }
    if key == TIMESTAMP_KEY {
        return Err(bad("timestamp_ns is reserved (it is always recorded)"));
    }
    for seg in key.split('/') {
        if seg.is_empty() {
            return Err(bad("empty path segment"));
        }
        if seg.starts_with('.') || seg.starts_with("__") || seg == "zarr.json" || seg == "c" {
            return Err(bad(
                "a segment may not start with '.' or '__', nor be 'zarr.json' or 'c'",
            ));
        }
        if !seg
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
        {
            return Err(bad(
                "segments may only use ASCII letters, digits, '_', '-', '.'",
            ));
        }
    }
    Ok(())
}

impl DatasetSpec {
    /// Checks sizes, names, keys and cameras; returns the first problem found.
    pub fn validate(&self) -> Result<(), SpecError> {
        if self.format_version != FORMAT_VERSION {
            return Err(SpecError::FormatVersion(self.format_version));
        }
        for (name, value) in [
            ("record_rate_hz", self.record_rate_hz),
            ("control_rate_hz", self.control_rate_hz),
        ] {
            if !(value > 0.0) || !value.is_finite() {
                return Err(SpecError::Rate { name, value });
            }
        }
        let mut keys: BTreeSet<&str> = BTreeSet::new();
        for a in &self.arrays {
            check_key(&a.key)?;
            if let Some(other) = keys.iter().find(|k| {
                **k == a.key
                    || a.key.starts_with(&format!("{k}/"))
                    || k.starts_with(&format!("{}/", a.key))
            }) {
                return Err(SpecError::KeyCollision {
                    key: a.key.clone(),
                    other: (*other).to_string(),
                });
            }
            keys.insert(&a.key);
            if a.chunk_frames == 0 {
                return Err(SpecError::ZeroSize {
                    key: a.key.clone(),
                    what: "chunk_frames",
                });
            }
            if a.shape.contains(&0) {
                return Err(SpecError::ZeroSize {
                    key: a.key.clone(),
                    what: "every per-frame dimension",
                });
            }
            if !a.names.is_empty() && a.names.len() as u64 != a.frame_len() {
                return Err(SpecError::NamesLength {
                    key: a.key.clone(),
                    names: a.names.len(),
                    elements: a.frame_len(),
                });
            }
        }
        let mut cams: BTreeSet<&str> = BTreeSet::new();
        for c in &self.cameras {
            if !cams.insert(&c.name) {
                return Err(SpecError::DuplicateCamera(c.name.clone()));
            }
            let bad = |reason: &str| SpecError::BadCamera {
                name: c.name.clone(),
                reason: reason.to_string(),
            };
            let k = &c.camera;
            if k.width == 0 || k.height == 0 {
                return Err(bad("width and height must be positive"));
            }
            if !(k.fx > 0.0) || !(k.fy > 0.0) || !k.fx.is_finite() || !k.fy.is_finite() {
                return Err(bad("fx and fy must be positive and finite"));
            }
            if !k.cx.is_finite() || !k.cy.is_finite() || k.distortion.iter().any(|d| !d.is_finite())
            {
                return Err(bad("cx, cy and distortion must be finite"));
            }
            let key = crate::keys::rgb(&c.name);
            if let Some(a) = self.arrays.iter().find(|a| a.key == key) {
                let expected = vec![u64::from(k.height), u64::from(k.width), 3];
                if a.shape != expected || a.dtype != Dtype::U8 {
                    return Err(SpecError::CameraShape {
                        key,
                        camera: c.name.clone(),
                        expected,
                        got: a.shape.clone(),
                    });
                }
            }
        }
        Ok(())
    }

    /// The nominal frame period in ns.
    pub fn period_ns(&self) -> f64 {
        1e9 / self.record_rate_hz
    }
}
