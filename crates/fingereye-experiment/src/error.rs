//! Errors of the experiment tooling.

use std::path::PathBuf;

/// Anything that stops planning, running or reporting an experiment.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The spec (or an argument) is invalid.
    #[error("{0}")]
    Spec(String),
    /// A TOML document did not parse.
    #[error("parsing the {what}")]
    Toml {
        /// What was parsed.
        what: String,
        /// The parser's error.
        #[source]
        source: toml::de::Error,
    },
    /// A spec field names a task, modality or interface the policy crate does not know.
    #[error("{field}: {source}")]
    SpecField {
        /// The spec field (`tasks`, `modalities`, `interfaces`).
        field: &'static str,
        /// The policy crate's reason.
        #[source]
        source: fingereye_policy::PolicyError,
    },
    /// The spec could not be written as TOML.
    #[error("writing the spec as TOML")]
    TomlWrite(#[source] toml::ser::Error),
    /// A JSON document did not parse or encode.
    #[error("{path}: JSON")]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// A file operation failed.
    #[error("{path}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// An error in a named file.
    #[error("{path}")]
    InFile {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: Box<ExperimentError>,
    },
    /// A policy setting (modality, interface, task) is invalid.
    #[error(transparent)]
    Policy(#[from] fingereye_policy::PolicyError),
    /// The experiment folder is not what the command expects.
    #[error("{0}")]
    Folder(String),
}

/// Result with [`ExperimentError`].
pub type Result<T, E = ExperimentError> = std::result::Result<T, E>;

/// Wraps an I/O error with its path.
pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> ExperimentError {
    let path = path.into();
    move |source| ExperimentError::Io { path, source }
}
