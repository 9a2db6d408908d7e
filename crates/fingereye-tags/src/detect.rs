//! Full-frame tag detection, used to acquire the board (first frame, or after tracking was lost).
//!
//! Pipeline: local min/max threshold over 4 px tiles → run-length connected components of dark pixels →
//! convex hull of each plausibly sized component → quadrilateral → sub-pixel edge refinement in
//! normalised coordinates → bit sampling through the quad's homography with a locally fitted
//! black/white model → decoding in all four rotations against the family.

use image::GrayImage;
use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::{
    error::TagError,
    family::TagFamily,
    lens::Lens,
    refine::{bilinear, refine_quad, PixelLens, ProfileParams, QuadRefineParams},
};

/// Detector settings; every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// Most bit errors accepted when decoding (default: 2; tag25h9 corrects up to 4).
    pub max_hamming: u32,
    /// Smallest tag edge, pixels (default: 12).
    pub min_tag_px: f64,
    /// Largest tag edge, pixels (default: 200).
    pub max_tag_px: f64,
    /// Smallest local black/white difference for a pixel to be classified, DN (default: 20).
    pub min_contrast_dn: f64,
    /// Where between local min and max the dark/bright threshold sits, 0–1 (default: 0.45).
    pub threshold_fraction: f64,
    /// Smallest decode margin (bit value distance from its threshold over the black/white range), 0–0.5
    /// (default: 0: bit errors are left to the Hamming limit).
    pub min_bit_margin: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            max_hamming: 2,
            min_tag_px: 12.0,
            max_tag_px: 200.0,
            min_contrast_dn: 20.0,
            threshold_fraction: 0.45,
            min_bit_margin: 0.0,
        }
    }
}

impl DetectorConfig {
    /// Checks every field against its rule; the error names the field.
    pub fn validate(&self) -> Result<(), TagError> {
        let bad = |field: &str, value: f64, rule: &'static str| TagError::Invalid {
            field: format!("detector.{field}"),
            value: value.to_string(),
            rule,
        };
        if !(self.min_tag_px.is_finite() && self.min_tag_px >= 4.0) {
            return Err(bad("min_tag_px", self.min_tag_px, "must be finite and ≥ 4"));
        }
        if !(self.max_tag_px.is_finite() && self.max_tag_px > self.min_tag_px) {
            return Err(bad(
                "max_tag_px",
                self.max_tag_px,
                "must be finite and > min_tag_px",
            ));
        }
        if !(self.min_contrast_dn.is_finite() && self.min_contrast_dn >= 0.0) {
            return Err(bad(
                "min_contrast_dn",
                self.min_contrast_dn,
                "must be finite and ≥ 0",
            ));
        }
        if !(self.threshold_fraction > 0.05 && self.threshold_fraction < 0.95) {
            return Err(bad(
                "threshold_fraction",
                self.threshold_fraction,
                "must lie in (0.05, 0.95)",
            ));
        }
        if !(self.min_bit_margin >= 0.0 && self.min_bit_margin < 0.5) {
            return Err(bad(
                "min_bit_margin",
                self.min_bit_margin,
                "must lie in [0, 0.5)",
            ));
        }
        Ok(())
    }
}

/// One decoded tag.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// Tag id in the family.
    pub id: u32,
    /// Corners in pixels (OpenCV convention), tag-local order TL, TR, BR, BL of the tag bitmap.
    pub corners: [Vector2<f64>; 4],
    /// Bit errors corrected.
    pub hamming: u32,
    /// Smallest distance of a data bit from its threshold, as a fraction of the black/white range.
    pub bit_margin: f64,
    /// RMS of the edge samples about the fitted edges, px.
    pub edge_rms_px: f64,
}

/// Why candidates were dropped in the last call (for diagnostics and tuning).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DetectorStats {
    /// Connected dark components.
    pub components: usize,
    /// Components of plausible size.
    pub candidates: usize,
    /// No quadrilateral fitted the component's hull.
    pub no_quad: usize,
    /// The quadrilateral's sides were implausible.
    pub bad_shape: usize,
    /// The hull strayed from the quadrilateral.
    pub not_quad: usize,
    /// Edge refinement failed.
    pub refine_failed: usize,
    /// Bits could not be sampled.
    pub sample_failed: usize,
    /// The weakest bit was too close to its threshold.
    pub low_margin: usize,
    /// The code matched no tag within the Hamming limit.
    pub no_code: usize,
    /// Tags decoded.
    pub decoded: usize,
}

/// A run of dark pixels in one row: `[x0, x1)` at row `y`.
#[derive(Clone, Copy, Debug)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
}

/// Per-component summary built while labelling.
#[derive(Clone, Copy, Debug)]
struct Blob {
    xmin: u32,
    xmax: u32,
    ymin: u32,
    ymax: u32,
    pixels: u32,
    touches_border: bool,
}

/// The full-frame detector; reuses its buffers between frames.
pub struct Detector {
    family: TagFamily,
    cfg: DetectorConfig,
    smooth: Vec<u8>,
    row_sum: Vec<u16>,
    tile_min: Vec<u8>,
    /// Per column, the min and max over the current band of tile rows (`threshold`'s scratch).
    col_min: Vec<u8>,
    col_max: Vec<u8>,
    tile_max: Vec<u8>,
    thresh: Vec<u8>,
    runs: Vec<Run>,
    parent: Vec<u32>,
    blob_of_root: Vec<u32>,
    blobs: Vec<Blob>,
    run_blob: Vec<u32>,
    order: Vec<u32>,
    blob_start: Vec<u32>,
    blob_fill: Vec<u32>,
    hull_in: Vec<Vector2<f64>>,
    hull: Vec<Vector2<f64>>,
    refine: QuadRefineParams,
    stats: DetectorStats,
}

const TILE: usize = 4;

impl Detector {
    /// Builds a detector for `family`.
    pub fn new(family: TagFamily, cfg: DetectorConfig) -> Result<Self, TagError> {
        cfg.validate()?;
        let refine = QuadRefineParams {
            samples_per_edge: 8,
            end_margin: 0.15,
            profile: ProfileParams {
                search_px: 2.5,
                smooth_sigma_px: 0.0,
                min_contrast_dn: cfg.min_contrast_dn * 0.5,
            },
            min_fraction: 0.5,
            outlier_px: 0.6,
        };
        Ok(Self {
            family,
            cfg,
            smooth: Vec::new(),
            row_sum: Vec::new(),
            tile_min: Vec::new(),
            col_min: Vec::new(),
            col_max: Vec::new(),
            tile_max: Vec::new(),
            thresh: Vec::new(),
            runs: Vec::new(),
            parent: Vec::new(),
            blob_of_root: Vec::new(),
            blobs: Vec::new(),
            run_blob: Vec::new(),
            order: Vec::new(),
            blob_start: Vec::new(),
            blob_fill: Vec::new(),
            hull_in: Vec::new(),
            hull: Vec::new(),
            refine,
            stats: DetectorStats::default(),
        })
    }

    /// The family being detected.
    pub fn family(&self) -> &TagFamily {
        &self.family
    }

    /// The configuration in use.
    pub fn config(&self) -> &DetectorConfig {
        &self.cfg
    }

    /// The dark/bright classification of the last frame (255 = dark), for diagnostics.
    pub fn binary_image(&self, img: &GrayImage) -> GrayImage {
        let w = img.width() as usize;
        let tw = w.div_ceil(TILE);
        GrayImage::from_fn(img.width(), img.height(), |x, y| {
            let t = self
                .thresh
                .get((y as usize / TILE) * tw + x as usize / TILE)
                .copied()
                .unwrap_or(0);
            image::Luma([if img.get_pixel(x, y)[0] < t { 255 } else { 0 }])
        })
    }

    /// Candidate counts of the last [`Detector::detect`] call.
    pub fn stats(&self) -> DetectorStats {
        self.stats
    }

    /// Detects every tag in `img`, appending to `out`. With a `lens`, edges are fitted as straight lines
    /// in undistorted coordinates (exact under lens distortion); without, in pixels.
    pub fn detect(&mut self, img: &GrayImage, lens: Option<&dyn Lens>, out: &mut Vec<Detection>) {
        let (w, h) = (img.width() as usize, img.height() as usize);
        if w < 3 * TILE || h < 3 * TILE {
            return;
        }
        let pixel_lens = PixelLens {
            width: img.width(),
            height: img.height(),
        };
        let lens: &dyn Lens = lens.unwrap_or(&pixel_lens);
        self.stats = DetectorStats::default();
        self.box3(img);
        self.threshold(img);
        self.label(img);
        self.stats.components = self.blobs.len();
        let first = out.len();
        for bi in 0..self.blobs.len() {
            let b = self.blobs[bi];
            let (bw, bh) = ((b.xmax - b.xmin + 1) as f64, (b.ymax - b.ymin + 1) as f64);
            if b.touches_border
                || bw.max(bh) > 1.5 * self.cfg.max_tag_px
                || bw.min(bh) < 0.7 * self.cfg.min_tag_px
            {
                continue;
            }
            // A tag's dark part (border ring plus dark bits) covers a good share of its hull.
            if (b.pixels as f64) < 0.15 * bw * bh {
                continue;
            }
            self.stats.candidates += 1;
            if let Some(det) = self.try_blob(img, lens, bi as u32) {
                self.stats.decoded += 1;
                out.push(det);
            }
        }
        // Keep the best of duplicate ids (nested or split components): sorted by id, best first.
        out[first..].sort_unstable_by(|a, b| {
            (a.id, a.hamming)
                .cmp(&(b.id, b.hamming))
                .then(b.bit_margin.total_cmp(&a.bit_margin))
        });
        let mut kept = first;
        for i in first..out.len() {
            if kept == first || out[kept - 1].id != out[i].id {
                out[kept] = out[i];
                kept += 1;
            }
        }
        out.truncate(kept);
    }

    /// 3×3 box filter into `self.smooth`: thresholding noisy frames pixel by pixel breaks the thin white
    /// quiet zone and merges tags with the background.
    fn box3(&mut self, img: &GrayImage) {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let raw = img.as_raw();
        self.row_sum.clear();
        self.row_sum.resize(w * h, 0);
        // Slices and zips instead of indexing, so that both passes compile to vector code.
        for (r, o) in raw.chunks_exact(w).zip(self.row_sum.chunks_exact_mut(w)) {
            o[0] = 2 * r[0] as u16 + r[1] as u16;
            for (o, t) in o[1..w - 1].iter_mut().zip(r.windows(3)) {
                *o = t[0] as u16 + t[1] as u16 + t[2] as u16;
            }
            o[w - 1] = r[w - 2] as u16 + 2 * r[w - 1] as u16;
        }
        self.smooth.clear();
        self.smooth.resize(w * h, 0);
        let row_sum = &self.row_sum;
        for (y, o) in self.smooth.chunks_exact_mut(w).enumerate() {
            let (ya, yb) = (y.saturating_sub(1), (y + 1).min(h - 1));
            let (a, b, c) = (
                &row_sum[ya * w..(ya + 1) * w],
                &row_sum[y * w..(y + 1) * w],
                &row_sum[yb * w..(yb + 1) * w],
            );
            for (((o, &a), &b), &c) in o.iter_mut().zip(a).zip(b).zip(c) {
                *o = ((a + b + c + 4) / 9) as u8;
            }
        }
    }

    /// Local threshold per tile from the min/max over the 3×3 tile neighbourhood.
    fn threshold(&mut self, img: &GrayImage) {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let raw = &self.smooth;
        self.tile_min.clear();
        self.tile_min.resize(tw * th, 255);
        self.tile_max.clear();
        self.tile_max.resize(tw * th, 0);
        // Per band of TILE rows: each column's min/max over the band (vector code across the row),
        // then each tile's over its TILE columns.
        let (col_lo, col_hi) = (&mut self.col_min, &mut self.col_max);
        for (ty, band) in raw.chunks(TILE * w).enumerate() {
            col_lo.clear();
            col_lo.resize(w, 255);
            col_hi.clear();
            col_hi.resize(w, 0);
            for row in band.chunks_exact(w) {
                for ((lo, hi), &v) in col_lo.iter_mut().zip(col_hi.iter_mut()).zip(row) {
                    *lo = (*lo).min(v);
                    *hi = (*hi).max(v);
                }
            }
            for (tx, (lo, hi)) in col_lo.chunks(TILE).zip(col_hi.chunks(TILE)).enumerate() {
                let k = ty * tw + tx;
                self.tile_min[k] = lo.iter().copied().fold(255, u8::min);
                self.tile_max[k] = hi.iter().copied().fold(0, u8::max);
            }
        }
        // Threshold per tile (0 = unclassifiable: nothing is dark there).
        self.thresh.clear();
        self.thresh.resize(tw * th, 0);
        for ty in 0..th {
            for tx in 0..tw {
                let (mut lo, mut hi) = (255u8, 0u8);
                for ny in ty.saturating_sub(1)..(ty + 2).min(th) {
                    for nx in tx.saturating_sub(1)..(tx + 2).min(tw) {
                        lo = lo.min(self.tile_min[ny * tw + nx]);
                        hi = hi.max(self.tile_max[ny * tw + nx]);
                    }
                }
                if (hi as f64 - lo as f64) >= self.cfg.min_contrast_dn {
                    let t = lo as f64 + self.cfg.threshold_fraction * (hi as f64 - lo as f64);
                    self.thresh[ty * tw + tx] = t.round().clamp(1.0, 255.0) as u8;
                }
            }
        }
    }

    /// Run-length connected components (8-connected) of pixels below their tile threshold.
    fn label(&mut self, img: &GrayImage) {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let tw = w.div_ceil(TILE);
        let raw = &self.smooth;
        self.runs.clear();
        self.parent.clear();
        let mut prev_start = 0usize;
        for y in 0..h {
            let row = &raw[y * w..(y + 1) * w];
            let trow = &self.thresh[(y / TILE) * tw..(y / TILE + 1) * tw];
            let row_start = self.runs.len();
            let mut x = 0usize;
            while x < w {
                if row[x] < trow[x / TILE] {
                    let x0 = x;
                    while x < w && row[x] < trow[x / TILE] {
                        x += 1;
                    }
                    self.runs.push(Run {
                        y: y as u32,
                        x0: x0 as u32,
                        x1: x as u32,
                    });
                    self.parent.push((self.runs.len() - 1) as u32);
                } else {
                    x += 1;
                }
            }
            // Union with overlapping runs of the previous row (8-connectivity: touching diagonally counts).
            let mut p = prev_start;
            for r in row_start..self.runs.len() {
                let cur = self.runs[r];
                while p < row_start && self.runs[p].x1 < cur.x0 {
                    p += 1;
                }
                let mut q = p;
                while q < row_start && self.runs[q].x0 <= cur.x1 {
                    union(&mut self.parent, q as u32, r as u32);
                    q += 1;
                }
            }
            prev_start = row_start;
        }
        // Summaries per root.
        self.blob_of_root.clear();
        self.blob_of_root.resize(self.runs.len(), u32::MAX);
        self.blobs.clear();
        self.run_blob.clear();
        self.run_blob.resize(self.runs.len(), 0);
        for r in 0..self.runs.len() {
            let root = find(&mut self.parent, r as u32) as usize;
            let run = self.runs[r];
            if self.blob_of_root[root] == u32::MAX {
                self.blob_of_root[root] = self.blobs.len() as u32;
                self.blobs.push(Blob {
                    xmin: run.x0,
                    xmax: run.x1 - 1,
                    ymin: run.y,
                    ymax: run.y,
                    pixels: 0,
                    touches_border: false,
                });
            }
            let bi = self.blob_of_root[root];
            self.run_blob[r] = bi;
            let b = &mut self.blobs[bi as usize];
            b.xmin = b.xmin.min(run.x0);
            b.xmax = b.xmax.max(run.x1 - 1);
            b.ymin = b.ymin.min(run.y);
            b.ymax = b.ymax.max(run.y);
            b.pixels += run.x1 - run.x0;
            if run.x0 == 0 || run.x1 as usize == w || run.y == 0 || run.y as usize == h - 1 {
                b.touches_border = true;
            }
        }
        // Runs grouped by blob, for hull building.
        // Counting sort: `blob_start[b]..blob_start[b + 1]` indexes `order` for blob b.
        self.blob_start.clear();
        self.blob_start.resize(self.blobs.len() + 1, 0);
        for &b in &self.run_blob {
            self.blob_start[b as usize + 1] += 1;
        }
        for i in 0..self.blobs.len() {
            self.blob_start[i + 1] += self.blob_start[i];
        }
        self.order.clear();
        self.order.resize(self.runs.len(), 0);
        self.blob_fill.clear();
        self.blob_fill
            .extend_from_slice(&self.blob_start[..self.blobs.len()]);
        for (r, &b) in self.run_blob.iter().enumerate() {
            let slot = &mut self.blob_fill[b as usize];
            self.order[*slot as usize] = r as u32;
            *slot += 1;
        }
    }

    /// Tries to read a tag from one component.
    fn try_blob(&mut self, img: &GrayImage, lens: &dyn Lens, bi: u32) -> Option<Detection> {
        // The component's runs (order is sorted by blob: binary search the range).
        let lo = self
            .order
            .partition_point(|&r| self.run_blob[r as usize] < bi);
        let hi = self
            .order
            .partition_point(|&r| self.run_blob[r as usize] <= bi);
        self.hull_in.clear();
        for &r in &self.order[lo..hi] {
            let run = self.runs[r as usize];
            let (y0, y1) = (run.y as f64 - 0.5, run.y as f64 + 0.5);
            let (x0, x1) = (run.x0 as f64 - 0.5, run.x1 as f64 - 0.5);
            self.hull_in.extend_from_slice(&[
                Vector2::new(x0, y0),
                Vector2::new(x0, y1),
                Vector2::new(x1, y0),
                Vector2::new(x1, y1),
            ]);
        }
        convex_hull(&mut self.hull_in, &mut self.hull);
        let Some(quad) = quad_from_hull(&self.hull) else {
            self.stats.no_quad += 1;
            return None;
        };
        // Size and shape checks.
        let mut min_side = f64::INFINITY;
        let mut max_side: f64 = 0.0;
        for i in 0..4 {
            let s = (quad[(i + 1) % 4] - quad[i]).norm();
            min_side = min_side.min(s);
            max_side = max_side.max(s);
        }
        if min_side < self.cfg.min_tag_px
            || max_side > self.cfg.max_tag_px
            || max_side > 3.0 * min_side
        {
            self.stats.bad_shape += 1;
            return None;
        }
        // Every hull vertex must lie near the quad's outline (rejects blobs that are not quadrilaterals).
        let tol = 1.5 + 0.08 * min_side;
        for p in &self.hull {
            let d = (0..4)
                .map(|i| seg_distance(*p, quad[i], quad[(i + 1) % 4]))
                .fold(f64::INFINITY, f64::min);
            if d > tol {
                self.stats.not_quad += 1;
                return None;
            }
        }
        // Sub-pixel refinement in normalised coordinates.
        let mut quad_n = [Vector2::zeros(); 4];
        for i in 0..4 {
            quad_n[i] = lens.pixel_to_normalized(quad[i])?;
        }
        let Some(first) = refine_quad(img, lens, &quad_n, &self.refine) else {
            self.stats.refine_failed += 1;
            return None;
        };
        // Second round centred on the refined edges: the hull's corners are rounded by blur, so the
        // first round's profiles may sit off-centre.
        let mut narrow = self.refine;
        narrow.profile.search_px = 1.5;
        let refined = refine_quad(img, lens, &first.corners_n, &narrow).unwrap_or(first);
        // Decode through the homography from tag-local cell coordinates to normalised coordinates.
        let Some((code, margin)) = self.sample_code(img, lens, &refined.corners_n) else {
            self.stats.sample_failed += 1;
            return None;
        };
        if margin < self.cfg.min_bit_margin {
            self.stats.low_margin += 1;
            return None;
        }
        let Some(dec) = self.family.decode(code, self.cfg.max_hamming) else {
            self.stats.no_code += 1;
            return None;
        };
        let r = dec.rotation as usize;
        let corners = [0, 1, 2, 3].map(|i| refined.corners[(i + r) % 4]);
        Some(Detection {
            id: dec.id,
            corners,
            hamming: dec.hamming,
            bit_margin: margin,
            edge_rms_px: refined.edge_rms_px,
        })
    }

    /// Reads the data bits; returns the code and the smallest bit margin.
    fn sample_code(
        &self,
        img: &GrayImage,
        lens: &dyn Lens,
        corners_n: &[Vector2<f64>; 4],
    ) -> Option<(u64, f64)> {
        let fam = &self.family;
        let wb = fam.width_at_border as f64;
        let hw = wb / 2.0;
        // Tag-local cell coordinates: the black square spans [−wb/2, wb/2]².
        let hmat = square_homography(hw, corners_n)?;
        let at = |x: f64, y: f64| -> Option<f64> {
            let q = hmat * Vector3::new(x, y, 1.0);
            if q.z.abs() < 1e-12 {
                return None;
            }
            bilinear(
                img,
                lens.normalized_to_pixel(Vector2::new(q.x / q.z, q.y / q.z)),
            )
        };
        // Black model from the border ring's cell centres, white from just outside the black square;
        // both as planes a + b·x + c·y so glare and vignetting gradients across a tag cancel.
        let mut black = PlaneFit::default();
        let mut white = PlaneFit::default();
        let n = fam.width_at_border;
        let edge_in = -hw + 0.5;
        let edge_out = hw + 0.3;
        for k in 0..n {
            let s = -hw + 0.5 + k as f64;
            for (x, y) in [(s, edge_in), (s, -edge_in), (edge_in, s), (-edge_in, s)] {
                black.add(x, y, at(x, y)?);
            }
            if k > 0 && k + 1 < n {
                for (x, y) in [(s, -edge_out), (s, edge_out), (-edge_out, s), (edge_out, s)] {
                    white.add(x, y, at(x, y)?);
                }
            }
        }
        let bp = black.solve()?;
        let wp = white.solve()?;
        let b_off = (fam.total_width - fam.width_at_border) / 2;
        let mut code = 0u64;
        let mut margin = f64::INFINITY;
        for i in 0..fam.nbits {
            let (row, col) = (fam.bit_y[i] as usize + b_off, fam.bit_x[i] as usize + b_off);
            // Cell centre in local coordinates (bitmap cell c spans [c − total/2, c + 1 − total/2]).
            let tw = fam.total_width as f64 / 2.0;
            let (x, y) = (col as f64 + 0.5 - tw, row as f64 + 0.5 - tw);
            let v = at(x, y)?;
            let (lb, lw) = (eval_plane(&bp, x, y), eval_plane(&wp, x, y));
            let range = lw - lb;
            if !(range > self.cfg.min_contrast_dn * 0.5) {
                return None;
            }
            let t = 0.5 * (lb + lw);
            let bit = v > t;
            margin = margin.min((v - t).abs() / range);
            code = (code << 1) | bit as u64;
        }
        Some((code, margin))
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        parent[hi as usize] = lo;
    }
}

/// Least-squares plane v = a + b·x + c·y.
#[derive(Default)]
struct PlaneFit {
    ata: SMatrix<f64, 3, 3>,
    atb: SVector<f64, 3>,
}

impl PlaneFit {
    fn add(&mut self, x: f64, y: f64, v: f64) {
        let r = SVector::<f64, 3>::new(1.0, x, y);
        self.ata += r * r.transpose();
        self.atb += r * v;
    }
    fn solve(&self) -> Option<SVector<f64, 3>> {
        self.ata.try_inverse().map(|m| m * self.atb)
    }
}

fn eval_plane(p: &SVector<f64, 3>, x: f64, y: f64) -> f64 {
    p[0] + p[1] * x + p[2] * y
}

/// Homography mapping the square with corners (−h, −h), (h, −h), (h, h), (−h, h) onto `dst`, in
/// closed form (Heckbert's square-to-quad map); `None` when three corners of `dst` are collinear.
///
/// The same map as [`homography4`] up to scale and rounding, without its 8×8 solve: the tracker builds
/// one per tag and frame.
pub fn square_homography(h: f64, dst: &[Vector2<f64>; 4]) -> Option<Matrix3<f64>> {
    let [p0, p1, p2, p3] = *dst;
    let (d1, d2) = (p1 - p2, p3 - p2);
    let sum = p0 - p1 + p2 - p3;
    let den = d1.perp(&d2);
    if !(den.abs() > 1e-300) || !(h > 0.0) {
        return None;
    }
    let g = sum.perp(&d2) / den;
    let k = d1.perp(&sum) / den;
    // Unit square (u, v) ∈ [0, 1]² onto the quad, then (x, y) ∈ [−h, h]² onto the unit square.
    let unit = Matrix3::new(
        p1.x - p0.x + g * p1.x,
        p3.x - p0.x + k * p3.x,
        p0.x,
        p1.y - p0.y + g * p1.y,
        p3.y - p0.y + k * p3.y,
        p0.y,
        g,
        k,
        1.0,
    );
    let s = 0.5 / h;
    let to_unit = Matrix3::new(s, 0.0, 0.5, 0.0, s, 0.5, 0.0, 0.0, 1.0);
    let m = unit * to_unit;
    m.iter().all(|v| v.is_finite()).then_some(m)
}

/// Homography mapping the four `src` points onto the four `dst` points (exact, via an 8×8 solve).
pub fn homography4(src: &[Vector2<f64>; 4], dst: &[Vector2<f64>; 4]) -> Option<Matrix3<f64>> {
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for i in 0..4 {
        let (x, y) = (src[i].x, src[i].y);
        let (u, v) = (dst[i].x, dst[i].y);
        a.set_row(
            2 * i,
            &nalgebra::RowSVector::<f64, 8>::from_row_slice(&[
                x,
                y,
                1.0,
                0.0,
                0.0,
                0.0,
                -u * x,
                -u * y,
            ]),
        );
        a.set_row(
            2 * i + 1,
            &nalgebra::RowSVector::<f64, 8>::from_row_slice(&[
                0.0,
                0.0,
                0.0,
                x,
                y,
                1.0,
                -v * x,
                -v * y,
            ]),
        );
        b[2 * i] = u;
        b[2 * i + 1] = v;
    }
    let hv = a.lu().solve(&b)?;
    Some(Matrix3::new(
        hv[0], hv[1], hv[2], hv[3], hv[4], hv[5], hv[6], hv[7], 1.0,
    ))
}

/// Andrew's monotone chain; `pts` is reordered, the hull is written counter-clockwise in y-up terms.
fn convex_hull(pts: &mut [Vector2<f64>], hull: &mut Vec<Vector2<f64>>) {
    hull.clear();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>| (a - o).perp(&(b - o));
    for &p in pts.iter() {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower = hull.len() + 1;
    for &p in pts.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop();
}

/// Four hull vertices approximating the largest inscribed quadrilateral, ordered clockwise on screen
/// (positive shoelace area with y down).
fn quad_from_hull(hull: &[Vector2<f64>]) -> Option<[Vector2<f64>; 4]> {
    let n = hull.len();
    if n < 4 {
        return None;
    }
    // Diagonal: the farthest pair.
    let (mut ia, mut ib, mut best) = (0, 0, -1.0);
    for i in 0..n {
        for j in i + 1..n {
            let d = (hull[i] - hull[j]).norm_squared();
            if d > best {
                best = d;
                ia = i;
                ib = j;
            }
        }
    }
    let (a, b) = (hull[ia], hull[ib]);
    let dir = b - a;
    // Farthest from the diagonal on either side.
    let (mut ic, mut cbest, mut id, mut dbest) = (usize::MAX, 0.0, usize::MAX, 0.0);
    for (i, p) in hull.iter().enumerate() {
        let s = dir.perp(&(p - a));
        if s > cbest {
            cbest = s;
            ic = i;
        }
        if -s > dbest {
            dbest = -s;
            id = i;
        }
    }
    if ic == usize::MAX || id == usize::MAX {
        return None;
    }
    // Refine: move each vertex to the hull point maximising the quad's area with the others fixed.
    let mut q = [a, hull[ic], b, hull[id]];
    for _ in 0..2 {
        for k in 0..4 {
            let (prev, next) = (q[(k + 3) % 4], q[(k + 1) % 4]);
            let side = (q[k] - prev).perp(&(next - prev)).signum();
            let mut best_p = q[k];
            let mut best_a = (q[k] - prev).perp(&(next - prev)) * side;
            for p in hull {
                let ar = (p - prev).perp(&(next - prev)) * side;
                if ar > best_a {
                    best_a = ar;
                    best_p = *p;
                }
            }
            q[k] = best_p;
        }
    }
    let area2: f64 = (0..4).map(|i| q[i].perp(&q[(i + 1) % 4])).sum();
    if area2.abs() < 1.0 {
        return None;
    }
    if area2 < 0.0 {
        q.reverse();
    }
    Some(q)
}

fn seg_distance(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_maps_the_four_points() {
        let src = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(1.0, 1.0),
            Vector2::new(0.0, 1.0),
        ];
        let dst = [
            Vector2::new(10.0, 5.0),
            Vector2::new(30.0, 6.0),
            Vector2::new(28.0, 27.0),
            Vector2::new(9.0, 24.0),
        ];
        let h = homography4(&src, &dst).unwrap();
        for i in 0..4 {
            let q = h * Vector3::new(src[i].x, src[i].y, 1.0);
            assert!((Vector2::new(q.x / q.z, q.y / q.z) - dst[i]).norm() < 1e-9);
        }
    }

    proptest::proptest! {
        /// The closed-form square map sends the square's corners onto the quad's, and agrees with the
        /// general 8×8 solve at interior points, on any convex quad: a square of half-size `a` with each
        /// corner moved by up to 0.3·a per axis (never across the diagonal of its neighbours).
        #[test]
        fn the_square_homography_is_the_general_one(
            h in 0.2f64..20.0,
            cx in -50.0f64..50.0,
            cy in -50.0f64..50.0,
            a in 1.0f64..30.0,
            jitter in proptest::collection::vec((-0.3f64..0.3, -0.3f64..0.3), 4),
            (u, v) in (-1.0f64..1.0, -1.0f64..1.0),
        ) {
            let signs = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
            let dst: [Vector2<f64>; 4] = std::array::from_fn(|i| {
                Vector2::new(
                    cx + a * (signs[i].0 + jitter[i].0),
                    cy + a * (signs[i].1 + jitter[i].1),
                )
            });
            let src = [
                Vector2::new(-h, -h),
                Vector2::new(h, -h),
                Vector2::new(h, h),
                Vector2::new(-h, h),
            ];
            let closed = square_homography(h, &dst).unwrap();
            let general = homography4(&src, &dst).unwrap();
            let map = |m: &Matrix3<f64>, p: Vector2<f64>| {
                let q = m * Vector3::new(p.x, p.y, 1.0);
                Vector2::new(q.x / q.z, q.y / q.z)
            };
            for i in 0..4 {
                let e = (map(&closed, src[i]) - dst[i]).norm();
                proptest::prop_assert!(e < 1e-9 * (1.0 + cx.abs() + cy.abs()), "corner {}: {}", i, e);
            }
            let p = Vector2::new(u * h, v * h);
            let e = (map(&closed, p) - map(&general, p)).norm();
            proptest::prop_assert!(e < 1e-8 * (1.0 + cx.abs() + cy.abs()), "interior: {}", e);
        }
    }

    #[test]
    fn a_square_homography_of_a_degenerate_quad_is_none() {
        let line = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(2.0, 0.0),
            Vector2::new(3.0, 0.0),
        ];
        assert!(square_homography(1.0, &line).is_none());
        let quad = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(1.0, 1.0),
            Vector2::new(0.0, 1.0),
        ];
        assert!(square_homography(0.0, &quad).is_none());
        assert!(square_homography(f64::NAN, &quad).is_none());
    }

    #[test]
    fn an_elongated_dark_bar_is_counted_as_a_bad_shape() {
        // 80 × 20 px: large and dark enough to be a candidate, but a side ratio of 4 (> 3) is no tag.
        let img = GrayImage::from_fn(200, 120, |x, y| {
            image::Luma([if (40..120).contains(&x) && (40..60).contains(&y) {
                20
            } else {
                230
            }])
        });
        let mut det = Detector::new(TagFamily::tag25h9(), DetectorConfig::default()).unwrap();
        let mut out = Vec::new();
        det.detect(&img, None, &mut out);
        assert!(out.is_empty());
        let stats = det.stats();
        assert_eq!(
            (stats.candidates, stats.bad_shape, stats.decoded),
            (1, 1, 0),
            "{stats:?}"
        );
    }

    #[test]
    fn hull_and_quad_of_a_rotated_square() {
        let c = Vector2::new(50.0, 50.0);
        let ang: f64 = 0.3;
        let (s, co) = ang.sin_cos();
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                let l = Vector2::new(i as f64 - 19.5, j as f64 - 19.5) * 0.5;
                pts.push(c + Vector2::new(co * l.x - s * l.y, s * l.x + co * l.y));
            }
        }
        let mut hull = Vec::new();
        convex_hull(&mut pts, &mut hull);
        let q = quad_from_hull(&hull).unwrap();
        let area2: f64 = (0..4).map(|i| q[i].perp(&q[(i + 1) % 4])).sum();
        assert!(area2 > 0.0, "clockwise on screen");
        for i in 0..4 {
            let side = (q[(i + 1) % 4] - q[i]).norm();
            assert!((side - 19.5).abs() < 0.5, "side {side}");
        }
    }
}
