//! `PlateSensor` and its per-frame `Reading`: the sensing pipeline of `fingereye sense`.

use std::path::PathBuf;
use std::sync::Mutex;

use fingereye_sense::{
    CameraModel, Deformation, FrameReport, PlateSensor, SensorConfig, TrackMode,
};
use fingereye_tags::{BoardLayout, TagFamily};
use image::{GrayImage, RgbImage};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::error::{invalid, to_py};

/// The plate sensor of one FingerEye camera: tag detection and tracking, pooled PnP, and ΔL against a
/// tare. Frames are processed as one video (tracking carries from frame to frame).
#[pyclass(name = "PlateSensor", module = "fingereye")]
pub struct PyPlateSensor {
    // A Mutex only to make the class `Sync` as PyO3 requires (the tracker's caches are `Cell`s); methods
    // take `&mut self`, so PyO3's borrow flag already serialises access and `get_mut` never blocks.
    sensor: Mutex<PlateSensor>,
}

#[pymethods]
impl PyPlateSensor {
    /// Builds the sensor from the CLI's TOML files: `camera` (required), `layout` (default: the built-in
    /// 35-tag FingerEye layout) and `config` (default: the built-in sensor configuration).
    #[new]
    #[pyo3(signature = (camera, layout = None, config = None))]
    fn new(camera: PathBuf, layout: Option<PathBuf>, config: Option<PathBuf>) -> PyResult<Self> {
        let camera = CameraModel::load(&camera).map_err(|e| to_py(&e))?;
        let layout = match layout {
            Some(path) => BoardLayout::load(&path).map_err(|e| to_py(&e))?,
            None => BoardLayout::fingereye_default(),
        };
        let family = TagFamily::by_name(&layout.family).map_err(|e| to_py(&e))?;
        let config = match config {
            Some(path) => {
                let text = std::fs::read_to_string(&path).map_err(|e| {
                    to_py(&fingereye_sense::SenseError::Io {
                        path: path.clone(),
                        source: e,
                    })
                })?;
                SensorConfig::from_toml_str(&text).map_err(|e| to_py(&e))?
            }
            None => SensorConfig::default(),
        };
        let sensor = PlateSensor::new(camera, layout, family, config).map_err(|e| to_py(&e))?;
        Ok(Self {
            sensor: Mutex::new(sensor),
        })
    }

    /// Image width and height the camera model expects, pixels.
    #[getter]
    fn image_size(&mut self) -> PyResult<(u32, u32)> {
        let c = self.sensor()?.camera();
        Ok((c.width, c.height))
    }

    /// Tares over no-contact frames (processed in order from a fresh tracking state); returns how many
    /// gave a valid pose. Deformation is reported from then on.
    fn tare(&mut self, py: Python<'_>, images: Vec<PyReadonlyArrayDyn<'_, u8>>) -> PyResult<usize> {
        let images = images
            .iter()
            .map(gray_from_array)
            .collect::<PyResult<Vec<_>>>()?;
        let sensor = self.sensor()?;
        py.detach(|| sensor.tare(&images).map(|r| r.frames))
            .map_err(|e| to_py(&e))
    }

    /// Whether a tare reference is set.
    #[getter]
    fn is_tared(&mut self) -> PyResult<bool> {
        Ok(self.sensor()?.reference().is_some())
    }

    /// Forgets the previous pose, so the next frame runs full-frame acquisition.
    fn reset_tracking(&mut self) -> PyResult<()> {
        self.sensor()?.reset_tracking();
        Ok(())
    }

    /// Processes the next frame (an `(H, W)` grey or `(H, W, 3)` RGB uint8 array) into a `Reading`.
    fn process(
        &mut self,
        py: Python<'_>,
        image: PyReadonlyArrayDyn<'_, u8>,
    ) -> PyResult<PyReading> {
        let image = gray_from_array(&image)?;
        let sensor = self.sensor()?;
        let reading = py
            .detach(|| sensor.process(&image).map(PyReading::from_report))
            .map_err(|e| to_py(&e))?;
        Ok(reading)
    }
}

impl PyPlateSensor {
    /// The sensor; a poisoned lock (a panic inside an earlier call) is reported, not propagated.
    fn sensor(&mut self) -> PyResult<&mut PlateSensor> {
        self.sensor
            .get_mut()
            .map_err(|_| invalid("the sensor failed inside an earlier call; create a new one"))
    }
}

/// What the sensor reports for one frame. Pose: X_cam = R·X_plate + t (metres); ΔL =
/// [δx, δy, δz, δθx, δθy, δθz] (m, rad) in the tared plate frame, press depth = −δz.
#[pyclass(name = "Reading", module = "fingereye", frozen)]
pub struct PyReading {
    frame: u64,
    mode: &'static str,
    valid: bool,
    invalid_reason: Option<String>,
    pose: Option<PoseParts>,
    delta_l: Option<Deformation>,
    tag_ids: Vec<u32>,
    corners: Vec<[[f64; 2]; 4]>,
    tags_used: Vec<bool>,
    elapsed_s: f64,
}

/// A frame's pose as the getters hand it out.
struct PoseParts {
    /// `camera_from_plate`, homogeneous, metres.
    matrix: [[f64; 4]; 4],
    /// Its rotation vector, rad.
    rvec: [f64; 3],
    /// Its translation, metres.
    tvec: [f64; 3],
    /// RMS reprojection error, px.
    rms_px: f64,
    /// Tags in the solve.
    tags_used: usize,
    /// Covariance of [δrotvec; δt].
    covariance: [[f64; 6]; 6],
}

impl PyReading {
    fn from_report(r: &FrameReport) -> Self {
        let pose = r.pose.as_ref().map(|p| {
            let m = p.camera_from_plate.to_homogeneous();
            let t = p.camera_from_plate.translation.vector;
            let rv = p.camera_from_plate.rotation.scaled_axis();
            PoseParts {
                matrix: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])),
                rvec: [rv.x, rv.y, rv.z],
                tvec: [t.x, t.y, t.z],
                rms_px: p.rms_px,
                tags_used: p.tags_used,
                covariance: std::array::from_fn(|i| std::array::from_fn(|j| p.covariance[(i, j)])),
            }
        });
        Self {
            frame: r.frame,
            mode: match r.mode {
                TrackMode::Acquire => "acquire",
                TrackMode::Track => "track",
            },
            valid: r.valid,
            invalid_reason: r.invalid_reason.as_ref().map(|why| why.to_string()),
            pose,
            delta_l: r.deformation,
            tag_ids: r.tags.iter().map(|t| t.id).collect(),
            corners: r
                .tags
                .iter()
                .map(|t| t.corners.map(|c| [c.x, c.y]))
                .collect(),
            tags_used: r.tags.iter().map(|t| t.used).collect(),
            elapsed_s: r.elapsed.as_secs_f64(),
        }
    }
}

#[pymethods]
impl PyReading {
    /// Frame index since the sensor was created.
    #[getter]
    fn frame(&self) -> u64 {
        self.frame
    }

    /// "acquire" (full-frame detection) or "track" (from the previous pose).
    #[getter]
    fn mode(&self) -> &'static str {
        self.mode
    }

    /// Whether the pose passed the quality gate.
    #[getter]
    fn valid(&self) -> bool {
        self.valid
    }

    /// Why the frame is invalid; None when valid.
    #[getter]
    fn invalid_reason(&self) -> Option<String> {
        self.invalid_reason.clone()
    }

    /// `camera_from_plate` as a 4×4 homogeneous matrix (metres); None without a pose.
    #[getter]
    fn pose<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.pose.as_ref().map(|p| matrix(py, &p.matrix))
    }

    /// Rotation vector of `camera_from_plate` (axis × angle, rad); None without a pose.
    #[getter]
    fn rvec<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.pose.as_ref().map(|p| vector(py, &p.rvec))
    }

    /// Translation of `camera_from_plate`, metres; None without a pose.
    #[getter]
    fn tvec<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.pose.as_ref().map(|p| vector(py, &p.tvec))
    }

    /// RMS reprojection error of the used corners, pixels; None without a pose.
    #[getter]
    fn reproj_rms_px(&self) -> Option<f64> {
        self.pose.as_ref().map(|p| p.rms_px)
    }

    /// Tags in the pose solve (0 without a pose).
    #[getter]
    fn tags_used(&self) -> usize {
        self.pose.as_ref().map_or(0, |p| p.tags_used)
    }

    /// Covariance of [δrotvec; δt] (rad, m), 6×6; None without a pose.
    #[getter]
    fn pose_covariance<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.pose.as_ref().map(|p| matrix(py, &p.covariance))
    }

    /// ΔL = [δx, δy, δz, δθx, δθy, δθz] (m, rad) against the tare; None before a tare or on an invalid
    /// frame.
    #[getter]
    fn delta_l<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.delta_l.map(|d| vector(py, &d.as_array()))
    }

    /// Press depth −δz, metres (positive into the camera); None when ΔL is.
    #[getter]
    fn press_depth(&self) -> Option<f64> {
        self.delta_l.map(|d| d.press_depth())
    }

    /// Ids of the accepted tags, shape (N,).
    #[getter]
    fn tag_ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u32>> {
        Array1::from(self.tag_ids.clone()).into_pyarray(py)
    }

    /// Corners of the accepted tags, pixels (OpenCV convention), tag-local order TL, TR, BR, BL; shape
    /// (N, 4, 2).
    #[getter]
    fn corners<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        Array3::from_shape_fn((self.corners.len(), 4, 2), |(i, k, c)| {
            self.corners[i][k][c]
        })
        .into_pyarray(py)
    }

    /// Whether the pose solve kept each accepted tag, shape (N,).
    #[getter]
    fn tag_used<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        Array1::from(self.tags_used.clone()).into_pyarray(py)
    }

    /// Processing time of the frame, seconds.
    #[getter]
    fn elapsed_s(&self) -> f64 {
        self.elapsed_s
    }

    fn __repr__(&self) -> String {
        format!(
            "Reading(frame={}, mode={}, valid={}, tags={}, tags_used={}, tared={})",
            self.frame,
            self.mode,
            if self.valid { "True" } else { "False" },
            self.tag_ids.len(),
            self.pose.as_ref().map_or(0, |p| p.tags_used),
            if self.delta_l.is_some() {
                "True"
            } else {
                "False"
            },
        )
    }
}

/// Reads an image file as 8-bit grey, exactly as the CLI does (any format the `image` crate decodes;
/// colour by the sensor's BT.601 rule); shape (H, W), uint8.
#[pyfunction]
pub(crate) fn load_gray(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyArray2<u8>>> {
    let img = fingereye_sense::load_gray(&path).map_err(|e| to_py(&e))?;
    let (w, h) = img.dimensions();
    let a = Array2::from_shape_vec((h as usize, w as usize), img.into_raw())
        .map_err(|e| invalid(format!("decoded image of {w}×{h}: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// An `(H, W)` grey or `(H, W, 3)` RGB uint8 array as a grey image (RGB by the sensor's BT.601 rule, as
/// the CLI, the rig and the twin convert).
fn gray_from_array(a: &PyReadonlyArrayDyn<'_, u8>) -> PyResult<GrayImage> {
    let view = a.as_array();
    let shape = view.shape().to_vec();
    let pixels: Vec<u8> = view.iter().copied().collect();
    let size = |h: usize, w: usize| -> PyResult<(u32, u32)> {
        match (u32::try_from(w), u32::try_from(h)) {
            (Ok(w), Ok(h)) if w > 0 && h > 0 => Ok((w, h)),
            _ => Err(invalid(format!(
                "image of shape {shape:?} is empty or too large"
            ))),
        }
    };
    match shape.as_slice() {
        [h, w] => {
            let (w, h) = size(*h, *w)?;
            GrayImage::from_raw(w, h, pixels)
                .ok_or_else(|| invalid(format!("image of shape {shape:?}")))
        }
        [h, w, 3] => {
            let (w, h) = size(*h, *w)?;
            let rgb = RgbImage::from_raw(w, h, pixels)
                .ok_or_else(|| invalid(format!("image of shape {shape:?}")))?;
            Ok(fingereye_sense::rgb_to_gray(&rgb))
        }
        _ => Err(invalid(format!(
            "an image is a (H, W) grey or (H, W, 3) RGB uint8 array; got shape {shape:?}"
        ))),
    }
}

fn vector<'py, const N: usize>(py: Python<'py>, v: &[f64; N]) -> Bound<'py, PyArray1<f64>> {
    Array1::from(v.to_vec()).into_pyarray(py)
}

fn matrix<'py, const N: usize>(py: Python<'py>, m: &[[f64; N]; N]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((N, N), |(i, j)| m[i][j]).into_pyarray(py)
}
