//! Real UVC capture through V4L2 (`v4l` crate): MJPEG over an mmap stream, the driver's
//! monotonic buffer stamps, and dropped frames from gaps in the buffer sequence numbers.
//!
//! Not exercised against hardware in this repository's tests (no camera is attached where they
//! run); the device lookup ([`super::sysfs`]), sequence and timestamp handling are unit-tested.

use super::sysfs::{list_video_nodes, select_nodes, VideoNode};
use super::{CameraConfig, CameraError, Frame, FrameSource, MjpegDecoder, SourceOpener};
use crate::clock::{monotonic_ns, timeval_ns};
use std::path::PathBuf;
use v4l::buffer::Flags as BufferFlags;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;

/// Opens a configured UVC camera, finding it anew each time (so a replug on another `/dev`
/// index is found again).
#[derive(Clone, Debug)]
pub struct UvcOpener {
    config: CameraConfig,
    /// Where sysfs is mounted (default: `/sys`).
    pub sysfs_root: PathBuf,
    /// Where device files live (default: `/dev`).
    pub dev_root: PathBuf,
}

impl UvcOpener {
    /// An opener for `config` (validated here).
    pub fn new(config: CameraConfig) -> Result<Self, CameraError> {
        config.validate()?;
        Ok(UvcOpener {
            config,
            sysfs_root: PathBuf::from("/sys"),
            dev_root: PathBuf::from("/dev"),
        })
    }

    fn open_node(&self, node: &VideoNode) -> Result<UvcSource, CameraError> {
        let cfg = &self.config;
        let dev_name = format!("{:?}", node.dev_path);
        let device = v4l::Device::with_path(&node.dev_path).map_err(|e| {
            CameraError::io(format!("camera {:?}: opening {dev_name}", cfg.name), e)
        })?;
        let caps = device.query_caps().map_err(|e| {
            CameraError::io(format!("camera {:?}: querying {dev_name}", cfg.name), e)
        })?;
        if !caps
            .capabilities
            .contains(v4l::capability::Flags::VIDEO_CAPTURE)
            || !caps
                .capabilities
                .contains(v4l::capability::Flags::STREAMING)
        {
            return Err(CameraError::FormatRejected {
                camera: cfg.name.clone(),
                device: dev_name,
                asked: "a streaming video capture node".to_owned(),
                got: format!("capabilities {}", caps.capabilities),
            });
        }
        let mjpg = v4l::FourCC::new(b"MJPG");
        let asked = v4l::Format::new(cfg.width, cfg.height, mjpg);
        let got = device.set_format(&asked).map_err(|e| {
            CameraError::io(
                format!("camera {:?}: setting the format of {dev_name}", cfg.name),
                e,
            )
        })?;
        if got.fourcc != mjpg || got.width != cfg.width || got.height != cfg.height {
            return Err(CameraError::FormatRejected {
                camera: cfg.name.clone(),
                device: dev_name,
                asked: format!("MJPG {}×{}", cfg.width, cfg.height),
                got: format!("{} {}×{}", got.fourcc, got.width, got.height),
            });
        }
        let params = device
            .set_params(&v4l::video::capture::Parameters::with_fps(cfg.fps))
            .map_err(|e| {
                CameraError::io(
                    format!(
                        "camera {:?}: setting the frame rate of {dev_name}",
                        cfg.name
                    ),
                    e,
                )
            })?;
        let period_ns = interval_ns(params.interval.numerator, params.interval.denominator);
        let got_fps = period_ns.map(|p| 1e9 / p as f64);
        if got_fps.is_some_and(|fps| (fps - f64::from(cfg.fps)).abs() > 0.5) {
            return Err(CameraError::FormatRejected {
                camera: cfg.name.clone(),
                device: dev_name,
                asked: format!("{} fps", cfg.fps),
                got: format!("{:.2} fps", got_fps.unwrap_or(0.0)),
            });
        }
        let mut stream = v4l::io::mmap::Stream::with_buffers(
            &device,
            v4l::buffer::Type::VideoCapture,
            cfg.buffers,
        )
        .map_err(|e| {
            CameraError::io(
                format!("camera {:?}: mapping buffers of {dev_name}", cfg.name),
                e,
            )
        })?;
        stream.set_timeout(cfg.read_timeout());
        Ok(UvcSource {
            name: cfg.name.clone(),
            describe: node.describe(),
            stream,
            _device: device,
            decoder: MjpegDecoder::expecting(cfg.width, cfg.height),
            sequence: SequenceTracker::default(),
            period_ns: period_ns.or(Some(1_000_000_000 / u64::from(cfg.fps))),
            read_timeout_s: cfg.read_timeout_s,
        })
    }
}

impl SourceOpener for UvcOpener {
    fn open(&mut self) -> Result<Box<dyn FrameSource>, CameraError> {
        let nodes = list_video_nodes(&self.sysfs_root, &self.dev_root)?;
        let candidates = select_nodes(&nodes, &self.config)?;
        let mut first_error = None;
        for node in &candidates {
            match self.open_node(node) {
                Ok(source) => return Ok(Box::new(source)),
                // Try the next node of the same device (e.g. the metadata node refuses capture).
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        Err(first_error.unwrap_or_else(|| CameraError::NotFound {
            camera: self.config.name.clone(),
            selector: self.config.selector(),
            found: "no candidates".to_owned(),
        }))
    }
}

/// A streaming UVC camera.
pub struct UvcSource {
    name: String,
    describe: String,
    // Implementation note: the mmap arena's buffers live until the stream is dropped; the
    // lifetime parameter is not tied to the device (which the stream holds by handle).
    stream: v4l::io::mmap::Stream<'static>,
    _device: v4l::Device,
    decoder: MjpegDecoder,
    sequence: SequenceTracker,
    period_ns: Option<u64>,
    read_timeout_s: f64,
}

impl FrameSource for UvcSource {
    fn next_frame(&mut self) -> Result<Frame, CameraError> {
        let mut frame = Frame::empty();
        self.next_frame_into(&mut frame)?;
        Ok(frame)
    }

    fn next_frame_into(&mut self, frame: &mut Frame) -> Result<(), CameraError> {
        let (buf, meta) = match self.stream.next() {
            Ok(next) => next,
            Err(e) => return Err(classify_read_error(&self.name, self.read_timeout_s, e)),
        };
        let now = monotonic_ns();
        let seq = self.sequence.observe(meta.sequence);
        let timestamp_ns =
            buffer_timestamp_ns(meta.flags, meta.timestamp.sec, meta.timestamp.usec, now);
        let used = (meta.bytesused as usize).min(buf.len());
        if meta.flags.contains(BufferFlags::ERROR) || used == 0 {
            return Err(CameraError::Decode {
                camera: self.name.clone(),
                seq,
                source: super::DecodeError::CorruptBuffer { bytes: used },
            });
        }
        self.decoder
            .decode_into(&buf[..used], &mut frame.image)
            .map_err(|source| CameraError::Decode {
                camera: self.name.clone(),
                seq,
                source,
            })?;
        frame.jpeg.clear();
        frame.jpeg.extend_from_slice(&buf[..used]);
        frame.seq = seq;
        frame.timestamp_ns = timestamp_ns;
        frame.dropped_before = 0;
        Ok(())
    }

    fn describe(&self) -> String {
        self.describe.clone()
    }

    fn nominal_period_ns(&self) -> Option<u64> {
        self.period_ns
    }
}

/// ENODEV/EIO (unplugged) and timeouts end the session; the supervisor reopens.
fn classify_read_error(camera: &str, timeout_s: f64, e: std::io::Error) -> CameraError {
    let reason = if e.kind() == std::io::ErrorKind::TimedOut {
        format!("no frame within the {timeout_s} s read timeout")
    } else {
        e.to_string()
    };
    CameraError::Disconnected {
        camera: camera.to_owned(),
        reason,
    }
}

/// A V4L2 frame interval (numerator/denominator seconds) in ns, `None` when unset.
pub fn interval_ns(numerator: u32, denominator: u32) -> Option<u64> {
    if numerator == 0 || denominator == 0 {
        return None;
    }
    Some(u64::from(numerator) * 1_000_000_000 / u64::from(denominator))
}

/// The capture time of a dequeued buffer on `CLOCK_MONOTONIC`: the driver's stamp when the
/// buffer says it is monotonic (UVC stamps the start of exposure or end of frame), else `now_ns`.
pub fn buffer_timestamp_ns(flags: BufferFlags, secs: i64, micros: i64, now_ns: u64) -> u64 {
    let monotonic = (flags & BufferFlags::TIMESTAMP_MASK) == BufferFlags::TIMESTAMP_MONOTONIC;
    if monotonic && (secs > 0 || micros > 0) {
        timeval_ns(secs, micros)
    } else {
        now_ns
    }
}

/// Turns the driver's 32-bit buffer sequence numbers into a 64-bit count that also counts the
/// frames the driver dropped (the sequence jumps over them).
#[derive(Clone, Debug, Default)]
pub struct SequenceTracker {
    last_raw: Option<u32>,
    count: u64,
}

impl SequenceTracker {
    /// The 64-bit sequence number of a buffer whose driver sequence is `raw`.
    ///
    /// Wraparound is handled; a sequence that goes backwards (a driver restart) counts as the
    /// next frame, with nothing dropped.
    pub fn observe(&mut self, raw: u32) -> u64 {
        match self.last_raw {
            None => self.count = u64::from(raw),
            Some(last) => {
                let delta = raw.wrapping_sub(last);
                let step = if delta == 0 || delta > u32::MAX / 2 {
                    1
                } else {
                    u64::from(delta)
                };
                self.count += step;
            }
        }
        self.last_raw = Some(raw);
        self.count
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_gaps_and_wraparound() {
        let mut t = SequenceTracker::default();
        assert_eq!(t.observe(0), 0);
        assert_eq!(t.observe(1), 1);
        assert_eq!(t.observe(4), 4, "two dropped buffers");
        let mut w = SequenceTracker::default();
        assert_eq!(w.observe(u32::MAX - 1), u64::from(u32::MAX - 1));
        assert_eq!(w.observe(1), u64::from(u32::MAX) + 2, "wraps past 2^32");
        assert_eq!(
            w.observe(0),
            u64::from(u32::MAX) + 3,
            "backwards counts as the next frame"
        );
    }

    #[test]
    fn timestamps_come_from_the_driver_when_monotonic() {
        let mono = BufferFlags::TIMESTAMP_MONOTONIC;
        assert_eq!(buffer_timestamp_ns(mono, 12, 345, 7), 12_000_345_000);
        assert_eq!(
            buffer_timestamp_ns(BufferFlags::TIMESTAMP_COPY, 12, 345, 7),
            7
        );
        assert_eq!(
            buffer_timestamp_ns(mono, 0, 0, 7),
            7,
            "an unset stamp falls back to now"
        );
        assert_eq!(
            buffer_timestamp_ns(mono | BufferFlags::ERROR, 1, 0, 7),
            1_000_000_000
        );
    }

    #[test]
    fn frame_interval() {
        assert_eq!(interval_ns(1, 25), Some(40_000_000));
        assert_eq!(interval_ns(1001, 30000), Some(33_366_666));
        assert_eq!(interval_ns(0, 25), None);
    }
}
