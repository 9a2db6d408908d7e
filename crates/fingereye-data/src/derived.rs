//! Derived arrays: per-frame values computed from a dataset's committed frames after recording (the
//! backbone summaries `obs/<camera>/summary` of the summary cache), stored beside the recorded arrays at
//! `data/<key>` but not part of the spec, so the recorder never writes them.
//!
//! A derived array is filled row by row from frame 0, resumably: its stored shape `[rows, ...]` is the
//! commit point (rows below it are complete and durable), just like the recorded arrays' shapes.
//! [`DerivedWriter::append`] writes the chunks of the new rows (every file atomically, temp + rename; a
//! chunk holding committed rows is fsynced before it replaces the old one), fsyncs the new files, and only
//! then stores the grown shape. A process killed at any moment leaves the committed rows intact; the next
//! [`Dataset::open_derived`] removes leftovers beyond them and continues at `rows`. When episodes are
//! recorded later, the array simply has fewer rows than the dataset has frames until it is resumed.

use std::ops::Range;
use std::path::PathBuf;
use std::sync::Arc;

use serde_json::{Map, Value};
use zarrs::array::codec::ZstdCodec;
use zarrs::array::{data_type, Array, ArrayBuilder, DataType};
use zarrs::group::GroupBuilder;

use crate::dataset::{
    remove_tail, remove_tmp_files, write_opts, zarr_path, zerr, DataError, Dataset, Result,
    ZSTD_LEVEL,
};
use crate::spec::{ArraySpec, Dtype};
use crate::store::AtomicStore;
use crate::values::{ArrayData, Values};

/// Array attribute present (with the source array's key, or `null`) on every derived array.
pub const DERIVED_FROM_ATTR: &str = "derived_from";

/// Shape, type and identifying attributes of a derived array.
#[derive(Debug, Clone, PartialEq)]
pub struct DerivedSpec {
    /// Path below `data/`, e.g. `obs/tip_index/summary`.
    pub key: String,
    /// Element type.
    pub dtype: Dtype,
    /// Per-row shape (e.g. `[1280]`).
    pub shape: Vec<u64>,
    /// Rows per chunk.
    pub chunk_rows: u64,
    /// The recorded array it is computed from (stored as [`DERIVED_FROM_ATTR`]).
    pub derived_from: Option<String>,
    /// Further attributes stored on creation (e.g. `backbone_sha256`).
    pub attrs: Map<String, Value>,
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

fn dtype_of(d: &DataType) -> Option<Dtype> {
    [Dtype::U8, Dtype::U16, Dtype::I64, Dtype::F32, Dtype::F64]
        .into_iter()
        .find(|t| &zarr_dtype(*t) == d)
}

/// An open derived array: append rows in order; each [`append`](DerivedWriter::append) is a commit.
pub struct DerivedWriter {
    array: Array<AtomicStore>,
    store: Arc<AtomicStore>,
    key: String,
    dtype: Dtype,
    row_shape: Vec<u64>,
    rows: u64,
    target: u64,
}

impl std::fmt::Debug for DerivedWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DerivedWriter")
            .field("key", &self.key)
            .field("rows", &self.rows)
            .field("target", &self.target)
            .finish()
    }
}

impl Dataset {
    fn derived_meta_path(&self, key: &str) -> PathBuf {
        self.path().join("data").join(key).join("zarr.json")
    }

    fn check_derived_key(&self, key: &str) -> Result<()> {
        if self.array_keys().contains(&key) {
            return Err(DataError::Derived(format!(
                "data/{key} is a recorded array of the spec, not a derived one"
            )));
        }
        let bad = key.is_empty()
            || key.starts_with('/')
            || key.ends_with('/')
            || key
                .split('/')
                .any(|s| s.is_empty() || s == "." || s == ".." || s == "c");
        if bad {
            return Err(DataError::Derived(format!("invalid key {key:?}")));
        }
        if let Some(k) = self
            .array_keys()
            .into_iter()
            .find(|k| key.starts_with(&format!("{k}/")) || k.starts_with(&format!("{key}/")))
        {
            return Err(DataError::Derived(format!(
                "data/{key} would collide with the recorded array data/{k}"
            )));
        }
        Ok(())
    }

    /// Attributes of array `data/<key>` (recorded or derived).
    pub fn array_attributes(&self, key: &str) -> Result<Map<String, Value>> {
        if !self.derived_meta_path(key).is_file() {
            return Err(DataError::NoSuchArray(key.into()));
        }
        let a = Array::open(self.store().clone(), &zarr_path(key))
            .map_err(zerr(format!("opening data/{key}")))?;
        Ok(a.attributes().clone())
    }

    /// Keys of the derived arrays present (arrays below `data/` not in the spec), sorted.
    pub fn derived_keys(&self) -> Vec<String> {
        let data = self.path().join("data");
        let recorded = self.array_keys();
        let mut out = Vec::new();
        let mut stack = vec![PathBuf::new()];
        while let Some(rel) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(data.join(&rel)) else {
                continue;
            };
            for e in entries.flatten() {
                if !e.path().is_dir() {
                    continue;
                }
                let sub = rel.join(e.file_name());
                let key = sub.to_string_lossy().replace('\\', "/");
                if recorded.contains(&key.as_str()) {
                    continue;
                }
                if e.path().join("zarr.json").is_file() && is_array_meta(&e.path()) {
                    out.push(key);
                } else {
                    stack.push(sub);
                }
            }
        }
        out.sort();
        out
    }

    /// Complete rows of derived array `key`, or `None` when it does not exist.
    pub fn derived_rows(&self, key: &str) -> Result<Option<u64>> {
        self.check_derived_key(key)?;
        if !self.derived_meta_path(key).is_file() {
            return Ok(None);
        }
        let a = Array::open(self.store().clone(), &zarr_path(key))
            .map_err(zerr(format!("opening data/{key}")))?;
        Ok(a.shape().first().copied())
    }

    /// Opens derived array `spec.key` for appending, creating it (empty, with `spec`'s attributes) when it
    /// does not exist. An existing array must have `spec`'s dtype and row shape; its attributes are kept
    /// as stored (compare them, e.g. a backbone hash, with [`DerivedWriter::attributes`] and start over
    /// with [`Dataset::remove_derived`] when they differ). Leftovers of a killed run beyond its committed
    /// rows are removed.
    pub fn open_derived(&self, spec: &DerivedSpec) -> Result<DerivedWriter> {
        if self.is_read_only() {
            return Err(DataError::ReadOnly);
        }
        self.check_derived_key(&spec.key)?;
        let key = spec.key.as_str();
        if spec.chunk_rows == 0 || spec.shape.contains(&0) {
            return Err(DataError::Derived(format!(
                "data/{key}: chunk rows and row shape {:?} must be positive",
                spec.shape
            )));
        }
        let store = self.store().clone();
        let ctx = || format!("opening derived array data/{key}");
        let array = if self.derived_meta_path(key).is_file() {
            let a = Array::open(store.clone(), &zarr_path(key)).map_err(zerr(ctx()))?;
            let shape = a.shape().to_vec();
            let dtype = dtype_of(a.data_type());
            if shape.len() != spec.shape.len() + 1
                || shape[1..] != spec.shape[..]
                || dtype != Some(spec.dtype)
            {
                return Err(DataError::Derived(format!(
                    "data/{key} is stored as {shape:?} {}, asked for [rows, {:?}] {}",
                    a.data_type(),
                    spec.shape,
                    spec.dtype.name()
                )));
            }
            let chunk_rows = a
                .chunk_shape(&vec![0; shape.len()])
                .map(|c| c[0].get())
                .map_err(zerr(ctx()))?;
            let tail = ArraySpec {
                key: key.to_string(),
                dtype: spec.dtype,
                shape: spec.shape.clone(),
                names: Vec::new(),
                unit: String::new(),
                chunk_frames: chunk_rows,
            };
            let (removed, _) = remove_tail(self.path(), &tail, shape[0])?;
            removed_note(key, removed);
            a
        } else {
            // Groups above the array (those of recorded arrays already exist).
            let segs: Vec<&str> = key.split('/').collect();
            for n in 1..segs.len() {
                let g = format!("/data/{}", segs[..n].join("/"));
                let meta = self.path().join(&g[1..]).join("zarr.json");
                if !meta.is_file() {
                    GroupBuilder::new()
                        .build(store.clone(), &g)
                        .map_err(zerr(ctx()))?
                        .store_metadata()
                        .map_err(zerr(ctx()))?;
                }
            }
            let dir = self.path().join("data").join(key);
            if dir.exists() {
                // A crash between mkdir and the first metadata write, or foreign files.
                let removed = remove_tmp_files(&dir)?;
                removed_note(key, removed);
            }
            let mut shape = vec![0];
            shape.extend(&spec.shape);
            let mut chunks = vec![spec.chunk_rows];
            chunks.extend(&spec.shape);
            let mut b = match spec.dtype {
                Dtype::U8 => ArrayBuilder::new(shape, chunks, data_type::uint8(), 0u8),
                Dtype::U16 => ArrayBuilder::new(shape, chunks, data_type::uint16(), 0u16),
                Dtype::I64 => ArrayBuilder::new(shape, chunks, data_type::int64(), 0i64),
                Dtype::F32 => ArrayBuilder::new(shape, chunks, data_type::float32(), 0.0f32),
                Dtype::F64 => ArrayBuilder::new(shape, chunks, data_type::float64(), 0.0f64),
            };
            let mut attrs = spec.attrs.clone();
            attrs.insert(
                DERIVED_FROM_ATTR.into(),
                spec.derived_from.clone().map_or(Value::Null, Value::String),
            );
            b.bytes_to_bytes_codecs(vec![Arc::new(ZstdCodec::new(ZSTD_LEVEL, true))])
                .attributes(attrs);
            let a = b
                .build(store.clone(), &zarr_path(key))
                .map_err(zerr(ctx()))?;
            a.store_metadata().map_err(zerr(ctx()))?;
            store.sync_pending().map_err(zerr(ctx()))?;
            a
        };
        let rows = array.shape()[0];
        let target = self.num_frames();
        if rows > target {
            return Err(DataError::Corrupt(format!(
                "derived array data/{key} has {rows} rows but the dataset has {target} frames"
            )));
        }
        Ok(DerivedWriter {
            array,
            store,
            key: key.to_string(),
            dtype: spec.dtype,
            row_shape: spec.shape.clone(),
            rows,
            target,
        })
    }

    /// Deletes derived array `key` (refuses recorded arrays). Absent arrays are fine.
    pub fn remove_derived(&self, key: &str) -> Result<()> {
        if self.is_read_only() {
            return Err(DataError::ReadOnly);
        }
        self.check_derived_key(key)?;
        let dir = self.path().join("data").join(key);
        let meta = dir.join("zarr.json");
        // Metadata first: without it the folder is no array, so a crash mid-way leaves no half array.
        match std::fs::remove_file(&meta) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(DataError::Io {
                    path: meta,
                    source: e,
                })
            }
        }
        match std::fs::remove_dir_all(&dir) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(DataError::Io {
                path: dir,
                source: e,
            }),
        }
    }

    /// Reads rows `rows` of derived array `key` (only complete rows can be read).
    pub fn read_derived(&self, key: &str, rows: Range<u64>) -> Result<ArrayData> {
        if !self.derived_meta_path(key).is_file() || self.array_keys().contains(&key) {
            return Err(DataError::NoSuchArray(key.into()));
        }
        let a = Array::open(self.store().clone(), &zarr_path(key))
            .map_err(zerr(format!("opening data/{key}")))?;
        let shape = a.shape().to_vec();
        let n = shape.first().copied().unwrap_or(0);
        if rows.start > rows.end || rows.end > n {
            return Err(DataError::OutOfRange {
                start: rows.start,
                end: rows.end,
                frames: n,
            });
        }
        let dtype = dtype_of(a.data_type()).ok_or_else(|| {
            DataError::Derived(format!("data/{key} has unsupported type {}", a.data_type()))
        })?;
        let mut ranges = vec![rows.clone()];
        ranges.extend(shape[1..].iter().map(|&d| 0..d));
        let ctx = || format!("reading data/{key} rows {}..{}", rows.start, rows.end);
        let values = match dtype {
            Dtype::U8 => Values::U8(a.retrieve_array_subset(&ranges).map_err(zerr(ctx()))?),
            Dtype::U16 => Values::U16(a.retrieve_array_subset(&ranges).map_err(zerr(ctx()))?),
            Dtype::I64 => Values::I64(a.retrieve_array_subset(&ranges).map_err(zerr(ctx()))?),
            Dtype::F32 => Values::F32(a.retrieve_array_subset(&ranges).map_err(zerr(ctx()))?),
            Dtype::F64 => Values::F64(a.retrieve_array_subset(&ranges).map_err(zerr(ctx()))?),
        };
        let mut out_shape = vec![rows.end - rows.start];
        out_shape.extend(&shape[1..]);
        Ok(ArrayData {
            shape: out_shape,
            values,
        })
    }
}

fn is_array_meta(dir: &std::path::Path) -> bool {
    std::fs::read(dir.join("zarr.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
        .is_some_and(|v| v.get("node_type").and_then(Value::as_str) == Some("array"))
}

fn removed_note(key: &str, removed: u64) {
    if removed > 0 {
        tracing::info!(
            key,
            removed,
            "removed leftovers of an interrupted run beyond the committed rows"
        );
    }
}

impl DerivedWriter {
    /// The array's key below `data/`.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Committed (complete) rows.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The dataset's committed frames when the writer was opened: rows can be appended up to here.
    pub fn target_rows(&self) -> u64 {
        self.target
    }

    /// The array's stored attributes.
    pub fn attributes(&self) -> &Map<String, Value> {
        self.array.attributes()
    }

    /// Elements per row.
    pub fn row_len(&self) -> u64 {
        self.row_shape.iter().product()
    }

    /// Appends and commits whole rows (`values.len()` a multiple of [`row_len`](Self::row_len)): when it
    /// returns, they are durable and visible; if the process dies inside, the committed rows before them
    /// are untouched. Returns the committed rows after the append.
    pub fn append(&mut self, values: &Values) -> Result<u64> {
        let key = &self.key;
        if values.dtype() != self.dtype {
            return Err(DataError::DtypeMismatch {
                key: key.clone(),
                expected: self.dtype,
                got: values.dtype(),
            });
        }
        let row_len = self.row_len();
        if !(values.len() as u64).is_multiple_of(row_len) {
            return Err(DataError::LengthMismatch {
                key: key.clone(),
                expected: row_len,
                shape: self.row_shape.clone(),
                got: values.len(),
            });
        }
        let n = values.len() as u64 / row_len;
        if n == 0 {
            return Ok(self.rows);
        }
        let (from, to) = (self.rows, self.rows + n);
        if to > self.target {
            return Err(DataError::OutOfRange {
                start: from,
                end: to,
                frames: self.target,
            });
        }
        let ctx = || format!("writing data/{key} rows {from}..{to}");
        let mut shape = self.array.shape().to_vec();
        shape[0] = to;
        self.array.set_shape(shape.clone()).map_err(zerr(ctx()))?;
        let ranges: Vec<Range<u64>> = std::iter::once(from..to)
            .chain(self.row_shape.iter().map(|&d| 0..d))
            .collect();
        let opts = write_opts();
        let a = &self.array;
        let r = match values {
            Values::U8(v) => a.store_array_subset_opt(&ranges, &v[..], &opts),
            Values::U16(v) => a.store_array_subset_opt(&ranges, &v[..], &opts),
            Values::I64(v) => a.store_array_subset_opt(&ranges, &v[..], &opts),
            Values::F32(v) => a.store_array_subset_opt(&ranges, &v[..], &opts),
            Values::F64(v) => a.store_array_subset_opt(&ranges, &v[..], &opts),
        };
        if let Err(e) = r {
            shape[0] = from;
            let _ = self.array.set_shape(shape);
            return Err(zerr(ctx())(e));
        }
        self.store.sync_pending().map_err(zerr(ctx()))?;
        // The commit point: the grown shape (zarr.json replaced atomically, fsynced before the rename).
        self.array.store_metadata().map_err(zerr(ctx()))?;
        self.rows = to;
        Ok(to)
    }
}
