//! Tag families, board layouts, full-frame tag detection, sub-pixel edge refinement and synthetic
//! rendering of tag plates.
//!
//! Input: 8-bit grey images ([`image::GrayImage`]). Output: tag ids with corners in pixels, in the tag's
//! local corner order (top-left, top-right, bottom-right, bottom-left of the tag bitmap as the AprilTag
//! reference library draws it) and the OpenCV pixel convention (pixel centres at integer coordinates).
//! Plate coordinates are SI (metres) with x right, y down, z away from the camera.
//!
//! This crate knows nothing about a particular lens: everything that needs one takes a [`Lens`], which
//! `fingereye-sense`'s camera model implements.

pub mod detect;
pub mod error;
pub mod family;
pub mod layout;
pub mod lens;
pub mod refine;
pub mod render;
#[cfg(test)]
mod test_data;

pub use detect::{Detection, Detector, DetectorConfig, DetectorStats};
pub use error::TagError;
pub use family::{Decoded, TagFamily};
pub use layout::{BoardLayout, TagPlacement};
pub use lens::Lens;
