//! FingerEye episode datasets: a zarr v3 store in the Diffusion-Policy layout (`data/<key>` arrays
//! concatenated over episodes, `meta/episode_ends`), zstd-compressed chunks along the frame axis, a
//! crash-safe recorder (append → commit / discard), typed reads, and a read-only validator.
//!
//! Crash safety: every zarr value is written atomically (temp + fsync + rename); frames of an open episode
//! go into chunks beyond the committed end while the stored array shapes stay at the committed end; commit
//! stores the new shapes and then atomically replaces `meta/commit.json` (the commit point); open drops
//! anything beyond it.

pub mod dataset;
pub mod spec;
mod store;
pub mod validate;
pub mod values;

pub use dataset::{
    describe_recovery, timestamp_spec, DataError, Dataset, DroppedEpisode, EpisodeMeta,
    EpisodeWriter, FrameTiming, Recovery,
};
pub use spec::{
    ArraySpec, CameraRole, CameraSpec, DatasetSpec, Dtype, Intrinsics, SpecError, FORMAT_VERSION,
    TIMESTAMP_KEY,
};
pub use validate::{validate, Problem, ValidationReport};
pub use values::{ArrayData, Frame, Values};
