//! Read-only consistency check of a dataset on disk.

use std::path::Path;
use std::sync::Arc;

use zarrs::array::{data_type, Array, ArrayBytes, DataType};

use crate::dataset::{
    all_arrays, bookkeeping, read_json, read_spec, span, zarr_path, CommitLog, OpenMarker,
    COMMIT_FILE, OPEN_FILE,
};
use crate::spec::{DatasetSpec, Dtype, TIMESTAMP_KEY};
use crate::store::AtomicStore;
use crate::wal::{count_frames, WAL_FILE, WAL_RECOVERING};

/// One thing wrong with a dataset.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Problem {
    /// The root group, its spec or the commit log cannot be read.
    #[error("not a readable fingereye dataset: {0}")]
    NotADataset(String),
    /// An array of the spec (or `meta/episode_ends`) is missing or unreadable.
    #[error("missing array {key}: {reason}")]
    MissingArray {
        /// Zarr path (`data/...` or `meta/episode_ends`).
        key: String,
        /// What opening it said.
        reason: String,
    },
    /// An array's dtype or per-frame shape disagrees with the spec.
    #[error("array {key} does not match the spec: {detail}")]
    ArrayMismatch {
        /// Zarr path.
        key: String,
        /// What differs.
        detail: String,
    },
    /// A chunk inside the committed frames is absent.
    #[error("array {key}: chunk {chunk} (frames {first}..{last}) is missing")]
    MissingChunk {
        /// Zarr path.
        key: String,
        /// Chunk index along the frame axis.
        chunk: u64,
        /// First frame of the chunk.
        first: u64,
        /// One past its last frame.
        last: u64,
    },
    /// A chunk inside the committed frames does not decode (truncated or corrupt file).
    #[error("array {key}: chunk {chunk} (frames {first}..{last}) is corrupt: {error}")]
    CorruptChunk {
        /// Zarr path.
        key: String,
        /// Chunk index along the frame axis.
        chunk: u64,
        /// First frame of the chunk.
        first: u64,
        /// One past its last frame.
        last: u64,
        /// Decoder error.
        error: String,
    },
    /// `episode_ends` is not strictly increasing (or starts at 0 or below).
    #[error("meta/episode_ends[{index}] = {value} does not increase on the previous end {prev}")]
    NonIncreasingEpisodeEnds {
        /// Index into `episode_ends`.
        index: usize,
        /// Previous end (0 before the first).
        prev: i64,
        /// Offending end.
        value: i64,
    },
    /// The last episode end lies beyond an array's length.
    #[error("meta/episode_ends ends at frame {end} but array {key} has only {len} frames")]
    EpisodeEndsOverrun {
        /// Zarr path.
        key: String,
        /// Its length.
        len: u64,
        /// Last episode end.
        end: u64,
    },
    /// The arrays do not all have the same number of frames.
    #[error("arrays have mismatched lengths: {}", .lengths.iter().map(|(k, n)| format!("{k}={n}")).collect::<Vec<_>>().join(", "))]
    LengthMismatch {
        /// (zarr path, frames) of every array.
        lengths: Vec<(String, u64)>,
    },
    /// `meta/episode_ends` and `meta/fingereye/commit.json` disagree.
    #[error(
        "meta/episode_ends {stored:?} disagrees with meta/fingereye/commit.json {committed:?}"
    )]
    EndsDisagree {
        /// In the zarr array.
        stored: Vec<i64>,
        /// In the commit log.
        committed: Vec<u64>,
    },
    /// Timestamps within an episode do not increase strictly.
    #[error("episode {episode}: timestamp_ns at frame {frame} is {value}, not after the previous {prev}")]
    NonMonotonicTimestamp {
        /// Episode index.
        episode: usize,
        /// Global frame index.
        frame: u64,
        /// Previous timestamp.
        prev: i64,
        /// Offending timestamp.
        value: i64,
    },
}

/// Result of [`validate`].
#[derive(Debug, Clone, Default)]
pub struct ValidationReport {
    /// Problems found (empty: valid).
    pub problems: Vec<Problem>,
    /// Notes that are not problems (e.g. an open episode that the next open will drop).
    pub notes: Vec<String>,
    /// Committed frames (by `meta/episode_ends`).
    pub frames: u64,
    /// Committed episodes.
    pub episodes: usize,
    /// Chunks decoded.
    pub chunks_checked: u64,
}

impl ValidationReport {
    /// No problems.
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }
}

impl std::fmt::Display for ValidationReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} episodes, {} frames, {} chunks decoded: {}",
            self.episodes,
            self.frames,
            self.chunks_checked,
            if self.is_ok() {
                "valid".to_string()
            } else {
                format!("{} problems", self.problems.len())
            }
        )?;
        for p in &self.problems {
            writeln!(f, "  problem: {p}")?;
        }
        for n in &self.notes {
            writeln!(f, "  note: {n}")?;
        }
        Ok(())
    }
}

fn zarr_dtype(d: Dtype) -> DataType {
    match d {
        Dtype::U8 => data_type::uint8(),
        Dtype::U16 => data_type::uint16(),
        Dtype::I64 => data_type::int64(),
        Dtype::F32 => data_type::float32(),
        Dtype::F64 => data_type::float64(),
    }
}

/// Checks the dataset at `path` without changing it: spec, commit log, every array's presence, type and
/// length, `episode_ends`, every chunk inside the committed frames, and timestamp monotonicity.
pub fn validate(path: impl AsRef<Path>) -> ValidationReport {
    let root = path.as_ref();
    let mut r = ValidationReport::default();
    let store = match AtomicStore::new(root) {
        Ok(s) => Arc::new(s),
        Err(e) => {
            r.problems.push(Problem::NotADataset(e.to_string()));
            return r;
        }
    };
    let spec = match read_spec(&store, root) {
        Ok(s) => s,
        Err(e) => {
            r.problems.push(Problem::NotADataset(e.to_string()));
            return r;
        }
    };
    let log = read_commit_log(root, &mut r);
    let marker = read_json::<OpenMarker>(&bookkeeping(root, OPEN_FILE))
        .ok()
        .flatten();
    if let Some(m) = &marker {
        note_open_episode(root, &spec, log.as_ref(), m, &mut r);
    }
    let stored = read_episode_ends(&store, &mut r);
    let ends = reconcile_ends(stored, log.as_ref(), marker.is_some(), &mut r);
    let end = ends.last().copied().unwrap_or(0).max(0) as u64;
    r.frames = end;
    r.episodes = ends.len();
    let (lengths, timestamps) = check_arrays(&store, &spec, end, &mut r);
    check_lengths_agree(lengths, log.as_ref(), marker.as_ref(), &mut r);
    if let Some(ts) = timestamps {
        check_timestamps(&ends, &ts, &mut r);
    }
    r
}

/// The commit log, or `None` with the problem recorded.
fn read_commit_log(root: &Path, r: &mut ValidationReport) -> Option<CommitLog> {
    match read_json(&bookkeeping(root, COMMIT_FILE)) {
        Ok(Some(l)) => Some(l),
        Ok(None) => {
            r.problems
                .push(Problem::NotADataset(format!("{COMMIT_FILE} is missing")));
            None
        }
        Err(e) => {
            r.problems.push(Problem::NotADataset(e.to_string()));
            None
        }
    }
}

/// A note on the episode a recorder left open: what recovery (or the next open) will do with it.
fn note_open_episode(
    root: &Path,
    spec: &DatasetSpec,
    log: Option<&CommitLog>,
    m: &OpenMarker,
    r: &mut ValidationReport,
) {
    let slots = all_arrays(spec);
    let logged = [WAL_RECOVERING, WAL_FILE]
        .iter()
        .find_map(|f| count_frames(&bookkeeping(root, f), &slots).ok().flatten());
    let committed_end = log.map(CommitLog::end).unwrap_or(0);
    r.notes.push(match logged {
        Some((start, n)) if start == committed_end && n > 0 => format!(
            "an episode starting at frame {start} was left open by a recorder that died; its log holds {n} complete frames, which `fingereye dataset recover` (or the next open) commits as an episode marked ended_by \"recovered\" (`--discard` drops them)"
        ),
        _ => format!(
            "an episode starting at frame {} was left open ({} frames appended, none logged); the next open drops it",
            m.start, m.frames_appended
        ),
    });
}

/// `meta/episode_ends` as stored (empty, with the problem recorded, when it cannot be read), each end
/// checked to increase on the one before.
fn read_episode_ends(store: &Arc<AtomicStore>, r: &mut ValidationReport) -> Vec<i64> {
    let mut ends: Vec<i64> = Vec::new();
    match Array::open(store.clone(), "/meta/episode_ends") {
        Err(e) => r.problems.push(Problem::MissingArray {
            key: "meta/episode_ends".into(),
            reason: e.to_string(),
        }),
        Ok(a) => {
            let n = a.shape().first().copied().unwrap_or(0);
            if a.shape().len() != 1 || a.data_type() != &data_type::int64() {
                r.problems.push(Problem::ArrayMismatch {
                    key: "meta/episode_ends".into(),
                    detail: "must be a 1-D int64 array".into(),
                });
            } else {
                match a.retrieve_array_subset::<Vec<i64>>(&span(0, n)) {
                    Ok(v) => ends = v,
                    Err(e) => r.problems.push(Problem::CorruptChunk {
                        key: "meta/episode_ends".into(),
                        chunk: 0,
                        first: 0,
                        last: n,
                        error: e.to_string(),
                    }),
                }
            }
        }
    }
    let mut prev = 0i64;
    for (i, &e) in ends.iter().enumerate() {
        if e <= prev {
            r.problems.push(Problem::NonIncreasingEpisodeEnds {
                index: i,
                prev,
                value: e,
            });
        }
        prev = prev.max(e);
    }
    ends
}

/// The episode ends the dataset will have: the stored ones, or the commit log's when a commit was
/// interrupted after its commit point (a note); any other disagreement is a problem.
fn reconcile_ends(
    ends: Vec<i64>,
    log: Option<&CommitLog>,
    left_open: bool,
    r: &mut ValidationReport,
) -> Vec<i64> {
    let Some(log) = log else {
        return ends;
    };
    let want: Vec<i64> = log.episode_ends.iter().map(|&e| e as i64).collect();
    if want == ends {
        return ends;
    }
    // A commit interrupted after its commit point, before meta/episode_ends was rewritten: the log
    // has one more episode, which the next open writes into episode_ends.
    let one_more = want.len() == ends.len() + 1 && want.starts_with(&ends);
    if left_open && one_more {
        r.notes.push(format!(
            "a commit was interrupted after its commit point: meta/fingereye/commit.json has episode {} (ending at frame {}), which meta/episode_ends does not list yet; the next open adds it",
            ends.len(),
            want[want.len() - 1]
        ));
        return want;
    }
    r.problems.push(Problem::EndsDisagree {
        stored: ends.clone(),
        committed: log.episode_ends.clone(),
    });
    ends
}

/// Every array of the spec: present, of the spec's type and shape, long enough for `end` frames, every
/// chunk below `end` present and decodable. Returns each array's length and the timestamps (up to `end`).
fn check_arrays(
    store: &Arc<AtomicStore>,
    spec: &DatasetSpec,
    end: u64,
    r: &mut ValidationReport,
) -> (Vec<(String, u64)>, Option<Vec<i64>>) {
    let mut lengths = Vec::new();
    let mut timestamps: Option<Vec<i64>> = None;
    for a in all_arrays(spec) {
        let key = format!("data/{}", a.key);
        let array = match Array::open(store.clone(), &zarr_path(&a.key)) {
            Ok(x) => x,
            Err(e) => {
                r.problems.push(Problem::MissingArray {
                    key,
                    reason: e.to_string(),
                });
                continue;
            }
        };
        let shape = array.shape().to_vec();
        if shape.len() != a.shape.len() + 1
            || shape[1..] != a.shape[..]
            || array.data_type() != &zarr_dtype(a.dtype)
        {
            r.problems.push(Problem::ArrayMismatch {
                key,
                detail: format!(
                    "stored shape {shape:?} / {}, spec [frames, {:?}] / {}",
                    array.data_type(),
                    a.shape,
                    a.dtype.name()
                ),
            });
            continue;
        }
        let len = shape[0];
        lengths.push((key.clone(), len));
        if len < end {
            r.problems.push(Problem::EpisodeEndsOverrun {
                key: key.clone(),
                len,
                end,
            });
        }
        let upto = len.min(end);
        let cf = array
            .chunk_shape(&vec![0; shape.len()])
            .map(|c| c[0].get())
            .unwrap_or(a.chunk_frames);
        check_chunks(&array, &key, len, upto, cf, r);
        if a.key == TIMESTAMP_KEY {
            timestamps = array.retrieve_array_subset::<Vec<i64>>(&span(0, upto)).ok();
        }
    }
    (lengths, timestamps)
}

/// Each chunk of `cf` frames of `array` (of `len` frames) that holds frames below `upto`.
fn check_chunks(
    array: &Array<AtomicStore>,
    key: &str,
    len: u64,
    upto: u64,
    cf: u64,
    r: &mut ValidationReport,
) {
    let dims = array.shape().len();
    for c in 0..upto.div_ceil(cf) {
        let mut idx = vec![0u64; dims];
        idx[0] = c;
        let (first, last) = (c * cf, ((c + 1) * cf).min(len));
        match array.retrieve_chunk_if_exists::<ArrayBytes<'static>>(&idx) {
            Ok(Some(_)) => r.chunks_checked += 1,
            Ok(None) => r.problems.push(Problem::MissingChunk {
                key: key.to_owned(),
                chunk: c,
                first,
                last,
            }),
            Err(e) => r.problems.push(Problem::CorruptChunk {
                key: key.to_owned(),
                chunk: c,
                first,
                last,
                error: e.to_string(),
            }),
        }
    }
}

/// All arrays must have one length, unless a commit died while storing them (a note: the next open
/// restores the committed length).
fn check_lengths_agree(
    lengths: Vec<(String, u64)>,
    log: Option<&CommitLog>,
    marker: Option<&OpenMarker>,
    r: &mut ValidationReport,
) {
    if !lengths.windows(2).any(|w| w[0].1 != w[1].1) {
        return;
    }
    // A recorder that died inside a commit's metadata renames: some arrays already have the new
    // episode's length, the others the committed one, and the commit log is the old one. The next
    // open settles it (the log is the commit point); it is not corruption.
    let committed_end = log.map(CommitLog::end).unwrap_or(0);
    let interrupted = marker.is_some_and(|m| {
        let longer: std::collections::BTreeSet<u64> = lengths
            .iter()
            .map(|(_, n)| *n)
            .filter(|&n| n != committed_end)
            .collect();
        m.start == committed_end && longer.len() == 1 && longer.iter().all(|&n| n > committed_end)
    });
    if interrupted {
        r.notes.push(format!(
            "a commit was interrupted while the arrays' lengths were being stored ({}); meta/fingereye/commit.json still ends at frame {committed_end}, which the next open restores",
            lengths
                .iter()
                .filter(|(_, n)| *n != committed_end)
                .map(|(k, n)| format!("{k}={n}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    } else {
        r.problems.push(Problem::LengthMismatch { lengths });
    }
}

/// Timestamps must increase strictly within each episode (the first non-increasing one is reported).
fn check_timestamps(ends: &[i64], ts: &[i64], r: &mut ValidationReport) {
    let mut start = 0u64;
    for (ep, &e) in ends.iter().enumerate() {
        let e = (e.max(0) as u64).min(ts.len() as u64);
        for f in (start + 1)..e {
            let (p, v) = (ts[f as usize - 1], ts[f as usize]);
            if v <= p {
                r.problems.push(Problem::NonMonotonicTimestamp {
                    episode: ep,
                    frame: f,
                    prev: p,
                    value: v,
                });
                break;
            }
        }
        start = start.max(e);
    }
}
