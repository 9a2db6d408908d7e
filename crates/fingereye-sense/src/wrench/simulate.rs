//! Calibration pairs without a load cell: single-axis loads on a plate of known (ground-truth)
//! stiffness, the deformation each load causes rendered through the simulated tip camera, and the
//! real sensing pipeline's ΔL estimate paired with the applied (noisy) load.
//!
//! The trial follows the paper's protocol: one axis at a time, each loaded from zero through its full
//! scale and back (shear and torques both ways, the normal force pressing only), the plate tared once
//! at rest before the first trial. Full scale per axis is the load whose own-axis deflection reaches
//! `max_translation_m` (forces) or `max_rotation_rad` (torques) through the ground-truth compliance.

use std::f64::consts::PI;

use fingereye_camera::CameraModel;
use fingereye_tags::render::{self, RenderOptions};
use fingereye_tags::{BoardLayout, TagError, TagFamily};
use image::GrayImage;
use nalgebra::{Isometry3, Matrix6, SMatrix, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use super::{quadratic_features, Axis, CalibrationPair, WrenchError, WrenchModel};
use crate::{PlateSensor, SenseError, SensorConfig};

/// Why a simulated calibration could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// A setting is out of range.
    #[error("calibration simulation: {0}")]
    Config(String),
    /// The ground-truth model is unusable (not symmetric positive definite, singular, too non-linear).
    #[error("calibration simulation: {0}")]
    Truth(String),
    /// The ground-truth model did not validate.
    #[error("calibration simulation: the ground-truth model")]
    Model(#[source] WrenchError),
    /// No plate distance keeps every tag in view.
    #[error("no plate distance from {from_mm:.1} to {to_mm:.1} mm keeps every tag in view")]
    NoDistance {
        /// Nearest distance tried, mm.
        from_mm: f64,
        /// Farthest distance tried, mm.
        to_mm: f64,
    },
    /// The built-in layout or its family is unusable.
    #[error("calibration simulation: the tag layout")]
    Layout(#[source] TagError),
    /// Rendering a frame failed.
    #[error("rendering calibration frame {frame}")]
    Render {
        /// The frame.
        frame: usize,
        /// The renderer's error.
        #[source]
        source: TagError,
    },
    /// A rendering thread panicked (a bug).
    #[error("rendering calibration frame {frame} panicked")]
    RenderPanicked {
        /// The frame.
        frame: usize,
    },
    /// The sensing pipeline failed on a frame (or on the tare).
    #[error("sensing the simulated plate ({what})")]
    Sense {
        /// The tare or which frame.
        what: String,
        /// The pipeline's error.
        #[source]
        source: SenseError,
    },
    /// Too few static frames gave a valid deformation.
    #[error("only {valid} of {frames} static frames gave a valid deformation")]
    TooFewStatic {
        /// Frames with a valid deformation.
        valid: usize,
        /// Frames rendered.
        frames: usize,
    },
}

type Result<T> = std::result::Result<T, SimulateError>;

fn config(message: String) -> SimulateError {
    SimulateError::Config(message)
}

/// What the simulated calibration does.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibSimConfig {
    /// Pairs per loading axis (default: 200, so 1,200 over the six axes).
    pub pairs_per_axis: usize,
    /// Own-axis peak deflection of the force trials, m (default: 0.5 mm).
    pub max_translation_m: f64,
    /// Own-axis peak rotation of the torque trials, rad (default: 0.05).
    pub max_rotation_rad: f64,
    /// Load-cell noise on the applied force, N (1σ; default: 2 mN).
    pub force_noise_n: f64,
    /// Load-cell noise on the applied torque, N·m (1σ; default: 0.002 mN·m).
    pub torque_noise_nm: f64,
    /// No-contact frames averaged into the tare (default: 10).
    pub tare_frames: usize,
    /// Gaussian blur of the rendered frames, px (default: 0.8).
    pub blur_px: f64,
    /// Read noise of the rendered frames, DN (default: 1.5).
    pub read_noise_dn: f64,
    /// Area samples per pixel side of the renderer (default: 2; 4 is 4× slower and changes the fit by
    /// well under its sensing noise).
    pub supersample: u32,
    /// Seed of the load noise and the image noise.
    pub seed: u64,
}

impl Default for CalibSimConfig {
    fn default() -> Self {
        Self {
            pairs_per_axis: 200,
            max_translation_m: 0.5e-3,
            max_rotation_rad: 0.05,
            force_noise_n: 2e-3,
            torque_noise_nm: 2e-6,
            tare_frames: 10,
            blur_px: 0.8,
            read_noise_dn: 1.5,
            supersample: 2,
            seed: 0,
        }
    }
}

impl CalibSimConfig {
    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        if self.pairs_per_axis < 4 {
            return Err(config(format!(
                "pairs per axis must be at least 4, got {}",
                self.pairs_per_axis
            )));
        }
        for (name, v) in [
            ("max translation", self.max_translation_m),
            ("max rotation", self.max_rotation_rad),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(config(format!("{name} must be finite and > 0, got {v}")));
            }
        }
        if self.max_translation_m > 2e-3 || self.max_rotation_rad > 0.2 {
            return Err(config(format!(
                "peak deflection {:.2} mm / {:.3} rad is beyond what the ring allows (≤ 2 mm, ≤ 0.2 rad)",
                self.max_translation_m * 1e3,
                self.max_rotation_rad
            )));
        }
        for (name, v) in [
            ("force noise", self.force_noise_n),
            ("torque noise", self.torque_noise_nm),
            ("blur", self.blur_px),
            ("read noise", self.read_noise_dn),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(config(format!("{name} must be finite and ≥ 0, got {v}")));
            }
        }
        if self.tare_frames == 0 {
            return Err(config("the tare needs at least one frame".into()));
        }
        if !(1..=8).contains(&self.supersample) {
            return Err(config(format!(
                "supersample must be 1 to 8, got {}",
                self.supersample
            )));
        }
        Ok(())
    }

    /// Rendering options of one frame.
    fn render_options(&self, seed: u64) -> RenderOptions {
        RenderOptions {
            supersample: self.supersample,
            blur_sigma_px: self.blur_px,
            read_noise_dn: self.read_noise_dn,
            seed,
            ..RenderOptions::default()
        }
    }
}

/// The built-in ground truth: [`WrenchModel::reference`], labelled as the simulated ground truth.
pub fn default_truth() -> WrenchModel {
    let mut m = WrenchModel::reference();
    m.metadata.note = Some(
        "simulated ground truth: coupled SPD stiffness of the paper's magnitudes (fingereye calibrate simulate)"
            .into(),
    );
    m
}

/// Checks that a ground-truth stiffness is symmetric positive definite (a passive ring stores energy).
pub fn check_spd(k: &Matrix6<f64>) -> Result<()> {
    let asym = (k - k.transpose()).norm() / k.norm().max(f64::MIN_POSITIVE);
    if asym > 1e-9 {
        return Err(SimulateError::Truth(format!(
            "the ground-truth K is not symmetric (‖K − Kᵀ‖/‖K‖ = {asym:.2e})"
        )));
    }
    if k.cholesky().is_none() {
        return Err(SimulateError::Truth(
            "the ground-truth K is not positive definite".into(),
        ));
    }
    Ok(())
}

/// The deformation at which the model's wrench equals `wrench`: K⁻¹(F − b) for a linear model, refined
/// by fixed-point iteration on the quadratic term otherwise.
pub fn deformation_for(model: &WrenchModel, wrench: &[f64; 6]) -> Result<[f64; 6]> {
    let c = model
        .k
        .try_inverse()
        .ok_or_else(|| SimulateError::Truth("the ground-truth K is singular".into()))?;
    let f = Vector6::from_column_slice(wrench) - model.b;
    let mut dl = c * f;
    if let Some(q) = &model.q {
        for _ in 0..100 {
            let arr: [f64; 6] = dl.into();
            let phi = SMatrix::<f64, 21, 1>::from_column_slice(&quadratic_features(&arr));
            let next = c * (f - q * phi);
            let step = (next - dl).norm();
            dl = next;
            if step < 1e-15 {
                break;
            }
        }
        let residual =
            Vector6::from(model.predict(&dl.into())) - Vector6::from_column_slice(wrench);
        if residual.norm() > 1e-9 * (1.0 + f.norm()) {
            return Err(SimulateError::Truth(format!(
                "the ground-truth model is too non-linear to invert at load {wrench:?}"
            )));
        }
    }
    Ok(dl.into())
}

/// One axis's load cycle at phase s ∈ (0, 1]: sin(2πs) both ways, −|sin(2πs)| (pressing) for fz.
fn load_shape(axis: Axis, s: f64) -> f64 {
    let v = (2.0 * PI * s).sin();
    if axis == Axis::Fz {
        -v.abs()
    } else {
        v
    }
}

/// Full-scale load of each axis (see the module doc).
pub fn full_scale(truth: &WrenchModel, cfg: &CalibSimConfig) -> Result<[f64; 6]> {
    let c = truth
        .k
        .try_inverse()
        .ok_or_else(|| SimulateError::Truth("the ground-truth K is singular".into()))?;
    Ok(std::array::from_fn(|i| {
        let own = if i < 3 {
            cfg.max_translation_m
        } else {
            cfg.max_rotation_rad
        };
        own / c[(i, i)].abs()
    }))
}

/// The applied loads of the whole trial, in order: (axis, true wrench).
pub fn load_schedule(truth: &WrenchModel, cfg: &CalibSimConfig) -> Result<Vec<(Axis, [f64; 6])>> {
    let fs = full_scale(truth, cfg)?;
    let n = cfg.pairs_per_axis;
    let mut out = Vec::with_capacity(6 * n);
    for a in Axis::ALL {
        for i in 0..n {
            let mut w = [0.0; 6];
            w[a.index()] = fs[a.index()] * load_shape(a, (i + 1) as f64 / n as f64);
            out.push((a, w));
        }
    }
    Ok(out)
}

/// A deformation as the transform `reference_from_plate`.
fn isometry(dl: &[f64; 6]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(dl[0], dl[1], dl[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(dl[3], dl[4], dl[5])),
    )
}

/// The nearest plate distance from 10 mm at which every tag stays in view at every pose.
fn choose_distance(
    camera: &CameraModel,
    layout: &BoardLayout,
    deformations: &[[f64; 6]],
) -> Result<f64> {
    let poses: Vec<Isometry3<f64>> = deformations.iter().map(isometry).collect();
    nearest_distance(camera, layout, 0.010, &poses)
}

/// The plate `distance_m` in front of the camera, fronto-parallel and centred.
pub fn nominal_pose(distance_m: f64) -> Isometry3<f64> {
    Isometry3::translation(0.0, 0.0, distance_m)
}

/// Whether every tag's corners are at least `margin_px` inside the image at `camera_from_plate`.
pub fn all_tags_inside(
    camera: &CameraModel,
    layout: &BoardLayout,
    camera_from_plate: &Isometry3<f64>,
    margin_px: f64,
) -> bool {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    render::project_corners(camera, camera_from_plate, layout)
        .iter()
        .all(|(_, c, inside)| {
            *inside
                && c.iter().all(|p| {
                    p.x >= margin_px
                        && p.y >= margin_px
                        && p.x <= w - 1.0 - margin_px
                        && p.y <= h - 1.0 - margin_px
                })
        })
}

/// The nearest distance (from `min_distance_m`, in 0.5 mm steps, up to 20 mm further) at which every
/// tag stays 4 px inside the image at the nominal pose and at every deformation applied to it.
pub fn nearest_distance(
    camera: &CameraModel,
    layout: &BoardLayout,
    min_distance_m: f64,
    deformations: &[Isometry3<f64>],
) -> Result<f64> {
    for step in 0..=40 {
        let d = min_distance_m + 0.5e-3 * f64::from(step);
        let reference = nominal_pose(d);
        if all_tags_inside(camera, layout, &reference, 4.0)
            && deformations
                .iter()
                .all(|dl| all_tags_inside(camera, layout, &(reference * dl), 4.0))
        {
            return Ok(d);
        }
    }
    Err(SimulateError::NoDistance {
        from_mm: min_distance_m * 1e3,
        to_mm: (min_distance_m + 0.02) * 1e3,
    })
}

/// The built-in plate: the FingerEye layout and its family.
fn default_board() -> Result<(BoardLayout, TagFamily)> {
    let layout = BoardLayout::fingereye_default();
    let family = TagFamily::by_name(&layout.family).map_err(SimulateError::Layout)?;
    layout.validate(&family).map_err(SimulateError::Layout)?;
    Ok((layout, family))
}

/// The sensor of the simulated trial: the built-in plate seen by the simulated tip camera.
fn sensor(camera: &CameraModel, layout: &BoardLayout, family: &TagFamily) -> Result<PlateSensor> {
    PlateSensor::new(
        camera.clone(),
        layout.clone(),
        family.clone(),
        SensorConfig::default(),
    )
    .map_err(|source| SimulateError::Sense {
        what: "setting up the sensor".into(),
        source,
    })
}

/// The median of `v` (NaN when empty).
fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// Renders frames `poses[i]` with seeds `seed0 + i`, spread over the machine's cores.
fn render_batch(
    camera: &CameraModel,
    (layout, family): (&BoardLayout, &TagFamily),
    cfg: &CalibSimConfig,
    poses: &[Isometry3<f64>],
    seed0: u64,
) -> Result<Vec<GrayImage>> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(poses.len().max(1));
    let render_one = |i: usize| {
        render::render_plate(
            camera,
            &poses[i],
            layout,
            family,
            &cfg.render_options(seed0.wrapping_add(i as u64)),
        )
        .map_err(|source| SimulateError::Render { frame: i, source })
    };
    let mut slots: Vec<Option<Result<GrayImage>>> = (0..poses.len()).map(|_| None).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let render_one = &render_one;
                scope.spawn(move || {
                    (t..poses.len())
                        .step_by(threads)
                        .map(|i| (i, render_one(i)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            match h.join() {
                Ok(done) => {
                    for (i, r) in done {
                        slots[i] = Some(r);
                    }
                }
                Err(_) => {
                    // A panicking render is a bug; surface it as an error for the slots it owned.
                }
            }
        }
    });
    slots
        .into_iter()
        .enumerate()
        .map(|(i, s)| s.unwrap_or(Err(SimulateError::RenderPanicked { frame: i })))
        .collect()
}

/// Frames rendered per batch: enough to keep every core busy, few enough to bound memory.
const BATCH: usize = 32;

/// One simulated pair with its truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulatedPair {
    /// The pair as a load cell and the sensor would give it (ΔL estimated, wrench with noise).
    pub pair: CalibrationPair,
    /// The deformation the load really caused, m and rad.
    pub true_deformation: [f64; 6],
    /// The load really applied, N and N·m.
    pub true_wrench: [f64; 6],
}

/// What a simulated calibration produced.
#[derive(Clone, Debug)]
pub struct CalibSimOutcome {
    /// Pairs of every frame the sensor reported a valid deformation for, in trial order.
    pub pairs: Vec<SimulatedPair>,
    /// Frames rendered in the load trial.
    pub frames: usize,
    /// Frames without a valid deformation (left out of `pairs`).
    pub invalid_frames: usize,
    /// Plate distance from the camera, m.
    pub distance_m: f64,
    /// Median rendering time per frame, ms (wall clock over the batch, per frame).
    pub render_ms: f64,
    /// Median sensing time per frame, ms.
    pub sense_ms: f64,
}

impl CalibSimOutcome {
    /// The pairs alone, as a calibration would read them.
    pub fn calibration_pairs(&self) -> Vec<CalibrationPair> {
        self.pairs.iter().map(|p| p.pair).collect()
    }

    /// RMS of the ΔL estimation error per component (m, rad).
    pub fn deformation_rms_error(&self) -> [f64; 6] {
        let n = self.pairs.len().max(1) as f64;
        std::array::from_fn(|c| {
            (self
                .pairs
                .iter()
                .map(|p| (p.pair.deformation[c] - p.true_deformation[c]).powi(2))
                .sum::<f64>()
                / n)
                .sqrt()
        })
    }
}

/// Runs the simulated calibration trial; `progress(done, total)` after each batch of frames.
pub fn simulate(
    truth: &WrenchModel,
    cfg: &CalibSimConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<CalibSimOutcome> {
    cfg.validate()?;
    truth.validate().map_err(SimulateError::Model)?;
    check_spd(&truth.k)?;
    let camera = CameraModel::simulated_tip();
    let (layout, family) = default_board()?;
    let board = (&layout, &family);
    let schedule = load_schedule(truth, cfg)?;
    let deformations: Vec<[f64; 6]> = schedule
        .iter()
        .map(|(_, w)| deformation_for(truth, w))
        .collect::<Result<_>>()?;
    let distance = choose_distance(&camera, &layout, &deformations)?;
    let reference = nominal_pose(distance);
    let mut session = sensor(&camera, &layout, &family)?;

    let tare_poses = vec![reference; cfg.tare_frames];
    let tare_images = render_batch(
        &camera,
        board,
        cfg,
        &tare_poses,
        cfg.seed.wrapping_mul(1_000_003),
    )?;
    session
        .tare(&tare_images)
        .map_err(|source| SimulateError::Sense {
            what: "the tare".into(),
            source,
        })?;

    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5eed_ca11);
    let mut pairs = Vec::with_capacity(schedule.len());
    let (mut render_ms, mut sense_ms) = (Vec::new(), Vec::new());
    let mut invalid = 0;
    let image_seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(1_000);
    for start in (0..schedule.len()).step_by(BATCH) {
        let end = (start + BATCH).min(schedule.len());
        let poses: Vec<Isometry3<f64>> = deformations[start..end]
            .iter()
            .map(|dl| reference * isometry(dl))
            .collect();
        let t = std::time::Instant::now();
        let images = render_batch(
            &camera,
            board,
            cfg,
            &poses,
            image_seed.wrapping_add(start as u64),
        )?;
        render_ms.push(t.elapsed().as_secs_f64() * 1e3 / poses.len() as f64);
        for (k, img) in images.iter().enumerate() {
            let i = start + k;
            let (axis, wrench) = schedule[i];
            let report = session
                .process(img)
                .map_err(|source| SimulateError::Sense {
                    what: format!("frame {i}"),
                    source,
                })?;
            sense_ms.push(report.elapsed.as_secs_f64() * 1e3);
            let Some(d) = report.deformation.filter(|_| report.valid) else {
                invalid += 1;
                continue;
            };
            let mut measured = wrench;
            let a = axis.index();
            let sigma = if axis.is_force() {
                cfg.force_noise_n
            } else {
                cfg.torque_noise_nm
            };
            let z: f64 = StandardNormal.sample(&mut rng);
            measured[a] += sigma * z;
            pairs.push(SimulatedPair {
                pair: CalibrationPair {
                    axis,
                    deformation: d.as_array(),
                    wrench: measured,
                    line: 0,
                },
                true_deformation: deformations[i],
                true_wrench: wrench,
            });
        }
        progress(end, schedule.len());
    }
    Ok(CalibSimOutcome {
        pairs,
        frames: schedule.len(),
        invalid_frames: invalid,
        distance_m: distance,
        render_ms: median(&render_ms),
        sense_ms: median(&sense_ms),
    })
}

/// ΔL of `frames` static (no-contact) rendered frames after a tare, for the empirical sensitivity:
/// the same camera, plate and image noise as [`simulate`], each frame with its own noise.
pub fn static_deformations(cfg: &CalibSimConfig, frames: usize) -> Result<Vec<[f64; 6]>> {
    cfg.validate()?;
    let camera = CameraModel::simulated_tip();
    let (layout, family) = default_board()?;
    let board = (&layout, &family);
    let reference = nominal_pose(choose_distance(&camera, &layout, &[])?);
    let mut session = sensor(&camera, &layout, &family)?;
    let seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(7_000_000);
    let tare = render_batch(&camera, board, cfg, &vec![reference; cfg.tare_frames], seed)?;
    session.tare(&tare).map_err(|source| SimulateError::Sense {
        what: "the tare".into(),
        source,
    })?;
    let mut out = Vec::with_capacity(frames);
    for start in (0..frames).step_by(BATCH) {
        let n = BATCH.min(frames - start);
        let images = render_batch(
            &camera,
            board,
            cfg,
            &vec![reference; n],
            seed.wrapping_add(1_000 + start as u64),
        )?;
        for img in &images {
            let r = session
                .process(img)
                .map_err(|source| SimulateError::Sense {
                    what: "a static frame".into(),
                    source,
                })?;
            if let Some(d) = r.deformation.filter(|_| r.valid) {
                out.push(d.as_array());
            }
        }
    }
    if out.len() < 2 {
        return Err(SimulateError::TooFewStatic {
            valid: out.len(),
            frames,
        });
    }
    Ok(out)
}

/// ‖K̂ − K‖_F / ‖K‖_F.
pub fn relative_frobenius_error(estimate: &Matrix6<f64>, truth: &Matrix6<f64>) -> f64 {
    (estimate - truth).norm() / truth.norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_truth_is_spd_and_in_the_papers_range() {
        let t = default_truth();
        check_spd(&t.k).unwrap();
        for i in 0..3 {
            assert!((300.0..=750.0).contains(&t.k[(i, i)]));
            assert!((0.01..=0.6).contains(&t.k[(i + 3, i + 3)]));
        }
    }

    #[test]
    fn schedule_reaches_full_scale_and_returns_to_rest() {
        let t = default_truth();
        let cfg = CalibSimConfig::default();
        let s = load_schedule(&t, &cfg).unwrap();
        assert_eq!(s.len(), 6 * cfg.pairs_per_axis);
        let c = t.k.try_inverse().unwrap();
        for a in Axis::ALL {
            let rows: Vec<&(Axis, [f64; 6])> = s.iter().filter(|(x, _)| *x == a).collect();
            // Only the loaded component is non-zero.
            assert!(rows
                .iter()
                .all(|(_, w)| (0..6).all(|j| j == a.index() || w[j] == 0.0)));
            let peak = rows
                .iter()
                .map(|(_, w)| w[a.index()].abs())
                .fold(0.0, f64::max);
            let own = peak * c[(a.index(), a.index())];
            let want = if a.is_force() {
                cfg.max_translation_m
            } else {
                cfg.max_rotation_rad
            };
            assert!((own - want).abs() < 1e-3 * want, "{a:?}: {own} vs {want}");
            assert!(rows.last().unwrap().1[a.index()].abs() < 1e-9 * peak);
        }
        // Pressing only: the normal force never pulls.
        assert!(s
            .iter()
            .filter(|(a, _)| *a == Axis::Fz)
            .all(|(_, w)| w[2] <= 0.0));
    }

    #[test]
    fn deformation_inverts_the_model() {
        let mut t = default_truth();
        let w = [0.05, -0.02, -0.2, 1e-4, -2e-4, 5e-3];
        let dl = deformation_for(&t, &w).unwrap();
        let back = t.predict(&dl);
        for i in 0..6 {
            assert!((back[i] - w[i]).abs() < 1e-12);
        }
        let mut q = SMatrix::<f64, 6, 21>::zeros();
        q[(2, 11)] = 2e5;
        t.q = Some(q);
        let dl = deformation_for(&t, &w).unwrap();
        let back = t.predict(&dl);
        for i in 0..6 {
            assert!((back[i] - w[i]).abs() < 1e-9, "{i}");
        }
    }

    #[test]
    fn not_spd_is_refused() {
        let mut k = default_truth().k;
        k[(0, 0)] = -1.0;
        assert!(check_spd(&k).is_err());
        k = default_truth().k;
        k[(0, 1)] += 5.0;
        assert!(check_spd(&k).unwrap_err().to_string().contains("symmetric"));
    }
}
