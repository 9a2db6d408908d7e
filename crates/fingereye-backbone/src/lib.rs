//! Frozen image backbones for FingerEye: a batch of RGB images in, one summary vector per image out.
//!
//! [`Backbone`] is the small trait the summary cache and the policy use; [`OnnxBackbone`] runs any ONNX
//! image model by path through `tract-onnx` (pure Rust, CPU) or ONNX Runtime (its C library, loaded at run
//! time; see [`onnxruntime`]), fed as its [`BackboneConfig`] says (input size, layout, channel order,
//! normalisation, which tensor is the summary, which [`Runtime`]). The default model is the
//! ImageNet EfficientNet-Lite0 under `assets/backbone/` (provenance and license there), whose `summary`
//! output is the 1280-d pooled vector before the classifier and whose `logits` output is the 1000-class
//! ImageNet head (so the real network can be checked). [`cache`] runs a backbone over a dataset's camera
//! images and stores the summaries beside them (`obs/<camera>/summary`).
//!
//! # Quick start
//!
//! Load the default model with its ImageNet head as the output and classify a CC0 photograph:
//!
//! ```rust
//! use fingereye_backbone::{Backbone, BackboneConfig, OnnxBackbone, RgbImage};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let config = BackboneConfig { summary_output: Some("logits".into()), ..BackboneConfig::lite0() };
//! let backbone = OnnxBackbone::load(config)?;
//! assert_eq!(backbone.summary_dim(), 1000); // the default `summary` output has 1280
//! let photo = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/backbone/test/coffee_256x192.png");
//! let photo = image::open(photo)?.to_rgb8();
//! let logits = backbone.summarize(&[RgbImage::new(photo.width(), photo.height(), photo.as_raw())])?;
//! let top = (0..1000).max_by(|&a, &b| logits[a].total_cmp(&logits[b])).ok_or("no logits")?;
//! assert_eq!(top, 967); // ImageNet-1k class 967, "espresso"
//! // Summaries are keyed by the model file's sha256, so those of other weights never mix.
//! assert_eq!(backbone.id(), fingereye_backbone::file_sha256(fingereye_backbone::default_model_path())?);
//! # Ok(())
//! # }
//! ```

pub mod cache;
mod config;
mod onnx;
pub mod onnxruntime;
pub mod tactile;

pub use config::{BackboneConfig, ChannelOrder, Layout, Runtime};
pub use onnx::OnnxBackbone;

use std::path::{Path, PathBuf};

/// Anything that can go wrong loading or running a backbone.
#[derive(Debug, thiserror::Error)]
pub enum BackboneError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The default backbone's files were not found (a binary run from outside the source tree).
    #[error(
        "the default backbone {path} is not there: set FINGEREYE_SOURCE to the fingereye source tree \
         (the folder holding assets/) or run from inside it, or give a backbone with --backbone"
    )]
    DefaultMissing {
        /// Where it was looked for last.
        path: PathBuf,
    },
    /// A config file is malformed or has invalid values.
    #[error("backbone config {path}: {reason}")]
    Config {
        /// The config file (or the model, for a config built from a model path).
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// tract could not load, type or optimise the model.
    #[error("model {path}: {message}")]
    Model {
        /// The model file.
        path: PathBuf,
        /// tract's error chain.
        message: String,
    },
    /// The configured summary tensor does not exist in the model.
    #[error("model {path} has no output, tensor or node named {name:?} (outputs: {outputs:?})")]
    NoSuchOutput {
        /// The model file.
        path: PathBuf,
        /// The requested name.
        name: String,
        /// The model's output names.
        outputs: Vec<String>,
    },
    /// An input image whose buffer does not match its size.
    #[error("image {index}: {len} bytes for {width}x{height} RGB (expected {expected})")]
    BadImage {
        /// Position in the batch.
        index: usize,
        /// Claimed width.
        width: u32,
        /// Claimed height.
        height: u32,
        /// Buffer length.
        len: usize,
        /// `width * height * 3`.
        expected: usize,
    },
    /// Running the model failed.
    #[error("running the model: {0}")]
    Run(String),
    /// The ONNX Runtime library is not where it is looked for.
    #[error(
        "ONNX Runtime's library {path} is not there: run scripts/setup.sh (it takes it from the onnxruntime \
         PyPI wheel), set ORT_DYLIB_PATH to a libonnxruntime.so (1.31 or newer), or use runtime = \"tract\""
    )]
    OnnxruntimeMissing {
        /// Where it was looked for.
        path: PathBuf,
    },
    /// The ONNX Runtime library could not be loaded (not a library, or too old for the ort crate).
    #[error("loading ONNX Runtime from {path}: {source}")]
    OnnxruntimeLoad {
        /// The library file.
        path: PathBuf,
        /// The loader's error.
        #[source]
        source: ort::LoadDynamicError,
    },
    /// ONNX Runtime refused a step (its error is kept).
    #[error("ONNX Runtime: {what}: {source}")]
    Onnxruntime {
        /// Which step (`loading the model`, `run`, ...).
        what: &'static str,
        /// ONNX Runtime's error.
        #[source]
        source: ort::Error,
    },
    /// tract refused the input, the run or the output (its error chain is kept).
    #[error("running the model: {what}: {source}")]
    Tract {
        /// Which step (`input`, `run`, `output is not f32`).
        what: &'static str,
        /// tract's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// One RGB image, 8 bits per channel, rows top to bottom, interleaved (`[h][w][3]`).
#[derive(Debug, Clone, Copy)]
pub struct RgbImage<'a> {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// `width * height * 3` bytes.
    pub data: &'a [u8],
}

impl<'a> RgbImage<'a> {
    /// An image view over `data` (checked when used).
    pub fn new(width: u32, height: u32, data: &'a [u8]) -> Self {
        Self {
            width,
            height,
            data,
        }
    }
}

/// A frozen image encoder: images in, one fixed-length summary vector per image out.
pub trait Backbone: Send + Sync {
    /// Length of one summary vector.
    fn summary_dim(&self) -> usize;

    /// Identifies the weights (for a model file: its sha256, lowercase hex); summaries made by
    /// backbones with different ids must not be mixed.
    fn id(&self) -> &str;

    /// Summaries of `images`, `images.len() × summary_dim()` values, image after image. Images of any
    /// size are accepted (resized to the model input); the work is spread over the rayon pool.
    fn summarize(&self, images: &[RgbImage<'_>]) -> Result<Vec<f32>, BackboneError>;
}

/// `assets/backbone/efficientnet_lite0_256x192.toml` of the source tree (the default backbone's
/// config; the model sits beside it), found at run time (see [`fingereye_data::source_tree`]).
pub fn default_config_path() -> PathBuf {
    source_file("assets/backbone/efficientnet_lite0_256x192.toml")
}

/// `assets/backbone/efficientnet_lite0_256x192.onnx` of the source tree (the default model).
pub fn default_model_path() -> PathBuf {
    source_file("assets/backbone/efficientnet_lite0_256x192.onnx")
}

fn source_file(relative: &str) -> PathBuf {
    fingereye_data::source_tree::locate(
        relative,
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."),
    )
}

/// Lowercase hex sha256 of a file.
pub fn file_sha256(path: impl AsRef<Path>) -> Result<String, BackboneError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| BackboneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(sha256_hex(&bytes))
}

pub(crate) fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    let d = sha2::Sha256::digest(bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}
