//! Area-average downscaling into reused buffers: full-resolution eyes (640×480) to the recorded
//! policy size (256×192, a factor of 2.5) without allocating per frame.
//!
//! Each output pixel is the mean of the input pixels its footprint covers, with fractional weights
//! at the footprint's edges (the "area" filter), applied separably: rows into a float scratch
//! buffer, then columns.

use image::RgbImage;

/// Per-axis taps of the area filter: for each output index, (first input index, weights).
#[derive(Clone, Debug)]
struct AxisTaps {
    start: Vec<usize>,
    weights: Vec<Vec<f32>>,
}

impl AxisTaps {
    fn new(src: u32, dst: u32) -> Self {
        let scale = f64::from(src) / f64::from(dst);
        let mut start = Vec::with_capacity(dst as usize);
        let mut weights = Vec::with_capacity(dst as usize);
        for o in 0..dst {
            let a = f64::from(o) * scale;
            let b = (a + scale).min(f64::from(src));
            let first = a.floor() as usize;
            let last = (b.ceil() as usize).min(src as usize).max(first + 1);
            let w: Vec<f32> = (first..last)
                .map(|i| {
                    let lo = a.max(i as f64);
                    let hi = b.min(i as f64 + 1.0);
                    ((hi - lo).max(0.0) / (b - a)) as f32
                })
                .collect();
            start.push(first);
            weights.push(w);
        }
        Self { start, weights }
    }
}

/// A downscaler from one fixed size to another.
#[derive(Clone, Debug)]
pub struct AreaResizer {
    src: (u32, u32),
    dst: (u32, u32),
    x: AxisTaps,
    y: AxisTaps,
    /// Rows filtered horizontally: src height × dst width × 3.
    scratch: Vec<f32>,
}

impl AreaResizer {
    /// A resizer from `src` (w, h) to `dst` (w, h); `dst` must not be larger than `src`.
    pub fn new(src: (u32, u32), dst: (u32, u32)) -> Option<Self> {
        if dst.0 == 0 || dst.1 == 0 || dst.0 > src.0 || dst.1 > src.1 {
            return None;
        }
        Some(Self {
            src,
            dst,
            x: AxisTaps::new(src.0, dst.0),
            y: AxisTaps::new(src.1, dst.1),
            scratch: vec![0.0; src.1 as usize * dst.0 as usize * 3],
        })
    }

    /// The output size (w, h).
    pub fn output_size(&self) -> (u32, u32) {
        self.dst
    }

    /// Resizes `src` into `dst` (reallocated only if its size is wrong); `false` when `src` is not
    /// the size this resizer was made for.
    pub fn resize_into(&mut self, src: &RgbImage, dst: &mut RgbImage) -> bool {
        if src.dimensions() != self.src {
            return false;
        }
        if dst.dimensions() != self.dst {
            *dst = RgbImage::new(self.dst.0, self.dst.1);
        }
        let (sw, sh) = (self.src.0 as usize, self.src.1 as usize);
        let dw = self.dst.0 as usize;
        let raw = src.as_raw();
        for r in 0..sh {
            let row = &raw[r * sw * 3..(r + 1) * sw * 3];
            for (o, (&s0, w)) in self.x.start.iter().zip(&self.x.weights).enumerate() {
                let mut acc = [0f32; 3];
                for (k, &wk) in w.iter().enumerate() {
                    let p = &row[(s0 + k) * 3..(s0 + k) * 3 + 3];
                    acc[0] += wk * f32::from(p[0]);
                    acc[1] += wk * f32::from(p[1]);
                    acc[2] += wk * f32::from(p[2]);
                }
                let out = &mut self.scratch[(r * dw + o) * 3..(r * dw + o) * 3 + 3];
                out.copy_from_slice(&acc);
            }
        }
        let out = dst.as_mut();
        for (oy, (&s0, w)) in self.y.start.iter().zip(&self.y.weights).enumerate() {
            for ox in 0..dw {
                let mut acc = [0f32; 3];
                for (k, &wk) in w.iter().enumerate() {
                    let p = &self.scratch[((s0 + k) * dw + ox) * 3..((s0 + k) * dw + ox) * 3 + 3];
                    acc[0] += wk * p[0];
                    acc[1] += wk * p[1];
                    acc[2] += wk * p[2];
                }
                let o = &mut out[(oy * dw + ox) * 3..(oy * dw + ox) * 3 + 3];
                for c in 0..3 {
                    o[c] = acc[c].round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_factor_is_a_block_mean_and_constants_stay_constant() {
        let mut src = RgbImage::new(4, 2);
        for (x, y, p) in src.enumerate_pixels_mut() {
            *p = image::Rgb([(x * 10 + y * 100) as u8, 50, 200]);
        }
        let mut r = AreaResizer::new((4, 2), (2, 1)).expect("sizes");
        let mut dst = RgbImage::new(2, 1);
        assert!(r.resize_into(&src, &mut dst));
        // Block (0..2, 0..2): (0 + 10 + 100 + 110) / 4 = 55.
        assert_eq!(dst.get_pixel(0, 0).0, [55, 50, 200]);
        assert_eq!(dst.get_pixel(1, 0).0, [75, 50, 200]);

        let flat = RgbImage::from_pixel(640, 480, image::Rgb([17, 130, 251]));
        let mut r = AreaResizer::new((640, 480), (256, 192)).expect("sizes");
        let mut out = RgbImage::new(1, 1);
        assert!(r.resize_into(&flat, &mut out));
        assert_eq!(out.dimensions(), (256, 192));
        assert!(out.pixels().all(|p| p.0 == [17, 130, 251]));
        assert!(!r.resize_into(&RgbImage::new(10, 10), &mut out));
    }

    #[test]
    fn fractional_factor_preserves_the_mean_of_a_ramp() {
        let mut src = RgbImage::new(640, 480);
        for (x, _, p) in src.enumerate_pixels_mut() {
            *p = image::Rgb([(x * 255 / 639) as u8, 0, 0]);
        }
        let mut r = AreaResizer::new((640, 480), (256, 192)).expect("sizes");
        let mut out = RgbImage::new(256, 192);
        assert!(r.resize_into(&src, &mut out));
        let mean = |img: &RgbImage| {
            img.pixels().map(|p| f64::from(p.0[0])).sum::<f64>()
                / f64::from(img.width() * img.height())
        };
        assert!(
            (mean(&src) - mean(&out)).abs() < 0.6,
            "{} vs {}",
            mean(&src),
            mean(&out)
        );
        assert!(AreaResizer::new((10, 10), (20, 5)).is_none());
    }
}
