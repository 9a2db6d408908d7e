//! Dataset interop for FingerEye: export to LeRobot v3.0 ([`lerobot`]), import from it ([`lerobot_import`]), and import of the reference
//! implementation's zarr layout ([`reference`](mod@reference)). In a crate of its own so that the parquet build only
//! lands where it is used.
//!
//! # Quick start
//!
//! Export a two-episode dataset to LeRobot v3.0 and import it back, bit for bit:
//!
//! ```rust
//! use fingereye_data::{ArraySpec, Dataset, DatasetSpec, Dtype, Frame, FORMAT_VERSION};
//! use fingereye_interop::lerobot::{export_lerobot, ExportOptions};
//! use fingereye_interop::lerobot_import::{import_lerobot, LeRobotImportOptions};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = std::env::temp_dir().join(format!("fingereye-interop-doc-{}", std::process::id()));
//! # let _ = std::fs::remove_dir_all(&dir);
//! let spec = DatasetSpec {
//!     format_version: FORMAT_VERSION, task: "coin_standing".into(), robot: "xarm7+leap_hand".into(),
//!     record_rate_hz: 10.0, control_rate_hz: 10.0, software_version: "quick start".into(),
//!     cameras: vec![], arrays: vec![ArraySpec::vector("action", Dtype::F32, &["x", "y"], "m")],
//! };
//! let mut ours = Dataset::create(dir.join("ours"), &spec)?;
//! for episode in 0..2 {
//!     let mut writer = ours.begin_episode()?;
//!     for t in 0..3 {
//!         writer.append(&Frame::new(t * 100_000_000).with("action", vec![episode as f32, t as f32]))?;
//!     }
//!     writer.commit()?;
//! }
//! let export = export_lerobot(&ours, &dir.join("lerobot"), &ExportOptions::default())?;
//! assert_eq!((export.episodes, export.frames, export.fps), (2, 6, 10));
//! import_lerobot(&dir.join("lerobot"), &dir.join("back"), &LeRobotImportOptions::default())?;
//! let back = Dataset::open(dir.join("back"))?;
//! assert_eq!(back.episodes(), ours.episodes());
//! for key in ["action", "timestamp_ns"] {
//!     assert_eq!(back.read_array(key, 0..6)?, ours.read_array(key, 0..6)?);
//! }
//! # drop((ours, back));
//! std::fs::remove_dir_all(&dir)?;
//! # Ok(())
//! # }
//! ```

pub mod lerobot;
pub mod lerobot_import;
mod lerobot_stats;
pub mod reference;

// The three conversions and their options, at the crate root.
pub use lerobot::{export_lerobot, ExportOptions, ExportReport, VideoMode};
pub use lerobot_import::{import_lerobot, LeRobotImportOptions};
pub use reference::{import_reference_zarr, ImportOptions, ImportReport};

use std::path::PathBuf;

/// Anything that can go wrong exporting or importing.
#[derive(Debug, thiserror::Error)]
pub enum InteropError {
    /// Reading or writing our dataset failed.
    #[error(transparent)]
    Data(#[from] fingereye_data::DataError),
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The output folder exists and is not empty.
    #[error("{0} already exists and is not an empty directory")]
    OutputExists(PathBuf),
    /// Writing or reading a parquet file failed (in the parquet writer or in building its Arrow columns).
    #[error("parquet file {path}: {source}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The parquet or Arrow error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A JSON metadata file could not be written.
    #[error("JSON file {path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The serde_json error.
        #[source]
        source: serde_json::Error,
    },
    /// A camera frame could not be PNG-encoded for an image column.
    #[error("PNG-encoding {key} for {path}: {source}")]
    Png {
        /// The parquet file the column goes to.
        path: PathBuf,
        /// The camera array.
        key: String,
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
    /// ffmpeg failed to encode or decode a camera stream.
    #[error("ffmpeg on {path}: {message}")]
    Ffmpeg {
        /// The video file.
        path: PathBuf,
        /// What ffmpeg said (its last stderr line).
        message: String,
    },
    /// A video held fewer frames than its episode's metadata says.
    #[error("{path}: decoding frame {frame}: {source} (the file has fewer frames)")]
    VideoTooShort {
        /// The video file.
        path: PathBuf,
        /// The frame that could not be read.
        frame: u64,
        /// The read error on ffmpeg's output pipe.
        #[source]
        source: std::io::Error,
    },
    /// A part of the source (an array, a metadata file, the spec it carries) could not be opened, read or
    /// parsed.
    #[error("source {path}: {part}: {source}")]
    SourcePart {
        /// The source dataset or store.
        path: PathBuf,
        /// The part (`meta/episode_ends`, `meta/info.json`, `the store`, ...).
        part: String,
        /// The zarr, JSON or spec error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The source store is not in the expected layout (names the array and the problem).
    #[error("source {path}: {reason}")]
    Source {
        /// The source store.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// A layout problem of the source at `src` (names the array or file and what is wrong).
pub(crate) fn source_err(src: &std::path::Path, reason: impl Into<String>) -> InteropError {
    InteropError::Source {
        path: src.to_path_buf(),
        reason: reason.into(),
    }
}

/// A part of the source at `src` (an array, a metadata file) that could not be read or parsed, with its
/// error.
pub(crate) fn source_part(
    src: &std::path::Path,
    part: &str,
    source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
) -> InteropError {
    InteropError::SourcePart {
        path: src.to_path_buf(),
        part: part.to_owned(),
        source: source.into(),
    }
}

pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> InteropError {
    let path = path.into();
    move |source| InteropError::Io { path, source }
}

/// Creates `dir` (and parents), which must not exist or be an empty directory.
pub(crate) fn fresh_dir(dir: &std::path::Path) -> Result<(), InteropError> {
    if dir.exists() {
        let empty = std::fs::read_dir(dir)
            .map_err(io_err(dir))?
            .next()
            .is_none();
        if !empty {
            return Err(InteropError::OutputExists(dir.to_path_buf()));
        }
    }
    std::fs::create_dir_all(dir).map_err(io_err(dir))
}
