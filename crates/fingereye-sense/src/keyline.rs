//! The TacThru-style keyline-marker pipeline the paper compares AprilTags with (appendix: comparison
//! with GelSight and keyline tracking), as a baseline behind [`PlateEstimator`].
//!
//! The plate carries identical black dots in white rings ([`fingereye_tags::MarkerLayout`]). Per frame:
//! 1. **blob detection**: a pixel is dark when it is below its local mean (a box of
//!    `window_px` around it, from an integral image) by `relative_contrast` of that mean and at least
//!    `min_contrast_dn`; dark pixels are grouped into 4-connected blobs, kept when their area and their
//!    fill of the bounding box look like a dot, and located by their grey-level centroid between the
//!    dot's and the ring's brightness;
//! 2. **nearest-neighbour association**: each marker takes the blob nearest its position in the
//!    previous frame, within `gate_px`; when two markers claim one blob the nearer keeps it. Markers
//!    without a previous position (the first frame, or lost ones) are looked for where the last pose
//!    (at first the caller's nominal pose) projects them;
//! 3. **temporal filtering**: each marker's position is exponentially smoothed,
//!    p ← α·blob + (1 − α)·p, α = `smoothing`;
//! 4. **pose**: the robust planar PnP of [`crate::pnp`] on the smoothed marker centres (each marker a
//!    correspondence group of one point, so that outlier rejection drops single markers), from the last
//!    pose.
//!
//! Markers carry no identity, so what a blob is rests on the association alone: a deformation that moves
//! markers by more than half their spacing between frames, or a blob that appears near a marker (a
//! shadow, the background), can swap them.

use image::GrayImage;
use nalgebra::{Isometry3, Point3, Vector2, Vector3};

use crate::baseline::{deformation_of, tare_reference, PlateEstimator};
use crate::camera::CameraModel;
use crate::deformation::{Deformation, TareReference};
use crate::error::SenseError;
use crate::pnp::{PnpConfig, PnpSolver, PoseEstimate, TagCorrespondence};
use fingereye_tags::MarkerLayout;

/// Settings of [`KeylineTracker`]; the defaults suit the built-in marker plate seen by the simulated
/// tip camera at about 10 mm (dots about 20 px across, 60 px apart).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeylineConfig {
    /// Half side of the box the local mean is taken over (px, default 24: about a marker's outer
    /// diameter, so the box holds dot, ring and some background).
    pub window_px: usize,
    /// A dark pixel is below its local mean by this fraction of the mean (default 0.25).
    pub relative_contrast: f64,
    /// ... and by at least this much (DN, default 5).
    pub min_contrast_dn: f64,
    /// Smallest and largest blob area kept (px², defaults 30 and 2,000).
    pub min_area_px: usize,
    /// See `min_area_px`.
    pub max_area_px: usize,
    /// Smallest fraction of its bounding box a blob fills (a disc fills π/4; default 0.55).
    pub min_fill: f64,
    /// Largest bounding-box aspect ratio of a blob (default 2.5).
    pub max_aspect: f64,
    /// Nearest-neighbour gate: a marker takes no blob farther than this from its previous position
    /// (px, default 20: a third of the built-in plate's marker spacing in the image).
    pub gate_px: f64,
    /// α of the exponential filter on marker positions, in (0, 1]; 1 filters nothing (default 0.7).
    pub smoothing: f64,
    /// Fewest associated markers for a pose (default 8).
    pub min_markers: usize,
    /// The pose solver (its `min_tags` is replaced by `min_markers`).
    pub pnp: PnpConfig,
}

impl Default for KeylineConfig {
    fn default() -> Self {
        Self {
            window_px: 24,
            relative_contrast: 0.25,
            min_contrast_dn: 5.0,
            min_area_px: 30,
            max_area_px: 2000,
            min_fill: 0.55,
            max_aspect: 2.5,
            gate_px: 20.0,
            smoothing: 0.7,
            min_markers: 8,
            pnp: PnpConfig::default(),
        }
    }
}

impl KeylineConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), SenseError> {
        let check = |ok: bool, field, value: f64, rule| {
            if ok {
                Ok(())
            } else {
                Err(SenseError::config(field, value, rule))
            }
        };
        check(
            (1..=256).contains(&self.window_px),
            "keyline.window_px",
            self.window_px as f64,
            "must be 1 to 256 px",
        )?;
        check(
            self.relative_contrast.is_finite() && (0.0..1.0).contains(&self.relative_contrast),
            "keyline.relative_contrast",
            self.relative_contrast,
            "must be in [0, 1)",
        )?;
        check(
            self.min_contrast_dn.is_finite() && self.min_contrast_dn >= 0.0,
            "keyline.min_contrast_dn",
            self.min_contrast_dn,
            "must be finite and ≥ 0",
        )?;
        check(
            self.min_area_px >= 1 && self.min_area_px <= self.max_area_px,
            "keyline.min_area_px",
            self.min_area_px as f64,
            "must be ≥ 1 and ≤ max_area_px",
        )?;
        check(
            self.min_fill.is_finite() && (0.0..=1.0).contains(&self.min_fill),
            "keyline.min_fill",
            self.min_fill,
            "must be in [0, 1]",
        )?;
        check(
            self.max_aspect.is_finite() && self.max_aspect >= 1.0,
            "keyline.max_aspect",
            self.max_aspect,
            "must be ≥ 1",
        )?;
        check(
            self.gate_px.is_finite() && self.gate_px > 0.0,
            "keyline.gate_px",
            self.gate_px,
            "must be positive",
        )?;
        check(
            self.smoothing.is_finite() && self.smoothing > 0.0 && self.smoothing <= 1.0,
            "keyline.smoothing",
            self.smoothing,
            "must be in (0, 1]",
        )?;
        check(
            self.min_markers >= 4,
            "keyline.min_markers",
            self.min_markers as f64,
            "must be ≥ 4",
        )?;
        self.pnp.validate()?;
        Ok(())
    }
}

/// A dot found in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blob {
    /// Grey-level centroid (px, OpenCV convention).
    pub centre: Vector2<f64>,
    /// Pixel count.
    pub area: usize,
}

/// Dark-blob detection with its buffers kept between frames.
#[derive(Clone, Debug, Default)]
struct BlobDetector {
    integral: Vec<u64>,
    /// Per pixel: whether it is dark against its local mean.
    dark: Vec<bool>,
    visited: Vec<bool>,
    stack: Vec<u32>,
}

impl BlobDetector {
    /// The dots of `image` into `out` (cleared first).
    fn detect(&mut self, image: &GrayImage, cfg: &KeylineConfig, out: &mut Vec<Blob>) {
        out.clear();
        let (w, h) = (image.width() as usize, image.height() as usize);
        let px = image.as_raw();
        let stride = w + 1;
        self.integral.clear();
        self.integral.resize(stride * (h + 1), 0);
        for y in 0..h {
            let mut row = 0u64;
            for x in 0..w {
                row += u64::from(px[y * w + x]);
                self.integral[(y + 1) * stride + x + 1] = self.integral[y * stride + x + 1] + row;
            }
        }
        self.dark.clear();
        self.dark.resize(w * h, false);
        let r = cfg.window_px;
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                let sum = self.integral[y1 * stride + x1] + self.integral[y0 * stride + x0]
                    - self.integral[y0 * stride + x1]
                    - self.integral[y1 * stride + x0];
                let mean = sum as f64 / ((y1 - y0) * (x1 - x0)) as f64;
                let below = mean - f64::from(px[y * w + x]);
                self.dark[y * w + x] =
                    below > (cfg.relative_contrast * mean).max(cfg.min_contrast_dn);
            }
        }
        self.visited.clear();
        self.visited.resize(w * h, false);
        for start in 0..w * h {
            if self.visited[start] || !self.dark[start] {
                continue;
            }
            self.visited[start] = true;
            self.stack.clear();
            self.stack.push(start as u32);
            let (mut area, mut sx, mut sy) = (0usize, 0.0f64, 0.0f64);
            let (mut xmin, mut xmax, mut ymin, mut ymax) = (usize::MAX, 0, usize::MAX, 0);
            while let Some(i) = self.stack.pop() {
                let i = i as usize;
                let (x, y) = (i % w, i / w);
                area += 1;
                sx += x as f64;
                sy += y as f64;
                (xmin, xmax, ymin, ymax) = (xmin.min(x), xmax.max(x), ymin.min(y), ymax.max(y));
                let mut visit = |j: usize| {
                    if !self.visited[j] && self.dark[j] {
                        self.visited[j] = true;
                        self.stack.push(j as u32);
                    }
                };
                if x > 0 {
                    visit(i - 1);
                }
                if x + 1 < w {
                    visit(i + 1);
                }
                if y > 0 {
                    visit(i - w);
                }
                if y + 1 < h {
                    visit(i + w);
                }
            }
            let (bw, bh) = ((xmax - xmin + 1) as f64, (ymax - ymin + 1) as f64);
            let fill = area as f64 / (bw * bh);
            let aspect = bw.max(bh) / bw.min(bh);
            let touches_edge = xmin == 0 || ymin == 0 || xmax + 1 == w || ymax + 1 == h;
            if (cfg.min_area_px..=cfg.max_area_px).contains(&area)
                && fill >= cfg.min_fill
                && aspect <= cfg.max_aspect
                && !touches_edge
            {
                let centre = Vector2::new(sx / area as f64, sy / area as f64);
                let radius = (area as f64 / std::f64::consts::PI).sqrt();
                if let Some(centre) = grey_centroid(image, centre, radius) {
                    out.push(Blob { centre, area });
                }
            }
        }
    }
}

/// The sub-pixel centre of a dark dot in a bright ring, from its thresholded centre and radius: the
/// centroid of each pixel's darkness between the dot's level (mean inside `radius` − 2 px) and the
/// ring's (mean between `radius` + 1.5 and + 3 px), clamped to [0, 1], within `radius` + 3 px. Unlike
/// the thresholded centroid it does not move with the background's brightness around the marker (the
/// ring is at least 3 px wide in the image); `None` if the window leaves the image or shows no
/// contrast.
fn grey_centroid(image: &GrayImage, centre: Vector2<f64>, radius: f64) -> Option<Vector2<f64>> {
    let outer = radius + 3.0;
    let (x0, y0) = ((centre.x - outer).floor(), (centre.y - outer).floor());
    let (x1, y1) = ((centre.x + outer).ceil(), (centre.y + outer).ceil());
    if x0 < 0.0 || y0 < 0.0 || x1 >= f64::from(image.width()) || y1 >= f64::from(image.height()) {
        return None;
    }
    let window = || {
        (y0 as u32..=y1 as u32).flat_map(move |y| {
            (x0 as u32..=x1 as u32).map(move |x| {
                let d = (Vector2::new(f64::from(x), f64::from(y)) - centre).norm();
                (x, y, d, f64::from(image.get_pixel(x, y)[0]))
            })
        })
    };
    let mean = |lo: f64, hi: f64| {
        let (n, sum) = window()
            .filter(|&(_, _, d, _)| d >= lo && d < hi)
            .fold((0usize, 0.0), |(n, s), (_, _, _, v)| (n + 1, s + v));
        (n > 0).then(|| sum / n as f64)
    };
    let dot = mean(0.0, (radius - 2.0).max(1.0))?;
    let ring = mean(radius + 1.5, outer)?;
    if ring - dot < 1.0 {
        return None;
    }
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for (x, y, d, v) in window() {
        if d < outer {
            let w = ((ring - v) / (ring - dot)).clamp(0.0, 1.0);
            sw += w;
            sx += w * f64::from(x);
            sy += w * f64::from(y);
        }
    }
    (sw > 0.0).then(|| Vector2::new(sx / sw, sy / sw))
}

/// The keyline-marker baseline: blobs, nearest-neighbour association, temporal filtering, pose.
pub struct KeylineTracker {
    camera: CameraModel,
    layout: MarkerLayout,
    cfg: KeylineConfig,
    /// Where the plate is expected before anything is tracked (its design pose): the first frame's
    /// markers are identified by projecting the layout there.
    nominal: Isometry3<f64>,
    solver: PnpSolver,
    detector: BlobDetector,
    blobs: Vec<Blob>,
    /// Each marker's filtered image position while it is tracked.
    tracks: Vec<Option<Vector2<f64>>>,
    /// Per marker: the blob it takes this frame and its distance.
    claims: Vec<Option<(usize, f64)>>,
    /// Per blob: the nearest marker claiming it.
    owners: Vec<Option<(usize, f64)>>,
    correspondences: Vec<TagCorrespondence>,
    estimate: PoseEstimate,
    last_pose: Option<Isometry3<f64>>,
    reference: Option<TareReference>,
}

impl KeylineTracker {
    /// A tracker of `layout` seen by `camera`, expecting the plate near `nominal` (`camera_from_plate`)
    /// when tracking starts.
    pub fn new(
        camera: CameraModel,
        layout: MarkerLayout,
        cfg: KeylineConfig,
        nominal: Isometry3<f64>,
    ) -> Result<Self, SenseError> {
        camera.validate()?;
        layout.validate()?;
        cfg.validate()?;
        let solver = PnpSolver::new(PnpConfig {
            min_tags: cfg.min_markers,
            ..cfg.pnp.clone()
        })?;
        let n = layout.markers.len();
        Ok(Self {
            camera,
            cfg,
            nominal,
            solver,
            detector: BlobDetector::default(),
            blobs: Vec::with_capacity(2 * n),
            tracks: vec![None; n],
            claims: vec![None; n],
            owners: Vec::with_capacity(2 * n),
            correspondences: Vec::with_capacity(n),
            estimate: PoseEstimate::empty(),
            last_pose: None,
            reference: None,
            layout,
        })
    }

    /// The blobs found in the last frame.
    pub fn blobs(&self) -> &[Blob] {
        &self.blobs
    }

    /// Each marker's filtered image position after the last frame (`None`: not tracked).
    pub fn tracks(&self) -> &[Option<Vector2<f64>>] {
        &self.tracks
    }

    /// Forgets every track and the last pose: the next frame starts from the nominal pose.
    pub fn reset_tracking(&mut self) {
        self.tracks.fill(None);
        self.last_pose = None;
    }

    /// Tracks one frame; the plate pose (`camera_from_plate`) when enough markers are associated and
    /// the pose solve succeeds.
    pub fn pose(&mut self, image: &GrayImage) -> Result<Option<Isometry3<f64>>, SenseError> {
        SenseError::check_image_size(&self.camera, image)?;
        self.detector.detect(image, &self.cfg, &mut self.blobs);
        self.associate();
        self.correspondences.clear();
        for (i, (m, track)) in self.layout.markers.iter().zip(&self.tracks).enumerate() {
            if let Some(p) = track {
                self.correspondences.push(TagCorrespondence {
                    tag_id: i as u32,
                    object: [Vector3::new(m.x, m.y, 0.0); 4],
                    image: [*p; 4],
                });
            }
        }
        if self.correspondences.len() < self.cfg.min_markers {
            return Ok(None);
        }
        let start = self.last_pose.unwrap_or(self.nominal);
        if self
            .solver
            .solve_into(
                &self.camera,
                &self.correspondences,
                Some(&start),
                &mut self.estimate,
            )
            .is_err()
        {
            return Ok(None);
        }
        // A rejected marker was probably taken by the wrong blob: look for it afresh next frame.
        for &id in &self.estimate.rejected_ids {
            if let Some(t) = self.tracks.get_mut(id as usize) {
                *t = None;
            }
        }
        self.last_pose = Some(self.estimate.camera_from_plate);
        Ok(self.last_pose)
    }

    /// Steps 2 and 3 of the module documentation: every marker's blob this frame, then its filtered
    /// position.
    fn associate(&mut self) {
        let anchor = self.last_pose.unwrap_or(self.nominal);
        self.owners.clear();
        self.owners.resize(self.blobs.len(), None);
        for (i, m) in self.layout.markers.iter().enumerate() {
            let predicted = self.tracks[i].or_else(|| project(&self.camera, &anchor, m));
            self.claims[i] = predicted.and_then(|p| {
                self.blobs
                    .iter()
                    .enumerate()
                    .map(|(b, blob)| (b, (blob.centre - p).norm()))
                    .filter(|&(_, d)| d <= self.cfg.gate_px)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
            });
            if let Some((b, d)) = self.claims[i] {
                if self.owners[b].is_none_or(|(_, od)| d < od) {
                    self.owners[b] = Some((i, d));
                }
            }
        }
        let alpha = self.cfg.smoothing;
        for (i, track) in self.tracks.iter_mut().enumerate() {
            let won = self.claims[i]
                .filter(|&(b, _)| self.owners[b].is_some_and(|(owner, _)| owner == i))
                .map(|(b, _)| self.blobs[b].centre);
            *track = match (won, *track) {
                (Some(seen), Some(previous)) => Some(seen * alpha + previous * (1.0 - alpha)),
                (Some(seen), None) => Some(seen),
                (None, _) => None,
            };
        }
    }
}

/// The pixel where `camera_from_plate` images plate point `m`; `None` behind the camera.
fn project(
    camera: &CameraModel,
    camera_from_plate: &Isometry3<f64>,
    m: &Vector2<f64>,
) -> Option<Vector2<f64>> {
    let xc = camera_from_plate * Point3::new(m.x, m.y, 0.0);
    (xc.z > 0.0).then(|| camera.normalized_to_pixel(Vector2::new(xc.x / xc.z, xc.y / xc.z)))
}

impl PlateEstimator for KeylineTracker {
    fn name(&self) -> &'static str {
        if self.cfg.smoothing < 1.0 {
            "keyline markers, filtered"
        } else {
            "keyline markers, raw"
        }
    }

    fn tare(&mut self, images: &[GrayImage]) -> Result<(), SenseError> {
        self.reset_tracking();
        let mut poses = Vec::with_capacity(images.len());
        for image in images {
            if let Some(p) = self.pose(image)? {
                poses.push(p);
            }
        }
        self.reference = Some(tare_reference(&poses, images.len())?);
        Ok(())
    }

    fn measure(&mut self, image: &GrayImage) -> Result<Option<Deformation>, SenseError> {
        let pose = self.pose(image)?;
        Ok(deformation_of(pose, self.reference.as_ref()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fingereye_tags::markers::project_markers;
    use fingereye_tags::render::{render_markers, RenderOptions};

    /// The built-in marker plate 11 mm in front of the simulated tip camera, slightly turned.
    fn rest() -> Isometry3<f64> {
        Isometry3::new(
            Vector3::new(0.2e-3, -0.3e-3, 11e-3),
            Vector3::new(0.03, -0.02, 0.01),
        )
    }

    fn view(pose: &Isometry3<f64>, seed: u64) -> GrayImage {
        let opts = RenderOptions {
            seed,
            ..RenderOptions::default()
        };
        render_markers(
            &CameraModel::simulated_tip(),
            pose,
            &MarkerLayout::keyline_default(),
            &opts,
        )
        .expect("renders")
    }

    #[test]
    fn every_marker_in_view_is_found_at_its_projected_centre() {
        let camera = CameraModel::simulated_tip();
        let layout = MarkerLayout::keyline_default();
        let pose = rest();
        let truth = project_markers(&camera, &pose, &layout);
        let mut detector = BlobDetector::default();
        let mut blobs = Vec::new();
        detector.detect(&view(&pose, 3), &KeylineConfig::default(), &mut blobs);
        let mut worst = 0.0f64;
        let inside = truth.iter().filter(|(_, inside)| *inside).count();
        for (centre, _) in truth.iter().filter(|(_, inside)| *inside) {
            let d = blobs
                .iter()
                .map(|b| (b.centre - centre).norm())
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(d);
        }
        eprintln!(
            "{} blobs, {inside} markers inside, worst {worst:.3} px",
            blobs.len()
        );
        assert!(inside >= 40, "{inside} markers in view");
        // Measured 0.155 px: the perspective shift of a dot's centroid from its centre's projection and
        // the texture behind the plate stay well inside this.
        assert!(worst < 0.3, "worst centroid error {worst:.3} px");
    }

    #[test]
    fn a_step_press_is_read_through_the_exponential_filter() {
        // Each marker's position moves by α of what is left each frame, so (to first order in the
        // small motion) the read press depth after k frames of a step is depth·(1 − (1 − α)^k).
        for alpha in [1.0, 0.7, 0.4] {
            let mut t = KeylineTracker::new(
                CameraModel::simulated_tip(),
                MarkerLayout::keyline_default(),
                KeylineConfig {
                    smoothing: alpha,
                    ..KeylineConfig::default()
                },
                rest(),
            )
            .expect("valid");
            let tare: Vec<GrayImage> = (0..4).map(|k| view(&rest(), 100 + k)).collect();
            t.tare(&tare).expect("tares");
            let depth = 0.2e-3;
            let pressed = rest() * Isometry3::translation(0.0, 0.0, -depth);
            for k in 1..=5 {
                let d = t
                    .measure(&view(&pressed, 200 + k))
                    .expect("runs")
                    .expect("a pose");
                let want = depth * (1.0 - (1.0 - alpha).powi(k as i32));
                assert!(
                    (d.press_depth() - want).abs() < 4e-6,
                    "α {alpha}, frame {k}: read {:.2} µm, want {:.2} µm",
                    d.press_depth() * 1e6,
                    want * 1e6
                );
            }
        }
    }

    #[test]
    fn bad_settings_are_refused_with_the_field_named() {
        for (cfg, field) in [
            (
                KeylineConfig {
                    smoothing: 0.0,
                    ..KeylineConfig::default()
                },
                "keyline.smoothing",
            ),
            (
                KeylineConfig {
                    min_markers: 3,
                    ..KeylineConfig::default()
                },
                "keyline.min_markers",
            ),
            (
                KeylineConfig {
                    min_area_px: 3000,
                    ..KeylineConfig::default()
                },
                "keyline.min_area_px",
            ),
            (
                KeylineConfig {
                    gate_px: f64::NAN,
                    ..KeylineConfig::default()
                },
                "keyline.gate_px",
            ),
        ] {
            let e = KeylineTracker::new(
                CameraModel::simulated_tip(),
                MarkerLayout::keyline_default(),
                cfg,
                rest(),
            )
            .err()
            .expect("refused")
            .to_string();
            assert!(e.contains(field), "{e}");
        }
    }
}
