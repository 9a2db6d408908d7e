//! Sub-pixel edge measurement and line fitting in undistorted normalised coordinates.
//!
//! A tag edge is a straight line on the plate, so it is straight in undistorted normalised image
//! coordinates (not in pixels, where a wide-angle lens bends it). Edge points are therefore measured in
//! the distorted image, along the pixel-space normal of the predicted edge, and fitted as lines in
//! normalised coordinates; corners are intersections of adjacent lines, mapped back to pixels.

use image::GrayImage;
use nalgebra::{Matrix2, Vector2};

use crate::lens::Lens;

/// Bilinear sample of `img` at `p` (OpenCV convention: pixel centres at integers); `None` outside.
#[inline]
pub fn bilinear(img: &GrayImage, p: Vector2<f64>) -> Option<f64> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if !(p.x >= 0.0 && p.y >= 0.0) {
        return None;
    }
    let (x0, y0) = (p.x as usize, p.y as usize);
    if x0 + 1 >= w || y0 + 1 >= h {
        return None;
    }
    let (fx, fy) = (p.x - x0 as f64, p.y - y0 as f64);
    let raw = img.as_raw();
    let i = y0 * w + x0;
    let (a, b, c, d) = (
        raw[i] as f64,
        raw[i + 1] as f64,
        raw[i + w] as f64,
        raw[i + w + 1] as f64,
    );
    Some((a + (b - a) * fx) * (1.0 - fy) + (c + (d - c) * fx) * fy)
}

/// The identity lens: normalised coordinates are pixels (used when no calibration is known).
#[derive(Clone, Copy, Debug)]
pub struct PixelLens {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Lens for PixelLens {
    fn width(&self) -> u32 {
        self.width
    }
    fn height(&self) -> u32 {
        self.height
    }
    fn normalized_to_pixel(&self, xn: Vector2<f64>) -> Vector2<f64> {
        xn
    }
    fn pixel_to_normalized(&self, uv: Vector2<f64>) -> Option<Vector2<f64>> {
        Some(uv)
    }
}

/// Local linearisation of a lens at one point: pixel = p + J·(xn − xn0).
#[derive(Clone, Copy, Debug)]
pub struct LocalLens {
    /// Normalised point of the linearisation.
    pub xn: Vector2<f64>,
    /// Its pixel.
    pub px: Vector2<f64>,
    /// d pixel / d normalised.
    pub jacobian: Matrix2<f64>,
}

impl LocalLens {
    /// Linearises `lens` at `xn` by central differences (`step` in normalised units, ~ 1 px).
    pub fn at(lens: &dyn Lens, xn: Vector2<f64>, step: f64) -> Self {
        let px = lens.normalized_to_pixel(xn);
        let dx = lens.normalized_to_pixel(xn + Vector2::new(step, 0.0))
            - lens.normalized_to_pixel(xn - Vector2::new(step, 0.0));
        let dy = lens.normalized_to_pixel(xn + Vector2::new(0.0, step))
            - lens.normalized_to_pixel(xn - Vector2::new(0.0, step));
        Self {
            xn,
            px,
            jacobian: Matrix2::from_columns(&[dx / (2.0 * step), dy / (2.0 * step)]),
        }
    }

    /// Normalised point of pixel `p` near the linearisation point.
    pub fn to_normalized(&self, p: Vector2<f64>) -> Option<Vector2<f64>> {
        self.jacobian
            .try_inverse()
            .map(|ji| self.xn + ji * (p - self.px))
    }
}

/// Settings of one edge-profile measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProfileParams {
    /// Half-length of the search along the normal, px.
    pub search_px: f64,
    /// Gaussian smoothing of the pixel differences across the edge, σ in px along the normal; below
    /// 0.5 a [1, 2, 1]/4 kernel is used. Wider smoothing trades a wider peak for less noise.
    pub smooth_sigma_px: f64,
    /// Smallest accepted dark-to-bright rise across the profile, DN.
    pub min_contrast_dn: f64,
}

/// One edge crossing found by [`measure_profile`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeHit {
    /// A point on the edge, pixels (on the pixel row or column the profile ran along).
    pub point: Vector2<f64>,
    /// Signed distance of `point` from the query point along the outward normal, px.
    pub offset_px: f64,
    /// Unit pixel axis the profile ran along (±x or ±y, within 45° of the outward normal).
    pub axis: Vector2<f64>,
    /// Cosine between `axis` and the outward normal (≥ 0.707).
    pub cos: f64,
    /// Rise per pixel along the normal at the edge, DN/px.
    pub strength: f64,
    /// Squared width (Gaussian σ²) of the gradient peak measured across the edge, px² along the normal:
    /// kept squared because the tracker needs only a median of widths, and the square root per sample
    /// was a noticeable share of a steady frame.
    pub width_sq_px2: f64,
}

impl EdgeHit {
    /// Width (Gaussian σ) of the gradient peak measured across the edge, px along the normal.
    pub fn width_px(&self) -> f64 {
        self.width_sq_px2.sqrt()
    }
}

/// Largest number of profile samples (bounds the stack buffer).
const MAX_PROFILE: usize = 48;
/// Profile samples of the short search (1.5 px at up to 45° needs 14).
const SHORT_PROFILE: usize = 20;
/// Largest smoothing kernel radius, px.
const MAX_KERNEL: usize = 10;

/// Measures the dark-inside / bright-outside edge near the pixel point `px` with outward unit normal
/// `normal` (pixel space).
///
/// Implementation note: the profile runs along the pixel row or column closest to the normal and reads
/// whole pixels, with no interpolation. An interpolated profile (bilinear or cubic) pulls sub-pixel
/// gradient peaks toward pixel boundaries by up to 0.15 px; a log-parabola through three pixel
/// differences of a blurred step is unbiased to < 0.01 px for blur σ ≥ 0.5 px.
#[inline]
pub fn measure_profile(
    img: &GrayImage,
    px: Vector2<f64>,
    normal: Vector2<f64>,
    p: &ProfileParams,
) -> Option<EdgeHit> {
    // Stack buffers sized for the case: the short [1, 2, 1] profile of steady tracking needs few
    // samples, and zeroing the long buffer every call is a measurable share of the tracker's time.
    if p.smooth_sigma_px >= 0.5 || p.search_px > 4.0 {
        profile_impl::<MAX_PROFILE>(img, px, normal, p)
    } else {
        profile_impl::<SHORT_PROFILE>(img, px, normal, p)
    }
}

/// [`measure_profile`] with buffers of `N` samples; inlined into the caller's sample loop, where the
/// hit stays in registers (a call per sample cost 3 % of a steady frame).
#[inline(always)]
fn profile_impl<const N: usize>(
    img: &GrayImage,
    px: Vector2<f64>,
    normal: Vector2<f64>,
    p: &ProfileParams,
) -> Option<EdgeHit> {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let horizontal = normal.x.abs() >= normal.y.abs();
    let (axis, cos) = if horizontal {
        (Vector2::new(normal.x.signum(), 0.0), normal.x.abs())
    } else {
        (Vector2::new(0.0, normal.y.signum()), normal.y.abs())
    };
    if !(cos > 0.5) {
        return None;
    }
    // Where the edge (through px, perpendicular to normal) crosses the nearest pixel row/column.
    let tangent = Vector2::new(-normal.y, normal.x);
    let (line, along) = if horizontal {
        (round_fast(px.y), tangent.y)
    } else {
        (round_fast(px.x), tangent.x)
    };
    // |along| = cos > 0.5: one division serves the crossing and both lengths along the axis.
    let inv_along = 1.0 / along;
    let inv_cos = inv_along.abs();
    let s = (line - if horizontal { px.y } else { px.x }) * inv_along;
    let cross = px + tangent * s;
    let c0 = if horizontal { cross.x } else { cross.y };
    let step = if horizontal { axis.x } else { axis.y } as i64;
    // Smoothing kernel over the differences, in pixels along the axis ([1, 2, 1]/4 by default).
    let smooth = p.smooth_sigma_px >= 0.5;
    let sa = if smooth {
        p.smooth_sigma_px * inv_cos
    } else {
        0.0
    };
    let radius = if smooth {
        ((3.0 * sa).ceil() as usize).min(MAX_KERNEL)
    } else {
        1
    };
    let half = (ceil_fast(p.search_px * inv_cos) + 1 + radius as i64).min(N as i64 / 2 - 1);
    let n = (2 * half + 2) as usize;
    let first = round_fast(c0) as i64 - step * half;
    let (c_first, c_last) = (first, first + step * (n as i64 - 1));
    let (lim, c_lo, c_hi) = if horizontal {
        (w, c_first.min(c_last), c_first.max(c_last))
    } else {
        (h, c_first.min(c_last), c_first.max(c_last))
    };
    let other_lim = if horizontal { h } else { w };
    if c_lo < 0 || c_hi >= lim || line < 0.0 || line as i64 >= other_lim {
        return None;
    }
    let raw = img.as_raw();
    let li = line as i64;
    // Index of the first sample and the stride between samples in the raw buffer.
    let (start, stride) = if horizontal {
        (li * w + first, step)
    } else {
        (first * w + li, step * w)
    };
    // Pixels as integers: min/max and the short kernel's sums stay in integer arithmetic.
    let mut pix = [0i32; N];
    let (mut lo, mut hi) = (i32::MAX, i32::MIN);
    for (i, v) in pix.iter_mut().enumerate().take(n) {
        let x = i32::from(raw[(start + stride * i as i64) as usize]);
        lo = lo.min(x);
        hi = hi.max(x);
        *v = x;
    }
    if f64::from(hi - lo) < p.min_contrast_dn {
        return None;
    }
    let (best, g0, (frac, width_sq)) = if smooth {
        let mut kernel = [0.0f64; 2 * MAX_KERNEL + 1];
        let taps = &mut kernel[..2 * radius + 1];
        for (j, k) in taps.iter_mut().enumerate() {
            let x = j as f64 - radius as f64;
            *k = (-0.5 * x * x / (sa * sa)).exp();
        }
        let sum: f64 = taps.iter().sum();
        taps.iter_mut().for_each(|k| *k /= sum);
        smoothed_peak(&pix[..n], taps)?
    } else {
        short_kernel_peak(&pix[..n])?
    };
    let t = (first as f64) + step as f64 * (best as f64 + 0.5 + frac);
    let point = if horizontal {
        Vector2::new(t, line)
    } else {
        Vector2::new(line, t)
    };
    Some(EdgeHit {
        point,
        offset_px: (point - px).dot(&normal),
        axis,
        cos,
        strength: g0 * cos,
        width_sq_px2: width_sq * cos * cos,
    })
}

/// The strongest rise of `pix` under the [1, 2, 1]/4 kernel over its differences: its index (the
/// difference between pixels `best` and `best + 1`), its height, and the sub-pixel peak. `None` when
/// the peak lies on the boundary of the profile (the edge is not inside it).
///
/// The kernel's sums are integers, (p[i+2] + p[i+1] − p[i] − p[i−1]), so the log-parabola takes its
/// logarithms from a table instead of computing them: this is the steady tracker's innermost step.
#[inline(always)]
fn short_kernel_peak(pix: &[i32]) -> Option<(usize, f64, (f64, f64))> {
    let n = pix.len();
    #[inline(always)]
    fn rise(pix: &[i32], i: usize) -> i32 {
        (pix[i + 2] + pix[i + 1]) - (pix[i] + pix[i - 1])
    }
    let (mut best, mut best_i) = (0usize, 0i32);
    for i in 1..n.saturating_sub(2) {
        let acc = rise(pix, i);
        if acc > best_i {
            best_i = acc;
            best = i;
        }
    }
    if best < 2 || best + 3 >= n {
        return None;
    }
    let (im, ip) = (rise(pix, best - 1), rise(pix, best + 1));
    let peak = if im > 0 && ip > 0 {
        // 0 < im, ip ≤ best_i ≤ 2 · 255: each is a sum of two pixels less a sum of two.
        let ln = ln_of_small_integers();
        let l0 = ln[best_i as usize];
        log_parabola_peak(ln[im as usize] - l0, ln[ip as usize] - l0)
    } else {
        (
            parabola_peak(f64::from(im), f64::from(best_i), f64::from(ip)),
            f64::NAN,
        )
    };
    Some((best, 0.25 * f64::from(best_i), peak))
}

/// [`short_kernel_peak`] for a wider smoothing `kernel` (odd length, normalised): the differences are
/// smoothed in floating point and the log-parabola's logarithms computed.
fn smoothed_peak(pix: &[i32], kernel: &[f64]) -> Option<(usize, f64, (f64, f64))> {
    let n = pix.len();
    let radius = kernel.len() / 2;
    // g[i] = Σ_j k_j (p[i+j+1] − p[i+j]), located half-way between pixels i and i + 1: smoothing lowers
    // the noise of the peak at the cost of a wider, still symmetric, peak.
    let g = |i: usize| -> f64 {
        kernel
            .iter()
            .enumerate()
            .map(|(j, k)| {
                let q = i + j - radius;
                k * f64::from(pix[q + 1] - pix[q])
            })
            .sum()
    };
    let (mut best, mut best_g) = (0usize, 0.0);
    for i in radius..(n - 1).saturating_sub(radius) {
        let acc = g(i);
        if acc > best_g {
            best_g = acc;
            best = i;
        }
    }
    if best < radius + 1 || best + radius + 2 >= n {
        return None;
    }
    let (gm, gp) = (g(best - 1), g(best + 1));
    let peak = if gm > 0.0 && gp > 0.0 {
        log_parabola_peak(ln_fast(gm / best_g), ln_fast(gp / best_g))
    } else {
        (parabola_peak(gm, best_g, gp), f64::NAN)
    };
    Some((best, best_g, peak))
}

/// Sub-pixel offset (clamped to ±0.5) and Gaussian σ² of a peak from the logarithms of its neighbours
/// relative to it, `dm` = ln(g₋/g₀) and `dp` = ln(g₊/g₀): the log-parabola, exact for a Gaussian. No
/// curvature: offset 0 and σ² NaN.
#[inline(always)]
fn log_parabola_peak(dm: f64, dp: f64) -> (f64, f64) {
    let curv = dm + dp;
    if curv < 0.0 {
        // σ² = −1/curv; one division gives both.
        let var = -1.0 / curv;
        ((0.5 * (dp - dm) * var).clamp(-0.5, 0.5), var)
    } else {
        (0.0, f64::NAN)
    }
}

/// Sub-pixel offset of a peak g₀ between g₋ and g₊ from the plain parabola (the fallback where a
/// neighbour is not positive); 0 without curvature.
#[inline(always)]
fn parabola_peak(gm: f64, g0: f64, gp: f64) -> f64 {
    let curv = gm - 2.0 * g0 + gp;
    if curv < 0.0 {
        (0.5 * (gm - gp) / curv).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// ln(k) for k = 0 ..= 510, the range of the short kernel's integer sums (entry 0 is −∞, never read).
#[inline]
fn ln_of_small_integers() -> &'static [f64; 511] {
    static TABLE: std::sync::LazyLock<[f64; 511]> =
        std::sync::LazyLock::new(|| std::array::from_fn(|k| (k as f64).ln()));
    &TABLE
}

/// Nearest integer, without the library call that `f64::round` is on the baseline x86-64 target (half
/// ties may go either way: only used to pick pixel rows).
#[inline]
fn round_fast(x: f64) -> f64 {
    if x >= 0.0 {
        ((x + 0.5) as i64) as f64
    } else {
        -(((0.5 - x) as i64) as f64)
    }
}

/// Natural logarithm of a positive, finite `x` to ~1e-9 relative: exponent from the bits, then
/// ln((1 + t)/(1 − t)) = 2·atanh(t) on the mantissa in [√½, √2). About a third of `f64::ln`'s cost,
/// which matters at two calls per edge sample.
#[inline(always)]
fn ln_fast(x: f64) -> f64 {
    if !(x > 0.0 && x.is_finite()) {
        return x.ln();
    }
    let bits = x.to_bits();
    let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    if e == -1023 {
        return x.ln(); // subnormal
    }
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    if m > std::f64::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    // 2·(t + t³/3 + … + t¹³/13): |t| ≤ 0.1716, so the next term is below 1e-12.
    let series = t
        * (2.0
            + t2 * (2.0 / 3.0
                + t2 * (2.0 / 5.0
                    + t2 * (2.0 / 7.0
                        + t2 * (2.0 / 9.0 + t2 * (2.0 / 11.0 + t2 * (2.0 / 13.0)))))));
    e as f64 * std::f64::consts::LN_2 + series
}

/// Smallest integer ≥ `x` for finite, moderate positive `x`.
#[inline]
fn ceil_fast(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) < x {
        t + 1
    } else {
        t
    }
}

/// A line in normalised coordinates: points x with n·x = c, |n| = 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line2 {
    /// Unit normal.
    pub normal: Vector2<f64>,
    /// Offset.
    pub c: f64,
}

impl Line2 {
    /// Signed distance of `x` from the line.
    #[inline]
    pub fn distance(&self, x: Vector2<f64>) -> f64 {
        self.normal.dot(&x) - self.c
    }

    /// Intersection with another line; `None` when (nearly) parallel.
    pub fn intersect(&self, other: &Line2) -> Option<Vector2<f64>> {
        let m = Matrix2::new(self.normal.x, self.normal.y, other.normal.x, other.normal.y);
        let det = m.determinant();
        if det.abs() < 1e-9 {
            return None;
        }
        m.try_inverse().map(|mi| mi * Vector2::new(self.c, other.c))
    }
}

/// Total-least-squares line through the points whose `keep` flag is set, weighted by `w`.
pub fn fit_line(points: &[Vector2<f64>], weights: &[f64], keep: &[bool]) -> Option<Line2> {
    let mut sw = 0.0;
    let mut mean = Vector2::zeros();
    for ((p, &w), &k) in points.iter().zip(weights).zip(keep) {
        if k {
            sw += w;
            mean += p * w;
        }
    }
    if sw <= 0.0 {
        return None;
    }
    mean /= sw;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for ((p, &w), &k) in points.iter().zip(weights).zip(keep) {
        if k {
            let d = p - mean;
            sxx += w * d.x * d.x;
            sxy += w * d.x * d.y;
            syy += w * d.y * d.y;
        }
    }
    // Normal = eigenvector of the scatter matrix with the smaller eigenvalue. The smaller eigenvalue
    // comes from det / λmax (0.5·tr − disc cancels when the points are nearly collinear), and of the
    // two equivalent eigenvector forms (sxy, λ − sxx) and (λ − syy, sxy) the longer is taken: for a
    // nearly axis-aligned line one of them is rounding error only (an upright tag's side whose
    // samples share one x gave a normal tilted by 0.13 rad and lost the tag).
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
    let lmax = 0.5 * tr + disc;
    let lmin = if lmax > 0.0 {
        (det / lmax).max(0.0)
    } else {
        0.0
    };
    let a = Vector2::new(sxy, lmin - sxx);
    let b = Vector2::new(lmin - syy, sxy);
    let n = if a.norm_squared() >= b.norm_squared() {
        a
    } else {
        b
    };
    let norm = n.norm();
    if !(norm > 0.0) {
        return None;
    }
    let normal = n / norm;
    Some(Line2 {
        normal,
        c: normal.dot(&mean),
    })
}

/// Robust line fit: fits, drops points farther than `max(gate, k·MAD)` and refits, a few rounds.
/// Returns the line, the RMS distance of the kept points and how many were kept.
pub fn fit_line_robust(
    points: &[Vector2<f64>],
    weights: &[f64],
    keep: &mut [bool],
    gate: f64,
    scale: f64,
) -> Option<(Line2, f64, usize)> {
    // Hypotheses from pairs of points half a side apart: the one with the most points within the gate
    // seeds the fit, so a stretch of outliers (an occluder's edge along part of a side) cannot tilt it.
    let mut ids = [0usize; 64];
    let mut n = 0;
    for (i, &k) in keep.iter().enumerate() {
        if k && n < ids.len() {
            ids[n] = i;
            n += 1;
        }
    }
    if n >= 6 {
        let mut best: Option<(usize, f64, Line2)> = None;
        // Six hypotheses are plenty: any one drawn from the inlier majority wins.
        let hyp_step = ((n - n / 2) / 6).max(1);
        for a in (0..n - n / 2).step_by(hyp_step) {
            let (p, q) = (points[ids[a]], points[ids[a + n / 2]]);
            let d = q - p;
            let len = d.norm();
            if !(len > 0.0) {
                continue;
            }
            let normal = Vector2::new(-d.y, d.x) / len;
            let hyp = Line2 {
                normal,
                c: normal.dot(&p),
            };
            let (mut count, mut sum) = (0usize, 0.0);
            for &i in &ids[..n] {
                let r = hyp.distance(points[i]).abs();
                if r <= gate {
                    count += 1;
                    sum += r;
                }
            }
            if best
                .as_ref()
                .is_none_or(|(c, s, _)| count > *c || (count == *c && sum < *s))
            {
                best = Some((count, sum, hyp));
            }
        }
        if let Some((_, _, hyp)) = best {
            // The band widens with the noise: the residuals' median about the hypothesis.
            let mut r = [0.0f64; 64];
            for (j, &i) in ids[..n].iter().enumerate() {
                r[j] = hyp.distance(points[i]).abs();
            }
            let med = *r[..n].select_nth_unstable_by(n / 2, f64::total_cmp).1;
            let band = (2.0 * gate).max(5.0 * 1.4826 * med);
            for &i in &ids[..n] {
                if hyp.distance(points[i]).abs() > band {
                    keep[i] = false;
                }
            }
        }
    }
    fit_line_refine(points, weights, keep, gate, scale)
}

/// The refinement half of [`fit_line_robust`] for points whose `keep` flags already exclude gross
/// outliers: fit, drop points beyond `max(gate, 3·MAD)`, refit, a few rounds.
pub fn fit_line_refine(
    points: &[Vector2<f64>],
    weights: &[f64],
    keep: &mut [bool],
    gate: f64,
    scale: f64,
) -> Option<(Line2, f64, usize)> {
    let line = fit_line(points, weights, keep)?;
    fit_line_refine_from(line, points, weights, keep, gate, scale)
}

/// [`fit_line_refine`] for a caller that already holds `line`, the [`fit_line`] of the points whose
/// `keep` flags are set (the tracker's warm start has it): the same result without fitting it again.
pub fn fit_line_refine_from(
    mut line: Line2,
    points: &[Vector2<f64>],
    weights: &[f64],
    keep: &mut [bool],
    gate: f64,
    scale: f64,
) -> Option<(Line2, f64, usize)> {
    let mut resid = [0.0f64; 64];
    for _round in 0..3 {
        let (mut m, mut worst) = (0, 0.0f64);
        for (p, &k) in points.iter().zip(keep.iter()) {
            if k {
                let r = line.distance(*p).abs();
                worst = worst.max(r);
                if m < resid.len() {
                    resid[m] = r;
                    m += 1;
                }
            }
        }
        if m < 2 {
            return None;
        }
        // The limit is never below `gate`: when no point is beyond it, none can be dropped, and the
        // median (the costly part of a round in steady tracking) is not needed.
        if worst <= gate {
            break;
        }
        let (_, median, _) = resid[..m].select_nth_unstable_by(m / 2, f64::total_cmp);
        let mad = *median * 1.4826;
        let limit = gate.max(3.0 * mad);
        let mut changed = false;
        for (p, k) in points.iter().zip(keep.iter_mut()) {
            if *k && line.distance(*p).abs() > limit {
                *k = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        line = fit_line(points, weights, keep)?;
    }
    let (mut ss, mut m) = (0.0, 0usize);
    for (p, &k) in points.iter().zip(keep.iter()) {
        if k {
            ss += line.distance(*p).powi(2);
            m += 1;
        }
    }
    if m < 2 {
        return None;
    }
    Some((line, (ss / m as f64).sqrt() * scale, m))
}

/// Settings for refining a quadrilateral's four edges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadRefineParams {
    /// Edge samples per side.
    pub samples_per_edge: usize,
    /// Fraction of each side left unsampled at both ends (corners are blurred).
    pub end_margin: f64,
    /// Profile settings.
    pub profile: ProfileParams,
    /// Fewest kept samples per side, as a fraction of `samples_per_edge`.
    pub min_fraction: f64,
    /// Distance from the line beyond which a sample is an outlier, px.
    pub outlier_px: f64,
}

impl Default for QuadRefineParams {
    fn default() -> Self {
        Self {
            samples_per_edge: 10,
            end_margin: 0.15,
            profile: ProfileParams {
                search_px: 2.5,
                smooth_sigma_px: 0.0,
                min_contrast_dn: 8.0,
            },
            min_fraction: 0.5,
            outlier_px: 0.5,
        }
    }
}

/// A refined quadrilateral.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefinedQuad {
    /// Corners in pixels, same order as the input.
    pub corners: [Vector2<f64>; 4],
    /// Corners in normalised coordinates.
    pub corners_n: [Vector2<f64>; 4],
    /// RMS distance of the kept edge samples from their lines, px.
    pub edge_rms_px: f64,
    /// Smallest fraction of kept samples over the four sides.
    pub min_fraction: f64,
}

/// Refines a quadrilateral whose corners `quad_n` (normalised coordinates) run clockwise on screen with
/// the dark tag inside; each side is re-measured from the image and the corners re-intersected.
pub fn refine_quad(
    img: &GrayImage,
    lens: &dyn Lens,
    quad_n: &[Vector2<f64>; 4],
    prm: &QuadRefineParams,
) -> Option<RefinedQuad> {
    let ns = prm.samples_per_edge.clamp(2, 64);
    let mut lines = [Line2 {
        normal: Vector2::zeros(),
        c: 0.0,
    }; 4];
    let mut worst_fraction: f64 = 1.0;
    let mut ss = 0.0;
    let mut count = 0usize;
    for side in 0..4 {
        let a = quad_n[side];
        let b = quad_n[(side + 1) % 4];
        let mut pts = [Vector2::zeros(); 64];
        let mut wts = [0.0f64; 64];
        let mut keep = [false; 64];
        let mut scale_sum = 0.0;
        for k in 0..ns {
            let t = prm.end_margin + (1.0 - 2.0 * prm.end_margin) * (k as f64 + 0.5) / ns as f64;
            let xn = a + (b - a) * t;
            let ll = LocalLens::at(lens, xn, 1e-3 * (b - a).norm().max(1e-9));
            let tangent = ll.jacobian * (b - a);
            let tn = tangent.norm();
            if !(tn > 0.0) {
                continue;
            }
            // Clockwise on screen (y down): outward is the tangent turned by −90°.
            let normal = Vector2::new(tangent.y, -tangent.x) / tn;
            let Some(hit) = measure_profile(img, ll.px, normal, &prm.profile) else {
                continue;
            };
            let Some(xe) = ll.to_normalized(hit.point) else {
                continue;
            };
            pts[k] = xe;
            wts[k] = hit.strength;
            keep[k] = true;
            scale_sum += tn / (b - a).norm();
        }
        let kept0 = keep[..ns].iter().filter(|&&k| k).count();
        if kept0 < 2 {
            return None;
        }
        let px_per_n = scale_sum / kept0 as f64;
        let (line, rms, kept) = fit_line_robust(
            &pts[..ns],
            &wts[..ns],
            &mut keep[..ns],
            prm.outlier_px / px_per_n,
            px_per_n,
        )?;
        let fraction = kept as f64 / ns as f64;
        if fraction < prm.min_fraction {
            return None;
        }
        worst_fraction = worst_fraction.min(fraction);
        ss += rms * rms * kept as f64;
        count += kept;
        lines[side] = line;
    }
    let mut corners_n = [Vector2::zeros(); 4];
    let mut corners = [Vector2::zeros(); 4];
    for i in 0..4 {
        // Corner i joins side i−1 (ending at i) and side i (starting at i).
        corners_n[i] = lines[(i + 3) % 4].intersect(&lines[i])?;
        corners[i] = lens.normalized_to_pixel(corners_n[i]);
    }
    Some(RefinedQuad {
        corners,
        corners_n,
        edge_rms_px: (ss / count.max(1) as f64).sqrt(),
        min_fraction: worst_fraction,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn fast_log_matches_the_library() {
        for i in 1..2000 {
            let x = i as f64 * 0.0037 + 1e-3;
            assert!(
                (ln_fast(x) - x.ln()).abs() < 1e-12 * (1.0 + x.ln().abs()),
                "x = {x}"
            );
        }
        assert!((ln_fast(1e-300) - 1e-300f64.ln()).abs() < 1e-9);
        assert!(ln_fast(0.0) == f64::NEG_INFINITY);
    }

    #[test]
    fn line_fit_recovers_known_line_and_rejects_outlier() {
        let normal = Vector2::new(0.6, 0.8);
        let c = 1.5;
        let dir = Vector2::new(-0.8, 0.6);
        let mut pts = Vec::new();
        for i in 0..10 {
            pts.push(normal * c + dir * (i as f64 - 4.5));
        }
        pts[3] += normal * 2.0;
        let w = vec![1.0; 10];
        let mut keep = vec![true; 10];
        let (line, rms, kept) = fit_line_robust(&pts, &w, &mut keep, 0.1, 1.0).unwrap();
        assert_eq!(kept, 9);
        assert!(!keep[3]);
        assert!(rms < 1e-12);
        let s = line.normal.dot(&normal).signum();
        assert!((line.normal * s - normal).norm() < 1e-12);
        assert!((line.c * s - c).abs() < 1e-12);
    }

    #[test]
    fn exactly_collinear_points_give_their_line_at_any_angle() {
        // The edge samples of an upright tag's side in the sticker artwork: one x, to the last bit.
        let x = 134.4968606317806;
        let pts: Vec<_> = [86.0, 93.0, 99.0, 105.0, 111.0, 118.0, 124.0, 130.0]
            .iter()
            .map(|&y| Vector2::new(x, y))
            .collect();
        // Profile strengths as weights: the weighted mean differs from x by rounding.
        let w = [37.1, 191.3, 73.9, 120.7, 88.3, 161.9, 49.7, 142.1];
        let line = fit_line(&pts, &w, &[true; 8]).unwrap();
        assert!(line.normal.y.abs() < 1e-12, "normal {:?}", line.normal);
        assert!(
            (line.c / line.normal.x - x).abs() < 1e-9,
            "offset {}",
            line.c
        );
        // The same at angles near and at the axes, far from the origin (as pixel coordinates are).
        for angle in [0.0, 1e-12, 1e-7, 0.3, 1.0, FRAC_PI_2 - 1e-9, FRAC_PI_2, 2.5] {
            let dir = Vector2::new(f64::cos(angle), f64::sin(angle));
            let base = Vector2::new(812.25, 433.75);
            let pts: Vec<_> = (0..10).map(|i| base + dir * (7.0 * i as f64)).collect();
            let w: Vec<f64> = (0..10).map(|i| 10.0 + 7.3 * f64::from(i)).collect();
            let line = fit_line(&pts, &w, &[true; 10]).unwrap();
            assert!(
                line.normal.dot(&dir).abs() < 1e-9,
                "angle {angle}: normal {:?}",
                line.normal
            );
            assert!(
                pts.iter().all(|p| line.distance(*p).abs() < 1e-9),
                "angle {angle}"
            );
        }
    }

    #[test]
    fn intersection_of_axes() {
        let a = Line2 {
            normal: Vector2::new(1.0, 0.0),
            c: 2.0,
        };
        let b = Line2 {
            normal: Vector2::new(0.0, 1.0),
            c: -3.0,
        };
        assert_eq!(a.intersect(&b), Some(Vector2::new(2.0, -3.0)));
        assert_eq!(a.intersect(&a), None);
    }

    #[test]
    fn profile_finds_blurred_step_at_subpixel_offset() {
        // Vertical steps at several sub-pixel phases, box-sampled and blurred with σ = 0.8 px; dark left.
        let (w, h) = (40u32, 10u32);
        let p = ProfileParams {
            search_px: 3.0,
            smooth_sigma_px: 0.0,
            min_contrast_dn: 8.0,
        };
        for k in 0..10 {
            let edge = 20.0 + k as f64 / 10.0;
            let sigma: f64 = (0.64f64 + 1.0 / 12.0).sqrt(); // blur ⊛ pixel box, as a Gaussian
            let img = GrayImage::from_fn(w, h, |x, _| {
                let v = 40.0
                    + 160.0
                        * 0.5
                        * (1.0 + erf((x as f64 - edge) / (sigma * std::f64::consts::SQRT_2)));
                image::Luma([v.round() as u8])
            });
            // Query off the pixel grid and along a tilted normal: the profile still runs along the row.
            let n = Vector2::new(1.0, 0.2).normalize();
            let hit = measure_profile(&img, Vector2::new(19.3, 5.4), n, &p).unwrap();
            // The true edge is the line x = edge; the hit lies on the profile's row.
            assert!(
                (hit.point.x - edge).abs() < 0.03,
                "edge {edge}: found {}",
                hit.point.x
            );
            assert!(
                hit.width_px() > 0.6 && hit.width_px() < 1.2,
                "width {}",
                hit.width_px()
            );
        }
        let img = GrayImage::from_fn(w, h, |x, _| image::Luma([if x < 20 { 40 } else { 200 }]));
        // The wrong polarity (bright inside) is not an edge of a dark tag.
        assert!(
            measure_profile(&img, Vector2::new(21.0, 5.0), Vector2::new(-1.0, 0.0), &p).is_none()
        );
    }

    proptest::proptest! {
        /// The short kernel's integer path with tabled logarithms is the floating-point path with the
        /// [1, 2, 1]/4 kernel written out (the two smoothings are the same sum): same peak index and
        /// height, sub-pixel offset and width to rounding, on any profile of 8 to 20 pixels.
        #[test]
        fn short_kernel_peak_equals_the_smoothed_path_with_its_kernel(
            pix in proptest::collection::vec(0i32..=255, 8..=20),
        ) {
            let short = short_kernel_peak(&pix);
            let general = smoothed_peak(&pix, &[0.25, 0.5, 0.25]);
            proptest::prop_assert_eq!(short.is_some(), general.is_some());
            if let (Some((b1, g1, (f1, w1))), Some((b2, g2, (f2, w2)))) = (short, general) {
                proptest::prop_assert_eq!(b1, b2);
                proptest::prop_assert!((g1 - g2).abs() <= 1e-12 * g2.abs());
                proptest::prop_assert!((f1 - f2).abs() < 1e-9, "offset {} vs {}", f1, f2);
                proptest::prop_assert_eq!(w1.is_nan(), w2.is_nan());
                if !w1.is_nan() {
                    proptest::prop_assert!((w1 - w2).abs() < 1e-9 * w2, "width {} vs {}", w1, w2);
                }
            }
        }
    }

    /// Abramowitz–Stegun 7.1.26 (|error| < 1.5e-7), enough for a test image.
    fn erf(x: f64) -> f64 {
        let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
        let y = 1.0
            - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736)
                * t
                + 0.254_829_592)
                * t
                * (-x * x).exp();
        y.copysign(x)
    }
}
