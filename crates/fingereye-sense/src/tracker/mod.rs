//! Board-aware tag tracking: predict every tag's edges from a pose, re-measure them to sub-pixel
//! accuracy from the image gradient, correct each edge point for the blur of its neighbouring edges
//! (see [`crate::edge_model`]), and keep the tags whose edges still fit straight lines.

mod config;
mod plan;

pub use config::TrackerConfig;
use plan::{build_plan, SamplePlan, TagPlan, MAX_INTERVALS};

use fingereye_tags::{
    detect::square_homography,
    refine::{
        bilinear, fit_line, fit_line_refine, fit_line_refine_from, fit_line_robust,
        measure_profile, Line2, ProfileParams,
    },
    BoardLayout, TagError, TagFamily,
};
use image::GrayImage;
use nalgebra::{Isometry3, Matrix2, Vector2, Vector3};

use crate::{
    camera::CameraModel,
    edge_model::{
        inner_coverage, peak_offset, steps_from_levels, EdgeGeometry, LevelSamples, Steps,
    },
    error::SenseError,
    pipeline::TagReport,
};

/// Search half-length around edges whose position is already known to a pixel, px.
const SHORT_SEARCH_PX: f64 = 1.5;

/// Most samples per side.
const MAX_SAMPLES: usize = 32;
/// One measured edge sample of the current frame.
#[derive(Clone, Copy, Debug, Default)]
struct Measured {
    ok: bool,
    /// Uncorrected edge point, normalised coordinates.
    xn: Vector2<f64>,
    /// Normalised displacement per pixel along the outward pixel normal.
    dn_per_px: Vector2<f64>,
    /// Normalised displacement of the hit for a correction of one pixel along the normal.
    dn_shift: Vector2<f64>,
    geom_white: f64,
    geom_border: f64,
    next_black: bool,
    /// Along-edge pixels per metre (for the white stretches).
    along_px_per_m: f64,
    /// The edge point in pixels and the outward pixel normal there (for the level samples).
    edge_px: Vector2<f64>,
    normal: Vector2<f64>,
    /// Squared gradient-peak width, px² (see `EdgeHit::width_sq_px2`).
    width_sq: f64,
    strength: f64,
}

/// In steady tracking a lost tag is searched for again every this many frames.
const LOST_RETRY_FRAMES: u64 = 4;

/// Frames a side's blur model is reused in steady tracking.
const SIDE_MODEL_FRAMES: u64 = 8;

/// A side's blur model and when it was computed.
#[derive(Clone, Copy, Debug, Default)]
struct SideCache {
    model: Option<(f64, f64)>,
    sigma_profile: f64,
    frame: u64,
}

/// How a tag's side lines are fitted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum FitMode {
    /// From scratch: hypotheses from point pairs, then refinement.
    Robust,
    /// From this frame's earlier inliers (the blur-corrected refit).
    Seeded,
    /// From last frame's inliers, re-admitting every sample near the seeded line.
    Warm,
}

/// The lens frame at one point of a side.
#[derive(Clone, Copy, Debug)]
struct SideFrame {
    normal: Vector2<f64>,
    jpn: Matrix2<f64>,
    px_per_m_out: f64,
    along_px_per_m: f64,
}

/// The board-aware tracker; holds the layout's plan and the frame's reusable buffers.
pub struct Tracker {
    cfg: TrackerConfig,
    plan: Vec<TagPlan>,
    cell: f64,
    measured: Vec<[[Measured; MAX_SAMPLES]; 4]>,
    quads: Vec<Option<[Vector2<f64>; 4]>>,
    predicted: Vec<Option<[Vector2<f64>; 4]>>,
    /// Per tag and side, the samples the last fit kept (bit k = sample k).
    inliers: Vec<[u32; 4]>,
    /// Whether `inliers` comes from a full-density fit that succeeded.
    warm: Vec<bool>,
    /// Per tag and side, the last blur model (see `fit_tag`).
    side_cache: Vec<[std::cell::Cell<SideCache>; 4]>,
    /// Frames tracked so far (the cache's clock).
    frame: u64,
    /// Per tag, the frame its current loss began (0: not lost).
    lost_since: Vec<u64>,
    /// Whether the current frame is tracked from the previous one (not a fresh acquisition).
    steady_frame: bool,
    /// The measured median peak width the blur was last estimated from, px.
    last_width_median: std::cell::Cell<f64>,
    /// This frame's squared gradient-peak widths, px² (the blur estimate's samples).
    widths: Vec<f64>,
    tag_rms: Vec<f64>,
    /// Blur σ of the image's edges (blur ⊛ pixel), px.
    sigma: f64,
    /// σ of the last measured gradient peaks (image blur ⊛ smoothing kernel), px.
    sigma_profile: f64,
    /// Whether the last frame was re-measured with matched smoothing.
    noisy: bool,
}

impl Tracker {
    /// Builds a tracker for `layout` (validated against `family`).
    pub fn new(
        layout: &BoardLayout,
        family: &TagFamily,
        cfg: TrackerConfig,
    ) -> Result<Self, SenseError> {
        cfg.validate()?;
        layout.validate(family)?;
        if layout.tags.is_empty() {
            return Err(SenseError::Tags(TagError::Invalid {
                field: "tags".into(),
                value: "[]".into(),
                rule: "need at least one tag",
            }));
        }
        let cell = layout.tag_size / family.width_at_border as f64;
        let plan = build_plan(layout, family, &cfg)?;
        let n = plan.len();
        Ok(Self {
            cfg,
            plan,
            cell,
            measured: vec![[[Measured::default(); MAX_SAMPLES]; 4]; n],
            quads: vec![None; n],
            predicted: vec![None; n],
            inliers: vec![[0; 4]; n],
            warm: vec![false; n],
            side_cache: (0..n).map(|_| Default::default()).collect(),
            frame: 0,
            lost_since: vec![0; n],
            steady_frame: false,
            last_width_median: std::cell::Cell::new(0.0),
            widths: Vec::with_capacity(n * 4 * MAX_SAMPLES),
            tag_rms: vec![0.0; n],
            sigma: 1.0,
            sigma_profile: 1.1,
            noisy: false,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// Blur σ of the last frame's edges (optics ⊛ pixel), px.
    pub fn blur_sigma_px(&self) -> f64 {
        self.sigma
    }

    /// Re-measures every layout tag predicted by `camera_from_plate`, appending accepted tags to `out`.
    /// Returns how many were accepted.
    ///
    /// `fresh` says the pose comes from a new acquisition, not the previous frame: the blur is then
    /// re-estimated before any edge is corrected. In steady tracking the previous frame's blur corrects
    /// the edges in the same pass that measures them (one fit per tag), and this frame's estimate is
    /// kept for the next.
    pub fn track(
        &mut self,
        image: &GrayImage,
        camera: &CameraModel,
        camera_from_plate: &Isometry3<f64>,
        out: &mut Vec<TagReport>,
        fresh: bool,
    ) -> usize {
        self.widths.clear();
        self.frame += 1;
        self.steady_frame = !fresh;
        // A noisy video stays noisy: in steady tracking after a noisy frame, pass 1 measures with the
        // matched smoothing straight away instead of re-measuring.
        let pre_smoothed = !fresh && self.noisy;
        let smooth1 = if pre_smoothed {
            self.cfg.noisy_smooth_px
        } else {
            0.0
        };
        // [1, 2, 1]/4 smoothing of the differences adds 0.5 px² to the profile's variance.
        let kernel_var1 = if pre_smoothed { smooth1 * smooth1 } else { 0.5 };
        let steady = (!fresh && self.cfg.blur_correction)
            .then(|| (self.sigma, (self.sigma * self.sigma + kernel_var1).sqrt()));
        // The search around edges already located (steady frames, and every second round).
        let short = SHORT_SEARCH_PX.min(self.cfg.search_px);
        // Pass 1: predict, measure with the long search, re-measure around the refined edges.
        for ti in 0..self.plan.len() {
            self.quads[ti] = None;
            self.predicted[ti] = self.predict_quad(camera, camera_from_plate, ti);
            let Some(predicted) = self.predicted[ti] else {
                continue;
            };
            // A tag lost in steady tracking (covered by contact, most likely) is looked for again every
            // few frames, not every frame: each search of a missing tag costs a full long search.
            if !fresh
                && self.lost_since[ti] > 0
                && !(self.frame - self.lost_since[ti]).is_multiple_of(LOST_RETRY_FRAMES)
            {
                continue;
            }
            let Some(quad_n) =
                self.locate_tag(image, camera, ti, predicted, (short, smooth1), steady)
            else {
                if self.lost_since[ti] == 0 {
                    self.lost_since[ti] = self.frame;
                }
                continue;
            };
            self.lost_since[ti] = 0;
            self.quads[ti] = Some(quad_n);
            self.collect_widths(ti);
        }
        let mut kernel_var = kernel_var1;
        if self.cfg.blur_correction {
            let sp = self.estimate_sigma(image, self.sigma_profile);
            self.sigma = (sp * sp - kernel_var).max(0.09).sqrt();
            self.sigma_profile = sp;
        }
        self.noisy = self.edges_are_noisy(pre_smoothed);
        if self.noisy && !pre_smoothed {
            // The blur estimate itself is unreliable at this noise level, so the kernel is fixed.
            let smooth = self.cfg.noisy_smooth_px;
            kernel_var = smooth * smooth;
            self.remeasure_smoothed(image, camera, short, smooth);
            if self.cfg.blur_correction {
                let sp = self.estimate_sigma(image, (self.sigma * self.sigma + kernel_var).sqrt());
                self.sigma = (sp * sp - kernel_var).max(0.09).sqrt();
                self.sigma_profile = sp;
            }
        }
        if steady.is_some() && (!self.noisy || pre_smoothed) {
            // Steady and quiet: the corrected corners of pass 1 are final.
            self.report_measured(camera, out)
        } else {
            self.report_fitted(image, camera, kernel_var, out)
        }
    }

    /// Tag `ti`'s corners (undistorted normalised) predicted by `camera_from_plate`, when the whole tag is
    /// in front of the camera, `border_px` inside the image and not seen from behind.
    fn predict_quad(
        &self,
        camera: &CameraModel,
        camera_from_plate: &Isometry3<f64>,
        ti: usize,
    ) -> Option<[Vector2<f64>; 4]> {
        let (w, h) = (camera.width as f64, camera.height as f64);
        let b = self.cfg.border_px;
        let mut quad_n = [Vector2::zeros(); 4];
        for i in 0..4 {
            let pc = camera_from_plate * self.plan[ti].corners[i];
            if pc.z <= 1e-6 {
                return None;
            }
            quad_n[i] = Vector2::new(pc.x / pc.z, pc.y / pc.z);
            let px = camera.normalized_to_pixel(quad_n[i]);
            if !(px.x >= b && px.y >= b && px.x <= w - 1.0 - b && px.y <= h - 1.0 - b) {
                return None;
            }
        }
        let area2: f64 = (0..4).map(|i| quad_n[i].perp(&quad_n[(i + 1) % 4])).sum();
        (area2 > 0.0).then_some(quad_n)
    }

    /// Finds tag `ti`'s edges from its predicted corners and returns the refined corners (its edge RMS in
    /// `tag_rms`). Steady video: one round with the short search around the prediction. When the edges
    /// moved further (or were not found), round 1 uses a quarter of the samples with the long search and
    /// round 2 all of them around the new edges.
    fn locate_tag(
        &mut self,
        image: &GrayImage,
        camera: &CameraModel,
        ti: usize,
        predicted: [Vector2<f64>; 4],
        (short, smooth): (f64, f64),
        steady: Option<(f64, f64)>,
    ) -> Option<[Vector2<f64>; 4]> {
        if let Some((q, rms)) =
            self.measure_tag(image, camera, ti, &predicted, short, 1, smooth, steady)
        {
            let moved = (0..4)
                .map(|i| {
                    (camera.normalized_to_pixel(q[i]) - camera.normalized_to_pixel(predicted[i]))
                        .norm()
                })
                .fold(0.0, f64::max);
            if moved < 0.5 * short {
                self.tag_rms[ti] = rms;
                return Some(q);
            }
            if let Some((q2, rms2)) =
                self.measure_tag(image, camera, ti, &q, short, 1, smooth, steady)
            {
                // Moved by more than half the search: once more, centred on the new edges.
                self.tag_rms[ti] = rms2;
                return Some(q2);
            }
        }
        let mut quad_n = predicted;
        let mut search = self.cfg.search_px;
        let mut stride = 4;
        for _round in 0..2 {
            let (q, rms) = self.measure_tag(
                image,
                camera,
                ti,
                &quad_n,
                search,
                stride,
                smooth,
                if stride == 1 { steady } else { None },
            )?;
            quad_n = q;
            self.tag_rms[ti] = rms;
            search = short;
            stride = 1;
        }
        Some(quad_n)
    }

    /// Adds the edge widths tag `ti`'s last measurement found to the blur estimate's samples.
    fn collect_widths(&mut self, ti: usize) {
        for side in &self.measured[ti] {
            for m in side.iter().take(self.cfg.samples_per_edge) {
                if m.ok && m.width_sq.is_finite() && self.widths.len() < self.widths.capacity() {
                    self.widths.push(m.width_sq);
                }
            }
        }
    }

    /// Whether the median edge RMS of the tags found is above the smoothing gate (half of it when the
    /// edges were already smoothed: smoothed edges scatter about half as much, which gives hysteresis).
    fn edges_are_noisy(&self, pre_smoothed: bool) -> bool {
        let mut rms_sorted = [0.0f64; 256];
        let mut m = 0;
        for (ti, q) in self.quads.iter().enumerate() {
            if q.is_some() && m < rms_sorted.len() {
                rms_sorted[m] = self.tag_rms[ti];
                m += 1;
            }
        }
        let gate = if pre_smoothed { 0.5 } else { 1.0 } * self.cfg.smooth_above_rms_px;
        m > 0
            && *rms_sorted[..m]
                .select_nth_unstable_by(m / 2, f64::total_cmp)
                .1
                > gate
    }

    /// Noisy frames: every tag re-measured with a matched Gaussian smoothing across the edge (about half
    /// the noise of the short kernel, see `measure_profile`); tags lost in the noise of the first pass
    /// get another chance from their prediction.
    fn remeasure_smoothed(
        &mut self,
        image: &GrayImage,
        camera: &CameraModel,
        short: f64,
        smooth: f64,
    ) {
        self.widths.clear();
        for ti in 0..self.plan.len() {
            let start = match (self.quads[ti], self.predicted[ti]) {
                (Some(q), _) => q,
                (None, Some(p)) => {
                    match self.measure_tag(
                        image,
                        camera,
                        ti,
                        &p,
                        self.cfg.search_px,
                        2,
                        smooth,
                        None,
                    ) {
                        Some((q, _)) => q,
                        None => continue,
                    }
                }
                (None, None) => continue,
            };
            match self.measure_tag(image, camera, ti, &start, short, 1, smooth, None) {
                Some((q2, rms)) => {
                    self.quads[ti] = Some(q2);
                    self.tag_rms[ti] = rms;
                    self.collect_widths(ti);
                }
                None => self.quads[ti] = None,
            }
        }
    }

    /// Reports the measured (already blur-corrected) corners of every tag found within the edge-RMS
    /// limit; returns how many.
    fn report_measured(&self, camera: &CameraModel, out: &mut Vec<TagReport>) -> usize {
        let before = out.len();
        for ti in 0..self.plan.len() {
            let Some(quad_n) = self.quads[ti] else {
                continue;
            };
            let rms = self.tag_rms[ti];
            if rms > self.cfg.max_edge_rms_px {
                continue;
            }
            out.push(TagReport {
                id: self.plan[ti].id,
                corners: quad_n.map(|c| camera.normalized_to_pixel(c)),
                edge_rms_px: rms,
                used: false,
            });
        }
        out.len() - before
    }

    /// Pass 2: blur-corrected line fits and corners of every tag found, within the edge-RMS limit;
    /// returns how many were reported.
    fn report_fitted(
        &mut self,
        image: &GrayImage,
        camera: &CameraModel,
        kernel_var: f64,
        out: &mut Vec<TagReport>,
    ) -> usize {
        let before = out.len();
        for ti in 0..self.plan.len() {
            let Some(quad_n) = self.quads[ti] else {
                continue;
            };
            let sigma = self
                .cfg
                .blur_correction
                .then_some((self.sigma, (self.sigma * self.sigma + kernel_var).sqrt()));
            let Some((corners_n, rms, _)) =
                self.fit_tag(image, ti, &quad_n, sigma, 1, FitMode::Seeded)
            else {
                continue;
            };
            if rms > self.cfg.max_edge_rms_px {
                continue;
            }
            out.push(TagReport {
                id: self.plan[ti].id,
                corners: corners_n.map(|c| camera.normalized_to_pixel(c)),
                edge_rms_px: rms,
                used: false,
            });
        }
        out.len() - before
    }

    /// Measures the four sides of tag `ti` around `quad_n` into `self.measured[ti]`, then fits
    /// uncorrected lines; returns the new corners.
    #[allow(clippy::too_many_arguments)]
    fn measure_tag(
        &mut self,
        image: &GrayImage,
        camera: &CameraModel,
        ti: usize,
        quad_n: &[Vector2<f64>; 4],
        search: f64,
        stride: usize,
        smooth: f64,
        correct: Option<(f64, f64)>,
    ) -> Option<([Vector2<f64>; 4], f64)> {
        let plan = &self.plan[ti];
        let hmat = square_homography(plan.half_size, quad_n)?;
        let map = |p: Vector2<f64>| -> Option<Vector2<f64>> {
            let q = hmat * Vector3::new(p.x, p.y, 1.0);
            (q.z.abs() > 1e-15).then(|| Vector2::new(q.x / q.z, q.y / q.z))
        };
        let prm = ProfileParams {
            search_px: search,
            smooth_sigma_px: smooth,
            min_contrast_dn: self.cfg.min_contrast_dn,
        };
        let ns = self.cfg.samples_per_edge;
        let eps = 0.25 * self.cell;
        for s in 0..4 {
            // The local lens frame (Jacobians, normal, scales) varies slowly along a side: evaluate it at
            // both ends and interpolate, so each sample costs one homography and one distortion.
            let frame_at = |sp: &SamplePlan| -> Option<SideFrame> {
                let xn = map(sp.local)?;
                let along_l = Vector2::new(-sp.outward.y, sp.outward.x);
                let (xa, xo) = (
                    map(sp.local + along_l * eps)?,
                    map(sp.local + sp.outward * eps)?,
                );
                let (px, pa, po) = (
                    camera.normalized_to_pixel(xn),
                    camera.normalized_to_pixel(xa),
                    camera.normalized_to_pixel(xo),
                );
                let tangent = pa - px;
                let tn = tangent.norm();
                if !(tn > 0.0) {
                    return None;
                }
                let mut normal = Vector2::new(tangent.y, -tangent.x) / tn;
                if normal.dot(&(po - px)) < 0.0 {
                    normal = -normal;
                }
                // (along, outward) coefficients map to pixels by `jac` and to normalised coordinates by `jln`.
                let jac = Matrix2::from_columns(&[(pa - px) / eps, (po - px) / eps]);
                let jln = Matrix2::from_columns(&[(xa - xn) / eps, (xo - xn) / eps]);
                let jpn = jln * jac.try_inverse()?;
                Some(SideFrame {
                    normal,
                    jpn,
                    px_per_m_out: (po - px).dot(&normal) / eps,
                    along_px_per_m: tn / eps,
                })
            };
            let (Some(f0), Some(f1)) = (
                frame_at(&plan.sides[s][0]),
                frame_at(&plan.sides[s][ns - 1]),
            ) else {
                for slot in self.measured[ti][s].iter_mut().take(ns) {
                    slot.ok = false;
                }
                continue;
            };
            for slot in self.measured[ti][s].iter_mut().take(ns) {
                slot.ok = false;
            }
            // Every stride-th sample, centred in its stride.
            for k in (stride / 2..ns).step_by(stride) {
                let slot = &mut self.measured[ti][s][k];
                let sp = plan.sides[s][k];
                let Some(xn) = map(sp.local) else { continue };
                let u = k as f64 / (ns - 1) as f64;
                let normal = (f0.normal * (1.0 - u) + f1.normal * u).normalize();
                let jpn = f0.jpn * (1.0 - u) + f1.jpn * u;
                let px = camera.normalized_to_pixel(xn);
                let Some(hit) = measure_profile(image, px, normal, &prm) else {
                    continue;
                };
                let px_per_m_out = f0.px_per_m_out * (1.0 - u) + f1.px_per_m_out * u;
                *slot = Measured {
                    ok: true,
                    xn: xn + jpn * (hit.point - px),
                    dn_per_px: jpn * normal,
                    // A correction of δ along the normal moves the hit by δ / cos along its pixel axis.
                    dn_shift: jpn * (hit.axis / hit.cos),
                    geom_white: sp.white * px_per_m_out,
                    geom_border: self.cell * px_per_m_out,
                    next_black: sp.next_black,
                    along_px_per_m: f0.along_px_per_m * (1.0 - u) + f1.along_px_per_m * u,
                    edge_px: px + normal * hit.offset_px,
                    normal,
                    width_sq: hit.width_sq_px2,
                    strength: hit.strength,
                };
            }
        }
        // In steady tracking a full-density fit starts from this tag's inliers of the last frame.
        let mode = if correct.is_some() && stride == 1 && self.warm[ti] {
            FitMode::Warm
        } else {
            FitMode::Robust
        };
        let fitted = self.fit_tag(image, ti, quad_n, correct, stride, mode);
        self.warm[ti] = fitted.is_some() && stride == 1;
        let (corners, rms, masks) = fitted?;
        self.inliers[ti] = masks;
        Some((corners, rms))
    }

    /// Fits the four sides of tag `ti` from its measured samples, blur-corrected when `sigma` is given;
    /// returns the corners (normalised) and the RMS distance of kept samples from their lines (px).
    fn fit_tag(
        &self,
        image: &GrayImage,
        ti: usize,
        quad_n: &[Vector2<f64>; 4],
        sigma: Option<(f64, f64)>,
        stride: usize,
        mode: FitMode,
    ) -> Option<([Vector2<f64>; 4], f64, [u32; 4])> {
        let ns = self.cfg.samples_per_edge;
        let seed = match mode {
            FitMode::Robust => None,
            FitMode::Seeded | FitMode::Warm => Some(self.inliers[ti]),
        };
        let mut masks = [0u32; 4];
        let expected = ns.div_ceil(stride) as f64;
        let mut lines = [Line2 {
            normal: Vector2::zeros(),
            c: 0.0,
        }; 4];
        let (mut ss, mut count) = (0.0, 0usize);
        for s in 0..4 {
            let mut pts = [Vector2::zeros(); MAX_SAMPLES];
            let mut wts = [0.0; MAX_SAMPLES];
            let mut keep = [false; MAX_SAMPLES];
            let mut ok = [false; MAX_SAMPLES];
            let mut px_per_n = 0.0;
            let mut n_ok = 0usize;
            // Side-level blur model: the step amplitudes from a few samples, then δ at no and at full
            // inner coverage; per sample δ is interpolated in its coverage (δ is close to linear in it).
            // The side's blur model changes with the lighting and the blur, both slow: in steady
            // tracking it is reused for a few frames while σ holds still.
            let side_model = sigma.and_then(|(sig, sig_profile)| {
                let cached = self.side_cache[ti][s].get();
                let fresh_enough = self.steady_frame
                    && self.frame - cached.frame < SIDE_MODEL_FRAMES
                    && (cached.sigma_profile - sig_profile).abs() < 0.01 * sig_profile;
                if fresh_enough {
                    return cached.model;
                }
                let model = self.side_correction(image, ti, s, sig, sig_profile);
                self.side_cache[ti][s].set(SideCache {
                    model,
                    sigma_profile: sig_profile,
                    frame: self.frame,
                });
                model
            });
            for k in 0..ns {
                let m = &self.measured[ti][s][k];
                if !m.ok {
                    continue;
                }
                let mut xn = m.xn;
                if let (Some((sig, _)), Some((d0, d1))) = (sigma, side_model) {
                    if (d1 - d0).abs() < 2e-3 {
                        // The white bits inside the border are too far to matter at this blur.
                        xn -= m.dn_shift * d0;
                    } else {
                        xn -= m.dn_shift * self.inner_correction(ti, s, k, m, d0, d1, sig);
                    }
                }

                pts[k] = xn;
                wts[k] = m.strength;
                ok[k] = true;
                keep[k] = seed.is_none_or(|masks| masks[s] & (1 << k) != 0);
                if n_ok == 0 {
                    // The pixel scale barely changes along a side: the first sample's serves.
                    px_per_n = 1.0 / m.dn_per_px.norm().max(1e-15);
                }
                n_ok += 1;
            }
            if (n_ok as f64) < self.cfg.min_edge_fraction * expected || n_ok < 2 {
                return None;
            }

            // The final, blur-corrected fit starts from the inliers of the first fit: the correction
            // moves points by hundredths of a pixel, not across the outlier gate.
            let gate = self.cfg.outlier_px / px_per_n;
            let kept_seed = keep[..ns].iter().filter(|&&k| k).count();
            let warm = mode == FitMode::Warm && kept_seed * 2 >= n_ok;
            let mut seed_line = None;
            if warm {
                // Last frame's inliers seed a line; every sample near it is admitted again (an
                // occluder that moved away gives its samples back), then the usual refinement.
                let line0 = fit_line(&pts[..ns], &wts[..ns], &keep[..ns])?;
                let mut dist = [0.0f64; MAX_SAMPLES];
                let mut ss0 = 0.0;
                for k in 0..ns {
                    dist[k] = line0.distance(pts[k]).abs();
                    if keep[k] {
                        ss0 += dist[k] * dist[k];
                    }
                }
                let band = (2.0 * gate).max(4.0 * (ss0 / kept_seed as f64).sqrt());
                let mut same = true;
                for k in 0..ns {
                    let admit = ok[k] && dist[k] <= band;
                    same &= admit == keep[k];
                    keep[k] = admit;
                }
                // The band usually admits exactly last frame's inliers: then `line0` is already the
                // refinement's first fit.
                if same {
                    seed_line = Some(line0);
                }
            } else if mode == FitMode::Warm {
                // Too few of last frame's inliers left: a full robust fit.
                keep = ok;
            }
            let admitted = keep[..ns].iter().filter(|&&k| k).count();
            let fit = if mode == FitMode::Seeded || warm {
                fit_line_refine
            } else {
                fit_line_robust
            };
            let (mut line, mut rms, mut kept) = match seed_line {
                Some(l) => fit_line_refine_from(
                    l,
                    &pts[..ns],
                    &wts[..ns],
                    &mut keep[..ns],
                    gate,
                    px_per_n,
                )?,
                None => fit(&pts[..ns], &wts[..ns], &mut keep[..ns], gate, px_per_n)?,
            };
            // A warm start is trusted only while the side still looks like last frame: nothing to
            // reject and no worse a fit. Otherwise (say, contact just covered part of it) start over.
            if warm && (kept * 10 < admitted * 9 || rms > 1.5 * self.tag_rms[ti] + 0.05) {
                keep = ok;
                (line, rms, kept) =
                    fit_line_robust(&pts[..ns], &wts[..ns], &mut keep[..ns], gate, px_per_n)?;
            }
            masks[s] = keep[..ns]
                .iter()
                .enumerate()
                .fold(0u32, |m, (k, &on)| if on { m | (1 << k) } else { m });
            if (kept as f64) < self.cfg.min_edge_fraction * expected {
                return None;
            }
            ss += rms * rms * kept as f64;
            count += kept;
            lines[s] = line;
        }
        let mut corners = [Vector2::zeros(); 4];
        for i in 0..4 {
            corners[i] = lines[(i + 3) % 4].intersect(&lines[i])?;
            // A corner that jumped far from its prediction is a wrong lock.
            if (corners[i] - quad_n[i]).norm() > 0.5 * (quad_n[(i + 1) % 4] - quad_n[i]).norm() {
                return None;
            }
        }
        Some((corners, (ss / count.max(1) as f64).sqrt(), masks))
    }

    /// The correction of sample `k` of side `s`: δ interpolated in the blur-weighted coverage of the
    /// white data cells beside the border there.
    #[allow(clippy::too_many_arguments)]
    fn inner_correction(
        &self,
        ti: usize,
        s: usize,
        k: usize,
        m: &Measured,
        d0: f64,
        d1: f64,
        sig: f64,
    ) -> f64 {
        let sp = &self.plan[ti].sides[s][k];
        let mut iv = [(0.0, 0.0); MAX_INTERVALS];
        for (dst, src) in iv.iter_mut().zip(&sp.intervals[..sp.n_intervals]) {
            *dst = (src.0 * m.along_px_per_m, src.1 * m.along_px_per_m);
        }
        let cov = inner_coverage(&iv[..sp.n_intervals], sig);
        d0 + cov * (d1 - d0)
    }

    /// The blur-model correction of one side at zero and at full inner coverage, px along the normal;
    /// `None` when it is negligible (sharp frames) or the levels cannot be read.
    fn side_correction(
        &self,
        image: &GrayImage,
        ti: usize,
        s: usize,
        sig: f64,
        sig_profile: f64,
    ) -> Option<(f64, f64)> {
        let ns = self.cfg.samples_per_edge;
        let side = &self.measured[ti][s];
        let mid = side[..ns]
            .iter()
            .filter(|m| m.ok)
            .nth(side[..ns].iter().filter(|m| m.ok).count() / 2)?;
        let reach = |w: f64| w * (-0.5 * w * w / (sig_profile * sig_profile)).exp();
        if reach(mid.geom_white) < 0.004 && reach(mid.geom_border) < 0.004 {
            return None;
        }
        let geom = EdgeGeometry {
            white_px: mid.geom_white,
            border_px: mid.geom_border,
            next_black: mid.next_black,
        };
        // Average the step ratios over a few samples spread along the side.
        let (mut a, mut b, mut n) = (0.0, 0.0, 0);
        for m in side[..ns].iter().filter(|m| m.ok).step_by(4) {
            let g = EdgeGeometry {
                white_px: m.geom_white,
                border_px: m.geom_border,
                next_black: m.next_black,
            };
            if let Some(st) =
                levels_of(image, m).and_then(|lv| steps_from_levels(&g, &lv, 0.5, sig))
            {
                a += st.a;
                b += st.b;
                n += 1;
            }
        }
        if n == 0 || !(a > 0.0) {
            return None;
        }
        let (a, b) = (a / n as f64, b / n as f64);
        let d0 = peak_offset(&geom, &Steps { a, b, c: 0.0 }, sig_profile).0;
        let d1 = peak_offset(&geom, &Steps { a, b, c: a }, sig_profile).0;
        Some((d0, d1))
    }

    /// Effective blur σ: the σ at which the model's predicted gradient-peak widths match the measured
    /// ones (median over a subset of this frame's samples).
    fn estimate_sigma(&self, image: &GrayImage, start: f64) -> f64 {
        if self.widths.is_empty() {
            return start;
        }
        let mut sorted = [0.0f64; 256];
        let n = self.widths.len().min(256);
        let stride = (self.widths.len() / n).max(1);
        for (i, v) in sorted.iter_mut().take(n).enumerate() {
            *v = self.widths[(i * stride).min(self.widths.len() - 1)];
        }
        // The widths are kept squared; the square root is monotonic, so it picks the same median.
        let measured_median = sorted[..n]
            .select_nth_unstable_by(n / 2, f64::total_cmp)
            .1
            .sqrt();
        // Steady and unchanged widths: the blur has not changed either.
        if self.steady_frame
            && (measured_median - self.last_width_median.get()).abs() < 0.005 * measured_median
        {
            return start;
        }
        self.last_width_median.set(measured_median);
        // A subset of samples spread over all tags, with their levels (which do not depend on σ).
        let mut subset = [(
            EdgeGeometry {
                white_px: 0.0,
                border_px: 0.0,
                next_black: false,
            },
            LevelSamples {
                mid_black: 0.0,
                mid_white: 0.0,
                far: 0.0,
                far_px: 0.0,
            },
        ); 48];
        let total: usize =
            self.quads.iter().filter(|q| q.is_some()).count() * 4 * self.cfg.samples_per_edge;
        let every = (total / subset.len()).max(1);
        let mut m = 0usize;
        let mut i = 0usize;
        'outer: for (ti, tag) in self.measured.iter().enumerate() {
            if self.quads[ti].is_none() {
                continue;
            }
            for side in tag {
                for s in side.iter().take(self.cfg.samples_per_edge) {
                    i += 1;
                    if !s.ok || !i.is_multiple_of(every) {
                        continue;
                    }
                    let Some(lv) = levels_of(image, s) else {
                        continue;
                    };
                    subset[m] = (
                        EdgeGeometry {
                            white_px: s.geom_white,
                            border_px: s.geom_border,
                            next_black: s.next_black,
                        },
                        lv,
                    );
                    m += 1;
                    if m == subset.len() {
                        break 'outer;
                    }
                }
            }
        }
        if m == 0 {
            return measured_median.clamp(0.3, 5.0);
        }
        // Fixed-point iteration from the previous frame's value: scale σ until the model's median width
        // matches the measured one (one iteration in a steady video).
        let mut sigma = start.clamp(0.3, 5.0);
        for _ in 0..6 {
            let mut pred = [0.0f64; 48];
            let mut np = 0usize;
            for (geom, lv) in &subset[..m] {
                if let Some(st) = steps_from_levels(geom, lv, 0.5, sigma) {
                    pred[np] = peak_offset(geom, &st, sigma).1;
                    np += 1;
                }
            }
            if np == 0 {
                break;
            }
            let ratio =
                measured_median / *pred[..np].select_nth_unstable_by(np / 2, f64::total_cmp).1;
            sigma = (sigma * ratio).clamp(0.3, 5.0);
            if (ratio - 1.0).abs() < 2e-3 {
                break;
            }
        }
        sigma
    }
}

/// The three level samples of the edge model around a measured edge point.
fn levels_of(image: &GrayImage, m: &Measured) -> Option<LevelSamples> {
    let far = m.geom_white + 3.0;
    Some(LevelSamples {
        mid_black: bilinear(image, m.edge_px - m.normal * (0.5 * m.geom_border))?,
        mid_white: bilinear(image, m.edge_px + m.normal * (0.5 * m.geom_white))?,
        far: bilinear(image, m.edge_px + m.normal * far)?,
        far_px: far,
    })
}
