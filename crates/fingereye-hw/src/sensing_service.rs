//! The live sensing service: each FingerEye module's tip eye, at full resolution, through the sensing
//! pipeline (detection, tracking, pooled PnP, ΔL against a tare, wrench from the module's
//! calibration), one thread per module so modules run in parallel, publishing the newest reading of
//! each with its capture stamp and latency.
//!
//! A module thread takes every new frame of its camera in order (`wait_newer`), splits out the tip eye
//! into a reused buffer, converts it to grey into another, and processes it; nothing is allocated per
//! frame once the buffers exist. The first `tare_frames` valid poses after start (or after
//! [`SensingService::retare`]) are averaged into the no-contact reference.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use fingereye_control::{DeviceError, PlateReading, PlateStream};
use fingereye_sense::wrench::WrenchModel;
use fingereye_sense::{Deformation, PlateSensor, TareAccumulator};
use image::{GrayImage, RgbImage};
use nalgebra::Isometry3;

use crate::camera::{CameraStream, Eye, StereoSplit};
use crate::clock::monotonic_ns;

/// One FingerEye module as the service runs it.
pub struct ModuleSetup {
    /// Module name (e.g. `index`).
    pub name: String,
    /// Its stereo camera.
    pub camera: Arc<CameraStream>,
    /// How its frame splits into tip and root eyes.
    pub split: StereoSplit,
    /// Eye size (px), e.g. 640 × 480.
    pub eye_size: (u32, u32),
    /// The pipeline for its tip eye (camera model, layout, family, settings).
    pub sensor: PlateSensor,
    /// The module's wrench calibration, if it has one.
    pub wrench: Option<WrenchModel>,
    /// Valid poses averaged into the tare at start.
    pub tare_frames: usize,
}

/// One processed frame of a module.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModuleReading {
    /// The camera frame's sequence number.
    pub seq: u64,
    /// The frame's capture stamp, CLOCK_MONOTONIC ns.
    pub capture_ns: u64,
    /// When the reading was published, CLOCK_MONOTONIC ns.
    pub published_ns: u64,
    /// Pipeline time of this frame, ns.
    pub processing_ns: u64,
    /// Whether the pose passed the quality gate.
    pub valid: bool,
    /// Whether a tare reference exists (ΔL and wrench need one).
    pub tared: bool,
    /// The plate pose, when one was computed (X_cam = R·X_plate + t, m).
    pub camera_from_plate: Option<Isometry3<f64>>,
    /// ΔL against the tare, when valid and tared.
    pub delta_l: Option<Deformation>,
    /// Wrench [Fx, Fy, Fz, Tx, Ty, Tz] (N, N·m) from the calibration, when ΔL exists.
    pub wrench: Option<[f64; 6]>,
    /// Tags the pose used.
    pub tags_used: usize,
    /// Frames the camera lost just before this one.
    pub dropped_before: u64,
}

impl ModuleReading {
    /// Capture-to-publish latency, ns.
    pub fn latency_ns(&self) -> u64 {
        self.published_ns.saturating_sub(self.capture_ns)
    }
}

/// Latency figures of one module so far.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ModuleStats {
    /// Module name.
    pub name: String,
    /// Frames processed.
    pub frames: u64,
    /// Frames with a valid pose.
    pub valid: u64,
    /// Frames the camera dropped before they reached us.
    pub camera_dropped: u64,
    /// Median capture-to-publish latency, s.
    pub latency_median_s: f64,
    /// 99th-percentile capture-to-publish latency, s.
    pub latency_p99_s: f64,
    /// Median pipeline time, s.
    pub processing_median_s: f64,
    /// 99th-percentile pipeline time, s.
    pub processing_p99_s: f64,
}

/// Keeps the latest latencies (a fixed ring, so memory does not grow with run time).
#[derive(Debug)]
struct LatencyRing {
    latency: Vec<u64>,
    processing: Vec<u64>,
    next: usize,
    frames: u64,
    valid: u64,
    dropped: u64,
}

const RING: usize = 16_384;

impl LatencyRing {
    fn new() -> Self {
        Self {
            latency: Vec::with_capacity(RING),
            processing: Vec::with_capacity(RING),
            next: 0,
            frames: 0,
            valid: 0,
            dropped: 0,
        }
    }

    fn push(&mut self, r: &ModuleReading) {
        if self.latency.len() < RING {
            self.latency.push(r.latency_ns());
            self.processing.push(r.processing_ns);
        } else {
            self.latency[self.next] = r.latency_ns();
            self.processing[self.next] = r.processing_ns;
            self.next = (self.next + 1) % RING;
        }
        self.frames += 1;
        self.valid += u64::from(r.valid);
        self.dropped += r.dropped_before;
    }
}

/// The `q`-quantile of `values` (nearest rank), seconds.
fn quantile_s(values: &[u64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_unstable();
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1] as f64 * 1e-9
}

/// The frame of the newest reading and its accepted tag corners (tip-eye pixels), for viewers.
struct Snapshot {
    frame: Option<Arc<crate::camera::Frame>>,
    corners: Vec<[f32; 2]>,
}

struct Shared {
    latest: Mutex<Option<ModuleReading>>,
    snapshot: Mutex<Snapshot>,
    ring: Mutex<LatencyRing>,
    retare: AtomicBool,
    last_error: Mutex<Option<String>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The running service.
pub struct SensingService {
    names: Vec<String>,
    splits: Vec<StereoSplit>,
    shared: Vec<Arc<Shared>>,
    threads: Vec<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    published: Arc<AtomicU64>,
}

impl SensingService {
    /// Starts one processing thread per module.
    pub fn spawn(modules: Vec<ModuleSetup>) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let published = Arc::new(AtomicU64::new(0));
        let mut names = Vec::new();
        let mut splits = Vec::new();
        let mut shared = Vec::new();
        let mut threads = Vec::new();
        for m in modules {
            let s = Arc::new(Shared {
                latest: Mutex::new(None),
                snapshot: Mutex::new(Snapshot {
                    frame: None,
                    corners: Vec::with_capacity(4 * 64),
                }),
                ring: Mutex::new(LatencyRing::new()),
                retare: AtomicBool::new(false),
                last_error: Mutex::new(None),
            });
            names.push(m.name.clone());
            splits.push(m.split);
            shared.push(s.clone());
            let stop = stop.clone();
            let published = published.clone();
            let name = m.name.clone();
            let handle = std::thread::Builder::new()
                .name(format!("sense-{name}"))
                .spawn(move || module_loop(m, &s, &stop, &published));
            match handle {
                Ok(h) => threads.push(h),
                Err(e) => tracing::error!("sensing thread for module {name:?} did not start: {e}"),
            }
        }
        Self {
            names,
            splits,
            shared,
            threads,
            stop,
            published,
        }
    }

    /// Module names in order.
    pub fn module_names(&self) -> &[String] {
        &self.names
    }

    /// How module `i`'s stereo frame splits into its eyes.
    pub fn split(&self, i: usize) -> Option<StereoSplit> {
        self.splits.get(i).copied()
    }

    /// The newest reading of module `i`.
    pub fn reading(&self, i: usize) -> Option<ModuleReading> {
        self.shared.get(i).and_then(|s| *lock(&s.latest))
    }

    /// The camera frame behind module `i`'s newest reading (the whole stereo frame) and the tag
    /// corners accepted on its tip eye, in tip-eye pixels (for live viewers).
    pub fn snapshot(&self, i: usize) -> Option<(Arc<crate::camera::Frame>, Vec<[f32; 2]>)> {
        let s = self.shared.get(i)?;
        let snap = lock(&s.snapshot);
        snap.frame.clone().map(|f| (f, snap.corners.clone()))
    }

    /// Module `i`'s newest reading as the control loops take it (press depth −δz).
    pub fn plate_reading(&self, i: usize) -> Option<PlateReading> {
        self.reading(i).map(|r| PlateReading {
            seq: r.seq,
            timestamp_ns: r.capture_ns,
            press_depth_m: r.delta_l.map(|d| d.press_depth()),
        })
    }

    /// Readings published so far, all modules together.
    pub fn published(&self) -> u64 {
        self.published.load(Ordering::Relaxed)
    }

    /// Takes a new tare on every module (the next `tare_frames` valid poses; keep the plates free).
    pub fn retare(&self) {
        for s in &self.shared {
            s.retare.store(true, Ordering::Relaxed);
        }
    }

    /// The last processing error of module `i`, if any.
    pub fn last_error(&self, i: usize) -> Option<String> {
        self.shared.get(i).and_then(|s| lock(&s.last_error).clone())
    }

    /// Latency statistics of every module so far.
    pub fn stats(&self) -> Vec<ModuleStats> {
        self.names
            .iter()
            .zip(&self.shared)
            .map(|(name, s)| {
                let r = lock(&s.ring);
                ModuleStats {
                    name: name.clone(),
                    frames: r.frames,
                    valid: r.valid,
                    camera_dropped: r.dropped,
                    latency_median_s: quantile_s(&r.latency, 0.5),
                    latency_p99_s: quantile_s(&r.latency, 0.99),
                    processing_median_s: quantile_s(&r.processing, 0.5),
                    processing_p99_s: quantile_s(&r.processing, 0.99),
                }
            })
            .collect()
    }

    /// Stops the threads and returns the final statistics.
    pub fn stop(mut self) -> Vec<ModuleStats> {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            if t.join().is_err() {
                tracing::error!("a sensing thread panicked");
            }
        }
        self.stats()
    }
}

impl Drop for SensingService {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl PlateStream for SensingService {
    fn module_count(&self) -> usize {
        self.names.len()
    }

    fn latest(&mut self, module: usize) -> Result<Option<PlateReading>, DeviceError> {
        Ok(self.plate_reading(module))
    }
}

/// BT.601 luma into a reused grey buffer (the pipeline works on grey): the sensing crate's one rule,
/// which the twin and the CLI use too.
pub use fingereye_sense::rgb_to_gray_into;

fn module_loop(mut m: ModuleSetup, s: &Shared, stop: &AtomicBool, published: &AtomicU64) {
    let (w, h) = m.eye_size;
    let mut tip = RgbImage::new(w, h);
    let mut gray = GrayImage::new(w, h);
    let mut tare = TareAccumulator::new(m.tare_frames);
    let mut last_seq = None;
    while !stop.load(Ordering::Relaxed) {
        let Some(frame) = m.camera.wait_newer(last_seq, Duration::from_millis(100)) else {
            continue;
        };
        last_seq = Some(frame.seq);
        if s.retare.swap(false, Ordering::Relaxed) {
            tare.clear();
            m.sensor.clear_reference();
        }
        if let Err(e) = m.split.eye_into(&frame.image, Eye::Tip, &mut tip) {
            *lock(&s.last_error) = Some(format!("module {:?}: {e}", m.name));
            continue;
        }
        rgb_to_gray_into(&tip, &mut gray);
        let tared_before = m.sensor.reference().is_some();
        let report = match m.sensor.process(&gray) {
            Ok(r) => r,
            Err(e) => {
                *lock(&s.last_error) = Some(format!("module {:?}: {e}", m.name));
                continue;
            }
        };
        {
            let mut snap = lock(&s.snapshot);
            snap.corners.clear();
            for t in &report.tags {
                snap.corners
                    .extend(t.corners.iter().map(|c| [c.x as f32, c.y as f32]));
            }
            snap.frame = Some(frame.clone());
        }
        let pose = report.pose.as_ref().map(|p| p.camera_from_plate);
        let tags_used = report.pose.as_ref().map_or(0, |p| p.tags_used);
        let valid = report.valid;
        let processing_ns = u64::try_from(report.elapsed.as_nanos()).unwrap_or(u64::MAX);
        let mut delta_l = report.deformation;
        if !tared_before && valid {
            tare.offer(report);
            if tare.is_ready() {
                match tare.reference() {
                    Ok(r) => {
                        tracing::info!(
                            "module {:?}: tared on {} frames (σ_t {:.2} µm)",
                            m.name,
                            r.frames,
                            r.translation_std.norm() * 1e6
                        );
                        let d = pose.map(|p| r.deformation(&p));
                        m.sensor.set_reference(r);
                        delta_l = d;
                    }
                    Err(e) => *lock(&s.last_error) = Some(format!("module {:?}: {e}", m.name)),
                }
            }
        }
        let wrench = match (&m.wrench, &delta_l) {
            (Some(model), Some(dl)) => Some(model.wrench(dl)),
            _ => None,
        };
        let reading = ModuleReading {
            seq: frame.seq,
            capture_ns: frame.timestamp_ns,
            published_ns: monotonic_ns(),
            processing_ns,
            valid,
            tared: m.sensor.reference().is_some(),
            camera_from_plate: pose,
            delta_l: if valid { delta_l } else { None },
            wrench: if valid { wrench } else { None },
            tags_used,
            dropped_before: frame.dropped_before,
        };
        *lock(&s.latest) = Some(reading);
        lock(&s.ring).push(&reading);
        published.fetch_add(1, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<u64> = (1..=100).map(|x| x * 1_000_000).collect();
        assert!((quantile_s(&v, 0.5) - 0.050).abs() < 1e-12);
        assert!((quantile_s(&v, 0.99) - 0.099).abs() < 1e-12);
        assert!(quantile_s(&[], 0.5).is_nan());
    }

    #[test]
    fn luma_of_primaries() {
        let mut rgb = RgbImage::new(3, 1);
        rgb.put_pixel(0, 0, image::Rgb([255, 255, 255]));
        rgb.put_pixel(1, 0, image::Rgb([255, 0, 0]));
        rgb.put_pixel(2, 0, image::Rgb([0, 0, 0]));
        let mut g = GrayImage::new(3, 1);
        rgb_to_gray_into(&rgb, &mut g);
        // BT.601: 0.299·255 = 76.245 → 76 (the old 77/256 approximation gave 77, one level off the twin).
        assert_eq!(g.as_raw(), &vec![255, 76, 0]);
    }
}
