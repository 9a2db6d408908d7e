//! Pinhole camera with OpenCV plumb-bob distortion (k1, k2, p1, p2, k3).
//!
//! Conventions (see `design.md`): OpenCV camera frame (x right, y down, z forward), pixel centres at
//! integer coordinates, normalised coordinates are `(x/z, y/z)` before distortion. The model is read from
//! and written to TOML with the fields `width`, `height`, `fx`, `fy`, `cx`, `cy` and
//! `distortion = [k1, k2, p1, p2, k3]`.
//!
//! The polynomial radial model of a wide-angle lens (k3 < 0 in particular) folds back beyond some radius:
//! past it, several undistorted points map to the same pixel. [`CameraModel::pixel_to_normalized`] only
//! ever answers with the branch that starts at the optical axis, and answers `None` for pixels that only
//! the folded branch reaches.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix2, Matrix2x3, Vector2, Vector3};

/// Points closer than this to the camera's z = 0 plane (metres) have no usable image.
const MIN_DEPTH_M: f64 = 1e-9;
/// Target pixel round-trip error of [`CameraModel::pixel_to_normalized`].
const UNDISTORT_TOL_PX: f64 = 1e-12;
/// Newton iterations allowed for the 2-D undistortion (from the radial guess it converges quadratically;
/// without tangential terms one evaluation confirms the guess, with them 2–3 steps are typical).
const UNDISTORT_MAX_ITER: usize = 20;
/// The monotonic region of the radial distortion must reach at least this far (pixels) beyond the image
/// centre in every direction, or the model is rejected as unusable.
const MONOTONIC_MARGIN_PX: f64 = 4.0;

/// Why a camera model could not be read or is unusable.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The TOML text is malformed, misses a field, has an unknown one or a value of the wrong type.
    #[error("camera model from {origin} could not be parsed: {source}")]
    Parse {
        /// Where the text came from (a file path, or "a string").
        origin: String,
        /// The TOML parser's error, which names the field and line.
        #[source]
        source: Box<toml::de::Error>,
    },
    /// A field's value violates a rule of the model.
    #[error("invalid camera model: `{field}` = {value}: {rule}")]
    Invalid {
        /// The offending field.
        field: &'static str,
        /// The value as given.
        value: String,
        /// What the value must satisfy.
        rule: &'static str,
    },
    /// Reading the file failed.
    #[error("reading camera model {path:?}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

/// Pinhole + OpenCV plumb-bob (k1,k2,p1,p2,k3) camera; OpenCV pixel convention (pixel centres at integers).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraModel {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (OpenCV convention).
    pub cx: f64,
    /// Principal point y, pixels (OpenCV convention).
    pub cy: f64,
    /// Plumb-bob coefficients `[k1, k2, p1, p2, k3]` (dimensionless, on normalised coordinates).
    pub distortion: [f64; 5],
}

/// The radial part of the distortion as a function of s = r², with the facts needed to stay on the
/// branch of the polynomial that starts at the optical axis.
///
/// With ρ(r) = r·(1 + k1 r² + k2 r⁴ + k3 r⁶), dρ/dr = g(s) = 1 + 3k1 s + 5k2 s² + 7k3 s³. g(0) = 1, so the
/// monotonic region is [0, s₀) with s₀ the first positive root of g.
#[derive(Clone, Copy, Debug)]
struct Radial {
    k1: f64,
    k2: f64,
    k3: f64,
    /// The smallest positive critical point of g at which g ≤ 0 (∞ if none). Between consecutive critical
    /// points g is monotone, so on [0, s_bound] the set where g > 0 is exactly [0, s₀): one polynomial
    /// evaluation then decides membership of the monotonic region.
    s_bound: f64,
}

impl Radial {
    fn new(k1: f64, k2: f64, k3: f64) -> Self {
        let mut r = Self {
            k1,
            k2,
            k3,
            s_bound: f64::INFINITY,
        };
        // g'(s) = 3k1 + 10k2 s + 21k3 s².
        let (a, b, c) = (21.0 * k3, 10.0 * k2, 3.0 * k1);
        let mut roots = [f64::NAN; 2];
        if a == 0.0 {
            if b != 0.0 {
                roots[0] = -c / b;
            }
        } else {
            let disc = b * b - 4.0 * a * c;
            if disc >= 0.0 {
                // The stable form avoids cancellation when 4ac is small against b².
                let q = -0.5 * (b + b.signum() * disc.sqrt());
                roots[0] = q / a;
                if q != 0.0 {
                    roots[1] = c / q;
                }
            }
        }
        for s in roots {
            if s > 0.0 && r.g(s) <= 0.0 {
                r.s_bound = r.s_bound.min(s);
            }
        }
        r
    }

    /// 1 + k1 s + k2 s² + k3 s³.
    #[inline]
    fn factor(&self, s: f64) -> f64 {
        1.0 + s * (self.k1 + s * (self.k2 + s * self.k3))
    }

    /// dρ/dr at r² = s.
    #[inline]
    fn g(&self, s: f64) -> f64 {
        1.0 + s * (3.0 * self.k1 + s * (5.0 * self.k2 + s * 7.0 * self.k3))
    }

    #[inline]
    fn is_monotonic(&self, s: f64) -> bool {
        s < self.s_bound && self.g(s) > 0.0
    }

    /// s₀, the end of the monotonic region (∞ when the radial map is monotonic everywhere).
    fn monotonic_s(&self) -> f64 {
        let (mut lo, mut hi) = (0.0_f64, self.s_bound);
        if hi.is_infinite() {
            // Without a non-positive critical value g has a root only when its leading term is negative,
            // and then past the last critical point; search outward for a sign change.
            let mut s = 1.0;
            while self.g(s) > 0.0 {
                lo = s;
                s *= 2.0;
                if s > 1e12 {
                    return f64::INFINITY;
                }
            }
            hi = s;
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if self.g(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// The undistorted radius r in the monotonic region with ρ(r) = `rho`, or the closest r the region
    /// allows when `rho` lies beyond the fold (the caller's final branch check then rejects it).
    fn invert(&self, rho: f64) -> f64 {
        // Safeguarded Halley iteration: [lo, hi] always brackets the root on the monotonic branch,
        // because ρ is increasing there and every point outside the region lies beyond s₀. Halley's
        // cubic convergence matters: this runs for every corner of every frame.
        let (mut lo, mut hi) = (0.0_f64, f64::INFINITY);
        // One fixed-point step, r = ρ / (1 + k1 r² + …) at r = ρ, is a much closer start than ρ.
        let mut r = rho / self.factor(rho * rho);
        if !(r.is_finite() && r > 0.0) {
            r = rho;
        }
        for _ in 0..100 {
            if !self.is_monotonic(r * r) {
                hi = hi.min(r);
                r = 0.5 * (lo + r);
                continue;
            }
            let s = r * r;
            let h = r * self.factor(s) - rho;
            if h < 0.0 {
                lo = lo.max(r);
            } else {
                hi = hi.min(r);
            }
            let d1 = self.g(s);
            // d²ρ/dr² = 2r·g'(s)
            let d2 = 2.0 * r * (3.0 * self.k1 + s * (10.0 * self.k2 + s * 21.0 * self.k3));
            let denom = 2.0 * d1 * d1 - h * d2;
            let step = if denom > 0.0 {
                2.0 * h * d1 / denom
            } else {
                h / d1
            };
            // The step just taken leaves an error of order step³: below this, round-off remains.
            if step.abs() <= 1e-6 * r {
                return r - step;
            }
            if hi.is_finite() && hi - lo <= 4.0 * f64::EPSILON * hi {
                // The bracket collapsed onto the fold without a root: ρ lies beyond the branch.
                return lo;
            }
            let mut next = r - step;
            if !(next >= lo && next <= hi) {
                next = if hi.is_finite() {
                    0.5 * (lo + hi)
                } else {
                    2.0 * r.max(lo)
                };
            }
            r = next;
        }
        r
    }
}

impl CameraModel {
    /// The simulated FingerEye tip camera: 640×480, fx = fy = 190 px, principal point at the centre,
    /// barrel distortion k1 = −0.15, k2 = 0.03 (about 120° horizontal field; the geometry of
    /// `research/tag-anchors.md` §1 and of `fingereye demo`).
    pub fn simulated_tip() -> Self {
        Self {
            width: 640,
            height: 480,
            fx: 190.0,
            fy: 190.0,
            cx: 319.5,
            cy: 239.5,
            distortion: [-0.15, 0.03, 0.0, 0.0, 0.0],
        }
    }

    /// The same lens imaging at `width` × `height` pixels: focal lengths scale with the image and the
    /// principal point keeps its place on the sensor, `(c + 0.5)·s − 0.5` in the OpenCV pixel-centre
    /// convention (a pixel's centre is at integer coordinates, its edges at ±0.5). The distortion is on
    /// normalised coordinates and does not change.
    pub fn scaled(&self, width: u32, height: u32) -> Self {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            distortion: self.distortion,
        }
    }

    /// Parses a camera model from TOML text and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, CameraError> {
        Self::parse(text, "a string")
    }

    /// Reads, parses and validates a camera model TOML file.
    pub fn load(path: &Path) -> Result<Self, CameraError> {
        let text = std::fs::read_to_string(path).map_err(|source| CameraError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    fn parse(text: &str, origin: &str) -> Result<Self, CameraError> {
        let model: Self = toml::from_str(text).map_err(|e| CameraError::Parse {
            origin: origin.to_owned(),
            source: Box::new(e),
        })?;
        model.validate()?;
        Ok(model)
    }

    /// The model as TOML text in the format [`CameraModel::from_toml_str`] reads (floats round-trip exactly).
    pub fn to_toml_string(&self) -> String {
        let d = &self.distortion;
        format!(
            "width = {}\nheight = {}\nfx = {}\nfy = {}\ncx = {}\ncy = {}\ndistortion = [{}, {}, {}, {}, {}]\n",
            self.width,
            self.height,
            toml_float(self.fx),
            toml_float(self.fy),
            toml_float(self.cx),
            toml_float(self.cy),
            toml_float(d[0]),
            toml_float(d[1]),
            toml_float(d[2]),
            toml_float(d[3]),
            toml_float(d[4]),
        )
    }

    /// Checks every field and that the radial distortion is invertible around the image centre.
    pub fn validate(&self) -> Result<(), CameraError> {
        let invalid = |field, value: String, rule| Err(CameraError::Invalid { field, value, rule });
        if self.width == 0 {
            return invalid("width", self.width.to_string(), "must be > 0 pixels");
        }
        if self.height == 0 {
            return invalid("height", self.height.to_string(), "must be > 0 pixels");
        }
        for (field, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return invalid(field, v.to_string(), "must be finite and > 0 pixels");
            }
        }
        for (field, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return invalid(field, v.to_string(), "must be finite");
            }
        }
        if self.distortion.iter().any(|k| !k.is_finite()) {
            return invalid(
                "distortion",
                format!("{:?}", self.distortion),
                "all of [k1, k2, p1, p2, k3] must be finite",
            );
        }
        let rho_max = self.monotonic_distorted_radius();
        if rho_max.is_finite() {
            // The pixel box centre ± margin, in distorted normalised coordinates, must lie inside the
            // region whose pixels have an undistortion on the axis branch.
            let uc = 0.5 * (f64::from(self.width) - 1.0);
            let vc = 0.5 * (f64::from(self.height) - 1.0);
            let m = MONOTONIC_MARGIN_PX;
            let worst = [(-m, -m), (m, -m), (m, m), (-m, m)]
                .iter()
                .map(|&(du, dv)| {
                    ((uc + du - self.cx) / self.fx).hypot((vc + dv - self.cy) / self.fy)
                })
                .fold(0.0_f64, f64::max);
            if worst >= rho_max {
                return invalid(
                    "distortion",
                    format!(
                        "{:?} (radial map monotonic only up to {:.1} px from the principal point)",
                        self.distortion,
                        rho_max * self.fx.min(self.fy)
                    ),
                    "the radial distortion must stay monotonic (invertible) over the image centre ± 4 px",
                );
            }
        }
        Ok(())
    }

    fn radial(&self) -> Radial {
        Radial::new(self.distortion[0], self.distortion[1], self.distortion[4])
    }

    /// Undistorted normalised radius where the radial distortion stops being monotonic (∞ if never).
    pub fn monotonic_radius(&self) -> f64 {
        self.radial().monotonic_s().sqrt()
    }

    /// Distorted normalised radius reached at [`CameraModel::monotonic_radius`] (∞ if never): pixels
    /// beyond it (ignoring the small tangential terms) have no undistortion on the axis branch.
    pub fn monotonic_distorted_radius(&self) -> f64 {
        let radial = self.radial();
        let s = radial.monotonic_s();
        if s.is_finite() {
            s.sqrt() * radial.factor(s)
        } else {
            f64::INFINITY
        }
    }

    /// Undistorted normalised point → distorted normalised point.
    #[inline]
    pub fn distort(&self, xn: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (xn.x, xn.y);
        let (xx, yy, xy) = (x * x, y * y, x * y);
        let r2 = xx + yy;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * xx),
            y * radial + p1 * (r2 + 2.0 * yy) + 2.0 * p2 * xy,
        )
    }

    /// [`CameraModel::distort`] and its 2×2 Jacobian d(distorted)/d(undistorted).
    #[inline]
    pub fn distort_with_jacobian(&self, xn: Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (xn.x, xn.y);
        let (xx, yy, xy) = (x * x, y * y, x * y);
        let r2 = xx + yy;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        // d(radial)/d(r²)
        let dradial = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3);
        let d = Vector2::new(
            x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * xx),
            y * radial + p1 * (r2 + 2.0 * yy) + 2.0 * p2 * xy,
        );
        let cross = 2.0 * xy * dradial;
        let j = Matrix2::new(
            radial + 2.0 * xx * dradial + 2.0 * p1 * y + 6.0 * p2 * x,
            cross + 2.0 * p1 * x + 2.0 * p2 * y,
            cross + 2.0 * p1 * x + 2.0 * p2 * y,
            radial + 2.0 * yy * dradial + 6.0 * p1 * y + 2.0 * p2 * x,
        );
        (d, j)
    }

    /// Pixel of the undistorted normalised point `xn` (distortion, then the intrinsic matrix).
    #[inline]
    pub fn normalized_to_pixel(&self, xn: Vector2<f64>) -> Vector2<f64> {
        let d = self.distort(xn);
        Vector2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy)
    }

    /// Undistorted normalised point seen at pixel `uv`, exact to 1e-12 px where floating point allows;
    /// `None` for non-finite input, non-convergence, or a pixel only the folded branch of the distortion
    /// reaches.
    pub fn pixel_to_normalized(&self, uv: Vector2<f64>) -> Option<Vector2<f64>> {
        self.undistorter().pixel_to_normalized(uv)
    }

    /// An undistorter with the per-model set-up done once, for many pixels.
    pub fn undistorter(&self) -> Undistorter<'_> {
        Undistorter {
            camera: self,
            radial: self.radial(),
        }
    }

    /// Pixel of the camera-frame point `p_cam` (metres); `None` if it is not in front of the camera.
    #[inline]
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_cam.z.is_nan() || p_cam.z <= MIN_DEPTH_M {
            return None;
        }
        let iz = 1.0 / p_cam.z;
        Some(self.normalized_to_pixel(Vector2::new(p_cam.x * iz, p_cam.y * iz)))
    }

    /// [`CameraModel::project`] and the analytic Jacobian d(pixel)/d(p_cam) (pixels per metre).
    #[inline]
    pub fn project_with_jacobian(
        &self,
        p_cam: &Vector3<f64>,
    ) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
        if p_cam.z.is_nan() || p_cam.z <= MIN_DEPTH_M {
            return None;
        }
        let iz = 1.0 / p_cam.z;
        let xn = Vector2::new(p_cam.x * iz, p_cam.y * iz);
        let (d, jd) = self.distort_with_jacobian(xn);
        // d(xn)/d(p) = [[1/z, 0, -x/z²], [0, 1/z, -y/z²]]; fold in K's diagonal row by row.
        let (a11, a12, a21, a22) = (
            self.fx * jd.m11,
            self.fx * jd.m12,
            self.fy * jd.m21,
            self.fy * jd.m22,
        );
        let j = Matrix2x3::new(
            a11 * iz,
            a12 * iz,
            -(a11 * xn.x + a12 * xn.y) * iz,
            a21 * iz,
            a22 * iz,
            -(a21 * xn.x + a22 * xn.y) * iz,
        );
        Some((
            Vector2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy),
            j,
        ))
    }

    /// Unit viewing ray (camera frame) of pixel `uv`; `None` where [`CameraModel::pixel_to_normalized`] is.
    pub fn unproject(&self, uv: Vector2<f64>) -> Option<Vector3<f64>> {
        self.pixel_to_normalized(uv)
            .map(|xn| Vector3::new(xn.x, xn.y, 1.0).normalize())
    }
}

/// [`CameraModel::pixel_to_normalized`] with the radial profile precomputed.
pub struct Undistorter<'a> {
    camera: &'a CameraModel,
    radial: Radial,
}

impl Undistorter<'_> {
    /// See [`CameraModel::pixel_to_normalized`].
    pub fn pixel_to_normalized(&self, uv: Vector2<f64>) -> Option<Vector2<f64>> {
        if !(uv.x.is_finite() && uv.y.is_finite()) {
            return None;
        }
        let (cam, radial) = (self.camera, &self.radial);
        let xd = Vector2::new((uv.x - cam.cx) / cam.fx, (uv.y - cam.cy) / cam.fy);
        let rho2 = xd.norm_squared();
        // The radial-only inverse puts Newton inside the basin of the axis branch; the tangential terms
        // are small corrections from there.
        let mut x = if rho2 > 0.0 {
            let rho = rho2.sqrt();
            xd * (radial.invert(rho) / rho)
        } else {
            xd
        };
        // Compare squared pixel errors. Round-off floor of the residual: a few ulps of the distorted
        // coordinates, in pixels; Newton can stall there above UNDISTORT_TOL_PX far from the centre,
        // which is still converged.
        let (fx2, fy2) = (cam.fx * cam.fx, cam.fy * cam.fy);
        let floor = 16.0 * f64::EPSILON * rho2.max(1.0).sqrt() * cam.fx.max(cam.fy);
        let (tol2, floor2) = (UNDISTORT_TOL_PX * UNDISTORT_TOL_PX, floor * floor);
        let mut prev_err2 = f64::INFINITY;
        for _ in 0..=UNDISTORT_MAX_ITER {
            let (d, j) = cam.distort_with_jacobian(x);
            let f = d - xd;
            let err2 = fx2 * f.x * f.x + fy2 * f.y * f.y;
            let det = j.m11 * j.m22 - j.m12 * j.m21;
            if !(err2.is_finite() && det > 0.0) {
                return None;
            }
            if err2 < tol2 || (err2 < floor2 && err2 >= prev_err2) {
                return radial.is_monotonic(x.norm_squared()).then_some(x);
            }
            prev_err2 = err2;
            x -= Vector2::new(j.m22 * f.x - j.m12 * f.y, j.m11 * f.y - j.m21 * f.x) / det;
        }
        None
    }
}

/// A float in TOML syntax that parses back to the same bits (Rust's `Debug` is shortest-round-trip and
/// always carries a `.` or an exponent, so it is never read back as an integer).
fn toml_float(v: f64) -> String {
    if v.is_nan() {
        "nan".to_owned()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.to_owned()
    } else {
        format!("{v:?}")
    }
}

impl crate::Lens for CameraModel {
    fn width(&self) -> u32 {
        self.width
    }

    fn height(&self) -> u32 {
        self.height
    }

    fn normalized_to_pixel(&self, xn: Vector2<f64>) -> Vector2<f64> {
        CameraModel::normalized_to_pixel(self, xn)
    }

    fn pixel_to_normalized(&self, uv: Vector2<f64>) -> Option<Vector2<f64>> {
        CameraModel::pixel_to_normalized(self, uv)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn wide() -> CameraModel {
        CameraModel::simulated_tip()
    }

    fn reference_a() -> CameraModel {
        CameraModel {
            width: 640,
            height: 480,
            fx: 341.95,
            fy: 342.4871,
            cx: 336.4566,
            cy: 220.4004,
            distortion: [-0.14676, 0.13713, -0.006448, 0.007438, -0.08850],
        }
    }

    fn reference_b() -> CameraModel {
        CameraModel {
            width: 640,
            height: 480,
            fx: 346.2013,
            fy: 345.4282,
            cx: 323.4810,
            cy: 222.2400,
            distortion: [-0.07940, 0.06302, -0.005239, 0.000907, -0.03785],
        }
    }

    #[test]
    fn scaling_keeps_every_ray_on_the_same_part_of_the_sensor() {
        // A ray that lands on pixel (u, v) at 640 x 480 lands on ((u + 0.5) / 2.5 - 0.5, ...) at 256 x 192:
        // the image's edges (-0.5 and width - 0.5) map onto each other.
        let full = reference_a();
        let small = full.scaled(256, 192);
        assert_eq!((small.width, small.height), (256, 192));
        assert_eq!(small.distortion, full.distortion);
        for p in [
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.3, -0.2, 1.0),
            Vector3::new(-0.5, 0.4, 0.8),
        ] {
            let a = full.project(&p).unwrap();
            let b = small.project(&p).unwrap();
            assert!(((a.x + 0.5) / 2.5 - 0.5 - b.x).abs() < 1e-9, "{a} vs {b}");
            assert!(((a.y + 0.5) / 2.5 - 0.5 - b.y).abs() < 1e-9, "{a} vs {b}");
        }
        // Scaling back gives the original model (to rounding).
        let back = small.scaled(640, 480);
        for (x, y) in [
            (back.fx, full.fx),
            (back.fy, full.fy),
            (back.cx, full.cx),
            (back.cy, full.cy),
        ] {
            assert!((x - y).abs() < 1e-12);
        }
        // The identity scale is exact.
        assert_eq!(full.scaled(full.width, full.height), full);
    }

    #[test]
    fn toml_round_trip() {
        for cam in [wide(), reference_a(), reference_b()] {
            let text = cam.to_toml_string();
            let back = CameraModel::from_toml_str(&text).unwrap();
            assert_eq!(back, cam, "{text}");
        }
    }

    #[test]
    fn reads_the_shared_data_file_format() {
        let text = "# comment\nwidth = 640\nheight = 480\nfx = 190.0\nfy = 190.0\ncx = 319.5\ncy = 239.5\n\
                    distortion = [-0.15, 0.03, 0.0, 0.0, 0.0]\n";
        assert_eq!(CameraModel::from_toml_str(text).unwrap(), wide());
    }

    #[test]
    fn load_reports_the_path() {
        let path = Path::new("/nonexistent/fingereye/camera.toml");
        let err = CameraModel::load(path).unwrap_err();
        assert!(matches!(err, CameraError::Io { .. }));
        assert!(err.to_string().contains("camera.toml"), "{err}");
    }

    #[test]
    fn bad_toml_names_the_field() {
        let good = wide().to_toml_string();
        let neg = good.replace("fx = 190.0", "fx = -1.0");
        let err = CameraModel::from_toml_str(&neg).unwrap_err();
        assert!(
            matches!(err, CameraError::Invalid { field: "fx", .. }),
            "{err}"
        );
        assert!(
            err.to_string().contains("fx") && err.to_string().contains("-1"),
            "{err}"
        );

        let missing: String = good
            .lines()
            .filter(|l| !l.starts_with("cy"))
            .map(|l| format!("{l}\n"))
            .collect();
        let err = CameraModel::from_toml_str(&missing).unwrap_err();
        assert!(matches!(err, CameraError::Parse { .. }), "{err}");
        assert!(err.to_string().contains("cy"), "{err}");

        let unknown = format!("{good}skew = 0.0\n");
        let err = CameraModel::from_toml_str(&unknown).unwrap_err();
        assert!(err.to_string().contains("skew"), "{err}");

        let short = good.replace("0.03, 0.0, 0.0, 0.0]", "0.03]");
        let err = CameraModel::from_toml_str(&short).unwrap_err();
        assert!(err.to_string().contains("distortion"), "{err}");

        let zero_w = good.replace("width = 640", "width = 0");
        let err = CameraModel::from_toml_str(&zero_w).unwrap_err();
        assert!(err.to_string().contains("width"), "{err}");
    }

    #[test]
    fn rejects_a_lens_that_folds_at_the_centre() {
        // With k1 = -5 the radial map turns back at r ≈ 0.26, about 49 px out; shift the principal point
        // so the image centre lies beyond it.
        let mut cam = wide();
        cam.distortion = [-5.0, 0.0, 0.0, 0.0, 0.0];
        cam.cx = 200.0;
        let err = cam.validate().unwrap_err();
        assert!(
            matches!(
                err,
                CameraError::Invalid {
                    field: "distortion",
                    ..
                }
            ),
            "{err}"
        );
        cam.cx = 319.5;
        cam.validate().unwrap();
    }

    #[test]
    fn monotonic_radius_is_a_root_of_the_radial_derivative() {
        for cam in [reference_a(), reference_b()] {
            let r = cam.monotonic_radius();
            assert!(r.is_finite());
            let [k1, k2, _, _, k3] = cam.distortion;
            let s = r * r;
            let g = 1.0 + 3.0 * k1 * s + 5.0 * k2 * s * s + 7.0 * k3 * s * s * s;
            assert!(g.abs() < 1e-12, "g = {g}");
        }
        assert!(wide().monotonic_radius().is_infinite());
    }

    fn assert_jacobian(cam: &CameraModel, p: Vector3<f64>) {
        let (uv, j) = cam.project_with_jacobian(&p).unwrap();
        assert_eq!(uv, cam.project(&p).unwrap());
        for k in 0..3 {
            let h = 1e-6 * p.norm();
            let mut dp = Vector3::zeros();
            dp[k] = h;
            let fd =
                (cam.project(&(p + dp)).unwrap() - cam.project(&(p - dp)).unwrap()) / (2.0 * h);
            let col = j.column(k);
            let scale = j.norm();
            assert!(
                (fd - col).norm() <= 1e-6 * scale,
                "column {k}: fd {fd:?} vs {col:?} at {p:?}"
            );
        }
    }

    #[test]
    fn projection_jacobian_matches_finite_differences() {
        for cam in [wide(), reference_a(), reference_b()] {
            for p in [
                Vector3::new(0.0, 0.0, 0.01),
                Vector3::new(0.003, -0.002, 0.01),
                Vector3::new(-0.008, 0.005, 0.011),
                Vector3::new(0.5, 0.3, 1.0),
            ] {
                assert_jacobian(&cam, p);
            }
        }
    }

    #[test]
    fn distortion_jacobian_matches_finite_differences() {
        for cam in [wide(), reference_a(), reference_b()] {
            for xn in [
                Vector2::new(0.3, -0.4),
                Vector2::new(-0.9, 0.2),
                Vector2::new(0.0, 0.0),
            ] {
                let (_, j) = cam.distort_with_jacobian(xn);
                let h = 1e-6;
                for k in 0..2 {
                    let mut d = Vector2::zeros();
                    d[k] = h;
                    let fd = (cam.distort(xn + d) - cam.distort(xn - d)) / (2.0 * h);
                    assert!(
                        (fd - j.column(k)).norm() < 1e-8,
                        "{fd:?} vs {:?}",
                        j.column(k)
                    );
                }
            }
        }
    }

    /// Round trip at every pixel; returns the number of pixels without an axis-branch undistortion and
    /// the smallest distorted radius among them.
    fn every_pixel(cam: &CameraModel) -> (usize, f64) {
        let mut worst = 0.0_f64;
        let mut none = 0;
        let mut min_none_rho = f64::INFINITY;
        for v in 0..cam.height {
            for u in 0..cam.width {
                let uv = Vector2::new(f64::from(u), f64::from(v));
                match cam.pixel_to_normalized(uv) {
                    Some(xn) => {
                        assert!(xn.norm() < cam.monotonic_radius());
                        worst = worst.max((cam.normalized_to_pixel(xn) - uv).norm());
                    }
                    None => {
                        none += 1;
                        let rho = ((uv.x - cam.cx) / cam.fx).hypot((uv.y - cam.cy) / cam.fy);
                        min_none_rho = min_none_rho.min(rho);
                    }
                }
            }
        }
        assert!(worst < 1e-9, "worst round trip {worst} px");
        (none, min_none_rho)
    }

    #[test]
    fn undistortion_is_exact_at_every_pixel_of_the_wide_lens() {
        let (none, _) = every_pixel(&wide());
        assert_eq!(none, 0);
    }

    #[test]
    fn undistortion_is_exact_at_every_pixel_of_the_reference_lenses() {
        for cam in [reference_a(), reference_b()] {
            let (none, min_rho) = every_pixel(&cam);
            // These fits fold inside the image: the radial map peaks at ρ ≈ 0.971 (A) and 1.128 (B), short
            // of the far corners, whose pixels the model cannot produce at all. Only pixels near the fold
            // (within the tangential terms' reach) may lack an undistortion.
            let rho_max = cam.monotonic_distorted_radius();
            assert!(
                min_rho > 0.95 * rho_max,
                "{none} pixels from rho {min_rho} (fold at {rho_max})"
            );
            assert!(none < 32_000, "{none} pixels without undistortion");
        }
    }

    #[test]
    fn never_answers_on_the_folded_branch() {
        // Points past the fold distort to pixels that either also have an axis-branch preimage (which
        // must be what comes back) or none at all.
        let cam = reference_a();
        let r0 = cam.monotonic_radius();
        for k in 0..50 {
            let a = f64::from(k) * 0.125;
            let xn = Vector2::new(a.cos(), a.sin()) * (r0 * 1.3);
            let uv = cam.normalized_to_pixel(xn);
            if let Some(back) = cam.pixel_to_normalized(uv) {
                assert!(back.norm() < r0);
                assert!((cam.normalized_to_pixel(back) - uv).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn unproject_is_a_unit_ray_through_the_pixel() {
        let cam = reference_b();
        let uv = Vector2::new(100.25, 400.75);
        let ray = cam.unproject(uv).unwrap();
        assert!((ray.norm() - 1.0).abs() < 1e-15);
        assert!((cam.project(&(ray * 0.01)).unwrap() - uv).norm() < 1e-9);
        assert!(cam.project(&Vector3::new(0.0, 0.0, 0.0)).is_none());
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert!(cam
            .pixel_to_normalized(Vector2::new(f64::NAN, 0.0))
            .is_none());
    }

    #[test]
    fn lens_trait_delegates() {
        use crate::Lens;
        let cam = wide();
        let lens: &dyn Lens = &cam;
        assert_eq!((lens.width(), lens.height()), (640, 480));
        let xn = Vector2::new(0.1, -0.2);
        assert_eq!(lens.normalized_to_pixel(xn), cam.normalized_to_pixel(xn));
    }

    proptest! {
        #[test]
        fn round_trip_at_random_image_points(u in 0.0f64..639.0, v in 0.0f64..479.0, which in 0usize..3) {
            let cam = [wide(), reference_a(), reference_b()][which].clone();
            let uv = Vector2::new(u, v);
            if let Some(xn) = cam.pixel_to_normalized(uv) {
                prop_assert!((cam.normalized_to_pixel(xn) - uv).norm() < 1e-9);
                // and the other way: distortion followed by undistortion returns the point
                let back = cam.pixel_to_normalized(cam.normalized_to_pixel(xn)).unwrap();
                prop_assert!((back - xn).norm() < 1e-11);
            } else {
                prop_assert!(which != 0, "wide lens has an undistortion everywhere");
            }
        }
    }
}
