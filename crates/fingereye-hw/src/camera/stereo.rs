//! Splitting a FingerEye module's side-by-side stereo frame into its tip and root eyes.

use super::{CameraConfig, CameraError, Eye, StereoConfig};
use image::RgbImage;

/// Splits a FingerEye module's side-by-side stereo frame (1280×480) into its eyes.
///
/// The frame is cut at width/2; `left` says which eye is in the left half, and each eye can be
/// rotated by 180° (the authors' index module has both eyes mounted upside down).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StereoSplit {
    /// The eye in the left half.
    pub left: Eye,
    /// Rotate the tip eye by 180°.
    pub rotate_tip: bool,
    /// Rotate the root eye by 180°.
    pub rotate_root: bool,
}

impl StereoSplit {
    /// The split a stereo config describes.
    pub fn new(config: &StereoConfig) -> Self {
        StereoSplit {
            left: config.left,
            rotate_tip: config.rotate_180.contains(&Eye::Tip),
            rotate_root: config.rotate_180.contains(&Eye::Root),
        }
    }

    /// The split of a camera config, `None` for a mono camera.
    pub fn from_camera(config: &CameraConfig) -> Option<Self> {
        config.stereo.as_ref().map(Self::new)
    }

    /// Cuts `frame` into `tip` and `root` (each resized to (width/2)×height only if needed).
    pub fn split_into(
        &self,
        frame: &RgbImage,
        tip: &mut RgbImage,
        root: &mut RgbImage,
    ) -> Result<(), CameraError> {
        self.eye_into(frame, Eye::Tip, tip)?;
        self.eye_into(frame, Eye::Root, root)
    }

    /// Cuts one eye out of `frame` into `out` (resized to (width/2)×height only if needed), e.g.
    /// only the tip eye for the sensing pipeline.
    pub fn eye_into(
        &self,
        frame: &RgbImage,
        eye: Eye,
        out: &mut RgbImage,
    ) -> Result<(), CameraError> {
        let (w, h) = frame.dimensions();
        if w == 0 || h == 0 || w % 2 != 0 {
            return Err(CameraError::Stereo(format!(
                "frame is {w}×{h}; a side-by-side stereo frame needs an even, non-zero width"
            )));
        }
        let half = w / 2;
        if out.dimensions() != (half, h) {
            *out = RgbImage::new(half, h);
        }
        let row_bytes = half as usize * 3;
        let offset = if eye == self.left { 0 } else { row_bytes };
        let rotate = self.rotates(eye);
        let src = frame.as_raw();
        let dst: &mut [u8] = out;
        let h = h as usize;
        for y in 0..h {
            let src_row = &src[y * 2 * row_bytes + offset..][..row_bytes];
            if rotate {
                // 180°: row y becomes row h-1-y, with its pixels in reverse order.
                let dst_row = &mut dst[(h - 1 - y) * row_bytes..][..row_bytes];
                for (d, s) in dst_row
                    .chunks_exact_mut(3)
                    .zip(src_row.chunks_exact(3).rev())
                {
                    d.copy_from_slice(s);
                }
            } else {
                dst[y * row_bytes..][..row_bytes].copy_from_slice(src_row);
            }
        }
        Ok(())
    }

    /// Cuts `frame` into new (tip, root) images.
    pub fn split(&self, frame: &RgbImage) -> Result<(RgbImage, RgbImage), CameraError> {
        let (mut tip, mut root) = (RgbImage::new(0, 0), RgbImage::new(0, 0));
        self.split_into(frame, &mut tip, &mut root)?;
        Ok((tip, root))
    }

    fn rotates(&self, eye: Eye) -> bool {
        match eye {
            Eye::Tip => self.rotate_tip,
            Eye::Root => self.rotate_root,
        }
    }
}
