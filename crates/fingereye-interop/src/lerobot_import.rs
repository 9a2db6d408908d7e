//! Import of a LeRobot v3.0 dataset (parquet data, MP4 or image cameras) into our zarr layout, so that a
//! LeRobot user can train and diagnose fingereye's policies on data they already have.
//!
//! A dataset that [`export_lerobot`](crate::lerobot::export_lerobot) wrote carries our spec in
//! `meta/info.json` (`fingereye.spec`, `fingereye.keys`): it comes back with its own keys, dtypes,
//! units, names and camera calibrations, bit for bit but for the cameras of an MP4 export (lossy: the
//! codec's error). Any other LeRobot dataset is mapped by name: `action` → `action`,
//! `observation.state` → `obs/proprio`, `observation.images.<cam>` → camera `<cam>` (`obs/<cam>/rgb`,
//! role `wrist` when its name says so, else `other`; nominal intrinsics: LeRobot stores none), `observation.a.b` → `obs/a/b`. LeRobot's
//! bookkeeping columns (`timestamp`, `frame_index`, `episode_index`, `index`, `task_index`) are not
//! arrays of ours; frame times come from a `timestamp_ns` feature when there is one, else from
//! `index / fps`.
//!
//! Video frames are decoded by the `ffmpeg` executable (raw RGB24 on a pipe), one decoder per video file,
//! read forward; an episode's frames start at `round(from_timestamp · fps)` within its file.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use arrow_array::types::{
    ArrowPrimitiveType, Float32Type, Float64Type, Int16Type, Int32Type, Int64Type, Int8Type,
    UInt16Type, UInt32Type, UInt8Type,
};
use arrow_array::{
    Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Float64Array, Int32Array,
    Int64Array, LargeBinaryArray, ListArray, PrimitiveArray, RecordBatch, StringArray, StructArray,
};
use fingereye_data::{
    ArraySpec, CameraModel, CameraRole, CameraSpec, Dataset, DatasetSpec, Dtype, Frame, Values,
    FORMAT_VERSION,
};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;

use crate::reference::ImportReport;
use crate::{fresh_dir, io_err, source_err, source_part, InteropError};

/// LeRobot's bookkeeping columns, which are not arrays of ours.
const BOOKKEEPING: [&str; 5] = [
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
];

/// Our recorded clock as a LeRobot feature (written by the export).
const TIMESTAMP_NS: &str = "timestamp_ns";

/// Options of [`import_lerobot`].
#[derive(Debug, Clone)]
pub struct LeRobotImportOptions {
    /// The ffmpeg executable (for video features).
    pub ffmpeg: PathBuf,
    /// Task name for the spec (default: the dataset's first task).
    pub task: Option<String>,
}

impl Default for LeRobotImportOptions {
    fn default() -> Self {
        Self {
            ffmpeg: PathBuf::from("ffmpeg"),
            task: None,
        }
    }
}

/// One imported array: where its values come from.
#[derive(Debug, Clone)]
struct Source {
    feature: String,
    spec: ArraySpec,
    kind: SourceKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SourceKind {
    Numeric,
    Image,
    Video,
}

/// An episode as `meta/episodes` lists it.
#[derive(Debug, Clone)]
struct EpisodeRow {
    index: i64,
    length: u64,
    data_file: (i64, i64),
    /// Per video feature: (chunk, file, from_timestamp).
    videos: BTreeMap<String, (i64, i64, f64)>,
}

fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, InteropError> {
    let file = std::fs::File::open(path).map_err(io_err(path))?;
    let perr = |e: parquet::errors::ParquetError| InteropError::Parquet {
        path: path.to_path_buf(),
        source: Box::new(e),
    };
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(perr)?
        .build()
        .map_err(perr)?;
    reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| InteropError::Parquet {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
}

/// Expands LeRobot's path template (`{chunk_index:03d}`, `{file_index:03d}`, `{video_key}`).
fn expand(template: &str, video_key: &str, chunk: i64, file: i64) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let close = rest[open..]
            .find('}')
            .ok_or_else(|| format!("unclosed {{ in path template {template:?}"))?
            + open;
        let field = &rest[open + 1..close];
        let (name, format) = field.split_once(':').unwrap_or((field, ""));
        let width: usize = format
            .strip_prefix('0')
            .and_then(|f| f.strip_suffix('d'))
            .map_or(Ok(0), str::parse)
            .map_err(|_| format!("unsupported format {format:?} in path template {template:?}"))?;
        match name {
            "chunk_index" => out.push_str(&format!("{chunk:0width$}")),
            "file_index" => out.push_str(&format!("{file:0width$}")),
            "video_key" => out.push_str(video_key),
            other => {
                return Err(format!(
                    "unknown field {other:?} in path template {template:?}"
                ))
            }
        }
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

fn column<'a>(batch: &'a RecordBatch, name: &str) -> Option<&'a ArrayRef> {
    batch.schema().index_of(name).ok().map(|i| batch.column(i))
}

fn i64_at(col: &ArrayRef, row: usize) -> Option<i64> {
    if col.is_null(row) {
        return None;
    }
    let any = col.as_any();
    if let Some(a) = any.downcast_ref::<Int64Array>() {
        return Some(a.value(row));
    }
    if let Some(a) = any.downcast_ref::<Int32Array>() {
        return Some(i64::from(a.value(row)));
    }
    None
}

fn f64_at(col: &ArrayRef, row: usize) -> Option<f64> {
    if col.is_null(row) {
        return None;
    }
    let any = col.as_any();
    if let Some(a) = any.downcast_ref::<Float64Array>() {
        return Some(a.value(row));
    }
    if let Some(a) = any.downcast_ref::<Float32Array>() {
        return Some(f64::from(a.value(row)));
    }
    None
}

/// The episodes of `meta/episodes/*/*.parquet`, by episode index.
fn read_episodes(src: &Path, video_features: &[String]) -> Result<Vec<EpisodeRow>, InteropError> {
    let dir = src.join("meta").join("episodes");
    let mut files = Vec::new();
    for chunk in std::fs::read_dir(&dir).map_err(io_err(&dir))? {
        let chunk = chunk.map_err(io_err(&dir))?.path();
        if !chunk.is_dir() {
            continue;
        }
        for f in std::fs::read_dir(&chunk).map_err(io_err(&chunk))? {
            let f = f.map_err(io_err(&chunk))?.path();
            if f.extension().is_some_and(|e| e == "parquet") {
                files.push(f);
            }
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(source_err(src, "meta/episodes holds no parquet file"));
    }
    let mut rows = Vec::new();
    for f in &files {
        for batch in read_parquet(f)? {
            let need = |name: &str| {
                column(&batch, name).ok_or_else(|| {
                    source_err(src, format!("{} has no column {name:?}", f.display()))
                })
            };
            let (ep, len, dc, df) = (
                need("episode_index")?,
                need("length")?,
                need("data/chunk_index")?,
                need("data/file_index")?,
            );
            for r in 0..batch.num_rows() {
                let get = |c: &ArrayRef, what: &str| {
                    i64_at(c, r).ok_or_else(|| {
                        source_err(
                            src,
                            format!("{}: row {r} has no integer {what}", f.display()),
                        )
                    })
                };
                let mut videos = BTreeMap::new();
                for v in video_features {
                    let vc = need(&format!("videos/{v}/chunk_index"))?;
                    let vf = need(&format!("videos/{v}/file_index"))?;
                    let vt = need(&format!("videos/{v}/from_timestamp"))?;
                    let from = f64_at(vt, r).ok_or_else(|| {
                        source_err(
                            src,
                            format!("{}: row {r} has no from_timestamp of {v}", f.display()),
                        )
                    })?;
                    videos.insert(
                        v.clone(),
                        (get(vc, "video chunk")?, get(vf, "video file")?, from),
                    );
                }
                let length = get(len, "length")?;
                rows.push(EpisodeRow {
                    index: get(ep, "episode_index")?,
                    length: u64::try_from(length)
                        .map_err(|_| source_err(src, format!("episode length {length}")))?,
                    data_file: (get(dc, "data chunk")?, get(df, "data file")?),
                    videos,
                });
            }
        }
    }
    rows.sort_by_key(|r| r.index);
    Ok(rows)
}

fn dtype_of(name: &str) -> Option<Dtype> {
    Some(match name {
        "float32" => Dtype::F32,
        "float64" => Dtype::F64,
        "int64" | "int32" | "int16" | "int8" | "bool" => Dtype::I64,
        "uint8" => Dtype::U8,
        "uint16" => Dtype::U16,
        _ => return None,
    })
}

/// Component names of a LeRobot feature (`names` is a list, a dict of lists, or null).
fn names_of(v: &Value, len: u64) -> Vec<String> {
    let flat: Vec<String> = match v {
        Value::Array(a) => a
            .iter()
            .filter_map(|x| x.as_str().map(String::from))
            .collect(),
        Value::Object(m) => m
            .values()
            .filter_map(Value::as_array)
            .flatten()
            .filter_map(|x| x.as_str().map(String::from))
            .collect(),
        _ => Vec::new(),
    };
    if flat.len() as u64 == len {
        flat
    } else {
        Vec::new()
    }
}

/// Our key for a feature of a dataset we did not write.
fn key_of(feature: &str) -> String {
    match feature {
        "action" => "action".into(),
        "observation.state" => "obs/proprio".into(),
        _ => match feature.strip_prefix("observation.") {
            Some(rest) => format!("obs/{}", rest.replace('.', "/")),
            None => feature.replace('.', "/"),
        },
    }
}

/// A camera name of ours from the part of a feature name after `observation.images.`.
fn camera_name(feature: &str) -> String {
    feature
        .strip_prefix("observation.images.")
        .unwrap_or(feature)
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The spec and sources of a dataset we did not write, from its `info.json` features.
fn foreign_spec(
    src: &Path,
    info: &Value,
    fps: f64,
    task: String,
    notes: &mut Vec<String>,
    skipped: &mut Vec<(String, String)>,
) -> Result<(DatasetSpec, Vec<Source>), InteropError> {
    let features = info
        .get("features")
        .and_then(Value::as_object)
        .ok_or_else(|| source_err(src, "meta/info.json has no features"))?;
    let mut cameras = Vec::new();
    let mut sources = Vec::new();
    for (name, f) in features {
        if BOOKKEEPING.contains(&name.as_str()) || name == TIMESTAMP_NS {
            continue;
        }
        let dtype = f.get("dtype").and_then(Value::as_str).unwrap_or("");
        let shape: Vec<u64> = f
            .get("shape")
            .and_then(Value::as_array)
            .map(|s| s.iter().filter_map(Value::as_u64).collect())
            .unwrap_or_default();
        if dtype == "video" || dtype == "image" {
            let [h, w, 3] = shape[..] else {
                skipped.push((
                    name.clone(),
                    format!("{dtype} of shape {shape:?}, not [h, w, 3]"),
                ));
                continue;
            };
            let cam = camera_name(name);
            let (width, height) = (
                u32::try_from(w).map_err(|_| source_err(src, format!("{name}: width {w}")))?,
                u32::try_from(h).map_err(|_| source_err(src, format!("{name}: height {h}")))?,
            );
            // A wrist camera by its name (what the training presets look for); any other is `other`.
            let role = if cam.to_ascii_lowercase().contains("wrist") {
                CameraRole::Wrist
            } else {
                CameraRole::Other
            };
            cameras.push(CameraSpec {
                name: cam.clone(),
                role,
                module: None,
                camera: CameraModel {
                    width,
                    height,
                    fx: f64::from(width),
                    fy: f64::from(width),
                    cx: (f64::from(width) - 1.0) / 2.0,
                    cy: (f64::from(height) - 1.0) / 2.0,
                    distortion: [0.0; 5],
                },
            });
            notes.push(format!(
                "camera {cam} (role {role:?}): LeRobot stores no calibration; nominal intrinsics (fx = fy = width, centred, no distortion)"
            ));
            sources.push(Source {
                feature: name.clone(),
                spec: ArraySpec::rgb(fingereye_data::keys::rgb(&cam), h, w),
                kind: if dtype == "video" {
                    SourceKind::Video
                } else {
                    SourceKind::Image
                },
            });
            continue;
        }
        let Some(d) = dtype_of(dtype) else {
            skipped.push((name.clone(), format!("dtype {dtype:?} has no counterpart")));
            continue;
        };
        let len: u64 = shape.iter().product::<u64>().max(1);
        let mut spec = ArraySpec::vector(key_of(name), d, &[], "");
        spec.shape = vec![len];
        spec.names = names_of(f.get("names").unwrap_or(&Value::Null), len);
        spec.chunk_frames = 256;
        if dtype != crate::lerobot::dtype_name(d) {
            notes.push(format!(
                "{name}: {dtype} stored as {}",
                crate::lerobot::dtype_name(d)
            ));
        }
        sources.push(Source {
            feature: name.clone(),
            spec,
            kind: SourceKind::Numeric,
        });
    }
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task,
        robot: info
            .get("robot_type")
            .and_then(Value::as_str)
            .unwrap_or("unknown")
            .to_string(),
        record_rate_hz: fps,
        control_rate_hz: fps,
        software_version: format!(
            "fingereye {} (imported from LeRobot)",
            env!("CARGO_PKG_VERSION")
        ),
        cameras,
        arrays: sources.iter().map(|s| s.spec.clone()).collect(),
    };
    Ok((spec, sources))
}

/// The spec and sources of a dataset our export wrote (its `fingereye` block).
fn own_spec(
    src: &Path,
    info: &Value,
    block: &Value,
    notes: &mut Vec<String>,
) -> Result<(DatasetSpec, Vec<Source>), InteropError> {
    let spec: DatasetSpec = serde_json::from_value(block.get("spec").cloned().unwrap_or_default())
        .map_err(|e| source_part(src, "meta/info.json fingereye.spec", e))?;
    let keys = block
        .get("keys")
        .and_then(Value::as_object)
        .ok_or_else(|| source_err(src, "meta/info.json fingereye.keys is missing"))?;
    let features = info
        .get("features")
        .and_then(Value::as_object)
        .ok_or_else(|| source_err(src, "meta/info.json has no features"))?;
    let mut sources = Vec::new();
    for a in &spec.arrays {
        let Some((feature, _)) = keys
            .iter()
            .find(|(_, k)| k.as_str() == Some(a.key.as_str()))
        else {
            return Err(source_err(src, format!("no feature holds {}", a.key)));
        };
        let dtype = features
            .get(feature)
            .and_then(|f| f.get("dtype"))
            .and_then(Value::as_str)
            .unwrap_or("");
        let kind = match dtype {
            "video" => SourceKind::Video,
            "image" => SourceKind::Image,
            _ => SourceKind::Numeric,
        };
        sources.push(Source {
            feature: feature.clone(),
            spec: a.clone(),
            kind,
        });
    }
    notes.push("written by fingereye: keys, dtypes, names and calibrations from its spec".into());
    Ok((spec, sources))
}

/// A forward reader of one video file's RGB frames through ffmpeg.
struct VideoReader {
    path: PathBuf,
    child: Child,
    out: ChildStdout,
    /// The index of the next frame `read` returns.
    next: u64,
    frame_bytes: usize,
}

impl VideoReader {
    fn open(ffmpeg: &Path, path: &Path, w: u64, h: u64) -> Result<Self, InteropError> {
        let mut child = Command::new(ffmpeg)
            .args(["-v", "error", "-nostdin", "-i"])
            .arg(path)
            .args([
                "-f",
                "rawvideo",
                "-pix_fmt",
                "rgb24",
                "-vsync",
                "passthrough",
                "-",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(io_err(ffmpeg))?;
        let out = child.stdout.take().ok_or_else(|| InteropError::Ffmpeg {
            path: path.to_path_buf(),
            message: "no stdout pipe".into(),
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            child,
            out,
            next: 0,
            frame_bytes: (w * h * 3) as usize,
        })
    }

    /// Reads frame `k` (at or after the next one) into `buf`.
    fn read(&mut self, k: u64, buf: &mut Vec<u8>) -> Result<(), InteropError> {
        buf.resize(self.frame_bytes, 0);
        while self.next <= k {
            self.out
                .read_exact(buf)
                .map_err(|source| InteropError::VideoTooShort {
                    path: self.path.clone(),
                    frame: self.next,
                    source,
                })?;
            self.next += 1;
        }
        Ok(())
    }
}

impl Drop for VideoReader {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Row `row` of a numeric column as `len` values of `dtype`.
fn numeric_at(col: &ArrayRef, row: usize, len: usize, dtype: Dtype) -> Result<Values, String> {
    if col.is_null(row) {
        return Err(format!("row {row} is null"));
    }
    let (items, start, n): (ArrayRef, usize, usize) =
        if let Some(l) = col.as_any().downcast_ref::<FixedSizeListArray>() {
            let n = l.value_length() as usize;
            (l.values().clone(), row * n, n)
        } else if let Some(l) = col.as_any().downcast_ref::<ListArray>() {
            let off = l.value_offsets();
            let (a, b) = (off[row] as usize, off[row + 1] as usize);
            (l.values().clone(), a, b - a)
        } else {
            (col.clone(), row, 1)
        };
    if n != len {
        return Err(format!("row {row} has {n} values, the feature {len}"));
    }
    fn prim<T: ArrowPrimitiveType>(
        items: &ArrayRef,
        start: usize,
        n: usize,
    ) -> Option<Vec<T::Native>> {
        items
            .as_any()
            .downcast_ref::<PrimitiveArray<T>>()
            .map(|a| a.values()[start..start + n].to_vec())
    }
    fn widen<T: ArrowPrimitiveType>(items: &ArrayRef, start: usize, n: usize) -> Option<Vec<i64>>
    where
        T::Native: Into<i64>,
    {
        prim::<T>(items, start, n).map(|v| v.into_iter().map(Into::into).collect())
    }
    let got = match dtype {
        Dtype::F32 => prim::<Float32Type>(&items, start, n).map(Values::F32),
        Dtype::F64 => prim::<Float64Type>(&items, start, n)
            .or_else(|| {
                prim::<Float32Type>(&items, start, n)
                    .map(|v| v.into_iter().map(f64::from).collect())
            })
            .map(Values::F64),
        Dtype::U8 => prim::<UInt8Type>(&items, start, n).map(Values::U8),
        Dtype::U16 => prim::<UInt16Type>(&items, start, n).map(Values::U16),
        Dtype::I64 => widen::<Int64Type>(&items, start, n)
            .or_else(|| widen::<Int32Type>(&items, start, n))
            .or_else(|| widen::<Int16Type>(&items, start, n))
            .or_else(|| widen::<Int8Type>(&items, start, n))
            .or_else(|| widen::<UInt8Type>(&items, start, n))
            .or_else(|| widen::<UInt16Type>(&items, start, n))
            .or_else(|| widen::<UInt32Type>(&items, start, n))
            .or_else(|| {
                items
                    .as_any()
                    .downcast_ref::<arrow_array::BooleanArray>()
                    .map(|a| (start..start + n).map(|i| i64::from(a.value(i))).collect())
            })
            .map(Values::I64),
    };
    got.ok_or_else(|| {
        format!(
            "{} values where {} was expected",
            items.data_type(),
            crate::lerobot::dtype_name(dtype)
        )
    })
}

/// Row `row` of an image column (struct of `bytes`, `path`) decoded to RGB.
fn image_at(col: &ArrayRef, row: usize, src: &Path, w: u64, h: u64) -> Result<Vec<u8>, String> {
    let s = col
        .as_any()
        .downcast_ref::<StructArray>()
        .ok_or_else(|| format!("{} is not an image struct", col.data_type()))?;
    let bytes = s
        .column_by_name("bytes")
        .ok_or("the image struct has no bytes field")?;
    let data: Option<&[u8]> = if bytes.is_null(row) {
        None
    } else if let Some(b) = bytes.as_any().downcast_ref::<BinaryArray>() {
        Some(b.value(row))
    } else if let Some(b) = bytes.as_any().downcast_ref::<LargeBinaryArray>() {
        Some(b.value(row))
    } else {
        return Err(format!("image bytes are {}", bytes.data_type()));
    };
    let decoded = match data {
        Some(d) => image::load_from_memory(d).map_err(|e| format!("row {row}: {e}"))?,
        None => {
            let path = s
                .column_by_name("path")
                .and_then(|p| {
                    p.as_any()
                        .downcast_ref::<StringArray>()
                        .map(|p| p.value(row).to_string())
                })
                .ok_or_else(|| format!("row {row}: neither bytes nor a path"))?;
            image::open(src.join(&path)).map_err(|e| format!("row {row}: {path}: {e}"))?
        }
    };
    let rgb = decoded.to_rgb8();
    if (u64::from(rgb.width()), u64::from(rgb.height())) != (w, h) {
        return Err(format!(
            "row {row}: image is {}x{}, the feature {w}x{h}",
            rgb.width(),
            rgb.height()
        ));
    }
    Ok(rgb.into_raw())
}

/// One data file's record batches, each with the columns the import reads, and where each episode's
/// rows are (found once per file, not once per episode).
struct DataFile {
    batches: Vec<IndexedBatch>,
    /// Episode index → (batch, row) of its frames, in file order.
    rows: BTreeMap<i64, Vec<(usize, usize)>>,
}

struct IndexedBatch {
    /// Per source, in `sources` order: its column, if the file has one.
    columns: Vec<Option<ArrayRef>>,
    index: Option<ArrayRef>,
    clock: Option<ArrayRef>,
}

impl DataFile {
    fn index(
        src: &Path,
        batches: Vec<RecordBatch>,
        sources: &[Source],
        has_clock: bool,
    ) -> Result<Self, InteropError> {
        let mut rows: BTreeMap<i64, Vec<(usize, usize)>> = BTreeMap::new();
        let mut indexed = Vec::with_capacity(batches.len());
        for (b, batch) in batches.iter().enumerate() {
            let ep_col = column(batch, "episode_index")
                .ok_or_else(|| source_err(src, "a data file has no episode_index column"))?;
            for row in 0..batch.num_rows() {
                if let Some(e) = i64_at(ep_col, row) {
                    rows.entry(e).or_default().push((b, row));
                }
            }
            indexed.push(IndexedBatch {
                columns: sources
                    .iter()
                    .map(|s| column(batch, &s.feature).cloned())
                    .collect(),
                index: column(batch, "index").cloned(),
                clock: column(batch, TIMESTAMP_NS).filter(|_| has_clock).cloned(),
            });
        }
        Ok(Self {
            batches: indexed,
            rows,
        })
    }
}

/// Imports the LeRobot v3.0 dataset `src` into a new dataset at `out` (which must not exist or be empty).
pub fn import_lerobot(
    src: &Path,
    out: &Path,
    opts: &LeRobotImportOptions,
) -> Result<ImportReport, InteropError> {
    let info_path = src.join("meta").join("info.json");
    let text = std::fs::read_to_string(&info_path).map_err(io_err(&info_path))?;
    let info: Value =
        serde_json::from_str(&text).map_err(|e| source_part(src, "meta/info.json", e))?;
    let version = info
        .get("codebase_version")
        .and_then(Value::as_str)
        .unwrap_or("");
    if version != "v3.0" {
        return Err(source_err(
            src,
            format!("codebase_version {version:?}: only LeRobot v3.0 datasets are read (convert older ones with LeRobot's convert_dataset_v21_to_v30)"),
        ));
    }
    let fps = info
        .get("fps")
        .and_then(Value::as_f64)
        .filter(|f| *f > 0.0 && f.is_finite())
        .ok_or_else(|| source_err(src, "meta/info.json has no positive fps"))?;
    let data_template = info
        .get("data_path")
        .and_then(Value::as_str)
        .ok_or_else(|| source_err(src, "meta/info.json has no data_path"))?
        .to_string();
    let video_template = info
        .get("video_path")
        .and_then(Value::as_str)
        .map(String::from);
    let task = match &opts.task {
        Some(t) => t.clone(),
        None => first_task(src)?.unwrap_or_else(|| "imported".into()),
    };

    let mut notes = Vec::new();
    let mut skipped = Vec::new();
    let (spec, sources) = match info.get("fingereye") {
        Some(block) => own_spec(src, &info, block, &mut notes)?,
        None => foreign_spec(src, &info, fps, task, &mut notes, &mut skipped)?,
    };
    spec.validate()
        .map_err(|e| source_part(src, "the imported spec", e))?;
    let video_features: Vec<String> = sources
        .iter()
        .filter(|s| s.kind == SourceKind::Video)
        .map(|s| s.feature.clone())
        .collect();
    let episodes = read_episodes(src, &video_features)?;
    if !video_features.is_empty() && video_template.is_none() {
        return Err(source_err(
            src,
            "video features but no video_path in meta/info.json",
        ));
    }

    let has_clock = info
        .get("features")
        .and_then(|f| f.get(TIMESTAMP_NS))
        .is_some();
    if !has_clock {
        notes.push(format!(
            "no {TIMESTAMP_NS} feature: frame times are index / fps"
        ));
    }
    fresh_dir(out)?;
    let mut ds = Dataset::create(out, &spec)?;
    let period_ns = 1e9 / fps;
    let mut readers: BTreeMap<String, VideoReader> = BTreeMap::new();
    let mut data_file: Option<((i64, i64), DataFile)> = None;
    let mut frames_total = 0u64;
    let mut frame = Frame::new(0);
    let mut pixels = Vec::new();
    for ep in &episodes {
        if data_file.as_ref().map(|(k, _)| *k) != Some(ep.data_file) {
            let rel = expand(&data_template, "", ep.data_file.0, ep.data_file.1)
                .map_err(|e| source_err(src, e))?;
            let batches = read_parquet(&src.join(rel))?;
            data_file = Some((
                ep.data_file,
                DataFile::index(src, batches, &sources, has_clock)?,
            ));
        }
        let Some((_, file)) = data_file.as_ref() else {
            continue;
        };
        // Per video feature: its file and the episode's first frame in it.
        let mut video_at: Vec<Option<(PathBuf, u64)>> = Vec::with_capacity(sources.len());
        for s in &sources {
            video_at.push(match (s.kind, ep.videos.get(&s.feature)) {
                (SourceKind::Video, Some(&(chunk, f, from))) => {
                    let rel = expand(
                        video_template.as_deref().unwrap_or(""),
                        &s.feature,
                        chunk,
                        f,
                    )
                    .map_err(|e| source_err(src, e))?;
                    Some((src.join(rel), (from * fps).round() as u64))
                }
                _ => None,
            });
        }
        let mut w = ds.begin_episode()?;
        let mut i = 0u64;
        for &(b, row) in file.rows.get(&ep.index).map_or(&[][..], Vec::as_slice) {
            let batch = &file.batches[b];
            frame.timestamp_ns = match batch.clock.as_ref().and_then(|c| i64_at(c, row)) {
                Some(t) => t,
                None => {
                    let index = batch
                        .index
                        .as_ref()
                        .and_then(|c| i64_at(c, row))
                        .unwrap_or(0);
                    (index as f64 * period_ns).round() as i64
                }
            };
            for ((s, col), video) in sources.iter().zip(&batch.columns).zip(&video_at) {
                let bad = |why: String| {
                    source_err(src, format!("episode {}, {}: {why}", ep.index, s.feature))
                };
                let (h, wd) = (
                    s.spec.shape.first().copied().unwrap_or(0),
                    s.spec.shape.get(1).copied().unwrap_or(0),
                );
                let values = match (s.kind, video) {
                    (SourceKind::Video, Some((path, first))) => {
                        let k = first + i;
                        let reopen = readers
                            .get(&s.feature)
                            .is_none_or(|r| &r.path != path || r.next > k);
                        if reopen {
                            readers.insert(
                                s.feature.clone(),
                                VideoReader::open(&opts.ffmpeg, path, wd, h)?,
                            );
                        }
                        let reader = readers
                            .get_mut(&s.feature)
                            .ok_or_else(|| bad("no decoder".into()))?;
                        reader.read(k, &mut pixels)?;
                        Values::U8(pixels.clone())
                    }
                    (SourceKind::Video, None) => {
                        return Err(bad("no video span in meta/episodes".into()))
                    }
                    (SourceKind::Numeric, _) => {
                        let col = col.as_ref().ok_or_else(|| bad("no such column".into()))?;
                        numeric_at(col, row, s.spec.frame_len() as usize, s.spec.dtype)
                            .map_err(bad)?
                    }
                    (SourceKind::Image, _) => {
                        let col = col.as_ref().ok_or_else(|| bad("no such column".into()))?;
                        Values::U8(image_at(col, row, src, wd, h).map_err(bad)?)
                    }
                };
                frame.insert(s.spec.key.clone(), values);
            }
            w.append(&frame)?;
            i += 1;
        }
        if i != ep.length {
            return Err(source_err(
                src,
                format!(
                    "episode {}: {i} frames in the data file, meta/episodes says {}",
                    ep.index, ep.length
                ),
            ));
        }
        w.set_attr(
            "source",
            serde_json::json!(format!("lerobot {}", src.display())),
        );
        w.set_attr("lerobot_episode_index", serde_json::json!(ep.index));
        w.commit()?;
        frames_total += i;
    }
    if !video_features.is_empty() {
        notes.push(
            "camera frames decoded from MP4: lossy, within the codec's error of what was recorded"
                .into(),
        );
    }
    Ok(ImportReport {
        episodes: episodes.len(),
        frames: frames_total,
        cameras: spec.cameras.iter().map(|c| c.name.clone()).collect(),
        arrays: sources
            .iter()
            .map(|s| (s.feature.clone(), s.spec.key.clone()))
            .collect(),
        skipped,
        notes,
    })
}

/// The first task of `meta/tasks.parquet` (the `task` column, or the pandas index stored as one).
fn first_task(src: &Path) -> Result<Option<String>, InteropError> {
    let path = src.join("meta").join("tasks.parquet");
    if !path.exists() {
        return Ok(None);
    }
    for batch in read_parquet(&path)? {
        let names = ["task", "__index_level_0__"];
        for n in names {
            let Some(c) = column(&batch, n) else {
                continue;
            };
            if c.is_empty() || c.is_null(0) {
                continue;
            }
            // pandas writes the index as large_string; our export as string.
            if let Some(s) = c.as_any().downcast_ref::<StringArray>() {
                return Ok(Some(s.value(0).to_string()));
            }
            if let Some(s) = c.as_any().downcast_ref::<arrow_array::LargeStringArray>() {
                return Ok(Some(s.value(0).to_string()));
            }
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_templates_expand_as_python_formats_them() {
        assert_eq!(
            expand(crate::lerobot::DATA_PATH, "", 0, 12).unwrap(),
            "data/chunk-000/file-012.parquet"
        );
        assert_eq!(
            expand(crate::lerobot::VIDEO_PATH, "observation.images.wrist", 3, 1).unwrap(),
            "videos/observation.images.wrist/chunk-003/file-001.mp4"
        );
        assert!(expand("data/{episode}.parquet", "", 0, 0).is_err());
        assert!(expand("data/{chunk_index:03d", "", 0, 0).is_err());
    }

    #[test]
    fn foreign_feature_names_map_to_our_keys() {
        assert_eq!(key_of("observation.state"), "obs/proprio");
        assert_eq!(key_of("action"), "action");
        assert_eq!(key_of("observation.index.delta_l"), "obs/index/delta_l");
        assert_eq!(key_of("next.reward"), "next/reward");
        assert_eq!(camera_name("observation.images.top cam"), "top_cam");
        let names = serde_json::json!({"motors": ["a", "b"]});
        assert_eq!(names_of(&names, 2), vec!["a", "b"]);
        assert!(names_of(&names, 3).is_empty());
    }
}
