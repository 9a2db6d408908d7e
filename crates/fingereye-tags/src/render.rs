//! Synthetic tag-plate renderer: what a FingerEye tip camera sees of the tag array, for tests, the demo
//! and simulated calibration.
//!
//! The plate is transparent except for the printed tags: each tag is its black square (the family
//! bitmap, `tag_size` wide) inside a white quiet band `quiet_zone` wide; everywhere else the background
//! "world" shows through. Each pixel averages s × s area samples whose rays go through the lens and
//! hit the plate plane; then come blur, vignetting, gain/offset, glare, occluders and sensor noise, in
//! that order.

use image::GrayImage;
use nalgebra::{Isometry3, Matrix3, Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::error::TagError;
use crate::family::TagFamily;
use crate::layout::BoardLayout;
use crate::lens::Lens;
use crate::markers::MarkerLayout;

/// What is seen through the transparent parts of the plate.
#[derive(Clone, Debug, PartialEq)]
pub enum Background {
    /// A uniform reflectance in [0, 1].
    Uniform(f64),
    /// A smooth procedural texture in image space (a sum of random sinusoids).
    Texture {
        /// Seed of the texture's random sinusoids.
        seed: u64,
        /// Mean reflectance in [0, 1].
        mean: f64,
        /// Standard deviation of the reflectance around the mean.
        contrast: f64,
        /// Typical feature size (half a period) in pixels.
        scale_px: f64,
        /// How far the texture is moved in the image (px): a background sliding past the plate is
        /// one texture at a shift that changes from frame to frame.
        shift_px: Vector2<f64>,
    },
}

/// An additive Gaussian glare blob.
#[derive(Clone, Debug, PartialEq)]
pub struct Glare {
    /// Centre (px).
    pub center_px: Vector2<f64>,
    /// Standard deviation (px).
    pub sigma_px: f64,
    /// Peak brightness added (DN).
    pub amplitude_dn: f64,
}

/// An elliptical blob drawn over the image, such as a finger contact seen through the plate.
#[derive(Clone, Debug, PartialEq)]
pub struct Occluder {
    /// Centre (px).
    pub center_px: Vector2<f64>,
    /// Semi-axes along the ellipse's own x and y (px).
    pub radii_px: Vector2<f64>,
    /// Rotation of the ellipse's x axis from the image x axis, towards image y (rad).
    pub angle_rad: f64,
    /// Brightness inside (DN).
    pub level_dn: f64,
    /// Width of the soft edge (px); edges are anti-aliased over at least one pixel.
    pub softness_px: f64,
}

/// Rendering options (see each field); [`Default`] gives a clean but realistic frame.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// s: s × s area samples per pixel.
    pub supersample: u32,
    /// Width of the white band around each black square (m).
    pub quiet_zone: f64,
    /// Reflectance of the black print in [0, 1].
    pub black: f64,
    /// Reflectance of the white print in [0, 1].
    pub white: f64,
    /// What is seen through the plate.
    pub background: Background,
    /// DN = clamp(gain · 255 · intensity · vignette + offset_dn) before noise.
    pub gain: f64,
    /// Offset added to the DN (see `gain`).
    pub offset_dn: f64,
    /// Fraction of brightness lost at the image corner, quadratic in the distance from the centre.
    pub vignetting: f64,
    /// Isotropic Gaussian blur after sampling, σ in pixels (0 for none).
    pub blur_sigma_px: f64,
    /// Gaussian read noise σ (DN).
    pub read_noise_dn: f64,
    /// Shot noise: the noise variance grows by `shot_noise` · DN.
    pub shot_noise: f64,
    /// Additive glare blobs.
    pub glare: Vec<Glare>,
    /// Blobs drawn over the image after blur.
    pub occluders: Vec<Occluder>,
    /// Seed of the sensor noise.
    pub seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            supersample: 4,
            quiet_zone: 0.2e-3,
            black: 0.08,
            white: 0.92,
            background: Background::Texture {
                seed: 1,
                mean: 0.35,
                contrast: 0.15,
                scale_px: 40.0,
                shift_px: Vector2::zeros(),
            },
            gain: 1.0,
            offset_dn: 0.0,
            vignetting: 0.0,
            blur_sigma_px: 0.8,
            read_noise_dn: 1.5,
            shot_noise: 0.5,
            glare: Vec::new(),
            occluders: Vec::new(),
            seed: 0,
        }
    }
}

/// Largest image side accepted, to keep a bad lens from asking for absurd allocations.
const MAX_SIDE: u32 = 16_384;
/// Spacing of the grid on which the lens inverse is evaluated exactly (px).
const GRID_PX: f64 = 4.0;
/// Largest interpolation error accepted at a grid cell's centre (px, after reprojection). The cubic
/// interpolation error peaks at the cell centre, so this bounds it over the whole cell; half of the
/// 1e-4 px target leaves margin for the off-centre sums of the two axes' errors.
const GRID_TOL_PX: f64 = 5e-5;

/// Renders the tag plate seen through `lens` at `camera_from_plate` (X_cam = R·X_plate + t, metres).
pub fn render_plate(
    lens: &dyn Lens,
    camera_from_plate: &Isometry3<f64>,
    layout: &BoardLayout,
    family: &TagFamily,
    opts: &RenderOptions,
) -> Result<GrayImage, TagError> {
    validate_options(opts)?;
    // A hand-built family could break the index arithmetic below, so it is checked too (cheap).
    family.validate()?;
    layout.validate(family)?;
    check_view(lens, camera_from_plate)?;
    let plate = PlateScene::new(camera_from_plate, layout, family, opts);
    render_print(lens, &plate, opts)
}

/// Renders a keyline-marker plate (black dots in white rings, `opts.black` and `opts.white`; no
/// tags) seen through `lens` at `camera_from_plate`, with the same sampling, optics and sensor
/// effects as [`render_plate`].
pub fn render_markers(
    lens: &dyn Lens,
    camera_from_plate: &Isometry3<f64>,
    layout: &MarkerLayout,
    opts: &RenderOptions,
) -> Result<GrayImage, TagError> {
    validate_options(opts)?;
    layout.validate()?;
    check_view(lens, camera_from_plate)?;
    let plate = MarkerScene::new(camera_from_plate, layout, opts);
    render_print(lens, &plate, opts)
}

/// Refuses an image size or a pose that cannot be rendered.
fn check_view(lens: &dyn Lens, camera_from_plate: &Isometry3<f64>) -> Result<(), TagError> {
    let (w, h) = (lens.width(), lens.height());
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(TagError::Invalid {
            field: "lens.width × lens.height".to_owned(),
            value: format!("{w} × {h}"),
            rule: "must be 1 to 16384 pixels each",
        });
    }
    let pose_ok = camera_from_plate
        .translation
        .vector
        .iter()
        .all(|v| v.is_finite())
        && camera_from_plate
            .rotation
            .coords
            .iter()
            .all(|v| v.is_finite());
    if !pose_ok {
        return Err(TagError::Invalid {
            field: "camera_from_plate".to_owned(),
            value: format!("{camera_from_plate:?}"),
            rule: "must be finite",
        });
    }
    Ok(())
}

/// Samples `plate` over the background, then blur, gain, glare, occluders and noise (options and
/// view already checked).
fn render_print(
    lens: &dyn Lens,
    plate: &impl Print,
    opts: &RenderOptions,
) -> Result<GrayImage, TagError> {
    let (w, h) = (lens.width() as usize, lens.height() as usize);
    let mut img = sample_image(
        lens,
        plate,
        &opts.background,
        w,
        h,
        opts.supersample as usize,
    );
    if opts.blur_sigma_px > 0.0 {
        gaussian_blur(&mut img, w, h, opts.blur_sigma_px);
    }
    let mut dn = to_dn(&img, w, h, opts);
    for g in &opts.glare {
        add_glare(&mut dn, w, h, g);
    }
    for o in &opts.occluders {
        draw_occluder(&mut dn, w, h, o);
    }
    if opts.read_noise_dn > 0.0 || opts.shot_noise > 0.0 {
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        let read2 = opts.read_noise_dn * opts.read_noise_dn;
        for v in dn.iter_mut() {
            let sigma = (read2 + opts.shot_noise * v.max(0.0)).sqrt();
            let n: f64 = rng.sample(StandardNormal);
            *v += sigma * n;
        }
    }
    let bytes: Vec<u8> = dn
        .iter()
        .map(|&v| v.round().clamp(0.0, 255.0) as u8)
        .collect();
    GrayImage::from_raw(w as u32, h as u32, bytes).ok_or_else(|| TagError::Invalid {
        field: "image buffer".to_owned(),
        value: format!("{w} × {h}"),
        rule: "could not be allocated",
    })
}

/// Ground truth: each layout tag's four corners in pixels (TL, TR, BR, BL; OpenCV convention), with
/// whether all four lie inside the image. A corner behind the camera, or one whose pixel the lens
/// does not map back to the same ray (beyond the edge of the lens's field), is NaN / not inside.
pub fn project_corners(
    lens: &dyn Lens,
    camera_from_plate: &Isometry3<f64>,
    layout: &BoardLayout,
) -> Vec<(u32, [Vector2<f64>; 4], bool)> {
    let (wf, hf) = (f64::from(lens.width()), f64::from(lens.height()));
    layout
        .tags
        .iter()
        .map(|t| {
            let mut inside = true;
            let px = layout.corners(t).map(|c| {
                let xc = camera_from_plate * Point3::new(c.x, c.y, 0.0);
                if xc.z.is_nan() || xc.z <= 0.0 {
                    inside = false;
                    return Vector2::new(f64::NAN, f64::NAN);
                }
                let xn = Vector2::new(xc.x / xc.z, xc.y / xc.z);
                let p = lens.normalized_to_pixel(xn);
                let in_frame = p.x >= -0.5 && p.x <= wf - 0.5 && p.y >= -0.5 && p.y <= hf - 0.5;
                // A distortion polynomial folds back far outside its field; such a point is not seen.
                let same_ray = lens
                    .pixel_to_normalized(p)
                    .is_some_and(|b| (b - xn).norm() <= 1e-6 * (1.0 + xn.norm()));
                inside &= in_frame && same_ray;
                p
            });
            (t.id, px, inside)
        })
        .collect()
}

/// Rejects options that would give a meaningless image, naming the field.
fn validate_options(o: &RenderOptions) -> Result<(), TagError> {
    fn check(ok: bool, field: &str, value: f64, rule: &'static str) -> Result<(), TagError> {
        if ok {
            Ok(())
        } else {
            Err(TagError::Invalid {
                field: format!("opts.{field}"),
                value: value.to_string(),
                rule,
            })
        }
    }
    let unit = |v: f64| (0.0..=1.0).contains(&v);
    let nonneg = |v: f64| v.is_finite() && v >= 0.0;
    check(
        (1..=16).contains(&o.supersample),
        "supersample",
        f64::from(o.supersample),
        "must be 1 to 16",
    )?;
    check(
        nonneg(o.quiet_zone) && o.quiet_zone < 1.0,
        "quiet_zone",
        o.quiet_zone,
        "must be 0 to 1 m",
    )?;
    check(unit(o.black), "black", o.black, "must be in [0, 1]")?;
    check(unit(o.white), "white", o.white, "must be in [0, 1]")?;
    match &o.background {
        Background::Uniform(v) => check(unit(*v), "background", *v, "must be in [0, 1]")?,
        Background::Texture {
            mean,
            contrast,
            scale_px,
            shift_px,
            ..
        } => {
            check(unit(*mean), "background.mean", *mean, "must be in [0, 1]")?;
            for v in shift_px.iter() {
                check(v.is_finite(), "background.shift_px", *v, "must be finite")?;
            }
            check(
                nonneg(*contrast),
                "background.contrast",
                *contrast,
                "must be ≥ 0",
            )?;
            check(
                scale_px.is_finite() && *scale_px > 0.0,
                "background.scale_px",
                *scale_px,
                "must be positive",
            )?;
        }
    }
    check(nonneg(o.gain), "gain", o.gain, "must be finite and ≥ 0")?;
    check(
        o.offset_dn.is_finite(),
        "offset_dn",
        o.offset_dn,
        "must be finite",
    )?;
    check(
        unit(o.vignetting),
        "vignetting",
        o.vignetting,
        "must be in [0, 1]",
    )?;
    check(
        nonneg(o.blur_sigma_px) && o.blur_sigma_px <= 20.0,
        "blur_sigma_px",
        o.blur_sigma_px,
        "must be 0 to 20 px",
    )?;
    check(
        nonneg(o.read_noise_dn),
        "read_noise_dn",
        o.read_noise_dn,
        "must be finite and ≥ 0",
    )?;
    check(
        nonneg(o.shot_noise),
        "shot_noise",
        o.shot_noise,
        "must be finite and ≥ 0",
    )?;
    for (i, g) in o.glare.iter().enumerate() {
        let f = |name: &str| format!("glare[{i}].{name}");
        check(
            g.center_px.iter().all(|v| v.is_finite()),
            &f("center_px"),
            g.center_px.x,
            "must be finite",
        )?;
        check(
            g.sigma_px.is_finite() && g.sigma_px > 0.0,
            &f("sigma_px"),
            g.sigma_px,
            "must be positive",
        )?;
        check(
            g.amplitude_dn.is_finite(),
            &f("amplitude_dn"),
            g.amplitude_dn,
            "must be finite",
        )?;
    }
    for (i, c) in o.occluders.iter().enumerate() {
        let f = |name: &str| format!("occluders[{i}].{name}");
        check(
            c.center_px.iter().all(|v| v.is_finite()),
            &f("center_px"),
            c.center_px.x,
            "must be finite",
        )?;
        for r in c.radii_px.iter() {
            check(
                r.is_finite() && *r > 0.0,
                &f("radii_px"),
                *r,
                "must be positive",
            )?;
        }
        check(
            c.angle_rad.is_finite(),
            &f("angle_rad"),
            c.angle_rad,
            "must be finite",
        )?;
        check(
            c.level_dn.is_finite(),
            &f("level_dn"),
            c.level_dn,
            "must be finite",
        )?;
        check(
            nonneg(c.softness_px),
            &f("softness_px"),
            c.softness_px,
            "must be finite and ≥ 0",
        )?;
    }
    Ok(())
}

/// One tag, ready for sampling.
struct SceneTag {
    x: f64,
    y: f64,
    cos: f64,
    sin: f64,
    /// Reflectance of each bitmap cell, row-major, total_width².
    cells: Vec<f64>,
}

/// What is printed on the plate, as the sampler sees it.
trait Print {
    /// Reflectance of the print where the ray through normalised point `xn` meets the plate; `None`
    /// where the plate is transparent there (or the ray misses it).
    fn sample(&self, xn: Vector2<f64>) -> Option<f64>;
}

/// The plate plane in the camera: where a camera ray meets it.
struct PlanePose {
    /// Rᵀ: camera-frame directions to plate-frame directions.
    rt: Matrix3<f64>,
    /// Rᵀ·t: the plate-frame position of the camera, negated.
    rtt: Vector3<f64>,
}

impl PlanePose {
    fn new(pose: &Isometry3<f64>) -> Self {
        let rt = pose.rotation.to_rotation_matrix().matrix().transpose();
        Self {
            rtt: rt * pose.translation.vector,
            rt,
        }
    }

    /// Plate coordinates where the ray through normalised point `xn` meets z_plate = 0; `None` when
    /// it meets the plane behind the camera or not at all.
    #[inline]
    fn hit(&self, xn: Vector2<f64>) -> Option<(f64, f64)> {
        let q = self.rt * Vector3::new(xn.x, xn.y, 1.0);
        // The ray λ·d meets z_plate = 0 at λ = (Rᵀt)_z / (Rᵀd)_z; only λ > 0 is in front of the camera.
        let lambda = self.rtt.z / q.z;
        if lambda.is_nan() || lambda <= 0.0 || lambda.is_infinite() {
            return None;
        }
        Some((lambda * q.x - self.rtt.x, lambda * q.y - self.rtt.y))
    }
}

/// A bucket grid over printed items of radius ≤ `r` on the plate, for a fast lookup of the few an
/// intersection point can fall on.
struct Buckets {
    origin: Vector2<f64>,
    inv_bucket: f64,
    nbx: usize,
    nby: usize,
    /// The item indices of each bucket (CSR).
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Buckets {
    /// Buckets at least as large as an item's circle, so each item touches ≤ 4 of them; larger if
    /// the items are so spread out that the grid would exceed 1024² buckets.
    fn new(centres: &[Vector2<f64>], r: f64) -> Self {
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        for c in centres {
            lo = lo.inf(&(c - Vector2::repeat(r)));
            hi = hi.sup(&(c + Vector2::repeat(r)));
        }
        let span = hi - lo;
        let bucket = (2.0 * r).max(span.x / 1024.0).max(span.y / 1024.0);
        let nbx = ((span.x / bucket).ceil() as usize).clamp(1, 1024);
        let nby = ((span.y / bucket).ceil() as usize).clamp(1, 1024);
        let inv_bucket = 1.0 / bucket;
        let index = |v: f64, n: usize| ((v * inv_bucket).floor().max(0.0) as usize).min(n - 1);
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); nbx * nby];
        for (i, c) in centres.iter().enumerate() {
            let (x0, x1) = (index(c.x - r - lo.x, nbx), index(c.x + r - lo.x, nbx));
            let (y0, y1) = (index(c.y - r - lo.y, nby), index(c.y + r - lo.y, nby));
            for by in y0..=y1 {
                for bx in x0..=x1 {
                    lists[by * nbx + bx].push(i as u32);
                }
            }
        }
        let mut start = Vec::with_capacity(lists.len() + 1);
        let mut items = Vec::new();
        for l in &lists {
            start.push(items.len() as u32);
            items.extend_from_slice(l);
        }
        start.push(items.len() as u32);
        Self {
            origin: lo,
            inv_bucket,
            nbx,
            nby,
            start,
            items,
        }
    }

    /// The items whose circles may contain plate point (px, py); empty outside the grid.
    #[inline]
    fn at(&self, px: f64, py: f64) -> &[u32] {
        let bx = (px - self.origin.x) * self.inv_bucket;
        let by = (py - self.origin.y) * self.inv_bucket;
        let inside = (0.0..self.nbx as f64).contains(&bx) && (0.0..self.nby as f64).contains(&by);
        if !inside {
            return &[];
        }
        let b = by as usize * self.nbx + bx as usize;
        &self.items[self.start[b] as usize..self.start[b + 1] as usize]
    }
}

/// The tag plate in the camera, with a bucket grid over the tags for fast lookup.
struct PlateScene {
    plane: PlanePose,
    tags: Vec<SceneTag>,
    half: f64,
    /// Half side of the quiet-zone square.
    outer: f64,
    inv_cell: f64,
    border_start: usize,
    width_at_border: usize,
    total_width: usize,
    white: f64,
    buckets: Buckets,
}

impl PlateScene {
    fn new(
        pose: &Isometry3<f64>,
        layout: &BoardLayout,
        family: &TagFamily,
        o: &RenderOptions,
    ) -> Self {
        let half = layout.tag_size / 2.0;
        let outer = half + o.quiet_zone;
        let n = family.total_width;
        let tags: Vec<SceneTag> = layout
            .tags
            .iter()
            .map(|t| {
                let bm = family.bitmap(t.id).unwrap_or_default();
                let cells = (0..n * n)
                    .map(|k| {
                        let white = bm
                            .get(k / n)
                            .and_then(|r| r.get(k % n))
                            .copied()
                            .unwrap_or(false);
                        if white {
                            o.white
                        } else {
                            o.black
                        }
                    })
                    .collect();
                let (sin, cos) = t.theta.sin_cos();
                SceneTag {
                    x: t.x,
                    y: t.y,
                    cos,
                    sin,
                    cells,
                }
            })
            .collect();
        let centres: Vec<Vector2<f64>> = tags.iter().map(|t| Vector2::new(t.x, t.y)).collect();
        Self {
            plane: PlanePose::new(pose),
            tags,
            half,
            outer,
            inv_cell: family.width_at_border as f64 / layout.tag_size,
            border_start: (family.total_width - family.width_at_border) / 2,
            width_at_border: family.width_at_border,
            total_width: n,
            white: o.white,
            // A tag's circumscribed circle.
            buckets: Buckets::new(&centres, outer * std::f64::consts::SQRT_2),
        }
    }
}

impl Print for PlateScene {
    #[inline]
    fn sample(&self, xn: Vector2<f64>) -> Option<f64> {
        let (px, py) = self.plane.hit(xn)?;
        let mut quiet = false;
        for &ti in self.buckets.at(px, py) {
            let t = &self.tags[ti as usize];
            let (dx, dy) = (px - t.x, py - t.y);
            // Plate → tag-local is the inverse rotation R(−θ).
            let lx = t.cos * dx + t.sin * dy;
            let ly = -t.sin * dx + t.cos * dy;
            if lx.abs() < self.half && ly.abs() < self.half {
                let last = self.width_at_border - 1;
                let col =
                    (((lx + self.half) * self.inv_cell) as usize).min(last) + self.border_start;
                let row =
                    (((ly + self.half) * self.inv_cell) as usize).min(last) + self.border_start;
                return Some(t.cells[row * self.total_width + col]);
            }
            quiet |= lx.abs() < self.outer && ly.abs() < self.outer;
        }
        quiet.then_some(self.white)
    }
}

/// A keyline-marker plate in the camera.
struct MarkerScene {
    plane: PlanePose,
    markers: Vec<Vector2<f64>>,
    /// Squared radius of the black dot, and of dot and ring.
    dot2: f64,
    outer2: f64,
    black: f64,
    white: f64,
    buckets: Buckets,
}

impl MarkerScene {
    fn new(pose: &Isometry3<f64>, layout: &MarkerLayout, o: &RenderOptions) -> Self {
        let (dot, outer) = (layout.diameter / 2.0, layout.outer_radius());
        Self {
            plane: PlanePose::new(pose),
            markers: layout.markers.clone(),
            dot2: dot * dot,
            outer2: outer * outer,
            black: o.black,
            white: o.white,
            buckets: Buckets::new(&layout.markers, outer),
        }
    }
}

impl Print for MarkerScene {
    #[inline]
    fn sample(&self, xn: Vector2<f64>) -> Option<f64> {
        let (px, py) = self.plane.hit(xn)?;
        for &mi in self.buckets.at(px, py) {
            let m = &self.markers[mi as usize];
            let d2 = (px - m.x).powi(2) + (py - m.y).powi(2);
            if d2 < self.dot2 {
                return Some(self.black);
            }
            if d2 < self.outer2 {
                return Some(self.white);
            }
        }
        None
    }
}

/// Cubic Lagrange weights for nodes at −1, 0, 1, 2 evaluated at `f` in [0, 1).
#[inline]
fn cubic_weights(f: f64) -> [f64; 4] {
    let (fm1, fm2, fp1) = (f - 1.0, f - 2.0, f + 1.0);
    [
        -f * fm1 * fm2 / 6.0,
        fp1 * fm1 * fm2 / 2.0,
        -fp1 * f * fm2 / 2.0,
        fp1 * f * fm1 / 6.0,
    ]
}

/// The lens inverse on a coarse pixel grid, with the cells where cubic interpolation of it is
/// verified to be accurate to [`GRID_TOL_PX`].
struct RayGrid {
    /// Nodes per row; node i sits at u = −0.5 + GRID_PX·(i − 1).
    nx: usize,
    /// Normalised points at the nodes (NaN where the lens has no inverse), row-major.
    nodes: Vec<Vector2<f64>>,
    /// Per cell (ci, cj) with 1 ≤ ci ≤ nx − 3: may it be interpolated? Row-major with stride nx.
    ok: Vec<bool>,
    /// Cell count per axis.
    cells_x: usize,
    cells_y: usize,
}

impl RayGrid {
    fn new(lens: &dyn Lens, w: usize, h: usize) -> Self {
        let cells_x = (w as f64 / GRID_PX).ceil() as usize;
        let cells_y = (h as f64 / GRID_PX).ceil() as usize;
        let (nx, ny) = (cells_x + 3, cells_y + 3);
        let node_uv = |i: usize, j: usize| {
            Vector2::new(
                -0.5 + GRID_PX * (i as f64 - 1.0),
                -0.5 + GRID_PX * (j as f64 - 1.0),
            )
        };
        let mut nodes = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let xn = lens
                    .pixel_to_normalized(node_uv(i, j))
                    .filter(|p| p.x.is_finite() && p.y.is_finite());
                nodes.push(xn.unwrap_or_else(|| Vector2::repeat(f64::NAN)));
            }
        }
        let mut grid = Self {
            nx,
            nodes,
            ok: vec![false; nx * ny],
            cells_x,
            cells_y,
        };
        let wc = cubic_weights(0.5);
        for cj in 1..=cells_y {
            for ci in 1..=cells_x {
                let xn = grid.interpolate(ci, cj, &wc, &wc);
                let target = node_uv(ci, cj) + Vector2::repeat(GRID_PX / 2.0);
                let good = xn.x.is_finite()
                    && xn.y.is_finite()
                    && (lens.normalized_to_pixel(xn) - target).norm() < GRID_TOL_PX;
                grid.ok[cj * nx + ci] = good;
            }
        }
        grid
    }

    /// Cell index and weights along one axis for pixel coordinate `p`.
    #[inline]
    fn locate(p: f64, cells: usize) -> (usize, [f64; 4]) {
        let t = (p + 0.5) / GRID_PX + 1.0;
        let c = (t.floor().max(1.0) as usize).min(cells);
        (c, cubic_weights(t - c as f64))
    }

    /// The interpolated normalised point in cell (ci, cj) (NaN if a node is missing).
    #[inline]
    fn interpolate(&self, ci: usize, cj: usize, wx: &[f64; 4], wy: &[f64; 4]) -> Vector2<f64> {
        let mut acc = Vector2::zeros();
        for (ky, wyk) in wy.iter().enumerate() {
            let row = (cj + ky - 1) * self.nx + ci - 1;
            let mut r = Vector2::zeros();
            for (kx, wxk) in wx.iter().enumerate() {
                r += self.nodes[row + kx] * *wxk;
            }
            acc += r * *wyk;
        }
        acc
    }
}

/// The averaged reflectance of every pixel (row-major, w × h), before blur and sensor effects.
fn sample_image(
    lens: &dyn Lens,
    plate: &impl Print,
    background: &Background,
    w: usize,
    h: usize,
    s: usize,
) -> Vec<f64> {
    let grid = RayGrid::new(lens, w, h);
    let inv_s = 1.0 / s as f64;
    // Column sub-sample positions repeat on every row, so their cells and weights are computed once.
    let cols: Vec<(f64, usize, [f64; 4])> = (0..w * s)
        .map(|k| {
            let u = -0.5 + (k as f64 + 0.5) * inv_s;
            let (ci, wx) = RayGrid::locate(u, grid.cells_x);
            (u, ci, wx)
        })
        .collect();
    let mut out = vec![0.0; w * h];
    let mut print_sum = vec![0.0; w];
    let mut see_through = vec![0u32; w];
    let mut row_nodes = vec![Vector2::zeros(); grid.nx];
    let mut bg_row = vec![0.0; w];
    let background = BackgroundField::new(background, w, h);
    for v in 0..h {
        print_sum.fill(0.0);
        see_through.fill(0);
        for sj in 0..s {
            let vs = v as f64 - 0.5 + (sj as f64 + 0.5) * inv_s;
            let (cj, wy) = RayGrid::locate(vs, grid.cells_y);
            // Interpolating the node rows first makes each sample's interpolation a 4-point one.
            for (i, rn) in row_nodes.iter_mut().enumerate() {
                *rn = (0..4).fold(Vector2::zeros(), |a, k| {
                    a + grid.nodes[(cj + k - 1) * grid.nx + i] * wy[k]
                });
            }
            let ok_row = &grid.ok[cj * grid.nx..(cj + 1) * grid.nx];
            for (k, &(u, ci, wx)) in cols.iter().enumerate() {
                let xn = if ok_row[ci] {
                    row_nodes[ci - 1] * wx[0]
                        + row_nodes[ci] * wx[1]
                        + row_nodes[ci + 1] * wx[2]
                        + row_nodes[ci + 2] * wx[3]
                } else {
                    match lens.pixel_to_normalized(Vector2::new(u, vs)) {
                        Some(p) => p,
                        None => Vector2::repeat(f64::NAN),
                    }
                };
                let px = k / s;
                match plate.sample(xn) {
                    Some(r) => print_sum[px] += r,
                    None => see_through[px] += 1,
                }
            }
        }
        background.row(v, &mut bg_row);
        let norm = inv_s * inv_s;
        for (u, o) in out[v * w..(v + 1) * w].iter_mut().enumerate() {
            *o = (print_sum[u] + f64::from(see_through[u]) * bg_row[u]) * norm;
        }
    }
    out
}

/// A background evaluated row by row: a constant, or a sum of random plane waves split with
/// sin(a + b) = sin a·cos b + cos a·sin b into per-column and per-row tables, so a pixel costs a few
/// multiply-adds instead of trigonometric calls.
struct BackgroundField {
    mean: f64,
    /// contrast / RMS of the unscaled sum, per wave.
    scale: f64,
    /// Per wave: sin and cos of (kx·u + φ) for each column.
    col_sin: Vec<Vec<f64>>,
    col_cos: Vec<Vec<f64>>,
    /// Per wave: ky.
    ky: Vec<f64>,
    /// The texture's vertical shift (px).
    shift_v: f64,
}

impl BackgroundField {
    /// Number of plane waves in a texture.
    const WAVES: usize = 8;

    fn new(b: &Background, w: usize, _h: usize) -> Self {
        match *b {
            Background::Uniform(v) => Self {
                mean: v,
                scale: 0.0,
                col_sin: Vec::new(),
                col_cos: Vec::new(),
                ky: Vec::new(),
                shift_v: 0.0,
            },
            Background::Texture {
                seed,
                mean,
                contrast,
                scale_px,
                shift_px,
            } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let (mut col_sin, mut col_cos, mut ky) = (Vec::new(), Vec::new(), Vec::new());
                for _ in 0..Self::WAVES {
                    let dir: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                    // Half-periods spread over about a factor of 2 around scale_px.
                    let half_period = scale_px * rng.random_range(-0.7f64..0.7).exp();
                    let k = std::f64::consts::PI / half_period;
                    let phase: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                    let kx = k * dir.cos();
                    // The texture shown at u is the unshifted one at u − shift.
                    let at = |u: usize| kx * (u as f64 - shift_px.x) + phase;
                    col_sin.push((0..w).map(|u| at(u).sin()).collect());
                    col_cos.push((0..w).map(|u| at(u).cos()).collect());
                    ky.push(k * dir.sin());
                }
                Self {
                    mean,
                    // Each unit sinusoid has variance 1/2.
                    scale: contrast / (Self::WAVES as f64 / 2.0).sqrt(),
                    col_sin,
                    col_cos,
                    ky,
                    shift_v: shift_px.y,
                }
            }
        }
    }

    /// Fills `out` with row `v`'s reflectance, clamped to [0, 1].
    fn row(&self, v: usize, out: &mut [f64]) {
        out.fill(0.0);
        for ((cs, cc), ky) in self.col_sin.iter().zip(&self.col_cos).zip(&self.ky) {
            let (sv, cv) = (ky * (v as f64 - self.shift_v)).sin_cos();
            for ((o, s), c) in out.iter_mut().zip(cs).zip(cc) {
                *o += s * cv + c * sv;
            }
        }
        for o in out.iter_mut() {
            *o = (self.mean + self.scale * *o).clamp(0.0, 1.0);
        }
    }
}

/// Separable Gaussian blur with radius ⌈3.5σ⌉ and replicated edges.
fn gaussian_blur(img: &mut [f64], w: usize, h: usize, sigma: f64) {
    let r = (3.5 * sigma).ceil() as usize;
    let mut k: Vec<f64> = (0..=2 * r)
        .map(|i| {
            let d = i as f64 - r as f64;
            (-d * d / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let sum: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    let mut tmp = vec![0.0; w * h];
    // Horizontal pass into tmp, with a padded row so the inner loop has no edge tests.
    let mut pad = vec![0.0; w + 2 * r];
    for y in 0..h {
        let row = &img[y * w..(y + 1) * w];
        for (i, p) in pad.iter_mut().enumerate() {
            *p = row[i.saturating_sub(r).min(w - 1)];
        }
        for (x, t) in tmp[y * w..(y + 1) * w].iter_mut().enumerate() {
            *t = k
                .iter()
                .zip(&pad[x..x + 2 * r + 1])
                .map(|(a, b)| a * b)
                .sum();
        }
    }
    // Vertical pass back into img, row by row for cache-friendly access.
    for y in 0..h {
        let out = &mut img[y * w..(y + 1) * w];
        out.fill(0.0);
        for (i, kv) in k.iter().enumerate() {
            let yy = (y + i).saturating_sub(r).min(h - 1);
            for (o, t) in out.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                *o += kv * t;
            }
        }
    }
}

/// Reflectance to digital numbers: vignetting, gain and offset, clamped to [0, 255].
fn to_dn(img: &[f64], w: usize, h: usize, o: &RenderOptions) -> Vec<f64> {
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let r2_corner = (cx * cx + cy * cy).max(1.0);
    img.iter()
        .enumerate()
        .map(|(i, &v)| {
            let (dx, dy) = ((i % w) as f64 - cx, (i / w) as f64 - cy);
            let vig = (1.0 - o.vignetting * (dx * dx + dy * dy) / r2_corner).max(0.0);
            (o.gain * 255.0 * v * vig + o.offset_dn).clamp(0.0, 255.0)
        })
        .collect()
}

/// The pixel range [lo, hi] of a box of half-width `r` around `c`, clipped to 0..n.
fn clip_range(c: f64, r: f64, n: usize) -> Option<(usize, usize)> {
    let lo = (c - r).floor().max(0.0);
    let hi = (c + r).ceil().min(n as f64 - 1.0);
    (lo <= hi).then_some((lo as usize, hi as usize))
}

/// Adds a Gaussian glare blob (within 5σ, beyond which it is below 4e-6 of its peak).
fn add_glare(dn: &mut [f64], w: usize, h: usize, g: &Glare) {
    let r = 5.0 * g.sigma_px;
    let (Some((x0, x1)), Some((y0, y1))) = (
        clip_range(g.center_px.x, r, w),
        clip_range(g.center_px.y, r, h),
    ) else {
        return;
    };
    let inv = 1.0 / (2.0 * g.sigma_px * g.sigma_px);
    for y in y0..=y1 {
        let dy = y as f64 - g.center_px.y;
        for x in x0..=x1 {
            let dx = x as f64 - g.center_px.x;
            dn[y * w + x] += g.amplitude_dn * (-(dx * dx + dy * dy) * inv).exp();
        }
    }
}

/// Blends an elliptical blob over the image with an anti-aliased edge at least one pixel wide.
fn draw_occluder(dn: &mut [f64], w: usize, h: usize, o: &Occluder) {
    let edge = o.softness_px.max(1.0);
    let reach = o.radii_px.x.max(o.radii_px.y) + edge;
    let (Some((x0, x1)), Some((y0, y1))) = (
        clip_range(o.center_px.x, reach, w),
        clip_range(o.center_px.y, reach, h),
    ) else {
        return;
    };
    let (sin, cos) = o.angle_rad.sin_cos();
    let (a, b) = (o.radii_px.x, o.radii_px.y);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (dx, dy) = (x as f64 - o.center_px.x, y as f64 - o.center_px.y);
            let (ex, ey) = (cos * dx + sin * dy, -sin * dx + cos * dy);
            let k = ((ex / a).powi(2) + (ey / b).powi(2)).sqrt();
            // First-order signed distance to the ellipse: (k − 1)/|∇k|, exact on the axes.
            let grad = ((ex / (a * a)).powi(2) + (ey / (b * b)).powi(2)).sqrt();
            let dist = if grad * k > 1e-12 {
                (k - 1.0) * k / grad
            } else {
                -a.min(b)
            };
            let alpha = (0.5 - dist / edge).clamp(0.0, 1.0);
            let p = &mut dn[y * w + x];
            *p += alpha * (o.level_dn - *p);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on unexpected errors
mod tests {
    use super::*;
    use crate::test_data::shared_file as data;
    use nalgebra::{Translation3, UnitQuaternion};

    /// Pinhole + radial (k1, k2) distortion with a Newton inverse: enough to test the renderer without
    /// fingereye-sense's camera model.
    struct RadialLens {
        w: u32,
        h: u32,
        f: f64,
        c: Vector2<f64>,
        k1: f64,
        k2: f64,
    }

    impl Lens for RadialLens {
        fn width(&self) -> u32 {
            self.w
        }
        fn height(&self) -> u32 {
            self.h
        }
        fn normalized_to_pixel(&self, xn: Vector2<f64>) -> Vector2<f64> {
            let r2 = xn.norm_squared();
            xn * (self.f * (1.0 + self.k1 * r2 + self.k2 * r2 * r2)) + self.c
        }
        fn pixel_to_normalized(&self, uv: Vector2<f64>) -> Option<Vector2<f64>> {
            let xd = (uv - self.c) / self.f;
            let rd = xd.norm();
            if rd == 0.0 {
                return Some(xd);
            }
            // Solve r·(1 + k1 r² + k2 r⁴) = rd for the undistorted radius r.
            let mut r = rd;
            for _ in 0..30 {
                let r2 = r * r;
                let g = r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd;
                let dg = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
                if dg <= 0.0 {
                    return None;
                }
                let step = g / dg;
                r -= step;
                if step.abs() < 1e-16 {
                    break;
                }
            }
            Some(xd * (r / rd))
        }
    }

    fn gt_lens() -> RadialLens {
        RadialLens {
            w: 640,
            h: 480,
            f: 190.0,
            c: Vector2::new(319.5, 239.5),
            k1: -0.15,
            k2: 0.03,
        }
    }

    fn pose_from(rvec: &serde_json::Value, tvec_mm: &serde_json::Value) -> Isometry3<f64> {
        let r: Vec<f64> = serde_json::from_value(rvec.clone()).unwrap();
        let t: Vec<f64> = serde_json::from_value(tvec_mm.clone()).unwrap();
        Isometry3::from_parts(
            Translation3::new(t[0] * 1e-3, t[1] * 1e-3, t[2] * 1e-3),
            UnitQuaternion::from_scaled_axis(Vector3::new(r[0], r[1], r[2])),
        )
    }

    /// A plate 10 mm in front of the camera, slightly tilted.
    fn default_pose() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.0002, 0.0008, 0.0099),
            UnitQuaternion::from_scaled_axis(Vector3::new(-0.06, 0.015, -0.02)),
        )
    }

    fn gt() -> Option<(serde_json::Value, BoardLayout)> {
        let (g, l) = (data("gt.json")?, data("layout.toml")?);
        let gt = serde_json::from_str(&std::fs::read_to_string(g).unwrap()).unwrap();
        Some((gt, BoardLayout::load(&l).unwrap()))
    }

    #[test]
    fn project_corners_reproduces_ground_truth() {
        let Some((gt, layout)) = gt() else {
            return;
        };
        let lens = gt_lens();
        let mut worst = 0.0f64;
        for f in gt["frames"].as_array().unwrap() {
            let pose = pose_from(&f["rvec"], &f["tvec"]);
            let got = project_corners(&lens, &pose, &layout);
            assert_eq!(got.len(), 35);
            for (id, px, inside) in &got {
                let want = &f["corners"][*id as usize];
                for (k, p) in px.iter().enumerate() {
                    let w =
                        Vector2::new(want[k][0].as_f64().unwrap(), want[k][1].as_f64().unwrap());
                    worst = worst.max((p - w).abs().max());
                }
                assert_eq!(*inside, f["in_image"][*id as usize].as_bool().unwrap());
            }
        }
        // gt.json stores corners with 5 decimals, so 5e-6 px is the rounding floor.
        println!("project_corners vs gt.json, all 50 frames: max |error| {worst:.2e} px");
        assert!(worst < 5.1e-6, "{worst}");
    }

    #[test]
    fn black_border_is_dark_and_quiet_zone_bright() {
        let family = TagFamily::tag25h9();
        let (layout, pose) = match gt() {
            Some((gt, l)) => (
                l,
                pose_from(&gt["frames"][0]["rvec"], &gt["frames"][0]["tvec"]),
            ),
            None => (BoardLayout::fingereye_default(), default_pose()),
        };
        let lens = gt_lens();
        let opts = RenderOptions::default();
        let img = render_plate(&lens, &pose, &layout, &family, &opts).unwrap();
        let h = layout.tag_size / 2.0;
        let cell = layout.tag_size / 7.0;
        let pixel_at = |tag: usize, local: Vector2<f64>| {
            let p = layout.local_to_plate(&layout.tags[tag], local);
            let c = pose * Point3::new(p.x, p.y, 0.0);
            let uv = lens.normalized_to_pixel(Vector2::new(c.x / c.z, c.y / c.z));
            img.get_pixel(uv.x.round() as u32, uv.y.round() as u32)[0]
        };
        for tag in [0, 17, 34] {
            // Middle of the left and top border cells, and the middle of the quiet band beside them.
            let dark = [
                Vector2::new(-h + cell / 2.0, 0.0),
                Vector2::new(0.0, -h + cell / 2.0),
            ];
            let bright = [
                Vector2::new(-h - opts.quiet_zone / 2.0, 0.0),
                Vector2::new(0.0, h + opts.quiet_zone / 2.0),
            ];
            for d in dark {
                assert!(
                    pixel_at(tag, d) < 60,
                    "tag {tag} border {}",
                    pixel_at(tag, d)
                );
            }
            for b in bright {
                assert!(
                    pixel_at(tag, b) > 180,
                    "tag {tag} quiet {}",
                    pixel_at(tag, b)
                );
            }
        }
    }

    #[test]
    fn same_seed_same_image_other_seed_other_noise() {
        let family = TagFamily::tag25h9();
        let layout = BoardLayout::fingereye_default();
        let lens = RadialLens {
            w: 160,
            h: 120,
            f: 60.0,
            c: Vector2::new(79.5, 59.5),
            k1: -0.15,
            k2: 0.03,
        };
        let opts = RenderOptions {
            supersample: 2,
            seed: 5,
            ..RenderOptions::default()
        };
        let a = render_plate(&lens, &default_pose(), &layout, &family, &opts).unwrap();
        let b = render_plate(&lens, &default_pose(), &layout, &family, &opts).unwrap();
        assert_eq!(a, b);
        let c = render_plate(
            &lens,
            &default_pose(),
            &layout,
            &family,
            &RenderOptions {
                seed: 6,
                ..opts.clone()
            },
        )
        .unwrap();
        let differ = a.pixels().zip(c.pixels()).filter(|(p, q)| p != q).count();
        assert!(differ > a.len() / 2, "{differ}");
        let mean_diff: f64 = a
            .pixels()
            .zip(c.pixels())
            .map(|(p, q)| (f64::from(p[0]) - f64::from(q[0])).abs())
            .sum::<f64>()
            / a.len() as f64;
        // Only the noise differs (σ ≈ 7–11 DN per image at these levels), not the scene.
        assert!(mean_diff < 20.0, "{mean_diff}");
    }

    #[test]
    fn fronto_parallel_one_pixel_per_cell_reproduces_bitmaps() {
        let family = TagFamily::tag25h9();
        // 1 mm cells seen at 0.1 m by f = 100 px: 1 px per cell; cell centres land on pixel centres.
        let lens = RadialLens {
            w: 64,
            h: 24,
            f: 100.0,
            c: Vector2::new(10.0, 10.0),
            k1: 0.0,
            k2: 0.0,
        };
        let layout = BoardLayout {
            family: "tag25h9".to_owned(),
            tag_size: 7e-3,
            tags: vec![
                crate::layout::TagPlacement {
                    id: 0,
                    x: 0.0,
                    y: 0.0,
                    theta: 0.0,
                },
                crate::layout::TagPlacement {
                    id: 21,
                    x: 0.02,
                    y: 0.0,
                    theta: std::f64::consts::FRAC_PI_2,
                },
                crate::layout::TagPlacement {
                    id: 34,
                    x: 0.04,
                    y: 0.0,
                    theta: std::f64::consts::PI,
                },
            ],
        };
        let pose = Isometry3::translation(0.0, 0.0, 0.1);
        let opts = RenderOptions {
            quiet_zone: 1e-3,
            black: 0.0,
            white: 1.0,
            background: Background::Uniform(0.5),
            blur_sigma_px: 0.0,
            read_noise_dn: 0.0,
            shot_noise: 0.0,
            ..RenderOptions::default()
        };
        let img = render_plate(&lens, &pose, &layout, &family, &opts).unwrap();
        for (k, t) in layout.tags.iter().enumerate() {
            let bm = family.bitmap(t.id).unwrap();
            // Tag k's bitmap cell (0, 0) is at pixel (6 + 20k, 6) before rotation.
            let read =
                |r: usize, c: usize| img.get_pixel(6 + 20 * k as u32 + c as u32, 6 + r as u32)[0];
            for r in 0..9 {
                for c in 0..9 {
                    let v = read(r, c);
                    assert!(v == 0 || v == 255, "tag {} pixel {r},{c} = {v}", t.id);
                }
            }
            let code = family.code_from_bitmap(|r, c| read(r, c) == 255);
            let d = family.decode(code, 0).unwrap();
            // θ = kπ/2 shows the bitmap turned k quarter turns clockwise (y down).
            assert_eq!((d.id, d.rotation as usize), (t.id, k), "tag {}", t.id);
            // Pixel-exact: the image is the bitmap turned k times (new[r][c] = old[N−1−c][r]).
            let mut want = bm;
            for _ in 0..k {
                let old = want.clone();
                for (r, row) in want.iter_mut().enumerate() {
                    for (c, cell) in row.iter_mut().enumerate() {
                        *cell = old[8 - c][r];
                    }
                }
            }
            for (r, row) in want.iter().enumerate() {
                for (c, &white) in row.iter().enumerate() {
                    assert_eq!(read(r, c) == 255, white, "tag {} cell {r},{c}", t.id);
                }
            }
        }
        // Outside the quiet zones the background shows.
        assert_eq!(img.get_pixel(0, 0)[0], 128);
    }

    #[test]
    fn interpolated_rays_are_within_1e4_px() {
        let lens = gt_lens();
        let grid = RayGrid::new(&lens, 640, 480);
        let total = grid.cells_x * grid.cells_y;
        let ok = (1..=grid.cells_y)
            .flat_map(|j| (1..=grid.cells_x).map(move |i| (i, j)))
            .filter(|&(i, j)| grid.ok[j * grid.nx + i])
            .count();
        println!("ray grid: {ok} of {total} cells interpolated");
        assert!(ok * 10 > total * 9);
        let mut worst = 0.0f64;
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..200_000 {
            let uv = Vector2::new(rng.random_range(-0.5..639.5), rng.random_range(-0.5..479.5));
            let (ci, wx) = RayGrid::locate(uv.x, grid.cells_x);
            let (cj, wy) = RayGrid::locate(uv.y, grid.cells_y);
            if grid.ok[cj * grid.nx + ci] {
                let xn = grid.interpolate(ci, cj, &wx, &wy);
                worst = worst.max((lens.normalized_to_pixel(xn) - uv).norm());
            }
        }
        println!("ray grid: worst interpolation error {worst:.2e} px");
        assert!(worst < 1e-4, "{worst}");
    }

    #[test]
    fn renders_like_the_shared_frames() {
        // Our renderer against the independent one that made the shared frames: inside the tags the
        // two images must agree closely (the backgrounds differ by design).
        let Some((gt, layout)) = gt() else {
            return;
        };
        let Some(png) = data("f000_clean.png") else {
            return;
        };
        let theirs = image::open(png).unwrap().to_luma8();
        let f = &gt["frames"][0];
        let cond = &f["cond"];
        let pose = pose_from(&f["rvec"], &f["tvec"]);
        let lens = gt_lens();
        let opts = RenderOptions {
            gain: cond["gain"].as_f64().unwrap(),
            vignetting: cond["vignette"].as_f64().unwrap(),
            blur_sigma_px: cond["blur"].as_f64().unwrap(),
            ..RenderOptions::default()
        };
        let ours = render_plate(&lens, &pose, &layout, &TagFamily::tag25h9(), &opts).unwrap();
        let (mut n, mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for (_, c, _) in project_corners(&lens, &pose, &layout) {
            // Pixels well inside the quad (shrunk towards its centre) are print on both images.
            let centre = (c[0] + c[1] + c[2] + c[3]) / 4.0;
            let lo = c.iter().fold(Vector2::repeat(f64::MAX), |a, p| a.inf(p));
            let hi = c.iter().fold(Vector2::repeat(f64::MIN), |a, p| a.sup(p));
            for v in lo.y as u32..=hi.y as u32 {
                for u in lo.x as u32..=hi.x as u32 {
                    let p = Vector2::new(f64::from(u), f64::from(v));
                    let q = centre + (p - centre) / 0.8;
                    if !point_in_quad(q, &c) {
                        continue;
                    }
                    let (a, b) = (
                        f64::from(ours.get_pixel(u, v)[0]),
                        f64::from(theirs.get_pixel(u, v)[0]),
                    );
                    n += 1.0;
                    sa += a;
                    sb += b;
                    saa += a * a;
                    sbb += b * b;
                    sab += a * b;
                }
            }
        }
        let cov = sab / n - sa / n * sb / n;
        let corr = cov / ((saa / n - (sa / n).powi(2)) * (sbb / n - (sb / n).powi(2))).sqrt();
        println!("correlation with f000_clean.png inside the tags: {corr:.4} over {n} px");
        assert!(corr > 0.9, "{corr}");
    }

    fn point_in_quad(p: Vector2<f64>, c: &[Vector2<f64>; 4]) -> bool {
        let mut sign = 0.0;
        for k in 0..4 {
            let (a, b) = (c[k], c[(k + 1) % 4]);
            let cross = (b - a).perp(&(p - a));
            if cross * sign < 0.0 {
                return false;
            }
            if cross != 0.0 {
                sign = cross;
            }
        }
        true
    }

    #[test]
    fn glare_and_occluders_change_the_image_where_placed() {
        let family = TagFamily::tag25h9();
        let layout = BoardLayout::fingereye_default();
        let lens = gt_lens();
        let base = RenderOptions {
            supersample: 1,
            read_noise_dn: 0.0,
            shot_noise: 0.0,
            ..RenderOptions::default()
        };
        let plain = render_plate(&lens, &default_pose(), &layout, &family, &base).unwrap();
        let opts = RenderOptions {
            glare: vec![Glare {
                center_px: Vector2::new(100.0, 100.0),
                sigma_px: 10.0,
                amplitude_dn: 80.0,
            }],
            occluders: vec![Occluder {
                center_px: Vector2::new(400.0, 300.0),
                radii_px: Vector2::new(40.0, 20.0),
                angle_rad: 0.3,
                level_dn: 30.0,
                softness_px: 3.0,
            }],
            ..base.clone()
        };
        let img = render_plate(&lens, &default_pose(), &layout, &family, &opts).unwrap();
        assert_eq!(img.get_pixel(400, 300)[0], 30);
        assert!(img.get_pixel(100, 100)[0] >= plain.get_pixel(100, 100)[0].saturating_add(75));
        assert_eq!(img.get_pixel(600, 40), plain.get_pixel(600, 40));
    }

    #[test]
    fn bad_options_name_the_field() {
        let family = TagFamily::tag25h9();
        let layout = BoardLayout::fingereye_default();
        let lens = gt_lens();
        let cases = [
            (
                RenderOptions {
                    supersample: 0,
                    ..Default::default()
                },
                "opts.supersample",
            ),
            (
                RenderOptions {
                    white: 1.5,
                    ..Default::default()
                },
                "opts.white",
            ),
            (
                RenderOptions {
                    blur_sigma_px: f64::NAN,
                    ..Default::default()
                },
                "opts.blur_sigma_px",
            ),
            (
                RenderOptions {
                    glare: vec![Glare {
                        center_px: Vector2::zeros(),
                        sigma_px: 0.0,
                        amplitude_dn: 1.0,
                    }],
                    ..Default::default()
                },
                "opts.glare[0].sigma_px",
            ),
        ];
        for (o, field) in cases {
            let e = render_plate(&lens, &default_pose(), &layout, &family, &o)
                .unwrap_err()
                .to_string();
            assert!(e.contains(field), "{e}");
        }
        let mut bad = layout.clone();
        bad.tags[3].id = 99;
        let e = render_plate(
            &lens,
            &default_pose(),
            &bad,
            &family,
            &RenderOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("tags[3].id"), "{e}");
    }

    #[test]
    fn poses_that_miss_the_plate_render_background_only() {
        let family = TagFamily::tag25h9();
        let layout = BoardLayout::fingereye_default();
        let lens = gt_lens();
        let opts = RenderOptions {
            supersample: 1,
            background: Background::Uniform(0.25),
            blur_sigma_px: 0.0,
            read_noise_dn: 0.0,
            shot_noise: 0.0,
            ..RenderOptions::default()
        };
        // Plate behind the camera, and a plate seen edge-on from within its plane.
        for (k, pose) in [
            Isometry3::translation(0.0, 0.0, -0.01),
            Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 0.01),
                UnitQuaternion::from_scaled_axis(Vector3::new(
                    std::f64::consts::FRAC_PI_2,
                    0.0,
                    0.0,
                )),
            ),
        ]
        .into_iter()
        .enumerate()
        {
            let img = render_plate(&lens, &pose, &layout, &family, &opts).unwrap();
            assert!(img.pixels().all(|p| p[0] == 64));
            // Edge-on, the corners project onto one image line: degenerate but in the image.
            if k == 0 {
                assert!(project_corners(&lens, &pose, &layout)
                    .iter()
                    .all(|(_, _, inside)| !inside));
            }
        }
    }

    #[test]
    fn a_shifted_texture_is_the_same_texture_moved() {
        let (family, layout, lens) = (
            TagFamily::tag25h9(),
            BoardLayout::fingereye_default(),
            gt_lens(),
        );
        let texture = |shift: Vector2<f64>| RenderOptions {
            supersample: 1,
            background: Background::Texture {
                seed: 5,
                mean: 0.4,
                contrast: 0.2,
                scale_px: 30.0,
                shift_px: shift,
            },
            blur_sigma_px: 0.0,
            read_noise_dn: 0.0,
            shot_noise: 0.0,
            ..RenderOptions::default()
        };
        // Plate behind the camera: only the background is seen.
        let away = Isometry3::translation(0.0, 0.0, -0.01);
        let still =
            render_plate(&lens, &away, &layout, &family, &texture(Vector2::zeros())).unwrap();
        let moved = render_plate(
            &lens,
            &away,
            &layout,
            &family,
            &texture(Vector2::new(7.0, -4.0)),
        )
        .unwrap();
        assert_ne!(still, moved);
        for v in 4..480 {
            for u in 0..633 {
                assert_eq!(
                    still.get_pixel(u, v),
                    moved.get_pixel(u + 7, v - 4),
                    "({u}, {v})"
                );
            }
        }
        let bad = RenderOptions {
            background: Background::Texture {
                seed: 5,
                mean: 0.4,
                contrast: 0.2,
                scale_px: 30.0,
                shift_px: Vector2::new(f64::NAN, 0.0),
            },
            ..RenderOptions::default()
        };
        let e = render_plate(&lens, &away, &layout, &family, &bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("background.shift_px"), "{e}");
    }

    #[test]
    fn markers_render_as_dark_dots_in_bright_rings_where_projected() {
        use crate::markers::{project_markers, MarkerLayout};
        let layout = MarkerLayout::keyline_default();
        let lens = gt_lens();
        let pose = default_pose();
        let opts = RenderOptions {
            background: Background::Uniform(0.5),
            blur_sigma_px: 0.0,
            read_noise_dn: 0.0,
            shot_noise: 0.0,
            ..RenderOptions::default()
        };
        let img = render_markers(&lens, &pose, &layout, &opts).unwrap();
        let (black, white, grey) = (
            (0.08f64 * 255.0).round() as u8,
            (0.92f64 * 255.0).round() as u8,
            (0.5f64 * 255.0).round() as u8,
        );
        // Where the dot, the ring and the clear plate between markers project (from the layout and
        // the lens, not from the renderer), the image shows the dot's black, the ring's white and
        // the background.
        let at = |p: Vector2<f64>| img.get_pixel(p.x.round() as u32, p.y.round() as u32)[0];
        let offset = |m: Vector2<f64>, dx: f64| {
            let shifted = MarkerLayout {
                markers: vec![m + Vector2::new(dx, 0.0); 4],
                ..layout.clone()
            };
            project_markers(&lens, &pose, &shifted)[0].0
        };
        let mut seen = 0;
        for (m, (centre, inside)) in layout
            .markers
            .iter()
            .zip(project_markers(&lens, &pose, &layout))
        {
            if !inside {
                continue;
            }
            seen += 1;
            assert_eq!(at(centre), black, "dot at {centre}");
            let ring = layout.diameter / 2.0 + layout.ring / 2.0;
            assert_eq!(at(offset(*m, ring)), white, "ring of the dot at {centre}");
            // Half the pitch away lies clear plate.
            assert_eq!(at(offset(*m, 1.75e-3)), grey, "between markers at {centre}");
        }
        assert!(seen >= 30, "{seen} markers in view");
        let mut bad = layout.clone();
        bad.markers.truncate(3);
        let e = render_markers(&lens, &pose, &bad, &opts)
            .unwrap_err()
            .to_string();
        assert!(e.contains("at least 4"), "{e}");
    }

    #[test]
    fn noise_has_the_configured_variance_and_follows_its_seed() {
        // (Its speed is measured by `fingereye bench render`, not here.)
        let family = TagFamily::tag25h9();
        let layout = BoardLayout::fingereye_default();
        let lens = gt_lens();
        let pose = default_pose();
        let noisy = RenderOptions::default();
        let clean = RenderOptions {
            read_noise_dn: 0.0,
            shot_noise: 0.0,
            ..noisy.clone()
        };
        let render = |o: &RenderOptions| render_plate(&lens, &pose, &layout, &family, o).unwrap();
        let (a, b) = (render(&noisy), render(&noisy));
        assert_eq!(a, b, "the same seed must give the same image");
        let other = render(&RenderOptions {
            seed: noisy.seed + 1,
            ..noisy.clone()
        });
        assert_ne!(a, other, "another seed must give other noise");
        // The known answer: per pixel, noisy − clean has variance read² + shot·DN plus two
        // roundings to integers (1/12 each). Pixels near 0 or 255 are left out (clipping).
        let c = render(&clean);
        let (mut seen, mut expected, mut n) = (0.0, 0.0, 0usize);
        for (&x, &y) in a.as_raw().iter().zip(c.as_raw()) {
            if !(20..=235).contains(&y) {
                continue;
            }
            let d = f64::from(x) - f64::from(y);
            seen += d * d;
            expected += noisy.read_noise_dn.powi(2) + noisy.shot_noise * f64::from(y) + 1.0 / 6.0;
            n += 1;
        }
        assert!(n > 100_000, "{n} unclipped pixels");
        // Over > 1e5 pixels the sample variance is within about 1 % of the true one.
        let ratio = seen / expected;
        assert!(
            (0.95..1.05).contains(&ratio),
            "noise variance {ratio:.4}× the model's"
        );
    }
}
