//! `fingereye bench sense`: our acquisition and tracking modes and (with the `apriltag` feature)
//! libapriltag on a frame set with ground truth, single thread, in one run.
//!
//! How each figure is measured:
//! - **time**: per frame, the median over `repeats` runs; the table gives the median and 95th
//!   percentile over frames. Ours: [`FrameReport::elapsed`](fingereye_sense::FrameReport) (detection or
//!   tracking *and* the pooled pose). libapriltag: `apriltag_detector_detect` only (no pose), as in
//!   `research/tag-anchors.md` §2.
//! - **CPU**: thread CPU time of all timed runs of a method divided by their number (a mean per
//!   frame); the figure to compare on a loaded machine.
//! - **acquire**: `reset_tracking()` before every run, so each is a full-frame detection + pose.
//! - **track**: one sensor per frame, locked on it before timing; each timed run tracks the frame from
//!   the previous pose (the same frame, so the prediction is exact: a tracked frame without motion).
//! - runs go in passes over all frames (`repeats` passes), so caches are not kept warm by one frame.
//! - **detection / corners**: [`fingereye_tags::truth`] definitions (those of `score.py`), on the last run.

use std::path::{Path, PathBuf};
#[cfg(feature = "apriltag")]
use std::time::Instant;

use anyhow::{bail, Context, Result};
use fingereye_sense::{CameraModel, SensorConfig, TrackMode};
use image::GrayImage;
use nalgebra::{Isometry3, Vector2};

use crate::input_files::{self, Board};
use crate::sense_output::{median, quantile};
use crate::sense_session::Session;
use fingereye_tags::truth::{pose_error, GroundTruth, ScoreByKind};

/// Kinds of frames counted as "clean + lighting" for the corner RMS column.
pub const EASY_KINDS: [&str; 2] = ["clean", "light"];
/// Kind of the hard frames.
pub const HARD_KIND: &str = "hard";

/// A frame set with its camera, layout and ground truth.
pub struct BenchInput {
    /// The folder read.
    pub dir: PathBuf,
    /// The camera model (`camera.toml`).
    pub camera: CameraModel,
    /// The layout and family (`layout.toml`).
    pub board: Board,
    /// The ground truth (`gt.json`).
    pub truth: GroundTruth,
    /// The frames, in file-name order: (index into `truth.frames`, image).
    pub frames: Vec<(usize, GrayImage)>,
}

/// The default data folder: `../shared/data/tags` relative to the current directory, if it exists.
pub fn default_data_dir() -> Option<PathBuf> {
    let p = PathBuf::from("../shared/data/tags");
    p.is_dir().then_some(p)
}

impl BenchInput {
    /// Loads every PNG of `dir` that `gt.json` describes, with `camera.toml` and `layout.toml`.
    pub fn load(dir: &Path) -> Result<Self> {
        let camera = input_files::load_camera(&dir.join("camera.toml"))?;
        let board = input_files::load_board(&dir.join("layout.toml"))?;
        let truth = GroundTruth::load(&dir.join("gt.json"))?;
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("listing {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        files.sort();
        let mut frames = Vec::new();
        for path in files {
            let name = input_files::basename(&path);
            let Some(k) = truth.frames.iter().position(|f| f.file == name) else {
                tracing::info!(file = %name, "no ground truth; skipped");
                continue;
            };
            frames.push((k, input_files::load_gray(&path)?));
        }
        if frames.is_empty() {
            bail!("{} holds no PNG frame described by gt.json", dir.display());
        }
        Ok(Self {
            dir: dir.to_owned(),
            camera,
            board,
            truth,
            frames,
        })
    }
}

/// What one method gave over the frame set.
#[derive(Clone, Debug, Default)]
pub struct MethodResult {
    /// Table name.
    pub name: String,
    /// Per frame: median wall time over the repeats, s.
    pub wall_s: Vec<f64>,
    /// Thread CPU time of all timed runs together, s (`None` where unavailable).
    pub cpu_total_s: Option<f64>,
    /// Timed runs (frames × repeats).
    pub runs: usize,
    /// Detection scores by frame kind.
    pub score: ScoreByKind,
    /// Per frame with a valid pose: (translation error m, rotation error rad).
    pub pose_errors: Vec<(f64, f64)>,
    /// Frames whose timed runs all stayed in the intended mode (acquire / track).
    pub frames_in_mode: usize,
    /// Frames measured.
    pub frames: usize,
    /// Whether the method estimates a pose.
    pub has_pose: bool,
}

impl MethodResult {
    /// Median over frames of the per-frame time, s.
    pub fn median_s(&self) -> f64 {
        median(&self.wall_s)
    }

    /// 95th percentile over frames of the per-frame time, s.
    pub fn p95_s(&self) -> f64 {
        let mut v = self.wall_s.clone();
        v.sort_by(f64::total_cmp);
        quantile(&v, 0.95)
    }

    /// Mean thread CPU time per run, s (`None` where unavailable).
    ///
    /// Implementation note: the kernel's per-thread CPU counter advances in scheduler ticks (4 ms
    /// here), so it is read once around all runs of a method, not per frame.
    pub fn cpu_mean_s(&self) -> Option<f64> {
        self.cpu_total_s
            .filter(|_| self.runs > 0)
            .map(|c| c / self.runs as f64)
    }
}

/// Which of our modes to measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OurMode {
    /// Full-frame detection + pose on every run.
    Acquire,
    /// Tracking from the previous pose.
    Track,
}

/// One timed run of a method on one frame.
struct Run {
    /// Wall time, s.
    elapsed_s: f64,
    /// Whether the run stayed in the method's mode.
    in_mode: bool,
    /// Detections (only filled on the last repeat).
    tags: Vec<(u32, [Vector2<f64>; 4])>,
    /// Valid pose (only on the last repeat).
    pose: Option<Isometry3<f64>>,
}

/// Times `run(frame index, image, keep)` over `repeats` passes of all frames (one thread CPU reading
/// around all of them), calling `tick` after each run, and scores the last pass (`keep` = true).
fn measure_method(
    input: &BenchInput,
    mut res: MethodResult,
    repeats: u32,
    tick: &mut dyn FnMut(),
    mut run: impl FnMut(usize, &GrayImage, bool) -> Result<Run>,
) -> Result<MethodResult> {
    let n = input.frames.len();
    let mut times: Vec<Vec<f64>> = vec![Vec::with_capacity(repeats as usize); n];
    let mut last: Vec<Option<Run>> = (0..n).map(|_| None).collect();
    let mut in_mode = vec![true; n];
    let (outcome, cpu) = crate::cputime::measure(|| -> Result<()> {
        // Frame by frame, its repeats back to back: a sensor tracking a video stays warm in the cache,
        // and so does each method here (interleaving 50 tracking sessions measured cold caches).
        for (i, (k, img)) in input.frames.iter().enumerate() {
            for rep in 0..repeats {
                let keep = rep + 1 == repeats;
                let r = run(i, img, keep).with_context(|| input.truth.frames[*k].file.clone())?;
                times[i].push(r.elapsed_s);
                in_mode[i] &= r.in_mode;
                if keep {
                    last[i] = Some(r);
                }
                tick();
            }
        }
        Ok(())
    });
    outcome?;
    res.cpu_total_s = cpu;
    res.runs = n * repeats as usize;
    for (i, ((k, _), r)) in input.frames.iter().zip(last).enumerate() {
        let Some(r) = r else { continue };
        let truth = &input.truth.frames[*k];
        res.wall_s.push(median(&times[i]));
        res.score.add(&input.truth.ids, truth, &r.tags);
        if let Some(p) = r.pose {
            res.pose_errors
                .push(pose_error(&truth.camera_from_plate, &p));
        }
        res.frames += 1;
        res.frames_in_mode += usize::from(in_mode[i]);
    }
    Ok(res)
}

/// The run of one frame by a session; detections and pose are copied out when `keep`.
fn session_run(session: &mut Session, img: &GrayImage, want: TrackMode, keep: bool) -> Result<Run> {
    let r = session.process(img)?;
    Ok(Run {
        elapsed_s: r.elapsed.as_secs_f64(),
        in_mode: r.mode == want,
        tags: if keep {
            r.tags.iter().map(|t| (t.id, t.corners)).collect()
        } else {
            Vec::new()
        },
        pose: r
            .pose
            .as_ref()
            .filter(|_| keep && r.valid)
            .map(|p| p.camera_from_plate),
    })
}

/// Measures one of our modes over every frame; `tick` is called after each timed run.
///
/// Acquisition: one sensor, `reset_tracking()` before every run. Tracking: one sensor per frame,
/// locked on its frame before timing starts, so every timed run tracks from the previous pose.
pub fn run_ours(
    input: &BenchInput,
    mode: OurMode,
    repeats: u32,
    mut tick: impl FnMut(),
) -> Result<MethodResult> {
    let new_session = || Session::new(input.camera.clone(), &input.board, SensorConfig::default());
    let res = MethodResult {
        has_pose: true,
        ..MethodResult::default()
    };
    match mode {
        OurMode::Acquire => {
            let mut session = new_session()?;
            let res = MethodResult {
                name: "fingereye acquire".into(),
                ..res
            };
            measure_method(input, res, repeats, &mut tick, |_, img, keep| {
                session.sensor_mut().reset_tracking();
                session_run(&mut session, img, TrackMode::Acquire, keep)
            })
        }
        OurMode::Track => {
            let mut sessions = Vec::with_capacity(input.frames.len());
            for (k, img) in &input.frames {
                let mut s = new_session()?;
                s.process(img)
                    .with_context(|| format!("{}: locking", input.truth.frames[*k].file))?;
                sessions.push(s);
            }
            let res = MethodResult {
                name: "fingereye track".into(),
                ..res
            };
            measure_method(input, res, repeats, &mut tick, |i, img, keep| {
                session_run(&mut sessions[i], img, TrackMode::Track, keep)
            })
        }
    }
}

/// Measures libapriltag (tag25h9, one thread) at `decimate` over every frame (detection only; each
/// frame's image buffer is filled before timing starts).
#[cfg(feature = "apriltag")]
pub fn run_apriltag(
    input: &BenchInput,
    decimate: f32,
    repeats: u32,
    mut tick: impl FnMut(),
) -> Result<MethodResult> {
    let mut anchor = crate::anchor::AprilTagAnchor::new(decimate)?;
    let images = input
        .frames
        .iter()
        .map(|(_, img)| anchor.image(img))
        .collect::<Result<Vec<_>>>()?;
    let res = MethodResult {
        name: format!("libapriltag dec {decimate}"),
        ..MethodResult::default()
    };
    measure_method(input, res, repeats, &mut tick, |i, _, keep| {
        let t = Instant::now();
        let tags = anchor.detect(&images[i]);
        let elapsed_s = t.elapsed().as_secs_f64();
        Ok(Run {
            elapsed_s,
            in_mode: true,
            tags: if keep { tags } else { Vec::new() },
            pose: None,
        })
    })
}

/// The results table; speed-ups are `reference` time / method time (> 1: faster than the reference).
pub fn table(results: &[MethodResult], reference: &MethodResult) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<20} {:>8} {:>8} {:>8} | {:>6} {:>6} {:>4} | {:>9} {:>9} | {:>15} | {:>8} {:>8}",
        "method",
        "med ms",
        "p95 ms",
        "CPU mean",
        "det",
        "hard",
        "bad",
        "rms c+l",
        "rms hard",
        "pose µm / mrad",
        "× wall",
        "× CPU"
    );
    let _ = writeln!(s, "{}", "-".repeat(140));
    let ref_cpu = reference.cpu_mean_s();
    for r in results {
        let all = r.score.total(&[]);
        let hard = r.score.total(&[HARD_KIND]);
        let easy = r.score.total(&EASY_KINDS);
        let cpu = r.cpu_mean_s();
        let pose = if r.has_pose && !r.pose_errors.is_empty() {
            let t: Vec<f64> = r.pose_errors.iter().map(|e| e.0 * 1e6).collect();
            let a: Vec<f64> = r.pose_errors.iter().map(|e| e.1 * 1e3).collect();
            format!("{:.2} / {:.3}", median(&t), median(&a))
        } else {
            "–".to_owned()
        };
        let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map_or_else(|| "–".to_owned(), f);
        let _ = writeln!(
            s,
            "{:<20} {:>8.3} {:>8.3} {:>8} | {:>6.4} {:>6.4} {:>4} | {:>9.4} {:>9.4} | {:>15} | {:>8.2} {:>8}",
            r.name,
            r.median_s() * 1e3,
            r.p95_s() * 1e3,
            opt(cpu, &|c| format!("{:.3}", c * 1e3)),
            all.rate(),
            hard.rate(),
            all.bad,
            easy.corner_rms_px(),
            hard.corner_rms_px(),
            pose,
            reference.median_s() / r.median_s(),
            cpu.zip(ref_cpu).map_or_else(|| "–".to_owned(), |(c, rc)| format!("{:.2}", rc / c)),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_lists_every_method() {
        let a = MethodResult {
            name: "a".into(),
            wall_s: vec![0.002, 0.004],
            cpu_total_s: Some(0.004),
            runs: 2,
            frames: 2,
            ..Default::default()
        };
        let b = MethodResult {
            name: "b".into(),
            wall_s: vec![0.001],
            frames: 1,
            ..Default::default()
        };
        let t = table(&[a.clone(), b], &a);
        assert!(t.contains("\na ") && t.contains("\nb "), "{t}");
        assert!(t.contains("3.00"), "b is 3× faster than a: {t}");
    }
}
