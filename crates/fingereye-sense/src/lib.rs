//! Plate pose and deformation from a FingerEye tip camera image.
//!
//! Input: 8-bit grey frames of the tag-array plate (colour frames through [`gray`], one BT.601 rule for
//! the rig, the twin and the CLI), a [`CameraModel`] (pinhole + OpenCV plumb-bob
//! distortion) and a [`fingereye_tags::BoardLayout`]. Output: per frame the tag corners (pixels, OpenCV
//! convention), the plate pose `camera_from_plate` (X_cam = R·X_plate + t, metres) from one pooled robust
//! PnP over every accepted corner, its quality figures, and the deformation ΔL against an explicit tare
//! reference (see `design.md`: t = R_refᵀ(t − t_ref), R = R_refᵀR, press depth = −Δz). SI units inside.
//!
//! [`wrench`] turns ΔL into a contact wrench: the model, its calibration and the sensitivity analysis.
//! [`onset`] detects contact onset on the press depth, with the paper's delicate-object presets.
//!
//! Does not open cameras or render.
//!
//! # Quick start
//!
//! Tare on a rendered view of the built-in plate at rest, press it 0.1 mm toward the camera, and read
//! the pose, the press depth and the wrench of the reference plate back from the image:
//!
//! ```rust
//! use fingereye_sense::{wrench::WrenchModel, CameraModel, PlateSensor, SensorConfig};
//! use fingereye_tags::render::{render_plate, RenderOptions};
//! use fingereye_tags::{BoardLayout, TagFamily};
//! use nalgebra::{Isometry3, Vector3};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let (camera, layout, family) =
//!     (CameraModel::simulated_tip(), BoardLayout::fingereye_default(), TagFamily::tag25h9());
//! let view = |pose| render_plate(&camera, &pose, &layout, &family, &RenderOptions::default());
//! let rest = Isometry3::new(Vector3::new(0.2e-3, 0.8e-3, 10e-3), Vector3::new(-0.06, 0.015, -0.02));
//! let pressed = rest * Isometry3::translation(0.0, 0.0, -0.1e-3); // plate z points away from the camera
//!
//! let mut sensor = PlateSensor::new(camera.clone(), layout.clone(), family.clone(), SensorConfig::default())?;
//! sensor.tare(&[view(rest)?])?;
//! let report = sensor.process(&view(pressed)?)?;
//! let pose = report.pose.as_ref().ok_or("no pose")?.camera_from_plate;
//! assert!(report.valid && (pose.translation.vector - pressed.translation.vector).norm() < 5e-6);
//! let delta_l = report.deformation.ok_or("no ΔL")?;
//! assert!((delta_l.press_depth() - 0.1e-3).abs() < 3e-6, "{} m", delta_l.press_depth());
//! // F = K·ΔL + b: the reference plate's 740 N/m normal stiffness makes that press about 74 mN.
//! let f = WrenchModel::reference().wrench(&delta_l);
//! assert!((f[2] + 0.074).abs() < 3e-3, "fz {} N", f[2]);
//! # Ok(())
//! # }
//! ```

pub mod baseline;
pub mod camera;
pub mod deformation;
pub mod edge_model;
pub mod error;
pub mod gray;
pub mod keyline;
pub mod onset;
pub mod pipeline;
pub mod pnp;
pub mod tracker;
pub mod wrench;

pub use baseline::{AveragedTagPoses, PlateEstimator};
pub use camera::{CameraError, CameraModel};
pub use deformation::{Deformation, TareAccumulator, TareReference};
pub use error::SenseError;
pub use gray::{gray_from_dynamic, load_gray, luma, rgb_to_gray, rgb_to_gray_into, ImageFileError};
pub use keyline::{KeylineConfig, KeylineTracker};
pub use onset::{
    ObjectPreset, Onset, OnsetConfig, OnsetDetector, OnsetError, OnsetEvent, OnsetPresets,
};
pub use pipeline::{
    FrameReport, InvalidReason, PlateSensor, SensorConfig, TagReport, TimingStats, TrackMode,
};
pub use pnp::{PnpConfig, PnpError, PnpSolver, PoseEstimate, TagCorrespondence};
pub use tracker::{Tracker, TrackerConfig};
