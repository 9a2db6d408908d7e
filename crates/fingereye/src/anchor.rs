//! The benchmark's anchor: libapriltag 3 (Debian's `libapriltag-dev`) through the `apriltag` crate,
//! tag25h9, single thread, built only with the cargo feature `apriltag`.
//!
//! Corners are converted to our conventions: libapriltag reports them counter-clockwise starting at
//! the bitmap's bottom-left (BL, BR, TR, TL in image terms for an upright tag) with pixel centres at
//! +0.5 (`research/tag-anchors.md` §3.4); we reorder them to TL, TR, BR, BL and subtract 0.5 px.

use image::GrayImage;
use nalgebra::Vector2;

/// Whether this build has the libapriltag anchor.
pub const AVAILABLE: bool = cfg!(feature = "apriltag");

/// libapriltag corner index for each of our corners TL, TR, BR, BL.
pub const APRILTAG_CORNER_FOR: [usize; 4] = [3, 2, 1, 0];

/// Converts libapriltag's corners to ours (order TL, TR, BR, BL; OpenCV pixel centres).
pub fn corners_from_apriltag(p: [[f64; 2]; 4]) -> [Vector2<f64>; 4] {
    APRILTAG_CORNER_FOR.map(|k| Vector2::new(p[k][0] - 0.5, p[k][1] - 0.5))
}

#[cfg(feature = "apriltag")]
pub use with_lib::AprilTagAnchor;

#[cfg(feature = "apriltag")]
mod with_lib {
    use anyhow::{anyhow, Result};

    use super::*;

    /// A libapriltag tag25h9 detector with its image buffer.
    pub struct AprilTagAnchor {
        detector: apriltag::Detector,
        image: apriltag::Image,
    }

    impl AprilTagAnchor {
        /// A detector for `width`×`height` frames at `decimate` (libapriltag's `quad_decimate`), one
        /// thread, otherwise libapriltag's defaults (quad_sigma 0, refine_edges on, sharpening 0.25),
        /// correcting up to 2 bits as pupil-apriltags does by default.
        pub fn new(width: u32, height: u32, decimate: f32) -> Result<Self> {
            let mut detector = apriltag::Detector::builder()
                .add_family_bits(apriltag::Family::tag_25h9(), 2)
                .build()
                .map_err(|e| anyhow!("creating the libapriltag detector: {e}"))?;
            detector.set_thread_number(1);
            detector.set_decimation(decimate);
            let image = apriltag::Image::zeros_with_alignment(
                width as usize,
                height as usize,
                apriltag::image_buf::DEFAULT_ALIGNMENT_U8,
            )
            .map_err(|e| anyhow!("creating a libapriltag image: {e}"))?;
            Ok(Self { detector, image })
        }

        /// Copies a frame into the detector's image buffer (not part of the timed detection).
        pub fn load(&mut self, img: &GrayImage) -> Result<()> {
            let (w, h) = (self.image.width(), self.image.height());
            if img.width() as usize != w || img.height() as usize != h {
                return Err(anyhow!("image is {}×{} px, the anchor was built for {w}×{h}", img.width(), img.height()));
            }
            if w == 0 {
                return Ok(());
            }
            let stride = self.image.stride();
            let buf = self.image.as_slice_mut();
            for (y, row) in img.as_raw().chunks_exact(w).enumerate() {
                buf[y * stride..y * stride + w].copy_from_slice(row);
            }
            Ok(())
        }

        /// Detects tags in the loaded frame: (id, corners in our convention).
        pub fn detect(&mut self) -> Vec<(u32, [Vector2<f64>; 4])> {
            self.detector
                .detect(&self.image)
                .iter()
                .map(|d| (d.id() as u32, corners_from_apriltag(d.corners())))
                .collect()
        }
    }
}
