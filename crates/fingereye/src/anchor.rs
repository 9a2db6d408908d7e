//! The benchmark's anchor: libapriltag 3 (Debian's `libapriltag-dev`) through the `apriltag` crate,
//! tag25h9, single thread, built only with the cargo feature `apriltag`.
//!
//! Corners are converted to our conventions: libapriltag reports them counter-clockwise starting at
//! the bitmap's bottom-left (BL, BR, TR, TL in image terms for an upright tag) with pixel centres at
//! +0.5 (`research/tag-anchors.md` §3.4); we reorder them to TL, TR, BR, BL and subtract 0.5 px.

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
    use image::GrayImage;

    use super::*;

    /// A libapriltag tag25h9 detector.
    pub struct AprilTagAnchor {
        detector: apriltag::Detector,
    }

    impl AprilTagAnchor {
        /// A detector at `decimate` (libapriltag's `quad_decimate`), one thread, otherwise
        /// libapriltag's defaults (quad_sigma 0, refine_edges on, sharpening 0.25), correcting up to
        /// 2 bits as pupil-apriltags does by default.
        pub fn new(decimate: f32) -> Result<Self> {
            let mut detector = apriltag::Detector::builder()
                .add_family_bits(apriltag::Family::tag_25h9(), 2)
                .build()
                .map_err(|e| anyhow!("creating the libapriltag detector: {e}"))?;
            detector.set_thread_number(1);
            detector.set_decimation(decimate);
            Ok(Self { detector })
        }

        /// A frame copied into libapriltag's image type (done before timing).
        pub fn image(&self, img: &GrayImage) -> Result<apriltag::Image> {
            let (w, h) = (img.width() as usize, img.height() as usize);
            let mut image = apriltag::Image::zeros_with_alignment(
                w,
                h,
                apriltag::image_buf::DEFAULT_ALIGNMENT_U8,
            )
            .map_err(|e| anyhow!("creating a {w}×{h} libapriltag image: {e}"))?;
            if w == 0 {
                return Ok(image);
            }
            let stride = image.stride();
            let buf = image.as_slice_mut();
            for (y, row) in img.as_raw().chunks_exact(w).enumerate() {
                buf[y * stride..y * stride + w].copy_from_slice(row);
            }
            Ok(image)
        }

        /// Detects tags: (id, corners in our convention).
        pub fn detect(&mut self, image: &apriltag::Image) -> Vec<(u32, [Vector2<f64>; 4])> {
            self.detector
                .detect(image)
                .iter()
                .map(|d| (d.id() as u32, corners_from_apriltag(d.corners())))
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apriltag_corners_become_tl_tr_br_bl_with_opencv_centres() {
        // libapriltag for an upright tag: BL, BR, TR, TL with pixel centres at +0.5.
        let p = [[10.5, 20.5], [20.5, 20.5], [20.5, 10.5], [10.5, 10.5]];
        let c = corners_from_apriltag(p);
        let want = [(10.0, 10.0), (20.0, 10.0), (20.0, 20.0), (10.0, 20.0)];
        for (k, (got, (x, y))) in c.iter().zip(want).enumerate() {
            assert_eq!((got.x, got.y), (x, y), "corner {k}");
        }
    }
}
