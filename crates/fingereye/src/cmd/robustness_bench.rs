//! `fingereye bench robustness`: our pooled PnP against the paper's two rejected alternatives, the
//! per-tag-averaged poses (same tag plate) and the TacThru-style keyline-marker pipeline (a marker
//! plate rendered at the same pose with the same perturbations), on rendered tip-camera sequences with
//! known ΔL, per perturbation and strength: tracking loss, ΔL error (median, p95, worst) and jitter
//! on a static stretch; a table, `--json`, and one figure per perturbation (p95 error against
//! strength, a curve per pipeline) with all of them on one sheet, `robustness.png`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use fingereye_sense::wrench::simulate::{nearest_distance, nominal_pose};
use fingereye_sense::{
    AveragedTagPoses, Deformation, KeylineConfig, KeylineTracker, PlateEstimator, PlateSensor,
    SensorConfig,
};
use fingereye_tags::render::{
    render_markers, render_plate, Background, Glare, Occluder, RenderOptions,
};
use fingereye_tags::MarkerLayout;
use image::{GrayImage, RgbImage};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Isometry3, Vector2, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use crate::cmd::demo::press::demo_camera;
use crate::input_files::Board;
use crate::plot::{contact_sheet, line_plot, save_png, Series};
use crate::sense_output::quantile;

/// Arguments of `fingereye bench robustness`.
#[derive(Debug, clap::Args)]
pub struct BenchRobustnessArgs {
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Folder for the figures (default: `runs/bench-robustness-<YYYYmmdd-HHMMSS>`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Two strengths per perturbation and shorter sequences: a quick look (and the tests).
    #[arg(long)]
    pub quick: bool,
}

/// What is done to the frames, in increasing strength.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Perturbation {
    /// Press, shear and tilt cycles of shorter and shorter period: deformation between frames up
    /// to the plate's full range in one frame.
    Speed,
    /// Illumination dimming over the moving stretch.
    Dimming,
    /// Illumination flicker: the gain alternates frame by frame.
    Flicker,
    /// A reflection sweeping across the plate: a bright soft spot that moves frame by frame (ambient
    /// light that changes locally, not the whole image's gain).
    Glare,
    /// A dark finger-like blob over part of the tag array.
    Occlusion,
    /// A textured background seen through the plate, sliding past it.
    Background,
    /// Defocus blur.
    Blur,
    /// Sensor read noise.
    Noise,
}

impl Perturbation {
    const ALL: [Perturbation; 8] = [
        Perturbation::Speed,
        Perturbation::Dimming,
        Perturbation::Flicker,
        Perturbation::Glare,
        Perturbation::Occlusion,
        Perturbation::Background,
        Perturbation::Blur,
        Perturbation::Noise,
    ];

    fn name(self) -> &'static str {
        match self {
            Perturbation::Speed => "speed",
            Perturbation::Dimming => "dimming",
            Perturbation::Flicker => "flicker",
            Perturbation::Glare => "glare",
            Perturbation::Occlusion => "occlusion",
            Perturbation::Background => "background",
            Perturbation::Blur => "blur",
            Perturbation::Noise => "noise",
        }
    }

    /// The strength axis: its label and values (the first is the unperturbed case).
    fn strengths(self) -> (&'static str, [f64; 5]) {
        match self {
            // Period of the press cycle in frames (shown as the largest press change per frame).
            Perturbation::Speed => (
                "largest press change per frame (mm)",
                [40.0, 16.0, 8.0, 4.0, 2.0],
            ),
            Perturbation::Dimming => ("light lost by the end (%)", [0.0, 40.0, 60.0, 75.0, 85.0]),
            Perturbation::Flicker => (
                "gain swing frame to frame (± %)",
                [0.0, 15.0, 30.0, 45.0, 60.0],
            ),
            Perturbation::Glare => (
                "peak brightness of the moving spot (DN)",
                [0.0, 60.0, 120.0, 180.0, 240.0],
            ),
            Perturbation::Occlusion => ("blob radius (px)", [0.0, 60.0, 100.0, 140.0, 180.0]),
            Perturbation::Background => (
                "background contrast (reflectance σ)",
                [0.0, 0.1, 0.2, 0.3, 0.4],
            ),
            Perturbation::Blur => ("blur σ (px)", [0.8, 1.5, 2.5, 3.5, 5.0]),
            Perturbation::Noise => ("read noise σ (DN)", [1.5, 6.0, 12.0, 24.0, 40.0]),
        }
    }
}

/// Frames of each sequence.
#[derive(Clone, Copy, Debug)]
struct Lengths {
    tare: usize,
    still: usize,
    moving: usize,
}

/// The full range the sequences move through (the demo's press: 0.8 mm deep, 0.2 mm of shear,
/// 20 mrad of tilt).
fn deformation_at(frame: usize, period: f64) -> Deformation {
    let phase = 2.0 * std::f64::consts::PI * frame as f64 / period;
    Deformation {
        translation: Vector3::new(
            0.2e-3 * phase.sin(),
            0.1e-3 * (1.0 - phase.cos()),
            -0.8e-3 * 0.5 * (1.0 - phase.cos()),
        ),
        rotation: Vector3::new(0.02 * phase.sin(), -0.01 * phase.sin(), 0.0),
    }
}

/// One frame of a sequence: its true ΔL and how it is rendered.
struct FrameSpec {
    truth: Deformation,
    options: RenderOptions,
}

/// The frames of one perturbation at one strength: `still` frames at rest, then `moving` frames
/// through the press cycle (the tare is rendered apart, unperturbed).
fn sequence(p: Perturbation, strength: f64, len: Lengths, seed: u64) -> Vec<FrameSpec> {
    let base = RenderOptions::default();
    let period = if p == Perturbation::Speed {
        strength
    } else {
        40.0
    };
    (0..len.still + len.moving)
        .map(|k| {
            let moving = k >= len.still;
            let m = k.saturating_sub(len.still);
            let truth = if moving {
                deformation_at(m, period)
            } else {
                Deformation::zero()
            };
            let mut o = RenderOptions {
                seed: seed.wrapping_add(k as u64),
                ..base.clone()
            };
            match p {
                Perturbation::Speed => {}
                Perturbation::Dimming => {
                    let u = if moving {
                        (m + 1) as f64 / len.moving as f64
                    } else {
                        0.0
                    };
                    o.gain = 1.0 - strength / 100.0 * u;
                }
                Perturbation::Flicker => {
                    let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                    o.gain = 1.0 + sign * strength / 100.0;
                }
                Perturbation::Glare => {
                    if strength > 0.0 {
                        // Across the image and back once over the sequence, a little up and down.
                        let n = (len.still + len.moving).max(2) as f64;
                        let u = k as f64 / (n - 1.0);
                        let sweep = 1.0 - (2.0 * u - 1.0).abs();
                        o.glare.push(Glare {
                            center_px: Vector2::new(
                                80.0 + 480.0 * sweep,
                                240.0 + 90.0 * (std::f64::consts::TAU * u).sin(),
                            ),
                            sigma_px: 70.0,
                            amplitude_dn: strength,
                        });
                    }
                }
                Perturbation::Occlusion => {
                    if strength > 0.0 {
                        // A finger pad pressing near the array's centre, its edge soft.
                        o.occluders.push(Occluder {
                            center_px: Vector2::new(360.0, 260.0),
                            radii_px: Vector2::new(strength, 0.7 * strength),
                            angle_rad: 0.4,
                            level_dn: 35.0,
                            softness_px: 6.0,
                        });
                    }
                }
                Perturbation::Background => {
                    // One texture sliding past the plate, 6 px a frame diagonally (an object or a
                    // hand moving behind it).
                    o.background = Background::Texture {
                        seed,
                        mean: 0.35,
                        contrast: strength,
                        scale_px: 40.0,
                        shift_px: Vector2::new(6.0, 3.0) * k as f64,
                    };
                }
                Perturbation::Blur => o.blur_sigma_px = strength,
                Perturbation::Noise => o.read_noise_dn = strength,
            }
            FrameSpec { truth, options: o }
        })
        .collect()
}

/// Median, 95th percentile and worst of a set of errors.
#[derive(Clone, Copy, Debug, Serialize)]
struct Spread {
    median: f64,
    p95: f64,
    worst: f64,
}

impl Spread {
    fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self {
                median: f64::NAN,
                p95: f64::NAN,
                worst: f64::NAN,
            };
        }
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        Self {
            median: quantile(&sorted, 0.5),
            p95: quantile(&sorted, 0.95),
            worst: sorted[sorted.len() - 1],
        }
    }
}

/// One pipeline on one sequence.
#[derive(Clone, Debug, Serialize)]
struct PipelineResult {
    pipeline: &'static str,
    /// Fraction of the sequence's frames without a ΔL.
    lost: f64,
    /// Translation error of ΔL, µm.
    error_um: Spread,
    /// Rotation error of ΔL, mrad.
    error_mrad: Spread,
    /// RMS of ΔL about its mean over the still frames: µm, mrad.
    jitter_um: f64,
    jitter_mrad: f64,
}

/// One strength of one perturbation.
#[derive(Clone, Debug, Serialize)]
struct StrengthResult {
    /// The strength on the perturbation's axis.
    x: f64,
    pipelines: Vec<PipelineResult>,
}

/// One perturbation.
#[derive(Clone, Debug, Serialize)]
struct PerturbationResult {
    perturbation: Perturbation,
    x_label: &'static str,
    strengths: Vec<StrengthResult>,
    /// Per pipeline, the first strength where it breaks (loss ≥ 10 %, or p95 error ≥ 5× its
    /// unperturbed p95 and ≥ 10 µm); `None`: it holds to the strongest.
    breaks_at: Vec<(&'static str, Option<f64>)>,
}

/// RMS of the deformations about their mean: translation µm, rotation mrad.
fn jitter(ds: &[Deformation]) -> (f64, f64) {
    if ds.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let n = ds.len() as f64;
    let mt = ds.iter().map(|d| d.translation).sum::<Vector3<f64>>() / n;
    let mr = ds.iter().map(|d| d.rotation).sum::<Vector3<f64>>() / n;
    let vt = ds
        .iter()
        .map(|d| (d.translation - mt).norm_squared())
        .sum::<f64>()
        / n;
    let vr = ds
        .iter()
        .map(|d| (d.rotation - mr).norm_squared())
        .sum::<f64>()
        / n;
    (vt.sqrt() * 1e6, vr.sqrt() * 1e3)
}

/// The strength value shown for a perturbation (the speed's period becomes mm per frame).
fn shown_strength(p: Perturbation, strength: f64) -> f64 {
    if p != Perturbation::Speed {
        return strength;
    }
    (0..strength.ceil() as usize + 1)
        .map(|k| {
            let a = deformation_at(k, strength).translation.z;
            let b = deformation_at(k + 1, strength).translation.z;
            (b - a).abs() * 1e3
        })
        .fold(0.0, f64::max)
}

/// Where each pipeline breaks (see [`PerturbationResult::breaks_at`]).
fn breaks(strengths: &[StrengthResult]) -> Vec<(&'static str, Option<f64>)> {
    let Some(first) = strengths.first() else {
        return Vec::new();
    };
    first
        .pipelines
        .iter()
        .enumerate()
        .map(|(i, clean)| {
            let at = strengths.iter().find(|s| {
                let r = &s.pipelines[i];
                r.lost >= 0.10 || !(r.error_um.p95 < (5.0 * clean.error_um.p95).max(10.0))
            });
            (clean.pipeline, at.map(|s| s.x))
        })
        .collect()
}

/// Which printed plate a pipeline reads.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Print {
    /// The tag array.
    Tags,
    /// The keyline-marker plate.
    Markers,
}

/// One sequence rendered on both plates.
struct Frames {
    tags: Vec<GrayImage>,
    markers: Vec<GrayImage>,
}

impl Frames {
    fn of(&self, print: Print) -> &[GrayImage] {
        match print {
            Print::Tags => &self.tags,
            Print::Markers => &self.markers,
        }
    }
}

/// What every sequence shares: the camera, the plates, their reference pose and the clean tare frames.
struct Setup {
    camera: fingereye_sense::CameraModel,
    board: Board,
    markers: MarkerLayout,
    reference: Isometry3<f64>,
    len: Lengths,
    tare: Frames,
}

impl Setup {
    /// The simulated tip camera and the built-in plate at the nearest distance that keeps every tag
    /// of the press cycle in view; the tare rendered clean.
    fn new(len: Lengths) -> Result<Self> {
        let camera = demo_camera()?;
        let board = Board::fingereye_default()?;
        let range: Vec<Isometry3<f64>> = (0..40)
            .map(|k| deformation_at(k, 40.0).apply_to(&Isometry3::identity()))
            .collect();
        let reference = nominal_pose(nearest_distance(&camera, &board.layout, 0.010, &range)?);
        let mut setup = Self {
            camera,
            board,
            markers: MarkerLayout::keyline_default(),
            reference,
            len,
            tare: Frames {
                tags: Vec::new(),
                markers: Vec::new(),
            },
        };
        let clean: Vec<FrameSpec> = (0..len.tare)
            .map(|i| FrameSpec {
                truth: Deformation::zero(),
                options: RenderOptions {
                    seed: 10_000 + i as u64,
                    ..RenderOptions::default()
                },
            })
            .collect();
        setup.tare = setup.render_all(&clean)?;
        Ok(setup)
    }

    /// One frame of `print` deformed by `truth` from the reference pose.
    fn render(
        &self,
        print: Print,
        truth: &Deformation,
        options: &RenderOptions,
    ) -> Result<GrayImage> {
        let pose = truth.apply_to(&self.reference);
        match print {
            Print::Tags => render_plate(
                &self.camera,
                &pose,
                &self.board.layout,
                &self.board.family,
                options,
            ),
            Print::Markers => render_markers(&self.camera, &pose, &self.markers, options),
        }
        .with_context(|| format!("rendering a frame of the {print:?} plate"))
    }

    /// Every frame of `specs` on both plates.
    fn render_all(&self, specs: &[FrameSpec]) -> Result<Frames> {
        let on = |print| {
            specs
                .par_iter()
                .map(|s| self.render(print, &s.truth, &s.options))
                .collect::<Result<Vec<_>>>()
        };
        Ok(Frames {
            tags: on(Print::Tags)?,
            markers: on(Print::Markers)?,
        })
    }

    /// The estimators compared, fresh for each sequence (tracking state does not carry over).
    /// The keyline trackers (with the default exponential filter, and without it) start from the
    /// reference pose, as a real one would from the plate's design pose.
    fn estimators(&self) -> Result<Vec<(Box<dyn PlateEstimator>, Print)>> {
        let cfg = SensorConfig::default();
        let (layout, family) = (&self.board.layout, &self.board.family);
        Ok(vec![
            (
                Box::new(PlateSensor::new(
                    self.camera.clone(),
                    layout.clone(),
                    family.clone(),
                    cfg.clone(),
                )?),
                Print::Tags,
            ),
            (
                Box::new(AveragedTagPoses::new(
                    self.camera.clone(),
                    layout.clone(),
                    family.clone(),
                    cfg,
                )?),
                Print::Tags,
            ),
            (
                Box::new(KeylineTracker::new(
                    self.camera.clone(),
                    self.markers.clone(),
                    KeylineConfig::default(),
                    self.reference,
                )?),
                Print::Markers,
            ),
            // The same without its temporal filter: what the filter trades (lag for jitter).
            (
                Box::new(KeylineTracker::new(
                    self.camera.clone(),
                    self.markers.clone(),
                    KeylineConfig {
                        smoothing: 1.0,
                        ..KeylineConfig::default()
                    },
                    self.reference,
                )?),
                Print::Markers,
            ),
        ])
    }

    /// Runs every estimator over one sequence (on its plate), tared on the clean frames.
    fn score(&self, sequence: &Frames, specs: &[FrameSpec]) -> Result<Vec<PipelineResult>> {
        let mut out = Vec::new();
        for (mut est, print) in self.estimators()? {
            est.tare(self.tare.of(print))
                .with_context(|| format!("{}: taring on clean frames", est.name()))?;
            let frames = sequence.of(print);
            let (mut et, mut er, mut lost) = (Vec::new(), Vec::new(), 0usize);
            let mut resting = Vec::new();
            for (k, (img, spec)) in frames.iter().zip(specs).enumerate() {
                match est.measure(img)? {
                    Some(d) => {
                        let (dt, dr) = d.distance(&spec.truth);
                        et.push(dt * 1e6);
                        er.push(dr * 1e3);
                        if k < self.len.still {
                            resting.push(d);
                        }
                    }
                    None => lost += 1,
                }
            }
            let (jitter_um, jitter_mrad) = jitter(&resting);
            out.push(PipelineResult {
                pipeline: est.name(),
                lost: lost as f64 / frames.len().max(1) as f64,
                error_um: Spread::of(&et),
                error_mrad: Spread::of(&er),
                jitter_um,
                jitter_mrad,
            });
        }
        Ok(out)
    }

    /// Every (perturbation, strength) of `plan` (grouped by perturbation, in order), `tick` called
    /// with the perturbation's name after each sequence.
    fn measure(
        &self,
        plan: &[(Perturbation, f64)],
        mut tick: impl FnMut(&str),
    ) -> Result<Vec<PerturbationResult>> {
        let mut results: Vec<PerturbationResult> = Vec::new();
        for (i, (p, strength)) in plan.iter().enumerate() {
            let specs = sequence(*p, *strength, self.len, 1 + 1000 * i as u64);
            let frames = self.render_all(&specs)?;
            let pipelines = self.score(&frames, &specs)?;
            let entry = StrengthResult {
                x: shown_strength(*p, *strength),
                pipelines,
            };
            match results.last_mut() {
                Some(r) if r.perturbation == *p => r.strengths.push(entry),
                _ => results.push(PerturbationResult {
                    perturbation: *p,
                    x_label: p.strengths().0,
                    strengths: vec![entry],
                    breaks_at: Vec::new(),
                }),
            }
            tick(p.name());
        }
        for r in &mut results {
            r.breaks_at = breaks(&r.strengths);
        }
        Ok(results)
    }
}

/// The short sequences of `--quick` and the demo.
const QUICK: Lengths = Lengths {
    tare: 6,
    still: 6,
    moving: 16,
};

/// Runs `fingereye bench robustness`.
pub fn run(args: &BenchRobustnessArgs) -> Result<ExitCode> {
    let out = crate::sense_output::run_folder(args.out.as_deref(), "bench-robustness");
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let len = if args.quick {
        QUICK
    } else {
        Lengths {
            tare: 10,
            still: 20,
            moving: 40,
        }
    };
    let setup = Setup::new(len)?;
    let plan: Vec<(Perturbation, f64)> = Perturbation::ALL
        .iter()
        .flat_map(|&p| {
            let s = p.strengths().1;
            let chosen: Vec<f64> = if args.quick {
                vec![s[0], s[4]]
            } else {
                s.to_vec()
            };
            chosen.into_iter().map(move |x| (p, x))
        })
        .collect();
    if !args.json {
        outln!(
            "bench robustness: {} perturbations × {} strengths, {} still + {} moving frames each after a \
             {}-frame clean tare; 640 × 480 renders of the built-in plate at {:.1} mm; figures in {}",
            Perturbation::ALL.len(),
            plan.len() / Perturbation::ALL.len(),
            len.still,
            len.moving,
            len.tare,
            setup.reference.translation.z * 1e3,
            out.display()
        );
    }
    let bar = ProgressBar::new(plan.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:<12} [{bar:32}] {pos}/{len} sequences ({elapsed})")
            .context("progress bar template")?
            .progress_chars("=> "),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let results = setup.measure(&plan, |name| {
        bar.set_message(name.to_owned());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    write_figures(&out, &results)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&serde_json::json!({ "perturbations": results, "out": out }))?
        );
    } else {
        print_tables(&results)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The demo's section: the three pipelines clean, under ± 45 % flicker and under a 140 px occluding
/// blob (short sequences); `robustness.png` in the run folder. Fails unless the pooled estimate is
/// within its bounds and steadier than the average.
pub fn demo_section(out: &Path) -> Result<serde_json::Value> {
    outln!(
        "\n9. sensing robustness (our pooled PnP against the paper's rejected alternatives: per-tag PnP averaged, \
         and keyline markers tracked by nearest neighbour; the full matrix: `fingereye bench robustness`)"
    );
    let setup = Setup::new(QUICK)?;
    let plan = [
        (Perturbation::Flicker, 0.0),
        (Perturbation::Flicker, 45.0),
        (Perturbation::Occlusion, 0.0),
        (Perturbation::Occlusion, 140.0),
    ];
    let results = setup.measure(&plan, |_| {})?;
    write_figures(out, &results)?;
    print_tables(&results)?;
    for r in &results {
        let clean = &r.strengths[0].pipelines;
        if !(clean[0].error_um.p95 < 2.0 && clean[0].jitter_um < clean[1].jitter_um) {
            anyhow::bail!(
                "sensing robustness, {}: the pooled estimate is off its bounds (p95 {:.2} µm, jitter {:.2} µm \
                 against the average's {:.2})",
                r.perturbation.name(),
                clean[0].error_um.p95,
                clean[0].jitter_um,
                clean[1].jitter_um
            );
        }
    }
    Ok(serde_json::to_value(&results)?)
}

/// Each perturbation's figure and the sheet of all of them.
fn write_figures(out: &Path, results: &[PerturbationResult]) -> Result<()> {
    let figures = results
        .iter()
        .map(|r| figure(out, r))
        .collect::<Result<Vec<_>>>()?;
    save_png(&contact_sheet(&figures, 2), &out.join("robustness.png"))
}

/// `robustness-<perturbation>.png`: p95 translation error of ΔL against strength, a curve per
/// pipeline; returns the image for the contact sheet.
fn figure(out: &Path, r: &PerturbationResult) -> Result<RgbImage> {
    let colors = [
        plotters::style::RGBColor(31, 119, 180),
        plotters::style::RGBColor(214, 39, 40),
        plotters::style::RGBColor(44, 160, 44),
        plotters::style::RGBColor(255, 127, 14),
    ];
    let names: Vec<&'static str> = r
        .strengths
        .first()
        .map(|s| s.pipelines.iter().map(|p| p.pipeline).collect())
        .unwrap_or_default();
    let series: Vec<Series<'_>> = names
        .iter()
        .enumerate()
        .map(|(i, name)| Series {
            label: name,
            points: r
                .strengths
                .iter()
                .map(|s| (s.x, s.pipelines[i].error_um.p95))
                .collect(),
            color: colors[i % colors.len()],
            markers: true,
        })
        .collect();
    let img = line_plot(
        &format!("ΔL error under {} (p95)", r.perturbation.name()),
        r.x_label,
        "p95 translation error of ΔL (µm)",
        &series,
        (900, 560),
    )?;
    save_png(
        &img,
        &out.join(format!("robustness-{}.png", r.perturbation.name())),
    )?;
    Ok(img)
}

/// The human-readable tables, one per perturbation, with where each pipeline breaks.
fn print_tables(results: &[PerturbationResult]) -> Result<()> {
    for r in results {
        outln!("\n{} ({})", r.perturbation.name(), r.x_label);
        outln!(
            "{:>8} | {:<25} | {:>6} | {:>21} | {:>24} | {:>14}",
            "strength",
            "pipeline",
            "lost",
            "ΔL error µm med/p95/max",
            "ΔL error mrad med/p95/max",
            "jitter µm/mrad"
        );
        for s in &r.strengths {
            for p in &s.pipelines {
                outln!(
                    "{:>8.3} | {:<25} | {:>5.1}% | {:>6.2} {:>6.2} {:>7.2} | {:>7.3} {:>7.3} {:>8.3} | {:>6.2} {:>7.3}",
                    s.x,
                    p.pipeline,
                    100.0 * p.lost,
                    p.error_um.median,
                    p.error_um.p95,
                    p.error_um.worst,
                    p.error_mrad.median,
                    p.error_mrad.p95,
                    p.error_mrad.worst,
                    p.jitter_um,
                    p.jitter_mrad
                );
            }
        }
        for (name, at) in &r.breaks_at {
            match at {
                Some(x) => outln!("  {name} breaks at {x:.3}"),
                None => outln!("  {name} holds to the strongest"),
            }
        }
    }
    Ok(())
}
