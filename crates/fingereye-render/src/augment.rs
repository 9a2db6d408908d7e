//! Camera-noise augmentation of rendered RGB images, as the authors' data pipeline does it
//! (reference-impl.md §6.3): contrast, brightness, Gaussian noise, box blur, hue and saturation.

use image::RgbImage;
use rand::Rng;
use rand_distr::{Distribution, Uniform};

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
        // The shift wrapped into [0, 1) once, so the per-pixel wrap is one comparison.
        let shift = s.hue.rem_euclid(1.0);
        for p in img.pixels_mut() {
            let (h, sat, v) = rgb_to_hsv(p.0);
            let mut h = h + shift;
            if h >= 1.0 {
                h -= 1.0;
            }
            let sat = (sat * s.saturation).clamp(0.0, 1.0);
            p.0 = hsv_to_rgb(h, sat, v);
        }
    }
    let n = (img.width() * img.height() * 3).max(1) as u64;
    let sum: u64 = img.as_raw().iter().map(|&b| u64::from(b)).sum();
    let mean = (sum as f64 / n as f64) as f32;
    // Contrast and brightness map each of the 256 levels the same way: one table.
    let mut levels = [0u8; 256];
    for (i, l) in levels.iter_mut().enumerate() {
        *l = to_level((i as f32 - mean) * s.contrast + mean + s.brightness);
    }
    for b in img.iter_mut() {
        *b = levels[usize::from(*b)];
    }
    if blur > 1 {
        box_blur(img, blur);
    }
    if noise_sigma > 0.0 && noise_sigma.is_finite() {
        add_gaussian_noise(img, noise_sigma, rng);
    }
}

/// Bits of uniform randomness per Gaussian draw: the draw is the standard-normal quantile of one of
/// 2^12 equiprobable bins (steps of ≤ 0.03 σ within 2 σ, tails cut at 3.5 σ; the table fits the L1
/// cache).
const NORMAL_BITS: u32 = 12;

/// Standard-normal quantiles at the centres of 2^12 equiprobable bins.
fn normal_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let n = 1usize << NORMAL_BITS;
        (0..n)
            .map(|i| normal_quantile((i as f64 + 0.5) / n as f64) as f32)
            .collect()
    })
}

/// Φ⁻¹(p) by Acklam's rational approximation (relative error below 1.2e-9), 0 < p < 1.
fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    const LOW: f64 = 0.024_25;
    if p < LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Adds N(0, σ²) to every byte (rounded, clamped): five table draws per 64 random bits.
fn add_gaussian_noise(img: &mut RgbImage, sigma: f32, rng: &mut impl Rng) {
    let table = normal_table();
    let mask = (1u64 << NORMAL_BITS) - 1;
    for chunk in img.chunks_mut((64 / NORMAL_BITS) as usize) {
        let mut bits = rng.next_u64();
        for b in chunk {
            let z = table[(bits & mask) as usize];
            bits >>= NORMAL_BITS;
            *b = to_level(f32::from(*b) + sigma * z);
        }
    }
}

/// A k × k box blur (k odd), edges clamped; separable, two running-sum passes in integers (the mean
/// of the k² pixels, rounded half up).
pub fn box_blur(img: &mut RgbImage, k: u32) {
    let r = (k / 2) as usize;
    if r == 0 {
        return;
    }
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return;
    }
    let taps = (2 * r + 1) as u32;
    // Horizontal sums of each row, clamped at the edges.
    let mut tmp = vec![0u32; w * h * 3];
    {
        let src = img.as_raw();
        for y in 0..h {
            let row = &src[y * w * 3..(y + 1) * w * 3];
            let out = &mut tmp[y * w * 3..(y + 1) * w * 3];
            for c in 0..3 {
                let at = |x: isize| u32::from(row[(x.clamp(0, w as isize - 1) as usize) * 3 + c]);
                let mut acc: u32 = (-(r as isize)..=r as isize).map(at).sum();
                for x in 0..w {
                    out[x * 3 + c] = acc;
                    acc += at(x as isize + r as isize + 1);
                    acc -= at(x as isize - r as isize);
                }
            }
        }
    }
    let norm = taps * taps;
    let out = img.as_mut();
    for x in 0..w * 3 {
        let at = |y: isize| tmp[(y.clamp(0, h as isize - 1) as usize) * w * 3 + x];
        let mut acc: u32 = (-(r as isize)..=r as isize).map(at).sum();
        for y in 0..h {
            out[y * w * 3 + x] = ((acc + norm / 2) / norm).min(255) as u8;
            acc += at(y as isize + r as isize + 1);
            acc -= at(y as isize - r as isize);
        }
    }
}

/// A level rounded half up and clamped to 0..=255 (cheaper than `round` + `clamp`; the same for
/// every value that is not negative, and negative values clamp to 0 either way).
#[inline]
fn to_level(v: f32) -> u8 {
    ((v + 0.5) as i32).clamp(0, 255) as u8
}

fn rgb_to_hsv(p: [u8; 3]) -> (f32, f32, f32) {
    let [r, g, b] = p.map(|c| f32::from(c) * (1.0 / 255.0));
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d == 0.0 {
        0.0
    } else {
        let inv = 1.0 / d;
        let sector = if max == r {
            let x = (g - b) * inv;
            if x < 0.0 {
                x + 6.0
            } else {
                x
            }
        } else if max == g {
            (b - r) * inv + 2.0
        } else {
            (r - g) * inv + 4.0
        };
        sector * (1.0 / 6.0)
    };
    let s = if max == 0.0 { 0.0 } else { d / max };
    (h, s, max)
}

fn hsv_to_rgb(h: f32, s: f32, v: f32) -> [u8; 3] {
    let c = v * s;
    let hp = h * 6.0;
    let sector = (hp as u32).min(5);
    // hp mod 2, for hp in [0, 6].
    let frac2 = hp - (2 * (sector / 2)) as f32;
    let x = c * (1.0 - (frac2 - 1.0).abs());
    let (r, g, b) = match sector {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r, g, b].map(|t| to_level((t + m) * 255.0))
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
    fn the_normal_table_has_the_standard_normal_quantiles() {
        // Φ⁻¹ at known probabilities.
        for (p, z) in [
            (0.5, 0.0),
            (0.975, 1.959_964),
            (0.841_344_746, 1.0),
            (0.001, -3.090_232),
        ] {
            assert!(
                (normal_quantile(p) - z).abs() < 1e-5,
                "Φ⁻¹({p}) = {}",
                normal_quantile(p)
            );
        }
        let t = normal_table();
        let n = t.len() as f64;
        let mean = t.iter().map(|&z| f64::from(z)).sum::<f64>() / n;
        let var = t.iter().map(|&z| f64::from(z).powi(2)).sum::<f64>() / n;
        assert!(
            mean.abs() < 1e-6 && (var - 1.0).abs() < 5e-3,
            "mean {mean}, var {var}"
        );
    }

    #[test]
    fn box_blur_is_the_clamped_mean_of_the_window() {
        // Against the direct k × k mean with clamped edges, on a non-trivial image.
        let img = RgbImage::from_fn(13, 9, |x, y| {
            image::Rgb([
                ((x * 37 + y * 11) % 256) as u8,
                ((x * x + 3 * y) % 256) as u8,
                (y * 29) as u8,
            ])
        });
        let mut blurred = img.clone();
        box_blur(&mut blurred, 5);
        for y in 0..9i64 {
            for x in 0..13i64 {
                for c in 0..3 {
                    let mut acc = 0u32;
                    for dy in -2..=2 {
                        for dx in -2..=2 {
                            let p = img.get_pixel(
                                (x + dx).clamp(0, 12) as u32,
                                (y + dy).clamp(0, 8) as u32,
                            );
                            acc += u32::from(p.0[c]);
                        }
                    }
                    let want = (f64::from(acc) / 25.0).round() as u8;
                    assert_eq!(
                        blurred.get_pixel(x as u32, y as u32).0[c],
                        want,
                        "({x}, {y}, {c})"
                    );
                }
            }
        }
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
