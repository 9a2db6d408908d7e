//! The lens abstraction: mapping between pixels and undistorted normalised image coordinates.

use nalgebra::Vector2;

/// A calibrated lens: maps undistorted normalised coordinates (x/z, y/z in the camera frame) to pixels
/// (OpenCV convention, pixel centres at integers) and back.
pub trait Lens {
    /// Image width in pixels.
    fn width(&self) -> u32;
    /// Image height in pixels.
    fn height(&self) -> u32;
    /// Pixel of the undistorted normalised point `xn` (applies the distortion model).
    fn normalized_to_pixel(&self, xn: Vector2<f64>) -> Vector2<f64>;
    /// Undistorted normalised point seen at pixel `uv`; `None` where the model cannot be inverted.
    fn pixel_to_normalized(&self, uv: Vector2<f64>) -> Option<Vector2<f64>>;
}
