//! FingerEye episode datasets: a zarr v3 store in the Diffusion-Policy layout (`data/<key>` arrays
//! concatenated over episodes, `meta/episode_ends`), zstd-compressed chunks along the frame axis, a
//! crash-safe recorder (append → commit / discard), typed reads, and a read-only validator.
//!
//! Crash safety: every zarr value is written atomically (temp + fsync + rename); frames of an open episode
//! go into chunks beyond the committed end while the stored array shapes stay at the committed end; commit
//! stores the new shapes and then atomically replaces `meta/fingereye/commit.json` (the commit point); open drops
//! anything beyond it.
//!
//! Training data access ([`sampler`]): episode train/validation split, normalisers fitted on the training
//! split, and (observation at t, action chunk t..t+T_p−1) windows padded by repeating the last action.

pub mod crash_points;
pub mod dataset;
pub mod derived;
pub mod keys;
pub mod sampler;
pub mod source_tree;
pub mod spec;
mod store;
pub mod validate;
pub mod values;
pub mod wal;

pub use dataset::{
    describe_recovery, timestamp_spec, DataError, Dataset, DroppedEpisode, EpisodeMeta,
    EpisodeWriter, FrameTiming, OpenEpisode, RecoveredEpisode, Recovery,
};
pub use derived::{DerivedSpec, DerivedWriter, DERIVED_FROM_ATTR};
pub use keys::Key;
pub use sampler::{
    EpisodeSplit, Normalizer, Normalizers, SplitConfig, Window, WindowSampler, MIN_STD,
    NORMALIZERS_FILE,
};
pub use spec::{
    ArraySpec, CameraRole, CameraSpec, DatasetSpec, Dtype, Intrinsics, SpecError, FORMAT_VERSION,
    TIMESTAMP_KEY,
};
pub use validate::{validate, Problem, ValidationReport};
pub use values::{ArrayData, Frame, Values};
