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

pub mod camera;
pub mod deformation;
pub mod edge_model;
pub mod error;
pub mod gray;
pub mod onset;
pub mod pipeline;
pub mod pnp;
pub mod tracker;
pub mod wrench;

pub use camera::{CameraError, CameraModel};
pub use deformation::{Deformation, TareReference};
pub use error::SenseError;
pub use gray::{gray_from_dynamic, luma, rgb_to_gray, rgb_to_gray_into};
pub use onset::{
    ObjectPreset, Onset, OnsetConfig, OnsetDetector, OnsetError, OnsetEvent, OnsetPresets,
};
pub use pipeline::{
    FrameReport, InvalidReason, PlateSensor, SensorConfig, TagReport, TimingStats, TrackMode,
};
pub use pnp::{PnpConfig, PnpError, PnpSolver, PoseEstimate, TagCorrespondence};
pub use tracker::{Tracker, TrackerConfig};
