//! Dataset interop for FingerEye: export to LeRobot v3.0 ([`lerobot`]), import from it ([`lerobot_import`]), and import of the reference
//! implementation's zarr layout ([`reference`](mod@reference)). In a crate of its own so that the parquet build only
//! lands where it is used.

pub mod lerobot;
pub mod lerobot_import;
mod lerobot_stats;
pub mod reference;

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
    /// Writing parquet failed.
    #[error("writing {path}: {message}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The error.
        message: String,
    },
    /// ffmpeg failed to encode a camera stream.
    #[error("ffmpeg encoding {path}: {message}")]
    Ffmpeg {
        /// The output file.
        path: PathBuf,
        /// What happened (its last stderr line).
        message: String,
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
