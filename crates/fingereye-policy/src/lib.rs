//! The FingerEye policy: a group-structured modality-fusion transformer over cached camera summaries and
//! vector observations (proprioception, plate deformation), with NoEnc / FlatEnc / GroupEnc encoders and
//! FlatDec / GroupDec decoders, its training loop (L1 on normalised action chunks, AdamW, warm-up + cosine,
//! EMA, resumable checkpoints), an inference runtime for control and the decoder attention diagnostics.
//!
//! Built on burn 0.22.1 (its `flex` CPU backend by default; `cuda`, `wgpu` and `tch` behind features).

pub mod bench;
pub mod config;
pub mod data;
pub mod device;
pub mod diagnostics;
pub mod error;
pub mod model;
pub mod presets;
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
