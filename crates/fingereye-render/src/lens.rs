//! Per-view lens tables: the undistorted normalised ray of every output pixel, computed once on the
//! CPU in f64 with the sensing pipeline's own camera model, and the pinhole the world pass renders
//! with so that every ray of the view lands inside it.

use fingereye_camera::CameraModel;

/// Undistorted normalised coordinates of each output pixel and the world pass that covers them.
#[derive(Clone, Debug, PartialEq)]
pub struct LensTable {
    /// Output width (px).
    pub width: u32,
    /// Output height (px).
    pub height: u32,
    /// Four f32 per pixel, row-major: x_n, y_n, valid (1 or 0), 0.
    pub rays: Vec<f32>,
    /// World-pass pinhole [fx, fy, cx, cy] (px; pixel centres at integers).
    pub world_k: [f64; 4],
    /// World-pass size (px).
    pub world_size: [u32; 2],
}

/// Texels of margin around the world pass, so bilinear taps at its outermost rays stay inside.
const MARGIN: f64 = 2.0;

impl LensTable {
    /// The table of `camera`; `world_scale` is the world pass's focal length over the camera's.
    pub fn new(camera: &CameraModel, world_scale: f64) -> Self {
        let (w, h) = (camera.width, camera.height);
        let mut rays = Vec::with_capacity((w * h * 4) as usize);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for v in 0..h {
            for u in 0..w {
                let uv = nalgebra::Vector2::new(f64::from(u), f64::from(v));
                match camera.pixel_to_normalized(uv) {
                    Some(xn) if xn.x.is_finite() && xn.y.is_finite() => {
                        lo = [lo[0].min(xn.x), lo[1].min(xn.y)];
                        hi = [hi[0].max(xn.x), hi[1].max(xn.y)];
                        rays.extend_from_slice(&[xn.x as f32, xn.y as f32, 1.0, 0.0]);
                    }
                    _ => rays.extend_from_slice(&[0.0, 0.0, 0.0, 0.0]),
                }
            }
        }
        if !lo[0].is_finite() {
            lo = [0.0, 0.0];
            hi = [0.0, 0.0];
        }
        let (fx, fy) = (camera.fx * world_scale, camera.fy * world_scale);
        let cx = -lo[0] * fx + MARGIN;
        let cy = -lo[1] * fy + MARGIN;
        let ww = ((hi[0] - lo[0]) * fx + 2.0 * MARGIN).ceil() as u32 + 1;
        let wh = ((hi[1] - lo[1]) * fy + 2.0 * MARGIN).ceil() as u32 + 1;
        Self {
            width: w,
            height: h,
            rays,
            world_k: [fx, fy, cx, cy],
            world_size: [ww, wh],
        }
    }
}
