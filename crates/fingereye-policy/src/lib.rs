//! The FingerEye policy: a group-structured modality-fusion transformer over cached camera summaries and
//! vector observations (proprioception, plate deformation), with NoEnc / FlatEnc / GroupEnc encoders and
//! FlatDec / GroupDec decoders, its training loop (L1 on normalised action chunks, AdamW, warm-up + cosine,
//! EMA, resumable checkpoints), an inference runtime for control and the decoder attention diagnostics.
//!
//! Built on burn 0.22.1 (its `flex` CPU backend by default; `cuda`, `wgpu` and `tch` behind features).
//!
//! # Quick start
//!
//! Count the paper-size model's parameters without building it, then build the small `quick` preset on
//! the CPU and run one batch through it:
//!
//! ```rust
//! use fingereye_policy::burn::{module::Module, tensor::Device};
//! use fingereye_policy::data::{make_batch, synthetic_samples};
//! use fingereye_policy::{Policy, PolicyConfig};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! // GEnc+GDec over 4 fingertip cameras, the wrist camera and 8-D proprioception, D = 1280 (README table).
//! let paper = PolicyConfig::paper();
//! assert_eq!((paper.model.variant_name(), paper.param_count()), ("GEnc+GDec".to_string(), 47_437_064));
//!
//! let config = PolicyConfig::quick();
//! let device = Device::flex();
//! let policy = Policy::new(&config, 0, &device)?;
//! assert_eq!(policy.num_params(), config.param_count());
//! // One input vector per token (5 camera summaries, 1 proprioception vector) for a batch of 2.
//! let batch = make_batch(&config, &synthetic_samples(&config, 0, 2, 1), &device)?;
//! assert_eq!(batch.tokens.len(), 6);
//! let actions = policy.forward(batch.tokens)?;
//! assert_eq!(actions.dims(), [2, 16, 8]); // [batch, T_p, d_a], normalised
//! # Ok(())
//! # }
//! ```

pub mod bench;
pub mod config;
pub mod data;
pub mod device;
pub mod diagnostics;
pub mod error;
pub mod model;
pub mod presets;
pub mod run;
pub mod runtime;
pub mod summary;
pub mod train;

pub use config::{
    DecoderKind, EncoderKind, GroupConfig, GroupKind, ModelConfig, NormPlacement, PolicyConfig,
    TrainConfig,
};
pub use error::{PolicyError, Result};
pub use model::Policy;
pub use presets::{modality_groups, task_preset, task_settings, Modality, TaskSettings};

/// The burn version this crate is built on, re-exported so that users need not pin it themselves.
pub use burn;
