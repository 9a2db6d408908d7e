//! UVC cameras: FingerEye stereo modules and any other MJPEG camera, with a supervised capture
//! thread per device and a faithful fake.
//!
//! Data flow: a [`SourceOpener`] finds and opens a device (the real one through V4L2 in [`uvc`],
//! found by USB port path or serial in [`sysfs`], never by `/dev` index; or the MJPEG replay in
//! [`fake`]) and returns a [`FrameSource`]. [`CameraStream`] runs it on its own thread: it reads
//! decoded [`Frame`]s, publishes the newest one, and on any error reports it, retries every
//! `retry_interval` and rejoins. Frames carry the driver's `CLOCK_MONOTONIC` capture stamp (the
//! clock of [`crate::clock::monotonic_ns`]) and a per-stream sequence number that also counts the
//! frames that never arrived; those are listed in [`CameraStatus::gaps`] and never filled in.
//! [`StereoSplit`] cuts a module's 1280×480 side-by-side frame into its tip and root eyes.
//!
//! Implementation note: JPEG decoding is `zune-jpeg` ([`MjpegDecoder`]) for both the real and the
//! fake camera, into recycled frame buffers, so the hot path allocates only what the decoder
//! itself needs.

mod config;
mod decode;
pub mod fake;
mod stereo;
mod stream;
pub mod sysfs;
pub mod uvc;

pub use config::{CameraConfig, CaptureFormat, Eye, StereoConfig};
pub use decode::{
    encode_jpeg, read_mjpeg_file, split_mjpeg, write_mjpeg_file, DecodeError, MjpegDecoder,
    MjpegFrames,
};
pub use stereo::StereoSplit;
pub use stream::{CameraStatus, CameraStream, StreamConfig};

/// One decoded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Per-stream frame number; counts every frame the device produced, including dropped ones,
    /// so a jump of more than one means frames were lost (see `dropped_before`).
    pub seq: u64,
    /// Capture time on `CLOCK_MONOTONIC` in ns: the driver's buffer stamp (the fake's nominal
    /// capture time).
    pub timestamp_ns: u64,
    /// Frames lost between the previous delivered frame and this one (0 when none).
    pub dropped_before: u64,
    /// The decoded image, 8-bit RGB.
    pub image: image::RgbImage,
    /// The frame as the device sent it (MJPEG), so that a recording can keep it without re-encoding;
    /// refilled in place, so its buffer is reused from frame to frame.
    pub jpeg: Vec<u8>,
}

impl Frame {
    /// An empty frame (0×0 image) whose buffers a source fills in.
    pub fn empty() -> Self {
        Frame {
            seq: 0,
            timestamp_ns: 0,
            dropped_before: 0,
            image: image::RgbImage::new(0, 0),
            jpeg: Vec::new(),
        }
    }
}

/// A camera that delivers decoded frames, one blocking read at a time.
pub trait FrameSource: Send {
    /// Blocks until the next frame arrives and returns it decoded. `seq` may restart with each
    /// source: [`CameraStream`] maps it onto the stream's own numbering.
    fn next_frame(&mut self) -> Result<Frame, CameraError>;

    /// Like [`FrameSource::next_frame`], but decodes into `frame`'s existing buffers (no new
    /// image allocation when the size is unchanged). The default calls `next_frame`.
    fn next_frame_into(&mut self, frame: &mut Frame) -> Result<(), CameraError> {
        *frame = self.next_frame()?;
        Ok(())
    }

    /// A one-line description for logs and status ("/dev/video2 (usb 3-8, serial ...)").
    fn describe(&self) -> String;

    /// The nominal frame period in ns, when known (used to count the frames missed while
    /// disconnected). The default is `None`.
    fn nominal_period_ns(&self) -> Option<u64> {
        None
    }
}

/// Opens (and after an error, re-opens) a camera.
pub trait SourceOpener: Send {
    /// Finds the device and starts streaming; fails while it is absent.
    fn open(&mut self) -> Result<Box<dyn FrameSource>, CameraError>;
}

/// Everything that can go wrong with a camera.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// A configuration field breaks a rule.
    #[error("camera {camera:?}: {field} = {value}: {rule}")]
    Config {
        /// The camera's configured name.
        camera: String,
        /// The offending field, e.g. `stereo.rotate_180`.
        field: &'static str,
        /// The offending value as written.
        value: String,
        /// What the value must satisfy.
        rule: String,
    },
    /// The TOML text did not parse into a camera configuration (the message is TOML's, which
    /// quotes the line; not also given as the source, so it is not printed twice).
    #[error("parsing camera config: {0}")]
    ConfigParse(toml::de::Error),
    /// No video device matched the configured USB port / serial.
    #[error("camera {camera:?}: no V4L2 capture device matches {selector}; found: {found}")]
    NotFound {
        /// The camera's configured name.
        camera: String,
        /// The selector, e.g. `usb_port "3-8"`.
        selector: String,
        /// The devices that were seen, for the message.
        found: String,
    },
    /// The device vanished (unplugged, ENODEV) or stopped answering.
    #[error("camera {camera:?} disconnected: {reason}")]
    Disconnected {
        /// The camera's configured name.
        camera: String,
        /// Why, e.g. "read timed out after 1 s" or "No such device (os error 19)".
        reason: String,
    },
    /// One frame could not be decoded; the stream goes on with the next one.
    #[error("camera {camera:?}: frame {seq} not decoded: {source}")]
    Decode {
        /// The camera's configured name.
        camera: String,
        /// The source's sequence number of the bad frame.
        seq: u64,
        /// The decoder's complaint.
        #[source]
        source: DecodeError,
    },
    /// The device refused the configured format, size or rate.
    #[error("camera {camera:?} ({device}): asked for {asked}, the driver gave {got}")]
    FormatRejected {
        /// The camera's configured name.
        camera: String,
        /// The device node.
        device: String,
        /// What was asked for.
        asked: String,
        /// What the driver set instead.
        got: String,
    },
    /// A non-looping replay has no more frames.
    #[error("camera {camera:?}: end of stream after {frames} frames")]
    EndOfStream {
        /// The camera's configured name.
        camera: String,
        /// Frames the source held.
        frames: u64,
    },
    /// A stereo split was asked of a frame it cannot split.
    #[error("stereo split: {0}")]
    Stereo(String),
    /// An I/O call failed.
    #[error("{context}")]
    Io {
        /// What was being done, e.g. `opening "/dev/video2"`.
        context: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

impl From<toml::de::Error> for CameraError {
    fn from(error: toml::de::Error) -> Self {
        CameraError::ConfigParse(error)
    }
}

impl CameraError {
    /// Whether the error concerns one frame only, so the source can go on reading.
    pub fn is_frame_error(&self) -> bool {
        matches!(self, CameraError::Decode { .. })
    }

    /// Wraps an I/O error with what was being done.
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        CameraError::Io {
            context: context.into(),
            source,
        }
    }
}
