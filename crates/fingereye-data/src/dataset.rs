//! The dataset: create/open (with crash recovery), the episode recorder, and typed reads.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use zarrs::array::codec::ZstdCodec;
use zarrs::array::{data_type, Array, ArrayBuilder, CodecOptions};
use zarrs::group::{Group, GroupBuilder};

use crate::crash_points::{self, CommitStage};
use crate::spec::{ArraySpec, DatasetSpec, Dtype, SpecError, TIMESTAMP_KEY};
use crate::store::{write_atomic, AtomicStore, TMP_SUFFIX};
use crate::values::{ArrayData, Frame, Values};
use crate::wal::{WalReader, WalWriter, WAL_FILE, WAL_RECOVERING};

/// Root-group attribute holding the [`DatasetSpec`].
pub const SPEC_ATTR: &str = "fingereye";
/// The folder of our bookkeeping files (commit log, open-episode marker and log, writer lock,
/// normalisers). It is an empty zarr array (shape `[0]`), so zarr readers take it for an array and never
/// look at the other files in its folder; in a group folder they would warn about each one.
pub const SIDECAR: &str = "meta/fingereye";
/// The commit log (episode ends and per-episode metadata); the only commit point.
pub const COMMIT_FILE: &str = "meta/fingereye/commit.json";
/// Marker of an open (uncommitted) episode.
pub const OPEN_FILE: &str = "meta/fingereye/open_episode.json";
/// The writer's lock file: a writable open holds an exclusive advisory lock (flock) on it (the kernel drops
/// it when the process dies, however it dies), so a second recorder is refused instead of "recovering"
/// the first one's open episode from under it.
pub const LOCK_FILE: &str = "meta/fingereye/writer.lock";
/// Where datasets written before the sidecar kept the bookkeeping files (`meta/commit.json`, ...): read
/// there, and moved into [`SIDECAR`] by the first writable open.
const LEGACY_DIR: &str = "meta";

/// The file `rel` (a path inside [`SIDECAR`]) for reading: there, or where an older dataset keeps it.
pub(crate) fn bookkeeping(root: &Path, rel: &str) -> PathBuf {
    let path = root.join(rel);
    if path.exists() {
        return path;
    }
    match legacy_of(rel) {
        Some(old) if root.join(&old).exists() => root.join(old),
        _ => path,
    }
}

fn legacy_of(rel: &str) -> Option<String> {
    rel.strip_prefix(SIDECAR)
        .map(|name| format!("{LEGACY_DIR}{name}"))
}

/// Writes the sidecar's zarr node (an empty uint8 array) unless it is there.
fn ensure_sidecar(store: &Arc<AtomicStore>, root: &Path) -> Result<()> {
    if root.join(SIDECAR).join("zarr.json").is_file() {
        return Ok(());
    }
    let ctx = "creating the bookkeeping node meta/fingereye";
    let mut attrs = serde_json::Map::new();
    attrs.insert(
        "description".into(),
        serde_json::json!(
            "fingereye bookkeeping (commit log, open-episode log, writer lock); no array data"
        ),
    );
    ArrayBuilder::new(vec![0], vec![1], data_type::uint8(), 0u8)
        .attributes(attrs)
        .build(store.clone(), &format!("/{SIDECAR}"))
        .map_err(zerr(ctx))?
        .store_metadata()
        .map_err(zerr(ctx))?;
    store.sync_pending().map_err(ioerr(root))
}

/// Moves the bookkeeping files of a dataset written before the sidecar into it (each by one rename, so a
/// crash in between leaves every file readable at one of its two places).
fn migrate_legacy(root: &Path) -> Result<()> {
    for rel in [
        COMMIT_FILE,
        OPEN_FILE,
        crate::wal::WAL_FILE,
        crate::wal::WAL_RECOVERING,
        crate::sampler::NORMALIZERS_FILE,
    ] {
        let Some(old) = legacy_of(rel) else { continue };
        let (from, to) = (root.join(old), root.join(rel));
        if from.exists() && !to.exists() {
            std::fs::rename(&from, &to).map_err(ioerr(&to))?;
            tracing::info!(from = %from.display(), to = %to.display(), "moved into the bookkeeping folder");
        }
    }
    if let Some(old) = legacy_of(LOCK_FILE) {
        remove_if_exists(&root.join(old))?;
    }
    Ok(())
}
/// Episodes per chunk of `meta/episode_ends`.
const ENDS_CHUNK: u64 = 1024;
/// zstd level of every chunk.
pub(crate) const ZSTD_LEVEL: i32 = 3;

/// Anything that can go wrong creating, opening, recording or reading a dataset.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The spec is invalid.
    #[error("invalid dataset spec: {0}")]
    Spec(#[from] SpecError),
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// A zarr operation failed.
    #[error("{context}: {source}")]
    Zarr {
        /// What was being done (names the array).
        context: String,
        /// The zarrs (or store) error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A JSON document of the dataset (spec, commit log, normaliser) could not be written or read.
    #[error("{context}: {source}")]
    Json {
        /// Which document.
        context: String,
        /// The serde_json error.
        #[source]
        source: serde_json::Error,
    },
    /// `create` on a path that exists and is not an empty directory.
    #[error("{0} already exists and is not an empty directory")]
    Exists(PathBuf),
    /// Another process (or another handle in this one) has the dataset open for writing.
    #[error("{0} is open for writing elsewhere (another recorder holds meta/writer.lock); open it read-only or stop that one first")]
    Locked(PathBuf),
    /// The path holds no readable fingereye dataset.
    #[error("{path} is not a fingereye dataset: {reason}")]
    NotADataset {
        /// The path.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Committed state and arrays disagree in a way recovery cannot fix.
    #[error("dataset is inconsistent: {0} (run validate)")]
    Corrupt(String),
    /// Writing to a dataset opened with [`Dataset::open_read_only`].
    #[error("the dataset was opened read-only")]
    ReadOnly,
    /// A frame lacks a key of the spec.
    #[error("frame has no value for array {0:?}")]
    MissingKey(String),
    /// A frame has a key the spec does not.
    #[error("frame has a value for {0:?}, which is not an array of this dataset")]
    UnknownKey(String),
    /// A frame value has the wrong element type.
    #[error("array {key:?} holds {expected:?}, the frame gave {got:?}")]
    DtypeMismatch {
        /// The key.
        key: String,
        /// Spec dtype.
        expected: Dtype,
        /// Frame dtype.
        got: Dtype,
    },
    /// A frame value has the wrong number of elements.
    #[error(
        "array {key:?} takes {expected} elements per frame (shape {shape:?}), the frame gave {got}"
    )]
    LengthMismatch {
        /// The key.
        key: String,
        /// Elements expected.
        expected: u64,
        /// Per-frame shape.
        shape: Vec<u64>,
        /// Elements given.
        got: usize,
    },
    /// A timestamp that does not increase strictly.
    #[error("timestamp {got} ns does not increase on the previous frame's {prev} ns")]
    NonIncreasingTimestamp {
        /// Previous timestamp.
        prev: i64,
        /// Offending timestamp.
        got: i64,
    },
    /// Committing an episode without frames.
    #[error("cannot commit an episode with no frames")]
    EmptyEpisode,
    /// Reading an array the dataset does not have.
    #[error("no array {0:?} in this dataset")]
    NoSuchArray(String),
    /// Reading frames outside the committed range.
    #[error("frames {start}..{end} are outside the committed {frames} frames")]
    OutOfRange {
        /// Range start.
        start: u64,
        /// Range end.
        end: u64,
        /// Committed frames.
        frames: u64,
    },
    /// Asking for an episode that does not exist.
    #[error("no episode {0}")]
    NoSuchEpisode(usize),
    /// An invalid split, normaliser or window-sampling request.
    #[error("training data: {0}")]
    Sampling(String),
    /// A derived array (e.g. backbone summaries) that cannot be created, resumed or read as asked.
    #[error("derived array: {0}")]
    Derived(String),
}

/// Result with [`DataError`].
pub type Result<T, E = DataError> = std::result::Result<T, E>;

pub(crate) fn zerr<E: std::error::Error + Send + Sync + 'static>(
    context: impl Into<String>,
) -> impl FnOnce(E) -> DataError {
    let context = context.into();
    move |e| DataError::Zarr {
        context,
        source: Box::new(e),
    }
}

pub(crate) fn jsonerr(context: impl Into<String>) -> impl FnOnce(serde_json::Error) -> DataError {
    let context = context.into();
    move |source| DataError::Json { context, source }
}

pub(crate) fn ioerr(path: &Path) -> impl FnOnce(std::io::Error) -> DataError + '_ {
    move |source| DataError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Metadata of one committed episode (in `meta/fingereye/commit.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Episode index (commit order).
    pub index: usize,
    /// First frame (global index).
    pub start: u64,
    /// One past the last frame (global index; equals `episode_ends[index]`).
    pub end: u64,
    /// Timestamp of the first frame (ns).
    pub first_timestamp_ns: i64,
    /// Timestamp of the last frame (ns).
    pub last_timestamp_ns: i64,
    /// Frames whose interval exceeded 1.2× the nominal period (but not 1.5×).
    pub late_frames: u64,
    /// Intervals longer than 1.5× the nominal period.
    pub drop_events: u64,
    /// Frames missing in those intervals (round(interval / period) − 1 each, at least 1).
    pub dropped_frames: u64,
    /// Longest frame interval (ns; 0 for a one-frame episode).
    pub max_interval_ns: i64,
    /// Wall-clock commit time (ms since the Unix epoch).
    pub committed_unix_ms: u64,
    /// Free-form attributes set by the recorder (e.g. `success`).
    #[serde(default)]
    pub attrs: BTreeMap<String, serde_json::Value>,
}

/// `meta/fingereye/commit.json`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub(crate) struct CommitLog {
    pub(crate) episode_ends: Vec<u64>,
    pub(crate) episodes: Vec<EpisodeMeta>,
}

impl CommitLog {
    pub(crate) fn end(&self) -> u64 {
        self.episode_ends.last().copied().unwrap_or(0)
    }
}

/// `meta/open_episode.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct OpenMarker {
    pub(crate) start: u64,
    pub(crate) frames_appended: u64,
    pub(crate) begun_unix_ms: u64,
}

/// An episode that was open when the recording process died, dropped on open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DroppedEpisode {
    /// Global frame index it started at.
    pub start_frame: u64,
    /// Frames lost, at least (its last progress note, or the chunks found beyond the committed end).
    pub frames_at_least: u64,
    /// When it began (ms since the Unix epoch).
    pub begun_unix_ms: u64,
}

/// An episode that was open when the recording process died, recovered from its write-ahead log into a
/// committed episode (attribute `ended_by: "recovered"`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoveredEpisode {
    /// Its index among the committed episodes.
    pub index: usize,
    /// Global frame index it starts at.
    pub start_frame: u64,
    /// Frames recovered (every frame appended before the process died, except at most the one being
    /// written).
    pub frames: u64,
}

/// What to do with an episode left open by a recorder that died.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OpenEpisode {
    /// Commit its logged frames as an episode marked `ended_by: "recovered"` (nothing recorded is lost).
    #[default]
    Recover,
    /// Drop it.
    Discard,
}

/// What [`Dataset::open`] had to do to get back to the committed state.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Recovery {
    /// The open episode found and dropped, if any.
    pub dropped_episode: Option<DroppedEpisode>,
    /// The open episode found and recovered from its log, if any.
    pub recovered_episode: Option<RecoveredEpisode>,
    /// Arrays whose stored length was beyond the committed end and was cut back.
    pub truncated_arrays: Vec<String>,
    /// `meta/episode_ends` disagreed with the commit log and was rewritten.
    pub rewrote_episode_ends: bool,
    /// Chunk and temporary files beyond the committed end that were removed.
    pub removed_files: u64,
}

impl Recovery {
    /// Nothing had to be done.
    pub fn is_clean(&self) -> bool {
        *self == Recovery::default()
    }
}

/// How a frame's interval compared with the nominal period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameTiming {
    /// First frame, or interval ≤ 1.2 periods.
    OnTime,
    /// Interval in (1.2, 1.5] periods.
    Late,
    /// Interval > 1.5 periods: this many frames are missing before this one.
    AfterDrop(u64),
}

pub(crate) struct Slot {
    pub(crate) spec: ArraySpec,
    pub(crate) array: Array<AtomicStore>,
}

/// The `ArraySpec` of the implicit `timestamp_ns` array.
pub fn timestamp_spec() -> ArraySpec {
    ArraySpec {
        key: TIMESTAMP_KEY.to_string(),
        dtype: Dtype::I64,
        shape: Vec::new(),
        names: Vec::new(),
        unit: "ns".to_string(),
        chunk_frames: 1024,
    }
}

/// Every stored per-frame array of `spec`: its arrays, then `timestamp_ns`.
pub fn all_arrays(spec: &DatasetSpec) -> Vec<ArraySpec> {
    let mut v = spec.arrays.clone();
    v.push(timestamp_spec());
    v
}

/// The 1-D subset `start..end`.
pub(crate) fn span(start: u64, end: u64) -> Vec<Range<u64>> {
    let r = start..end;
    vec![r]
}

pub(crate) fn zarr_path(key: &str) -> String {
    format!("/data/{key}")
}

fn now_unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

pub(crate) fn write_opts() -> CodecOptions {
    CodecOptions::default().with_store_empty_chunks(true)
}

fn build_array(store: &Arc<AtomicStore>, a: &ArraySpec) -> Result<Array<AtomicStore>> {
    let mut shape = vec![0];
    shape.extend(&a.shape);
    let mut chunks = vec![a.chunk_frames];
    chunks.extend(&a.shape);
    let mut b = match a.dtype {
        Dtype::U8 => ArrayBuilder::new(shape, chunks, data_type::uint8(), 0u8),
        Dtype::U16 => ArrayBuilder::new(shape, chunks, data_type::uint16(), 0u16),
        Dtype::I64 => ArrayBuilder::new(shape, chunks, data_type::int64(), 0i64),
        Dtype::F32 => ArrayBuilder::new(shape, chunks, data_type::float32(), 0.0f32),
        Dtype::F64 => ArrayBuilder::new(shape, chunks, data_type::float64(), 0.0f64),
    };
    let mut attrs = serde_json::Map::new();
    attrs.insert("names".into(), serde_json::json!(a.names));
    attrs.insert("unit".into(), serde_json::json!(a.unit));
    b.bytes_to_bytes_codecs(vec![Arc::new(ZstdCodec::new(ZSTD_LEVEL, true))])
        .attributes(attrs);
    let ctx = || format!("creating array data/{}", a.key);
    let array = b
        .build(store.clone(), &zarr_path(&a.key))
        .map_err(zerr(ctx()))?;
    array.store_metadata().map_err(zerr(ctx()))?;
    Ok(array)
}

/// Removes chunk entries of `key` at chunk index ≥ `first_free` and any temporary file in the chunk at
/// `first_free − 1` (the one straddling the committed end) or beside the metadata. Returns the files
/// removed and a lower bound on the uncommitted frames they held.
pub(crate) fn remove_tail(root: &Path, a: &ArraySpec, committed: u64) -> Result<(u64, u64)> {
    let dir = root.join("data").join(&a.key);
    let first_free = committed.div_ceil(a.chunk_frames);
    let straddle = committed / a.chunk_frames;
    let mut removed = 0;
    let mut beyond = 0;
    let tmp_meta = dir.join(format!("zarr.json{TMP_SUFFIX}"));
    if tmp_meta.exists() {
        std::fs::remove_file(&tmp_meta).map_err(ioerr(&tmp_meta))?;
        removed += 1;
    }
    let cdir = dir.join("c");
    let Ok(entries) = std::fs::read_dir(&cdir) else {
        return Ok((removed, 0));
    };
    for e in entries {
        let e = e.map_err(ioerr(&cdir))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let p = e.path();
        let idx = name
            .strip_suffix(TMP_SUFFIX)
            .unwrap_or(&name)
            .parse::<u64>()
            .ok();
        let whole = name.ends_with(TMP_SUFFIX) || idx.is_some_and(|i| i >= first_free);
        if whole {
            if let (Some(i), false) = (idx, name.ends_with(TMP_SUFFIX)) {
                beyond = beyond.max((i * a.chunk_frames + 1).saturating_sub(committed));
            }
            removed += count_files(&p);
            let r = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
            r.map_err(ioerr(&p))?;
        } else if idx == Some(straddle) && p.is_dir() {
            removed += remove_tmp_files(&p)?;
        }
    }
    Ok((removed, beyond))
}

fn count_files(p: &Path) -> u64 {
    if !p.is_dir() {
        return 1;
    }
    std::fs::read_dir(p)
        .map(|es| es.flatten().map(|e| count_files(&e.path())).sum())
        .unwrap_or(0)
}

pub(crate) fn remove_tmp_files(dir: &Path) -> Result<u64> {
    let mut n = 0;
    for e in std::fs::read_dir(dir).map_err(ioerr(dir))?.flatten() {
        let p = e.path();
        if p.is_dir() {
            n += remove_tmp_files(&p)?;
        } else if p.to_string_lossy().ends_with(TMP_SUFFIX) {
            std::fs::remove_file(&p).map_err(ioerr(&p))?;
            n += 1;
        }
    }
    Ok(n)
}

pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Option<T>> {
    match std::fs::read(path) {
        Ok(bytes) => serde_json::from_slice(&bytes)
            .map(Some)
            .map_err(|e| DataError::Corrupt(format!("{}: {e}", path.display()))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(DataError::Io {
            path: path.to_path_buf(),
            source: e,
        }),
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let bytes = serde_json::to_vec_pretty(value)
        .map_err(jsonerr(format!("serialising {}", path.display())))?;
    write_atomic(path, &bytes).map_err(ioerr(path))
}

pub(crate) fn read_spec(store: &Arc<AtomicStore>, root: &Path) -> Result<DatasetSpec> {
    let not = |reason: String| DataError::NotADataset {
        path: root.to_path_buf(),
        reason,
    };
    let group = Group::open(store.clone(), "/").map_err(|e| not(format!("root group: {e}")))?;
    let value = group
        .attributes()
        .get(SPEC_ATTR)
        .ok_or_else(|| not(format!("no {SPEC_ATTR:?} attribute")))?;
    let spec: DatasetSpec =
        serde_json::from_value(value.clone()).map_err(|e| not(format!("spec: {e}")))?;
    spec.validate()?;
    Ok(spec)
}

/// An episode dataset on disk (zarr v3, `data/<key>` + `meta/episode_ends`).
pub struct Dataset {
    root: PathBuf,
    store: Arc<AtomicStore>,
    spec: DatasetSpec,
    slots: Vec<Slot>,
    ends_array: Array<AtomicStore>,
    log: CommitLog,
    read_only: bool,
    recovery: Recovery,
    /// Held while writable; dropping the dataset (or the process dying) releases the lock.
    _writer_lock: Option<std::fs::File>,
}

impl std::fmt::Debug for Dataset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dataset")
            .field("root", &self.root)
            .field("frames", &self.log.end())
            .field("episodes", &self.log.episode_ends.len())
            .finish()
    }
}

impl Dataset {
    /// Creates an empty dataset at `path` (which must not exist or be an empty directory).
    pub fn create(path: impl AsRef<Path>, spec: &DatasetSpec) -> Result<Self> {
        let root = path.as_ref();
        spec.validate()?;
        if root.exists() {
            let empty = std::fs::read_dir(root)
                .map_err(ioerr(root))?
                .next()
                .is_none();
            if !empty {
                return Err(DataError::Exists(root.to_path_buf()));
            }
        }
        std::fs::create_dir_all(root.join("meta")).map_err(ioerr(root))?;
        let store = Arc::new(
            AtomicStore::new(root).map_err(zerr(format!("opening store {}", root.display())))?,
        );
        let spec_json = serde_json::to_value(spec).map_err(jsonerr("serialising the spec"))?;
        let mut attrs = serde_json::Map::new();
        attrs.insert(SPEC_ATTR.into(), spec_json);
        let mut groups: Vec<String> = vec!["/data".into(), "/meta".into()];
        for a in all_arrays(spec) {
            let segs: Vec<&str> = a.key.split('/').collect();
            for n in 1..segs.len() {
                groups.push(format!("/data/{}", segs[..n].join("/")));
            }
        }
        groups.sort();
        groups.dedup();
        let group_ctx = "creating groups";
        GroupBuilder::new()
            .attributes(attrs)
            .build(store.clone(), "/")
            .map_err(zerr(group_ctx))?
            .store_metadata()
            .map_err(zerr(group_ctx))?;
        for g in &groups {
            GroupBuilder::new()
                .build(store.clone(), g)
                .map_err(zerr(group_ctx))?
                .store_metadata()
                .map_err(zerr(group_ctx))?;
        }
        for a in all_arrays(spec) {
            build_array(&store, &a)?;
        }
        let ends = ArrayBuilder::new(vec![0], vec![ENDS_CHUNK], data_type::int64(), 0i64)
            .bytes_to_bytes_codecs(vec![Arc::new(ZstdCodec::new(ZSTD_LEVEL, true))])
            .build(store.clone(), "/meta/episode_ends")
            .map_err(zerr("creating meta/episode_ends"))?;
        ends.store_metadata()
            .map_err(zerr("creating meta/episode_ends"))?;
        ensure_sidecar(&store, root)?;
        write_json(&root.join(COMMIT_FILE), &CommitLog::default())?;
        Self::open_impl(root, false)
    }

    /// Opens a dataset for reading and recording. An episode left open by a recorder that died is
    /// recovered from its write-ahead log into a committed episode marked `ended_by: "recovered"` (or
    /// dropped when its log holds no complete frame); reported by [`Dataset::recovery`] and a `tracing`
    /// warning.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, OpenEpisode::Recover)
    }

    /// [`Dataset::open`], choosing what happens to an episode left open by a recorder that died.
    pub fn open_with(path: impl AsRef<Path>, open_episode: OpenEpisode) -> Result<Self> {
        let mut ds = Self::open_impl(path.as_ref(), false)?;
        ds.settle_open_episode(open_episode)?;
        if !ds.recovery.is_clean() {
            tracing::warn!(
                path = %ds.root.display(),
                "recovered dataset: {}",
                describe_recovery(&ds.recovery)
            );
        }
        Ok(ds)
    }

    /// Opens a dataset for reading only: nothing on disk is changed; reads see the committed episodes.
    pub fn open_read_only(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_impl(path.as_ref(), true)
    }

    /// Recovers (or drops) the open episode's logged frames after the arrays were cut back to the committed
    /// end. A log from before the last commit (the process died between the commit point and the log's
    /// removal) belongs to a committed episode and is removed.
    fn settle_open_episode(&mut self, policy: OpenEpisode) -> Result<()> {
        let live = self.root.join(WAL_FILE);
        let recovering = self.root.join(WAL_RECOVERING);
        // A crash during an earlier recovery: its source log is complete, the new one is a partial copy.
        if recovering.exists() {
            remove_if_exists(&live)?;
        } else if live.exists() {
            std::fs::rename(&live, &recovering).map_err(ioerr(&recovering))?;
        } else {
            return Ok(());
        }
        let end = self.num_frames();
        let reader = WalReader::open(&recovering)?.filter(|r| r.start == end);
        if let (Some(mut reader), OpenEpisode::Recover) = (reader, policy) {
            let specs: Vec<ArraySpec> = self.slots.iter().map(|s| s.spec.clone()).collect();
            let mut w = self.begin_episode()?;
            while let Some(frame) = reader.next_frame(specs.iter()) {
                if w.append(&frame).is_err() {
                    break;
                }
            }
            let frames = w.len();
            if frames > 0 {
                w.set_attr("ended_by", serde_json::json!("recovered"));
                let meta = w.commit()?;
                self.recovery.dropped_episode = None;
                self.recovery.recovered_episode = Some(RecoveredEpisode {
                    index: meta.index,
                    start_frame: meta.start,
                    frames,
                });
            } else {
                w.discard()?;
            }
        }
        remove_if_exists(&recovering)
    }

    fn open_impl(root: &Path, read_only: bool) -> Result<Self> {
        let not = |reason: String| DataError::NotADataset {
            path: root.to_path_buf(),
            reason,
        };
        if !root.join("zarr.json").is_file() {
            return Err(not("no zarr.json".into()));
        }
        let store = Arc::new(
            AtomicStore::new(root).map_err(zerr(format!("opening store {}", root.display())))?,
        );
        // Before anything is repaired: a live recorder's open episode must not be "recovered".
        let writer_lock = if read_only {
            None
        } else {
            // Not a dataset (or not one of ours): nothing is written into it.
            if !bookkeeping(root, COMMIT_FILE).exists() {
                return Err(not(format!("no {COMMIT_FILE}")));
            }
            ensure_sidecar(&store, root)?;
            let lock = lock_writer(root)?;
            migrate_legacy(root)?;
            Some(lock)
        };
        let spec = read_spec(&store, root)?;
        let log: CommitLog = read_json(&bookkeeping(root, COMMIT_FILE))?
            .ok_or_else(|| not(format!("no {COMMIT_FILE}")))?;
        let end = log.end();
        let mut recovery = Recovery::default();
        let marker: Option<OpenMarker> = read_json(&bookkeeping(root, OPEN_FILE))?;
        let crashed = marker.is_some();
        if let Some(m) = &marker {
            if m.start >= end {
                recovery.dropped_episode = Some(DroppedEpisode {
                    start_frame: m.start,
                    frames_at_least: m.frames_appended,
                    begun_unix_ms: m.begun_unix_ms,
                });
            }
        }
        let mut slots = Vec::new();
        for a in all_arrays(&spec) {
            let key = a.key.clone();
            let mut array = Array::open(store.clone(), &zarr_path(&key))
                .map_err(|e| DataError::Corrupt(format!("array data/{key}: {e}")))?;
            let shape = array.shape().to_vec();
            if shape.len() != a.shape.len() + 1 || shape[1..] != a.shape[..] {
                return Err(DataError::Corrupt(format!(
                    "array data/{key} has shape {shape:?}, the spec says [frames, {:?}]",
                    a.shape
                )));
            }
            if shape[0] < end {
                return Err(DataError::Corrupt(format!(
                    "array data/{key} has {} frames but {end} are committed",
                    shape[0]
                )));
            }
            if shape[0] > end {
                let mut s = shape.clone();
                s[0] = end;
                array
                    .set_shape(s)
                    .map_err(zerr(format!("truncating data/{key}")))?;
                if !read_only {
                    array
                        .store_metadata()
                        .map_err(zerr(format!("truncating data/{key}")))?;
                }
                recovery.truncated_arrays.push(key.clone());
            }
            if crashed && !read_only {
                let (removed, beyond) = remove_tail(root, &a, end)?;
                recovery.removed_files += removed;
                if let Some(d) = &mut recovery.dropped_episode {
                    d.frames_at_least = d.frames_at_least.max(beyond);
                }
            }
            slots.push(Slot { spec: a, array });
        }
        let mut ends_array = Array::open(store.clone(), "/meta/episode_ends")
            .map_err(|e| DataError::Corrupt(format!("array meta/episode_ends: {e}")))?;
        let n = ends_array.shape().first().copied().unwrap_or(0);
        let stored: Vec<i64> = ends_array
            .retrieve_array_subset::<Vec<i64>>(&span(0, n))
            .map_err(zerr("reading meta/episode_ends"))?;
        let want: Vec<i64> = log.episode_ends.iter().map(|&e| e as i64).collect();
        if stored != want {
            recovery.rewrote_episode_ends = true;
            if !read_only {
                store_ends(&mut ends_array, &log.episode_ends)?;
            }
        }
        if crashed && !read_only {
            recovery.removed_files += remove_tmp_files(&root.join("meta"))?;
            let p = root.join(OPEN_FILE);
            std::fs::remove_file(&p).map_err(ioerr(&p))?;
        }
        Ok(Self {
            root: root.to_path_buf(),
            store,
            spec,
            slots,
            ends_array,
            log,
            read_only,
            recovery,
            _writer_lock: writer_lock,
        })
    }

    /// What opening had to repair (empty for a cleanly closed dataset).
    pub fn recovery(&self) -> &Recovery {
        &self.recovery
    }

    /// The dataset's spec.
    pub fn spec(&self) -> &DatasetSpec {
        &self.spec
    }

    /// The dataset's directory.
    pub fn path(&self) -> &Path {
        &self.root
    }

    /// Committed frames.
    pub fn num_frames(&self) -> u64 {
        self.log.end()
    }

    /// Committed episodes.
    pub fn num_episodes(&self) -> usize {
        self.log.episode_ends.len()
    }

    /// Frame ranges of the committed episodes, in commit order.
    pub fn episodes(&self) -> Vec<Range<u64>> {
        let mut start = 0;
        self.log
            .episode_ends
            .iter()
            .map(|&e| {
                let r = start..e;
                start = e;
                r
            })
            .collect()
    }

    /// Metadata of committed episode `i`.
    pub fn episode_meta(&self, i: usize) -> Option<&EpisodeMeta> {
        self.log.episodes.get(i)
    }

    /// Metadata of every committed episode.
    pub fn episode_metas(&self) -> &[EpisodeMeta] {
        &self.log.episodes
    }

    /// Every stored array key (the spec's, then `timestamp_ns`).
    pub fn array_keys(&self) -> Vec<&str> {
        self.slots.iter().map(|s| s.spec.key.as_str()).collect()
    }

    /// The store (for derived arrays, [`crate::derived`]).
    pub(crate) fn store(&self) -> &Arc<AtomicStore> {
        &self.store
    }

    /// Whether the dataset was opened read-only.
    pub(crate) fn is_read_only(&self) -> bool {
        self.read_only
    }

    /// Reads committed frames `frames` of array `key` (e.g. `action`, `timestamp_ns`; a derived array
    /// such as `obs/<camera>/summary` reads its computed rows, see [`Dataset::read_derived`]).
    pub fn read_array(&self, key: &str, frames: Range<u64>) -> Result<ArrayData> {
        let Some(slot) = self.slots.iter().find(|s| s.spec.key == key) else {
            return self.read_derived(key, frames);
        };
        if frames.start > frames.end || frames.end > self.num_frames() {
            return Err(DataError::OutOfRange {
                start: frames.start,
                end: frames.end,
                frames: self.num_frames(),
            });
        }
        let mut ranges = vec![frames.clone()];
        ranges.extend(slot.spec.shape.iter().map(|&d| 0..d));
        let ctx = || format!("reading data/{key} frames {}..{}", frames.start, frames.end);
        let a = &slot.array;
        let values = match slot.spec.dtype {
            Dtype::U8 => Values::U8(
                a.retrieve_array_subset::<Vec<u8>>(&ranges)
                    .map_err(zerr(ctx()))?,
            ),
            Dtype::U16 => Values::U16(
                a.retrieve_array_subset::<Vec<u16>>(&ranges)
                    .map_err(zerr(ctx()))?,
            ),
            Dtype::I64 => Values::I64(
                a.retrieve_array_subset::<Vec<i64>>(&ranges)
                    .map_err(zerr(ctx()))?,
            ),
            Dtype::F32 => Values::F32(
                a.retrieve_array_subset::<Vec<f32>>(&ranges)
                    .map_err(zerr(ctx()))?,
            ),
            Dtype::F64 => Values::F64(
                a.retrieve_array_subset::<Vec<f64>>(&ranges)
                    .map_err(zerr(ctx()))?,
            ),
        };
        let mut shape = vec![frames.end - frames.start];
        shape.extend(&slot.spec.shape);
        Ok(ArrayData { shape, values })
    }

    /// Reads array `key` over committed episode `episode`.
    pub fn read_episode(&self, key: &str, episode: usize) -> Result<ArrayData> {
        let r = self
            .episodes()
            .get(episode)
            .cloned()
            .ok_or(DataError::NoSuchEpisode(episode))?;
        self.read_array(key, r)
    }

    /// A human-readable multi-line summary (spec, arrays, episodes with their timing counts).
    pub fn summary(&self) -> String {
        use std::fmt::Write;
        let s = &self.spec;
        let mut out = String::new();
        let _ = writeln!(out, "dataset {}", self.root.display());
        let _ = writeln!(
            out,
            "  task {:?}, robot {:?}, record {} Hz, control {} Hz, written by {:?}",
            s.task, s.robot, s.record_rate_hz, s.control_rate_hz, s.software_version
        );
        for c in &s.cameras {
            let k = &c.camera;
            let _ = writeln!(
                out,
                "  camera {:?} ({:?}, module {:?}) {}x{} fx {} fy {} cx {} cy {}",
                c.name, c.role, c.module, k.width, k.height, k.fx, k.fy, k.cx, k.cy
            );
        }
        for slot in &self.slots {
            let a = &slot.spec;
            let _ = writeln!(
                out,
                "  data/{} {} {:?} unit {:?}, {} frames/chunk{}",
                a.key,
                a.dtype.name(),
                a.shape,
                a.unit,
                a.chunk_frames,
                if a.names.is_empty() {
                    String::new()
                } else {
                    format!(", names {:?}", a.names)
                }
            );
        }
        let _ = writeln!(
            out,
            "  {} episodes, {} frames",
            self.num_episodes(),
            self.num_frames()
        );
        for m in &self.log.episodes {
            let secs = (m.last_timestamp_ns - m.first_timestamp_ns) as f64 * 1e-9;
            let _ = writeln!(
                out,
                "  episode {}: frames {}..{} ({:.2} s), {} late, {} dropped in {} gaps",
                m.index, m.start, m.end, secs, m.late_frames, m.dropped_frames, m.drop_events
            );
        }
        if !self.recovery.is_clean() {
            let _ = writeln!(
                out,
                "  recovery on open: {}",
                describe_recovery(&self.recovery)
            );
        }
        out
    }

    /// Opens a new episode after the committed ones; frames go in with [`EpisodeWriter::append`].
    pub fn begin_episode(&mut self) -> Result<EpisodeWriter<'_>> {
        if self.read_only {
            return Err(DataError::ReadOnly);
        }
        let start = self.num_frames();
        let marker = OpenMarker {
            start,
            frames_appended: 0,
            begun_unix_ms: now_unix_ms(),
        };
        write_json(&self.root.join(OPEN_FILE), &marker)?;
        let wal = WalWriter::create(&self.root, start)?;
        let buffers = self
            .slots
            .iter()
            .map(|s| Values::empty(s.spec.dtype))
            .collect();
        Ok(EpisodeWriter {
            marker,
            wal,
            ds: self,
            start,
            frames: 0,
            buffers,
            flushed: Vec::new(),
            first_ts: 0,
            last_ts: None,
            meta: EpisodeStats::default(),
            attrs: BTreeMap::new(),
            finished: false,
        })
    }

    /// Returns every array to the committed end: in-memory shapes, stored metadata, tail files, marker.
    fn rollback(&mut self) -> Result<()> {
        let end = self.num_frames();
        for s in &mut self.slots {
            let mut shape = s.array.shape().to_vec();
            shape[0] = end;
            s.array
                .set_shape(shape)
                .map_err(zerr(format!("rolling back data/{}", s.spec.key)))?;
            s.array
                .store_metadata()
                .map_err(zerr(format!("rolling back data/{}", s.spec.key)))?;
            remove_tail(&self.root, &s.spec, end)?;
        }
        remove_if_exists(&self.root.join(WAL_FILE))?;
        let p = self.root.join(OPEN_FILE);
        match std::fs::remove_file(&p) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(DataError::Io { path: p, source: e })
            }
            _ => Ok(()),
        }
    }
}

fn remove_if_exists(p: &Path) -> Result<()> {
    match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(DataError::Io {
            path: p.to_path_buf(),
            source: e,
        }),
        _ => Ok(()),
    }
}

fn store_ends(ends_array: &mut Array<AtomicStore>, ends: &[u64]) -> Result<()> {
    let n = ends.len() as u64;
    let ctx = "writing meta/episode_ends";
    ends_array.set_shape(vec![n]).map_err(zerr(ctx))?;
    let v: Vec<i64> = ends.iter().map(|&e| e as i64).collect();
    if n > 0 {
        ends_array
            .store_array_subset_opt(&span(0, n), &v[..], &write_opts())
            .map_err(zerr(ctx))?;
    }
    ends_array.store_metadata().map_err(zerr(ctx))
}

/// Takes the dataset's writer lock, or says who has it.
fn lock_writer(root: &Path) -> Result<std::fs::File> {
    let path = root.join(LOCK_FILE);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(ioerr(&path))?;
    // An advisory lock (flock on Linux): it dies with the process that holds it.
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(DataError::Locked(root.to_path_buf())),
        Err(std::fs::TryLockError::Error(source)) => Err(DataError::Io { path, source }),
    }
}

/// One line describing a [`Recovery`].
pub fn describe_recovery(r: &Recovery) -> String {
    let mut parts = Vec::new();
    if let Some(e) = &r.recovered_episode {
        parts.push(format!(
            "recovered the episode left open at frame {} from its log: {} frames, committed as episode {} (ended_by \"recovered\")",
            e.start_frame, e.frames, e.index
        ));
    }
    if let Some(d) = &r.dropped_episode {
        parts.push(format!(
            "dropped the uncommitted episode that started at frame {} (at least {} frames lost)",
            d.start_frame, d.frames_at_least
        ));
    }
    if !r.truncated_arrays.is_empty() {
        parts.push(format!(
            "cut back to the committed end: {}",
            r.truncated_arrays.join(", ")
        ));
    }
    if r.rewrote_episode_ends {
        parts.push("rewrote meta/episode_ends from meta/commit.json".into());
    }
    if r.removed_files > 0 {
        parts.push(format!("removed {} uncommitted files", r.removed_files));
    }
    if parts.is_empty() {
        "clean".into()
    } else {
        parts.join("; ")
    }
}

#[derive(Debug, Default, Clone)]
struct EpisodeStats {
    late_frames: u64,
    drop_events: u64,
    dropped_frames: u64,
    max_interval_ns: i64,
}

/// An open episode: frames are appended beyond the committed end and become visible on [`commit`].
/// Dropping it without `commit` discards it.
///
/// [`commit`]: EpisodeWriter::commit
pub struct EpisodeWriter<'a> {
    ds: &'a mut Dataset,
    start: u64,
    frames: u64,
    /// Unflushed elements per slot (frames `flushed[i]..start+frames`).
    buffers: Vec<Values>,
    /// Global frame index up to which each slot is written (empty until the first append).
    flushed: Vec<u64>,
    first_ts: i64,
    last_ts: Option<i64>,
    meta: EpisodeStats,
    attrs: BTreeMap<String, serde_json::Value>,
    marker: OpenMarker,
    wal: WalWriter,
    finished: bool,
}

impl EpisodeWriter<'_> {
    /// Frames appended so far.
    pub fn len(&self) -> u64 {
        self.frames
    }

    /// Whether no frame was appended yet.
    pub fn is_empty(&self) -> bool {
        self.frames == 0
    }

    /// Sets an attribute stored with the episode's metadata on commit.
    pub fn set_attr(&mut self, key: impl Into<String>, value: serde_json::Value) {
        self.attrs.insert(key.into(), value);
    }

    /// Late / dropped-frame counts so far: (late frames, drop events, dropped frames).
    pub fn timing_counts(&self) -> (u64, u64, u64) {
        (
            self.meta.late_frames,
            self.meta.drop_events,
            self.meta.dropped_frames,
        )
    }

    /// Validates and appends one frame; reports how its interval compares with the nominal period.
    pub fn append(&mut self, frame: &Frame) -> Result<FrameTiming> {
        for s in &self.ds.slots {
            if s.spec.key == TIMESTAMP_KEY {
                continue;
            }
            let v = frame
                .values
                .get(&s.spec.key)
                .ok_or_else(|| DataError::MissingKey(s.spec.key.clone()))?;
            if v.dtype() != s.spec.dtype {
                return Err(DataError::DtypeMismatch {
                    key: s.spec.key.clone(),
                    expected: s.spec.dtype,
                    got: v.dtype(),
                });
            }
            if v.len() as u64 != s.spec.frame_len() {
                return Err(DataError::LengthMismatch {
                    key: s.spec.key.clone(),
                    expected: s.spec.frame_len(),
                    shape: s.spec.shape.clone(),
                    got: v.len(),
                });
            }
        }
        if let Some(k) = frame.values.keys().find(|k| {
            !self
                .ds
                .slots
                .iter()
                .any(|s| &s.spec.key == *k && s.spec.key != TIMESTAMP_KEY)
        }) {
            return Err(DataError::UnknownKey(k.clone()));
        }
        let ts = frame.timestamp_ns;
        if let Some(prev) = self.last_ts.filter(|&p| ts <= p) {
            return Err(DataError::NonIncreasingTimestamp { prev, got: ts });
        }
        // Logged before anything else changes: from here on the frame survives the process.
        self.wal
            .append(self.ds.slots.iter().map(|s| &s.spec), frame)?;
        let mut timing = FrameTiming::OnTime;
        if let Some(prev) = self.last_ts {
            let dt = ts - prev;
            let periods = dt as f64 / self.ds.spec.period_ns();
            self.meta.max_interval_ns = self.meta.max_interval_ns.max(dt);
            if periods > 1.5 {
                let missing = ((periods.round() as u64).saturating_sub(1)).max(1);
                self.meta.drop_events += 1;
                self.meta.dropped_frames += missing;
                timing = FrameTiming::AfterDrop(missing);
            } else if periods > 1.2 {
                self.meta.late_frames += 1;
                timing = FrameTiming::Late;
            }
        } else {
            self.first_ts = ts;
            self.flushed = vec![self.start; self.ds.slots.len()];
        }
        self.last_ts = Some(ts);
        for (i, s) in self.ds.slots.iter().enumerate() {
            let ok = if s.spec.key == TIMESTAMP_KEY {
                self.buffers[i].extend_from(&Values::I64(vec![ts]))
            } else {
                frame
                    .values
                    .get(&s.spec.key)
                    .is_some_and(|v| self.buffers[i].extend_from(v))
            };
            debug_assert!(ok, "validated above");
        }
        self.frames += 1;
        let end = self.start + self.frames;
        for i in 0..self.ds.slots.len() {
            if end.is_multiple_of(self.ds.slots[i].spec.chunk_frames) {
                self.flush(i)?;
            }
        }
        let note_every = self.ds.spec.record_rate_hz.ceil().max(1.0) as u64;
        if self.frames - self.marker.frames_appended >= note_every {
            self.marker.frames_appended = self.frames;
            write_json(&self.ds.root.join(OPEN_FILE), &self.marker)?;
        }
        Ok(timing)
    }

    /// Writes slot `i`'s buffered frames into its chunks (growing the in-memory shape only; the stored
    /// shape changes on commit, so readers never see uncommitted frames).
    fn flush(&mut self, i: usize) -> Result<()> {
        let end = self.start + self.frames;
        let from = self.flushed[i];
        if from == end {
            return Ok(());
        }
        let slot = &mut self.ds.slots[i];
        let ctx = || format!("writing data/{} frames {from}..{end}", slot.spec.key);
        let mut shape = slot.array.shape().to_vec();
        if shape[0] < end {
            shape[0] = end;
            slot.array.set_shape(shape).map_err(zerr(ctx()))?;
        }
        let ranges: Vec<Range<u64>> = std::iter::once(from..end)
            .chain(slot.spec.shape.iter().map(|&d| 0..d))
            .collect();
        let opts = write_opts();
        let r = match &self.buffers[i] {
            Values::U8(v) => slot.array.store_array_subset_opt(&ranges, &v[..], &opts),
            Values::U16(v) => slot.array.store_array_subset_opt(&ranges, &v[..], &opts),
            Values::I64(v) => slot.array.store_array_subset_opt(&ranges, &v[..], &opts),
            Values::F32(v) => slot.array.store_array_subset_opt(&ranges, &v[..], &opts),
            Values::F64(v) => slot.array.store_array_subset_opt(&ranges, &v[..], &opts),
        };
        r.map_err(zerr(ctx()))?;
        self.buffers[i].clear();
        self.flushed[i] = end;
        Ok(())
    }

    /// Makes the episode durable and visible: flush chunks, store array shapes, then atomically replace
    /// `meta/fingereye/commit.json` (the commit point) and rewrite `meta/episode_ends`.
    pub fn commit(mut self) -> Result<EpisodeMeta> {
        if self.frames == 0 {
            return Err(DataError::EmptyEpisode);
        }
        for i in 0..self.ds.slots.len() {
            self.flush(i)?;
        }
        crash_points::reached(CommitStage::ChunksFlushed);
        let end = self.start + self.frames;
        for (i, s) in self.ds.slots.iter().enumerate() {
            s.array
                .store_metadata()
                .map_err(zerr(format!("committing data/{}", s.spec.key)))?;
            crash_points::reached(CommitStage::ShapeStored(i));
        }
        self.ds.store.sync_pending().map_err(ioerr(&self.ds.root))?;
        crash_points::reached(CommitStage::ShapesSynced);
        let meta = EpisodeMeta {
            index: self.ds.log.episode_ends.len(),
            start: self.start,
            end,
            first_timestamp_ns: self.first_ts,
            last_timestamp_ns: self.last_ts.unwrap_or(self.first_ts),
            late_frames: self.meta.late_frames,
            drop_events: self.meta.drop_events,
            dropped_frames: self.meta.dropped_frames,
            max_interval_ns: self.meta.max_interval_ns,
            committed_unix_ms: now_unix_ms(),
            attrs: std::mem::take(&mut self.attrs),
        };
        let mut log = self.ds.log.clone();
        log.episode_ends.push(end);
        log.episodes.push(meta.clone());
        write_json(&self.ds.root.join(COMMIT_FILE), &log)?;
        crash_points::reached(CommitStage::CommitPointWritten);
        self.finished = true;
        self.ds.log = log;
        store_ends(&mut self.ds.ends_array, &self.ds.log.episode_ends)?;
        crash_points::reached(CommitStage::EndsWritten);
        remove_if_exists(&self.ds.root.join(WAL_FILE))?;
        crash_points::reached(CommitStage::LogRemoved);
        let p = self.ds.root.join(OPEN_FILE);
        std::fs::remove_file(&p).map_err(ioerr(&p))?;
        if meta.drop_events > 0 || meta.late_frames > 0 {
            tracing::info!(
                episode = meta.index,
                late = meta.late_frames,
                drop_events = meta.drop_events,
                dropped = meta.dropped_frames,
                "episode committed with timing problems"
            );
        }
        Ok(meta)
    }

    /// Drops the episode: nothing of it stays on disk. Returns the number of frames discarded.
    pub fn discard(mut self) -> Result<u64> {
        self.finished = true;
        self.ds.rollback()?;
        Ok(self.frames)
    }
}

impl Drop for EpisodeWriter<'_> {
    fn drop(&mut self) {
        if !self.finished {
            tracing::warn!(
                frames = self.frames,
                "episode neither committed nor discarded: discarding it"
            );
            if let Err(e) = self.ds.rollback() {
                tracing::warn!("discarding the episode failed ({e}); the next open will drop it");
            }
        }
    }
}
