//! The crate's error type.

use std::path::PathBuf;

/// Errors of the policy library; each names what it was doing.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The configuration is invalid (the message names the field, group or member).
    #[error("policy config: {0}")]
    Config(String),
    /// A configuration's TOML did not parse (the parser's error names the field and line).
    #[error("policy config: {0}")]
    ConfigToml(#[source] toml::de::Error),
    /// A configuration could not be written as TOML.
    #[error("policy config: writing TOML: {0}")]
    ConfigTomlWrite(#[source] toml::ser::Error),
    /// An input does not match the configuration (wrong width, missing key, ...).
    #[error("policy input: {0}")]
    Input(String),
    /// A tensor's values could not be read back from the backend.
    #[error("policy: {what}: {source}")]
    TensorRead {
        /// What was being read.
        what: &'static str,
        /// burn's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A checkpoint is missing, corrupt or incompatible.
    #[error("checkpoint {}: {message}", path.display())]
    Checkpoint {
        /// The checkpoint folder or file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A checkpoint's `meta.json` could not be written, or is not the metadata this version writes.
    #[error("checkpoint {}: {source}", path.display())]
    CheckpointMeta {
        /// The `meta.json` file.
        path: PathBuf,
        /// The JSON error.
        #[source]
        source: serde_json::Error,
    },
    /// The summaries were made by a different backbone than the checkpoint's.
    #[error("backbone mismatch for {key:?}: the dataset's summaries come from sha256 {dataset}, the checkpoint was trained on {checkpoint}")]
    BackboneMismatch {
        /// The summary array key.
        key: String,
        /// The dataset array's `backbone_sha256`.
        dataset: String,
        /// The checkpoint's backbone hash.
        checkpoint: String,
    },
    /// The dataset layer failed.
    #[error(transparent)]
    Data(#[from] fingereye_data::DataError),
    /// Another error, with what was being done when it happened.
    #[error("{what}")]
    Context {
        /// What was being done.
        what: String,
        /// The error.
        #[source]
        source: Box<PolicyError>,
    },
}

/// Result with [`PolicyError`].
pub type Result<T, E = PolicyError> = std::result::Result<T, E>;
