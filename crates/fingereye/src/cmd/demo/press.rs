//! The `fingereye demo` scenario: a simulated FingerEye plate, tared and then pressed through a known
//! sequence of deformations, rendered through the camera model with blur and noise and run through one
//! [`PlateSensor`](fingereye_sense::PlateSensor) as a video.
//!
//! Frames: the true plate pose of press frame k is `camera_from_plate = camera_from_reference · ΔL_k`
//! (ΔL as in `design.md`: translation [δx, δy, δz] in the reference plate frame, rotation vector
//! [δθx, δθy, δθz]; press depth = −δz). The estimated ΔL is the sensor's, against its own tare over
//! `tare_frames` no-contact frames.

use std::f64::consts::PI;

use anyhow::{bail, Context, Result};
use fingereye_sense::{CameraModel, SensorConfig, TagReport, TrackMode};
use fingereye_tags::render::{self, Occluder, RenderOptions};
use image::GrayImage;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::Serialize;

use crate::input_files::Board;
use crate::sense_output::{median, mode_name};
use crate::sense_session::Session;
use fingereye_sense::wrench::simulate::{nearest_distance, nominal_pose};

/// The demo camera model: the simulated FingerEye tip camera (see [`CameraModel::simulated_tip`]).
pub fn demo_camera() -> Result<CameraModel> {
    let camera = CameraModel::simulated_tip();
    camera.validate().context("the built-in demo camera")?;
    Ok(camera)
}

/// What the demo simulates.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DemoConfig {
    /// No-contact frames averaged into the tare (default: 10).
    pub tare_frames: usize,
    /// Frames of the press sequence (default: 30).
    pub press_frames: usize,
    /// Nearest plate distance tried for the nominal pose, m (default: 0.010); increased in 0.5 mm steps
    /// until every tag of every frame is inside the image.
    pub min_distance_m: f64,
    /// Deepest press, m (default: 0.8e-3).
    pub max_press_m: f64,
    /// Largest shear δx, δy, m (default: 0.2e-3).
    pub max_shear_m: f64,
    /// Largest tilt δθx, δθy, rad (default: 0.020).
    pub max_tilt_rad: f64,
    /// Gaussian blur of the rendered frames, px (default: 0.8).
    pub blur_px: f64,
    /// Read noise of the rendered frames, DN (default: 1.5).
    pub read_noise_dn: f64,
    /// Press frames with a dark contact blob over part of the ring (default: 13..=16).
    pub occluded_frames: Vec<usize>,
    /// Seed of the noise (each frame adds its index).
    pub seed: u64,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            tare_frames: 10,
            press_frames: 30,
            min_distance_m: 0.010,
            max_press_m: 0.8e-3,
            max_shear_m: 0.2e-3,
            max_tilt_rad: 0.020,
            blur_px: 0.8,
            read_noise_dn: 1.5,
            occluded_frames: vec![13, 14, 15, 16],
            seed: 1,
        }
    }
}

/// A deformation ΔL: translation (m) and rotation vector (rad) in the reference plate frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TrueDeformation {
    /// [δx, δy, δz], m.
    pub translation: [f64; 3],
    /// [δθx, δθy, δθz], rad.
    pub rotation: [f64; 3],
}

impl TrueDeformation {
    /// As the transform `reference_from_plate`.
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.translation)),
            UnitQuaternion::from_scaled_axis(Vector3::from(self.rotation)),
        )
    }

    /// Press depth, m (= −δz).
    pub fn press_depth(&self) -> f64 {
        -self.translation[2]
    }
}

/// The known deformation of press frame `k` of `n`: press depth `max_press·sin(πs)` (0 → max → 0,
/// s = k/(n−1)), shear and tilt varying with s inside their bounds, zero at both ends.
pub fn press_deformation(cfg: &DemoConfig, k: usize) -> TrueDeformation {
    let s = if cfg.press_frames > 1 {
        k as f64 / (cfg.press_frames - 1) as f64
    } else {
        0.0
    };
    let p = (PI * s).sin();
    TrueDeformation {
        translation: [
            cfg.max_shear_m * (2.0 * PI * s).sin(),
            cfg.max_shear_m * p * (PI * s).cos(),
            -cfg.max_press_m * p,
        ],
        rotation: [
            cfg.max_tilt_rad * p * (PI * s).cos(),
            -cfg.max_tilt_rad * (2.0 * PI * s).sin(),
            0.25 * cfg.max_tilt_rad * p,
        ],
    }
}

/// [`nearest_distance`] over the demo's press sequence.
pub fn choose_distance(camera: &CameraModel, board: &Board, cfg: &DemoConfig) -> Result<f64> {
    let presses: Vec<Isometry3<f64>> = (0..cfg.press_frames)
        .map(|k| press_deformation(cfg, k).isometry())
        .collect();
    Ok(nearest_distance(
        camera,
        &board.layout,
        cfg.min_distance_m,
        &presses,
    )?)
}

/// The rendering options of one frame: default print and background, the configured blur and noise,
/// and the given occluders.
pub fn render_options(cfg: &DemoConfig, seed: u64, occluders: Vec<Occluder>) -> RenderOptions {
    RenderOptions {
        blur_sigma_px: cfg.blur_px,
        read_noise_dn: cfg.read_noise_dn,
        occluders,
        seed,
        ..RenderOptions::default()
    }
}

/// A dark contact blob over the ring's right-hand column (tags around x = +10.5 mm, y ≈ 0), where
/// it hides some tags fully and others partly.
pub fn contact_blob(camera: &CameraModel, camera_from_plate: &Isometry3<f64>) -> Option<Occluder> {
    let p = camera_from_plate * Point3::new(0.0105, 0.0005, 0.0);
    if p.z <= 0.0 {
        return None;
    }
    let c = fingereye_tags::Lens::normalized_to_pixel(camera, Vector2::new(p.x / p.z, p.y / p.z));
    Some(Occluder {
        center_px: c,
        radii_px: Vector2::new(22.0, 48.0),
        angle_rad: 0.2,
        level_dn: 25.0,
        softness_px: 3.0,
    })
}

/// One press frame's truth and estimate.
#[derive(Clone, Debug, Serialize)]
pub struct FrameResult {
    /// Index in the press sequence.
    pub index: usize,
    /// The true ΔL.
    pub truth: TrueDeformation,
    /// The estimated ΔL, when the frame was valid.
    pub estimate: Option<TrueDeformation>,
    /// Whether a contact blob was drawn.
    pub occluded: bool,
    /// Tags found.
    pub tags_found: usize,
    /// Tags used by the pose.
    pub tags_used: usize,
    /// "acquire" or "track".
    pub mode: &'static str,
    /// Whether the pose passed the quality gate.
    pub valid: bool,
    /// Why not, when not.
    pub invalid_reason: Option<String>,
    /// Processing time, ms.
    pub time_ms: f64,
}

impl FrameResult {
    /// Estimated − true press depth, m.
    pub fn press_error(&self) -> Option<f64> {
        self.estimate
            .map(|e| e.press_depth() - self.truth.press_depth())
    }

    /// |Δ(δx, δy)|, m.
    pub fn shear_error(&self) -> Option<f64> {
        self.estimate.map(|e| {
            (e.translation[0] - self.truth.translation[0])
                .hypot(e.translation[1] - self.truth.translation[1])
        })
    }

    /// |Δ(δθx, δθy)|, rad.
    pub fn tilt_error(&self) -> Option<f64> {
        self.estimate.map(|e| {
            (e.rotation[0] - self.truth.rotation[0]).hypot(e.rotation[1] - self.truth.rotation[1])
        })
    }
}

/// Max and median of an error, in the unit of the field name.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Median of |error|.
    pub median: f64,
    /// Max of |error|.
    pub max: f64,
}

impl ErrorStats {
    /// Stats of |v| over the values, scaled by `scale`.
    pub fn of(values: impl Iterator<Item = f64>, scale: f64) -> Self {
        let v: Vec<f64> = values.map(|x| x.abs() * scale).collect();
        Self {
            median: median(&v),
            max: v.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// The demo's numbers (written to `summary.json`).
#[derive(Clone, Debug, Serialize)]
pub struct DemoSummary {
    /// The scenario.
    pub config: DemoConfig,
    /// Plate distance of the nominal pose, mm.
    pub distance_mm: f64,
    /// Tare frames with a valid pose.
    pub tare_valid: usize,
    /// Press frames with a valid pose.
    pub frames_valid: usize,
    /// Press frames.
    pub frames: usize,
    /// Press depth error, µm.
    pub press_error_um: ErrorStats,
    /// Shear (δx, δy) error, µm.
    pub shear_error_um: ErrorStats,
    /// Tilt (δθx, δθy) error, mrad.
    pub tilt_error_mrad: ErrorStats,
    /// Median processing time of tracked frames, ms.
    pub median_track_ms: f64,
    /// Median processing time of full-frame acquisition (first frames plus re-acquisitions of a few
    /// press frames after `reset_tracking`), ms.
    pub median_acquire_ms: f64,
    /// Median rendering time of one frame, ms (not part of the pipeline).
    pub median_render_ms: f64,
}

/// Everything the demo produced.
pub struct DemoOutcome {
    /// The scenario's numbers.
    pub summary: DemoSummary,
    /// Per press frame.
    pub frames: Vec<FrameResult>,
    /// The frame chosen for the detections picture, its index and its tags.
    pub picture: (usize, GrayImage, Vec<TagReport>),
}

/// Largest median press-depth error for which the demo counts as working, µm.
pub const SANITY_PRESS_MEDIAN_UM: f64 = 20.0;

/// Runs the scenario: choose the distance, tare, press, re-acquire a few frames for timing.
/// `progress` is called after each press frame with its result.
pub fn run(cfg: &DemoConfig, mut progress: impl FnMut(&FrameResult)) -> Result<DemoOutcome> {
    let camera = demo_camera()?;
    let board = Board::fingereye_default()?;
    let distance = choose_distance(&camera, &board, cfg)?;
    let reference = nominal_pose(distance);
    let mut session = Session::new(camera.clone(), &board, SensorConfig::default())?;
    let mut render_ms = Vec::new();
    let mut render_frame =
        |pose: &Isometry3<f64>, seed: u64, occluders: Vec<Occluder>| -> Result<GrayImage> {
            let t = std::time::Instant::now();
            let img = render::render_plate(
                &camera,
                pose,
                &board.layout,
                &board.family,
                &render_options(cfg, seed, occluders),
            )
            .context("rendering a demo frame")?;
            render_ms.push(t.elapsed().as_secs_f64() * 1e3);
            Ok(img)
        };

    let tare_images: Vec<GrayImage> = (0..cfg.tare_frames)
        .map(|i| {
            render_frame(
                &reference,
                cfg.seed.wrapping_add(1000 + i as u64),
                Vec::new(),
            )
        })
        .collect::<Result<_>>()?;
    let mut acquire_ms = Vec::new();
    let tare = {
        session.begin_tare();
        let mut poses = Vec::new();
        for img in &tare_images {
            let r = session.process(img)?;
            if r.mode == TrackMode::Acquire {
                acquire_ms.push(r.elapsed.as_secs_f64() * 1e3);
            }
            if let (true, Some(p)) = (r.valid, &r.pose) {
                poses.push(p.camera_from_plate);
            }
        }
        session.finish_tare(&poses, tare_images.len())?
    };

    let mut frames = Vec::with_capacity(cfg.press_frames);
    let mut images = Vec::with_capacity(cfg.press_frames);
    let mut track_ms = Vec::new();
    let mut picture: Option<(usize, GrayImage, Vec<TagReport>)> = None;
    let picture_frame = cfg
        .occluded_frames
        .first()
        .copied()
        .unwrap_or(cfg.press_frames / 2);
    for k in 0..cfg.press_frames {
        let truth = press_deformation(cfg, k);
        let pose = reference * truth.isometry();
        let occluded = cfg.occluded_frames.contains(&k);
        let occluders = if occluded {
            contact_blob(&camera, &pose).into_iter().collect()
        } else {
            Vec::new()
        };
        let img = render_frame(&pose, cfg.seed.wrapping_add(k as u64), occluders)?;
        let r = session.process(&img)?;
        let ms = r.elapsed.as_secs_f64() * 1e3;
        match r.mode {
            TrackMode::Acquire => acquire_ms.push(ms),
            TrackMode::Track => track_ms.push(ms),
        }
        let result = FrameResult {
            index: k,
            truth,
            estimate: r
                .deformation
                .as_ref()
                .filter(|_| r.valid)
                .map(|d| TrueDeformation {
                    translation: [d.translation.x, d.translation.y, d.translation.z],
                    rotation: [d.rotation.x, d.rotation.y, d.rotation.z],
                }),
            occluded,
            tags_found: r.tags.len(),
            tags_used: r.pose.as_ref().map_or(0, |p| p.tags_used),
            mode: mode_name(r.mode),
            valid: r.valid,
            invalid_reason: r.invalid_reason.as_ref().map(|x| x.to_string()),
            time_ms: ms,
        };
        if k == picture_frame {
            picture = Some((k, img.clone(), r.tags.clone()));
        }
        progress(&result);
        frames.push(result);
        images.push(img);
    }

    // Full-frame acquisition timing on a few press frames, after the video so it does not disturb it.
    for img in images.iter().step_by(3) {
        session.sensor_mut().reset_tracking();
        let r = session.process(img)?;
        acquire_ms.push(r.elapsed.as_secs_f64() * 1e3);
    }

    let ok: Vec<&FrameResult> = frames.iter().filter(|f| f.estimate.is_some()).collect();
    let summary = DemoSummary {
        config: cfg.clone(),
        distance_mm: distance * 1e3,
        tare_valid: tare.valid,
        frames_valid: ok.len(),
        frames: frames.len(),
        press_error_um: ErrorStats::of(ok.iter().filter_map(|f| f.press_error()), 1e6),
        shear_error_um: ErrorStats::of(ok.iter().filter_map(|f| f.shear_error()), 1e6),
        tilt_error_mrad: ErrorStats::of(ok.iter().filter_map(|f| f.tilt_error()), 1e3),
        median_track_ms: median(&track_ms),
        median_acquire_ms: median(&acquire_ms),
        median_render_ms: median(&render_ms),
    };
    let picture = match picture {
        Some(p) => p,
        None => bail!("the press sequence has no frame {picture_frame} for the detections picture"),
    };
    Ok(DemoOutcome {
        summary,
        frames,
        picture,
    })
}

/// Checks the demo's sanity bounds: a median press-depth error within [`SANITY_PRESS_MEDIAN_UM`] and
/// at least 80% of the press frames valid. A failure means the pipeline is broken.
pub fn check_sanity(summary: &DemoSummary) -> Result<()> {
    if summary.frames_valid * 5 < summary.frames * 4 {
        bail!(
            "only {} of {} press frames gave a valid deformation: the pipeline is broken",
            summary.frames_valid,
            summary.frames
        );
    }
    let m = summary.press_error_um.median;
    if m.is_nan() || m > SANITY_PRESS_MEDIAN_UM {
        bail!(
            "median press depth error {m:.2} µm exceeds the sanity bound {SANITY_PRESS_MEDIAN_UM} µm: the pipeline is broken"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn press_sequence_starts_and_ends_at_rest_and_respects_bounds() {
        let cfg = DemoConfig::default();
        for k in [0, cfg.press_frames - 1] {
            let d = press_deformation(&cfg, k);
            assert!(
                d.translation
                    .iter()
                    .chain(&d.rotation)
                    .all(|v| v.abs() < 1e-12),
                "frame {k}: {d:?}"
            );
        }
        let mut deepest: f64 = 0.0;
        for k in 0..cfg.press_frames {
            let d = press_deformation(&cfg, k);
            deepest = deepest.max(d.press_depth());
            assert!(d.press_depth() >= -1e-12, "frame {k}");
            assert!(
                d.translation[0].abs() <= cfg.max_shear_m + 1e-12
                    && d.translation[1].abs() <= cfg.max_shear_m + 1e-12,
                "frame {k}"
            );
            assert!(
                d.rotation[0].abs() <= cfg.max_tilt_rad + 1e-12
                    && d.rotation[1].abs() <= cfg.max_tilt_rad + 1e-12,
                "frame {k}"
            );
        }
        assert!(deepest > 0.95 * cfg.max_press_m);
    }

    #[test]
    fn every_tag_is_in_view_at_the_chosen_distance() {
        let camera = demo_camera().expect("camera");
        let board = Board::fingereye_default().expect("board");
        let cfg = DemoConfig::default();
        let d = choose_distance(&camera, &board, &cfg).expect("a distance");
        assert!((0.010..=0.014).contains(&d), "distance {d}");
        assert!(fingereye_sense::wrench::simulate::all_tags_inside(
            &camera,
            &board.layout,
            &nominal_pose(d),
            4.0
        ));
    }
}
