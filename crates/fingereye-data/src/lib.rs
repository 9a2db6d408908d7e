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
//!
//! # Quick start
//!
//! Record one episode, read it back through a fresh open, and validate the store:
//!
//! ```rust
//! use fingereye_data::{validate, ArraySpec, Dataset, DatasetSpec, Dtype, Frame, Values, FORMAT_VERSION};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let spec = DatasetSpec {
//!     format_version: FORMAT_VERSION,
//!     task: "coin_standing".into(),
//!     robot: "xarm7+leap_hand".into(),
//!     record_rate_hz: 10.0,
//!     control_rate_hz: 10.0,
//!     software_version: "quick start".into(),
//!     cameras: vec![],
//!     arrays: vec![ArraySpec::vector("action", Dtype::F32, &["x", "y"], "m")],
//! };
//! let path = std::env::temp_dir().join(format!("fingereye-data-doc-{}", std::process::id()));
//! # let _ = std::fs::remove_dir_all(&path);
//! let mut ds = Dataset::create(&path, &spec)?;
//! let mut episode = ds.begin_episode()?;
//! for (i, action) in [[0.1f32, 0.2], [0.3, 0.4]].into_iter().enumerate() {
//!     episode.append(&Frame::new(i as i64 * 100_000_000).with("action", action.to_vec()))?;
//! }
//! episode.commit()?;
//! drop(ds); // releases the writer lock
//!
//! let ds = Dataset::open(&path)?;
//! assert_eq!((ds.num_episodes(), ds.num_frames()), (1, 2));
//! let action = ds.read_episode("action", 0)?;
//! assert_eq!((action.shape, action.values), (vec![2, 2], Values::F32(vec![0.1, 0.2, 0.3, 0.4])));
//! assert!(validate(&path).is_ok());
//! # drop(ds);
//! std::fs::remove_dir_all(&path)?;
//! # Ok(())
//! # }
//! ```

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
/// The camera model a [`CameraSpec`] carries (one type for the whole stack).
pub use fingereye_camera::CameraModel;
pub use keys::Key;
pub use sampler::{
    EpisodeSplit, Normalizer, Normalizers, SplitConfig, Window, WindowSampler, MIN_STD,
    NORMALIZERS_FILE,
};
pub use spec::{
    ArraySpec, CameraRole, CameraSpec, DatasetSpec, Dtype, SpecError, FORMAT_VERSION, TIMESTAMP_KEY,
};
pub use validate::{validate, Problem, ValidationReport};
pub use values::{ArrayData, Frame, Values};
