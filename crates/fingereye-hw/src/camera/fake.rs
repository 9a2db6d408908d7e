//! A fake camera: replays JPEG frames (an `.mjpeg` file or byte buffers) at a set rate on the
//! monotonic clock, with injectable drops and unplugs, decoding through the same
//! [`MjpegDecoder`] as the real camera.
//!
//! Its timeline is that of a device: frame k is "captured" at `t0 + k·period`, where `t0` is the
//! first open, and carries that stamp. `next_frame` sleeps until the frame's time (deadline
//! pacing, so a late reader catches up rather than drifting). A dropped frame k is never
//! delivered and the next frame's `seq` jumps over it. An unplug from frame a for duration d
//! makes reads fail with [`CameraError::Disconnected`] at frame a's time, and opens fail until
//! `t_a + d`; a reopened fake resumes at the first frame due after the reopen, so the frames in
//! between are lost, as on a real device.

use super::{
    read_mjpeg_file, CameraConfig, CameraError, Frame, FrameSource, MjpegDecoder, SourceOpener,
};
use crate::clock::monotonic_ns;
use std::collections::BTreeSet;
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

/// An unplug, in ns relative to the fake's origin `t0`.
#[derive(Clone, Copy, Debug)]
struct Unplug {
    start_ns: u64,
    end_ns: u64,
}

#[derive(Debug, Default)]
struct Timeline {
    origin_ns: Option<u64>,
    unplugs: Vec<Unplug>,
    opens: u64,
    delivered: u64,
}

#[derive(Debug)]
struct Device {
    name: String,
    frames: Vec<Vec<u8>>,
    period_ns: u64,
    looping: bool,
    queue_depth: Option<u64>,
    drops: BTreeSet<u64>,
    decoder: MjpegDecoder,
    timeline: Mutex<Timeline>,
}

impl Device {
    fn timeline(&self) -> MutexGuard<'_, Timeline> {
        self.timeline
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// Builder and [`SourceOpener`] of a fake camera.
#[derive(Clone, Debug)]
pub struct FakeCamera {
    device: Arc<Device>,
}

/// Sleeps until `deadline_ns` on the monotonic clock.
fn sleep_until(deadline_ns: u64) {
    loop {
        let now = monotonic_ns();
        if now >= deadline_ns {
            return;
        }
        std::thread::sleep(Duration::from_nanos(deadline_ns - now));
    }
}

impl FakeCamera {
    /// A fake named `name` replaying `frames` (one JPEG each) at `fps`, looping.
    pub fn from_jpegs(name: &str, frames: Vec<Vec<u8>>, fps: f64) -> Result<Self, CameraError> {
        if !(fps > 0.0 && fps.is_finite() && fps <= 10_000.0) {
            return Err(CameraError::Config {
                camera: name.to_owned(),
                field: "fps",
                value: fps.to_string(),
                rule: "must be in (0, 10000]".to_owned(),
            });
        }
        if frames.is_empty() {
            return Err(CameraError::Config {
                camera: name.to_owned(),
                field: "frames",
                value: "[]".to_owned(),
                rule: "a fake camera needs at least one JPEG frame".to_owned(),
            });
        }
        Ok(FakeCamera {
            device: Arc::new(Device {
                name: name.to_owned(),
                frames,
                period_ns: (1e9 / fps).round() as u64,
                looping: true,
                queue_depth: None,
                drops: BTreeSet::new(),
                decoder: MjpegDecoder::default(),
                timeline: Mutex::new(Timeline::default()),
            }),
        })
    }

    /// A fake standing in for the configured camera `config`: its name and rate, and a decoder
    /// that accepts only its `width`×`height` (a validated config is expected).
    pub fn from_config(config: &CameraConfig, frames: Vec<Vec<u8>>) -> Result<Self, CameraError> {
        Ok(
            Self::from_jpegs(&config.name, frames, f64::from(config.fps))?
                .with_decoder(MjpegDecoder::expecting(config.width, config.height)),
        )
    }

    /// A fake replaying the JPEGs of an `.mjpeg` file at `fps`, looping.
    pub fn from_mjpeg_file(name: &str, path: &Path, fps: f64) -> Result<Self, CameraError> {
        Self::from_jpegs(name, read_mjpeg_file(path)?, fps)
    }

    fn edit(mut self, f: impl FnOnce(&mut Device)) -> Self {
        // Builder methods run before the fake is shared; clone the device if it already is.
        let device = match Arc::get_mut(&mut self.device) {
            Some(device) => device,
            None => {
                let d = &*self.device;
                self.device = Arc::new(Device {
                    name: d.name.clone(),
                    frames: d.frames.clone(),
                    period_ns: d.period_ns,
                    looping: d.looping,
                    queue_depth: d.queue_depth,
                    drops: d.drops.clone(),
                    decoder: d.decoder.clone(),
                    timeline: Mutex::new(Timeline::default()),
                });
                match Arc::get_mut(&mut self.device) {
                    Some(device) => device,
                    None => return self,
                }
            }
        };
        f(device);
        self
    }

    /// Whether the replay loops (default) or ends with [`CameraError::EndOfStream`].
    pub fn looping(self, looping: bool) -> Self {
        self.edit(|d| d.looping = looping)
    }

    /// Drops frame `k` (device frame number): it is never delivered.
    pub fn drop_frame(self, k: u64) -> Self {
        self.edit(|d| {
            d.drops.insert(k);
        })
    }

    /// Unplugs the fake at frame `from_frame`'s time for `duration`.
    pub fn unplug(self, from_frame: u64, duration: Duration) -> Self {
        self.edit(|d| {
            let start_ns = from_frame.saturating_mul(d.period_ns);
            let end_ns =
                start_ns.saturating_add(u64::try_from(duration.as_nanos()).unwrap_or(u64::MAX));
            d.timeline
                .get_mut()
                .unwrap_or_else(|p| p.into_inner())
                .unplugs
                .push(Unplug { start_ns, end_ns });
        })
    }

    /// Emulates a driver queue of `depth` buffers: a reader more than `depth` frames behind
    /// loses the oldest ones, as on a real device (default: no limit, so slow readers on a
    /// loaded machine lose nothing and tests stay deterministic).
    pub fn queue_depth(self, depth: u64) -> Self {
        self.edit(|d| d.queue_depth = Some(depth.max(1)))
    }

    /// Decodes with `decoder` (e.g. [`MjpegDecoder::expecting`] the configured size).
    pub fn with_decoder(self, decoder: MjpegDecoder) -> Self {
        self.edit(|d| d.decoder = decoder)
    }

    /// Unplugs the fake now, for `duration` (a handle kept after the opener is handed over).
    pub fn unplug_now(&self, duration: Duration) {
        let now = monotonic_ns();
        let mut timeline = self.device.timeline();
        let origin = *timeline.origin_ns.get_or_insert(now);
        let start_ns = now.saturating_sub(origin);
        let end_ns =
            start_ns.saturating_add(u64::try_from(duration.as_nanos()).unwrap_or(u64::MAX));
        timeline.unplugs.push(Unplug { start_ns, end_ns });
    }

    /// The frame period in ns.
    pub fn period_ns(&self) -> u64 {
        self.device.period_ns
    }

    /// Successful opens so far.
    pub fn opens(&self) -> u64 {
        self.device.timeline().opens
    }

    /// Frames delivered so far (across sessions).
    pub fn delivered(&self) -> u64 {
        self.device.timeline().delivered
    }

    /// The JPEG bytes of device frame `k`, as replayed (`None` past the end when not looping).
    pub fn jpeg_of(&self, k: u64) -> Option<&[u8]> {
        frame_bytes(&self.device, k)
    }
}

fn frame_bytes(device: &Device, k: u64) -> Option<&[u8]> {
    let n = device.frames.len() as u64;
    let index = if device.looping { k % n } else { k };
    device
        .frames
        .get(usize::try_from(index).ok()?)
        .map(Vec::as_slice)
}

impl SourceOpener for FakeCamera {
    fn open(&mut self) -> Result<Box<dyn FrameSource>, CameraError> {
        let device = &self.device;
        let now = monotonic_ns();
        let mut timeline = device.timeline();
        let first = timeline.origin_ns.is_none();
        let origin = *timeline.origin_ns.get_or_insert(now);
        let rel = now - origin.min(now);
        if let Some(unplug) = timeline
            .unplugs
            .iter()
            .find(|u| u.start_ns <= rel && rel < u.end_ns)
        {
            return Err(CameraError::Disconnected {
                camera: device.name.clone(),
                reason: format!(
                    "unplugged (the fake comes back in {:.3} s)",
                    (unplug.end_ns - rel) as f64 * 1e-9
                ),
            });
        }
        timeline.opens += 1;
        // Frames resume at the first one due at or after the open.
        let next_k = if first {
            0
        } else {
            rel.div_ceil(device.period_ns)
        };
        Ok(Box::new(FakeSource {
            device: Arc::clone(device),
            origin_ns: origin,
            opened_rel_ns: rel,
            next_k,
            dead: None,
        }))
    }
}

/// One open session of a [`FakeCamera`].
#[derive(Debug)]
pub struct FakeSource {
    device: Arc<Device>,
    origin_ns: u64,
    opened_rel_ns: u64,
    next_k: u64,
    dead: Option<String>,
}

impl FrameSource for FakeSource {
    fn next_frame(&mut self) -> Result<Frame, CameraError> {
        let mut frame = Frame::empty();
        self.next_frame_into(&mut frame)?;
        Ok(frame)
    }

    fn next_frame_into(&mut self, frame: &mut Frame) -> Result<(), CameraError> {
        let device = Arc::clone(&self.device);
        if let Some(reason) = &self.dead {
            return Err(CameraError::Disconnected {
                camera: device.name.clone(),
                reason: reason.clone(),
            });
        }
        let mut k = self.next_k;
        if let Some(depth) = device.queue_depth {
            let newest = monotonic_ns().saturating_sub(self.origin_ns) / device.period_ns;
            if newest >= k + depth {
                k = newest + 1 - depth;
            }
        }
        while device.drops.contains(&k) {
            k += 1;
        }
        let rel = k.saturating_mul(device.period_ns);
        let unplug = device
            .timeline()
            .unplugs
            .iter()
            .filter(|u| u.start_ns <= rel && u.end_ns > self.opened_rel_ns)
            .map(|u| u.start_ns)
            .min();
        if let Some(start_ns) = unplug {
            sleep_until(self.origin_ns.saturating_add(start_ns));
            let reason = "fake unplugged (No such device)".to_owned();
            self.dead = Some(reason.clone());
            return Err(CameraError::Disconnected {
                camera: device.name.clone(),
                reason,
            });
        }
        let Some(jpeg) = frame_bytes(&device, k) else {
            return Err(CameraError::EndOfStream {
                camera: device.name.clone(),
                frames: device.frames.len() as u64,
            });
        };
        let timestamp_ns = self.origin_ns.saturating_add(rel);
        sleep_until(timestamp_ns);
        self.next_k = k + 1;
        device
            .decoder
            .decode_into(jpeg, &mut frame.image)
            .map_err(|source| CameraError::Decode {
                camera: device.name.clone(),
                seq: k,
                source,
            })?;
        frame.jpeg.clear();
        frame.jpeg.extend_from_slice(jpeg);
        frame.seq = k;
        frame.timestamp_ns = timestamp_ns;
        frame.dropped_before = 0;
        device.timeline().delivered += 1;
        Ok(())
    }

    fn describe(&self) -> String {
        format!(
            "fake camera {:?}: {} JPEG frames at {:.2} fps{}",
            self.device.name,
            self.device.frames.len(),
            1e9 / self.device.period_ns as f64,
            if self.device.looping { ", looping" } else { "" }
        )
    }

    fn nominal_period_ns(&self) -> Option<u64> {
        Some(self.device.period_ns)
    }
}
