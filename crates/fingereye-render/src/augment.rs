//! Camera-noise augmentation of rendered RGB images, as the authors' data pipeline does it
//! (reference-impl.md §6.3): contrast, brightness, Gaussian noise, box blur, hue and saturation.

use image::RgbImage;
use rand::Rng;
use rand_distr::{Distribution, Normal, Uniform};

/// Ranges of the camera-noise knobs (the authors' values by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraNoise {
    /// Contrast factor drawn from U(lo, hi).
    pub contrast: [f32; 2],
    /// Brightness offset drawn from U(lo, hi) on the 0–255 scale.
    pub brightness: [f32; 2],
    /// Gaussian noise σ on the 0–255 scale.
    pub noise_sigma: f32,
    /// Box-blur kernel side (odd; 0 or 1: none) for cameras that blur.
    pub blur: u32,
    /// Hue shift drawn from U(−h, h) (fraction of a turn) with probability `hue_p`.
    pub hue: f32,
    /// Probability of a hue shift.
    pub hue_p: f32,
    /// Saturation factor drawn from U(lo, hi) with probability `saturation_p`.
    pub saturation: [f32; 2],
    /// Probability of a saturation change.
    pub saturation_p: f32,
}

impl Default for CameraNoise {
    fn default() -> Self {
        Self {
            contrast: [0.5, 1.5],
            brightness: [-25.0, 25.0],
            noise_sigma: 40.0,
            blur: 7,
            hue: 0.1,
            hue_p: 0.5,
            saturation: [0.5, 2.0],
            saturation_p: 0.25,
        }
    }
}

/// One draw of the knobs for one image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseSample {
    /// Contrast factor about the image mean.
    pub contrast: f32,
    /// Brightness offset (0–255 scale).
    pub brightness: f32,
    /// Hue shift (fraction of a turn; 0: none).
    pub hue: f32,
    /// Saturation factor (1: none).
    pub saturation: f32,
}

impl CameraNoise {
    /// Draws one sample of the knobs.
    pub fn sample(&self, rng: &mut impl Rng) -> NoiseSample {
        let u = |r: &mut dyn rand::RngCore, [lo, hi]: [f32; 2]| {
            if hi > lo {
                Uniform::new(lo, hi).map_or(lo, |d| d.sample(r))
            } else {
                lo
            }
        };
        let contrast = u(rng, self.contrast);
        let brightness = u(rng, self.brightness);
        let hue = if rng.random::<f32>() < self.hue_p {
            u(rng, [-self.hue, self.hue])
        } else {
            0.0
        };
        let saturation = if rng.random::<f32>() < self.saturation_p {
            u(rng, self.saturation)
        } else {
            1.0
        };
        NoiseSample {
            contrast,
            brightness,
            hue,
            saturation,
        }
    }
}

/// Applies one noise draw to `img` in place: hue/saturation, contrast about the mean, brightness,
/// optional box blur, then per-pixel Gaussian noise of σ `noise_sigma`.
pub fn augment(
    img: &mut RgbImage,
    s: &NoiseSample,
    noise_sigma: f32,
    blur: u32,
    rng: &mut impl Rng,
) {
    if s.hue != 0.0 || s.saturation != 1.0 {
        for p in img.pixels_mut() {
            let (h, sat, v) = rgb_to_hsv(p.0);
            let h = (h + s.hue).rem_euclid(1.0);
            let sat = (sat * s.saturation).clamp(0.0, 1.0);
            p.0 = hsv_to_rgb(h, sat, v);
        }
    }
    let n = (img.width() * img.height() * 3).max(1) as f64;
    let mean = (img.as_raw().iter().map(|&b| f64::from(b)).sum::<f64>() / n) as f32;
    for b in img.iter_mut() {
        let v = (f32::from(*b) - mean) * s.contrast + mean + s.brightness;
        *b = v.round().clamp(0.0, 255.0) as u8;
    }
    if blur > 1 {
        box_blur(img, blur);
    }
    if noise_sigma > 0.0 {
        if let Ok(normal) = Normal::new(0.0f32, noise_sigma) {
            for b in img.iter_mut() {
                let v = f32::from(*b) + normal.sample(rng);
                *b = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// A k × k box blur (k odd), edges clamped; separable, two passes.
pub fn box_blur(img: &mut RgbImage, k: u32) {
    let r = (k / 2) as i64;
    if r == 0 {
        return;
    }
    let (w, h) = (img.width() as i64, img.height() as i64);
    let src: Vec<f32> = img.as_raw().iter().map(|&b| f32::from(b)).collect();
    let mut tmp = vec![0f32; src.len()];
    let idx = |x: i64, y: i64, c: i64| ((y * w + x) * 3 + c) as usize;
    let norm = 1.0 / (2 * r + 1) as f32;
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut acc = 0.0;
                for dx in -r..=r {
                    acc += src[idx((x + dx).clamp(0, w - 1), y, c)];
                }
                tmp[idx(x, y, c)] = acc * norm;
            }
        }
    }
    let out = img.as_mut();
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut acc = 0.0;
                for dy in -r..=r {
                    acc += tmp[idx(x, (y + dy).clamp(0, h - 1), c)];
                }
                out[idx(x, y, c)] = (acc * norm).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

fn rgb_to_hsv(p: [u8; 3]) -> (f32, f32, f32) {
    let [r, g, b] = p.map(|c| f32::from(c) / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d == 0.0 {
        0.0
    } else if max == r {
        ((g - b) / d).rem_euclid(6.0) / 6.0
    } else if max == g {
        ((b - r) / d + 2.0) / 6.0
    } else {
        ((r - g) / d + 4.0) / 6.0
    };
    let s = if max == 0.0 { 0.0 } else { d / max };
    (h, s, max)
}

fn hsv_to_rgb(h: f32, s: f32, v: f32) -> [u8; 3] {
    let c = v * s;
    let hp = h * 6.0;
    let x = c * (1.0 - (hp.rem_euclid(2.0) - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r, g, b].map(|t| ((t + m) * 255.0).round().clamp(0.0, 255.0) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn hsv_round_trip_is_exact_to_one_level() {
        for p in [
            [0u8, 0, 0],
            [255, 255, 255],
            [200, 30, 90],
            [10, 250, 40],
            [77, 77, 200],
        ] {
            let (h, s, v) = rgb_to_hsv(p);
            let q = hsv_to_rgb(h, s, v);
            for c in 0..3 {
                assert!(
                    (i32::from(p[c]) - i32::from(q[c])).abs() <= 1,
                    "{p:?} -> {q:?}"
                );
            }
        }
    }

    #[test]
    fn identity_draw_changes_nothing_and_noise_has_its_sigma() {
        let mut img = RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([(x * 3) as u8, (y * 5) as u8, 128])
        });
        let orig = img.clone();
        let none = NoiseSample {
            contrast: 1.0,
            brightness: 0.0,
            hue: 0.0,
            saturation: 1.0,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        augment(&mut img, &none, 0.0, 0, &mut rng);
        assert_eq!(img, orig);
        let mut grey = RgbImage::from_pixel(200, 200, image::Rgb([128, 128, 128]));
        augment(&mut grey, &none, 10.0, 0, &mut rng);
        let n = grey.as_raw().len() as f64;
        let var = grey
            .as_raw()
            .iter()
            .map(|&b| (f64::from(b) - 128.0).powi(2))
            .sum::<f64>()
            / n;
        assert!((var.sqrt() - 10.0).abs() < 0.3, "σ = {}", var.sqrt());
    }

    #[test]
    fn box_blur_preserves_a_constant_and_averages_a_step() {
        let mut img =
            RgbImage::from_fn(21, 5, |x, _| image::Rgb([if x < 10 { 0 } else { 210 }; 3]));
        box_blur(&mut img, 7);
        assert_eq!(img.get_pixel(0, 2).0, [0; 3]);
        assert_eq!(img.get_pixel(20, 2).0, [210; 3]);
        // Centre of a 7-tap window on pixel 10 covers 3 dark and 4 bright pixels.
        assert_eq!(img.get_pixel(10, 2).0, [120; 3]);
    }
}
