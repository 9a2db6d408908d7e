//! `fingereye bench sense`: our acquisition and tracking modes and (with the `apriltag` feature)
//! libapriltag on a frame set with ground truth, single thread, in one run.
//!
//! How each figure is measured:
//! - **time**: per frame, the median over `repeats` runs; the table gives the median and 95th
//!   percentile over frames. Ours: [`FrameReport::elapsed`](fingereye_sense::FrameReport) (detection or
//!   tracking *and* the pooled pose). libapriltag: `apriltag_detector_detect` only (no pose), as in
//!   `research/tag-anchors.md` §2.
//! - **CPU**: thread CPU time of each run (`clock_gettime`); the table gives the mean per run, and the
//!   figure to compare on a loaded machine.
//! - **acquire**: `reset_tracking()` before every run, so each is a full-frame detection + pose.
//! - **track**: one sensor per frame, locked on it before timing; each timed run tracks the frame from
//!   the previous pose (the same frame, so the prediction is exact: a tracked frame without motion).
//! - **order**: frame by frame; on each frame every method runs its repeats back to back, one method
//!   after the other. A method's time on a frame is thus measured within a second of the reference's
//!   on the same frame, and the speed-ups are medians of these paired per-frame ratios: a shared
//!   machine's slow phases (tens of seconds here) fall on both sides of a ratio instead of on one
//!   method, as they did when each method ran over all frames in turn.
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
    /// Per frame: median thread CPU time over the repeats, s (empty where unavailable).
    pub cpu_s: Vec<f64>,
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

/// How a method runs one frame: `(frame index, image, keep)`, where `keep` asks for the detections
/// and pose to be copied out (the scored run).
type RunFrame<'a> = Box<dyn FnMut(usize, &GrayImage, bool) -> Result<Run> + 'a>;

/// A method under measurement: its result so far (name and whether it has a pose included), and how it
/// runs a frame.
pub struct Method<'a> {
    result: MethodResult,
    run: RunFrame<'a>,
}

/// Times every method on every frame and scores each method's last run per frame.
///
/// Frame by frame, each method's `repeats` runs back to back (a sensor tracking a video stays warm in
/// the cache, and so does each method here), the methods one after another on the same frame, so that
/// the per-frame ratios pair measurements taken moments apart. `tick(name)` is called after each run.
pub fn measure(
    input: &BenchInput,
    methods: Vec<Method<'_>>,
    repeats: u32,
    tick: &mut dyn FnMut(&str),
) -> Result<Vec<MethodResult>> {
    let repeats = repeats.max(1);
    let mut methods = methods;
    let mut wall = vec![vec![0.0f64; repeats as usize]; methods.len()];
    let mut cpu = vec![vec![0.0f64; repeats as usize]; methods.len()];
    let mut cpu_known = true;
    for (i, (k, img)) in input.frames.iter().enumerate() {
        let file = &input.truth.frames[*k].file;
        for (mi, m) in methods.iter_mut().enumerate() {
            let mut last = None;
            let mut in_mode = true;
            for rep in 0..repeats as usize {
                let keep = rep + 1 == repeats as usize;
                let (r, c) = crate::cputime::measure(|| (m.run)(i, img, keep));
                let r = r.with_context(|| format!("{}: {file}", m.result.name))?;
                wall[mi][rep] = r.elapsed_s;
                match c {
                    Some(c) => cpu[mi][rep] = c,
                    None => cpu_known = false,
                }
                in_mode &= r.in_mode;
                if keep {
                    last = Some(r);
                }
                tick(&m.result.name);
            }
            let res = &mut m.result;
            res.wall_s.push(median(&wall[mi]));
            if cpu_known {
                res.cpu_s.push(median(&cpu[mi]));
                *res.cpu_total_s.get_or_insert(0.0) += cpu[mi].iter().sum::<f64>();
            }
            res.runs += repeats as usize;
            res.frames += 1;
            res.frames_in_mode += usize::from(in_mode);
            if let Some(r) = last {
                let truth = &input.truth.frames[*k];
                res.score.add(&input.truth.ids, truth, &r.tags);
                if let Some(p) = r.pose {
                    res.pose_errors
                        .push(pose_error(&truth.camera_from_plate, &p));
                }
            }
        }
    }
    Ok(methods
        .into_iter()
        .map(|m| {
            let mut r = m.result;
            if !cpu_known {
                r.cpu_s.clear();
                r.cpu_total_s = None;
            }
            r
        })
        .collect())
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

/// One of our modes as a method.
///
/// Acquisition: one sensor, `reset_tracking()` before every run. Tracking: one sensor per frame,
/// locked on its frame before timing starts, so every timed run tracks from the previous pose.
pub fn ours<'a>(input: &'a BenchInput, mode: OurMode) -> Result<Method<'a>> {
    let new_session = || Session::new(input.camera.clone(), &input.board, SensorConfig::default());
    let result = |name: &str| MethodResult {
        name: name.into(),
        has_pose: true,
        ..MethodResult::default()
    };
    Ok(match mode {
        OurMode::Acquire => {
            let mut session = new_session()?;
            Method {
                result: result("fingereye acquire"),
                run: Box::new(move |_, img, keep| {
                    session.sensor_mut().reset_tracking();
                    session_run(&mut session, img, TrackMode::Acquire, keep)
                }),
            }
        }
        OurMode::Track => {
            let mut sessions = Vec::with_capacity(input.frames.len());
            for (k, img) in &input.frames {
                let mut s = new_session()?;
                s.process(img)
                    .with_context(|| format!("{}: locking", input.truth.frames[*k].file))?;
                sessions.push(s);
            }
            Method {
                result: result("fingereye track"),
                run: Box::new(move |i, img, keep| {
                    session_run(&mut sessions[i], img, TrackMode::Track, keep)
                }),
            }
        }
    })
}

/// libapriltag (tag25h9, one thread) at `decimate` as a method (detection only; each frame's image
/// buffer is filled before timing starts).
#[cfg(feature = "apriltag")]
pub fn apriltag<'a>(input: &'a BenchInput, decimate: f32) -> Result<Method<'a>> {
    let mut anchor = crate::anchor::AprilTagAnchor::new(decimate)?;
    let images = input
        .frames
        .iter()
        .map(|(_, img)| anchor.image(img))
        .collect::<Result<Vec<_>>>()?;
    Ok(Method {
        result: MethodResult {
            name: format!("libapriltag dec {decimate}"),
            ..MethodResult::default()
        },
        run: Box::new(move |i, _, keep| {
            let t = Instant::now();
            let tags = anchor.detect(&images[i]);
            let elapsed_s = t.elapsed().as_secs_f64();
            Ok(Run {
                elapsed_s,
                in_mode: true,
                tags: if keep { tags } else { Vec::new() },
                pose: None,
            })
        }),
    })
}

/// Median over frames of `reference[i] / method[i]`, the per-frame paired ratio (> 1: the method is
/// faster); `None` when the two were not measured on the same frames.
pub fn paired_speedup(reference: &[f64], method: &[f64]) -> Option<f64> {
    if reference.is_empty() || reference.len() != method.len() {
        return None;
    }
    let ratios: Vec<f64> = reference
        .iter()
        .zip(method)
        .filter(|(_, m)| **m > 0.0)
        .map(|(r, m)| r / m)
        .collect();
    (!ratios.is_empty()).then(|| median(&ratios))
}

/// The results table; speed-ups are the medians of the per-frame `reference` time / method time (> 1:
/// faster than the reference), or the ratio of the medians where frames are not paired.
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
            paired_speedup(&reference.wall_s, &r.wall_s)
                .unwrap_or(reference.median_s() / r.median_s()),
            paired_speedup(&reference.cpu_s, &r.cpu_s)
                .or(cpu.zip(ref_cpu).map(|(c, rc)| rc / c))
                .map_or_else(|| "–".to_owned(), |x| format!("{x:.2}")),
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

    #[test]
    fn speedups_pair_frames_and_take_the_median_ratio() {
        // Per-frame ratios 2, 4, 2: the median is 2, where the ratio of medians would say 4 (the
        // method's median frame is not the reference's).
        assert_eq!(
            paired_speedup(&[2.0, 4.0, 6.0], &[1.0, 1.0, 3.0]),
            Some(2.0)
        );
        assert_eq!(paired_speedup(&[2.0, 4.0], &[1.0]), None);
        assert_eq!(paired_speedup(&[], &[]), None);
        let a = MethodResult {
            name: "a".into(),
            wall_s: vec![2.0, 4.0, 6.0],
            ..Default::default()
        };
        let b = MethodResult {
            name: "b".into(),
            wall_s: vec![1.0, 1.0, 3.0],
            ..Default::default()
        };
        let t = table(&[a.clone(), b], &a);
        let row = t
            .lines()
            .find(|l| l.starts_with("b "))
            .expect("a row for b");
        assert!(row.contains(" 2.00 "), "{row}");
    }
}
