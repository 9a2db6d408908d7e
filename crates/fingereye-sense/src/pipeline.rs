//! The per-module sensing pipeline: acquisition, board-aware tracking, pooled pose and deformation.

use std::time::{Duration, Instant};

use fingereye_tags::{BoardLayout, Detection, Detector, DetectorConfig, TagFamily};
use image::GrayImage;
use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::{
    camera::CameraModel,
    deformation::{Deformation, TareAccumulator, TareReference},
    error::SenseError,
    pnp::{PnpConfig, PnpError, PnpSolver, PoseEstimate, TagCorrespondence},
    tracker::{Tracker, TrackerConfig},
};

/// Everything that tunes the pipeline; every field has a default, so an empty TOML is valid.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Full-frame detector used for acquisition.
    pub detector: DetectorConfig,
    /// Board-aware tracker used on every frame after a pose is known.
    pub tracker: TrackerConfig,
    /// Pooled pose solver.
    pub pnp: PnpConfig,
    /// Quality gate on the pose.
    pub quality: QualityConfig,
}

/// When a pose counts as valid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QualityConfig {
    /// Largest accepted RMS reprojection error over the used corners, pixels (default: 1.0).
    pub max_rms_px: f64,
    /// Fewest tags for a valid pose (default: 3); fewer gives a pose flagged invalid.
    pub min_tags: usize,
}

impl Default for QualityConfig {
    fn default() -> Self {
        Self {
            max_rms_px: 1.0,
            min_tags: 3,
        }
    }
}

impl SensorConfig {
    /// Parses a TOML configuration and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, SenseError> {
        let cfg: Self = toml::from_str(text).map_err(|e| SenseError::Toml {
            what: "sensor config",
            source: Box::new(e),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value against its rule.
    pub fn validate(&self) -> Result<(), SenseError> {
        self.detector.validate()?;
        self.tracker.validate()?;
        self.pnp.validate()?;
        if !(self.quality.max_rms_px > 0.0 && self.quality.max_rms_px.is_finite()) {
            return Err(SenseError::config(
                "quality.max_rms_px",
                self.quality.max_rms_px,
                "must be finite and > 0",
            ));
        }
        if self.quality.min_tags == 0 {
            return Err(SenseError::config(
                "quality.min_tags",
                self.quality.min_tags,
                "must be ≥ 1",
            ));
        }
        Ok(())
    }
}

/// How a frame's tags were found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackMode {
    /// Full-frame detection (first frame, or tracking was lost).
    Acquire,
    /// Board-aware tracking from the previous pose.
    Track,
}

/// Why a frame has no valid pose.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum InvalidReason {
    /// No tag of the layout was found.
    NoTags,
    /// Fewer tags than the quality gate needs.
    TooFewTags {
        /// Tags used by the solver.
        used: usize,
        /// Tags needed.
        needed: usize,
    },
    /// The pooled reprojection error is above the gate.
    HighReprojection {
        /// RMS reprojection error, pixels.
        rms_px: f64,
        /// The gate, pixels.
        max_px: f64,
    },
    /// The pose solver failed.
    Solver {
        /// The solver's message.
        message: String,
    },
}

impl std::fmt::Display for InvalidReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoTags => write!(f, "no tags found"),
            Self::TooFewTags { used, needed } => {
                write!(f, "too few tags: {used} used, {needed} needed")
            }
            Self::HighReprojection { rms_px, max_px } => {
                write!(f, "reprojection RMS {rms_px:.3} px above {max_px:.3} px")
            }
            Self::Solver { message } => write!(f, "pose solver failed: {message}"),
        }
    }
}

/// One accepted tag of a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagReport {
    /// Tag id in the family.
    pub id: u32,
    /// Corners in pixels (OpenCV convention), tag-local order TL, TR, BR, BL.
    pub corners: [Vector2<f64>; 4],
    /// RMS distance of the edge samples to the fitted edges, pixels.
    pub edge_rms_px: f64,
    /// Whether the pose solver kept this tag.
    pub used: bool,
}

/// What the pipeline reports for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameReport {
    /// Frame index since the sensor was created.
    pub frame: u64,
    /// How the tags were found.
    pub mode: TrackMode,
    /// Accepted tags with corners: with a valid pose, only those the pose solver kept.
    pub tags: Vec<TagReport>,
    /// Pooled plate pose, when one could be computed.
    pub pose: Option<PoseEstimate>,
    /// Whether the pose passed the quality gate.
    pub valid: bool,
    /// Why it did not, when it did not.
    pub invalid_reason: Option<InvalidReason>,
    /// ΔL against the tare reference, when a reference is set and the pose is valid.
    pub deformation: Option<Deformation>,
    /// Processing time of this frame.
    pub elapsed: Duration,
}

impl FrameReport {
    fn empty() -> Self {
        Self {
            frame: 0,
            mode: TrackMode::Acquire,
            tags: Vec::with_capacity(64),
            pose: None,
            valid: false,
            invalid_reason: Some(InvalidReason::NoTags),
            deformation: None,
            elapsed: Duration::ZERO,
        }
    }
}

/// Rolling per-frame timing statistics.
#[derive(Clone, Debug)]
pub struct TimingStats {
    window: Vec<(Duration, TrackMode)>,
    next: usize,
    /// Frames processed in total.
    pub frames: u64,
    /// Frames that ran full-frame acquisition.
    pub acquisitions: u64,
}

/// Summary of [`TimingStats`] over its window, seconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TimingSummary {
    /// Frames in the window.
    pub frames: usize,
    /// Median processing time, s.
    pub median_s: f64,
    /// 95th percentile, s.
    pub p95_s: f64,
    /// Worst, s.
    pub max_s: f64,
}

impl TimingStats {
    const WINDOW: usize = 4096;

    fn new() -> Self {
        Self {
            window: Vec::with_capacity(Self::WINDOW),
            next: 0,
            frames: 0,
            acquisitions: 0,
        }
    }

    fn push(&mut self, d: Duration, mode: TrackMode) {
        self.frames += 1;
        if mode == TrackMode::Acquire {
            self.acquisitions += 1;
        }
        if self.window.len() < Self::WINDOW {
            self.window.push((d, mode));
        } else {
            self.window[self.next] = (d, mode);
        }
        self.next = (self.next + 1) % Self::WINDOW;
    }

    /// Median, p95 and max over the window, for frames of `mode` (all frames when `None`).
    pub fn summary(&self, mode: Option<TrackMode>) -> TimingSummary {
        let mut v: Vec<f64> = self
            .window
            .iter()
            .filter(|(_, m)| mode.is_none_or(|want| *m == want))
            .map(|(d, _)| d.as_secs_f64())
            .collect();
        v.sort_by(f64::total_cmp);
        let pick = |q: f64| {
            if v.is_empty() {
                0.0
            } else {
                v[((v.len() - 1) as f64 * q).round() as usize]
            }
        };
        TimingSummary {
            frames: v.len(),
            median_s: pick(0.5),
            p95_s: pick(0.95),
            max_s: pick(1.0),
        }
    }
}

/// One FingerEye tip camera's sensing pipeline: feed frames in order, read poses and ΔL.
pub struct PlateSensor {
    camera: CameraModel,
    layout: BoardLayout,
    cfg: SensorConfig,
    detector: Detector,
    tracker: Tracker,
    solver: PnpSolver,
    reference: Option<TareReference>,
    last_pose: Option<Isometry3<f64>>,
    report: FrameReport,
    detections: Vec<Detection>,
    correspondences: Vec<TagCorrespondence>,
    /// Pose buffers the solver writes into (the third keeps the report's buffer while it has no pose).
    scratch: [PoseEstimate; 3],
    /// The detector's tags while the acquisition's tracking pass runs.
    saved_tags: Vec<TagReport>,
    timing: TimingStats,
}

impl PlateSensor {
    /// Builds a sensor for one camera and board; validates every input.
    pub fn new(
        camera: CameraModel,
        layout: BoardLayout,
        family: TagFamily,
        cfg: SensorConfig,
    ) -> Result<Self, SenseError> {
        camera.validate()?;
        layout.validate(&family)?;
        cfg.validate()?;
        let detector = Detector::new(family.clone(), cfg.detector.clone())?;
        let tracker = Tracker::new(&layout, &family, cfg.tracker.clone())?;
        let solver = PnpSolver::new(cfg.pnp.clone())?;
        Ok(Self {
            camera,
            layout,
            cfg,
            detector,
            tracker,
            solver,
            reference: None,
            last_pose: None,
            report: FrameReport::empty(),
            detections: Vec::with_capacity(64),
            correspondences: Vec::with_capacity(64),
            scratch: [
                PoseEstimate::empty(),
                PoseEstimate::empty(),
                PoseEstimate::empty(),
            ],
            saved_tags: Vec::with_capacity(64),
            timing: TimingStats::new(),
        })
    }

    /// The camera model in use.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The board layout in use.
    pub fn layout(&self) -> &BoardLayout {
        &self.layout
    }

    /// Forgets the previous pose, so the next frame runs full-frame acquisition.
    pub fn reset_tracking(&mut self) {
        self.last_pose = None;
    }

    /// Sets the no-contact reference used for ΔL.
    pub fn set_reference(&mut self, reference: TareReference) {
        self.reference = Some(reference);
    }

    /// Drops the tare reference (ΔL is not reported until a new one is set).
    pub fn clear_reference(&mut self) {
        self.reference = None;
    }

    /// Tares over no-contact frames: processes them in order from a fresh tracking state, averages the
    /// valid poses into the reference ([`TareReference::from_poses`]), sets it and resets tracking for the
    /// frames that follow. Fails with [`SenseError::EmptyTare`] when no frame gives a valid pose (the old
    /// reference is then kept).
    pub fn tare(&mut self, images: &[GrayImage]) -> Result<&TareReference, SenseError> {
        self.reset_tracking();
        let mut tare = TareAccumulator::new(images.len());
        for image in images {
            tare.offer(self.process(image)?);
        }
        self.reset_tracking();
        Ok(self.reference.insert(tare.reference()?))
    }

    /// The current tare reference, if any.
    pub fn reference(&self) -> Option<&TareReference> {
        self.reference.as_ref()
    }

    /// Effective blur σ of the edge profiles the tracker estimated on the last frame, px.
    pub fn blur_sigma_px(&self) -> f64 {
        self.tracker.blur_sigma_px()
    }

    /// Per-frame timing statistics.
    pub fn timing(&self) -> &TimingStats {
        &self.timing
    }

    /// Processes the next frame of the video and returns its report (valid until the next call).
    pub fn process(&mut self, image: &GrayImage) -> Result<&FrameReport, SenseError> {
        SenseError::check_image_size(&self.camera, image)?;
        let start = Instant::now();
        let frame = self.timing.frames;
        let mut mode = TrackMode::Track;
        // Tracking starts from the last pose. (A constant-velocity prediction was tried: a fresh,
        // single-pass measurement of the edges follows its prediction slightly near the tag corners, and
        // the extrapolation turned that into a diverging loop on a static plate.)
        let mut outcome = match self.last_pose {
            Some(prior) => self.track_and_solve(image, &prior),
            None => Err(InvalidReason::NoTags),
        };
        if outcome.is_err() {
            mode = TrackMode::Acquire;
            outcome = self.acquire(image);
        }
        if let Ok(slot) = outcome {
            if self.cfg.tracker.size_correction
                && self.scratch[slot].tags_used >= 4
                && gate(&self.cfg.quality, &self.scratch[slot]).is_none()
            {
                outcome = Ok(self.correct_tag_sizes(slot));
            }
        }
        let report = &mut self.report;
        report.frame = frame;
        report.mode = mode;
        report.deformation = None;
        match outcome {
            Ok(slot) => {
                if report.pose.is_none() {
                    report.pose = Some(std::mem::replace(
                        &mut self.scratch[2],
                        PoseEstimate::empty(),
                    ));
                }
                let pose = &mut self.scratch[slot];
                report.invalid_reason = gate(&self.cfg.quality, pose);
                report.valid = report.invalid_reason.is_none();
                if report.valid {
                    // Tags the solver rejected as outliers did not fit the board: they are not reported
                    // (their ids stay in `pose.rejected_ids`).
                    report.tags.retain(|t| t.used);
                    self.last_pose = Some(pose.camera_from_plate);
                    report.deformation = self
                        .reference
                        .as_ref()
                        .map(|r| r.deformation(&pose.camera_from_plate));
                } else {
                    self.last_pose = None;
                }
                // Swap buffers rather than clone: no allocation per frame once warmed up.
                if let Some(p) = &mut report.pose {
                    std::mem::swap(p, pose);
                }
            }
            Err(reason) => {
                // Keep the buffer for the next valid frame.
                if let Some(p) = report.pose.take() {
                    self.scratch[2] = p;
                }
                report.valid = false;
                report.invalid_reason = Some(reason);
                self.last_pose = None;
            }
        }
        report.elapsed = start.elapsed();
        self.timing.push(report.elapsed, mode);
        Ok(&self.report)
    }

    /// Removes each used tag's apparent growth or shrinkage against the pooled pose, then re-solves;
    /// returns the slot of the pose to report.
    ///
    /// A printed black square does not change size, so a tag whose corners all sit inward (or outward)
    /// of the board pose's reprojection shows an edge-location bias: saturated whites clip the edge
    /// profile and pull it toward the dark side by up to 0.5 px, and what the blur model leaves over.
    /// That one radial mode per tag is measured against the pose (which the tag centres fix) and taken
    /// out; the other seven degrees of freedom of the four corners stay as measured.
    fn correct_tag_sizes(&mut self, slot: usize) -> usize {
        let pose = self.scratch[slot].camera_from_plate;
        self.saved_tags.clear();
        self.saved_tags.extend_from_slice(&self.report.tags);
        for t in self.report.tags.iter_mut().filter(|t| t.used) {
            let Some(placement) = self.layout.tag(t.id) else {
                continue;
            };
            let object = self.layout.corners(placement);
            let centre = t.corners.iter().sum::<Vector2<f64>>() / 4.0;
            let mut shift = 0.0;
            let mut dirs = [Vector2::zeros(); 4];
            let mut ok = true;
            for k in 0..4 {
                let Some(r) = self
                    .camera
                    .project(&(pose * Point3::new(object[k].x, object[k].y, 0.0)).coords)
                else {
                    ok = false;
                    break;
                };
                let d = t.corners[k] - centre;
                let n = d.norm();
                if !(n > 0.0) {
                    ok = false;
                    break;
                }
                dirs[k] = d / n;
                shift += (t.corners[k] - r).dot(&dirs[k]) / 4.0;
            }
            if ok {
                for k in 0..4 {
                    t.corners[k] -= dirs[k] * shift;
                }
            }
        }
        let other = if slot == 0 { 1 } else { 0 };
        match self.solve(Some(&pose), other) {
            Ok(()) if gate(&self.cfg.quality, &self.scratch[other]).is_none() => other,
            _ => {
                std::mem::swap(&mut self.report.tags, &mut self.saved_tags);
                slot
            }
        }
    }

    /// Tracks every layout tag from `prior`, then solves into scratch slot 0; `Err` means tracking is
    /// lost.
    fn track_and_solve(
        &mut self,
        image: &GrayImage,
        prior: &Isometry3<f64>,
    ) -> Result<usize, InvalidReason> {
        self.report.tags.clear();
        self.tracker
            .track(image, &self.camera, prior, &mut self.report.tags, false);
        self.solve(Some(prior), 0)?;
        match gate(&self.cfg.quality, &self.scratch[0]) {
            None => Ok(0),
            Some(reason) => Err(reason),
        }
    }

    /// Full-frame detection, a first pose, then one tracking pass at that pose for sub-pixel corners and
    /// the tags the detector missed. Returns the scratch slot holding the pose.
    fn acquire(&mut self, image: &GrayImage) -> Result<usize, InvalidReason> {
        self.detections.clear();
        self.detector
            .detect(image, Some(&self.camera), &mut self.detections);
        self.report.tags.clear();
        for d in &self.detections {
            if self.layout.index_of(d.id).is_some()
                && !self.report.tags.iter().any(|t| t.id == d.id)
            {
                self.report.tags.push(TagReport {
                    id: d.id,
                    corners: d.corners,
                    edge_rms_px: d.edge_rms_px,
                    used: false,
                });
            }
        }
        if self.report.tags.is_empty() {
            return Err(InvalidReason::NoTags);
        }
        self.solve(None, 0)?;
        let first = self.scratch[0].camera_from_plate;
        let first_used = self.scratch[0].tags_used;
        // The tracker refines from the detector's pose and recovers tags whose decode failed; keep the
        // detector's answer if the refined pass is worse.
        self.saved_tags.clear();
        self.saved_tags.extend_from_slice(&self.report.tags);
        self.report.tags.clear();
        self.tracker
            .track(image, &self.camera, &first, &mut self.report.tags, true);
        match self.solve(Some(&first), 1) {
            Ok(())
                if self.scratch[1].tags_used >= first_used
                    && gate(&self.cfg.quality, &self.scratch[1]).is_none() =>
            {
                Ok(1)
            }
            _ => {
                // Slot 0 still holds the detector's pose, and the saved tags their `used` flags.
                std::mem::swap(&mut self.report.tags, &mut self.saved_tags);
                Ok(0)
            }
        }
    }

    /// Pooled PnP over `self.report.tags` into scratch slot `slot`; marks which tags were used.
    fn solve(
        &mut self,
        initial: Option<&Isometry3<f64>>,
        slot: usize,
    ) -> Result<(), InvalidReason> {
        self.correspondences.clear();
        for t in &self.report.tags {
            let Some(placement) = self.layout.tag(t.id) else {
                continue;
            };
            let c = self.layout.corners(placement);
            self.correspondences.push(TagCorrespondence {
                tag_id: t.id,
                object: c.map(|p| Vector3::new(p.x, p.y, 0.0)),
                image: t.corners,
            });
        }
        if self.correspondences.is_empty() {
            return Err(InvalidReason::NoTags);
        }
        let out = &mut self.scratch[slot];
        match self
            .solver
            .solve_into(&self.camera, &self.correspondences, initial, out)
        {
            Ok(()) => {
                for t in &mut self.report.tags {
                    t.used = out.used_ids.contains(&t.id);
                }
                Ok(())
            }
            Err(PnpError::TooFewTags { seen, needed }) => {
                Err(InvalidReason::TooFewTags { used: seen, needed })
            }
            Err(e) => Err(InvalidReason::Solver {
                message: e.to_string(),
            }),
        }
    }
}

/// Applies the quality gate to a solved pose.
fn gate(q: &QualityConfig, pose: &PoseEstimate) -> Option<InvalidReason> {
    if pose.tags_used < q.min_tags {
        Some(InvalidReason::TooFewTags {
            used: pose.tags_used,
            needed: q.min_tags,
        })
    } else if pose.rms_px > q.max_rms_px {
        Some(InvalidReason::HighReprojection {
            rms_px: pose.rms_px,
            max_px: q.max_rms_px,
        })
    } else {
        None
    }
}
