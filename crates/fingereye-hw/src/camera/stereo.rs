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

    /// Where point `p` of `eye`'s image (pixel centres at integers) lies in the whole side-by-side
    /// frame of `frame_width`×`frame_height`: the inverse of [`StereoSplit::eye_into`].
    pub fn eye_to_frame(
        &self,
        eye: Eye,
        frame_width: u32,
        frame_height: u32,
        p: [f32; 2],
    ) -> [f32; 2] {
        let half = (frame_width / 2) as f32;
        let (x, y) = if self.rotates(eye) {
            (half - 1.0 - p[0], frame_height as f32 - 1.0 - p[1])
        } else {
            (p[0], p[1])
        };
        let offset = if eye == self.left { 0.0 } else { half };
        [x + offset, y]
    }

    fn rotates(&self, eye: Eye) -> bool {
        match eye {
            Eye::Tip => self.rotate_tip,
            Eye::Root => self.rotate_root,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eye_points_map_back_to_the_pixels_they_were_cut_from() {
        let (w, h) = (10u32, 4u32);
        // Every pixel of the frame carries its own coordinates.
        let frame = RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8, y as u8, 7]));
        for left in [Eye::Tip, Eye::Root] {
            for (rotate_tip, rotate_root) in
                [(false, false), (true, false), (false, true), (true, true)]
            {
                let split = StereoSplit {
                    left,
                    rotate_tip,
                    rotate_root,
                };
                for eye in [Eye::Tip, Eye::Root] {
                    let mut out = RgbImage::new(0, 0);
                    split.eye_into(&frame, eye, &mut out).unwrap();
                    for (x, y, px) in out.enumerate_pixels() {
                        let back = split.eye_to_frame(eye, w, h, [x as f32, y as f32]);
                        assert_eq!(
                            back,
                            [f32::from(px[0]), f32::from(px[1])],
                            "{split:?} {eye:?} eye pixel ({x}, {y})"
                        );
                    }
                }
            }
        }
    }
}
