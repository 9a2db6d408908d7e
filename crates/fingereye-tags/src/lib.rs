//! Tag families, board layouts, full-frame tag detection, sub-pixel edge refinement and synthetic
//! rendering of tag plates.
//!
//! Input: 8-bit grey images ([`image::GrayImage`]). Output: tag ids with corners in pixels, in the tag's
//! local corner order (top-left, top-right, bottom-right, bottom-left of the tag bitmap as the AprilTag
//! reference library draws it) and the OpenCV pixel convention (pixel centres at integer coordinates).
//! Plate coordinates are SI (metres) with x right, y down, z away from the camera.
//!
//! This crate knows nothing about a particular lens: everything that needs one takes a [`Lens`], which
//! `fingereye-camera`'s `CameraModel` implements.
//!
//! # Quick start
//!
//! Render the built-in 35-tag plate as the simulated tip camera sees it 10 mm away, detect the tags and
//! compare their corners with the analytic projection of the layout:
//!
//! ```rust
//! use fingereye_camera::CameraModel;
//! use fingereye_tags::render::{project_corners, render_plate, RenderOptions};
//! use fingereye_tags::{BoardLayout, Detector, DetectorConfig, TagFamily};
//! use nalgebra::{Isometry3, Vector3};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let (lens, layout, family) =
//!     (CameraModel::simulated_tip(), BoardLayout::fingereye_default(), TagFamily::tag25h9());
//! let camera_from_plate =
//!     Isometry3::new(Vector3::new(0.2e-3, 0.8e-3, 10e-3), Vector3::new(-0.06, 0.015, -0.02));
//! let image = render_plate(&lens, &camera_from_plate, &layout, &family, &RenderOptions::default())?;
//!
//! let mut detector = Detector::new(family, DetectorConfig::default())?;
//! let mut found = Vec::new();
//! detector.detect(&image, Some(&lens), &mut found);
//! let truth = project_corners(&lens, &camera_from_plate, &layout);
//! assert_eq!(found.len(), truth.iter().filter(|(_, _, inside)| *inside).count());
//! for tag in &found {
//!     let (_, corners, _) = truth.iter().find(|(id, _, _)| *id == tag.id).ok_or("not in the layout")?;
//!     for (got, want) in tag.corners.iter().zip(corners) {
//!         // Within a pixel from detection alone (`fingereye-sense`'s tracker refines them further).
//!         assert!((got - want).norm() < 1.0, "tag {}: corner {got} px, truth {want} px", tag.id);
//!     }
//! }
//! # Ok(())
//! # }
//! ```

pub mod detect;
pub mod error;
pub mod family;
pub mod layout;
pub mod lens;
pub mod markers;
pub mod refine;
pub mod render;
#[cfg(test)]
mod test_data;
pub mod truth;

pub use detect::{Detection, Detector, DetectorConfig, DetectorStats};
pub use error::TagError;
pub use family::{Decoded, TagFamily};
pub use layout::{BoardLayout, TagPlacement};
pub use lens::Lens;
pub use markers::MarkerLayout;
